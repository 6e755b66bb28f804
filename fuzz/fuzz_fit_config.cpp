// A fit config file (TOML): any bytes give a config or an InputError.
#include "experiments/fitting/fit_config.hpp"
#include "fuzz/fuzz_input.hpp"
#include "integrators/base/errors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".toml");
  try {
    diffeoflow::FitConfig config;
    diffeoflow::ApplyTomlFile(path, &config);
    config.Validate();
    // Every key's text form parses back to itself.
    diffeoflow::FitConfig copy;
    for (const auto& [key, value] : config.ToMap()) copy.SetKey(key, value);
    if (copy.ToMap() != config.ToMap()) __builtin_trap();
  } catch (const diffeoflow::InputError&) {
  }
  return 0;
}
