#include "experiments/analysis/certificate.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <Eigen/SVD>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <vector>

#include "experiments/analysis/evaluation.hpp"
#include "integrators/base/errors.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/model/learned_system.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"
#include "tests/support/tanh_test_field.hpp"
#include "tests/support/cli.hpp"

namespace diffeoflow {
namespace {

using testing::CliResult;
using testing::RunCli;

const Eigen::VectorXd kDataLower = Eigen::Vector2d(-0.5, -0.5);
const Eigen::VectorXd kDataUpper = Eigen::Vector2d(0.5, 0.5);

void SetRandomWeights(VectorField* field, double scale, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-scale, scale);
  Eigen::VectorXd theta(field->NumParameters());
  for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = uniform(rng);
  field->SetParameters(theta);
}

// An RFF model with weights uniform in [-scale, scale]; A = I.
Model MakeRffModel(double scale, const std::string& integrator, int steps, double horizon) {
  Model model;
  model.shape = "test";
  model.field = std::make_unique<RffField>(2, 20, 6.0, 11);
  SetRandomWeights(model.field.get(), scale, 3);
  model.flow.integrator = FromString<Integrator>(integrator);
  model.flow.steps = steps;
  model.flow.horizon = horizon;
  model.latent = LatentDynamics(2);
  model.goal = Eigen::Vector2d(0.3, -0.2);
  model.normalisation.min = Eigen::Vector2d(-1.0, -1.0);
  model.normalisation.max = Eigen::Vector2d(1.0, 1.0);
  return model;
}

CertificateOptions SmallGrid(int resolution) {
  CertificateOptions options;
  options.resolution = resolution;
  return options;
}

double Det2(const double* J) { return J[0] * J[3] - J[2] * J[1]; }

TEST(CertificateTest, AFoldIsViolatedAtAPointWhereDetJIsNotPositive) {
  // One Euler step of size 1 with weights ~3: h Lip(V) is far above 1 and
  // x + V(x) folds.
  const Model model = MakeRffModel(3.0, "euler", 1, 1.0);
  const Certificate c = CertifyModel(model, kDataLower, kDataUpper, SmallGrid(21));
  EXPECT_EQ(c.verdict, Verdict::kViolated) << c.explanation;
  ASSERT_TRUE(c.step_bound.has_value());
  EXPECT_GT(*c.step_bound, 1.0);
  EXPECT_FALSE(c.bound_holds);
  EXPECT_LE(c.min_det_J, 0.0);
  EXPECT_EQ(c.VerdictLine().rfind("violated at (", 0), 0u) << c.VerdictLine();
  EXPECT_LT(c.fraction_reaching_goal, 1.0);
  // The reported worst point really folds: evaluate J there independently.
  LearnedSystem system(CopyModel(model));
  double z[2], J[4];
  system.Map(c.worst_point.data(), z, J);
  EXPECT_LE(Det2(J), 0.0);
  EXPECT_EQ(Det2(J), c.min_det_J);
  // For a one-step Euler map J = I + DV exactly.
  auto workspace = model.field->NewWorkspace();
  double v[2], DV[4];
  model.field->Evaluate(c.worst_point.data(), v, DV, nullptr, *workspace);
  EXPECT_NEAR(Det2(J), (1 + DV[0]) * (1 + DV[3]) - DV[2] * DV[1], 1e-12);
}

TEST(CertificateTest, ASmallFieldIsCertified) {
  const Model model = MakeRffModel(1e-3, "rk4", 4, 2.0);
  const Certificate c = CertifyModel(model, kDataLower, kDataUpper, SmallGrid(9));
  EXPECT_EQ(c.verdict, Verdict::kCertified) << c.explanation;
  EXPECT_TRUE(c.bound_holds);
  ASSERT_TRUE(c.step_bound.has_value());
  EXPECT_LT(*c.step_bound, 1.0);
  EXPECT_GT(c.min_det_J, 0.0);
  EXPECT_EQ(c.fraction_reaching_goal, 1.0);
  EXPECT_EQ(c.spurious_attractors, 0);
  EXPECT_EQ(c.grid_points, 81);
  // The enlarged box: 3 x [-0.5, 0.5]^2 about its centre.
  EXPECT_DOUBLE_EQ(c.box_lower[0], -1.5);
  EXPECT_DOUBLE_EQ(c.box_upper[1], 1.5);
}

TEST(CertificateTest, TheZeroFieldHasOneAttractorAndUnitDeterminant) {
  // V = 0: d = identity, f = -(x - x*), J = I exactly.
  Model model = MakeRffModel(0.0, "rk4", 4, 2.0);
  const Certificate c = CertifyModel(model, kDataLower, kDataUpper, SmallGrid(11));
  EXPECT_EQ(c.verdict, Verdict::kCertified) << c.explanation;
  EXPECT_EQ(*c.lipschitz_bound, 0.0);
  EXPECT_EQ(c.min_det_J, 1.0);
  EXPECT_EQ(c.fraction_reaching_goal, 1.0);
  EXPECT_EQ(c.spurious_attractors, 0);
  EXPECT_EQ(c.stuck_rollouts, 0);
  EXPECT_EQ(c.diverged_rollouts, 0);
  EXPECT_EQ(c.worst_rollout_start.size(), 0);
}

TEST(CertificateTest, TheDataBoxOverloadAndTheReportAgree) {
  const Model model = MakeRffModel(3.0, "euler", 1, 1.0);
  const Certificate c = CertifyModel(model, SmallGrid(7));
  const Certificate explicit_box = CertifyModel(model, kDataLower, kDataUpper, SmallGrid(7));
  EXPECT_EQ(ToJson(c), ToJson(explicit_box));
  EXPECT_EQ(c.field, "rff");
  const std::string report = FormatCertificateReport(c);
  EXPECT_EQ(report.rfind(c.VerdictLine() + "\n", 0), 0u) << report;
  EXPECT_NE(report.find(c.explanation + "\n"), std::string::npos) << report;
  EXPECT_NE(report.find("spurious attractors: " + std::to_string(c.spurious_attractors)),
            std::string::npos)
      << report;
  const nlohmann::json options = ToJson(SmallGrid(7));
  EXPECT_EQ(options["resolution"], 7);
  EXPECT_EQ(options["box_scale"], 3.0);
}

TEST(CertificateTest, ARolloutThatCannotReachInTimeViolates) {
  // The zero field, but too short a rollout (A = I: half a time unit):
  // exp(-0.5) of the way remains.
  Model model = MakeRffModel(0.0, "rk4", 4, 2.0);
  CertificateOptions options = SmallGrid(5);
  options.time_constants = 0.5;
  const Certificate c = CertifyModel(model, kDataLower, kDataUpper, options);
  EXPECT_EQ(c.verdict, Verdict::kViolated);
  EXPECT_EQ(c.min_det_J, 1.0);
  EXPECT_LT(c.fraction_reaching_goal, 1.0);
  EXPECT_EQ(c.VerdictLine().rfind("violated: ", 0), 0u) << c.VerdictLine();
  // The farthest start from the goal (0.3, -0.2) on the 5 x 5 grid over
  // [-1.5, 1.5]^2 is the corner (-1.5, 1.5); f = -(x - x*) shrinks its
  // distance by exp(-0.5) (RK4 with dt = 0.02: to ~1e-10).
  EXPECT_EQ(c.worst_rollout_start, Eigen::Vector2d(-1.5, 1.5));
  EXPECT_NEAR(c.worst_rollout_end_distance, std::hypot(1.8, 1.7) * std::exp(-0.5), 1e-8);
  EXPECT_EQ(c.rollout_time, 0.5);
}

TEST(CertificateTest, TheRolloutTimeFollowsTheSlowestLatentRate) {
  // The zero field (d = identity, certified by the step bound) with A =
  // diag(0.05, 1.05): f = -A (x - x*). Twenty time units (exp(-1) left in
  // the slow coordinate) are not enough; twenty time constants of the slow
  // mode, 400 units, are, and both rollout methods agree on it.
  Model model = MakeRffModel(0.0, "rk4", 4, 2.0);
  Eigen::Matrix2d L;
  L << 0.0, 0.0, 0.0, 1.0;
  model.latent = LatentDynamics(L, 0.05);
  for (RolloutMethod method : {RolloutMethod::kContinuation, RolloutMethod::kRk4}) {
    CertificateOptions options = SmallGrid(5);
    options.rollout = method;
    const Certificate c = CertifyModel(model, kDataLower, kDataUpper, options);
    EXPECT_EQ(c.verdict, Verdict::kCertified) << c.explanation;
    EXPECT_DOUBLE_EQ(c.rollout_time, 20.0 / 0.05);
    EXPECT_EQ(c.fraction_reaching_goal, 1.0);
    options.time_constants = 20.0 * 0.05;  // twenty time units
    const Certificate short_rollouts = CertifyModel(model, kDataLower, kDataUpper, options);
    EXPECT_EQ(short_rollouts.verdict, Verdict::kViolated) << short_rollouts.explanation;
    EXPECT_DOUBLE_EQ(short_rollouts.rollout_time, 20.0);
    // Starts at x_0 = -1.5 are 1.8 from x* = (0.3, -0.2) in the slow
    // coordinate; the fast one has decayed by exp(-21).
    EXPECT_NEAR(short_rollouts.worst_rollout_end_distance, 1.8 * std::exp(-1.0), 1e-6);
  }
  // A positive definite A so slow that the rollout time leaves the range
  // of flow times is refused, not rolled out.
  model.latent = LatentDynamics(L, 1e-300);
  EXPECT_THROW(CertifyModel(model, kDataLower, kDataUpper, SmallGrid(3)), InputError);
}

TEST(CertificateTest, StepContractionIsHLForEulerAndTheRk4PolynomialMonotone) {
  for (double h : {0.01, 0.25, 1.0}) {
    for (double L : {0.0, 0.5, 3.0}) {
      EXPECT_EQ(StepContraction(RkScheme::kEuler, h, L), h * L);
      const double q = h * L;
      const double polynomial = q * (1 + q / 2 + q * q / 6 + q * q * q / 24);
      EXPECT_NEAR(StepContraction(RkScheme::kRk4, h, L), polynomial, 1e-14 * (1 + polynomial));
    }
  }
  double previous = -1.0;
  for (double q = 0.0; q <= 3.0; q += 0.05) {
    const double value = StepContraction(RkScheme::kRk4, 0.5, 2.0 * q);
    EXPECT_GT(value, previous);
    EXPECT_GE(value, StepContraction(RkScheme::kEuler, 0.5, 2.0 * q));
    previous = value;
  }
  EXPECT_THROW(StepContraction(RkScheme::kRk4, 0.0, 1.0), InputError);
  EXPECT_THROW(StepContraction(RkScheme::kEuler, 0.5, -1.0), InputError);
}

std::unique_ptr<VectorField> MakeBoundTestField(const std::string& type) {
  std::unique_ptr<VectorField> field;
  if (type == "rff") field = std::make_unique<RffField>(2, 30, 6.0, 5);
  if (type == "igk") {
    field = std::make_unique<IgkField>(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 4,
                                       20.0, 0.0);
  }
  if (type == "mlp") field = std::make_unique<MlpField>(std::vector<int>{2, 6, 6, 2}, 9);
  if (type != "mlp") SetRandomWeights(field.get(), 1.0, 21);
  return field;
}

double MaxSpectralNormOfDV(const VectorField& field, double half_width, int n) {
  auto workspace = field.NewWorkspace();
  double max_norm = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const double s[2] = {-half_width + 2 * half_width * i / (n - 1),
                           -half_width + 2 * half_width * j / (n - 1)};
      double v[2];
      Eigen::Matrix2d DV;
      field.Evaluate(s, v, DV.data(), nullptr, *workspace);
      max_norm = std::max(max_norm, Eigen::JacobiSVD<Eigen::Matrix2d>(DV).singularValues()(0));
    }
  }
  return max_norm;
}

