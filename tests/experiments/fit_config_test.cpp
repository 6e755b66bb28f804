// FitConfig and its one key table: every key sets its own value and reads
// back, bad keys and values are named, TOML files, the defaults that depend
// on other keys; every key's type and help, the choices and ranges its type
// shows are the ones its setter accepts, and the README's key list and
// `fit --help` are made from it.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "experiments/fitting/fit_config.hpp"
#include "integrators/base/errors.hpp"
#include "tests/support/cli.hpp"
#include "tests/support/error_of.hpp"

namespace diffeoflow {
namespace {

using testing::ReadAll;
using testing::RunCli;

bool IsChoiceList(const std::string& type) {
  if (type.find('|') == std::string::npos) return false;
  for (char c : type) {
    if (c >= 'A' && c <= 'Z') return false;  // a placeholder such as FILE or NUMBERS
  }
  return true;
}

std::vector<std::string> Split(const std::string& text, char separator) {
  std::vector<std::string> parts;
  std::string part;
  std::stringstream stream(text);
  while (std::getline(stream, part, separator)) parts.push_back(part);
  return parts;
}

TEST(FitConfigTest, BadKeysAndValuesAreNamed) {
  FitConfig config;
  auto expect_error = [&](const std::string& key, const std::string& value, const std::string& fragment) {
    try {
      config.SetKey(key, value);
      ADD_FAILURE() << key << " = " << value << " accepted";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(fragment), std::string::npos) << error.what();
    }
  };
  expect_error("bogus", "1", "unknown key 'bogus'");
  expect_error("steps", "0", "key 'steps'");
  expect_error("steps", "4.5", "key 'steps'");
  expect_error("width", "-1", "key 'width'");
  expect_error("width", "nan", "key 'width'");
  expect_error("field", "gp", "key 'field'");
  expect_error("learn_a", "yes", "key 'learn_a'");
  expect_error("mlp_hidden", "50,x", "key 'mlp_hidden'");
  expect_error("collocation", "hexagonal", "key 'collocation'");
  expect_error("collocation_points", "1", "key 'collocation_points'");
  expect_error("barrier_weight", "-1", "key 'barrier_weight'");
  expect_error("det_floor", "0", "key 'det_floor'");
  expect_error("steps_rule", "auto", "key 'steps_rule'");
  expect_error("certify", "maybe", "key 'certify'");
  expect_error("demos_smoothing_window", "4", "key 'demos_smoothing_window'");
  expect_error("demos_smoothing_window", "-1", "key 'demos_smoothing_window'");
  expect_error("demos_velocities", "guess", "key 'demos_velocities'");
  expect_error("demos_goal", "1,x", "key 'demos_goal'");
  expect_error("demos_goal", "", "key 'demos_goal'");
  expect_error("demos_goal_tolerance", "-0.1", "key 'demos_goal_tolerance'");
  expect_error("demos_normalisation", "minmax", "key 'demos_normalisation'");
  config.solver = SolverType::kRidge;
  EXPECT_THROW(config.Validate(), InputError);  // ridge needs euler, 1 step, latent
}

TEST(FitConfigTest, EveryKeyRoundTripsThroughText) {
  const FitConfig defaults;
  FitConfig copy;
  for (const auto& [key, value] : defaults.ToMap()) copy.SetKey(key, value);
  EXPECT_EQ(copy.ToMap(), defaults.ToMap());
}

// Setting a key to a value other than its default changes that key, and only
// that key, and the changed config round-trips through its text: a setter
// that does nothing, or writes the wrong member, fails here. A new key
// without a value below fails too.
TEST(FitConfigTest, EveryKeySetsItsOwnValueAndNoOther) {
  const std::map<std::string, std::string> other = {
      {"atol", "0.125"}, {"barrier_check_points", "21"}, {"barrier_rounds", "2"},
      {"barrier_schedule", "from_start"}, {"barrier_weight", "5"}, {"batch_blocks", "3"},
      {"certify", "false"}, {"certify_resolution", "11"}, {"collocation", "random"},
      {"collocation_box_scale", "2"}, {"collocation_points", "9"}, {"data", "some/folder"},
      {"demos", "my/demos.csv"}, {"demos_goal", "1.5,-2"}, {"demos_goal_tolerance", "0.25"},
      {"demos_normalisation", "uniform"}, {"demos_smoothing_window", "7"},
      {"demos_velocities", "differences"},
      {"dense_linear_algebra", "eigen"}, {"det_floor", "0.5"}, {"epochs", "7"},
      {"features", "30"}, {"field", "mlp"}, {"goal_weight", "4"},
      {"holdout", "leave_one_out"}, {"horizon", "1.5"}, {"igk_margin", "0.25"},
      {"initial_trust_region_radius", "2"}, {"integrator", "cvodes"}, {"iterations", "3"},
      {"lasa_downsample", "2"}, {"latent_rate", "constant"},
      {"learn_a", "false"}, {"learning_rate", "0.5"}, {"linear_solver", "cgnr"},
      {"loss", "trajectory"}, {"max_steps", "9"}, {"mlp_hidden", "8,6,4"},
      {"rff_frequencies", "seed-document"}, {"ridge_lambda", "0.25"}, {"rtol", "0.001"},
      {"seed", "17"}, {"shape", "Angle"}, {"smoothness_weight", "0.5"},
      {"solver", "adam"}, {"start_augmentation", "3"}, {"start_augmentation_scale", "0.25"},
      {"start_augmentation_stride", "4"},
      {"steps", "5"}, {"steps_rule", "bound"}, {"threads", "1"},
      {"tikhonov", "0.75"}, {"trajectory_weight", "2"}, {"value_weight", "3"},
      {"warm_start", "none"}, {"width", "12"}};
  const std::map<std::string, std::string> defaults = FitConfig().ToMap();
  for (const auto& [key, value] : defaults) {
    ASSERT_EQ(other.count(key), 1u) << "no test value for key " << key;
    ASSERT_NE(other.at(key), value) << key;
    FitConfig config;
    config.SetKey(key, other.at(key));
    const std::map<std::string, std::string> changed = config.ToMap();
    EXPECT_EQ(changed.at(key), other.at(key)) << key;
    // Keys whose default follows another key's value.
    const std::map<std::string, std::set<std::string>> follows = {
        {"field",
         {"tikhonov", "features", "width", "iterations", "trajectory_weight", "goal_weight", "learn_a",
          "latent_rate"}},
        {"demos", {"shape"}},
        {"solver", {"width", "iterations", "trajectory_weight", "goal_weight", "learn_a", "latent_rate"}},
        {"loss", {"width", "iterations", "trajectory_weight", "goal_weight", "learn_a", "latent_rate"}},
        {"trajectory_weight", {"goal_weight", "learn_a"}}};
    for (const auto& [name, default_value] : defaults) {
      if (name == key || (follows.count(key) && follows.at(key).count(name))) continue;
      EXPECT_EQ(changed.at(name), default_value) << "setting " << key << " changed " << name;
    }
    FitConfig copy;
    for (const auto& [name, text] : changed) copy.SetKey(name, text);
    EXPECT_EQ(copy.ToMap(), changed) << key;
  }
  EXPECT_EQ(other.size(), defaults.size()) << "a test value for a key that does not exist";
}

TEST(FitConfigTest, LasaDownsampleIsForLasaShapesOnly) {
  FitConfig lasa;
  lasa.shape = "Angle";
  lasa.SetKey("lasa_downsample", "2");
  EXPECT_NO_THROW(lasa.Validate());
  EXPECT_EQ(lasa.lasa_options.downsample, 2);
  FitConfig own = lasa;
  own.shape = FitConfig().shape;
  own.demos = "my/demos.csv";
  EXPECT_NE(testing::ErrorOf([&] { own.Validate(); }).find("'lasa_downsample'"), std::string::npos);
  FitConfig synthetic;
  synthetic.SetKey("lasa_downsample", "8");
  EXPECT_NE(testing::ErrorOf([&] { synthetic.Validate(); }).find("synthetic"), std::string::npos);
  EXPECT_THROW(FitConfig().SetKey("lasa_downsample", "0"), InputError);
  EXPECT_THROW(FitConfig().SetKey("lasa_downsample", "17"), InputError);
}

// The plain fit's objective (results/accuracy) applies where it was studied:
// RFF, LM, velocity loss; elsewhere the keys keep their earlier defaults.
TEST(FitConfigTest, PlainFitDefaultsFollowFieldSolverAndLoss) {
  auto resolved = [](const std::vector<std::pair<std::string, std::string>>& keys) {
    FitConfig config;
    for (const auto& [key, value] : keys) config.SetKey(key, value);
    const auto map = config.ToMap();
    return map.at("features") + " " + map.at("width") + " " + map.at("trajectory_weight") + " " +
           map.at("goal_weight") + " " + map.at("learn_a") + " " + map.at("iterations") + " " +
           map.at("latent_rate");
  };
  EXPECT_EQ(resolved({}), "300 120 3 50 true 40 learned");
  EXPECT_EQ(resolved({{"field", "igk"}}), "900 60 0 0 false 20 constant");
  EXPECT_EQ(resolved({{"solver", "adam"}}), "300 60 0 0 false 20 constant");
  EXPECT_EQ(resolved({{"loss", "latent"}}), "300 60 0 0 false 20 constant");
  EXPECT_EQ(resolved({{"loss", "trajectory"}}), "300 60 0 0 false 20 constant");
  EXPECT_EQ(resolved({{"trajectory_weight", "0"}}), "300 120 0 0 false 40 learned");
  // Set, a key holds whatever the others say, in either order.
  EXPECT_EQ(resolved({{"features", "900"}, {"learn_a", "false"}}), "900 120 3 50 false 40 learned");
  EXPECT_EQ(resolved({{"width", "60"}, {"goal_weight", "0"}}), "300 60 3 0 true 40 learned");
  EXPECT_EQ(resolved({{"trajectory_weight", "2"}, {"field", "igk"}}), "900 60 2 0 true 20 constant");
  EXPECT_EQ(resolved({{"field", "igk"}, {"trajectory_weight", "2"}}), "900 60 2 0 true 20 constant");
  EXPECT_EQ(resolved({{"field", "igk"}, {"width", "30"}, {"goal_weight", "5"}, {"trajectory_weight", "1"}}),
            "900 30 1 5 true 20 constant");
  EXPECT_EQ(resolved({{"iterations", "7"}, {"solver", "adam"}}), "300 60 0 0 false 7 constant");
  EXPECT_EQ(resolved({{"latent_rate", "constant"}}), "300 120 3 50 true 40 constant");
  // The trajectory loss alone is valid with the defaults; adding R3 to it is not.
  FitConfig trajectory;
  trajectory.SetKey("loss", "trajectory");
  EXPECT_NO_THROW(trajectory.Validate());
  trajectory.SetKey("trajectory_weight", "1");
  EXPECT_THROW(trajectory.Validate(), InputError);
}

TEST(FitConfigTest, TheLatentRateNeedsLmAndTheVelocityOrTrajectoryLoss) {
  FitConfig config;
  config.latent_rate = LatentRateKind::kLearned;
  EXPECT_NO_THROW(config.Validate());
  FitConfig adam = config;
  adam.solver = SolverType::kAdam;
  EXPECT_NE(testing::ErrorOf([&] { adam.Validate(); }).find("latent_rate = learned needs solver = lm"),
            std::string::npos);
  FitConfig latent_loss = config;
  latent_loss.loss = Loss::kLatent;
  latent_loss.trajectory_weight = 0.0;
  EXPECT_THROW(latent_loss.Validate(), InputError);
  FitConfig trajectory = config;
  trajectory.loss = Loss::kTrajectory;
  EXPECT_NO_THROW(trajectory.Validate());
  // Unset, it is learned only where it is valid.
  FitConfig unset_adam;
  unset_adam.solver = SolverType::kAdam;
  EXPECT_EQ(unset_adam.LatentRate(), LatentRateKind::kConstant);
  EXPECT_NO_THROW(unset_adam.Validate());
}

TEST(FitConfigTest, TikhonovDefaultsByFieldUnlessSet) {
  FitConfig config;
  EXPECT_EQ(config.Tikhonov(), 1e-2);
  config.SetKey("field", "igk");
  EXPECT_EQ(config.Tikhonov(), 1.0);
  EXPECT_EQ(config.ToMap().at("tikhonov"), "1");
  config.SetKey("field", "mlp");
  EXPECT_EQ(config.Tikhonov(), 1e-2);
  // Set, it holds for every field, in either order of the keys.
  config.SetKey("tikhonov", "0.5");
  config.SetKey("field", "igk");
  EXPECT_EQ(config.Tikhonov(), 0.5);
  EXPECT_EQ(config.ToMap().at("tikhonov"), "0.5");
}

TEST(FitConfigTest, TomlFilesNameTheFileAndTheKey) {
  const std::string path = ::testing::TempDir() + "fit_config_test.toml";
  std::ofstream(path) << "field = \"igk\"\nfeatures = 400\nwidth = 30.5\nmlp_hidden = [20, 20]\n";
  FitConfig config;
  ApplyTomlFile(path, &config);
  EXPECT_EQ(config.field, FieldType::kIgk);
  EXPECT_EQ(config.features, 400);
  EXPECT_EQ(config.width, 30.5);
  EXPECT_EQ(config.mlp_hidden, (std::vector<int>{20, 20}));
  std::ofstream(path) << "steps = \"four\"\n";
  try {
    ApplyTomlFile(path, &config);
    ADD_FAILURE();
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find(path + ": key 'steps'"), std::string::npos) << error.what();
  }
  std::ofstream(path) << "steps = = 4\n";
  EXPECT_THROW(ApplyTomlFile(path, &config), InputError);
  // Typed: a key's TOML value must have the key's type, not just parse.
  for (const auto& [text, message] : std::map<std::string, std::string>{
           {"steps = \"8\"\n", "key 'steps': expected an integer (INT in [1, 4096]), got a string"},
           {"steps = 8.0\n", "key 'steps': expected an integer"},
           {"width = \"60\"\n", "key 'width': expected a number (REAL > 0), got a string"},
           {"certify = \"true\"\n", "key 'certify': expected true or false"},
           {"field = 3\n", "key 'field': expected a string (rff|igk|mlp), got a number"},
           {"mlp_hidden = \"50,50\"\n", "key 'mlp_hidden': expected an array of integers"},
           {"no_such_key = 1\n", "unknown key 'no_such_key'"}}) {
    std::ofstream(path) << text;
    try {
      ApplyTomlFile(path, &config);
      ADD_FAILURE() << text;
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(path + ": " + message), std::string::npos) << error.what();
    }
  }
  std::ofstream(path) << "width = 60\ndemos_goal = [1, 2.5]\n";  // an integer is a number
  ApplyTomlFile(path, &config);
  EXPECT_EQ(config.width, 60.0);
}

