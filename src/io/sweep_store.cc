#include "atc/io/sweep_store.h"

#include "atc/experiment/registry.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <map>

namespace atc::io {
namespace {

std::vector<std::string> ListDir(const std::string& dir) {
  std::vector<std::string> out;
  DIR* d = opendir(dir.c_str());
  if (!d) return out;
  while (dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n != "." && n != "..") out.push_back(n);
  }
  closedir(d);
  std::sort(out.begin(), out.end());
  return out;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool IsBatch(const std::string& name) { return name.rfind("batch-", 0) == 0 && EndsWith(name, ".h5"); }

/// Whether a file's metadata says it belongs to the sweep `meta` describes: everything that
/// defines a sweep (configuration, seed, number of runs, shard). The number of runs is not part
/// of the configuration hash (shards of one sweep share it), so it is compared here.
bool SameSweep(const FileMeta& a, const FileMeta& b) {
  return a.config_hash == b.config_hash && a.sweep_seed == b.sweep_seed && a.sweep_runs == b.sweep_runs &&
         a.shard == b.shard;
}

std::string Identity(const FileMeta& m) {
  return "configuration " + m.config_hash + ", seed " + std::to_string(m.sweep_seed) + ", " +
         std::to_string(m.sweep_runs) + " runs" + (m.shard.empty() ? "" : ", shard " + m.shard);
}

/// A regular file (not a symbolic link, folder, FIFO...) at `path`.
bool IsRegularFile(const std::string& path) {
  struct stat st {};
  return lstat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

/// The files of a parts folder that atc itself creates, by name: the lock, batches and their
/// temporary names, the merged file's temporary name. Anything else is the user's.
bool IsOurName(const std::string& n) {
  return n == "lock" || n == "merged.h5.tmp" || IsBatch(n) || (n.rfind("batch-", 0) == 0 && EndsWith(n, ".h5.tmp"));
}

/// Deletes from the parts folder `dir` the files atc created: by name (IsOurName), regular
/// files only, and a complete batch only if its content is a batch of the sweep `meta` (or of
/// any sweep, if meta is null). Leaves everything else, and the folder if it is not empty then.
void RemoveOurFiles(const std::string& dir, const FileMeta* meta) {
  for (const std::string& n : ListDir(dir)) {
    const std::string p = dir + "/" + n;
    if (!IsOurName(n) || !IsRegularFile(p)) continue;
    if (IsBatch(n)) {
      try {
        const RunFileReader r(p, false);
        if (r.meta().kind != "batch" || (meta && !SameSweep(r.meta(), *meta))) continue;
      } catch (const FileError&) {
        continue;  // not an atc batch: not ours to delete
      }
    }
    ::unlink(p.c_str());
  }
  ::rmdir(dir.c_str());
}

/// The parts folder must be a real folder: atc never writes or deletes through a symbolic link.
void RefuseLinkedFolder(const std::string& dir) {
  struct stat st {};
  if (lstat(dir.c_str(), &st) != 0) return;
  if (S_ISLNK(st.st_mode))
    throw FileError("'" + dir + "' is a symbolic link; atc keeps a sweep's parts only in a folder it created itself");
  if (!S_ISDIR(st.st_mode)) throw FileError("'" + dir + "' exists and is not a folder");
}

}  // namespace

std::vector<long> ShardRuns(long runs, int shard, int shards) {
  std::vector<long> v;
  for (long r = shard; r < runs; r += shards) v.push_back(r);
  return v;
}

void MergeSweepFiles(const std::vector<std::string>& inputs, const std::string& output, const std::string& kind,
                     const std::vector<long>& expected, const std::string& command_line, bool force,
                     const std::string& shard, const std::string& tmp_name) {
  if (inputs.empty()) throw FileError("merge: no input files");
  CheckOutputPath(output, force);
  RefuseInputAsOutput(output, inputs, "the output");
  // Pass 1: which input holds which run; every input is opened once and closed again, so
  // memory and open files do not grow with the number of inputs.
  FileMeta first;
  std::vector<double> time;
  std::map<long, std::pair<size_t, size_t>> where;  // run -> (input, slot)
  for (size_t i = 0; i < inputs.size(); ++i) {
    const RunFileReader r(inputs[i]);
    const FileMeta& m = r.meta();
    if (i == 0) {
      first = m;
      time = r.time();
    }
    if (m.config_hash.empty() || m.config_hash != first.config_hash || m.sweep_seed != first.sweep_seed)
      throw FileError("'" + inputs[i] + "' belongs to another sweep than '" + inputs[0] + "' (config hash " +
                      m.config_hash + " vs " + first.config_hash + ", seed " + std::to_string(m.sweep_seed) +
                      " vs " + std::to_string(first.sweep_seed) + ")");
    if (m.save_trajectories != first.save_trajectories || r.time() != time)
      throw FileError("'" + inputs[i] + "' was saved differently (save = full/summary or output grid)");
    const auto& rows = r.runs();
    for (size_t k = 0; k < rows.size(); ++k) {
      const auto [it, fresh] = where.emplace(rows[k].run, std::make_pair(i, k));
      if (!fresh)
        throw FileError("run " + std::to_string(rows[k].run) + " is in both '" + inputs[it->second.first] + "' and '" +
                        inputs[i] + "'");
    }
  }
  const std::set<long> want(expected.begin(), expected.end());
  for (const auto& [run, loc] : where)
    if (!want.count(run))
      throw FileError("run " + std::to_string(run) + " in '" + inputs[loc.first] +
                      "' is not one of the runs this file should hold");
  std::vector<long> missing;
  for (long r : expected)
    if (!where.count(r)) missing.push_back(r);
  if (!missing.empty())
    throw FileError(std::to_string(missing.size()) + " of " + std::to_string(expected.size()) +
                    " runs are missing (the first is run " + std::to_string(missing.front()) + ")");

  experiment::Config base;
  try {
    experiment::ApplyIni(base, first.config, inputs[0] + ":/config");
    experiment::Validate(base);
  } catch (const experiment::ConfigError& e) {
    throw FileError("'" + inputs[0] + "': the stored configuration is not valid: " + e.what());
  }
  if (first.draw_names != experiment::DrawNames(base))
    throw FileError("'" + inputs[0] + "': /sweep/draw_names do not match the stored [sweep] section");
  FileMeta meta = first;
  meta.kind = kind;
  meta.command_line = command_line;
  meta.shard = shard;
  // Pass 2, in run order, keeping the few most recently used inputs open. Runs in order come
  // from the batches that the workers were filling at the same time, so a few suffice; each
  // open file costs HDF5 about 2 MB (its cache structure and metadata), which with 16 open
  // made the merge's memory grow with the sweep's length (31 -> 64 MB, 600 -> 4800 runs).
  constexpr size_t kOpen = 6;
  std::vector<std::pair<size_t, std::unique_ptr<RunFileReader>>> open;  // most recent last
  auto reader = [&](size_t i) -> const RunFileReader& {
    for (size_t j = 0; j < open.size(); ++j)
      if (open[j].first == i) {
        std::rotate(open.begin() + j, open.begin() + j + 1, open.end());
        return *open.back().second;
      }
    if (open.size() == kOpen) open.erase(open.begin());
    open.emplace_back(i, std::make_unique<RunFileReader>(inputs[i]));
    return *open.back().second;
  };
  // Beside the output: a fresh name (a stale entry there is not atc's to delete). In a parts
  // folder (tmp_name): atc's own name, left by a killed merge, replaced if it is a regular file.
  PendingOutput out(output, force, tmp_name);
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(base);
  if (meta.controller != model->type() || meta.figure_names != model->figures())
    throw FileError("'" + inputs[0] + "': its controller (" + meta.controller + ") and figures are not those of its /config (" +
                    model->type() + ")");
  RunFileWriter w(out.tmp(), meta, *model, time, expected.size(), base.output.compress);
  out.Created();
  experiment::SampleLog log;
  for (long r : expected) {
    const auto [i, k] = where.at(r);
    const RunFileReader& in = reader(i);
    if (meta.save_trajectories) {
      CheckFileMatchesModel(in, *model);
      in.ReadSamples(k, &log);
    }
    w.Append(in.runs()[k], in.figures(k), log, in.draws(k));
  }
  w.Close();
  out.Commit();
}

struct SweepStore::Impl {
  std::string output, dir;
  FileMeta meta;
  experiment::Config base;
  std::vector<double> time;
  std::unique_ptr<closed_loop::Model> model;  // the loop's declarations, for the batch files
  Options options;
  int lock_fd = -1;
  long seq = 0;
  std::unique_ptr<PendingOutput> batch_out;  // declared first: the writer closes before it deletes
  std::unique_ptr<RunFileWriter> batch;
  std::chrono::steady_clock::time_point opened;

