#include "experiments/sweeps/sweep.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <limits>
#include <map>
#include <mutex>
#include <new>
#include <set>
#include <sstream>
#include <thread>
#include <toml++/toml.h>

#include "experiments/output/atomic_file.hpp"
#include "experiments/analysis/certificate.hpp"
#include "experiments/analysis/evaluation.hpp"
#include "experiments/fitting/fit_pipeline.hpp"
#include "experiments/fitting/provenance.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/checked_input.hpp"
#include "problems/data/shape_catalog.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

constexpr const char* kNoVerdict = "none";

std::string FormatReal(double value) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.17g", value);
  return text;
}

// The values of a non-empty TOML array as text; with a fit key, each of the
// key's TOML type (TomlValueToKeyText).
std::vector<std::string> TomlArrayToTexts(const std::string& where, const toml::node& node,
                                          const std::string& fit_key = "") {
  const toml::array* array = node.as_array();
  if (array == nullptr || array->empty()) {
    throw InputError(where + ": expected a non-empty array of values");
  }
  std::vector<std::string> texts;
  for (size_t i = 0; i < array->size(); ++i) {
    const std::string item_where = where + "[" + std::to_string(i) + "]";
    texts.push_back(fit_key.empty() ? TomlValueToText(item_where, *array->get(i))
                                    : TomlValueToKeyText(fit_key, *array->get(i), item_where));
  }
  return texts;
}

std::string PointPath(const std::string& dir, const std::string& key) {
  return (fs::path(dir) / "points" / (key + ".json")).string();
}

// Relative to the sweep folder. Always made from the key, never read from
// a point file: a shared sweep folder is untrusted input.
std::string ModelPath(const std::string& key) { return "models/" + key + ".json"; }

// A point key is a SHA-256 in hex (PointKey); any other file name in
// points/ is not a result, and a key read from a file is never a path.
bool IsPointKey(const std::string& text) {
  return text.size() == 64 && std::all_of(text.begin(), text.end(), [](char c) {
           return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f');
         });
}

const json* Member(const json& document, const char* key) {
  const auto it = document.find(key);
  return it == document.end() ? nullptr : &*it;
}

// Why a stored point document cannot be used (empty when it can): the
// members that the table, the log and the restart read, with their types,
// so that no later read of them can throw.
std::string PointDocumentProblem(const json& document, const std::string& expected_key) {
  if (!document.is_object()) return "not a JSON object";
  const json* format = Member(document, "format");
  if (format == nullptr || *format != kSweepPointFormat) return "not a sweep point file";
  const json* key = Member(document, "key");
  if (key == nullptr || *key != expected_key) return "its key does not match its file name";
  const json* status = Member(document, "status");
  if (status == nullptr || (*status != "ok" && *status != "failed")) return "no status ok or failed";
  for (const char* name : {"study", "error", "model_file", "verdict"}) {
    const json* member = Member(document, name);
    if (member != nullptr && !member->is_string()) return std::string("'") + name + "' is not a string";
  }
  const json* index = Member(document, "index");
  if (index != nullptr && !(index->is_number_integer() && *index >= 0 &&
                            *index <= std::numeric_limits<int>::max())) {
    return "'index' is not a point index";
  }
  for (const char* name : {"config", "times"}) {
    const json* member = Member(document, name);
    if (member != nullptr && !member->is_object()) return std::string("'") + name + "' is not an object";
  }
  return "";
}

// The stored point at `path` and its text, or the reason it cannot be used.
std::optional<std::pair<std::string, json>> ReadPointFile(const std::string& path,
                                                          const std::string& expected_key,
                                                          std::string* problem) {
  try {
    std::string text = ReadInputFile(path, kMaxJsonFileBytes, "point file");
    json document = ParseJsonText(text, path);
    *problem = PointDocumentProblem(document, expected_key);
    if (!problem->empty()) return std::nullopt;
    return std::make_pair(std::move(text), std::move(document));
  } catch (const InputError& error) {
    *problem = error.what();
    return std::nullopt;
  }
}

// The keys that identify a point to a reader: shape, the grid axes, seed.
std::string PointLabel(const Study& study, const StudyPoint& point) {
  const auto values = point.config.ToMap();
  std::string label = point.config.demos.empty() ? "shape=" + values.at("shape") : "demos=" + values.at("demos");
  for (const auto& [key, axis] : study.grid) label += " " + key + "=" + values.at(key);
  return label + " seed=" + values.at("seed");
}

std::string FormatClock(double seconds) {
  const long total = std::lround(std::max(0.0, seconds));
  char text[32];
  std::snprintf(text, sizeof(text), "%ld:%02ld:%02ld", total / 3600, (total / 60) % 60, total % 60);
  return text;
}

std::string CellText(const json& value) {
  if (value.is_null()) return "";
  if (value.is_string()) return value.get<std::string>();
  if (value.is_boolean()) return value.get<bool>() ? "true" : "false";
  if (value.is_number_integer()) return value.dump();
  if (value.is_number()) return FormatReal(value.get<double>());
  return value.dump();
}

// A value at a JSON pointer path, or null when any step is missing.
json At(const json& document, const std::string& pointer) {
  const json::json_pointer path(pointer);
  return document.contains(path) ? document.at(path) : json(nullptr);
}

