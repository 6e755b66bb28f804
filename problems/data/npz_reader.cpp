#include "problems/data/npz_reader.hpp"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <limits>
#include <set>

#include "integrators/base/errors.hpp"

namespace diffeoflow {
namespace {

constexpr std::uint32_t kLocalHeaderSignature = 0x04034b50;
constexpr std::uint32_t kCentralHeaderSignature = 0x02014b50;
constexpr std::uint32_t kEndSignature = 0x06054b50;
constexpr std::uint32_t kZip64EndSignature = 0x06064b50;
constexpr std::uint32_t kZip64LocatorSignature = 0x07064b50;
constexpr std::size_t kEndRecordSize = 22;
constexpr std::size_t kCentralHeaderSize = 46;
constexpr std::size_t kLocalHeaderSize = 30;
constexpr std::size_t kZip64LocatorSize = 20;
constexpr std::size_t kZip64EndSize = 56;
constexpr std::size_t kMaxComment = 0xFFFF;

// Little-endian reads at an offset already checked to be in range.
std::uint64_t ReadLe(const std::string& bytes, std::size_t offset, int width) {
  std::uint64_t value = 0;
  for (int i = width - 1; i >= 0; --i) {
    value = (value << 8) | static_cast<unsigned char>(bytes[offset + static_cast<std::size_t>(i)]);
  }
  return value;
}

// [offset, offset + length) lies within size, without overflow.
bool Fits(std::uint64_t offset, std::uint64_t length, std::uint64_t size) {
  return offset <= size && length <= size - offset;
}

struct Member {
  std::string name;
  std::uint16_t flags = 0;
  std::uint16_t method = 0;
  std::uint32_t crc = 0;
  std::uint64_t compressed_size = 0;
  std::uint64_t uncompressed_size = 0;
  std::uint64_t local_offset = 0;
  std::uint32_t disk = 0;
};

// The ZIP64 extended information extra field (id 0x0001) holds, in this
// order, the fields of the central header that are saturated.
void ApplyZip64Extra(const std::string& bytes, std::size_t extra, std::size_t extra_length,
                     bool need_uncompressed, bool need_compressed, bool need_offset, bool need_disk,
                     Member* member, const std::string& where) {
  std::size_t at = extra;
  const std::size_t end = extra + extra_length;
  while (at + 4 <= end) {
    const std::uint64_t id = ReadLe(bytes, at, 2);
    const std::uint64_t length = ReadLe(bytes, at + 2, 2);
    at += 4;
    if (length > end - at) throw InputError(where + ": an extra field overruns the central header");
    if (id == 0x0001) {
      std::size_t field = at;
      auto take = [&](int width) -> std::uint64_t {
        if (field + static_cast<std::size_t>(width) > at + length) {
          throw InputError(where + ": the ZIP64 extra field is shorter than the sizes it must hold");
        }
        const std::uint64_t value = ReadLe(bytes, field, width);
        field += static_cast<std::size_t>(width);
        return value;
      };
      if (need_uncompressed) member->uncompressed_size = take(8);
      if (need_compressed) member->compressed_size = take(8);
      if (need_offset) member->local_offset = take(8);
      if (need_disk) member->disk = static_cast<std::uint32_t>(take(4));
      return;
    }
    at += length;
  }
  if (need_uncompressed || need_compressed || need_offset || need_disk) {
    throw InputError(where + ": saturated sizes but no ZIP64 extra field");
  }
}

std::string Inflate(const std::string& bytes, const Member& member, std::size_t data,
                    const std::string& where) {
  if (member.method == 0 && member.compressed_size != member.uncompressed_size) {
    throw InputError(where + ": a stored member whose compressed and uncompressed sizes differ");
  }
  // Deflate expands at most 1032-fold (RFC 1951: a 258-byte match per
  // 2-bit code at best); a declared size beyond that is a lie, refused
  // before it is allocated.
  if (member.method == 8 && member.uncompressed_size / 1032 > member.compressed_size + 1) {
    throw InputError(where + ": declares " + std::to_string(member.uncompressed_size) + " bytes from " +
                     std::to_string(member.compressed_size) + " deflated ones, more than deflate can hold");
  }
  std::string out(static_cast<std::size_t>(member.uncompressed_size), '\0');
  if (member.method == 0) {
    if (!out.empty()) std::memcpy(out.data(), bytes.data() + data, out.size());
    return out;
  }
  z_stream stream{};
  if (inflateInit2(&stream, -MAX_WBITS) != Z_OK) throw InputError(where + ": zlib cannot start inflating");
  struct Ender {
    z_stream* stream;
    ~Ender() { inflateEnd(stream); }
  } ender{&stream};
  // zlib counts in uInt; feed and drain in chunks that fit.
  constexpr std::uint64_t kChunk = 1u << 30;
  std::uint64_t in_left = member.compressed_size, out_left = out.size();
  stream.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data() + data));
  stream.next_out = reinterpret_cast<Bytef*>(out.data());
  char spill;  // one byte past the declared size: output there means the member is longer
  bool spilled = false;
  for (;;) {
    if (stream.avail_in == 0 && in_left > 0) {
      stream.avail_in = static_cast<uInt>(std::min(in_left, kChunk));
      in_left -= stream.avail_in;
    }
    if (stream.avail_out == 0) {
      if (out_left > 0) {
        stream.avail_out = static_cast<uInt>(std::min(out_left, kChunk));
        out_left -= stream.avail_out;
      } else if (!spilled) {
        stream.next_out = reinterpret_cast<Bytef*>(&spill);
        stream.avail_out = 1;
        spilled = true;
      } else {
        throw InputError(where + ": inflates to more than its declared " +
                         std::to_string(member.uncompressed_size) + " bytes");
      }
    }
    const int status = inflate(&stream, Z_NO_FLUSH);
    if (status == Z_STREAM_END) break;
    if (status == Z_BUF_ERROR && stream.avail_in == 0 && in_left == 0) {
      throw InputError(where + ": the deflate stream is truncated");
    }
    if (status != Z_OK && status != Z_BUF_ERROR) {
      throw InputError(where + ": not a valid deflate stream (" +
                       std::string(stream.msg ? stream.msg : "zlib error") + ")");
    }
  }
  if (spilled && stream.avail_out == 0) {
    throw InputError(where + ": inflates to more than its declared " +
                     std::to_string(member.uncompressed_size) + " bytes");
  }
  if (stream.total_out != member.uncompressed_size) {
    throw InputError(where + ": inflates to " + std::to_string(stream.total_out) +
                     " bytes, not its declared " + std::to_string(member.uncompressed_size));
  }
  return out;
}

