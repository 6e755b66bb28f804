// LASA loader, reference preprocessing and shape catalog.
//
// The per-shape table below was measured with this code AND with an
// independent pure-Python re-implementation of the Euclideanizing Flows
// loader (its own MAT v5 parser, exact rational Savitzky-Golay weights with
// scipy's interp edges); the two agree on every length and dt, and on every
// position to 2e-15 (velocities 1.4e-13) for all 30 shapes.
#include "problems/data/lasa_dataset.hpp"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <utility>
#include <map>

#include "integrators/base/errors.hpp"
#include "problems/data/preprocessing.hpp"
#include "problems/data/shape_catalog.hpp"
#include "problems/size_limits.hpp"
#include "tests/support/lasa_mat_writer.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::BrokenMatCases;
using testing::FreshTempDir;
using testing::LasaLikeDemos;
using testing::WriteLasaLikeMat;

const std::string kDataDir = DIFFEOFLOW_TEST_DATA_DIR;

struct Expected {
  double dt;
  std::vector<int> lengths;
};

// 7 x 235 = 1645 points for 22 shapes; speed trimming removes 1-19 samples
// from a demo of LShape, Leaf_1, Multi_Models_1/2/4 and NShape.
const std::vector<int> k235(7, 235);
const std::map<std::string, Expected> kExpected = {
    {"Angle", {0.01, k235}},
    {"BendedLine", {0.02, k235}},
    {"CShape", {0.01, k235}},
    {"DoubleBendedLine", {0.03, k235}},
    {"GShape", {0.02, k235}},
    {"JShape", {0.01, k235}},
    {"JShape_2", {0.01, k235}},
    {"Khamesh", {0.01, k235}},
    {"LShape", {0.01, {235, 235, 235, 235, 233, 235, 235}}},
    {"Leaf_1", {0.02, {235, 235, 235, 234, 235, 235, 235}}},
    {"Leaf_2", {0.03, k235}},
    {"Line", {0.01, k235}},
    {"Multi_Models_1", {0.02, {230, 235, 235, 235, 235, 235, 221}}},
    {"Multi_Models_2", {0.02, {235, 235, 235, 235, 235, 234, 235}}},
    {"Multi_Models_3", {0.02, k235}},
    {"Multi_Models_4", {0.02, {234, 235, 235, 235, 235, 235, 235}}},
    {"NShape", {0.02, {234, 235, 235, 235, 235, 235, 235}}},
    {"PShape", {0.02, k235}},
    {"RShape", {0.02, k235}},
    {"Saeghe", {0.01, k235}},
    {"Sharpc", {0.01, k235}},
    {"Sine", {0.02, k235}},
    {"Snake", {0.03, k235}},
    {"Spoon", {0.02, k235}},
    {"Sshape", {0.02, k235}},
    {"Trapezoid", {0.01, k235}},
    {"WShape", {0.02, k235}},
    {"Worm", {0.02, k235}},
    {"Zshape", {0.01, k235}},
    {"heee", {0.02, k235}},
};

TEST(LasaDatasetTest, CatalogMatchesTheDataFolder) {
  // Every LASA file in the folder is in the catalog and vice versa; the
  // four Multi_Models_* are the multi-pattern ones.
  ASSERT_TRUE(fs::is_directory(kDataDir)) << "LASA data missing: " << kDataDir;
  std::vector<std::string> files;
  for (const auto& entry : fs::directory_iterator(kDataDir)) {
    if (entry.path().extension() == ".mat") files.push_back(entry.path().stem().string());
  }
  std::sort(files.begin(), files.end());
  std::vector<std::string> names;
  for (const auto& shape : LasaShapes()) {
    names.push_back(shape.name);
    EXPECT_EQ(shape.multi_pattern, shape.name.rfind("Multi_Models_", 0) == 0) << shape.name;
  }
  EXPECT_EQ(names.size(), 30u);
  EXPECT_EQ(files, names);
  const auto all = ShapeNames();
  EXPECT_EQ(all.size(), 31u);
  EXPECT_EQ(all.back(), "synthetic");
}

