#include "experiments/study_figures.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>

#include "experiments/atomic_file.hpp"
#include "experiments/evaluation.hpp"
#include "experiments/fit_config.hpp"
#include "experiments/sweep.hpp"
#include "integrators/errors.hpp"
#include "problems/shape_catalog.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
const std::vector<std::string> kVerdicts = {"certified", "checked", "violated", "none"};

bool IsBareKey(const std::string& key) {
  return std::find(kBareMethodKeys.begin(), kBareMethodKeys.end(), key) != kBareMethodKeys.end();
}

// Config values are SetKey text, reals with 17 digits ("0.01" is
// "0.010000000000000000208"): labels show 6, which still tells grid values
// apart.
std::string ShortValue(const std::string& text) {
  if (text.find_first_of(".eE") == std::string::npos) return text;
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0') return text;
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.6g", value);
  return buffer;
}

std::string ConfigValue(const json& config, const std::string& key) {
  if (!config.is_object() || !config.contains(key)) {
    throw InputError("method key '" + key + "': the point's config has no such key");
  }
  const json& value = config.at(key);
  return value.is_string() ? value.get<std::string>() : value.dump();
}

double Number(const std::string& cell) {
  if (cell.empty()) return kNaN;
  char* end = nullptr;
  const double value = std::strtod(cell.c_str(), &end);
  return (end == cell.c_str() || *end != '\0') ? kNaN : value;
}

double NumberAt(const json& document, const char* key) {
  return document.is_object() && document.contains(key) && document.at(key).is_number()
             ? document.at(key).get<double>()
             : kNaN;
}

// Mean of the finite values; NaN when there are none.
double FiniteMean(const std::vector<double>& values) {
  double sum = 0.0;
  int count = 0;
  for (double v : values) {
    if (std::isfinite(v)) {
      sum += v;
      ++count;
    }
  }
  return count > 0 ? sum / count : kNaN;
}

std::string Format4(double value) {
  if (!std::isfinite(value)) return "-";
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.4g", value);
  return buffer;
}

std::string Join(const std::vector<std::string>& items, const std::string& separator) {
  std::string text;
  for (size_t i = 0; i < items.size(); ++i) text += (i ? separator : "") + items[i];
  return text;
}

// One ok point with the table cells the figures need.
struct Point {
  const json* result = nullptr;
  std::string shape, method;
  double rmse = kNaN, dtw_per_length = kNaN, fit_seconds = kNaN;
  std::string verdict;
};

// The points of one (shape, method), in index order.
struct Cell {
  std::vector<const Point*> points;
  double Mean(double Point::*metric) const {
    std::vector<double> values;
    for (const Point* p : points) values.push_back(p->*metric);
    return FiniteMean(values);
  }
};

size_t IndexOf(const std::vector<std::string>& items, const std::string& item) {
  return static_cast<size_t>(std::find(items.begin(), items.end(), item) - items.begin());
}

CostTrace TraceOf(const json& result) {
  CostTrace trace;
  const json summary = result.contains("fit_summary") && result.at("fit_summary").is_object()
                           ? result.at("fit_summary")
                           : json::object();
  const json log = summary.value("log", json::array());
  double offset = 0.0;
  if (result.contains("warm_start_summary") && result.at("warm_start_summary").is_object()) {
    const double warm_seconds = NumberAt(result.at("warm_start_summary"), "wall_time_seconds");
    if (std::isfinite(warm_seconds)) offset = warm_seconds;
    trace.warm_started = true;
  }
  if (!log.is_array()) return trace;
  trace.seconds.resize(static_cast<Eigen::Index>(log.size()));
  trace.cost.resize(static_cast<Eigen::Index>(log.size()));
  // LM only accepts steps that lower C, so its cost is the running minimum
  // of the log; logs written before the solver recorded the accepted cost
  // (up to commit 351d182) hold each rejected candidate's cost instead.
  const bool monotone = summary.value("solver", "") == "levenberg_marquardt";
  for (size_t k = 0; k < log.size(); ++k) {
    const auto i = static_cast<Eigen::Index>(k);
    trace.seconds[i] = offset + NumberAt(log[k], "elapsed_seconds");
    trace.cost[i] = NumberAt(log[k], "cost");
    if (monotone && k > 0) trace.cost[i] = std::min(trace.cost[i], trace.cost[i - 1]);
  }
  return trace;
}

