#include "problems/model/learned_system.hpp"

#include <cmath>
#include <sstream>

#include "integrators/base/errors.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

LearnedSystem LearnedSystem::Load(const std::string& path) {
  return LearnedSystem(Model::Load(path));
}

LearnedSystem::LearnedSystem(Model model)
    : model_(std::move(model)),
      flow_(MakeFlow(model_.flow, 1)),
      point_evaluator_(flow_->NewPointEvaluator(*model_.field)),
      z_star_(Dim()),
      z_(Dim()),
      e_(Dim()),
      J_(Dim(), Dim()),
      lu_(Dim()) {
  // A model made in code may have no normalisation; only data-unit queries need it.
  if (model_.normalisation.min.size() == Dim() && model_.normalisation.max.size() == Dim()) {
    range_ = model_.normalisation.max - model_.normalisation.min;
  }
  x_norm_.resize(Dim());
  Map(model_.goal.data(), z_star_.data());
}

void LearnedSystem::Map(const double* x, double* z, double* J) {
  point_evaluator_->Evaluate(x, z, J);
}

void LearnedSystem::VelocityInDataUnits(const double* x_data, double* f_data) {
  const int d = Dim();
  if (range_.size() != d) throw InputError("the model has no normalisation: no data units to query in");
  const Eigen::Map<const Eigen::VectorXd> x(x_data, d);
  x_norm_.array() = (x - model_.normalisation.min).array() / range_.array() - 0.5;
  Velocity(x_norm_.data(), f_data);
  Eigen::Map<Eigen::VectorXd>(f_data, d).array() *= range_.array();
}

void LearnedSystem::Velocity(const double* x, double* f) {
  const int d = Dim();
  Map(x, z_.data(), J_.data());
  z_ -= z_star_;
  e_.noalias() = model_.latent.Rate(z_) * model_.latent.A() * z_;
  Eigen::Map<Eigen::VectorXd> velocity(f, d);
  if (d == 2) {
    // Closed-form 2x2 inverse: the common case, and cheaper than an LU.
    const double det = J_(0, 0) * J_(1, 1) - J_(0, 1) * J_(1, 0);
    if (IsSingularJacobian(J_, det)) {
      std::ostringstream message;
      message << "the Jacobian of d is singular (det J = " << det << ") at x = (" << x[0] << ", "
              << x[1] << ")";
      throw NumericalError(message.str());
    }
    velocity[0] = -(J_(1, 1) * e_[0] - J_(0, 1) * e_[1]) / det;
    velocity[1] = -(-J_(1, 0) * e_[0] + J_(0, 0) * e_[1]) / det;
    return;
  }
  lu_.compute(J_);
  if (IsSingularJacobian(J_, lu_.determinant())) {
    throw NumericalError("the Jacobian of d is singular at the queried state");
  }
  velocity.noalias() = -lu_.solve(e_);
}

}  // namespace diffeoflow