TEST(LasaDatasetTest, AllShapesPointCountsRangesAndGoals) {
  std::printf("%-18s %6s %5s  %s\n", "shape", "points", "dt", "lengths");
  for (const auto& shape : LasaShapes()) {
    SCOPED_TRACE(shape.name);
    const DemonstrationSet set = LoadShape(shape.name, kDataDir);
    std::vector<int> lengths;
    for (const auto& demo : set.demos) lengths.push_back(static_cast<int>(demo.x.cols()));
    std::string shown;
    for (int n : lengths) shown += std::to_string(n) + " ";
    std::printf("%-18s %6d %5.2f  %s\n", shape.name.c_str(), set.NumPoints(), set.dt, shown.c_str());

    const Expected& expected = kExpected.at(shape.name);
    EXPECT_EQ(lengths, expected.lengths);
    EXPECT_EQ(set.dt, expected.dt);
    EXPECT_EQ(set.multi_pattern, shape.multi_pattern);
    EXPECT_EQ(set.shape, shape.name);
    EXPECT_EQ(set.source, (fs::path(kDataDir) / (shape.name + ".mat")).string());
    ASSERT_EQ(set.Dim(), 2);

    // Joint normalisation: every coordinate within [-0.5, 0.5], with both
    // bounds attained (exactly: (min - min) / r - 0.5 and (max - min) / r - 0.5).
    const Eigen::MatrixXd X = set.StackedPositions();
    for (int c = 0; c < 2; ++c) {
      EXPECT_EQ(X.row(c).minCoeff(), -0.5);
      EXPECT_EQ(X.row(c).maxCoeff(), 0.5);
    }
    EXPECT_TRUE((set.normalisation.max - set.normalisation.min).minCoeff() > 10.0);  // dataset units ~ +-50

    for (const auto& demo : set.demos) {
      const Eigen::Index n = demo.x.cols();
      // Every demo ends exactly at the common goal (all are shifted to the
      // dataset origin, which normalises to the same point).
      EXPECT_EQ(demo.x.col(n - 1), set.goal);
      // The goal is the image of the dataset origin.
      EXPECT_LT((set.normalisation.ToDataset(set.goal)).norm(), 1e-12);
      // t_j = j dt; forward-difference velocities with a zero last one.
      EXPECT_EQ(demo.t(0), 0.0);
      EXPECT_DOUBLE_EQ(demo.t(n - 1), (n - 1) * set.dt);
      EXPECT_TRUE(demo.x_dot.col(n - 1).isZero(0.0));
      EXPECT_LT(((demo.x.rightCols(n - 1) - demo.x.leftCols(n - 1)) / set.dt - demo.x_dot.leftCols(n - 1))
                    .cwiseAbs()
                    .maxCoeff(),
                1e-12);
    }
  }
}

TEST(LasaDatasetTest, AngleFirstDemoHandChecks) {
  // Numbers reasoned from the raw file: Angle's t step is 0.0024..0.0032 s,
  // 4 x that rounds to 0.01 s; 1000 samples -> 250 -> window 41 -> minus
  // 15 cut = 235, and Angle's demos move fast enough throughout that no
  // sample is trimmed. The raw demo ends at (0, 0); after re-smoothing it
  // ends within a fraction of a dataset unit from it.
  const std::string file = (fs::path(kDataDir) / "Angle.mat").string();
  const auto raw = ReadLasaFile(file);
  ASSERT_EQ(raw.size(), 7u);
  EXPECT_EQ(raw[0].pos.rows(), 2);
  EXPECT_EQ(raw[0].pos.cols(), 1000);
  EXPECT_TRUE(raw[0].pos.col(999).isZero(0.0));
  EXPECT_EQ(LasaTimeStep(raw[0].t(0), raw[0].t(1), 4), 0.01);
  EXPECT_EQ(LasaWindowLength(250), 41);
  const DemonstrationSet set = LoadLasaFile(file, "Angle", false);
  // The normalised first point maps back to the raw 41st sample (index 40
  // = 4 x 10 of the downsampled, cut series) up to the smoothing: within a
  // dataset unit or two of it for this smooth handwriting.
  const Eigen::VectorXd first = set.normalisation.ToDataset(set.demos[0].x.col(0));
  EXPECT_LT((first - raw[0].pos.col(40)).norm(), 2.0) << first.transpose() << " vs " << raw[0].pos.col(40).transpose();
  EXPECT_GT(raw[0].pos.col(40).norm(), 10.0);  // so the check above is not trivial
}

