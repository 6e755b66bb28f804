#pragma once
// The three losses of docs/design.md §2 on a set of demonstrations, as one
// FitProblem over theta = [field parameters, latent parameters (L of A)].
//
//   velocity   (R1)  r_i  = xdot_i - f(x_i),   f = -J^-1 A (d(x) - z*)
//   latent     (R2)  r_i  = J(x_i) xdot_i + A (d(x_i) - z*)
//   trajectory (R3)  r_ij = x_hat_i(t_j) - x_ij,
//                    x_hat_i(t) = d^-1( z* + exp(-A t) (d(x_i0) - z*) )
// plus, when tikhonov > 0, the block sqrt(tikhonov) theta_field, so that
//   C(theta) = 1/2 sum |r|^2 + tikhonov/2 |theta_field|^2
// (sums, not means: tikhonov scales with the number of points).
//
// Derivatives come from the flow's sensitivities:
//   dR1/dtheta = -df/dtheta                         (NaturalGradientSystem)
//   dR2/dtheta = dJ/dtheta xdot + A (dz - dz*) + dA e
//   dR3/dtheta = J(x_hat)^-1 ( dz* + exp(-A t)(dz0 - dz*) - dz(x_hat) )
//   dR3/dl_k   = J(x_hat)^-1 ( d exp(-A t)/dl_k (z0 - z*) )     (learnable A)
// where the last lines differentiate d(x_hat) = w; d exp(-A t)/dl_k is
// LatentDynamics::PropagatorDerivatives.
//
// Combined objective: with loss = velocity (or latent) and trajectory_weight
// w3 > 0, R3 joins with weight w3,
//   C = 1/2 sum |r1|^2 + w3/2 sum |r3|^2 (+ the terms below),
// as trajectory blocks of their own beside the data blocks. goal_weight wg
// adds wg/2 |r3_i,end|^2 per demonstration i (its last sample) on top.
//
// Gradient of R1 by reverse mode (CostAndGradient, when the loss is
// velocity and the flow has a reverse mode, Flow::HasAdjoint, as
// ExplicitRkFlow does): no dz/dtheta, dJ/dtheta. With
// e_i = z_i - z*, u_i = A e_i, g_i = J_i^-1 u_i, f_i = -g_i, r_i = xdot_i - f_i
// and C = 1/2 sum_i |r_i|^2 (+ tikhonov/2 |theta_field|^2):
//   g_bar_i = dC/dg_i = r_i                      (r = xdot + g)
//   u_bar_i = J_i^-T g_bar_i                     (dg = J^-1 (du - dJ g))
//   J_bar_i = -u_bar_i g_i^T
//   e_bar_i = A^T u_bar_i
//   z_bar_i = e_bar_i,   z*_bar = -sum_i e_bar_i
//   A_bar   = sum_i u_bar_i e_i^T,   dC/dl_k = <A_bar, dA/dl_k>  (learnable A)
//   dC/dtheta_field = sum_i (dz_i/dtheta)^T z_bar_i + (dJ_i/dtheta)^T J_bar_i
//                     + (dz*/dtheta)^T z*_bar + (the quadratic block's J^T r)
// computed by Flow::FusedAdjoint: z* first (one point), then per
// point one forward sweep, the cotangent above from that sweep's z_i, J_i,
// and the reverse sweep, so no dz/dtheta, dJ/dtheta ((d + d^2) x P per
// point) is formed or stored and the forward sweep runs once; then z*_bar
// through Adjoint for the goal alone. For a field with batched kernels
// (MlpField) the flow runs these sweeps on blocks of points
// (ExplicitRkFlow::Options::batch_points) with the cotangent still formed
// point by point between them. Threads: the flow's NumThreads(), over
// points; the result is bit-identical for any thread count (per-point costs
// and cotangent parts are summed in point order).
// Other losses and flows use FitProblem's default J^T r.
//
// Off-data regularisation (problems/losses/collocation.hpp), with c = N / n:
//   smoothness  dv_weight c/2 sum_k |DV(s_k)|_F^2 + v_weight c/2 sum_k |V(s_k)|^2
//   barrier     barrier_weight c/2 sum_k max(0, det_floor - det J(s_k))^2
// (the barrier's s_k: the layout's points and extra ones, see
// DemonstrationFitOptions). For a linear field the smoothness term is quadratic in W and joins the
// Tikhonov term in ONE block, "quadratic": with Q the collocation Gram
// (SmoothnessGram) and tikhonov I + Q = L L^T (Cholesky; a symmetric
// eigendecomposition if that fails), its residuals are the d x m matrix
// W^T L, so 1/2 |W^T L|_F^2 = tikhonov/2 |W|^2 + 1/2 sum_c W_c^T Q W_c, at
// the Tikhonov block's cost (P rows) and without running the flow. For other
// fields the quadratic block is sqrt(tikhonov) theta_field and the
// smoothness term has blocks of its own (rows sqrt(dv_weight c) DV(s_k) and
// sqrt(v_weight c) V(s_k), Jacobians from the field's ParameterJacobian).
// The barrier's blocks run the flow with sensitivities at their points.
// In the adjoint gradient the smoothness blocks use the field's
// AccumulateParameterGradient (v_bar = v_weight c V, DV_bar = dv_weight c DV)
// and the barrier adds J_bar = -barrier_weight c max(0, det_floor - det J)
// cof(J) at its points to the same Adjoint call.
//
// Blocks, in order: data (R1 and R2 split the stacked points into chunks of
// points_per_block), "trajectory[k]" (one per demonstration, for R3 alone or
// with trajectory_weight > 0), "quadratic" (when
// tikhonov > 0 or a linear field has smoothness weights), "smoothness[k]"
// (fields that are not linear), "barrier[k]"; collocation blocks hold
// points_per_block points each. Each block evaluates the flow on its own
// points (and the goal), so blocks are independent and Ceres may evaluate
// them concurrently: give the problem a single-threaded flow when the solver
// uses several threads.
#include <array>
#include <Eigen/Core>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "integrators/base/enum_names.hpp"
#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/losses/fit_problem.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