struct ColumnSource {
  std::string name;
  std::string pointer;  // JSON pointer into the result document; empty: computed
};

std::vector<std::string> ConfigColumns() {
  std::vector<std::string> keys;
  for (const auto& key : FitConfig::Keys()) {
    if (key != "data") keys.push_back(key);
  }
  return keys;
}

const std::vector<ColumnSource>& ResultColumns() {
  static const std::vector<ColumnSource> columns = {
      {"rmse", "/evaluation/mean/rmse"},
      {"dtw", "/evaluation/mean/dtw"},
      {"dtw_per_length", "/evaluation/mean/dtw_per_length"},
      {"swept_error_area", "/evaluation/mean/swept_error_area"},
      {"final_distance", "/evaluation/mean/final_distance"},
      {"velocity_rmse", "/evaluation/velocity_rmse"},
      {"speed_ratio", "/evaluation/speed_ratio"},
      {"holdout_rmse", "/holdout/mean/rmse"},
      {"holdout_dtw_per_length", "/holdout/mean/dtw_per_length"},
      {"holdout_final_distance", "/holdout/mean/final_distance"},
      {"integrated_rollouts", ""},
      {"evaluation_failures", ""},
      {"verdict", ""},
      {"lipschitz_bound", "/certificate/lipschitz_bound"},
      {"step_bound", "/certificate/step_bound"},
      {"bound_holds", "/certificate/bound_holds"},
      {"min_det_J", "/certificate/min_det_J"},
      {"fraction_reaching_goal", "/certificate/fraction_reaching_goal"},
      {"spurious_attractors", "/certificate/spurious_attractors"},
      {"stuck_rollouts", "/certificate/stuck_rollouts"},
      {"diverged_rollouts", "/certificate/diverged_rollouts"},
      {"fit_solver", "/fit_summary/solver"},
      {"fit_termination", "/fit_summary/termination_type"},
      {"fit_initial_cost", "/fit_summary/initial_cost"},
      {"fit_final_cost", "/fit_summary/final_cost"},
      {"fit_iterations", "/fit_summary/iterations"},
      {"fit_parameters", "/fit_summary/num_parameters"},
      {"fit_residuals", "/fit_summary/num_residuals"},
      {"warm_start_final_cost", "/warm_start_summary/final_cost"},
      {"fit_seconds", "/times/fit_seconds"},
      {"solver_seconds", "/times/solver_seconds"},
      {"eval_seconds", "/times/eval_seconds"},
      {"point_seconds", "/times/point_seconds"},
      {"query_microseconds", "/times/query_microseconds"},
      {"code_version", "/code_version"},
      {"host", "/machine/host"},
      {"cpu_model", "/machine/cpu_model"},
      {"created", "/created"},
      {"error", "/error"},
  };
  return columns;
}

int CountOf(const json& array, const std::string& value) {
  if (!array.is_array()) return 0;
  return static_cast<int>(std::count(array.begin(), array.end(), json(value)));
}

std::string VerdictName(const json& result) {
  const json verdict = At(result, "/verdict");
  return verdict.is_string() ? verdict.get<std::string>() : kNoVerdict;
}

// Sort rank of a cell: numbers, then text, then empty or NaN.
int CellRank(const std::string& cell, double* number) {
  if (cell.empty()) return 2;
  char* end = nullptr;
  *number = std::strtod(cell.c_str(), &end);
  if (end == cell.c_str() + cell.size()) return std::isnan(*number) ? 2 : 0;
  return 1;
}

bool IsInteger(const std::string& cell) {
  return !cell.empty() &&
         std::all_of(cell.begin() + (cell[0] == '-' ? 1 : 0), cell.end(),
                     [](char c) { return c >= '0' && c <= '9'; }) &&
         cell != "-";
}

std::string Shorten(const std::string& cell, int significant) {
  double number = 0.0;
  if (IsInteger(cell) || CellRank(cell, &number) != 0) return cell;
  char text[32];
  std::snprintf(text, sizeof(text), "%.*g", significant, number);
  return text;
}

std::string MarkdownCell(std::string cell) {
  std::string out;
  for (char c : cell) {
    if (c == '|') out += "\\|";
    else if (c == '\n' || c == '\r') out += ' ';
    else out += c;
  }
  return out;
}

struct StoredResult {
  std::string path;
  std::string text;
  json document;
};

std::vector<StoredResult> ReadStoredResults(const std::string& dir, std::ostream* warnings) {
  const fs::path points = fs::path(dir) / "points";
  std::vector<StoredResult> results;
  std::error_code error;
  if (!fs::is_directory(points, error)) return results;
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(points, error)) files.push_back(entry.path());
  if (error) throw InputError(points.string() + ": cannot list the folder (" + error.message() + ")");
  std::sort(files.begin(), files.end());
  for (const fs::path& file : files) {
    const std::string name = file.filename().string();
    if (name.find(".tmp-") != std::string::npos) {
      if (warnings) *warnings << "ignoring " << file.string() << " (temporary file of an interrupted run)\n";
      continue;
    }
    if (file.extension() != ".json" || !IsPointKey(file.stem().string())) {
      if (warnings) *warnings << "ignoring " << file.string() << " (not a result file)\n";
      continue;
    }
    std::string problem;
    auto point = ReadPointFile(file.string(), file.stem().string(), &problem);
    if (!point) {
      if (warnings) *warnings << "ignoring " << file.string() << " (" << problem << ")\n";
      continue;
    }
    results.push_back({file.string(), std::move(point->first), std::move(point->second)});
  }
  return results;
}

