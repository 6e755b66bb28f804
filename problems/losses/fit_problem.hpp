#pragma once
// What every solver fits: a nonlinear least-squares problem
//
//   minimise  C(theta) = 1/2 sum_b |r_b(theta)|^2
//
// over one parameter vector theta (P entries), with the residuals split into
// independent blocks r_b (chunks of demonstration points, a Tikhonov block,
// collocation blocks, ...). Blocks are the unit of parallelism for Ceres
// (one CostFunction per block) and of minibatching for Adam.
//
// Storage: EvaluateBlock writes residuals (BlockSize(b) entries) and, when
// non-null, the Jacobian dr_b/dtheta ROW-MAJOR, BlockSize(b) x P, exactly as
// ceres::CostFunction::Evaluate expects jacobians[0].
#include <Eigen/Core>
#include <string>
#include <vector>

namespace diffeoflow {

class FitProblem {
 public:
  virtual ~FitProblem() = default;

  virtual int NumParameters() const = 0;
  virtual int NumBlocks() const = 0;
  virtual int BlockSize(int block) const = 0;
  // A short label for logs, e.g. "velocity[3]" or "tikhonov".
  virtual std::string BlockName(int block) const = 0;

  // Returns false when the residuals are not finite or the underlying flow
  // failed (the solver then rejects the step); never throws for numerical
  // trouble. Thread-safe: blocks may be evaluated concurrently.
  virtual bool EvaluateBlock(int block, const double* theta, double* residuals,
                             double* jacobian_row_major) const = 0;

  // Cost 1/2 sum_{b in blocks} |r_b|^2 and its gradient (P entries,
  // overwritten) over a subset of blocks (all blocks when empty). The
  // default forms J_b^T r_b from EvaluateBlock; problems with an adjoint
  // (the MLP) override it. Returns false as EvaluateBlock does.
  virtual bool CostAndGradient(const std::vector<int>& blocks, const double* theta,
                               double* cost, double* gradient) const;

  // Total residual count and cost at theta over all blocks (no Jacobian).
  int NumResiduals() const;
  bool Cost(const double* theta, double* cost) const;
};

}  // namespace diffeoflow
