#include "solvers/solver.hpp"

#include "integrators/base/errors.hpp"

namespace diffeoflow {

bool SolverOptions::IsValid(std::string* error) const {
  switch (type) {
    case SolverType::kRidge: return true;  // the linear solve has no options
    case SolverType::kLevenbergMarquardt: return levenberg_marquardt.IsValid(error);
    case SolverType::kAdam: return adam.IsValid(error);
  }
  return false;
}

SolverSummary Solve(const FitProblem& problem, const SolverOptions& options,
                    Eigen::VectorXd* theta) {
  std::string error;
  if (!options.IsValid(&error)) {
    throw InputError("solver options (" + ToString(options.type) + "): " + error);
  }
  switch (options.type) {
    case SolverType::kLevenbergMarquardt:
      return SolveLevenbergMarquardt(problem, options.levenberg_marquardt, theta);
    case SolverType::kAdam: return SolveAdam(problem, options.adam, theta);
    case SolverType::kRidge: return SolveLinearLeastSquares(problem, theta);
  }
  throw InputError("solver: unknown type");
}

}  // namespace diffeoflow
