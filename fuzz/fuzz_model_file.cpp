// The model file reader: any bytes give a model or an InputError.
#include "fuzz/fuzz_input.hpp"
#include "integrators/base/errors.hpp"
#include "problems/model/model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".json");
  try {
    const diffeoflow::Model model = diffeoflow::Model::Load(path);
    // A loaded model writes back to a file that loads again.
    (void)diffeoflow::Model::FromJson(model.ToJson(), path);
  } catch (const diffeoflow::InputError&) {
  }
  return 0;
}