class LipschitzBoundTest : public ::testing::TestWithParam<std::string> {};

TEST_P(LipschitzBoundTest, TheBoundBoundsDVOnAGrid) {
  const auto field = MakeBoundTestField(GetParam());
  const std::optional<double> bound = field->LipschitzBound();
  ASSERT_TRUE(bound.has_value());
  // sup |DV| >= the Lipschitz constant's lower estimate on a fine grid.
  const double observed = MaxSpectralNormOfDV(*field, 2.0, 201);
  EXPECT_GT(observed, 0.0);
  EXPECT_GE(*bound, observed) << GetParam();
}

INSTANTIATE_TEST_SUITE_P(Fields, LipschitzBoundTest, ::testing::Values("rff", "igk", "mlp"));

TEST(LipschitzBoundTest, TheIgkBoundIsTightForOneKernel) {
  // One kernel: |DV| = |w| 2 l r exp(-l r^2), whose maximum sqrt(2 l / e) |w|
  // is attained on the circle r = 1/sqrt(2 l) = 0.158; a 401^2 grid over
  // [-0.5, 0.5]^2 (spacing 0.0025) comes within 0.1 % of it.
  Eigen::MatrixXd centre(1, 2);
  centre << 0.0, 0.0;
  IgkField field(centre, 20.0);
  field.SetParameters(Eigen::Vector2d(0.6, -0.8));
  const double bound = *field.LipschitzBound();
  EXPECT_NEAR(bound, std::sqrt(40.0 / std::exp(1.0)), 1e-14);
  const double observed = MaxSpectralNormOfDV(field, 0.5, 401);
  // The grid may hit the maximum: allow rounding (a few ulps of exp and the
  // products) above the bound.
  EXPECT_LE(observed, bound * (1 + 1e-12));
  EXPECT_GT(observed, 0.999 * bound);
}

