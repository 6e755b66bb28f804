#pragma once
// One entry point for every solver: a FitProblem, a SolverOptions naming the
// solver and carrying each solver's options, and a SolverSummary back.
//
//   kLevenbergMarquardt  Ceres LM on any FitProblem (levenberg_marquardt_solver.hpp)
//   kAdam                Adam with exact gradients (adam_solver.hpp)
//   kRidge               closed form: one Gauss-Newton step, exact for any
//                        problem linear in theta (linear_least_squares_solver.hpp).
//                        The structured ridge of a LatentEulerProblem, which
//                        can also learn A, is SolveRidge (ridge_solver.hpp),
//                        in the library above the problems.
#include <array>
#include <Eigen/Core>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "problems/losses/fit_problem.hpp"
#include "solvers/adam_solver.hpp"
#include "solvers/levenberg_marquardt_solver.hpp"
#include "solvers/linear_least_squares_solver.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

enum class SolverType { kRidge, kLevenbergMarquardt, kAdam };
template <>
struct EnumNames<SolverType> {
  static constexpr std::string_view kWhat = "solver";
  static constexpr std::array<std::pair<SolverType, std::string_view>, 3> kValues = {
      {{SolverType::kRidge, "ridge"},
       {SolverType::kLevenbergMarquardt, "lm"},
       {SolverType::kAdam, "adam"}}};
};

struct SolverOptions {
  SolverType type = SolverType::kLevenbergMarquardt;
  LevenbergMarquardtOptions levenberg_marquardt;
  AdamOptions adam;

  // Checks the options of the chosen solver only.
  bool IsValid(std::string* error) const;
};

// Runs the chosen solver from *theta; *theta holds the result. Throws
// InputError for invalid options.
SolverSummary Solve(const FitProblem& problem, const SolverOptions& options,
                    Eigen::VectorXd* theta);

}  // namespace diffeoflow
