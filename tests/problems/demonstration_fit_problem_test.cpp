#include "problems/losses/demonstration_fit_problem.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "integrators/cvodes_flow.hpp"
#include "integrators/base/errors.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/fit_problem_fixtures.hpp"
#include "tests/support/tanh_test_field.hpp"

namespace diffeoflow {
namespace {

using testing::ActiveCollocation;
using testing::AdjointTestFlow;
using testing::AdjointTestLatent;
using testing::CentralDifferenceJacobian;
using testing::CollocationField;
using testing::CollocationTestField;
using testing::DerivativesNear;
using testing::SmallDemonstrations;
using testing::TanhTestField;

struct Case {
  Loss loss;
  bool learn_a;
  double trajectory_weight = 0.0;  // R3 added to the velocity or latent loss
  double goal_weight = 0.0;        // R3's last sample per demonstration
};

class DemonstrationFitProblemTest : public ::testing::TestWithParam<Case> {};

TEST_P(DemonstrationFitProblemTest, BlockJacobiansMatchCentralDifferences) {
  const int d = 2;
  const DemonstrationSet demos = SmallDemonstrations(d);
  TanhTestField field(d, 3, 9, 0.4);
  ExplicitRkFlow::Options flow_options;
  flow_options.steps = 3;
  flow_options.horizon = 1.0;
  const ExplicitRkFlow flow(flow_options);
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(d, d);
  L(1, 0) = 0.2;
  const LatentDynamics latent = GetParam().learn_a ? LatentDynamics(L, 0.1) : LatentDynamics(d);
  DemonstrationFitOptions options;
  options.loss = GetParam().loss;
  options.trajectory_weight = GetParam().trajectory_weight;
  options.goal_weight = GetParam().goal_weight;
  options.points_per_block = 7;
  options.tikhonov = 0.3;
  const DemonstrationFitProblem problem(demos, field, flow, latent, options);
  const bool has_trajectory = GetParam().loss == Loss::kTrajectory || GetParam().trajectory_weight > 0;
  ASSERT_EQ(problem.NumParameters(), field.NumParameters() + latent.NumParameters());
  ASSERT_EQ(problem.NumResiduals(),
            d * demos.NumPoints() * (GetParam().trajectory_weight > 0 ? 2 : 1) +
                field.NumParameters());

  const Eigen::VectorXd theta = problem.InitialParameters();
  const int P = problem.NumParameters();
  for (int block = 0; block < problem.NumBlocks(); ++block) {
    const int rows = problem.BlockSize(block);
    Eigen::VectorXd r(rows);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J(rows, P);
    ASSERT_TRUE(problem.EvaluateBlock(block, theta.data(), r.data(), J.data()));
    auto residual = [&](const Eigen::VectorXd& p) {
      Eigen::VectorXd value(rows);
      EXPECT_TRUE(problem.EvaluateBlock(block, p.data(), value.data(), nullptr));
      return value;
    };
    // h = 1e-6: truncation ~h^2 = 1e-12, rounding ~eps |r| / h ~ 1e-10; the
    // trajectory residuals carry the Newton inverse's 1e-12 error / h too,
    // ~1e-6 -> tol 1e-5 for it, 1e-7 otherwise.
    const double tol = has_trajectory ? 1e-5 : 1e-7;
    EXPECT_TRUE(DerivativesNear(J, CentralDifferenceJacobian(residual, theta, 1e-6), tol))
        << problem.BlockName(block);
  }

  // The default gradient is J^T r summed over blocks.
  double cost = 0.0, cost_again = 0.0;
  Eigen::VectorXd gradient(P);
  ASSERT_TRUE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
  ASSERT_TRUE(problem.Cost(theta.data(), &cost_again));
  EXPECT_DOUBLE_EQ(cost, cost_again);
  auto cost_of = [&](const Eigen::VectorXd& p) {
    double c = 0.0;
    EXPECT_TRUE(problem.Cost(p.data(), &c));
    return Eigen::VectorXd::Constant(1, c);
  };
  EXPECT_TRUE(DerivativesNear(gradient.transpose(), CentralDifferenceJacobian(cost_of, theta, 1e-6),
                              has_trajectory ? 1e-5 : 1e-7));
}

INSTANTIATE_TEST_SUITE_P(Losses, DemonstrationFitProblemTest,
                         ::testing::Values(Case{Loss::kVelocity, false}, Case{Loss::kVelocity, true},
                                           Case{Loss::kLatent, false}, Case{Loss::kLatent, true},
                                           Case{Loss::kTrajectory, false},
                                           Case{Loss::kTrajectory, true},
                                           Case{Loss::kTrajectory, true, 0.0, 3.0},
                                           Case{Loss::kVelocity, true, 0.7},
                                           Case{Loss::kVelocity, true, 0.7, 5.0},
                                           Case{Loss::kLatent, false, 2.0}));

// R3 through CVODES is the same problem with the true flow: as rtol shrinks
// its residuals and Jacobians (learnable A included) approach those through
// RK4 with many steps (K = 400: global error ~h^4 ~ 4e-11), and the gap
// falls with rtol.
TEST(DemonstrationFitProblemTest, TrajectoryLossThroughCvodesConvergesToRk4AsRtolShrinks) {
  const int d = 2;
  const DemonstrationSet demos = SmallDemonstrations(d);
  TanhTestField field(d, 3, 9, 0.4);
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(d, d);
  L(1, 0) = 0.2;
  const LatentDynamics latent(L, 0.1);
  DemonstrationFitOptions options;
  options.loss = Loss::kTrajectory;
  ExplicitRkFlow::Options rk_options;
  rk_options.steps = 400;
  rk_options.horizon = 1.0;
  const ExplicitRkFlow rk4(rk_options);
  const DemonstrationFitProblem reference(demos, field, rk4, latent, options);
  const Eigen::VectorXd theta = reference.InitialParameters();
  const int P = reference.NumParameters();
  auto evaluate = [&](const DemonstrationFitProblem& problem, int block, Eigen::VectorXd* r,
                      Eigen::MatrixXd* J) {
    const int rows = problem.BlockSize(block);
    r->resize(rows);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J_row(rows, P);
    ASSERT_TRUE(problem.EvaluateBlock(block, theta.data(), r->data(), J_row.data()));
    *J = J_row;
  };
  std::vector<double> gaps;
  for (double rtol : {1e-4, 1e-7, 1e-10}) {
    CvodesFlowOptions cvodes_options;
    cvodes_options.horizon = 1.0;
    cvodes_options.rtol = rtol;
    cvodes_options.atol = 1e-2 * rtol;
    const CvodesFlow cvodes(cvodes_options);
    const DemonstrationFitProblem problem(demos, field, cvodes, latent, options);
    double gap = 0.0;
    for (int block = 0; block < static_cast<int>(demos.demos.size()); ++block) {
      Eigen::VectorXd r, r_ref;
      Eigen::MatrixXd J, J_ref;
      evaluate(problem, block, &r, &J);
      evaluate(reference, block, &r_ref, &J_ref);
      gap = std::max({gap, (r - r_ref).lpNorm<Eigen::Infinity>(),
                      (J - J_ref).lpNorm<Eigen::Infinity>()});
    }
    gaps.push_back(gap);
  }
  EXPECT_GT(gaps[0], 10.0 * gaps[2]) << gaps[0] << " " << gaps[1] << " " << gaps[2];
  EXPECT_GE(gaps[0], gaps[1]);
  EXPECT_LE(gaps[2], 1e-7);
}

TEST(DemonstrationFitProblemTest, LatentResidualIsZeroForTheExactLinearSystem) {
  // With a zero field d is the identity and R2 = xdot + (x - x*): zero for
  // exact velocities of xdot = -(x - x*).
  const int d = 2;
  DemonstrationSet demos = SmallDemonstrations(d);
  for (auto& demo : demos.demos) demo.x_dot = -(demo.x.colwise() - demos.goal);
  TanhTestField field(d, 3, 1);
  field.SetParameters(Eigen::VectorXd::Zero(field.NumParameters()));
  const ExplicitRkFlow flow(ExplicitRkFlow::Options{});
  DemonstrationFitOptions options;
  options.loss = Loss::kLatent;
  const DemonstrationFitProblem problem(demos, field, flow, LatentDynamics(d), options);
  double cost = 1.0;
  ASSERT_TRUE(problem.Cost(problem.InitialParameters().data(), &cost));
  EXPECT_LE(cost, 1e-28);
}

// goal_weight scales each trajectory block's last sample by sqrt(1 + w)
// and leaves the other samples alone.
TEST(DemonstrationFitProblemTest, GoalWeightScalesTheLastSampleOfEachDemonstration) {
  const int d = 2;
  const DemonstrationSet demos = SmallDemonstrations(d);
  const TanhTestField field(d, 3, 9, 0.4);
  const ExplicitRkFlow flow(ExplicitRkFlow::Options{});
  DemonstrationFitOptions options;
  options.loss = Loss::kTrajectory;
  const DemonstrationFitProblem plain(demos, field, flow, LatentDynamics(d), options);
  options.goal_weight = 8.0;
  const DemonstrationFitProblem weighted(demos, field, flow, LatentDynamics(d), options);
  const Eigen::VectorXd theta = plain.InitialParameters();
  int trajectory_blocks = 0;
  for (int block = 0; block < plain.NumBlocks(); ++block) {
    if (plain.BlockName(block).rfind("trajectory", 0) != 0) continue;
    ++trajectory_blocks;
    const int rows = plain.BlockSize(block);
    Eigen::VectorXd r(rows), r_weighted(rows);
    ASSERT_TRUE(plain.EvaluateBlock(block, theta.data(), r.data(), nullptr));
    ASSERT_TRUE(weighted.EvaluateBlock(block, theta.data(), r_weighted.data(), nullptr));
    ASSERT_GT(r.tail(d).norm(), 0.0);
    EXPECT_EQ(r_weighted.head(rows - d), r.head(rows - d));
    EXPECT_LE((r_weighted.tail(d) - 3.0 * r.tail(d)).norm(), 1e-14 * r.tail(d).norm());
  }
  EXPECT_EQ(trajectory_blocks, static_cast<int>(demos.demos.size()));
}

TEST(DemonstrationFitProblemTest, RejectsBadOptions) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const TanhTestField field2(2, 3, 1), field3(3, 3, 1);
  const ExplicitRkFlow flow(ExplicitRkFlow::Options{});
  DemonstrationFitOptions options;
  EXPECT_THROW(DemonstrationFitProblem(demos, field3, flow, LatentDynamics(3), options), InputError);
  options.tikhonov = -1.0;
  EXPECT_THROW(DemonstrationFitProblem(demos, field2, flow, LatentDynamics(2), options), InputError);
  options.tikhonov = 0.0;
  options.trajectory_weight = -1.0;
  EXPECT_THROW(DemonstrationFitProblem(demos, field2, flow, LatentDynamics(2), options), InputError);
  options.goal_weight = -1.0;
  EXPECT_THROW(DemonstrationFitProblem(demos, field2, flow, LatentDynamics(2), options), InputError);
  options.goal_weight = 0.0;
  options.trajectory_weight = 1.0;
  options.loss = Loss::kTrajectory;  // R3 twice
  EXPECT_THROW(DemonstrationFitProblem(demos, field2, flow, LatentDynamics(2), options), InputError);
  EXPECT_THROW(FromString<Loss>("speed"), InputError);
  EXPECT_EQ(FromString<Loss>("trajectory"), Loss::kTrajectory);
}

// ---------------------------------------------------------------------------
// The velocity loss's adjoint gradient (CostAndGradient override) against the
// default J^T r path and against central differences of the cost.

struct AdjointCase {
  bool mlp;  // MlpField [2, 8, 8, 2] instead of TanhTestField
  bool learn_a;
  double tikhonov;
};

std::unique_ptr<VectorField> AdjointTestField(bool mlp) {
  if (mlp) return std::make_unique<MlpField>(std::vector<int>{2, 8, 8, 2}, 5);
  return std::make_unique<TanhTestField>(2, 4, 9, 0.4);
}

// max |a - b| relative to max |b| (b is never zero here).
double RelativeError(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).lpNorm<Eigen::Infinity>() / b.lpNorm<Eigen::Infinity>();
}

