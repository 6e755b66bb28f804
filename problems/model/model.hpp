#pragma once
// A fitted model, self-contained: the field (features and weights), the flow
// settings, the latent dynamics A, the goal, the normalisation and the
// provenance of the fit. Its JSON form is the model file:
//
//   {
//     "format": "diffeoflow-model", "version": 1, "dim": d,
//     "shape": "Angle",
//     "field":  {"type": "rff", "l", "seed", "convention", "alpha": m x d rows,
//                "beta": m, "weights": P}
//             | {"type": "igk", "l", "centres": m x d rows, "weights": P}
//             | {"type": "mlp", "layers": [...], "seed", "weights": P},
//     "flow":   {"integrator": "euler" | "rk4" | "cvodes", "steps", "horizon",
//                "rtol", "atol"},
//     "latent": {"learnable": bool, "eps", "L": d x d rows},
//     "goal": d, "normalisation": {"min": d, "max": d},
//     "provenance": {...}   (free-form: config, seed, code version, data hash,
//                            fit summary; written by the fit command)
//   }
//
// Doubles are written with 17 significant digits, so a loaded model holds
// bit-identical parameters and evaluates the same f(x) bit for bit.
#include <Eigen/Core>
#include <array>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

// Files of models with the latent rate are version 2 (latent.rate: c, rho);
// every other model is written as version 1, which readers before the rate
// also read.
constexpr int kModelFormatVersion = 2;
constexpr int kModelFormatVersionWithoutRate = 1;

// The fields a model can hold (their VectorField::Name()).
enum class FieldType { kRff, kIgk, kMlp };
template <>
struct EnumNames<FieldType> {
  static constexpr std::string_view kWhat = "field";
  static constexpr std::array<std::pair<FieldType, std::string_view>, 3> kValues = {
      {{FieldType::kRff, "rff"}, {FieldType::kIgk, "igk"}, {FieldType::kMlp, "mlp"}}};
};

enum class Integrator { kEuler, kRk4, kCvodes };
template <>
struct EnumNames<Integrator> {
  static constexpr std::string_view kWhat = "integrator";
  static constexpr std::array<std::pair<Integrator, std::string_view>, 3> kValues = {
      {{Integrator::kEuler, "euler"}, {Integrator::kRk4, "rk4"}, {Integrator::kCvodes, "cvodes"}}};
};

// The fixed-step scheme of euler and rk4; empty for cvodes.
std::optional<RkScheme> FixedStepScheme(Integrator integrator);

struct FlowSettings {
  Integrator integrator = Integrator::kRk4;
  int steps = 4;                   // euler, rk4
  double horizon = 2.0;
  double rtol = 1e-6;              // cvodes
  double atol = 1e-9;              // cvodes
};

// The flow the settings describe, threading over points with num_threads.
// Throws InputError for bad values.
std::unique_ptr<Flow> MakeFlow(const FlowSettings& settings, int num_threads);

nlohmann::json FieldToJson(const VectorField& field);
// Throws InputError naming the key ("field.alpha", ...) and the problem.
std::unique_ptr<VectorField> FieldFromJson(const nlohmann::json& json);

struct Model {
  std::string shape;
  std::unique_ptr<VectorField> field;
  FlowSettings flow;
  LatentDynamics latent{2};
  Eigen::VectorXd goal;
  Normalisation normalisation;
  nlohmann::json provenance = nlohmann::json::object();

  nlohmann::json ToJson() const;
  // source names the file in error messages.
  static Model FromJson(const nlohmann::json& json, const std::string& source);
  // Reads and parses a model file; InputError names the file and the key.
  static Model Load(const std::string& path);
};

}  // namespace diffeoflow