// --- the .npy header: a Python dict literal, parsed strictly.

struct HeaderParser {
  const std::string& text;
  std::size_t at = 0;
  const std::string& where;

  [[noreturn]] void Fail(const std::string& what) const {
    throw InputError(where + ": bad .npy header (" + what + ")");
  }
  void Space() {
    while (at < text.size() && (text[at] == ' ' || text[at] == '\t' || text[at] == '\n')) ++at;
  }
  bool Take(char c) {
    Space();
    if (at < text.size() && text[at] == c) {
      ++at;
      return true;
    }
    return false;
  }
  void Expect(char c) {
    if (!Take(c)) Fail(std::string("expected '") + c + "'");
  }
  std::string String() {
    Space();
    if (at >= text.size() || (text[at] != '\'' && text[at] != '"')) Fail("expected a string");
    const char quote = text[at++];
    const std::size_t end = text.find(quote, at);
    if (end == std::string::npos) Fail("unterminated string");
    std::string value = text.substr(at, end - at);
    at = end + 1;
    return value;
  }
  std::int64_t Integer() {
    Space();
    std::int64_t value = 0;
    const std::size_t start = at;
    while (at < text.size() && std::isdigit(static_cast<unsigned char>(text[at]))) {
      if (value > (std::numeric_limits<std::int64_t>::max() - 9) / 10) Fail("a dimension too large");
      value = 10 * value + (text[at++] - '0');
    }
    if (at == start) Fail("expected a dimension");
    // Python 2 era writers append L to long integers.
    if (at < text.size() && text[at] == 'L') ++at;
    return value;
  }
  bool Boolean() {
    Space();
    if (text.compare(at, 4, "True") == 0) {
      at += 4;
      return true;
    }
    if (text.compare(at, 5, "False") == 0) {
      at += 5;
      return false;
    }
    Fail("expected True or False");
  }
};

struct DtypeInfo {
  int itemsize;
  bool integral;
  bool is_signed;
  bool floating;
};

bool LookUpDtype(const std::string& descr, DtypeInfo* info) {
  static const std::map<std::string, DtypeInfo> known = {
      {"<f8", {8, false, true, true}}, {"<f4", {4, false, true, true}},
      {"<i8", {8, true, true, false}}, {"<i4", {4, true, true, false}},
      {"<i2", {2, true, true, false}}, {"|i1", {1, true, true, false}},
      {"<u8", {8, true, false, false}}, {"<u4", {4, true, false, false}},
      {"<u2", {2, true, false, false}}, {"|u1", {1, true, false, false}},
  };
  const auto it = known.find(descr);
  if (it == known.end()) return false;
  *info = it->second;
  return true;
}

