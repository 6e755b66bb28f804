// Figures are checked by independent readers: SVG is parsed by libxml2, PNG
// decoded by libpng (never by cairo, which wrote them).
#include "experiments/figures.hpp"

#include <gtest/gtest.h>
#include <libxml/parser.h>
#include <libxml/tree.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "experiments/atomic_file.hpp"
#include "experiments/evaluation.hpp"
#include "integrators/errors.hpp"
#include "problems/rff_field.hpp"
#include "problems/shape_catalog.hpp"
#include "tests/support/png_image.hpp"
#include "tests/support/random_rff_model.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::CountPixels;
using testing::DecodedPng;
using testing::DecodePng;
using testing::NonWhitePixels;

std::string TempPath(const std::string& name) { return ::testing::TempDir() + "figures_test_" + name; }

struct ParsedSvg {
  bool ok = false;
  std::string root;
  std::string width, height;
  int drawn = 0;  // <path> and <use> elements (cairo draws glyphs as <use>)
};

void CountDrawn(xmlNode* node, int* drawn) {
  for (xmlNode* n = node; n; n = n->next) {
    if (n->type == XML_ELEMENT_NODE) {
      const std::string name = reinterpret_cast<const char*>(n->name);
      if (name == "path" || name == "use" || name == "rect") ++*drawn;
    }
    CountDrawn(n->children, drawn);
  }
}

ParsedSvg ParseSvg(const std::string& path) {
  ParsedSvg result;
  xmlDoc* doc = xmlReadFile(path.c_str(), nullptr, XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING);
  if (!doc) return result;
  xmlNode* root = xmlDocGetRootElement(doc);
  if (root) {
    result.ok = true;
    result.root = reinterpret_cast<const char*>(root->name);
    auto attribute = [root](const char* key) {
      xmlChar* value = xmlGetProp(root, reinterpret_cast<const xmlChar*>(key));
      std::string text = value ? reinterpret_cast<const char*>(value) : "";
      xmlFree(value);
      return text;
    };
    result.width = attribute("width");
    result.height = attribute("height");
    CountDrawn(root->children, &result.drawn);
  }
  xmlFreeDoc(doc);
  return result;
}

// A small model on the synthetic demos: 20 RFF features with weights in
// [-0.05, 0.05] (a gentle deformation of the identity), RK4 with 4 steps.
Model SmallModel(const DemonstrationSet& demos) {
  return testing::RandomRffModel(demos, 0.05, "rk4", 4);
}

class ModelFigureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    demos_ = LoadShape("synthetic", std::nullopt);
    model_ = SmallModel(demos_);
    report_ = EvaluateModel(model_, demos_, 2);
    // A coarser figure than the default keeps the test quick; it exercises
    // the same code.
    options_.contour_resolution = 41;
    options_.streamline_seeds = 10;
  }
  DemonstrationSet demos_;
  Model model_;
  EvaluationReport report_;
  ModelFigureOptions options_;
};

TEST_F(ModelFigureTest, SvgParsesWithAnSvgRootAndDrawnElements) {
  const std::string path = TempPath("model.svg");
  fs::remove(path);
  WriteModelFigure(model_, demos_, report_, path, options_);
  const ParsedSvg svg = ParseSvg(path);
  ASSERT_TRUE(svg.ok) << path << " is not well-formed XML";
  EXPECT_EQ(svg.root, "svg");
  // cairo writes sizes in points, e.g. width="760pt".
  EXPECT_EQ(svg.width.rfind(std::to_string(options_.width), 0), 0u) << svg.width;
  EXPECT_EQ(svg.height.rfind(std::to_string(options_.height), 0), 0u) << svg.height;
  // Contours, streamlines, demos, rollouts, markers, axes, text: far more
  // than a few dozen elements.
  EXPECT_GT(svg.drawn, 50);
  EXPECT_FALSE(fs::exists(AtomicTemporaryPath(path)));
  fs::remove(path);
}

TEST_F(ModelFigureTest, PngDecodesAtTheRequestedSizeAndShowsTheReproductions) {
  const std::string path = TempPath("model.png");
  options_.width = 500;
  options_.height = 540;
  WriteModelFigure(model_, demos_, report_, path, options_);
  const DecodedPng png = DecodePng(path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.width, 500);
  EXPECT_EQ(png.height, 540);
  // Not blank: at least 2 % of the pixels carry ink.
  EXPECT_GT(NonWhitePixels(png), png.width * png.height / 50);
  // The reproductions are drawn in red (0xd62728).
  EXPECT_GT(CountPixels(png, [](int r, int g, int b) { return r > 180 && g < 90 && b < 90; }), 200);
  fs::remove(path);
}

