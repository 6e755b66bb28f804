// Levenberg-Marquardt through Ceres on FitProblems with known minima.
#include "solvers/levenberg_marquardt_solver.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <new>
#include <random>
#include <vector>

#include "integrators/base/errors.hpp"
#include "solvers/linear_least_squares_solver.hpp"
#include "tests/solvers/solver_test_problems.hpp"

namespace diffeoflow::testing {
namespace {

LevenbergMarquardtOptions Tight(LinearSolverType type) {
  LevenbergMarquardtOptions options;
  options.linear_solver = type;
  options.max_iterations = 200;
  options.function_tolerance = 1e-16;
  options.gradient_tolerance = 1e-16;
  options.parameter_tolerance = 1e-16;
  return options;
}

}  // namespace
}  // namespace diffeoflow::testing

namespace diffeoflow {
void PrintTo(LinearSolverType type, std::ostream* os) { *os << ToString(type); }
}  // namespace diffeoflow

namespace diffeoflow::testing {
namespace {

class LinearSolverTest : public ::testing::TestWithParam<LinearSolverType> {};

TEST_P(LinearSolverTest, LinearLeastSquaresAgreesWithDirectSolve) {
  // 120 residuals in blocks of 25 (the last one short), 12 parameters.
  LinearLeastSquaresTestProblem problem(120, 12, 25, 11);
  Eigen::VectorXd direct = Eigen::VectorXd::Zero(12);
  const SolverSummary direct_summary = SolveLinearLeastSquares(problem, &direct);
  ASSERT_EQ(direct_summary.termination_type, TerminationType::kConverged)
      << direct_summary.BriefReport();
  EXPECT_LE((direct - problem.Solution()).norm(), 1e-12 * problem.Solution().norm());

  Eigen::VectorXd theta = Eigen::VectorXd::Zero(12);
  const SolverSummary summary = SolveLevenbergMarquardt(problem, Tight(GetParam()), &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  // A random 120 x 12 Gaussian matrix is well conditioned (cond ~2): the
  // direct linear solvers reach the minimiser to ~1e-12; CGNR's truncated
  // CG (Ceres's forcing sequence stops each inner solve early) measured
  // 1.2e-9 relative here, so it gets 1e-6. The cost is quadratic in the
  // parameter error, hence 1e-12 for every solver.
  const double tol = GetParam() == LinearSolverType::kCgnr ? 1e-6 : 1e-8;
  EXPECT_LE((theta - direct).norm(), tol * direct.norm()) << summary.BriefReport();
  EXPECT_NEAR(summary.final_cost, direct_summary.final_cost, 1e-12 * direct_summary.final_cost);
  EXPECT_EQ(summary.num_parameters, 12);
  EXPECT_EQ(summary.num_residuals, 120);
  ASSERT_FALSE(summary.log.empty());
  EXPECT_EQ(summary.log.front().iteration, 0);
  EXPECT_DOUBLE_EQ(summary.log.front().cost, summary.initial_cost);
}

INSTANTIATE_TEST_SUITE_P(AllLinearSolvers, LinearSolverTest,
                         ::testing::Values(LinearSolverType::kDenseQr,
                                           LinearSolverType::kDenseNormalCholesky,
                                           LinearSolverType::kSparseNormalCholesky,
                                           LinearSolverType::kCgnr),
                         [](const auto& info) { return ToString(info.param); });

TEST(LevenbergMarquardtTest, RosenbrockConvergesToKnownMinimum) {
  RosenbrockProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(-1.2, 1.0);
  LevenbergMarquardtOptions options;
  options.max_iterations = 100;
  const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kConverged) << summary.BriefReport();
  // Zero-residual minimum: LM converges quadratically; the default
  // tolerances stop within ~1e-8 of (1, 1).
  EXPECT_NEAR(theta[0], 1.0, 1e-6);
  EXPECT_NEAR(theta[1], 1.0, 1e-6);
  EXPECT_LT(summary.final_cost, 1e-12);
  EXPECT_GT(summary.iterations, 1);
  EXPECT_EQ(static_cast<int>(summary.log.size()), summary.iterations + 1);
}

TEST(LevenbergMarquardtTest, TheLogHoldsTheAcceptedCostAfterRejectedSteps) {
  // From far off, LM rejects steps while it shrinks its trust region
  // (measured: the message counts the rejected ones); a rejected step leaves
  // theta, hence C, unchanged, so the logged cost never increases and ends
  // at the final cost.
  ExponentialFitProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(1.0, 6.0);
  LevenbergMarquardtOptions options;
  options.max_iterations = 100;
  const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  ASSERT_EQ(summary.message.find(" 0 rejected"), std::string::npos)
      << "the start must make LM reject a step: " << summary.message;
  for (size_t k = 1; k < summary.log.size(); ++k) {
    EXPECT_LE(summary.log[k].cost, summary.log[k - 1].cost) << k;
  }
  EXPECT_DOUBLE_EQ(summary.log.back().cost, summary.final_cost);
}

TEST(LevenbergMarquardtTest, ExponentialCurveFitRecoversParameters) {
  ExponentialFitProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(1.0, -1.0);
  LevenbergMarquardtOptions options;
  options.num_threads = 2;  // two residual blocks evaluated concurrently
  const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kConverged) << summary.BriefReport();
  EXPECT_NEAR(theta[0], 2.0, 1e-6);
  EXPECT_NEAR(theta[1], -1.5, 1e-6);
}

TEST(LevenbergMarquardtTest, MaxIterationsIsReported) {
  RosenbrockProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(-1.2, 1.0);
  LevenbergMarquardtOptions options;
  options.max_iterations = 2;
  const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kMaxIterations) << summary.BriefReport();
  EXPECT_EQ(summary.iterations, 2);
  EXPECT_TRUE(summary.IsSolutionUsable());
}