enum class Loss { kVelocity, kLatent, kTrajectory };
template <>
struct EnumNames<Loss> {
  static constexpr std::string_view kWhat = "loss";
  static constexpr std::array<std::pair<Loss, std::string_view>, 3> kValues = {
      {{Loss::kVelocity, "velocity"}, {Loss::kLatent, "latent"}, {Loss::kTrajectory, "trajectory"}}};
};

struct DemonstrationFitOptions {
  Loss loss = Loss::kVelocity;
  // Weight of R3 added to a velocity or latent loss (0: none; must be 0 when
  // loss is trajectory, whose R3 has weight 1).
  double trajectory_weight = 0.0;
  // Extra weight of each demonstration's last sample in R3 (its residual is
  // scaled by sqrt(1 + goal_weight)): the end of a demonstration sits at the
  // goal, and a latent rate matched to the whole path can leave the rollout
  // short of it at the demonstration's end time.
  double goal_weight = 0.0;
  int points_per_block = 64;  // R1, R2
  double tikhonov = 0.0;      // weight of |theta_field|^2 / 2
  CollocationOptions collocation;  // off-data regularisation (inactive by default)
  // The barrier's points: the collocation layout's and extra_barrier_points
  // (d x n_extra, e.g. where a fitted map was found below det_floor), all
  // with the layout's scale c = N / n. The smoothness term stays on the
  // layout.
  Eigen::MatrixXd extra_barrier_points;
};

class DemonstrationFitProblem : public FitProblem {
 public:
  // Keeps a clone of field (its parameters are the starting point, see
  // InitialParameters) and a reference to flow, which must outlive it.
  DemonstrationFitProblem(const DemonstrationSet& demonstrations, const VectorField& field,
                          const Flow& flow, const LatentDynamics& latent,
                          const DemonstrationFitOptions& options);

  int NumParameters() const override;
  int NumBlocks() const override;
  int BlockSize(int block) const override;
  std::string BlockName(int block) const override;
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian_row_major) const override;
  // Velocity loss through a flow with a reverse mode (Flow::HasAdjoint):
  // the adjoint gradient above;
  // otherwise FitProblem::CostAndGradient. Returns false (never throws for
  // numerical trouble) on a singular J, a failed flow or a non-finite result.
  bool CostAndGradient(const std::vector<int>& blocks, const double* theta, double* cost,
                       double* gradient) const override;

  // theta of the field and latent dynamics given to the constructor.
  Eigen::VectorXd InitialParameters() const;
  int NumFieldParameters() const { return field_->NumParameters(); }

 private:
  enum class BlockKind { kData, kTrajectory, kQuadratic, kSmoothness, kBarrier };
  struct Block {
    BlockKind kind;
    int begin;  // first data point (kData), demonstration (kTrajectory) or collocation point
    int count;  // points (kQuadratic: 0)
  };
  struct PointRange {
    int begin;
    int count;
  };

  PointRange Range(int block) const { return {blocks_[block].begin, blocks_[block].count}; }
  int SmoothnessRowsPerPoint() const;
  void EvaluateQuadratic(const double* theta, double* residuals, Eigen::MatrixXd* jacobian) const;
  void EvaluateSmoothness(const PointRange& range, const VectorField& field, double* residuals,
                          Eigen::MatrixXd* jacobian) const;
  void EvaluateBarrier(const PointRange& range, const VectorField& field, double* residuals,
                       Eigen::MatrixXd* jacobian) const;
  void EvaluateVelocity(const PointRange& range, const VectorField& field,
                        const LatentDynamics& latent, double* residuals,
                        Eigen::MatrixXd* jacobian) const;
  void EvaluateLatent(const PointRange& range, const VectorField& field,
                      const LatentDynamics& latent, double* residuals,
                      Eigen::MatrixXd* jacobian) const;
  // The velocity loss's adjoint gradient (see header comment); chosen
  // holds block indices of any kind.
  bool VelocityCostAndGradientAdjoint(const std::vector<int>& chosen, const double* theta,
                                      double* cost, double* gradient) const;
  void EvaluateTrajectory(int demo, const VectorField& field, const LatentDynamics& latent,
                          double* residuals, Eigen::MatrixXd* jacobian) const;

  std::unique_ptr<VectorField> field_;
  const Flow& flow_;
  LatentDynamics latent_;
  DemonstrationFitOptions options_;
  Eigen::VectorXd goal_;
  Eigen::MatrixXd x_;      // d x N stacked positions
  Eigen::MatrixXd x_dot_;  // d x N stacked velocities
  std::vector<Demonstration> demos_;
  std::vector<Block> blocks_;
  Eigen::MatrixXd collocation_points_;  // d x n
  Eigen::MatrixXd barrier_points_;      // d x n_barrier (see DemonstrationFitOptions)
  double collocation_scale_ = 0.0;      // c = N / n
  // The quadratic block's factor: L (m x m) for a linear field with
  // smoothness weights; empty for sqrt(tikhonov) theta_field.
  Eigen::MatrixXd quadratic_factor_;
};

}  // namespace diffeoflow
