#include "experiments/fitting/provenance.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <regex>
#include <sstream>
#include <thread>

#include "integrators/base/errors.hpp"

namespace diffeoflow {
namespace {

TEST(ProvenanceTest, Sha256MatchesTheFipsTestVectors) {
  // FIPS 180-4 examples, and a message spanning two blocks after padding.
  EXPECT_EQ(Sha256(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST(ProvenanceTest, DescribesTheMachineAndTime) {
  const auto machine = MachineDescription();
  char host[256] = {};
  ASSERT_EQ(gethostname(host, sizeof(host) - 1), 0);
  EXPECT_EQ(machine.at("host").get<std::string>(), host);
  EXPECT_EQ(machine.at("cpus").get<unsigned>(), std::thread::hardware_concurrency());
  EXPECT_FALSE(machine.at("cpu_model").get<std::string>().empty());

  // ISO 8601 UTC, and now: parsed back, within a minute of the clock.
  const std::string stamp = UtcTimestamp();
  ASSERT_TRUE(std::regex_match(stamp, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")))
      << stamp;
  std::tm parsed = {};
  std::istringstream(stamp) >> std::get_time(&parsed, "%Y-%m-%dT%H:%M:%SZ");
  const double age = std::difftime(std::time(nullptr), timegm(&parsed));
  EXPECT_GE(age, 0.0) << stamp;
  EXPECT_LE(age, 60.0) << stamp;

  // A git description: 12 hex digits (or a tag form ending in g + 12), optionally dirty.
  EXPECT_TRUE(std::regex_match(CodeVersion(),
                               std::regex(R"((unknown|([0-9A-Za-z._-]+-g)?[0-9a-f]{12})(-dirty)?)")))
      << CodeVersion();
}

TEST(ProvenanceTest, RecordRunAddsTheVersionMachineAndTime) {
  nlohmann::json out = {{"kept", 1}};
  RecordRun(&out);
  EXPECT_EQ(out.at("kept"), 1);
  EXPECT_EQ(out.at("code_version"), CodeVersion());
  EXPECT_EQ(out.at("machine"), MachineDescription());
  EXPECT_EQ(out.at("created").get<std::string>().size(), 20u);
}

TEST(ProvenanceTest, FileHashesAreTheHashOfTheBytes) {
  const std::string path = ::testing::TempDir() + "provenance_test_file.bin";
  const std::string bytes = std::string("abc\0def", 7) + std::string(100, 'x');
  std::ofstream(path, std::ios::binary) << bytes;
  EXPECT_EQ(Sha256OfFile(path), Sha256(bytes));
  DemonstrationSet set;
  set.source = path;
  EXPECT_EQ(DataSha256(set), Sha256(bytes));
  set.data_sha256 = "given";  // data handed over in memory: its own hash, not a file's
  EXPECT_EQ(DataSha256(set), "given");
  set.source = "embedded";
  set.data_sha256.clear();
  EXPECT_EQ(DataSha256(set), "embedded");
  std::remove(path.c_str());
  EXPECT_THROW(Sha256OfFile(path), InputError);
}

}  // namespace
}  // namespace diffeoflow
