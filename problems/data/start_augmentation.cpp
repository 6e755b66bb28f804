#include "problems/data/start_augmentation.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>

#include "problems/random_draws.hpp"

namespace diffeoflow {
namespace {

// Mixed into the seed (the bytes of "STARTAUG").
constexpr std::uint64_t kShiftStream = 0x5354415254415547ULL;

// A standard normal by Box-Muller.
double StandardNormal(std::mt19937_64& rng) {
  const double u1 = OpenUniform(rng);
  const double u2 = OpenUniform(rng);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

// The fraction of the arc length still ahead at each sample.
Eigen::VectorXd RemainingArcFraction(const Eigen::MatrixXd& x) {
  const Eigen::Index n = x.cols();
  Eigen::VectorXd ahead = Eigen::VectorXd::Zero(n);
  for (Eigen::Index j = n - 2; j >= 0; --j) ahead[j] = ahead[j + 1] + (x.col(j + 1) - x.col(j)).norm();
  if (!(ahead[0] > 0.0)) return Eigen::VectorXd::Zero(n);  // a demo that does not move
  return ahead / ahead[0];
}

Eigen::VectorXd TimeDerivative(const Eigen::VectorXd& w, const Eigen::VectorXd& t) {
  const Eigen::Index n = w.size();
  Eigen::VectorXd dw = Eigen::VectorXd::Zero(n);
  if (n < 2) return dw;
  dw[0] = (w[1] - w[0]) / (t[1] - t[0]);
  for (Eigen::Index j = 1; j + 1 < n; ++j) dw[j] = (w[j + 1] - w[j - 1]) / (t[j + 1] - t[j - 1]);
  return dw;  // the last stays 0: the demo's last velocity is zero
}

// Samples 0, stride, 2 stride, ... and the last.
Demonstration EveryNthSample(const Demonstration& demo, int stride) {
  if (stride == 1) return demo;
  const Eigen::Index n = demo.t.size();
  const Eigen::Index kept = (n - 1) / stride + 1 + ((n - 1) % stride != 0 ? 1 : 0);
  Demonstration thinned;
  thinned.t.resize(kept);
  thinned.x.resize(demo.x.rows(), kept);
  thinned.x_dot.resize(demo.x_dot.rows(), kept);
  for (Eigen::Index k = 0; k < kept; ++k) {
    const Eigen::Index j = std::min<Eigen::Index>(k * stride, n - 1);
    thinned.t[k] = demo.t[j];
    thinned.x.col(k) = demo.x.col(j);
    thinned.x_dot.col(k) = demo.x_dot.col(j);
  }
  return thinned;
}

}  // namespace

DemonstrationSet AugmentStarts(const DemonstrationSet& demos, int copies, double scale, int stride,
                               std::uint64_t seed) {
  if (copies < 0 || copies > kMaxStartAugmentationCopies) {
    throw std::invalid_argument("AugmentStarts: copies must be in [0, " +
                                std::to_string(kMaxStartAugmentationCopies) + "]");
  }
  if (!(scale >= 0.0) || !std::isfinite(scale)) {
    throw std::invalid_argument("AugmentStarts: scale must be finite and >= 0");
  }
  if (stride < 1 || stride > kMaxStartAugmentationStride) {
    throw std::invalid_argument("AugmentStarts: stride must be in [1, " +
                                std::to_string(kMaxStartAugmentationStride) + "]");
  }
  if (copies == 0) return demos;
  const int n = static_cast<int>(demos.demos.size());
  if (n < 2) {
    throw std::invalid_argument("AugmentStarts: the shifts are scaled by the spread of the demos' starts, which needs at least 2 demonstrations");
  }
  const int d = demos.Dim();
  Eigen::MatrixXd starts(d, n);
  for (int k = 0; k < n; ++k) starts.col(k) = demos.demos[static_cast<size_t>(k)].x.col(0);
  const Eigen::VectorXd mean = starts.rowwise().mean();
  const Eigen::VectorXd sigma = ((starts.colwise() - mean).array().square().rowwise().sum() / n).sqrt();

  DemonstrationSet augmented = demos;
  augmented.demos.reserve(static_cast<size_t>(n) * (copies + 1));
  // A stream of its own: seeded with the fit's seed alone, the shifts would
  // be the first draws of the RFF frequencies, scaled.
  std::mt19937_64 rng(seed ^ kShiftStream);
  for (const Demonstration& demo : demos.demos) {
    const Eigen::VectorXd w = RemainingArcFraction(demo.x);
    const Eigen::VectorXd dw = TimeDerivative(w, demo.t);
    for (int copy = 0; copy < copies; ++copy) {
      Eigen::VectorXd delta(d);
      for (int c = 0; c < d; ++c) delta[c] = scale * sigma[c] * StandardNormal(rng);
      Demonstration shifted = demo;
      shifted.x += delta * w.transpose();
      shifted.x_dot += delta * dw.transpose();
      augmented.demos.push_back(EveryNthSample(shifted, stride));
    }
  }
  return augmented;
}

}  // namespace diffeoflow