// The adjoint override against the default J^T r on one block subset (all
// blocks when empty): the two paths only reorder sums, so cost agrees to
// cost_tolerance relative and the gradient to 1e-10 relative.
void ExpectAdjointMatchesDefault(const DemonstrationFitProblem& problem, const Eigen::VectorXd& theta,
                                 const std::vector<int>& blocks, double cost_tolerance,
                                 double* cost, Eigen::VectorXd* gradient) {
  const int P = problem.NumParameters();
  double cost_default = 0.0;
  Eigen::VectorXd gradient_default(P);
  gradient->resize(P);
  ASSERT_TRUE(problem.CostAndGradient(blocks, theta.data(), cost, gradient->data()));
  ASSERT_TRUE(problem.FitProblem::CostAndGradient(blocks, theta.data(), &cost_default,
                                                  gradient_default.data()));
  EXPECT_NEAR(*cost, cost_default, cost_tolerance * cost_default);
  EXPECT_LE(RelativeError(*gradient, gradient_default), 1e-10);
}

class VelocityAdjointTest : public ::testing::TestWithParam<AdjointCase> {};

TEST_P(VelocityAdjointTest, MatchesDefaultGradientAndCentralDifferences) {
  const int d = 2;
  const DemonstrationSet demos = SmallDemonstrations(d);
  const std::unique_ptr<VectorField> field = AdjointTestField(GetParam().mlp);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  options.points_per_block = 5;  // 19 points: blocks of 5, 5, 5, 4
  options.tikhonov = GetParam().tikhonov;
  const DemonstrationFitProblem problem(demos, *field, flow, AdjointTestLatent(GetParam().learn_a),
                                        options);
  const int P = problem.NumParameters();
  ASSERT_EQ(problem.NumBlocks(), 4 + (GetParam().tikhonov > 0.0 ? 1 : 0));
  // Move off the initial point so that every parameter matters.
  Eigen::VectorXd theta = problem.InitialParameters();
  for (int p = 0; p < P; ++p) theta[p] += 0.05 * std::sin(1.0 + 3.0 * p);

  std::vector<std::vector<int>> subsets = {{}, {2}, {3, 0}};
  if (GetParam().tikhonov > 0.0) subsets.push_back({4, 1});  // a minibatch with the Tikhonov block
  for (const std::vector<int>& blocks : subsets) {
    SCOPED_TRACE(::testing::Message() << blocks.size() << " blocks (0: all)");
    double cost = 0.0;
    Eigen::VectorXd gradient;
    ExpectAdjointMatchesDefault(problem, theta, blocks, 1e-13, &cost, &gradient);

    // The cost of the same blocks, from the residuals alone.
    auto cost_of = [&](const Eigen::VectorXd& p) {
      std::vector<int> chosen = blocks;
      if (chosen.empty()) {
        for (int b = 0; b < problem.NumBlocks(); ++b) chosen.push_back(b);
      }
      double c = 0.0;
      for (int b : chosen) {
        Eigen::VectorXd r(problem.BlockSize(b));
        EXPECT_TRUE(problem.EvaluateBlock(b, p.data(), r.data(), nullptr));
        c += 0.5 * r.squaredNorm();
      }
      return Eigen::VectorXd::Constant(1, c);
    };
    EXPECT_NEAR(cost, cost_of(theta)[0], 1e-13 * cost);
    // h = 1e-6: truncation ~h^2 |C'''| ~ 1e-12, rounding ~eps |C| / h ~ 1e-10
    // (C = O(1)); tol 1e-7 relative to max(1, |grad|). With ELU the MLP's C is
    // only piecewise C^2 in theta; these fixed parameters put no kink within
    // 1e-6 (if one were hit, the check would fail, not pass silently).
    EXPECT_TRUE(DerivativesNear(gradient.transpose(),
                                CentralDifferenceJacobian(cost_of, theta, 1e-6), 1e-7));
  }
}

