#pragma once
// Fixed-step explicit Runge-Kutta flows (explicit Euler, classical RK4) with
// the exact tangents of the discrete scheme (discretise-then-differentiate),
// the Newton inverse of the discrete map, and the reverse-mode adjoint.
//
// Scheme. h = T / K, K steps of the "chained" explicit tableau
//   s_1 = y,   s_i = y + a_i h k_{i-1}   (i = 2..S),   k_i = V(s_i),
//   y'  = y + h sum_i b_i k_i,
// Euler: S = 1, b = (1).  RK4: S = 4, a = (0, 1/2, 1/2, 1),
// b = (1/6, 1/3, 1/3, 1/6).  d_h(x) = y_K with y_0 = x.
//
// Forward tangents, propagated alongside (Y = dy/dx, dy = dy/dtheta,
// dY = dY/dtheta; Y_0 = I, dy_0 = 0, dY_0 = 0):
//   S_i  = Y  + a_i h K_{i-1},          K_i  = DV(s_i) S_i
//   ds_i = dy + a_i h dk_{i-1},         dk_i = DV(s_i) ds_i + dV/dtheta(s_i)
//   dS_i = dY + a_i h dK_{i-1},
//   dK_i = [D2V(s_i) . ds_i] S_i + DV(s_i) dS_i + dDV/dtheta(s_i) S_i
//   Y' = Y + h sum b_i K_i,  dy' = dy + h sum b_i dk_i,  dY' = dY + h sum b_i dK_i
// where ([D2V . ds] S)(a,e,p) = sum_bc D2V(a,b,c) ds(c,p) S(b,e).
// Column by column (one column per parameter p; X_p is the d x d matrix in
// column p), column e of dK_p is
//   dK_p(:,e) = dDV_p S(:,e) + DV dS_p(:,e) + M_e ds(:,p),
//   M_e(a, c) = sum_b D2V(a,b,c) S(b,e),
// i.e. kron(S^T, I) vec(dDV_p) + kron(I, DV) vec(dS_p) + M vec(ds_p) without
// the zeros of the Kronecker factors; each term runs over a block of
// parameter columns as a small fixed-size product.
//
// Reverse mode (adjoint of the same scheme), per step, from y'_bar, Y'_bar,
// stages i = S..1 (a_{S+1} := 0, s_{S+1}_bar = S_{S+1}_bar = 0):
//   k_i_bar  = h b_i y'_bar + a_{i+1} h s_{i+1}_bar
//   K_i_bar  = h b_i Y'_bar + a_{i+1} h S_{i+1}_bar
//   DV_bar   = K_i_bar S_i^T,     S_i_bar = DV^T K_i_bar
//   s_i_bar  = DV^T k_i_bar + sum_ab DV_bar(a,b) D2V(a,b,:)
//   theta_bar += dV/dtheta^T k_i_bar + dDV/dtheta^T : DV_bar
//                (s_i_bar and theta_bar together: VectorField::AccumulateAdjoint,
//                 which for the MLP is one reverse sweep and never forms D2V)
//   y_bar = y'_bar + sum_i s_i_bar,   Y_bar = Y'_bar + sum_i S_i_bar
// and x_bar = y_0_bar. The forward pass of a point records s_i (and S_i when
// J_bar is given) with DV(s_i); the backward pass reuses them. The field
// gets one tape slot per stage (VectorField::EvaluateForTape, slot n*S + i),
// so that a field with a tape (MlpField) does not redo its forward pass in
// AccumulateAdjointFromTape.
//
// Storage. Batch outputs follow FlowOutputs (integrators/flow.hpp). Per point,
// the workspace holds (d = field.Dim(), P = field.NumParameters(), all
// column-major):
//   y, y_next, s, k              d
//   Y, Y_next, S, K, DV          d x d
//   D2V                          d x (d*d)   D2V[a + d*b + d*d*c]
//   M                            d matrices M_e (d x d), M[a + d*c + d*d*e]
//   dy, dy_next, dk, dV_dtheta   d x P       (sensitivity workspaces only)
//   dY, dY_next, dK, dDV_dtheta  (d*d) x P   (when dJ/dtheta is wanted)
//   ds, dS                       d x C, (d*d) x C: one block of C = 64
//                                parameter columns, so that the stage update
//                                runs block by block in L1 cache
//   stage_s, stage_S             d x (K*S), (d*d) x (K*S): adjoint record of
//                                s_i and S_i, column n*S + i (step n, stage i)
//   stage_DV                     (d*d) x (K*S): DV(s_i), recorded by the
//                                adjoint's forward pass for S_i_bar
// The field workspace is a tape workspace with K*S slots
// (VectorField::NewTapeWorkspace; ~106 kB for MlpField [2, 50, 50, 2] and
// RK4 K = 4, nothing extra for fields without a tape).
// For d = 2, P = 1800 a sensitivity workspace is ~350 kB. Evaluate also
// stages the sensitivity rows of 8 points per thread ((8 d) x P and
// (8 d*d) x P, ~690 kB) so that each output column is written in one
// contiguous piece rather than one page per point.
//
// Threads and reproducibility. Evaluate and Inverse process points
// independently on a static partition (ParallelFor): outputs are
// bit-identical for any thread count. Adjoint accumulates theta_bar per
// fixed chunk of kAdjointChunk points (in point order within a chunk) and sums
// the chunk results in chunk order, so theta_bar is bit-identical for any
// thread count as well.
//
// Batched adjoint. When the field has batched kernels (VectorField::Batched)
// and Options::batch_points = B > 0, Adjoint and FusedAdjoint run the same
// recurrences on blocks of B consecutive points (the last block may be
// shorter): each stage is one EvaluateBatchForTape and one
// AccumulateAdjointBatchFromTape over the block's columns, the d x d
// operations above run column by column. A block is the chunk of the sum:
// theta_bar is the blocks' gradients added in block order, bit-identical for
// any thread count, and equal to the per-point path up to rounding (sums
// reordered; it depends on B). x_bar and the cotangents' inputs z_i, J_i
// are per point as before. Per thread the block workspace holds the adjoint
// record of B points (d + 2 d^2 doubles per point and stage) plus the
// field's batched tape.
#include <array>
#include <Eigen/Core>
#include <Eigen/LU>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "integrators/base/enum_names.hpp"
#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"

