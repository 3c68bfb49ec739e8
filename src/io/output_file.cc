#include "atc/io/output_file.h"

#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>

#include "atc/experiment/config.h"

namespace atc::io {
namespace {

std::string Folder(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

/// The last component of a path, and everything before it (with its slash, or "").
std::pair<std::string, std::string> SplitName(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return {"", path};
  return {path.substr(0, slash + 1), path.substr(slash + 1)};
}

/// The first `n` bytes of a name, not cutting a UTF-8 sequence in two.
std::string Prefix(const std::string& name, size_t n) {
  if (name.size() <= n) return name;
  while (n > 0 && (static_cast<unsigned char>(name[n]) & 0xC0) == 0x80) --n;
  return name.substr(0, n);
}

/// 64-bit FNV-1a, as hex.
std::string Fnv(const std::string& s) {
  unsigned long long h = 1469598103934665603ULL;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", h);
  return buf;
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
  const std::string folder = Folder(path), shown = ShowPath(path);
  struct stat st {};
  if (stat(folder.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw FileError(option + " '" + shown + "': folder '" + ShowPath(folder) + "' does not exist");
  if (SplitName(path).second.size() > NAME_MAX)
    throw FileError(option + " '" + shown + "': the file name is " + std::to_string(SplitName(path).second.size()) +
                    " bytes long, at most " + std::to_string(NAME_MAX));
  if (lstat(path.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) throw FileError(option + " '" + shown + "' is a folder");
    if (!S_ISREG(st.st_mode)) throw FileError(option + " '" + shown + "' exists and is not a regular file; not replaced");
    if (!force) throw FileError(option + " '" + shown + "' exists already; pass --force to replace it");
  }
  // access(W_OK) says yes to root everywhere; creating a file is the only real test. The probe's
  // name is random, not the PID: in a container every atc has the same PID, and a probe left by
  // a killed one must not block the next (an entry at the name is skipped, never deleted).
  for (int attempt = 0;; ++attempt) {
    const std::string probe = SiblingName(path, ".probe-" + RandomNonce());
    const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0 && errno == EEXIST && attempt < 8) continue;
    if (fd < 0)
      throw FileError(option + " '" + ShowPath(path) + "': cannot create files in '" + ShowPath(folder) + "' (" +
                      std::strerror(errno) + ")");
    ::close(fd);
    ::unlink(probe.c_str());
    return;
  }
}

std::string RandomNonce() {
  unsigned long long v = 0;
  if (getrandom(&v, sizeof v, GRND_NONBLOCK) != static_cast<ssize_t>(sizeof v)) {
    // No entropy yet (early boot) or no getrandom: the clock, the address space and a counter.
    static std::atomic<unsigned long long> counter{0};
    const unsigned long long t =
        static_cast<unsigned long long>(std::chrono::steady_clock::now().time_since_epoch().count());
    v = t * 0x9E3779B97F4A7C15ULL ^ reinterpret_cast<uintptr_t>(&v) ^ (counter.fetch_add(1) << 48) ^
        static_cast<unsigned long long>(getpid());
  }
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", v);
  return buf;
}

std::string SiblingName(const std::string& path, const std::string& suffix) {
  const auto [folder, name] = SplitName(path);
  if (name.size() + suffix.size() <= NAME_MAX) return path + suffix;
  return folder + Prefix(name, NAME_MAX > suffix.size() ? NAME_MAX - suffix.size() : 0) + suffix;
}

std::string DerivedName(const std::string& path, const std::string& suffix) {
  const auto [folder, name] = SplitName(path);
  if (name.size() + suffix.size() <= NAME_MAX) return path + suffix;
  // Shortened, and told apart from other names of the same beginning by a hash of the whole.
  const std::string tag = "~" + Fnv(name);
  return folder + Prefix(name, NAME_MAX - suffix.size() - tag.size()) + tag + suffix;
}

std::string TemporaryName(const std::string& path) {
  struct stat st {};
  for (;;) {
    const std::string name = SiblingName(path, ".tmp-" + RandomNonce());
    if (lstat(name.c_str(), &st) != 0) return name;
  }
}

std::string ShowPath(const std::string& path) {
  // Long paths keep their beginning and their end (the file name), so that the reason after
  // them in a message stays on its line.
  constexpr size_t kHead = 96, kTail = 320;
  if (path.size() <= kHead + kTail + 32) return path;
  size_t head = kHead, tail = path.size() - kTail;
  while (head > 0 && (static_cast<unsigned char>(path[head]) & 0xC0) == 0x80) --head;
  while (tail < path.size() && (static_cast<unsigned char>(path[tail]) & 0xC0) == 0x80) ++tail;
  return path.substr(0, head) + "[... " + std::to_string(tail - head) + " bytes ...]" + path.substr(tail);
}

void RefuseInputAsOutput(const std::string& output, const std::vector<std::string>& inputs, const std::string& option) {
  struct stat out {};
  if (stat(output.c_str(), &out) != 0) return;  // nothing there yet: it is none of the inputs
  for (const std::string& in : inputs) {
    struct stat st {};
    if (stat(in.c_str(), &st) == 0 && st.st_dev == out.st_dev && st.st_ino == out.st_ino)
      throw FileError(option + " '" + ShowPath(output) + "' is the input '" + ShowPath(in) +
                      "' (the same file); it is never replaced, not even with --force");
  }
}

void Publish(const std::string& tmp, const std::string& path, bool force) {
  const int rc = force ? ::rename(tmp.c_str(), path.c_str())
                       : ::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE);
  if (rc != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw WriteError("'" + ShowPath(path) + "': cannot create it (" + std::strerror(err) + ")");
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
  // name when it was chosen, and it carries a random nonce (not the PID, which a container
  // gives every process alike).
  slot_ = Register(tmp_);
}

PendingOutput::~PendingOutput() {
  Unregister(slot_);
  if (created_ && !committed_) ::unlink(tmp_.c_str());
}

void PendingOutput::Created() { created_ = true; }

int PendingOutput::CreateExclusive() {
  const int fd = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw WriteError("cannot create '" + ShowPath(tmp_) + "' (" + std::strerror(errno) + ")");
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

void WriteTextFile(const std::string& path, const std::string& text, bool force) {
  PendingOutput out(path, force);
  const int fd = out.CreateExclusive();
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t w = ::write(fd, text.data() + done, text.size() - done);
    if (w <= 0) {
      ::close(fd);
      throw WriteError("writing '" + path + "' failed");
    }
    done += static_cast<size_t>(w);
  }
  if (::close(fd) != 0) throw WriteError("writing '" + path + "' failed");
  out.Commit();
}

}  // namespace atc::io