TEST(CertificateTest, CvodesModelsHoldTheBoundByConstruction) {
  const Model model = MakeRffModel(0.05, "cvodes", 4, 2.0);
  const Certificate c = CertifyModel(model, kDataLower, kDataUpper, [] {
    CertificateOptions options = SmallGrid(3);
    options.dt = 0.1;  // cvodes queries are slow; this is about the bound
    return options;
  }());
  EXPECT_TRUE(c.bound_holds);
  EXPECT_FALSE(c.step_bound.has_value());
  EXPECT_NE(c.explanation.find("exact flow of a globally Lipschitz field"), std::string::npos);
  EXPECT_EQ(c.verdict, Verdict::kCertified) << c.explanation;
}

TEST(CertificateTest, TheContinuationRolloutAgreesWithRk4OnF) {
  // A small smooth model (RFF weights in [-0.1, 0.1], step bound < 1) with a
  // non-identity learnable A, so that exp(-A t) mixes the coordinates.
  Model model = MakeRffModel(0.1, "rk4", 4, 2.0);
  Eigen::Matrix2d L;
  L << 1.2, 0.0, 0.5, 0.7;
  model.latent = LatentDynamics(L, 0.1);
  CertificateOptions continuation;
  continuation.rollout = RolloutMethod::kContinuation;
  continuation.early_stop_fraction = 0.0;  // both run to the end
  // 1.5 time units: time_constants / lambda_min(A).
  const double lambda_min =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(model.latent.A()).eigenvalues().minCoeff();
  continuation.time_constants = 1.5 * lambda_min;
  CertificateOptions rk4 = continuation;
  rk4.rollout = RolloutMethod::kRk4;
  rk4.dt = 1e-3;
  LearnedSystem system(CopyModel(model));
  for (const Eigen::Vector2d& x0 : {Eigen::Vector2d(-1.2, 1.0), Eigen::Vector2d(1.4, -1.3),
                                    Eigen::Vector2d(0.0, 1.5)}) {
    const RolloutResult a = CertificateRollout(model, x0, continuation);
    const RolloutResult b = CertificateRollout(model, x0, rk4);
    EXPECT_EQ(a.status, RolloutStatus::kNotReached);  // 1.5 time units are too short
    EXPECT_EQ(b.status, RolloutStatus::kNotReached);
    EXPECT_DOUBLE_EQ(a.time, 1.5);
    EXPECT_NEAR(b.time, 1.5, 1e-12);
    // The continuation end is exact to the Newton tolerance (1e-11 in z,
    // ~1e-11 / sigma_min(J) in x, sigma_min ~ 1 for this small field); RK4
    // on f with dt = 1e-3 has global error ~ T dt^4 sup|d^4 x / dt^4| / 180,
    // about 1e-12 here. 1e-8 leaves room for both while being 1e-8 of the
    // distance travelled (> 0.5, checked), so a wrong branch or a wrong
    // exp(-A t) fails it.
    EXPECT_LT((a.x - b.x).norm(), 1e-8) << a.x.transpose() << " vs " << b.x.transpose();
    EXPECT_GT((a.x - x0).norm(), 0.5);
    // In latent coordinates the end is z* + exp(-A t) (d(x0) - z*).
    double z0[2], z1[2];
    system.Map(x0.data(), z0);
    system.Map(a.x.data(), z1);
    const Eigen::Vector2d e0 = Eigen::Map<const Eigen::Vector2d>(z0) - system.LatentGoal();
    const Eigen::Vector2d expected = system.LatentGoal() + model.latent.Propagator(1.5) * e0;
    EXPECT_LT((Eigen::Map<const Eigen::Vector2d>(z1) - expected).cwiseAbs().maxCoeff(), 2e-11);
    // Geometric time steps: far fewer d(x) queries than RK4's 4 per step.
    EXPECT_LT(a.evaluations, b.evaluations / 20);
  }
}

