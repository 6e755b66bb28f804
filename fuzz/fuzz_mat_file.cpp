// The LASA .mat reader: any bytes give demonstrations or an InputError.
#include "fuzz/fuzz_input.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/lasa_dataset.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".mat");
  try {
    const auto demos = diffeoflow::ReadLasaFile(path);
    // The reader promises 2 x N positions with N time stamps, all finite.
    for (const auto& demo : demos) {
      if (demo.pos.rows() != 2 || demo.pos.cols() != demo.t.size() || !demo.pos.allFinite()) __builtin_trap();
    }
  } catch (const diffeoflow::InputError&) {
  }
  return 0;
}
