// The one-step linear least-squares solve on a generic FitProblem.
#include "solvers/linear_least_squares_solver.hpp"

#include <gtest/gtest.h>

#include "integrators/base/errors.hpp"
#include "tests/solvers/solver_test_problems.hpp"

namespace diffeoflow::testing {
namespace {

TEST(LinearLeastSquaresTest, ALinearProblemIsSolvedInOneStep) {
  LinearLeastSquaresTestProblem problem(60, 5, 20, 4);
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(5);
  const SolverSummary summary = SolveLinearLeastSquares(problem, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kConverged) << summary.BriefReport();
  EXPECT_EQ(summary.iterations, 1);
  EXPECT_LE((theta - problem.Solution()).norm(), 1e-12 * problem.Solution().norm());
}

TEST(LinearLeastSquaresTest, DirectSolveReportsNonlinearProblem) {
  ExponentialFitProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(1.0, -1.0);
  const SolverSummary summary = SolveLinearLeastSquares(problem, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kMaxIterations);
  EXPECT_NE(summary.message.find("not linear"), std::string::npos);
}

TEST(LinearLeastSquaresTest, AThetaOfTheWrongSizeIsRefused) {
  LinearLeastSquaresTestProblem problem(60, 5, 20, 4);
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(4);
  EXPECT_THROW(SolveLinearLeastSquares(problem, &theta), InputError);
}

}  // namespace
}  // namespace diffeoflow::testing
