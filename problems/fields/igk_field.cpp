// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/igk_field.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/fields/fast_exp.hpp"
#include "problems/fields/feature_contraction.hpp"

namespace diffeoflow {
namespace {

class IgkWorkspace final : public LinearField::FeatureWorkspace {
 public:
  IgkWorkspace(int m, int d) : FeatureWorkspace(m, d), e(m, d), k(m) {}
  Eigen::MatrixXd e;  // s - c_i, m x d
  Eigen::VectorXd k;
};

void CheckL(double l) {
  if (!(l > 0.0) || !std::isfinite(l)) {
    throw InputError("IGK field: kernel width l must be positive and finite, got " +
                     std::to_string(l));
  }
}

int CentreCount(const Eigen::MatrixXd& centres) {
  if (centres.rows() < 1 || centres.cols() < 1) {
    throw InputError("IGK field: centres must be m x d with m, d >= 1, got " +
                     std::to_string(centres.rows()) + " x " + std::to_string(centres.cols()));
  }
  if (!centres.allFinite()) throw InputError("IGK field: centres must be finite");
  return static_cast<int>(centres.rows());
}

// The adjoint of LinearField with the Gaussian features written out: with
// g_i = DV_bar e_i and V = W^T k,
//   W_bar(i, a) += k_i (v_bar_a - 2 l g_ia)
//   s_bar       += sum_i k_i e_i (4 l^2 W_i.g_i - 2 l W_i.v_bar) - 2 l DV_bar^T V
// in one pass over e and k (Kernels), Dphi and D2phi never stored. DV_bar
// may be null. Partial sums by lane (i mod kAdjointLanes), as in
// feature_contraction.cpp, so the order does not depend on the vector width.
constexpr int kAdjointLanes = 4;

inline double ReduceAdjointLanes(const double* t) { return (t[0] + t[1]) + (t[2] + t[3]); }

template <int D, bool kWithDVbar>
inline __attribute__((always_inline)) void FeatureAdjoint(
    int i, int lane, const double* __restrict theta, const double* __restrict k,
    const double* __restrict e, int m, double two_l, const double (&vb)[D],
    const double (&dvb)[D][D], double (&acc_s)[D][kAdjointLanes],
    double (&acc_v)[D][kAdjointLanes], double* __restrict theta_bar) {
  double g[D] = {};
  if constexpr (kWithDVbar) {
    for (int a = 0; a < D; ++a)
      for (int b = 0; b < D; ++b) g[a] += dvb[a][b] * e[i + static_cast<long>(m) * b];
  }
  double w_v = 0.0, w_g = 0.0;
  for (int a = 0; a < D; ++a) {
    const double w = theta[D * i + a];
    w_v += w * vb[a];
    theta_bar[D * i + a] += k[i] * (vb[a] - two_l * g[a]);
    if constexpr (kWithDVbar) {
      w_g += w * g[a];
      acc_v[a][lane] += k[i] * w;
    }
  }
  const double t = k[i] * (two_l * two_l * w_g - two_l * w_v);
  for (int c = 0; c < D; ++c) acc_s[c][lane] += t * e[i + static_cast<long>(m) * c];
}

template <int D, bool kWithDVbar>
inline __attribute__((always_inline)) void FusedAdjoint(int m, const double* __restrict theta,
                                                        const double* __restrict k,
                                                        const double* __restrict e,
                                                        double two_l, const double* v_bar,
                                                        const double* DV_bar, double* s_bar,
                                                        double* __restrict theta_bar) {
  double vb[D], dvb[D][D] = {};
  for (int a = 0; a < D; ++a) vb[a] = v_bar[a];
  if constexpr (kWithDVbar) {
    for (int b = 0; b < D; ++b)
      for (int a = 0; a < D; ++a) dvb[a][b] = DV_bar[a + D * b];
  }
  double acc_s[D][kAdjointLanes] = {};
  double acc_v[D][kAdjointLanes] = {};
  int i = 0;
  for (; i + kAdjointLanes <= m; i += kAdjointLanes) {
    for (int lane = 0; lane < kAdjointLanes; ++lane) {
      FeatureAdjoint<D, kWithDVbar>(i + lane, lane, theta, k, e, m, two_l, vb, dvb, acc_s, acc_v,
                                    theta_bar);
    }
  }
  for (int lane = 0; i < m; ++i, ++lane) {
    FeatureAdjoint<D, kWithDVbar>(i, lane, theta, k, e, m, two_l, vb, dvb, acc_s, acc_v,
                                  theta_bar);
  }
  for (int c = 0; c < D; ++c) {
    double sum = ReduceAdjointLanes(acc_s[c]);
    if constexpr (kWithDVbar) {
      double dvb_t_v = 0.0;
      for (int a = 0; a < D; ++a) dvb_t_v += dvb[a][c] * ReduceAdjointLanes(acc_v[a]);
      sum -= two_l * dvb_t_v;
    }
    s_bar[c] += sum;
  }
}

DIFFEOFLOW_SIMD_CLONES
void FusedAdjoint(int d, int m, const double* theta, const double* k, const double* e,
                  double two_l, const double* v_bar, const double* DV_bar, double* s_bar,
                  double* theta_bar) {
#define DIFFEOFLOW_FUSED(D)                                                                   \
  return DV_bar ? FusedAdjoint<D, true>(m, theta, k, e, two_l, v_bar, DV_bar, s_bar, theta_bar) \
                : FusedAdjoint<D, false>(m, theta, k, e, two_l, v_bar, DV_bar, s_bar, theta_bar)
  switch (d) {
    case 1: DIFFEOFLOW_FUSED(1);
    case 2: DIFFEOFLOW_FUSED(2);
    default: DIFFEOFLOW_FUSED(3);
  }
#undef DIFFEOFLOW_FUSED
}

}  // namespace

Eigen::MatrixXd IgkGrid::Centres() const {
  const Eigen::Index d = lower.size();
  if (d < 1 || upper.size() != d || static_cast<Eigen::Index>(counts.size()) != d) {
    throw InputError("IGK grid: lower, upper and counts must have the same length >= 1 (got " +
                     std::to_string(lower.size()) + ", " + std::to_string(upper.size()) + ", " +
                     std::to_string(counts.size()) + ")");
  }
  if (!(margin >= 0.0) || !std::isfinite(margin)) {
    throw InputError("IGK grid: margin must be >= 0, got " + std::to_string(margin));
  }
  long m = 1;
  for (Eigen::Index b = 0; b < d; ++b) {
    if (!(upper[b] > lower[b]) || !std::isfinite(lower[b]) || !std::isfinite(upper[b])) {
      throw InputError("IGK grid: coordinate " + std::to_string(b) +
                       " needs finite lower < upper, got [" + std::to_string(lower[b]) + ", " +
                       std::to_string(upper[b]) + "]");
    }
    if (counts[b] < 1) {
      throw InputError("IGK grid: coordinate " + std::to_string(b) +
                       " needs at least one point, got " + std::to_string(counts[b]));
    }
    m *= counts[b];
    if (m > 100000000) throw InputError("IGK grid: more than 1e8 centres");
  }
  Eigen::MatrixXd centres(m, d);
  long stride = 1;
  for (Eigen::Index b = 0; b < d; ++b) {
    const double width = upper[b] - lower[b];
    const double lo = lower[b] - margin * width;
    const double hi = upper[b] + margin * width;
    const int n = counts[b];
    for (long i = 0; i < m; ++i) {
      const long j = (i / stride) % n;
      // lo + j (hi - lo) / (n - 1), written so both ends are hit exactly.
      centres(i, b) = n == 1 ? 0.5 * (lo + hi)
                             : (j == n - 1 ? hi : lo + (hi - lo) * (static_cast<double>(j) / (n - 1)));
    }
    stride *= n;
  }
  return centres;
}

IgkField::IgkField(const IgkGrid& grid, double l)
    : IgkField(grid.Centres(), l) {
  grid_ = grid;
}

IgkField::IgkField(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int n_per_dim,
                   double l, double margin)
    : IgkField(IgkGrid{lower, upper, std::vector<int>(std::max<Eigen::Index>(lower.size(), 0),
                                                      n_per_dim),
                       margin},
               l) {}

IgkField::IgkField(Eigen::MatrixXd centres, double l)
    : LinearField(static_cast<int>(std::max<Eigen::Index>(centres.cols(), 1)),
                  std::max(CentreCount(centres), 1)),
      centres_(std::move(centres)),
      l_(l) {
  CheckL(l);
}

std::unique_ptr<VectorField> IgkField::Clone() const { return std::make_unique<IgkField>(*this); }

// sqrt(2 l / e) sum_i |w_i| (experiments/analysis/certificate.hpp, section 1).
std::optional<double> IgkField::LipschitzBound() const {
  const int d = Dim();
  double sum = 0.0;
  for (int i = 0; i < NumFeatures(); ++i) sum += theta_.segment(d * i, d).norm();
  return std::sqrt(2.0 * l_ / std::exp(1.0)) * sum;
}

std::unique_ptr<VectorField::Workspace> IgkField::NewWorkspace() const {
  return std::make_unique<IgkWorkspace>(m_, d_);
}

void IgkField::Kernels(const double* s, VectorField::Workspace& workspace) const {
  auto& ws = static_cast<IgkWorkspace&>(workspace);
  double* __restrict k = ws.k.data();
  // k first holds -l |s - c_i|^2, accumulated in the order
  // -l * ((e_0^2 + e_1^2) + ...) with the first and last coordinates' passes
  // doing the initialisation and the scaling, then the exponential in place.
  const double minus_l = -l_;
  for (int b = 0; b < d_; ++b) {
    const double sb = s[b];
    const double* __restrict c = centres_.data() + static_cast<long>(m_) * b;
    double* __restrict e = ws.e.data() + static_cast<long>(m_) * b;
    const bool first = b == 0;
    const bool last = b == d_ - 1;
    if (first && last) {
      for (int i = 0; i < m_; ++i) {
        e[i] = sb - c[i];
        k[i] = minus_l * (e[i] * e[i]);
      }
    } else if (first) {
      for (int i = 0; i < m_; ++i) {
        e[i] = sb - c[i];
        k[i] = e[i] * e[i];
      }
    } else if (last) {
      for (int i = 0; i < m_; ++i) {
        e[i] = sb - c[i];
        k[i] = minus_l * (k[i] + e[i] * e[i]);
      }
    } else {
      for (int i = 0; i < m_; ++i) {
        e[i] = sb - c[i];
        k[i] += e[i] * e[i];
      }
    }
  }
  // Exactly +0 for centres with l |s - c_i|^2 > 745.14 (fast_exp.hpp).
  FastExp(k, k, m_);
}

void IgkField::Features(const double* s, double* phi, double* Dphi, double* D2phi,
                        VectorField::Workspace& workspace) const {
  Kernels(s, workspace);
  auto& ws = static_cast<IgkWorkspace&>(workspace);
  const double* k = ws.k.data();
  if (phi) {
    for (int i = 0; i < m_; ++i) phi[i] = k[i];
  }
  if (Dphi) {
    for (int b = 0; b < d_; ++b) {
      const double* e = ws.e.data() + static_cast<long>(m_) * b;
      double* out = Dphi + static_cast<long>(m_) * b;
      for (int i = 0; i < m_; ++i) out[i] = -2.0 * l_ * e[i] * k[i];
    }
  }
  if (D2phi) {
    const double four_l2 = 4.0 * l_ * l_;
    for (int c = 0; c < d_; ++c) {
      const double* ec = ws.e.data() + static_cast<long>(m_) * c;
      for (int b = 0; b < d_; ++b) {
        const double* eb = ws.e.data() + static_cast<long>(m_) * b;
        const double diagonal = b == c ? 2.0 * l_ : 0.0;
        double* out = D2phi + static_cast<long>(m_) * (b + d_ * c);
        for (int i = 0; i < m_; ++i) out[i] = (four_l2 * eb[i] * ec[i] - diagonal) * k[i];
      }
    }
  }
}

void IgkField::Evaluate(const double* s, double* v, double* DV, double* D2V,
                        VectorField::Workspace& workspace) const {
  if (D2V) {
    LinearField::Evaluate(s, v, DV, D2V, workspace);
    return;
  }
  Kernels(s, workspace);
  auto& ws = static_cast<IgkWorkspace&>(workspace);
  ContractFeatures(d_, m_, theta_.data(), ws.k.data(), ws.k.data(), ws.e.data(), 1.0,
                   -2.0 * l_, v, DV);
}

void IgkField::AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                 double* s_bar, double* theta_bar,
                                 VectorField::Workspace& workspace) const {
  if (d_ > 3) {
    LinearField::AccumulateAdjoint(s, v_bar, DV_bar, s_bar, theta_bar, workspace);
    return;
  }
  Kernels(s, workspace);
  auto& ws = static_cast<IgkWorkspace&>(workspace);
  FusedAdjoint(d_, m_, theta_.data(), ws.k.data(), ws.e.data(), 2.0 * l_, v_bar, DV_bar, s_bar,
               theta_bar);
}

}  // namespace diffeoflow
