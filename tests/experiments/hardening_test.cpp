// The command-line program against hostile input (issue 16): every case
// ends in one error line naming the file or the key and exit 1, within a
// time limit (no hang), without touching anything but the named outputs.
// Each case was a crash, a hang, a silent wrong result or a write outside
// the output before the fix.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "problems/model/model.hpp"
#include "problems/data/synthetic_problem.hpp"
#include "tests/support/random_rff_model.hpp"
#include "tests/support/sweep_fixtures.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::ReadFile;
using testing::Shell;

// A fit that finishes in well under a second, should a check let it run.
constexpr const char* kFastFit =
    " --solver ridge --loss latent --integrator euler --steps 1 --features 20 --threads 1"
    " --certify-resolution 11";

class HardeningTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string test = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    dir_ = fs::temp_directory_path() / ("diffeoflow_hardening_" + test + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  void Write(const std::string& name, const std::string& text) const {
    std::ofstream out(Path(name), std::ios::binary);
    out << text;
  }

  // A valid model file of the synthetic shape.
  nlohmann::json ModelJson() const {
    return testing::RandomRffModel(SyntheticProblem::Demonstrations(), 0.02, "rk4", 4).ToJson();
  }

  // Runs the CLI under a time limit (exit 124 if it hangs); stdout and
  // stderr apart.
  struct Run {
    int status;
    std::string out, err;
  };
  Run Cli(const std::string& args, int seconds = 60) const {
    const std::string out = Path("cli.out"), err = Path("cli.err");
    // In a subshell: Shell sends the command's stderr to its pipe.
    const auto [status, ignored] = Shell("(timeout " + std::to_string(seconds) + " " + DIFFEOFLOW_CLI + " " +
                                         args + " >" + out + " 2>" + err + ")");
    (void)ignored;
    return {status, ReadFile(out), ReadFile(err)};
  }

  // One error line on stderr, containing every phrase, and exit 1.
  static void ExpectUserError(const Run& run, const std::vector<std::string>& phrases) {
    EXPECT_EQ(run.status, 1) << run.err;
    ASSERT_FALSE(run.err.empty());
    EXPECT_EQ(run.err.find('\n'), run.err.size() - 1) << "more than one line:\n" << run.err;
    EXPECT_EQ(run.err.rfind("diffeoflow: error: ", 0), 0u) << run.err;
    for (const auto& phrase : phrases) EXPECT_NE(run.err.find(phrase), std::string::npos) << phrase << " in " << run.err;
  }

  fs::path dir_;
};

// Sizes and counts from flags are range-checked before anything is
// allocated (std::bad_alloc on a Ceres thread aborted; the MLP constructor
// segfaulted), and never wrap (2^32 + 50 features gave 50).
TEST_F(HardeningTest, FlagSizesAreRangeChecked) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--steps 1000000000 --iterations 2 --features 50", "--steps: key 'steps': expected an integer in [1, 4096]"},
      {"--field mlp --mlp-hidden 1000000000", "key 'mlp_hidden': expected an integer in [1, 4096]"},
      {"--features 4294967346", "key 'features': expected an integer in [1, 20000], got '4294967346'"},
      {"--steps 4294967297", "key 'steps'"},
      {"--threads 4294967297", "key 'threads'"},
      {"--seed -1", "key 'seed'"},
      {"--horizon 1e300", "key 'horizon'"},
      {"--certify-resolution 100000", "key 'certify_resolution'"},
  };
  for (const auto& [flags, phrase] : cases) {
    SCOPED_TRACE(flags);
    ExpectUserError(Cli("fit --out " + Path("m.json") + " " + flags), {phrase});
    EXPECT_FALSE(fs::exists(Path("m.json")));
  }
}

// The same keys in a TOML file name the file.
TEST_F(HardeningTest, ConfigSizesAreRangeChecked) {
  for (const std::string line : {"steps = 4294967297", "threads = 4294967297", "features = 4294967346"}) {
    SCOPED_TRACE(line);
    Write("config.toml", line + "\n");
    ExpectUserError(Cli("fit --out " + Path("m.json") + " --config " + Path("config.toml")),
                    {Path("config.toml") + ": key '" + line.substr(0, line.find(' ')) + "'"});
  }
}