std::string FormatSummary(const std::string& sweep_dir, const std::string& title,
                          const StudyFigureReport& report) {
  std::ostringstream out;
  out << "# " << title << "\n\n"
      << "Sweep `" << sweep_dir << "`: " << report.ok_points << " ok points";
  if (report.left_out_points > 0) out << ", " << report.left_out_points << " failed points left out";
  out << ". Methods by: " << Join(report.method_keys, ", ") << ".\n"
      << "Means over the shapes present of each shape's mean over its points (seeds);\n"
      << "verdicts counted over points.\n\n"
      << "| method | shapes | points | mean RMSE | mean DTW/length | mean fit s |";
  for (const std::string& v : kVerdicts) out << " " << v << " |";
  out << "\n|---|--:|--:|--:|--:|--:|";
  for (size_t i = 0; i < kVerdicts.size(); ++i) out << "--:|";
  out << "\n";
  for (const StudyMethodSummary& m : report.summary) {
    out << "| " << m.method << " | " << m.shapes << " | " << m.points << " | " << Format4(m.mean_rmse)
        << " | " << Format4(m.mean_dtw_per_length) << " | " << Format4(m.mean_fit_seconds) << " |";
    for (const std::string& v : kVerdicts) out << " " << (m.verdicts.count(v) ? m.verdicts.at(v) : 0) << " |";
    out << "\n";
  }
  out << "\nShapes (" << report.shapes.size() << "): " << Join(report.shapes, ", ") << ".\n";
  if (!report.missing_models.empty()) {
    out << "\nDrawn without reproductions:\n";
    for (const std::string& line : report.missing_models) out << "- " << line << "\n";
  }
  if (!report.notes.empty()) {
    out << "\nNotes:\n";
    for (const std::string& line : report.notes) out << "- " << line << "\n";
  }
  return out.str();
}

}  // namespace

std::vector<std::string> DefaultMethodKeys(const std::vector<json>& results) {
  std::vector<std::string> bare, others;
  for (const std::string& key : FitConfig::Keys()) {
    if (key == "shape" || key == "seed" || key == "data") continue;
    std::set<std::string> values;
    for (const json& result : results) {
      const json config = result.value("config", json::object());
      values.insert(config.contains(key) ? config.at(key).dump() : "");
    }
    if (values.size() > 1) (IsBareKey(key) ? bare : others).push_back(key);
  }
  // Bare keys in kBareMethodKeys order: "rff lm" reads as field, solver.
  std::sort(bare.begin(), bare.end(), [](const std::string& a, const std::string& b) {
    return std::find(kBareMethodKeys.begin(), kBareMethodKeys.end(), a) <
           std::find(kBareMethodKeys.begin(), kBareMethodKeys.end(), b);
  });
  bare.insert(bare.end(), others.begin(), others.end());
  if (bare.empty()) return {"field", "solver"};
  return bare;
}

std::string MethodLabel(const json& config, const std::vector<std::string>& keys) {
  std::vector<std::string> parts;
  for (const std::string& key : keys) {
    const std::string value = ShortValue(ConfigValue(config, key));
    parts.push_back(IsBareKey(key) ? value : key + "=" + value);
  }
  return Join(parts, " ");
}

