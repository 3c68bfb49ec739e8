// The run-file reader: files of schema atc.run/3, atc.run/2 and atc.run/1, every value checked
// before it is read (RunFileReader, ScanRuns, CheckFileMatchesModel).
//
// The constructor reads a file group by group, each in a function of its own, in this order:
// the root attributes, /config, /time, /parameters, the layout of /runs, /figures, /sweep, the
// trajectories (/trajectories and /channels); then, with read_rows, the rows of /runs, /figures
// and /sweep/draws, after the memory they need was checked against the budget. What a file says
// about itself is checked against what can be recomputed from its /config: the configuration
// hash, the sweep's seed and number of runs, the output grid (/time), and each run's index and
// grid values.
#include "atc/io/hdf5_file.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <unordered_map>

#include <hdf5.h>

#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/sweep.h"
#include "global_heap.h"
#include "hdf5_support.h"

namespace atc::io {
using namespace detail;

void SetReadDeadlineSeconds(unsigned seconds) { SetDeadline(seconds); }

namespace {

constexpr long long kMaxSweepSeed = 9000000000000000LL;  // sweep.seed's own limit (config_keys.cc)
constexpr long long kMaxSweepRuns = experiment::kMaxRuns;  // sweep.runs' own limit

/// "I/K" with 0 <= I < K <= 1e9, both plain decimal numbers; false otherwise.
bool ParseShard(const std::string& s, long long* i, long long* k) {
  const size_t slash = s.find('/');
  if (slash == std::string::npos || slash == 0 || slash + 1 == s.size() || s.size() > 21) return false;
  auto number = [](const std::string& t, long long* v) {
    if (t.empty() || t.size() > 10 || (t.size() > 1 && t[0] == '0')) return false;
    *v = 0;
    for (char c : t) {
      if (c < '0' || c > '9') return false;
      *v = *v * 10 + (c - '0');
    }
    return true;
  };
  return number(s.substr(0, slash), i) && number(s.substr(slash + 1), k) && *k >= 1 && *k <= kMaxSweepRuns && *i < *k;
}

/// The configuration hash of a stored /config as releases before 2026-12-22 computed it (64-bit
/// FNV-1a of the resolved INI with sweep.runs = 0, which was the stored text): the text itself,
/// its [sweep] `runs = N` line read as `runs = 0`. Files whose INI had other keys (atc.run/1) are
/// judged by the hash they were written with; files of this release by experiment::ConfigHash of
/// their parsed /config (IdentityIni, not the stored ToIni text).
std::string StoredConfigHash(const std::string& text) {
  unsigned long long h = 1469598103934665603ULL;
  auto add = [&](const std::string& part) {
    for (unsigned char ch : part) {
      h ^= ch;
      h *= 1099511628211ULL;
    }
  };
  bool in_sweep = false, done = false;
  for (size_t at = 0; at < text.size();) {
    const size_t end = std::min(text.find('\n', at), text.size());
    const std::string line = text.substr(at, end - at);
    if (!line.empty() && line[0] == '[') in_sweep = line == "[sweep]";
    if (in_sweep && !done && line.rfind("runs = ", 0) == 0 &&
        line.find_first_not_of("0123456789", 7) == std::string::npos && line.size() > 7) {
      add("runs = 0");
      done = true;
    } else {
      add(line);
    }
    if (end < text.size()) add("\n");
    at = end + 1;
  }
  char buf[20];
  std::snprintf(buf, sizeof(buf), "%016llx", h);
  return buf;
}

}  // namespace

struct RunFileReader::Impl {
  std::string path;
  Handle file;
  int version = kSchemaVersion;
  FileMeta meta;
  experiment::Config config;  // the parsed and validated /config
  std::map<std::string, std::string> attributes;
  std::vector<double> time;
  std::map<std::string, std::vector<double>> parameters;
  Handle runs_ds, row_type;   // /runs and the memory type of its rows (this file's schema version)
  std::vector<RunRow> runs;
  size_t run_count = 0;
  long long shard_index = -1, shard_count = 0;  // kind shard (and batches of a shard): I/K
  std::vector<double> draws;    // R x D
  std::vector<double> figures;  // R x F
  bool trajectories = false;
  std::vector<closed_loop::Slice> blocks, channels;
  int state_size = 0, channel_size = 0;
  std::vector<Handle> block_ds, channel_ds;

  void ReadRootAttributes(hid_t f);
  void ReadConfig(hid_t f);
  void ReadTime(hid_t f);
  void ReadParameters(hid_t f);
  void OpenRuns(hid_t f);
  void OpenFigures(hid_t f);
  void OpenSweep(hid_t f);
  void OpenTrajectories(hid_t f);
  void ReadRows(hid_t f);
  void CheckRunIndices() const;
  void CheckGridValues() const;