// Sizes in a model file: checked before the field is built (a layer of 1e9
// segfaulted), integers never wrap, and deep nesting is refused before a
// recursive copy overflows the stack.
TEST_F(HardeningTest, ModelFileSizesAreChecked) {
  nlohmann::json mlp = ModelJson();
  mlp["field"] = {{"type", "mlp"}, {"layers", {2, 1e9, 2}}, {"seed", 1}, {"weights", {0.0}}};
  nlohmann::json steps = ModelJson();
  steps["flow"]["steps"] = 4294967297LL;
  nlohmann::json features = ModelJson();
  features["field"]["beta"] = std::vector<double>(30000, 0.0);
  std::string deep = ModelJson().dump();
  deep.replace(deep.find("\"provenance\":{}"), 15,
               "\"provenance\":" + std::string(1000000, '[') + std::string(1000000, ']'));
  const std::vector<std::pair<std::string, std::string>> cases = {
      {mlp.dump(), "key 'field.layers[1]': expected an integer in [1, 4096]"},
      {steps.dump(), "key 'flow.steps': expected an integer in [1, 4096], got 4294967297"},
      {features.dump(), "key 'field.beta': expected at most 20000 numbers"},
      {deep, "nested deeper than 64 levels"},
      // Found by fuzz_model_file: the JSON parser's out_of_range escaped.
      {"{\"format\": 1e999}", "not a valid JSON file (number overflow"},
  };
  for (const auto& [text, phrase] : cases) {
    SCOPED_TRACE(phrase);
    Write("model.json", text);
    ExpectUserError(Cli("eval " + Path("model.json") + " --no-certify"), {Path("model.json") + ": ", phrase});
    ExpectUserError(Cli("certify " + Path("model.json")), {Path("model.json") + ": ", phrase});
  }
}

// merge took the model path from the point file: "../victim.txt" copied
// the source's neighbour over the output's neighbour.
TEST_F(HardeningTest, MergeWritesOnlyInsideItsOutput) {
  const std::string key(64, 'a');
  fs::create_directories(Path("a/src/points"));
  fs::create_directories(Path("a/src/models"));
  fs::create_directories(Path("b"));
  Write("a/victim.txt", "attacker's bytes\n");
  Write("b/victim.txt", "precious\n");
  const nlohmann::json point = {{"format", "diffeoflow-sweep-point-1"}, {"key", key},
                                {"status", "ok"}, {"study", "s"}, {"index", 0},
                                {"config", nlohmann::json::object()}, {"model_file", "../victim.txt"}};
  Write("a/src/points/" + key + ".json", point.dump());
  Write("a/src/models/" + key + ".json", ModelJson().dump());
  const Run run = Cli("merge " + Path("a/src") + " --out " + Path("b/merged"));
  EXPECT_EQ(run.status, 0) << run.err;
  EXPECT_EQ(ReadFile(Path("b/victim.txt")), "precious\n");
  EXPECT_EQ(ReadFile(Path("a/victim.txt")), "attacker's bytes\n");
  // The model is copied where the key says, inside the output.
  EXPECT_EQ(ReadFile(Path("b/merged/models/" + key + ".json")), ModelJson().dump());
  EXPECT_TRUE(fs::exists(Path("b/merged/points/" + key + ".json")));
}

// An output that exists and is not a regular file is refused, not replaced
// by the rename (a device node, a FIFO), before any work.
TEST_F(HardeningTest, OutputsAreOnlyRegularFiles) {
  ASSERT_EQ(::mkfifo(Path("fifo").c_str(), 0600), 0);
  Write("model.json", ModelJson().dump());
  ExpectUserError(Cli("fit --out " + Path("fifo") + kFastFit), {Path("fifo") + ": not a regular file"});
  ExpectUserError(Cli("fit --out /dev/full" + std::string(kFastFit)), {"/dev/full: not a regular file"});
  ExpectUserError(Cli("certify " + Path("model.json") + " --json " + Path("fifo")),
                  {Path("fifo") + ": not a regular file"});
  ExpectUserError(Cli("eval " + Path("model.json") + " --no-certify --json " + Path("fifo")),
                  {Path("fifo") + ": not a regular file"});
  struct stat info {};
  ASSERT_EQ(::stat(Path("fifo").c_str(), &info), 0);
  EXPECT_TRUE(S_ISFIFO(info.st_mode));
}

// A FIFO as data, config, model, study or table never returned.
TEST_F(HardeningTest, FifoInputsDoNotHang) {
  ASSERT_EQ(::mkfifo(Path("fifo").c_str(), 0600), 0);
  fs::create_directories(Path("data"));
  ASSERT_EQ(::mkfifo(Path("data/Angle.mat").c_str(), 0600), 0);
  const std::string fifo = Path("fifo");
  const std::vector<std::string> commands = {
      "fit --out " + Path("m.json") + " --config " + fifo,
      "fit --out " + Path("m.json") + " --shape Angle --data " + Path("data") + kFastFit,
      "data --shape Angle --data " + Path("data") + " --csv " + Path("x.csv"),
      "eval " + fifo + " --no-certify",
      "certify " + fifo,
      "sweep " + fifo + " --dry-run",
  };
  for (const auto& command : commands) {
    SCOPED_TRACE(command);
    ExpectUserError(Cli(command, 20), {"not a regular file"});
  }
}

