#pragma once
// Atomic file output: contents go to "<path>.tmp-<pid>" in the same folder,
// are flushed to disk (fsync), and the temporary is renamed over <path>.
// rename(2) within one file system is atomic, so readers see either the old
// file or the complete new one, never a partial file. On any failure the
// temporary is removed and InputError names the path and the system error;
// <path> is then untouched (absent if it did not exist).
//
// Only regular files are written: when <path> exists and is not a regular
// file (a device such as /dev/null, a FIFO, a directory), nothing is
// written and InputError says so, since the rename would replace it.
//
// OutputTransaction groups the outputs of one command: while one is open
// on a thread, WriteFileAtomically on that thread writes and flushes the
// temporary but defers the rename to Commit(), so that a command that fails
// half-way leaves none of its files behind.
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace diffeoflow {

void WriteFileAtomically(const std::string& path, std::string_view contents);

// The temporary name used for `path` by this process.
std::string AtomicTemporaryPath(const std::string& path);

// Throws InputError unless `path` is absent or a regular file.
void RequireWritableOutputPath(const std::string& path);

// Throws InputError when `output` names the same existing file as `input`
// (`what` names the input in the message, e.g. "the model file").
void RequireDistinctFiles(const std::string& output, const std::string& input, const std::string& what);

class OutputTransaction {
 public:
  OutputTransaction();
  ~OutputTransaction();  // removes the temporaries when not committed
  OutputTransaction(const OutputTransaction&) = delete;
  OutputTransaction& operator=(const OutputTransaction&) = delete;

  // Renames every staged temporary into place, in the order written.
  void Commit();

 private:
  friend void WriteFileAtomically(const std::string& path, std::string_view contents);
  OutputTransaction* previous_;
  std::vector<std::pair<std::string, std::string>> staged_;  // (temporary, path)
};

}  // namespace diffeoflow
