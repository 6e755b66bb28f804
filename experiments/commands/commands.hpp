#pragma once
// Registration points of the command-line subcommands. Each Add*Command
// attaches one subcommand to the app; its callback runs the command and
// throws InputError/NumericalError on failure (caught once, in main).
#include <CLI/CLI.hpp>

namespace diffeoflow {

void AddDataCommand(CLI::App& app);
void AddFitCommand(CLI::App& app);
void AddEvalCommand(CLI::App& app);
void AddCertifyCommand(CLI::App& app);
void AddSweepCommand(CLI::App& app);
void AddMergeCommand(CLI::App& app);
void AddFiguresCommand(CLI::App& app);

}  // namespace diffeoflow
