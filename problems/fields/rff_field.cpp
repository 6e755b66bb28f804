// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/rff_field.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/fields/fast_sincos.hpp"
#include "problems/fields/feature_contraction.hpp"
#include "problems/random_draws.hpp"

namespace diffeoflow {
namespace {

constexpr double kTwoPi = 6.283185307179586476925286766559;

class RffWorkspace final : public LinearField::FeatureWorkspace {
 public:
  RffWorkspace(int m, int d) : FeatureWorkspace(m, d), u(m), sin_u(m), cos_u(m) {}
  Eigen::VectorXd u;
  Eigen::VectorXd sin_u;
  Eigen::VectorXd cos_u;
};

// u = alpha s + beta, column by column: contiguous axpys that vectorise
// (AVX2 clone where available; elementwise, so both clones agree exactly).
DIFFEOFLOW_SIMD_CLONES
void AffinePhases(int m, int d, const double* __restrict alpha, const double* __restrict beta,
                  const double* s, double* __restrict u) {
  const double s0 = s[0];
  if (d == 2) {
    const double s1 = s[1];
    for (int i = 0; i < m; ++i) u[i] = (beta[i] + alpha[i] * s0) + alpha[m + i] * s1;
    return;
  }
  for (int i = 0; i < m; ++i) u[i] = beta[i] + alpha[i] * s0;
  for (int b = 1; b < d; ++b) {
    const double sb = s[b];
    const double* __restrict column = alpha + static_cast<long>(m) * b;
    for (int i = 0; i < m; ++i) u[i] += column[i] * sb;
  }
}

// Lanes of the fused kernel's partial sums: 8 doubles fill one AVX-512
// register, two AVX2 or four SSE2 ones; the lane structure, not the vector
// width, fixes the summation order.
constexpr int kLanes = 8;

inline double ReduceLanes(const double* t) {
  return ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]));
}

// A packed block's sin u and cos u, u = alpha s + beta, in the association of
// AffinePhases: (beta + alpha_0 s_0) + alpha_1 s_1 + ... The forward and the
// reverse pass both call it, so the reverse sees the forward's phases bit
// for bit.
template <int D>
inline __attribute__((always_inline)) void BlockPhases(const double* __restrict beta,
                                                       const double* __restrict alpha,
                                                       const double (&sv)[D], double (&sn)[kLanes],
                                                       double (&cs)[kLanes]) {
  for (int k = 0; k < kLanes; ++k) {
    double u = beta[k] + alpha[k] * sv[0];
    for (int b = 1; b < D; ++b) u += alpha[kLanes * b + k] * sv[b];
    fast_sincos_detail::SinCosKernel(u, sn[k], cs[k]);
  }
}

// The number of packed blocks for m features (rff_field.hpp).
constexpr int PackedBlocks(int m) { return (m + kLanes - 1) / kLanes; }

// packed: ceil(m / 8) blocks of 8 features (rff_field.hpp). DV may be null.
template <int D, bool kWithDV>
inline __attribute__((always_inline)) void FusedValueAndJacobian(
    int num_blocks, const double* __restrict packed, const double* s, double scale_v,
    double scale_dv, double* v, double* DV) {
  constexpr int kStride = kLanes * (1 + 2 * D);
  double sv[D];
  for (int b = 0; b < D; ++b) sv[b] = s[b];
  double acc_v[D][kLanes] = {};
  double acc_dv[D][D][kLanes] = {};
  for (int block = 0; block < num_blocks; ++block) {
    const double* beta = packed + static_cast<long>(kStride) * block;
    const double* alpha = beta + kLanes;          // alpha_b at alpha + kLanes * b
    const double* w = alpha + kLanes * D;         // W_a at w + kLanes * a
    double sn[kLanes], cs[kLanes];
    BlockPhases<D>(beta, alpha, sv, sn, cs);
    for (int a = 0; a < D; ++a) {
      for (int k = 0; k < kLanes; ++k) acc_v[a][k] += w[kLanes * a + k] * cs[k];
      if constexpr (kWithDV) {
        double ws[kLanes];
        for (int k = 0; k < kLanes; ++k) ws[k] = w[kLanes * a + k] * sn[k];
        for (int b = 0; b < D; ++b)
          for (int k = 0; k < kLanes; ++k) acc_dv[a][b][k] += ws[k] * alpha[kLanes * b + k];
      }
    }
  }
  for (int a = 0; a < D; ++a) v[a] = scale_v * ReduceLanes(acc_v[a]);
  if constexpr (kWithDV) {
    for (int b = 0; b < D; ++b)
      for (int a = 0; a < D; ++a) DV[a + D * b] = scale_dv * ReduceLanes(acc_dv[a][b]);
  }
}

