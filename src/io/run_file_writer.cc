// The run-file writer: the layout of include/atc/io/hdf5_file.h, written from a model's
// declarations (RunFileWriter, MakeMeta, MakeRunRow).
#include "atc/io/hdf5_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <limits>

#include <hdf5.h>

#include <Eigen/Core>

#include "atc/version.h"
#include "hdf5_support.h"

namespace atc::io {
using namespace detail;

FileMeta MakeMeta(const experiment::Config& cfg, const closed_loop::Model& model, const std::string& kind,
                  const std::string& command_line, const Provenance& provenance) {
  FileMeta m;
  m.provenance = provenance;
  m.kind = kind;
  m.command_line = command_line;
  m.config = experiment::ToIni(cfg);
  m.allow_unstable_gains = cfg.allow_unstable_gains;
  m.save_trajectories = cfg.output.save_trajectories;
  m.controller = model.type();
  m.figure_names = model.figures();
  return m;
}

struct RunFileWriter::Impl {
  Handle file;
  std::vector<closed_loop::Slice> block_specs, channel_specs;
  std::vector<Handle> blocks, channels;  // one dataset per block, per channel
  int state_size = 0, channel_size = 0;
  Handle runs, figures, draws;
  Handle row_type;
  hsize_t N = 0, D = 0, F = 0, count = 0, capacity = 0;
  bool extendible = false, trajectories = true;

