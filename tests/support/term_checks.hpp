#pragma once
// Derivative checks for any FitProblem, in particular a TermSumProblem of one residual term
// (problems/losses/residual_term.hpp), so that every term is checked the same way:
//
//   BlockJacobiansMatch      each block's Jacobian against central differences of its own
//                            residuals (tests/support/finite_difference.hpp);
//   GradientMatchesJtr       CostAndGradient on block subsets (the term's reverse mode, when
//                            it has one) against FitProblem's default J^T r from those
//                            Jacobians, and its cost against 1/2 sum |r_b|^2.
//
// Step and tolerances (TermCheckTolerances): h = 1e-6 balances truncation ~h^2 |r'''| ~ 1e-12
// against rounding ~eps |r| / h ~ 1e-10 for O(1) residuals, so a correct Jacobian is within
// 1e-7 of the differences relative to max(1, max |numeric|) while a wrong one (a missing term,
// a wrong sign, a factor) is off by O(|J|). Residuals that carry the Newton inverse's error
// (~1e-12, the trajectory term) add ~1e-12 / h ~ 1e-6 to the differences: tolerance 1e-5.
// The reverse gradient and J^T r are the same sums in another order, so they agree to a few
// hundred roundings of the largest term: 1e-10 relative to max |J^T r|, far below any error in
// a derivative. The same order argument gives the cost 1e-12 relative.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "problems/losses/fit_problem.hpp"
#include "tests/support/finite_difference.hpp"

namespace diffeoflow::testing {

struct TermCheckTolerances {
  double step = 1e-6;
  double jacobian = 1e-7;  // 1e-5 for residuals through the Newton inverse
  double gradient = 1e-10;
  double cost = 1e-12;
};

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

inline ::testing::AssertionResult BlockJacobiansMatch(
    const FitProblem& problem, const Eigen::VectorXd& theta,
    const TermCheckTolerances& tolerances = {}) {
  const int P = problem.NumParameters();
  for (int block = 0; block < problem.NumBlocks(); ++block) {
    const int rows = problem.BlockSize(block);
    Eigen::VectorXd r(rows);
    RowMajorMatrix J(rows, P);
    if (!problem.EvaluateBlock(block, theta.data(), r.data(), J.data())) {
      return ::testing::AssertionFailure() << problem.BlockName(block) << " failed at theta";
    }
    bool all_evaluated = true;
    auto residual = [&](const Eigen::VectorXd& p) {
      Eigen::VectorXd value(rows);
      all_evaluated = problem.EvaluateBlock(block, p.data(), value.data(), nullptr) &&
                      all_evaluated;
      return value;
    };
    const Eigen::MatrixXd numeric = CentralDifferenceJacobian(residual, theta, tolerances.step);
    if (!all_evaluated) {
      return ::testing::AssertionFailure() << problem.BlockName(block) << " failed near theta";
    }
    const ::testing::AssertionResult near = DerivativesNear(J, numeric, tolerances.jacobian);
    if (!near) return ::testing::AssertionFailure() << problem.BlockName(block) << ": "
                                                     << near.message();
  }
  return ::testing::AssertionSuccess();
}

// subsets: block lists as CostAndGradient takes them (empty: all blocks; a block may repeat).
inline ::testing::AssertionResult GradientMatchesJtr(
    const FitProblem& problem, const Eigen::VectorXd& theta,
    const std::vector<std::vector<int>>& subsets, const TermCheckTolerances& tolerances = {}) {
  const int P = problem.NumParameters();
  for (const std::vector<int>& blocks : subsets) {
    std::ostringstream which;
    which << "blocks {";
    for (int b : blocks) which << ' ' << b;
    which << " }: ";
    double cost = 0.0, cost_jtr = 0.0;
    Eigen::VectorXd gradient(P), gradient_jtr(P);
    if (!problem.CostAndGradient(blocks, theta.data(), &cost, gradient.data()) ||
        !problem.FitProblem::CostAndGradient(blocks, theta.data(), &cost_jtr,
                                             gradient_jtr.data())) {
      return ::testing::AssertionFailure() << which.str() << "CostAndGradient failed";
    }
    // The cost from the residuals alone, independent of either gradient path.
    std::vector<int> chosen = blocks;
    if (chosen.empty()) {
      for (int b = 0; b < problem.NumBlocks(); ++b) chosen.push_back(b);
    }
    double cost_direct = 0.0;
    for (int b : chosen) {
      Eigen::VectorXd r(problem.BlockSize(b));
      if (!problem.EvaluateBlock(b, theta.data(), r.data(), nullptr)) {
        return ::testing::AssertionFailure() << which.str() << "EvaluateBlock failed";
      }
      cost_direct += 0.5 * r.squaredNorm();
    }
    if (!(std::abs(cost - cost_direct) <= tolerances.cost * std::abs(cost_direct)) ||
        !(std::abs(cost_jtr - cost_direct) <= tolerances.cost * std::abs(cost_direct))) {
      return ::testing::AssertionFailure()
             << which.str() << "cost " << cost << ", J^T r path " << cost_jtr
             << ", from the residuals " << cost_direct;
    }
    const double scale = gradient_jtr.lpNorm<Eigen::Infinity>();
    if (!gradient.allFinite() || scale == 0.0) {
      // A zero J^T r would make the check relative to nothing: pick another theta.
      return ::testing::AssertionFailure() << which.str() << "gradient not finite or J^T r zero";
    }
    Eigen::Index worst = 0;
    const double error = (gradient - gradient_jtr).cwiseAbs().maxCoeff(&worst);
    if (!(error <= tolerances.gradient * scale)) {
      return ::testing::AssertionFailure()
             << which.str() << "gradient[" << worst << "] = " << gradient[worst] << ", J^T r "
             << gradient_jtr[worst] << " (max |J^T r| " << scale << ", tol "
             << tolerances.gradient << ")";
    }
  }
  return ::testing::AssertionSuccess();
}

}  // namespace diffeoflow::testing