TEST(CertificateTest, BothRolloutMethodsAgreeOnTheVerdicts) {
  std::vector<double> fold_dets;
  for (const RolloutMethod method : {RolloutMethod::kContinuation, RolloutMethod::kRk4}) {
    CertificateOptions options = SmallGrid(9);
    options.rollout = method;
    const Certificate fold = CertifyModel(MakeRffModel(3.0, "euler", 1, 1.0), options);
    EXPECT_EQ(fold.verdict, Verdict::kViolated) << ToString(method);
    EXPECT_EQ(fold.rollout, method);
    EXPECT_LT(fold.fraction_reaching_goal, 1.0) << ToString(method);
    const Certificate small = CertifyModel(MakeRffModel(1e-3, "rk4", 4, 2.0), options);
    EXPECT_EQ(small.verdict, Verdict::kCertified) << ToString(method) << ": " << small.explanation;
    fold_dets.push_back(fold.min_det_J);
  }
  // The determinant check does not depend on the rollout method.
  EXPECT_EQ(fold_dets[0], fold_dets[1]);
  // "auto" is continuation for explicit schemes.
  EXPECT_EQ(CertifyModel(MakeRffModel(0.0, "rk4", 4, 2.0), SmallGrid(3)).rollout,
            RolloutMethod::kContinuation);
}

