// diffeoflow eval through the command line: the certificate in the report
// and the JSON, the figure drawn by the Python module it runs (its pixels are
// tested in python/tests/test_plot.py), and the exit status of a violated
// model with and without --allow-unstable.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "problems/model/model.hpp"
#include "problems/data/shape_catalog.hpp"
#include "tests/support/cli.hpp"
#include "tests/support/lasa_mat_writer.hpp"
#include "tests/support/random_rff_model.hpp"

namespace diffeoflow {
namespace {

using testing::CliResult;
using testing::ReadAll;
using testing::RunCli;

namespace fs = std::filesystem;

std::string TempPath(const std::string& name) { return ::testing::TempDir() + "eval_command_test_" + name; }

struct PngSize {
  bool ok = false;
  int width = 0, height = 0;
  size_t bytes = 0;
};

// The size from the PNG signature and IHDR chunk.
PngSize ReadPngSize(const std::string& path) {
  const std::string bytes = ReadAll(path);
  PngSize result;
  if (bytes.size() < 24 || bytes.compare(0, 8, "\x89PNG\r\n\x1a\n") != 0 || bytes.compare(12, 4, "IHDR") != 0) {
    return result;
  }
  auto be32 = [&](size_t at) {
    int value = 0;
    for (size_t k = 0; k < 4; ++k) value = (value << 8) | static_cast<unsigned char>(bytes[at + k]);
    return value;
  };
  result = {true, be32(16), be32(20), bytes.size()};
  return result;
}

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream file(path);
  EXPECT_TRUE(file.good()) << path;
  return nlohmann::json::parse(file);
}

// eval reads the shape as the model was fitted to it: a model whose
// provenance says lasa_downsample = 2 is scored on every 2nd raw sample,
// not on the default every 4th, and a bad value there is named.
TEST(EvalCommandTest, ReadsTheShapeWithTheModelsDownsampling) {
  const fs::path dir = testing::FreshTempDir("eval_downsample");
  testing::WriteLasaLikeMat((dir / "Line.mat").string(), testing::LasaLikeDemos(3, 1000));
  LasaPreprocessingOptions every_2nd;
  every_2nd.downsample = 2;
  const DemonstrationSet demos = LoadShape("Line", dir.string(), every_2nd);
  ASSERT_NE(demos.NumPoints(), LoadShape("Line", dir.string()).NumPoints());
  Model model = testing::RandomRffModel(demos, 0.02, "rk4", 4);
  model.provenance = {{"config", {{"lasa_downsample", "2"}}}};
  const std::string model_path = TempPath("downsample.json");
  std::ofstream(model_path) << model.ToJson().dump();
  const CliResult eval = RunCli("eval " + model_path + " --data " + dir.string() + " --no-certify");
  ASSERT_EQ(eval.exit_code, 0) << eval.out << eval.err;
  EXPECT_NE(eval.out.find("(3 demos, " + std::to_string(demos.NumPoints()) + " points)"), std::string::npos)
      << eval.out;

  model.provenance = {{"config", {{"lasa_downsample", "0"}}}};
  std::ofstream(model_path) << model.ToJson().dump();
  const CliResult bad = RunCli("eval " + model_path + " --data " + dir.string() + " --no-certify");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find(model_path + ": provenance.config"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("lasa_downsample"), std::string::npos) << bad.err;
  fs::remove_all(dir);
}

TEST(EvalCommandTest, WritesTheCertificateAndAFigure) {
  const std::string model_path = TempPath("synthetic.json"), json_path = TempPath("synthetic_eval.json");
  const std::string png_path = TempPath("synthetic.png");
  const CliResult fit = RunCli("fit --shape synthetic --solver ridge --loss latent --integrator euler --steps 1 "
                               "--features 100 --out " + model_path);
  ASSERT_EQ(fit.exit_code, 0) << fit.out << fit.err;
  fs::remove(png_path);
  const CliResult eval = RunCli("eval " + model_path + " --certify-resolution 9 --plot " + png_path +
                                " --json " + json_path);
  ASSERT_EQ(eval.exit_code, 0) << eval.out << eval.err;
  EXPECT_NE(eval.out.find("certificate:"), std::string::npos) << eval.out;
  EXPECT_NE(eval.out.find("figure written to " + png_path), std::string::npos) << eval.out;

  const nlohmann::json json = ReadJson(json_path);
  ASSERT_TRUE(json.contains("certificate")) << json.dump(1);
  const nlohmann::json& certificate = json["certificate"];
  ASSERT_TRUE(certificate.is_object());
  EXPECT_NE(certificate.value("verdict", ""), "violated") << certificate.dump(1);
  EXPECT_EQ(certificate["grid_points"], 81);
  EXPECT_EQ(certificate["options"]["resolution"], 9);
  EXPECT_TRUE(json.contains("mean"));

  const PngSize png = ReadPngSize(png_path);
  ASSERT_TRUE(png.ok) << png_path;
  EXPECT_EQ(png.width, 760);
  EXPECT_EQ(png.height, 800);
  EXPECT_GT(png.bytes, 20000u);  // a drawn figure, not a blank page
  for (const auto& entry : fs::directory_iterator(fs::path(png_path).parent_path())) {
    EXPECT_EQ(entry.path().string().find(png_path + ".tmp-"), std::string::npos) << entry.path();
  }

  const CliResult skipped = RunCli("eval " + model_path + " --no-certify --json " + json_path);
  ASSERT_EQ(skipped.exit_code, 0) << skipped.err;
  EXPECT_TRUE(ReadJson(json_path)["certificate"].is_null());

  // A bad figure name fails at once and writes nothing.
  const std::string bad_plot = TempPath("synthetic.gif");
  const CliResult bad = RunCli("eval " + model_path + " --no-certify --plot " + bad_plot);
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find(bad_plot), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(bad_plot));

