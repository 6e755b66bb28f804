// `diffeoflow data`: listing, CSV output (round trip to full precision),
// atomic writes, and one-line errors for every kind of bad input, checked
// both through the library and by running the CLI binary.
#include "experiments/commands/data_command.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "experiments/output/atomic_file.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/shape_catalog.hpp"
#include "tests/support/lasa_mat_writer.hpp"
#include "tests/support/cli.hpp"

namespace diffeoflow {
namespace {

using testing::CliResult;
using testing::Quote;
using testing::ReadAll;
using testing::RunCli;

namespace fs = std::filesystem;
using testing::BrokenMatCases;
using testing::FreshTempDir;

const std::string kDataDir = DIFFEOFLOW_TEST_DATA_DIR;

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::stringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// No file in dir whose name starts with `stem` (the output or its temporary).
::testing::AssertionResult NothingLeft(const fs::path& dir, const std::string& stem) {
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().filename().string().rfind(stem, 0) == 0) {
      return ::testing::AssertionFailure() << "left behind: " << entry.path();
    }
  }
  return ::testing::AssertionSuccess();
}

TEST(DataCommandTest, HelpDescribesTheOptions) {
  const CliResult help = RunCli("data --help");
  EXPECT_EQ(help.exit_code, 0);
  for (const char* option : {"--data", "--shape", "--csv"}) {
    EXPECT_NE(help.out.find(option), std::string::npos) << help.out;
  }
}

TEST(DataCommandTest, ListsEveryShapeWithCountsAndLengths) {
  const CliResult list = RunCli("data --data " + Quote(kDataDir));
  ASSERT_EQ(list.exit_code, 0) << list.err;
  EXPECT_EQ(list.err, "");
  const auto lines = Lines(list.out);
  ASSERT_EQ(lines.size(), 32u) << list.out;  // header + 30 LASA + synthetic
  const auto shapes = ListShapes(kDataDir);
  ASSERT_EQ(shapes.size(), 31u);
  EXPECT_EQ(list.out, FormatShapeTable(shapes));
  auto row = [&](const std::string& name) {
    for (const auto& line : lines) {
      if (line.rfind(name + " ", 0) == 0) return line;
    }
    return std::string();
  };
  EXPECT_NE(row("Angle").find("7   1645  no            7 x 235"), std::string::npos) << row("Angle");
  EXPECT_NE(row("Multi_Models_1").find("1626  yes           230 235 235 235 235 235 221"), std::string::npos)
      << row("Multi_Models_1");
  EXPECT_NE(row("synthetic").find("7   1400  no            7 x 200"), std::string::npos) << row("synthetic");
}

// Parses the CSV back into the demos' columns; returns false on a format error.
bool ParseCsv(const std::string& text, std::vector<std::vector<double>>& rows, std::string& header) {
  const auto lines = Lines(text);
  if (lines.empty()) return false;
  header = lines[0];
  for (size_t i = 1; i < lines.size(); ++i) {
    std::vector<double> row;
    std::stringstream in(lines[i]);
    for (std::string cell; std::getline(in, cell, ',');) {
      char* end = nullptr;
      row.push_back(std::strtod(cell.c_str(), &end));
      if (end == cell.c_str() || *end != '\0') return false;
    }
    rows.push_back(row);
  }
  return true;
}