// A raw demo whose positions are cubic polynomials of time: the
// Savitzky-Golay filter (order 3) reproduces them exactly, so every step
// of the pipeline has a closed-form expected result computed here without
// the filter: cut, speed trimming (inclusive end), shift, joint scaling.
TEST(LasaDatasetTest, PreprocessingOfCubicDemosMatchesClosedForm) {
  const int N = 1000, q = 4;
  const int n = (N + q - 1) / q;  // 250 downsampled samples, s_j = j / 249
  auto position = [](double amplitude, double s) {
    // Speed vanishes at s = 0 for x1 and at s = 1 for both: a curved path
    // that starts and ends slowly, so trimming removes samples at both ends.
    return Eigen::Vector2d(amplitude * (3 * s * s - 2 * s * s * s),
                           amplitude * (-s * s * s / 3 + 0.6 * s * s - 0.2 * s));
  };
  const std::vector<double> amplitudes = {2.0, 2.6};
  std::vector<RawDemonstration> raw;
  for (double a : amplitudes) {
    RawDemonstration demo;
    demo.pos.resize(2, N);
    demo.t.resize(N);
    for (int i = 0; i < N; ++i) {
      const Eigen::Vector2d p = position(a, i / (q * (n - 1.0)));
      demo.pos(0, i) = p(0);  // element-wise: avoids a g++ 12 false warning
      demo.pos(1, i) = p(1);
      demo.t(i) = 0.0025 * i;
    }
    raw.push_back(demo);
  }
  const DemonstrationSet set = PreprocessLasa(raw, "cubic", "cubic.mat");
  const double dt = 0.01, threshold = 150.0 / n;
  ASSERT_EQ(set.dt, dt);

  std::vector<Eigen::MatrixXd> expected;
  for (double a : amplitudes) {
    std::vector<Eigen::Vector2d> y;
    for (int j = 10; j < n - 5; ++j) y.push_back(position(a, j / (n - 1.0)));
    int first = -1, last = -1;
    for (size_t k = 0; k + 1 < y.size(); ++k) {
      const double speed = (y[k + 1] - y[k]).norm() / dt;
      // Nothing near the threshold, so rounding cannot flip a decision.
      ASSERT_GT(std::abs(speed - threshold), 1e-6);
      if (speed > threshold) {
        if (first < 0) first = static_cast<int>(k);
        last = static_cast<int>(k);
      }
    }
    ASSERT_GT(first, 0);                               // trimming happens at the start
    ASSERT_LT(last + 2, static_cast<int>(y.size()));   // and at the end
    Eigen::MatrixXd kept(2, last - first + 2);
    for (int j = first; j <= last + 1; ++j) kept.col(j - first) = y[j] - y[last + 1];
    expected.push_back(kept);
  }
  Eigen::Vector2d lo = expected[0].rowwise().minCoeff(), hi = expected[0].rowwise().maxCoeff();
  lo = lo.cwiseMin(expected[1].rowwise().minCoeff());
  hi = hi.cwiseMax(expected[1].rowwise().maxCoeff());

  ASSERT_EQ(set.demos.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const Eigen::MatrixXd& e = expected[i];
    ASSERT_EQ(set.demos[i].x.cols(), e.cols()) << "demo " << i;
    for (Eigen::Index j = 0; j < e.cols(); ++j) {
      const Eigen::Vector2d x = ((e.col(j) - lo).array() / (hi - lo).array() - 0.5).matrix();
      // Positions O(1), the filter reproduces cubics to ~1e-14: 1e-11.
      EXPECT_NEAR((set.demos[i].x.col(j) - x).norm(), 0.0, 1e-11) << "demo " << i << " point " << j;
    }
  }
  EXPECT_LT((set.normalisation.min - lo).norm(), 1e-12);
  EXPECT_LT((set.normalisation.max - hi).norm(), 1e-12);
}

