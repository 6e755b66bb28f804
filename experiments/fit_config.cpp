#include "experiments/fit_config.hpp"

#include <charconv>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <toml++/toml.h>

#include "integrators/errors.hpp"
#include "problems/checked_input.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {
namespace {

[[noreturn]] void BadValue(const std::string& key, const std::string& value,
                           const std::string& expected) {
  throw InputError("key '" + key + "': expected " + expected + ", got '" + value + "'");
}

int ParseInt(const std::string& key, const std::string& value, int min, int max) {
  return static_cast<int>(ParseCheckedInteger(value, min, max, "key '" + key + "'"));
}

double ParseReal(const std::string& key, const std::string& value, double min, bool strict,
                 double max = std::numeric_limits<double>::max()) {
  std::size_t used = 0;
  double parsed = 0.0;
  try {
    parsed = std::stod(value, &used);
  } catch (const std::exception&) {
    BadValue(key, value, "a number");
  }
  if (used != value.size() || !std::isfinite(parsed) || parsed < min || (strict && parsed == min) ||
      parsed > max) {
    std::ostringstream expected;
    expected << "a finite number " << (strict ? "> " : ">= ") << min;
    if (max < std::numeric_limits<double>::max()) expected << " and <= " << max;
    BadValue(key, value, expected.str());
  }
  return parsed;
}

std::string ParseChoice(const std::string& key, const std::string& value,
                        const std::vector<std::string>& choices) {
  for (const auto& choice : choices) {
    if (value == choice) return value;
  }
  std::string expected = "one of";
  for (const auto& choice : choices) expected += " " + choice;
  BadValue(key, value, expected);
}

bool ParseBool(const std::string& key, const std::string& value) {
  if (value == "true") return true;
  if (value == "false") return false;
  BadValue(key, value, "true or false");
}

std::vector<int> ParseLayerList(const std::string& key, const std::string& value) {
  std::vector<int> list;
  std::stringstream stream(value);
  std::string item;
  while (std::getline(stream, item, ',')) {
    if (list.size() == static_cast<size_t>(kMaxHiddenLayers)) {
      BadValue(key, value, "at most " + std::to_string(kMaxHiddenLayers) + " layer sizes");
    }
    list.push_back(ParseInt(key, item, 1, kMaxLayerWidth));
  }
  if (list.empty()) BadValue(key, value, "a comma-separated list of positive integers");
  return list;
}

std::string JoinIntegers(const std::vector<int>& values) {
  std::string text;
  for (size_t i = 0; i < values.size(); ++i) {
    if (i > 0) text += ',';
    text += std::to_string(values[i]);
  }
  return text;
}

std::string FormatReal(double value) {
  std::ostringstream stream;
  stream.precision(17);
  stream << value;
  return stream.str();
}

// "auto", or d comma-separated finite numbers (a TOML array arrives so).
std::optional<Eigen::VectorXd> ParseGoal(const std::string& key, const std::string& value) {
  if (value == "auto") return std::nullopt;
  std::vector<double> numbers;
  std::stringstream stream(value);
  std::string item;
  while (std::getline(stream, item, ',')) {
    if (numbers.size() == static_cast<size_t>(kMaxDim)) {
      BadValue(key, value, "auto or at most " + std::to_string(kMaxDim) + " numbers");
    }
    numbers.push_back(ParseReal(key, item, -std::numeric_limits<double>::max(), false));
  }
  if (numbers.empty()) BadValue(key, value, "auto or a comma-separated list of numbers (file units)");
  return Eigen::Map<const Eigen::VectorXd>(numbers.data(), static_cast<Eigen::Index>(numbers.size()));
}

std::string FormatGoal(const std::optional<Eigen::VectorXd>& goal) {
  if (!goal) return "auto";
  std::string text;
  for (Eigen::Index i = 0; i < goal->size(); ++i) {
    if (i > 0) text += ",";
    text += FormatReal((*goal)[i]);
  }
  return text;
}

struct KeyHandler {
  std::function<void(FitConfig&, const std::string&, const std::string&)> set;
  std::function<std::string(const FitConfig&)> get;
};

const std::map<std::string, KeyHandler>& Handlers() {
  using C = FitConfig;
  using S = const std::string&;
  static const std::map<std::string, KeyHandler> handlers = {
      // With demos the data is the file: the shape reads as empty (a sweep
      // table's shape column is then blank, the demos column names the file).
      {"shape", {[](C& c, S, S v) { c.shape = v; },
                 [](const C& c) { return c.demos.empty() ? c.shape : std::string(); }}},
      {"data", {[](C& c, S, S v) { c.data_dir = v; }, [](const C& c) { return c.data_dir; }}},
      {"demos", {[](C& c, S, S v) { c.demos = v; }, [](const C& c) { return c.demos; }}},
      {"demos_smoothing_window",
       {[](C& c, S k, S v) {
          c.demos_options.smoothing_window = ParseInt(k, v, 0, static_cast<int>(kMaxDemonstrationSamples));
          c.demos_options.Validate();
        },
        [](const C& c) { return std::to_string(c.demos_options.smoothing_window); }}},
      {"demos_velocities",
       {[](C& c, S k, S v) { c.demos_options.velocities = ParseChoice(k, v, {"auto", "file", "differences"}); },
        [](const C& c) { return c.demos_options.velocities; }}},
      {"demos_goal", {[](C& c, S k, S v) { c.demos_options.goal = ParseGoal(k, v); },
                      [](const C& c) { return FormatGoal(c.demos_options.goal); }}},
      {"demos_goal_tolerance",
       {[](C& c, S k, S v) { c.demos_options.goal_tolerance = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.demos_options.goal_tolerance); }}},
      {"demos_normalisation",
       {[](C& c, S k, S v) {
          c.demos_options.normalisation = ParseChoice(k, v, {"per_coordinate", "uniform"});
        },
        [](const C& c) { return c.demos_options.normalisation; }}},
      {"field", {[](C& c, S k, S v) { c.field = ParseChoice(k, v, {"rff", "igk", "mlp"}); },
                 [](const C& c) { return c.field; }}},
      {"features", {[](C& c, S k, S v) { c.features = ParseInt(k, v, 1, kMaxFeatures); },
                    [](const C& c) { return std::to_string(c.Features()); }}},
      {"width", {[](C& c, S k, S v) { c.width = ParseReal(k, v, 0.0, true); },
                 [](const C& c) { return FormatReal(c.width); }}},
      {"rff_frequencies",
       {[](C& c, S k, S v) { c.rff_frequencies = ParseChoice(k, v, {"kernel-exp-minus-l", "seed-document"}); },
        [](const C& c) { return c.rff_frequencies; }}},
      {"igk_margin", {[](C& c, S k, S v) { c.igk_margin = ParseReal(k, v, 0.0, false); },
                      [](const C& c) { return FormatReal(c.igk_margin); }}},
      {"mlp_hidden", {[](C& c, S k, S v) { c.mlp_hidden = ParseLayerList(k, v); },
                      [](const C& c) { return JoinIntegers(c.mlp_hidden); }}},
      {"integrator",
       {[](C& c, S k, S v) { c.integrator = ParseChoice(k, v, {"euler", "rk4", "cvodes"}); },
        [](const C& c) { return c.integrator; }}},
      {"steps", {[](C& c, S k, S v) { c.steps = ParseInt(k, v, 1, kMaxSteps); },
                 [](const C& c) { return std::to_string(c.steps); }}},
      {"horizon", {[](C& c, S k, S v) { c.horizon = ParseReal(k, v, kMinHorizon, false, kMaxHorizon); },
                   [](const C& c) { return FormatReal(c.horizon); }}},
      {"rtol", {[](C& c, S k, S v) { c.rtol = ParseReal(k, v, 0.0, true); },
                [](const C& c) { return FormatReal(c.rtol); }}},
      {"atol", {[](C& c, S k, S v) { c.atol = ParseReal(k, v, 0.0, true); },
                [](const C& c) { return FormatReal(c.atol); }}},
      {"loss",
       {[](C& c, S k, S v) { c.loss = ParseChoice(k, v, {"velocity", "latent", "trajectory"}); },
        [](const C& c) { return c.loss; }}},
      {"learn_a", {[](C& c, S k, S v) { c.learn_a = ParseBool(k, v); },
                   [](const C& c) { return std::string(c.LearnA() ? "true" : "false"); }}},
      {"trajectory_weight",
       {[](C& c, S k, S v) { c.trajectory_weight = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.TrajectoryWeight()); }}},
      {"goal_weight",
       {[](C& c, S k, S v) { c.goal_weight = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.goal_weight); }}},
      {"tikhonov", {[](C& c, S k, S v) { c.tikhonov = ParseReal(k, v, 0.0, false); },
                    [](const C& c) { return FormatReal(c.Tikhonov()); }}},
      {"collocation",
       {[](C& c, S k, S v) { c.collocation.layout = ParseChoice(k, v, {"grid", "random"}); },
        [](const C& c) { return c.collocation.layout; }}},
      {"collocation_points",
       {[](C& c, S k, S v) { c.collocation.points_per_dim = ParseInt(k, v, 2, kMaxGridPointsPerDim); },
        [](const C& c) { return std::to_string(c.collocation.points_per_dim); }}},
      {"collocation_box_scale",
       {[](C& c, S k, S v) { c.collocation.box_scale = ParseReal(k, v, 0.0, true); },
        [](const C& c) { return FormatReal(c.collocation.box_scale); }}},
      {"smoothness_weight",
       {[](C& c, S k, S v) { c.collocation.dv_weight = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.collocation.dv_weight); }}},
      {"value_weight",
       {[](C& c, S k, S v) { c.collocation.v_weight = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.collocation.v_weight); }}},
      {"barrier_weight",
       {[](C& c, S k, S v) { c.collocation.barrier_weight = ParseReal(k, v, 0.0, false); },
        [](const C& c) { return FormatReal(c.collocation.barrier_weight); }}},
      {"det_floor", {[](C& c, S k, S v) { c.collocation.det_floor = ParseReal(k, v, 0.0, true); },
                     [](const C& c) { return FormatReal(c.collocation.det_floor); }}},
      {"barrier_rounds",
       {[](C& c, S k, S v) { c.barrier_rounds = ParseInt(k, v, 0, kMaxIterations); },
        [](const C& c) { return std::to_string(c.barrier_rounds); }}},
      {"barrier_check_points",
       {[](C& c, S k, S v) { c.barrier_check_points = ParseInt(k, v, 2, kMaxGridPointsPerDim); },
        [](const C& c) { return std::to_string(c.barrier_check_points); }}},
      {"barrier_schedule",
       {[](C& c, S k, S v) { c.barrier_schedule = ParseChoice(k, v, {"on_demand", "from_start"}); },
        [](const C& c) { return c.barrier_schedule; }}},
      {"steps_rule", {[](C& c, S k, S v) { c.steps_rule = ParseChoice(k, v, {"fixed", "bound"}); },
                      [](const C& c) { return c.steps_rule; }}},
      {"max_steps", {[](C& c, S k, S v) { c.max_steps = ParseInt(k, v, 1, kMaxSteps); },
                     [](const C& c) { return std::to_string(c.max_steps); }}},
      {"holdout", {[](C& c, S k, S v) { c.holdout = ParseChoice(k, v, {"none", "leave_one_out"}); },
                   [](const C& c) { return c.holdout; }}},
      {"certify", {[](C& c, S k, S v) { c.certify = ParseBool(k, v); },
                   [](const C& c) { return std::string(c.certify ? "true" : "false"); }}},
      {"certify_resolution",
       {[](C& c, S k, S v) { c.certify_resolution = ParseInt(k, v, 2, kMaxGridPointsPerDim); },
        [](const C& c) { return std::to_string(c.certify_resolution); }}},
      {"solver", {[](C& c, S k, S v) { c.solver = ParseChoice(k, v, {"ridge", "lm", "adam"}); },
                  [](const C& c) { return c.solver; }}},
      {"warm_start", {[](C& c, S, S v) { c.warm_start = v; },
                      [](const C& c) { return c.warm_start; }}},
      {"ridge_lambda", {[](C& c, S k, S v) { c.ridge_lambda = ParseReal(k, v, 0.0, false); },
                        [](const C& c) { return FormatReal(c.ridge_lambda); }}},
      {"iterations", {[](C& c, S k, S v) { c.iterations = ParseInt(k, v, 0, kMaxIterations); },
                      [](const C& c) { return std::to_string(c.iterations); }}},
      {"linear_solver",
       {[](C& c, S k, S v) {
          c.linear_solver = ParseChoice(
              k, v, {"dense_qr", "dense_normal_cholesky", "sparse_normal_cholesky", "cgnr"});
        },
        [](const C& c) { return c.linear_solver; }}},
      {"dense_linear_algebra",
       {[](C& c, S k, S v) {
          c.dense_linear_algebra = ParseChoice(k, v, {"auto", "eigen", "lapack"});
        },
        [](const C& c) { return c.dense_linear_algebra; }}},
      {"initial_trust_region_radius",
       {[](C& c, S k, S v) { c.initial_trust_region_radius = ParseReal(k, v, 0.0, true, 1e16); },
        [](const C& c) { return FormatReal(c.initial_trust_region_radius); }}},
      {"epochs", {[](C& c, S k, S v) { c.epochs = ParseInt(k, v, 0, kMaxIterations); },
                  [](const C& c) { return std::to_string(c.epochs); }}},
      {"learning_rate", {[](C& c, S k, S v) { c.learning_rate = ParseReal(k, v, 0.0, true); },
                         [](const C& c) { return FormatReal(c.learning_rate); }}},
      {"batch_blocks",
       {[](C& c, S k, S v) { c.batch_blocks = ParseInt(k, v, 0, std::numeric_limits<int>::max()); },
        [](const C& c) { return std::to_string(c.batch_blocks); }}},
      {"seed", {[](C& c, S k, S v) { c.seed = ParseCheckedUnsigned(v, std::numeric_limits<std::uint64_t>::max(), "key '" + k + "'"); },
                [](const C& c) { return std::to_string(c.seed); }}},
      {"threads", {[](C& c, S k, S v) { c.threads = ParseInt(k, v, 1, kMaxThreads); },
                   [](const C& c) { return std::to_string(c.threads); }}},
  };
  return handlers;
}

}  // namespace

