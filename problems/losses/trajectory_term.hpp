#pragma once
// The trajectory loss R3 (docs/design.md §2.1, §2.2), one block per demonstration i
// ("trajectory[k]"): the closed-form rollout from its first point, compared at its time stamps,
//
//   r_ij = scale (x_hat_i(t_j) - x_ij),   x_hat_i(t) = d^-1( z* + exp(-A t) (d(x_i0) - z*) )
//
// with scale 1 for R3 alone and sqrt(trajectory_weight) beside a velocity or latent loss, and
// the last sample's residual scaled by sqrt(1 + goal_weight) on top, so that the cost adds
// goal_weight scale^2/2 |x_hat_i(t_end) - x_i,end|^2: the end of a demonstration sits at the
// goal, and a latent rate matched to the whole path can leave the rollout short of it there.
//
// Jacobian: differentiating d(x_hat) = w = z* + exp(-A t)(z0 - z*) implicitly,
//   dR3/dtheta = J(x_hat)^-1 ( dz* + exp(-A t)(dz0 - dz*) - dz(x_hat) )
//   dR3/dl_k   = J(x_hat)^-1 ( d exp(-A t)/dl_k (z0 - z*) )     (learnable A)
// with d exp(-A t)/dl_k from LatentDynamics::PropagatorDerivatives. No reverse mode (there is
// no adjoint of the Newton inverse): its gradient is J^T r.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "integrators/flow.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class TrajectoryTerm final : public ResidualTerm {
 public:
  // flow must outlive the term.
  TrajectoryTerm(std::vector<Demonstration> demos, Eigen::VectorXd goal, const Flow& flow,
                 double scale, double goal_weight);

  int NumBlocks() const override { return static_cast<int>(demos_.size()); }
  int BlockSize(int block) const override;
  std::string BlockName(int block, int global_block) const override;
  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;

 private:
  std::vector<Demonstration> demos_;
  Eigen::VectorXd goal_;
  const Flow& flow_;
  double scale_;
  double goal_weight_;
};

}  // namespace diffeoflow