  void Open() {
    ++seq;
    const std::string name = dir + "/batch-" + options.writer_id + "-" + std::to_string(getpid()) + "-" + std::to_string(seq) + ".h5";
    batch_out = std::make_unique<PendingOutput>(name, false, name + ".tmp");
    FileMeta m = meta;
    m.kind = "batch";
    batch = std::make_unique<RunFileWriter>(batch_out->tmp(), m, *model, time, 0, false);
    batch_out->Created();
    opened = std::chrono::steady_clock::now();
  }
};

SweepStore::SweepStore(const std::string& output, const FileMeta& meta, const experiment::Config& base,
                       const std::vector<double>& time, const Options& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.output = output;
  d.dir = output + ".parts";
  d.meta = meta;
  d.base = base;
  d.time = time;
  d.model = experiment::MakeModel(base);
  d.options = options;
  RefuseLinkedFolder(d.dir);
  if (options.create) {
    CheckOutputPath(output, options.force);
    struct stat st {};
    const bool existed = stat(d.dir.c_str(), &st) == 0;
    if (!existed && ::mkdir(d.dir.c_str(), 0777) != 0 && errno != EEXIST)
      throw FileError("cannot create '" + d.dir + "' (" + std::strerror(errno) + ")");
    if (options.take_lock) {
      d.lock_fd = ::open((d.dir + "/lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0666);
      if (d.lock_fd < 0 || ::flock(d.lock_fd, LOCK_EX | LOCK_NB) != 0)
        throw FileError("another sweep is writing '" + output + "' (" + d.dir + "/lock is held)");
    }
    if (existed) {
      bool has_batches = false;
      for (const std::string& n : ListDir(d.dir)) has_batches |= IsBatch(n);
      if (has_batches && !options.resume && !options.force)
        throw FileError("an interrupted sweep left '" + d.dir +
                        "': pass --resume to finish it, or --force to start over");
      for (const std::string& n : ListDir(d.dir)) {
        // Temporary files are batches that never closed; with --force every batch goes. Only
        // atc's own files (RemoveOurFiles' rules) are deleted.
        const std::string p = d.dir + "/" + n;
        if (!IsOurName(n) || n == "lock" || !IsRegularFile(p)) continue;
        if (EndsWith(n, ".tmp")) {
          ::unlink(p.c_str());
        } else if (options.force && !options.resume) {
          try {
            if (RunFileReader(p, false).meta().kind == "batch") ::unlink(p.c_str());
          } catch (const FileError&) {
          }
        }
      }
    }
  } else {
    struct stat st {};
    if (stat(d.dir.c_str(), &st) != 0) throw FileError("'" + d.dir + "' does not exist");
  }
}

SweepStore::~SweepStore() {
  Impl& d = *impl_;
  d.batch.reset();  // an exception is on its way: keep what is complete, drop the open batch
  d.batch_out.reset();
  if (d.lock_fd >= 0) ::close(d.lock_fd);
}

const std::string& SweepStore::parts_dir() const { return impl_->dir; }

std::set<long> SweepStore::CompletedRuns() const {
  const Impl& d = *impl_;
  std::set<long> done;
  for (const std::string& n : ListDir(d.dir)) {
    if (!IsBatch(n)) continue;
    const RunFileReader r(d.dir + "/" + n);
    if (!SameSweep(r.meta(), d.meta))
      throw FileError("'" + d.dir + "/" + n + "' belongs to another sweep (" + Identity(r.meta()) + ", not " +
                      Identity(d.meta) + "); pass --force to start over");
    for (const RunRow& row : r.runs()) done.insert(row.run);
  }
  return done;
}

void SweepStore::Add(const experiment::SweepRecord& rec) {
  Impl& d = *impl_;
  if (!d.batch) d.Open();
  d.batch->Append(MakeRunRow(rec.run, d.meta.sweep_seed, rec.result.summary, rec.verdict), rec.result.summary.figures,
                  rec.result.log, rec.draws.values);
  const double age = std::chrono::duration<double>(std::chrono::steady_clock::now() - d.opened).count();
  if (age >= d.options.checkpoint_seconds) Commit();
}

void SweepStore::Commit() {
  Impl& d = *impl_;
  if (!d.batch) return;
  d.batch->Close();
  d.batch.reset();
  d.batch_out->Commit();
  d.batch_out.reset();
}

void SweepStore::Finish(const std::string& kind, const std::vector<long>& expected, const std::string& command_line) {
  Impl& d = *impl_;
  Commit();
  std::vector<std::string> inputs;
  for (const std::string& n : ListDir(d.dir))
    if (IsBatch(n)) inputs.push_back(d.dir + "/" + n);
  // The merged file is written inside the parts folder, so a kill during the merge leaves
  // nothing beside the output; the parts go only once the output is published.
  MergeSweepFiles(inputs, d.output, kind, expected, command_line, d.options.force, d.meta.shard,
                  d.dir + "/merged.h5.tmp");
  RemoveOurFiles(d.dir, &d.meta);
}

bool SweepStore::AlreadyFinished(const std::string& output, const FileMeta& meta) {
  const std::string dir = output + ".parts";
  struct stat st {};
  if (stat(output.c_str(), &st) != 0 || lstat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) return false;
  try {
    const RunFileReader r(output, false);
    if (!SameSweep(r.meta(), meta) || r.meta().kind != meta.kind) return false;
    // The parts must be this very sweep's (a sweep of other runs or seed started with --force
    // after this one finished and was interrupted: its batches are not this file's).
    for (const std::string& n : ListDir(dir))
      if (IsBatch(n) && !SameSweep(RunFileReader(dir + "/" + n, false).meta(), meta)) return false;
  } catch (const FileError&) {
    return false;
  }
  const int fd = ::open((dir + "/lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0666);
  if (fd < 0 || ::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    if (fd >= 0) ::close(fd);
    return false;  // a sweep is still at work there
  }
  RemoveOurFiles(dir, &meta);
  ::close(fd);
  return true;
}

}  // namespace atc::io