TEST_F(ModelFigureTest, ABadExtensionIsAnInputErrorAndLeavesNoFile) {
  for (const std::string name : {"model.pdf", "model", "model.svg.txt"}) {
    const std::string path = TempPath(name);
    fs::remove(path);
    try {
      WriteModelFigure(model_, demos_, report_, path, options_);
      ADD_FAILURE() << name << " was accepted";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(path), std::string::npos) << error.what();
    }
    EXPECT_FALSE(fs::exists(path)) << name;
  }
  EXPECT_EQ(FigureFormatFromPath("a/b.SVG"), FigureFormat::kSvg);
  EXPECT_EQ(FigureFormatFromPath("x.Png"), FigureFormat::kPng);
  EXPECT_THROW(FigureFormatFromPath("dir.png/file"), InputError);
}

TEST_F(ModelFigureTest, AnExistingFileIsReplacedWhole) {
  const std::string path = TempPath("replace.png");
  std::ofstream(path) << "old contents";
  WriteModelFigure(model_, demos_, report_, path, options_);
  EXPECT_TRUE(DecodePng(path).ok);
  fs::remove(path);
}

TEST_F(ModelFigureTest, BadOptionsAndMismatchedReportsAreInputErrors) {
  const std::string path = TempPath("bad.png");
  fs::remove(path);
  ModelFigureOptions bad = options_;
  bad.contour_resolution = 2;
  EXPECT_THROW(WriteModelFigure(model_, demos_, report_, path, bad), InputError);
  bad = options_;
  bad.width = 10;
  EXPECT_THROW(WriteModelFigure(model_, demos_, report_, path, bad), InputError);
  EvaluationReport short_report = report_;
  short_report.rollouts.pop_back();
  EXPECT_THROW(WriteModelFigure(model_, demos_, short_report, path, options_), InputError);
  EXPECT_FALSE(fs::exists(path));
}

TEST(ModelFigureDimensionTest, OnlyTwoDimensionalModelsArePlotted) {
  DemonstrationSet demos;
  demos.shape = "three";
  demos.goal = Eigen::Vector3d::Zero();
  demos.normalisation.min = Eigen::Vector3d::Constant(-1);
  demos.normalisation.max = Eigen::Vector3d::Constant(1);
  Model model;
  model.shape = "three";
  model.field = std::make_unique<RffField>(3, 10, 6.0, 1);
  model.latent = LatentDynamics(3);
  model.goal = Eigen::Vector3d::Zero();
  model.normalisation = demos.normalisation;
  const EvaluationReport report;
  const std::string path = TempPath("three.svg");
  try {
    WriteModelFigure(model, demos, report, path);
    ADD_FAILURE() << "a 3-d model was plotted";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("d = 3"), std::string::npos) << error.what();
  }
  EXPECT_FALSE(fs::exists(path));
}

// A circle of radius r about c, n points.
Eigen::MatrixXd Arc(double cx, double cy, double r, int n, double phase) {
  Eigen::MatrixXd x(2, n);
  for (int j = 0; j < n; ++j) {
    const double a = phase + 1.5 * M_PI * j / (n - 1);
    x(0, j) = cx + r * std::cos(a);
    x(1, j) = cy + r * std::sin(a);
  }
  return x;
}

ShapeGrid SmallGrid() {
  ShapeGrid grid;
  grid.title = "Reproductions by method";
  grid.shapes = {"Angle", "CShape"};
  grid.methods = {"rff", "igk", "mlp"};
  grid.panels.resize(2);
  for (int s = 0; s < 2; ++s) {
    for (int m = 0; m < 3; ++m) {
      TrajectoryPanel panel;
      for (int k = 0; k < 3; ++k) {
        panel.demonstrations.push_back(Arc(0, 0, 0.4 + 0.02 * k, 50, s));
        panel.reproductions.push_back(Arc(0, 0, 0.41 + 0.02 * k + 0.01 * m, 50, s));
      }
      grid.panels[s].push_back(panel);
    }
  }
  grid.panels[1][2] = TrajectoryPanel{};  // a missing result
  return grid;
}

