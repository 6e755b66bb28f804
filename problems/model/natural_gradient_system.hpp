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
// Parameter sensitivities (theta = field parameters, then L's entries when
// learnable), with e = z - z*:
//   df/dtheta = -J^-1 ( dJ/dtheta f + A (dz/dtheta - dz*/dtheta) + dA/dtheta e )
// (from d(J^-1) = -J^-1 dJ J^-1). Storage: f is d x N, df_dtheta is
// (d*N) x P_total with row d*i + a = df_i(a)/dtheta, like FlowOutputs.
#include <Eigen/Core>
#include <functional>
#include <memory>
#include <vector>

#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"

namespace diffeoflow {

class LatentDynamics {
 public:
  // A = I, not learnable.
  explicit LatentDynamics(int dim);
  // A = L L^T + eps I, learnable; L must be lower triangular.
  LatentDynamics(const Eigen::MatrixXd& L, double eps);

  int Dim() const { return static_cast<int>(A_.rows()); }
  bool learnable() const { return learnable_; }
  double eps() const { return eps_; }
  const Eigen::MatrixXd& A() const { return A_; }
  const Eigen::MatrixXd& L() const { return L_; }
  // d(d+1)/2 when learnable, else 0.
  int NumParameters() const;
  Eigen::VectorXd Parameters() const;
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& l_entries);
  // dA / d(parameter k), a symmetric d x d matrix.
  Eigen::MatrixXd DerivativeOfA(int k) const;
  // exp(-A t), through the eigendecomposition of the symmetric A.
  Eigen::MatrixXd Propagator(double t) const;
  // d exp(-A t) / d(parameter k) for k = 0..NumParameters()-1 (empty when
  // A is fixed): the Frechet derivative of the exponential in the direction
  // dA/dl_k. For symmetric A = U diag(lambda) U^T it is (Daleckii-Krein)
  //   U (G o (U^T dA U)) U^T,  G_ij = (e^{-t lambda_i} - e^{-t lambda_j}) /
  //   (lambda_i - lambda_j),  G_ii = -t e^{-t lambda_i},
  // with G_ij evaluated as -t e^{-t lambda_i} expm1(x) / x, x = -t (lambda_j
  // - lambda_i), so that close eigenvalues lose no digits.
  std::vector<Eigen::MatrixXd> PropagatorDerivatives(double t) const;

 private:
  void UpdateA();

  Eigen::MatrixXd L_;
  double eps_ = 0.0;
  bool learnable_ = false;
  Eigen::MatrixXd A_;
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

  // The closed-form rollout from x0 at the times t (n entries): a d x n
  // trajectory. inverse is d^-1 for the same field and flow.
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
