#include "solvers/solver.hpp"

#include "integrators/base/errors.hpp"
#include "solvers/latent_euler_problem.hpp"

namespace diffeoflow {

bool SolverOptions::IsValid(std::string* error) const {
  switch (type) {
    case SolverType::kRidge:
      if (ridge.learn_latent_matrix) {
        if (error) *error = "ridge.learn_latent_matrix needs SolveRidge on a mutable problem";
        return false;
      }
      return ridge.IsValid(error);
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
    case SolverType::kRidge:
      if (const auto* latent = dynamic_cast<const LatentEulerProblem*>(&problem)) {
        // learn_latent_matrix is rejected above, so the problem is not modified.
        return SolveRidge(const_cast<LatentEulerProblem*>(latent), options.ridge, theta);
      }
      return SolveLinearLeastSquares(problem, theta);
  }
  throw InputError("solver: unknown type");
}

}  // namespace diffeoflow
