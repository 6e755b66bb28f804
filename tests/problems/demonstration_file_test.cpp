// Own demonstration files: the CSV and .npz readers, the preprocessing, and
// every bad input the header lists.
#include "problems/data/demonstration_file.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>

#include "integrators/base/errors.hpp"
#include "problems/data/npz_reader.hpp"
#include "tests/support/lasa_mat_writer.hpp"
#include "tests/support/npz_writer.hpp"
#include "tests/support/error_of.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;
using testing::FreshTempDir;
using testing::Npz;
using testing::NpzMember;
using testing::NpyF8;
using testing::NpyHeader;
using testing::NpyI8;

using testing::ErrorOf;

::testing::AssertionResult Mentions(const std::string& message, const std::vector<std::string>& parts) {
  if (message.empty()) return ::testing::AssertionFailure() << "no InputError";
  if (message.find('\n') != std::string::npos) return ::testing::AssertionFailure() << "not one line: " << message;
  for (const auto& part : parts) {
    if (message.find(part) == std::string::npos) {
      return ::testing::AssertionFailure() << "'" << message << "' does not mention '" << part << "'";
    }
  }
  return ::testing::AssertionSuccess();
}

void WriteFile(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
}

DemonstrationSet FromCsv(const std::string& text, DemonstrationFileOptions options = {}) {
  return PreprocessDemonstrations(ParseDemonstrationCsv(text, "demos.csv"), options, "demos", "demos.csv");
}

// Two 3-D demos ending at (1, 2, 3); the second has ids 7 and a time offset.
const std::string kCsv3d =
    "demo,t,x1,x2,x3\n"
    "0,0,0,0,0\n"
    "0,0.5,0.5,1,2\n"
    "0,1,1,2,3\n"
    "7,10,3,4,5\n"
    "7,10.25,2,3,4\n"
    "7,10.75,1,2,3\n";

TEST(DemonstrationCsvTest, ReadsDemosTimesAndForwardDifferences) {
  const DemonstrationSet set = FromCsv(kCsv3d);
  ASSERT_EQ(set.Dim(), 3);
  ASSERT_EQ(set.demos.size(), 2u);
  EXPECT_EQ(set.shape, "demos");
  EXPECT_EQ(set.source, "demos.csv");
  // Every demo starts at t = 0.
  EXPECT_DOUBLE_EQ(set.demos[1].t[0], 0.0);
  EXPECT_DOUBLE_EQ(set.demos[1].t[2], 0.75);
  EXPECT_DOUBLE_EQ(set.dt, 0.0);  // the demos are not sampled alike
  // Per coordinate ranges [0, 3], [0, 4], [0, 5] map to [-0.5, 0.5].
  EXPECT_TRUE(set.normalisation.min.isApprox(Eigen::Vector3d(0, 0, 0)));
  EXPECT_TRUE(set.normalisation.max.isApprox(Eigen::Vector3d(3, 4, 5)));
  EXPECT_NEAR(set.demos[1].x(0, 0), 0.5, 1e-15);
  EXPECT_NEAR(set.demos[0].x(2, 0), -0.5, 1e-15);
  // Goal: the common end (1, 2, 3), normalised.
  EXPECT_TRUE(set.normalisation.ToDataset(set.goal).isApprox(Eigen::Vector3d(1, 2, 3), 1e-14));
  // Forward differences in normalised units: (x1 - x0) / dt / range.
  EXPECT_NEAR(set.demos[1].x_dot(0, 0), (2.0 - 3.0) / 0.25 / 3.0, 1e-14);
  EXPECT_NEAR(set.demos[1].x_dot(2, 1), (3.0 - 4.0) / 0.5 / 5.0, 1e-14);
  EXPECT_TRUE(set.demos[0].x_dot.col(2).isZero(0.0));
}