namespace diffeoflow {

enum class RkScheme { kEuler, kRk4 };

template <>
struct EnumNames<RkScheme> {
  static constexpr std::string_view kWhat = "RK scheme";
  static constexpr std::array<std::pair<RkScheme, std::string_view>, 2> kValues = {
      {{RkScheme::kEuler, "euler"}, {RkScheme::kRk4, "rk4"}}};
};

// The chained explicit tableau of a scheme (header comment): s_1 = y,
// s_i = y + a_i h k_{i-1}, y' = y + h sum_i b_i k_i; a[0] = 0.
struct RkTableau {
  int num_stages = 0;
  double a[4] = {0, 0, 0, 0};
  double b[4] = {0, 0, 0, 0};
};
RkTableau TableauOf(RkScheme scheme);

// Outcome of one Newton inversion d_h(x) = z.
struct InverseSummary {
  bool converged = false;
  int iterations = 0;       // Newton steps taken
  double residual = 0.0;    // max_a |d_h(x)_a - z_a| at the returned x
};

class ExplicitRkFlow : public Flow {
 public:
  struct Options {
    RkScheme scheme = RkScheme::kRk4;
    int steps = 4;              // K >= 1
    double horizon = 2.0;       // T, signed; negative gives the backward flow
    int num_threads = 1;        // >= 1; threads over points
    // Newton inverse: stop when max_a |d_h(x) - z|_a <= newton_tolerance *
    // max(1, max_a |z_a|); fail after newton_max_iterations steps.
    int newton_max_iterations = 30;
    double newton_tolerance = 1e-12;
    // Points per block of the batched adjoint (see header comment); 0 keeps
    // the per-point path even for fields with batched kernels.
    int batch_points = 64;