double ConditionRatio(const double* J) {
  const Eigen::Vector2d sigma =
      Eigen::JacobiSVD<Eigen::Matrix2d>(Eigen::Map<const Eigen::Matrix2d>(J)).singularValues();
  return sigma[1] / sigma[0];
}

TEST(CertificateTest, AContinuationRolloutIntoAFoldIsStuckThere) {
  // The one-step Euler fold model: rollouts run into det J = 0. Where the
  // continuation stops before the end of the rollout, the end point must be at a fold:
  // sigma_min(J) / sigma_max(J) below 1e-3 there, while on the grid it is
  // mostly of order 1 (checked: max > 0.1, so the test discriminates).
  const Model model = MakeRffModel(3.0, "euler", 1, 1.0);
  CertificateOptions options = SmallGrid(9);
  options.rollout = RolloutMethod::kContinuation;
  LearnedSystem system(CopyModel(model));
  int stuck = 0;
  std::vector<Eigen::Vector2d> stuck_ends;
  double max_ratio = 0.0;
  for (int i = 0; i < 9; ++i) {
    for (int j = 0; j < 9; ++j) {
      const Eigen::Vector2d x0(-1.5 + 3.0 * i / 8, -1.5 + 3.0 * j / 8);
      double z[2], J[4];
      system.Map(x0.data(), z, J);
      max_ratio = std::max(max_ratio, ConditionRatio(J));
      const RolloutResult r = CertificateRollout(model, x0, options);
      if (r.status != RolloutStatus::kStuck) continue;
      ++stuck;
      stuck_ends.push_back(r.x);
      EXPECT_LT(r.time, options.time_constants);  // A = I
      system.Map(r.x.data(), z, J);
      EXPECT_LT(ConditionRatio(J), 1e-3) << r.x.transpose();
    }
  }
  EXPECT_GT(stuck, 0);
  EXPECT_GT(max_ratio, 0.1);
  const Certificate c = CertifyModel(model, options);
  EXPECT_EQ(c.stuck_rollouts, stuck);
  // Barrier refinement puts the barrier at these ends: each stuck end is
  // one of the certificate's failed rollout ends, bit for bit.
  ASSERT_EQ(c.failed_rollout_ends.rows(), 2);
  EXPECT_GE(c.failed_rollout_ends.cols(), stuck);
  EXPECT_LE(c.failed_rollout_ends.cols(), c.grid_points - std::lround(c.fraction_reaching_goal * c.grid_points));
  for (const Eigen::Vector2d& end : stuck_ends) {
    bool found = false;
    for (Eigen::Index k = 0; k < c.failed_rollout_ends.cols(); ++k) {
      found = found || c.failed_rollout_ends.col(k) == end;
    }
    EXPECT_TRUE(found) << end.transpose();
  }
}

