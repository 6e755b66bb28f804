// diffeoflow sweep / merge: run a study (experiments/sweeps/sweep.hpp) and join
// the result folders of its shards.
#include <unistd.h>

#include <filesystem>
#include <iostream>
#include <memory>

#include "experiments/commands/commands.hpp"
#include "experiments/sweeps/sweep.hpp"
#include "integrators/base/errors.hpp"
#include "problems/data/checked_input.hpp"

namespace diffeoflow {
namespace {

struct TableFlags {
  std::vector<std::string> verdicts;
  std::string sort_by;
  bool descending = false;
  std::string compare_path;

  TableOptions Options() const { return {verdicts, sort_by, descending}; }
};

void AddTableFlags(CLI::App* command, TableFlags* flags) {
  command
      ->add_option("--verdict", flags->verdicts,
                   "keep only rows with these certificate verdicts, comma separated: certified, "
                   "checked, violated, none (no certificate)")
      ->delimiter(',')
      ->allow_extra_args(false);  // a list is one argument: leave the positionals alone
  command->add_option("--sort-by", flags->sort_by,
                      "sort rows by this table column (e.g. rmse; numbers numerically, empty last) "
                      "[default: study, then point index]");
  command->add_flag("--descending", flags->descending, "sort --sort-by from the largest down");
  command
      ->add_option("--compare", flags->compare_path,
                   "then compare the written table with this table.csv (every column but times "
                   "and provenance); exit 1 on any difference")
      ->check(CLI::ExistingFile);
}

void CompareWith(const Table& table, const std::string& path) {
  const Table reference = ParseCsv(ReadInputFile(path, kMaxJsonFileBytes, "table"), path);
  // The written table went through CSV once too: compare like with like.
  const Table written = ParseCsv(FormatCsv(table), "the new table");
  const std::vector<std::string> differences = CompareTables(written, reference);
  if (differences.empty()) {
    std::cout << "reproduced " << path << ": " << reference.rows.size()
              << " rows identical (times and provenance aside)\n";
    return;
  }
  const size_t shown = std::min<size_t>(differences.size(), 20);
  for (size_t i = 0; i < shown; ++i) std::cerr << "  " << differences[i] << "\n";
  if (shown < differences.size()) std::cerr << "  ... and " << differences.size() - shown << " more\n";
  throw NumericalError("the table differs from " + path + " in " +
                       std::to_string(differences.size()) + " place(s)");
}

struct SweepCommandState {
  std::string config_path;
  std::string out_dir;
  int jobs = 1;
  std::string shard = "0/1";
  bool retry_failed = false;
  bool dry_run = false;
  TableFlags table;
};

void RunSweepCommand(const SweepCommandState& state) {
  const std::string text = ReadInputFile(state.config_path, kMaxTextFileBytes, "study file");
  const Study study = ParseStudy(text, state.config_path);
  const ShardSpec shard = ShardSpec::Parse(state.shard);
  ValidateTableOptions(state.table.Options());
  if (state.dry_run) {
    const auto points = study.Expand();
    int in_shard = 0;
    for (const auto& point : points) {
      if (!shard.Contains(point.index)) continue;
      ++in_shard;
      const auto values = point.config.ToMap();
      std::cout << point.index << " " << point.key.substr(0, 12) << " shape=" << values.at("shape");
      for (const auto& [key, axis] : study.grid) std::cout << " " << key << "=" << values.at(key);
      std::cout << " seed=" << values.at("seed") << "\n";
    }
    std::cout << "study " << study.name << ": " << points.size() << " points, " << in_shard
              << " in shard " << shard.index << "/" << shard.count << "\n";
    return;
  }
  if (state.out_dir.empty()) throw InputError("sweep: --out DIR is required (unless --dry-run)");
  SweepOptions options;
  options.out_dir = state.out_dir;
  options.jobs = state.jobs;
  options.shard = shard;
  options.retry_failed = state.retry_failed;
  options.progress = ::isatty(STDERR_FILENO) == 1;
  options.table = state.table.Options();
  const SweepReport report = RunSweep(study, text, options, &std::cerr);
  std::cout << "sweep " << study.name << ": " << report.total << " points, " << report.in_shard
            << " in shard " << shard.index << "/" << shard.count << ": " << report.skipped
            << " already done, " << report.ran << " run (" << report.failed << " failed) in "
            << report.seconds << " s\n"
            << "table: " << (std::filesystem::path(state.out_dir) / "table.csv").string() << ", "
            << (std::filesystem::path(state.out_dir) / "table.md").string() << " ("
            << report.table.rows.size() << " rows)\n";
  if (!state.table.compare_path.empty()) CompareWith(report.table, state.table.compare_path);
}

struct MergeCommandState {
  std::vector<std::string> dirs;
  std::string out_dir;
  TableFlags table;
};

void RunMergeCommand(const MergeCommandState& state) {
  const std::string out = state.out_dir.empty() ? state.dirs.front() : state.out_dir;
  const MergeReport report = MergeSweeps(state.dirs, out, state.table.Options(), &std::cerr);
  std::cout << "merged " << state.dirs.size() << " folder(s): " << report.points << " points ("
            << report.duplicates << " duplicates, " << report.copied << " copied into " << out
            << "/points)\n"
            << "table: " << (std::filesystem::path(out) / "table.csv").string() << ", "
            << (std::filesystem::path(out) / "table.md").string() << " ("
            << report.table.rows.size() << " rows)\n";
  if (!state.table.compare_path.empty()) CompareWith(report.table, state.table.compare_path);
}

}  // namespace

void AddSweepCommand(CLI::App& app) {
  auto state = std::make_shared<SweepCommandState>();
  CLI::App* command = app.add_subcommand(
      "sweep",
      "Run a study: every point of CONFIG's grid (shapes x [grid] x seeds) is fitted, evaluated "
      "and written to DIR/points/<key>.json; points already there are skipped, so a killed sweep "
      "resumes where it stopped. Then writes DIR/table.csv and DIR/table.md. Progress is shown "
      "when stderr is a terminal. Each point's fit uses its own `threads`: jobs x threads should "
      "not exceed the cores.");
  command->add_option("config", state->config_path, "study file (TOML, see experiments/configs/)")
      ->required()
      ->check(CLI::ExistingFile);
  command->add_option("--out", state->out_dir, "result folder (created if absent)");
  command->add_option("--jobs", state->jobs, "points run at the same time")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  command
      ->add_option("--shard", state->shard,
                   "I/N: run only the points with index % N == I (0 <= I < N), e.g. one task "
                   "of a Slurm job array")
      ->capture_default_str();
  command->add_flag("--retry-failed", state->retry_failed,
                    "rerun points whose stored result failed (kept and skipped otherwise)");
  command->add_flag("--dry-run", state->dry_run,
                    "list the points (index, key, shape, grid values, seed) and run nothing");
  AddTableFlags(command, &state->table);
  command->callback([state] { RunSweepCommand(*state); });
}

void AddMergeCommand(CLI::App& app) {
  auto state = std::make_shared<MergeCommandState>();
  CLI::App* command = app.add_subcommand(
      "merge",
      "Join sweep folders (e.g. the shards of a job array): their result files are copied into "
      "--out (default: the first folder) and one table.csv/table.md is written there.");
  command->add_option("dirs", state->dirs, "sweep result folders")->required()->expected(-1);
  command->add_option("--out", state->out_dir, "merged folder [default: the first folder]");
  AddTableFlags(command, &state->table);
  command->callback([state] { RunMergeCommand(*state); });
}

}  // namespace diffeoflow