TEST(LevenbergMarquardtTest, AnObserverSeesEachIterationAndCanStopTheSolve) {
  RosenbrockProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(-1.2, 1.0);
  LevenbergMarquardtOptions options;
  std::vector<int> seen;
  options.on_iteration = [&](const SolverIterationLog& entry) {
    seen.push_back(entry.iteration);
    return entry.iteration < 3;
  };
  const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kUserFailure) << summary.BriefReport();
  EXPECT_FALSE(summary.IsSolutionUsable());
  EXPECT_EQ(seen, (std::vector<int>{0, 1, 2, 3}));
  ASSERT_EQ(summary.log.size(), 4u);
  EXPECT_EQ(summary.log.back().iteration, 3);
}

TEST(LevenbergMarquardtTest, FailedInitialEvaluationIsNumericalFailure) {
  // Residuals are NaN (and EvaluateBlock returns false) once theta_0 > 1;
  // starting there, Ceres cannot evaluate the initial cost.
  ShiftedQuadraticProblem problem(Eigen::Vector2d(1.0, 1.0), Eigen::Vector2d(0.0, 0.0), 1.0);
  Eigen::VectorXd theta = Eigen::Vector2d(2.0, 0.5);
  const SolverSummary summary = SolveLevenbergMarquardt(problem, {}, &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kNumericalFailure) << summary.BriefReport();
  EXPECT_FALSE(summary.IsSolutionUsable());
  EXPECT_EQ(theta, Eigen::Vector2d(2.0, 0.5));
}

TEST(LevenbergMarquardtTest, RejectedNanStepsStillConverge) {
  // The minimiser (target 3) lies beyond the NaN wall at theta_0 = 1: LM's
  // steps into the wall are rejected (the trust region shrinks), so it
  // creeps up to the wall along its damped direction and stops there with a
  // finite theta on the valid side and a lower cost. (Where theta_1 ends is
  // up to the damping: LM is not a constrained solver.)
  ShiftedQuadraticProblem problem(Eigen::Vector2d(1.0, 1.0), Eigen::Vector2d(3.0, -1.0), 1.0);
  Eigen::VectorXd theta = Eigen::Vector2d(0.0, 0.0);
  const SolverSummary summary = SolveLevenbergMarquardt(problem, {}, &theta);
  EXPECT_TRUE(theta.allFinite());
  EXPECT_LE(theta[0], 1.0);
  EXPECT_GT(theta[0], 0.9);
  EXPECT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  EXPECT_LT(summary.final_cost, summary.initial_cost);
  double cost = 0.0;
  ASSERT_TRUE(problem.Cost(theta.data(), &cost));
  EXPECT_DOUBLE_EQ(cost, summary.final_cost);
}

