#include "solvers/solver_summary.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <utility>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

bool SolverSummary::IsSolutionUsable() const {
  return termination_type == TerminationType::kConverged ||
         termination_type == TerminationType::kMaxIterations ||
         (termination_type == TerminationType::kDiverged && final_cost < initial_cost);
}

SolverSummary& SolverSummary::Finish(TerminationType type, std::string message, int iterations,
                                     double wall_time_seconds) {
  termination_type = type;
  this->message = std::move(message);
  this->iterations = iterations;
  this->wall_time_seconds = wall_time_seconds;
  time_per_iteration = wall_time_seconds / std::max(1, iterations);
  return *this;
}

std::string SolverSummary::BriefReport() const {
  char buffer[512];
  std::snprintf(buffer, sizeof(buffer),
                "%s: %s, cost %.6e -> %.6e, %d iterations, %.3f s (%.3g s/iteration)",
                solver.c_str(), ToString(termination_type).c_str(), initial_cost, final_cost,
                iterations, wall_time_seconds, time_per_iteration);
  std::string report = buffer;
  if (std::isfinite(evaluation_seconds) && std::isfinite(linear_solver_seconds)) {
    std::snprintf(buffer, sizeof(buffer), " [evaluation %.3f s, linear solver %.3f s]",
                  evaluation_seconds, linear_solver_seconds);
    report += buffer;
  }
  if (!message.empty()) report += ": " + message;
  return report;
}

namespace {
// JSON has no NaN/Inf: unknown or non-finite numbers become null.
nlohmann::json Number(double value) {
  return std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(nullptr);
}
}  // namespace

void to_json(nlohmann::json& j, const SolverIterationLog& entry) {
  j = nlohmann::json{{"iteration", entry.iteration},
                     {"cost", Number(entry.cost)},
                     {"gradient_norm", Number(entry.gradient_norm)},
                     {"step_norm", Number(entry.step_norm)},
                     {"elapsed_seconds", Number(entry.elapsed_seconds)}};
}

void to_json(nlohmann::json& j, const SolverSummary& summary) {
  nlohmann::json log = nlohmann::json::array();
  for (const auto& entry : summary.log) log.push_back(entry);
  j = nlohmann::json{{"solver", summary.solver},
                     {"termination_type", ToString(summary.termination_type)},
                     {"message", summary.message},
                     {"initial_cost", Number(summary.initial_cost)},
                     {"final_cost", Number(summary.final_cost)},
                     {"iterations", summary.iterations},
                     {"num_parameters", summary.num_parameters},
                     {"num_residuals", summary.num_residuals},
                     {"wall_time_seconds", Number(summary.wall_time_seconds)},
                     {"time_per_iteration", Number(summary.time_per_iteration)},
                     {"evaluation_seconds", Number(summary.evaluation_seconds)},
                     {"linear_solver_seconds", Number(summary.linear_solver_seconds)},
                     {"log", std::move(log)}};
}

}  // namespace diffeoflow