TEST(FitConfigTest, EveryKeyHasATypeAndAMeaning) {
  for (const auto& key : FitConfig::Keys()) {
    EXPECT_FALSE(FitConfig::KeyType(key).empty()) << key;
    EXPECT_GT(FitConfig::KeyHelp(key).size(), 5u) << key;
  }
  EXPECT_THROW(FitConfig::KeyType("no_such_key"), InputError);
}

// A key whose type lists choices takes each of them, reads it back, and
// refuses anything else naming the key.
TEST(FitConfigTest, ChoiceKeysTakeExactlyTheChoicesTheyShow) {
  int choice_keys = 0;
  for (const auto& key : FitConfig::Keys()) {
    const std::string& type = FitConfig::KeyType(key);
    if (!IsChoiceList(type)) continue;
    ++choice_keys;
    for (const auto& choice : Split(type, '|')) {
      FitConfig config;
      config.SetKey(key, choice);
      EXPECT_EQ(config.ToMap().at(key), choice) << key;
    }
    FitConfig config;
    try {
      config.SetKey(key, "not-a-choice");
      ADD_FAILURE() << key << " took a value its type does not list";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find("'" + key + "'"), std::string::npos) << error.what();
    }
  }
  EXPECT_GE(choice_keys, 15);
}

// "INT in [a, b]": a is taken and read back; a - 1 and b + 1 are refused.
TEST(FitConfigTest, IntegerKeysTakeTheRangeTheyShow) {
  int integer_keys = 0;
  for (const auto& key : FitConfig::Keys()) {
    long long low = 0, high = 0;
    if (std::sscanf(FitConfig::KeyType(key).c_str(), "INT in [%lld, %lld]", &low, &high) != 2) continue;
    ++integer_keys;
    FitConfig config;
    config.SetKey(key, std::to_string(low));
    EXPECT_EQ(config.ToMap().at(key), std::to_string(low)) << key;
    EXPECT_THROW(config.SetKey(key, std::to_string(low - 1)), InputError) << key;
    EXPECT_THROW(config.SetKey(key, std::to_string(high + 1)), InputError) << key;
  }
  EXPECT_GE(integer_keys, 12);
}

