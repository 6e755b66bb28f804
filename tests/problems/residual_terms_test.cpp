// Every residual term alone, in a TermSumProblem with the reverse mode on, through the same
// checks (tests/support/term_checks.hpp): block Jacobians against central differences, the
// term's reverse gradient (or its J^T r fallback) against J^T r. The last tests show that
// the checks fail on a wrong Jacobian and on a wrong gradient.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include "integrators/explicit_rk_flow.hpp"
#include "problems/fields/linear_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/losses/barrier_term.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/losses/demonstration_fit_problem.hpp"
#include "problems/losses/latent_term.hpp"
#include "problems/losses/quadratic_term.hpp"
#include "problems/losses/smoothness_term.hpp"
#include "problems/losses/term_sum_problem.hpp"
#include "problems/losses/trajectory_term.hpp"
#include "problems/losses/velocity_term.hpp"
#include "tests/support/fit_problem_fixtures.hpp"
#include "tests/support/term_checks.hpp"

namespace diffeoflow {
namespace {

using testing::ActiveCollocation;
using testing::AdjointTestFlow;
using testing::AdjointTestLatent;
using testing::BlockJacobiansMatch;
using testing::CollocationField;
using testing::CollocationTestField;
using testing::GradientMatchesJtr;
using testing::SmallDemonstrations;
using testing::TermCheckTolerances;

constexpr int kPointsPerBlock = 5;  // 19 data points: blocks of 5, 5, 5, 4; 9 collocation: 5, 4

// Off the initial point, so that every parameter matters.
Eigen::VectorXd Perturbed(const TermSumProblem& problem) {
  Eigen::VectorXd theta = problem.InitialParameters();
  for (int p = 0; p < theta.size(); ++p) theta[p] += 0.05 * std::sin(1.0 + 3.0 * p);
  return theta;
}

// All blocks, each block alone, and the last, first and last again (a repeat counts twice).
std::vector<std::vector<int>> Subsets(const FitProblem& problem) {
  std::vector<std::vector<int>> subsets = {{}};
  const int last = problem.NumBlocks() - 1;
  for (int b = 0; b <= last; ++b) subsets.push_back({b});
  if (last > 0) subsets.push_back({last, 0, last});
  return subsets;
}

void ExpectTermDerivatives(const TermSumProblem& problem, const TermCheckTolerances& tolerances) {
  const Eigen::VectorXd theta = Perturbed(problem);
  EXPECT_TRUE(BlockJacobiansMatch(problem, theta, tolerances));
  EXPECT_TRUE(GradientMatchesJtr(problem, theta, Subsets(problem), tolerances));
}

class VelocityTermTest : public ::testing::TestWithParam<bool> {};  // MLP instead of tanh

TEST_P(VelocityTermTest, DerivativesAndPointCotangentGradient) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field =
      CollocationTestField(GetParam() ? CollocationField::kMlp : CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  auto term = std::make_unique<VelocityTerm>(demos.StackedPositions(),
                                             demos.StackedVelocities(), demos.goal, flow,
                                             kPointsPerBlock);
  ASSERT_NE(term->AsPointCotangentGradient(), nullptr);
  problem.AddTerm(std::move(term));
  ASSERT_EQ(problem.NumBlocks(), 4);
  EXPECT_EQ(problem.BlockName(3), "velocity[3]");
  ExpectTermDerivatives(problem, {});
}

INSTANTIATE_TEST_SUITE_P(Fields, VelocityTermTest, ::testing::Bool());

TEST(LatentTermTest, DerivativesWithLearnedA) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  auto term = std::make_unique<LatentTerm>(demos.StackedPositions(), demos.StackedVelocities(),
                                           demos.goal, flow, kPointsPerBlock);
  ASSERT_EQ(term->AsPointCotangentGradient(), nullptr);
  ASSERT_EQ(term->AsFieldGradient(), nullptr);
  ASSERT_EQ(term->AsThetaGradient(), nullptr);
  problem.AddTerm(std::move(term));
  ExpectTermDerivatives(problem, {});
}

TEST(TrajectoryTermTest, DerivativesWithLearnedAAndGoalWeight) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  problem.AddTerm(std::make_unique<TrajectoryTerm>(demos.demos, demos.goal, flow,
                                                   std::sqrt(0.7), /*goal_weight=*/3.0));
  ASSERT_EQ(problem.NumBlocks(), 2);
  TermCheckTolerances tolerances;
  tolerances.jacobian = 1e-5;  // the Newton inverse's error / h (see term_checks.hpp)
  ExpectTermDerivatives(problem, tolerances);
}

// The latent rate, its bump about as wide as the test demos' latent
// distances from the goal, so that ds/de and d tau matter.
LatentDynamics RateTestLatent() {
  LatentDynamics latent = AdjointTestLatent(true);
  latent.EnableRate(3.0, 0.3);
  return latent;
}

