#pragma once
// One Gauss-Newton step on any FitProblem assumed linear in theta:
// (J^T J) delta = -J^T r, J^T J formed block by block and factored by a dense
// LLT. The cost at theta + delta is compared with the quadratic model's
// prediction; a mismatch (the problem was not linear) is reported as
// kMaxIterations with the two numbers in the message. The structured ridge
// for linear fields, which never forms the stacked J, is ridge_solver.hpp.
#include <Eigen/Core>

#include "problems/losses/fit_problem.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

// Throws InputError when theta does not have NumParameters() entries.
SolverSummary SolveLinearLeastSquares(const FitProblem& problem, Eigen::VectorXd* theta);

}  // namespace diffeoflow
