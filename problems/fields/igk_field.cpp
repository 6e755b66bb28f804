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

}  // namespace diffeoflow
