#pragma once
// The learned system: the natural gradient system of the latent potential
// P(x) = 1/2 |d(x) - z*|^2_A pulled back through the diffeomorphism d,
//
//   f(x) = -J(x)^-1 A (d(x) - z*),     z* = d(x*),
//
// with J = dd/dx and A symmetric positive definite. In latent coordinates
// z = d(x) it is zdot = -A (z - z*), so the closed-form rollout is
//
//   x(t) = d^-1( z* + exp(-A t) (d(x0) - z*) ).
//
// A is the identity by default; learnable as A = L L^T + eps I with L lower
// triangular, parameterised by its d(d+1)/2 entries in column-major order of
// the lower triangle (L(0,0), L(1,0), ..., L(d-1,0), L(1,1), ...).
//
// Optionally the latent system has a learned rate near the goal,
//
//   zdot = -s(e) A e,   e = z - z*,   s(e) = 1 + c exp(-|e|^2 / (2 rho^2)),
//
// parameterised by log c and log rho (after L's entries). s is a positive
// scalar, so the paths are those of zdot = -A e (and V = |e|^2 still
// decreases along them): only the time along each path changes,
//
//   z(t) = z* + exp(-A tau(t)) e0,   dtau/dt = s(exp(-A tau) e0),  tau(0) = 0,
//
// and as s >= 1, tau(t) >= t: every rollout is at least as far along its
// path as without the rate. Near x* the linearisation has A's spectrum times
// 1 + c, which lets a rollout close in on the goal faster at the end than A
// alone allows without running early further out.
//
// Parameter sensitivities (theta = field parameters, then L's entries when
// learnable, then log c and log rho with the rate), with e = z - z* and
// g = J^-1 A e, f = -s g:
//   df/dtheta = -J^-1 ( dJ/dtheta f + s A (dz/dtheta - dz*/dtheta) + s dA/dtheta e )
//               - g (ds/de (dz/dtheta - dz*/dtheta) + ds/dtheta)
// (from d(J^-1) = -J^-1 dJ J^-1). Storage: f is d x N, df_dtheta is
// (d*N) x P_total with row d*i + a = df_i(a)/dtheta, like FlowOutputs.
#include <Eigen/Core>
#include <cmath>
#include <functional>
#include <memory>
#include <vector>

#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"

namespace diffeoflow {

class LatentDynamics {
 public:
  // The largest rate factor c a model may have, and the most RK4 steps one
  // PathTimes call may take: beyond them integrating tau would take longer
  // than a whole fit, so a model file is refused and a fit step fails instead.
  static constexpr double kMaxRateC = 1e6;
  static constexpr long long kMaxPathSteps = 10'000'000;

  // A = I, not learnable.
  explicit LatentDynamics(int dim);
  // A = L L^T + eps I, learnable; L must be lower triangular.
  LatentDynamics(const Eigen::MatrixXd& L, double eps);