INSTANTIATE_TEST_SUITE_P(FieldsAndA, VelocityAdjointTest,
                         ::testing::Values(AdjointCase{false, false, 0.0},
                                           AdjointCase{false, true, 0.0},
                                           AdjointCase{false, true, 0.3},
                                           AdjointCase{true, false, 0.0},
                                           AdjointCase{true, true, 0.0},
                                           AdjointCase{true, false, 0.3},
                                           AdjointCase{true, true, 0.3}),
                         [](const ::testing::TestParamInfo<AdjointCase>& info) {
                           return std::string(info.param.mlp ? "Mlp" : "Tanh") +
                                  (info.param.learn_a ? "_LearnableA" : "_FixedA") +
                                  (info.param.tikhonov > 0.0 ? "_Tikhonov" : "");
                         });

// ---------------------------------------------------------------------------
// Off-data regularisation: the smoothness and barrier blocks.

class CollocationBlockTest : public ::testing::TestWithParam<CollocationField> {};

TEST_P(CollocationBlockTest, JacobiansAndAdjointGradientMatchCentralDifferences) {
  const int d = 2;
  const DemonstrationSet demos = SmallDemonstrations(d);
  const std::unique_ptr<VectorField> field = CollocationTestField(GetParam());
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  options.points_per_block = 5;  // 9 collocation points: blocks of 5 and 4
  options.tikhonov = 0.3;
  options.collocation = ActiveCollocation();
  const DemonstrationFitProblem problem(demos, *field, flow, LatentDynamics(d), options);
  // 4 data blocks, quadratic, 2 smoothness blocks unless the field is
  // linear (then in the quadratic block), 2 barrier blocks.
  const bool linear = GetParam() == CollocationField::kRff;
  ASSERT_EQ(problem.NumBlocks(), 4 + 1 + (linear ? 0 : 2) + 2);
  const int P = problem.NumParameters();
  Eigen::VectorXd theta = problem.InitialParameters();
  for (int p = 0; p < P; ++p) theta[p] += 0.05 * std::sin(1.0 + 3.0 * p);

  for (int block = 0; block < problem.NumBlocks(); ++block) {
    const int rows = problem.BlockSize(block);
    Eigen::VectorXd r(rows);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J(rows, P);
    ASSERT_TRUE(problem.EvaluateBlock(block, theta.data(), r.data(), J.data()));
    if (problem.BlockName(block).rfind("barrier", 0) == 0) {
      EXPECT_TRUE((r.array() > 0.0).all()) << "every barrier should be active here";
    }
    auto residual = [&](const Eigen::VectorXd& p) {
      Eigen::VectorXd value(rows);
      EXPECT_TRUE(problem.EvaluateBlock(block, p.data(), value.data(), nullptr));
      return value;
    };
    // h = 1e-6: truncation ~h^2 = 1e-12, rounding ~eps |r| / h ~ 1e-10.
    EXPECT_TRUE(DerivativesNear(J, CentralDifferenceJacobian(residual, theta, 1e-6), 1e-7))
        << problem.BlockName(block);
  }

  // The adjoint path (smoothness by AccumulateParameterGradient, barrier by
  // J_bar in the flow adjoint) against J^T r, on all blocks and on subsets.
  const std::vector<std::vector<int>> subsets = {
      {}, {problem.NumBlocks() - 1}, {problem.NumBlocks() - 2, 0, 4}, {4}, {5, 1}};
  for (const std::vector<int>& blocks : subsets) {
    double cost = 0.0;
    Eigen::VectorXd gradient;
    ExpectAdjointMatchesDefault(problem, theta, blocks, 1e-12, &cost, &gradient);
  }
}

