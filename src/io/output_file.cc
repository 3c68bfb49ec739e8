#include "atc/io/output_file.h"

#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

namespace atc::io {
namespace {

std::string Folder(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

// The temporary files a signal handler must delete: a fixed table (no allocation, no locks in
// the handler). A slot is claimed by compare-exchange, filled, then published by `ready`; the
// handler reads only slots that are ready.
constexpr int kSlots = 16;
struct Slot {
  std::atomic<bool> claimed{false};
  std::atomic<bool> ready{false};
  char path[PATH_MAX] = {};
};
Slot g_slots[kSlots];

int Register(const std::string& tmp) {
  if (tmp.size() >= PATH_MAX) return -1;  // no file can have that name anyway
  for (int i = 0; i < kSlots; ++i) {
    bool expected = false;
    if (!g_slots[i].claimed.compare_exchange_strong(expected, true)) continue;
    std::memcpy(g_slots[i].path, tmp.c_str(), tmp.size() + 1);
    g_slots[i].ready.store(true);
    return i;
  }
  return -1;  // more than kSlots outputs in flight: only the destructor cleans this one
}

void Unregister(int slot) {
  if (slot < 0) return;
  g_slots[slot].ready.store(false);
  g_slots[slot].claimed.store(false);
}

extern "C" void RemovePendingAndDie(int sig) {
  for (Slot& s : g_slots)
    if (s.ready.load()) ::unlink(s.path);  // async-signal-safe
  struct sigaction sa {};
  sa.sa_handler = SIG_DFL;
  sigemptyset(&sa.sa_mask);
  sigaction(sig, &sa, nullptr);
  ::raise(sig);
}

}  // namespace

void CheckOutputPath(const std::string& path, bool force, const std::string& option) {
  if (path.empty()) throw FileError(option + ": a file name is required");
  const std::string folder = Folder(path);
  struct stat st {};
  if (stat(folder.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw FileError(option + " '" + path + "': folder '" + folder + "' does not exist");
  if (lstat(path.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) throw FileError(option + " '" + path + "' is a folder");
    if (!S_ISREG(st.st_mode)) throw FileError(option + " '" + path + "' exists and is not a regular file; not replaced");
    if (!force) throw FileError(option + " '" + path + "' exists already; pass --force to replace it");
  }
  // access(W_OK) says yes to root everywhere; creating a file is the only real test.
  const std::string probe = path + ".probe-" + std::to_string(getpid());
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw FileError(option + " '" + path + "': cannot create files in '" + folder + "' (" + std::strerror(errno) + ")");
  ::close(fd);
  ::unlink(probe.c_str());
}

std::string TemporaryName(const std::string& path) {
  const std::string base = path + ".tmp-" + std::to_string(getpid());
  std::string name = base;
  struct stat st {};
  for (int k = 1; lstat(name.c_str(), &st) == 0; ++k) name = base + "-" + std::to_string(k);
  return name;
}

void RefuseInputAsOutput(const std::string& output, const std::vector<std::string>& inputs, const std::string& option) {
  struct stat out {};
  if (stat(output.c_str(), &out) != 0) return;  // nothing there yet: it is none of the inputs
  for (const std::string& in : inputs) {
    struct stat st {};
    if (stat(in.c_str(), &st) == 0 && st.st_dev == out.st_dev && st.st_ino == out.st_ino)
      throw FileError(option + " '" + output + "' is the input '" + in +
                      "' (the same file); it is never replaced, not even with --force");
  }
}

void Publish(const std::string& tmp, const std::string& path, bool force) {
  const int rc = force ? ::rename(tmp.c_str(), path.c_str())
                       : ::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE);
  if (rc != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw WriteError("'" + path + "': cannot create it (" + std::strerror(err) + ")");
  }
}

PendingOutput::PendingOutput(std::string path, bool force, std::string tmp)
    : path_(std::move(path)), tmp_(std::move(tmp)), force_(force) {
  if (tmp_.empty()) {
    tmp_ = TemporaryName(path_);
  } else {
    struct stat st {};
    if (lstat(tmp_.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::unlink(tmp_.c_str());
  }
  // Listed for the signal handler now, not at Created(): a signal between the file's creation
  // (inside H5Fcreate or open) and Created() would otherwise leave it behind. Nothing was at this
  // name when it was chosen, and it carries this process's PID.
  slot_ = Register(tmp_);
}

PendingOutput::~PendingOutput() {
  Unregister(slot_);
  if (created_ && !committed_) ::unlink(tmp_.c_str());
}

void PendingOutput::Created() { created_ = true; }

int PendingOutput::CreateExclusive() {
  const int fd = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw FileError("cannot create '" + tmp_ + "' (" + std::strerror(errno) + ")");
  Created();
  return fd;
}

void PendingOutput::Commit() {
  Unregister(slot_);
  slot_ = -1;
  committed_ = true;  // Publish deletes the temporary file itself when the rename fails
  Publish(tmp_, path_, force_);
}

void RemovePendingOutputsOnSignals() {
  struct sigaction sa {};
  sa.sa_handler = RemovePendingAndDie;
  sigemptyset(&sa.sa_mask);
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
    struct sigaction old {};
    sigaction(sig, nullptr, &old);
    if (old.sa_handler == SIG_IGN) continue;  // ignored by whoever started atc (nohup): stays so
    sigaction(sig, &sa, nullptr);
  }
}

}  // namespace atc::io
