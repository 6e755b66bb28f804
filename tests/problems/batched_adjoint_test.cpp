// The batched tape of MlpField (BatchedTapeField) and the batched adjoint of
// ExplicitRkFlow that uses it, against the per-point paths and against
// central differences.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <random>
#include <string>
#include <vector>

#include "integrators/explicit_rk_flow.hpp"
#include "problems/losses/demonstration_fit_problem.hpp"
#include "problems/fields/mlp_field.hpp"
#include "tests/problems/field_checks.hpp"

namespace diffeoflow {
namespace {

Eigen::MatrixXd RandomMatrix(int rows, int cols, double scale, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-scale, scale);
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = uniform(rng);
  return m;
}

// max |a - b| / max |b|: norm-wise, since reordered sums of many terms carry
// absolute, not entrywise relative, rounding errors.
double RelativeError(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).lpNorm<Eigen::Infinity>() / b.lpNorm<Eigen::Infinity>();
}

// Random parameters at the init's scale and beyond, so that both ELU
// branches are used.
MlpField RandomMlp(const std::vector<int>& layers, unsigned seed) {
  MlpField field(layers, seed);
  field.SetParameters(testing::RandomParameters(field.NumParameters(), 0.5, seed + 100));
  return field;
}

// Tolerances. The two paths compute the same sums in different orders
// (products over a block instead of point by point) and elu with FastExp
// (<= 2 ulp from std::exp) instead of std::expm1 (an absolute difference of
// ~1 ulp of 1 near z = 0). For O(1) values and O(10^3) summands that is
// ~1e-13 norm-wise; 1e-12 leaves a factor ~10, while any wrong term (a
// missing curvature product, a dropped point) shows as an O(1e-3..1)
// error, as the test below that perturbs its input checks.
constexpr double kPathTolerance = 1e-12;

class MlpBatchedTape : public ::testing::TestWithParam<std::vector<int>> {};

