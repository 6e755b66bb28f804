// A study file (TOML): any bytes give a study whose points expand, or an
// InputError.
#include "experiments/sweeps/sweep.hpp"
#include "fuzz/fuzz_input.hpp"
#include "integrators/base/errors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".toml");
  try {
    const diffeoflow::Study study = diffeoflow::LoadStudy(path);
    if (study.NumPoints() > diffeoflow::kMaxStudyPoints) __builtin_trap();
    // Expanding is linear in the points; keep each input fast.
    if (study.NumPoints() <= 1000) (void)study.Expand();
  } catch (const diffeoflow::InputError&) {
  }
  return 0;
}
