#pragma once
// Shared by the sweep and study-figure tests (tests/experiments/
// sweep_test.cpp, figures_command_test.cpp): a study small enough to run in a
// test, reading a result file back, and running the CLI.
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <utility>

namespace diffeoflow::testing {

// 1 shape x 2 feature counts x 2 seeds = 4 closed-form ridge points on the
// embedded synthetic shape (well under a second each).
constexpr const char* kSmallRidgeStudy = R"(
name = "small"
shapes = ["synthetic"]
seeds = [1, 2]
solver = "ridge"
loss = "latent"
integrator = "euler"
steps = 1
threads = 1
certify_resolution = 11
[grid]
features = [20, 40]
)";

inline std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
}

// Runs a shell command; returns its exit status and stdout + stderr.
inline std::pair<int, std::string> Shell(const std::string& command) {
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  std::string output;
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof(buffer), pipe)) output.append(buffer, n);
  const int status = ::pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, output};
}

}  // namespace diffeoflow::testing