TEST(DemonstrationCsvTest, TakesTheFilesVelocitiesUnlessToldOtherwise) {
  const std::string csv =
      "demo,t,x1,xdot1\n"
      "0,0,0,5\n"
      "0,1,2,7\n"
      "0,2,4,0\n";
  const DemonstrationSet from_file = FromCsv(csv);
  EXPECT_NEAR(from_file.demos[0].x_dot(0, 1), 7.0 / 4.0, 1e-15);  // range 4
  DemonstrationFileOptions options;
  options.velocities = VelocitySource::kDifferences;
  EXPECT_NEAR(FromCsv(csv, options).demos[0].x_dot(0, 1), 0.5, 1e-15);
  options.velocities = VelocitySource::kFile;
  EXPECT_NEAR(FromCsv(csv, options).demos[0].x_dot(0, 0), 5.0 / 4.0, 1e-15);
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(kCsv3d, options); }), {"demos.csv", "no xdot"}));
}

TEST(DemonstrationCsvTest, ToleratesPaddingCrlfBlankLinesAndPlusSigns) {
  const std::string csv =
      " demo , t ,x1\r\n"
      "\r\n"
      "3, +0 , -1\r\n"
      "3,1e-1,+0.5e0\r\n"
      "\n"
      "1,0,2\r\n"
      "1,0.2,0.5\r\n";
  const DemonstrationSet set = FromCsv(csv);
  ASSERT_EQ(set.demos.size(), 2u);
  EXPECT_EQ(set.demos[0].x.cols(), 2);
  EXPECT_TRUE(set.normalisation.ToDataset(set.goal).isApprox(Eigen::VectorXd::Constant(1, 0.5)));
}

TEST(DemonstrationCsvTest, UniformNormalisationKeepsRatiosAndAcceptsAConstantCoordinate) {
  const std::string csv =
      "demo,t,x1,x2\n"
      "0,0,0,1\n"
      "0,1,4,1\n"
      "1,0,8,1\n"
      "1,1,4,1\n";
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv); }), {"coordinate x2", "uniform"}));
  DemonstrationFileOptions options;
  options.normalisation = DemoNormalisation::kUniform;
  const DemonstrationSet set = FromCsv(csv, options);
  const Eigen::VectorXd range = set.normalisation.max - set.normalisation.min;
  EXPECT_DOUBLE_EQ(range[0], 8.0);
  EXPECT_DOUBLE_EQ(range[1], 8.0);
  EXPECT_NEAR(set.demos[0].x(1, 0), 0.0, 1e-15);  // the constant is the box's centre
  EXPECT_NEAR(set.demos[1].x(0, 0), 0.5, 1e-15);
}

TEST(DemonstrationCsvTest, GoalGivenOrMeanWithinTheTolerance) {
  // Ends 0.02 apart on a range of 2: 0.01 normalised from their mean.
  const std::string csv =
      "demo,t,x1\n"
      "0,0,-1\n"
      "0,1,0.98\n"
      "1,0,1\n"
      "1,1,1.0\n";
  DemonstrationFileOptions options;
  options.goal_tolerance = 0.0049;
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv, options); }),
                       {"demos.csv", "demo 0 (from line 2)", "demos_goal_tolerance", "common goal"}));
  options.goal_tolerance = 0.0051;
  EXPECT_NEAR(FromCsv(csv, options).normalisation.ToDataset(FromCsv(csv, options).goal)[0], 0.99, 1e-14);
  options.goal = Eigen::VectorXd::Constant(1, 1.0);
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv, options); }), {"demo 0 (from line 2)"}));
  options.goal_tolerance = 0.011;
  const DemonstrationSet set = FromCsv(csv, options);
  EXPECT_NEAR(set.normalisation.ToDataset(set.goal)[0], 1.0, 1e-14);
  options.goal = Eigen::Vector2d(1, 1);
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv, options); }), {"demos_goal", "d = 1"}));
}

