#pragma once
// The single entry point to demonstration data: every shape by name.
//
// Names: the 30 LASA shapes (lasa_dataset.hpp) and "synthetic"
// (synthetic_problem.hpp, embedded, needs no data folder).
//
// The LASA folder is resolved in this order, the first one GIVEN wins (a
// folder given explicitly is never silently replaced by another):
//   1. data_dir (the CLI's --data DIR), if set;
//   2. the environment variable DIFFEOFLOW_DATA, if set and non-empty;
//   3. data/lasa under the working directory.
// The folder "holds the dataset" when it is a directory containing at least
// one of the 30 LASA .mat files; otherwise InputError, one line naming the
// folder looked in, why it was chosen, and how to supply another.
#include <optional>
#include <string>
#include <vector>

#include "problems/data/demonstrations.hpp"
#include "problems/data/preprocessing.hpp"

namespace diffeoflow {

inline constexpr const char* kSyntheticShapeName = "synthetic";
inline constexpr const char* kDataEnvironmentVariable = "DIFFEOFLOW_DATA";

struct ShapeInfo {
  std::string name;
  bool multi_pattern = false;
  std::string source;             // file read, or "embedded"
  int num_demos = 0;
  std::vector<int> demo_lengths;  // after preprocessing
  int num_points = 0;             // sum of demo_lengths
};

// All shape names: the 30 LASA names, then "synthetic".
std::vector<std::string> ShapeNames();

// The LASA folder per the rules above; throws InputError when it does not
// hold the dataset.
std::string ResolveLasaFolder(const std::optional<std::string>& data_dir);

// Loads and preprocesses one shape (LASA shapes with options; the synthetic
// shape has no preprocessing). Unknown names and every file problem throw
// InputError.
DemonstrationSet LoadShape(const std::string& name, const std::optional<std::string>& data_dir,
                           const LasaPreprocessingOptions& options = LasaPreprocessingOptions());

ShapeInfo DescribeShape(const DemonstrationSet& set);

// Every shape, loaded and preprocessed (LASA ones from the resolved folder).
std::vector<ShapeInfo> ListShapes(const std::optional<std::string>& data_dir);

}  // namespace diffeoflow