  /// Opens the dataset of each slice and checks its shape (R, N[, size]); fills offsets.
  void OpenSlices(hid_t f, const std::vector<std::string>& datasets, std::vector<closed_loop::Slice>* slices,
                  std::vector<Handle>* out, int* width) {
    int at = 0;
    for (size_t i = 0; i < datasets.size(); ++i) {
      const std::string& name = datasets[i];
      if (!Exists(f, name.c_str())) throw FileError("missing dataset '" + name + "'");
      Handle dapl = NoChunkCache();
      Handle h(OpenStoredDataset(f, name, dapl.get()), H5Dclose, "opening " + name);
      RequireFloat(h.get(), name);
      RequireStored(h.get(), name, kMaxTrajectoryCompression);
      const std::vector<hsize_t> dims = Dims(h.get());
      closed_loop::Slice& sl = (*slices)[i];
      // A slice of one component is stored as (R, N), of k > 1 as (R, N, k): exactly as written.
      if (sl.size == 0) sl.size = dims.size() == 3 ? static_cast<int>(std::min<hsize_t>(dims[2], 1 << 20)) : 1;
      const bool ok = dims.size() >= 2 && dims[0] == run_count && dims[1] == time.size() &&
                      (sl.size == 1 ? dims.size() == 2 : dims.size() == 3 && dims[2] == static_cast<hsize_t>(sl.size));
      if (!ok || sl.size > 64) throw FileError("dataset '" + name + "' has the wrong shape");
      sl.offset = at;
      at += sl.size;
      out->push_back(std::move(h));
    }
    *width = at;
  }