TEST(FitConfigTest, TheReadmeKeyListIsTheKeyTable) {
  const auto list = RunCli("fit --list-keys");
  ASSERT_EQ(list.exit_code, 0) << list.err;
  EXPECT_NE(list.out.find("| `steps` | INT in [1, 4096] | `8` |"), std::string::npos) << list.out;
  const std::string readme = ReadAll(DIFFEOFLOW_SOURCE_DIR "/README.md");
  const std::string begin = "<!-- fit-keys: begin (diffeoflow fit --list-keys) -->\n";
  const std::string end = "<!-- fit-keys: end -->";
  const auto from = readme.find(begin), to = readme.find(end);
  ASSERT_NE(from, std::string::npos);
  ASSERT_NE(to, std::string::npos);
  EXPECT_EQ(readme.substr(from + begin.size(), to - from - begin.size()), list.out)
      << "README.md's key list is stale: replace it with the output of `diffeoflow fit --list-keys`";
}

TEST(FitConfigTest, HelpShowsTypesAndReadableDefaults) {
  const auto help = RunCli("fit --help");
  ASSERT_EQ(help.exit_code, 0) << help.err;
  EXPECT_NE(help.out.find("--steps INT in [1, 4096]"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("--field rff|igk|mlp"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("[default: 1e-09]"), std::string::npos) << help.out;
  EXPECT_EQ(help.out.find("0000000000"), std::string::npos) << help.out;
}

}  // namespace
}  // namespace diffeoflow
