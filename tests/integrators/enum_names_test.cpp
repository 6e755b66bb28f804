// EnumNames: the one table an enum's names come from.
#include "integrators/base/enum_names.hpp"

#include <array>
#include <gtest/gtest.h>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

enum class Colour { kRed, kDeepBlue, kGreen };

template <>
struct EnumNames<Colour> {
  static constexpr std::string_view kWhat = "colour";
  static constexpr std::array<std::pair<Colour, std::string_view>, 3> kValues = {
      {{Colour::kRed, "red"}, {Colour::kDeepBlue, "deep_blue"}, {Colour::kGreen, "green"}}};
};

namespace {

TEST(EnumNamesTest, EveryValueRoundTripsThroughItsName) {
  EXPECT_EQ(ToString(Colour::kDeepBlue), "deep_blue");
  for (Colour colour : {Colour::kRed, Colour::kDeepBlue, Colour::kGreen}) {
    EXPECT_EQ(FromString<Colour>(ToString(colour)), colour);
  }
}

TEST(EnumNamesTest, NamesComeInTheTablesOrder) {
  EXPECT_EQ(EnumValueNames<Colour>(), (std::vector<std::string>{"red", "deep_blue", "green"}));
}

TEST(EnumNamesTest, AnUnknownNameIsOneLineNamingWhatTheValueIsAndTheChoices) {
  try {
    FromString<Colour>("Red");
    FAIL() << "no InputError for a name in the wrong case";
  } catch (const InputError& error) {
    EXPECT_STREQ(error.what(), "colour: unknown value 'Red' (expected red, deep_blue, green)");
  }
  EXPECT_THROW(FromString<Colour>(""), InputError);
}

TEST(EnumNamesTest, AValueOutsideTheTableIsUnknown) {
  EXPECT_EQ(ToString(static_cast<Colour>(7)), "unknown");
}

}  // namespace
}  // namespace diffeoflow
