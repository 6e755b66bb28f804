#include "solvers/linear_least_squares_solver.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <limits>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

SolverSummary SolveLinearLeastSquares(const FitProblem& problem, Eigen::VectorXd* theta) {
  const int P = problem.NumParameters();
  if (theta == nullptr || theta->size() != P) {
    throw InputError("linear least squares: theta must have " + std::to_string(P) + " entries");
  }
  const Stopwatch stopwatch;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  SolverSummary summary;
  summary.solver = "linear_least_squares";
  summary.num_parameters = P;
  summary.num_residuals = problem.NumResiduals();
  auto finish = [&](TerminationType type, std::string message, int iterations) {
    return summary.Finish(type, std::move(message), iterations, stopwatch.Seconds());
  };

  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(P, P);
  Eigen::VectorXd g = Eigen::VectorXd::Zero(P);
  double cost = 0.0;
  Eigen::VectorXd r;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J;
  for (int b = 0; b < problem.NumBlocks(); ++b) {
    r.resize(problem.BlockSize(b));
    J.resize(problem.BlockSize(b), P);
    if (!problem.EvaluateBlock(b, theta->data(), r.data(), J.data()) || !J.allFinite()) {
      summary.initial_cost = summary.final_cost = nan;
      return finish(TerminationType::kNumericalFailure,
                    "evaluation of block " + problem.BlockName(b) + " failed", 0);
    }
    cost += 0.5 * r.squaredNorm();
    K.selfadjointView<Eigen::Lower>().rankUpdate(J.transpose());
    g.noalias() += J.transpose() * r;
  }
  summary.initial_cost = cost;
  summary.log.push_back({0, cost, g.norm(), 0.0, stopwatch.Seconds()});
  Eigen::LLT<Eigen::MatrixXd, Eigen::Lower> llt(K);
  if (llt.info() != Eigen::Success) {
    summary.final_cost = cost;
    return finish(TerminationType::kNumericalFailure,
                  "J^T J is not positive definite (rank-deficient problem)", 0);
  }
  const Eigen::VectorXd delta = -llt.solve(g);
  const double predicted = cost + 0.5 * g.dot(delta);
  Eigen::VectorXd candidate = *theta + delta;
  double actual = nan;
  if (!problem.Cost(candidate.data(), &actual) || !std::isfinite(actual)) {
    summary.final_cost = cost;
    return finish(TerminationType::kNumericalFailure, "cost at the solution is not finite", 1);
  }
  *theta = candidate;
  summary.final_cost = actual;
  summary.log.push_back({1, actual, nan, delta.norm(), stopwatch.Seconds()});
  char buffer[256];
  if (std::abs(actual - predicted) > 1e-8 * std::max(cost, 1e-300) + 1e-14) {
    std::snprintf(buffer, sizeof(buffer),
                  "one Gauss-Newton step; the problem is not linear (predicted cost %.6e, "
                  "actual %.6e)",
                  predicted, actual);
    return finish(TerminationType::kMaxIterations, buffer, 1);
  }
  return finish(TerminationType::kConverged, "direct solve of the normal equations", 1);
}

}  // namespace diffeoflow
