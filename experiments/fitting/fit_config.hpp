#pragma once
// The configuration of one fit: every key of `diffeoflow fit`, with the same
// name on the command line (--key value) and in a TOML file (key = value).
//
// One parser serves both: values arrive as text (TOML scalars and arrays are
// rendered to text first) and SetKey checks them, so a bad value or an
// unknown key is the same error wherever it came from, naming the key (and
// the file). Defaults are the choices the studies in results/ justify (RFF,
// RK4 K = 8, the velocity loss plus the trajectory loss with a learned A, LM
// from ridge) with the smoothness term and the det J barrier on the
// enlarged box; every fit is certified (`certify`), and
// `diffeoflow fit` refuses to write a model whose certificate is violated.
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "problems/losses/collocation.hpp"
#include "problems/data/demonstration_file.hpp"
#include "problems/losses/demonstration_fit_problem.hpp"
#include "problems/model/model.hpp"
#include "problems/data/preprocessing.hpp"
#include "problems/fields/rff_field.hpp"
#include "solvers/levenberg_marquardt_solver.hpp"
#include "solvers/solver.hpp"

namespace diffeoflow {

// When the det J barrier acts (FitConfig::barrier_schedule).
enum class BarrierSchedule { kOnDemand, kFromStart };
template <>
struct EnumNames<BarrierSchedule> {
  static constexpr std::string_view kWhat = "barrier_schedule";
  static constexpr std::array<std::pair<BarrierSchedule, std::string_view>, 2> kValues = {
      {{BarrierSchedule::kOnDemand, "on_demand"}, {BarrierSchedule::kFromStart, "from_start"}}};
};

// How the step count K is chosen (FitConfig::steps_rule).
enum class StepsRule { kFixed, kBound };
template <>
struct EnumNames<StepsRule> {
  static constexpr std::string_view kWhat = "steps_rule";
  static constexpr std::array<std::pair<StepsRule, std::string_view>, 2> kValues = {
      {{StepsRule::kFixed, "fixed"}, {StepsRule::kBound, "bound"}}};
};

// The latent system's rate (FitConfig::latent_rate): zdot = -A (z - z*), or
// -s(z) A (z - z*) with s learned (problems/model/natural_gradient_system.hpp).
enum class LatentRateKind { kConstant, kLearned };
template <>
struct EnumNames<LatentRateKind> {
  static constexpr std::string_view kWhat = "latent_rate";
  static constexpr std::array<std::pair<LatentRateKind, std::string_view>, 2> kValues = {
      {{LatentRateKind::kConstant, "constant"}, {LatentRateKind::kLearned, "learned"}}};
};

// The generalisation check after a fit (FitConfig::holdout).
enum class Holdout { kNone, kLeaveOneOut };
template <>
struct EnumNames<Holdout> {
  static constexpr std::string_view kWhat = "holdout";
  static constexpr std::array<std::pair<Holdout, std::string_view>, 2> kValues = {
      {{Holdout::kNone, "none"}, {Holdout::kLeaveOneOut, "leave_one_out"}}};
};

struct FitConfig {
  // Data.
  std::string shape = "synthetic";
  std::string data_dir;  // empty: --data, DIFFEOFLOW_DATA, then data/lasa
  // LASA shapes only (problems/data/preprocessing.hpp): key lasa_downsample
  // (every q-th raw sample; the reference keeps every 4th) sets downsample.
  LasaPreprocessingOptions lasa_options;
  // Your own demonstrations (problems/data/demonstration_file.hpp): a CSV or .npz
  // file read instead of `shape`, which then must stay unset. Keys
  // demos_smoothing_window, demos_velocities, demos_goal (auto: the mean of
  // the demos' last points), demos_goal_tolerance, demos_normalisation set
  // demos_options; they apply to the file only.
  std::string demos;
  DemonstrationFileOptions demos_options;

  // Field.
  FieldType field = FieldType::kRff;
  // rff, igk (igk: rounded to a full grid); unset, the field's default
  // (Features()).
  std::optional<int> features;
  std::optional<double> width;          // kernel width l; unset, Width()
  // kernel-exp-minus-l: alpha ~ N(0, 2 l I); seed-document: N(0, l I)
  RffConvention rff_frequencies = RffConvention::kKernelExpMinusL;
  double igk_margin = 0.1;              // grid margin, fraction of the data box
  std::vector<int> mlp_hidden = {50, 50};

