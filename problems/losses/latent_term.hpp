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
#include <utility>

#include "integrators/flow.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class LatentTerm final : public DemonstrationPointTerm {
 public:
  // x, x_dot: d x N stacked positions and velocities. flow must outlive the term.
  LatentTerm(Eigen::MatrixXd x, Eigen::MatrixXd x_dot, Eigen::VectorXd goal, const Flow& flow,
             int points_per_block)
      : DemonstrationPointTerm("latent", std::move(x), std::move(x_dot), std::move(goal), flow,
                               points_per_block) {}

  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;
};

}  // namespace diffeoflow
