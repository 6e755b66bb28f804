#pragma once
// Figures are drawn by the Python package (python/diffeoflow/plot.py, with
// matplotlib); the C++ program computes and writes data only. These run
// `<python> -m diffeoflow.plot ARGS...` as a child process (argv, no shell).
//
// The interpreter is $DIFFEOFLOW_PYTHON when set, else the one the package
// was built for (the CMake cache variable DIFFEOFLOW_PYTHON): matplotlib
// and numpy belong to one interpreter (Debian's python3-matplotlib to
// /usr/bin/python3), and the first python3 in PATH is often another one
// (pyenv, a virtualenv) that lacks them. The package is found installed, or
// in this build tree, whose python/ folder is put before $PYTHONPATH.
#include <string>
#include <vector>

namespace diffeoflow {

// "svg" or "png" from the file name's extension (case-insensitive);
// InputError naming the file otherwise.
std::string FigureFormatFromPath(const std::string& path);

// InputError with one line saying what to install when the interpreter,
// matplotlib or the diffeoflow package is missing; `flag` names the option
// that needs them (e.g. "--plot").
void RequirePlotting(const std::string& flag);

// Runs the module with `args`. Its stdout and stderr pass through, except
// that the last line on stderr of a failing run becomes the InputError.
void RunPlotModule(const std::vector<std::string>& args);

}  // namespace diffeoflow
