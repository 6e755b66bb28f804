#include "problems/data/lasa_dataset.hpp"

#include <matio.h>
#include <zlib.h>

#include <cmath>
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/data/checked_input.hpp"

namespace diffeoflow {

const std::vector<LasaShape>& LasaShapes() {
  static const std::vector<LasaShape> kShapes = {
      {"Angle", false},          {"BendedLine", false},     {"CShape", false},
      {"DoubleBendedLine", false}, {"GShape", false},       {"JShape", false},
      {"JShape_2", false},       {"Khamesh", false},        {"LShape", false},
      {"Leaf_1", false},         {"Leaf_2", false},         {"Line", false},
      {"Multi_Models_1", true},  {"Multi_Models_2", true},  {"Multi_Models_3", true},
      {"Multi_Models_4", true},  {"NShape", false},         {"PShape", false},
      {"RShape", false},         {"Saeghe", false},         {"Sharpc", false},
      {"Sine", false},           {"Snake", false},          {"Spoon", false},
      {"Sshape", false},         {"Trapezoid", false},      {"WShape", false},
      {"Worm", false},           {"Zshape", false},         {"heee", false},
  };
  return kShapes;
}

const LasaShape* FindLasaShape(const std::string& name) {
  for (const auto& shape : LasaShapes()) {
    if (shape.name == name) return &shape;
  }
  return nullptr;
}

namespace {

// matio reports problems through a global log hook (printing to stderr by
// default). Route its messages here so that the CLI prints one line only
// and the message can go into the InputError.
thread_local std::string matio_last_message;

void MatioLog(int /*log_level*/, char* message) {
  if (message != nullptr) matio_last_message = message;
}

void InstallMatioLog() {
  static std::once_flag once;
  std::call_once(once, [] { Mat_LogInitFunc("diffeoflow", &MatioLog); });
}

struct MatCloser {
  void operator()(mat_t* mat) const { Mat_Close(mat); }
};
struct VarFreer {
  void operator()(matvar_t* var) const { Mat_VarFree(var); }
};
using MatFile = std::unique_ptr<mat_t, MatCloser>;
using MatVar = std::unique_ptr<matvar_t, VarFreer>;

// matio trusts a MAT v5 file's element sizes: it does not notice a file
// cut short inside a variable it skips over, an element that holds fewer
// bytes than its dimensions need (it reads on into the next element), or a
// corrupt compressed variable (it stops inflating before zlib's checksum),
// and it allocates what a cell's dimensions declare before reading it. So
// the whole file is walked first: every element must fit in its parent,
// every compressed variable must inflate completely with a valid checksum
// (to a bounded size), and every array must hold exactly the data its
// dimensions and class need. Only then does matio read it.
class MatV5Validator {
 public:
  MatV5Validator(std::string path, bool swap) : path_(std::move(path)), swap_(swap) {}

  // The top-level elements of bytes[128, end).
  void CheckFile(const std::string& bytes) {
    const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
    const uint64_t size = bytes.size();
    uint64_t offset = kHeaderBytes;
    while (offset < size) {
      if (size - offset < 8) Fail(offset, "a truncated element tag (" + std::to_string(size - offset) + " bytes)");
      const uint32_t type = U32(data + offset);
      const uint64_t nbytes = U32(data + offset + 4);
      if (nbytes > size - offset - 8) {
        throw InputError(path_ + ": truncated MAT file: the variable at byte " + std::to_string(offset) +
                         " declares " + std::to_string(nbytes) + " bytes but the file ends at byte " +
                         std::to_string(size));
      }
      const unsigned char* body = data + offset + 8;
      if (type == kMiCompressed) {
        const std::string inflated = Inflate(body, nbytes, offset);
        const auto* in = reinterpret_cast<const unsigned char*>(inflated.data());
        if (inflated.size() < 8 || U32(in) != kMiMatrix) Fail(offset, "a compressed element that is not a variable");
        const uint64_t inner = U32(in + 4);
        if (inner > inflated.size() - 8) Fail(offset, "a compressed variable larger than its data");
        CheckMatrix(in + 8, inner, offset, 0);
        offset += 8 + nbytes;
      } else if (type == kMiMatrix) {
        CheckMatrix(body, nbytes, offset, 0);
        offset += 8 + Padded(nbytes);
      } else {
        Fail(offset, "an element of type " + std::to_string(type) + " at the top level (expected a variable)");
      }
    }
  }