std::string TableTitle(const std::vector<json>& results) {
  std::set<std::string> names;
  for (const auto& result : results) names.insert(result.value("study", ""));
  std::string title;
  for (const auto& name : names) title += (title.empty() ? "" : ", ") + name;
  return title;
}

}  // namespace

// ---------------------------------------------------------------- studies

int Study::NumPoints() const {
  // Capped while multiplying, so that no grid can overflow the count.
  long long count = static_cast<long long>(shapes.size()) * static_cast<long long>(seeds.size());
  for (const auto& [key, values] : grid) {
    count = std::min<long long>(count, kMaxStudyPoints + 1) * static_cast<long long>(values.size());
  }
  return static_cast<int>(std::min<long long>(count, kMaxStudyPoints + 1));
}

std::vector<StudyPoint> Study::Expand() const {
  std::vector<StudyPoint> points;
  points.reserve(NumPoints());
  const std::string code_version = CodeVersion();
  // Odometer over the grid axes: the last axis turns fastest.
  std::vector<size_t> digits(grid.size(), 0);
  for (const auto& shape : shapes) {
    std::fill(digits.begin(), digits.end(), 0);
    while (true) {
      for (const auto& seed : seeds) {
        StudyPoint point;
        point.index = static_cast<int>(points.size());
        point.config = fixed;
        point.config.SetKey("shape", shape);
        for (size_t a = 0; a < grid.size(); ++a) {
          point.config.SetKey(grid[a].first, grid[a].second[digits[a]]);
        }
        point.config.SetKey("seed", seed);
        try {
          point.config.Validate();
        } catch (const InputError& error) {
          throw InputError(path + ": point " + std::to_string(point.index) + " (" +
                           PointLabel(*this, point) + "): " + error.what());
        }
        point.key = PointKey(point.config, code_version);
        points.push_back(std::move(point));
      }
      bool wrapped = true;  // every axis turned over: this shape is done
      for (size_t a = grid.size(); a-- > 0;) {
        if (++digits[a] < grid[a].second.size()) {
          wrapped = false;
          break;
        }
        digits[a] = 0;
      }
      if (wrapped) break;
    }
  }
  return points;
}

Study ParseStudy(const std::string& toml_text, const std::string& source) {
  toml::table table;
  try {
    table = toml::parse(toml_text, source);
  } catch (const toml::parse_error& error) {
    std::ostringstream message;
    message << source << ": " << error.description() << " (line " << error.source().begin.line
            << ")";
    throw InputError(message.str());
  }
  Study study;
  study.path = source;
  study.name = fs::path(source).stem().string();
  const std::set<std::string> fit_keys = [] {
    const auto keys = FitConfig::Keys();
    return std::set<std::string>(keys.begin(), keys.end());
  }();
  bool has_shape = false, has_seed = false, has_shapes = false, has_seeds = false;
  for (const auto& [key_node, node] : table) {
    const std::string key(key_node.str());
    const std::string where = source + ": key '" + key + "'";
    if (key == "name" || key == "description") {
      if (!node.is_string()) throw InputError(where + ": expected a string");
      (key == "name" ? study.name : study.description) = node.as_string()->get();
    } else if (key == "save_models") {
      if (!node.is_boolean()) throw InputError(where + ": expected true or false");
      study.save_models = node.as_boolean()->get();
    } else if (key == "shapes") {
      study.shapes = TomlArrayToTexts(where, node);
      has_shapes = true;
    } else if (key == "seeds") {
      study.seeds = TomlArrayToTexts(where, node);
      has_seeds = true;
    } else if (key == "grid") {
      const toml::table* grid = node.as_table();
      if (grid == nullptr) throw InputError(where + ": expected a table [grid] of arrays");
      std::vector<std::pair<toml::source_position, std::string>> order;
      for (const auto& [axis_node, values] : *grid) order.push_back({values.source().begin, std::string(axis_node.str())});
      // toml++ iterates keys sorted; the file's order is the axis order.
      std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
        return a.first.line != b.first.line ? a.first.line < b.first.line
                                            : a.first.column < b.first.column;
      });
      for (const auto& [position, axis] : order) {
        const std::string axis_where = source + ": [grid] key '" + axis + "'";
        if (axis == "shape" || axis == "seed") {
          throw InputError(axis_where + ": give the " + axis + "s as the top-level list " + axis +
                           "s = [...]");
        }
        if (axis == "data") throw InputError(axis_where + ": the data folder cannot be a grid axis");
        if (fit_keys.count(axis) == 0) throw InputError(source + ": [grid]: unknown key '" + axis + "'");
        std::vector<std::string> values = TomlArrayToTexts(axis_where, *grid->get(axis), axis);
        FitConfig scratch;
        for (const auto& value : values) {
          try {
            scratch.SetKey(axis, value);
          } catch (const InputError& error) {
            throw InputError(source + ": [grid]: " + error.what());
          }
        }
        study.grid.push_back({axis, std::move(values)});
      }
    } else {
      try {
        study.fixed.SetKey(key, TomlValueToKeyText(key, node, where));
      } catch (const InputError& error) {
        const std::string message = error.what();
        throw InputError(message.rfind(source, 0) == 0 ? message : source + ": " + message);
      }
      has_shape = has_shape || key == "shape";
      has_seed = has_seed || key == "seed";
    }
  }
  if (has_shape && has_shapes) throw InputError(source + ": give shape or shapes, not both");
  const bool own_demos = !study.fixed.demos.empty() ||
                         std::any_of(study.grid.begin(), study.grid.end(),
                                     [](const auto& axis) { return axis.first == "demos"; });
  if (own_demos && (has_shape || has_shapes)) {
    throw InputError(source + ": key 'demos' reads your file in place of a shape: give demos or shape(s), not both");
  }
  if (has_seed && has_seeds) throw InputError(source + ": give seed or seeds, not both");
  for (const auto& [axis, values] : study.grid) {
    if (table.contains(axis)) {
      throw InputError(source + ": key '" + axis + "' is both fixed and a [grid] axis");
    }
  }
  if (study.shapes.empty()) study.shapes = {study.fixed.shape};
  if (study.seeds.empty()) study.seeds = {std::to_string(study.fixed.seed)};
  if (study.NumPoints() > kMaxStudyPoints) {
    std::string product = std::to_string(study.shapes.size()) + " shapes x " +
                          std::to_string(study.seeds.size()) + " seeds";
    for (const auto& [axis, values] : study.grid) product += " x " + std::to_string(values.size()) + " " + axis;
    throw InputError(source + ": [grid]: " + product + " points, more than the limit of " +
                     std::to_string(kMaxStudyPoints) + " per study (split it into several studies)");
  }
  const std::vector<std::string> known = ShapeNames();
  for (const auto& shape : study.shapes) {
    if (std::find(known.begin(), known.end(), shape) == known.end()) {
      throw InputError(source + ": key 'shapes': unknown shape '" + shape +
                       "' (see `diffeoflow data`)");
    }
  }
  FitConfig scratch;
  for (const auto& seed : study.seeds) {
    try {
      scratch.SetKey("seed", seed);
    } catch (const InputError& error) {
      throw InputError(source + ": key 'seeds': " + error.what());
    }
  }
  return study;
}

