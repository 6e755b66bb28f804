#pragma once
// Test helper: writes small LASA-like MAT v5 files (and broken variants)
// with matio's write API, so that the loader's error paths can be tested.
// Layout written: variable `demos` (1 x n cell of 1x1 structs with fields
// pos (d x N), t (1 x N), optionally dropped), plus a scalar `dt`.
// Tests using it link PkgConfig::MATIO (see tests/CMakeLists.txt).
#include <matio.h>
#include <unistd.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

namespace diffeoflow::testing {

struct MatDemo {
  Eigen::MatrixXd pos;  // d x N
  Eigen::MatrixXd t;    // 1 x N (any shape may be written, to test errors)
  bool with_pos = true;
  bool with_t = true;
};

// n demos of N samples, dataset-like: smooth curves of size ~ +-40 ending
// at (0, 0), t_k = k * 0.0025 (so dt = round(4 * 0.0025, 2) = 0.01).
inline std::vector<MatDemo> LasaLikeDemos(int n = 3, int N = 1000) {
  std::vector<MatDemo> demos(n);
  for (int i = 0; i < n; ++i) {
    demos[i].pos.resize(2, N);
    demos[i].t.resize(1, N);
    for (int k = 0; k < N; ++k) {
      const double s = static_cast<double>(k) / (N - 1);
      const double r = 1.0 - (3 * s * s - 2 * s * s * s);  // 1 -> 0, at rest at both ends
      demos[i].pos(0, k) = -40.0 * r * std::cos(0.3 * i + 2.0 * s);
      demos[i].pos(1, k) = 30.0 * r * std::sin(1.0 + 0.2 * i + 1.5 * s);
      demos[i].t(0, k) = 0.0025 * k;
    }
    demos[i].pos.col(N - 1).setZero();
  }
  return demos;
}

inline matvar_t* NewDouble(const char* name, const Eigen::MatrixXd& m) {
  size_t dims[2] = {static_cast<size_t>(m.rows()), static_cast<size_t>(m.cols())};
  Eigen::MatrixXd copy = m;  // matio copies again; its API takes void*
  return Mat_VarCreate(name, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, copy.data(), 0);
}

inline void WriteLasaLikeMat(const std::string& path, const std::vector<MatDemo>& demos,
                             matio_compression compression = MAT_COMPRESSION_ZLIB,
                             const char* variable = "demos") {
  std::filesystem::remove(path);
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
  if (mat == nullptr) throw std::runtime_error("cannot create " + path);
  size_t cell_dims[2] = {1, demos.size()};
  matvar_t* cell = Mat_VarCreate(variable, MAT_C_CELL, MAT_T_CELL, 2, cell_dims, nullptr, 0);
  for (size_t i = 0; i < demos.size(); ++i) {
    std::vector<const char*> fields;
    if (demos[i].with_pos) fields.push_back("pos");
    if (demos[i].with_t) fields.push_back("t");
    fields.push_back("dt");
    size_t one[2] = {1, 1};
    matvar_t* demo = Mat_VarCreateStruct(nullptr, 2, one, fields.data(), static_cast<unsigned>(fields.size()));
    if (demos[i].with_pos) Mat_VarSetStructFieldByName(demo, "pos", 0, NewDouble("pos", demos[i].pos));
    if (demos[i].with_t) Mat_VarSetStructFieldByName(demo, "t", 0, NewDouble("t", demos[i].t));
    Mat_VarSetStructFieldByName(demo, "dt", 0, NewDouble("dt", Eigen::MatrixXd::Constant(1, 1, 0.0025)));
    Mat_VarSetCell(cell, static_cast<int>(i), demo);
  }
  matvar_t* dt = NewDouble("dt", Eigen::MatrixXd::Constant(1, 1, 0.0025));
  const int status = Mat_VarWrite(mat, dt, compression) | Mat_VarWrite(mat, cell, compression);
  Mat_VarFree(dt);
  Mat_VarFree(cell);
  Mat_Close(mat);
  if (status != 0) throw std::runtime_error("cannot write " + path);
}

// A MAT file with one double variable only (no `demos`).
inline void WriteSingleVariableMat(const std::string& path, const char* name, const Eigen::MatrixXd& value) {
  std::filesystem::remove(path);
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
  if (mat == nullptr) throw std::runtime_error("cannot create " + path);
  matvar_t* var = NewDouble(name, value);
  const int status = Mat_VarWrite(mat, var, MAT_COMPRESSION_ZLIB);
  Mat_VarFree(var);
  Mat_Close(mat);
  if (status != 0) throw std::runtime_error("cannot write " + path);
}

// The first `fraction` of `source`'s bytes, written to `path`.
inline void WriteTruncatedCopy(const std::string& source, const std::string& path, double fraction = 0.5) {
  std::ifstream in(source, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + source);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() * fraction));
}

inline void WriteTextFile(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::trunc);
  out << text;
}

// A fresh empty folder under the system temp dir, unique per test.
inline std::filesystem::path FreshTempDir(const std::string& tag) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("diffeoflow_" + tag + "_" + std::to_string(static_cast<long>(::getpid())));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace diffeoflow::testing

#include <functional>

#include "tests/support/mat_bytes.hpp"