TEST(TrajectoryTermTest, DerivativesWithTheLatentRate) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, RateTestLatent(), flow, /*reverse_mode=*/true);
  problem.AddTerm(std::make_unique<TrajectoryTerm>(demos.demos, demos.goal, flow,
                                                   std::sqrt(0.7), /*goal_weight=*/3.0));
  ASSERT_EQ(problem.NumParameters(), field->NumParameters() + 5);  // L's 3 entries, log c, log rho
  TermCheckTolerances tolerances;
  tolerances.jacobian = 1e-5;  // the Newton inverse's error / h (see term_checks.hpp)
  ExpectTermDerivatives(problem, tolerances);
}

// The adjoint sweep does not cover the rate (latent_rate needs LM): the
// gradient is J^T r through the residual Jacobians.
TEST(VelocityTermTest, DerivativesWithTheLatentRate) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, RateTestLatent(), flow, /*reverse_mode=*/false);
  problem.AddTerm(std::make_unique<VelocityTerm>(demos.StackedPositions(), demos.StackedVelocities(),
                                                 demos.goal, flow, kPointsPerBlock));
  ExpectTermDerivatives(problem, {});
}

TEST(QuadraticTermTest, TikhonovDerivativesAndThetaGradient) {
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kMlp);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  auto term = QuadraticTerm::Tikhonov(field->NumParameters(), 0.3);
  ASSERT_NE(term->AsThetaGradient(), nullptr);
  problem.AddTerm(std::move(term));
  ASSERT_EQ(problem.BlockName(0), "quadratic");
  ExpectTermDerivatives(problem, {});
}

// tikhonov 0.3 (Cholesky) and 0 with 4 x 4 points (16 points x 6 rows < 24 features:
// a semi-definite Gram, so the eigendecomposition).
class QuadraticSmoothnessTest : public ::testing::TestWithParam<double> {};

TEST_P(QuadraticSmoothnessTest, LinearFieldDerivativesAndThetaGradient) {
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kRff);
  const auto& linear = dynamic_cast<const LinearField&>(*field);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  CollocationOptions collocation = ActiveCollocation();
  const double tikhonov = GetParam();
  if (tikhonov == 0.0) collocation.points_per_dim = 4;
  const Eigen::MatrixXd points = CollocationPoints(2, collocation);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  problem.AddTerm(QuadraticTerm::LinearSmoothness(linear, points, collocation,
                                                  19.0 / points.cols(), tikhonov));
  ExpectTermDerivatives(problem, {});
}

INSTANTIATE_TEST_SUITE_P(Tikhonov, QuadraticSmoothnessTest, ::testing::Values(0.3, 0.0));

class SmoothnessTermTest : public ::testing::TestWithParam<CollocationField> {};

TEST_P(SmoothnessTermTest, DerivativesAndFieldGradient) {
  const std::unique_ptr<VectorField> field = CollocationTestField(GetParam());
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  const CollocationOptions collocation = ActiveCollocation();
  const Eigen::MatrixXd points = CollocationPoints(2, collocation);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  auto term = std::make_unique<SmoothnessTerm>(points, collocation, 19.0 / points.cols(),
                                               kPointsPerBlock);
  ASSERT_NE(term->AsFieldGradient(), nullptr);
  problem.AddTerm(std::move(term));
  ASSERT_EQ(problem.NumBlocks(), 2);
  EXPECT_EQ(problem.BlockName(1), "smoothness[1]");
  ExpectTermDerivatives(problem, {});
}

INSTANTIATE_TEST_SUITE_P(Fields, SmoothnessTermTest,
                         ::testing::Values(CollocationField::kTanh, CollocationField::kMlp));

TEST(BarrierTermTest, DerivativesAndPointCotangentGradientWithActivePoints) {
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  const CollocationOptions collocation = ActiveCollocation();
  Eigen::MatrixXd points(2, 9 + 2);
  points.leftCols(9) = CollocationPoints(2, collocation);
  points.rightCols(2) << 0.1, -0.7, 0.4, 0.9;  // extra points, as refinement adds them
  TermSumProblem problem(*field, LatentDynamics(2), flow, /*reverse_mode=*/true);
  auto term = std::make_unique<BarrierTerm>(points, collocation, 19.0 / 9.0, flow,
                                            kPointsPerBlock);
  ASSERT_NE(term->AsPointCotangentGradient(), nullptr);
  problem.AddTerm(std::move(term));
  ASSERT_EQ(problem.NumBlocks(), 3);
  const Eigen::VectorXd theta = Perturbed(problem);
  for (int block = 0; block < problem.NumBlocks(); ++block) {
    Eigen::VectorXd r(problem.BlockSize(block));
    ASSERT_TRUE(problem.EvaluateBlock(block, theta.data(), r.data(), nullptr));
    ASSERT_TRUE((r.array() > 0.0).all()) << "every barrier should be active here";
  }
  ExpectTermDerivatives(problem, {});
}

