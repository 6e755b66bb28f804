#pragma once
// The interface a generator V_theta : R^d -> R^d offers to the integrators.
//
// Integrators know no concrete field: they ask for V, its state derivatives
// DV and D2V, and its parameter derivatives, at one state s at a time. All
// outputs are raw column-major buffers owned by the caller (Ceres style), so
// that a call never allocates; a null pointer means "not wanted".
//
// Storage, with d = Dim(), P = NumParameters():
//   s, v                 d
//   DV                   d x d,        DV[a + d*b]           = dV_a/ds_b
//   D2V                  d x d x d,    D2V[a + d*b + d*d*c]  = d2V_a/ds_b ds_c
//   dV_dtheta            d x P,        dV_dtheta[a + d*p]    = dV_a/dtheta_p
//   dDV_dtheta           (d*d) x P,    dDV_dtheta[a + d*b + d*d*p]
//                                                            = dDV(a,b)/dtheta_p
//
// Fields that are linear in their parameters (RFF, IGK: V = W^T phi(s))
// implement these from phi, Dphi and D2phi directly; nothing here is
// differentiated by generic autodiff.
#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>

namespace diffeoflow {

class BatchedTapeField;

class VectorField {
 public:
  // Per-thread scratch space, so that evaluation never allocates. Make one
  // with NewWorkspace() per thread and reuse it.
  class Workspace {
   public:
    virtual ~Workspace() = default;
  };

  virtual ~VectorField() = default;

  virtual std::string Name() const = 0;
  virtual int Dim() const = 0;
  virtual int NumParameters() const = 0;

  virtual const Eigen::VectorXd& Parameters() const = 0;
  // Throws std::invalid_argument if theta.size() != NumParameters().
  virtual void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) = 0;

  virtual std::unique_ptr<VectorField> Clone() const = 0;
  virtual std::unique_ptr<Workspace> NewWorkspace() const = 0;

  // v = V(s); DV and D2V as laid out above, each only when non-null.
  virtual void Evaluate(const double* s, double* v, double* DV, double* D2V,
                        Workspace& workspace) const = 0;

  // dV/dtheta and dDV/dtheta at s (dense), each only when non-null.
  virtual void ParameterJacobian(const double* s, double* dV_dtheta,
                                 double* dDV_dtheta,
                                 Workspace& workspace) const = 0;

  // Reverse mode: theta_bar += (dV/dtheta)^T v_bar
  //                         + sum_ab DV_bar[a + d*b] dDV(a,b)/dtheta.
  // DV_bar may be null (treated as zero). theta_bar has P entries.
  // The default goes through ParameterJacobian (O(d^2 P) memory traffic);
  // fields override it when they have a cheaper adjoint.
  virtual void AccumulateParameterGradient(const double* s, const double* v_bar,
                                           const double* DV_bar,
                                           double* theta_bar,
                                           Workspace& workspace) const;

