// `atc sweep ... --check-output`: whether --output, and its parts folder, belong to the sweep the
// other options describe, by the rule `atc sweep --resume` applies (src/io/sweep_store.cc), for
// the scripts that drive atc (scripts/slurm/): they must not take another sweep's shard or
// merged file for this one's (docs/slurm.md).
#include "identity_command.h"

#include <dirent.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "cli_support.h"

namespace atc::cli {
namespace {

/// What makes two files parts of one sweep: configuration hash, seed, runs and shard (the
/// number of runs is not part of the hash: shards of one sweep share the hash).
bool SameSweep(const io::FileMeta& a, const io::FileMeta& b) {
  return a.config_hash == b.config_hash && a.sweep_seed == b.sweep_seed && a.sweep_runs == b.sweep_runs &&
         a.shard == b.shard;
}

std::string Identity(const io::FileMeta& m) {
  return m.kind + " of configuration " + (m.config_hash.empty() ? "(none)" : m.config_hash) + ", seed " +
         std::to_string(m.sweep_seed) + ", " + std::to_string(m.sweep_runs) + " runs" +
         (m.shard.empty() ? "" : ", shard " + m.shard);
}

int Refuse(const std::string& what) {
  std::cerr << "atc: error: " << OneLine(what) << "\n";
  return kExitBadInput;
}

std::vector<std::string> Batches(const std::string& dir) {
  std::vector<std::string> out;
  if (DIR* d = ::opendir(dir.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      const std::string n = e->d_name;
      if (n.rfind("batch-", 0) == 0 && n.size() > 9 && n.compare(n.size() - 3, 3, ".h5") == 0) out.push_back(n);
    }
    ::closedir(d);
  }
  return out;
}

}  // namespace

int CheckSweepOutput(const std::string& output, const io::FileMeta& meta, const std::vector<long>& expected) {
  const std::string shown = experiment::ShowValue(output, 4096), parts = io::PartsFolder(output);
  const std::string how = "; delete it, or start over with --force";
  struct stat st {};
  if (::lstat(output.c_str(), &st) == 0) {
    if (!S_ISREG(st.st_mode)) return Refuse("'" + shown + "' exists and is not a regular file");
    try {
      const io::RunFileReader r(output, false);
      if (!SameSweep(r.meta(), meta) || r.meta().kind != meta.kind)
        return Refuse("'" + shown + "' belongs to another sweep (" + Identity(r.meta()) + "), not to this one (" +
                      Identity(meta) + ")" + how);
      // Finished files hold their runs in run order, each once (io::MergeSweepFiles).
      size_t next = 0;
      bool in_order = true;
      io::ScanRuns(output, [&](const io::RunRow& row, const std::vector<double>&) {
        in_order = in_order && next < expected.size() && row.run == expected[next];
        ++next;
      });
      if (!in_order || next != expected.size())
        return Refuse("'" + shown + "' is a file of this sweep (" + Identity(meta) + ") but does not hold its " +
                      std::to_string(expected.size()) + " runs in order (it holds " + std::to_string(next) + ")" + how);
    } catch (const io::FileError& e) {
      return Refuse("'" + shown + "' is not a finished file of this sweep: " + e.what() + how);
    }
    std::cout << "finished\n";
    return kExitOk;
  }
  if (::stat(parts.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) {
    const std::vector<std::string> batches = Batches(parts);
    for (const std::string& n : batches) {
      try {
        const io::RunFileReader r(parts + "/" + n, false);
        if (!SameSweep(r.meta(), meta))
          return Refuse("'" + experiment::ShowValue(parts + "/" + n, 4096) + "' belongs to another sweep (" +
                        Identity(r.meta()) + "), not to this one (" + Identity(meta) + ")" + how);
      } catch (const io::FileError& e) {
        return Refuse("'" + experiment::ShowValue(parts + "/" + n, 4096) + "': " + e.what() + how);
      }
    }
    std::cout << (batches.empty() ? "absent" : "partial") << "\n";
    return kExitOk;
  }
  std::cout << "absent\n";
  return kExitOk;
}

}  // namespace atc::cli
