#include "problems/data/demonstration_file.hpp"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string_view>

#include "integrators/base/errors.hpp"
#include "problems/data/checked_input.hpp"
#include "problems/data/npz_reader.hpp"
#include "problems/data/savitzky_golay.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {
namespace {

constexpr int kSmoothingOrder = 3;

std::string FormatNumber(double value) {
  std::ostringstream out;
  out.precision(6);
  out << value;
  return out.str();
}

std::string FormatPoint(const Eigen::VectorXd& x) {
  std::string text = "(";
  for (Eigen::Index i = 0; i < x.size(); ++i) text += (i ? ", " : "") + FormatNumber(x[i]);
  return text + ")";
}

std::string_view Trim(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t' || text.back() == '\r')) {
    text.remove_suffix(1);
  }
  return text;
}

std::vector<std::string_view> SplitFields(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    fields.push_back(Trim(line.substr(start, comma == std::string_view::npos ? comma : comma - start)));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return fields;
}

// Collects rows into demos; the same checks for both formats.
class TableBuilder {
 public:
  TableBuilder(int dim, bool has_velocities, const std::string& source) : source_(source) {
    table_.dim = dim;
    table_.has_velocities = has_velocities;
  }

  // One sample; values = t, x (d), [xdot (d)], already finite.
  void Add(long long demo_id, const std::string& row_label, const std::string& t_where,
           const double* values) {
    if (++rows_ > kMaxDemonstrationSamples) {
      throw InputError(source_ + ": " + row_label + ": more than the limit of " +
                       std::to_string(kMaxDemonstrationSamples) + " samples");
    }
    if (demos_.empty() || demo_id != current_id_) {
      Finish();
      if (!seen_.insert(demo_id).second) {
        throw InputError(source_ + ": " + row_label + ": demo " + std::to_string(demo_id) +
                         " appears again after another demo (a demo's rows must be contiguous)");
      }
      if (static_cast<int>(demos_.size()) == kMaxDemonstrations) {
        throw InputError(source_ + ": " + row_label + ": more than the limit of " +
                         std::to_string(kMaxDemonstrations) + " demos");
      }
      current_id_ = demo_id;
      demos_.push_back({});
      table_.first_row.push_back(row_label);
      table_.ids.push_back(demo_id);
    }
    Samples& demo = demos_.back();
    if (!demo.t.empty() && !(values[0] > demo.t.back())) {
      throw InputError(source_ + ": " + row_label + ", " + t_where + ": t = " + FormatNumber(values[0]) +
                       " is not after the previous sample's t = " + FormatNumber(demo.t.back()) +
                       " of demo " + std::to_string(demo_id) + " (time must increase within a demo)");
    }
    demo.t.push_back(values[0]);
    const int width = table_.dim * (table_.has_velocities ? 2 : 1);
    demo.values.insert(demo.values.end(), values + 1, values + 1 + width);
  }

  DemonstrationTable Build() {
    Finish();
    if (table_.t.empty()) throw InputError(source_ + ": no samples (the file has no data rows)");
    return std::move(table_);
  }

 private:
  struct Samples {
    std::vector<double> t;
    std::vector<double> values;  // row by row: x (d), [xdot (d)]
  };

  void Finish() {
    if (demos_.size() == table_.t.size()) return;
    const Samples& demo = demos_.back();
    const int d = table_.dim;
    const Eigen::Index n = static_cast<Eigen::Index>(demo.t.size());
    if (n < 2) {
      throw InputError(source_ + ": " + table_.first_row.back() + ": demo " + std::to_string(current_id_) +
                       " has a single sample; a demonstration needs at least 2");
    }
    const int width = d * (table_.has_velocities ? 2 : 1);
    table_.t.push_back(Eigen::Map<const Eigen::VectorXd>(demo.t.data(), n));
    const Eigen::Map<const Eigen::MatrixXd> all(demo.values.data(), width, n);
    table_.x.push_back(all.topRows(d));
    table_.x_dot.push_back(table_.has_velocities ? Eigen::MatrixXd(all.bottomRows(d)) : Eigen::MatrixXd());
    demos_.back() = Samples{};  // the copy above is what is kept
  }

  std::string source_;
  DemonstrationTable table_;
  std::vector<Samples> demos_;
  std::set<long long> seen_;
  long long current_id_ = 0;
  long long rows_ = 0;
};

}  // namespace

void DemonstrationFileOptions::Validate() const {
  if (smoothing_window != 0 && (smoothing_window < kSmoothingOrder + 2 || smoothing_window % 2 == 0)) {
    throw InputError("key 'demos_smoothing_window': expected 0 (off) or an odd window >= " +
                     std::to_string(kSmoothingOrder + 2) + " (Savitzky-Golay order " +
                     std::to_string(kSmoothingOrder) + "), got " + std::to_string(smoothing_window));
  }
  if (!(goal_tolerance >= 0.0) || !std::isfinite(goal_tolerance)) {
    throw InputError("key 'demos_goal_tolerance': expected a finite number >= 0");
  }
  if (goal && !goal->allFinite()) throw InputError("key 'demos_goal': expected finite numbers");
}

