#pragma once
// CvodesFlow: the time-T flow of a vector field integrated by CVODES (Adams,
// non-stiff, fixed-point iteration) to a tolerance, with the variational
// equation appended to the state and forward sensitivities for all P
// parameters.
//
// Per point, with y = [gamma; vec(Jt)] (d + d*d numbers, Jt column-major):
//   d/dt gamma = V(gamma),          gamma(0) = x
//   d/dt Jt    = DV(gamma) Jt,      J0 = I
// and per parameter p, with s_p = [g_p; G_p] = [dgamma/dtheta_p; dJt/dtheta_p]:
//   d/dt g_p = DV g_p + dV/dtheta_p,                                 g_p(0) = 0
//   d/dt G_p = (D2V . g_p) Jt + DV G_p + (dDV/dtheta_p) Jt,          G_p(0) = 0
// where (D2V . g)_ab = sum_c D2V_abc g_c. The sensitivity right-hand side is
// analytic (VectorField::Evaluate with D2V and ParameterJacobian, once per
// point per call), never CVODES's difference quotients.
// Without a requested Jacobian the state is gamma alone and s_p = g_p
// (the J terms drop out).
//
// Sensitivity methods. kAugmented (default): no CVodeSensInit; each point's
// sensitivities are appended to its state,
//   y_i = [gamma; vec(Jt); s_0; s_1; ...; s_{P-1}]   ((1 + P) (d + d*d) numbers),
// and one right-hand side computes everything (one field evaluation with D2V
// and one ParameterJacobian per point per call). Every CVODES vector
// operation is then one pass over one contiguous vector. With
// sensitivity_error_control off, the error weights of the s_p entries are 0
// and the norms read only gamma and J (see the option for why that holds the
// accuracy); on, all entries are weighted (sensitivity tolerances for s_p).
// kStaggered / kSimultaneous: CVODES's own forward sensitivity module
// (CVodeSensInit, P N_Vectors of the state's size, an all-at-once
// sensitivity RHS); each vector operation then runs over P short vectors,
// which is much slower at P = 1800 (the CVODES benchmarks compare them).
//
// Cost (d = 2, with J, RFF m = 900, P = 1800). One RHS call per point: the
// field with D2V and ParameterJacobian (features twice, ~0.1 MFlop, and the
// dense d x P, d*d x P parameter Jacobians written), then per parameter
// g' = DV g + dV_p (8 flops), M = D2V . g + dDV_p (16), G' = M Jt + DV G (32):
// ~56 flops x 1800 = 0.1 MFlop; ~0.2 MFlop in all, reading s and the
// parameter Jacobians (86 kB each) and writing s' (86 kB). Per step CVODES adds ~25 passes (Nordsieck predictor q(q+1)/2,
// corrector, update q+1) over the point's 10806 numbers. The measured step
// and RHS counts and the time for 1645 points at rtol 1e-6 are in
// results/benchmarks/README.md ("Flop estimates").
//
// Vector operations. The serial N_Vector operations CVODES uses per step
// (linear sums, scalings, the fused linear combination and scale-add) are
// replaced by compiled loops in this file (AVX2/AVX-512 clones, no FMA, so
// bit-identical on every machine): Debian's SUNDIALS 6.4 is built without
// optimisation.
//
// Stacking. Points are integrated in fixed blocks of about points_per_block
// points (sensitivity_points_per_block for kAugmented with sensitivities),
// one CVODES state vector per block:
//   y = [y_{i0}; y_{i0+1}; ...],  s_p = [s_p,{i0}; s_p,{i0+1}; ...]
// so that each N_Vector operation (there are P of them per sensitivity
// operation) does real work. The points of a block share step sizes and
// orders. The error norm is, by default, the maximum over the block's points
// of each point's own WRMS norm (ErrorNorm::kPointMax), so every point meets
// the tolerance as if integrated alone (only with more steps than it alone
// would need); ErrorNorm::kBlockRms is CVODES's plain WRMS over the whole
// block, which lets one hard point's error be diluted by the easy ones
// (by up to sqrt(block size)). Block boundaries depend only on N and the
// block size, never on num_threads, so results are bit-identical for
// any thread count. Results do depend (to within the tolerance) on the
// block size, because step sizes are shared.
//
// Output layout: FlowOutputs (integrators/flow.hpp).
//
// Failures (CVODES error return, a non-finite field value, a non-finite
// result) throw NumericalError naming the block's point range, the point
// responsible when known, the time reached, and CVODES's own message; CVODES
// never prints.
#include <array>
#include <Eigen/Core>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"

