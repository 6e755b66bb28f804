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

int LatentDynamics::NumMatrixParameters() const {
  const int d = Dim();
  return learnable_ ? d * (d + 1) / 2 : 0;
}

void LatentDynamics::EnableRate(double c, double rho) {
  if (!(c > 0.0 && c <= kMaxRateC) || !(rho > 0.0) || !std::isfinite(rho)) {
    throw std::invalid_argument("LatentDynamics::EnableRate: c must be in (0, 1e6] and rho positive and finite");
  }
  has_rate_ = true;
  log_c_ = std::log(c);
  log_rho_ = std::log(rho);
}

void LatentDynamics::DisableRate() {
  has_rate_ = false;
  log_c_ = 0.0;
  log_rho_ = 0.0;
}

Eigen::VectorXd LatentDynamics::Parameters() const {
  Eigen::VectorXd parameters(NumParameters());
  int k = 0;
  if (learnable_) {
    for (int c = 0; c < Dim(); ++c)
      for (int r = c; r < Dim(); ++r) parameters[k++] = L_(r, c);
  }
  if (has_rate_) {
    parameters[k++] = log_c_;
    parameters[k++] = log_rho_;
  }
  return parameters;
}

void LatentDynamics::SetParameters(const Eigen::Ref<const Eigen::VectorXd>& parameters) {
  if (parameters.size() != NumParameters()) {
    throw std::invalid_argument("LatentDynamics::SetParameters: wrong number of entries");
  }
  int k = 0;
  if (learnable_) {
    for (int c = 0; c < Dim(); ++c)
      for (int r = c; r < Dim(); ++r) L_(r, c) = parameters[k++];
    UpdateA();
  }
  if (has_rate_) {
    log_c_ = parameters[k++];
    log_rho_ = parameters[k++];
  }
}

double LatentDynamics::Rate(const Eigen::Ref<const Eigen::VectorXd>& e, Eigen::VectorXd* de,
                            Eigen::VectorXd* d_parameters) const {
  if (!has_rate_) {
    if (de) de->setZero(e.size());
    if (d_parameters) d_parameters->resize(0);
    return 1.0;
  }
  const double inverse_rho2 = std::exp(-2.0 * log_rho_);
  const double q = e.squaredNorm() * inverse_rho2;
  const double bump = std::exp(log_c_ - 0.5 * q);  // c exp(-|e|^2 / (2 rho^2))
  if (de) *de = (-bump * inverse_rho2) * e;
  if (d_parameters) {
    d_parameters->resize(2);
    (*d_parameters)[0] = bump;      // d/d log c
    (*d_parameters)[1] = bump * q;  // d/d log rho
  }
  return 1.0 + bump;
}

double LatentDynamics::MaxTimeStep() const {
  return MaxTimeStep(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(A_).eigenvalues().maxCoeff());
}

double LatentDynamics::MaxTimeStep(double lambda_max) const {
  return 0.25 / ((1.0 + (has_rate_ ? rate_c() : 0.0)) * lambda_max);
}