TEST_P(MlpBatchedTape, EqualsThePerStateTape) {
  const std::vector<int> layers = GetParam();
  const int d = layers.front(), dd = d * d;
  const MlpField field = RandomMlp(layers, 7);
  const int P = field.NumParameters();
  ASSERT_NE(field.Batched(), nullptr);
  const BatchedTapeField& batched = *field.Batched();
  for (const int n : {1, 5, 13}) {
    const Eigen::MatrixXd s = RandomMatrix(d, n, 2.0, 11 + n);
    const Eigen::MatrixXd v_bar = RandomMatrix(d, n, 1.0, 12 + n);
    const Eigen::MatrixXd DV_bar = RandomMatrix(dd, n, 1.0, 13 + n);
    auto batch_ws = batched.NewBatchTapeWorkspace(16, 3);
    auto point_ws = field.NewTapeWorkspace(1);
    Eigen::MatrixXd v(d, n), DV(dd, n), v_point(d, n), DV_point(dd, n);
    batched.EvaluateBatchForTape(n, s.data(), v.data(), DV.data(), 2, *batch_ws);
    for (const bool with_DV_bar : {true, false}) {
      Eigen::MatrixXd s_bar = Eigen::MatrixXd::Constant(d, n, 0.25);  // "+=": not overwritten
      Eigen::MatrixXd s_bar_point = s_bar;
      Eigen::VectorXd theta_bar = Eigen::VectorXd::Constant(P, 0.5);
      Eigen::VectorXd theta_bar_point = theta_bar;
      batched.AccumulateAdjointBatchFromTape(n, v_bar.data(), with_DV_bar ? DV_bar.data() : nullptr,
                                             s_bar.data(), theta_bar.data(), 2, *batch_ws);
      for (int p = 0; p < n; ++p) {
        field.EvaluateForTape(s.col(p).data(), v_point.col(p).data(), DV_point.col(p).data(), 0,
                              *point_ws);
        field.AccumulateAdjointFromTape(s.col(p).data(), v_bar.col(p).data(),
                                        with_DV_bar ? DV_bar.col(p).data() : nullptr,
                                        s_bar_point.col(p).data(), theta_bar_point.data(), 0,
                                        *point_ws);
      }
      EXPECT_LE(RelativeError(v, v_point), kPathTolerance) << "n = " << n;
      EXPECT_LE(RelativeError(DV, DV_point), kPathTolerance) << "n = " << n;
      EXPECT_LE(RelativeError(s_bar, s_bar_point), kPathTolerance) << "n = " << n;
      EXPECT_LE(RelativeError(theta_bar, theta_bar_point), kPathTolerance) << "n = " << n;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Architectures, MlpBatchedTape,
                         ::testing::Values(std::vector<int>{2, 50, 50, 2},
                                           std::vector<int>{3, 17, 3},
                                           std::vector<int>{2, 7, 11, 5, 2},
                                           std::vector<int>{3, 3}));

// The workspace keeps padded copies of the weights between calls: new
// parameters, or another field with the same layers, must not find stale ones.
TEST(MlpBatchedTape, AWorkspaceFollowsParameterChanges) {
  MlpField field = RandomMlp({2, 9, 6, 2}, 8);
  const MlpField other = RandomMlp({2, 9, 6, 2}, 9);
  const int n = 6;
  const Eigen::MatrixXd s = RandomMatrix(2, n, 1.0, 81);
  auto reused = field.NewBatchTapeWorkspace(n, 1);
  Eigen::MatrixXd v(2, n), DV(4, n), v_fresh(2, n), DV_fresh(4, n);
  field.EvaluateBatchForTape(n, s.data(), v.data(), DV.data(), 0, *reused);
  field.SetParameters(other.Parameters() * 0.5);
  field.EvaluateBatchForTape(n, s.data(), v.data(), DV.data(), 0, *reused);
  field.EvaluateBatchForTape(n, s.data(), v_fresh.data(), DV_fresh.data(), 0,
                             *field.NewBatchTapeWorkspace(n, 1));
  EXPECT_EQ(v, v_fresh);
  EXPECT_EQ(DV, DV_fresh);
  other.EvaluateBatchForTape(n, s.data(), v.data(), DV.data(), 0, *reused);
  other.EvaluateBatchForTape(n, s.data(), v_fresh.data(), DV_fresh.data(), 0,
                             *other.NewBatchTapeWorkspace(n, 1));
  EXPECT_EQ(v, v_fresh);
  EXPECT_EQ(DV, DV_fresh);
}

TEST(MlpBatchedTape, RejectsSlotsAndSizesOutsideTheWorkspace) {
  const MlpField field(2, 1);
  const BatchedTapeField& batched = *field.Batched();
  auto ws = batched.NewBatchTapeWorkspace(4, 2);
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(2, 5), v(2, 5), DV(4, 5), s_bar(2, 5);
  Eigen::VectorXd theta_bar = Eigen::VectorXd::Zero(field.NumParameters());
  EXPECT_THROW(batched.EvaluateBatchForTape(5, s.data(), v.data(), DV.data(), 0, *ws),
               std::invalid_argument);
  EXPECT_THROW(batched.EvaluateBatchForTape(2, s.data(), v.data(), DV.data(), 2, *ws),
               std::invalid_argument);
  batched.EvaluateBatchForTape(3, s.data(), v.data(), DV.data(), 1, *ws);
  // A record of 3 states cannot serve a reverse sweep of 2.
  EXPECT_THROW(batched.AccumulateAdjointBatchFromTape(2, v.data(), DV.data(), s_bar.data(),
                                                      theta_bar.data(), 1, *ws),
               std::invalid_argument);
  EXPECT_THROW(batched.NewBatchTapeWorkspace(0, 1), std::invalid_argument);
}

ExplicitRkFlow Rk4Flow(int batch_points, int threads) {
  ExplicitRkFlow::Options options;
  options.scheme = RkScheme::kRk4;
  options.steps = 3;
  options.horizon = 1.0;
  options.num_threads = threads;
  options.batch_points = batch_points;
  return ExplicitRkFlow(options);
}

// A loss whose cotangents depend on each point's z_i and J_i, as the
// velocity loss's do: L = sum_i 1/2 |z_i|^2 + w_i . z_i + 1/2 |J_i - M_i|_F^2,
// so z_bar_i = z_i + w_i and J_bar_i = J_i - M_i.
struct QuadraticLoss {
  QuadraticLoss(int d, int N) : w(RandomMatrix(d, N, 1.0, 21)), M(RandomMatrix(d * d, N, 1.0, 22)) {}
  ExplicitRkFlow::PointCotangent Cotangent() const {
    return [this](int, int i, const double* z, const double* J, double* z_bar, double* J_bar) {
      const int d = static_cast<int>(w.rows());
      for (int a = 0; a < d; ++a) z_bar[a] = z[a] + w(a, i);
      for (int k = 0; k < d * d; ++k) J_bar[k] = J[k] - M(k, i);
      return true;
    };
  }
  double Value(const ExplicitRkFlow& flow, const VectorField& field, const Eigen::MatrixXd& x) const {
    FlowRequest request;
    request.jacobian = true;
    FlowOutputs out;
    flow.Evaluate(field, x, request, &out);
    return 0.5 * out.z.squaredNorm() + (w.array() * out.z.array()).sum() +
           0.5 * (out.J - M).squaredNorm();
  }
  Eigen::MatrixXd w, M;
};

struct FlowCase {
  std::vector<int> layers;
  int N;
};

class BatchedAdjointTest : public ::testing::TestWithParam<FlowCase> {};

TEST_P(BatchedAdjointTest, EqualsThePerPointPathForEveryBlockSize) {
  const FlowCase c = GetParam();
  const int d = c.layers.front();
  const MlpField field = RandomMlp(c.layers, 3);
  const Eigen::MatrixXd x = RandomMatrix(d, c.N, 1.5, 31);
  const QuadraticLoss loss(d, c.N);
  Eigen::VectorXd theta_point, theta_fused_point;
  Eigen::MatrixXd x_bar_point, x_bar_fused_point;
  const ExplicitRkFlow per_point = Rk4Flow(0, 1);
  ASSERT_TRUE(per_point.FusedAdjoint(field, x, true, loss.Cotangent(), &theta_fused_point,
                                     &x_bar_fused_point));
  const Eigen::MatrixXd z_bar = RandomMatrix(d, c.N, 1.0, 32);
  const Eigen::MatrixXd J_bar = RandomMatrix(d * d, c.N, 1.0, 33);
  per_point.Adjoint(field, x, z_bar, J_bar, &theta_point, &x_bar_point);
  // Block sizes that divide N, that do not, of one point and beyond N.
  for (const int B : {1, 7, 32, 64, c.N, 256}) {
    for (const int threads : {1, 2}) {
      const ExplicitRkFlow flow = Rk4Flow(B, threads);
      Eigen::VectorXd theta_fused, theta;
      Eigen::MatrixXd x_bar_fused, x_bar;
      ASSERT_TRUE(flow.FusedAdjoint(field, x, true, loss.Cotangent(), &theta_fused, &x_bar_fused));
      flow.Adjoint(field, x, z_bar, J_bar, &theta, &x_bar);
      EXPECT_LE(RelativeError(theta_fused, theta_fused_point), kPathTolerance) << "B = " << B;
      EXPECT_LE(RelativeError(x_bar_fused, x_bar_fused_point), kPathTolerance) << "B = " << B;
      EXPECT_LE(RelativeError(theta, theta_point), kPathTolerance) << "B = " << B;
      EXPECT_LE(RelativeError(x_bar, x_bar_point), kPathTolerance) << "B = " << B;
    }
  }
  // Without J: DV_bar is absent in every stage.
  Eigen::VectorXd theta_z_point, theta_z;
  per_point.Adjoint(field, x, z_bar, Eigen::MatrixXd(), &theta_z_point);
  Rk4Flow(32, 1).Adjoint(field, x, z_bar, Eigen::MatrixXd(), &theta_z);
  EXPECT_LE(RelativeError(theta_z, theta_z_point), kPathTolerance);
}

// The same for explicit Euler (one stage per step: no stage feeds another).
TEST(BatchedAdjointTest, EulerEqualsThePerPointPath) {
  const MlpField field = RandomMlp({2, 9, 7, 2}, 6);
  const Eigen::MatrixXd x = RandomMatrix(2, 40, 1.5, 61);
  const QuadraticLoss loss(2, 40);
  ExplicitRkFlow::Options options;
  options.scheme = RkScheme::kEuler;
  options.steps = 5;
  options.horizon = 1.0;
  options.batch_points = 0;
  Eigen::VectorXd theta_point, theta;
  Eigen::MatrixXd x_bar_point, x_bar;
  ASSERT_TRUE(ExplicitRkFlow(options).FusedAdjoint(field, x, true, loss.Cotangent(), &theta_point,
                                                   &x_bar_point));
  options.batch_points = 7;
  ASSERT_TRUE(ExplicitRkFlow(options).FusedAdjoint(field, x, true, loss.Cotangent(), &theta, &x_bar));
  EXPECT_LE(RelativeError(theta, theta_point), kPathTolerance);
  EXPECT_LE(RelativeError(x_bar, x_bar_point), kPathTolerance);
}

// The blocks are the chunks of a fixed-order sum, so the thread count cannot
// change a bit.
TEST_P(BatchedAdjointTest, IsBitIdenticalForAnyThreadCount) {
  const FlowCase c = GetParam();
  const int d = c.layers.front();
  const MlpField field = RandomMlp(c.layers, 4);
  const Eigen::MatrixXd x = RandomMatrix(d, c.N, 1.5, 41);
  const QuadraticLoss loss(d, c.N);
  Eigen::VectorXd theta1, theta2;
  Eigen::MatrixXd x_bar1, x_bar2;
  ASSERT_TRUE(Rk4Flow(16, 1).FusedAdjoint(field, x, true, loss.Cotangent(), &theta1, &x_bar1));
  ASSERT_TRUE(Rk4Flow(16, 2).FusedAdjoint(field, x, true, loss.Cotangent(), &theta2, &x_bar2));
  for (int p = 0; p < theta1.size(); ++p) ASSERT_EQ(theta1[p], theta2[p]) << "parameter " << p;
  for (int i = 0; i < x_bar1.size(); ++i) ASSERT_EQ(x_bar1.data()[i], x_bar2.data()[i]);
}

// The gradient is the derivative of the cost, by central differences of L
// through the flow's forward Evaluate (per point, no adjoint code).
// h = 1e-5: with random parameters at scale 0.5, L and its gradient are
// O(10^2..10^3); rounding eps |L| / h is ~1e-8 absolute and truncation
// h^2 |L'''| / 6 ~ 1e-10 |L'''|, so tol 1e-6 norm-wise (DerivativesNear,
// absolute below 1) leaves a margin of ~100. ELU'' jumps at z = 0, so a
// difference that straddles a kink errs by O(h) x the jump; the fixed seeds
// are deterministic, so such a straddle would fail every run, as one isolated
// entry off by far more than the rest, not as a drift.
TEST_P(BatchedAdjointTest, MatchesCentralDifferencesOfTheCost) {
  const FlowCase c = GetParam();
  const int d = c.layers.front();
  MlpField field = RandomMlp(c.layers, 5);
  const int N = std::min(c.N, 20);
  const Eigen::MatrixXd x = RandomMatrix(d, N, 1.5, 51);
  const QuadraticLoss loss(d, N);
  const ExplicitRkFlow flow = Rk4Flow(7, 2);
  Eigen::VectorXd gradient;
  ASSERT_TRUE(flow.FusedAdjoint(field, x, true, loss.Cotangent(), &gradient));
  const Eigen::VectorXd theta = field.Parameters();
  const int P = field.NumParameters();
  // Every parameter for small nets; an even spread of 150 for large ones.
  const int stride = std::max(1, P / 150);
  const double h = 1e-5;
  Eigen::VectorXd analytic(P), numeric(P);
  int count = 0;
  for (int p = 0; p < P; p += stride, ++count) {
    Eigen::VectorXd plus = theta, minus = theta;
    plus[p] += h;
    minus[p] -= h;
    field.SetParameters(plus);
    const double L_plus = loss.Value(flow, field, x);
    field.SetParameters(minus);
    const double L_minus = loss.Value(flow, field, x);
    analytic[count] = gradient[p];
    numeric[count] = (L_plus - L_minus) / (2.0 * h);
  }
  field.SetParameters(theta);
  EXPECT_TRUE(testing::DerivativesNear(analytic.head(count), numeric.head(count), 1e-6));
}

INSTANTIATE_TEST_SUITE_P(Shapes, BatchedAdjointTest,
                         ::testing::Values(FlowCase{{2, 50, 50, 2}, 150},
                                           FlowCase{{3, 17, 3}, 101},
                                           FlowCase{{2, 7, 11, 5, 2}, 70},
                                           FlowCase{{3, 9, 9, 3}, 45}));

// The comparisons above can fail: the same check against a gradient at a
// slightly different theta (one parameter moved by 1e-6), or with one
// point's cotangent changed, exceeds the tolerance by orders of magnitude.
TEST(BatchedAdjointTest, ComparisonDetectsAPerturbedParameterOrPoint) {
  const int d = 2, N = 150;
  MlpField field = RandomMlp({2, 50, 50, 2}, 3);
  const Eigen::MatrixXd x = RandomMatrix(d, N, 1.5, 31);
  const Eigen::MatrixXd z_bar = RandomMatrix(d, N, 1.0, 32);
  const Eigen::MatrixXd J_bar = RandomMatrix(d * d, N, 1.0, 33);
  Eigen::VectorXd reference, moved, one_point;
  Rk4Flow(0, 1).Adjoint(field, x, z_bar, J_bar, &reference);
  Eigen::VectorXd theta = field.Parameters();
  theta[1000] += 1e-6;  // a weight of the second hidden layer
  field.SetParameters(theta);
  Rk4Flow(64, 1).Adjoint(field, x, z_bar, J_bar, &moved);
  EXPECT_GT(RelativeError(moved, reference), 1e3 * kPathTolerance);
  theta[1000] -= 1e-6;
  field.SetParameters(theta);
  Eigen::MatrixXd z_bar_changed = z_bar;
  z_bar_changed(0, 77) += 1e-6;
  Rk4Flow(64, 1).Adjoint(field, x, z_bar_changed, J_bar, &one_point);
  EXPECT_GT(RelativeError(one_point, reference), 1e2 * kPathTolerance);
}

TEST(BatchedAdjointTest, RejectsANegativeBlockSize) {
  ExplicitRkFlow::Options options;
  options.batch_points = -1;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("batch_points"), std::string::npos);
}

// The velocity loss (DemonstrationFitProblem::CostAndGradient) through the
// batched adjoint equals the per-point adjoint; the existing
// VelocityAdjointTest checks the default (batched) path against J^T r and
// central differences.
TEST(BatchedAdjointTest, VelocityLossGradientEqualsThePerPointPath) {
  DemonstrationSet demos;
  demos.shape = "test";
  demos.source = "test";
  demos.goal = Eigen::VectorXd::Constant(2, 0.02);
  demos.normalisation.min = Eigen::VectorXd::Constant(2, -1.0);
  demos.normalisation.max = Eigen::VectorXd::Constant(2, 1.0);
  for (int k = 0; k < 3; ++k) {
    Demonstration demo;
    const int n = 40 + 7 * k;
    demo.t = Eigen::VectorXd::LinSpaced(n, 0.0, 0.1 * (n - 1));
    demo.x = RandomMatrix(2, n, 0.9, 60 + k);
    demo.x_dot = RandomMatrix(2, n, 0.5, 70 + k);
    demos.demos.push_back(demo);
  }
  const MlpField field(2, 9);
  const ExplicitRkFlow batched = Rk4Flow(32, 2);
  const ExplicitRkFlow per_point = Rk4Flow(0, 1);
  DemonstrationFitOptions options;
  options.tikhonov = 0.01;
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(2, 2);
  L(1, 0) = 0.3;
  const LatentDynamics latent(L, 0.1);
  const DemonstrationFitProblem problem_batched(demos, field, batched, latent, options);
  const DemonstrationFitProblem problem_point(demos, field, per_point, latent, options);
  const Eigen::VectorXd theta = problem_batched.InitialParameters();
  const int P = problem_batched.NumParameters();
  double cost_batched = 0.0, cost_point = 0.0;
  Eigen::VectorXd gradient_batched(P), gradient_point(P);
  ASSERT_TRUE(problem_batched.CostAndGradient({}, theta.data(), &cost_batched,
                                              gradient_batched.data()));
  ASSERT_TRUE(problem_point.CostAndGradient({}, theta.data(), &cost_point, gradient_point.data()));
  EXPECT_NEAR(cost_batched, cost_point, 1e-12 * cost_point);
  EXPECT_LE(RelativeError(gradient_batched, gradient_point), kPathTolerance);
}

}  // namespace
}  // namespace diffeoflow
