#pragma once
// The one way diffeoflow reads untrusted input: files, integers and JSON.
// Every input file, flag and config value is untrusted, so
//  - a file is read only if it is a regular file (a FIFO, a device or a
//    directory is refused before anything blocks or grows), and only up to
//    a cap on its size, checked before the bytes are held in memory;
//  - an integer is parsed as text or read from JSON with its range checked,
//    never through a narrowing cast;
//  - JSON is parsed with a cap on the nesting depth, so that copying or
//    destroying the document cannot overflow the stack.
// Every failure is an InputError whose message starts with the file (or
// the `where` the caller names) and says what was expected.
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace diffeoflow {

inline constexpr std::uint64_t kMiB = 1024 * 1024;
// Caps on input files: far above every file diffeoflow writes or reads
// (LASA .mat files, model and point files, configs), far below memory.
inline constexpr std::uint64_t kMaxMatFileBytes = 64 * kMiB;
inline constexpr std::uint64_t kMaxJsonFileBytes = 256 * kMiB;
inline constexpr std::uint64_t kMaxTextFileBytes = 16 * kMiB;  // TOML, CSV
// Deeper than any document diffeoflow writes, shallow enough for recursion.
inline constexpr int kMaxJsonDepth = 64;

// The contents of `path`, which must be a regular file of at most max_bytes
// (`what` names the kind of file in messages, e.g. "model file").
std::string ReadInputFile(const std::string& path, std::uint64_t max_bytes, const std::string& what);

// Throws unless `path` names a directory.
void RequireDirectory(const std::string& path, const std::string& what);

// A decimal integer in [min, max] ("+" and leading zeros allowed; no
// spaces, no fraction, no exponent). Throws InputError:
// "<where>: expected an integer in [min, max], got '<text>'".
long long ParseCheckedInteger(std::string_view text, long long min, long long max,
                              const std::string& where);
// The same for an unsigned 64-bit value in [0, max].
std::uint64_t ParseCheckedUnsigned(std::string_view text, std::uint64_t max, const std::string& where);

// A JSON number that is an integer in [min, max]; an integral floating
// value (1e3) counts, a fraction or a value out of range does not.
long long JsonInteger(const nlohmann::json& value, long long min, long long max,
                      const std::string& where);

// Parses JSON text; InputError "<source>: not a valid JSON file (...)" or
// "<source>: nested deeper than N levels".
nlohmann::json ParseJsonText(const std::string& text, const std::string& source);
// ReadInputFile + ParseJsonText.
nlohmann::json ReadJsonFile(const std::string& path, const std::string& what);

}  // namespace diffeoflow