  /// Reads row `slot` of each slice's dataset into a row-major N x width array: each row is
  /// read whole into a contiguous buffer (one read per chunk) and then spread over the columns.
  /// (Read straight into the strided columns, libhdf5 made one read of 8 or 16 bytes per sample.)
  void ReadSlices(size_t slot, const std::vector<closed_loop::Slice>& slices, const std::vector<Handle>& ds, int width,
                  double* data, const char* group) const {
    const hsize_t N = time.size();
    std::vector<double> row;
    for (size_t i = 0; i < slices.size(); ++i) {
      const hid_t h = ds[i].get();
      const std::vector<hsize_t> dims = Dims(h);
      Handle filespace(H5Dget_space(h), H5Sclose, "H5Dget_space");
      Handle mem = SelectRow(filespace.get(), dims, slot);
      const size_t k = static_cast<size_t>(slices[i].size);
      row.resize(N * k);
      if (N > 0 && H5Dread(h, H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, row.data()) < 0)
        throw FileError("'" + ShowPath(path) + "': reading " + group + "/" + slices[i].name +
                        " failed (damaged or truncated file?)");
      for (hsize_t n = 0; n < N; ++n)
        std::copy(row.begin() + n * k, row.begin() + (n + 1) * k,
                  data + n * static_cast<size_t>(width) + static_cast<size_t>(slices[i].offset));
    }
  }
};

/// The root group's attributes: schema, kind, save, the sweep's identity (runs, seed, hash, shard)
/// and the controller, each within its vocabulary or range.
void RunFileReader::Impl::ReadRootAttributes(hid_t f) {
  CheckAttributeMessages(f, "the root group");
  const std::string schema = ReadStringAttribute(f, "schema", "");
  if (schema.empty()) throw FileError("not an atc file (no 'schema' attribute)");
  if (schema == kSchemaV1) version = 1;
  else if (schema == kSchemaV2) version = 2;
  else if (schema == kSchemaV3) version = 3;
  else if (schema != kSchema)
    throw FileError("schema is '" + experiment::ShowValue(schema) + "', expected '" + kSchema + "', '" + kSchemaV3 +
                    "', '" + kSchemaV2 + "' or '" + kSchemaV1 + "'");
  for (const char* name : {"schema", "atc_version", "git_commit", "sundials_version", "sundials_build", "hdf5_version",
                           "eigen_version", "created_utc", "command_line", "kind", "save", "config_hash", "shard",
                           "controller", "law_module", "law_module_hash", "law_module_path"})
    if (H5Aexists(f, name) > 0) attributes[name] = ReadStringAttribute(f, name, "");
  FileMeta& m = meta;
  m.kind = ReadStringAttribute(f, "kind", "run");
  m.command_line = ReadStringAttribute(f, "command_line", "");
  m.save_trajectories = ReadStringAttribute(f, "save", "full") == "full";
  m.allow_unstable_gains = ReadIntAttribute(f, "allow_unstable_gains", 0) != 0;
  m.sweep_runs = ReadIntAttribute(f, "sweep_runs", 0);
  const long long seed = ReadIntAttribute(f, "sweep_seed", 0);
  if (m.kind != "run" && m.kind != "sweep" && m.kind != "shard" && m.kind != "batch")
    throw FileError("attribute 'kind' is '" + experiment::ShowValue(m.kind, 40) +
                    "', expected run, sweep, shard or batch");
  if (H5Aexists(f, "save") > 0) {
    const std::string save = ReadStringAttribute(f, "save", "");
    if (save != "full" && save != "summary")
      throw FileError("attribute 'save' is '" + experiment::ShowValue(save, 40) + "', expected full or summary");
  }
  if (m.allow_unstable_gains != (ReadIntAttribute(f, "allow_unstable_gains", 0) == 1))
    throw FileError("attribute 'allow_unstable_gains' must be 0 or 1");
  if (seed < 0 || seed > kMaxSweepSeed)
    throw FileError("attribute 'sweep_seed' is " + std::to_string(seed) + ", expected an integer in [0, 9e15]");
  m.sweep_seed = static_cast<uint64_t>(seed);
  if (m.sweep_runs < 0 || m.sweep_runs > kMaxSweepRuns)
    throw FileError("attribute 'sweep_runs' is " + std::to_string(m.sweep_runs) + ", expected an integer in [0, 1e9]");
  m.config_hash = ReadStringAttribute(f, "config_hash", "");
  m.shard = ReadStringAttribute(f, "shard", "");
  m.provenance.sundials_version = ReadStringAttribute(f, "sundials_version", "");
  m.provenance.sundials_build = ReadStringAttribute(f, "sundials_build", "");
  m.provenance.law_module = ReadStringAttribute(f, "law_module", "");
  m.provenance.law_module_hash = ReadStringAttribute(f, "law_module_hash", "");
  m.provenance.law_module_path = ReadStringAttribute(f, "law_module_path", "");
  // A shard is I/K of a sweep of K > 1 shards; a whole sweep or run is none; a batch belongs to
  // either.
  const bool parsed = ParseShard(m.shard, &shard_index, &shard_count);
  if ((m.kind == "shard" && !(parsed && shard_count > 1)) || (m.kind == "batch" && !m.shard.empty() && !parsed) ||
      ((m.kind == "sweep" || m.kind == "run") && !m.shard.empty()))
    throw FileError("attribute 'shard' is '" + experiment::ShowValue(m.shard, 40) + "', expected " +
                    (m.kind == "shard" ? std::string("I/K with 0 <= I < K, 1 < K <= 1e9")
                     : m.kind == "batch" ? std::string("empty or I/K with 0 <= I < K")
                                         : "empty for a file of kind " + m.kind));
  if (!parsed) shard_index = -1, shard_count = 0;
  m.controller = version == 1 ? "yih_wu_2020" : ReadStringAttribute(f, "controller", "");
  if (m.controller.empty()) throw FileError("missing attribute 'controller'");
}

/// /config: the resolved configuration as INI text, which must validate; and what the root
/// attributes say about the sweep must be what it says (hash, seed, number of runs).
void RunFileReader::Impl::ReadConfig(hid_t f) {
  FileMeta& m = meta;
  if (!Exists(f, "config")) throw FileError("missing dataset 'config'");
  {
    Handle ds(OpenStoredDataset(f, "config"), H5Dclose, "opening config");
    m.config = ReadStringValue(ds.get(), false, "dataset '/config'");
  }
  // An empty /config would replay the built-in defaults as if they were the file's.
  if (m.config.find_first_not_of(" \t\r\n") == std::string::npos)
    throw FileError("dataset '/config' is empty (expected the resolved configuration as INI text)");
  try {
    experiment::ApplyIni(config, m.config, "/config");
    experiment::Validate(config);
  } catch (const experiment::ConfigError& e) {
    throw FileError(std::string("the stored configuration is not valid: ") + e.what());
  }
  if (m.kind == "run") return;  // a single run: no sweep to compare (its hash and seed are empty)
  // What the sweep computed (experiment::ConfigHash of the configuration /config holds), or for
  // files of earlier releases, whose /config was the very text hashed, the hash of that text.
  const std::string hash = experiment::ConfigHash(config);
  if (m.config_hash != hash && m.config_hash != StoredConfigHash(m.config))
    throw FileError("attribute 'config_hash' is '" + experiment::ShowValue(m.config_hash, 40) +
                    "', but the file's /config hashes to " + hash +
                    " (its runs are not of the configuration it stores: damaged or crafted file?)");
  if (m.sweep_seed != config.sweep.seed)
    throw FileError("attribute 'sweep_seed' is " + std::to_string(m.sweep_seed) + ", but /config has sweep.seed = " +
                    std::to_string(config.sweep.seed));
  if (config.sweep.runs <= 0 || m.sweep_runs != experiment::SweepRuns(config))
    throw FileError("attribute 'sweep_runs' is " + std::to_string(m.sweep_runs) + ", but the [sweep] section of /config has " +
                    std::to_string(config.sweep.runs > 0 ? experiment::SweepRuns(config) : 0) + " runs");
}

/// /time: the output grid of /config, t_k = k / output.rate_hz for k < SampleCount (no more and
/// no fewer samples: the memory estimates count them from /config).
void RunFileReader::Impl::ReadTime(hid_t f) {
  const hsize_t want = static_cast<hsize_t>(experiment::SampleCount(config));
  {
    Handle t(OpenStoredDataset(f, "time"), H5Dclose, "opening time");
    const std::vector<hsize_t> shape = Dims(t.get());
    if (shape.size() != 1) throw FileError("dataset 'time' has the wrong shape");
    if (shape[0] > kMaxSamples)
      throw FileError("dataset '/time' declares " + std::to_string(shape[0]) + " samples, at most " +
                      std::to_string(kMaxSamples) + " (output.rate_hz * solver.t_final <= 1e7)");
    if (shape[0] != want)
      throw FileError("dataset '/time' has " + std::to_string(shape[0]) + " samples, but its /config (output.rate_hz = " +
                      experiment::KeyValue(config, "output.rate_hz") + ", solver.t_final = " +
                      experiment::KeyValue(config, "solver.t_final") + ") gives " + std::to_string(want));
  }
  std::vector<hsize_t> dt;
  time = ReadAllDoubles(f, "time", &dt);
  if (dt.size() != 1) throw FileError("dataset 'time' has the wrong shape");
  const double rate = config.output.rate_hz;
  for (size_t k = 0; k < time.size(); ++k) {
    const double t = static_cast<double>(k) / rate;
    if (!(std::fabs(time[k] - t) <= 1e-9 * (1.0 / rate + t)))
      throw FileError("dataset '/time' holds " + experiment::ShowValue(std::to_string(time[k])) + " s at sample " +
                      std::to_string(k) + ", but its /config's grid (output.rate_hz = " +
                      experiment::KeyValue(config, "output.rate_hz") + ") has " + std::to_string(t) + " s");
  }
}

/// /parameters: the true parameters, theta_d (5) and theta_k (4).
void RunFileReader::Impl::ReadParameters(hid_t f) {
  for (const auto& [name, n] : std::vector<std::pair<const char*, hsize_t>>{{"theta_d", 5}, {"theta_k", 4}}) {
    std::vector<hsize_t> dims;
    parameters[name] = ReadAllDoubles(f, std::string("parameters/") + name, &dims);
    if (dims != std::vector<hsize_t>{n})
      throw FileError("/parameters/" + std::string(name) + " must have shape (" + std::to_string(n) + ")");
  }
}

/// /runs: a 1-D table whose stored row type holds every field of RunRow (of this schema version)
/// with the right class, each field inside the row.
void RunFileReader::Impl::OpenRuns(hid_t f) {
  if (!Exists(f, "runs")) throw FileError("missing dataset 'runs'");
  runs_ds = Handle(OpenStoredDataset(f, "runs"), H5Dclose, "opening runs");
  const hid_t ds = runs_ds.get();
  const std::vector<hsize_t> rdims = Dims(ds);
  if (rdims.size() != 1) throw FileError("dataset 'runs' has the wrong shape");
  RequireStored(ds, "runs", kMaxTableCompression);
  run_count = rdims[0];
  row_type = RunRowType(version);
  const hid_t type = row_type.get();
  Handle stored(H5Dget_type(ds), H5Tclose, "reading the type of runs");
  if (H5Tget_class(stored.get()) != H5T_COMPOUND) throw FileError("dataset 'runs' is not a table");
  std::vector<std::string> wanted;
  for (int i = 0; i < H5Tget_nmembers(type); ++i) {
    char* name = H5Tget_member_name(type, static_cast<unsigned>(i));
    wanted.push_back(name ? name : "");
    H5free_memory(name);
  }
  if (version == 1) wanted.insert(wanted.end(), V1Figures().begin(), V1Figures().end());
  // The stored layout must be one: every member inside the row (libhdf5's conversion trusts
  // the offsets; one beyond the row's size made it write out of bounds, hdf5_fuzzer).
  const size_t row = H5Tget_size(stored.get());
  const int members = H5Tget_nmembers(stored.get());
  if (row == 0 || row > 65536 || members < 0 || members > 256)
    throw FileError("dataset 'runs' has a row of " + std::to_string(row) + " bytes and " + std::to_string(members) +
                    " fields (damaged or crafted file?)");
  for (int j = 0; j < members; ++j) {
    Handle mt(H5Tget_member_type(stored.get(), static_cast<unsigned>(j)), H5Tclose, "reading a field of runs");
    const size_t off = H5Tget_member_offset(stored.get(), static_cast<unsigned>(j)), size = H5Tget_size(mt.get());
    if (size == 0 || size > row || off > row - size)
      throw FileError("dataset 'runs': field " + std::to_string(j) + " (" + std::to_string(size) + " bytes at offset " +
                      std::to_string(off) + ") lies outside its " + std::to_string(row) +
                      "-byte row (damaged or crafted file?)");
  }
  for (const std::string& member : wanted) {
    const int j = H5Tget_member_index(stored.get(), member.c_str());
    if (j < 0) throw FileError("dataset 'runs' has no field '" + member + "' (another layout or version?)");
    const int i = H5Tget_member_index(type, member.c_str());
    const H5T_class_t want = i >= 0 ? H5Tget_member_class(type, static_cast<unsigned>(i)) : H5T_FLOAT;
    const H5T_class_t got = H5Tget_member_class(stored.get(), static_cast<unsigned>(j));
    if (got != want)
      throw FileError("field '" + member + "' of dataset 'runs' is " + ClassName(got) + ", expected " + ClassName(want));
  }
  // A single run's file holds that run; a sweep (or shard) at most the sweep's runs.
  const bool whole = meta.kind == "sweep" || meta.kind == "run";
  if ((meta.kind == "run" && run_count != 1) ||
      (meta.kind == "sweep" && run_count != static_cast<size_t>(meta.sweep_runs)) ||
      (!whole && static_cast<size_t>(meta.sweep_runs) < run_count))
    throw FileError(meta.kind == "run"
                        ? "attribute 'kind' is run, but /runs holds " + std::to_string(run_count) + " runs (expected 1)"
                        : "attribute sweep_runs = " + std::to_string(meta.sweep_runs) + " does not fit the " +
                              std::to_string(run_count) + " runs the file holds (kind " + meta.kind + ")");
}

/// /figures: names (the law's per-run figures) and values (R, F). atc.run/1 kept them in /runs.
void RunFileReader::Impl::OpenFigures(hid_t f) {
  if (version == 1) meta.figure_names = V1Figures();
  else if (Exists(f, "figures")) meta.figure_names = ReadNames(f, "figures/names", 64);
  const size_t F = meta.figure_names.size();
  if (version < 2 || F == 0) return;
  Handle fv(OpenStoredDataset(f, "figures/values"), H5Dclose, "opening /figures/values");
  RequireFloat(fv.get(), "figures/values");
  RequireStored(fv.get(), "figures/values", kMaxTableCompression);
  const std::vector<hsize_t> fd = Dims(fv.get());
  if (fd.size() != 2 || fd[0] != run_count || fd[1] != F) throw FileError("/figures/values has the wrong shape");
}

/// /sweep: draw_names (those of the [sweep] section of /config) and draws (R, D).
void RunFileReader::Impl::OpenSweep(hid_t f) {
  if (!Exists(f, "sweep")) {
    if (!experiment::DrawNames(config).empty())
      throw FileError("missing group '/sweep' (its /config draws " + std::to_string(experiment::DrawNames(config).size()) +
                      " values per run)");
    return;
  }
  meta.draw_names = ReadNames(f, "sweep/draw_names");
  if (meta.draw_names != experiment::DrawNames(config))
    throw FileError("/sweep/draw_names do not match the stored [sweep] section");
  if (!Exists(f, "sweep/draws")) throw FileError("missing dataset 'sweep/draws'");
  Handle dr(OpenStoredDataset(f, "sweep/draws"), H5Dclose, "opening /sweep/draws");
  RequireFloat(dr.get(), "sweep/draws");
  RequireStored(dr.get(), "sweep/draws", kMaxTableCompression);
  const std::vector<hsize_t> dd = Dims(dr.get());
  if (dd.size() != 2 || dd[0] != run_count || dd[1] != meta.draw_names.size())
    throw FileError("/sweep/draws has the wrong shape");
}

/// /trajectories and /channels (atc.run/1: both in /trajectories), present exactly when save =
/// full: one dataset per block and channel, each (R, N[, k]).
void RunFileReader::Impl::OpenTrajectories(hid_t f) {
  trajectories = Exists(f, "trajectories");
  if (meta.save_trajectories && !trajectories) throw FileError("missing group 'trajectories'");
  if (!meta.save_trajectories && (trajectories || Exists(f, "channels")))
    throw FileError("attribute 'save' is summary, but the file holds /" +
                    std::string(trajectories ? "trajectories" : "channels") + " (expected full, or no trajectories)");
  if (!trajectories) return;
  std::vector<std::string> block_sets, channel_sets;
  if (version == 1) {
    V1Layout(&blocks, &channels, &channel_sets);
    for (const closed_loop::Slice& b : blocks) block_sets.push_back("trajectories/" + b.name);
  } else {
    for (const auto& [group, slices, sets] :
         {std::make_tuple("trajectories", &blocks, &block_sets), std::make_tuple("channels", &channels, &channel_sets)}) {
      if (!Exists(f, group)) throw FileError(std::string("missing group '") + group + "'");
      Handle g(H5Gopen2(f, group, H5P_DEFAULT), H5Gclose, std::string("opening /") + group);
      for (const std::string& name : ReadNamesAttribute(g.get(), std::string("/") + group)) {
        if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..")
          throw FileError(std::string("/") + group + " names a dataset '" + experiment::ShowValue(name) + "'");
        slices->push_back({name, 0, 0, "", 1.0});
        sets->push_back(std::string(group) + "/" + name);
      }
    }
  }
  OpenSlices(f, block_sets, &blocks, &block_ds, &state_size);
  OpenSlices(f, channel_sets, &channels, &channel_ds, &channel_size);
}

/// The rows of /runs, /figures/values and /sweep/draws, read whole once the memory they take
/// fits the budget (experiment/memory.h); then each run's index and grid values are checked.
void RunFileReader::Impl::ReadRows(hid_t f) {
  const size_t R = run_count, F = meta.figure_names.size(), D = meta.draw_names.size();
  const double bytes = experiment::StoredRowsBytes(static_cast<double>(R), F, D);
  try {
    experiment::RequireWithinBudget(bytes, "reading its /runs, /figures and /sweep/draws",
                                    std::to_string(R) + " rows of " + std::to_string(F) + " figures and " +
                                        std::to_string(D) + " draws");
  } catch (const experiment::ConfigError& e) {
    throw FileError(e.what());
  }
  // In blocks of rows: libhdf5's per-chunk bookkeeping of one read does not grow with the runs.
  runs.assign(R, RunRow{});
  if (version == 1)
    for (RunRow& r : runs) r.max_V_rate = std::numeric_limits<double>::quiet_NaN();
  ReadRowBlocks(runs_ds.get(), row_type.get(), sizeof(RunRow), R, runs.data(), "runs");
  for (RunRow& row : runs) Terminate(row);
  figures.assign(R * F, std::numeric_limits<double>::quiet_NaN());
  if (version == 1) {
    Handle ft = V1FigureType();
    ReadRowBlocks(runs_ds.get(), ft.get(), F * sizeof(double), R, figures.data(), "runs");
  } else if (F > 0) {
    Handle ds(OpenStoredDataset(f, "figures/values"), H5Dclose, "opening /figures/values");
    ReadRowBlocks(ds.get(), H5T_NATIVE_DOUBLE, F * sizeof(double), R, figures.data(), "figures/values");
  }
  draws.assign(R * D, 0.0);
  if (D > 0) {
    Handle ds(OpenStoredDataset(f, "sweep/draws"), H5Dclose, "opening /sweep/draws");
    ReadRowBlocks(ds.get(), H5T_NATIVE_DOUBLE, D * sizeof(double), R, draws.data(), "sweep/draws");
  }
  CheckRunIndices();
  CheckGridValues();
}

/// Each row's `run` is an index of the sweep (0 for a single run), at most once, and one of the
/// shard's runs (index % K == I) for a shard and its batches.
void RunFileReader::Impl::CheckRunIndices() const {
  const long long limit = meta.kind == "run" ? 1 : meta.sweep_runs;
  std::vector<std::pair<int64_t, size_t>> order(runs.size());
  for (size_t k = 0; k < runs.size(); ++k) {
    const int64_t r = runs[k].run;
    if (r < 0 || r >= limit)
      throw FileError("/runs row " + std::to_string(k) + " has run index " + std::to_string(r) + ", expected 0 <= run < " +
                      std::to_string(limit) + (meta.kind == "run" ? " (a single run)" : " (attribute sweep_runs)"));
    if (shard_count > 0 && r % shard_count != shard_index)
      throw FileError("/runs row " + std::to_string(k) + " has run index " + std::to_string(r) + ", not one of shard " +
                      meta.shard + "'s runs (index % " + std::to_string(shard_count) + " = " +
                      std::to_string(shard_index) + ")");
    order[k] = {r, k};
  }
  std::sort(order.begin(), order.end());
  for (size_t k = 1; k < order.size(); ++k)
    if (order[k].first == order[k - 1].first)
      throw FileError("/runs holds run " + std::to_string(order[k].first) + " twice (rows " +
                      std::to_string(order[k - 1].second) + " and " + std::to_string(order[k].second) + ")");
}

/// A run's grid values follow from its index alone (experiment/sweep.h): they are recomputed
/// and must be those stored in /sweep/draws. (The random draws are not: a replay uses the stored
/// values, so that it does not depend on the generator staying the same.)
void RunFileReader::Impl::CheckGridValues() const {
  std::vector<bool> grid;
  bool any = false;
  size_t c = 0;
  for (const experiment::SweptKey& s : config.sweep.keys)
    for (; c < meta.draw_names.size() &&
           (meta.draw_names[c] == s.key || meta.draw_names[c].rfind(s.key + "[", 0) == 0);
         ++c) {
      grid.push_back(s.distribution == experiment::SweptKey::Distribution::kGrid);
      any |= grid.back();
    }
  if (!any) return;
  const size_t D = meta.draw_names.size();
  // Run K is at grid point K % G, whose grid values DrawRun(config, K % G) gives too (its draw
  // is 0, the grid point the same): computed once per grid point seen (DrawRun takes ~80 us).
  const long points = static_cast<long>(experiment::GridPoints(config));
  std::unordered_map<long, std::vector<double>> known;  // grid point -> DrawRun's values (empty: refused)
  experiment::Draws d;
  for (size_t k = 0; k < runs.size(); ++k) {
    const long point = static_cast<long>(runs[k].run % points);
    auto it = known.find(point);
    if (it == known.end()) {
      try {
        experiment::DrawRun(config, point, &d);
      } catch (const experiment::ConfigError&) {
        d.values.clear();  // a value its key refuses: such runs are recorded invalid_config, as drawn
      }
      if (known.size() >= (1u << 16)) known.clear();  // bounded memory for grids of many points
      it = known.emplace(point, d.values).first;
    }
    const std::vector<double>& want = it->second;
    for (size_t j = 0; j < D && j < want.size(); ++j)
      if (grid[j] && !(draws[k * D + j] == want[j]))
        throw FileError("/sweep/draws row " + std::to_string(k) + " (run " + std::to_string(runs[k].run) + ") has " +
                        meta.draw_names[j] + " = " + experiment::ShowValue(std::to_string(draws[k * D + j])) +
                        ", but run " + std::to_string(runs[k].run) + " of the grid in /config has " +
                        std::to_string(want[j]));
  }
}

RunFileReader::RunFileReader(const std::string& path, bool read_rows, const BeforeConfig& before_config)
    : impl_(std::make_unique<Impl>()) {
  SilenceHdf5();
  Impl& d = *impl_;
  d.path = path;
  if (access(path.c_str(), R_OK) != 0) throw FileError("'" + ShowPath(path) + "': cannot read it");
  if (H5Fis_hdf5(path.c_str()) <= 0) throw FileError("'" + ShowPath(path) + "' is not an HDF5 file (or is truncated)");
  ReadDeadline deadline(path);
  try {
    d.file = Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, SmallMetadataCache().get()), H5Fclose, "opening the file");
    const hid_t f = d.file.get();
    d.ReadRootAttributes(f);
    if (before_config) {
      deadline.Pause();  // the caller's work (loading a law module), not the file's
      before_config(d.meta);
      deadline.Resume();
    }
    d.ReadConfig(f);
    d.ReadTime(f);
    d.ReadParameters(f);
    d.OpenRuns(f);
    d.OpenFigures(f);
    d.OpenSweep(f);
    d.OpenTrajectories(f);
    if (read_rows) {
      deadline.Pause();  // the rows are data (fixed-size, no heap), as many as the budget allows
      d.ReadRows(f);
      deadline.Resume();
    }
  } catch (const FileError& e) {
    throw FileError("'" + ShowPath(path) + "': " + e.what());
  }
}