 private:
  static constexpr uint64_t kHeaderBytes = 128;
  static constexpr uint32_t kMiInt8 = 1, kMiInt32 = 5, kMiUint32 = 6, kMiMatrix = 14, kMiCompressed = 15;
  // Bounds on what one file may make matio allocate.
  static constexpr uint64_t kMaxInflatedBytes = 256 * 1024 * 1024;
  static constexpr uint64_t kMaxArrays = 100000;
  static constexpr uint64_t kMaxArrayElements = 16 * 1024 * 1024;
  static constexpr int kMaxNesting = 16;

  struct Element {
    uint32_t type = 0;
    uint64_t nbytes = 0;
    const unsigned char* data = nullptr;
  };

  uint32_t U32(const unsigned char* bytes) const {
    uint32_t value;
    std::memcpy(&value, bytes, 4);
    return swap_ ? __builtin_bswap32(value) : value;
  }
  static uint64_t Padded(uint64_t n) { return (n + 7) / 8 * 8; }

  [[noreturn]] void Fail(uint64_t offset, const std::string& what) const {
    throw InputError(path_ + ": corrupt MAT file: the variable at byte " + std::to_string(offset) + " has " + what);
  }

  // The next sub-element of a variable, in the normal (8-byte tag, padded)
  // or the small (4-byte data inside the tag) format.
  Element Next(const unsigned char* data, uint64_t size, uint64_t* used, uint64_t offset) const {
    if (size - *used < 8) Fail(offset, "a sub-element cut short");
    const unsigned char* tag = data + *used;
    Element element;
    const uint32_t first = U32(tag);
    if ((first >> 16) != 0) {
      element.type = first & 0xffff;
      element.nbytes = first >> 16;
      if (element.nbytes > 4) Fail(offset, "a small sub-element of more than 4 bytes");
      element.data = tag + 4;
      *used += 8;
      return element;
    }
    element.type = first;
    element.nbytes = U32(tag + 4);
    if (element.nbytes > size - *used - 8) Fail(offset, "a sub-element larger than the variable");
    element.data = tag + 8;
    *used += 8 + std::min(Padded(element.nbytes), size - *used - 8);
    return element;
  }

  static int TypeBytes(uint32_t type) {
    switch (type) {
      case 1: case 2: case 16: return 1;   // int8, uint8, utf8
      case 3: case 4: case 17: return 2;   // int16, uint16, utf16
      case 5: case 6: case 7: case 18: return 4;  // int32, uint32, single, utf32
      case 9: case 12: case 13: return 8;  // double, int64, uint64
      default: return 0;
    }
  }

  void CheckData(const Element& element, uint64_t count, uint64_t offset, const char* part) const {
    const int bytes = TypeBytes(element.type);
    if (bytes == 0) Fail(offset, std::string("a ") + part + " of data type " + std::to_string(element.type));
    if (element.nbytes != count * bytes) {
      Fail(offset, std::string("a ") + part + " of " + std::to_string(element.nbytes / bytes) +
                       " values where its dimensions need " + std::to_string(count));
    }
  }

