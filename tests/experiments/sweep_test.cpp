// Studies and sweeps: grid expansion, config errors, point keys, resuming,
// killed runs, shards merged against one run, reproducibility, tables and
// the verdict filter. Every sweep here runs closed-form ridge fits on the
// embedded synthetic shape (well under a second per point).
#include "experiments/sweeps/sweep.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <thread>

#include "experiments/fitting/provenance.hpp"
#include "integrators/base/errors.hpp"
#include "problems/model/model.hpp"
#include "tests/support/sweep_fixtures.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::ReadFile;
using testing::Shell;

constexpr const char* kSmallStudy = testing::kSmallRidgeStudy;

// tests/experiments/sweep_test.cpp -> the repository root.
const fs::path kRepository = fs::path(__FILE__).parent_path().parent_path().parent_path();

class SweepTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("diffeoflow_sweep_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::string Write(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name)) << text;
    return Path(name);
  }

  SweepReport Sweep(const std::string& text, const std::string& out, int jobs = 1,
                    ShardSpec shard = {}) const {
    SweepOptions options;
    options.out_dir = out;
    options.jobs = jobs;
    options.shard = shard;
    return RunSweep(ParseStudy(text, "small.toml"), text, options, nullptr);
  }

  fs::path dir_;
};

std::string ErrorOf(const std::string& text, const std::string& source = "bad.toml") {
  try {
    ParseStudy(text, source).Expand();
  } catch (const InputError& error) {
    return error.what();
  }
  return "";
}

std::vector<fs::path> PointFiles(const fs::path& out) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(out / "points")) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  return files;
}

TEST(SweepStudyTest, ExpandsShapesTimesGridInFileOrderTimesSeeds) {
  // width is listed before features, so it turns slower although toml++
  // iterates keys in sorted order.
  const Study study = ParseStudy(R"(
shapes = ["synthetic", "Angle"]
seeds = [7, 8, 9]
solver = "lm"
[grid]
width = [5.0, 10.0]
features = [20, 40]
)", "order.toml");
  EXPECT_EQ(study.name, "order");
  ASSERT_EQ(study.NumPoints(), 2 * 2 * 2 * 3);
  const std::vector<StudyPoint> points = study.Expand();
  ASSERT_EQ(points.size(), 24u);
  std::set<std::string> keys;
  for (size_t i = 0; i < points.size(); ++i) {
    const StudyPoint& p = points[i];
    EXPECT_EQ(p.index, static_cast<int>(i));
    const size_t seed = i % 3, features = (i / 3) % 2, width = (i / 6) % 2, shape = i / 12;
    EXPECT_EQ(p.config.seed, 7 + seed) << i;
    EXPECT_EQ(p.config.features, features == 0 ? 20 : 40) << i;
    EXPECT_EQ(p.config.width, width == 0 ? 5.0 : 10.0) << i;
    EXPECT_EQ(p.config.shape, shape == 0 ? "synthetic" : "Angle") << i;
    EXPECT_EQ(p.config.solver, SolverType::kLevenbergMarquardt);  // fixed keys reach every point
    keys.insert(p.key);
  }
  EXPECT_EQ(keys.size(), points.size());
}

TEST(SweepStudyTest, WithoutAGridAndListsItIsOnePoint) {
  const Study study = ParseStudy("shape = \"synthetic\"\nseed = 4\n", "one.toml");
  const auto points = study.Expand();
  ASSERT_EQ(points.size(), 1u);
  EXPECT_EQ(points[0].config.seed, 4u);
}

TEST(SweepStudyTest, ListValuedKeysTakeArraysOfArrays) {
  const auto points =
      ParseStudy("[grid]\nmlp_hidden = [[50, 50], [20]]\n", "mlp.toml").Expand();
  ASSERT_EQ(points.size(), 2u);
  EXPECT_EQ(points[0].config.mlp_hidden, (std::vector<int>{50, 50}));
  EXPECT_EQ(points[1].config.mlp_hidden, (std::vector<int>{20}));
}