namespace diffeoflow::testing {

// One broken input file: how to make it and a phrase its error must contain.
struct BrokenMatCase {
  std::string name;
  std::function<void(const std::string& path)> make;
  std::string expected;
};

// Every kind of bad LASA file the loader must reject. real_file is a valid
// LASA .mat file (for the truncated copy).
inline std::vector<BrokenMatCase> BrokenMatCases(const std::string& real_file) {
  auto with = [](std::function<void(std::vector<MatDemo>&)> edit, matio_compression c = MAT_COMPRESSION_ZLIB) {
    return [edit, c](const std::string& path) {
      auto demos = LasaLikeDemos();
      edit(demos);
      WriteLasaLikeMat(path, demos, c);
    };
  };
  const double nan = std::nan("");
  return {
      {"not_a_mat", [](const std::string& p) { WriteTextFile(p, "demo,index\n0,0\nthis is not a MAT file\n" + std::string(200, 'x')); },
       "not a MAT file"},
      {"empty_file", [](const std::string& p) { WriteTextFile(p, ""); }, "not a MAT file"},
      {"truncated_real", [real_file](const std::string& p) { WriteTruncatedCopy(real_file, p, 0.5); }, "truncated"},
      {"truncated_uncompressed",
       [](const std::string& p) {
         WriteLasaLikeMat(p + ".full", LasaLikeDemos(), MAT_COMPRESSION_NONE);
         WriteTruncatedCopy(p + ".full", p, 0.5);
         std::filesystem::remove(p + ".full");
       },
       "truncated"},
      {"no_demos", [](const std::string& p) { WriteSingleVariableMat(p, "dt", Eigen::MatrixXd::Constant(1, 1, 0.01)); },
       "no variable 'demos'"},
      {"demos_not_cell", [](const std::string& p) { WriteSingleVariableMat(p, "demos", Eigen::MatrixXd::Zero(2, 3)); },
       "'demos' is a double array"},
      {"missing_pos", with([](auto& d) { d[1].with_pos = false; }), "demos{2} has no field 'pos'"},
      {"missing_t_uncompressed", with([](auto& d) { d[0].with_t = false; }, MAT_COMPRESSION_NONE),
       "demos{1} has no field 't'"},
      {"pos_three_rows", with([](auto& d) { d[2].pos = Eigen::MatrixXd::Ones(3, 1000); }), "demos{3}.pos is 3x1000"},
      {"t_wrong_length", with([](auto& d) { d[0].t = d[0].t.leftCols(999).eval(); }), "demos{1}.t is 1x999"},
      {"nan_in_pos", with([nan](auto& d) { d[1].pos(1, 17) = nan; }), "demos{2}.pos has a non-finite value"},
      {"inf_in_t", with([](auto& d) { d[0].t(0, 5) = INFINITY; }), "demos{1}.t has a non-finite value"},
      {"never_moves", with([](auto& d) { d[1].pos.setConstant(3.0); }), "demos{2}: never moves faster"},
      {"trimmed_too_short",
       with([](auto& d) {
         // A short, small burst of motion: after speed trimming fewer samples
         // remain than the window of the second smoothing.
         for (Eigen::Index k = 0; k < d[0].pos.cols(); ++k) {
           const double s = std::clamp((k - 480.0) / 40.0, 0.0, 1.0);
           d[0].pos(0, k) = 0.5 * (3 * s * s - 2 * s * s * s) - 0.5;
           d[0].pos(1, k) = 0.0;
         }
       }),
       "demos{1}: only"},
      {"too_short",
       with([](auto& d) {
         d = LasaLikeDemos(2, 40);
       }),
       "too short for the Savitzky-Golay filter"},
      // matio read on past the end of pos's data into t and beyond.
      {"pos_less_data_than_dims",
       [](const std::string& p) {
         const auto demos = LasaLikeDemos(3, 1000);
         std::vector<std::string> cells;
         for (size_t i = 0; i < demos.size(); ++i) {
           cells.push_back(mat::DemoStruct(demos[i].pos.leftCols(i == 1 ? 900 : 1000),
                                           demos[i].t.leftCols(i == 1 ? 900 : 1000), 1000));
         }
         WriteTextFile(p, mat::Compressed(mat::DemosFile(cells, 3)));
       },
       "of 1800 values where its dimensions need 2000"},
      // matio allocated the declared cells (gigabytes) before reading them.
      {"cell_declares_1e8",
       [](const std::string& p) {
         const auto demos = LasaLikeDemos(3, 1000);
         std::vector<std::string> cells;
         for (const auto& demo : demos) cells.push_back(mat::DemoStruct(demo.pos, demo.t, 1000));
         WriteTextFile(p, mat::DemosFile(cells, 100000000));
       },
       "an array of more than 16777216 elements"},
      {"cell_declares_1e6",
       [](const std::string& p) {
         const auto demos = LasaLikeDemos(3, 1000);
         std::vector<std::string> cells;
         for (const auto& demo : demos) cells.push_back(mat::DemoStruct(demo.pos, demo.t, 1000));
         WriteTextFile(p, mat::Compressed(mat::DemosFile(cells, 1000000)));
       },
       "a cell array declaring 1000000 cells but holding 3"},
      // matio stopped inflating before zlib's checksum.
      {"flipped_bit_in_compressed_data",
       [](const std::string& p) {
         const auto demos = LasaLikeDemos(3, 1000);
         std::vector<std::string> cells;
         for (const auto& demo : demos) cells.push_back(mat::DemoStruct(demo.pos, demo.t, 1000));
         std::string bytes = mat::Compressed(mat::DemosFile(cells, 3));
         bytes[bytes.size() - 40] ^= 0x10;
         WriteTextFile(p, bytes);
       },
       "corrupt MAT file"},
  };
}

}  // namespace diffeoflow::testing