RunFileReader::~RunFileReader() = default;
const std::string& RunFileReader::path() const { return impl_->path; }
const FileMeta& RunFileReader::meta() const { return impl_->meta; }
const std::map<std::string, std::string>& RunFileReader::attributes() const { return impl_->attributes; }
const std::vector<double>& RunFileReader::time() const { return impl_->time; }
const std::vector<double>& RunFileReader::parameter(const std::string& name) const {
  const auto it = impl_->parameters.find(name);
  if (it == impl_->parameters.end()) throw FileError("'" + ShowPath(impl_->path) + "' has no /parameters/" + name);
  return it->second;
}
int RunFileReader::schema_version() const { return impl_->version; }
const std::vector<closed_loop::Slice>& RunFileReader::blocks() const { return impl_->blocks; }
const std::vector<closed_loop::Slice>& RunFileReader::channels() const { return impl_->channels; }
const std::vector<RunRow>& RunFileReader::runs() const { return impl_->runs; }
bool RunFileReader::has_trajectories() const { return impl_->trajectories; }
size_t RunFileReader::run_count() const { return impl_->run_count; }
const experiment::Config& RunFileReader::config() const { return impl_->config; }

void ScanRuns(const std::string& path,
              const std::function<void(const RunRow&, const std::vector<double>& figures)>& fn) {
  const RunFileReader r(path, false);  // checks the file
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, SmallMetadataCache().get()), H5Fclose,
              "opening '" + ShowPath(path) + "'");
  Handle ds(H5Dopen2(file.get(), "runs", H5P_DEFAULT), H5Dclose, "opening runs");
  const bool v1 = r.schema_version() == 1;
  const size_t F = r.meta().figure_names.size();
  Handle fig_ds;
  if (!v1 && F > 0) fig_ds = Handle(OpenStoredDataset(file.get(), "figures/values"), H5Dclose, "opening /figures/values");
  Handle type = RunRowType(r.schema_version());
  Handle v1_figures = V1FigureType();
  const hsize_t R = r.run_count(), block = 4096;
  std::vector<RunRow> rows(block);
  std::vector<double> figs(block * F);
  std::vector<double> one(F);
  Handle filespace(H5Dget_space(ds.get()), H5Sclose, "H5Dget_space");
  for (hsize_t start = 0; start < R; start += block) {
    const hsize_t count = std::min(block, R - start);
    std::fill(rows.begin(), rows.end(), RunRow{});
    if (v1)
      for (RunRow& row : rows) row.max_V_rate = std::numeric_limits<double>::quiet_NaN();
    Check(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, &start, nullptr, &count, nullptr), "H5Sselect_hyperslab");
    Handle mem(H5Screate_simple(1, &count, nullptr), H5Sclose, "H5Screate_simple");
    Check(H5Dread(ds.get(), type.get(), mem.get(), filespace.get(), H5P_DEFAULT, rows.data()),
          "'" + ShowPath(path) + "': reading runs (damaged or truncated file?)");
    if (v1) {
      Check(H5Dread(ds.get(), v1_figures.get(), mem.get(), filespace.get(), H5P_DEFAULT, figs.data()),
            "'" + ShowPath(path) + "': reading runs (damaged or truncated file?)");
    } else if (F > 0) {
      Handle fspace(H5Dget_space(fig_ds.get()), H5Sclose, "H5Dget_space");
      const hsize_t fstart[2] = {start, 0}, fcount[2] = {count, F};
      Check(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, fstart, nullptr, fcount, nullptr), "H5Sselect_hyperslab");
      Handle fmem(H5Screate_simple(2, fcount, nullptr), H5Sclose, "H5Screate_simple");
      Check(H5Dread(fig_ds.get(), H5T_NATIVE_DOUBLE, fmem.get(), fspace.get(), H5P_DEFAULT, figs.data()),
            "'" + ShowPath(path) + "': reading /figures/values (damaged or truncated file?)");
    }
    for (hsize_t i = 0; i < count; ++i) {
      Terminate(rows[i]);
      std::copy(figs.begin() + i * F, figs.begin() + (i + 1) * F, one.begin());
      fn(rows[i], one);
    }
  }
}

