#pragma once
// Savitzky-Golay smoothing with scipy's savgol_filter(mode='interp') edges.
//
// For an odd window w = 2 h + 1 and polynomial order p < w, every output
// sample is the value of the least-squares polynomial of degree p fitted to
// w consecutive input samples:
//   A(i, k) = s_i^k,  s_i = (i - h) / h,  i = 0..w-1, k = 0..p   (w x (p+1))
//   H = A (A^T A)^-1 A^T = Q Q^T          (w x w "hat" matrix, A = Q R)
//   y_smooth(j) = sum_i H(h, i) y(j - h + i)          for h <= j < n - h
// Edges (mode='interp'): the polynomial fitted to the first (last) window is
// evaluated at the first (last) h samples:
//   y_smooth(j)         = sum_i H(j, i)     y(i)             for j < h
//   y_smooth(n - w + j) = sum_i H(j, i)     y(n - w + i)     for j > h
// So a polynomial of degree <= p passes through unchanged, edges included.
// H's row h is the classic convolution kernel, e.g. w = 5, p = 2 or 3:
// (-3, 12, 17, 12, -3) / 35.
//
// Storage: signals are Eigen vectors of n samples; H is a dense w x w
// matrix, row j = weights producing output position j of a window.
#include <Eigen/Core>

namespace diffeoflow {

class SavitzkyGolayFilter {
 public:
  // Requires window odd, window >= 1 and 0 <= order < window; throws
  // InputError otherwise (the window usually comes from the data length).
  SavitzkyGolayFilter(int window, int order);

  int Window() const { return window_; }
  int Order() const { return order_; }
  // The w x w hat matrix H above.
  const Eigen::MatrixXd& HatMatrix() const { return hat_; }

  // Smooths y (n >= Window() samples, else InputError) into out (resized).
  // y and out must not alias.
  void Apply(const Eigen::Ref<const Eigen::VectorXd>& y, Eigen::VectorXd& out) const;
  Eigen::VectorXd Apply(const Eigen::Ref<const Eigen::VectorXd>& y) const;

 private:
  int window_;
  int order_;
  Eigen::MatrixXd hat_;
};

}  // namespace diffeoflow
