#pragma once
// Runs the built `diffeoflow` program (DIFFEOFLOW_CLI) and collects its exit
// status, standard output and standard error.
#include <unistd.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace diffeoflow::testing {

struct CliResult {
  int exit_code;
  std::string out;
  std::string err;
};

// A file's bytes ("" when it cannot be read).
inline std::string ReadAll(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

// A path for the shell: single-quoted (paths with a quote are not supported).
inline std::string Quote(const std::string& s) { return "'" + s + "'"; }

// `args` go through the shell as they are (quote paths); `prefix` comes
// before the program, e.g. "env NAME=VALUE" or "cd DIR && env -u NAME".
inline CliResult RunCli(const std::string& args, const std::string& prefix = "") {
  // ctest runs tests as concurrent processes, and a test may run the
  // program more than once: the capture files are per process and call.
  static int counter = 0;
  const std::string base = (std::filesystem::temp_directory_path() /
                            ("diffeoflow_cli_" + std::to_string(::getpid()) + "_" + std::to_string(counter++)))
                               .string();
  const std::string command = (prefix.empty() ? "" : prefix + " ") + Quote(DIFFEOFLOW_CLI) + " " + args + " >" +
                              Quote(base + ".out") + " 2>" + Quote(base + ".err");
  const int status = std::system(command.c_str());
  CliResult result{WIFEXITED(status) ? WEXITSTATUS(status) : -1, ReadAll(base + ".out"), ReadAll(base + ".err")};
  std::filesystem::remove(base + ".out");
  std::filesystem::remove(base + ".err");
  return result;
}

}  // namespace diffeoflow::testing