std::vector<double> RunFileReader::draws(size_t slot) const {
  const size_t D = impl_->meta.draw_names.size();
  if (slot >= impl_->runs.size()) throw std::out_of_range("RunFileReader::draws");
  return std::vector<double>(impl_->draws.begin() + slot * D, impl_->draws.begin() + (slot + 1) * D);
}

std::vector<double> RunFileReader::figures(size_t slot) const {
  const size_t F = impl_->meta.figure_names.size();
  if (slot >= impl_->runs.size()) throw std::out_of_range("RunFileReader::figures");
  return std::vector<double>(impl_->figures.begin() + slot * F, impl_->figures.begin() + (slot + 1) * F);
}

void RunFileReader::ReadSamples(size_t slot, experiment::SampleLog* out) const {
  SilenceHdf5();  // may be called from a worker thread
  const Impl& d = *impl_;
  if (!d.trajectories) throw FileError("'" + ShowPath(d.path) + "' holds no trajectories (save = summary)");
  if (slot >= d.run_count) throw std::out_of_range("RunFileReader::ReadSamples");
  out->Resize(static_cast<int>(d.time.size()), d.state_size, d.channel_size);
  d.ReadSlices(slot, d.blocks, d.block_ds, d.state_size, out->states.data(), "trajectories");
  d.ReadSlices(slot, d.channels, d.channel_ds, d.channel_size, out->channels.data(), d.version == 1 ? "trajectories" : "channels");
}