TEST(LasaDatasetTest, TimeStepRoundsLikePython) {
  EXPECT_EQ(LasaTimeStep(0.0, 0.0024, 4), 0.01);    // 0.0096
  EXPECT_EQ(LasaTimeStep(0.0, 0.0032, 4), 0.01);    // 0.0128
  EXPECT_EQ(LasaTimeStep(0.0, 0.0039, 4), 0.02);    // 0.0156
  EXPECT_EQ(LasaTimeStep(1.0, 1.0011, 4), 0.0);     // 0.0044 -> 0.0
}

TEST(LasaDatasetTest, CompressedAndUncompressedFilesGiveTheSameResult) {
  const auto dir = FreshTempDir("lasa_compression");
  const auto demos = LasaLikeDemos(3, 1000);
  WriteLasaLikeMat((dir / "zlib.mat").string(), demos, MAT_COMPRESSION_ZLIB);
  WriteLasaLikeMat((dir / "none.mat").string(), demos, MAT_COMPRESSION_NONE);
  const auto a = LoadLasaFile((dir / "zlib.mat").string(), "x", false);
  const auto b = LoadLasaFile((dir / "none.mat").string(), "x", false);
  ASSERT_EQ(a.NumPoints(), b.NumPoints());
  EXPECT_EQ(a.StackedPositions(), b.StackedPositions());
  EXPECT_EQ(a.demos.size(), 3u);
  EXPECT_EQ(a.dt, 0.01);
  // And the raw data went through unchanged.
  const auto raw = ReadLasaFile((dir / "none.mat").string());
  EXPECT_EQ(raw[1].pos, demos[1].pos);
  fs::remove_all(dir);
}

TEST(LasaDatasetTest, BrokenFilesGiveOneClearError) {
  const auto dir = FreshTempDir("lasa_broken");
  for (const auto& c : BrokenMatCases((fs::path(kDataDir) / "Angle.mat").string())) {
    SCOPED_TRACE(c.name);
    const std::string path = (dir / (c.name + ".mat")).string();
    c.make(path);
    try {
      LoadLasaFile(path, c.name, false);
      ADD_FAILURE() << "no error for " << c.name;
    } catch (const InputError& error) {
      const std::string message = error.what();
      EXPECT_NE(message.find(path), std::string::npos) << message;
      EXPECT_NE(message.find(c.expected), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
      std::printf("  %-24s %s\n", c.name.c_str(), message.c_str());
    }
  }
  fs::remove_all(dir);
}

// lasa_downsample reaches the preprocessing: every 2nd raw sample gives
// about twice the samples per demo of every 4th, at half the time step, and
// every 16th (the largest the key allows) still preprocesses.
TEST(LasaDatasetTest, LoadShapeTakesTheDownsampling) {
  const auto dir = FreshTempDir("lasa_downsample");
  WriteLasaLikeMat((dir / "Line.mat").string(), LasaLikeDemos(3, 1000));
  const DemonstrationSet every_4th = LoadShape("Line", dir.string());
  LasaPreprocessingOptions options;
  options.downsample = 2;
  const DemonstrationSet every_2nd = LoadShape("Line", dir.string(), options);
  ASSERT_EQ(every_2nd.demos.size(), every_4th.demos.size());
  EXPECT_NEAR(every_2nd.dt, every_4th.dt / 2, 1e-12);
  for (size_t i = 0; i < every_4th.demos.size(); ++i) {
    const double ratio = static_cast<double>(every_2nd.demos[i].x.cols()) / every_4th.demos[i].x.cols();
    EXPECT_GT(ratio, 1.8) << "demo " << i;
    EXPECT_LT(ratio, 2.2) << "demo " << i;
  }
  options.downsample = kMaxLasaDownsample;
  EXPECT_GT(LoadShape("Line", dir.string(), options).NumPoints(), 0);
  fs::remove_all(dir);
}

TEST(LasaDatasetTest, MissingFileAndUnknownShape) {
  const auto dir = FreshTempDir("lasa_missing");
  // The folder holds the dataset (one valid file), but not Angle.mat.
  WriteLasaLikeMat((dir / "Line.mat").string(), LasaLikeDemos());
  EXPECT_EQ(LoadShape("Line", dir.string()).demos.size(), 3u);
  try {
    LoadShape("Angle", dir.string());
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find((dir / "Angle.mat").string() + ": file not found"), std::string::npos)
        << error.what();
  }
  try {
    LoadShape("Circle", dir.string());
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("unknown shape 'Circle'"), std::string::npos) << error.what();
    EXPECT_NE(std::string(error.what()).find("Angle"), std::string::npos) << error.what();
  }
  fs::remove_all(dir);
}