  // Flow.
  Integrator integrator = Integrator::kRk4;
  // K = 8, not the seed's 4: a step of h = T/4 on a field as steep as the
  // fits are is far from the exact flow (which never folds); the study of
  // the fits that fold at K = 4 is results/invertibility_k8.
  int steps = 8;
  double horizon = 2.0;
  double rtol = 1e-6;                   // cvodes
  double atol = 1e-9;                   // cvodes

  // Loss and latent dynamics.
  Loss loss = Loss::kVelocity;
  // Learn A = L L^T + eps I; unset, LearnA().
  std::optional<bool> learn_a;
  // learned: the latent rate s(z) = 1 + c exp(-|z - z*|^2 / (2 rho^2)) with
  // c and rho fitted (solver lm, loss velocity or trajectory); unset,
  // LatentRate().
  std::optional<LatentRateKind> latent_rate;
  // Weight of the trajectory loss R3 added to the velocity (or latent) loss;
  // 0: the loss alone (problems/losses/demonstration_fit_problem.hpp); unset,
  // TrajectoryWeight().
  std::optional<double> trajectory_weight;
  // Extra weight of each demonstration's last sample in R3 (needs R3: loss
  // trajectory or trajectory_weight > 0); unset, GoalWeight().
  std::optional<double> goal_weight;
  // Shifted copies of each demonstration the fit sees besides the demos
  // (problems/data/start_augmentation.hpp), with shifts of
  // start_augmentation_scale times the spread of the demos' starts, seeded
  // by seed, each keeping every start_augmentation_stride-th sample; 0:
  // none. Evaluation and leave-one-out score the demos only.
  int start_augmentation = 0;
  double start_augmentation_scale = 1.0;
  int start_augmentation_stride = 1;
  // Weight of |theta|^2 / 2; unset, the field's default (Tikhonov()).
  std::optional<double> tikhonov;
  // Off-data regularisation on the enlarged box (problems/losses/collocation.hpp):
  // keys collocation (layout), collocation_points (per coordinate),
  // collocation_box_scale, smoothness_weight (DV), value_weight (V),
  // barrier_weight, det_floor. collocation.seed is the fit's seed.
  // Default: the barrier det J >= 0.01 at 15 x 15 points of the 3x box,
  // with weight 1e4, so that a point at det J = 0 costs c/2 (c = N / n), like
  // a data point off by sqrt(c); a weight of 1 hardly acts. And the
  // smoothness term |DV|^2 at the same points with weight 1e-3: an RFF field
  // does not decay off the data, so without it the map can fold outside the
  // box, where rollouts from the box go but neither the barrier nor the
  // check grid looks. Both choices: results/invertibility_k8.
  CollocationOptions collocation = [] {
    CollocationOptions defaults;
    defaults.dv_weight = 1e-3;
    defaults.barrier_weight = 1e4;
    defaults.det_floor = 0.01;
    return defaults;
  }();
  // When the barrier acts, and barrier refinement. on_demand: the first fit
  // is unconstrained; the barrier joins only if that fit fails the check
  // below, so a fit that needs no barrier pays nothing for it (a barrier
  // from the start costs accuracy even where the unconstrained fit was
  // already `checked`: results/invertibility_k8). from_start: the barrier acts in the
  // first fit. Either way the barrier then sees only its points and the map
  // can fold between them, so up to barrier_rounds rounds check the fit: det
  // J on a barrier_check_points^d grid of the collocation box, and the
  // certificate's rollouts. A fit passes when min det J > 0 on that grid
  // and the certificate is not violated. Otherwise the check points below
  // det_floor and the end points of the rollouts that did not reach the goal
  // join the barrier (on the layout's points too), and the model is
  // refitted from where it is; a refit that does not improve the check
  // (fewer failures, i.e. check points with det J <= 0 plus failed
  // rollouts, or as many with a higher min det J) is undone and ends
  // refinement. (Patches of points around those end points were tried and
  // left more failed rollouts: results/invertibility_k8.)
  BarrierSchedule barrier_schedule = BarrierSchedule::kOnDemand;
  int barrier_rounds = 6;
  int barrier_check_points = 81;
  // fixed: K = steps. bound: after the fit, the smallest K <= max_steps whose
  // analytic step bound certifies the map (euler, rk4), refitting from the
  // result while it grows.
  StepsRule steps_rule = StepsRule::kFixed;
  int max_steps = 64;