  // The contents of one miMATRIX element.
  void CheckMatrix(const unsigned char* data, uint64_t size, uint64_t offset, int depth) {
    if (depth > kMaxNesting) Fail(offset, "cells or structs nested deeper than " + std::to_string(kMaxNesting));
    if (++arrays_ > kMaxArrays) Fail(offset, "more than " + std::to_string(kMaxArrays) + " arrays");
    if (size == 0) return;  // an empty array
    uint64_t used = 0;
    const Element flags = Next(data, size, &used, offset);
    if (flags.type != kMiUint32 || flags.nbytes != 8) Fail(offset, "no array flags");
    const uint32_t flag_word = U32(flags.data);
    const uint32_t array_class = flag_word & 0xff;
    const bool complex = (flag_word & 0x0800) != 0;
    const Element dims = Next(data, size, &used, offset);
    if (dims.type != kMiInt32 || dims.nbytes < 8 || dims.nbytes % 4 != 0) Fail(offset, "no dimensions");
    uint64_t count = 1;
    for (uint64_t k = 0; k < dims.nbytes / 4; ++k) {
      const auto dim = static_cast<int32_t>(U32(dims.data + 4 * k));
      if (dim < 0) Fail(offset, "a negative dimension");
      count = dim == 0 ? 0 : std::min<uint64_t>(count, kMaxArrayElements + 1) * static_cast<uint64_t>(dim);
    }
    if (count > kMaxArrayElements) {
      Fail(offset, "an array of more than " + std::to_string(kMaxArrayElements) + " elements");
    }
    const Element name = Next(data, size, &used, offset);
    if (name.type != kMiInt8) Fail(offset, "no name");
    constexpr uint32_t kCell = 1, kStruct = 2, kChar = 4, kDoubleFirst = 6, kNumericLast = 15;
    if (array_class == kCell) {
      for (uint64_t i = 0; i < count; ++i) {
        if (used == size) {
          Fail(offset, "a cell array declaring " + std::to_string(count) + " cells but holding " + std::to_string(i));
        }
        const Element cell = Next(data, size, &used, offset);
        if (cell.type != kMiMatrix) Fail(offset, "a cell that is not an array");
        CheckMatrix(cell.data, cell.nbytes, offset, depth + 1);
      }
    } else if (array_class == kStruct) {
      const Element length = Next(data, size, &used, offset);
      if (length.type != kMiInt32 || length.nbytes != 4) Fail(offset, "no field name length");
      const uint32_t name_length = U32(length.data);
      const Element names = Next(data, size, &used, offset);
      if (names.type != kMiInt8 || name_length == 0 || names.nbytes % name_length != 0) {
        Fail(offset, "bad field names");
      }
      const uint64_t fields = names.nbytes / name_length;
      for (uint64_t i = 0; i < count * fields; ++i) {
        if (used == size) Fail(offset, "a struct array holding fewer fields than it declares");
        const Element field = Next(data, size, &used, offset);
        if (field.type != kMiMatrix) Fail(offset, "a struct field that is not an array");
        CheckMatrix(field.data, field.nbytes, offset, depth + 1);
      }
    } else if (array_class == kChar || (array_class >= kDoubleFirst && array_class <= kNumericLast)) {
      CheckData(Next(data, size, &used, offset), count, offset, "real part");
      if (complex) CheckData(Next(data, size, &used, offset), count, offset, "imaginary part");
    } else {
      return;  // sparse, objects, functions: bounded by the element, not read by diffeoflow
    }
    if (used != size) Fail(offset, "bytes after its data");
  }

  std::string Inflate(const unsigned char* data, uint64_t size, uint64_t offset) {
    z_stream stream{};
    if (inflateInit(&stream) != Z_OK) throw InputError(path_ + ": cannot start zlib");
    std::string out;
    stream.next_in = const_cast<unsigned char*>(data);
    stream.avail_in = static_cast<uInt>(size);
    int status = Z_OK;
    while (status == Z_OK) {
      if (inflated_ + out.size() >= kMaxInflatedBytes) {
        inflateEnd(&stream);
        Fail(offset, "more than " + std::to_string(kMaxInflatedBytes) + " bytes of compressed data");
      }
      const size_t chunk = 1 << 16;
      const size_t old = out.size();
      out.resize(old + chunk);
      stream.next_out = reinterpret_cast<unsigned char*>(out.data() + old);
      stream.avail_out = static_cast<uInt>(chunk);
      status = inflate(&stream, Z_NO_FLUSH);
      out.resize(old + chunk - stream.avail_out);
      if (status == Z_BUF_ERROR && stream.avail_in == 0) break;  // input ended early
    }
    const bool complete = status == Z_STREAM_END && stream.avail_in == 0;
    inflateEnd(&stream);
    if (!complete) {
      Fail(offset, status == Z_DATA_ERROR ? "corrupt compressed data (zlib: " +
                                                std::string(stream.msg ? stream.msg : "data error") + ")"
                                          : std::string("compressed data that does not end where it should"));
    }
    inflated_ += out.size();
    return out;
  }