  /// A dataset of shape (R, rest...), extendible in R when capacity is 0. Contiguous if asked
  /// and possible (fixed size, no compression); chunked otherwise, `rows_per_chunk` rows per
  /// chunk: 1 for the trajectories (a run's row), 256 for the tables (/runs, /figures/values,
  /// /sweep/draws), whose rows are small (one chunk per row made every reader keep libhdf5's
  /// bookkeeping of ~2 KB per chunk, 4.4 KB per run).
  Handle Create(hid_t loc, const char* name, hid_t type, std::vector<hsize_t> rest, bool compress,
                bool contiguous = false, hsize_t rows_per_chunk = 1) {
    std::vector<hsize_t> dims{capacity}, max{extendible ? H5S_UNLIMITED : capacity}, chunk{rows_per_chunk};
    for (hsize_t r : rest) {
      dims.push_back(r);
      max.push_back(r);
      chunk.push_back(std::max<hsize_t>(1, std::min<hsize_t>(r, 4096)));
    }
    if (!extendible) chunk[0] = std::max<hsize_t>(1, std::min(chunk[0], capacity));  // chunks may not exceed fixed dims
    contiguous = contiguous && !extendible && !compress;
    Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), max.data()), H5Sclose,
                 "H5Screate_simple");
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate");
    if (!contiguous) CheckWrite(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), "H5Pset_chunk");
    if (compress) {
      CheckWrite(H5Pset_shuffle(dcpl.get()), "H5Pset_shuffle");
      CheckWrite(H5Pset_deflate(dcpl.get(), 1), "H5Pset_deflate");
    }
    if (type == H5T_NATIVE_DOUBLE) {
      const double nan = std::numeric_limits<double>::quiet_NaN();
      CheckWrite(H5Pset_fill_value(dcpl.get(), H5T_NATIVE_DOUBLE, &nan), "H5Pset_fill_value");
      // A contiguous dataset is written whole (every sample of every run, NaN padding
      // included): filling it first would write it twice.
      if (contiguous) CheckWrite(H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER), "H5Pset_fill_time");
    }
    // A table's rows arrive one at a time (a sweep's batches): a cache of its chunks (libhdf5's
    // default, 1 MiB) gathers them, instead of rewriting a chunk per row. A trajectory's chunk is
    // written whole at once: no cache.
    Handle dapl = NoChunkCache();
    if (rows_per_chunk > 1) CheckWrite(H5Pset_chunk_cache(dapl.get(), 521, 1 << 20, 1.0), "H5Pset_chunk_cache");
    return Handle(H5Dcreate2(loc, name, type, space.get(), H5P_DEFAULT, dcpl.get(), dapl.get()), H5Dclose,
                  std::string("creating ") + name);
  }

  /// Makes row `count` of ds exist (extends an extendible dataset); returns ds's dimensions.
  std::vector<hsize_t> EnsureRow(hid_t ds) {
    std::vector<hsize_t> dims = Dims(ds);
    if (extendible && dims[0] <= count) {
      dims[0] = count + 1;
      CheckWrite(H5Dset_extent(ds, dims.data()), "H5Dset_extent");
    }
    return dims;
  }

  /// Makes rows [count, count + n) of ds exist; returns ds's dimensions.
  std::vector<hsize_t> EnsureRows(hid_t ds, hsize_t n) {
    std::vector<hsize_t> dims = Dims(ds);
    if (extendible && dims[0] < count + n) {
      dims[0] = count + n;
      CheckWrite(H5Dset_extent(ds, dims.data()), "H5Dset_extent");
    }
    return dims;
  }

  /// Writes `data` (n rows of ds, contiguous) as rows [count, count + n) of ds: one hyperslab.
  void WriteRows(hid_t ds, hid_t type, hsize_t n, const void* data) {
    if (n == 0) return;
    std::vector<hsize_t> dims = EnsureRows(ds, n);
    Handle filespace(H5Dget_space(ds), H5Sclose, "H5Dget_space");
    std::vector<hsize_t> start(dims.size(), 0);
    start[0] = count;
    dims[0] = n;
    CheckWrite(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, dims.data(), nullptr),
               "H5Sselect_hyperslab");
    Handle mem(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose, "H5Screate_simple");
    CheckWrite(H5Dwrite(ds, type, mem.get(), filespace.get(), H5P_DEFAULT, data), "writing runs (disk full?)");
  }

  /// Writes `data` as row `count` of ds (extending it first if needed).
  void WriteRow(hid_t ds, hid_t type, const void* data) {
    const std::vector<hsize_t> dims = EnsureRow(ds);
    Handle filespace(H5Dget_space(ds), H5Sclose, "H5Dget_space");
    Handle mem = SelectRow(filespace.get(), dims, count);
    CheckWrite(H5Dwrite(ds, type, mem.get(), filespace.get(), H5P_DEFAULT, data), "writing a run (disk full?)");
  }

  /// Writes samples [k0, k1) of row `count` of the dataset of one slice (count, N[, size]) from
  /// a row-major N x width array (the slice's columns [offset, offset + size)).
  void WriteSlice(hid_t ds, const closed_loop::Slice& sl, const double* data, int width, hsize_t k0, hsize_t k1) {
    WriteSliceFrom(ds, sl, data, width, N, k0, k0, k1);
  }

  /// The same from an array of `rows` rows whose first is sample `first`.
  void WriteSliceFrom(hid_t ds, const closed_loop::Slice& sl, const double* data, int width, hsize_t rows,
                      hsize_t first, hsize_t k0, hsize_t k1) {
    const std::vector<hsize_t> dims = EnsureRow(ds);
    Handle filespace(H5Dget_space(ds), H5Sclose, "H5Dget_space");
    std::vector<hsize_t> start(dims.size(), 0), n = dims;
    start[0] = count;
    n[0] = 1;
    start[1] = k0;
    n[1] = k1 - k0;
    CheckWrite(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, n.data(), nullptr),
          "H5Sselect_hyperslab");
    const hsize_t mdims[2] = {rows, static_cast<hsize_t>(width)};
    const hsize_t mstart[2] = {k0 - first, static_cast<hsize_t>(sl.offset)};
    const hsize_t mcount[2] = {k1 - k0, static_cast<hsize_t>(sl.size)};
    Handle mem(H5Screate_simple(2, mdims, nullptr), H5Sclose, "H5Screate_simple");
    CheckWrite(H5Sselect_hyperslab(mem.get(), H5S_SELECT_SET, mstart, nullptr, mcount, nullptr), "H5Sselect_hyperslab");
    CheckWrite(H5Dwrite(ds, H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, data),
          "writing a run (disk full?)");
  }

  /// NaN as samples [k0, k1) of row `count` of every block and channel dataset, from a buffer of
  /// at most kNaNRows samples (a run without samples costs no memory that grows with the run).
  void WriteNaN(hsize_t k0, hsize_t k1) {
    constexpr hsize_t kNaNRows = 4096;
    const int width = std::max(state_size, channel_size);
    const std::vector<double> nan(static_cast<size_t>(std::min(kNaNRows, k1 - k0)) * width,
                                  std::numeric_limits<double>::quiet_NaN());
    for (hsize_t a = k0; a < k1; a += kNaNRows) {
      const hsize_t b = std::min(k1, a + kNaNRows);
      for (size_t i = 0; i < blocks.size(); ++i) WriteSliceFrom(blocks[i].get(), block_specs[i], nan.data(), width, b - a, a, a, b);
      for (size_t i = 0; i < channels.size(); ++i)
        WriteSliceFrom(channels[i].get(), channel_specs[i], nan.data(), width, b - a, a, a, b);
    }
  }

  /// A group of one dataset (R, N[, size]) per slice, with the attribute `names` (their order)
  /// and a `unit` (and for blocks `scale`) per dataset.
  void CreateSlices(hid_t f, const char* group, const std::vector<closed_loop::Slice>& specs, bool compress,
                    bool with_scale, std::vector<Handle>* out) {
    Handle g(H5Gcreate2(f, group, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, std::string("creating /") + group);
    std::vector<std::string> names;
    for (const closed_loop::Slice& sl : specs) {
      names.push_back(sl.name);
      std::vector<hsize_t> rest{N};
      if (sl.size > 1) rest.push_back(static_cast<hsize_t>(sl.size));
      out->push_back(Create(g.get(), sl.name.c_str(), H5T_NATIVE_DOUBLE, rest, compress, /*contiguous=*/true));
      WriteStringAttribute(out->back().get(), "unit", sl.unit);
      if (with_scale) WriteDoubleAttribute(out->back().get(), "scale", sl.scale);
    }
    WriteNamesAttribute(g.get(), "names", names);
  }
};

