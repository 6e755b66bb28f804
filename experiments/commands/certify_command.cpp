// diffeoflow certify: the stability certificate of one model file
// (experiments/analysis/certificate.hpp).
#include <iostream>
#include <memory>

#include "experiments/output/atomic_file.hpp"
#include "experiments/analysis/certificate.hpp"
#include "experiments/commands/commands.hpp"
#include "experiments/fitting/provenance.hpp"
#include "integrators/base/errors.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {
namespace {

struct CertifyCommandState {
  std::string model_path;
  std::string json_path;
  CertificateOptions options;
  std::string rollout = ToString(CertificateOptions().rollout);
  bool allow_unstable = false;
};

void RunCertifyCommand(const CertifyCommandState& state) {
  if (!state.json_path.empty()) {
    RequireWritableOutputPath(state.json_path);
    RequireDistinctFiles(state.json_path, state.model_path, "the model file");
  }
  const Model model = Model::Load(state.model_path);
  CertificateOptions options = state.options;
  options.rollout = FromString<RolloutMethod>(state.rollout);
  const Certificate certificate = CertifyModel(model, options);
  std::cout << FormatCertificateReport(certificate) << "model " << state.model_path << "\n";
  if (!state.json_path.empty()) {
    nlohmann::json out = ToJson(certificate);
    out["model"] = state.model_path;
    out["options"] = ToJson(options);
    RecordRun(&out);
    WriteFileAtomically(state.json_path, out.dump(1) + "\n");
  }
  if (certificate.verdict == Verdict::kViolated && !state.allow_unstable) {
    throw NumericalError(certificate.VerdictLine());
  }
}

}  // namespace

void AddCertifyCommand(CLI::App& app) {
  auto state = std::make_shared<CertifyCommandState>();
  CLI::App* command = app.add_subcommand(
      "certify",
      "Check that a model's map is a diffeomorphism and its rollouts reach the goal: analytic "
      "Lipschitz bound plus a grid over the enlarged data box. Prints the verdict first; exits "
      "non-zero when violated");
  command->add_option("model", state->model_path, "model file written by fit")
      ->required()
      ->check(CLI::ExistingFile);
  command->add_option("--box-scale", state->options.box_scale,
                      "enlarge the data box [-0.5, 0.5]^d by this factor about its centre")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--resolution", state->options.resolution, "grid points per coordinate")
      ->check(CLI::Range(2, kMaxGridPointsPerDim))
      ->capture_default_str();
  command->add_option("--time-constants", state->options.time_constants,
                      "rollout time in time constants 1 / lambda_min(A) of the slowest latent mode")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--dt", state->options.dt,
                      "RK4 step of the rollouts (--rollout rk4, and auto on cvodes models)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--goal-tolerance", state->options.goal_tolerance,
                      "a rollout reaches when it ends this close to the goal")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--rollout", state->rollout,
                      "rollout method: continuation (exact trajectory by Newton continuation on "
                      "d(x) = z(t)), rk4 (RK4 on f with step --dt), or auto (continuation unless "
                      "the model integrates with cvodes)")
      ->check(CLI::IsMember(EnumValueNames<RolloutMethod>()))
      ->capture_default_str();
  command->add_option("--json", state->json_path, "write the certificate as JSON");
  command->add_option("--threads", state->options.threads, "threads over grid points")
      ->check(CLI::Range(1, kMaxThreads))
      ->capture_default_str();
  command->add_flag("--allow-unstable", state->allow_unstable,
                    "exit 0 even when the certificate is violated");
  command->callback([state] { RunCertifyCommand(*state); });
}

}  // namespace diffeoflow
