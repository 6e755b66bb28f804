// The demonstration file reader (CSV) with its preprocessing: any bytes
// give a demonstration set or an InputError.
#include "fuzz/fuzz_input.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/demonstration_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".csv");
  try {
    (void)diffeoflow::LoadDemonstrationFile(path, diffeoflow::DemonstrationFileOptions());
  } catch (const diffeoflow::InputError&) {
  }
  return 0;
}