std::string TomlValueToText(const std::string& where, const toml::node& node) {
  if (auto s = node.as_string()) return s->get();
  if (auto i = node.as_integer()) return std::to_string(i->get());
  if (auto f = node.as_floating_point()) return FormatReal(f->get());
  if (auto b = node.as_boolean()) return b->get() ? "true" : "false";
  if (auto array = node.as_array()) {
    std::string text;
    for (size_t i = 0; i < array->size(); ++i) {
      const toml::node& item = *array->get(i);
      if (item.is_array() || item.is_table()) {
        throw InputError(where + ": expected a flat array, got a nested one");
      }
      if (i > 0) text += ',';
      text += TomlValueToText(where, item);
    }
    return text;
  }
  throw InputError(where + ": expected a string, number, boolean or flat array");
}

void FitConfig::SetKey(const std::string& key, const std::string& value) {
  const auto& handlers = Handlers();
  const auto it = handlers.find(key);
  if (it == handlers.end()) throw InputError("unknown key '" + key + "'");
  it->second.set(*this, key, value);
}

double FitConfig::Tikhonov() const { return tikhonov.value_or(field == "igk" ? 1.0 : 1e-2); }

namespace {
bool CombinedByDefault(const FitConfig& config) {
  return config.field == "rff" && config.solver == "lm" && config.loss == "velocity";
}
}  // namespace