Study LoadStudy(const std::string& path) {
  return ParseStudy(ReadInputFile(path, kMaxTextFileBytes, "study file"), path);
}

json CanonicalPointConfig(const FitConfig& config) {
  json canonical = config.ToJson();
  canonical.erase("data");
  return canonical;
}

std::string PointKey(const FitConfig& config, const std::string& code_version) {
  const std::string key = CanonicalPointConfig(config).dump() + "\n" + code_version;
  // A demonstration file is named by a path, whose contents can change:
  // the key holds the contents' hash too, so an edited file is refitted.
  if (!config.demos.empty()) return Sha256(key + "\n" + Sha256OfFile(config.demos));
  return Sha256(key);
}

ShardSpec ShardSpec::Parse(const std::string& text) {
  const auto slash = text.find('/');
  auto bad = [&] {
    return InputError("--shard '" + text + "': expected I/N with 0 <= I < N, e.g. 0/4");
  };
  if (slash == std::string::npos) throw bad();
  ShardSpec shard;
  try {
    constexpr int kMax = std::numeric_limits<int>::max();
    shard.index = static_cast<int>(ParseCheckedInteger(text.substr(0, slash), 0, kMax, "--shard"));
    shard.count = static_cast<int>(ParseCheckedInteger(text.substr(slash + 1), 1, kMax, "--shard"));
  } catch (const InputError&) {
    throw bad();
  }
  if (shard.count < 1 || shard.index < 0 || shard.index >= shard.count) throw bad();
  return shard;
}

// ---------------------------------------------------------------- points

json RunPoint(const StudyPoint& point, const std::string& study_name, const std::string& out_dir,
             const std::string& model_path) {
  json result;
  result["format"] = kSweepPointFormat;
  result["key"] = point.key;
  result["study"] = study_name;
  result["index"] = point.index;
  result["config"] = point.config.ToJson();
  result["verdict"] = kNoVerdict;
  result["certificate"] = nullptr;
  const auto start = Clock::now();
  json times;
  try {
    const FitOutcome outcome = RunFit(point.config);
    result["fit_summary"] = outcome.summary;
    result["holdout"] = outcome.holdout;
    result["warm_start_summary"] = outcome.warm_start ? json(*outcome.warm_start) : json(nullptr);
    times["fit_seconds"] = outcome.total_seconds;
    times["solver_seconds"] = outcome.summary.wall_time_seconds;
    times["stages"] = outcome.stage_seconds.ToJson();
    if (outcome.certificate) {
      result["verdict"] = ToString(outcome.certificate->verdict);
      result["certificate"] = ToJson(*outcome.certificate);
    }
    if (!outcome.summary.IsSolutionUsable()) {
      throw NumericalError("the solver failed: " + outcome.summary.BriefReport());
    }
    if (!model_path.empty()) {
      const fs::path target = fs::path(out_dir) / model_path;
      fs::create_directories(target.parent_path());
      WriteFileAtomically(target.string(), outcome.model.ToJson().dump(1) + "\n");
      result["model_file"] = model_path;
    }
    const auto eval_start = Clock::now();
    const EvaluationReport report =
        EvaluateModel(outcome.model, outcome.demonstrations, point.config.threads);
    times["eval_seconds"] = std::chrono::duration<double>(Clock::now() - eval_start).count();
    times["query_microseconds"] = report.query_microseconds;
    result["evaluation"] = ToJson(report);
    result["status"] = "ok";
    result["error"] = "";
  } catch (const std::bad_alloc&) {
    result["status"] = "failed";
    result["error"] = "out of memory (the point's sizes are too large for this machine)";
  } catch (const std::exception& error) {
    result["status"] = "failed";
    result["error"] = error.what();
  }
  times["point_seconds"] = std::chrono::duration<double>(Clock::now() - start).count();
  result["times"] = times;
  RecordRun(&result);
  return result;
}

