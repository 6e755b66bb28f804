#pragma once
// The message of the InputError a call throws, for tests of error text.
#include <functional>
#include <string>

#include "integrators/base/errors.hpp"

namespace diffeoflow::testing {

// The InputError message of f, or "" when it does not throw.
inline std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& error) {
    return error.what();
  }
  return "";
}

}  // namespace diffeoflow::testing
