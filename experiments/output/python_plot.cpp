#include "experiments/output/python_plot.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>

#include "integrators/base/errors.hpp"

extern char** environ;

namespace diffeoflow {
namespace {

std::string Interpreter() {
  const char* chosen = std::getenv("DIFFEOFLOW_PYTHON");
  return chosen != nullptr && *chosen != '\0' ? chosen : DIFFEOFLOW_PYTHON_EXECUTABLE;
}


std::vector<std::string> ChildEnvironment() {
  std::string python_path = DIFFEOFLOW_PYTHON_BUILD_DIR;
  std::vector<std::string> environment;
  for (char** entry = environ; *entry != nullptr; ++entry) {
    const std::string text = *entry;
    if (text.rfind("PYTHONPATH=", 0) == 0) {
      if (text.size() > 11) python_path += ":" + text.substr(11);
    } else {
      environment.push_back(text);
    }
  }
  environment.push_back("PYTHONPATH=" + python_path);
  return environment;
}

struct ChildResult {
  int status = 0;      // exit status; -1 when killed by a signal
  std::string errors;  // its stderr
};

ChildResult Run(const std::vector<std::string>& args) {
  const std::string python = Interpreter();
  std::vector<std::string> argv_text = {python, "-m", "diffeoflow.plot"};
  argv_text.insert(argv_text.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& arg : argv_text) argv.push_back(arg.data());
  argv.push_back(nullptr);
  std::vector<std::string> environment_text = ChildEnvironment();
  std::vector<char*> environment;
  for (std::string& entry : environment_text) environment.push_back(entry.data());
  environment.push_back(nullptr);

  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC) != 0) throw InputError(std::string("cannot create a pipe: ") + std::strerror(errno));
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDERR_FILENO);
  std::cout.flush();
  pid_t pid = 0;
  // posix_spawnp: DIFFEOFLOW_PYTHON may name a program in PATH.
  const int spawn_error = ::posix_spawnp(&pid, python.c_str(), &actions, nullptr, argv.data(), environment.data());
  posix_spawn_file_actions_destroy(&actions);
  ::close(pipe_fds[1]);
  if (spawn_error != 0) {
    ::close(pipe_fds[0]);
    throw InputError("figures are drawn by Python, and " + python + " cannot be run (" +
                     std::strerror(spawn_error) +
                     "): install python3 and python3-matplotlib, or set DIFFEOFLOW_PYTHON to an interpreter "
                     "that has matplotlib");
  }
  ChildResult result;
  char buffer[4096];
  for (;;) {
    const ssize_t n = ::read(pipe_fds[0], buffer, sizeof(buffer));
    if (n > 0) {
      result.errors.append(buffer, static_cast<size_t>(n));
    } else if (n == 0 || errno != EINTR) {
      break;
    }
  }
  ::close(pipe_fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  result.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

// Forwards all but the last line of a failing child's stderr and returns
// that line, without the "diffeoflow: error: " the module prefixes.
std::string LastLine(const std::string& errors) {
  std::string text = errors;
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
  const size_t start = text.find_last_of('\n');
  std::string last = start == std::string::npos ? text : text.substr(start + 1);
  if (start != std::string::npos) std::cerr << text.substr(0, start + 1);
  const std::string prefix = "diffeoflow: error: ";
  if (last.rfind(prefix, 0) == 0) last = last.substr(prefix.size());
  return last;
}

}  // namespace

std::string FigureFormatFromPath(const std::string& path) {
  std::string extension = std::filesystem::path(path).extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (extension == ".svg" || extension == ".png") return extension.substr(1);
  throw InputError(path + ": unknown figure format (expected a .svg or .png file name)");
}

void RequirePlotting(const std::string& flag) {
  const ChildResult result = Run({"check"});
  if (result.status == 0) return;
  const bool own_message = result.errors.find("diffeoflow: error: ") != std::string::npos;
  const std::string why = LastLine(result.errors);
  if (own_message) throw InputError(flag + ": " + why);
  // The module could not start: the package (or its _core extension) is
  // not where this interpreter looks.
  throw InputError(flag + ": figures need the diffeoflow Python package for " + Interpreter() + " (" +
                   (why.empty() ? "it failed to start" : why) +
                   "); build the diffeoflow_python target, install it with cmake --install, or set "
                   "DIFFEOFLOW_PYTHON");
}

void RunPlotModule(const std::vector<std::string>& args) {
  const ChildResult result = Run(args);
  if (result.status == 0) {
    std::cerr << result.errors;
    return;
  }
  const std::string why = LastLine(result.errors);
  throw InputError(why.empty() ? Interpreter() + " -m diffeoflow.plot failed (status " +
                                     std::to_string(result.status) + ")"
                               : why);
}

}  // namespace diffeoflow