  std::string path_;
  bool swap_;
  uint64_t inflated_ = 0;
  uint64_t arrays_ = 0;
};

void CheckMatV5Structure(const std::string& path) {
  const std::string bytes = ReadInputFile(path, kMaxMatFileBytes, "MAT file");
  const uint64_t size = bytes.size();
  constexpr uint64_t kHeader = 128;
  const auto* header = reinterpret_cast<const unsigned char*>(bytes.data());
  if (size < kHeader) {
    throw InputError(path + ": not a MAT file (" + std::to_string(size) +
                     " bytes, shorter than the 128-byte MAT v5 header)");
  }
  if (std::memcmp(header, "MATLAB ", 7) != 0 || std::memcmp(header + 10, " MAT-file", 9) != 0) {
    throw InputError(path + ": not a MAT file (no 'MATLAB 5.0 MAT-file' header)");
  }
  const bool little = header[126] == 'I' && header[127] == 'M';
  const bool big = header[126] == 'M' && header[127] == 'I';
  if (!little && !big) throw InputError(path + ": not a MAT file (bad endian indicator in the header)");
  const uint16_t version = little ? static_cast<uint16_t>(header[124] | (header[125] << 8))
                                  : static_cast<uint16_t>((header[124] << 8) | header[125]);
  if (version != 0x0100) {
    throw InputError(path + ": not a MAT v5 file (version 0x" + [&] {
      char hex[8];
      std::snprintf(hex, sizeof(hex), "%04x", version);
      return std::string(hex);
    }() + "; MAT 7.3 / HDF5 files are not read: save with -v7)");
  }
  MatV5Validator(path, /*swap=*/big).CheckFile(bytes);  // the hosts we build on are little-endian
}

std::string ClassName(matio_classes class_type) {
  switch (class_type) {
    case MAT_C_CELL: return "cell array";
    case MAT_C_STRUCT: return "struct";
    case MAT_C_CHAR: return "char array";
    case MAT_C_SPARSE: return "sparse matrix";
    case MAT_C_DOUBLE: return "double array";
    case MAT_C_SINGLE: return "single array";
    case MAT_C_EMPTY: return "empty value";
    case MAT_C_FUNCTION: return "function handle";
    case MAT_C_OBJECT: return "object";
    default: return "integer array";
  }
}

std::string DimsString(const matvar_t* var) {
  std::string out;
  for (int k = 0; k < var->rank; ++k) {
    if (k > 0) out += "x";
    out += std::to_string(var->dims[k]);
  }
  return out;
}

size_t NumElements(const matvar_t* var) {
  size_t n = 1;
  for (int k = 0; k < var->rank; ++k) n *= var->dims[k];
  return n;
}

// The real double matrix field `name` of a demo struct.
const matvar_t* DoubleField(const std::string& where, const matvar_t* demo, const char* name) {
  const matvar_t* field = Mat_VarGetStructFieldByName(const_cast<matvar_t*>(demo), name, 0);
  if (field == nullptr) throw InputError(where + " has no field '" + name + "'");
  const std::string what = where + "." + name;
  if (field->class_type != MAT_C_DOUBLE || field->isComplex) {
    throw InputError(what + " is a " + (field->isComplex ? std::string("complex ") : std::string()) +
                     ClassName(field->class_type) + ", expected a real double matrix");
  }
  if (field->rank != 2) {
    throw InputError(what + " has " + std::to_string(field->rank) + " dimensions (" + DimsString(field) +
                     "), expected a matrix");
  }
  if (NumElements(field) > 0 && field->data == nullptr) throw InputError(what + " has no data");
  return field;
}

void CheckFinite(const std::string& what, const double* data, size_t n, size_t rows) {
  for (size_t k = 0; k < n; ++k) {
    if (!std::isfinite(data[k])) {
      throw InputError(what + " has a non-finite value (" + std::to_string(data[k]) + ") at row " +
                       std::to_string(k % rows + 1) + ", column " + std::to_string(k / rows + 1));
    }
  }
}

std::string VariableNames(mat_t* mat) {
  Mat_Rewind(mat);
  std::string names;
  while (matvar_t* info = Mat_VarReadNextInfo(mat)) {
    if (!names.empty()) names += ", ";
    names += info->name != nullptr ? info->name : "?";
    Mat_VarFree(info);
  }
  return names.empty() ? "none" : names;
}

}  // namespace

std::vector<RawDemonstration> ReadLasaFile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(path + ": file not found");
  CheckMatV5Structure(path);

