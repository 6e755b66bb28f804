// The figures of a finished sweep: a tiny ridge sweep on the embedded
// synthetic shape (1 shape x features {20, 40} x seeds {1, 2}, well under a
// second per point) is drawn; PNGs are decoded by libpng (not by cairo,
// which wrote them), and the summary's means are recomputed from the
// sweep's own table.csv.
#include "experiments/study_figures.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>

#include "experiments/sweep.hpp"
#include "integrators/errors.hpp"
#include "tests/support/png_image.hpp"
#include "tests/support/sweep_fixtures.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::CountPixels;
using testing::DecodedPng;
using testing::DecodePng;
using testing::NonWhitePixels;
using testing::ReadFile;
using testing::Shell;

// The small ridge study, models kept.
const std::string kSmallStudy = std::string("save_models = true\n") + testing::kSmallRidgeStudy;


// The first two method colours (figures.cpp's palette): blue 0x1f77b4 and
// orange 0xff7f0e.
int BluePixels(const DecodedPng& png) {
  return CountPixels(png, [](int r, int g, int b) { return r < 60 && g > 90 && g < 140 && b > 150; });
}
int OrangePixels(const DecodedPng& png) {
  return CountPixels(png, [](int r, int g, int b) { return r > 230 && g > 100 && g < 150 && b < 50; });
}

// The cells of the summary.md row whose method is `method` (trimmed), empty
// if there is none.
std::vector<std::string> SummaryRow(const std::string& summary, const std::string& method) {
  std::istringstream lines(summary);
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("| ", 0) != 0) continue;
    std::vector<std::string> cells;
    std::stringstream row(line.substr(1));
    for (std::string cell; std::getline(row, cell, '|');) {
      const size_t b = cell.find_first_not_of(' '), e = cell.find_last_not_of(' ');
      cells.push_back(b == std::string::npos ? "" : cell.substr(b, e - b + 1));
    }
    if (!cells.empty() && cells[0] == method) return cells;
  }
  return {};
}

class StudyFiguresTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("diffeoflow_study_figures_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Runs the study into dir_/name and returns that folder.
  std::string Sweep(const std::string& text, const std::string& name = "sweep") const {
    SweepOptions options;
    options.out_dir = (dir_ / name).string();
    const SweepReport report = RunSweep(ParseStudy(text, "small.toml"), text, options, nullptr);
    EXPECT_EQ(report.failed, 0);
    return options.out_dir;
  }

  fs::path dir_;
};

