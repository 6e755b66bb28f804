#include "experiments/fitting/fit_config.hpp"

#include <charconv>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <toml++/toml.h>
#include <type_traits>
#include <utility>

#include "integrators/base/errors.hpp"
#include "problems/data/checked_input.hpp"
#include "problems/data/start_augmentation.hpp"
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

// One key: its value's type as --help and the key list show it, what it
// means, and how it is set from text and read back as text. The typed
// builders below keep a key's range or choices in one place, for the check
// and for the help alike.
// The TOML type a key's value must have in a config or study file.
enum class TomlKind { kInteger, kNumber, kBoolean, kArray, kStringOrArray, kString };

struct KeyHandler {
  std::string type;
  std::string help;
  TomlKind toml = TomlKind::kString;
  std::function<void(FitConfig&, const std::string&, const std::string&)> set;
  std::function<std::string(const FitConfig&)> get;
};

using C = FitConfig;
using S = const std::string&;

std::string IntType(long long min, long long max) {
  return "INT in [" + std::to_string(min) + ", " + std::to_string(max) + "]";
}

// `access` is a generic lambda returning a reference to the key's member,
// so that one accessor serves the setter (FitConfig&) and the getter
// (const FitConfig&). `read`, when given, is what the getter shows instead
// (a default that depends on other keys, e.g. FitConfig::Features()).
template <typename Access, typename Read = Access>
KeyHandler IntKey(Access access, int min, int max, std::string help, Read read = {}) {
  return {IntType(min, max), std::move(help), TomlKind::kInteger,
          [=](C& c, S k, S v) { access(c) = ParseInt(k, v, min, max); },
          [=](const C& c) { return std::to_string(read(c)); }};
}

// A real >= min (> min when strict), <= max when max is finite.
template <typename Access, typename Read = Access>
KeyHandler RealKey(Access access, double min, bool strict, std::string help,
                   double max = std::numeric_limits<double>::max(), Read read = {}) {
  std::string type = strict ? "REAL > " : "REAL >= ";
  type += FormatShortest(min);
  if (max < std::numeric_limits<double>::max()) type.append(", <= ").append(FormatShortest(max));
  return {type, std::move(help), TomlKind::kNumber,
          [=](C& c, S k, S v) { access(c) = ParseReal(k, v, min, strict, max); },
          [=](const C& c) { return FormatReal(read(c)); }};
}

// A key whose values are the names of an enum (integrators/base/enum_names.hpp):
// its choices, its parse and its read-back all come from the enum's table.
template <typename Access, typename Read = Access>
KeyHandler EnumKey(Access access, std::string help, Read read = {}) {
  using Enum = std::remove_cvref_t<decltype(read(std::declval<const C&>()))>;
  return {JoinedValueNames<Enum>("|"), std::move(help), TomlKind::kString,
          [=](C& c, S k, S v) {
            const std::optional<Enum> value = TryFromString<Enum>(v);
            if (!value) BadValue(k, v, "one of " + JoinedValueNames<Enum>(" "));
            access(c) = *value;
          },
          [=](const C& c) { return ToString(read(c)); }};
}

template <typename Access, typename Read = Access>
KeyHandler BoolKey(Access access, std::string help, Read read = {}) {
  return {"true|false", std::move(help), TomlKind::kBoolean, [=](C& c, S k, S v) { access(c) = ParseBool(k, v); },
          [=](const C& c) { return std::string(read(c) ? "true" : "false"); }};
}

template <typename Access>
KeyHandler TextKey(Access access, std::string type, std::string help) {
  return {std::move(type), std::move(help), TomlKind::kString, [=](C& c, S, S v) { access(c) = v; },
          [=](const C& c) { return access(c); }};
}

#define DIFFEOFLOW_MEMBER(path) [](auto& c) -> auto& { return c.path; }