double Decode(const char* p, const DtypeInfo& type) {
  std::uint64_t bits = 0;
  for (int i = type.itemsize - 1; i >= 0; --i) bits = (bits << 8) | static_cast<unsigned char>(p[i]);
  if (type.floating) {
    if (type.itemsize == 8) {
      double value;
      std::memcpy(&value, &bits, 8);
      return value;
    }
    const std::uint32_t narrow = static_cast<std::uint32_t>(bits);
    float value;
    std::memcpy(&value, &narrow, 4);
    return value;
  }
  if (!type.is_signed) return static_cast<double>(bits);
  const int shift = 64 - 8 * type.itemsize;
  // Sign extension through the top bits.
  const std::int64_t value = static_cast<std::int64_t>(bits << shift) >> shift;
  return static_cast<double>(value);
}

}  // namespace

std::int64_t NpyArray::Size() const {
  std::int64_t size = 1;
  for (std::int64_t n : shape) size *= n;
  return size;
}

NpyArray ReadNpy(const std::string& bytes, const std::string& where) {
  static const char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10 || bytes.compare(0, 6, kMagic, 6) != 0) {
    throw InputError(where + ": not a .npy array (no \\x93NUMPY magic)");
  }
  const int major = static_cast<unsigned char>(bytes[6]);
  std::size_t header_length = 0, header_start = 0;
  if (major == 1) {
    header_length = static_cast<std::size_t>(ReadLe(bytes, 8, 2));
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) throw InputError(where + ": the .npy header is truncated");
    header_length = static_cast<std::size_t>(ReadLe(bytes, 8, 4));
    header_start = 12;
  } else {
    throw InputError(where + ": .npy format version " + std::to_string(major) +
                     " (1, 2 and 3 are read)");
  }
  if (!Fits(header_start, header_length, bytes.size())) {
    throw InputError(where + ": the .npy header overruns the array");
  }
  const std::string header = bytes.substr(header_start, header_length);
  HeaderParser parser{header, 0, where};
  NpyArray array;
  bool has_descr = false, has_order = false, has_shape = false, fortran = false;
  parser.Expect('{');
  while (!parser.Take('}')) {
    const std::string key = parser.String();
    parser.Expect(':');
    if (key == "descr") {
      array.descr = parser.String();
      has_descr = true;
    } else if (key == "fortran_order") {
      fortran = parser.Boolean();
      has_order = true;
    } else if (key == "shape") {
      parser.Expect('(');
      while (!parser.Take(')')) {
        if (static_cast<int>(array.shape.size()) == kMaxNpyDims) {
          parser.Fail("more than " + std::to_string(kMaxNpyDims) + " dimensions");
        }
        array.shape.push_back(parser.Integer());
        if (!parser.Take(',')) {
          parser.Expect(')');
          break;
        }
      }
      has_shape = true;
    } else {
      parser.Fail("unknown key '" + key + "'");
    }
    if (!parser.Take(',')) {
      parser.Expect('}');
      break;
    }
  }
  if (!has_descr || !has_order || !has_shape) parser.Fail("needs descr, fortran_order and shape");
  DtypeInfo type{};
  if (!LookUpDtype(array.descr, &type)) {
    std::string why = array.descr.find('O') != std::string::npos ? " (object arrays are never read)"
                      : array.descr.rfind('>', 0) == 0     ? " (big-endian; save little-endian arrays)"
                                                           : "";
    throw InputError(where + ": dtype '" + array.descr + "'" + why +
                     "; expected little-endian float64, float32 or integers");
  }
  array.integral_type = type.integral;
  const std::uint64_t available = bytes.size() - header_start - header_length;
  // Each dimension is bounded by the bytes there are before the product is
  // formed, so the product cannot overflow.
  std::uint64_t count = 1;
  for (std::int64_t n : array.shape) {
    if (static_cast<std::uint64_t>(n) > available) {
      throw InputError(where + ": shape dimension " + std::to_string(n) + " exceeds the " +
                       std::to_string(available) + " data bytes");
    }
    count *= static_cast<std::uint64_t>(n);
    if (count > available) break;
  }
  if (count * static_cast<std::uint64_t>(type.itemsize) != available || count > available) {
    throw InputError(where + ": " + std::to_string(available) + " data bytes, but the shape needs " +
                     (count > available ? std::string("more") : std::to_string(count * type.itemsize)));
  }
  if (count > kMaxNpyElements) {
    throw InputError(where + ": " + std::to_string(count) + " values, more than the limit of " +
                     std::to_string(kMaxNpyElements));
  }
  array.values.resize(static_cast<std::size_t>(count));
  const char* data = bytes.data() + header_start + header_length;
  if (!fortran || array.shape.size() < 2) {
    for (std::size_t i = 0; i < array.values.size(); ++i) {
      array.values[i] = Decode(data + i * static_cast<std::size_t>(type.itemsize), type);
    }
  } else {
    // Fortran order: the first index fastest. Walk the C index and compute
    // the Fortran offset.
    const std::size_t dims = array.shape.size();
    std::vector<std::int64_t> index(dims, 0);
    for (std::size_t i = 0; i < array.values.size(); ++i) {
      std::int64_t offset = 0, stride = 1;
      for (std::size_t a = 0; a < dims; ++a) {
        offset += index[a] * stride;
        stride *= array.shape[a];
      }
      array.values[i] = Decode(data + static_cast<std::size_t>(offset) * type.itemsize, type);
      for (std::size_t a = dims; a-- > 0;) {
        if (++index[a] < array.shape[a]) break;
        index[a] = 0;
      }
    }
  }
  return array;
}

