#pragma once
// Reader of the original LASA handwriting .mat files (MAT v5, read with
// matio) and the list of the 30 shapes.
//
// File layout (every LASA file): variable `demos`, a cell array (1 x 7) whose
// cells are 1x1 structs with real double fields
//   pos  2 x N   positions, dataset units (about +-50), column-major:
//                pos(r, c) = data[r + 2 c]
//   t    1 x N   time stamps, seconds
// (plus vel, acc, dt, which the pipeline does not use). Only `pos` and `t`
// are required. Everything is validated: the reader throws InputError with
// "<file>: <problem>" for a missing file, a file that is not a MAT v5 file,
// a truncated or corrupt file, a missing `demos` or field, wrong classes or
// dimensions, and non-finite values.
#include <string>
#include <vector>

#include "problems/data/demonstrations.hpp"
#include "problems/data/preprocessing.hpp"

namespace diffeoflow {

struct LasaShape {
  std::string name;      // file name without ".mat"
  bool multi_pattern;    // the Multi_Models_* files hold several patterns
};

// The 30 LASA shapes, in the order of their file names (C locale).
const std::vector<LasaShape>& LasaShapes();
// Null when `name` is not a LASA shape.
const LasaShape* FindLasaShape(const std::string& name);

// Raw demos of one file, dataset units, validated as described above.
std::vector<RawDemonstration> ReadLasaFile(const std::string& path);

// ReadLasaFile + PreprocessLasa (docs/design.md §6.3).
DemonstrationSet LoadLasaFile(const std::string& path, const std::string& shape, bool multi_pattern,
                              const LasaPreprocessingOptions& options = LasaPreprocessingOptions());

}  // namespace diffeoflow