TEST(DemonstrationCsvTest, SmoothingKeepsCubicsAndDampsNoise) {
  // x = cubic + alternating noise; a Savitzky-Golay filter of order 3
  // passes the cubic through and averages the noise down.
  std::string csv = "demo,t,x1\n";
  const int n = 40;
  auto cubic = [](double t) { return 0.3 * t * t * t - t * t + 0.5 * t; };
  for (int j = 0; j < n; ++j) {
    const double t = j / double(n - 1);
    std::ostringstream row;
    row.precision(17);
    row << "0," << t << "," << cubic(t) + (j % 2 ? 1e-3 : -1e-3) << "\n";
    csv += row.str();
  }
  DemonstrationFileOptions options;
  options.goal_tolerance = 1.0;
  const DemonstrationSet raw = FromCsv(csv, options);
  options.smoothing_window = 11;
  const DemonstrationSet smooth = FromCsv(csv, options);
  // In the interior, where the filter is the convolution with the kernel
  // of 11 points (-36, 9, 44, 69, 84, 89, 84, 69, 44, 9, -36) / 429, whose
  // response to (-1)^j is 61 / 429 = 0.14.
  auto error = [&](const DemonstrationSet& set) {
    double worst = 0.0;
    for (int j = 5; j < n - 5; ++j) {
      const double x = set.normalisation.ToDataset(set.demos[0].x.col(j))[0];
      worst = std::max(worst, std::abs(x - cubic(j / double(n - 1))));
    }
    return worst;
  };
  EXPECT_NEAR(error(raw), 1e-3, 1e-12);
  EXPECT_LT(error(smooth), 0.15e-3);
  EXPECT_GT(error(smooth), 0.13e-3);
  options.smoothing_window = 41;
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv, options); }), {"demo 0", "fewer than demos_smoothing_window"}));
  options.smoothing_window = 4;
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(csv, options); }), {"demos_smoothing_window", "odd"}));
}

TEST(DemonstrationCsvTest, FixedNormalisationIsUsedAsItIsAndMustMatchD) {
  DemonstrationFileOptions options;
  Normalisation normalisation;
  normalisation.min = Eigen::Vector3d(-10, -10, -10);
  normalisation.max = Eigen::Vector3d(10, 10, 10);
  options.fixed_normalisation = normalisation;
  const DemonstrationSet set = FromCsv(kCsv3d, options);
  EXPECT_NEAR(set.demos[0].x(0, 2), 1.0 / 20.0, 1e-15);
  normalisation.min = Eigen::Vector2d(-10, -10);
  normalisation.max = Eigen::Vector2d(10, 10);
  options.fixed_normalisation = normalisation;
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(kCsv3d, options); }), {"demos.csv", "d = 3", "the model has d = 2"}));
}

TEST(DemonstrationCsvTest, EachBadFileIsOneLineNamingTheFileAndTheRow) {
  struct Case {
    std::string csv;
    std::vector<std::string> parts;
  };
  const std::vector<Case> cases = {
      {"", {"demos.csv", "empty file"}},
      {"demo,t\n0,0\n", {"line 1", "header"}},
      {"demo,time,x1\n", {"line 1", "header"}},
      {"demo,t,x1,x3\n", {"line 1"}},
      {"demo,t,x1,x2,xdot1,xdot3\n", {"line 1", "xdot2"}},
      {"demo,t,x1\n", {"no samples"}},
      {"demo,t,x1\n\n\n", {"no samples"}},
      {"demo,t,x1,x2\n0,0,1,2\n0,1,1\n", {"line 3", "ragged", "3 fields", "4"}},
      {"demo,t,x1,x2\n0,0,1,2,3\n", {"line 2", "ragged"}},
      {"demo,t,x1\n0,0,nan\n0,1,1\n", {"line 2", "column 'x1'", "finite", "nan"}},
      {"demo,t,x1\n0,0,1\n0,inf,1\n", {"line 3", "column 't'", "inf"}},
      {"demo,t,x1\n0,0,1e999\n0,1,1\n", {"line 2", "column 'x1'"}},
      {"demo,t,x1\n0,0,one\n", {"line 2", "column 'x1'", "one"}},
      {"demo,t,x1\n0,0,\n", {"line 2", "column 'x1'"}},
      {"demo,t,x1\n0,0,1 2\n", {"line 2", "column 'x1'"}},
      {"demo,t,x1\n-1,0,1\n", {"line 2", "column 'demo'"}},
      {"demo,t,x1\n0.5,0,1\n", {"line 2", "column 'demo'"}},
      {"demo,t,x1\n0,0,1\n1,0,1\n1,1,1\n", {"line 2", "demo 0", "single sample"}},
      {"demo,t,x1\n0,0,1\n0,1,1\n1,0,3\n", {"line 4", "demo 1", "single sample"}},
      {"demo,t,x1\n0,0,1\n0,0,2\n", {"line 3", "column 't'", "not after", "increase"}},
      {"demo,t,x1\n0,1,1\n0,0.5,2\n", {"line 3", "not after"}},
      {"demo,t,x1\n0,0,1\n0,1,1\n1,0,2\n1,1,1\n0,2,1\n0,3,1\n", {"line 6", "demo 0 appears again"}},
  };
  for (const Case& c : cases) {
    EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(c.csv); }), c.parts)) << c.csv;
  }
  // d > kMaxDim position columns.
  std::string header = "demo,t";
  for (int c = 1; c <= 17; ++c) header += ",x" + std::to_string(c);
  EXPECT_TRUE(Mentions(ErrorOf([&] { FromCsv(header + "\n"); }), {"line 1", "d = 17", "16"}));
}

