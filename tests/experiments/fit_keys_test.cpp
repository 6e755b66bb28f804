// The one key table: every key's type and help, the choices and ranges its
// type shows are the ones its setter accepts, and the README's key list and
// `fit --help` are made from it.
#include <gtest/gtest.h>

#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "experiments/fit_config.hpp"
#include "integrators/errors.hpp"
#include "tests/support/cli.hpp"

namespace diffeoflow {
namespace {

using testing::ReadAll;
using testing::RunCli;

bool IsChoiceList(const std::string& type) {
  if (type.find('|') == std::string::npos) return false;
  for (char c : type) {
    if (c >= 'A' && c <= 'Z') return false;  // a placeholder such as FILE or NUMBERS
  }
  return true;
}

std::vector<std::string> Split(const std::string& text, char separator) {
  std::vector<std::string> parts;
  std::string part;
  std::stringstream stream(text);
  while (std::getline(stream, part, separator)) parts.push_back(part);
  return parts;
}

TEST(FitKeysTest, EveryKeyHasATypeAndAMeaning) {
  for (const auto& key : FitConfig::Keys()) {
    EXPECT_FALSE(FitConfig::KeyType(key).empty()) << key;
    EXPECT_GT(FitConfig::KeyHelp(key).size(), 5u) << key;
  }
  EXPECT_THROW(FitConfig::KeyType("no_such_key"), InputError);
}

// A key whose type lists choices takes each of them, reads it back, and
// refuses anything else naming the key.
TEST(FitKeysTest, ChoiceKeysTakeExactlyTheChoicesTheyShow) {
  int choice_keys = 0;
  for (const auto& key : FitConfig::Keys()) {
    const std::string& type = FitConfig::KeyType(key);
    if (!IsChoiceList(type)) continue;
    ++choice_keys;
    for (const auto& choice : Split(type, '|')) {
      FitConfig config;
      config.SetKey(key, choice);
      EXPECT_EQ(config.ToMap().at(key), choice) << key;
    }
    FitConfig config;
    try {
      config.SetKey(key, "not-a-choice");
      ADD_FAILURE() << key << " took a value its type does not list";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find("'" + key + "'"), std::string::npos) << error.what();
    }
  }
  EXPECT_GE(choice_keys, 15);
}

// "INT in [a, b]": a is taken and read back; a - 1 and b + 1 are refused.
TEST(FitKeysTest, IntegerKeysTakeTheRangeTheyShow) {
  int integer_keys = 0;
  for (const auto& key : FitConfig::Keys()) {
    long long low = 0, high = 0;
    if (std::sscanf(FitConfig::KeyType(key).c_str(), "INT in [%lld, %lld]", &low, &high) != 2) continue;
    ++integer_keys;
    FitConfig config;
    config.SetKey(key, std::to_string(low));
    EXPECT_EQ(config.ToMap().at(key), std::to_string(low)) << key;
    EXPECT_THROW(config.SetKey(key, std::to_string(low - 1)), InputError) << key;
    EXPECT_THROW(config.SetKey(key, std::to_string(high + 1)), InputError) << key;
  }
  EXPECT_GE(integer_keys, 12);
}

TEST(FitKeysTest, TheReadmeKeyListIsTheKeyTable) {
  const auto list = RunCli("fit --list-keys");
  ASSERT_EQ(list.exit_code, 0) << list.err;
  EXPECT_NE(list.out.find("| `steps` | INT in [1, 4096] | `8` |"), std::string::npos) << list.out;
  const std::string readme = ReadAll(DIFFEOFLOW_SOURCE_DIR "/README.md");
  const std::string begin = "<!-- fit-keys: begin (diffeoflow fit --list-keys) -->\n";
  const std::string end = "<!-- fit-keys: end -->";
  const auto from = readme.find(begin), to = readme.find(end);
  ASSERT_NE(from, std::string::npos);
  ASSERT_NE(to, std::string::npos);
  EXPECT_EQ(readme.substr(from + begin.size(), to - from - begin.size()), list.out)
      << "README.md's key list is stale: replace it with the output of `diffeoflow fit --list-keys`";
}

TEST(FitKeysTest, HelpShowsTypesAndReadableDefaults) {
  const auto help = RunCli("fit --help");
  ASSERT_EQ(help.exit_code, 0) << help.err;
  EXPECT_NE(help.out.find("--steps INT in [1, 4096]"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("--field rff|igk|mlp"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("[default: 1e-09]"), std::string::npos) << help.out;
  EXPECT_EQ(help.out.find("0000000000"), std::string::npos) << help.out;
}

}  // namespace
}  // namespace diffeoflow