  int Dim() const { return static_cast<int>(A_.rows()); }
  bool learnable() const { return learnable_; }
  double eps() const { return eps_; }
  const Eigen::MatrixXd& A() const { return A_; }
  const Eigen::MatrixXd& L() const { return L_; }
  // Adds the learned rate s(e) with 0 < c <= kMaxRateC and rho > 0 (finite).
  void EnableRate(double c, double rho);
  bool has_rate() const { return has_rate_; }
  // True when the rate is on but c is so small that 1 + c rounds to 1, so
  // s(e) = 1 at every e: a fit can drive log c that far (exp(log c) may even
  // underflow to 0, which no model file may hold).
  bool RateIsInert() const { return has_rate_ && 1.0 + rate_c() == 1.0; }
  // Removes the rate (and its two parameters): zdot = -A e again.
  void DisableRate();
  double rate_c() const { return std::exp(log_c_); }
  double rate_rho() const { return std::exp(log_rho_); }
  // d(d+1)/2 when learnable, else 0: the first parameters, L's entries.
  int NumMatrixParameters() const;
  // 2 (log c, log rho) with the rate, else 0: the last parameters.
  int NumRateParameters() const { return has_rate_ ? 2 : 0; }
  int NumParameters() const { return NumMatrixParameters() + NumRateParameters(); }
  Eigen::VectorXd Parameters() const;
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& parameters);
  // dA / d(parameter k), a symmetric d x d matrix, for k < NumMatrixParameters().
  Eigen::MatrixXd DerivativeOfA(int k) const;
  // s(e) (1 without the rate); ds/de into de (d entries) and ds/d(log c,
  // log rho) into d_parameters (NumRateParameters() entries) when non-null.
  double Rate(const Eigen::Ref<const Eigen::VectorXd>& e, Eigen::VectorXd* de = nullptr,
              Eigen::VectorXd* d_parameters = nullptr) const;
  // tau(t) for the path from e0 = z0 - z* (t: n non-decreasing times >= 0),
  // by RK4 on dtau/dt = s(exp(-A tau) e0) with steps of at most MaxTimeStep();
  // t itself without the rate; NumericalError beyond kMaxPathSteps steps.
  // When non-null, dtau_de0 (d x n) and
  // dtau_dparameters (NumParameters() x n) get the exact derivatives of
  // those RK4 steps (zero without the rate).
  Eigen::VectorXd PathTimes(const Eigen::Ref<const Eigen::VectorXd>& e0,
                            const Eigen::Ref<const Eigen::VectorXd>& t,
                            Eigen::MatrixXd* dtau_de0 = nullptr,
                            Eigen::MatrixXd* dtau_dparameters = nullptr) const;
  // The longest RK4 step PathTimes takes: a quarter of 1 / ((1 + c)
  // lambda_max(A)), the time constant of the fastest latent mode at the
  // largest rate, which bounds how fast dtau/dt can change.
  double MaxTimeStep() const;
  // exp(-A t), through the eigendecomposition of the symmetric A.
  Eigen::MatrixXd Propagator(double t) const;
  // d exp(-A t) / d(parameter k) for k = 0..NumMatrixParameters()-1 (empty when
  // A is fixed): the Frechet derivative of the exponential in the direction
  // dA/dl_k. For symmetric A = U diag(lambda) U^T it is (Daleckii-Krein)
  //   U (G o (U^T dA U)) U^T,  G_ij = (e^{-t lambda_i} - e^{-t lambda_j}) /
  //   (lambda_i - lambda_j),  G_ii = -t e^{-t lambda_i},
  // with G_ij evaluated as -t e^{-t lambda_i} expm1(x) / x, x = -t (lambda_j
  // - lambda_i), so that close eigenvalues lose no digits.
  std::vector<Eigen::MatrixXd> PropagatorDerivatives(double t) const;

 private:
  // A = U diag(lambda) U^T with, when asked for, U^T dA/dl_k U for each
  // matrix parameter: what PropagatorDerivatives needs at every t, computed
  // once per caller.
  struct Spectrum {
    Eigen::MatrixXd U;
    Eigen::VectorXd lambda;
    std::vector<Eigen::MatrixXd> rotated_derivatives;
  };
  Spectrum Decompose(bool with_derivatives) const;
  double MaxTimeStep(double lambda_max) const;
  std::vector<Eigen::MatrixXd> PropagatorDerivatives(double t, const Spectrum& spectrum) const;
  void UpdateA();

  Eigen::MatrixXd L_;
  double eps_ = 0.0;
  bool learnable_ = false;
  Eigen::MatrixXd A_;
  bool has_rate_ = false;
  double log_c_ = 0.0;
  double log_rho_ = 0.0;
};

// The criterion for "J is singular" that every f evaluation uses:
// det J not finite, or |det J| <= 1e-14 max|J_ab|^d (relative to |J|^d, so
// that it does not depend on the scale of x).
bool IsSingularJacobian(const Eigen::MatrixXd& J, double det);

// Maps latent points back: x = d^-1(z) for a batch (d x N).
using InverseMap = std::function<Eigen::MatrixXd(const Eigen::MatrixXd& z)>;

class NaturalGradientSystem {
 public:
  // The system keeps references: field and flow must outlive it.
  NaturalGradientSystem(const VectorField& field, const Flow& flow,
                        const Eigen::VectorXd& goal, const LatentDynamics& latent);

  int Dim() const { return static_cast<int>(goal_.size()); }
  // Field parameters followed by the latent dynamics' parameters.
  int NumParameters() const;

  // f at every column of x (d x N).
  Eigen::MatrixXd Velocity(const Eigen::Ref<const Eigen::MatrixXd>& x) const;

  // f and df/dtheta ((d*N) x NumParameters()). Throws NumericalError when
  // some J is singular (the map folds there).
  void VelocityAndSensitivities(const Eigen::Ref<const Eigen::MatrixXd>& x,
                                Eigen::MatrixXd* f, Eigen::MatrixXd* df_dtheta) const;

  // The closed-form rollout from x0 at the times t (n entries; with the
  // rate, at the path times PathTimes gives): a d x n trajectory. inverse is
  // d^-1 for the same field and flow.
  Eigen::MatrixXd Rollout(const Eigen::VectorXd& x0, const Eigen::VectorXd& t,
                          const InverseMap& inverse) const;

  const Eigen::VectorXd& goal() const { return goal_; }
  const LatentDynamics& latent() const { return latent_; }

 private:
  const VectorField& field_;
  const Flow& flow_;
  Eigen::VectorXd goal_;
  LatentDynamics latent_;
};

}  // namespace diffeoflow