    // False with a message naming the offending option otherwise.
    bool IsValid(std::string* error) const;
  };

  // Points per adjoint accumulation chunk (see header comment).
  static constexpr int kAdjointChunk = 64;

  // Scratch for one thread. Make it once with NewPointWorkspace() and reuse it;
  // no per-point call allocates. Valid for the field it was made for (same
  // Dim and NumParameters) and for flows with the same scheme and steps or
  // fewer stages in total.
  class PointWorkspace {
   public:
    PointWorkspace(PointWorkspace&&) noexcept = default;
    PointWorkspace& operator=(PointWorkspace&&) noexcept = default;

   private:
    friend class ExplicitRkFlow;
    PointWorkspace(const VectorField& field, int num_stages_total,
                   bool parameter_sensitivities, bool parameter_jacobian);

    int d = 0, P = 0;
    bool has_dz = false, has_dJ = false;
    std::unique_ptr<VectorField::Workspace> field_workspace;
    Eigen::VectorXd y, y_next, s, k, v;
    Eigen::MatrixXd Y, Y_next, S, K, DV, D2V, M;
    Eigen::MatrixXd dy, dy_next, dk, dV_dtheta;
    Eigen::MatrixXd dY, dY_next, dK, dDV_dtheta;
    Eigen::MatrixXd ds, dS;
    // Adjoint record per stage (column n*S + i): s_i, S_i, DV(s_i).
    Eigen::MatrixXd stage_s, stage_S, stage_DV;
    // Adjoint and Newton scratch.
    Eigen::VectorXd y_bar, y_bar_out, s_bar, s_bar_next, k_bar, residual, step;
    Eigen::MatrixXd Y_bar, Y_bar_out, S_bar, S_bar_next, K_bar, DV_bar;
    // FusedAdjoint: the cotangents of the current point.
    Eigen::VectorXd point_z_bar;
    Eigen::MatrixXd point_J_bar;
    Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  };

  // Throws InputError when options.IsValid fails.
  explicit ExplicitRkFlow(const Options& options);

  const Options& options() const { return options_; }
  double Horizon() const override { return options_.horizon; }
  int NumThreads() const override { return options_.num_threads; }
  double StepSize() const { return options_.horizon / options_.steps; }
  // The same scheme run for -T: gamma_h(., -T), an O(h^p) approximation of
  // d_h^-1 (use Inverse for the exact inverse of d_h).
  ExplicitRkFlow Backward() const;

  // Flow interface: z, J, dz/dtheta, dJ/dtheta in FlowOutputs layout.
  void Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                const FlowRequest& request, FlowOutputs* outputs) const override;

  // A workspace for the per-point calls below. parameter_sensitivities
  // reserves d x P buffers (dz/dtheta), parameter_jacobian (d*d) x P buffers
  // (dJ/dtheta). Allocates; call once.
  PointWorkspace NewPointWorkspace(const VectorField& field,
                                   bool parameter_sensitivities = false,
                                   bool parameter_jacobian = false) const;

  // Flow interface: EvaluatePoint with a workspace of its own, allocation-free.
  std::unique_ptr<PointEvaluator> NewPointEvaluator(const VectorField& field) const override;

  // z = d_h(x) (d), and J = dd_h/dx (d x d, column-major) when J != nullptr.
  // Allocation-free.
  void EvaluatePoint(const VectorField& field, const double* x, double* z, double* J,
                     PointWorkspace& workspace) const;

  // As EvaluatePoint, plus dz_dtheta (d x P) and, when dJ_dtheta != nullptr,
  // dJ_dtheta ((d*d) x P, row a + d*b), both column-major. J may be null
  // only if dJ_dtheta is null. The workspace must have been made with
  // parameter_sensitivities (and parameter_jacobian for dJ_dtheta).
  void EvaluatePointSensitivities(const VectorField& field, const double* x, double* z,
                                  double* J, double* dz_dtheta, double* dJ_dtheta,
                                  PointWorkspace& workspace) const;