INSTANTIATE_TEST_SUITE_P(Fields, CollocationBlockTest,
                         ::testing::Values(CollocationField::kTanh, CollocationField::kMlp,
                                           CollocationField::kRff),
                         [](const ::testing::TestParamInfo<CollocationField>& info) {
                           switch (info.param) {
                             case CollocationField::kTanh: return std::string("Tanh");
                             case CollocationField::kMlp: return std::string("Mlp");
                             case CollocationField::kRff: return std::string("Rff");
                           }
                           return std::string("Unknown");
                         });

// The regularisation cost, summed directly from V and DV at the collocation
// points: tikhonov/2 |theta|^2 + c/2 sum_k (dv |DV|^2 + v |V|^2).
double DirectRegularisationCost(const VectorField& field, const CollocationOptions& collocation,
                                double tikhonov, int num_data_points) {
  const Eigen::MatrixXd points = CollocationPoints(field.Dim(), collocation);
  const double c = static_cast<double>(num_data_points) / points.cols();
  auto workspace = field.NewWorkspace();
  Eigen::VectorXd v(field.Dim());
  Eigen::MatrixXd DV(field.Dim(), field.Dim());
  double cost = 0.5 * tikhonov * field.Parameters().squaredNorm();
  for (int k = 0; k < points.cols(); ++k) {
    field.Evaluate(points.col(k).data(), v.data(), DV.data(), nullptr, *workspace);
    cost += 0.5 * c * (collocation.dv_weight * DV.squaredNorm() + collocation.v_weight * v.squaredNorm());
  }
  return cost;
}

