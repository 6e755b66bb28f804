// Adam on convex quadratics, its minibatch shuffle, and its failure reports.
#include "solvers/adam_solver.hpp"

#include <gtest/gtest.h>

#include <vector>

#include <algorithm>
#include <map>
#include <numeric>

#include "integrators/base/errors.hpp"
#include "tests/solvers/solver_test_problems.hpp"

namespace diffeoflow::testing {
namespace {

ShiftedQuadraticProblem Quadratic() {
  return ShiftedQuadraticProblem(Eigen::Vector4d(1.0, 2.0, 0.5, 3.0),
                                 Eigen::Vector4d(1.0, -2.0, 0.5, 3.0));
}

TEST(AdamTest, FullBatchConvergesOnConvexQuadratic) {
  const auto problem = Quadratic();
  AdamOptions options;
  options.learning_rate = 0.05;
  options.epochs = 20000;
  options.gradient_tolerance = 1e-9;
  options.log_every = 100;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(4);
  const SolverSummary summary = SolveAdam(problem, options, &theta);
  ASSERT_EQ(summary.termination_type, TerminationType::kConverged) << summary.BriefReport();
  // |grad|_inf <= 1e-9 and the smallest curvature is 0.5^2: |theta - t| <= 4e-9.
  EXPECT_LE((theta - problem.Target()).lpNorm<Eigen::Infinity>(), 1e-8);
  EXPECT_LT(summary.iterations, options.epochs);
  EXPECT_EQ(summary.log.back().iteration, summary.iterations);
  EXPECT_LT(summary.final_cost, 1e-16);
  EXPECT_GT(summary.initial_cost, 1.0);
}

TEST(AdamTest, MinibatchConvergesAndIsReproducible) {
  const auto problem = Quadratic();
  AdamOptions options;
  options.learning_rate = 0.02;
  options.epochs = 3000;
  options.batch_blocks = 1;  // one coordinate per step, 4 steps per epoch
  options.seed = 42;
  Eigen::VectorXd a = Eigen::VectorXd::Zero(4), b = a, c = a;
  const SolverSummary summary = SolveAdam(problem, options, &a);
  EXPECT_EQ(summary.termination_type, TerminationType::kMaxIterations) << summary.BriefReport();
  EXPECT_LE((a - problem.Target()).lpNorm<Eigen::Infinity>(), 1e-3);
  SolveAdam(problem, options, &b);
  EXPECT_TRUE(a == b);  // same seed, same shuffles, same arithmetic
  // Batches of 3 blocks: the last batch of each epoch has 1 block.
  options.batch_blocks = 3;
  options.seed = 7;
  SolveAdam(problem, options, &c);
  EXPECT_LE((c - problem.Target()).lpNorm<Eigen::Infinity>(), 1e-3);
  // A different shuffle changes the path (compared early: both runs end at
  // the target to rounding).
  options.epochs = 5;
  Eigen::VectorXd c5 = Eigen::VectorXd::Zero(4), d5 = c5;
  SolveAdam(problem, options, &c5);
  options.seed = 8;
  SolveAdam(problem, options, &d5);
  EXPECT_FALSE(c5 == d5);
}

TEST(AdamTest, FisherYatesIsAPermutationAndUniform) {
  std::mt19937_64 rng(123);
  std::map<std::vector<int>, int> counts;
  const int trials = 60000;
  for (int t = 0; t < trials; ++t) {
    std::vector<int> order = {0, 1, 2};
    FisherYatesShuffle(rng, &order);
    ++counts[order];
  }
  ASSERT_EQ(counts.size(), 6u);  // every permutation of 3 appears
  // Each count ~ Binomial(60000, 1/6): mean 10000, sd ~91. A biased shuffle
  // (e.g. j drawn from [0, n) instead of [0, i]) misses by > 1000.
  for (const auto& [order, count] : counts) EXPECT_NEAR(count, trials / 6, 500);
  std::vector<int> big(1000);
  std::iota(big.begin(), big.end(), 0);
  FisherYatesShuffle(rng, &big);
  std::vector<int> sorted = big;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(sorted[i], i);
  EXPECT_NE(big, sorted);
}

TEST(AdamTest, AnObserverSeesEachLoggedEpochAndCanStopTheSolve) {
  const auto problem = Quadratic();
  AdamOptions options;
  options.learning_rate = 0.05;
  options.epochs = 1000;
  options.log_every = 10;
  std::vector<int> seen;
  options.on_iteration = [&](const SolverIterationLog& entry) {
    seen.push_back(entry.iteration);
    return entry.iteration < 30;
  };
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(4);
  const SolverSummary summary = SolveAdam(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kUserFailure) << summary.BriefReport();
  EXPECT_EQ(seen, (std::vector<int>{0, 10, 20, 30}));
  EXPECT_EQ(summary.iterations, 30);
}

TEST(AdamTest, HugeLearningRateDiverges) {
  const auto problem = Quadratic();
  AdamOptions options;
  options.learning_rate = 1e6;  // the first step moves each coordinate by ~1e6
  options.epochs = 100;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(4);
  const SolverSummary summary = SolveAdam(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kDiverged) << summary.BriefReport();
  EXPECT_NE(summary.message.find("diverged after epoch 1"), std::string::npos) << summary.message;
  EXPECT_FALSE(summary.IsSolutionUsable());  // the best iterate is theta_0
  EXPECT_EQ(theta, Eigen::VectorXd::Zero(4));
  EXPECT_DOUBLE_EQ(summary.final_cost, summary.initial_cost);
}

// r(x) = x - 3, and 1e6 (x - 3) past x = 3.4: Adam's momentum carries x past
// the minimum at 3, the cost rises for a few epochs, then x crosses the cliff
// and the cost explodes. The result must be the best iterate (near 3), not
// the last one before the explosion (past 3, where the cost had grown again).
class CliffProblem final : public FitProblem {
 public:
  int NumParameters() const override { return 1; }
  int NumBlocks() const override { return 1; }
  int BlockSize(int) const override { return 1; }
  std::string BlockName(int) const override { return "cliff"; }
  bool EvaluateBlock(int, const double* x, double* r, double* J) const override {
    const double scale = x[0] > 3.4 ? 1e6 : 1.0;
    r[0] = scale * (x[0] - 3.0);
    if (J) J[0] = scale;
    return true;
  }
};

TEST(AdamTest, ADivergedRunReturnsItsBestIterate) {
  CliffProblem problem;
  AdamOptions options;
  options.learning_rate = 0.3;
  options.epochs = 200;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(1);
  const SolverSummary summary = SolveAdam(problem, options, &theta);
  ASSERT_EQ(summary.termination_type, TerminationType::kDiverged) << summary.BriefReport();
  ASSERT_GE(summary.log.size(), 3u);
  double lowest = summary.log.front().cost;
  int lowest_epoch = 0;
  for (const SolverIterationLog& entry : summary.log) {
    if (entry.cost < lowest) lowest = entry.cost, lowest_epoch = entry.iteration;
  }
  // The path climbed after its best epoch, so the best is not the last good.
  ASSERT_LT(lowest, summary.log.back().cost);
  EXPECT_EQ(summary.final_cost, lowest);
  double cost = 0.0;
  ASSERT_TRUE(problem.Cost(theta.data(), &cost));
  EXPECT_EQ(cost, lowest);
  EXPECT_NE(summary.message.find("best iterate (epoch " + std::to_string(lowest_epoch)),
            std::string::npos)
      << summary.message;
  EXPECT_TRUE(summary.IsSolutionUsable());
}

class AdamNanTest : public ::testing::TestWithParam<std::tuple<bool, int>> {};

TEST_P(AdamNanTest, NanCostStopsWithTheBestIterate) {
  // theta_0 walks from 0 towards its target 3 at ~lr = 0.1 per epoch, and
  // the residuals are NaN past theta_0 = 1: the fit must stop around epoch
  // 11 with theta_0 <= 1.
  const auto [report_failure, batch_blocks] = GetParam();
  ShiftedQuadraticProblem problem(Eigen::Vector2d(1.0, 1.0), Eigen::Vector2d(3.0, -1.0), 1.0,
                                  report_failure);
  AdamOptions options;
  options.learning_rate = 0.1;
  options.epochs = 1000;
  options.batch_blocks = batch_blocks;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(2);
  const SolverSummary summary = SolveAdam(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kNumericalFailure) << summary.BriefReport();
  EXPECT_NE(summary.message.find("epoch"), std::string::npos);
  EXPECT_NE(summary.message.find("not finite"), std::string::npos) << summary.message;
  EXPECT_TRUE(theta.allFinite());
  EXPECT_LE(theta[0], 1.0);
  EXPECT_GT(theta[0], 0.5);
  EXPECT_LT(summary.iterations, 30);
  EXPECT_TRUE(std::isfinite(summary.final_cost));
  double cost = 0.0;
  ASSERT_TRUE(problem.Cost(theta.data(), &cost));
  EXPECT_DOUBLE_EQ(cost, summary.final_cost);
}

INSTANTIATE_TEST_SUITE_P(Contracts, AdamNanTest,
                         ::testing::Combine(::testing::Bool(), ::testing::Values(0, 1)));

TEST(AdamTest, InvalidOptionsThrow) {
  const auto problem = Quadratic();
  AdamOptions options;
  options.beta1 = 1.0;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("beta1"), std::string::npos);
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(4);
  EXPECT_THROW(SolveAdam(problem, options, &theta), InputError);
}

}  // namespace
}  // namespace diffeoflow::testing