TEST(SweepStudyTest, PointKeyIsTheHashOfTheCanonicalConfigAndCodeVersion) {
  const auto points = ParseStudy(kSmallStudy, "small.toml").Expand();
  const FitConfig& config = points[0].config;
  EXPECT_EQ(points[0].key, Sha256(CanonicalPointConfig(config).dump() + "\n" + CodeVersion()));
  EXPECT_NE(PointKey(config, "v1"), PointKey(config, "v2"));
  FitConfig other = config;
  other.SetKey("width", "61");
  EXPECT_NE(PointKey(config, "v1"), PointKey(other, "v1"));
  // The data folder is where the files are, not what they are.
  other = config;
  other.SetKey("data", "/somewhere/else");
  EXPECT_EQ(PointKey(config, "v1"), PointKey(other, "v1"));
}

TEST(SweepStudyTest, ErrorsNameTheFileAndTheKey) {
  auto expect = [](const std::string& text, std::vector<std::string> fragments) {
    const std::string error = ErrorOf(text);
    ASSERT_FALSE(error.empty()) << text;
    for (const auto& fragment : fragments) {
      EXPECT_NE(error.find(fragment), std::string::npos) << "'" << error << "' lacks " << fragment;
    }
  };
  expect("widht = 3\n", {"bad.toml", "unknown key 'widht'"});
  expect("[grid]\nfeaturs = [1, 2]\n", {"bad.toml", "[grid]", "unknown key 'featurs'"});
  expect("[grid]\nfeatures = [10, 0]\n", {"bad.toml", "'features'", "'0'"});
  expect("[grid]\nfeatures = 10\n", {"bad.toml", "'features'", "array"});
  expect("[grid]\nfeatures = []\n", {"bad.toml", "'features'", "non-empty"});
  expect("[grid]\nseed = [1, 2]\n", {"bad.toml", "seeds = [...]"});
  expect("width = 2\n[grid]\nwidth = [1.0, 2.0]\n", {"bad.toml", "'width'", "both"});
  expect("shapes = [\"Angel\"]\n", {"bad.toml", "'shapes'", "Angel"});
  expect("seeds = [-1]\n", {"bad.toml", "'seeds'"});
  expect("shape = \"Angle\"\nshapes = [\"Angle\"]\n", {"bad.toml", "shape or shapes"});
  expect("width = [\n", {"bad.toml", "line"});
  // A combination FitConfig::Validate rejects names the point.
  expect("solver = \"ridge\"\nloss = \"latent\"\nsteps = 1\n[grid]\nintegrator = [\"euler\", \"rk4\"]\n",
         {"bad.toml", "point 1", "integrator=rk4", "ridge"});
}

TEST(SweepStudyTest, EveryCommittedConfigParsesAndExpands) {
  int configs = 0;
  for (const auto& entry : fs::directory_iterator(kRepository / "experiments" / "configs")) {
    if (entry.path().extension() != ".toml") continue;
    ++configs;
    const Study study = LoadStudy(entry.path().string());
    EXPECT_EQ(static_cast<int>(study.Expand().size()), study.NumPoints()) << entry.path();
    EXPECT_GT(study.NumPoints(), 0) << entry.path();
  }
  EXPECT_GE(configs, 2);
  EXPECT_EQ(LoadStudy((kRepository / "experiments/configs/smoke.toml").string()).NumPoints(), 8);
}

TEST(SweepStudyTest, ShardsPartitionThePoints) {
  EXPECT_THROW(ShardSpec::Parse("2/2"), InputError);
  EXPECT_THROW(ShardSpec::Parse("1"), InputError);
  EXPECT_THROW(ShardSpec::Parse("a/3"), InputError);
  EXPECT_THROW(ShardSpec::Parse("0/0"), InputError);
  const ShardSpec shard = ShardSpec::Parse("1/3");
  EXPECT_EQ(shard.index, 1);
  EXPECT_EQ(shard.count, 3);
  int covered = 0;
  for (int i = 0; i < 10; ++i) {
    int owners = 0;
    for (int s = 0; s < 3; ++s) owners += ShardSpec{s, 3}.Contains(i);
    EXPECT_EQ(owners, 1) << i;
    covered += owners;
  }
  EXPECT_EQ(covered, 10);
}