TEST(DemonstrationCsvTest, RowsBeyondTheCapAreRefusedBeforeTheyAreStored) {
  std::string csv = "demo,t,x1\n";
  csv.reserve(csv.size() + 16 * (kMaxDemonstrationSamples + 1));
  for (long long r = 0; r <= kMaxDemonstrationSamples; ++r) csv += "0," + std::to_string(r) + ",0\n";
  EXPECT_TRUE(Mentions(ErrorOf([&] { ParseDemonstrationCsv(csv, "big.csv"); }),
                       {"big.csv", "line " + std::to_string(kMaxDemonstrationSamples + 2), "limit"}));
  // More demos than the cap: demo ids 0, 1, ... with two rows each.
  std::string many = "demo,t,x1\n";
  for (int k = 0; k <= kMaxDemonstrations; ++k) many += std::to_string(k) + ",0,0\n" + std::to_string(k) + ",1,0\n";
  EXPECT_TRUE(Mentions(ErrorOf([&] { ParseDemonstrationCsv(many, "many.csv"); }), {"many.csv", "demos"}));
}

// --- .npz

std::string Demo3dNpz(bool compressed, bool with_velocities = false) {
  // The rows of kCsv3d.
  std::vector<NpzMember> members = {
      {"demo.npy", NpyI8({6}, {0, 0, 0, 7, 7, 7})},
      {"t.npy", NpyF8({6}, {0, 0.5, 1, 10, 10.25, 10.75})},
      {"x.npy", NpyF8({6, 3}, {0, 0, 0, 0.5, 1, 2, 1, 2, 3, 3, 4, 5, 2, 3, 4, 1, 2, 3})},
  };
  if (with_velocities) members.push_back({"xdot.npy", NpyF8({6, 3}, std::vector<double>(18, 0.5))});
  return Npz(members, compressed);
}

TEST(DemonstrationNpzTest, StoredAndDeflatedArchivesReadAsTheCsv) {
  const DemonstrationSet csv = FromCsv(kCsv3d);
  for (bool compressed : {false, true}) {
    const DemonstrationSet npz = PreprocessDemonstrations(
        ParseDemonstrationNpz(Demo3dNpz(compressed), "d.npz"), {}, "d", "d.npz");
    ASSERT_EQ(npz.demos.size(), csv.demos.size());
    for (size_t k = 0; k < csv.demos.size(); ++k) {
      EXPECT_EQ(npz.demos[k].x, csv.demos[k].x);
      EXPECT_EQ(npz.demos[k].x_dot, csv.demos[k].x_dot);
      EXPECT_EQ(npz.demos[k].t, csv.demos[k].t);
    }
  }
  const DemonstrationTable with = ParseDemonstrationNpz(Demo3dNpz(true, true), "d.npz");
  EXPECT_TRUE(with.has_velocities);
  EXPECT_DOUBLE_EQ(with.x_dot[1](2, 0), 0.5);
}

