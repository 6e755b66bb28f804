#include "problems/model/natural_gradient_system.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

LatentDynamics::LatentDynamics(int dim)
    : L_(Eigen::MatrixXd::Zero(dim, dim)), A_(Eigen::MatrixXd::Identity(dim, dim)) {}

LatentDynamics::LatentDynamics(const Eigen::MatrixXd& L, double eps)
    : L_(L), eps_(eps), learnable_(true) {
  if (L.rows() != L.cols() || !L.isLowerTriangular()) {
    throw std::invalid_argument("LatentDynamics: L must be square and lower triangular");
  }
  if (!(eps > 0.0)) throw std::invalid_argument("LatentDynamics: eps must be positive");
  UpdateA();
}

void LatentDynamics::UpdateA() {
  const int d = static_cast<int>(L_.rows());
  A_ = L_ * L_.transpose() + eps_ * Eigen::MatrixXd::Identity(d, d);
}

int LatentDynamics::NumParameters() const {
  const int d = Dim();
  return learnable_ ? d * (d + 1) / 2 : 0;
}

Eigen::VectorXd LatentDynamics::Parameters() const {
  Eigen::VectorXd l(NumParameters());
  if (!learnable_) return l;
  int k = 0;
  for (int c = 0; c < Dim(); ++c)
    for (int r = c; r < Dim(); ++r) l[k++] = L_(r, c);
  return l;
}

void LatentDynamics::SetParameters(const Eigen::Ref<const Eigen::VectorXd>& l_entries) {
  if (l_entries.size() != NumParameters()) {
    throw std::invalid_argument("LatentDynamics::SetParameters: wrong number of entries");
  }
  if (!learnable_) return;
  int k = 0;
  for (int c = 0; c < Dim(); ++c)
    for (int r = c; r < Dim(); ++r) L_(r, c) = l_entries[k++];
  UpdateA();
}

Eigen::MatrixXd LatentDynamics::DerivativeOfA(int k) const {
  const int d = Dim();
  int index = 0;
  for (int c = 0; c < d; ++c) {
    for (int r = c; r < d; ++r, ++index) {
      if (index != k) continue;
      // A = L L^T: dA/dL_rc = E_rc L^T + L E_cr.
      Eigen::MatrixXd E = Eigen::MatrixXd::Zero(d, d);
      E(r, c) = 1.0;
      return E * L_.transpose() + L_ * E.transpose();
    }
  }
  throw std::out_of_range("LatentDynamics::DerivativeOfA: no parameter " + std::to_string(k));
}

Eigen::MatrixXd LatentDynamics::Propagator(double t) const {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(A_);
  const Eigen::VectorXd decay = (-t * eigen.eigenvalues().array()).exp().matrix();
  return eigen.eigenvectors() * decay.asDiagonal() * eigen.eigenvectors().transpose();
}

std::vector<Eigen::MatrixXd> LatentDynamics::PropagatorDerivatives(double t) const {
  std::vector<Eigen::MatrixXd> derivatives;
  if (!learnable_) return derivatives;
  const int d = Dim();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(A_);
  const Eigen::MatrixXd& U = eigen.eigenvectors();
  const Eigen::VectorXd& lambda = eigen.eigenvalues();
  Eigen::MatrixXd G(d, d);
  for (int i = 0; i < d; ++i) {
    for (int j = 0; j < d; ++j) {
      const double x = -t * (lambda[j] - lambda[i]);
      const double ratio = x == 0.0 ? 1.0 : std::expm1(x) / x;
      G(i, j) = -t * std::exp(-t * lambda[i]) * ratio;
    }
  }
  derivatives.reserve(NumParameters());
  for (int k = 0; k < NumParameters(); ++k) {
    const Eigen::MatrixXd rotated = U.transpose() * DerivativeOfA(k) * U;
    derivatives.push_back(U * G.cwiseProduct(rotated) * U.transpose());
  }
  return derivatives;
}

NaturalGradientSystem::NaturalGradientSystem(const VectorField& field, const Flow& flow,
                                             const Eigen::VectorXd& goal,
                                             const LatentDynamics& latent)
    : field_(field), flow_(flow), goal_(goal), latent_(latent) {
  if (goal.size() != field.Dim() || latent.Dim() != field.Dim()) {
    throw std::invalid_argument("NaturalGradientSystem: goal, field and A dimensions differ");
  }
}

