// diffeoflow figures: the figures and headline table of a finished sweep
// (experiments/study_figures.hpp).
#include <iostream>
#include <memory>

#include "experiments/commands.hpp"
#include "experiments/study_figures.hpp"
#include "integrators/errors.hpp"

namespace diffeoflow {
namespace {

struct FiguresCommandState {
  std::string sweep_dir;
  std::string out_dir;
  std::vector<std::string> method_keys;
  std::string data_dir;
  std::string format = "png";
  std::vector<std::string> curve_shapes;
  int max_grid_shapes = 0;
  int threads = 1;
};

void RunFiguresCommand(const FiguresCommandState& state) {
  StudyFigureOptions options;
  options.out_dir = state.out_dir;
  options.method_keys = state.method_keys;
  options.data_dir = state.data_dir;
  if (state.format == "png") {
    options.format = FigureFormat::kPng;
  } else if (state.format == "svg") {
    options.format = FigureFormat::kSvg;
  } else {
    throw InputError("--format '" + state.format + "': expected png or svg");
  }
  options.curve_shapes = state.curve_shapes;
  options.max_grid_shapes = state.max_grid_shapes;
  options.threads = state.threads;
  const StudyFigureReport report = WriteStudyFigures(state.sweep_dir, options);
  for (const std::string& note : report.notes) std::cerr << "note: " << note << "\n";
  for (const std::string& missing : report.missing_models) {
    std::cerr << "no reproductions: " << missing << "\n";
  }
  std::cout << "figures of " << state.sweep_dir << ": " << report.ok_points << " ok points ("
            << report.left_out_points << " failed left out), " << report.shapes.size() << " shapes x "
            << report.methods.size() << " methods by";
  for (const std::string& key : report.method_keys) std::cout << " " << key;
  std::cout << "\n";
  for (const std::string& file : report.files) std::cout << "wrote " << file << "\n";
}

}  // namespace

void AddFiguresCommand(CLI::App& app) {
  auto state = std::make_shared<FiguresCommandState>();
  CLI::App* command = app.add_subcommand(
      "figures",
      "Draw the figures of a finished sweep into --out-dir (default DIR/figures): rmse, fit_time "
      "(bar charts, shapes x methods), trajectories (demonstrations and reproductions of the saved "
      "models; needs save_models = true), cost_vs_time (solver cost against wall time), and "
      "summary.md (per method: mean RMSE, DTW per length, fit time, verdict counts). A method is "
      "the values of --methods keys; points of the same shape and method (seeds) are averaged.");
  command->add_option("dir", state->sweep_dir, "sweep result folder (diffeoflow sweep --out DIR)")
      ->required();
  command->add_option("--out-dir", state->out_dir, "output folder [default: DIR/figures]");
  command
      ->add_option("--methods", state->method_keys,
                   "config keys that make a method, comma separated, e.g. field,solver,barrier_weight "
                   "[default: the keys that vary between points, except shape and seed]")
      ->delimiter(',')
      ->allow_extra_args(false);
  command->add_option("--data", state->data_dir,
                      "LASA data folder for the demonstrations [default: DIFFEOFLOW_DATA, then data/lasa]");
  command->add_option("--format", state->format, "png or svg (SVG embeds the demonstrations as text)")
      ->capture_default_str();
  command
      ->add_option("--curve-shapes", state->curve_shapes,
                   "shapes of the cost-against-time figure, comma separated [default: all]")
      ->delimiter(',')
      ->allow_extra_args(false);
  command
      ->add_option("--max-grid-shapes", state->max_grid_shapes,
                   "rows of the trajectories figure: the first N shapes (0: all)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  command->add_option("--threads", state->threads, "threads of the rollouts")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  command->callback([state] { RunFiguresCommand(*state); });
}

}  // namespace diffeoflow