// np.savez(f, demo=[0, 0, 1, 1], t=[0, 0.5, 0, 0.25],
//   x=[[1, 2, 3], [0, 0, 0], [-1, 4, 2], [0, 0, 0]]) by NumPy 1.24.2, as hex.
const char* const kNumpyStoredHex =
    "504b0304140000000000000021006b15123ba0000000a00000000800140064656d6f2e6e707901001000a00000000000"
    "0000a000000000000000934e554d5059010076007b276465736372273a20273c6938272c2027666f727472616e5f6f72"
    "646572273a2046616c73652c20277368617065273a2028342c292c207d20202020202020202020202020202020202020"
    "20202020202020202020202020202020202020202020202020202020202020202020202020202020200a000000000000"
    "0000000000000000000001000000000000000100000000000000504b0304140000000000000021006fef1a7aa0000000"
    "a000000005001400742e6e707901001000a000000000000000a000000000000000934e554d5059010076007b27646573"
    "6372273a20273c6638272c2027666f727472616e5f6f72646572273a2046616c73652c20277368617065273a2028342c"
    "292c207d2020202020202020202020202020202020202020202020202020202020202020202020202020202020202020"
    "202020202020202020202020202020200a0000000000000000000000000000e03f0000000000000000000000000000d0"
    "3f504b030414000000000000002100d71e8935e0000000e000000005001400782e6e707901001000e000000000000000"
    "e000000000000000934e554d5059010076007b276465736372273a20273c6638272c2027666f727472616e5f6f726465"
    "72273a2046616c73652c20277368617065273a2028342c2033292c207d20202020202020202020202020202020202020"
    "2020202020202020202020202020202020202020202020202020202020202020202020202020200a000000000000f03f"
    "00000000000000400000000000000840000000000000000000000000000000000000000000000000000000000000f0bf"
    "00000000000010400000000000000040000000000000000000000000000000000000000000000000504b010214031400"
    "00000000000021006b15123ba0000000a000000008000000000000000000000080010000000064656d6f2e6e7079504b"
    "01021403140000000000000021006fef1a7aa0000000a00000000500000000000000000000008001da000000742e6e70"
    "79504b0102140314000000000000002100d71e8935e0000000e00000000500000000000000000000008001b101000078"
    "2e6e7079504b050600000000030003009c000000c80200000000";

// np.savez_compressed(f, demo=[0, 0, 1, 1], t=[0, 0.5, 0, 0.25],
//   x=[[1, 2, 3], [0, 0, 0], [-1, 4, 2], [0, 0, 0]]) by NumPy 1.24.2, as hex.
const char* const kNumpyCompressedHex =
    "504b0304140000000800000021006b15123b4a000000a00000000800140064656d6f2e6e707901001000a00000000000"
    "00004a000000000000009bec17ea1b10c9c850c650ad9e925a9c5ca46ea5a06e9369a1aea3a09e965f54529498179f5f"
    "94920a12774bcc294e058a17672416a402f91a263a9a3a0ab50a14002e0634c088460300504b03041400000008000000"
    "21006fef1a7a4d000000a000000005001400742e6e707901001000a0000000000000004d000000000000009bec17ea1b"
    "10c9c850c650ad9e925a9c5ca46ea5a06e9366a1aea3a09e965f54529498179f5f94920a12774bcc294e058a17672416"
    "a402f91a263a9a3a0ab50a14002e0614f0c01e957fc11e00504b030414000000080000002100d71e89355e000000e000"
    "000005001400782e6e707901001000e0000000000000005e000000000000009bec17ea1b10c9c850c650ad9e925a9c5c"
    "a46ea5a06e9366a1aea3a09e965f54529498179f5f94920a12774bcc294e058a17672416a402f91a263a0ac69a3a0ab5"
    "0a64032e0630f8600fa1191c20140794c6053eec87d002307538d50300504b01021403140000000800000021006b1512"
    "3b4a000000a000000008000000000000000000000080010000000064656d6f2e6e7079504b0102140314000000080000"
    "0021006fef1a7a4d000000a0000000050000000000000000000000800184000000742e6e7079504b0102140314000000"
    "080000002100d71e89355e000000e0000000050000000000000000000000800108010000782e6e7079504b0506000000"
    "00030003009c0000009d0100000000";