DIFFEOFLOW_SIMD_CLONES
void FusedValueAndJacobian(int d, int num_blocks, const double* packed, const double* s,
                           double scale_v, double scale_dv, double* v, double* DV) {
  // One instantiation per (d, DV wanted): no branch inside the lane loops.
#define DIFFEOFLOW_FUSED(D)                                                                \
  return DV ? FusedValueAndJacobian<D, true>(num_blocks, packed, s, scale_v, scale_dv, v, DV) \
            : FusedValueAndJacobian<D, false>(num_blocks, packed, s, scale_v, scale_dv, v, DV)
  switch (d) {
    case 1: DIFFEOFLOW_FUSED(1);
    case 2: DIFFEOFLOW_FUSED(2);
    default: DIFFEOFLOW_FUSED(3);
  }
#undef DIFFEOFLOW_FUSED
}

// The reverse of the fused pass (LinearField's adjoint formulas with the RFF
// features written out): per feature i, with g_i = DV_bar alpha_i,
//   W_bar(i, a) += sqrt(2/m) (cos u_i v_bar_a - sin u_i g_ia)
//   s_bar       -= sqrt(2/m) sum_i alpha_i (sin u_i W_i.v_bar + cos u_i W_i.g_i)
// one stream over the packed blocks, with u and its sine and cosine
// recomputed as the forward pass does (so the reverse needs no tape), and
// Dphi, D2phi never stored. DV_bar may be null.
// W_bar is written per feature, so the lanes fix only s_bar's summation order.
template <int D, bool kWithDVbar>
inline __attribute__((always_inline)) void FusedAdjoint(int num_features,
                                                        const double* __restrict packed,
                                                        const double* s, const double* v_bar,
                                                        const double* DV_bar, double scale,
                                                        double* s_bar,
                                                        double* __restrict theta_bar) {
  constexpr int kStride = kLanes * (1 + 2 * D);
  double sv[D], vb[D], dvb[D][D];
  for (int b = 0; b < D; ++b) sv[b] = s[b];
  for (int a = 0; a < D; ++a) vb[a] = v_bar[a];
  if constexpr (kWithDVbar) {
    for (int b = 0; b < D; ++b)
      for (int a = 0; a < D; ++a) dvb[a][b] = DV_bar[a + D * b];
  }
  double acc_s[D][kLanes] = {};
  const int num_blocks = PackedBlocks(num_features);
  for (int block = 0; block < num_blocks; ++block) {
    const double* beta = packed + static_cast<long>(kStride) * block;
    const double* alpha = beta + kLanes;
    const double* w = alpha + kLanes * D;
    double sn[kLanes], cs[kLanes];
    BlockPhases<D>(beta, alpha, sv, sn, cs);
    double g[D][kLanes] = {};
    if constexpr (kWithDVbar) {
      for (int a = 0; a < D; ++a)
        for (int b = 0; b < D; ++b)
          for (int k = 0; k < kLanes; ++k) g[a][k] += dvb[a][b] * alpha[kLanes * b + k];
    }
    double w_v[kLanes] = {}, w_g[kLanes] = {};
    double w_bar[D][kLanes];
    for (int a = 0; a < D; ++a) {
      for (int k = 0; k < kLanes; ++k) {
        w_v[k] += w[kLanes * a + k] * vb[a];
        w_bar[a][k] = cs[k] * vb[a];
      }
      if constexpr (kWithDVbar) {
        for (int k = 0; k < kLanes; ++k) {
          w_g[k] += w[kLanes * a + k] * g[a][k];
          w_bar[a][k] -= sn[k] * g[a][k];
        }
      }
    }
    for (int c = 0; c < D; ++c)
      for (int k = 0; k < kLanes; ++k)
        acc_s[c][k] += alpha[kLanes * c + k] * (sn[k] * w_v[k] + cs[k] * w_g[k]);
    // theta_bar has no padding features: the last block writes only its own.
    const int count = std::min(kLanes, num_features - kLanes * block);
    double* out = theta_bar + static_cast<long>(D) * kLanes * block;
    for (int k = 0; k < count; ++k)
      for (int a = 0; a < D; ++a) out[D * k + a] += scale * w_bar[a][k];
  }
  for (int c = 0; c < D; ++c) s_bar[c] -= scale * ReduceLanes(acc_s[c]);
}