// Stored point files with the wrong types were JSON library errors that
// aborted the sweep; a /dev/zero link was read until memory ran out.
TEST_F(HardeningTest, BadPointFilesAreRerunOrRefused) {
  Write("study.toml", testing::kSmallRidgeStudy);
  const Run first = Cli("sweep " + Path("study.toml") + " --out " + Path("out"));
  ASSERT_EQ(first.status, 0) << first.err;
  std::vector<fs::path> points;
  for (const auto& entry : fs::directory_iterator(Path("out/points"))) points.push_back(entry.path());
  ASSERT_EQ(points.size(), 4u);
  std::sort(points.begin(), points.end());
  const std::string original = ReadFile(points[0]);
  nlohmann::json bad = nlohmann::json::parse(original);
  bad["index"] = "zero";
  bad["study"] = 7;
  std::ofstream(points[0]) << bad.dump();
  const Run rerun = Cli("sweep " + Path("study.toml") + " --out " + Path("out"));
  EXPECT_EQ(rerun.status, 0) << rerun.err;
  EXPECT_NE(rerun.err.find("1 to run"), std::string::npos) << rerun.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFile(points[0]))["index"], nlohmann::json::parse(original)["index"]);
  const Run merged = Cli("merge " + Path("out") + " --out " + Path("merged"));
  EXPECT_EQ(merged.status, 0) << merged.err;

  fs::remove(points[1]);
  fs::create_symlink("/dev/zero", points[1]);
  const Run zero = Cli("sweep " + Path("study.toml") + " --out " + Path("out"), 30);
  EXPECT_EQ(zero.status, 1) << zero.err;
  // The sweep's progress lines come first; the error is the last line.
  const std::string last = zero.err.substr(zero.err.rfind('\n', zero.err.size() - 2) + 1);
  EXPECT_EQ(last.rfind("diffeoflow: error: " + points[1].string() + ": not a regular file", 0), 0u) << zero.err;
  EXPECT_TRUE(fs::is_symlink(points[1]));
}

// A grid's point count is checked before the points are made (1000 x 1000
// took 100 s and 837 MB for --dry-run; 65536^2 grew without bound).
TEST_F(HardeningTest, StudyGridsAreCapped) {
  std::string features, widths;
  for (int i = 1; i <= 65536; ++i) features += (i > 1 ? ", " : "") + std::to_string(i % 1000 + 1);
  for (int i = 1; i <= 65536; ++i) widths += (i > 1 ? ", " : "") + std::to_string(i) + ".0";
  Write("study.toml", "[grid]\nfeatures = [" + features + "]\nwidth = [" + widths + "]\n");
  ExpectUserError(Cli("sweep " + Path("study.toml") + " --dry-run", 20),
                  {Path("study.toml") + ": [grid]: 1 shapes x 1 seeds x 65536 features x 65536 width",
                   "more than the limit of 100000"});
}

// Bad table options are refused before any point runs; merge of a missing
// folder does not create it.
TEST_F(HardeningTest, TableOptionsAndFoldersAreCheckedFirst) {
  Write("study.toml", testing::kSmallRidgeStudy);
  ExpectUserError(Cli("sweep " + Path("study.toml") + " --out " + Path("out") + " --sort-by bogus"),
                  {"--sort-by: unknown column 'bogus'"});
  ExpectUserError(Cli("sweep " + Path("study.toml") + " --out " + Path("out") + " --verdict fine"),
                  {"--verdict: unknown verdict 'fine'"});
  EXPECT_FALSE(fs::exists(Path("out")));
  ExpectUserError(Cli("merge " + Path("missing")), {Path("missing") + ": not a sweep folder"});
  EXPECT_FALSE(fs::exists(Path("missing")));
  ExpectUserError(Cli("merge " + Path("missing") + " --out " + Path("merged")), {"not a sweep folder"});
  EXPECT_FALSE(fs::exists(Path("merged")));
}

// eval --json MODEL overwrote the model; a failed eval left its first file.
TEST_F(HardeningTest, EvalWritesAllOutputsOrNone) {
  Write("model.json", ModelJson().dump());
  const std::string model = ReadFile(Path("model.json"));
  ExpectUserError(Cli("eval " + Path("model.json") + " --no-certify --json " + Path("model.json")),
                  {"is the model file"});
  EXPECT_EQ(ReadFile(Path("model.json")), model);
  ExpectUserError(Cli("eval " + Path("model.json") + " --no-certify --json " + Path("report.json") +
                      " --rollouts " + Path("no/such/folder/rollouts.csv")),
                  {Path("no/such/folder/rollouts.csv")});
  EXPECT_FALSE(fs::exists(Path("report.json")));
  for (const auto& entry : fs::directory_iterator(dir_)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();
  }
  // And together they are written.
  const Run ok = Cli("eval " + Path("model.json") + " --no-certify --json " + Path("report.json") +
                     " --rollouts " + Path("rollouts.csv"));
  EXPECT_EQ(ok.status, 0) << ok.err;
  EXPECT_TRUE(fs::exists(Path("report.json")));
  EXPECT_TRUE(fs::exists(Path("rollouts.csv")));
}

