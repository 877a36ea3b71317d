#pragma once
// A scratch directory for one test case, unique per process and instance, removed at the end.
#include <unistd.h>

#include <filesystem>
#include <string>

namespace clam::test {

struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& tag = "clam_test") {
    static int counter = 0;
    path = std::filesystem::temp_directory_path() / (tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

}  // namespace clam::test
