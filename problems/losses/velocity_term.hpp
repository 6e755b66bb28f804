#pragma once
// The velocity loss R1 (docs/design.md §2.1, §2.3) on N stacked demonstration points:
//
//   r_i = xdot_i - f(x_i),   f = -J^-1 A (d(x) - z*),   z* = d(x*)
//
// in blocks of points_per_block consecutive points ("velocity[k]").
//
// Jacobian by forward sensitivities (NaturalGradientSystem::VelocityAndSensitivities):
//   dR1/dtheta = -df/dtheta
//
// Gradient by reverse mode (PointCotangentGradient, for a flow with Flow::HasAdjoint): no
// dz/dtheta, dJ/dtheta. With e_i = z_i - z*, u_i = A e_i, g_i = J_i^-1 u_i, f_i = -g_i,
// r_i = xdot_i - f_i and C = 1/2 sum_i |r_i|^2:
//   g_bar_i = dC/dg_i = r_i                      (r = xdot + g)
//   u_bar_i = J_i^-T g_bar_i                     (dg = J^-1 (du - dJ g))
//   J_bar_i = -u_bar_i g_i^T
//   e_bar_i = A^T u_bar_i
//   z_bar_i = e_bar_i,   z*_bar = -sum_i e_bar_i
//   A_bar   = sum_i u_bar_i e_i^T,   dC/dl_k = <A_bar, dA/dl_k>  (learnable A)
//   dC/dtheta_field = sum_i (dz_i/dtheta)^T z_bar_i + (dJ_i/dtheta)^T J_bar_i
//                     + (dz*/dtheta)^T z*_bar
// The sweep evaluates z* first (one point), so that each point's cotangent above is formed
// from the flow's z_i, J_i right after that point's forward sweep inside Flow::FusedAdjoint:
// no dz/dtheta, dJ/dtheta ((d + d^2) x P per point) is formed or stored and the forward
// sweep runs once. Finish sends z*_bar through Adjoint for the goal alone and adds the
// latent parameters' <A_bar, dA/dl_k>; A_bar and z*_bar are summed in point order, so the
// result is the same bits for any thread count. For a field with batched kernels (MlpField)
// the flow runs the sweeps on blocks of points (ExplicitRkFlow::Options::batch_points) with
// the cotangent still formed point by point between them.
#include <Eigen/Core>
#include <memory>
#include <utility>
#include <vector>

#include "integrators/flow.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class VelocityTerm final : public DemonstrationPointTerm, public PointCotangentGradient {
 public:
  // x, x_dot: d x N stacked positions and velocities. flow must outlive the term.
  VelocityTerm(Eigen::MatrixXd x, Eigen::MatrixXd x_dot, Eigen::VectorXd goal, const Flow& flow,
               int points_per_block)
      : DemonstrationPointTerm("velocity", std::move(x), std::move(x_dot), std::move(goal), flow,
                               points_per_block) {}

  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;
  const PointCotangentGradient* AsPointCotangentGradient() const override { return this; }

  const PointBlocks& BlockPoints() const override { return x_; }
  std::unique_ptr<PointSweep> NewSweep(const std::vector<int>& blocks, const TermInput& input,
                                       int num_threads) const override;

 private:
  class Sweep;
};

}  // namespace diffeoflow
