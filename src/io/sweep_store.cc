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
#include <limits>
#include <map>

#include "atc/experiment/memory.h"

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

/// The sequence number of a batch's name (batch-...-SEQ.h5, as this and earlier releases name
/// them), or 0.
long BatchSequence(const std::string& name) {
  if (!IsBatch(name)) return 0;
  const std::string stem = name.substr(0, name.size() - 3);
  const size_t dash = stem.find_last_of('-');
  if (dash == std::string::npos || dash + 1 == stem.size() || stem.size() - dash > 12) return 0;
  long v = 0;
  for (size_t i = dash + 1; i < stem.size(); ++i) {
    if (stem[i] < '0' || stem[i] > '9') return 0;
    v = v * 10 + (stem[i] - '0');
  }
  return v;
}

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
    throw FileError("'" + ShowPath(dir) + "' is a symbolic link; atc keeps a sweep's parts only in a folder it created itself");
  if (!S_ISDIR(st.st_mode)) throw FileError("'" + ShowPath(dir) + "' exists and is not a folder");
}

}  // namespace

std::vector<long> ShardRuns(long runs, int shard, int shards) {
  std::vector<long> v;
  for (long r = shard; r < runs; r += shards) v.push_back(r);
  return v;
}

namespace {

/// Where a run is: input file and row (slot) in it.
struct Location {
  int64_t run;
  uint32_t input;
  uint32_t slot;
};

/// What pass 1 of a merge learns: the sweep (of the first input) and where each run is.
struct MergeIndex {
  FileMeta meta;
  experiment::Config base;
  std::vector<double> time;
  std::vector<Location> where;  // by run
};

/// Runs of the merge's window (the samples copied at once): at most 64 MiB, at most 1/16 of the
/// memory budget, at least one run.
size_t WindowRuns(size_t bytes_per_run, size_t runs) {
  const double budget = experiment::MemoryBudget();
  const double window = std::min(64.0 * 1024 * 1024, budget / 16);
  const size_t w = bytes_per_run > 0 ? static_cast<size_t>(window / static_cast<double>(bytes_per_run)) : runs;
  return std::max<size_t>(1, std::min(w, std::max<size_t>(runs, 1)));
}

/// Pass 1: which input holds which run. Every input is opened once and closed again, so memory
/// and open files do not grow with the number of inputs. Each reader has checked its file
/// against its own /config (hash, seed, runs, grid, run indices); here the inputs are checked
/// against each other, and together they must hold each run of `expected` exactly once.
MergeIndex IndexInputs(const std::vector<std::string>& inputs, const std::vector<long>& expected) {
  MergeIndex x;
  for (size_t i = 0; i < inputs.size(); ++i) {
    const RunFileReader r(inputs[i]);
    const FileMeta& m = r.meta();
    if (i == 0) {
      x.meta = m;
      x.base = r.config();
      x.time = r.time();
    }
    const FileMeta& first = x.meta;
    if (m.config_hash.empty() || m.config_hash != first.config_hash || m.sweep_seed != first.sweep_seed ||
        m.sweep_runs != first.sweep_runs)
      throw FileError("'" + ShowPath(inputs[i]) + "' belongs to another sweep than '" + ShowPath(inputs[0]) +
                      "' (config hash " + experiment::ShowValue(m.config_hash, 20) + " vs " +
                      experiment::ShowValue(first.config_hash, 20) + ", seed " + std::to_string(m.sweep_seed) + " vs " +
                      std::to_string(first.sweep_seed) + ", " + std::to_string(m.sweep_runs) + " vs " +
                      std::to_string(first.sweep_runs) + " runs)");
    if (m.save_trajectories != first.save_trajectories || r.time() != x.time)
      throw FileError("'" + ShowPath(inputs[i]) + "' was saved differently (save = full/summary or output grid)");
    const auto& rows = r.runs();
    for (size_t k = 0; k < rows.size(); ++k)
      x.where.push_back({rows[k].run, static_cast<uint32_t>(i), static_cast<uint32_t>(k)});
  }
  std::vector<Location>& where = x.where;
  std::sort(where.begin(), where.end(), [](const Location& a, const Location& b) { return a.run < b.run; });
  for (size_t k = 1; k < where.size(); ++k)
    if (where[k].run == where[k - 1].run)
      throw FileError("run " + std::to_string(where[k].run) + " is in both '" + ShowPath(inputs[where[k - 1].input]) +
                      "' and '" + ShowPath(inputs[where[k].input]) + "'");
  std::vector<long> want(expected);
  std::sort(want.begin(), want.end());
  size_t j = 0;
  for (const Location& l : where) {
    while (j < want.size() && want[j] < l.run) ++j;
    if (j == want.size() || want[j] != l.run)
      throw FileError("run " + std::to_string(l.run) + " in '" + ShowPath(inputs[l.input]) +
                      "' is not one of the runs this file should hold");
  }
  if (where.size() != want.size()) {
    size_t missing = 0, k = 0;
    long first_missing = -1;
    for (long r : want) {
      while (k < where.size() && where[k].run < r) ++k;
      if ((k == where.size() || where[k].run != r) && missing++ == 0) first_missing = r;
    }
    throw FileError(std::to_string(missing) + " of " + std::to_string(want.size()) +
                    " runs are missing (the first is run " + std::to_string(first_missing) + ")");
  }
  return x;
}

/// Pass 2, in run order, a window of runs at a time: for each input that holds runs of the
/// window, each trajectory dataset is read in one hyperslab (whole chunks; no read per sample,
/// which with libhdf5's element-wise transfer into strided columns cost ~14,000 reads of 8-16
/// bytes per run), and the window is written in one hyperslab per dataset, then its rows. The few
/// most recently used inputs stay open: runs in order come from the batches the workers were
/// filling at the same time. Each open file costs libhdf5 about 2 MB (its caches and metadata).
void CopyInRunOrder(const std::vector<std::string>& inputs, const MergeIndex& x, const closed_loop::Model& model,
                    RunFileWriter* w) {
  constexpr size_t kOpen = 6;
  const FileMeta& meta = x.meta;
  std::vector<std::pair<size_t, std::unique_ptr<RunFileReader>>> open;  // most recent last
  auto reader = [&](size_t i) -> const RunFileReader& {
    for (size_t j = 0; j < open.size(); ++j)
      if (open[j].first == i) {
        std::rotate(open.begin() + j, open.begin() + j + 1, open.end());
        return *open.back().second;
      }
    if (open.size() == kOpen) open.erase(open.begin());
    open.emplace_back(i, std::make_unique<RunFileReader>(inputs[i]));
    if (meta.save_trajectories) CheckFileMatchesModel(*open.back().second, model);
    return *open.back().second;
  };
  const std::vector<Location>& where = x.where;
  const size_t N = x.time.size(), F = meta.figure_names.size(), D = meta.draw_names.size();
  std::vector<size_t> sizes;  // values per sample of each trajectory dataset
  if (meta.save_trajectories) {
    for (const closed_loop::Slice& b : model.blocks()) sizes.push_back(static_cast<size_t>(b.size));
    for (const closed_loop::Slice& c : model.channels()) sizes.push_back(static_cast<size_t>(c.size));
  }
  size_t per_run = 0;
  for (size_t k : sizes) per_run += N * k * sizeof(double);
  const size_t W = WindowRuns(per_run, where.size());
  std::vector<std::vector<double>> window(sizes.size());
  std::vector<double> part, figures, draws;
  std::vector<RunRow> rows;
  std::vector<std::pair<uint32_t, size_t>> order;  // (input, position in the window), by input then slot
  std::vector<size_t> slots;
  for (size_t a = 0; a < where.size(); a += W) {
    const size_t n = std::min(W, where.size() - a);
    rows.assign(n, RunRow{});
    figures.assign(n * F, 0.0);
    draws.assign(n * D, 0.0);
    for (size_t j = 0; j < sizes.size(); ++j) window[j].resize(n * N * sizes[j]);
    order.clear();
    for (size_t p = 0; p < n; ++p) order.emplace_back(where[a + p].input, p);
    std::sort(order.begin(), order.end(), [&](const auto& u, const auto& v) {
      return u.first != v.first ? u.first < v.first : where[a + u.second].slot < where[a + v.second].slot;
    });
    for (size_t g = 0; g < order.size();) {
      size_t h = g;
      while (h < order.size() && order[h].first == order[g].first) ++h;  // [g, h): one input's runs
      const RunFileReader& in = reader(order[g].first);
      slots.clear();
      for (size_t q = g; q < h; ++q) {
        const size_t p = order[q].second, slot = where[a + p].slot;
        slots.push_back(slot);
        rows[p] = in.runs()[slot];
        const std::vector<double> fg = in.figures(slot), dr = in.draws(slot);
        std::copy(fg.begin(), fg.end(), figures.begin() + p * F);
        std::copy(dr.begin(), dr.end(), draws.begin() + p * D);
      }
      for (size_t j = 0; j < sizes.size(); ++j) {
        const size_t row = N * sizes[j];
        part.resize(slots.size() * row);
        in.ReadStoredRows(j, slots, part.data());
        for (size_t q = g; q < h; ++q)
          std::copy(part.begin() + (q - g) * row, part.begin() + (q - g + 1) * row,
                    window[j].begin() + order[q].second * row);
      }
      g = h;
    }
    for (size_t j = 0; j < sizes.size(); ++j) w->WriteStoredRows(j, n, window[j].data());
    w->AppendRows(rows, figures, draws);
  }
}

}  // namespace