TEST(SmallestCertifiedStepsTest, ReturnsTheFirstCertifyingStepCount) {
  RffField field(2, 30, 6.0, 5);
  SetRandomWeights(&field, 1.0, 21);
  const double L = *field.LipschitzBound();
  ASSERT_GT(L * 2.0, 10.0);  // so that K = 1 does not certify and the bisection works
  for (const RkScheme scheme : {RkScheme::kEuler, RkScheme::kRk4}) {
    const std::optional<int> K = SmallestCertifiedSteps(field, scheme, 2.0, 100000);
    ASSERT_TRUE(K.has_value()) << ToString(scheme);
    EXPECT_GT(*K, 1);
    EXPECT_LT(StepContraction(scheme, 2.0 / *K, L), 1.0) << ToString(scheme);
    EXPECT_GE(StepContraction(scheme, 2.0 / (*K - 1), L), 1.0) << ToString(scheme);
    EXPECT_EQ(SmallestCertifiedSteps(field, scheme, 2.0, *K), K);
    EXPECT_FALSE(SmallestCertifiedSteps(field, scheme, 2.0, *K - 1).has_value());
  }
  // Euler: h L < 1 iff K > T L.
  EXPECT_EQ(*SmallestCertifiedSteps(field, RkScheme::kEuler, 2.0, 100000),
            static_cast<int>(std::floor(2.0 * L)) + 1);
  // The zero field certifies with one step.
  RffField zero(2, 30, 6.0, 5);
  zero.SetParameters(Eigen::VectorXd::Zero(zero.NumParameters()));
  EXPECT_EQ(SmallestCertifiedSteps(zero, RkScheme::kRk4, 2.0, 10), 1);
}

