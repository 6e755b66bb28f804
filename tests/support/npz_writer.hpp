#pragma once
// Writes .npy arrays and .npz archives byte by byte, as NumPy does, for the
// reader tests (including broken ones). The layout follows np.savez: each
// member is written by Python's zipfile with force_zip64=True, so its local
// header carries sizes 0xFFFFFFFF and a ZIP64 extra field (id 0x0001) with
// the real sizes; the central directory holds the plain 32-bit sizes.
// NPY 1.0: "\x93NUMPY" 1 0, u16 header length, the dict literal padded with
// spaces and ended by '\n' so that the data start at a multiple of 64.
#include <zlib.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace diffeoflow::testing {

inline void PutLe(std::string* out, std::uint64_t value, int width) {
  for (int i = 0; i < width; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}

inline std::string NpyHeader(const std::string& descr, const std::vector<long long>& shape,
                             bool fortran = false) {
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': " + (fortran ? "True" : "False") +
                     ", 'shape': (";
  for (size_t i = 0; i < shape.size(); ++i) dict += std::to_string(shape[i]) + (shape.size() == 1 ? "," : i + 1 < shape.size() ? ", " : "");
  dict += "), }";
  std::string out = "\x93NUMPY";
  out.push_back(1);
  out.push_back(0);
  const size_t total = 10 + dict.size() + 1;
  const size_t padded = (total + 63) / 64 * 64;
  dict.append(padded - total, ' ');
  dict.push_back('\n');
  PutLe(&out, dict.size(), 2);
  return out + dict;
}

// A float64 array (values in C order).
inline std::string NpyF8(const std::vector<long long>& shape, const std::vector<double>& values) {
  std::string out = NpyHeader("<f8", shape);
  for (double v : values) {
    std::uint64_t bits;
    std::memcpy(&bits, &v, 8);
    PutLe(&out, bits, 8);
  }
  return out;
}

// An int64 array.
inline std::string NpyI8(const std::vector<long long>& shape, const std::vector<long long>& values) {
  std::string out = NpyHeader("<i8", shape);
  for (long long v : values) PutLe(&out, static_cast<std::uint64_t>(v), 8);
  return out;
}

struct NpzMember {
  std::string name;  // with ".npy"
  std::string data;
};

inline std::string RawDeflate(const std::string& data) {
  z_stream stream{};
  deflateInit2(&stream, 6, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&stream, data.size()) + 16, '\0');
  stream.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  stream.avail_in = static_cast<uInt>(data.size());
  stream.next_out = reinterpret_cast<Bytef*>(out.data());
  stream.avail_out = static_cast<uInt>(out.size());
  deflate(&stream, Z_FINISH);
  out.resize(stream.total_out);
  deflateEnd(&stream);
  return out;
}

// The archive np.savez (compressed = false) or np.savez_compressed writes.
inline std::string Npz(const std::vector<NpzMember>& members, bool compressed) {
  std::string out, central;
  for (const NpzMember& member : members) {
    const std::uint32_t crc =
        static_cast<std::uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(member.data.data()),
                                         static_cast<uInt>(member.data.size())));
    const std::string payload = compressed ? RawDeflate(member.data) : member.data;
    const std::uint64_t offset = out.size();
    const int method = compressed ? 8 : 0;
    // Local header with the ZIP64 extra field.
    PutLe(&out, 0x04034b50, 4);
    PutLe(&out, 45, 2);  // version needed: ZIP64
    PutLe(&out, 0, 2);
    PutLe(&out, method, 2);
    PutLe(&out, 0, 4);  // time, date
    PutLe(&out, crc, 4);
    PutLe(&out, 0xFFFFFFFF, 4);
    PutLe(&out, 0xFFFFFFFF, 4);
    PutLe(&out, member.name.size(), 2);
    PutLe(&out, 20, 2);
    out += member.name;
    PutLe(&out, 0x0001, 2);
    PutLe(&out, 16, 2);
    PutLe(&out, member.data.size(), 8);
    PutLe(&out, payload.size(), 8);
    out += payload;
    // Central header with plain sizes.
    PutLe(&central, 0x02014b50, 4);
    PutLe(&central, 45, 2);
    PutLe(&central, 45, 2);
    PutLe(&central, 0, 2);
    PutLe(&central, method, 2);
    PutLe(&central, 0, 4);
    PutLe(&central, crc, 4);
    PutLe(&central, payload.size(), 4);
    PutLe(&central, member.data.size(), 4);
    PutLe(&central, member.name.size(), 2);
    PutLe(&central, 0, 2);  // extra
    PutLe(&central, 0, 2);  // comment
    PutLe(&central, 0, 2);  // disk
    PutLe(&central, 0, 2);  // internal attributes
    PutLe(&central, 0, 4);  // external attributes
    PutLe(&central, offset, 4);
    central += member.name;
  }
  const std::uint64_t cd_offset = out.size();
  out += central;
  PutLe(&out, 0x06054b50, 4);
  PutLe(&out, 0, 2);
  PutLe(&out, 0, 2);
  PutLe(&out, members.size(), 2);
  PutLe(&out, members.size(), 2);
  PutLe(&out, central.size(), 4);
  PutLe(&out, cd_offset, 4);
  PutLe(&out, 0, 2);
  return out;
}

}  // namespace diffeoflow::testing