TEST(CollocationBlockTest, QuadraticBlockEqualsTheDirectSumForALinearField) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kRff);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  for (double tikhonov : {0.0, 0.3}) {
    DemonstrationFitOptions options;
    options.tikhonov = tikhonov;
    options.collocation = ActiveCollocation();
    options.collocation.barrier_weight = 0.0;
    options.collocation.points_per_dim = 4;  // 16 points x 5 rows < 24 parameters: semi-definite Q
    const DemonstrationFitProblem problem(demos, *field, flow, LatentDynamics(2), options);
    const int quadratic = problem.NumBlocks() - 1;
    ASSERT_EQ(problem.BlockName(quadratic), "quadratic");
    Eigen::VectorXd r(problem.BlockSize(quadratic));
    ASSERT_TRUE(problem.EvaluateBlock(quadratic, field->Parameters().data(), r.data(), nullptr));
    const double direct =
        DirectRegularisationCost(*field, options.collocation, tikhonov, demos.NumPoints());
    // The factor L (Cholesky, or eigendecomposition when tikhonov = 0) only
    // rounds: 1e-12 relative.
    EXPECT_NEAR(0.5 * r.squaredNorm(), direct, 1e-12 * direct) << "tikhonov " << tikhonov;
  }
}

TEST(CollocationBlockTest, SmoothnessBlocksEqualTheDirectSumForAnMlp) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kMlp);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.collocation = ActiveCollocation();
  options.collocation.barrier_weight = 0.0;
  const DemonstrationFitProblem problem(demos, *field, flow, LatentDynamics(2), options);
  double cost = 0.0;
  for (int block = 0; block < problem.NumBlocks(); ++block) {
    if (problem.BlockName(block).rfind("smoothness", 0) != 0) continue;
    Eigen::VectorXd r(problem.BlockSize(block));
    ASSERT_TRUE(problem.EvaluateBlock(block, field->Parameters().data(), r.data(), nullptr));
    cost += 0.5 * r.squaredNorm();
  }
  const double direct = DirectRegularisationCost(*field, options.collocation, 0.0, demos.NumPoints());
  EXPECT_NEAR(cost, direct, 1e-13 * direct);
}