// The LAPACK path (whatever BLAS the system selects) solves the same damped
// systems as Ceres's Eigen path, so the iterates agree to rounding.
TEST(LevenbergMarquardtTest, LapackDenseSolversAgreeWithTheEigenPath) {
  LinearLeastSquaresTestProblem problem(120, 12, 25, 11);
  Eigen::VectorXd direct = Eigen::VectorXd::Zero(12);
  SolveLinearLeastSquares(problem, &direct);
  for (LinearSolverType type : {LinearSolverType::kDenseQr, LinearSolverType::kDenseNormalCholesky}) {
    for (int threads : {1, 2}) {
      LevenbergMarquardtOptions options = Tight(type);
      options.dense_linear_algebra = DenseLinearAlgebra::kLapack;
      options.num_threads = threads;
      Eigen::VectorXd theta = Eigen::VectorXd::Zero(12);
      const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
      ASSERT_TRUE(summary.IsSolutionUsable()) << ToString(type) << ": " << summary.BriefReport();
      EXPECT_LE((theta - direct).norm(), 1e-8 * direct.norm()) << ToString(type);
    }
  }
  for (DenseLinearAlgebra library : {DenseLinearAlgebra::kEigen, DenseLinearAlgebra::kLapack}) {
    EXPECT_EQ(FromString<DenseLinearAlgebra>(ToString(library)), library);
  }
  EXPECT_THROW(FromString<DenseLinearAlgebra>("mkl"), InputError);
}

// r = tanh(M theta) - b in blocks of 100 rows, with M random N(0, 1) / sqrt(P)
// and b from a random theta: nonlinear, with P = 300 parameters (three
// tiles of the square-root model's J^T J) and, when `duplicate` is set, a
// last column equal to the first (J^T J singular: the minimiser is not
// unique, the minimum is).
class TanhProblem final : public FitProblem {
 public:
  TanhProblem(int rows, int parameters, bool duplicate) : M_(rows, parameters), b_(rows) {
    std::mt19937 rng(7);
    std::normal_distribution<double> normal;
    for (Eigen::Index i = 0; i < M_.size(); ++i) M_.data()[i] = normal(rng) / std::sqrt(parameters);
    if (duplicate) M_.col(parameters - 1) = M_.col(0);
    Eigen::VectorXd truth(parameters);
    for (Eigen::Index j = 0; j < truth.size(); ++j) truth[j] = normal(rng);
    b_ = (M_ * truth).array().tanh().matrix();
    for (Eigen::Index i = 0; i < b_.size(); ++i) b_[i] += 0.05 * normal(rng);
  }
  int NumParameters() const override { return static_cast<int>(M_.cols()); }
  int NumBlocks() const override { return static_cast<int>(M_.rows() / kRows); }
  int BlockSize(int) const override { return kRows; }
  std::string BlockName(int block) const override { return "tanh[" + std::to_string(block) + "]"; }
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian) const override {
    const int P = NumParameters();
    const Eigen::VectorXd u =
        M_.middleRows(block * kRows, kRows) * Eigen::Map<const Eigen::VectorXd>(theta, P);
    Eigen::Map<Eigen::VectorXd>(residuals, kRows) =
        u.array().tanh().matrix() - b_.segment(block * kRows, kRows);
    if (jacobian) {
      const Eigen::ArrayXd slope = 1.0 - u.array().tanh().square();
      Eigen::Map<RowMajorMatrix>(jacobian, kRows, P) =
          slope.matrix().asDiagonal() * M_.middleRows(block * kRows, kRows);
    }
    return true;
  }

 private:
  static constexpr int kRows = 100;
  Eigen::MatrixXd M_;
  Eigen::VectorXd b_;
};

LevenbergMarquardtOptions NormalEquations(DenseLinearAlgebra library, int threads) {
  LevenbergMarquardtOptions options;
  options.linear_solver = LinearSolverType::kDenseNormalCholesky;
  options.dense_linear_algebra = library;
  options.num_threads = threads;
  options.max_iterations = 30;
  return options;
}

