#pragma once
// The one way an enum's values get their names (docs/design.md §7.4): a
// specialisation of EnumNames<E> lists every value with its name, in
// declaration order, and says what the values are (for messages);
// ToString, FromString<E>, TryFromString<E>, EnumValueNames<E> and
// JoinedValueNames<E> all read that list, so a
// value and its name are written once.
//
//   template <> struct EnumNames<Loss> {
//     static constexpr std::string_view kWhat = "loss";
//     static constexpr std::array<std::pair<Loss, std::string_view>, 3> kValues = {
//         {{Loss::kVelocity, "velocity"}, {Loss::kLatent, "latent"}, {Loss::kTrajectory, "trajectory"}}};
//   };
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "integrators/base/errors.hpp"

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

// Every name, in the list's order, joined by separator (for messages).
template <NamedEnum Enum>
std::string JoinedValueNames(std::string_view separator) {
  std::string joined;
  for (const auto& entry : EnumNames<Enum>::kValues) {
    if (!joined.empty()) joined.append(separator);
    joined.append(entry.second);
  }
  return joined;
}

// The value called name (case-sensitive), or empty: for callers that word
// the error themselves (naming a key or a file).
template <NamedEnum Enum>
std::optional<Enum> TryFromString(std::string_view name) {
  for (const auto& [value, listed] : EnumNames<Enum>::kValues) {
    if (listed == name) return value;
  }
  return std::nullopt;
}

// The value called name (case-sensitive); throws InputError
// "<what>: unknown value '<name>' (expected a, b, c)" otherwise.
template <NamedEnum Enum>
Enum FromString(std::string_view name) {
  if (const std::optional<Enum> value = TryFromString<Enum>(name)) return *value;
  std::string message(EnumNames<Enum>::kWhat);
  message.append(": unknown value '").append(name).append("' (expected ");
  message.append(JoinedValueNames<Enum>(", ")).append(")");
  throw InputError(message);
}

}  // namespace diffeoflow
