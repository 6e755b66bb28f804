#include "problems/data/shape_catalog.hpp"

#include <cstdlib>
#include <filesystem>

#include "integrators/base/errors.hpp"
#include "problems/data/lasa_dataset.hpp"
#include "problems/data/synthetic_problem.hpp"

namespace diffeoflow {

namespace fs = std::filesystem;

std::vector<std::string> ShapeNames() {
  std::vector<std::string> names;
  for (const auto& shape : LasaShapes()) names.push_back(shape.name);
  names.push_back(kSyntheticShapeName);
  return names;
}

namespace {

bool HoldsDataset(const fs::path& folder) {
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return false;
  for (const auto& shape : LasaShapes()) {
    if (fs::exists(folder / (shape.name + ".mat"), ec)) return true;
  }
  return false;
}

}  // namespace

std::string ResolveLasaFolder(const std::optional<std::string>& data_dir) {
  std::string folder, origin;
  const char* env = std::getenv(kDataEnvironmentVariable);
  if (data_dir.has_value()) {
    folder = *data_dir;
    origin = "given by --data";
  } else if (env != nullptr && *env != '\0') {
    folder = env;
    origin = std::string("given by ") + kDataEnvironmentVariable;
  } else {
    folder = "data/lasa";
    origin = std::string("the default, as neither --data nor ") + kDataEnvironmentVariable + " is set";
  }
  if (!HoldsDataset(folder)) {
    std::error_code ec;
    const fs::path shown = fs::absolute(folder, ec);
    throw InputError("LASA data not found: looked in '" + (ec ? folder : shown.string()) + "' (" + origin +
                     ") for the LASA .mat files (Angle.mat, ...); pass --data DIR or set " +
                     kDataEnvironmentVariable + "=DIR to a folder holding them");
  }
  return folder;
}

DemonstrationSet LoadShape(const std::string& name, const std::optional<std::string>& data_dir,
                           const LasaPreprocessingOptions& options) {
  if (name == kSyntheticShapeName) return SyntheticProblem::Demonstrations();
  const LasaShape* shape = FindLasaShape(name);
  if (shape == nullptr) {
    std::string known;
    for (const auto& n : ShapeNames()) known += (known.empty() ? "" : ", ") + n;
    throw InputError("unknown shape '" + name + "' (known shapes: " + known + ")");
  }
  const fs::path file = fs::path(ResolveLasaFolder(data_dir)) / (shape->name + ".mat");
  return LoadLasaFile(file.string(), shape->name, shape->multi_pattern, options);
}

ShapeInfo DescribeShape(const DemonstrationSet& set) {
  ShapeInfo info;
  info.name = set.shape;
  info.multi_pattern = set.multi_pattern;
  info.source = set.source;
  info.num_demos = static_cast<int>(set.demos.size());
  for (const auto& demo : set.demos) info.demo_lengths.push_back(static_cast<int>(demo.x.cols()));
  info.num_points = set.NumPoints();
  return info;
}

std::vector<ShapeInfo> ListShapes(const std::optional<std::string>& data_dir) {
  const fs::path folder = ResolveLasaFolder(data_dir);
  std::vector<ShapeInfo> infos;
  for (const auto& shape : LasaShapes()) {
    infos.push_back(DescribeShape(
        LoadLasaFile((folder / (shape.name + ".mat")).string(), shape.name, shape.multi_pattern)));
  }
  infos.push_back(DescribeShape(SyntheticProblem::Demonstrations()));
  return infos;
}

}  // namespace diffeoflow
