#include "problems/data/checked_input.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>

#include "integrators/base/errors.hpp"

namespace diffeoflow {
namespace {

std::string Range(long long min, long long max) {
  std::string range = "[";
  range += std::to_string(min);
  range += ", ";
  range += std::to_string(max);
  return range + "]";
}

std::string_view WithoutPlus(std::string_view text) {
  // from_chars takes no '+', but TOML and people write "+3".
  if (text.size() > 1 && text[0] == '+' && text[1] != '-' && text[1] != '+') text.remove_prefix(1);
  return text;
}

}  // namespace

std::string ReadInputFile(const std::string& path, std::uint64_t max_bytes, const std::string& what) {
  if (path.empty()) throw InputError(what + ": the file name is empty");
  // O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer.
  // The checks below are on the opened descriptor, so they see the file
  // that is read, whatever the path names by then.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    const int error = errno;
    throw InputError(path + ": cannot open the " + what + " (" + std::strerror(error) + ")");
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat info {};
  if (::fstat(fd, &info) != 0) {
    throw InputError(path + ": cannot read the " + what + " (" + std::strerror(errno) + ")");
  }
  if (S_ISDIR(info.st_mode)) throw InputError(path + ": is a directory, expected a " + what);
  if (!S_ISREG(info.st_mode)) throw InputError(path + ": not a regular file, expected a " + what);
  if (static_cast<std::uint64_t>(info.st_size) > max_bytes) {
    throw InputError(path + ": the " + what + " has " + std::to_string(info.st_size) +
                     " bytes, more than the limit of " + std::to_string(max_bytes));
  }
  const int flags = ::fcntl(fd, F_GETFL);
  if (flags >= 0) ::fcntl(fd, F_SETFL, flags & ~O_NONBLOCK);
  std::string contents;
  contents.resize(static_cast<size_t>(info.st_size));
  size_t used = 0;
  // A file that grows while it is read is read up to the cap and refused.
  while (true) {
    if (used == contents.size()) {
      if (contents.size() >= max_bytes) {
        char probe;
        const ssize_t extra = ::read(fd, &probe, 1);
        if (extra > 0) {
          throw InputError(path + ": the " + what + " grew beyond the limit of " +
                           std::to_string(max_bytes) + " bytes while it was read");
        }
        break;
      }
      contents.resize(std::min<std::uint64_t>(max_bytes, contents.size() + 64 * 1024));
    }
    const ssize_t n = ::read(fd, contents.data() + used, contents.size() - used);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw InputError(path + ": cannot read the " + what + " (" + std::strerror(errno) + ")");
    }
    if (n == 0) break;
    used += static_cast<size_t>(n);
  }
  contents.resize(used);
  return contents;
}

void RequireDirectory(const std::string& path, const std::string& what) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) {
    throw InputError(path + ": cannot open the " + what + " (" + std::strerror(errno) + ")");
  }
  if (!S_ISDIR(info.st_mode)) throw InputError(path + ": not a directory, expected a " + what);
}

long long ParseCheckedInteger(std::string_view text, long long min, long long max,
                              const std::string& where) {
  const std::string_view digits = WithoutPlus(text);
  long long parsed = 0;
  const char* end = digits.data() + digits.size();
  const auto [ptr, ec] = std::from_chars(digits.data(), end, parsed);
  if (digits.empty() || ec != std::errc() || ptr != end || parsed < min || parsed > max) {
    throw InputError(where + ": expected an integer in " + Range(min, max) + ", got '" +
                     std::string(text) + "'");
  }
  return parsed;
}

std::uint64_t ParseCheckedUnsigned(std::string_view text, std::uint64_t max, const std::string& where) {
  const std::string_view digits = WithoutPlus(text);
  std::uint64_t parsed = 0;
  const char* end = digits.data() + digits.size();
  const auto [ptr, ec] = std::from_chars(digits.data(), end, parsed);
  if (digits.empty() || digits[0] == '-' || ec != std::errc() || ptr != end || parsed > max) {
    throw InputError(where + ": expected an integer in [0, " + std::to_string(max) + "], got '" +
                     std::string(text) + "'");
  }
  return parsed;
}

long long JsonInteger(const nlohmann::json& value, long long min, long long max,
                      const std::string& where) {
  const std::string expected = "expected an integer in " + Range(min, max);
  if (value.is_number_integer()) {
    // Unsigned values above the signed range are out of every range here.
    if (value.is_number_unsigned() &&
        value.get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<long long>::max())) {
      throw InputError(where + ": " + expected + ", got " + value.dump());
    }
    const long long v = value.get<long long>();
    if (v < min || v > max) throw InputError(where + ": " + expected + ", got " + value.dump());
    return v;
  }
  if (value.is_number_float()) {
    const double v = value.get<double>();
    // Compared as doubles before any conversion: a cast of 1e300 is UB.
    if (std::isfinite(v) && v == std::floor(v) && v >= static_cast<double>(min) &&
        v <= static_cast<double>(max)) {
      return static_cast<long long>(v);
    }
    throw InputError(where + ": " + expected + ", got " + value.dump());
  }
  throw InputError(where + ": " + expected + ", got " + std::string(value.type_name()));
}

nlohmann::json ParseJsonText(const std::string& text, const std::string& source) {
  // The depth is counted on the text before parsing: exact for valid JSON,
  // and the parser rejects everything else.
  int depth = 0;
  bool in_string = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\') ++i;
      else if (c == '"') in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > kMaxJsonDepth) {
        throw InputError(source + ": nested deeper than " + std::to_string(kMaxJsonDepth) + " levels");
      }
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& error) {
    // Not only parse_error: a number beyond double's range (1e999) is an
    // out_of_range. The parser's own words, for the byte offset, after the
    // file name.
    std::string message = error.what();
    const auto start = message.find("] ");
    if (start != std::string::npos) message = message.substr(start + 2);
    throw InputError(source + ": not a valid JSON file (" + message + ")");
  }
}

nlohmann::json ReadJsonFile(const std::string& path, const std::string& what) {
  return ParseJsonText(ReadInputFile(path, kMaxJsonFileBytes, what), path);
}

}  // namespace diffeoflow