// Restores the working directory and DIFFEOFLOW_DATA when it goes out of scope.
class EnvironmentGuard {
 public:
  EnvironmentGuard() : cwd_(fs::current_path()) {
    if (const char* value = std::getenv(kDataEnvironmentVariable)) env_ = value;
  }
  ~EnvironmentGuard() {
    fs::current_path(cwd_);
    if (env_) {
      setenv(kDataEnvironmentVariable, env_->c_str(), 1);
    } else {
      unsetenv(kDataEnvironmentVariable);
    }
  }

 private:
  fs::path cwd_;
  std::optional<std::string> env_;
};

TEST(LasaDatasetTest, DataFolderResolution) {
  EnvironmentGuard guard;
  const auto empty = FreshTempDir("lasa_resolution");
  fs::current_path(empty);
  unsetenv(kDataEnvironmentVariable);
  // Nothing given, no data/lasa here: the error says where it looked and how
  // to supply the folder.
  try {
    ResolveLasaFolder(std::nullopt);
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("LASA data not found"), std::string::npos) << message;
    EXPECT_NE(message.find((fs::current_path() / "data/lasa").string()), std::string::npos) << message;
    EXPECT_NE(message.find("--data"), std::string::npos) << message;
    EXPECT_NE(message.find("DIFFEOFLOW_DATA"), std::string::npos) << message;
  }
  EXPECT_THROW(LoadShape("Angle", std::nullopt), InputError);
  EXPECT_EQ(LoadShape("synthetic", std::nullopt).shape, "synthetic");  // needs no data
  // data/lasa under the working directory.
  fs::create_directories(empty / "data/lasa");
  fs::copy_file(fs::path(kDataDir) / "Line.mat", empty / "data/lasa/Line.mat");
  EXPECT_EQ(ResolveLasaFolder(std::nullopt), "data/lasa");
  // The environment variable wins over the default, --data over both.
  setenv(kDataEnvironmentVariable, kDataDir.c_str(), 1);
  EXPECT_EQ(ResolveLasaFolder(std::nullopt), kDataDir);
  EXPECT_EQ(ResolveLasaFolder((empty / "data/lasa").string()), (empty / "data/lasa").string());
  // A folder given explicitly is not silently replaced by another one.
  try {
    ResolveLasaFolder((empty / "nowhere").string());
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find((empty / "nowhere").string()), std::string::npos);
    EXPECT_NE(std::string(error.what()).find("given by --data"), std::string::npos) << error.what();
  }
  setenv(kDataEnvironmentVariable, (empty / "nowhere").string().c_str(), 1);
  EXPECT_THROW(ResolveLasaFolder(std::nullopt), InputError);
  fs::current_path(fs::temp_directory_path());
  fs::remove_all(empty);
}

}  // namespace
}  // namespace diffeoflow