const std::map<std::string, KeyHandler>& Handlers() {
  static const std::map<std::string, KeyHandler> handlers = {
      // With demos the data is the file: the shape reads as empty (a sweep
      // table's shape column is then blank, the demos column names the file).
      {"shape", {"NAME", "LASA shape name, or synthetic (leave unset with demos)", TomlKind::kString,
                 [](C& c, S, S v) { c.shape = v; },
                 [](const C& c) { return c.demos.empty() ? c.shape : std::string(); }}},
      {"data", TextKey(DIFFEOFLOW_MEMBER(data_dir), "DIR", "folder with the LASA .mat files")},
      {"lasa_downsample",
       IntKey(DIFFEOFLOW_MEMBER(lasa_options.downsample), 1, kMaxLasaDownsample,
              "LASA shapes: keep every q-th raw sample before smoothing (the reference preprocessing: 4)")},
      {"demos", TextKey(DIFFEOFLOW_MEMBER(demos), "FILE",
                        "your own demonstrations, read instead of a shape: CSV (demo,t,x1..xd[,xdot1..xdotd]) "
                        "or NumPy .npz (arrays demo, t, x[, xdot])")},
      {"demos_smoothing_window",
       {IntType(0, kMaxDemonstrationSamples),
        "demos: Savitzky-Golay window (odd, order 3) on the positions; 0: no smoothing", TomlKind::kInteger,
        [](C& c, S k, S v) {
          c.demos_options.smoothing_window = ParseInt(k, v, 0, static_cast<int>(kMaxDemonstrationSamples));
          c.demos_options.Validate();
        },
        [](const C& c) { return std::to_string(c.demos_options.smoothing_window); }}},
      {"demos_velocities",
       EnumKey(DIFFEOFLOW_MEMBER(demos_options.velocities),
               "demos: auto (the file's xdot when present, else forward differences) | file | differences")},
      {"demos_goal",
       {"auto|NUMBERS",
        "demos: the goal in the file's units (d numbers, comma separated), or auto (the mean of the demos' "
        "last points)",
        TomlKind::kStringOrArray,
        [](C& c, S k, S v) { c.demos_options.goal = ParseGoal(k, v); },
        [](const C& c) { return FormatGoal(c.demos_options.goal); }}},
      {"demos_goal_tolerance",
       RealKey(DIFFEOFLOW_MEMBER(demos_options.goal_tolerance), 0.0, false,
               "demos: largest distance of a demo's last point from the goal (normalised units)")},
      {"demos_normalisation",
       EnumKey(DIFFEOFLOW_MEMBER(demos_options.normalisation),
               "demos: per_coordinate (each coordinate to [-0.5, 0.5]) | uniform (one scale for all)")},
      {"field", EnumKey(DIFFEOFLOW_MEMBER(field),
                        "the learned field V: random Fourier features, inducing-point Gaussian kernels, or a "
                        "neural ODE")},
      {"features",
       IntKey(DIFFEOFLOW_MEMBER(features), 1, kMaxFeatures,
              "number of features m (igk: rounded to a full grid; unset: 300 for rff, 900 for igk)",
              [](const C& c) { return c.Features(); })},
      {"width", RealKey(DIFFEOFLOW_MEMBER(width), 0.0, true,
                        "kernel width l (unset: 120 for rff + lm + velocity, else 60)",
                        std::numeric_limits<double>::max(), [](const C& c) { return c.Width(); })},
      {"rff_frequencies",
       EnumKey(DIFFEOFLOW_MEMBER(rff_frequencies),
               "kernel-exp-minus-l (alpha ~ N(0, 2 l I)) | seed-document (N(0, l I))")},
      {"igk_margin", RealKey(DIFFEOFLOW_MEMBER(igk_margin), 0.0, false, "IGK grid margin, fraction of the data box")},
      {"mlp_hidden",
       {"INT,INT,...", "MLP hidden layer sizes, comma separated", TomlKind::kArray,
        [](C& c, S k, S v) { c.mlp_hidden = ParseLayerList(k, v); },
        [](const C& c) { return JoinIntegers(c.mlp_hidden); }}},
      {"integrator", EnumKey(DIFFEOFLOW_MEMBER(integrator),
                             "the flow's integrator: fixed-step Euler or RK4, or CVODES (adaptive)")},
      {"steps", IntKey(DIFFEOFLOW_MEMBER(steps), 1, kMaxSteps, "fixed steps K (euler, rk4)")},
      {"horizon", RealKey(DIFFEOFLOW_MEMBER(horizon), kMinHorizon, false, "flow time T", kMaxHorizon)},
      {"rtol", RealKey(DIFFEOFLOW_MEMBER(rtol), 0.0, true, "CVODES relative tolerance")},
      {"atol", RealKey(DIFFEOFLOW_MEMBER(atol), 0.0, true, "CVODES absolute tolerance")},
      {"loss", EnumKey(DIFFEOFLOW_MEMBER(loss),
                        "the data loss: f against the demos' velocities, the latent system's velocities, or "
                        "rollouts against the demos")},
      {"learn_a",
       BoolKey(DIFFEOFLOW_MEMBER(learn_a),
               "learn the latent matrix A = L L^T + eps I (unset: true with a trajectory term)",
               [](const C& c) { return c.LearnA(); })},
      {"latent_rate",
       EnumKey(DIFFEOFLOW_MEMBER(latent_rate),
               "constant (zdot = -A (z - z*)) | learned (zdot = -s(z) A (z - z*), s = 1 + c exp(-|z - z*|^2 / "
               "(2 rho^2)) with c, rho fitted: a faster approach near the goal; lm, loss velocity or trajectory; "
               "unset: learned for rff + lm + velocity, else constant)",
               [](const C& c) { return c.LatentRate(); })},
      {"trajectory_weight",
       RealKey(DIFFEOFLOW_MEMBER(trajectory_weight), 0.0, false,
               "weight of the trajectory loss added to the velocity or latent loss (0: none; unset: 3 for rff + lm "
               "+ velocity, else 0)",
               std::numeric_limits<double>::max(), [](const C& c) { return c.TrajectoryWeight(); })},
      {"goal_weight",
       RealKey(DIFFEOFLOW_MEMBER(goal_weight), 0.0, false,
               "extra weight of each demo's last sample in the trajectory loss (its rollout's end; "
               "unset: 50 for rff + lm + velocity with the trajectory loss added, else 0)",
               std::numeric_limits<double>::max(), [](const C& c) { return c.GoalWeight(); })},
      {"tikhonov",
       RealKey(DIFFEOFLOW_MEMBER(tikhonov), 0.0, false,
               "Tikhonov regularisation weight on |theta|^2 / 2 (unset: 1 for igk, else 1e-2)",
               std::numeric_limits<double>::max(), [](const C& c) { return c.Tikhonov(); })},
      {"collocation",
       EnumKey(DIFFEOFLOW_MEMBER(collocation.layout), "collocation point layout on the enlarged box")},
      {"collocation_points",
       IntKey(DIFFEOFLOW_MEMBER(collocation.points_per_dim), 2, kMaxGridPointsPerDim,
              "collocation points per coordinate")},
      {"collocation_box_scale",
       RealKey(DIFFEOFLOW_MEMBER(collocation.box_scale), 0.0, true,
               "collocation box: the data box scaled by this about its centre")},
      {"start_augmentation",
       IntKey(DIFFEOFLOW_MEMBER(start_augmentation), 0, kMaxStartAugmentationCopies,
              "shifted copies of each demo fitted besides it (start offset shed along the way to the goal); 0: none")},
      {"start_augmentation_scale",
       RealKey(DIFFEOFLOW_MEMBER(start_augmentation_scale), 0.0, false,
               "start_augmentation: the shifts' standard deviation per coordinate, as a multiple of the demos' starts'")},
      {"start_augmentation_stride",
       IntKey(DIFFEOFLOW_MEMBER(start_augmentation_stride), 1, kMaxStartAugmentationStride,
              "start_augmentation: each copy keeps every k-th sample of its demo (and the last), so weighs about 1/k of it")},
      {"smoothness_weight",
       RealKey(DIFFEOFLOW_MEMBER(collocation.dv_weight), 0.0, false,
               "weight of |DV|^2 at the collocation points (relative to the data)")},
      {"value_weight",
       RealKey(DIFFEOFLOW_MEMBER(collocation.v_weight), 0.0, false,
               "weight of |V|^2 at the collocation points (relative to the data)")},
      {"barrier_weight",
       RealKey(DIFFEOFLOW_MEMBER(collocation.barrier_weight), 0.0, false,
               "weight of the det J barrier at the collocation points (lm, adam)")},
      {"det_floor", RealKey(DIFFEOFLOW_MEMBER(collocation.det_floor), 0.0, true, "the barrier keeps det J above this")},
      {"barrier_rounds",
       IntKey(DIFFEOFLOW_MEMBER(barrier_rounds), 0, kMaxIterations,
              "refinement rounds: while det J <= 0 on the check grid or a rollout fails, add the check points "
              "below det_floor and the failed rollouts' ends to the barrier and refit")},
      {"barrier_check_points",
       IntKey(DIFFEOFLOW_MEMBER(barrier_check_points), 2, kMaxGridPointsPerDim,
              "refinement check grid points per coordinate (collocation box)")},
      {"barrier_schedule",
       EnumKey(DIFFEOFLOW_MEMBER(barrier_schedule),
               "on_demand (the barrier joins only when the unconstrained fit fails the check) | from_start")},
      {"steps_rule",
       EnumKey(DIFFEOFLOW_MEMBER(steps_rule),
               "fixed (K = steps) | bound (smallest K the analytic step bound certifies)")},
      {"max_steps", IntKey(DIFFEOFLOW_MEMBER(max_steps), 1, kMaxSteps, "largest K the bound rule may choose")},
      {"holdout",
       EnumKey(DIFFEOFLOW_MEMBER(holdout),
               "none | leave_one_out (also fit without each demo in turn and score its rollout)")},
      {"certify", BoolKey(DIFFEOFLOW_MEMBER(certify), "certify the fitted model")},
      {"certify_resolution",
       IntKey(DIFFEOFLOW_MEMBER(certify_resolution), 2, kMaxGridPointsPerDim,
              "certificate grid points per coordinate")},
      {"solver", EnumKey(DIFFEOFLOW_MEMBER(solver),
                         "closed-form ridge (needs integrator euler, steps 1, loss latent), "
                         "Levenberg-Marquardt (Ceres) or Adam")},
      {"warm_start", TextKey(DIFFEOFLOW_MEMBER(warm_start), "ridge|none|FILE", "ridge | none | a model file")},
      {"ridge_lambda", RealKey(DIFFEOFLOW_MEMBER(ridge_lambda), 0.0, false, "ridge regularisation weight")},
      {"iterations", IntKey(DIFFEOFLOW_MEMBER(iterations), 0, kMaxIterations,
                            "LM iterations (unset: 40 for rff + lm + velocity, else 20)",
                            [](const C& c) { return c.Iterations(); })},
      {"linear_solver",
       EnumKey(DIFFEOFLOW_MEMBER(linear_solver), "LM linear solver")},
      {"dense_linear_algebra",
       EnumKey(DIFFEOFLOW_MEMBER(dense_linear_algebra),
               "LM dense factorisations: auto (lapack with OpenBLAS, else eigen) | eigen (Ceres's own) | lapack "
               "(the system's LAPACK/BLAS)")},
      {"initial_trust_region_radius",
       RealKey(DIFFEOFLOW_MEMBER(initial_trust_region_radius), 0.0, true,
               "LM's first trust-region radius (1 / mu_0); too large and the first steps are rejected", 1e16)},
      {"epochs", IntKey(DIFFEOFLOW_MEMBER(epochs), 0, kMaxIterations, "Adam epochs")},
      {"learning_rate", RealKey(DIFFEOFLOW_MEMBER(learning_rate), 0.0, true, "Adam learning rate")},
      {"batch_blocks",
       IntKey(DIFFEOFLOW_MEMBER(batch_blocks), 0, std::numeric_limits<int>::max(),
              "Adam minibatch size in residual blocks (0: full batch)")},
      {"seed",
       {"UINT64", "random seed (features, initialisation, shuffling)", TomlKind::kInteger,
        [](C& c, S k, S v) {
          c.seed = ParseCheckedUnsigned(v, std::numeric_limits<std::uint64_t>::max(), "key '" + k + "'");
        },
        [](const C& c) { return std::to_string(c.seed); }}},
      {"threads", IntKey(DIFFEOFLOW_MEMBER(threads), 1, kMaxThreads, "threads")},
  };
  return handlers;
}