void MergeSweepFiles(const std::vector<std::string>& inputs, const std::string& output, const std::string& kind,
                     const std::vector<long>& expected, const std::string& command_line, bool force,
                     const std::string& shard, const std::string& tmp_name) {
  if (inputs.empty()) throw FileError("merge: no input files");
  if (inputs.size() > std::numeric_limits<uint32_t>::max()) throw FileError("merge: too many input files");
  CheckOutputPath(output, force);
  RefuseInputAsOutput(output, inputs, "the output");
  const MergeIndex x = IndexInputs(inputs, expected);
  FileMeta meta = x.meta;
  meta.kind = kind;
  meta.command_line = command_line;
  meta.shard = shard;
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(x.base);
  if (meta.controller != model->type() || meta.figure_names != model->figures())
    throw FileError("'" + ShowPath(inputs[0]) + "': its controller (" + experiment::ShowValue(meta.controller) +
                    ") and figures are not those of its /config (" + model->type() + ")");
  // Beside the output: a fresh name (a stale entry there is not atc's to delete). In a parts
  // folder (tmp_name): atc's own name, left by a killed merge, replaced if it is a regular file.
  PendingOutput out(output, force, tmp_name);
  RunFileWriter w(out.tmp(), meta, *model, x.time, expected.size(), x.base.output.compress);
  out.Created();
  CopyInRunOrder(inputs, x, *model, &w);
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
  std::string nonce = RandomNonce();
  std::unique_ptr<PendingOutput> batch_out;  // declared first: the writer closes before it deletes
  std::unique_ptr<RunFileWriter> batch;
  std::chrono::steady_clock::time_point opened;

  /// A batch's name: batch-WRITER-NONCE-SEQ.h5. Not the PID: in a PID namespace every atc has
  /// the same one, and a resumed sweep's first batch took the killed one's name (the resume
  /// failed on every try). The nonce is drawn once per process; SEQ continues after the highest
  /// sequence in the folder, so names also sort in the order they were written.
  void Open() {
    ++seq;
    const std::string name = dir + "/batch-" + options.writer_id + "-" + nonce + "-" + std::to_string(seq) + ".h5";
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
  d.dir = PartsFolder(output);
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
    {
      const int err = errno;  // a full disk is the machine's failure (exit 1); anything else, the input's
      const std::string why = "cannot create '" + ShowPath(d.dir) + "' (" + std::strerror(err) + ")";
      if (err == ENOSPC || err == EDQUOT || err == EIO) throw WriteError(why);
      throw FileError(why);
    }
    if (options.take_lock) {
      d.lock_fd = ::open((d.dir + "/lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0666);
      if (d.lock_fd < 0 || ::flock(d.lock_fd, LOCK_EX | LOCK_NB) != 0)
        throw FileError("another sweep is writing '" + ShowPath(output) + "' (" + ShowPath(d.dir + "/lock") + " is held)");
    }
    if (existed) {
      bool has_batches = false;
      for (const std::string& n : ListDir(d.dir)) has_batches |= IsBatch(n);
      if (has_batches && !options.resume && !options.force)
        throw FileError("an interrupted sweep left '" + ShowPath(d.dir) +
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
    if (stat(d.dir.c_str(), &st) != 0) throw FileError("'" + ShowPath(d.dir) + "' does not exist");
  }
  for (const std::string& n : ListDir(d.dir)) d.seq = std::max(d.seq, BatchSequence(n));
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
      throw FileError("'" + ShowPath(d.dir + "/" + n) + "' belongs to another sweep (" + Identity(r.meta()) + ", not " +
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

std::string PartsFolder(const std::string& output) { return DerivedName(output, ".parts"); }

bool SweepStore::AlreadyFinished(const std::string& output, const FileMeta& meta) {
  const std::string dir = PartsFolder(output);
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