TEST(DataCommandTest, CsvRoundTripsToFullPrecision) {
  const auto dir = FreshTempDir("data_csv");
  for (const std::string shape : {"Angle", "Multi_Models_1", "synthetic"}) {
    SCOPED_TRACE(shape);
    const fs::path csv = dir / (shape + ".csv");
    const CliResult run = RunCli("data --data " + Quote(kDataDir) + " --shape " + shape + " --csv " + Quote(csv.string()));
    ASSERT_EQ(run.exit_code, 0) << run.err;
    EXPECT_EQ(Lines(run.out).size(), 1u) << run.out;
    std::vector<std::vector<double>> rows;
    std::string header;
    ASSERT_TRUE(ParseCsv(ReadAll(csv), rows, header));
    EXPECT_EQ(header, "demo,index,t,x1,x2,xdot1,xdot2");
    const DemonstrationSet set = LoadShape(shape, kDataDir);
    ASSERT_EQ(rows.size(), static_cast<size_t>(set.NumPoints()));
    size_t r = 0;
    for (size_t i = 0; i < set.demos.size(); ++i) {
      const Demonstration& demo = set.demos[i];
      for (Eigen::Index j = 0; j < demo.x.cols(); ++j, ++r) {
        ASSERT_EQ(rows[r].size(), 7u);
        // %.17g then strtod is exact: compare with ==.
        EXPECT_EQ(rows[r][0], static_cast<double>(i));
        EXPECT_EQ(rows[r][1], static_cast<double>(j));
        EXPECT_EQ(rows[r][2], demo.t(j));
        EXPECT_EQ(rows[r][3], demo.x(0, j));
        EXPECT_EQ(rows[r][4], demo.x(1, j));
        EXPECT_EQ(rows[r][5], demo.x_dot(0, j));
        EXPECT_EQ(rows[r][6], demo.x_dot(1, j));
      }
    }
    EXPECT_EQ(ReadAll(csv), FormatDemonstrationsCsv(set));
  }
  EXPECT_TRUE(NothingLeft(dir, "Angle.csv.tmp"));
  fs::remove_all(dir);
}

// Runs `data --shape Angle --csv out.csv` on a folder whose Angle.mat is
// broken: one stderr line naming the file and the problem, exit 1, no
// output (nor temporary) left, and the same message as the library's.
void ExpectCliRejects(const fs::path& dir, const std::string& expected, const std::string& library_message) {
  const fs::path file = dir / "Angle.mat";
  const fs::path csv = dir / "out.csv";
  const CliResult run =
      RunCli("data --data " + Quote(dir.string()) + " --shape Angle --csv " + Quote(csv.string()));
  EXPECT_EQ(run.exit_code, 1);
  EXPECT_EQ(run.out, "");
  const auto lines = Lines(run.err);
  ASSERT_EQ(lines.size(), 1u) << run.err;
  EXPECT_EQ(lines[0], "diffeoflow: error: " + library_message);
  EXPECT_NE(lines[0].find(file.string()), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find(expected), std::string::npos) << lines[0];
  EXPECT_TRUE(NothingLeft(dir, "out.csv"));
  // The listing fails the same way.
  const CliResult list = RunCli("data --data " + Quote(dir.string()));
  EXPECT_EQ(list.exit_code, 1);
  EXPECT_EQ(Lines(list.err).size(), 1u) << list.err;
}

TEST(DataCommandTest, BrokenFilesGiveOneErrorLineAndNoOutput) {
  const auto dir = FreshTempDir("data_broken");
  for (const auto& c : BrokenMatCases((fs::path(kDataDir) / "Angle.mat").string())) {
    SCOPED_TRACE(c.name);
    const std::string file = (dir / "Angle.mat").string();
    c.make(file);
    std::string message;
    try {
      LoadShape("Angle", dir.string());
    } catch (const InputError& error) {
      message = error.what();
    }
    ASSERT_FALSE(message.empty()) << "library accepted " << c.name;
    ExpectCliRejects(dir, c.expected, message);
  }
  fs::remove_all(dir);
}

TEST(DataCommandTest, MissingFileUnknownShapeAndExistingOutputKept) {
  const auto dir = FreshTempDir("data_missing");
  testing::WriteLasaLikeMat((dir / "Line.mat").string(), testing::LasaLikeDemos());
  ExpectCliRejects(dir, "file not found", (dir / "Angle.mat").string() + ": file not found");

  const CliResult unknown = RunCli("data --data " + Quote(dir.string()) + " --shape Circle --csv " +
                                   Quote((dir / "out.csv").string()));
  EXPECT_EQ(unknown.exit_code, 1);
  ASSERT_EQ(Lines(unknown.err).size(), 1u) << unknown.err;
  EXPECT_NE(unknown.err.find("unknown shape 'Circle'"), std::string::npos) << unknown.err;
  EXPECT_TRUE(NothingLeft(dir, "out.csv"));

  // A failed run leaves an existing output file as it was.
  WriteFileAtomically((dir / "out.csv").string(), "previous\n");
  const CliResult again = RunCli("data --data " + Quote(dir.string()) + " --shape Angle --csv " +
                                 Quote((dir / "out.csv").string()));
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_EQ(ReadAll(dir / "out.csv"), "previous\n");
  fs::remove_all(dir);
}

