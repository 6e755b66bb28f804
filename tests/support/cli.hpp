#pragma once
// Runs the built `diffeoflow` program (DIFFEOFLOW_CLI) with arguments and
// collects its exit status, standard output and standard error.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace diffeoflow::testing {

struct CliResult {
  int status;
  std::string out, err;
};

inline std::string ReadAll(const std::string& path) {
  std::ifstream file(path);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

// `args` go through the shell (quote paths); `environment` is prepended as
// `env NAME=VALUE ...` when given.
inline CliResult RunCli(const std::string& args, const std::string& environment = "") {
  // ctest runs the tests of a file as concurrent processes: one capture
  // file pair per test.
  const ::testing::TestInfo* test = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string stem = ::testing::TempDir() + "cli_" + test->test_suite_name() + "_" + test->name();
  const std::string out_path = stem + ".out", err_path = stem + ".err";
  const std::string command = (environment.empty() ? "" : "env " + environment + " ") +
                              std::string(DIFFEOFLOW_CLI) + " " + args + " >" + out_path + " 2>" + err_path;
  const int status = std::system(command.c_str());
  CliResult result{WIFEXITED(status) ? WEXITSTATUS(status) : -1, ReadAll(out_path), ReadAll(err_path)};
  std::filesystem::remove(out_path);
  std::filesystem::remove(err_path);
  return result;
}

}  // namespace diffeoflow::testing
