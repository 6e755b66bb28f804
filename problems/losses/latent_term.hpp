#pragma once
// The latent loss R2 (docs/design.md §2.1) on N stacked demonstration points:
//
//   r_i = J(x_i) xdot_i + A (d(x_i) - z*),   z* = d(x*)
//
// in blocks of points_per_block consecutive points ("latent[k]"). It is J times R1, without
// J^-1. Jacobian by forward sensitivities, with e = z - z*:
//   dR2/dtheta = dJ/dtheta xdot + A (dz - dz*) + dA e
// No reverse mode: its gradient is J^T r of its block Jacobian.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "integrators/flow.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class LatentTerm final : public ResidualTerm {
 public:
  // x, x_dot: d x N stacked positions and velocities. flow must outlive the term.
  LatentTerm(Eigen::MatrixXd x, Eigen::MatrixXd x_dot, Eigen::VectorXd goal, const Flow& flow,
             int points_per_block);

  int NumBlocks() const override { return static_cast<int>(blocks_.size()); }
  int BlockSize(int block) const override;
  std::string BlockName(int block, int global_block) const override;
  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;

 private:
  Eigen::MatrixXd x_;      // d x N
  Eigen::MatrixXd x_dot_;  // d x N
  Eigen::VectorXd goal_;
  const Flow& flow_;
  std::vector<PointRange> blocks_;
};

}  // namespace diffeoflow
