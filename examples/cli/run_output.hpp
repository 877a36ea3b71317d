#pragma once
// A tool's output directory as one unit (docs/method.md, "The output directory"): the files of
// one run appear together or not at all, and never mixed with another run's.
//
//   RunOutput out(dir, "clam-train", {"policy.ckpt", "report.json", "loss*.csv"});
//   out.begin();                 // after the inputs are validated: nothing exists before this
//   write(out.file("policy.ckpt")) ...
//   out.commit();                // DIR now holds exactly this run's files
//
// begin() takes an exclusive flock on PARENT/.NAME.lock (a second run on the same DIR fails at
// once, naming the lock; the kernel drops the lock of a killed run), removes what killed runs
// left (PARENT/.NAME.tmp.*), refuses an existing DIR that holds anything the tool does not write
// (so a user's files are never deleted), and creates the staging directory PARENT/.NAME.tmp.PID.
// commit() fsyncs the staged files and swaps the staging directory with DIR in one rename
// (renameat2 RENAME_EXCHANGE; two renames where the file system lacks it), then removes the
// previous run's files. Without commit() (an exception, a kill) DIR is untouched.
#include <fcntl.h>
#include <fnmatch.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

namespace clam::cli {

struct OutputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class RunOutput {
 public:
  // owned: names (fnmatch patterns) of the files the tool writes into the directory.
  RunOutput(const std::string& dir, std::string tool, std::vector<std::string> owned)
      : tool_(std::move(tool)), owned_(std::move(owned)) {
    namespace fs = std::filesystem;
    fs::path p = fs::path(dir).lexically_normal();
    if (!p.empty() && p.filename().empty()) p = p.parent_path();  // "runs/x/" -> "runs/x"
    const std::string name = p.filename().string();
    if (name.empty() || name == "." || name == "..")
      throw OutputError("--out '" + dir + "' must name a directory to create or replace, not '" + (name.empty() ? dir : name) + "'");
    dir_ = p;
    parent_ = p.has_parent_path() ? p.parent_path() : fs::path(".");
    name_ = name;
  }
  RunOutput(const RunOutput&) = delete;
  RunOutput& operator=(const RunOutput&) = delete;
  ~RunOutput() {
    if (!staging_.empty() && !committed_) remove_quietly(staging_);
    if (lock_fd_ >= 0) ::close(lock_fd_);
  }

  const std::filesystem::path& dir() const { return dir_; }
  std::string file(const std::string& name) const {
    if (staging_.empty()) throw std::logic_error("RunOutput::file before begin()");
    return (staging_ / name).string();
  }

  void begin() {
    namespace fs = std::filesystem;
    std::error_code ec;
    fs::create_directories(parent_, ec);
    if (ec) throw OutputError(tool_ + ": cannot create " + parent_.string() + ": " + ec.message());
    if (fs::is_symlink(dir_)) throw OutputError("--out " + dir_.string() + " is a symbolic link; give the directory it points to");
    if (fs::exists(dir_) && !fs::is_directory(dir_)) throw OutputError("--out " + dir_.string() + " exists and is not a directory");
    lock();
    for (const auto& e : fs::directory_iterator(parent_))  // leftovers of killed runs on this DIR
      if (e.path().filename().string().rfind("." + name_ + ".tmp.", 0) == 0) remove_quietly(e.path());
    if (fs::exists(dir_))
      for (const auto& e : fs::directory_iterator(dir_)) {
        const std::string f = e.path().filename().string();
        if (!e.is_regular_file() || !owned(f))
          throw OutputError("--out " + dir_.string() + " already holds '" + f + "', which " + tool_ +
                            " does not write; refusing to replace it (choose a new or empty directory)");
      }
    staging_ = parent_ / ("." + name_ + ".tmp." + std::to_string(::getpid()));
    fs::create_directory(staging_, ec);
    if (ec) throw OutputError(tool_ + ": cannot create " + staging_.string() + ": " + ec.message());
  }

  void commit() {
    namespace fs = std::filesystem;
    for (const auto& e : fs::directory_iterator(staging_)) sync_path(e.path(), O_RDONLY);
    sync_path(staging_, O_RDONLY | O_DIRECTORY);
    if (!fs::exists(dir_)) {
      if (std::rename(staging_.c_str(), dir_.c_str()) != 0) fail_errno("cannot rename " + staging_.string() + " to " + dir_.string());
    } else if (::renameat2(AT_FDCWD, staging_.c_str(), AT_FDCWD, dir_.c_str(), RENAME_EXCHANGE) != 0) {
      if (errno != EINVAL && errno != ENOSYS) fail_errno("cannot exchange " + staging_.string() + " with " + dir_.string());
      // No atomic exchange on this file system: move the old run aside first (a reader may find
      // DIR missing for a moment, never mixed), and put it back if the second rename fails.
      const fs::path old = parent_ / ("." + name_ + ".tmp." + std::to_string(::getpid()) + ".old");
      if (std::rename(dir_.c_str(), old.c_str()) != 0) fail_errno("cannot move " + dir_.string() + " aside");
      if (std::rename(staging_.c_str(), dir_.c_str()) != 0) {
        const int err = errno;
        std::rename(old.c_str(), dir_.c_str());
        errno = err;
        fail_errno("cannot rename " + staging_.string() + " to " + dir_.string());
      }
      remove_quietly(old);
    }
    committed_ = true;
    sync_path(parent_, O_RDONLY | O_DIRECTORY);
    remove_quietly(staging_);  // after an exchange it holds the previous run's files
  }

 private:
  bool owned(const std::string& f) const {
    for (const auto& pattern : owned_)
      if (::fnmatch(pattern.c_str(), f.c_str(), 0) == 0) return true;
    return false;
  }
  void lock() {
    const std::string path = (parent_ / ("." + name_ + ".lock")).string();
    lock_fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (lock_fd_ < 0) fail_errno("cannot open the lock file " + path);
    if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
      if (errno == EWOULDBLOCK)
        throw OutputError("another run is writing " + dir_.string() + " (it holds the lock " + path +
                          "); wait for it to finish or choose another --out");
      fail_errno("cannot lock " + path);
    }
  }
  static void sync_path(const std::filesystem::path& p, int flags) {
    const int fd = ::open(p.c_str(), flags | O_CLOEXEC);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
  }
  static void remove_quietly(const std::filesystem::path& p) {
    std::error_code ec;
    std::filesystem::remove_all(p, ec);
  }
  [[noreturn]] void fail_errno(const std::string& what) const { throw OutputError(tool_ + ": " + what + ": " + std::strerror(errno)); }

  std::string tool_;
  std::vector<std::string> owned_;
  std::filesystem::path dir_, parent_, staging_;
  std::string name_;
  int lock_fd_ = -1;
  bool committed_ = false;
};

}  // namespace clam::cli
