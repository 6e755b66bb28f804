#pragma once
// The reference LASA preprocessing (docs/design.md §6.3; identical to the public
// Euclideanizing Flows loader), from raw demos in dataset units to a
// normalised DemonstrationSet.
//
// Per shape, with q = downsample (4), p = polynomial order (3):
//   dt = round(4 (t_1 - t_0), 2 decimals) q/4  from the FIRST demo only
//                                           (the reference's: q = 4)
// Per demo (d x N raw positions):
//   y      = pos(:, 0:q:N)                     n = ceil(N / q) samples
//   w      = 2 floor(floor(25 n / 150) / 2) + 1                 (41 for n = 250)
//   y      = SG_w,p(y)                         per coordinate, interp edges
//   y      = y(:, start_cut : n - end_cut)     (drop first 10, last 5)
//   v_k    = |y_{k+1} - y_k| / dt              k = 0..m-2 (dataset units)
//   K      = {k : v_k > tol 150 / n}           (tol = 1, n as above)
//   y      = y(:, min K : max K + 1)           inclusive: one past the last k
//   y      = SG_w,p(y)                         same w (from n, not the new length)
//   y      = y - y(:, end)                     each demo ends at the origin
// Jointly over all demos of the shape, per coordinate c:
//   x_c    = (y_c - min_c) / (max_c - min_c) - 0.5
//   xdot_j = (x_{j+1} - x_j) / dt,  xdot_last = 0
//   t_j    = j dt
// goal = the last point of the first demo (all demos end at the same point).
//
// Differences from the Python reference: results stay in double (the
// reference casts to float32), and x uses the formula above rather than
// x * scaling + translation (equal up to rounding).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

// One demo as stored in a LASA file, dataset units.
struct RawDemonstration {
  Eigen::VectorXd t;    // N time stamps
  Eigen::MatrixXd pos;  // d x N positions
};

// The reference's q; its time step is rounded at this q (below).
inline constexpr int kReferenceDownsample = 4;

struct LasaPreprocessingOptions {
  int downsample = kReferenceDownsample;  // keep every q-th sample
  int polynomial_order = 3;    // Savitzky-Golay order
  int start_cut = 10;          // samples dropped after the first smoothing
  int end_cut = 5;
  double speed_tolerance = 1.0;  // threshold = tol * 150 / n
};

// w = 2 floor(floor(25 n / 150) / 2) + 1, the reference's window for a demo
// of n samples after downsampling.
int LasaWindowLength(int n);

// dt = round(downsample * (t1 - t0), 2), rounded as Python's round() does
// (correctly rounded decimal, ties to even).
double LasaTimeStep(double t0, double t1, int downsample);

// Runs the pipeline above. `source` (the file name) and `shape` go into the
// result and into every error message. Throws InputError when a demo is too
// short for a step, never moves, or the time stamps give dt <= 0.
DemonstrationSet PreprocessLasa(const std::vector<RawDemonstration>& raw, const std::string& shape,
                                const std::string& source,
                                const LasaPreprocessingOptions& options = LasaPreprocessingOptions());

}  // namespace diffeoflow