TEST(CollocationBlockTest, BarrierIsZeroAboveTheFloor) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.collocation = ActiveCollocation();
  options.collocation.dv_weight = options.collocation.v_weight = 0.0;
  options.collocation.det_floor = 1e-3;  // det J ~ 1 for this small field
  const DemonstrationFitProblem problem(demos, *field, flow, LatentDynamics(2), options);
  const int P = problem.NumParameters();
  for (int block = 0; block < problem.NumBlocks(); ++block) {
    if (problem.BlockName(block).rfind("barrier", 0) != 0) continue;
    Eigen::VectorXd r(problem.BlockSize(block));
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J(r.size(), P);
    ASSERT_TRUE(problem.EvaluateBlock(block, field->Parameters().data(), r.data(), J.data()));
    EXPECT_EQ(r.cwiseAbs().maxCoeff(), 0.0);
    EXPECT_EQ(J.cwiseAbs().maxCoeff(), 0.0);
  }
}

TEST(VelocityAdjointTest, GradientIsBitIdenticalForOneAndTwoFlowThreads) {
  // More points than 2 * ExplicitRkFlow::kAdjointChunk, so that two threads
  // really split the adjoint's chunks.
  const int d = 2;
  DemonstrationSet demos = SmallDemonstrations(d);
  for (int copy = 0; copy < 16; ++copy) {
    Demonstration demo = demos.demos[copy % 2];
    demo.x.array() *= 1.0 + 0.03 * copy;
    demos.demos.push_back(demo);
  }
  ASSERT_GT(demos.NumPoints(), 2 * ExplicitRkFlow::kAdjointChunk);
  const MlpField field(std::vector<int>{2, 8, 8, 2}, 5);
  const ExplicitRkFlow flow1 = AdjointTestFlow(1);
  const ExplicitRkFlow flow2 = AdjointTestFlow(2);
  DemonstrationFitOptions options;
  options.tikhonov = 0.1;
  const LatentDynamics latent = AdjointTestLatent(true);
  const DemonstrationFitProblem problem1(demos, field, flow1, latent, options);
  const DemonstrationFitProblem problem2(demos, field, flow2, latent, options);
  const Eigen::VectorXd theta = problem1.InitialParameters();
  const int P = problem1.NumParameters();
  double cost1 = 0.0, cost2 = 0.0;
  Eigen::VectorXd gradient1(P), gradient2(P);
  ASSERT_TRUE(problem1.CostAndGradient({}, theta.data(), &cost1, gradient1.data()));
  ASSERT_TRUE(problem2.CostAndGradient({}, theta.data(), &cost2, gradient2.data()));
  EXPECT_EQ(cost1, cost2);
  for (int p = 0; p < P; ++p) ASSERT_EQ(gradient1[p], gradient2[p]) << "parameter " << p;
  // And it is the gradient, not merely reproducible: the default path agrees.
  Eigen::VectorXd gradient_default(P);
  double cost_default = 0.0;
  ASSERT_TRUE(problem1.FitProblem::CostAndGradient({}, theta.data(), &cost_default,
                                                   gradient_default.data()));
  EXPECT_LE(RelativeError(gradient1, gradient_default), 1e-10);
}

