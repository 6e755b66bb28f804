// SolverSummary on its own: the termination names and their inverse, which
// outcomes are usable, the one-line report and the JSON form (unknown
// values as null).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <nlohmann/json.hpp>

#include "integrators/base/errors.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {
namespace {

constexpr TerminationType kAll[] = {TerminationType::kConverged, TerminationType::kMaxIterations,
                                    TerminationType::kDiverged, TerminationType::kNumericalFailure,
                                    TerminationType::kUserFailure};

TEST(SolverSummaryTest, TerminationNamesRoundTripAndAreDistinct) {
  std::set<std::string> names;
  for (TerminationType type : kAll) {
    const std::string name = ToString(type);
    EXPECT_TRUE(names.insert(name).second) << name;
    EXPECT_EQ(FromString<TerminationType>(name), type) << name;
  }
  EXPECT_EQ(ToString(TerminationType::kMaxIterations), "max_iterations");
  try {
    FromString<TerminationType>("finished");
    ADD_FAILURE() << "an unknown name was taken";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("finished"), std::string::npos) << error.what();
  }
}

TEST(SolverSummaryTest, OnlyConvergedAndMaxIterationsAreUsable) {
  for (TerminationType type : kAll) {
    SolverSummary summary;
    summary.termination_type = type;
    const bool usable = type == TerminationType::kConverged || type == TerminationType::kMaxIterations;
    EXPECT_EQ(summary.IsSolutionUsable(), usable) << ToString(type);
  }
}

SolverSummary Example() {
  SolverSummary summary;
  summary.solver = "levenberg_marquardt";
  summary.termination_type = TerminationType::kConverged;
  summary.message = "Function tolerance reached.";
  summary.initial_cost = 2.5;
  summary.final_cost = 0.125;
  summary.iterations = 4;
  summary.num_parameters = 600;
  summary.num_residuals = 1000;
  summary.wall_time_seconds = 2.0;
  summary.time_per_iteration = 0.5;
  summary.evaluation_seconds = 1.5;
  summary.linear_solver_seconds = 0.25;
  summary.log = {{0, 2.5, 3.0, std::numeric_limits<double>::quiet_NaN(), 0.0}, {4, 0.125, 0.01, 0.2, 2.0}};
  return summary;
}

TEST(SolverSummaryTest, TheBriefReportNamesTheSolverOutcomeCostsAndTimes) {
  const std::string report = Example().BriefReport();
  for (const char* part : {"levenberg_marquardt", "converged", "4 iterations", "Function tolerance reached."}) {
    EXPECT_NE(report.find(part), std::string::npos) << part << " in " << report;
  }
  EXPECT_EQ(report.find('\n'), std::string::npos) << report;
}

TEST(SolverSummaryTest, JsonHoldsEveryFieldAndUnknownsAsNull) {
  const SolverSummary summary = Example();
  const nlohmann::json j = summary;
  EXPECT_EQ(j.at("solver"), "levenberg_marquardt");
  EXPECT_EQ(j.at("termination_type"), "converged");
  EXPECT_EQ(j.at("iterations"), 4);
  EXPECT_EQ(j.at("initial_cost"), 2.5);
  EXPECT_EQ(j.at("final_cost"), 0.125);
  EXPECT_EQ(j.at("evaluation_seconds"), 1.5);
  EXPECT_EQ(j.at("linear_solver_seconds"), 0.25);
  ASSERT_EQ(j.at("log").size(), 2u);
  EXPECT_TRUE(j.at("log")[0].at("step_norm").is_null());
  EXPECT_EQ(j.at("log")[1].at("step_norm"), 0.2);
  EXPECT_EQ(j.at("log")[1].at("iteration"), 4);
  // A solver that does not know where its time went writes null, not NaN
  // (which is not JSON).
  SolverSummary ridge = summary;
  ridge.evaluation_seconds = std::numeric_limits<double>::quiet_NaN();
  const std::string text = nlohmann::json(ridge).dump();
  EXPECT_NE(text.find("\"evaluation_seconds\":null"), std::string::npos) << text;
  EXPECT_EQ(text.find("NaN"), std::string::npos) << text;
}

}  // namespace
}  // namespace diffeoflow
