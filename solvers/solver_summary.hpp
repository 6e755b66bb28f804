#pragma once
// The record every solver (ridge, Levenberg-Marquardt, Adam) returns, modelled
// on ceres::Solver::Summary: a numerical failure is data in the summary, not
// an exception.
//
//   cost C(theta) = 1/2 sum_b |r_b(theta)|^2          (FitProblem convention)
//   time_per_iteration = wall_time_seconds / max(1, iterations)
//
// `log` holds one entry per logged iteration (LM: every iteration, with
// iteration 0 the initial point; Adam: every `log_every` epochs and the last;
// ridge: one entry per alternation round). A quantity a solver does not know
// is NaN (written as null in JSON).
#include <array>
#include <chrono>
#include <nlohmann/json_fwd.hpp>
#include <functional>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "integrators/base/enum_names.hpp"

namespace diffeoflow {

enum class TerminationType {
  kConverged,         // a tolerance was met (or a closed form was solved)
  kMaxIterations,     // the iteration/epoch budget ran out; the result is usable
  kDiverged,          // the cost grew past the divergence threshold (Adam; theta: best iterate)
  kNumericalFailure,  // non-finite cost/gradient, failed factorisation, Ceres FAILURE
  kUserFailure,       // a callback or the problem asked to stop (Ceres USER_FAILURE)
};
template <>
struct EnumNames<TerminationType> {
  static constexpr std::string_view kWhat = "termination type";
  static constexpr std::array<std::pair<TerminationType, std::string_view>, 5> kValues = {
      {{TerminationType::kConverged, "converged"},
       {TerminationType::kMaxIterations, "max_iterations"},
       {TerminationType::kDiverged, "diverged"},
       {TerminationType::kNumericalFailure, "numerical_failure"},
       {TerminationType::kUserFailure, "user_failure"}}};
};

// Wall seconds since construction on the steady clock: what every solver
// reports as wall_time_seconds and as its log entries' elapsed_seconds.
class Stopwatch {
 public:
  double Seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

struct SolverIterationLog {
  int iteration = 0;         // LM iteration, Adam epoch, ridge round
  double cost = 0.0;         // C(theta) after this iteration (iteration 0: initial)
  double gradient_norm = 0.0;  // |grad C|_2 (NaN when unknown)
  double step_norm = 0.0;      // |theta_k - theta_{k-1}|_2 (NaN when unknown)
  double elapsed_seconds = 0.0;  // since the solver started
};

// Called on the solving thread after each logged iteration (every LM
// iteration, Adam's logged epochs); returning false stops the solve with
// TerminationType::kUserFailure. Progress reports and interrupts (e.g. a
// Python KeyboardInterrupt) come this way.
using IterationObserver = std::function<bool(const SolverIterationLog&)>;

struct SolverSummary {
  std::string solver;  // "ridge", "levenberg_marquardt", "adam", ...
  TerminationType termination_type = TerminationType::kNumericalFailure;
  std::string message;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  int iterations = 0;  // LM iterations, Adam epochs, ridge alternation rounds
  int num_parameters = 0;
  int num_residuals = 0;
  double wall_time_seconds = 0.0;
  double time_per_iteration = 0.0;
  // Where the wall time went (LM, from Ceres's summary; NaN for the others):
  // residual and Jacobian evaluations, and the linear solves (forming and
  // factoring the damped normal equations, once per trial step).
  double evaluation_seconds = std::numeric_limits<double>::quiet_NaN();
  double linear_solver_seconds = std::numeric_limits<double>::quiet_NaN();
  std::vector<SolverIterationLog> log;

  // True unless the solve failed numerically or was stopped by the user. A
  // diverged Adam run is usable only when its best iterate, which theta holds,
  // has a cost below the initial one.
  bool IsSolutionUsable() const;
  // Records how the solve ended: termination, message, iterations, wall time
  // and time_per_iteration = wall_time_seconds / max(1, iterations).
  SolverSummary& Finish(TerminationType type, std::string message, int iterations,
                        double wall_time_seconds);
  // One line: solver, termination, costs, iterations, times, message.
  std::string BriefReport() const;
};

void to_json(nlohmann::json& j, const SolverIterationLog& entry);
void to_json(nlohmann::json& j, const SolverSummary& summary);

}  // namespace diffeoflow