  InstallMatioLog();
  matio_last_message.clear();
  MatFile mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!mat) {
    throw InputError(path + ": not a readable MAT file" +
                     (matio_last_message.empty() ? std::string() : " (" + matio_last_message + ")"));
  }
  MatVar demos(Mat_VarRead(mat.get(), "demos"));
  if (!demos) {
    if (!matio_last_message.empty()) {
      throw InputError(path + ": corrupt MAT file, cannot read 'demos' (" + matio_last_message + ")");
    }
    throw InputError(path + ": no variable 'demos' (variables found: " + VariableNames(mat.get()) + ")");
  }
  if (demos->class_type != MAT_C_CELL) {
    throw InputError(path + ": 'demos' is a " + ClassName(demos->class_type) + " (" + DimsString(demos.get()) +
                     "), expected a cell array of structs");
  }
  const size_t num_demos = NumElements(demos.get());
  if (num_demos == 0) throw InputError(path + ": 'demos' is an empty cell array");

  std::vector<RawDemonstration> raw(num_demos);
  for (size_t i = 0; i < num_demos; ++i) {
    const std::string where = path + ": demos{" + std::to_string(i + 1) + "}";
    const matvar_t* demo = Mat_VarGetCell(demos.get(), static_cast<int>(i));
    if (demo == nullptr || demo->class_type != MAT_C_STRUCT) {
      throw InputError(where + " is " + (demo == nullptr ? std::string("missing") : "a " + ClassName(demo->class_type)) +
                       ", expected a struct with fields pos and t");
    }
    if (NumElements(demo) != 1) {
      throw InputError(where + " is a " + DimsString(demo) + " struct array, expected 1x1");
    }
    const matvar_t* pos = DoubleField(where, demo, "pos");
    const matvar_t* t = DoubleField(where, demo, "t");
    const size_t rows = pos->dims[0], cols = pos->dims[1];
    if (rows != 2 || cols < 2) {
      throw InputError(where + ".pos is " + DimsString(pos) + ", expected 2 x N with N >= 2");
    }
    if ((t->dims[0] != 1 && t->dims[1] != 1) || NumElements(t) != cols) {
      throw InputError(where + ".t is " + DimsString(t) + ", expected 1 x " + std::to_string(cols) +
                       " (one time stamp per column of pos)");
    }
    const auto* p = static_cast<const double*>(pos->data);
    const auto* tp = static_cast<const double*>(t->data);
    CheckFinite(where + ".pos", p, rows * cols, rows);
    CheckFinite(where + ".t", tp, cols, 1);
    raw[i].pos = Eigen::Map<const Eigen::MatrixXd>(p, static_cast<Eigen::Index>(rows),
                                                   static_cast<Eigen::Index>(cols));
    raw[i].t = Eigen::Map<const Eigen::VectorXd>(tp, static_cast<Eigen::Index>(cols));
  }
  return raw;
}

DemonstrationSet LoadLasaFile(const std::string& path, const std::string& shape, bool multi_pattern,
                              const LasaPreprocessingOptions& options) {
  DemonstrationSet set = PreprocessLasa(ReadLasaFile(path), shape, path, options);
  set.multi_pattern = multi_pattern;
  return set;
}

}  // namespace diffeoflow