namespace diffeoflow {

enum class CvodesSensitivityMethod {
  kStaggered,     // CV_STAGGERED: state corrector converges first, then all
                  // sensitivities together (one fixed-point solver for Ns).
  kSimultaneous,  // CV_SIMULTANEOUS: state and sensitivities in one iteration.
  kAugmented,     // no CVodeSensInit: the sensitivities are appended to the
                  // state (one N_Vector, see "Augmented state" above).
};
template <>
struct EnumNames<CvodesSensitivityMethod> {
  static constexpr std::string_view kWhat = "cvodes.sensitivity_method";
  static constexpr std::array<std::pair<CvodesSensitivityMethod, std::string_view>, 3> kValues = {
      {{CvodesSensitivityMethod::kStaggered, "staggered"},
       {CvodesSensitivityMethod::kSimultaneous, "simultaneous"},
       {CvodesSensitivityMethod::kAugmented, "augmented"}}};
};

enum class CvodesErrorNorm {
  kPointMax,  // max over points of the per-point WRMS norm (per-point control)
  kBlockRms,  // CVODES's WRMS norm over the whole stacked block
};
template <>
struct EnumNames<CvodesErrorNorm> {
  static constexpr std::string_view kWhat = "cvodes.error_norm";
  static constexpr std::array<std::pair<CvodesErrorNorm, std::string_view>, 2> kValues = {
      {{CvodesErrorNorm::kPointMax, "point_max"}, {CvodesErrorNorm::kBlockRms, "block_rms"}}};
};

struct CvodesFlowOptions {
  double horizon = 2.0;        // T, signed; T < 0 integrates backwards, T = 0 is the identity
  double rtol = 1e-8;          // CVodeSStolerances relative tolerance (state and J)
  double atol = 1e-10;         // absolute tolerance (state and J)
  double sensitivity_rtol = -1.0;  // < 0: same as rtol
  double sensitivity_atol = -1.0;  // < 0: same as atol
  // Include the parameter sensitivities in the local error test
  // (CVodeSetSensErrCon). Off (default), the step sizes are chosen for gamma
  // and J only and the sensitivities ride along. kStaggered: their corrector
  // still converges to the tolerances above. kAugmented: the fixed-point
  // corrector's convergence test also reads gamma and J only; the s_p
  // equations are linear with the same operator DV as J's (plus forcing
  // from gamma and g), so their iteration error contracts at the same rate
  // as J's, which is tested. Measured (RFF m = 900, 64 points, rtol 1e-6):
  // on doubles the steps (123 vs 61) and the time; at rtol 1e-10 both
  // settings agree to < 1e3 rtol and match central differences (tests).
  bool sensitivity_error_control = false;
  CvodesSensitivityMethod sensitivity_method = CvodesSensitivityMethod::kAugmented;
  CvodesErrorNorm error_norm = CvodesErrorNorm::kPointMax;
  long max_steps = 20000;      // CVodeSetMaxNumSteps, per block
  int max_order = 12;          // CVodeSetMaxOrd (Adams: 1..12)
  // Stacking; blocks have floor or ceil of N / ceil(N / this) points. With
  // CVODES's sensitivity module (kStaggered, kSimultaneous) the cost is
  // CVODES's ~50 vector passes per step over P * block * (d + d^2) numbers,
  // whatever the block; small blocks waste fewer steps on their hardest
  // point and stay in cache. Without sensitivities, small blocks win too
  // (per-vector overhead); 16 was the fastest block size measured either way.
  int points_per_block = 16;
  // The block size for kAugmented with sensitivities: one point's state is
  // then (1 + P) (d + d*d) numbers (86 kB at P = 1800, d = 2), and CVODES
  // keeps ~15 vectors of it (~1.3 MB at max order 5), so a single point per
  // block stays near the 1 MB L2 and is stepped at its own pace rather than
  // its block's hardest point's; one point per block was the fastest
  // measured.
  int sensitivity_points_per_block = 1;
  int num_threads = 1;         // parallel over blocks, one CVODES instance per thread

  // True when every option is in range; otherwise false with *error naming
  // the option (as "cvodes.<name>") and the value.
  bool IsValid(std::string* error) const;
};

// Counters summed over all blocks of one Evaluate call (max_block_steps is
// the largest number of steps any block took).
struct CvodesFlowStats {
  long num_blocks = 0;
  long steps = 0;
  long max_block_steps = 0;
  long rhs_evaluations = 0;
  long sensitivity_rhs_evaluations = 0;  // calls of the all-at-once sensitivity RHS
  long error_test_failures = 0;
  long nonlinear_convergence_failures = 0;

  // Adds other's counters (the largest max_block_steps).
  void Accumulate(const CvodesFlowStats& other);
};

class CvodesFlow final : public Flow {
 public:
  // Throws InputError when !options.IsValid().
  explicit CvodesFlow(const CvodesFlowOptions& options);

  double Horizon() const override { return options_.horizon; }
  int NumThreads() const override { return options_.num_threads; }
  const CvodesFlowOptions& options() const { return options_; }

  void Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                const FlowRequest& request, FlowOutputs* outputs) const override;

  // As Evaluate, and fills *stats (may be null).
  void Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                const FlowRequest& request, FlowOutputs* outputs,
                CvodesFlowStats* stats) const;

  // x = d^-1(z) as the backward flow gamma(z, -T), integrated by CVODES with
  // the same options: the true inverse to the tolerance. (Newton on the
  // forward CVODES map, the base-class default, cannot do better: that map
  // is itself only accurate to the tolerance.)
  Eigen::MatrixXd Inverse(const VectorField& field,
                          const Eigen::Ref<const Eigen::MatrixXd>& z) const override;

 private:
  CvodesFlowOptions options_;
};

}  // namespace diffeoflow