  // Reverse mode through (V, DV) as functions of both s and theta:
  //   s_bar     += DV^T v_bar + sum_ab DV_bar[a + d*b] dDV(a,b)/ds        (d)
  //   theta_bar += (dV/dtheta)^T v_bar
  //                + sum_ab DV_bar[a + d*b] dDV(a,b)/dtheta               (P)
  // where dDV(a,b)/ds_c = D2V[a + d*b + d*d*c]. DV_bar may be null (treated
  // as zero). s_bar has d entries, theta_bar P. This is what an adjoint
  // integrator needs per stage; it never asks for D2V itself.
  // The default evaluates DV and D2V (Evaluate; allocates when d > 4) and
  // calls AccumulateParameterGradient. Fields override it when one reverse
  // sweep gives both (MlpField: O(P), D2V never formed; LinearField: one
  // feature pass).
  virtual void AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                 double* s_bar, double* theta_bar,
                                 Workspace& workspace) const;

  // Optional reverse-mode tape. An adjoint integrator evaluates V and DV at
  // states s_0 .. s_{n-1} and later runs AccumulateAdjoint at the same
  // states; with a tape the field keeps its forward intermediates so that
  // the reverse pass does not recompute them:
  //   ws = NewTapeWorkspace(n)
  //   EvaluateForTape(s_k, v, DV, k, ws)            (DV required: d x d)
  //   AccumulateAdjointFromTape(s_k, ..., k, ws)    == AccumulateAdjoint(s_k, ...)
  // valid while slot k's last EvaluateForTape was at s_k with the current
  // parameters. A tape workspace also serves every other call. The
  // defaults keep no tape: NewWorkspace(), Evaluate and AccumulateAdjoint
  // (MlpField overrides all three; its record is ~6.6 kB per slot for
  // [2, 50, 50, 2]).
  virtual std::unique_ptr<Workspace> NewTapeWorkspace(int num_slots) const;
  virtual void EvaluateForTape(const double* s, double* v, double* DV, int slot,
                               Workspace& workspace) const;
  virtual void AccumulateAdjointFromTape(const double* s, const double* v_bar,
                                         const double* DV_bar, double* s_bar,
                                         double* theta_bar, int slot,
                                         Workspace& workspace) const;

  // Optional capability: the tape above for a block of states at once
  // (BatchedTapeField below), or null when the field has none. Integrators
  // that find it process points in blocks; the per-point calls stay valid.
  virtual const BatchedTapeField* Batched() const { return nullptr; }

  // Optional capability: a bound on Lip(V) over all of R^d in the Euclidean
  // norm at the current parameters, or empty when the field has none in
  // closed form. The certificate's analytic step condition needs it
  // (docs/design.md §5.1, the bounds in experiments/analysis/certificate.hpp).
  virtual std::optional<double> LipschitzBound() const { return std::nullopt; }
};

// The tape of VectorField for n states at a time. A field whose per-state
// work is small dense products (MlpField: 50 x 50 matrix-vector products)
// turns them into matrix-matrix products over the block, which is where a
// CPU reaches its arithmetic throughput. Storage is column-major, one column
// per state (d = Dim(), n <= max_points):
//   s, v, s_bar, v_bar   d x n
//   DV, DV_bar           (d*d) x n, column p holds DV(s_p) as DV[a + d*b]
// Semantics, column by column, equal the per-state tape:
//   ws = NewBatchTapeWorkspace(max_points, num_slots)
//   EvaluateBatchForTape(n, s, v, DV, k, ws)        == EvaluateForTape per column
//   AccumulateAdjointBatchFromTape(n, v_bar, DV_bar, s_bar, theta_bar, k, ws)
//       s_bar (d x n) += per-column state adjoints,
//       theta_bar (P) += the sum over the n columns,
// valid while slot k's last EvaluateBatchForTape was with the same n and the
// current parameters. Results agree with the per-state calls up to rounding
// (the sums over columns and the elementwise functions may be ordered or
// evaluated differently), and depend on n and on the grouping of states
// into blocks, never on threads.
class BatchedTapeField {
 public:
  virtual ~BatchedTapeField() = default;
  // Throws std::invalid_argument for max_points < 1 or num_slots < 0.
  virtual std::unique_ptr<VectorField::Workspace> NewBatchTapeWorkspace(
      int max_points, int num_slots) const = 0;
  // DV is required. Throws std::invalid_argument for a slot outside the
  // workspace's tape or n outside [1, max_points].
  virtual void EvaluateBatchForTape(int n, const double* s, double* v, double* DV, int slot,
                                    VectorField::Workspace& workspace) const = 0;
  // DV_bar may be null (treated as zero). Throws std::invalid_argument for
  // a slot outside the tape or an n other than the slot's record.
  virtual void AccumulateAdjointBatchFromTape(int n, const double* v_bar,
                                              const double* DV_bar, double* s_bar,
                                              double* theta_bar, int slot,
                                              VectorField::Workspace& workspace) const = 0;
};

}  // namespace diffeoflow