TEST(VelocityAdjointTest, TrajectoryBlocksOfACombinedLossJoinTheAdjointGradient) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const TanhTestField field(2, 3, 9, 0.4);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  options.trajectory_weight = 0.5;
  options.points_per_block = 5;  // 19 points: velocity blocks 0-3, trajectory 4-5
  options.tikhonov = 0.2;
  const DemonstrationFitProblem problem(demos, field, flow, AdjointTestLatent(true), options);
  ASSERT_EQ(problem.NumBlocks(), 7);
  ASSERT_EQ(problem.BlockName(4), "trajectory[4]");
  Eigen::VectorXd theta = problem.InitialParameters();
  for (int p = 0; p < theta.size(); ++p) theta[p] += 0.05 * std::sin(1.0 + 3.0 * p);
  for (const std::vector<int>& blocks : std::vector<std::vector<int>>{{}, {5, 1}, {4}}) {
    double cost = 0.0;
    Eigen::VectorXd gradient;
    ExpectAdjointMatchesDefault(problem, theta, blocks, 1e-13, &cost, &gradient);
  }
}

TEST(VelocityAdjointTest, OtherLossesKeepTheDefaultPath) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const TanhTestField field(2, 3, 9, 0.4);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  DemonstrationFitOptions options;
  options.loss = Loss::kLatent;
  options.tikhonov = 0.2;
  const DemonstrationFitProblem problem(demos, field, flow, AdjointTestLatent(true), options);
  const Eigen::VectorXd theta = problem.InitialParameters();
  const int P = problem.NumParameters();
  double cost = 0.0, cost_default = 0.0;
  Eigen::VectorXd gradient(P), gradient_default(P);
  ASSERT_TRUE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
  ASSERT_TRUE(problem.FitProblem::CostAndGradient({}, theta.data(), &cost_default,
                                                  gradient_default.data()));
  EXPECT_EQ(cost, cost_default);
  EXPECT_TRUE(gradient == gradient_default);
}

// An ExplicitRkFlow behind the Flow interface, with its reverse mode shown
// or hidden, counting the reverse-mode calls: the problem must choose its
// gradient path from the interface, not from the flow's type.
class CountingFlow final : public Flow {
 public:
  CountingFlow(const ExplicitRkFlow& flow, bool show_adjoint)
      : flow_(flow), show_adjoint_(show_adjoint) {}
  double Horizon() const override { return flow_.Horizon(); }
  int NumThreads() const override { return flow_.NumThreads(); }
  void Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                const FlowRequest& request, FlowOutputs* outputs) const override {
    flow_.Evaluate(field, x, request, outputs);
  }
  Eigen::MatrixXd Inverse(const VectorField& field,
                          const Eigen::Ref<const Eigen::MatrixXd>& z) const override {
    return flow_.Inverse(field, z);
  }
  bool HasAdjoint() const override { return show_adjoint_; }
  void Adjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
               const Eigen::Ref<const Eigen::MatrixXd>& z_bar,
               const Eigen::Ref<const Eigen::MatrixXd>& J_bar, Eigen::VectorXd* theta_bar,
               Eigen::MatrixXd* x_bar) const override {
    ++reverse_calls;
    flow_.Adjoint(field, x, z_bar, J_bar, theta_bar, x_bar);
  }
  bool FusedAdjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                    bool jacobian, const PointCotangent& cotangent, Eigen::VectorXd* theta_bar,
                    Eigen::MatrixXd* x_bar) const override {
    ++reverse_calls;
    return flow_.FusedAdjoint(field, x, jacobian, cotangent, theta_bar, x_bar);
  }
  mutable int reverse_calls = 0;

 private:
  ExplicitRkFlow flow_;
  bool show_adjoint_;
};