TEST(StudyFigureTest, TheShapeGridIsValidSvgAndPng) {
  const ShapeGrid grid = SmallGrid();
  const std::string svg_path = TempPath("grid.svg"), png_path = TempPath("grid.png");
  WriteShapeGridFigure(grid, svg_path);
  const ParsedSvg svg = ParseSvg(svg_path);
  ASSERT_TRUE(svg.ok);
  EXPECT_EQ(svg.root, "svg");
  EXPECT_GT(svg.drawn, 30);
  WriteShapeGridFigure(grid, png_path);
  const DecodedPng png = DecodePng(png_path);
  ASSERT_TRUE(png.ok) << png.message;
  // Two rows and three columns of 150-pixel panels, plus labels.
  EXPECT_GT(png.width, 3 * grid.panel_size);
  EXPECT_GT(png.height, 2 * grid.panel_size);
  EXPECT_GT(NonWhitePixels(png), png.width * png.height / 20);
  // Method colours: rff blue (0x1f77b4) and igk orange (0xff7f0e).
  EXPECT_GT(CountPixels(png, [](int r, int g, int b) { return r < 60 && g > 90 && g < 140 && b > 150; }), 100);
  EXPECT_GT(CountPixels(png, [](int r, int g, int b) { return r > 230 && g > 100 && g < 150 && b < 50; }), 100);
  fs::remove(svg_path);
  fs::remove(png_path);
}

TEST(StudyFigureTest, LongColumnHeadersWrapAndTheGridGrowsByTheirLines) {
  ShapeGrid grid = SmallGrid();
  const std::string path = TempPath("grid_headers.png");
  WriteShapeGridFigure(grid, path);
  const int one_line_height = DecodePng(path).height;
  // Each label is wider than a 150-pixel panel: three lines at 13 pt bold.
  grid.methods = {"rff smoothness_weight=0.001 barrier_weight=10000", "igk smoothness_weight=0 barrier_weight=0",
                  "mlp smoothness_weight=0 barrier_weight=10000"};
  WriteShapeGridFigure(grid, path);
  const DecodedPng png = DecodePng(path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.height - one_line_height, 2 * 16);
  fs::remove(path);
}

TEST(StudyFigureTest, InconsistentGridsAreInputErrors) {
  ShapeGrid grid = SmallGrid();
  grid.panels[0].pop_back();
  EXPECT_THROW(WriteShapeGridFigure(grid, TempPath("bad_grid.png")), InputError);
  grid = SmallGrid();
  grid.panels[0][0].reproductions.push_back(Eigen::MatrixXd::Zero(3, 5));
  EXPECT_THROW(WriteShapeGridFigure(grid, TempPath("bad_grid.png")), InputError);
  EXPECT_THROW(WriteShapeGridFigure(SmallGrid(), TempPath("bad_grid.jpg")), InputError);
  EXPECT_FALSE(fs::exists(TempPath("bad_grid.png")));
  EXPECT_FALSE(fs::exists(TempPath("bad_grid.jpg")));
}

MethodComparison SmallComparison() {
  MethodComparison c;
  c.shapes = {"Angle", "BendedLine", "CShape", "GShape"};
  c.methods = {"rff", "igk", "mlp"};
  c.values.resize(4, 3);
  c.values << 0.010, 0.020, 0.015,  //
      0.012, 0.018, 0.030,          //
      0.020, std::numeric_limits<double>::quiet_NaN(), 0.025,  //
      0.008, 0.011, 0.009;
  return c;
}

TEST(StudyFigureTest, TheRmseBarChartIsValidSvgAndPng) {
  MethodComparison rmse = SmallComparison();
  rmse.value_label = "RMSE (normalised)";
  const std::string svg_path = TempPath("rmse.svg"), png_path = TempPath("rmse.png");
  WriteRmseBarChart(rmse, svg_path);
  const ParsedSvg svg = ParseSvg(svg_path);
  ASSERT_TRUE(svg.ok);
  EXPECT_EQ(svg.root, "svg");
  EXPECT_GT(svg.drawn, 11);  // at least the 11 bars
  WriteRmseBarChart(rmse, png_path);
  const DecodedPng png = DecodePng(png_path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.width, rmse.width);
  EXPECT_EQ(png.height, rmse.height);
  // The mlp bars (green, 0x2ca02c) cover a visible area.
  EXPECT_GT(CountPixels(png, [](int r, int g, int b) { return r < 70 && g > 140 && b < 70; }), 500);
  rmse.values(0, 0) = -1.0;
  EXPECT_THROW(WriteRmseBarChart(rmse, png_path), InputError);
  fs::remove(svg_path);
  fs::remove(png_path);
}

