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
#include <functional>
#include <memory>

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
  // The threads Evaluate (and the reverse mode below) runs points on.
  virtual int NumThreads() const = 0;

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

  // z = d(x) and J at one point at a time, for one thread (a controller's
  // query). Bound to the flow and the field it was made for, which must
  // outlive it; the field must keep its Dim and NumParameters.
  class PointEvaluator {
   public:
    virtual ~PointEvaluator() = default;
    // z = d(x) (d numbers), and J = dd/dx (d x d, column-major) when J is
    // non-null. Throws NumericalError as Evaluate does.
    virtual void Evaluate(const double* x, double* z, double* J) = 0;
  };
  // The default evaluates one column through Evaluate and allocates per
  // call; flows with per-point scratch (ExplicitRkFlow) override it with an
  // allocation-free evaluator. Allocates; call once per thread.
  virtual std::unique_ptr<PointEvaluator> NewPointEvaluator(const VectorField& field) const;

  // Reverse mode (docs/design.md §2.3), for the flows that have it
  // (HasAdjoint; ExplicitRkFlow). Users of a flow without it fall back to
  // forward sensitivities; its Adjoint and FusedAdjoint throw
  // std::logic_error.
  virtual bool HasAdjoint() const { return false; }

  // For a scalar loss L(z, J) with cotangents z_bar = dL/dz (d x N) and
  // J_bar = dL/dJ ((d*d) x N, FlowOutputs::J layout; pass a 0 x 0 matrix
  // when L does not depend on J):
  //   theta_bar = sum_i (dz_i/dtheta)^T z_bar_i + (dJ_i/dtheta)^T J_bar_i   (P)
  //   x_bar_i   = (dz_i/dx_i)^T z_bar_i + (dJ_i/dx_i)^T J_bar_i             (d x N)
  // *theta_bar is overwritten; x_bar is filled when non-null.
  virtual void Adjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                       const Eigen::Ref<const Eigen::MatrixXd>& z_bar,
                       const Eigen::Ref<const Eigen::MatrixXd>& J_bar, Eigen::VectorXd* theta_bar,
                       Eigen::MatrixXd* x_bar = nullptr) const;

  // Cotangents of one point from that point's own forward results:
  // cotangent(thread, i, z_i, J_i, z_bar_i, J_bar_i) with z_i (d) and J_i
  // (d x d, column-major; null unless `jacobian`) writes z_bar_i (d) and,
  // when `jacobian`, J_bar_i (d x d, zeroed before the call). Called
  // concurrently for different points on the flow's threads; thread is in
  // [0, NumThreads()), so that the caller can keep per-thread scratch (no
  // allocation per point). It must write per-point or per-thread state
  // only. Returning false aborts the sweep.
  using PointCotangent = std::function<bool(int thread, int point, const double* z,
                                            const double* J, double* z_bar, double* J_bar)>;

  // Adjoint for a loss whose per-point cotangents depend on (z_i, J_i)
  // (e.g. the velocity loss, given z* beforehand), in ONE forward sweep per
  // point: forward (recording), cotangent, reverse, instead of Evaluate
  // followed by Adjoint (which replays the forward sweep). Same theta_bar
  // and x_bar as Adjoint with the z_bar, J_bar that cotangent produced.
  // Returns false (theta_bar then unspecified) when cotangent returned false
  // for a point.
  virtual bool FusedAdjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                            bool jacobian, const PointCotangent& cotangent,
                            Eigen::VectorXd* theta_bar, Eigen::MatrixXd* x_bar = nullptr) const;
};

}  // namespace diffeoflow
