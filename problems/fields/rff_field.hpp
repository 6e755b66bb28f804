#pragma once
// Random Fourier feature field (docs/design.md §1.4):
//   V(s)     = W^T tau(s),   tau_i(s) = sqrt(2/m) cos(u_i),   u_i = alpha_i^T s + beta_i
//   Dtau_ib  = -sqrt(2/m) sin(u_i) alpha_ib
//   D2tau_ibc= -sqrt(2/m) cos(u_i) alpha_ib alpha_ic
// beta_i ~ U(0, 2 pi); alpha_i ~ N(0, sigma^2 I_d) with
//   kKernelExpMinusL:  sigma^2 = 2 l  -> E[tau(s)^T tau(s')] = exp(-l |s - s'|^2)   (default)
//   kSeedDocument:     sigma^2 = l    -> exp(-l/2 |s - s'|^2)  (the seed's eq. (2.24))
// The convention is part of the field's state: record it with every result.
//
// Storage: alpha m x d column-major (alpha(i, b) = alpha[i + m*b]), beta m.
// Parameters as in LinearField: theta[d*i + c] = W(i, c).
//
// The full state (what a model file must store to restore the field bit for
// bit): d, m, alpha (m x d), beta (m), theta (d*m), plus the metadata l,
// seed and convention (they generated alpha and beta; evaluation reads only
// alpha, beta and theta). Restore with the explicit-features constructor.
//
// Seeded draw (DrawFeatures), documented so that any implementation can
// reproduce it: rng = std::mt19937_64(seed) (its output sequence is fixed by
// the standard); U = ((rng() >> 11) + 0.5) * 2^-53 in (0, 1);
// Box-Muller pairs from two successive U's (u1 then u2):
//   z0 = sqrt(-2 ln u1) cos(2 pi u2),   z1 = sqrt(-2 ln u1) sin(2 pi u2),
// z0 then z1 used in turn; the cos/sin come from FastSinCos (pure IEEE
// arithmetic), ln from std::log (libm: may differ by an ulp between C
// libraries; the explicit constructor exists for exact restoration).
// alpha is filled row by row (alpha(0,0), alpha(0,1), ..., alpha(1,0), ...)
// with sigma * z; when m*d is odd the last pair's z1 is dropped. Then
// beta_i = 2 pi U, i = 0..m-1, from the same generator.
//
// Evaluate without D2V takes a fast path. For d <= 3 it is one fused pass
// over blocks of 8 features: u = alpha s + beta, the FastSinCos kernel and
//   v_a   = sqrt(2/m) sum_i W_ia cos(u_i),
//   DV_ab = -sqrt(2/m) sum_i (W_ia sin(u_i)) alpha_ib
// so that u, sin u, cos u never leave registers. Sums run in 8 fixed lanes
// (lane k takes i = k mod 8) reduced in a fixed order, so every vector
// width (SSE2, AVX2, AVX-512 clones, no FMA in the default build) gives the
// same bits. Other d: u, FastSinCos, then ContractFeatures
// (feature_contraction.hpp). AccumulateAdjoint (each stage of the flow's
// adjoint, e.g. Adam's gradient) takes the same kind of fused pass for
// d <= 3, with the phases recomputed and W_bar written per feature. With D2V, or in
// ParameterJacobian / AccumulateParameterGradient, and for d > 3, the
// LinearField formulas run on Features().
// Packed copy for the fused pass (rebuilt by the constructors and
// SetParameters): packed_ holds ceil(m/8) blocks of 8 (1 + 2d) doubles,
// block j = [beta(8) | alpha(:,0)(8) .. alpha(:,d-1)(8) | W(:,0)(8) ..
// W(:,d-1)(8)] for features 8j .. 8j+7, zero-padded past m: one contiguous
// stream of 40 bytes per feature for d = 2 (36 kB at m = 900, inside L1).
#include <array>
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "problems/fields/linear_field.hpp"

namespace diffeoflow {

enum class RffConvention {
  kKernelExpMinusL,  // alpha ~ N(0, 2 l I): kernel exp(-l |s - s'|^2)
  kSeedDocument,     // alpha ~ N(0, l I):   kernel exp(-l/2 |s - s'|^2)
};
template <>
struct EnumNames<RffConvention> {
  static constexpr std::string_view kWhat = "RFF convention";
  static constexpr std::array<std::pair<RffConvention, std::string_view>, 2> kValues = {
      {{RffConvention::kKernelExpMinusL, "kernel-exp-minus-l"},
       {RffConvention::kSeedDocument, "seed-document"}}};
};

class RffField final : public LinearField {
 public:
  // Draws m features for the kernel width l (> 0) from seed; W = 0.
  // Throws InputError on dim < 1, m < 1 or l <= 0 (or non-finite).
  RffField(int dim, int num_features, double l, std::uint64_t seed,
           RffConvention convention = RffConvention::kKernelExpMinusL);
  // Explicit features (for restoring from a model file): alpha m x d,
  // beta m. l, seed and convention are recorded, not used. W = 0.
  // Throws InputError on inconsistent sizes or non-finite entries.
  RffField(Eigen::MatrixXd alpha, Eigen::VectorXd beta, double l, std::uint64_t seed,
           RffConvention convention);

  // The seeded draw described above.
  static void DrawFeatures(int dim, int num_features, double l, std::uint64_t seed,
                           RffConvention convention, Eigen::MatrixXd* alpha,
                           Eigen::VectorXd* beta);

  std::string Name() const override { return "rff"; }
  std::unique_ptr<VectorField> Clone() const override;
  std::unique_ptr<VectorField::Workspace> NewWorkspace() const override;
  std::optional<double> LipschitzBound() const override;

  const Eigen::MatrixXd& Alpha() const { return alpha_; }
  const Eigen::VectorXd& Beta() const { return beta_; }
  double L() const { return l_; }
  std::uint64_t Seed() const { return seed_; }
  RffConvention Convention() const { return convention_; }

  void Features(const double* s, double* phi, double* Dphi, double* D2phi,
                VectorField::Workspace& workspace) const override;
  void Evaluate(const double* s, double* v, double* DV, double* D2V,
                VectorField::Workspace& workspace) const override;
  void AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                         double* s_bar, double* theta_bar,
                         VectorField::Workspace& workspace) const override;
  // LinearField::SetParameters, then the packed copy above.
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) override;

 private:
  void RebuildProducts();
  // u = alpha s + beta, then sin u and cos u, into the workspace.
  void Phases(const double* s, VectorField::Workspace& workspace) const;

  Eigen::MatrixXd alpha_;
  Eigen::VectorXd beta_;
  Eigen::VectorXd packed_;  // blocks of 8 features, see above
  double l_;
  std::uint64_t seed_;
  RffConvention convention_;
};

}  // namespace diffeoflow
