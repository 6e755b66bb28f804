// A sweep point file: any bytes are a point that the tables can show, or
// no point (the sweep reruns it); never an exception.
#include "experiments/sweeps/sweep.hpp"
#include "fuzz/fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diffeoflow::fuzz::WriteScratchFile(data, size, ".json");
  // The key of the committed seed points is read from the input itself
  // when it has one, so that seeds pass the key check.
  std::string key(64, '0');
  const std::string text(reinterpret_cast<const char*>(data), size);
  const auto at = text.find("\"key\": \"");
  if (at != std::string::npos && at + 8 + 64 <= text.size()) key = text.substr(at + 8, 64);
  const auto point = diffeoflow::ReadPointResult(path, key);
  if (point) {
    const diffeoflow::Table table = diffeoflow::BuildTable({*point});
    (void)diffeoflow::FormatCsv(table);
    (void)diffeoflow::FormatMarkdown(table, "fuzz");
  }
  return 0;
}