TEST(StudyFigureTest, ABarChartLegendTooWideForOneRowWrapsInsideThePage) {
  MethodComparison rmse = SmallComparison();
  rmse.width = 500;
  rmse.methods = {"rff barrier_weight=10000 smoothness_weight=0.001", "igk barrier_weight=0 smoothness_weight=0",
                  "mlp barrier_weight=10000 smoothness_weight=0.001"};
  const std::string png_path = TempPath("rmse_legend.png");
  WriteRmseBarChart(rmse, png_path);
  const DecodedPng png = DecodePng(png_path);
  ASSERT_TRUE(png.ok) << png.message;
  // The frame ends 20 pixels from the right edge; an entry past it would
  // have run off the page before wrapping.
  int ink_near_the_edge = 0;
  for (int y = 0; y < png.height; ++y) {
    for (int x = png.width - 16; x < png.width; ++x) {
      if (png.rgba[4 * (static_cast<size_t>(y) * png.width + x)] < 200) ++ink_near_the_edge;
    }
  }
  EXPECT_EQ(ink_near_the_edge, 0);
  // The legend's extra rows add to the page, so the bars keep their height.
  EXPECT_GT(png.height, rmse.height);
  EXPECT_EQ((png.height - rmse.height) % 22, 0);
  // And the mlp bars (green) show.
  EXPECT_GT(CountPixels(png, [](int r, int g, int b) { return r < 70 && g > 140 && b < 70; }), 500);
  fs::remove(png_path);
}

TEST(StudyFigureTest, OneFarOutlierIsCutAtTheAxisSoTheOtherBarsKeepTheirScale) {
  // 8 shapes x 3 methods, values about 0.1; then one of 100.
  MethodComparison rmse;
  for (int s = 0; s < 8; ++s) rmse.shapes.push_back("shape" + std::to_string(s));
  rmse.methods = {"rff", "igk", "mlp"};
  rmse.values = Eigen::MatrixXd::Constant(8, 3, 0.1);
  for (int s = 0; s < 8; ++s) rmse.values(s, 2) = 0.08 + 0.005 * s;
  const std::string png_path = TempPath("rmse_outlier.png");
  auto green_pixels = [&] {
    WriteRmseBarChart(rmse, png_path);
    const DecodedPng png = DecodePng(png_path);
    EXPECT_TRUE(png.ok) << png.message;
    return CountPixels(png, [](int r, int g, int b) { return r < 70 && g > 140 && b < 70; });
  };
  const int without_outlier = green_pixels();
  rmse.values(0, 0) = 100.0;
  const int with_outlier = green_pixels();
  // On an axis to 100 the mlp bars (green) would keep about 0.1% of their
  // area; cut at 1.5x the 95th percentile, they keep most of it.
  EXPECT_GT(with_outlier, without_outlier / 2);
  fs::remove(png_path);
}

TEST(StudyFigureTest, TheRelativeTimeChartIsValidSvgAndPng) {
  MethodComparison seconds = SmallComparison();
  seconds.values *= 1000.0;
  const std::string svg_path = TempPath("time.svg"), png_path = TempPath("time.png");
  WriteRelativeTimeBarChart(seconds, svg_path);
  const ParsedSvg svg = ParseSvg(svg_path);
  ASSERT_TRUE(svg.ok);
  EXPECT_EQ(svg.root, "svg");
  WriteRelativeTimeBarChart(seconds, png_path);
  const DecodedPng png = DecodePng(png_path);
  ASSERT_TRUE(png.ok) << png.message;
  EXPECT_EQ(png.width, seconds.width);
  EXPECT_GT(NonWhitePixels(png), png.width * png.height / 50);
  seconds.values(1, 1) = 0.0;
  EXPECT_THROW(WriteRelativeTimeBarChart(seconds, png_path), InputError);
  MethodComparison wrong = SmallComparison();
  wrong.values.resize(3, 3);
  EXPECT_THROW(WriteRelativeTimeBarChart(wrong, png_path), InputError);
  fs::remove(svg_path);
  fs::remove(png_path);
}

}  // namespace
}  // namespace diffeoflow
