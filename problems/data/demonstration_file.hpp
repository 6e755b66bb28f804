#pragma once
// Your own demonstrations: a CSV or NumPy .npz file, preprocessed into a
// normalised DemonstrationSet (docs/design.md §6.3, "Own demonstrations").
//
// Formats (the file name's extension decides: .npz is NumPy, anything else
// CSV):
//   CSV   header `demo,t,x1,...,xd` or `demo,t,x1,...,xd,xdot1,...,xdotd`,
//         then one row per sample: demo an integer id, t the time, x the
//         position, xdot the velocity. A demo's rows are contiguous and in
//         time order; demos are numbered in order of first appearance (the
//         ids themselves only have to be distinct). Fields may be padded
//         with spaces; blank lines are skipped; no quoting.
//   .npz  the arrays `demo` (N), `t` (N), `x` (N, d) (or (N) for d = 1),
//         and optionally `xdot` (N, d): the CSV's columns, one row per
//         sample (np.savez(f, demo=..., t=..., x=...) or savez_compressed;
//         dtypes float64, float32 or integers; problems/data/npz_reader.hpp).
// Bad input is an InputError naming the file and the line (CSV, 1-based,
// the header is line 1) or the row (npz, 0-based index into the arrays) and
// the column: a ragged row, a value that is not a finite number, a demo of
// a single sample, t not increasing within a demo, a demo id that appears
// again after another demo, d > kMaxDim, more than kMaxDemonstrationSamples
// rows or kMaxDemonstrations demos (counted before anything is stored), a
// file larger than kMaxDemonstrationFileBytes or not a regular file.
//
// Preprocessing, in this order (all in the file's units until step 5):
//   1. per demo t <- t - t_0 (every demo starts at t = 0);
//   2. smoothing_window w > 0: Savitzky-Golay of order 3 over w samples on
//      each position coordinate, scipy's interp edges (savitzky_golay.hpp);
//      a demo shorter than w is an error. 0 (default): off;
//   3. velocities: "file" takes the xdot columns (an error without them),
//      "differences" forward differences of the (smoothed) positions,
//        xdot_j = (x_{j+1} - x_j) / (t_{j+1} - t_j),  xdot_last = 0,
//      "auto" (default) the file's when it has them, else differences;
//   4. goal x*: given (d numbers, file units), or the mean of the demos'
//      last points;
//   5. normalisation over all demos' positions and the goal, per coordinate
//      c (Normalisation, demonstrations.hpp, with NO shift: min and max are
//      in the file's units):
//        per_coordinate (default)  min_c, max_c = the data's range of c;
//        uniform                    the largest range R of any coordinate,
//                                   min_c = centre_c - R/2, max_c = centre_c + R/2
//                                   (keeps angles and length ratios);
//        x_norm = (x - min) / (max - min) - 0.5,  xdot_norm = xdot / (max - min)
//      so the data lie in [-0.5, 0.5]^d, the box the fit's collocation and
//      the certificate use. A coordinate of zero range is an error for
//      per_coordinate (uniform needs some range in one coordinate).
//      Or, for evaluating a fitted model on a file, the model's
//      Normalisation is given and used as it is;
//   6. every demo's last point must lie within goal_tolerance of x*, in
//      normalised units (Euclidean), else an error naming the demo.
// Time is not rescaled: f of the fitted model is in normalised units per
// the file's time unit, and the certificate's rollouts run 20 time units.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "integrators/base/enum_names.hpp"
#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

// Where the velocities come from (key demos_velocities): the file's xdot
// columns when present, else forward differences | the file's | differences.
enum class VelocitySource { kAuto, kFile, kDifferences };
template <>
struct EnumNames<VelocitySource> {
  static constexpr std::string_view kWhat = "demos_velocities";
  static constexpr std::array<std::pair<VelocitySource, std::string_view>, 3> kValues = {
      {{VelocitySource::kAuto, "auto"},
       {VelocitySource::kFile, "file"},
       {VelocitySource::kDifferences, "differences"}}};
};

// Step 5's scaling (key demos_normalisation): each coordinate to [-0.5, 0.5]
// | one scale for all coordinates.
enum class DemoNormalisation { kPerCoordinate, kUniform };
template <>
struct EnumNames<DemoNormalisation> {
  static constexpr std::string_view kWhat = "demos_normalisation";
  static constexpr std::array<std::pair<DemoNormalisation, std::string_view>, 2> kValues = {
      {{DemoNormalisation::kPerCoordinate, "per_coordinate"}, {DemoNormalisation::kUniform, "uniform"}}};
};

inline constexpr std::uint64_t kMaxDemonstrationFileBytes = 64ull * 1024 * 1024;
inline constexpr long long kMaxDemonstrationSamples = 1'000'000;  // rows, all demos together
inline constexpr int kMaxDemonstrations = 10'000;

struct DemonstrationFileOptions {
  int smoothing_window = 0;              // 0: off; else odd, >= 5 (order 3)
  VelocitySource velocities = VelocitySource::kAuto;
  std::optional<Eigen::VectorXd> goal;   // file units; empty: mean of the last points
  double goal_tolerance = 0.01;          // normalised units
  DemoNormalisation normalisation = DemoNormalisation::kPerCoordinate;
  // When set (evaluating a model on a file): the model's Normalisation,
  // used instead of step 5's; its size must be the file's d.
  std::optional<Normalisation> fixed_normalisation;

  // Throws InputError naming the key (demos_smoothing_window, ...).
  void Validate() const;
};

// The samples as read, before preprocessing: row r of demo k.
struct DemonstrationTable {
  int dim = 0;
  bool has_velocities = false;
  // Per demo, in file order: t (n), x (d x n), x_dot (d x n or empty), and
  // the label of its first row ("line 12" / "row 11") for messages.
  std::vector<Eigen::VectorXd> t;
  std::vector<Eigen::MatrixXd> x;
  std::vector<Eigen::MatrixXd> x_dot;
  std::vector<std::string> first_row;
  std::vector<long long> ids;  // the file's demo ids
};

// Parsers of the two formats; `source` starts every message.
DemonstrationTable ParseDemonstrationCsv(const std::string& text, const std::string& source);
DemonstrationTable ParseDemonstrationNpz(const std::string& bytes, const std::string& source);

// Steps 1-6 above. The set's shape is `name`, its source `source`.
DemonstrationSet PreprocessDemonstrations(const DemonstrationTable& table,
                                          const DemonstrationFileOptions& options,
                                          const std::string& name, const std::string& source);

// Reads (ReadInputFile: a regular file up to the cap), parses by the
// extension, preprocesses; the shape name is the file's stem.
DemonstrationSet LoadDemonstrationFile(const std::string& path,
                                       const DemonstrationFileOptions& options);

}  // namespace diffeoflow