size_t RunFileReader::stored_datasets() const { return impl_->block_ds.size() + impl_->channel_ds.size(); }

int RunFileReader::stored_size(size_t dataset) const {
  const Impl& d = *impl_;
  if (dataset >= stored_datasets()) throw std::out_of_range("RunFileReader::stored_size");
  return dataset < d.blocks.size() ? d.blocks[dataset].size : d.channels[dataset - d.blocks.size()].size;
}

void RunFileReader::ReadStoredRows(size_t dataset, const std::vector<size_t>& slots, double* out) const {
  SilenceHdf5();
  const Impl& d = *impl_;
  if (!d.trajectories) throw FileError("'" + ShowPath(d.path) + "' holds no trajectories (save = summary)");
  if (dataset >= stored_datasets()) throw std::out_of_range("RunFileReader::ReadStoredRows");
  if (slots.empty() || d.time.empty()) return;
  const size_t B = d.blocks.size();
  const hid_t h = dataset < B ? d.block_ds[dataset].get() : d.channel_ds[dataset - B].get();
  std::vector<hsize_t> dims = Dims(h);
  Handle filespace(H5Dget_space(h), H5Sclose, "H5Dget_space");
  Check(H5Sselect_none(filespace.get()), "H5Sselect_none");
  std::vector<hsize_t> start(dims.size(), 0), count = dims;
  for (size_t i = 0; i < slots.size();) {
    size_t j = i + 1;  // slots[i .. j) are consecutive: one block
    while (j < slots.size() && slots[j] == slots[j - 1] + 1) ++j;
    if (slots[i] >= d.run_count || slots[j - 1] >= d.run_count || (i > 0 && slots[i] <= slots[i - 1]))
      throw std::out_of_range("RunFileReader::ReadStoredRows: slots must be increasing and in the file");
    start[0] = slots[i];
    count[0] = j - i;
    Check(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_OR, start.data(), nullptr, count.data(), nullptr),
          "H5Sselect_hyperslab");
    i = j;
  }
  dims[0] = slots.size();
  Handle mem(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose, "H5Screate_simple");
  const closed_loop::Slice& sl = dataset < B ? d.blocks[dataset] : d.channels[dataset - B];
  if (H5Dread(h, H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, out) < 0)
    throw FileError("'" + ShowPath(d.path) + "': reading " + (dataset < B || d.version == 1 ? "trajectories" : "channels") +
                    "/" + sl.name + " failed (damaged or truncated file?)");
}

