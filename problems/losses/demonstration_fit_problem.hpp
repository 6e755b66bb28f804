#pragma once
// The three losses of docs/design.md §2 on a set of demonstrations, as one
// FitProblem over theta = [field parameters, latent parameters (L of A)]:
// a TermSumProblem (problems/losses/term_sum_problem.hpp) of the residual
// terms below, each with its derivation in its own header.
//
//   velocity   (R1)  r_i  = xdot_i - f(x_i),   f = -J^-1 A (d(x) - z*)      VelocityTerm
//   latent     (R2)  r_i  = J(x_i) xdot_i + A (d(x_i) - z*)                 LatentTerm
//   trajectory (R3)  r_ij = x_hat_i(t_j) - x_ij,                            TrajectoryTerm
//                    x_hat_i(t) = d^-1( z* + exp(-A t) (d(x_i0) - z*) )
// plus, when tikhonov > 0, the block sqrt(tikhonov) theta_field, so that
//   C(theta) = 1/2 sum |r|^2 + tikhonov/2 |theta_field|^2                   QuadraticTerm
// (sums, not means: tikhonov scales with the number of points).
//
// Combined objective: with loss = velocity (or latent) and trajectory_weight
// w3 > 0, R3 joins with weight w3,
//   C = 1/2 sum |r1|^2 + w3/2 sum |r3|^2 (+ the terms below),
// as trajectory blocks of their own beside the data blocks. goal_weight wg
// adds wg/2 |r3_i,end|^2 per demonstration i (its last sample) on top.
//
// Off-data regularisation (problems/losses/collocation.hpp), with c = N / n:
//   smoothness  dv_weight c/2 sum_k |DV(s_k)|_F^2 + v_weight c/2 sum_k |V(s_k)|^2   SmoothnessTerm
//   barrier     barrier_weight c/2 sum_k max(0, det_floor - det J(s_k))^2           BarrierTerm
// (the barrier's s_k: the layout's points and extra ones, see
// DemonstrationFitOptions). For a linear field the smoothness term is
// quadratic in W and joins the Tikhonov term in ONE block, "quadratic"
// (QuadraticTerm::LinearSmoothness), without running the flow; for other
// fields it has blocks of its own.
//
// Gradient (CostAndGradient): for the velocity loss through a flow with a
// reverse mode (Flow::HasAdjoint, as ExplicitRkFlow has), the terms' reverse
// modes composed by TermSumProblem: the velocity and barrier points in one
// Flow::FusedAdjoint call, the smoothness blocks by the field's
// AccumulateParameterGradient, the quadratic block in closed form, the
// trajectory blocks by J^T r. The result is bit-identical for any thread
// count. Other losses and flows use FitProblem's default J^T r throughout.
//
// Blocks, in order: data (R1 and R2 split the stacked points into chunks of
// points_per_block), "trajectory[k]" (one per demonstration, for R3 alone or
// with trajectory_weight > 0), "quadratic" (when
// tikhonov > 0 or a linear field has smoothness weights), "smoothness[k]"
// (fields that are not linear), "barrier[k]"; collocation blocks hold
// points_per_block points each; k is the block's index in the problem. Each
// block evaluates the flow on its own points (and the goal), so blocks are
// independent and Ceres may evaluate them concurrently: give the problem a
// single-threaded flow when the solver uses several threads.
#include <array>
#include <Eigen/Core>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/losses/term_sum_problem.hpp"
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

class DemonstrationFitProblem : public TermSumProblem {
 public:
  // Keeps a clone of field (its parameters are the starting point, see
  // InitialParameters) and a reference to flow, which must outlive it.
  // Throws InputError on options that do not fit the demonstrations.
  DemonstrationFitProblem(const DemonstrationSet& demonstrations, const VectorField& field,
                          const Flow& flow, const LatentDynamics& latent,
                          const DemonstrationFitOptions& options);
};

}  // namespace diffeoflow