#undef DIFFEOFLOW_MEMBER

const KeyHandler& Handler(const std::string& key) {
  const auto it = Handlers().find(key);
  if (it == Handlers().end()) throw InputError("unknown key '" + key + "'");
  return it->second;
}

}  // namespace

std::string FormatShortest(double value) {
  char text[32];
  const auto result = std::to_chars(text, text + sizeof(text), value);
  return std::string(text, result.ptr);
}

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

std::string TomlValueToKeyText(const std::string& key, const toml::node& node, const std::string& where) {
  const KeyHandler& handler = Handler(key);
  const char* expected = "a string";
  bool fits = false;
  switch (handler.toml) {
    case TomlKind::kInteger:
      expected = "an integer";
      fits = node.is_integer();
      break;
    case TomlKind::kNumber:
      expected = "a number";
      fits = node.is_integer() || node.is_floating_point();
      break;
    case TomlKind::kBoolean:
      expected = "true or false";
      fits = node.is_boolean();
      break;
    case TomlKind::kArray:
      expected = "an array of integers";
      fits = node.is_array();
      break;
    case TomlKind::kStringOrArray:
      expected = "\"auto\" or an array of numbers";
      fits = node.is_string() || node.is_array();
      break;
    case TomlKind::kString:
      fits = node.is_string();
      break;
  }
  if (!fits) {
    const char* given = node.is_string() ? "a string" : node.is_boolean() ? "a boolean"
                        : node.is_array() ? "an array" : node.is_table() ? "a table" : "a number";
    throw InputError(where + ": expected " + expected + " (" + handler.type + "), got " + given);
  }
  return TomlValueToText(where, node);
}