// With LAPACK the dense normal equations go through the square-root model
// (J^T J formed here, Ceres handed its Cholesky factor): the same cost and
// quadratic model as Ceres's own normal equations (the Eigen path), so the
// same trial steps, accepted and rejected, and iterates that agree to
// rounding. From theta = 3 (tanh saturated) the first steps are rejected.
TEST(LevenbergMarquardtTest, TheSquareRootModelTakesCeresSteps) {
  TanhProblem problem(900, 300, false);
  const Eigen::VectorXd start = Eigen::VectorXd::Constant(300, 3.0);
  Eigen::VectorXd eigen_theta = start;
  const SolverSummary eigen = SolveLevenbergMarquardt(
      problem, NormalEquations(DenseLinearAlgebra::kEigen, 1), &eigen_theta);
  ASSERT_TRUE(eigen.IsSolutionUsable()) << eigen.BriefReport();
  ASSERT_EQ(eigen.message.find(" 0 rejected"), std::string::npos)
      << "the start must make LM reject a step: " << eigen.message;
  Eigen::VectorXd theta = start;
  const SolverSummary summary =
      SolveLevenbergMarquardt(problem, NormalEquations(DenseLinearAlgebra::kLapack, 2), &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  // The same accepted / rejected counts, iteration by iteration the same
  // cost (to 1e-10 relative: both paths round J^T J differently, and 30 LM
  // iterations amplify that), the same end point.
  EXPECT_EQ(summary.message.substr(summary.message.find("lapack, ") + 8),
            eigen.message.substr(eigen.message.find("eigen, ") + 7));
  ASSERT_EQ(summary.log.size(), eigen.log.size());
  for (size_t k = 0; k < summary.log.size(); ++k) {
    EXPECT_NEAR(summary.log[k].cost, eigen.log[k].cost, 1e-10 * eigen.log[k].cost) << k;
  }
  EXPECT_LE((theta - eigen_theta).norm(), 1e-8 * eigen_theta.norm());
  EXPECT_LT(summary.final_cost, 1e-2 * summary.initial_cost);
  EXPECT_EQ(summary.num_residuals, 900);
  // The time of forming and factoring J^T J is booked as linear solver time.
  EXPECT_GT(summary.linear_solver_seconds, 0.0);
  // J^T J is formed in tiles that do not depend on the thread count: the
  // same bits on 1 and 2 threads.
  Eigen::VectorXd one_thread = start;
  SolveLevenbergMarquardt(problem, NormalEquations(DenseLinearAlgebra::kLapack, 1), &one_thread);
  EXPECT_EQ(one_thread, theta);
}

// A singular J^T J (two equal columns): the pivoted Cholesky stops at rank
// P - 1, and LM still reaches the Eigen path's minimum cost.
TEST(LevenbergMarquardtTest, TheSquareRootModelHandlesASingularGaussNewtonMatrix) {
  TanhProblem problem(900, 300, true);
  Eigen::VectorXd eigen_theta = Eigen::VectorXd::Zero(300), theta = Eigen::VectorXd::Zero(300);
  const SolverSummary eigen = SolveLevenbergMarquardt(
      problem, NormalEquations(DenseLinearAlgebra::kEigen, 1), &eigen_theta);
  const SolverSummary summary =
      SolveLevenbergMarquardt(problem, NormalEquations(DenseLinearAlgebra::kLapack, 2), &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  EXPECT_NEAR(summary.final_cost, eigen.final_cost, 1e-8 * eigen.final_cost);
  EXPECT_LT(summary.final_cost, 1e-2 * summary.initial_cost);
}

TEST(LevenbergMarquardtTest, OptionsValidationAndNames) {
  for (LinearSolverType type :
       {LinearSolverType::kDenseQr, LinearSolverType::kDenseNormalCholesky,
        LinearSolverType::kSparseNormalCholesky, LinearSolverType::kCgnr}) {
    EXPECT_EQ(FromString<LinearSolverType>(ToString(type)), type);
  }
  EXPECT_THROW(FromString<LinearSolverType>("cholesky"), InputError);
  LevenbergMarquardtOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.num_threads = 0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("num_threads"), std::string::npos);
  RosenbrockProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(0.0, 0.0);
  EXPECT_THROW(SolveLevenbergMarquardt(problem, options, &theta), InputError);
  Eigen::VectorXd wrong = Eigen::VectorXd::Zero(3);
  EXPECT_THROW(SolveLevenbergMarquardt(problem, {}, &wrong), InputError);
}

}  // namespace
}  // namespace diffeoflow::testing

namespace diffeoflow {
namespace {

// A residual block that throws, as a workspace allocation can
// (std::bad_alloc): on Ceres's worker threads the exception reached
// std::terminate; the solve now rethrows it on the caller's thread.
class ThrowingProblem final : public FitProblem {
 public:
  int NumParameters() const override { return 2; }
  int NumBlocks() const override { return 8; }
  int BlockSize(int) const override { return 1; }
  std::string BlockName(int block) const override { return "throwing[" + std::to_string(block) + "]"; }
  bool EvaluateBlock(int block, const double* x, double* r, double* J) const override {
    if (block == 5) throw std::bad_alloc();
    r[0] = x[0] - block;
    if (J) {
      J[0] = 1.0;
      J[1] = 0.0;
    }
    return true;
  }
};

TEST(LevenbergMarquardtSolverTest, ExceptionsOnWorkerThreadsReachTheCaller) {
  ThrowingProblem problem;
  LevenbergMarquardtOptions options;
  options.num_threads = 2;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(2);
  EXPECT_THROW(SolveLevenbergMarquardt(problem, options, &theta), std::bad_alloc);
  EXPECT_EQ(theta, Eigen::VectorXd::Zero(2));  // untouched
}

}  // namespace
}  // namespace diffeoflow