TEST(SmallestCertifiedStepsTest, EmptyWithoutABoundAndThrowsOnBadInput) {
  const testing::TanhTestField tanh_field(2, 4, 7);
  EXPECT_FALSE(tanh_field.LipschitzBound().has_value());
  EXPECT_FALSE(SmallestCertifiedSteps(tanh_field, RkScheme::kRk4, 2.0, 100).has_value());
  RffField field(2, 30, 6.0, 5);
  EXPECT_THROW(SmallestCertifiedSteps(field, RkScheme::kRk4, 0.0, 100), InputError);
  EXPECT_THROW(SmallestCertifiedSteps(field, RkScheme::kRk4, -1.0, 100), InputError);
  EXPECT_THROW(SmallestCertifiedSteps(field, RkScheme::kRk4, std::nan(""), 100), InputError);
  EXPECT_THROW(SmallestCertifiedSteps(field, RkScheme::kRk4, 2.0, 0), InputError);
}

TEST(CertificateTest, BadOptionsAndBoxesThrow) {
  const Model model = MakeRffModel(0.0, "rk4", 4, 2.0);
  CertificateOptions options;
  options.resolution = 1;
  EXPECT_THROW(CertifyModel(model, kDataLower, kDataUpper, options), InputError);
  EXPECT_THROW(FromString<RolloutMethod>("euler"), InputError);
  EXPECT_THROW(CertificateRollout(model, Eigen::VectorXd::Zero(3), SmallGrid(3)), InputError);
  EXPECT_THROW(CertifyModel(model, kDataUpper, kDataLower, SmallGrid(3)), InputError);
  EXPECT_THROW(CertifyModel(model, Eigen::VectorXd::Zero(3), kDataUpper, SmallGrid(3)),
               InputError);
}

TEST(CertifyCommandTest, PrintsTheVerdictFirstAndFailsWhenViolated) {
  const std::string model_path = ::testing::TempDir() + "certify_fold.json";
  const std::string json_path = ::testing::TempDir() + "certify_fold_certificate.json";
  std::ofstream(model_path) << MakeRffModel(3.0, "euler", 1, 1.0).ToJson().dump(1);

  const CliResult failing = RunCli("certify " + model_path + " --resolution 9");
  EXPECT_NE(failing.exit_code, 0);
  EXPECT_EQ(failing.out.rfind("violated at (", 0), 0u) << failing.out;

  std::filesystem::remove(json_path);
  const CliResult allowed =
      RunCli("certify " + model_path + " --resolution 9 --allow-unstable --json " + json_path);
  EXPECT_EQ(allowed.exit_code, 0) << allowed.out << allowed.err;
  std::ifstream json_file(json_path);
  ASSERT_TRUE(json_file.good());
  const nlohmann::json json = nlohmann::json::parse(json_file);
  EXPECT_EQ(json["verdict"], "violated");
  EXPECT_EQ(json["grid_points"], 81);
  EXPECT_LE(json["min_det_J"].get<double>(), 0.0);

  std::ofstream(model_path) << MakeRffModel(1e-3, "rk4", 4, 2.0).ToJson().dump(1);
  const CliResult passing = RunCli("certify " + model_path + " --resolution 5");
  EXPECT_EQ(passing.exit_code, 0) << passing.out << passing.err;
  EXPECT_EQ(passing.out.rfind("certified\n", 0), 0u) << passing.out;
  std::filesystem::remove(model_path);
  std::filesystem::remove(json_path);
}

}  // namespace
}  // namespace diffeoflow