  // Without an interpreter: one line saying what to install, and no file.
  for (const auto& path : {json_path, png_path}) fs::remove(path);
  const CliResult missing = RunCli("eval " + model_path + " --no-certify --plot " + png_path + " --json " +
                                   json_path, "env DIFFEOFLOW_PYTHON=/nonexistent/python3");
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(std::count(missing.err.begin(), missing.err.end(), '\n'), 1) << missing.err;
  EXPECT_NE(missing.err.find("python3-matplotlib"), std::string::npos) << missing.err;
  EXPECT_FALSE(fs::exists(png_path));
  EXPECT_FALSE(fs::exists(json_path));
  for (const auto& path : {model_path, json_path, png_path}) fs::remove(path);
}

// The fold of certificate_test: one Euler step of size 1 with RFF weights
// ~3, so x + V(x) folds (det J <= 0 somewhere in the data box); on the
// synthetic shape so that eval finds its demonstrations without data.
Model FoldingModel() {
  return testing::RandomRffModel(LoadShape("synthetic", std::nullopt), 3.0, "euler", 1);
}

TEST(EvalCommandTest, AViolatedModelFailsUnlessAllowedAndStillWritesItsFiles) {
  const std::string model_path = TempPath("fold.json"), json_path = TempPath("fold_eval.json");
  const std::string svg_path = TempPath("fold.svg");
  std::ofstream(model_path) << FoldingModel().ToJson().dump(1);
  fs::remove(json_path);
  fs::remove(svg_path);

  const CliResult failing =
      RunCli("eval " + model_path + " --certify-resolution 9 --json " + json_path + " --plot " + svg_path);
  EXPECT_NE(failing.exit_code, 0);
  // One line on stderr, naming the verdict.
  EXPECT_EQ(failing.err.rfind("diffeoflow: error: violated", 0), 0u) << failing.err;
  EXPECT_EQ(std::count(failing.err.begin(), failing.err.end(), '\n'), 1) << failing.err;
  // The files are written before the failure, and record it.
  EXPECT_EQ(ReadJson(json_path)["certificate"]["verdict"], "violated");
  EXPECT_TRUE(fs::exists(svg_path));
  EXPECT_NE(ReadAll(svg_path).find("<svg"), std::string::npos);

  const CliResult allowed = RunCli("eval " + model_path + " --certify-resolution 9 --allow-unstable");
  EXPECT_EQ(allowed.exit_code, 0) << allowed.err;
  EXPECT_NE(allowed.out.find("violated"), std::string::npos) << allowed.out;

  const CliResult unchecked = RunCli("eval " + model_path + " --no-certify");
  EXPECT_EQ(unchecked.exit_code, 0) << unchecked.err;
  for (const auto& path : {model_path, json_path, svg_path}) fs::remove(path);
}

}  // namespace
}  // namespace diffeoflow