TEST(SweepTableTest, CsvRoundTripsQuotesCommasAndNewlines) {
  Table table;
  table.columns = {"a", "b,c", "d"};
  table.rows = {{"1", "50,50", "say \"hi\""}, {"", "two\nlines", "x"}};
  const Table parsed = ParseCsv(FormatCsv(table), "t.csv");
  EXPECT_EQ(parsed.columns, table.columns);
  EXPECT_EQ(parsed.rows, table.rows);
  EXPECT_THROW(ParseCsv("a,b\n1\n", "short.csv"), InputError);
}

TEST(SweepTableTest, ProgressShowsDoneTotalElapsedAndEta) {
  // 3 run in 6 s: 2 s each, 7 left: 14 s.
  EXPECT_EQ(FormatProgress(3, 10, 0, 3, 7, 6.0), "3/10 done, elapsed 0:00:06, ETA 0:00:14");
  EXPECT_EQ(FormatProgress(5, 10, 1, 0, 5, 1.0), "5/10 done, 1 failed, elapsed 0:00:01, ETA ?");
  EXPECT_EQ(FormatProgress(10, 10, 0, 4, 0, 3725.0), "10/10 done, elapsed 1:02:05, ETA 0:00:00");
}

nlohmann::json FakeResult(int index, const std::string& verdict, double rmse) {
  nlohmann::json result = {{"format", kSweepPointFormat},
                           {"key", "k" + std::to_string(index)},
                           {"study", "fake"},
                           {"index", index},
                           {"status", "ok"},
                           {"config", FitConfig().ToJson()},
                           {"evaluation", {{"mean", {{"rmse", rmse}}}}}};
  if (!verdict.empty()) result["verdict"] = verdict;
  return result;
}

TEST(SweepTableTest, FiltersByVerdictAndSortsByAColumn) {
  const Table table = BuildTable({FakeResult(3, "violated", 0.1), FakeResult(0, "certified", 0.3),
                                  FakeResult(1, "", 0.05), FakeResult(2, "checked", 0.2)});
  const int index = table.Column("index"), verdict = table.Column("verdict");
  ASSERT_GE(index, 0);
  ASSERT_GE(verdict, 0);
  // Rows come in point order whatever the input order; no verdict is "none".
  std::vector<std::string> order;
  for (const auto& row : table.rows) order.push_back(row[index] + ":" + row[verdict]);
  EXPECT_EQ(order, (std::vector<std::string>{"0:certified", "1:none", "2:checked", "3:violated"}));

  TableOptions options;
  options.verdicts = {"certified", "checked"};
  options.sort_by = "rmse";
  Table kept = FilterAndSortTable(table, options);
  ASSERT_EQ(kept.rows.size(), 2u);
  EXPECT_EQ(kept.rows[0][verdict], "checked");  // rmse 0.2 < 0.3
  EXPECT_EQ(kept.rows[1][verdict], "certified");
  options.descending = true;
  kept = FilterAndSortTable(table, options);
  EXPECT_EQ(kept.rows[0][verdict], "certified");

  options = {};
  options.sort_by = "rmse";
  kept = FilterAndSortTable(table, options);
  order.clear();
  for (const auto& row : kept.rows) order.push_back(row[index]);
  EXPECT_EQ(order, (std::vector<std::string>{"1", "3", "2", "0"}));

  options = {};
  options.verdicts = {"none"};
  EXPECT_EQ(FilterAndSortTable(table, options).rows.size(), 1u);
  options.verdicts = {"proven"};
  EXPECT_THROW(FilterAndSortTable(table, options), InputError);
  options = {};
  options.sort_by = "no_such_column";
  EXPECT_THROW(FilterAndSortTable(table, options), InputError);
}

TEST(SweepTableTest, CompareTablesIgnoresTimesButNotNumbers) {
  const Table table = BuildTable({FakeResult(0, "", 0.3), FakeResult(1, "", 0.1)});
  Table other = table;
  other.rows[0][other.Column("point_seconds")] = "12.5";
  other.rows[1][other.Column("code_version")] = "elsewhere";
  EXPECT_TRUE(CompareTables(table, other).empty());
  other.rows[1][other.Column("rmse")] = "0.10000000000000002";
  const auto differences = CompareTables(table, other);
  ASSERT_EQ(differences.size(), 1u);
  EXPECT_NE(differences[0].find("rmse"), std::string::npos);
  other.rows.pop_back();
  EXPECT_FALSE(CompareTables(table, other).empty());
}

