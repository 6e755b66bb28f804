#pragma once
// Shared by the fuzz targets: the readers under test take a path (they
// check that it is a regular file before reading), so each input is written
// to one scratch file per process first.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

namespace diffeoflow::fuzz {

inline std::string WriteScratchFile(const uint8_t* data, size_t size, const char* extension) {
  static const std::string path =
      "/tmp/diffeoflow_fuzz_" + std::to_string(static_cast<long>(::getpid())) + extension;
  FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) __builtin_trap();
  if (size > 0 && std::fwrite(data, 1, size, file) != size) __builtin_trap();
  std::fclose(file);
  return path;
}

}  // namespace diffeoflow::fuzz