std::optional<json> ReadPointResult(const std::string& path, const std::string& expected_key) {
  std::string problem;
  auto point = ReadPointFile(path, expected_key, &problem);
  if (!point) return std::nullopt;
  return std::move(point->second);
}

// ---------------------------------------------------------------- tables

int Table::Column(const std::string& name) const {
  const auto it = std::find(columns.begin(), columns.end(), name);
  return it == columns.end() ? -1 : static_cast<int>(it - columns.begin());
}

std::vector<std::string> TableColumns() {
  std::vector<std::string> columns = {"study", "index", "point", "status"};
  const std::vector<std::string> config_columns = ConfigColumns();
  columns.insert(columns.end(), config_columns.begin(), config_columns.end());
  for (const auto& column : ResultColumns()) columns.push_back(column.name);
  return columns;
}

void ValidateTableOptions(const TableOptions& options) {
  for (const auto& verdict : options.verdicts) {
    if (verdict != kNoVerdict && !TryFromString<Verdict>(verdict)) {
      throw InputError("--verdict: unknown verdict '" + verdict + "' (expected " +
                       JoinedValueNames<Verdict>(", ") + " or " + kNoVerdict + ")");
    }
  }
  if (!options.sort_by.empty()) {
    const auto columns = TableColumns();
    if (std::find(columns.begin(), columns.end(), options.sort_by) == columns.end()) {
      throw InputError("--sort-by: unknown column '" + options.sort_by + "'");
    }
  }
}

Table BuildTable(const std::vector<json>& results) {
  std::vector<const json*> sorted;
  for (const auto& result : results) sorted.push_back(&result);
  std::stable_sort(sorted.begin(), sorted.end(), [](const json* a, const json* b) {
    const auto ka = std::make_tuple(a->value("study", ""), a->value("index", 0), a->value("key", ""));
    const auto kb = std::make_tuple(b->value("study", ""), b->value("index", 0), b->value("key", ""));
    return ka < kb;
  });
  Table table;
  table.columns = TableColumns();
  const std::vector<std::string> config_columns = ConfigColumns();
  for (const json* result : sorted) {
    std::vector<std::string> row = {CellText(At(*result, "/study")), CellText(At(*result, "/index")),
                                    CellText(At(*result, "/key")), CellText(At(*result, "/status"))};
    const json config = At(*result, "/config");
    for (const auto& key : config_columns) {
      row.push_back(config.is_object() && config.contains(key) ? CellText(config.at(key)) : "");
    }
    for (const auto& column : ResultColumns()) {
      if (column.name == "verdict") {
        row.push_back(VerdictName(*result));
      } else if (column.name == "integrated_rollouts") {
        const json methods = At(*result, "/evaluation/rollout_methods");
        row.push_back(methods.is_array() ? std::to_string(CountOf(methods, "integrated")) : "");
      } else if (column.name == "evaluation_failures") {
        const json failures = At(*result, "/evaluation/failures");
        row.push_back(failures.is_array() ? std::to_string(failures.size()) : "");
      } else {
        row.push_back(CellText(At(*result, column.pointer)));
      }
    }
    table.rows.push_back(std::move(row));
  }
  return table;
}

Table FilterAndSortTable(const Table& table, const TableOptions& options) {
  ValidateTableOptions(options);
  Table out;
  out.columns = table.columns;
  const int verdict_column = table.Column("verdict");
  for (const auto& row : table.rows) {
    if (options.verdicts.empty() ||
        std::find(options.verdicts.begin(), options.verdicts.end(), row[verdict_column]) !=
            options.verdicts.end()) {
      out.rows.push_back(row);
    }
  }
  if (!options.sort_by.empty()) {
    const int column = table.Column(options.sort_by);
    if (column < 0) throw InputError("--sort-by: unknown column '" + options.sort_by + "'");
    const bool descending = options.descending;
    std::stable_sort(out.rows.begin(), out.rows.end(), [&](const auto& a, const auto& b) {
      double x = 0.0, y = 0.0;
      const int ra = CellRank(a[column], &x), rb = CellRank(b[column], &y);
      if (ra != rb) return ra < rb;  // empty cells last either way
      if (ra == 0) return descending ? x > y : x < y;
      if (ra == 1) return descending ? a[column] > b[column] : a[column] < b[column];
      return false;
    });
  }
  return out;
}