void FitConfig::SetKey(const std::string& key, const std::string& value) {
  Handler(key).set(*this, key, value);
}

double FitConfig::Tikhonov() const { return tikhonov.value_or(field == FieldType::kIgk ? 1.0 : 1e-2); }

namespace {
bool CombinedByDefault(const FitConfig& config) {
  return config.field == FieldType::kRff && config.solver == SolverType::kLevenbergMarquardt &&
         config.loss == Loss::kVelocity;
}
}  // namespace

int FitConfig::Features() const { return features.value_or(field == FieldType::kRff ? 300 : 900); }

int FitConfig::Iterations() const { return iterations.value_or(CombinedByDefault(*this) ? 40 : 20); }

double FitConfig::Width() const { return width.value_or(CombinedByDefault(*this) ? 120.0 : 60.0); }

double FitConfig::TrajectoryWeight() const {
  return trajectory_weight.value_or(CombinedByDefault(*this) ? 3.0 : 0.0);
}

double FitConfig::GoalWeight() const {
  return goal_weight.value_or(CombinedByDefault(*this) && TrajectoryWeight() > 0.0 ? 50.0 : 0.0);
}

bool FitConfig::LearnA() const { return learn_a.value_or(TrajectoryWeight() > 0.0); }

LatentRateKind FitConfig::LatentRate() const {
  return latent_rate.value_or(CombinedByDefault(*this) ? LatentRateKind::kLearned : LatentRateKind::kConstant);
}