DemonstrationTable ParseDemonstrationCsv(const std::string& text, const std::string& source) {
  std::size_t at = 0;
  long long line_number = 0;
  auto next_line = [&](std::string_view* line) {
    if (at >= text.size()) return false;
    const std::size_t newline = text.find('\n', at);
    const std::size_t end = newline == std::string::npos ? text.size() : newline;
    *line = std::string_view(text).substr(at, end - at);
    at = end + 1;
    ++line_number;
    return true;
  };
  std::string_view line;
  if (!next_line(&line)) throw InputError(source + ": empty file (expected the header demo,t,x1,...)");
  const std::vector<std::string_view> header = SplitFields(line);
  const std::string expected = "the header demo,t,x1,...,xd or demo,t,x1,...,xd,xdot1,...,xdotd";
  if (header.size() < 3 || header[0] != "demo" || header[1] != "t") {
    throw InputError(source + ": line 1: expected " + expected + ", got '" + std::string(Trim(line)) + "'");
  }
  int d = 0;
  auto position_column = [](int c) { return std::string("x").append(std::to_string(c + 1)); };
  while (2 + d < static_cast<int>(header.size()) && header[2 + d] == position_column(d)) ++d;
  const int rest = static_cast<int>(header.size()) - 2 - d;
  const bool has_velocities = rest > 0;
  if (d == 0 || (rest != 0 && rest != d)) {
    throw InputError(source + ": line 1: expected " + expected + ", got '" + std::string(Trim(line)) + "'");
  }
  for (int c = 0; c < rest; ++c) {
    if (header[2 + d + c] != "xdot" + std::to_string(c + 1)) {
      throw InputError(source + ": line 1: column " + std::to_string(3 + d + c) + " is '" +
                       std::string(header[2 + d + c]) + "', expected 'xdot" + std::to_string(c + 1) +
                       "' (" + expected + ")");
    }
  }
  if (d > kMaxDim) {
    throw InputError(source + ": line 1: d = " + std::to_string(d) + " position columns, more than the limit of " +
                     std::to_string(kMaxDim));
  }
  const std::size_t columns = header.size();
  std::vector<std::string> names(columns);
  for (std::size_t c = 0; c < columns; ++c) names[c] = std::string(header[c]);

  TableBuilder builder(d, has_velocities, source);
  std::vector<double> values(columns - 1);
  while (next_line(&line)) {
    if (Trim(line).empty()) continue;
    const std::string row = "line " + std::to_string(line_number);
    // Counted before splitting, so a row with a million commas is not
    // split into a million fields first.
    std::size_t commas = 0;
    for (char ch : line) commas += ch == ',';
    if (commas + 1 != columns) {
      throw InputError(source + ": " + row + ": " + std::to_string(commas + 1) + " fields, the header has " +
                       std::to_string(columns) + " (a ragged row)");
    }
    const std::vector<std::string_view> fields = SplitFields(line);
    const long long id = ParseCheckedInteger(fields[0], 0, std::numeric_limits<long long>::max(),
                                             source + ": " + row + ", column 'demo'");
    for (std::size_t c = 1; c < columns; ++c) {
      std::string_view field = fields[c];
      // from_chars takes no '+'; people and spreadsheets write it.
      if (field.size() > 1 && field[0] == '+' && field[1] != '-' && field[1] != '+') field.remove_prefix(1);
      double value = 0.0;
      const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), value);
      if (field.empty() || error != std::errc() || end != field.data() + field.size() || !std::isfinite(value)) {
        throw InputError(source + ": " + row + ", column '" + names[c] + "': expected a finite number, got '" +
                         std::string(field) + "'");
      }
      values[c - 1] = value;
    }
    builder.Add(id, row, "column 't'", values.data());
  }
  return builder.Build();
}

