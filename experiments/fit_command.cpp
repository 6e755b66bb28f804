// diffeoflow fit: one fit, written as a self-contained model file.
#include <iostream>
#include <map>
#include <memory>

#include "experiments/atomic_file.hpp"
#include "experiments/commands.hpp"
#include "experiments/fit_pipeline.hpp"
#include "integrators/errors.hpp"

namespace diffeoflow {
namespace {

struct FitCommandState {
  std::string config_path;
  std::string out_path;
  std::map<std::string, std::string> flags;  // key -> value, as given
  bool allow_unstable = false;
};

std::string FlagName(const std::string& key) {
  std::string flag = key;
  for (char& c : flag) c = c == '_' ? '-' : c;
  return "--" + flag;
}

void RunFitCommand(const FitCommandState& state, CLI::App& command) {
  FitConfig config;
  if (!state.config_path.empty()) ApplyTomlFile(state.config_path, &config);
  for (const auto& key : FitConfig::Keys()) {
    // Flags override the file; only flags actually given count.
    if (command.count(FlagName(key)) > 0) {
      try {
        config.SetKey(key, state.flags.at(key));
      } catch (const InputError& error) {
        throw InputError(FlagName(key) + ": " + error.what());
      }
    }
  }
  // The output is checked before the fit, not after minutes of work.
  RequireWritableOutputPath(state.out_path);
  if (!state.config_path.empty()) RequireDistinctFiles(state.out_path, state.config_path, "the config file");
  const FitOutcome outcome = RunFit(config);
  if (outcome.warm_start) std::cout << "warm start: " << outcome.warm_start->BriefReport() << "\n";
  std::cout << "fit: " << outcome.summary.BriefReport() << "\n";
  if (!outcome.summary.IsSolutionUsable()) {
    throw NumericalError("the solver failed (" + outcome.summary.message + "); no model written");
  }
  if (!outcome.steps_rule_message.empty()) std::cout << "steps rule: " << outcome.steps_rule_message << "\n";
  if (outcome.certificate) {
    std::cout << FormatCertificateReport(*outcome.certificate);
    if (outcome.certificate->verdict == "violated" && !state.allow_unstable) {
      throw NumericalError(outcome.certificate->VerdictLine() +
                           "; no model written (--allow-unstable writes it anyway)");
    }
  }
  if (!outcome.holdout.is_null()) {
    const nlohmann::json& mean = outcome.holdout.at("mean");
    std::cout << "leave-one-out (each demo's rollout by the fit without it): mean RMSE "
              << mean.at("rmse").get<double>() << ", DTW per length "
              << mean.at("dtw_per_length").get<double>() << ", final distance "
              << mean.at("final_distance").get<double>() << "\n";
  }
  RequireDistinctFiles(state.out_path, outcome.demonstrations.source, "the data file");
  WriteFileAtomically(state.out_path, outcome.model.ToJson().dump(1) + "\n");
  const FitStageSeconds& stages = outcome.stage_seconds;
  std::cout << "model written to " << state.out_path << " (" << outcome.total_seconds
            << " s from data to model: warm start " << stages.warm_start << " s, solver "
            << stages.solver << " s [evaluation " << stages.solver_evaluation
            << " s, linear solves " << stages.solver_linear << " s], checks " << stages.checks
            << " s, certificate " << stages.certificate << " s)\n";
}

}  // namespace

void AddFitCommand(CLI::App& app) {
  auto state = std::make_shared<FitCommandState>();
  CLI::App* command = app.add_subcommand(
      "fit",
      "Fit a stable system to one shape and write the model file. Every key can be given as a "
      "flag or in --config FILE.toml (flags win). Defaults: RFF, RK4 K = 8, velocity loss, LM from "
      "the ridge warm start, off-data regularisation on the 3x box. The fit ends with the model's "
      "stability certificate (as `diffeoflow certify` prints it); a model whose certificate is "
      "violated is not written and the command exits non-zero, unless --allow-unstable.");
  command->add_option("--config", state->config_path, "TOML file with fit keys (key = value)")
      ->check(CLI::ExistingFile);
  command->add_option("--out", state->out_path, "model file to write (JSON)")->required();
  command->add_flag("--allow-unstable", state->allow_unstable,
                    "write the model even when its certificate is violated");
  const FitConfig defaults;
  const auto values = defaults.ToMap();
  const std::map<std::string, std::string> help = {
      {"shape", "LASA shape name, or synthetic (leave unset with demos)"},
      {"data", "folder with the LASA .mat files"},
      {"demos",
       "your own demonstrations, read instead of a shape: CSV (demo,t,x1..xd[,xdot1..xdotd]) or "
       "NumPy .npz (arrays demo, t, x[, xdot])"},
      {"demos_smoothing_window",
       "demos: Savitzky-Golay window (odd, order 3) on the positions; 0: no smoothing"},
      {"demos_velocities",
       "demos: auto (the file's xdot when present, else forward differences) | file | differences"},
      {"demos_goal",
       "demos: the goal in the file's units (d numbers, comma separated), or auto (the mean of "
       "the demos' last points)"},
      {"demos_goal_tolerance",
       "demos: largest distance of a demo's last point from the goal (normalised units)"},
      {"demos_normalisation",
       "demos: per_coordinate (each coordinate to [-0.5, 0.5]) | uniform (one scale for all)"},
      {"field", "rff | igk | mlp"},
      {"features", "number of features m (igk: rounded to a full grid; unset: 300 for rff, 900 for igk)"},
      {"width", "kernel width l"},
      {"rff_frequencies", "kernel-exp-minus-l (alpha ~ N(0, 2 l I)) | seed-document (N(0, l I))"},
      {"igk_margin", "IGK grid margin, fraction of the data box"},
      {"mlp_hidden", "MLP hidden layer sizes, comma separated"},
      {"integrator", "euler | rk4 | cvodes"},
      {"steps", "fixed steps K (euler, rk4)"},
      {"horizon", "flow time T"},
      {"rtol", "CVODES relative tolerance"},
      {"atol", "CVODES absolute tolerance"},
      {"loss", "velocity | latent | trajectory"},
      {"learn_a", "learn the latent matrix A = L L^T + eps I (true | false; unset: true with a trajectory term)"},
      {"trajectory_weight",
       "weight of the trajectory loss added to the velocity or latent loss (0: none; unset: 1 for "
       "rff + lm + velocity, else 0)"},
      {"goal_weight",
       "extra weight of each demo's last sample in the trajectory loss (its rollout's end)"},
      {"holdout",
       "none | leave_one_out (also fit without each demo in turn and score its rollout)"},
      {"tikhonov", "Tikhonov regularisation weight on |theta|^2 / 2 (igk: 1 unless set)"},
      {"collocation", "collocation point layout on the enlarged box: grid | random"},
      {"collocation_points", "collocation points per coordinate"},
      {"collocation_box_scale", "collocation box: the data box scaled by this about its centre"},
      {"smoothness_weight", "weight of |DV|^2 at the collocation points (relative to the data)"},
      {"value_weight", "weight of |V|^2 at the collocation points (relative to the data)"},
      {"barrier_weight", "weight of the det J barrier at the collocation points (lm, adam)"},
      {"det_floor", "the barrier keeps det J above this"},
      {"barrier_schedule",
       "on_demand (the barrier joins only when the unconstrained fit fails the check) | "
       "from_start"},
      {"barrier_rounds",
       "refinement rounds: while det J <= 0 on the check grid or a rollout fails, add the "
       "check points below det_floor and the failed rollouts' ends to the barrier and refit"},
      {"barrier_check_points", "refinement check grid points per coordinate (collocation box)"},
      {"steps_rule", "fixed (K = steps) | bound (smallest K the analytic step bound certifies)"},
      {"max_steps", "largest K the bound rule may choose"},
      {"certify", "certify the fitted model (true | false)"},
      {"certify_resolution", "certificate grid points per coordinate"},
      {"solver", "ridge | lm | adam"},
      {"warm_start", "ridge | none | a model file"},
      {"ridge_lambda", "ridge regularisation weight"},
      {"iterations", "LM iterations"},
      {"linear_solver", "LM linear solver: dense_qr | dense_normal_cholesky | sparse_normal_cholesky | cgnr"},
      {"initial_trust_region_radius",
       "LM's first trust-region radius (1 / mu_0); too large and the first steps are rejected"},
      {"dense_linear_algebra",
       "LM dense factorisations: auto (lapack with OpenBLAS, else eigen) | eigen (Ceres's own) | "
       "lapack (the system's LAPACK/BLAS)"},
      {"epochs", "Adam epochs"},
      {"learning_rate", "Adam learning rate"},
      {"batch_blocks", "Adam minibatch size in residual blocks (0: full batch)"},
      {"seed", "random seed (features, initialisation, shuffling)"},
      {"threads", "threads"},
  };
  for (const auto& key : FitConfig::Keys()) {
    command->add_option(FlagName(key), state->flags[key],
                        help.at(key) + " [default: " + values.at(key) + "]");
  }
  command->callback([state, command] { RunFitCommand(*state, *command); });
}

}  // namespace diffeoflow