StudyFigureReport WriteStudyFigures(const std::string& sweep_dir, const StudyFigureOptions& options) {
  if (!fs::is_directory(sweep_dir)) throw InputError(sweep_dir + ": no such folder");
  if (!fs::is_directory(fs::path(sweep_dir) / "points")) {
    throw InputError(sweep_dir + ": not a sweep folder (no points/ folder; see `diffeoflow sweep`)");
  }
  const std::vector<std::string> known_keys = FitConfig::Keys();
  for (const std::string& key : options.method_keys) {
    if (std::find(known_keys.begin(), known_keys.end(), key) == known_keys.end()) {
      throw InputError(sweep_dir + ": unknown method key '" + key + "' (not a fit config key)");
    }
  }
  if (options.max_grid_shapes < 0) throw InputError(sweep_dir + ": max_grid_shapes must be >= 0");

  StudyFigureReport report;
  std::ostringstream warnings;
  const std::vector<json> results = ReadResults(sweep_dir, &warnings);
  {
    std::istringstream lines(warnings.str());
    for (std::string line; std::getline(lines, line);) {
      if (!line.empty()) report.notes.push_back(line);
    }
  }
  std::vector<json> ok;
  for (const json& result : results) {
    if (result.value("status", "") == "ok") {
      ok.push_back(result);
    } else {
      ++report.left_out_points;
    }
  }
  if (ok.empty()) {
    throw InputError(sweep_dir + ": no point with status ok (" + std::to_string(results.size()) +
                     " result files, " + std::to_string(report.left_out_points) + " failed)");
  }
  std::stable_sort(ok.begin(), ok.end(), [](const json& a, const json& b) {
    return std::make_tuple(a.value("study", ""), a.value("index", 0), a.value("key", "")) <
           std::make_tuple(b.value("study", ""), b.value("index", 0), b.value("key", ""));
  });
  report.ok_points = static_cast<int>(ok.size());
  report.method_keys = options.method_keys.empty() ? DefaultMethodKeys(ok) : options.method_keys;

  // The table gives the metrics exactly as table.csv has them.
  const Table table = BuildTable(ok);
  const int key_column = table.Column("point"), rmse_column = table.Column("rmse"),
            dtw_column = table.Column("dtw_per_length"), seconds_column = table.Column("fit_seconds"),
            verdict_column = table.Column("verdict");
  std::map<std::string, const std::vector<std::string>*> rows;
  for (const auto& row : table.rows) rows[row[key_column]] = &row;

  std::vector<Point> points(ok.size());
  for (size_t i = 0; i < ok.size(); ++i) {
    Point& p = points[i];
    p.result = &ok[i];
    const json config = ok[i].value("config", json::object());
    p.shape = ConfigValue(config, "shape");
    try {
      p.method = MethodLabel(config, report.method_keys);
    } catch (const InputError& error) {
      throw InputError(sweep_dir + ": point " + ok[i].value("key", "") + ": " + error.what());
    }
    const std::vector<std::string>& row = *rows.at(ok[i].value("key", ""));
    p.rmse = Number(row[rmse_column]);
    p.dtw_per_length = Number(row[dtw_column]);
    p.fit_seconds = Number(row[seconds_column]);
    p.verdict = row[verdict_column];
    if (IndexOf(report.shapes, p.shape) == report.shapes.size()) report.shapes.push_back(p.shape);
    if (IndexOf(report.methods, p.method) == report.methods.size()) report.methods.push_back(p.method);
  }
  const size_t num_shapes = report.shapes.size(), num_methods = report.methods.size();
  std::vector<std::vector<Cell>> cells(num_shapes, std::vector<Cell>(num_methods));
  for (const Point& p : points) {
    cells[IndexOf(report.shapes, p.shape)][IndexOf(report.methods, p.method)].points.push_back(&p);
  }
  for (const std::string& shape : options.curve_shapes) {
    if (IndexOf(report.shapes, shape) == num_shapes) {
      throw InputError(sweep_dir + ": curve shape '" + shape + "' is not in the sweep (shapes: " +
                       Join(report.shapes, ", ") + ")");
    }
  }

  const fs::path out_dir = options.out_dir.empty() ? fs::path(sweep_dir) / "figures" : fs::path(options.out_dir);
  std::error_code error;
  fs::create_directories(out_dir, error);
  if (error) throw InputError(out_dir.string() + ": cannot create the folder (" + error.message() + ")");
  report.out_dir = out_dir.string();
  const std::string extension = "." + ToString(options.format);
  auto output = [&](const std::string& stem) {
    const std::string path = (out_dir / (stem + extension)).string();
    report.files.push_back(path);
    return path;
  };

  std::set<std::string> studies;
  for (const json& result : ok) studies.insert(result.value("study", ""));
  // Several merged studies (one per arm) are named by their folder.
  fs::path folder = fs::absolute(sweep_dir).lexically_normal();
  if (folder.filename().empty()) folder = folder.parent_path();  // "DIR/"
  const std::string study_title = studies.size() == 1 ? *studies.begin() : folder.filename().string();

  // Bar charts of the cell means.
  MethodComparison rmse, seconds;
  rmse.title = study_title + ": mean RMSE of the reproductions";
  rmse.value_label = "RMSE (normalised)";
  seconds.title = study_title + ": fit time relative to the fastest method";
  for (MethodComparison* chart : {&rmse, &seconds}) {
    chart->shapes = report.shapes;
    chart->methods = report.methods;
    chart->values.resize(static_cast<Eigen::Index>(num_shapes), static_cast<Eigen::Index>(num_methods));
  }
  for (size_t s = 0; s < num_shapes; ++s) {
    for (size_t m = 0; m < num_methods; ++m) {
      const auto si = static_cast<Eigen::Index>(s), mi = static_cast<Eigen::Index>(m);
      rmse.values(si, mi) = cells[s][m].Mean(&Point::rmse);
      seconds.values(si, mi) = cells[s][m].Mean(&Point::fit_seconds);
    }
  }
  WriteRmseBarChart(rmse, output("rmse"));
  WriteRelativeTimeBarChart(seconds, output("fit_time"));

  // Reproductions of the saved models.
  const size_t grid_shapes =
      options.max_grid_shapes > 0 ? std::min<size_t>(num_shapes, options.max_grid_shapes) : num_shapes;
  ShapeGrid grid;
  grid.title = study_title + ": reproductions";  // the panels are narrow: keep it short
  grid.shapes.assign(report.shapes.begin(), report.shapes.begin() + static_cast<long>(grid_shapes));
  grid.methods = report.methods;
  grid.panels.assign(grid_shapes, std::vector<TrajectoryPanel>(num_methods));
  const std::optional<std::string> data_dir =
      options.data_dir.empty() ? std::nullopt : std::optional<std::string>(options.data_dir);
  bool any_model = false, drawable = true;
  for (size_t s = 0; s < grid_shapes && drawable; ++s) {
    std::optional<DemonstrationSet> demos;
    for (size_t m = 0; m < num_methods; ++m) {
      const std::string where = report.shapes[s] + " / " + report.methods[m] + ": ";
      if (cells[s][m].points.empty()) {
        report.missing_models.push_back(where + "no ok point");
        continue;
      }
      const json& result = *cells[s][m].points.front()->result;
      const std::string model_file = result.value("model_file", "");
      if (model_file.empty()) {
        report.missing_models.push_back(where + "no saved model (the study did not set save_models)");
        continue;
      }
      // From the key (checked against the point's file name when it was
      // read), not from model_file: the folder is untrusted input.
      const fs::path model_path =
          fs::path(sweep_dir) / "models" / (result.value("key", "") + ".json");
      if (!fs::is_regular_file(model_path)) {
        report.missing_models.push_back(where + model_path.string() + " not found");
        continue;
      }
      // A point fitted to your own file: the study names no shape to load,
      // and figures reads no path stored in a point file.
      if (result.contains("config") && result.at("config").is_object() &&
          result.at("config").contains("demos") && result.at("config").at("demos").is_string() &&
          !result.at("config").at("demos").get<std::string>().empty()) {
        report.notes.push_back("trajectories not written: the points were fitted to a demonstration file "
                               "(draw them with eval --demos FILE --plot)");
        drawable = false;
        break;
      }
      if (!demos) {
        try {
          demos = LoadShape(report.shapes[s], data_dir);
        } catch (const InputError& load_error) {
          throw InputError(sweep_dir + ": cannot load the demonstrations of '" + report.shapes[s] +
                           "' to draw its reproductions (give the data folder with --data): " +
                           load_error.what());
        }
        if (demos->Dim() != 2) {
          report.notes.push_back("trajectories not written: shape '" + report.shapes[s] + "' has d = " +
                                 std::to_string(demos->Dim()) + " (only d = 2 is drawn)");
          drawable = false;
          break;
        }
      }
      try {
        const Model model = Model::Load(model_path.string());
        const EvaluationReport evaluation = EvaluateModel(model, *demos, options.threads);
        TrajectoryPanel& panel = grid.panels[s][m];
        for (const Demonstration& demo : demos->demos) panel.demonstrations.push_back(demo.x);
        panel.reproductions = evaluation.rollouts;
        any_model = true;
      } catch (const std::exception& model_error) {
        // A damaged model file, or a numerical failure of its rollouts: the
        // other panels are still worth drawing.
        report.missing_models.push_back(where + model_error.what());
      }
    }
  }
  if (drawable && any_model) {
    WriteShapeGridFigure(grid, output("trajectories"));
  } else if (drawable) {
    report.notes.push_back("trajectories not written: no point has a saved model (set save_models = true)");
  }

  // Solver cost against time.
  CostVersusTime curves;
  curves.title = study_title + ": solver cost against wall time";
  curves.methods = report.methods;
  curves.shapes = options.curve_shapes.empty() ? report.shapes : options.curve_shapes;
  for (const std::string& shape : curves.shapes) {
    const size_t s = IndexOf(report.shapes, shape);
    std::vector<CostTrace> traces(num_methods);
    for (size_t m = 0; m < num_methods; ++m) {
      if (!cells[s][m].points.empty()) traces[m] = TraceOf(*cells[s][m].points.front()->result);
    }
    curves.traces.push_back(std::move(traces));
  }
  WriteCostVersusTimeFigure(curves, output("cost_vs_time"));

  // The headline table.
  for (size_t m = 0; m < num_methods; ++m) {
    StudyMethodSummary summary;
    summary.method = report.methods[m];
    for (const std::string& v : kVerdicts) summary.verdicts[v] = 0;
    std::vector<double> rmse_means, dtw_means, seconds_means;
    for (size_t s = 0; s < num_shapes; ++s) {
      const Cell& cell = cells[s][m];
      if (cell.points.empty()) continue;
      ++summary.shapes;
      summary.points += static_cast<int>(cell.points.size());
      for (const Point* p : cell.points) ++summary.verdicts[p->verdict];
      rmse_means.push_back(cell.Mean(&Point::rmse));
      dtw_means.push_back(cell.Mean(&Point::dtw_per_length));
      seconds_means.push_back(cell.Mean(&Point::fit_seconds));
    }
    summary.mean_rmse = FiniteMean(rmse_means);
    summary.mean_dtw_per_length = FiniteMean(dtw_means);
    summary.mean_fit_seconds = FiniteMean(seconds_means);
    report.summary.push_back(std::move(summary));
  }
  const std::string summary_path = (out_dir / "summary.md").string();
  WriteFileAtomically(summary_path, FormatSummary(sweep_dir, study_title + ": headline table", report));
  report.files.push_back(summary_path);
  return report;
}

}  // namespace diffeoflow
