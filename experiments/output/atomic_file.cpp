#include "experiments/output/atomic_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "integrators/base/errors.hpp"

namespace diffeoflow {
namespace {

thread_local OutputTransaction* current_transaction = nullptr;

void RenameIntoPlace(const std::string& tmp, const std::string& path) {
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int error = errno;
    ::unlink(tmp.c_str());
    throw InputError(path + ": cannot rename " + tmp + " into place (" + std::strerror(error) + ")");
  }
}

}  // namespace

std::string AtomicTemporaryPath(const std::string& path) {
  return path + ".tmp-" + std::to_string(static_cast<long>(::getpid()));
}

void RequireWritableOutputPath(const std::string& path) {
  if (path.empty()) throw InputError("output file name is empty");
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) return;  // absent (or unreachable: open reports it)
  if (S_ISDIR(info.st_mode)) throw InputError(path + ": is a directory, not an output file");
  if (!S_ISREG(info.st_mode)) {
    throw InputError(path + ": not a regular file; refusing to replace it with an output file");
  }
}

void RequireDistinctFiles(const std::string& output, const std::string& input, const std::string& what) {
  struct stat out {}, in {};
  if (::stat(output.c_str(), &out) != 0 || ::stat(input.c_str(), &in) != 0) return;
  if (out.st_dev == in.st_dev && out.st_ino == in.st_ino) {
    throw InputError(output + ": is " + what + " (" + input + "); refusing to overwrite it");
  }
}

void WriteFileAtomically(const std::string& path, std::string_view contents) {
  RequireWritableOutputPath(path);
  const std::string tmp = AtomicTemporaryPath(path);
  // A leftover temporary of this pid (a crashed run) may be anything,
  // including a link elsewhere: remove the name, then create it afresh.
  ::unlink(tmp.c_str());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0644);
  if (fd < 0) {
    throw InputError(path + ": cannot create output file (" + std::strerror(errno) + ")");
  }
  auto fail = [&](const char* step) {
    const int error = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw InputError(path + ": cannot " + step + " output file (" + std::strerror(error) + ")");
  };
  size_t written = 0;
  while (written < contents.size()) {
    const ssize_t n = ::write(fd, contents.data() + written, contents.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("write");
    }
    written += static_cast<size_t>(n);
  }
  // Without fsync a crash after rename could leave an empty file under the
  // final name on some file systems.
  if (::fsync(fd) != 0) fail("flush");
  if (::close(fd) != 0) {
    const int error = errno;
    ::unlink(tmp.c_str());
    throw InputError(path + ": cannot close output file (" + std::strerror(error) + ")");
  }
  if (current_transaction != nullptr) {
    current_transaction->staged_.push_back({tmp, path});
    return;
  }
  RenameIntoPlace(tmp, path);
}

OutputTransaction::OutputTransaction() : previous_(current_transaction) { current_transaction = this; }

OutputTransaction::~OutputTransaction() {
  current_transaction = previous_;
  for (const auto& [tmp, path] : staged_) ::unlink(tmp.c_str());
}

void OutputTransaction::Commit() {
  current_transaction = previous_;
  auto staged = std::move(staged_);
  staged_.clear();
  for (size_t i = 0; i < staged.size(); ++i) {
    try {
      RenameIntoPlace(staged[i].first, staged[i].second);
    } catch (...) {
      for (size_t j = i + 1; j < staged.size(); ++j) ::unlink(staged[j].first.c_str());
      throw;
    }
  }
}

}  // namespace diffeoflow
