#include "problems/losses/collocation.hpp"

#include <Eigen/LU>
#include <cmath>
#include <random>

#include "integrators/base/errors.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {

void CollocationOptions::Validate() const {
  if (points_per_dim < 2) throw InputError("collocation points_per_dim must be at least 2");
  if (!(box_scale > 0.0) || !std::isfinite(box_scale)) {
    throw InputError("collocation box_scale must be positive and finite");
  }
  for (const auto& [name, value] : {std::pair<const char*, double>{"dv_weight", dv_weight},
                                    {"v_weight", v_weight},
                                    {"barrier_weight", barrier_weight}}) {
    if (!(value >= 0.0) || !std::isfinite(value)) {
      throw InputError(std::string("collocation ") + name + " must be non-negative and finite");
    }
  }
  if (!(det_floor > 0.0) || !std::isfinite(det_floor)) {
    throw InputError("collocation det_floor must be positive and finite");
  }
}

Eigen::MatrixXd CollocationPoints(int d, const CollocationOptions& options) {
  options.Validate();
  if (d < 1) throw InputError("collocation points need a dimension of at least 1");
  const double half_width = 0.5 * options.box_scale;
  const int per_dim = options.points_per_dim;
  // Counted in long long and capped before the product can overflow an int
  // (points_per_dim^d grows fast with d).
  long long count = 1;
  for (int a = 0; a < d; ++a) {
    count *= per_dim;
    if (count > static_cast<long long>(kMaxCertificateGridPoints)) {
      throw InputError("collocation grid: points_per_dim^d = " + std::to_string(per_dim) + "^" +
                       std::to_string(d) + " points, more than the limit of " +
                       std::to_string(static_cast<long long>(kMaxCertificateGridPoints)));
    }
  }
  const int n = static_cast<int>(count);
  Eigen::MatrixXd points(d, n);
  if (options.layout == CollocationLayout::kGrid) {
    for (int k = 0; k < n; ++k) {
      int index = k;
      for (int a = 0; a < d; ++a) {
        const int i = index % per_dim;
        index /= per_dim;
        points(a, k) = -half_width + 2.0 * half_width * i / (per_dim - 1);
      }
    }
  } else {
    std::mt19937_64 rng(options.seed);
    std::uniform_real_distribution<double> uniform(-half_width, half_width);
    for (int k = 0; k < n; ++k) {
      for (int a = 0; a < d; ++a) points(a, k) = uniform(rng);
    }
  }
  return points;
}

Eigen::MatrixXd FeatureDerivativeRows(const LinearField& field, const Eigen::MatrixXd& points) {
  const int d = field.Dim();
  const int m = field.NumFeatures();
  const int n = static_cast<int>(points.cols());
  auto workspace = field.NewWorkspace();
  Eigen::MatrixXd Dphi(m, d);
  Eigen::MatrixXd rows(d * n, m);
  for (int k = 0; k < n; ++k) {
    field.Features(points.col(k).data(), nullptr, Dphi.data(), nullptr, *workspace);
    // DV(c, b) = sum_i W(i, c) Dphi(i, b): row b of Dphi^T times W_c.
    rows.middleRows(d * k, d) = Dphi.transpose();
  }
  return rows;
}

Eigen::MatrixXd FeatureValueRows(const LinearField& field, const Eigen::MatrixXd& points) {
  const int m = field.NumFeatures();
  const int n = static_cast<int>(points.cols());
  auto workspace = field.NewWorkspace();
  Eigen::VectorXd phi(m);
  Eigen::MatrixXd rows(n, m);
  for (int k = 0; k < n; ++k) {
    field.Features(points.col(k).data(), phi.data(), nullptr, nullptr, *workspace);
    rows.row(k) = phi.transpose();
  }
  return rows;
}

Eigen::MatrixXd SmoothnessGram(const LinearField& field, const Eigen::MatrixXd& points,
                               const CollocationOptions& options, double c) {
  const int m = field.NumFeatures();
  Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(m, m);
  if (options.dv_weight > 0.0) {
    const Eigen::MatrixXd G = FeatureDerivativeRows(field, points);
    Q.selfadjointView<Eigen::Lower>().rankUpdate(G.transpose(), options.dv_weight * c);
  }
  if (options.v_weight > 0.0) {
    const Eigen::MatrixXd G = FeatureValueRows(field, points);
    Q.selfadjointView<Eigen::Lower>().rankUpdate(G.transpose(), options.v_weight * c);
  }
  Q.triangularView<Eigen::StrictlyUpper>() = Q.transpose();
  return Q;
}

double DeterminantAndCofactors(const double* J, int d, double* cofactors) {
  const Eigen::Map<const Eigen::MatrixXd> M(J, d, d);
  Eigen::Map<Eigen::MatrixXd> cof(cofactors, d, d);
  if (d == 1) {
    cof(0, 0) = 1.0;
    return M(0, 0);
  }
  if (d == 2) {
    cof << M(1, 1), -M(1, 0), -M(0, 1), M(0, 0);
    return M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0);
  }
  // Minors rather than det J^-T, which is undefined exactly where the
  // barrier matters (det J near zero).
  Eigen::MatrixXd minor(d - 1, d - 1);
  for (int a = 0; a < d; ++a) {
    for (int b = 0; b < d; ++b) {
      for (int i = 0, mi = 0; i < d; ++i) {
        if (i == a) continue;
        for (int j = 0, mj = 0; j < d; ++j) {
          if (j == b) continue;
          minor(mi, mj++) = M(i, j);
        }
        ++mi;
      }
      cof(a, b) = ((a + b) % 2 == 0 ? 1.0 : -1.0) * minor.determinant();
    }
  }
  double det = 0.0;
  for (int b = 0; b < d; ++b) det += M(0, b) * cof(0, b);
  return det;
}

}  // namespace diffeoflow
