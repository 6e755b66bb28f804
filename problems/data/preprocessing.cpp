#include "problems/data/preprocessing.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/data/savitzky_golay.hpp"

namespace diffeoflow {

int LasaWindowLength(int n) {
  // The reference computes 2 * (25. * n / 150 // 2) + 1 in floating point;
  // for integer n that equals the integer expression below.
  return 2 * ((25 * n / 150) / 2) + 1;
}

double LasaTimeStep(double t0, double t1, int downsample) {
  // Python's round(x, 2) rounds the exact binary value to 2 decimals;
  // printf's %.2f does the same, so go through the decimal string.
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.2f", (t1 - t0) * downsample);
  return std::strtod(buffer, nullptr);
}

namespace {

std::string DemoContext(const std::string& source, size_t demo) {
  return source + ": demos{" + std::to_string(demo + 1) + "}";
}

void Smooth(const SavitzkyGolayFilter& filter, Eigen::MatrixXd& y) {
  Eigen::VectorXd row_in, row_out;
  for (Eigen::Index c = 0; c < y.rows(); ++c) {
    row_in = y.row(c).transpose();
    filter.Apply(row_in, row_out);
    y.row(c) = row_out.transpose();
  }
}

}  // namespace

DemonstrationSet PreprocessLasa(const std::vector<RawDemonstration>& raw, const std::string& shape,
                                const std::string& source, const LasaPreprocessingOptions& options) {
  if (raw.empty()) throw InputError(source + ": no demonstrations");
  const int q = options.downsample;
  const Eigen::Index d = raw.front().pos.rows();
  if (raw.front().t.size() < 2) throw InputError(DemoContext(source, 0) + ": fewer than 2 time stamps");
  // The reference rounds its step to 2 decimals, which at q = 4 is the
  // LASA step to within rounding but at another q would not scale with q
  // (0.01 stays 0.01 at q = 2): the step is the reference's, scaled.
  const double reference_dt = LasaTimeStep(raw.front().t(0), raw.front().t(1), kReferenceDownsample);
  if (!(reference_dt > 0.0)) {
    throw InputError(DemoContext(source, 0) + ": time step " + std::to_string(reference_dt) + " = round(" +
                     std::to_string(kReferenceDownsample) + " * (t[1] - t[0]), 2) is not positive");
  }
  const double dt = reference_dt * q / kReferenceDownsample;

  std::vector<Eigen::MatrixXd> kept(raw.size());
  for (size_t i = 0; i < raw.size(); ++i) {
    const RawDemonstration& demo = raw[i];
    if (demo.pos.rows() != d) {
      throw InputError(DemoContext(source, i) + ": pos has " + std::to_string(demo.pos.rows()) +
                       " rows, demo 1 has " + std::to_string(d));
    }
    const Eigen::Index N = demo.pos.cols();
    const int n = static_cast<int>((N + q - 1) / q);
    const int window = LasaWindowLength(n);
    const int min_after_cut = 2;
    if (window <= options.polynomial_order || n < window ||
        n - options.start_cut - options.end_cut < min_after_cut) {
      throw InputError(DemoContext(source, i) + ": too short for the Savitzky-Golay filter (" +
                       std::to_string(N) + " samples, " + std::to_string(n) + " after keeping every " +
                       std::to_string(q) + "th; window " + std::to_string(window) + ", order " +
                       std::to_string(options.polynomial_order) + ")");
    }
    const SavitzkyGolayFilter filter(window, options.polynomial_order);

    Eigen::MatrixXd y(d, n);
    for (int j = 0; j < n; ++j) y.col(j) = demo.pos.col(static_cast<Eigen::Index>(j) * q);
    Smooth(filter, y);
    const Eigen::Index m = n - options.start_cut - options.end_cut;
    const Eigen::MatrixXd cut = y.middleCols(options.start_cut, m);

    const double threshold = options.speed_tolerance * 150.0 / n;
    Eigen::Index first = -1, last = -1;
    for (Eigen::Index k = 0; k + 1 < m; ++k) {
      const double speed = (cut.col(k + 1) - cut.col(k)).norm() / dt;
      if (speed > threshold) {
        if (first < 0) first = k;
        last = k;
      }
    }
    if (first < 0) {
      throw InputError(DemoContext(source, i) + ": never moves faster than the trimming threshold " +
                       std::to_string(threshold) + " (dataset units per second)");
    }
    // The reference keeps pos[:, min(K) : max(K) + 2]: the speed index k
    // joins samples k and k + 1, so the last moving sample is kept.
    const Eigen::Index length = last - first + 2;
    if (length < window) {
      throw InputError(DemoContext(source, i) + ": only " + std::to_string(length) +
                       " samples remain after speed trimming, fewer than the Savitzky-Golay window " +
                       std::to_string(window));
    }
    Eigen::MatrixXd trimmed = cut.middleCols(first, length);
    Smooth(filter, trimmed);
    trimmed.colwise() -= Eigen::VectorXd(trimmed.col(length - 1));
    kept[i] = std::move(trimmed);
  }

  Eigen::VectorXd lo = Eigen::VectorXd::Constant(d, std::numeric_limits<double>::infinity());
  Eigen::VectorXd hi = -lo;
  for (const auto& y : kept) {
    lo = lo.cwiseMin(y.rowwise().minCoeff());
    hi = hi.cwiseMax(y.rowwise().maxCoeff());
  }
  for (Eigen::Index c = 0; c < d; ++c) {
    if (!(hi(c) > lo(c))) {
      throw InputError(source + ": coordinate " + std::to_string(c + 1) +
                       " has zero range over all demos; cannot normalise");
    }
  }

  DemonstrationSet set;
  set.shape = shape;
  set.source = source;
  set.dt = dt;
  set.normalisation.min = lo;
  set.normalisation.max = hi;
  const Eigen::ArrayXd range = (hi - lo).array();
  for (const auto& y : kept) {
    Demonstration demo;
    const Eigen::Index length = y.cols();
    demo.x.resize(d, length);
    for (Eigen::Index j = 0; j < length; ++j) {
      demo.x.col(j) = ((y.col(j) - lo).array() / range - 0.5).matrix();
    }
    demo.x_dot.resize(d, length);
    for (Eigen::Index j = 0; j + 1 < length; ++j) demo.x_dot.col(j) = (demo.x.col(j + 1) - demo.x.col(j)) / dt;
    demo.x_dot.col(length - 1).setZero();
    demo.t.resize(length);
    for (Eigen::Index j = 0; j < length; ++j) demo.t(j) = static_cast<double>(j) * dt;
    set.demos.push_back(std::move(demo));
  }
  set.goal = set.demos.front().x.col(set.demos.front().x.cols() - 1);
  return set;
}

}  // namespace diffeoflow
