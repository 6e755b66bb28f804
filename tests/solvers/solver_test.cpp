// One small problem through every solver behind Solve(), and the summary's
// names, report and JSON form.
#include "solvers/solver.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include <nlohmann/json.hpp>

#include "integrators/base/errors.hpp"
#include "solvers/latent_euler_problem.hpp"
#include "tests/solvers/solver_test_problems.hpp"

namespace diffeoflow::testing {
namespace {

struct SolverCase {
  std::string name;
  SolverOptions options;
  double cost_tolerance;  // relative to the exact minimum
};

void PrintTo(const SolverCase& c, std::ostream* os) { *os << c.name; }

SolverCase Ridge() {
  SolverCase c{"ridge", {}, 1e-12};
  c.options.type = SolverType::kRidge;
  return c;
}
SolverCase Lm() {
  SolverCase c{"levenberg_marquardt", {}, 1e-8};
  c.options.type = SolverType::kLevenbergMarquardt;
  c.options.levenberg_marquardt.function_tolerance = 1e-14;
  c.options.levenberg_marquardt.parameter_tolerance = 1e-14;
  c.options.levenberg_marquardt.max_iterations = 100;
  return c;
}
SolverCase LmCgnr() {
  SolverCase c = Lm();
  c.name = "levenberg_marquardt_cgnr";
  c.options.levenberg_marquardt.linear_solver = LinearSolverType::kCgnr;
  c.cost_tolerance = 1e-6;  // inexact CG steps
  return c;
}
SolverCase Adam() {
  SolverCase c{"adam", {}, 1e-4};
  c.options.type = SolverType::kAdam;
  c.options.adam.learning_rate = 0.02;
  c.options.adam.epochs = 20000;
  c.options.adam.gradient_tolerance = 1e-7;
  c.options.adam.log_every = 1000;
  return c;
}

class EverySolverTest : public ::testing::TestWithParam<SolverCase> {};

TEST_P(EverySolverTest, ReachesTheSameMinimum) {
  // R2 for a 3 x 3 Gaussian-bump field (P = 18) on 150 points of a linear
  // system; lambda = 1e-2 keeps the problem well conditioned so that Adam
  // gets within its tolerance in the epoch budget.
  GaussianBumpField field(3, 4.0);
  LatentEulerData data;
  Eigen::Matrix2d A0;
  A0 << 1.0, 0.3, -0.3, 0.7;
  data.goal = Eigen::Vector2d(0.0, 0.1);
  LinearSystemData(A0, data.goal, 150, 9, &data.x, &data.xdot);
  data.h = 0.5;
  data.lambda = 1e-2;
  LatentEulerProblem problem(field, data);
  const int P = problem.NumParameters();

  // The exact minimum, independently: a dense solve of the stacked system.
  Eigen::VectorXd exact = Eigen::VectorXd::Zero(P);
  const SolverSummary direct = SolveLinearLeastSquares(problem, &exact);
  ASSERT_EQ(direct.termination_type, TerminationType::kConverged);

  const SolverCase& c = GetParam();
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(P);
  const SolverSummary summary = Solve(problem, c.options, &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  EXPECT_NEAR(summary.final_cost, direct.final_cost, c.cost_tolerance * direct.final_cost)
      << summary.BriefReport();
  double cost = 0.0;
  ASSERT_TRUE(problem.Cost(theta.data(), &cost));
  EXPECT_NEAR(cost, summary.final_cost, 1e-10 * cost);
  EXPECT_NEAR(summary.initial_cost, direct.initial_cost, 1e-12 * direct.initial_cost);
  EXPECT_GT(summary.wall_time_seconds, 0.0);
  EXPECT_FALSE(summary.log.empty());
}

INSTANTIATE_TEST_SUITE_P(AllSolvers, EverySolverTest,
                         ::testing::Values(Ridge(), Lm(), LmCgnr(), Adam()),
                         [](const auto& info) { return info.param.name; });

TEST(SolverTest, RidgeOnAGenericProblemIsADirectSolve) {
  LinearLeastSquaresTestProblem problem(60, 5, 20, 4);
  SolverOptions options;
  options.type = SolverType::kRidge;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(5);
  const SolverSummary summary = Solve(problem, options, &theta);
  EXPECT_EQ(summary.solver, "linear_least_squares");
  EXPECT_LE((theta - problem.Solution()).norm(), 1e-12 * problem.Solution().norm());
}

TEST(SolverSummaryTest, NamesReportAndJson) {
  for (TerminationType type :
       {TerminationType::kConverged, TerminationType::kMaxIterations, TerminationType::kDiverged,
        TerminationType::kNumericalFailure, TerminationType::kUserFailure}) {
    EXPECT_EQ(FromString<TerminationType>(ToString(type)), type);
  }
  EXPECT_THROW(FromString<TerminationType>("ok"), InputError);
  for (SolverType type : {SolverType::kRidge, SolverType::kLevenbergMarquardt, SolverType::kAdam}) {
    EXPECT_EQ(FromString<SolverType>(ToString(type)), type);
  }
  EXPECT_THROW(FromString<SolverType>("gauss_newton"), InputError);

  RosenbrockProblem problem;
  Eigen::VectorXd theta = Eigen::Vector2d(-1.2, 1.0);
  SolverOptions options;
  const SolverSummary summary = Solve(problem, options, &theta);
  const std::string report = summary.BriefReport();
  EXPECT_NE(report.find("levenberg_marquardt: converged"), std::string::npos) << report;
  EXPECT_NE(report.find(std::to_string(summary.iterations) + " iterations"), std::string::npos);

  nlohmann::json j = summary;
  EXPECT_EQ(j.at("termination_type"), "converged");
  EXPECT_EQ(j.at("iterations").get<int>(), summary.iterations);
  EXPECT_DOUBLE_EQ(j.at("final_cost").get<double>(), summary.final_cost);
  ASSERT_EQ(j.at("log").size(), summary.log.size());
  EXPECT_DOUBLE_EQ(j.at("log")[0].at("cost").get<double>(), summary.initial_cost);

  SolverSummary unknown = summary;
  unknown.log[0].gradient_norm = std::numeric_limits<double>::quiet_NaN();
  nlohmann::json k = unknown;
  EXPECT_TRUE(k.at("log")[0].at("gradient_norm").is_null());
  // The text is valid JSON with the unknown value as null, and parses back.
  const std::string text = k.dump();
  EXPECT_NE(text.find("\"gradient_norm\":null"), std::string::npos) << text;
  EXPECT_EQ(nlohmann::json::parse(text), k);

  // LM says where its time went; a solver that does not know writes null.
  EXPECT_TRUE(std::isfinite(summary.evaluation_seconds));
  EXPECT_GE(summary.evaluation_seconds, 0.0);
  EXPECT_GE(summary.linear_solver_seconds, 0.0);
  EXPECT_LE(summary.evaluation_seconds + summary.linear_solver_seconds,
            summary.wall_time_seconds * 1.01 + 1e-3);
  EXPECT_NE(summary.BriefReport().find("[evaluation "), std::string::npos);
  EXPECT_DOUBLE_EQ(j.at("evaluation_seconds").get<double>(), summary.evaluation_seconds);
  EXPECT_TRUE(nlohmann::json(SolverSummary()).at("evaluation_seconds").is_null());
  EXPECT_EQ(SolverSummary().BriefReport().find("[evaluation "), std::string::npos);
}

}  // namespace
}  // namespace diffeoflow::testing
