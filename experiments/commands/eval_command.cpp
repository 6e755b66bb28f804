// diffeoflow eval: the metrics of docs/design.md §6.4 for one model file, its
// stability certificate (certificate.hpp) and, on request, its figure,
// drawn by the Python package (python_plot.hpp) from the rollouts it writes.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "experiments/output/atomic_file.hpp"
#include "experiments/analysis/certificate.hpp"
#include "experiments/commands/commands.hpp"
#include "experiments/commands/data_command.hpp"
#include "experiments/analysis/evaluation.hpp"
#include "experiments/fitting/fit_config.hpp"
#include "experiments/fitting/provenance.hpp"
#include "experiments/output/python_plot.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/demonstration_file.hpp"
#include "problems/size_limits.hpp"
#include "problems/data/shape_catalog.hpp"

namespace diffeoflow {
namespace {

// The rollouts handed to the figure: a file of this process's own, removed
// whatever happens.
class TemporaryFile {
 public:
  TemporaryFile() {
    std::string pattern = (std::filesystem::temp_directory_path() / "diffeoflow-rollouts-XXXXXX").string();
    const int fd = ::mkstemp(pattern.data());
    if (fd < 0) throw InputError(pattern + ": cannot create a temporary file for the figure's rollouts");
    ::close(fd);
    path_ = pattern;
  }
  ~TemporaryFile() { std::filesystem::remove(path_, ignored_); }
  TemporaryFile(const TemporaryFile&) = delete;
  TemporaryFile& operator=(const TemporaryFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::error_code ignored_;
};

struct EvalCommandState {
  std::string model_path;
  std::string data_dir;
  std::string demos_path;
  std::string json_path;
  std::string rollouts_path;
  std::string plot_path;
  int threads = 2;
  CertificateOptions certificate_options;
  bool no_certify = false;
  bool allow_unstable = false;
};

// The data keys the model was fitted with (how its demonstrations were read
// and preprocessed), from its provenance: untrusted like the rest of the
// file, so each value goes through the key's parser; a key the provenance
// lacks (a model older than the key) keeps its default.
FitConfig FittedDataKeys(const Model& model, const std::string& model_path) {
  FitConfig config;
  const nlohmann::json* keys = model.provenance.contains("config") ? &model.provenance.at("config") : nullptr;
  for (const char* key : {"demos_smoothing_window", "demos_velocities", "demos_goal_tolerance", "lasa_downsample"}) {
    if (keys == nullptr || !keys->is_object() || !keys->contains(key)) continue;
    const nlohmann::json& value = keys->at(key);
    if (!value.is_string()) {
      throw InputError(model_path + ": provenance.config." + key + ": expected a string");
    }
    try {
      config.SetKey(key, value.get<std::string>());
    } catch (const InputError& error) {
      throw InputError(model_path + ": provenance.config: " + error.what());
    }
  }
  return config;
}

// The demonstration-file options of those keys, with the model's own goal
// and normalisation.
DemonstrationFileOptions FittedDemosOptions(const FitConfig& fitted, const Model& model) {
  DemonstrationFileOptions options = fitted.demos_options;
  options.fixed_normalisation = model.normalisation;
  options.goal = model.normalisation.ToDataset(model.goal);
  return options;
}

// The file the model was fitted to when it was your own (empty for a shape).
std::string FittedDemosFile(const Model& model) {
  if (!model.provenance.contains("config") || !model.provenance.at("config").is_object()) return "";
  const nlohmann::json& config = model.provenance.at("config");
  if (!config.contains("demos") || !config.at("demos").is_string()) return "";
  return config.at("demos").get<std::string>();
}

void RunEvalCommand(EvalCommandState state) {
  // A bad figure name or a missing matplotlib fails before minutes of work,
  // not after.
  if (!state.plot_path.empty()) {
    FigureFormatFromPath(state.plot_path);
    RequirePlotting("--plot");
  }
  state.certificate_options.threads = state.threads;
  std::string error;
  if (!state.no_certify && !state.certificate_options.IsValid(&error)) {
    throw InputError("eval: certificate options: " + error);
  }
  // Every output is checked before minutes of work, and they are written
  // together at the end or not at all.
  std::vector<std::pair<std::string, const char*>> outputs;
  for (const auto& [path, flag] : {std::pair<const std::string&, const char*>{state.json_path, "--json"},
                                   {state.rollouts_path, "--rollouts"},
                                   {state.plot_path, "--plot"}}) {
    if (path.empty()) continue;
    RequireWritableOutputPath(path);
    RequireDistinctFiles(path, state.model_path, "the model file");
    for (const auto& [other, other_flag] : outputs) {
      if (other == path) throw InputError(std::string(flag) + " and " + other_flag + " name the same file " + path);
      RequireDistinctFiles(path, other, std::string("the ") + other_flag + " output");
    }
    outputs.push_back({path, flag});
  }
  const Model model = Model::Load(state.model_path);
  if (!state.plot_path.empty() && model.goal.size() != 2) {
    throw InputError(state.plot_path + ": only two-dimensional models can be plotted (" + state.model_path +
                     " has d = " + std::to_string(model.goal.size()) + ")");
  }
  if (!state.demos_path.empty() && !state.data_dir.empty()) {
    throw InputError("eval: give --data (a LASA folder) or --demos (a demonstration file), not both");
  }
  const FitConfig fitted = FittedDataKeys(model, state.model_path);
  DemonstrationSet demos;
  if (!state.demos_path.empty()) {
    demos = LoadDemonstrationFile(state.demos_path, FittedDemosOptions(fitted, model));
    demos.goal = model.goal;  // the model's own, not its round trip through the units
  } else {
    const std::string fitted_file = FittedDemosFile(model);
    if (!fitted_file.empty()) {
      throw InputError(state.model_path + ": fitted to the demonstration file '" + fitted_file +
                       "'; pass --demos FILE (eval reads no path stored in a model file)");
    }
    demos = LoadShape(model.shape,
                      state.data_dir.empty() ? std::nullopt : std::optional<std::string>(state.data_dir),
                      fitted.lasa_options);
  }
  if (model.provenance.contains("data_sha256") &&
      model.provenance["data_sha256"] != DataSha256(demos)) {
    std::cerr << "diffeoflow: warning: " << demos.source
              << " differs from the file the model was fitted on (SHA-256 mismatch)\n";
  }
  for (const auto& [path, flag] : outputs) RequireDistinctFiles(path, demos.source, "the data file");
  const EvaluationReport report = EvaluateModel(model, demos, state.threads);
  std::optional<Certificate> certificate;
  if (!state.no_certify) certificate = CertifyModel(model, state.certificate_options);

  std::cout << "model " << state.model_path << " on " << demos.shape << " (" << demos.demos.size()
            << " demos, " << demos.NumPoints() << " points)\n"
            << FormatMetricsTable(report);
  if (certificate) {
    std::cout << "certificate:\n" << FormatCertificateReport(*certificate);
  } else {
    std::cout << "certificate: not computed (--no-certify)\n";
  }

  OutputTransaction outputs_together;
  if (!state.json_path.empty()) {
    nlohmann::json out = ToJson(report);
    out["model"] = state.model_path;
    out["shape"] = demos.shape;
    out["data_source"] = demos.source;
    if (certificate) {
      out["certificate"] = ToJson(*certificate);
      out["certificate"]["options"] = ToJson(state.certificate_options);
    } else {
      out["certificate"] = nullptr;
    }
    RecordRun(&out);
    WriteFileAtomically(state.json_path, out.dump(1) + "\n");
  }
  if (!state.rollouts_path.empty()) {
    WriteFileAtomically(state.rollouts_path, FormatRolloutsCsv(report, demos));
  }
  if (!state.plot_path.empty()) {
    // Last: the module writes the figure itself (atomically), so it runs
    // once everything else is staged; when it fails nothing is committed.
    // The demonstrations go with the rollouts, so the figure shows exactly
    // the data evaluated, whether a LASA shape or your own file.
    const TemporaryFile rollouts;
    const TemporaryFile demonstrations;
    std::ofstream(rollouts.path()) << FormatRolloutsCsv(report, demos);
    std::ofstream(demonstrations.path()) << FormatDemonstrationsCsv(demos);
    RunPlotModule({"model", state.model_path, "--rollouts", rollouts.path(), "--demos", demonstrations.path(),
                   "--out", state.plot_path, "--note",
                   certificate ? "certificate: " + certificate->VerdictLine() : "certificate: not computed"});
  }
  outputs_together.Commit();
  if (!state.plot_path.empty()) std::cout << "figure written to " << state.plot_path << "\n";
  // Last, so the files above are complete and record the verdict either way.
  if (certificate && certificate->verdict == Verdict::kViolated && !state.allow_unstable) {
    throw NumericalError(certificate->VerdictLine());
  }
}

}  // namespace

void AddEvalCommand(CLI::App& app) {
  auto state = std::make_shared<EvalCommandState>();
  CLI::App* command = app.add_subcommand(
      "eval",
      "Roll a model out from each demo's first point, print the metrics and the stability "
      "certificate (as `diffeoflow certify`), and optionally write JSON, CSV and a figure. All "
      "requested files are written first; then, when the certificate is violated, eval exits "
      "non-zero unless --allow-unstable is given.");
  command->add_option("model", state->model_path, "model file written by fit")
      ->required()
      ->check(CLI::ExistingFile);
  command->add_option("--data", state->data_dir, "folder with the LASA .mat files");
  command->add_option("--demos", state->demos_path,
                      "a demonstration file (CSV or .npz, as fit --demos) to evaluate on, in the "
                      "model's normalisation; needed for a model fitted to your own file");
  command->add_option("--json", state->json_path,
                      "write per-demo and mean metrics and the certificate (key \"certificate\", "
                      "with its options) as JSON");
  command->add_option("--rollouts", state->rollouts_path,
                      "write the rollouts as CSV (demo,index,t,x1,x2)");
  command->add_option("--plot", state->plot_path,
                      "write a figure (.svg or .png; d = 2 only): demonstrations, reproductions, "
                      "streamlines of f and contours of |d(x) - z*| (drawn by the diffeoflow Python package with "
                      "matplotlib; interpreter: $DIFFEOFLOW_PYTHON or the one it was built for)");
  command->add_option("--certify-resolution", state->certificate_options.resolution,
                      "certificate grid points per coordinate")
      ->check(CLI::Range(2, kMaxGridPointsPerDim))
      ->capture_default_str();
  command->add_flag("--no-certify", state->no_certify, "skip the certificate");
  command->add_flag("--allow-unstable", state->allow_unstable,
                    "exit 0 even when the certificate is violated");
  command->add_option("--threads", state->threads, "threads for the flow and the certificate")
      ->check(CLI::Range(1, kMaxThreads))
      ->capture_default_str();
  command->callback([state] { RunEvalCommand(*state); });
}

}  // namespace diffeoflow
