#pragma once
// MAT v5 files assembled byte by byte (little-endian), for the malformed
// inputs that matio's writer cannot produce: arrays holding less data than
// their dimensions declare, cells declaring more cells than they hold.
// Layout (MATLAB "MAT-File Format", level 5): a 128-byte header, then data
// elements, each an 8-byte tag (type, byte count) and its data padded to 8
// bytes; a variable is a miMATRIX element holding array flags, dimensions,
// name and the class's data; miCOMPRESSED holds one zlib-deflated element.
#include <zlib.h>

#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace diffeoflow::testing::mat {

inline constexpr uint32_t kMiInt8 = 1, kMiInt32 = 5, kMiUint32 = 6, kMiDouble = 9, kMiMatrix = 14,
                          kMiCompressed = 15;
inline constexpr uint32_t kCellClass = 1, kStructClass = 2, kDoubleClass = 6;

inline std::string U32(uint32_t value) {
  std::string bytes(4, '\0');
  std::memcpy(bytes.data(), &value, 4);
  return bytes;
}

inline std::string Header() {
  std::string header = "MATLAB 5.0 MAT-file, written by the diffeoflow tests";
  header.resize(116, ' ');
  header += std::string(8, '\0');    // no subsystem data
  header += std::string("\x00\x01", 2);  // version 0x0100
  header += "IM";                    // little-endian
  return header;
}

// A data element: tag and data, padded to 8 bytes.
inline std::string Element(uint32_t type, const std::string& data) {
  std::string element = U32(type) + U32(static_cast<uint32_t>(data.size())) + data;
  element.resize((element.size() + 7) / 8 * 8, '\0');
  return element;
}

inline std::string Doubles(const double* values, size_t count) {
  return std::string(reinterpret_cast<const char*>(values), count * sizeof(double));
}

// A miMATRIX element of the given class, dimensions and name; `payload` is
// the class's data elements.
inline std::string Matrix(uint32_t array_class, const std::vector<int32_t>& dims, const std::string& name,
                          const std::string& payload) {
  std::string dims_bytes;
  for (int32_t dim : dims) dims_bytes += U32(static_cast<uint32_t>(dim));
  const std::string body = Element(kMiUint32, U32(array_class) + U32(0)) + Element(kMiInt32, dims_bytes) +
                           Element(kMiInt8, name) + payload;
  return U32(kMiMatrix) + U32(static_cast<uint32_t>(body.size())) + body;
}

// A double matrix declared rows x declared_cols holding the data of `values`
// (column-major), which may be fewer numbers than declared.
inline std::string DoubleMatrix(const Eigen::MatrixXd& values, int32_t declared_cols) {
  return Matrix(kDoubleClass, {static_cast<int32_t>(values.rows()), declared_cols}, "",
                Element(kMiDouble, Doubles(values.data(), static_cast<size_t>(values.size()))));
}

// A 1x1 struct with fields pos and t, as in a LASA demo.
inline std::string DemoStruct(const Eigen::MatrixXd& pos, const Eigen::MatrixXd& t, int32_t declared_cols) {
  constexpr uint32_t kNameLength = 8;
  std::string names = "pos";
  names.resize(kNameLength, '\0');
  std::string t_name = "t";
  t_name.resize(kNameLength, '\0');
  // The field name length is a small element: type and size in one word.
  const std::string length = U32(kMiInt32 | (4u << 16)) + U32(kNameLength);
  return Matrix(kStructClass, {1, 1}, "",
                length + Element(kMiInt8, names + t_name) + DoubleMatrix(pos, declared_cols) +
                    DoubleMatrix(t, declared_cols));
}

// A file whose variable `demos` is a cell declared 1 x declared_cells
// holding `cells` (each a miMATRIX element).
inline std::string DemosFile(const std::vector<std::string>& cells, int32_t declared_cells) {
  std::string payload;
  for (const auto& cell : cells) payload += cell;
  return Header() + Matrix(kCellClass, {1, declared_cells}, "demos", payload);
}

// The same variable compressed, as MATLAB and matio write it by default.
inline std::string Compressed(const std::string& file) {
  const std::string variable = file.substr(128);
  uLongf size = compressBound(variable.size());
  std::string deflated(size, '\0');
  compress(reinterpret_cast<Bytef*>(deflated.data()), &size,
           reinterpret_cast<const Bytef*>(variable.data()), variable.size());
  deflated.resize(size);
  return file.substr(0, 128) + U32(kMiCompressed) + U32(static_cast<uint32_t>(size)) + deflated;
}

}  // namespace diffeoflow::testing::mat