Eigen::VectorXd LatentDynamics::PathTimes(const Eigen::Ref<const Eigen::VectorXd>& e0,
                                          const Eigen::Ref<const Eigen::VectorXd>& t,
                                          Eigen::MatrixXd* dtau_de0,
                                          Eigen::MatrixXd* dtau_dparameters) const {
  const int d = Dim();
  const int n = static_cast<int>(t.size());
  const int P = NumParameters();
  const int P_matrix = NumMatrixParameters();
  if (e0.size() != d) throw std::invalid_argument("LatentDynamics::PathTimes: e0 has the wrong size");
  const bool sensitivities = dtau_de0 != nullptr || dtau_dparameters != nullptr;
  if (dtau_de0) dtau_de0->setZero(d, n);
  if (dtau_dparameters) dtau_dparameters->setZero(P, n);
  if (!has_rate_ || n == 0) return t;
  for (int j = 0; j < n; ++j) {
    if (!(t[j] >= (j == 0 ? 0.0 : t[j - 1])) || !std::isfinite(t[j])) {
      throw std::invalid_argument("LatentDynamics::PathTimes: t must be finite, >= 0 and non-decreasing");
    }
  }

  // tau and its sensitivity S = dtau/d(e0, parameters) are integrated
  // together, S by the derivative of each RK4 stage, so that S is exact for
  // the discrete tau.
  const Spectrum spectrum = Decompose(sensitivities);
  const Eigen::MatrixXd& U = spectrum.U;
  const Eigen::VectorXd& lambda = spectrum.lambda;
  const Eigen::VectorXd w0 = U.transpose() * e0;
  const int S_size = d + P;
  Eigen::VectorXd de(d), d_rate(NumRateParameters());
  Eigen::VectorXd u(d);
  // dtau/dt and its partial derivatives at tau: in S's layout (e0, L, rate),
  // with the partial in tau returned separately.
  auto slope = [&](double tau, double* ds_dtau, Eigen::VectorXd* ds_dS) {
    const Eigen::VectorXd decay = (-tau * lambda.array()).exp().matrix();
    u.noalias() = U * decay.cwiseProduct(w0);  // exp(-A tau) e0
    const double s = Rate(u, sensitivities ? &de : nullptr, sensitivities ? &d_rate : nullptr);
    if (!sensitivities) return s;
    *ds_dtau = -de.dot(A_ * u);
    ds_dS->head(d).noalias() = U * decay.cwiseProduct(U.transpose() * de);  // exp(-A tau)^T de
    if (P_matrix > 0) {
      const std::vector<Eigen::MatrixXd> dpropagator = PropagatorDerivatives(tau, spectrum);
      for (int k = 0; k < P_matrix; ++k) (*ds_dS)[d + k] = de.dot(dpropagator[k] * e0);
    }
    ds_dS->tail(NumRateParameters()) = d_rate;
    return s;
  };
  Eigen::VectorXd tau_t(n);
  double tau = 0.0, time = 0.0;
  Eigen::VectorXd S = Eigen::VectorXd::Zero(S_size);
  Eigen::VectorXd k_S[4], stage_S(S_size), partial(S_size);
  for (Eigen::VectorXd& k : k_S) k.resize(S_size);
  const double max_step = MaxTimeStep(lambda.maxCoeff());
  if (!(t[n - 1] / max_step <= static_cast<double>(kMaxPathSteps))) {
    std::ostringstream message;
    message << "the latent rate's path times need more than " << kMaxPathSteps
            << " RK4 steps (c = " << rate_c() << ", max step " << max_step << ")";
    throw NumericalError(message.str());
  }
  for (int j = 0; j < n; ++j) {
    const double span = t[j] - time;
    const int steps = span > 0.0 ? static_cast<int>(std::ceil(span / max_step)) : 0;
    const double h = steps > 0 ? span / steps : 0.0;
    for (int step = 0; step < steps; ++step) {
      double k_tau[4];
      const double offsets[4] = {0.0, 0.5, 0.5, 1.0};
      for (int stage = 0; stage < 4; ++stage) {
        const double stage_tau = stage == 0 ? tau : tau + offsets[stage] * h * k_tau[stage - 1];
        double ds_dtau = 0.0;
        k_tau[stage] = slope(stage_tau, &ds_dtau, &partial);
        if (sensitivities) {
          stage_S = S;
          if (stage > 0) stage_S += (offsets[stage] * h) * k_S[stage - 1];
          k_S[stage] = ds_dtau * stage_S + partial;
        }
      }
      tau += h / 6.0 * (k_tau[0] + 2.0 * k_tau[1] + 2.0 * k_tau[2] + k_tau[3]);
      if (sensitivities) S += (h / 6.0) * (k_S[0] + 2.0 * k_S[1] + 2.0 * k_S[2] + k_S[3]);
    }
    time = t[j];
    tau_t[j] = tau;
    if (dtau_de0) dtau_de0->col(j) = S.head(d);
    if (dtau_dparameters) dtau_dparameters->col(j) = S.tail(P);
  }
  return tau_t;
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

LatentDynamics::Spectrum LatentDynamics::Decompose(bool with_derivatives) const {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(A_);
  Spectrum spectrum{eigen.eigenvectors(), eigen.eigenvalues(), {}};
  if (!with_derivatives) return spectrum;
  spectrum.rotated_derivatives.reserve(NumMatrixParameters());
  for (int k = 0; k < NumMatrixParameters(); ++k) {
    spectrum.rotated_derivatives.push_back(spectrum.U.transpose() * DerivativeOfA(k) * spectrum.U);
  }
  return spectrum;
}

std::vector<Eigen::MatrixXd> LatentDynamics::PropagatorDerivatives(double t) const {
  if (!learnable_) return {};
  return PropagatorDerivatives(t, Decompose(true));
}

std::vector<Eigen::MatrixXd> LatentDynamics::PropagatorDerivatives(double t,
                                                                   const Spectrum& spectrum) const {
  const int d = Dim();
  const Eigen::MatrixXd& U = spectrum.U;
  const Eigen::VectorXd& lambda = spectrum.lambda;
  Eigen::MatrixXd G(d, d);
  for (int i = 0; i < d; ++i) {
    for (int j = 0; j < d; ++j) {
      const double x = -t * (lambda[j] - lambda[i]);
      const double ratio = x == 0.0 ? 1.0 : std::expm1(x) / x;
      G(i, j) = -t * std::exp(-t * lambda[i]) * ratio;
    }
  }
  std::vector<Eigen::MatrixXd> derivatives;
  derivatives.reserve(spectrum.rotated_derivatives.size());
  for (const Eigen::MatrixXd& rotated : spectrum.rotated_derivatives) {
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
  const int P_matrix = latent_.NumMatrixParameters();
  Eigen::MatrixXd forcing(d, P_field), de_dtheta(d, P_field);
  Eigen::VectorXd ds_de, ds_drate;
  for (int i = 0; i < N; ++i) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
    const auto lu = FactorJacobian(J, i, x);
    const Eigen::VectorXd e = out.z.col(i) - z_star;
    const double s = latent_.Rate(e, df_dtheta ? &ds_de : nullptr, df_dtheta ? &ds_drate : nullptr);
    const Eigen::VectorXd g = lu.solve(A * e);
    const Eigen::VectorXd fi = -s * g;
    f->col(i) = fi;
    if (!df_dtheta) continue;
    // dJ/dtheta f + s A (dz/dtheta - dz*/dtheta), then solve with J.
    de_dtheta = out.dz_dtheta.middleRows(d * i, d) - out.dz_dtheta.middleRows(d * N, d);
    forcing.noalias() = s * A * de_dtheta;
    for (int b = 0; b < d; ++b) {
      forcing.noalias() += fi[b] * out.dJ_dtheta.middleRows(d * d * i + d * b, d);
    }
    auto rows = df_dtheta->block(d * i, 0, d, P_field);
    rows = -lu.solve(forcing);
    if (latent_.has_rate()) rows.noalias() -= g * (ds_de.transpose() * de_dtheta);
    for (int k = 0; k < P_matrix; ++k) {
      df_dtheta->block(d * i, P_field + k, d, 1) = -s * lu.solve(latent_.DerivativeOfA(k) * e);
    }
    for (int k = 0; k < latent_.NumRateParameters(); ++k) {
      df_dtheta->block(d * i, P_field + P_matrix + k, d, 1) = -ds_drate[k] * g;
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
  const Eigen::VectorXd tau = latent_.PathTimes(z0 - z_star, t);
  Eigen::MatrixXd latent(d, t.size());
  for (Eigen::Index j = 0; j < t.size(); ++j) {
    latent.col(j) = z_star + latent_.Propagator(tau[j]) * (z0 - z_star);
  }
  return inverse(latent);
}

}  // namespace diffeoflow
