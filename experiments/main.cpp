// diffeoflow: learn globally stable dynamical systems from demonstrations.
#include <glog/logging.h>

#include <exception>
#include <iostream>

#include "diffeoflow_version.hpp"
#include "experiments/commands.hpp"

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
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    return app.exit(error);
  } catch (const std::exception& error) {
    // The single place where errors become one line and a non-zero exit.
    std::cerr << "diffeoflow: error: " << error.what() << "\n";
    return 1;
  }
  return 0;
}