TEST(SweepTableTest, ColumnsNewerThanTheReferenceAreDefaultKeysOrMetrics) {
  const Table table = BuildTable({FakeResult(0, "", 0.3), FakeResult(1, "", 0.1)});
  auto without = [](Table t, const std::string& column) {
    const int c = t.Column(column);
    t.columns.erase(t.columns.begin() + c);
    for (auto& row : t.rows) row.erase(row.begin() + c);
    return t;
  };
  // A reference made before the key existed: the table must hold the value
  // that did what the code did then (0, no trajectory term), not today's
  // default (3 for this RFF + LM + velocity config).
  const Table older = without(table, "trajectory_weight");
  ASSERT_EQ(table.rows[0][table.Column("trajectory_weight")], "3");
  Table neutral = table;
  for (auto& row : neutral.rows) row[neutral.Column("trajectory_weight")] = "0";
  EXPECT_TRUE(CompareTables(neutral, older).empty());
  EXPECT_EQ(CompareTables(table, older).size(), table.rows.size());
  Table changed = neutral;
  changed.rows[1][changed.Column("trajectory_weight")] = "2";
  const auto differences = CompareTables(changed, older);
  ASSERT_EQ(differences.size(), 1u);
  EXPECT_NE(differences[0].find("trajectory_weight"), std::string::npos);
  // goal_weight likewise: 0 before the key existed, 50 by default now for
  // this config.
  ASSERT_EQ(table.rows[0][table.Column("goal_weight")], "50");
  const Table before_goal = without(table, "goal_weight");
  EXPECT_EQ(CompareTables(table, before_goal).size(), table.rows.size());
  Table goal_neutral = table;
  for (auto& row : goal_neutral.rows) row[goal_neutral.Column("goal_weight")] = "0";
  EXPECT_TRUE(CompareTables(goal_neutral, before_goal).empty());
  // An empty cell of a key column: that row of the reference predates the
  // key (merged with newer rows), and the same neutral value is expected.
  Table row_before_goal = table;
  row_before_goal.rows[1][row_before_goal.Column("goal_weight")] = "";
  const auto goal_differences = CompareTables(table, row_before_goal);
  ASSERT_EQ(goal_differences.size(), 1u);
  EXPECT_NE(goal_differences[0].find("row 2, goal_weight: '50', where the reference's row "
                                     "predates the key (default '0')"),
            std::string::npos)
      << goal_differences[0];
  Table goal_neutral_row = table;
  goal_neutral_row.rows[1][goal_neutral_row.Column("goal_weight")] = "0";
  EXPECT_TRUE(CompareTables(goal_neutral_row, row_before_goal).empty());
  // An empty metric cell is compared as it is.
  Table no_rmse = table;
  no_rmse.rows[0][no_rmse.Column("rmse")] = "";
  EXPECT_EQ(CompareTables(table, no_rmse).size(), 1u);
  // A metric the reference predates has nothing to compare with; one the
  // reference has and the table lacks is a difference.
  changed = neutral;
  changed.rows[0][changed.Column("speed_ratio")] = "1.5";
  EXPECT_TRUE(CompareTables(changed, without(neutral, "speed_ratio")).empty());
  EXPECT_EQ(CompareTables(without(table, "rmse"), table).size(), 1u);
  // So is a key the table lacks.
  EXPECT_EQ(CompareTables(older, table).size(), 1u);
}