namespace diffeoflow {
namespace {

namespace mat = testing::mat;
using testing::WriteTextFile;

// The byte-built files of the broken cases above are valid when nothing is
// cut or declared wrong: the loader reads them back exactly, so those cases
// fail for the reason they name.
TEST(LasaDatasetTest, HandBuiltMatFilesLoad) {
  const auto dir = FreshTempDir("lasa_hand_built");
  const auto demos = LasaLikeDemos(3, 1000);
  std::vector<std::string> cells;
  for (const auto& demo : demos) cells.push_back(mat::DemoStruct(demo.pos, demo.t, 1000));
  const std::string plain = mat::DemosFile(cells, 3);
  for (const auto& [name, bytes] : {std::pair<std::string, std::string>{"plain", plain},
                                    {"compressed", mat::Compressed(plain)}}) {
    SCOPED_TRACE(name);
    const std::string path = (dir / (name + ".mat")).string();
    WriteTextFile(path, bytes);
    const auto raw = ReadLasaFile(path);
    ASSERT_EQ(raw.size(), 3u);
    for (size_t i = 0; i < 3; ++i) {
      EXPECT_EQ(raw[i].pos, demos[i].pos);
      EXPECT_EQ(raw[i].t, demos[i].t.transpose());
    }
  }
  fs::remove_all(dir);
}

// Single-bit flips anywhere after the header text of a real compressed LASA
// file: each copy is rejected, or (a flip in bits zlib ignores) loads the
// very same data. matio alone loaded many of them, some with changed data.
TEST(LasaDatasetTest, BitFlippedCopiesAreRejectedOrIdentical) {
  const std::string original = (fs::path(kDataDir) / "Angle.mat").string();
  const auto reference = ReadLasaFile(original);
  std::ifstream in(original, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GT(bytes.size(), 1000u);
  const auto dir = FreshTempDir("lasa_bit_flips");
  const std::string path = (dir / "flipped.mat").string();
  int rejected = 0, identical = 0;
  constexpr int kFlips = 100;
  for (int k = 0; k < kFlips; ++k) {
    // Evenly spread over the elements (bytes 128 on), every bit position.
    const size_t offset = 128 + (bytes.size() - 128) * k / kFlips;
    std::string copy = bytes;
    copy[offset] = static_cast<char>(copy[offset] ^ (1 << (k % 8)));
    WriteTextFile(path, copy);
    try {
      const auto raw = ReadLasaFile(path);
      ASSERT_EQ(raw.size(), reference.size()) << "flip at byte " << offset;
      for (size_t i = 0; i < raw.size(); ++i) {
        ASSERT_EQ(raw[i].pos, reference[i].pos) << "flip at byte " << offset << " changed demo " << i;
        ASSERT_EQ(raw[i].t, reference[i].t) << "flip at byte " << offset << " changed demo " << i;
      }
      ++identical;
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(path), std::string::npos) << error.what();
      ++rejected;
    }
  }
  std::printf("  %d of %d flipped copies rejected, %d load the same data\n", rejected, kFlips, identical);
  EXPECT_EQ(rejected + identical, kFlips);
  fs::remove_all(dir);
}

// Inputs that are not regular files are refused before they are read:
// a FIFO would block forever, a directory gave a stream error.
TEST(LasaDatasetTest, NonRegularFilesAreRefused) {
  const auto dir = FreshTempDir("lasa_non_regular");
  const std::string fifo = (dir / "fifo.mat").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (const auto& [path, phrase] : {std::pair<std::string, std::string>{fifo, "not a regular file"},
                                     {dir.string(), "is a directory"},
                                     {"/dev/zero", "not a regular file"}}) {
    try {
      ReadLasaFile(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(path + ": " + phrase), std::string::npos) << error.what();
    }
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace diffeoflow