DIFFEOFLOW_SIMD_CLONES
void FusedAdjoint(int d, int num_features, const double* packed, const double* s,
                  const double* v_bar, const double* DV_bar, double scale, double* s_bar,
                  double* theta_bar) {
#define DIFFEOFLOW_FUSED(D)                                                                   \
  return DV_bar ? FusedAdjoint<D, true>(num_features, packed, s, v_bar, DV_bar, scale, s_bar,  \
                                        theta_bar)                                             \
                : FusedAdjoint<D, false>(num_features, packed, s, v_bar, DV_bar, scale, s_bar, \
                                         theta_bar)
  switch (d) {
    case 1: DIFFEOFLOW_FUSED(1);
    case 2: DIFFEOFLOW_FUSED(2);
    default: DIFFEOFLOW_FUSED(3);
  }
#undef DIFFEOFLOW_FUSED
}

}  // namespace

// sqrt(2/m) sum_i |w_i| |alpha_i| (experiments/analysis/certificate.hpp, section 1).
std::optional<double> RffField::LipschitzBound() const {
  const int d = Dim();
  double sum = 0.0;
  for (int i = 0; i < NumFeatures(); ++i) sum += theta_.segment(d * i, d).norm() * alpha_.row(i).norm();
  return std::sqrt(2.0 / NumFeatures()) * sum;
}

void RffField::DrawFeatures(int dim, int num_features, double l, std::uint64_t seed,
                            RffConvention convention, Eigen::MatrixXd* alpha,
                            Eigen::VectorXd* beta) {
  if (dim < 1 || num_features < 1) {
    throw InputError("RFF field: dimension and feature count must be positive, got d = " +
                     std::to_string(dim) + ", m = " + std::to_string(num_features));
  }
  if (!(l > 0.0) || !std::isfinite(l)) {
    throw InputError("RFF field: kernel width l must be positive and finite, got " +
                     std::to_string(l));
  }
  const double sigma =
      std::sqrt(convention == RffConvention::kKernelExpMinusL ? 2.0 * l : l);
  std::mt19937_64 rng(seed);
  alpha->resize(num_features, dim);
  beta->resize(num_features);
  const long total = static_cast<long>(num_features) * dim;
  for (long k = 0; k < total; k += 2) {
    const double u1 = OpenUniform(rng);
    const double u2 = OpenUniform(rng);
    const double radius = std::sqrt(-2.0 * std::log(u1));
    double s = 0.0, c = 0.0;
    FastSinCos(kTwoPi * u2, &s, &c);
    (*alpha)(k / dim, k % dim) = sigma * radius * c;
    if (k + 1 < total) (*alpha)((k + 1) / dim, (k + 1) % dim) = sigma * radius * s;
  }
  for (int i = 0; i < num_features; ++i) (*beta)[i] = kTwoPi * OpenUniform(rng);
}

RffField::RffField(int dim, int num_features, double l, std::uint64_t seed,
                   RffConvention convention)
    : LinearField(std::max(dim, 1), std::max(num_features, 1)),
      l_(l),
      seed_(seed),
      convention_(convention) {
  DrawFeatures(dim, num_features, l, seed, convention, &alpha_, &beta_);
  RebuildProducts();
}

RffField::RffField(Eigen::MatrixXd alpha, Eigen::VectorXd beta, double l, std::uint64_t seed,
                   RffConvention convention)
    : LinearField(std::max<int>(static_cast<int>(alpha.cols()), 1),
                  std::max<int>(static_cast<int>(alpha.rows()), 1)),
      alpha_(std::move(alpha)),
      beta_(std::move(beta)),
      l_(l),
      seed_(seed),
      convention_(convention) {
  if (alpha_.rows() < 1 || alpha_.cols() < 1) {
    throw InputError("RFF field: alpha must be m x d with m, d >= 1, got " +
                     std::to_string(alpha_.rows()) + " x " + std::to_string(alpha_.cols()));
  }
  if (beta_.size() != alpha_.rows()) {
    throw InputError("RFF field: beta has " + std::to_string(beta_.size()) +
                     " entries, alpha has " + std::to_string(alpha_.rows()) + " rows");
  }
  if (!alpha_.allFinite() || !beta_.allFinite()) {
    throw InputError("RFF field: alpha and beta must be finite");
  }
  RebuildProducts();
}

