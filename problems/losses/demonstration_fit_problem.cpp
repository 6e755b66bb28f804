#include "problems/losses/demonstration_fit_problem.hpp"

#include <cmath>
#include <memory>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/losses/barrier_term.hpp"
#include "problems/losses/latent_term.hpp"
#include "problems/losses/quadratic_term.hpp"
#include "problems/losses/smoothness_term.hpp"
#include "problems/losses/trajectory_term.hpp"
#include "problems/losses/velocity_term.hpp"

namespace diffeoflow {

DemonstrationFitProblem::DemonstrationFitProblem(const DemonstrationSet& demonstrations,
                                                 const VectorField& field, const Flow& flow,
                                                 const LatentDynamics& latent,
                                                 const DemonstrationFitOptions& options)
    : TermSumProblem(field, latent, flow, /*reverse_mode=*/options.loss == Loss::kVelocity) {
  if (demonstrations.Dim() != field.Dim()) {
    throw InputError("the field's dimension (" + std::to_string(field.Dim()) +
                     ") differs from the demonstrations' (" +
                     std::to_string(demonstrations.Dim()) + ")");
  }
  if (options.points_per_block < 1) throw InputError("points_per_block must be at least 1");
  if (!(options.tikhonov >= 0.0)) throw InputError("tikhonov must be non-negative");
  if (!(options.trajectory_weight >= 0.0) || !std::isfinite(options.trajectory_weight)) {
    throw InputError("trajectory_weight must be finite and non-negative");
  }
  if (!(options.goal_weight >= 0.0) || !std::isfinite(options.goal_weight)) {
    throw InputError("goal_weight must be finite and non-negative");
  }
  if (options.loss == Loss::kTrajectory && options.trajectory_weight > 0.0) {
    throw InputError("trajectory_weight adds R3 to the velocity or latent loss; with loss = "
                     "trajectory leave it at 0");
  }
  options.collocation.Validate();
  const Eigen::MatrixXd x = demonstrations.StackedPositions();
  const int N = static_cast<int>(x.cols());
  if (options.loss == Loss::kVelocity) {
    AddTerm(std::make_unique<VelocityTerm>(x, demonstrations.StackedVelocities(),
                                           demonstrations.goal, flow, options.points_per_block));
  } else if (options.loss == Loss::kLatent) {
    AddTerm(std::make_unique<LatentTerm>(x, demonstrations.StackedVelocities(),
                                         demonstrations.goal, flow, options.points_per_block));
  }
  if (options.loss == Loss::kTrajectory || options.trajectory_weight > 0.0) {
    // R3 alone has weight 1; added to another loss, trajectory_weight.
    const double scale =
        options.loss == Loss::kTrajectory ? 1.0 : std::sqrt(options.trajectory_weight);
    AddTerm(std::make_unique<TrajectoryTerm>(demonstrations.demos, demonstrations.goal, flow,
                                             scale, options.goal_weight));
  }

  const CollocationOptions& collocation = options.collocation;
  // The one type test of the problem: only a field linear in its parameters has the
  // closed-form quadratic smoothness term (docs/design.md §6.1).
  const auto* linear = dynamic_cast<const LinearField*>(&this->field());
  Eigen::MatrixXd collocation_points;
  double c = 0.0;
  if (collocation.IsActive()) {
    collocation_points = CollocationPoints(field.Dim(), collocation);
    c = static_cast<double>(N) / static_cast<double>(collocation_points.cols());
  }
  const bool smoothness_in_quadratic = linear != nullptr && collocation.HasSmoothness();
  if (smoothness_in_quadratic) {
    AddTerm(QuadraticTerm::LinearSmoothness(*linear, collocation_points, collocation, c,
                                            options.tikhonov));
  } else if (options.tikhonov > 0.0) {
    AddTerm(QuadraticTerm::Tikhonov(field.NumParameters(), options.tikhonov));
  }
  if (collocation.HasSmoothness() && !smoothness_in_quadratic) {
    AddTerm(std::make_unique<SmoothnessTerm>(collocation_points, collocation, c,
                                             options.points_per_block));
  }
  if (collocation.HasBarrier()) {
    const Eigen::MatrixXd& extra = options.extra_barrier_points;
    if (extra.cols() > 0 && extra.rows() != field.Dim()) {
      throw InputError("extra barrier points have " + std::to_string(extra.rows()) +
                       " rows; the state dimension is " + std::to_string(field.Dim()));
    }
    const int n_collocation = static_cast<int>(collocation_points.cols());
    Eigen::MatrixXd barrier_points(field.Dim(), n_collocation + extra.cols());
    barrier_points.leftCols(n_collocation) = collocation_points;
    // Without extra points `extra` is 0 x 0, not d x 0: assigning it to the
    // empty block breaks Eigen's size check (an assertion, found under the
    // asan preset).
    if (extra.cols() > 0) barrier_points.rightCols(extra.cols()) = extra;
    AddTerm(std::make_unique<BarrierTerm>(std::move(barrier_points), collocation, c, flow,
                                          options.points_per_block));
  }
}

}  // namespace diffeoflow