TEST_F(StudyFiguresTest, WritesEveryFigureAndASummaryRowPerMethod) {
  const std::string sweep = Sweep(kSmallStudy);
  const StudyFigureReport report = WriteStudyFigures(sweep, {});
  // Only features varies (shape and seed never make a method).
  EXPECT_EQ(report.method_keys, (std::vector<std::string>{"features"}));
  EXPECT_EQ(report.methods, (std::vector<std::string>{"features=20", "features=40"}));
  EXPECT_EQ(report.shapes, (std::vector<std::string>{"synthetic"}));
  EXPECT_EQ(report.ok_points, 4);
  EXPECT_EQ(report.left_out_points, 0);
  EXPECT_TRUE(report.missing_models.empty()) << report.missing_models.front();
  const fs::path out = fs::path(sweep) / "figures";
  EXPECT_EQ(report.out_dir, out.string());
  ASSERT_EQ(report.files.size(), 5u);
  for (const std::string& file : report.files) EXPECT_TRUE(fs::is_regular_file(file)) << file;

  // Bar charts: MethodComparison's default size, two coloured bars each.
  for (const char* name : {"rmse.png", "fit_time.png"}) {
    const DecodedPng png = DecodePng((out / name).string());
    ASSERT_TRUE(png.ok) << name << ": " << png.message;
    EXPECT_EQ(png.width, MethodComparison{}.width) << name;
    EXPECT_EQ(png.height, MethodComparison{}.height) << name;
    EXPECT_GT(BluePixels(png), 100) << name;
    EXPECT_GT(OrangePixels(png), 100) << name;
  }
  // Shape grid: 1 row x 2 columns of panels, each with the method's colour
  // (the reproductions) drawn over the grey demonstrations.
  const DecodedPng grid = DecodePng((out / "trajectories.png").string());
  ASSERT_TRUE(grid.ok) << grid.message;
  EXPECT_GT(grid.width, 2 * ShapeGrid{}.panel_size);
  EXPECT_GT(grid.height, ShapeGrid{}.panel_size);
  EXPECT_GT(NonWhitePixels(grid), grid.width * grid.height / 20);
  EXPECT_GT(BluePixels(grid), 100);
  EXPECT_GT(OrangePixels(grid), 100);
  // Cost against time: one panel, so 1 x panel_width by 70 + panel_height.
  const DecodedPng cost = DecodePng((out / "cost_vs_time.png").string());
  ASSERT_TRUE(cost.ok) << cost.message;
  EXPECT_EQ(cost.width, CostVersusTime{}.panel_width);
  EXPECT_EQ(cost.height, 70 + CostVersusTime{}.panel_height);
  EXPECT_GT(BluePixels(cost), 30);
  EXPECT_GT(OrangePixels(cost), 30);

  // summary.md: the mean RMSE per method is the mean of table.csv's rmse
  // column over that method's rows (one shape: the mean over its seeds).
  const Table table = ParseCsv(ReadFile(fs::path(sweep) / "table.csv"), "table.csv");
  const int features = table.Column("features"), rmse = table.Column("rmse");
  ASSERT_GE(features, 0);
  ASSERT_GE(rmse, 0);
  const std::string summary = ReadFile(out / "summary.md");
  for (const std::string value : {"20", "40"}) {
    double sum = 0.0;
    int count = 0;
    for (const auto& row : table.rows) {
      if (row[features] != value) continue;
      sum += std::stod(row[rmse]);
      ++count;
    }
    ASSERT_EQ(count, 2);
    const std::vector<std::string> cells = SummaryRow(summary, "features=" + value);
    ASSERT_EQ(cells.size(), 10u) << summary;
    EXPECT_EQ(cells[1], "1");  // shapes
    EXPECT_EQ(cells[2], "2");  // points
    // The summary prints 4 significant digits: relative error <= 5e-4.
    EXPECT_NEAR(std::stod(cells[3]), sum / count, 6e-4 * sum / count) << summary;
    int verdicts = 0;
    for (int c = 6; c < 10; ++c) verdicts += std::stoi(cells[c]);
    EXPECT_EQ(verdicts, 2);
  }
  // The report holds the same numbers, unrounded.
  ASSERT_EQ(report.summary.size(), 2u);
  EXPECT_EQ(report.summary[0].method, "features=20");
  EXPECT_EQ(report.summary[0].points, 2);
  // No temporary files are left next to the figures.
  for (const auto& entry : fs::directory_iterator(out)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();
  }
}

TEST_F(StudyFiguresTest, ExplicitMethodKeysLabelTheColumnsAndSvgIsWritten) {
  const std::string sweep = Sweep(kSmallStudy);
  StudyFigureOptions options;
  options.method_keys = {"field", "solver", "features"};
  options.format = FigureFormat::kSvg;
  options.out_dir = (dir_ / "svg").string();
  const StudyFigureReport report = WriteStudyFigures(sweep, options);
  EXPECT_EQ(report.methods, (std::vector<std::string>{"rff ridge features=20", "rff ridge features=40"}));
  for (const char* name : {"rmse.svg", "fit_time.svg", "trajectories.svg", "cost_vs_time.svg"}) {
    const std::string text = ReadFile(dir_ / "svg" / name);
    EXPECT_NE(text.find("<svg"), std::string::npos) << name;
  }
  EXPECT_TRUE(fs::is_regular_file(dir_ / "svg" / "summary.md"));

  // One key that does not vary: every point is one method, averaged.
  options.method_keys = {"solver"};
  const StudyFigureReport one = WriteStudyFigures(sweep, options);
  ASSERT_EQ(one.summary.size(), 1u);
  EXPECT_EQ(one.summary[0].method, "ridge");
  EXPECT_EQ(one.summary[0].points, 4);
}