TEST_F(SweepTest, WritesOneResultPerPointAndTheTables) {
  const std::string out = Path("out");
  const SweepReport report = Sweep(kSmallStudy, out);
  EXPECT_EQ(report.total, 4);
  EXPECT_EQ(report.ran, 4);
  EXPECT_EQ(report.failed, 0);
  ASSERT_EQ(PointFiles(out).size(), 4u);
  for (const auto& file : PointFiles(out)) {
    const auto result = ReadPointResult(file.string(), file.stem().string());
    ASSERT_TRUE(result.has_value()) << file;
    EXPECT_EQ((*result)["status"], "ok") << (*result)["error"];
    EXPECT_EQ((*result)["code_version"], CodeVersion());
    EXPECT_TRUE((*result)["machine"].contains("host"));
    EXPECT_EQ((*result)["evaluation"]["per_demo"].size(), 7u);  // synthetic: 7 demos
    EXPECT_TRUE((*result)["fit_summary"].contains("final_cost"));
  }
  const Table table = ParseCsv(ReadFile(fs::path(out) / "table.csv"), "table.csv");
  ASSERT_EQ(table.rows.size(), 4u);
  for (const char* column : {"shape", "features", "seed", "rmse", "dtw", "swept_error_area",
                             "final_distance", "verdict", "fit_termination", "fit_seconds",
                             "code_version", "host"}) {
    EXPECT_GE(table.Column(column), 0) << column;
  }
  EXPECT_EQ(table.Column("data"), -1);
  const std::set<std::string> verdicts = {"certified", "checked", "violated", "none"};
  for (size_t r = 0; r < 4; ++r) {
    const auto& row = table.rows[r];
    EXPECT_EQ(row[table.Column("index")], std::to_string(r));
    EXPECT_EQ(row[table.Column("features")], r < 2 ? "20" : "40");
    EXPECT_EQ(row[table.Column("seed")], r % 2 == 0 ? "1" : "2");
    EXPECT_EQ(verdicts.count(row[table.Column("verdict")]), 1u);
    // A ridge fit of the synthetic problem follows it closely (measured
    // ~1e-3 at m = 20); 0.05 only excludes a broken pipeline.
    EXPECT_LT(std::stod(row[table.Column("rmse")]), 0.05);
  }
  const std::string md = ReadFile(fs::path(out) / "table.md");
  EXPECT_NE(md.find("| index | shape | features | seed |"), std::string::npos) << md;
  EXPECT_NE(md.find("`solver = ridge`"), std::string::npos) << md;
  EXPECT_EQ(ReadFile(fs::path(out) / "config.toml"), kSmallStudy);
}

TEST_F(SweepTest, ResumeSkipsFinishedPointsAndRedoesBrokenOnes) {
  const std::string out = Path("out");
  Sweep(kSmallStudy, out);
  const auto files = PointFiles(out);
  ASSERT_EQ(files.size(), 4u);
  std::vector<std::string> contents;
  for (const auto& file : files) contents.push_back(ReadFile(file));

  // Nothing to do: every point is skipped and its file left as it was
  // (bytes include the creation time and timings, so a rerun would differ).
  SweepReport again = Sweep(kSmallStudy, out);
  EXPECT_EQ(again.skipped, 4);
  EXPECT_EQ(again.ran, 0);
  for (size_t i = 0; i < files.size(); ++i) EXPECT_EQ(ReadFile(files[i]), contents[i]);

  // What a kill leaves behind: a stray temporary (a write in progress), a
  // result file cut short (not written by this code, but a copy gone wrong),
  // and a point never started (file missing).
  const std::string stray = files[0].string() + ".tmp-99999";
  std::ofstream(stray) << contents[0].substr(0, 50);
  std::ofstream(files[1], std::ios::trunc) << contents[1].substr(0, contents[1].size() / 2);
  fs::remove(files[2]);
  again = Sweep(kSmallStudy, out);
  EXPECT_EQ(again.skipped, 2);
  EXPECT_EQ(again.ran, 2);
  EXPECT_EQ(ReadFile(files[0]), contents[0]);
  EXPECT_EQ(ReadFile(files[3]), contents[3]);
  for (const auto& file : {files[1], files[2]}) {
    EXPECT_TRUE(ReadPointResult(file.string(), file.stem().string()).has_value()) << file;
  }
  EXPECT_EQ(again.table.rows.size(), 4u);
  std::ostringstream warnings;
  EXPECT_EQ(ReadResults(out, &warnings).size(), 4u);
  EXPECT_NE(warnings.str().find(".tmp-99999"), std::string::npos);
}