std::map<std::string, std::string> FitConfig::ToMap() const {
  std::map<std::string, std::string> values;
  for (const auto& [key, handler] : Handlers()) values[key] = handler.get(*this);
  return values;
}

nlohmann::json FitConfig::ToJson() const { return nlohmann::json(ToMap()); }

const std::string& FitConfig::KeyType(const std::string& key) { return Handler(key).type; }

const std::string& FitConfig::KeyHelp(const std::string& key) { return Handler(key).help; }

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
  if (lasa_options.downsample != LasaPreprocessingOptions().downsample &&
      (!demos.empty() || shape == FitConfig().shape)) {
    std::string message = "key 'lasa_downsample' applies to the LASA shapes only, not to ";
    message.append(demos.empty() ? "the synthetic shape" : "a demonstration file (subsample the file itself)");
    throw InputError(message);
  }
  if (solver == SolverType::kRidge) {
    if (field == FieldType::kMlp) {
      throw InputError("solver 'ridge' needs a linear field (field = rff or igk)");
    }
    if (integrator != Integrator::kEuler || steps != 1 || loss != Loss::kLatent) {
      throw InputError(
          "solver 'ridge' is the closed form of the latent loss through one Euler step: "
          "set integrator = euler, steps = 1, loss = latent");
    }
  }
  if (steps_rule == StepsRule::kBound && integrator == Integrator::kCvodes) {
    throw InputError("steps_rule = bound needs a fixed-step integrator (euler or rk4)");
  }
  if (steps_rule == StepsRule::kBound && solver == SolverType::kRidge) {
    throw InputError("steps_rule = bound refits the field, which the ridge closed form (one "
                     "Euler step) cannot do: use solver = lm or adam");
  }
  if (collocation.HasBarrier() && barrier_schedule == BarrierSchedule::kOnDemand && barrier_rounds == 0 &&
      solver != SolverType::kRidge) {
    throw InputError("barrier_schedule = on_demand with barrier_rounds = 0 never applies the "
                     "barrier: set barrier_rounds > 0, barrier_schedule = from_start or "
                     "barrier_weight = 0");
  }
  if (TrajectoryWeight() > 0.0 && loss == Loss::kTrajectory) {
    throw InputError("trajectory_weight adds the trajectory loss to the velocity or latent loss; "
                     "with loss = trajectory leave it at 0");
  }
  if (LatentRate() == LatentRateKind::kLearned &&
      (solver != SolverType::kLevenbergMarquardt || loss == Loss::kLatent)) {
    throw InputError("latent_rate = learned needs solver = lm and loss = velocity or trajectory");
  }
  if (GoalWeight() > 0.0 && loss != Loss::kTrajectory && !(TrajectoryWeight() > 0.0)) {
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
      config->SetKey(name, TomlValueToKeyText(name, node, "key '" + name + "'"));
    } catch (const InputError& error) {
      throw InputError(path + ": " + error.what());
    }
  }
}

}  // namespace diffeoflow