std::string FormatCsv(const Table& table) {
  auto cell = [](const std::string& text) {
    if (text.find_first_of(",\"\n\r") == std::string::npos) return text;
    std::string quoted = "\"";
    for (char c : text) quoted += c == '"' ? std::string("\"\"") : std::string(1, c);
    return quoted + "\"";
  };
  std::string csv;
  auto line = [&](const std::vector<std::string>& cells) {
    for (size_t i = 0; i < cells.size(); ++i) {
      if (i > 0) csv += ',';
      csv += cell(cells[i]);
    }
    csv += "\n";
  };
  line(table.columns);
  for (const auto& row : table.rows) line(row);
  return csv;
}

Table ParseCsv(const std::string& text, const std::string& source) {
  std::vector<std::vector<std::string>> records;
  std::vector<std::string> record;
  std::string cell;
  bool quoted = false, cell_started = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        cell += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        cell += c;
      }
    } else if (c == '"') {
      quoted = true;
      cell_started = true;
    } else if (c == ',') {
      record.push_back(std::move(cell));
      cell.clear();
      cell_started = true;
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      record.push_back(std::move(cell));
      cell.clear();
      records.push_back(std::move(record));
      record.clear();
      cell_started = false;
    } else {
      cell += c;
      cell_started = true;
    }
  }
  if (quoted) throw InputError(source + ": unterminated quoted cell");
  if (cell_started || !cell.empty()) {
    record.push_back(std::move(cell));
    records.push_back(std::move(record));
  }
  if (records.empty()) throw InputError(source + ": empty table (no header line)");
  Table table;
  table.columns = records.front();
  for (size_t r = 1; r < records.size(); ++r) {
    if (records[r].size() != table.columns.size()) {
      throw InputError(source + ": line " + std::to_string(r + 1) + " has " +
                       std::to_string(records[r].size()) + " cells, the header " +
                       std::to_string(table.columns.size()));
    }
    table.rows.push_back(std::move(records[r]));
  }
  return table;
}

std::string FormatMarkdown(const Table& table, const std::string& title) {
  const std::vector<std::string> config_columns = ConfigColumns();
  std::vector<std::string> varying, fixed;
  for (const auto& key : config_columns) {
    const int c = table.Column(key);
    bool differs = false;
    for (const auto& row : table.rows) differs = differs || row[c] != table.rows.front()[c];
    if (key == "shape" || key == "seed") continue;  // placed first and last below
    if (differs) {
      varying.push_back(key);
    } else if (!table.rows.empty()) {
      fixed.push_back(key + " = " + Shorten(table.rows.front()[c], 6));
    }
  }
  int failed = 0;
  const int status_column = table.Column("status");
  for (const auto& row : table.rows) failed += row[status_column] == "failed";
  std::vector<std::string> shown = {"index", "shape"};
  shown.insert(shown.end(), varying.begin(), varying.end());
  shown.push_back("seed");
  for (const char* column : {"status", "rmse", "dtw_per_length", "swept_error_area",
                             "final_distance", "velocity_rmse", "verdict", "min_det_J",
                             "fraction_reaching_goal", "fit_termination", "fit_final_cost",
                             "point_seconds"}) {
    shown.push_back(column);
  }
  if (failed > 0) shown.push_back("error");
  std::ostringstream md;
  md << "# Sweep: " << (title.empty() ? "(unnamed)" : title) << "\n\n"
     << table.rows.size() << " points, " << failed << " failed. "
     << "Every column, at full precision: `table.csv`.\n\n";
  if (!fixed.empty()) {
    md << "Fixed in every row: ";
    for (size_t i = 0; i < fixed.size(); ++i) md << (i ? ", " : "") << "`" << fixed[i] << "`";
    md << ".\n\n";
  }
  md << "|";
  for (const auto& column : shown) md << " " << column << " |";
  md << "\n|";
  for (size_t i = 0; i < shown.size(); ++i) md << "---|";
  md << "\n";
  for (const auto& row : table.rows) {
    md << "|";
    for (const auto& column : shown) {
      const int c = table.Column(column);
      std::string cell = c < 0 ? "" : row[c];
      if (column == "error" && cell.size() > 80) cell = cell.substr(0, 77) + "...";
      const bool is_config =
          std::find(config_columns.begin(), config_columns.end(), column) != config_columns.end();
      md << " " << MarkdownCell(Shorten(cell, is_config ? 6 : 4)) << " |";
    }
    md << "\n";
  }
  return md.str();
}

bool IsTimingOrProvenanceColumn(const std::string& column) {
  static const std::set<std::string> columns = {
      "fit_seconds", "solver_seconds", "eval_seconds", "point_seconds", "query_microseconds",
      "code_version", "host", "cpu_model", "created", "point"};
  return columns.count(column) > 0;
}