  // Solver.
  SolverType solver = SolverType::kLevenbergMarquardt;
  // ridge (rff, igk; an MLP starts from its seeded initialisation) | none |
  // the path of a model file
  std::string warm_start = "ridge";
  double ridge_lambda = 1e-2;
  std::optional<int> iterations;        // lm; unset, Iterations()
  LinearSolverType linear_solver = LinearSolverType::kDenseNormalCholesky;
  // lm: auto (lapack when the loaded BLAS is OpenBLAS, else eigen) | eigen |
  // lapack
  DenseLinearAlgebra dense_linear_algebra = DenseLinearAlgebra::kAuto;
  double initial_trust_region_radius = 1e4;     // lm: Ceres's 1/mu_0
  int epochs = 5000;                    // adam
  double learning_rate = 1e-3;          // adam
  int batch_blocks = 0;                 // adam; 0 = full batch
  std::uint64_t seed = 1;
  int threads = 2;

  // none | leave_one_out: after the fit, each demonstration in turn is left
  // out of a fit with the same keys, and the rollout from its own start is
  // scored against it (FitOutcome::holdout): how the field generalises.
  Holdout holdout = Holdout::kNone;

  // The certificate of the result (experiments/analysis/certificate.hpp).
  bool certify = true;
  int certify_resolution = 41;          // grid points per coordinate

  // The Tikhonov weight the fit uses: `tikhonov` if set, else 1 for IGK and
  // 1e-2 for RFF and MLP: at 1e-2 IGK maps fold inside the data box
  // (results/invertibility_k8).
  double Tikhonov() const;
  // The defaults of the plain fit (the studies: results/accuracy,
  // accuracy_combined_m300, accuracy_default, accuracy_weight_iterations and
  // accuracy_latent_rate). For an RFF field fitted by LM with the velocity
  // loss, unless set: kernel width l = 120, 40 LM iterations, the trajectory
  // loss added with weight 3 and its last samples with goal_weight 50, A
  // learned and the latent rate learned; otherwise l = 60, 20 LM
  // iterations, no trajectory term, goal_weight 0, A learned only when a
  // trajectory term is there, and no latent rate (the combinations the
  // studies measured). m = 300 features for RFF, 900 for IGK.
  int Features() const;
  int Iterations() const;
  double Width() const;
  double TrajectoryWeight() const;
  double GoalWeight() const;
  bool LearnA() const;
  LatentRateKind LatentRate() const;
  // Sets one key from its text value; throws InputError naming the key.
  void SetKey(const std::string& key, const std::string& value);
  // Every key and its current value as text (the provenance of a model).
  std::map<std::string, std::string> ToMap() const;
  nlohmann::json ToJson() const;
  static std::vector<std::string> Keys();
  // A key's value type as --help and the README's key list show it (INT in
  // [1, 20000], REAL > 0, rff|igk|mlp, ...) and what it means; InputError
  // for an unknown key.
  static const std::string& KeyType(const std::string& key);
  static const std::string& KeyHelp(const std::string& key);
  // Checks combinations (e.g. ridge needs rff|igk, the latent loss and one
  // Euler step); throws InputError.
  void Validate() const;
};

// The shortest text that reads back as `value` ("1e-09", not the 17 digits
// a config's text keeps), for people: --help, the key list.
std::string FormatShortest(double value);

// A TOML scalar or flat array as SetKey's text (arrays comma separated,
// reals to 17 digits); throws InputError starting with `where` otherwise.
std::string TomlValueToText(const std::string& where, const toml::node& node);

// A TOML value for `key` as SetKey's text, once its TOML type is the key's:
// an integer for INT keys, a number for REAL, a boolean, an array for lists,
// a string otherwise; InputError starting with `where` naming both.
std::string TomlValueToKeyText(const std::string& key, const toml::node& node, const std::string& where);

// Applies a TOML file's keys (a flat table) to config; throws InputError
// naming the file and the key on an unknown key, a bad value or bad TOML.
void ApplyTomlFile(const std::string& path, FitConfig* config);

}  // namespace diffeoflow
