#pragma once
// Studies: a set of shapes times a grid over fit keys times seeds, run point
// by point (`diffeoflow sweep`), one result file per point, merged into one
// table (`diffeoflow merge`).
//
// Study file (TOML, experiments/configs/*.toml):
//   name = "smoke"                    # optional; default: the file's stem
//   description = "..."               # optional
//   shapes = ["synthetic", "Angle"]   # optional; default [shape]
//   seeds = [1, 2, 3]                 # optional; default [seed]
//   save_models = true                # optional (default false): keep each
//                                     # point's fitted model, DIR/models/<key>.json
//   solver = "ridge"                  # any other top-level key: a fixed
//   ...                               # FitConfig key (as in `fit --config`)
//   [grid]                            # optional; each value an array
//   features = [100, 400]
//   width = [10.0, 60.0]
//   mlp_hidden = [[50, 50], [20]]     # a list-valued key: an array of arrays
// Unknown keys, bad values (checked by FitConfig::SetKey) and invalid
// combinations (FitConfig::Validate, per expanded point) are InputErrors
// naming the file and the key (or the point).
//
// Expansion order (the point index, 0-based, and the row order of tables):
//   for shape in shapes:            (outermost)
//     for each [grid] axis in file order, first axis slowest:
//       for seed in seeds:          (innermost)
// so there are |shapes| * prod |axis| * |seeds| points.
//
// Point key = SHA-256( canonical JSON of the point's FitConfig without the
//   `data` key (a location, not content) + "\n" + CodeVersion() ).
// Canonical JSON: FitConfig::ToJson() (sorted keys, every value as the text
// SetKey accepts, reals with 17 digits), dumped without whitespace.
//
// Storage: DIR/points/<key>.json, one per finished point, written atomically
// (atomic_file.hpp); DIR/config.toml, a copy of the study file;
// DIR/table.csv and DIR/table.md. A result file holds
//   format, key, study, index, status ("ok" | "failed"), error, config,
//   code_version, machine, created, times {fit_seconds, solver_seconds,
//   eval_seconds, point_seconds, query_microseconds}, fit_summary,
//   warm_start_summary, evaluation (evaluation.hpp ToJson: per demo, mean,
//   velocity RMSE, ...), verdict ("certified" | "checked" | "violated" |
//   "none" when the fit produced no certificate), certificate (or null).
// With save_models, DIR/models/<key>.json is the model file `fit --out`
// would write (also for a violated certificate), written atomically before
// the point's result, whose model_file names it (relative to DIR); the
// study figures (`diffeoflow figures`) draw reproductions from these.
// Temporary files (<name>.tmp-<pid>) left by a killed run are never read.
//
// Sharding: `--shard I/N` (0 <= I < N) runs the points with index % N == I.
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "experiments/fitting/fit_config.hpp"

namespace diffeoflow {

inline constexpr const char* kSweepPointFormat = "diffeoflow-sweep-point-1";
// Points per study (shapes x grid x seeds), checked before any is made.
inline constexpr int kMaxStudyPoints = 100000;

struct StudyPoint {
  int index = 0;
  FitConfig config;
  std::string key;  // PointKey(config, CodeVersion())
};

struct Study {
  std::string path;  // for error messages
  std::string name;
  std::string description;
  std::vector<std::string> shapes;
  std::vector<std::string> seeds;  // as text, checked by SetKey("seed")
  bool save_models = false;
  FitConfig fixed;                 // defaults plus the fixed keys
  // Axis key and its values as text, in file order.
  std::vector<std::pair<std::string, std::vector<std::string>>> grid;

  int NumPoints() const;
  // Every point in the order above; throws InputError naming the file and
  // the point when a combination fails FitConfig::Validate.
  std::vector<StudyPoint> Expand() const;
};

// Parses a study file; throws InputError naming the file and the key.
Study LoadStudy(const std::string& path);
// The same from text; source names the text in errors.
Study ParseStudy(const std::string& toml_text, const std::string& source);

nlohmann::json CanonicalPointConfig(const FitConfig& config);
std::string PointKey(const FitConfig& config, const std::string& code_version);

struct ShardSpec {
  int index = 0;
  int count = 1;
  bool Contains(int point_index) const { return point_index % count == index; }
  // "I/N" with 0 <= I < N; throws InputError otherwise.
  static ShardSpec Parse(const std::string& text);
};

// Fits, evaluates and describes one point as a result document. Never
// throws on a failing fit or evaluation: the result has status "failed" and
// the error message. A non-empty model_path (relative to out_dir) receives
// the fitted model, written atomically, when the solver's solution is usable.
nlohmann::json RunPoint(const StudyPoint& point, const std::string& study_name,
                        const std::string& out_dir = "", const std::string& model_path = "");

// The result at path if it is a complete result document for expected_key
// (parses, right format and key, has a status); empty otherwise.
std::optional<nlohmann::json> ReadPointResult(const std::string& path,
                                              const std::string& expected_key);

// Tables: one row per point; every cell is text (numbers %.17g, missing
// values empty).
struct Table {
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;