std::vector<std::string> CompareTables(const Table& table, const Table& reference) {
  std::vector<std::string> differences;
  std::vector<std::pair<int, int>> shared;
  // A column the reference predates: a fit key behaved as its neutral value
  // when the reference was made (the value that does what the code did
  // before the key existed: its default, unless the default has changed
  // since), so the table must hold that value in every row; a metric has
  // nothing in the reference to compare with. An empty cell of a key column
  // is the same case for one row: a row whose code version predates the key,
  // merged with newer rows that have it.
  std::map<std::string, std::string> defaults = FitConfig().ToMap();
  defaults["trajectory_weight"] = "0";
  defaults["goal_weight"] = "0";
  defaults["latent_rate"] = "constant";
  defaults["dense_linear_algebra"] = "eigen";
  for (size_t i = 0; i < table.columns.size(); ++i) {
    const std::string& name = table.columns[i];
    if (IsTimingOrProvenanceColumn(name)) continue;
    const int j = reference.Column(name);
    if (j >= 0) {
      shared.push_back({static_cast<int>(i), j});
      continue;
    }
    const auto key = defaults.find(name);
    if (key == defaults.end()) continue;
    for (size_t r = 0; r < table.rows.size(); ++r) {
      if (table.rows[r][i] != key->second) {
        differences.push_back("row " + std::to_string(r + 1) + ", " + name + ": '" +
                              table.rows[r][i] + "', where the reference predates the key (default '" +
                              key->second + "')");
      }
    }
  }
  for (const auto& column : reference.columns) {
    if (!IsTimingOrProvenanceColumn(column) && table.Column(column) < 0) {
      differences.push_back("column '" + column + "' is only in the reference table");
    }
  }
  if (table.rows.size() != reference.rows.size()) {
    differences.push_back(std::to_string(table.rows.size()) + " rows against " +
                          std::to_string(reference.rows.size()));
  }
  const size_t rows = std::min(table.rows.size(), reference.rows.size());
  for (size_t r = 0; r < rows; ++r) {
    for (const auto& [i, j] : shared) {
      const std::string& value = table.rows[r][i];
      const std::string& expected = reference.rows[r][j];
      const auto key = expected.empty() ? defaults.find(table.columns[i]) : defaults.end();
      if (key != defaults.end()) {
        if (value != key->second) {
          differences.push_back("row " + std::to_string(r + 1) + ", " + table.columns[i] +
                                ": '" + value + "', where the reference's row predates the key " +
                                "(default '" + key->second + "')");
        }
      } else if (value != expected) {
        differences.push_back("row " + std::to_string(r + 1) + ", " + table.columns[i] + ": '" +
                              value + "' against '" + expected + "'");
      }
    }
  }
  return differences;
}

std::vector<json> ReadResults(const std::string& dir, std::ostream* warnings) {
  std::vector<json> results;
  for (auto& stored : ReadStoredResults(dir, warnings)) results.push_back(std::move(stored.document));
  return results;
}

void WriteTables(const std::string& dir, const Table& table, const std::string& title) {
  WriteFileAtomically((fs::path(dir) / "table.csv").string(), FormatCsv(table));
  WriteFileAtomically((fs::path(dir) / "table.md").string(), FormatMarkdown(table, title));
}

// ---------------------------------------------------------------- sweeps

std::string FormatProgress(int done, int total, int failed, int ran, int remaining,
                           double elapsed_seconds) {
  std::string line = std::to_string(done) + "/" + std::to_string(total) + " done";
  if (failed > 0) line += ", " + std::to_string(failed) + " failed";
  line += ", elapsed " + FormatClock(elapsed_seconds) + ", ETA ";
  if (remaining == 0) return line + FormatClock(0.0);
  if (ran == 0) return line + "?";
  return line + FormatClock(elapsed_seconds / ran * remaining);
}

