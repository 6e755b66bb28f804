#pragma once
// The one way an enum's values get their names (docs/design.md §7.4): a
// specialisation of EnumNames<E> lists every value with its name, in
// declaration order, and says what the values are (for messages);
// ToString, FromString<E> and EnumValueNames<E> all read that list, so a
// value and its name are written once.
//
//   template <> struct EnumNames<Loss> {
//     static constexpr std::string_view kWhat = "loss";
//     static constexpr std::array<std::pair<Loss, std::string_view>, 3> kValues = {
//         {{Loss::kVelocity, "velocity"}, {Loss::kLatent, "latent"}, {Loss::kTrajectory, "trajectory"}}};
//   };
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "integrators/errors.hpp"

namespace diffeoflow {

template <class Enum>
struct EnumNames;  // specialised next to each enum

template <class Enum>
concept NamedEnum = requires {
  EnumNames<Enum>::kWhat;
  EnumNames<Enum>::kValues;
};

// The name of value; "unknown" for a value outside the list (a cast).
template <NamedEnum Enum>
std::string ToString(Enum value) {
  for (const auto& [listed, name] : EnumNames<Enum>::kValues) {
    if (listed == value) return std::string(name);
  }
  return "unknown";
}

// Every name, in the list's order.
template <NamedEnum Enum>
std::vector<std::string> EnumValueNames() {
  std::vector<std::string> names;
  for (const auto& entry : EnumNames<Enum>::kValues) names.emplace_back(entry.second);
  return names;
}

// The value called name (case-sensitive); throws InputError
// "<what>: unknown value '<name>' (expected a, b, c)" otherwise.
template <NamedEnum Enum>
Enum FromString(std::string_view name) {
  std::string expected;
  for (const auto& [value, listed] : EnumNames<Enum>::kValues) {
    if (listed == name) return value;
    if (!expected.empty()) expected.append(", ");
    expected.append(listed);
  }
  std::string message(EnumNames<Enum>::kWhat);
  message.append(": unknown value '").append(name).append("' (expected ").append(expected).append(")");
  throw InputError(message);
}

}  // namespace diffeoflow