  int Column(const std::string& name) const;  // -1 if absent
};

struct TableOptions {
  std::vector<std::string> verdicts;  // keep rows with these verdicts; empty: all
  std::string sort_by;                // a column; empty: study, index order
  bool descending = false;
};

// Column order: index, point, status, the config keys (FitConfig::Keys()
// without data), the mean metrics, the certificate, the fit summary, the
// times, the provenance, error. Rows sorted by (study, index, key).
Table BuildTable(const std::vector<nlohmann::json>& results);
// The columns of BuildTable's tables, in order.
std::vector<std::string> TableColumns();
// Throws InputError for an unknown verdict or --sort-by column, so that a
// sweep rejects them before it runs.
void ValidateTableOptions(const TableOptions& options);
// Filters by verdict, then sorts stably by a column (numbers numerically,
// empty cells last, otherwise text order). Throws InputError on an unknown
// column or verdict.
Table FilterAndSortTable(const Table& table, const TableOptions& options);

// RFC 4180 CSV (cells with , " or newline quoted), one header line.
std::string FormatCsv(const Table& table);
Table ParseCsv(const std::string& text, const std::string& source);
// Markdown: the config keys that differ between rows (shape and seed
// always), then the main metrics, verdict, termination and point time,
// numbers to 4 significant digits; the keys that are the same in every row
// are listed above the table. The CSV has every column.
std::string FormatMarkdown(const Table& table, const std::string& title);

// Columns that are times or provenance, left out of CompareTables.
bool IsTimingOrProvenanceColumn(const std::string& column);
// Every cell that differs between table and reference (a committed one),
// over the columns both have, excluding times and provenance; rows are
// matched in order. Also reports a differing row count and a reference
// column the table lacks. A table column the reference lacks (it predates
// it) is a difference only for a fit key not at its default in some row.
// Empty when the numbers are identical.
std::vector<std::string> CompareTables(const Table& table, const Table& reference);

// Every valid result file in dir/points (invalid or temporary files are
// named on warnings, if given, and ignored).
std::vector<nlohmann::json> ReadResults(const std::string& dir, std::ostream* warnings);

// Writes dir/table.csv and dir/table.md atomically.
void WriteTables(const std::string& dir, const Table& table, const std::string& title);

struct SweepOptions {
  std::string out_dir;
  int jobs = 1;
  ShardSpec shard;
  bool retry_failed = false;  // rerun points whose result says "failed"
  bool progress = false;      // one updating line on stderr
  TableOptions table;
};

struct SweepReport {
  int total = 0;     // points in the study
  int in_shard = 0;  // points this run is responsible for
  int skipped = 0;   // already done (a valid result file)
  int ran = 0;       // run now
  int failed = 0;    // of those run now, status "failed"
  double seconds = 0.0;
  Table table;       // as written to out_dir/table.csv
};

// Runs the shard's points that have no valid result yet, `jobs` at a time,
// then writes the table of every point of the study found in out_dir (all
// shards that share it). log, if given, gets one line per finished point
// when progress is off.
SweepReport RunSweep(const Study& study, const std::string& study_text,
                     const SweepOptions& options, std::ostream* log);

// "12/40 done, 1 failed, elapsed 0:01:05, ETA 0:02:10" (ETA from the mean
// time of the points run so far; "ETA ?" before the first).
std::string FormatProgress(int done, int total, int failed, int ran, int remaining,
                           double elapsed_seconds);

struct MergeReport {
  int points = 0;      // distinct points
  int duplicates = 0;  // the same key found in more than one folder
  int copied = 0;      // result files copied into out_dir/points
  Table table;
};

// Joins the result files of dirs into out_dir (copied there, atomically, if
// out_dir is not one of them) and writes out_dir's tables.
MergeReport MergeSweeps(const std::vector<std::string>& dirs, const std::string& out_dir,
                        const TableOptions& options, std::ostream* warnings);

}  // namespace diffeoflow