TEST_F(SweepTest, FailingPointsAreRecordedNotFatal) {
  // An LM fit warm-started from a model file that does not exist fails in
  // RunFit (InputError), after the study itself was accepted.
  const std::string lm_study = R"(
shapes = ["synthetic"]
loss = "latent"
integrator = "euler"
steps = 1
iterations = 2
threads = 1
features = 20
[grid]
warm_start = ["ridge", "/nonexistent/model.json"]
)";
  const std::string out = Path("out");
  SweepReport report = Sweep(lm_study, out);
  EXPECT_EQ(report.ran, 2);
  EXPECT_EQ(report.failed, 1);
  const Table& table = report.table;
  ASSERT_EQ(table.rows.size(), 2u);
  EXPECT_EQ(table.rows[0][table.Column("status")], "ok");
  EXPECT_EQ(table.rows[1][table.Column("status")], "failed");
  EXPECT_NE(table.rows[1][table.Column("error")].find("/nonexistent/model.json"), std::string::npos);
  EXPECT_EQ(table.rows[1][table.Column("verdict")], "none");
  EXPECT_EQ(table.rows[1][table.Column("rmse")], "");
  // A failed point is kept on restart; --retry-failed runs it again.
  report = Sweep(lm_study, out);
  EXPECT_EQ(report.ran, 0);
  SweepOptions options;
  options.out_dir = out;
  options.retry_failed = true;
  report = RunSweep(ParseStudy(lm_study, "lm.toml"), lm_study, options, nullptr);
  EXPECT_EQ(report.ran, 1);
  EXPECT_EQ(report.failed, 1);
}

TEST_F(SweepTest, ShardsMergedEqualOneRunAndRerunsReproduceIt) {
  const std::string whole = Path("whole");
  Sweep(kSmallStudy, whole);
  const SweepReport first = Sweep(kSmallStudy, Path("shard0"), 1, ShardSpec{0, 2});
  const SweepReport second = Sweep(kSmallStudy, Path("shard1"), 1, ShardSpec{1, 2});
  EXPECT_EQ(first.ran, 2);
  EXPECT_EQ(second.ran, 2);
  EXPECT_EQ(first.table.rows.size(), 2u);  // a shard's own folder holds its half

  const MergeReport merged =
      MergeSweeps({Path("shard0"), Path("shard1")}, Path("merged"), {}, nullptr);
  EXPECT_EQ(merged.points, 4);
  EXPECT_EQ(merged.copied, 4);
  const Table one = ParseCsv(ReadFile(fs::path(whole) / "table.csv"), "whole");
  const Table joined = ParseCsv(ReadFile(fs::path(Path("merged")) / "table.csv"), "merged");
  EXPECT_EQ(CompareTables(one, joined), std::vector<std::string>{});
  // Same code, same configs: the same point keys, so the merged folder is
  // a complete sweep folder that a rerun finds done.
  EXPECT_EQ(one.rows.size(), joined.rows.size());
  for (size_t r = 0; r < one.rows.size(); ++r) {
    EXPECT_EQ(one.rows[r][one.Column("point")], joined.rows[r][joined.Column("point")]);
  }
  EXPECT_EQ(Sweep(kSmallStudy, Path("merged")).skipped, 4);

  // Merging into the first shard's folder, and merging twice, is the same.
  const MergeReport in_place = MergeSweeps({Path("shard0"), Path("shard1")}, Path("shard0"), {}, nullptr);
  EXPECT_EQ(in_place.copied, 2);
  EXPECT_EQ(MergeSweeps({Path("merged"), Path("shard1")}, Path("merged"), {}, nullptr).duplicates, 2);
  EXPECT_EQ(CompareTables(one, ParseCsv(ReadFile(fs::path(Path("shard0")) / "table.csv"), "s0")),
            std::vector<std::string>{});

  // A fresh run, two points at a time, reproduces every number exactly.
  Sweep(kSmallStudy, Path("again"), 2);
  const Table again = ParseCsv(ReadFile(fs::path(Path("again")) / "table.csv"), "again");
  EXPECT_EQ(CompareTables(one, again), std::vector<std::string>{});
}