int FitConfig::Features() const { return features.value_or(field == "rff" ? 300 : 900); }

double FitConfig::TrajectoryWeight() const {
  return trajectory_weight.value_or(CombinedByDefault(*this) ? 1.0 : 0.0);
}

bool FitConfig::LearnA() const { return learn_a.value_or(TrajectoryWeight() > 0.0); }

std::map<std::string, std::string> FitConfig::ToMap() const {
  std::map<std::string, std::string> values;
  for (const auto& [key, handler] : Handlers()) values[key] = handler.get(*this);
  return values;
}

nlohmann::json FitConfig::ToJson() const { return nlohmann::json(ToMap()); }

std::vector<std::string> FitConfig::Keys() {
  std::vector<std::string> keys;
  for (const auto& [key, handler] : Handlers()) keys.push_back(key);
  return keys;
}

void FitConfig::Validate() const {
  collocation.Validate();
  demos_options.Validate();
  if (!demos.empty() && !shape.empty() && shape != FitConfig().shape) {
    throw InputError("keys 'shape' and 'demos': give one (demos reads your file in place of a shape)");
  }
  if (solver == "ridge") {
    if (field == "mlp") throw InputError("solver 'ridge' needs a linear field (field = rff or igk)");
    if (integrator != "euler" || steps != 1 || loss != "latent") {
      throw InputError(
          "solver 'ridge' is the closed form of the latent loss through one Euler step: "
          "set integrator = euler, steps = 1, loss = latent");
    }
  }
  if (steps_rule == "bound" && integrator == "cvodes") {
    throw InputError("steps_rule = bound needs a fixed-step integrator (euler or rk4)");
  }
  if (steps_rule == "bound" && solver == "ridge") {
    throw InputError("steps_rule = bound refits the field, which the ridge closed form (one "
                     "Euler step) cannot do: use solver = lm or adam");
  }
  if (barrier_schedule != "on_demand" && barrier_schedule != "from_start") {
    throw InputError("key 'barrier_schedule': '" + barrier_schedule +
                     "' is not one of on_demand, from_start");
  }
  if (collocation.HasBarrier() && barrier_schedule == "on_demand" && barrier_rounds == 0 &&
      solver != "ridge") {
    throw InputError("barrier_schedule = on_demand with barrier_rounds = 0 never applies the "
                     "barrier: set barrier_rounds > 0, barrier_schedule = from_start or "
                     "barrier_weight = 0");
  }
  if (TrajectoryWeight() > 0.0 && loss == "trajectory") {
    throw InputError("trajectory_weight adds the trajectory loss to the velocity or latent loss; "
                     "with loss = trajectory leave it at 0");
  }
  if (goal_weight > 0.0 && loss != "trajectory" && !(TrajectoryWeight() > 0.0)) {
    throw InputError("goal_weight weights the trajectory loss's last samples: it needs loss = "
                     "trajectory or trajectory_weight > 0");
  }
}

void ApplyTomlFile(const std::string& path, FitConfig* config) {
  const std::string text = ReadInputFile(path, kMaxTextFileBytes, "config file");
  toml::table table;
  try {
    table = toml::parse(text, path);
  } catch (const toml::parse_error& error) {
    std::ostringstream message;
    message << path << ": " << error.description() << " (line " << error.source().begin.line
            << ")";
    throw InputError(message.str());
  }
  for (const auto& [key, node] : table) {
    const std::string name(key.str());
    try {
      config->SetKey(name, TomlValueToText("key '" + name + "'", node));
    } catch (const InputError& error) {
      throw InputError(path + ": " + error.what());
    }
  }
}

}  // namespace diffeoflow
