#pragma once
// What is recorded next to every number: the code version, the machine, the
// time, and the identity of the data file (its SHA-256).
#include <nlohmann/json.hpp>
#include <string>

#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

// The git description of the source tree when the binary was built (e.g.
// "3f2a9c1b7d0e-dirty"; "unknown" outside a git checkout).
std::string CodeVersion();

// SHA-256 of a file's bytes as 64 hex digits (FIPS 180-4); InputError when
// it cannot be read.
std::string Sha256OfFile(const std::string& path);
std::string Sha256(const std::string& bytes);

// {"host", "cpus", "cpu_model"}.
nlohmann::json MachineDescription();

// UTC, ISO 8601 ("2026-12-13T10:02:40Z").
std::string UtcTimestamp();

// The identity of a demonstration set's data: set.data_sha256 when given,
// else its source file's SHA-256, or "embedded" for the built-in synthetic
// data.
std::string DataSha256(const DemonstrationSet& set);

// Adds what every written result records about its run: "code_version",
// "machine" and "created".
void RecordRun(nlohmann::json* out);

}  // namespace diffeoflow