DemonstrationTable ParseDemonstrationNpz(const std::string& bytes, const std::string& source) {
  const std::map<std::string, NpyArray> arrays = ReadNpz(bytes, source);
  for (const auto& [name, array] : arrays) {
    if (name != "demo" && name != "t" && name != "x" && name != "xdot") {
      throw InputError(source + ": array '" + name + "': unknown (expected demo, t, x and optionally xdot)");
    }
  }
  for (const char* name : {"demo", "t", "x"}) {
    if (arrays.count(name) == 0) {
      throw InputError(source + ": no array '" + name + "' (expected demo, t, x and optionally xdot)");
    }
  }
  const NpyArray& demo = arrays.at("demo");
  const NpyArray& t = arrays.at("t");
  const NpyArray& x = arrays.at("x");
  if (demo.shape.size() != 1) throw InputError(source + ": array 'demo': expected one dimension (N)");
  const std::int64_t n = demo.shape[0];
  if (t.shape != std::vector<std::int64_t>{n}) {
    throw InputError(source + ": array 't': expected shape (" + std::to_string(n) + "), like 'demo'");
  }
  if (x.shape.empty() || x.shape.size() > 2 || x.shape[0] != n) {
    throw InputError(source + ": array 'x': expected shape (" + std::to_string(n) + ", d), one row per sample");
  }
  const std::int64_t d = x.shape.size() == 2 ? x.shape[1] : 1;
  if (d < 1 || d > kMaxDim) {
    throw InputError(source + ": array 'x': d = " + std::to_string(d) + " columns, expected 1 to " +
                     std::to_string(kMaxDim));
  }
  const NpyArray* xdot = arrays.count("xdot") ? &arrays.at("xdot") : nullptr;
  if (xdot && xdot->shape != x.shape) {
    throw InputError(source + ": array 'xdot': expected the shape of 'x'");
  }
  const int dim = static_cast<int>(d);
  TableBuilder builder(dim, xdot != nullptr, source);
  std::vector<double> values(1 + 2 * d);
  for (std::int64_t r = 0; r < n; ++r) {
    const std::string row = "row " + std::to_string(r);
    const double id = demo.values[static_cast<std::size_t>(r)];
    if (!(id >= 0.0 && id <= 9.0e15) || id != std::floor(id)) {
      throw InputError(source + ": " + row + ", array 'demo': expected a non-negative integer id, got " +
                       FormatNumber(id));
    }
    auto take = [&](const NpyArray& array, const char* name, std::size_t index, int column) {
      const double value = array.values[index];
      if (!std::isfinite(value)) {
        throw InputError(source + ": " + row + ", array '" + name + "'" +
                         (column >= 0 ? " column " + std::to_string(column) : std::string()) +
                         ": not a finite number (" + FormatNumber(value) + ")");
      }
      return value;
    };
    values[0] = take(t, "t", static_cast<std::size_t>(r), -1);
    for (int c = 0; c < dim; ++c) {
      const std::size_t index = static_cast<std::size_t>(r * d + c);
      values[1 + c] = take(x, "x", index, c);
      if (xdot) values[1 + dim + c] = take(*xdot, "xdot", index, c);
    }
    builder.Add(static_cast<long long>(id), row, "array 't'", values.data());
  }
  return builder.Build();
}

