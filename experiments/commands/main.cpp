// diffeoflow: learn globally stable dynamical systems from demonstrations.
#include <glog/logging.h>

#include <exception>
#include <filesystem>
#include <iostream>
#include <new>
#include <string>

#include "diffeoflow_version.hpp"
#include "experiments/commands/commands.hpp"
#include "integrators/base/errors.hpp"

namespace {

// Error messages can quote file contents; the report stays one line.
std::string OneLine(std::string text) {
  for (char& c : text) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  return text;
}

}  // namespace

int main(int argc, char** argv) {
  // Ceres logs through glog; without this it warns on every first message,
  // and solver outcomes reach the user through SolverSummary anyway.
  google::InitGoogleLogging(argv[0]);
  FLAGS_minloglevel = google::GLOG_ERROR + 1;
  CLI::App app{
      "diffeoflow: learns a globally stable dynamical system xdot = f(x) from "
      "demonstrations, through a learned diffeomorphism."};
  app.set_version_flag("--version",
                       std::string(DIFFEOFLOW_VERSION) + " (" + DIFFEOFLOW_GIT_VERSION + ")");
  app.require_subcommand(1);
  diffeoflow::AddDataCommand(app);
  diffeoflow::AddFitCommand(app);
  diffeoflow::AddEvalCommand(app);
  diffeoflow::AddCertifyCommand(app);
  diffeoflow::AddSweepCommand(app);
  diffeoflow::AddMergeCommand(app);
  diffeoflow::AddFiguresCommand(app);
  // The single place where errors become one line and an exit status:
  // 1 for bad input (flags, files, configs) and numerical outcomes the user
  // must act on, kInternalError for a failure of diffeoflow itself.
  constexpr int kInternalError = 70;  // EX_SOFTWARE of sysexits.h
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& request) {
    return app.exit(request);
  } catch (const CLI::CallForAllHelp& request) {
    return app.exit(request);
  } catch (const CLI::CallForVersion& request) {
    return app.exit(request);
  } catch (const CLI::Success&) {  // a flag that did its work (fit --list-keys)
    return 0;
  } catch (const CLI::ParseError& error) {
    std::cerr << "diffeoflow: error: " << OneLine(error.what()) << " (see --help)\n";
    return 1;
  } catch (const diffeoflow::InputError& error) {
    std::cerr << "diffeoflow: error: " << OneLine(error.what()) << "\n";
    return 1;
  } catch (const diffeoflow::NumericalError& error) {
    std::cerr << "diffeoflow: error: " << OneLine(error.what()) << "\n";
    return 1;
  } catch (const std::filesystem::filesystem_error& error) {
    // A folder that cannot be made or listed: the path is in the message.
    std::cerr << "diffeoflow: error: " << OneLine(error.what()) << "\n";
    return 1;
  } catch (const std::bad_alloc&) {
    std::cerr << "diffeoflow: error: out of memory (a size in the input or the configuration is "
                 "too large for this machine)\n";
    return 1;
  } catch (const std::exception& error) {
    std::cerr << "diffeoflow: internal error: " << OneLine(error.what()) << "\n";
    return kInternalError;
  }
  return 0;
}