std::string FromHex(const std::string& hex) {
  std::string bytes;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) bytes.push_back(static_cast<char>(std::stoi(hex.substr(i, 2), nullptr, 16)));
  return bytes;
}

TEST(DemonstrationNpzTest, ReadsWhatNumpyWrites) {
  for (const char* hex : {kNumpyStoredHex, kNumpyCompressedHex}) {
    const DemonstrationTable table = ParseDemonstrationNpz(FromHex(hex), "numpy.npz");
    ASSERT_EQ(table.dim, 3);
    ASSERT_EQ(table.x.size(), 2u);
    EXPECT_FALSE(table.has_velocities);
    EXPECT_EQ(table.x[0].col(0), Eigen::Vector3d(1, 2, 3));
    EXPECT_EQ(table.x[1].col(0), Eigen::Vector3d(-1, 4, 2));
    EXPECT_EQ(table.t[1], Eigen::Vector2d(0, 0.25));
  }
}

TEST(DemonstrationNpzTest, FortranOrderFloat32AndIntegerArrays) {
  // x of shape (3, 2) in Fortran order: the first index fastest on disk.
  std::string x = NpyHeader("<f8", {3, 2}, /*fortran=*/true);
  for (double v : {1.0, 2.0, 3.0, 10.0, 20.0, 30.0}) {
    std::uint64_t bits;
    std::memcpy(&bits, &v, 8);
    testing::PutLe(&x, bits, 8);
  }
  std::string t = NpyHeader("<f4", {3});
  for (float v : {0.0f, 0.5f, 1.0f}) {
    std::uint32_t bits;
    std::memcpy(&bits, &v, 4);
    testing::PutLe(&t, bits, 4);
  }
  std::string demo = NpyHeader("<i4", {3});
  for (int i = 0; i < 3; ++i) testing::PutLe(&demo, 2, 4);
  const DemonstrationTable table =
      ParseDemonstrationNpz(Npz({{"x.npy", x}, {"t.npy", t}, {"demo.npy", demo}}, false), "f.npz");
  ASSERT_EQ(table.x.size(), 1u);
  EXPECT_EQ(table.ids[0], 2);
  EXPECT_DOUBLE_EQ(table.x[0](0, 1), 2.0);   // x[1, 0]
  EXPECT_DOUBLE_EQ(table.x[0](1, 2), 30.0);  // x[2, 1]
  EXPECT_DOUBLE_EQ(table.t[0][1], 0.5);
  // A negative i1 is sign-extended.
  std::string small = NpyHeader("|i1", {2});
  small.push_back(static_cast<char>(-3));
  small.push_back(5);
  const NpyArray array = ReadNpy(small, "small");
  EXPECT_EQ(array.values, (std::vector<double>{-3.0, 5.0}));
}

