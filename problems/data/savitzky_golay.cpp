#include "problems/data/savitzky_golay.hpp"

#include <Eigen/QR>
#include <string>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

SavitzkyGolayFilter::SavitzkyGolayFilter(int window, int order) : window_(window), order_(order) {
  if (window < 1 || window % 2 == 0) {
    throw InputError("Savitzky-Golay window must be odd and positive, got " + std::to_string(window));
  }
  if (order < 0 || order >= window) {
    throw InputError("Savitzky-Golay polynomial order must be in [0, window), got order " +
                     std::to_string(order) + " for window " + std::to_string(window));
  }
  const int h = window / 2;
  // Offsets scaled to [-1, 1] keep the Vandermonde matrix well conditioned;
  // the hat matrix (a projection) does not depend on the scaling.
  Eigen::MatrixXd A(window, order + 1);
  for (int i = 0; i < window; ++i) {
    const double s = h > 0 ? static_cast<double>(i - h) / h : 0.0;
    double power = 1.0;
    for (int k = 0; k <= order; ++k) {
      A(i, k) = power;
      power *= s;
    }
  }
  // H = Q Q^T with the thin Q of a Householder QR: stabler than the normal
  // equations and exact to rounding for the projection onto polynomials.
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(A);
  const Eigen::MatrixXd Q = qr.householderQ() * Eigen::MatrixXd::Identity(window, order + 1);
  hat_ = Q * Q.transpose();
}

void SavitzkyGolayFilter::Apply(const Eigen::Ref<const Eigen::VectorXd>& y, Eigen::VectorXd& out) const {
  const Eigen::Index n = y.size();
  if (n < window_) {
    throw InputError("Savitzky-Golay window " + std::to_string(window_) + " exceeds the signal length " +
                     std::to_string(n));
  }
  const int h = window_ / 2;
  out.resize(n);
  const auto centre = hat_.row(h);
  for (Eigen::Index j = h; j < n - h; ++j) out(j) = centre.dot(y.segment(j - h, window_));
  const auto first = y.head(window_);
  const auto last = y.tail(window_);
  for (int j = 0; j < h; ++j) {
    out(j) = hat_.row(j).dot(first);
    out(n - window_ + h + 1 + j) = hat_.row(h + 1 + j).dot(last);
  }
}

Eigen::VectorXd SavitzkyGolayFilter::Apply(const Eigen::Ref<const Eigen::VectorXd>& y) const {
  Eigen::VectorXd out;
  Apply(y, out);
  return out;
}

}  // namespace diffeoflow
