// diffeoflow fit: one fit, written as a self-contained model file.
#include <charconv>
#include <iostream>
#include <map>
#include <memory>
#include <system_error>

#include "experiments/output/atomic_file.hpp"
#include "experiments/commands/commands.hpp"
#include "experiments/fitting/fit_pipeline.hpp"
#include "integrators/base/errors.hpp"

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

// A number as people write it (1e-09, 0.01); other text as it is.
std::string ReadableValue(const std::string& text) {
  double value = 0.0;
  const char* end = text.data() + text.size();
  const auto [stop, error] = std::from_chars(text.data(), end, value);
  if (error != std::errc() || stop != end || text.find_first_of(".eE") == std::string::npos) return text;
  return FormatShortest(value);
}

std::string MarkdownCell(const std::string& text) {
  std::string cell;
  for (char c : text) {
    if (c == '|') cell += '\\';
    cell += c;
  }
  return cell;
}

// The README's key list: every key, its type, its default (empty for none)
// and its meaning, in the key table's order.
std::string FitKeyTable() {
  const auto defaults = FitConfig().ToMap();
  std::string table = "| key | type | default | meaning |\n|---|---|---|---|\n";
  for (const auto& key : FitConfig::Keys()) {
    const std::string value = ReadableValue(defaults.at(key));
    table.append("| `").append(key).append("` | ").append(MarkdownCell(FitConfig::KeyType(key))).append(" | ");
    if (!value.empty()) table.append("`").append(value).append("`");
    table.append(" | ").append(MarkdownCell(FitConfig::KeyHelp(key))).append(" |\n");
  }
  return table;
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
  if (!outcome.latent_rate_message.empty()) std::cout << "latent rate: " << outcome.latent_rate_message << "\n";
  if (outcome.certificate) {
    std::cout << FormatCertificateReport(*outcome.certificate);
    if (outcome.certificate->verdict == Verdict::kViolated && !state.allow_unstable) {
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
  command->add_flag_callback(
      "--list-keys",
      [] {
        std::cout << FitKeyTable();
        throw CLI::Success();
      },
      "print every key (type, default, meaning) as the README's Markdown table, and exit");
  const auto defaults = FitConfig().ToMap();
  for (const auto& key : FitConfig::Keys()) {
    const std::string value = ReadableValue(defaults.at(key));
    command->add_option(FlagName(key), state->flags[key],
                        value.empty() ? FitConfig::KeyHelp(key) : FitConfig::KeyHelp(key) + " [default: " + value + "]")
        ->type_name(FitConfig::KeyType(key));
  }
  command->callback([state, command] { RunFitCommand(*state, *command); });
}

}  // namespace diffeoflow