// LM went on from a failed ridge warm start (its zero weights) and wrote a
// model that certified trivially (issue: --horizon 1e300).
TEST_F(HardeningTest, AFailedWarmStartWritesNoModel) {
  ExpectUserError(Cli("fit --out " + Path("m.json") +
                      " --ridge-lambda 0 --smoothness-weight 0 --features 20 --width 1e-300 --iterations 1"
                      " --certify-resolution 11 --threads 1"),
                  {"the ridge warm start failed", "no model written"});
  EXPECT_FALSE(fs::exists(Path("m.json")));
}

// An output naming the data file it was made from is refused (data --csv
// onto the .mat replaced the dataset).
TEST_F(HardeningTest, OutputsNeverReplaceTheDataFile) {
  fs::create_directories(Path("data"));
  fs::copy_file(fs::path(DIFFEOFLOW_TEST_DATA_DIR) / "Angle.mat", Path("data/Angle.mat"));
  const std::string original = ReadFile(Path("data/Angle.mat"));
  ExpectUserError(Cli("data --shape Angle --data " + Path("data") + " --csv " + Path("data/Angle.mat")),
                  {Path("data/Angle.mat") + ": is the data file"});
  EXPECT_EQ(ReadFile(Path("data/Angle.mat")), original);
}

// RK4 rollouts of rollout time / dt steps: 5e7 / 0.02 wrapped the int step
// count, and a model `checked` at 4e7 came out `violated` at 5e7 (A = I
// here, so the time in time constants is the time).
TEST_F(HardeningTest, CertificateRolloutCountsAreChecked) {
  Write("model.json", ModelJson().dump());
  const std::string certify = "certify " + Path("model.json") + " --resolution 5 --rollout rk4";
  ExpectUserError(Cli(certify + " --time-constants 5e7"),
                  {"rollout time / dt = 2.5e+09 RK4 steps per rollout", "more than the limit of 1e8"});
  // Continuation needs no step count: any rollout time works, with one verdict.
  const Run short_run = Cli("certify " + Path("model.json") + " --resolution 5 --time-constants 4e7");
  const Run long_run = Cli("certify " + Path("model.json") + " --resolution 5 --time-constants 5e7");
  EXPECT_EQ(short_run.status, long_run.status);
  EXPECT_EQ(short_run.out.substr(0, short_run.out.find('\n')), long_run.out.substr(0, long_run.out.find('\n')));
}

// A model of another dimension than its shape's data was reported in the
// metrics' internal names ("TimeAlignedRmse: reference is 2 x 200 ...").
TEST_F(HardeningTest, ModelAndDataDimensionsMustAgree) {
  nlohmann::json model = ModelJson();
  model["dim"] = 3;
  model["field"] = {{"type", "mlp"}, {"layers", {3, 4, 3}}, {"seed", 1},
                    {"weights", std::vector<double>(4 * 4 + 3 * 5, 0.01)}};
  model["goal"] = {0.0, 0.0, 0.0};
  model["normalisation"] = {{"min", {-1.0, -1.0, -1.0}}, {"max", {1.0, 1.0, 1.0}}};
  model["latent"] = {{"learnable", false}, {"eps", 0.0}, {"L", {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}}}};
  Write("model.json", model.dump());
  ExpectUserError(Cli("eval " + Path("model.json") + " --no-certify"),
                  {"the model has dimension d = 3 but the demonstrations of 'synthetic'", "have d = 2"});
}

// CLI11's own errors were two lines with exit codes 105-114.
TEST_F(HardeningTest, ParseErrorsAreOneLineAndExitOne) {
  ExpectUserError(Cli("fit --out " + Path("m.json") + " --bogus 1"), {"--bogus"});
  ExpectUserError(Cli("eval"), {"model"});
  ExpectUserError(Cli(""), {"subcommand"});
  ExpectUserError(Cli("certify " + Path("absent.json")), {"absent.json"});
  ExpectUserError(Cli("sweep " + Path("absent.toml") + " --jobs 0"), {"absent.toml"});
  const Run help = Cli("fit --help");
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.out.find("--features"), std::string::npos);
}

}  // namespace
}  // namespace diffeoflow