TEST_F(SweepTest, SavedModelsAreTheFittedModelsAndMergeCopiesThem) {
  const std::string text = "save_models = true\n" + std::string(kSmallStudy);
  Sweep(text, Path("shard0"), 1, ShardSpec{0, 2});
  Sweep(text, Path("shard1"), 1, ShardSpec{1, 2});
  MergeSweeps({Path("shard0"), Path("shard1")}, Path("merged"), {}, nullptr);
  int models = 0;
  for (const auto& file : PointFiles(Path("merged"))) {
    const auto result = ReadPointResult(file.string(), file.stem().string());
    ASSERT_TRUE(result.has_value()) << file;
    const std::string model_file = (*result)["model_file"];
    EXPECT_EQ(model_file, "models/" + file.stem().string() + ".json");
    const Model model = Model::Load((fs::path(Path("merged")) / model_file).string());
    // The saved model is the one that was evaluated: its provenance holds
    // the point's config, and its field the configured size.
    EXPECT_EQ(model.provenance["config"], (*result)["config"]);
    EXPECT_EQ(model.field->NumParameters(),
              2 * std::stoi((*result)["config"]["features"].get<std::string>()));
    ++models;
  }
  EXPECT_EQ(models, 4);
  // A folder whose models were not kept (committed results) still merges.
  fs::remove_all(fs::path(Path("shard1")) / "models");
  const MergeReport without = MergeSweeps({Path("shard1")}, Path("again"), {}, nullptr);
  EXPECT_EQ(without.copied, 2);
  EXPECT_FALSE(fs::exists(fs::path(Path("again")) / "models"));
  // Without the key, no models.
  Sweep(kSmallStudy, Path("plain"));
  EXPECT_FALSE(fs::exists(fs::path(Path("plain")) / "models"));
  for (const auto& file : PointFiles(Path("plain"))) {
    EXPECT_FALSE(ReadPointResult(file.string(), file.stem().string())->contains("model_file"));
  }
}

TEST_F(SweepTest, CommandLineSweepMergeAndCompare) {
  const std::string cli = DIFFEOFLOW_CLI;
  const std::string smoke = (kRepository / "experiments/configs/smoke.toml").string();
  auto [status, output] = Shell(cli + " sweep " + smoke + " --dry-run");
  EXPECT_EQ(status, 0) << output;
  EXPECT_NE(output.find("8 points, 8 in shard 0/1"), std::string::npos) << output;
  EXPECT_NE(output.find("7 "), std::string::npos) << output;

  std::tie(status, output) = Shell(cli + " sweep " + smoke + " --out " + Path("a") + " --jobs 2");
  ASSERT_EQ(status, 0) << output;
  EXPECT_NE(output.find("8 run (0 failed)"), std::string::npos) << output;
  // stderr is not a terminal here: one log line per point, no \r line.
  EXPECT_NE(output.find("point 7 (shape=synthetic features=40 width=10 seed=2): ok"),
            std::string::npos)
      << output;

  for (int shard = 0; shard < 2; ++shard) {
    std::tie(status, output) = Shell(cli + " sweep " + smoke + " --out " + Path("s") + " --shard " +
                                     std::to_string(shard) + "/2");
    ASSERT_EQ(status, 0) << output;
  }
  std::tie(status, output) =
      Shell(cli + " merge " + Path("s") + " --out " + Path("m") + " --compare " + Path("a/table.csv"));
  EXPECT_EQ(status, 0) << output;
  EXPECT_NE(output.find("reproduced"), std::string::npos) << output;

  // The Slurm array script, run as its 3 tasks would be, then its merge.
  const std::string sbatch = (kRepository / "scripts/sweep.sbatch").string();
  for (int task = 0; task < 3; ++task) {
    std::tie(status, output) = Shell("DIFFEOFLOW=" + cli + " SLURM_ARRAY_TASK_ID=" +
                                     std::to_string(task + 5) + " SLURM_ARRAY_TASK_MIN=5" +
                                     " SLURM_ARRAY_TASK_COUNT=3 bash " + sbatch + " " + smoke +
                                     " " + Path("slurm"));
    ASSERT_EQ(status, 0) << output;
    EXPECT_NE(output.find("in shard " + std::to_string(task) + "/3"), std::string::npos) << output;
  }
  std::tie(status, output) = Shell("DIFFEOFLOW=" + cli + " bash " + sbatch + " --merge " + Path("slurm"));
  ASSERT_EQ(status, 0) << output;
  EXPECT_EQ(CompareTables(ParseCsv(ReadFile(Path("a/table.csv")), "a"),
                          ParseCsv(ReadFile(Path("slurm/table.csv")), "slurm")),
            std::vector<std::string>{});

  // Filtered by verdict and sorted: the rows kept are exactly those with
  // the verdicts asked for, largest rmse first.
  const Table all = ParseCsv(ReadFile(Path("a/table.csv")), "a");
  int kept = 0;
  for (const auto& row : all.rows) kept += row[all.Column("verdict")] != "violated";
  std::tie(status, output) = Shell(cli + " merge " + Path("a") + " --out " + Path("f") +
                                   " --verdict certified,checked,none --sort-by rmse --descending");
  EXPECT_EQ(status, 0) << output;
  const Table filtered = ParseCsv(ReadFile(Path("f/table.csv")), "f");
  EXPECT_EQ(static_cast<int>(filtered.rows.size()), kept);
  for (size_t r = 0; r < filtered.rows.size(); ++r) {
    EXPECT_NE(filtered.rows[r][filtered.Column("verdict")], "violated");
    if (r > 0) {
      EXPECT_GE(std::stod(filtered.rows[r - 1][filtered.Column("rmse")]),
                std::stod(filtered.rows[r][filtered.Column("rmse")]));
    }
  }

  // A table that differs is an error naming the cell.
  Table table = ParseCsv(ReadFile(Path("a/table.csv")), "a");
  table.rows[3][table.Column("rmse")] = "1";
  std::ofstream(Path("tampered.csv")) << FormatCsv(table);
  std::tie(status, output) =
      Shell(cli + " merge " + Path("a") + " --out " + Path("g") + " --compare " + Path("tampered.csv"));
  EXPECT_EQ(status, 1) << output;
  EXPECT_NE(output.find("row 4, rmse"), std::string::npos) << output;

  // An unknown key is one error line naming the file and the key.
  const std::string bad = Write("bad.toml", "shapes = [\"synthetic\"]\nfeatures = 20\nwidht = 3\n");
  std::tie(status, output) = Shell(cli + " sweep " + bad + " --out " + Path("b"));
  EXPECT_EQ(status, 1) << output;
  EXPECT_NE(output.find(bad + ": unknown key 'widht'"), std::string::npos) << output;
  EXPECT_FALSE(fs::exists(Path("b")));
}