DemonstrationSet PreprocessDemonstrations(const DemonstrationTable& table,
                                          const DemonstrationFileOptions& options,
                                          const std::string& name, const std::string& source) {
  options.Validate();
  const int d = table.dim;
  const size_t num_demos = table.t.size();
  auto demo_name = [&](size_t k) {
    return "demo " + std::to_string(table.ids[k]) + " (from " + table.first_row[k] + ")";
  };
  if (options.velocities == VelocitySource::kFile && !table.has_velocities) {
    throw InputError(source + ": demos_velocities = file, but the file has no xdot columns");
  }
  if (options.fixed_normalisation && options.fixed_normalisation->min.size() != d) {
    throw InputError(source + ": the demonstrations have d = " + std::to_string(d) + ", the model has d = " +
                     std::to_string(options.fixed_normalisation->min.size()));
  }
  if (options.goal && options.goal->size() != d) {
    throw InputError(source + ": key 'demos_goal' has " + std::to_string(options.goal->size()) +
                     " numbers, the demonstrations have d = " + std::to_string(d));
  }

  std::vector<Demonstration> demos(num_demos);
  for (size_t k = 0; k < num_demos; ++k) {
    Demonstration& demo = demos[k];
    const Eigen::Index n = table.t[k].size();
    demo.t = table.t[k].array() - table.t[k][0];
    demo.x = table.x[k];
    if (options.smoothing_window > 0) {
      if (n < options.smoothing_window) {
        throw InputError(source + ": " + demo_name(k) + " has " + std::to_string(n) +
                         " samples, fewer than demos_smoothing_window = " +
                         std::to_string(options.smoothing_window));
      }
      const SavitzkyGolayFilter filter(options.smoothing_window, kSmoothingOrder);
      Eigen::VectorXd smoothed;
      for (int c = 0; c < d; ++c) {
        filter.Apply(demo.x.row(c).transpose(), smoothed);
        demo.x.row(c) = smoothed.transpose();
      }
    }
    const bool from_file = options.velocities == VelocitySource::kFile ||
                           (options.velocities == VelocitySource::kAuto && table.has_velocities);
    if (from_file) {
      demo.x_dot = table.x_dot[k];
    } else {
      demo.x_dot.resize(d, n);
      for (Eigen::Index j = 0; j + 1 < n; ++j) {
        demo.x_dot.col(j) = (demo.x.col(j + 1) - demo.x.col(j)) / (demo.t[j + 1] - demo.t[j]);
      }
      demo.x_dot.col(n - 1).setZero();
    }
  }

  Eigen::VectorXd goal;
  if (options.goal) {
    goal = *options.goal;
  } else {
    goal = Eigen::VectorXd::Zero(d);
    for (const auto& demo : demos) goal += demo.x.col(demo.x.cols() - 1);
    goal /= static_cast<double>(num_demos);
  }

  Normalisation normalisation;
  if (options.fixed_normalisation) {
    normalisation = *options.fixed_normalisation;
  } else {
    Eigen::VectorXd lo = goal, hi = goal;
    for (const auto& demo : demos) {
      lo = lo.cwiseMin(demo.x.rowwise().minCoeff());
      hi = hi.cwiseMax(demo.x.rowwise().maxCoeff());
    }
    const Eigen::VectorXd range = hi - lo;
    if (options.normalisation == DemoNormalisation::kPerCoordinate) {
      for (int c = 0; c < d; ++c) {
        if (!(range[c] > 0.0)) {
          throw InputError(source + ": coordinate x" + std::to_string(c + 1) + " is " + FormatNumber(lo[c]) +
                           " in every sample and the goal; per-coordinate normalisation needs a range "
                           "(demos_normalisation = uniform scales all coordinates alike)");
        }
      }
      normalisation.min = lo;
      normalisation.max = hi;
    } else {
      const double R = range.maxCoeff();
      if (!(R > 0.0)) throw InputError(source + ": every sample is the same point; nothing to normalise");
      const Eigen::VectorXd centre = 0.5 * (lo + hi);
      normalisation.min = (centre.array() - 0.5 * R).matrix();
      normalisation.max = (centre.array() + 0.5 * R).matrix();
    }
    // A range so small that x / range overflows is as useless as none.
    if (!(normalisation.max - normalisation.min).array().isFinite().all() ||
        !((normalisation.max - normalisation.min).array() > 0.0).all()) {
      throw InputError(source + ": the data's range cannot be normalised");
    }
  }

  DemonstrationSet set;
  set.shape = name;
  set.source = source;
  set.normalisation = normalisation;
  set.goal = normalisation.FromDataset(goal);
  const Eigen::ArrayXd range = (normalisation.max - normalisation.min).array();
  for (size_t k = 0; k < num_demos; ++k) {
    Demonstration& demo = demos[k];
    demo.x = ((demo.x.array().colwise() - normalisation.min.array()).colwise() / range - 0.5).matrix();
    demo.x_dot = (demo.x_dot.array().colwise() / range).matrix();
    if (!demo.x.allFinite() || !demo.x_dot.allFinite()) {
      throw InputError(source + ": " + demo_name(k) + ": not finite after normalisation");
    }
    const Eigen::VectorXd end = demo.x.col(demo.x.cols() - 1);
    const double miss = (end - set.goal).norm();
    if (!(miss <= options.goal_tolerance)) {
      throw InputError(source + ": " + demo_name(k) + " ends at " +
                       FormatPoint(normalisation.ToDataset(end)) + ", " + FormatNumber(miss) +
                       " (normalised units) from the goal " + FormatPoint(normalisation.ToDataset(set.goal)) +
                       ", more than demos_goal_tolerance = " + FormatNumber(options.goal_tolerance) +
                       " (the demos must end at a common goal)");
    }
  }
  // dt is the common sampling step when there is one, else 0.
  set.dt = demos.front().t.size() > 1 ? demos.front().t[1] : 0.0;
  for (const auto& demo : demos) {
    for (Eigen::Index j = 1; j < demo.t.size() && set.dt > 0.0; ++j) {
      if (std::abs(demo.t[j] - j * set.dt) > 1e-9 * std::max(1.0, demo.t[j])) set.dt = 0.0;
    }
  }
  set.demos = std::move(demos);
  return set;
}

DemonstrationSet LoadDemonstrationFile(const std::string& path, const DemonstrationFileOptions& options) {
  options.Validate();
  const std::string bytes = ReadInputFile(path, kMaxDemonstrationFileBytes, "demonstration file");
  const std::filesystem::path file(path);
  const bool npz = file.extension() == ".npz";
  const DemonstrationTable table = npz ? ParseDemonstrationNpz(bytes, path) : ParseDemonstrationCsv(bytes, path);
  return PreprocessDemonstrations(table, options, file.stem().string(), path);
}

}  // namespace diffeoflow
