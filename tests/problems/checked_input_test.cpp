// The one reader of untrusted input (problems/data/checked_input.hpp): range
// checks that never wrap, regular files only, size and depth caps.
#include "problems/data/checked_input.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <limits>
#include <string>

#include "integrators/base/errors.hpp"
#include "tests/support/error_of.hpp"

namespace diffeoflow {
namespace {

namespace fs = std::filesystem;

using testing::ErrorOf;

TEST(CheckedInputTest, IntegersAreRangeCheckedNotWrapped) {
  EXPECT_EQ(ParseCheckedInteger("50", 1, 20000, "key 'features'"), 50);
  EXPECT_EQ(ParseCheckedInteger("+7", 1, 20000, "key 'features'"), 7);
  // 2^32 + 50 narrowed to int is 50; 2^32 + 1 is 1.
  EXPECT_EQ(ErrorOf([] { ParseCheckedInteger("4294967346", 1, 20000, "key 'features'"); }),
            "key 'features': expected an integer in [1, 20000], got '4294967346'");
  for (const char* bad : {"", "-", "+", "1.5", "1e3", " 1", "1 ", "0x10", "99999999999999999999", "++1", "+-1"}) {
    EXPECT_NE(ErrorOf([bad] { ParseCheckedInteger(bad, 0, 100, "k"); }), "") << bad;
  }
  EXPECT_EQ(ParseCheckedUnsigned("18446744073709551615", std::numeric_limits<std::uint64_t>::max(), "key 'seed'"),
            std::numeric_limits<std::uint64_t>::max());
  EXPECT_NE(ErrorOf([] { ParseCheckedUnsigned("-1", 100, "key 'seed'"); }), "");
  EXPECT_NE(ErrorOf([] { ParseCheckedUnsigned("18446744073709551616", 100, "key 'seed'"); }), "");
}

TEST(CheckedInputTest, JsonIntegersAreRangeChecked) {
  using nlohmann::json;
  EXPECT_EQ(JsonInteger(json(4), 1, 4096, "k"), 4);
  EXPECT_EQ(JsonInteger(json(50.0), 1, 4096, "k"), 50);
  for (const json& bad : {json(1e9), json(4294967297LL), json(-1), json(2.5), json(1e300), json("4"),
                          json(std::numeric_limits<std::uint64_t>::max()), json(nullptr)}) {
    EXPECT_NE(ErrorOf([&] { JsonInteger(bad, 1, 4096, "key 'flow.steps'"); }).find("key 'flow.steps'"),
              std::string::npos)
        << bad.dump();
  }
}

TEST(CheckedInputTest, JsonDepthIsCapped) {
  const std::string ok = std::string(kMaxJsonDepth, '[') + std::string(kMaxJsonDepth, ']');
  EXPECT_TRUE(ParseJsonText(ok, "ok.json").is_array());
  const std::string deep = std::string(1000000, '[') + std::string(1000000, ']');
  EXPECT_EQ(ErrorOf([&] { ParseJsonText(deep, "deep.json"); }), "deep.json: nested deeper than 64 levels");
  // Brackets inside strings do not count.
  EXPECT_TRUE(ParseJsonText("{\"a\": \"" + std::string(1000, '[') + "\\\"\"}", "s.json").is_object());
  const std::string bad = ErrorOf([] { ParseJsonText("{\"a\": ", "bad.json"); });
  EXPECT_EQ(bad.rfind("bad.json: not a valid JSON file (parse error", 0), 0u) << bad;
  // Found by fuzz_point_file and fuzz_model_file: a number out of double's
  // range is the parser's out_of_range, which escaped as an internal error.
  const std::string huge = ErrorOf([] { ParseJsonText("{\"a\": 1e999}", "huge.json"); });
  EXPECT_EQ(huge.rfind("huge.json: not a valid JSON file (number overflow", 0), 0u) << huge;
}

TEST(CheckedInputTest, OnlyRegularFilesWithinTheCapAreRead) {
  const fs::path dir = fs::temp_directory_path() / ("checked_input_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string file = (dir / "a.txt").string(), fifo = (dir / "fifo").string();
  std::ofstream(file) << "0123456789";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_EQ(ReadInputFile(file, 10, "table"), "0123456789");
  EXPECT_EQ(ErrorOf([&] { ReadInputFile(file, 9, "table"); }),
            file + ": the table has 10 bytes, more than the limit of 9");
  EXPECT_EQ(ErrorOf([&] { ReadInputFile(fifo, 100, "table"); }), fifo + ": not a regular file, expected a table");
  EXPECT_EQ(ErrorOf([&] { ReadInputFile(dir.string(), 100, "table"); }),
            dir.string() + ": is a directory, expected a table");
  EXPECT_EQ(ErrorOf([] { ReadInputFile("/dev/zero", 100, "table"); }), "/dev/zero: not a regular file, expected a table");
  EXPECT_NE(ErrorOf([&] { ReadInputFile((dir / "absent").string(), 100, "table"); }).find("cannot open"),
            std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace diffeoflow