RunFileWriter::RunFileWriter(const std::string& path, const FileMeta& meta, const closed_loop::Model& model,
                             const std::vector<double>& time, size_t expected_runs, bool compress)
    : impl_(std::make_unique<Impl>()) {
  SilenceHdf5();
  Impl& d = *impl_;
  d.N = time.size();
  d.D = meta.draw_names.size();
  d.F = model.figures().size();
  d.block_specs = model.blocks();
  d.channel_specs = model.channels();
  d.state_size = model.size();
  d.channel_size = model.channel_size();
  d.capacity = expected_runs;
  d.extendible = expected_runs == 0;
  d.trajectories = meta.save_trajectories;
  // H5Fcreate creates the file and then writes its superblock: on a full disk (or under ulimit -f)
  // the second step fails and an empty file is left. Nothing was at `path` before (the caller
  // chose a free name, and H5F_ACC_EXCL refuses any other), so whatever is there after a failure
  // is this writer's, and goes (WriteError: exit 1, the input was fine).
  struct stat st {};
  const bool free_name = lstat(path.c_str(), &st) != 0;
  try {
    const hid_t id = H5Fcreate(path.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, SmallMetadataCache().get());
    if (id < 0) {
      const int err = errno;
      throw WriteError("cannot create '" + ShowPath(path) + "' (" + (err ? std::strerror(err) : "HDF5 error") + ")");
    }
    d.file = Handle(id, H5Fclose, "creating the file");
    CreateLayout(path, meta, model, time, compress);
  } catch (const FileError& e) {
    impl_.reset();  // closes what was created
    if (free_name && lstat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::unlink(path.c_str());
    if (dynamic_cast<const WriteError*>(&e)) throw;
    throw WriteError(e.what());
  }
}

void RunFileWriter::CreateLayout(const std::string& path, const FileMeta& meta, const closed_loop::Model& model,
                                 const std::vector<double>& time, bool compress) {
  (void)path;
  Impl& d = *impl_;
  const hid_t f = d.file.get();
  WriteStringAttribute(f, "schema", kSchema);
  WriteIntAttribute(f, "schema_version", kSchemaVersion);
  WriteStringAttribute(f, "atc_version", ATC_VERSION);
  WriteStringAttribute(f, "git_commit", ATC_GIT_COMMIT);
  WriteStringAttribute(f, "sundials_version", meta.provenance.sundials_version);
  WriteStringAttribute(f, "sundials_build", meta.provenance.sundials_build);
  if (!meta.provenance.law_module.empty()) {
    WriteStringAttribute(f, "law_module", meta.provenance.law_module);
    WriteStringAttribute(f, "law_module_hash", meta.provenance.law_module_hash);
    WriteStringAttribute(f, "law_module_path", meta.provenance.law_module_path);
  }
  WriteStringAttribute(f, "hdf5_version", Hdf5Version());
  WriteStringAttribute(f, "eigen_version", std::to_string(EIGEN_WORLD_VERSION) + "." +
                                               std::to_string(EIGEN_MAJOR_VERSION) + "." +
                                               std::to_string(EIGEN_MINOR_VERSION));
  WriteStringAttribute(f, "created_utc", UtcNow());
  WriteStringAttribute(f, "command_line", meta.command_line);
  WriteIntAttribute(f, "allow_unstable_gains", meta.allow_unstable_gains ? 1 : 0);
  WriteStringAttribute(f, "kind", meta.kind);
  WriteStringAttribute(f, "save", meta.save_trajectories ? "full" : "summary");
  WriteLongLongAttribute(f, "sweep_runs", meta.sweep_runs);
  WriteLongLongAttribute(f, "sweep_seed", static_cast<long long>(meta.sweep_seed));
  WriteStringAttribute(f, "config_hash", meta.config_hash);
  WriteStringAttribute(f, "shard", meta.shard);
  WriteStringAttribute(f, "controller", model.type());
  WriteStringDataset(f, "config", meta.config);
  WriteDoubles(f, "time", time);
  {
    Handle params(H5Gcreate2(f, "parameters", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
                  "creating /parameters");
    for (const closed_loop::Parameter& p : model.true_parameters()) WriteDoubles(params.get(), p.name.c_str(), p.value);
  }
  if (d.trajectories) {
    d.CreateSlices(f, "trajectories", d.block_specs, compress, true, &d.blocks);
    d.CreateSlices(f, "channels", d.channel_specs, compress, false, &d.channels);
  }
  d.row_type = RunRowType();
  d.runs = d.Create(f, "runs", d.row_type.get(), {}, compress, false, 256);
  if (d.F > 0) {
    Handle figures(H5Gcreate2(f, "figures", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /figures");
    WriteNames(figures.get(), "names", model.figures());
    // Never deflated: a table of NaN (runs that stopped at t = 0) would pack ~160:1 in chunks of
    // 256 rows, beyond the 64:1 the readers accept of a table (hdf5_support.h); its 8 B per value
    // are small beside the trajectories.
    d.figures = d.Create(figures.get(), "values", H5T_NATIVE_DOUBLE, {d.F}, false, false, 256);
  }
  if (d.D > 0) {
    Handle sweep(H5Gcreate2(f, "sweep", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /sweep");
    WriteNames(sweep.get(), "draw_names", meta.draw_names);
    d.draws = d.Create(sweep.get(), "draws", H5T_NATIVE_DOUBLE, {d.D}, false, false, 256);  // as /figures/values
  }
}

RunFileWriter::~RunFileWriter() = default;

void RunFileWriter::Append(const RunRow& row, const std::vector<double>& figures, const experiment::SampleLog& log,
                           const std::vector<double>& draws) {
  WriteSamples(log, 0, impl_->N);
  AppendRow(row, figures, draws);
}

void RunFileWriter::WriteSamples(const experiment::SampleLog& log, size_t k0, size_t k1) {
  SilenceHdf5();  // this may be another thread than the constructor's
  Impl& d = *impl_;
  if (!d.extendible && d.count >= d.capacity) throw std::logic_error("RunFileWriter: more runs than expected");
  if (k0 > k1 || k1 > d.N) throw std::logic_error("RunFileWriter: sample range out of bounds");
  if (!d.trajectories || k0 == k1) return;
  if (log.states.empty() && log.channels.empty()) {  // a run without samples: NaN, written a piece at a time
    d.WriteNaN(k0, k1);
    return;
  }
  if (log.state_size != d.state_size || log.channel_size != d.channel_size ||
      log.states.size() != d.N * static_cast<size_t>(d.state_size) ||
      log.channels.size() != d.N * static_cast<size_t>(d.channel_size))
    throw std::logic_error("RunFileWriter: the log is not of this file's model and grid");
  for (size_t i = 0; i < d.blocks.size(); ++i)
    d.WriteSlice(d.blocks[i].get(), d.block_specs[i], log.states.data(), d.state_size, k0, k1);
  for (size_t i = 0; i < d.channels.size(); ++i)
    d.WriteSlice(d.channels[i].get(), d.channel_specs[i], log.channels.data(), d.channel_size, k0, k1);
}

void RunFileWriter::AppendRow(const RunRow& row, const std::vector<double>& figures, const std::vector<double>& draws) {
  SilenceHdf5();
  Impl& d = *impl_;
  if (!d.extendible && d.count >= d.capacity) throw std::logic_error("RunFileWriter: more runs than expected");
  if (draws.size() != d.D) throw std::logic_error("RunFileWriter: wrong number of draws");
  if (figures.size() != d.F) throw std::logic_error("RunFileWriter: wrong number of figures");
  if (d.D > 0) d.WriteRow(d.draws.get(), H5T_NATIVE_DOUBLE, draws.data());
  if (d.F > 0) d.WriteRow(d.figures.get(), H5T_NATIVE_DOUBLE, figures.data());
  d.WriteRow(d.runs.get(), d.row_type.get(), &row);
  ++d.count;
}

void RunFileWriter::WriteStoredRows(size_t dataset, size_t n, const double* data) {
  SilenceHdf5();
  Impl& d = *impl_;
  if (!d.extendible && d.count + n > d.capacity) throw std::logic_error("RunFileWriter: more runs than expected");
  if (!d.trajectories || n == 0) return;
  const size_t B = d.blocks.size();
  if (dataset >= B + d.channels.size()) throw std::logic_error("RunFileWriter: no such trajectory dataset");
  d.WriteRows(dataset < B ? d.blocks[dataset].get() : d.channels[dataset - B].get(), H5T_NATIVE_DOUBLE, n, data);
}

void RunFileWriter::AppendRows(const std::vector<RunRow>& rows, const std::vector<double>& figures,
                               const std::vector<double>& draws) {
  SilenceHdf5();
  Impl& d = *impl_;
  const hsize_t n = rows.size();
  if (!d.extendible && d.count + n > d.capacity) throw std::logic_error("RunFileWriter: more runs than expected");
  if (draws.size() != n * d.D) throw std::logic_error("RunFileWriter: wrong number of draws");
  if (figures.size() != n * d.F) throw std::logic_error("RunFileWriter: wrong number of figures");
  if (d.D > 0) d.WriteRows(d.draws.get(), H5T_NATIVE_DOUBLE, n, draws.data());
  if (d.F > 0) d.WriteRows(d.figures.get(), H5T_NATIVE_DOUBLE, n, figures.data());
  d.WriteRows(d.runs.get(), d.row_type.get(), n, rows.data());
  d.count += n;
}

size_t RunFileWriter::count() const { return impl_->count; }

void RunFileWriter::Close() {
  Impl& d = *impl_;
  d.blocks.clear();
  d.channels.clear();
  d.runs = Handle();
  d.figures = Handle();
  d.draws = Handle();
  d.row_type = Handle();
  const hid_t f = d.file.get();
  if (f < 0) return;
  const herr_t flushed = H5Fflush(f, H5F_SCOPE_GLOBAL);
  d.file = Handle();  // closes
  if (flushed < 0) throw WriteError("HDF5: could not write the file (disk full?)");
}

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::RunSummary& s, const experiment::RunVerdict& v) {
  RunRow r;
  r.run = run;
  CopyString(r.status, sizeof(r.status), s.status);
  // A message longer than the field keeps its beginning (what failed) and its end (why): cut at
  // the field's end, "KEY = 'VALUE': WHY" lost its reason.
  std::string message = s.message;
  if (message.size() >= sizeof(r.message)) {
    constexpr size_t kHead = 64;
    const std::string gap = " [...] ";
    size_t tail = message.size() - (sizeof(r.message) - 1 - kHead - gap.size());
    while (tail < message.size() && (static_cast<unsigned char>(message[tail]) & 0xC0) == 0x80) ++tail;
    size_t head = kHead;
    while (head > 0 && (static_cast<unsigned char>(message[head]) & 0xC0) == 0x80) --head;
    message = message.substr(0, head) + gap + message.substr(tail);
  }
  CopyString(r.message, sizeof(r.message), message);
  r.t_end = s.t_end;
  r.seed = seed;
  r.steps = s.stats.steps;
  r.rhs_evals = s.stats.rhs_evals;
  r.lin_rhs_evals = s.stats.lin_rhs_evals;
  r.jac_evals = s.stats.jac_evals;
  r.err_test_fails = s.stats.err_test_fails;
  r.nonlin_iters = s.stats.nonlin_iters;
  r.nonlin_conv_fails = s.stats.nonlin_conv_fails;
  r.last_step = s.stats.last_step;
  r.wall_time_s = s.wall_time_s;
  r.final_position_error = s.final_position_error;
  r.V0 = s.V0;
  r.V_end = s.V_end;
  r.max_V_increase = s.max_V_increase;
  r.max_V_rate_claimed = s.max_V_rate_claimed;
  r.max_V_rate = v.max_V_rate;
  r.peak_tau = s.peak_tau;
  r.convergence_time = s.convergence_time;
  r.control_effort = s.control_effort;
  r.verified = v.stored();
  CopyString(r.failed_checks, sizeof(r.failed_checks), v.failed_checks);
  r.identity_residual = v.identity_residual;
  r.outside_theory = s.outside_theory ? 1 : 0;
  CopyString(r.method, sizeof(r.method), experiment::MethodWord(s.stats.method));
  return r;
}

}  // namespace atc::io
