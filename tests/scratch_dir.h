#pragma once
// A scratch folder for tests that write files: created under /tmp, removed with everything in
// it afterwards. One implementation for the io, cli and reliability tests.

#include <ftw.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace atc::testing {

/// The whole contents of a file ("" if it cannot be read).
inline std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// rm -rf, without a shell.
inline void RemoveTree(const std::string& path) {
  nftw(
      path.c_str(),
      [](const char* p, const struct stat*, int flag, struct FTW*) {
        if (flag == FTW_DP || flag == FTW_D || flag == FTW_DNR)
          ::rmdir(p);
        else
          ::unlink(p);
        return 0;
      },
      16, FTW_DEPTH | FTW_PHYS);
}

/// A fresh folder /tmp/atc_TAG_XXXXXX, removed with everything in it by the destructor.
class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    std::string tmpl = "/tmp/atc_" + tag + "_XXXXXX";
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    if (mkdtemp(buf.data()) != nullptr) path_ = buf.data();
  }
  ~TempDir() {
    if (!path_.empty()) RemoveTree(path_);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  bool ok() const { return !path_.empty(); }
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

/// A GoogleTest fixture with a fresh scratch folder per test: dir_, and Path(name) in it.
class ScratchDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    scratch_ = std::make_unique<TempDir>("test");
    ASSERT_TRUE(scratch_->ok()) << "mkdtemp failed";
    dir_ = scratch_->path();
  }
  void TearDown() override { scratch_.reset(); }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }

  std::string dir_;

 private:
  std::unique_ptr<TempDir> scratch_;
};

}  // namespace atc::testing