// All the terms at once, as DemonstrationFitProblem composes them: two point terms share one
// fused sweep, the other capabilities and the J^T r fallback add beside it.
TEST(TermSumProblemTest, EveryTermOfADemonstrationFitProblemTogether) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kMlp);
  const ExplicitRkFlow flow = AdjointTestFlow(2);
  DemonstrationFitOptions options;
  options.trajectory_weight = 0.7;
  options.goal_weight = 2.0;
  options.points_per_block = kPointsPerBlock;
  options.tikhonov = 0.3;
  options.collocation = ActiveCollocation();
  options.extra_barrier_points = Eigen::MatrixXd::Constant(2, 2, 0.3);
  const DemonstrationFitProblem problem(demos, *field, flow, AdjointTestLatent(true), options);
  // velocity 0-3, trajectory 4-5, quadratic 6, smoothness 7-8, barrier 9-11
  ASSERT_EQ(problem.NumBlocks(), 12);
  EXPECT_EQ(problem.BlockName(5), "trajectory[5]");
  EXPECT_EQ(problem.BlockName(6), "quadratic");
  EXPECT_EQ(problem.BlockName(8), "smoothness[8]");
  EXPECT_EQ(problem.BlockName(11), "barrier[11]");
  TermCheckTolerances tolerances;
  tolerances.jacobian = 1e-5;  // the trajectory blocks
  const Eigen::VectorXd theta = Perturbed(problem);
  EXPECT_TRUE(BlockJacobiansMatch(problem, theta, tolerances));
  EXPECT_TRUE(GradientMatchesJtr(problem, theta,
                                 {{}, {11, 0, 7, 6, 4, 0}, {9, 8}, {10}, {6, 5}}, tolerances));
}

// ---------------------------------------------------------------------------
// The checks catch wrong derivatives: a problem whose Jacobian or gradient is off by a small
// relative amount, far below any real mistake but far above the tolerances, fails them.

class WrongDerivatives final : public FitProblem {
 public:
  WrongDerivatives(const FitProblem& problem, double jacobian_error, double gradient_error)
      : problem_(problem), jacobian_error_(jacobian_error), gradient_error_(gradient_error) {}
  int NumParameters() const override { return problem_.NumParameters(); }
  int NumBlocks() const override { return problem_.NumBlocks(); }
  int BlockSize(int block) const override { return problem_.BlockSize(block); }
  std::string BlockName(int block) const override { return problem_.BlockName(block); }
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian) const override {
    const bool ok = problem_.EvaluateBlock(block, theta, residuals, jacobian);
    if (jacobian) jacobian[0] += jacobian_error_ * (1.0 + std::abs(jacobian[0]));
    return ok;
  }
  bool CostAndGradient(const std::vector<int>& blocks, const double* theta, double* cost,
                       double* gradient) const override {
    const bool ok = problem_.CostAndGradient(blocks, theta, cost, gradient);
    gradient[0] += gradient_error_ * (1.0 + std::abs(gradient[0]));
    return ok;
  }

 private:
  const FitProblem& problem_;
  double jacobian_error_;
  double gradient_error_;
};

TEST(TermChecksTest, FailOnAWrongJacobianOrGradient) {
  const DemonstrationSet demos = SmallDemonstrations(2);
  const std::unique_ptr<VectorField> field = CollocationTestField(CollocationField::kTanh);
  const ExplicitRkFlow flow = AdjointTestFlow(1);
  TermSumProblem problem(*field, AdjointTestLatent(true), flow, /*reverse_mode=*/true);
  problem.AddTerm(std::make_unique<VelocityTerm>(demos.StackedPositions(),
                                                 demos.StackedVelocities(), demos.goal, flow,
                                                 kPointsPerBlock));
  const Eigen::VectorXd theta = Perturbed(problem);
  const std::vector<std::vector<int>> all = {{}};
  ASSERT_TRUE(BlockJacobiansMatch(WrongDerivatives(problem, 0.0, 0.0), theta));
  ASSERT_TRUE(GradientMatchesJtr(WrongDerivatives(problem, 0.0, 0.0), theta, all));
  // 1e-3 (1 + |J_00|) off in one entry of each block's Jacobian; 1e-6 (1 + |g_0|) in one
  // gradient entry, which the J^T r path (FitProblem's own) does not see.
  EXPECT_FALSE(BlockJacobiansMatch(WrongDerivatives(problem, 1e-3, 0.0), theta));
  EXPECT_FALSE(GradientMatchesJtr(WrongDerivatives(problem, 0.0, 1e-6), theta, all));
}

}  // namespace
}  // namespace diffeoflow
