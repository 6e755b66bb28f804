#pragma once
// The error types of diffeoflow (docs/design.md §7.3, three tiers):
//  - programmer errors assert;
//  - bad input or configuration throws InputError, whose message names the
//    file or key and the problem;
//  - numerical failures (CVODES failure, singular Jacobian, divergence) are
//    NumericalError where they cannot be reported in a summary.
// The command-line program catches them once, prints one line, exits 1.
#include <stdexcept>
#include <string>

namespace diffeoflow {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class NumericalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace diffeoflow