  // x = d_h^-1(z) by Newton on d_h(x) = z, started from the backward scheme
  // gamma_h(z, -T). Returns summary.converged; x holds the last iterate
  // either way. Allocation-free.
  bool InversePoint(const VectorField& field, const double* z, double* x,
                    PointWorkspace& workspace, InverseSummary* summary = nullptr) const;

  // Column-wise InversePoint for z (d x N). With summaries == nullptr, throws
  // NumericalError naming the first point that did not converge; otherwise
  // fills one summary per point and does not throw.
  void Inverse(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& z,
               Eigen::MatrixXd* x, std::vector<InverseSummary>* summaries = nullptr) const;
  // Flow interface: the same, throwing on the first unconverged point.
  Eigen::MatrixXd Inverse(const VectorField& field,
                          const Eigen::Ref<const Eigen::MatrixXd>& z) const override;

  // Flow's reverse mode: Adjoint and FusedAdjoint (flow.hpp) run per point,
  // or on blocks of points for a field with batched kernels (header
  // comment), with theta_bar summed in chunks so that it is bit-identical
  // for any thread count.
  bool HasAdjoint() const override { return true; }
  void Adjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
               const Eigen::Ref<const Eigen::MatrixXd>& z_bar,
               const Eigen::Ref<const Eigen::MatrixXd>& J_bar, Eigen::VectorXd* theta_bar,
               Eigen::MatrixXd* x_bar = nullptr) const override;
  bool FusedAdjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                    bool jacobian, const PointCotangent& cotangent, Eigen::VectorXd* theta_bar,
                    Eigen::MatrixXd* x_bar = nullptr) const override;

 private:
  // One point, forward: results left in ws.y/Y/dy/dY. h may differ from
  // StepSize() (the inverse's initial guess uses -h). record: fill the
  // adjoint record (s_i and DV always, S_i when want_J).
  template <int D>
  void ForwardSweep(const VectorField& field, const double* x, double h, bool want_J,
               bool want_dz, bool want_dJ, bool record, PointWorkspace& ws) const;
  // One point, reverse, after ForwardSweep(record = true): theta_bar +=,
  // x_bar left in ws.y_bar_out. J_bar may be null.
  template <int D>
  void ReverseSweep(const VectorField& field, const double* z_bar, const double* J_bar,
                double* theta_bar, PointWorkspace& ws) const;
  template <int D>
  bool InverseImpl(const VectorField& field, const double* z, double* x,
                   PointWorkspace& ws, InverseSummary* summary) const;

  void CheckWorkspace(const VectorField& field, const PointWorkspace& ws) const;
  // Shared by Adjoint and FusedAdjoint: chunked, thread-count independent
  // sum of per-point reverse sweeps. point(thread, i, ws, theta_bar_chunk)
  // runs one point; returns false to abort.
  template <typename PointBody>
  bool ChunkedAdjoint(const VectorField& field, int num_points, Eigen::VectorXd* theta_bar,
                      PointBody&& point) const;

  // The batched adjoint (see header comment). cotangent(t, i, p, ws) fills
  // column p of the block's z_bar (and J_bar, zeroed before, when
  // with_J) for point i from the block's forward results; false aborts.
  class BlockWorkspace;
  bool UsesBatchedAdjoint(const VectorField& field) const;
  template <int D, typename BlockCotangent>
  bool BatchedAdjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                      bool with_J, BlockCotangent&& cotangent, Eigen::VectorXd* theta_bar,
                      Eigen::MatrixXd* x_bar) const;
  template <int D>
  void BlockForward(const BatchedTapeField& batched, const Eigen::Ref<const Eigen::MatrixXd>& x,
                    int first, int nb, bool with_J, BlockWorkspace& ws) const;
  template <int D>
  void BlockReverse(const BatchedTapeField& batched, int nb, bool with_J, double* theta_bar,
                    BlockWorkspace& ws) const;

  Options options_;
  RkTableau tableau_;
};

}  // namespace diffeoflow