TEST_F(SweepTest, AKilledSweepLeavesOnlyCompleteResultsAndResumes) {
  const std::string cli = DIFFEOFLOW_CLI;
  const std::string smoke = (kRepository / "experiments/configs/smoke.toml").string();
  const std::string out = Path("killed");
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    ::execl(cli.c_str(), cli.c_str(), "sweep", smoke.c_str(), "--out", out.c_str(), nullptr);
    ::_exit(127);
  }
  // The 8 points take ~2 s: stop it as soon as the first result is there,
  // part way through the second, with no chance to clean up.
  auto finished_points = [&] {
    int n = 0;
    std::error_code error;
    for (const auto& entry : fs::directory_iterator(fs::path(out) / "points", error)) {
      n += entry.path().extension() == ".json";
    }
    return n;
  };
  for (int wait = 0; wait < 1000 && finished_points() == 0; ++wait) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ::kill(child, SIGKILL);
  int status = 0;
  ::waitpid(child, &status, 0);
  int complete = 0;
  if (fs::exists(fs::path(out) / "points")) {
    for (const auto& file : PointFiles(out)) {
      const std::string name = file.filename().string();
      if (name.find(".tmp-") != std::string::npos) continue;  // ignored by readers
      EXPECT_TRUE(ReadPointResult(file.string(), file.stem().string()).has_value()) << file;
      ++complete;
    }
  }
  EXPECT_GE(complete, 1);
  EXPECT_LT(complete, 8) << "the sweep finished before it was killed: nothing was tested";
  auto [resume_status, output] = Shell(cli + " sweep " + smoke + " --out " + out);
  ASSERT_EQ(resume_status, 0) << output;
  EXPECT_NE(output.find(std::to_string(complete) + " already done, " +
                        std::to_string(8 - complete) + " run"),
            std::string::npos)
      << output;
  EXPECT_EQ(ParseCsv(ReadFile(fs::path(out) / "table.csv"), "t").rows.size(), 8u);
}

}  // namespace
}  // namespace diffeoflow
