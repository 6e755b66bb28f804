#pragma once
// A reader for NumPy .npz files (np.savez, np.savez_compressed): a ZIP
// archive whose members are .npy arrays, read from bytes that are treated as
// hostile. Nothing is ever unpickled (object arrays are refused).
//
// ZIP (PKWARE APPNOTE 6.3): the end-of-central-directory record (the last
// 0x06054b50 within 65557 bytes of the end), the ZIP64 end record when a
// field of it is saturated (0xFFFF / 0xFFFFFFFF; np.savez writes ZIP64
// extra fields for every member), then one central-directory header per
// member, whose sizes and local-header offset are authoritative (a local
// header may leave them to a data descriptor). Every offset and length is
// checked against the bytes before it is used. Members are stored (method
// 0) or deflated (method 8, raw deflate through zlib), must inflate to
// exactly their declared size, and must match their CRC-32. Encrypted,
// multi-disk and other compression methods are refused.
//
// NPY (NEP 1, format versions 1.0, 2.0, 3.0): the magic "\x93NUMPY", the
// version, a little-endian header length (u16 for 1.0, u32 otherwise) and a
// Python dict literal {'descr': ..., 'fortran_order': ..., 'shape': (...)}.
// Accepted dtypes: little-endian f8, f4, i8, i4, i2, u8, u4, u2 and the
// one-byte i1, u1; values are converted to double. The data must be exactly
// prod(shape) * itemsize bytes.
//
// Storage: NpyArray::values in C order (row-major, the last index fastest)
// whatever the file's fortran_order; shape as in the file.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace diffeoflow {

// Caps, checked before anything is allocated: far above a demonstration
// file, far below memory.
inline constexpr int kMaxNpzMembers = 64;
inline constexpr std::uint64_t kMaxNpzInflatedBytes = 256ull * 1024 * 1024;  // all members together
inline constexpr int kMaxNpyDims = 8;
// Values per array once converted to double (8 bytes each, whatever the
// dtype): above 1e6 samples of 16 coordinates with their velocities.
inline constexpr std::uint64_t kMaxNpyElements = 32ull * 1024 * 1024;

struct NpyArray {
  std::vector<std::int64_t> shape;
  std::string descr;           // e.g. "<f8"
  bool integral_type = false;  // an integer dtype
  std::vector<double> values;  // prod(shape), C order

  std::int64_t Size() const;
};

// The arrays of an .npz archive by name (the member name without ".npy").
// Throws InputError "<source>: ..." naming the member and the problem.
std::map<std::string, NpyArray> ReadNpz(const std::string& bytes, const std::string& source);

// One .npy file's bytes; `where` starts every message.
NpyArray ReadNpy(const std::string& bytes, const std::string& where);

}  // namespace diffeoflow