SweepReport RunSweep(const Study& study, const std::string& study_text,
                     const SweepOptions& options, std::ostream* log) {
  if (options.jobs < 1) throw InputError("--jobs must be >= 1");
  if (options.out_dir.empty()) throw InputError("--out: the output folder is empty");
  ValidateTableOptions(options.table);
  const auto start = Clock::now();
  const std::vector<StudyPoint> points = study.Expand();
  std::error_code error;
  fs::create_directories(fs::path(options.out_dir) / "points", error);
  if (error) {
    throw InputError(options.out_dir + ": cannot create the output folder (" + error.message() + ")");
  }
  WriteFileAtomically((fs::path(options.out_dir) / "config.toml").string(), study_text);

  SweepReport report;
  report.total = static_cast<int>(points.size());
  std::vector<const StudyPoint*> pending;
  for (const auto& point : points) {
    if (!options.shard.Contains(point.index)) continue;
    ++report.in_shard;
    const auto existing = ReadPointResult(PointPath(options.out_dir, point.key), point.key);
    // A failed point is kept (the same config and code fail the same way)
    // unless asked to retry.
    if (existing && !(options.retry_failed && existing->value("status", "") == "failed")) {
      ++report.skipped;
    } else {
      pending.push_back(&point);
    }
  }
  if (log && !options.progress) {
    *log << "sweep " << study.name << ": " << report.total << " points, " << report.in_shard
         << " in shard " << options.shard.index << "/" << options.shard.count << ", "
         << report.skipped << " already done, " << pending.size() << " to run with "
         << options.jobs << " job(s)\n";
  }

  std::mutex mutex;
  std::condition_variable finished;
  std::atomic<size_t> next{0};
  std::exception_ptr fatal;
  bool all_done = pending.empty();
  auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  auto progress_line = [&] {
    return FormatProgress(report.skipped + report.ran, report.in_shard, report.failed, report.ran,
                          static_cast<int>(pending.size()) - report.ran, elapsed());
  };
  auto draw = [&] {  // caller holds mutex
    std::cerr << "\r" << progress_line() << "\x1b[K" << std::flush;
  };
  auto worker = [&] {
    while (true) {
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (fatal) return;
      }
      const size_t i = next.fetch_add(1);
      if (i >= pending.size()) return;
      const StudyPoint& point = *pending[i];
      try {
        const json result = RunPoint(point, study.name, options.out_dir,
                                     study.save_models ? ModelPath(point.key) : "");
        WriteFileAtomically(PointPath(options.out_dir, point.key), result.dump(1) + "\n");
        std::lock_guard<std::mutex> lock(mutex);
        ++report.ran;
        const bool failed = result.value("status", "") == "failed";
        report.failed += failed;
        if (options.progress) {
          draw();
        } else if (log) {
          *log << "[" << progress_line() << "] point " << point.index << " (" << PointLabel(study, point)
               << "): " << (failed ? "failed: " + result.value("error", "") : "ok")
               << ", rmse " << Shorten(CellText(At(result, "/evaluation/mean/rmse")), 4)
               << ", verdict " << VerdictName(result) << ", "
               << Shorten(CellText(At(result, "/times/point_seconds")), 3) << " s\n";
        }
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!fatal) fatal = std::current_exception();
        return;
      }
    }
  };
  std::thread ticker;
  if (options.progress) {
    ticker = std::thread([&] {
      std::unique_lock<std::mutex> lock(mutex);
      draw();
      while (!finished.wait_for(lock, std::chrono::seconds(1), [&] { return all_done; })) draw();
      draw();
      std::cerr << "\n";
    });
  }
  {
    std::vector<std::thread> workers;
    const int jobs = std::min<int>(options.jobs, std::max<size_t>(1, pending.size()));
    for (int j = 0; j < jobs; ++j) workers.emplace_back(worker);
    for (auto& thread : workers) thread.join();
  }
  {
    std::lock_guard<std::mutex> lock(mutex);
    all_done = true;
  }
  finished.notify_all();
  if (ticker.joinable()) ticker.join();
  if (fatal) std::rethrow_exception(fatal);

  // The table covers every point of the study found in the folder, so
  // shards sharing one folder see each other's results.
  std::vector<json> results;
  for (const auto& point : points) {
    auto result = ReadPointResult(PointPath(options.out_dir, point.key), point.key);
    if (!result) continue;
    (*result)["index"] = point.index;  // the current expansion's, should the file predate it
    (*result)["study"] = study.name;
    results.push_back(std::move(*result));
  }
  report.table = FilterAndSortTable(BuildTable(results), options.table);
  WriteTables(options.out_dir, report.table, study.name);
  report.seconds = elapsed();
  return report;
}

MergeReport MergeSweeps(const std::vector<std::string>& dirs, const std::string& out_dir,
                        const TableOptions& options, std::ostream* warnings) {
  if (dirs.empty()) throw InputError("merge: no folders given");
  ValidateTableOptions(options);
  // Every input is checked before the output folder is made.
  for (const auto& dir : dirs) {
    std::error_code error;
    if (!fs::is_directory(fs::path(dir) / "points", error)) {
      throw InputError(dir + ": not a sweep folder (no points/ in it)");
    }
  }
  MergeReport report;
  std::error_code error;
  fs::create_directories(fs::path(out_dir) / "points", error);
  if (error) throw InputError(out_dir + ": cannot create the output folder (" + error.message() + ")");
  std::map<std::string, StoredResult> by_key;
  for (const auto& dir : dirs) {
    for (auto& stored : ReadStoredResults(dir, warnings)) {
      const std::string key = stored.document.value("key", "");
      if (by_key.count(key) > 0) {
        ++report.duplicates;
        continue;
      }
      by_key.emplace(key, std::move(stored));
    }
  }
  std::vector<json> results;
  for (auto& [key, stored] : by_key) {
    const std::string target = PointPath(out_dir, key);
    if (!ReadPointResult(target, key)) {
      // The model first, so that a copied point has its model whenever the
      // source had it (committed results keep their points but not their
      // models, which a rerun makes).
      // Where the model is read and written follows from the key (a
      // checked file name), never from the point file's model_file.
      const bool has_model = stored.document.value("model_file", "") != "";
      const fs::path source = fs::path(stored.path).parent_path().parent_path() / ModelPath(key);
      const fs::path destination = fs::path(out_dir) / ModelPath(key);
      if (has_model) {
        std::string model;
        try {
          model = ReadInputFile(source.string(), kMaxJsonFileBytes, "model file");
        } catch (const InputError& error) {
          if (warnings) *warnings << "no model for " << stored.path << ": " << error.what() << "\n";
        }
        if (!model.empty()) {
          fs::create_directories(destination.parent_path());
          WriteFileAtomically(destination.string(), model);
        }
      }
      WriteFileAtomically(target, stored.text);
      ++report.copied;
    }
    results.push_back(std::move(stored.document));
  }
  report.points = static_cast<int>(results.size());
  report.table = FilterAndSortTable(BuildTable(results), options);
  WriteTables(out_dir, report.table, TableTitle(results));
  return report;
}

}  // namespace diffeoflow
