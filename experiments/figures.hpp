#pragma once
// Figures of one model and of a study, drawn with cairo to SVG or PNG.
//
// The format follows the file name: ".svg" (vector, sizes in points) or
// ".png" (raster, sizes in pixels, written by cairo_surface_write_to_png);
// any other name is an InputError naming the file, raised before anything is
// computed. Files are written atomically (atomic_file.hpp): the picture is
// drawn to memory, then written beside the target and renamed over it, so a
// failure leaves no partial file.
//
// Model figure (d = 2 only; other d are an InputError), in normalised
// coordinates over the plot box = the data box [-0.5, 0.5]^2 scaled by
// box_scale about its centre:
//   - contours of the latent potential
//       phi(x) = |d(x) - z*|,   z* = d(x*),
//     by marching squares on a contour_resolution^2 grid, contour_levels
//     levels spaced geometrically, c_k = phi_max 25^((k - n) / (n - 1)),
//     k = 1..n, phi_max = the 95th percentile of phi on the grid (so one far
//     corner does not squeeze the rest); phi decays exponentially along the
//     latent flow, so equal ratios are roughly equal flow times;
//   - streamlines of xdot = f(x) = -J(x)^-1 A (d(x) - z*), integrated with
//     the normalised field u = f / |f| by the midpoint rule in both
//     directions from seeds on a regular grid; a streamline stops at the
//     box edge, near the goal, where |f| vanishes, where f is undefined (J
//     singular: the map folds), or where it comes closer than the separation
//     to another streamline (an occupancy grid, as in Jobard and Lefer 1997,
//     "Creating evenly-spaced streamlines of arbitrary density");
//   - demonstrations (grey), reproductions = the report's rollouts (colour),
//     start points and the goal; frame, ticks, title, legend.
//
// Study figures take plain data, independent of how a study is run:
//   - ShapeGrid: panels[s][m] for shape s (row) and method m (column), each
//     with demonstrations and reproductions (2 x n matrices, normalised);
//   - MethodComparison: values(s, m) for shape s and method m (NaN = no
//     value), drawn as grouped bars; the time chart divides each shape's row
//     by its smallest value (time relative to the fastest method, >= 1, log
//     scale) and adds a "geometric mean" group;
//   - CostVersusTime: panels[s] for shape s, one trace per method of the
//     solver's cost C against wall time (both axes log10; a trace of one
//     entry is a marker). Each trace ends in a disc at its final cost; a
//     trace whose first entry is marked `warm_started` begins with a hollow
//     circle (the point the warm start handed over). Entries with a
//     non-finite or non-positive cost are left out; times <= 0 (a solver's
//     iteration 0) are drawn on the left edge of the time axis. Panels are
//     laid out `columns` to a row: the figure is
//       columns' * panel_width  x  70 + 22 (legend rows - 1) + rows * panel_height
//     (columns' = min(columns, panels), rows = ceil(panels / columns'); the
//     legend wraps into rows of the figure's width).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "experiments/evaluation.hpp"
#include "problems/demonstrations.hpp"
#include "problems/model.hpp"

namespace diffeoflow {

enum class FigureFormat { kSvg, kPng };

std::string ToString(FigureFormat format);
// From the file name's extension (case-insensitive); InputError otherwise.
FigureFormat FigureFormatFromPath(const std::string& path);

struct ModelFigureOptions {
  int width = 760;               // points (SVG) or pixels (PNG)
  int height = 800;
  double box_scale = 1.5;        // plot box = data box scaled about its centre
  int contour_resolution = 121;  // grid points per coordinate for phi (>= 3)
  int contour_levels = 8;
  int streamline_seeds = 16;     // seeds per coordinate
  double streamline_separation = 0.045;  // in units of the plot box width
  std::string note;              // an extra line under the title (e.g. the verdict)

  // False with a message naming the offending option otherwise.
  bool IsValid(std::string* error) const;
};

// report: EvaluateModel(model, demos, ...) (its rollouts are the
// reproductions). Throws InputError for a bad path or options, d != 2, or
// rollouts that do not match the demos.
void WriteModelFigure(const Model& model, const DemonstrationSet& demos,
                      const EvaluationReport& report, const std::string& path,
                      const ModelFigureOptions& options = {});

struct TrajectoryPanel {
  std::vector<Eigen::MatrixXd> demonstrations;  // 2 x n each, normalised
  std::vector<Eigen::MatrixXd> reproductions;   // 2 x n each
};

struct ShapeGrid {
  std::string title;
  std::vector<std::string> shapes;    // rows
  std::vector<std::string> methods;   // columns
  std::vector<std::vector<TrajectoryPanel>> panels;  // [shape][method]
  int panel_size = 150;               // points or pixels per panel side
};

// Throws InputError for a bad path or inconsistent sizes.
void WriteShapeGridFigure(const ShapeGrid& grid, const std::string& path);

struct MethodComparison {
  std::string title;
  std::string value_label;            // the y axis, e.g. "RMSE (normalised)"
  std::vector<std::string> shapes;    // groups along x
  std::vector<std::string> methods;   // bars within a group (legend)
  Eigen::MatrixXd values;             // shapes x methods; NaN = missing
  int width = 1000;
  int height = 460;  // with a one-row legend; each further row adds 22
};

// Grouped bars of values(s, m), linear y axis from 0. With 20 or more
// values, the axis ends at 1.5x their 95th percentile if bars rise above
// that; such bars are cut at the top and labelled with their value.
void WriteRmseBarChart(const MethodComparison& rmse, const std::string& path);
// values = fit seconds; bars of values(s, m) / min_m values(s, m) on a log
// axis, plus a last group with the geometric mean over shapes.
void WriteRelativeTimeBarChart(const MethodComparison& seconds, const std::string& path);

struct CostTrace {
  Eigen::VectorXd seconds;    // wall time of each log entry
  Eigen::VectorXd cost;       // C at that entry; the same length
  bool warm_started = false;  // the first entry is the warm start's result
};

struct CostVersusTime {
  std::string title;
  std::vector<std::string> shapes;    // panels
  std::vector<std::string> methods;   // traces within a panel (legend, colour)
  std::vector<std::vector<CostTrace>> traces;  // [shape][method]; empty = none
  int columns = 3;                    // panels per row
  int panel_width = 380;              // points or pixels
  int panel_height = 300;
};

// Throws InputError for a bad path, inconsistent sizes, or panels smaller
// than 160 x 140.
void WriteCostVersusTimeFigure(const CostVersusTime& figure, const std::string& path);

}  // namespace diffeoflow
