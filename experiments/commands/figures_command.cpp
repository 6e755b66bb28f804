// diffeoflow figures: the figures and headline table of a finished sweep,
// read and drawn by the Python package (python/diffeoflow/plot.py, whose
// header says what each file holds; python_plot.hpp runs it).
#include <memory>
#include <string>
#include <vector>

#include "experiments/commands/commands.hpp"
#include "experiments/output/python_plot.hpp"
#include "integrators/base/errors.hpp"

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

std::string Joined(const std::vector<std::string>& items) {
  std::string text;
  for (const std::string& item : items) text += (text.empty() ? "" : ",") + item;
  return text;
}

void RunFiguresCommand(const FiguresCommandState& state) {
  if (state.format != "png" && state.format != "svg") {
    throw InputError("--format '" + state.format + "': expected png or svg");
  }
  RequirePlotting("figures");
  std::vector<std::string> args = {"study", state.sweep_dir, "--format", state.format,
                                   "--max-grid-shapes", std::to_string(state.max_grid_shapes),
                                   "--threads", std::to_string(state.threads)};
  if (!state.out_dir.empty()) args.insert(args.end(), {"--out-dir", state.out_dir});
  if (!state.method_keys.empty()) args.insert(args.end(), {"--methods", Joined(state.method_keys)});
  if (!state.data_dir.empty()) args.insert(args.end(), {"--data", state.data_dir});
  if (!state.curve_shapes.empty()) args.insert(args.end(), {"--curve-shapes", Joined(state.curve_shapes)});
  RunPlotModule(args);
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
