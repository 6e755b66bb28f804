#pragma once
// The figures and the headline table of a finished sweep (`diffeoflow
// figures DIR`), from its result files DIR/points/<key>.json and, for the
// reproductions, its saved models DIR/models/<key>.json (sweep.hpp).
//
// Only points with status "ok" are used. Each is placed in a cell
// (shape, method), where
//   method = MethodLabel(config, method_keys)
//          = the values of method_keys joined by spaces, the keys in
//            kBareMethodKeys as bare values ("rff", "lm"), the others as
//            key=value with reals to 6 significant digits
//            ("rff lm barrier_weight=10000");
//   method_keys default (none given) = DefaultMethodKeys(ok points): every
//            config key whose value differs between the points, except
//            shape, seed and data (a location); the bare keys first, then
//            the others alphabetically; if nothing differs, field and solver.
// Shapes (rows) and methods (columns) are ordered by their first point
// index, i.e. the study's expansion order.
//
// Points in the same cell (different seeds, or keys left out of the method
// label) are averaged: a cell's metric is the mean over its points of that
// metric (cells with no finite value are NaN, drawn as no bar). The
// summary's per-method numbers are means over the shapes present of those
// cell means, so every shape weighs the same whatever its number of seeds;
// its verdict counts are over points. The reproductions and the cost trace
// of a cell are those of its first point (lowest index): rollouts and
// solver logs of different seeds are not averaged.
//
// Files, in options.out_dir (default DIR/figures), with the extension of
// options.format (summary.md always Markdown), every one written atomically:
//   rmse.EXT          WriteRmseBarChart of the cells' mean RMSE (column rmse)
//   fit_time.EXT      WriteRelativeTimeBarChart of the cells' fit_seconds
//   trajectories.EXT  WriteShapeGridFigure: per cell, the shape's
//                     demonstrations (LoadShape(shape, data_dir)) and the
//                     reproductions = EvaluateModel(model, demos).rollouts of
//                     the saved model; a cell without a usable model keeps an
//                     empty panel (drawn grey with "no result") and is listed
//                     in report.missing_models. Rows: the first
//                     max_grid_shapes shapes (0 = all). Not written when no
//                     point of those rows has a model (report.notes says so).
//   cost_vs_time.EXT  WriteCostVersusTimeFigure: a panel per shape (or only
//                     curve_shapes), a trace per method from fit_summary.log
//                     (cost against elapsed_seconds; for LM the running
//                     minimum, i.e. the accepted cost). An LM fit warm-started
//                     by ridge (warm_start_summary present) is offset by the
//                     warm start's wall_time_seconds, so its time axis is the
//                     whole solver time, and its first entry (the warm
//                     start's result, costed by the LM objective) is drawn as
//                     a hollow circle. The warm start's own log is not drawn:
//                     it minimises a different objective (the latent loss).
//   summary.md        per method: shapes, points, mean RMSE, mean
//                     dtw_per_length, mean fit_seconds (4 significant
//                     digits), and the count of each verdict (certified,
//                     checked, violated, none); then the shapes, the method
//                     keys, the points left out and the missing models.
//
// Errors (InputError): DIR missing or without a points/ folder ("not a sweep
// folder"), no ok point, an unknown method key (naming it), a curve shape not
// in the sweep, an unknown format, a shape whose demonstrations cannot be
// loaded while drawing its reproductions.
#include <array>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "experiments/figures.hpp"

namespace diffeoflow {

// Config keys whose values are shown without "key=" in method labels.
inline const std::array<const char*, 4> kBareMethodKeys = {"field", "solver", "integrator", "loss"};

struct StudyFigureOptions {
  std::string out_dir;                    // empty: DIR/figures
  std::vector<std::string> method_keys;   // empty: DefaultMethodKeys
  std::string data_dir;                   // empty: LoadShape's lookup (DIFFEOFLOW_DATA, data/lasa)
  FigureFormat format = FigureFormat::kPng;
  std::vector<std::string> curve_shapes;  // empty: every shape
  int max_grid_shapes = 0;                // rows of trajectories; 0: all
  int threads = 1;                        // EvaluateModel's threads
};

struct StudyMethodSummary {
  std::string method;
  int shapes = 0;  // shapes with at least one ok point of this method
  int points = 0;  // ok points
  double mean_rmse = 0.0;
  double mean_dtw_per_length = 0.0;
  double mean_fit_seconds = 0.0;
  std::map<std::string, int> verdicts;  // certified, checked, violated, none
};

struct StudyFigureReport {
  std::string out_dir;
  std::vector<std::string> method_keys;
  std::vector<std::string> shapes;   // rows, in study order
  std::vector<std::string> methods;  // columns, in study order
  int ok_points = 0;
  int left_out_points = 0;           // status "failed"
  std::vector<StudyMethodSummary> summary;  // per method, in column order
  std::vector<std::string> files;    // written, full paths
  // "shape / method: why" for each grid cell drawn without reproductions.
  std::vector<std::string> missing_models;
  std::vector<std::string> notes;    // figures skipped and why
};

// The keys that vary between the points' configs (see above).
std::vector<std::string> DefaultMethodKeys(const std::vector<nlohmann::json>& results);

// The label of a point's config (the result's "config" object); throws
// InputError naming a key the config does not have.
std::string MethodLabel(const nlohmann::json& config, const std::vector<std::string>& keys);

StudyFigureReport WriteStudyFigures(const std::string& sweep_dir, const StudyFigureOptions& options);

}  // namespace diffeoflow
