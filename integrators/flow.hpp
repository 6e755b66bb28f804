#pragma once
// The diffeomorphism d(x) = gamma(x, T): the time-T flow of a vector field,
// evaluated for a batch of points, with its Jacobian and its parameter
// sensitivities.
//
//   d/dt gamma = V(gamma),            gamma(x, 0) = x,   z = gamma(x, T)
//   d/dt Jt    = DV(gamma) Jt,        J0 = I,            J = J_T
//
// Implementations: ExplicitRkFlow (Euler, RK4; exact tangents of the discrete
// scheme) and CvodesFlow (the true flow to a tolerance). A negative horizon
// gives the backward flow.
//
// Storage of FlowOutputs for N points (column-major Eigen, d = field.Dim(),
// P = field.NumParameters()):
//   z           d x N           column i is z_i = d(x_i)
//   J           (d*d) x N       J(a + d*b, i) = dz_i(a)/dx_i(b)
//   dz_dtheta   (d*N) x P       row d*i + a      = dz_i(a)/dtheta
//   dJ_dtheta   (d*d*N) x P     row d*d*i + a + d*b = dJ_i(a,b)/dtheta
// The row blocks are laid out as a residual Jacobian for Ceres expects them.
#include <Eigen/Core>

#include "integrators/vector_field.hpp"

namespace diffeoflow {

struct FlowRequest {
  bool jacobian = true;                  // fill J
  bool parameter_sensitivities = false;  // fill dz_dtheta (and dJ_dtheta if jacobian)
  // With jacobian and parameter_sensitivities: also fill dJ_dtheta, the
  // costliest output (d times dz_dtheta's rows); false when J is wanted
  // only at the point, as the trajectory loss's Jacobian does.
  bool jacobian_sensitivities = true;
};

struct FlowOutputs {
  Eigen::MatrixXd z;
  Eigen::MatrixXd J;
  Eigen::MatrixXd dz_dtheta;
  Eigen::MatrixXd dJ_dtheta;
};

class Flow {
 public:
  virtual ~Flow() = default;

  // Signed integration time T.
  virtual double Horizon() const = 0;

  // x is d x N. Resizes and fills the requested members of *outputs; the
  // others are left empty. Throws NumericalError (naming the point, the time
  // reached and the integrator's message) when integration fails.
  virtual void Evaluate(const VectorField& field,
                        const Eigen::Ref<const Eigen::MatrixXd>& x,
                        const FlowRequest& request,
                        FlowOutputs* outputs) const = 0;

  // x = d^-1(z) for every column of z (d x N). The default solves
  // d(x) = z by damped Newton from x = z with the Jacobians of Evaluate, to
  // |d(x) - z| <= 1e-12 (1 + |z|); subclasses with a cheaper or better
  // started inverse override it. Throws NumericalError naming the point when
  // Newton does not converge in 100 iterations.
  virtual Eigen::MatrixXd Inverse(const VectorField& field,
                                  const Eigen::Ref<const Eigen::MatrixXd>& z) const;
};

}  // namespace diffeoflow