TEST_F(StudyFiguresTest, WithoutSavedModelsTheGridIsSkippedAndTheCellsListed) {
  const std::string sweep = Sweep(testing::kSmallRidgeStudy);
  const StudyFigureReport report = WriteStudyFigures(sweep, {});
  ASSERT_EQ(report.missing_models.size(), 2u);
  EXPECT_NE(report.missing_models[0].find("synthetic / features=20"), std::string::npos);
  EXPECT_FALSE(fs::exists(fs::path(sweep) / "figures" / "trajectories.png"));
  EXPECT_TRUE(fs::is_regular_file(fs::path(sweep) / "figures" / "rmse.png"));
  EXPECT_NE(ReadFile(fs::path(sweep) / "figures" / "summary.md").find("no saved model"), std::string::npos);
}

TEST_F(StudyFiguresTest, BadFoldersKeysAndShapesAreInputErrors) {
  auto message = [](auto&& call) -> std::string {
    try {
      call();
    } catch (const InputError& error) {
      return error.what();
    }
    return "";
  };
  // Not a sweep folder (no points/), and a missing folder.
  const std::string empty = (dir_ / "empty").string();
  fs::create_directories(empty);
  EXPECT_NE(message([&] { WriteStudyFigures(empty, {}); }).find(empty), std::string::npos);
  EXPECT_NE(message([&] { WriteStudyFigures((dir_ / "absent").string(), {}); }).find("absent"),
            std::string::npos);
  // Only a failed point: nothing to draw.
  const fs::path failed = dir_ / "failed";
  fs::create_directories(failed / "points");
  const std::string key(64, 'a');  // a point key is a SHA-256 in hex
  std::ofstream(failed / "points" / (key + ".json"))
      << json{{"format", kSweepPointFormat}, {"key", key}, {"status", "failed"}}.dump();
  EXPECT_NE(message([&] { WriteStudyFigures(failed.string(), {}); }).find("no point with status ok"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(failed / "figures" / "summary.md"));

  const std::string sweep = Sweep(kSmallStudy);
  StudyFigureOptions options;
  options.method_keys = {"field", "no_such_key"};
  EXPECT_NE(message([&] { WriteStudyFigures(sweep, options); }).find("'no_such_key'"), std::string::npos);
  options.method_keys = {};
  options.curve_shapes = {"Angle"};
  EXPECT_NE(message([&] { WriteStudyFigures(sweep, options); }).find("'Angle'"), std::string::npos);
  // Nothing was written by the failed calls.
  EXPECT_FALSE(fs::exists(fs::path(sweep) / "figures"));
}

TEST(StudyMethodKeysTest, DefaultsPickTheKeysThatVaryButNeverShapeOrSeed) {
  auto point = [](const std::string& shape, const std::string& seed, const std::string& field,
                  const std::string& features) {
    return json{{"config",
                 {{"shape", shape}, {"seed", seed}, {"field", field}, {"features", features},
                  {"solver", "lm"}, {"width", "60"}}}};
  };
  EXPECT_EQ(DefaultMethodKeys({point("Angle", "1", "rff", "20"), point("CShape", "2", "rff", "40")}),
            (std::vector<std::string>{"features"}));
  // Bare keys (field) come first, then the others.
  EXPECT_EQ(DefaultMethodKeys({point("Angle", "1", "rff", "20"), point("Angle", "1", "igk", "40")}),
            (std::vector<std::string>{"field", "features"}));
  // Nothing varies: field and solver.
  EXPECT_EQ(DefaultMethodKeys({point("Angle", "1", "rff", "20"), point("Angle", "2", "rff", "20")}),
            (std::vector<std::string>{"field", "solver"}));
}

TEST(StudyMethodKeysTest, LabelsShowBareNamesAndShortReals) {
  const json config = {{"field", "rff"}, {"solver", "lm"}, {"barrier_weight", "10000"},
                       {"ridge_lambda", "0.010000000000000000208"}, {"mlp_hidden", "50,50"}};
  EXPECT_EQ(MethodLabel(config, {"field", "solver", "barrier_weight"}), "rff lm barrier_weight=10000");
  EXPECT_EQ(MethodLabel(config, {"ridge_lambda", "mlp_hidden"}), "ridge_lambda=0.01 mlp_hidden=50,50");
  EXPECT_THROW(MethodLabel(config, {"width"}), InputError);
}

TEST(CostVersusTimeFigureTest, DrawsTracesMarkersAndChecksSizes) {
  CostVersusTime figure;
  figure.shapes = {"Angle", "CShape"};
  figure.methods = {"ridge", "lm"};
  CostTrace ridge;  // one entry: a marker
  ridge.seconds = Eigen::VectorXd::Constant(1, 0.02);
  ridge.cost = Eigen::VectorXd::Constant(1, 3.0);
  CostTrace lm;  // warm started, iteration 0 to 5
  lm.seconds = Eigen::VectorXd::LinSpaced(6, 0.02, 1.5);
  lm.cost.resize(6);
  lm.cost << 3.0, 1.0, 0.3, 0.1, 0.05, 0.04;
  lm.warm_started = true;
  figure.traces = {{ridge, lm}, {CostTrace{}, lm}};
  const std::string path =
      (fs::temp_directory_path() / ("diffeoflow_cost_figure_" + std::to_string(::getpid()) + ".png")).string();
  WriteCostVersusTimeFigure(figure, path);
  const DecodedPng png = DecodePng(path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.width, 2 * figure.panel_width);
  EXPECT_EQ(png.height, 70 + figure.panel_height);
  EXPECT_GT(BluePixels(png), 30);     // the ridge marker
  EXPECT_GT(OrangePixels(png), 300);  // two LM lines
  fs::remove(path);

  figure.traces[0].pop_back();
  EXPECT_THROW(WriteCostVersusTimeFigure(figure, path), InputError);
  figure.traces[0].push_back(lm);
  figure.traces[0][0].cost.resize(2);
  EXPECT_THROW(WriteCostVersusTimeFigure(figure, path), InputError);
  EXPECT_FALSE(fs::exists(path));
}

TEST(CostVersusTimeFigureTest, ALegendTooWideForOneRowWrapsAndTheHeaderGrows) {
  CostVersusTime figure;
  figure.shapes = {"Angle"};
  CostTrace lm;
  lm.seconds = Eigen::VectorXd::LinSpaced(3, 0.1, 1.0);
  lm.cost = Eigen::VectorXd::LinSpaced(3, 3.0, 1.0);
  // One panel is 380 wide; these six labels take several rows.
  figure.traces.resize(1);
  for (int m = 0; m < 6; ++m) {
    figure.methods.push_back("rff barrier_weight=10000 smoothness_weight=0.00" + std::to_string(m));
    figure.traces[0].push_back(lm);
  }
  const std::string path =
      (fs::temp_directory_path() / ("diffeoflow_cost_legend_" + std::to_string(::getpid()) + ".png")).string();
  WriteCostVersusTimeFigure(figure, path);
  const DecodedPng png = DecodePng(path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.width, figure.panel_width);
  EXPECT_GE(png.height, 70 + 2 * 22 + figure.panel_height);
  EXPECT_EQ((png.height - 70 - figure.panel_height) % 22, 0);
  fs::remove(path);
}

TEST_F(StudyFiguresTest, TheCommandWritesTheFiguresAndNamesABadFolder) {
  const std::string sweep = Sweep(kSmallStudy);
  const std::string out = (dir_ / "cli").string();
  const auto [status, output] =
      Shell(std::string(DIFFEOFLOW_CLI) + " figures " + sweep + " --out-dir " + out + " --methods features");
  EXPECT_EQ(status, 0) << output;
  for (const char* name : {"rmse.png", "fit_time.png", "trajectories.png", "cost_vs_time.png", "summary.md"}) {
    EXPECT_TRUE(fs::is_regular_file(fs::path(out) / name)) << name << "\n" << output;
  }
  EXPECT_FALSE(SummaryRow(ReadFile(fs::path(out) / "summary.md"), "features=40").empty());

  const std::string bad = (dir_ / "not_a_sweep").string();
  fs::create_directories(bad);
  const auto [bad_status, bad_output] = Shell(std::string(DIFFEOFLOW_CLI) + " figures " + bad);
  EXPECT_NE(bad_status, 0);
  EXPECT_NE(bad_output.find(bad), std::string::npos) << bad_output;
  EXPECT_NE(bad_output.find("not a sweep folder"), std::string::npos) << bad_output;
}

}  // namespace
}  // namespace diffeoflow