std::map<std::string, NpyArray> ReadNpz(const std::string& bytes, const std::string& source) {
  const std::uint64_t size = bytes.size();
  if (size < kEndRecordSize) throw InputError(source + ": not a ZIP archive (.npz): too short");
  // The end record is the last signature whose comment reaches the end.
  std::size_t end = std::string::npos;
  const std::size_t lowest = size > kEndRecordSize + kMaxComment ? size - kEndRecordSize - kMaxComment : 0;
  for (std::size_t at = size - kEndRecordSize + 1; at-- > lowest;) {
    if (ReadLe(bytes, at, 4) == kEndSignature && at + kEndRecordSize + ReadLe(bytes, at + 20, 2) == size) {
      end = at;
      break;
    }
  }
  if (end == std::string::npos) {
    throw InputError(source + ": not a ZIP archive (.npz): no end of central directory record");
  }
  std::uint64_t disk = ReadLe(bytes, end + 4, 2), cd_disk = ReadLe(bytes, end + 6, 2);
  std::uint64_t entries = ReadLe(bytes, end + 10, 2);
  std::uint64_t cd_size = ReadLe(bytes, end + 12, 4), cd_offset = ReadLe(bytes, end + 16, 4);
  std::uint64_t directory_end = end;  // the central directory ends where the next record starts
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_offset == 0xFFFFFFFF || disk == 0xFFFF) {
    if (end < kZip64LocatorSize || ReadLe(bytes, end - kZip64LocatorSize, 4) != kZip64LocatorSignature) {
      throw InputError(source + ": saturated ZIP end record without a ZIP64 locator");
    }
    const std::size_t locator = end - kZip64LocatorSize;
    const std::uint64_t record = ReadLe(bytes, locator + 8, 8);
    if (ReadLe(bytes, locator + 16, 4) > 1 || !Fits(record, kZip64EndSize, locator) ||
        ReadLe(bytes, static_cast<std::size_t>(record), 4) != kZip64EndSignature) {
      throw InputError(source + ": the ZIP64 end record is missing or out of range");
    }
    const std::size_t r = static_cast<std::size_t>(record);
    disk = ReadLe(bytes, r + 16, 4);
    cd_disk = ReadLe(bytes, r + 20, 4);
    entries = ReadLe(bytes, r + 32, 8);
    cd_size = ReadLe(bytes, r + 40, 8);
    cd_offset = ReadLe(bytes, r + 48, 8);
    directory_end = record;
  }
  if (disk != 0 || cd_disk != 0) throw InputError(source + ": multi-disk ZIP archives are not read");
  if (entries > static_cast<std::uint64_t>(kMaxNpzMembers)) {
    throw InputError(source + ": " + std::to_string(entries) + " members, more than the limit of " +
                     std::to_string(kMaxNpzMembers));
  }
  if (!Fits(cd_offset, cd_size, directory_end)) {
    throw InputError(source + ": the ZIP central directory lies outside the file");
  }

  std::vector<Member> members;
  std::size_t at = static_cast<std::size_t>(cd_offset);
  const std::size_t cd_end = static_cast<std::size_t>(cd_offset + cd_size);
  for (std::uint64_t k = 0; k < entries; ++k) {
    const std::string where = source + ": ZIP member " + std::to_string(k + 1);
    if (!Fits(at, kCentralHeaderSize, cd_end) || ReadLe(bytes, at, 4) != kCentralHeaderSignature) {
      throw InputError(where + ": bad central directory header");
    }
    Member member;
    member.flags = static_cast<std::uint16_t>(ReadLe(bytes, at + 8, 2));
    member.method = static_cast<std::uint16_t>(ReadLe(bytes, at + 10, 2));
    member.crc = static_cast<std::uint32_t>(ReadLe(bytes, at + 16, 4));
    member.compressed_size = ReadLe(bytes, at + 20, 4);
    member.uncompressed_size = ReadLe(bytes, at + 24, 4);
    const std::size_t name_length = static_cast<std::size_t>(ReadLe(bytes, at + 28, 2));
    const std::size_t extra_length = static_cast<std::size_t>(ReadLe(bytes, at + 30, 2));
    const std::size_t comment_length = static_cast<std::size_t>(ReadLe(bytes, at + 32, 2));
    member.disk = static_cast<std::uint32_t>(ReadLe(bytes, at + 34, 2));
    member.local_offset = ReadLe(bytes, at + 42, 4);
    const std::uint64_t record = kCentralHeaderSize + name_length + extra_length + comment_length;
    if (!Fits(at, record, cd_end)) throw InputError(where + ": the central header overruns the directory");
    member.name = bytes.substr(at + kCentralHeaderSize, name_length);
    ApplyZip64Extra(bytes, at + kCentralHeaderSize + name_length, extra_length,
                    member.uncompressed_size == 0xFFFFFFFF, member.compressed_size == 0xFFFFFFFF,
                    member.local_offset == 0xFFFFFFFF, member.disk == 0xFFFF, &member,
                    where + " ('" + member.name + "')");
    members.push_back(member);
    at += static_cast<std::size_t>(record);
  }

  std::map<std::string, NpyArray> arrays;
  std::uint64_t inflated = 0;
  for (const Member& member : members) {
    const std::string where = source + ": member '" + member.name + "'";
    if (member.name.size() < 5 || member.name.compare(member.name.size() - 4, 4, ".npy") != 0) {
      throw InputError(where + ": not a .npy array (an .npz holds only NAME.npy members)");
    }
    const std::string name = member.name.substr(0, member.name.size() - 4);
    if (arrays.count(name) > 0) throw InputError(where + ": the name appears twice");
    if (member.flags & 0x1) throw InputError(where + ": encrypted members are not read");
    if (member.disk != 0) throw InputError(where + ": multi-disk ZIP archives are not read");
    if (member.method != 0 && member.method != 8) {
      throw InputError(where + ": compression method " + std::to_string(member.method) +
                       " (np.savez stores, np.savez_compressed deflates; nothing else is read)");
    }
    if (member.uncompressed_size > kMaxNpzInflatedBytes - inflated) {
      throw InputError(where + ": the members inflate to more than the limit of " +
                       std::to_string(kMaxNpzInflatedBytes) + " bytes");
    }
    inflated += member.uncompressed_size;
    if (!Fits(member.local_offset, kLocalHeaderSize, cd_offset) ||
        ReadLe(bytes, static_cast<std::size_t>(member.local_offset), 4) != kLocalHeaderSignature) {
      throw InputError(where + ": bad local header");
    }
    const std::size_t local = static_cast<std::size_t>(member.local_offset);
    const std::uint64_t local_name = ReadLe(bytes, local + 26, 2), local_extra = ReadLe(bytes, local + 28, 2);
    const std::uint64_t data = member.local_offset + kLocalHeaderSize + local_name + local_extra;
    if (!Fits(member.local_offset + kLocalHeaderSize, local_name + local_extra, cd_offset) ||
        bytes.compare(local + kLocalHeaderSize, static_cast<std::size_t>(local_name), member.name) != 0) {
      throw InputError(where + ": the local header does not match the central directory");
    }
    if (!Fits(data, member.compressed_size, cd_offset)) {
      throw InputError(where + ": the data overruns the archive");
    }
    const std::string contents = Inflate(bytes, member, static_cast<std::size_t>(data), where);
    const uLong crc = crc32_z(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(contents.data()),
                              contents.size());
    if (crc != member.crc) throw InputError(where + ": CRC-32 mismatch (the archive is corrupt)");
    arrays.emplace(name, ReadNpy(contents, where));
  }
  return arrays;
}

}  // namespace diffeoflow
