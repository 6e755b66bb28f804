#include "experiments/commands/data_command.hpp"

#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "experiments/output/atomic_file.hpp"
#include "experiments/commands/commands.hpp"
#include "problems/data/shape_catalog.hpp"

namespace diffeoflow {

namespace {

void AppendReal(std::string& out, double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.17g", value);
  out += buffer;
}

std::string Lengths(const ShapeInfo& info) {
  // Most shapes have equal lengths: say so compactly.
  bool equal = true;
  for (int n : info.demo_lengths) equal = equal && n == info.demo_lengths.front();
  if (equal && !info.demo_lengths.empty()) {
    return std::to_string(info.num_demos) + " x " + std::to_string(info.demo_lengths.front());
  }
  std::string out;
  for (int n : info.demo_lengths) {
    if (!out.empty()) out += ' ';
    out += std::to_string(n);
  }
  return out;
}

}  // namespace

std::string FormatDemonstrationsCsv(const DemonstrationSet& set) {
  const int d = set.Dim();
  std::string out = "demo,index,t";
  for (int c = 1; c <= d; ++c) out += ",x" + std::to_string(c);
  for (int c = 1; c <= d; ++c) out += ",xdot" + std::to_string(c);
  out += "\n";
  for (size_t i = 0; i < set.demos.size(); ++i) {
    const Demonstration& demo = set.demos[i];
    for (Eigen::Index j = 0; j < demo.x.cols(); ++j) {
      out += std::to_string(i) + "," + std::to_string(j) + ",";
      AppendReal(out, demo.t(j));
      for (int c = 0; c < d; ++c) {
        out += ",";
        AppendReal(out, demo.x(c, j));
      }
      for (int c = 0; c < d; ++c) {
        out += ",";
        AppendReal(out, demo.x_dot(c, j));
      }
      out += "\n";
    }
  }
  return out;
}

std::string FormatShapeTable(const std::vector<ShapeInfo>& shapes) {
  std::string out;
  char line[512];
  std::snprintf(line, sizeof(line), "%-18s %5s %6s  %-13s %s\n", "shape", "demos", "points", "multi_pattern",
                "lengths (after preprocessing)");
  out += line;
  for (const auto& info : shapes) {
    std::snprintf(line, sizeof(line), "%-18s %5d %6d  %-13s %s\n", info.name.c_str(), info.num_demos,
                  info.num_points, info.multi_pattern ? "yes" : "no", Lengths(info).c_str());
    out += line;
  }
  return out;
}

void AddDataCommand(CLI::App& app) {
  struct Options {
    std::optional<std::string> data_dir;
    std::optional<std::string> shape;
    std::optional<std::string> csv;
  };
  auto options = std::make_shared<Options>();
  CLI::App* data = app.add_subcommand(
      "data", "List the shapes (LASA and synthetic) with demo counts and lengths after preprocessing, "
              "or write one shape's preprocessed demonstrations as CSV");
  data->add_option("--data", options->data_dir,
                   "Folder holding the LASA .mat files (default: $DIFFEOFLOW_DATA, else data/lasa)");
  CLI::Option* shape = data->add_option("--shape", options->shape,
                                        "Shape to load (a LASA file name without .mat, or 'synthetic')");
  data->add_option("--csv", options->csv,
                   "Write the shape's preprocessed demos to this file: demo,index,t,x1,x2,xdot1,xdot2 "
                   "(normalised units, %.17g)")
      ->needs(shape);
  data->callback([options] {
    if (options->shape.has_value()) {
      const DemonstrationSet set = LoadShape(*options->shape, options->data_dir);
      if (options->csv.has_value()) {
        RequireDistinctFiles(*options->csv, set.source, "the data file");
        WriteFileAtomically(*options->csv, FormatDemonstrationsCsv(set));
        std::cout << "wrote " << set.NumPoints() << " points of " << set.shape << " (" << set.demos.size()
                  << " demos) to " << *options->csv << "\n";
      } else {
        std::cout << FormatShapeTable({DescribeShape(set)});
      }
      return;
    }
    std::cout << FormatShapeTable(ListShapes(options->data_dir));
  });
}

}  // namespace diffeoflow