void CheckFileMatchesModel(const RunFileReader& in, const closed_loop::Model& model, bool older_figures) {
  auto same = [](const std::vector<closed_loop::Slice>& a, const std::vector<closed_loop::Slice>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i)
      if (a[i].name != b[i].name || a[i].size != b[i].size || a[i].offset != b[i].offset) return false;
    return true;
  };
  const std::string path = ShowPath(in.path());
  if (in.meta().controller != model.type())
    throw FileError("'" + path + "': its runs are of controller " + experiment::ShowValue(in.meta().controller) +
                    " but its /config says " + model.type());
  if (in.has_trajectories() && (!same(in.blocks(), model.blocks()) || !same(in.channels(), model.channels())))
    throw FileError("'" + path + "': its stored blocks and channels are not those of controller.type = " + model.type());
  const std::vector<std::string>& stored = in.meta().figure_names;
  const std::vector<std::string>& figures = model.figures();
  const bool prefix = older_figures && stored.size() < figures.size() &&
                      std::equal(stored.begin(), stored.end(), figures.begin());
  if (stored != figures && !prefix)
    throw FileError("'" + path + "': its /figures/names are not those of controller.type = " + model.type());
}

std::string Hdf5Version() {
  unsigned maj = 0, min = 0, rel = 0;
  H5get_libversion(&maj, &min, &rel);
  return std::to_string(maj) + "." + std::to_string(min) + "." + std::to_string(rel);
}

}  // namespace atc::io
