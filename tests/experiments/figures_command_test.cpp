// diffeoflow figures through the command line: a tiny ridge sweep on the
// embedded synthetic shape is drawn by the Python module the command runs
// (the figures' content is tested in python/tests/test_plot.py); the files
// land together, bad flags fail before anything is drawn, and a missing
// interpreter is one line saying what to install.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include "tests/support/sweep_fixtures.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::Shell;

class FiguresCommandTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("diffeoflow_figures_command_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    std::ofstream(dir_ / "study.toml") << "save_models = true\n" << testing::kSmallRidgeStudy;
    const auto [status, output] =
        Shell(cli_ + " sweep " + (dir_ / "study.toml").string() + " --out " + sweep().string());
    ASSERT_EQ(status, 0) << output;
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path sweep() const { return dir_ / "sweep"; }

  fs::path dir_;
  const std::string cli_ = DIFFEOFLOW_CLI;
};

TEST_F(FiguresCommandTest, WritesEveryFigureAndTheSummary) {
  const auto [status, output] = Shell(cli_ + " figures " + sweep().string() + " --threads 2");
  ASSERT_EQ(status, 0) << output;
  EXPECT_NE(output.find("4 ok points"), std::string::npos) << output;
  const fs::path figures = sweep() / "figures";
  for (const char* name : {"rmse.png", "fit_time.png", "trajectories.png", "cost_vs_time.png", "summary.md"}) {
    EXPECT_TRUE(fs::is_regular_file(figures / name)) << name;
    EXPECT_NE(output.find("wrote " + (figures / name).string()), std::string::npos) << output;
    EXPECT_GT(fs::file_size(figures / name), 200u) << name;
  }
  for (const auto& entry : fs::directory_iterator(figures)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();
  }

  const fs::path svg = dir_ / "svg";
  const auto [svg_status, svg_output] =
      Shell(cli_ + " figures " + sweep().string() + " --format svg --methods solver,features --out-dir " +
            svg.string() + " --curve-shapes synthetic --max-grid-shapes 1");
  ASSERT_EQ(svg_status, 0) << svg_output;
  EXPECT_NE(testing::ReadFile(svg / "rmse.svg").find("<svg"), std::string::npos);
  EXPECT_NE(testing::ReadFile(svg / "summary.md").find("ridge features=20"), std::string::npos);
}

TEST_F(FiguresCommandTest, BadFlagsAndAMissingInterpreterWriteNothing) {
  const fs::path figures = sweep() / "figures";
  for (const std::string& flags : {std::string("--format gif"), std::string("--methods no_such_key"),
                                   std::string("--curve-shapes Angle")}) {
    const auto [status, output] = Shell(cli_ + " figures " + sweep().string() + " " + flags);
    EXPECT_EQ(status, 1) << flags << ": " << output;
    EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << flags << ": " << output;
    EXPECT_FALSE(fs::exists(figures / "rmse.png")) << flags;
  }
  const auto [status, output] =
      Shell("env DIFFEOFLOW_PYTHON=/nonexistent/python3 " + cli_ + " figures " + sweep().string());
  EXPECT_EQ(status, 1) << output;
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;
  EXPECT_NE(output.find("python3-matplotlib"), std::string::npos) << output;
  EXPECT_FALSE(fs::exists(figures));
}

}  // namespace
}  // namespace diffeoflow