TEST(VelocityAdjointTest, TheFlowsReverseModeIsUsedWhenItHasOneAndNotOtherwise) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const TanhTestField field(2, 3, 9, 0.4);
  DemonstrationFitOptions options;
  options.tikhonov = 0.2;
  const ExplicitRkFlow rk = AdjointTestFlow(1);
  const CountingFlow with_adjoint(rk, true);
  const CountingFlow without_adjoint(rk, false);
  const DemonstrationFitProblem adjoint_problem(demos, field, with_adjoint, AdjointTestLatent(true),
                                                options);
  const DemonstrationFitProblem default_problem(demos, field, without_adjoint,
                                                AdjointTestLatent(true), options);
  const Eigen::VectorXd theta = adjoint_problem.InitialParameters();
  const int P = adjoint_problem.NumParameters();
  double cost_adjoint = 0.0, cost_forward = 0.0, cost_default = 0.0;
  Eigen::VectorXd gradient_adjoint(P), gradient_forward(P), gradient_default(P);
  ASSERT_TRUE(adjoint_problem.CostAndGradient({}, theta.data(), &cost_adjoint,
                                              gradient_adjoint.data()));
  EXPECT_GE(with_adjoint.reverse_calls, 1);
  ASSERT_TRUE(default_problem.CostAndGradient({}, theta.data(), &cost_forward,
                                              gradient_forward.data()));
  EXPECT_EQ(without_adjoint.reverse_calls, 0);
  // Without a reverse mode the override is exactly the default J^T r.
  ASSERT_TRUE(default_problem.FitProblem::CostAndGradient({}, theta.data(), &cost_default,
                                                          gradient_default.data()));
  EXPECT_EQ(cost_forward, cost_default);
  EXPECT_TRUE(gradient_forward == gradient_default);
  // With one, the same gradient to rounding.
  EXPECT_NEAR(cost_adjoint, cost_default, 1e-13 * cost_default);
  EXPECT_LE(RelativeError(gradient_adjoint, gradient_default), 1e-10);
}

TEST(VelocityAdjointTest, ReturnsFalseOnASingularJacobianOrNonFiniteParameters) {
  // V(s) = W s + b with W = -I and one Euler step of h = 1: d(x) = h b, so
  // J = I + h W = 0 exactly at every point.
  const DemonstrationSet demos = SmallDemonstrations(2);
  MlpField field(std::vector<int>{2, 2}, 1);
  Eigen::VectorXd theta_field = Eigen::VectorXd::Zero(field.NumParameters());
  theta_field[0] = -1.0;  // W(0, 0)
  theta_field[3] = -1.0;  // W(1, 1)
  field.SetParameters(theta_field);
  ExplicitRkFlow::Options flow_options;
  flow_options.scheme = RkScheme::kEuler;
  flow_options.steps = 1;
  flow_options.horizon = 1.0;
  const ExplicitRkFlow flow(flow_options);
  const DemonstrationFitProblem problem(demos, field, flow, LatentDynamics(2),
                                        DemonstrationFitOptions{});
  Eigen::VectorXd theta = problem.InitialParameters();
  const int P = problem.NumParameters();
  double cost = 0.0;
  Eigen::VectorXd gradient(P);
  EXPECT_FALSE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
  EXPECT_FALSE(problem.FitProblem::CostAndGradient({}, theta.data(), &cost, gradient.data()));
  // W = 0 is regular (d is the identity); a NaN parameter is rejected.
  theta.setZero();
  EXPECT_TRUE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
  theta[4] = std::nan("");
  EXPECT_FALSE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
}

}  // namespace
}  // namespace diffeoflow