TEST(DataCommandTest, MissingDataFolderSaysWhereItLookedAndHowToFixIt) {
  const auto dir = FreshTempDir("data_nofolder");
  const CliResult run =
      RunCli("data", "cd " + Quote(dir.string()) + " && env -u " + kDataEnvironmentVariable);
  EXPECT_EQ(run.exit_code, 1);
  const auto lines = Lines(run.err);
  ASSERT_EQ(lines.size(), 1u) << run.err;
  EXPECT_NE(lines[0].find("LASA data not found"), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find((fs::canonical(dir) / "data/lasa").string()), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find("--data DIR"), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find(kDataEnvironmentVariable), std::string::npos) << lines[0];
  // The environment variable is honoured.
  const CliResult env = RunCli("data --shape Angle", "cd " + Quote(dir.string()) + " && " +
                                                          kDataEnvironmentVariable + "=" + Quote(kDataDir));
  EXPECT_EQ(env.exit_code, 0) << env.err;
  EXPECT_NE(env.out.find("1645"), std::string::npos) << env.out;
  // The synthetic shape needs no data at all.
  const CliResult synthetic = RunCli("data --shape synthetic --csv s.csv",
                                     "cd " + Quote(dir.string()) + " && env -u " + kDataEnvironmentVariable);
  EXPECT_EQ(synthetic.exit_code, 0) << synthetic.err;
  EXPECT_TRUE(fs::exists(dir / "s.csv"));
  fs::remove_all(dir);
}

TEST(DataCommandTest, UnwritableOutputAndCsvWithoutShape) {
  const auto dir = FreshTempDir("data_unwritable");
  const fs::path csv = dir / "no_such_folder" / "out.csv";
  const CliResult run =
      RunCli("data --data " + Quote(kDataDir) + " --shape Angle --csv " + Quote(csv.string()));
  EXPECT_EQ(run.exit_code, 1);
  ASSERT_EQ(Lines(run.err).size(), 1u) << run.err;
  EXPECT_NE(run.err.find(csv.string()), std::string::npos) << run.err;
  EXPECT_FALSE(fs::exists(dir / "no_such_folder"));

  const CliResult no_shape = RunCli("data --data " + Quote(kDataDir) + " --csv " + Quote((dir / "x.csv").string()));
  EXPECT_NE(no_shape.exit_code, 0);
  EXPECT_TRUE(NothingLeft(dir, "x.csv"));
  fs::remove_all(dir);
}

TEST(AtomicFileTest, WritesReplacesAndCleansUp) {
  const auto dir = FreshTempDir("atomic");
  const std::string path = (dir / "f.txt").string();
  WriteFileAtomically(path, "one");
  EXPECT_EQ(ReadAll(path), "one");
  WriteFileAtomically(path, std::string(100000, 'z'));
  EXPECT_EQ(ReadAll(path), std::string(100000, 'z'));
  EXPECT_FALSE(fs::exists(AtomicTemporaryPath(path)));
  EXPECT_THROW(WriteFileAtomically((dir / "missing" / "f.txt").string(), "x"), InputError);
  // Renaming onto a directory fails after the temporary was written: it
  // must be removed.
  fs::create_directories(dir / "d" / "inner");
  EXPECT_THROW(WriteFileAtomically((dir / "d").string(), "x"), InputError);
  EXPECT_FALSE(fs::exists(AtomicTemporaryPath((dir / "d").string())));
  EXPECT_TRUE(fs::is_directory(dir / "d"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace diffeoflow