TEST(DemonstrationNpzTest, EachBadArchiveIsOneLineNamingTheFileAndTheProblem) {
  const std::string good = Demo3dNpz(true);
  const std::string stored = Demo3dNpz(false);
  auto parse = [](const std::string& bytes) { ParseDemonstrationNpz(bytes, "bad.npz"); };
  auto with = [](std::vector<NpzMember> members) { return Npz(members, false); };
  const std::string demo = NpyI8({3}, {0, 0, 0}), t = NpyF8({3}, {0, 1, 2});
  const std::string x = NpyF8({3, 1}, {0, 1, 2});
  struct Case {
    std::string bytes;
    std::vector<std::string> parts;
  };
  std::vector<Case> cases = {
      {"", {"bad.npz", "not a ZIP"}},
      {"PK\x03\x04 not really a zip at all, just some bytes", {"bad.npz", "not a ZIP"}},
      {good.substr(0, good.size() - 5), {"bad.npz"}},
      {good.substr(good.size() / 2), {"bad.npz"}},
      {with({{"demo.npy", demo}, {"t.npy", t}}), {"no array 'x'"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", x}, {"y.npy", x}}), {"array 'y'", "unknown"}},
      {with({{"demo.npy", demo}, {"t.npy", NpyF8({2}, {0, 1})}, {"x.npy", x}}), {"array 't'", "shape (3)"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", NpyF8({2, 1}, {0, 1})}}), {"array 'x'"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", x}, {"xdot.npy", NpyF8({3, 2}, std::vector<double>(6))}}),
       {"array 'xdot'"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", NpyF8({3, 1}, {0, NAN, 2})}}), {"row 1", "array 'x'", "finite"}},
      {with({{"demo.npy", demo}, {"t.npy", NpyF8({3}, {0, 1, 1})}, {"x.npy", x}}), {"row 2", "not after"}},
      {with({{"demo.npy", NpyF8({3}, {0, 0.5, 0})}, {"t.npy", t}, {"x.npy", x}}), {"row 1", "array 'demo'"}},
      {with({{"demo.npy", NpyI8({3}, {0, 1, 1})}, {"t.npy", t}, {"x.npy", x}}), {"row 0", "single sample"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", x.substr(0, x.size() - 8)}}), {"member 'x.npy'", "data bytes"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", NpyHeader(">f8", {3, 1}) + std::string(24, '\0')}}),
       {"'>f8'", "big-endian"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", NpyHeader("|O", {3, 1}) + std::string(24, '\0')}}),
       {"'|O'", "object arrays are never read"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x", x}}), {"member 'x'", "NAME.npy"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", x}, {"x.npy", x}}), {"member 'x.npy'", "twice"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", "\x93NUMPZ"}}), {"member 'x.npy'", "magic"}},
      {with({{"demo.npy", demo}, {"t.npy", t}, {"x.npy", x.substr(0, 40)}}), {"member 'x.npy'"}},
  };
  // A flipped data byte fails the CRC (stored) or the stream (deflated).
  std::string flipped = stored;
  flipped[flipped.find("\x93NUMPY") + 80] ^= 0x40;
  cases.push_back({flipped, {"bad.npz", "CRC-32"}});
  // The declared uncompressed size of the first member, one byte larger
  // than what the deflate stream holds (central directory, offset 24).
  std::string longer = good;
  const size_t central = longer.find("PK\x01\x02");
  longer[central + 24] = static_cast<char>(static_cast<unsigned char>(longer[central + 24]) + 1);
  cases.push_back({longer, {"bad.npz", "inflates to"}});
  // A local header offset beyond the archive.
  std::string offset = good;
  offset[central + 45] = 0x70;
  cases.push_back({offset, {"bad.npz", "local header"}});
  // Compression method 12 (bzip2).
  std::string method = good;
  method[central + 10] = 12;
  cases.push_back({method, {"compression method 12"}});
  // Encrypted.
  std::string encrypted = good;
  encrypted[central + 8] = 1;
  cases.push_back({encrypted, {"encrypted"}});
  // More members than the cap (the count in the end record).
  std::string many = good;
  const size_t end = many.rfind("PK\x05\x06");
  many[end + 10] = static_cast<char>(kMaxNpzMembers + 1);
  cases.push_back({many, {"members", "limit"}});
  // More values than the cap, as one-byte integers: refused before the
  // conversion to double allocates 8 bytes each.
  const long long n = static_cast<long long>(kMaxNpyElements) + 1;
  cases.push_back({with({{"demo.npy", NpyHeader("|u1", {n}) + std::string(static_cast<size_t>(n), '\0')}}),
                   {"member 'demo.npy'", "values", "limit"}});
  for (size_t i = 0; i < cases.size(); ++i) {
    EXPECT_TRUE(Mentions(ErrorOf([&] { parse(cases[i].bytes); }), cases[i].parts)) << "case " << i;
  }
}

// Damaged archives and CSV files (random byte changes and truncations of
// good ones) are InputErrors or read, never another exception or a crash:
// a cheap stand-in for fuzzing, run on every test run (under ASan with
// scripts/sanitize.sh).
TEST(DemonstrationFileTest, DamagedFilesAreInputErrorsNeverCrashes) {
  std::mt19937_64 rng(11);
  int refused = 0, read = 0;
  const std::vector<std::string> seeds = {Demo3dNpz(true), Demo3dNpz(false, true), kCsv3d};
  for (int trial = 0; trial < 3000; ++trial) {
    const std::string& seed = seeds[trial % seeds.size()];
    std::string bytes = seed;
    const int changes = 1 + static_cast<int>(rng() % 4);
    for (int c = 0; c < changes; ++c) {
      const size_t at = rng() % bytes.size();
      switch (rng() % 3) {
        case 0: bytes[at] = static_cast<char>(rng()); break;
        case 1: bytes[at] = static_cast<char>(bytes[at] ^ (1 << (rng() % 8))); break;
        default: bytes.resize(std::max<size_t>(1, at)); break;
      }
    }
    try {
      if (&seed == &seeds[2]) {
        PreprocessDemonstrations(ParseDemonstrationCsv(bytes, "f.csv"), {}, "f", "f.csv");
      } else {
        PreprocessDemonstrations(ParseDemonstrationNpz(bytes, "f.npz"), {}, "f", "f.npz");
      }
      ++read;
    } catch (const InputError&) {
      ++refused;
    }
  }
  // Both outcomes occur: the damage is not always fatal, nor always harmless.
  EXPECT_GT(refused, 1000);
  EXPECT_GT(read, 10);
}

// --- files

TEST(DemonstrationFileTest, ReadsCsvAndNpzByExtensionAndRefusesWhatIsNotARegularFile) {
  const fs::path dir = FreshTempDir("demonstration_file");
  WriteFile(dir / "walk.csv", kCsv3d);
  WriteFile(dir / "walk.npz", Demo3dNpz(true));
  const DemonstrationSet csv = LoadDemonstrationFile((dir / "walk.csv").string(), {});
  const DemonstrationSet npz = LoadDemonstrationFile((dir / "walk.npz").string(), {});
  EXPECT_EQ(csv.shape, "walk");
  EXPECT_EQ(csv.source, (dir / "walk.csv").string());
  EXPECT_EQ(npz.demos[1].x, csv.demos[1].x);
  // A CSV named .npz is not a ZIP archive, and the error says so.
  WriteFile(dir / "fake.npz", kCsv3d);
  EXPECT_TRUE(Mentions(ErrorOf([&] { LoadDemonstrationFile((dir / "fake.npz").string(), {}); }),
                       {"fake.npz", "not a ZIP"}));
  EXPECT_TRUE(Mentions(ErrorOf([&] { LoadDemonstrationFile(dir.string(), {}); }), {"directory"}));
  ASSERT_EQ(::mkfifo((dir / "fifo.csv").c_str(), 0600), 0);
  EXPECT_TRUE(Mentions(ErrorOf([&] { LoadDemonstrationFile((dir / "fifo.csv").string(), {}); }),
                       {"fifo.csv", "not a regular file"}));
  EXPECT_TRUE(Mentions(ErrorOf([&] { LoadDemonstrationFile((dir / "missing.csv").string(), {}); }),
                       {"missing.csv", "cannot open"}));
  // Larger than the cap: a sparse file, refused before it is read.
  {
    std::ofstream big(dir / "big.csv", std::ios::binary);
  }
  fs::resize_file(dir / "big.csv", kMaxDemonstrationFileBytes + 1);
  EXPECT_TRUE(Mentions(ErrorOf([&] { LoadDemonstrationFile((dir / "big.csv").string(), {}); }),
                       {"big.csv", "limit"}));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace diffeoflow