int NaturalGradientSystem::NumParameters() const {
  return field_.NumParameters() + latent_.NumParameters();
}

bool IsSingularJacobian(const Eigen::MatrixXd& J, double det) {
  const double scale = std::pow(J.cwiseAbs().maxCoeff(), static_cast<double>(J.rows()));
  return !std::isfinite(det) || std::abs(det) <= 1e-14 * scale;
}

namespace {

// x with the goal appended as the last column, so one flow call gives z*.
Eigen::MatrixXd WithGoal(const Eigen::Ref<const Eigen::MatrixXd>& x, const Eigen::VectorXd& goal) {
  Eigen::MatrixXd points(x.rows(), x.cols() + 1);
  points.leftCols(x.cols()) = x;
  points.col(x.cols()) = goal;
  return points;
}

Eigen::PartialPivLU<Eigen::MatrixXd> FactorJacobian(const Eigen::MatrixXd& J, int point,
                                                     const Eigen::MatrixXd& x) {
  Eigen::PartialPivLU<Eigen::MatrixXd> lu(J);
  const double det = lu.determinant();
  if (IsSingularJacobian(J, det)) {
    std::ostringstream message;
    message << "the Jacobian of d is singular (det J = " << det << ") at point " << point
            << " (x = " << x.col(point).transpose() << "): the map folds there";
    throw NumericalError(message.str());
  }
  return lu;
}

}  // namespace

Eigen::MatrixXd NaturalGradientSystem::Velocity(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  Eigen::MatrixXd f;
  VelocityAndSensitivities(x, &f, nullptr);
  return f;
}

void NaturalGradientSystem::VelocityAndSensitivities(const Eigen::Ref<const Eigen::MatrixXd>& x,
                                                     Eigen::MatrixXd* f,
                                                     Eigen::MatrixXd* df_dtheta) const {
  const int d = Dim();
  const int N = static_cast<int>(x.cols());
  const int P_field = field_.NumParameters();
  const Eigen::MatrixXd points = WithGoal(x, goal_);
  FlowRequest request;
  request.jacobian = true;
  request.parameter_sensitivities = df_dtheta != nullptr;
  FlowOutputs out;
  flow_.Evaluate(field_, points, request, &out);

  const Eigen::MatrixXd& A = latent_.A();
  const Eigen::VectorXd z_star = out.z.col(N);
  f->resize(d, N);
  if (df_dtheta) df_dtheta->setZero(d * N, NumParameters());
  Eigen::MatrixXd forcing(d, P_field);
  for (int i = 0; i < N; ++i) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
    const auto lu = FactorJacobian(J, i, x);
    const Eigen::VectorXd e = out.z.col(i) - z_star;
    const Eigen::VectorXd fi = -lu.solve(A * e);
    f->col(i) = fi;
    if (!df_dtheta) continue;
    // dJ/dtheta f + A (dz/dtheta - dz*/dtheta), then solve with J.
    forcing.noalias() = A * (out.dz_dtheta.middleRows(d * i, d) - out.dz_dtheta.middleRows(d * N, d));
    for (int b = 0; b < d; ++b) {
      forcing.noalias() += fi[b] * out.dJ_dtheta.middleRows(d * d * i + d * b, d);
    }
    df_dtheta->block(d * i, 0, d, P_field) = -lu.solve(forcing);
    for (int k = 0; k < latent_.NumParameters(); ++k) {
      df_dtheta->block(d * i, P_field + k, d, 1) = -lu.solve(latent_.DerivativeOfA(k) * e);
    }
  }
}

Eigen::MatrixXd NaturalGradientSystem::Rollout(const Eigen::VectorXd& x0, const Eigen::VectorXd& t,
                                               const InverseMap& inverse) const {
  const int d = Dim();
  FlowRequest request;
  request.jacobian = false;
  FlowOutputs out;
  Eigen::MatrixXd points(d, 2);
  points.col(0) = x0;
  points.col(1) = goal_;
  flow_.Evaluate(field_, points, request, &out);
  const Eigen::VectorXd z0 = out.z.col(0);
  const Eigen::VectorXd z_star = out.z.col(1);
  Eigen::MatrixXd latent(d, t.size());
  for (Eigen::Index j = 0; j < t.size(); ++j) {
    latent.col(j) = z_star + latent_.Propagator(t[j]) * (z0 - z_star);
  }
  return inverse(latent);
}

}  // namespace diffeoflow