void RffField::SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  LinearField::SetParameters(theta);
  RebuildProducts();
}

void RffField::RebuildProducts() {
  if (d_ > 3) return;  // the generic path reads theta directly
  const int num_blocks = PackedBlocks(m_);
  const int stride = kLanes * (1 + 2 * d_);
  // Padding features (m up to a multiple of 8) are all zero: u = 0 and
  // W = 0, so they add exact zeros to every sum.
  packed_.setZero(static_cast<Eigen::Index>(stride) * num_blocks);
  for (int i = 0; i < m_; ++i) {
    double* block = packed_.data() + static_cast<long>(stride) * (i / kLanes);
    const int k = i % kLanes;
    block[k] = beta_[i];
    for (int b = 0; b < d_; ++b) block[kLanes * (1 + b) + k] = alpha_(i, b);
    for (int a = 0; a < d_; ++a) block[kLanes * (1 + d_ + a) + k] = theta_[d_ * i + a];
  }
}

std::unique_ptr<VectorField> RffField::Clone() const { return std::make_unique<RffField>(*this); }

std::unique_ptr<VectorField::Workspace> RffField::NewWorkspace() const {
  return std::make_unique<RffWorkspace>(m_, d_);
}

void RffField::Phases(const double* s, VectorField::Workspace& workspace) const {
  auto& ws = static_cast<RffWorkspace&>(workspace);
  AffinePhases(m_, d_, alpha_.data(), beta_.data(), s, ws.u.data());
  FastSinCos(ws.u.data(), ws.sin_u.data(), ws.cos_u.data(), m_);
}

void RffField::Features(const double* s, double* phi, double* Dphi, double* D2phi,
                        VectorField::Workspace& workspace) const {
  Phases(s, workspace);
  auto& ws = static_cast<RffWorkspace&>(workspace);
  const double scale = std::sqrt(2.0 / m_);
  const double* sn = ws.sin_u.data();
  const double* cs = ws.cos_u.data();
  if (phi) {
    for (int i = 0; i < m_; ++i) phi[i] = scale * cs[i];
  }
  if (Dphi) {
    for (int b = 0; b < d_; ++b) {
      const double* ab = alpha_.data() + static_cast<long>(m_) * b;
      double* out = Dphi + static_cast<long>(m_) * b;
      for (int i = 0; i < m_; ++i) out[i] = -scale * sn[i] * ab[i];
    }
  }
  if (D2phi) {
    for (int c = 0; c < d_; ++c) {
      const double* ac = alpha_.data() + static_cast<long>(m_) * c;
      for (int b = 0; b < d_; ++b) {
        const double* ab = alpha_.data() + static_cast<long>(m_) * b;
        double* out = D2phi + static_cast<long>(m_) * (b + d_ * c);
        for (int i = 0; i < m_; ++i) out[i] = -scale * cs[i] * ab[i] * ac[i];
      }
    }
  }
}

void RffField::Evaluate(const double* s, double* v, double* DV, double* D2V,
                        VectorField::Workspace& workspace) const {
  if (D2V) {
    LinearField::Evaluate(s, v, DV, D2V, workspace);
    return;
  }
  const double scale = std::sqrt(2.0 / m_);
  if (d_ <= 3) {
    FusedValueAndJacobian(d_, PackedBlocks(m_), packed_.data(), s, scale, -scale, v, DV);
    return;
  }
  Phases(s, workspace);
  auto& ws = static_cast<RffWorkspace&>(workspace);
  ContractFeatures(d_, m_, theta_.data(), ws.cos_u.data(), ws.sin_u.data(), alpha_.data(),
                   scale, -scale, v, DV);
}

void RffField::AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                 double* s_bar, double* theta_bar,
                                 VectorField::Workspace& workspace) const {
  if (d_ > 3) {
    LinearField::AccumulateAdjoint(s, v_bar, DV_bar, s_bar, theta_bar, workspace);
    return;
  }
  FusedAdjoint(d_, m_, packed_.data(), s, v_bar, DV_bar, std::sqrt(2.0 / m_), s_bar, theta_bar);
}

}  // namespace diffeoflow
