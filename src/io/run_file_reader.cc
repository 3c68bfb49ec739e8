// The run-file reader: files of schema atc.run/2 and atc.run/1, every value checked before it is
// read (RunFileReader, ScanRuns, CheckFileMatchesModel).
#include "atc/io/hdf5_file.h"

#include <algorithm>
#include <cstring>
#include <limits>

#include <hdf5.h>

#include "atc/experiment/registry.h"
#include "global_heap.h"
#include "hdf5_support.h"

namespace atc::io {
using namespace detail;

void SetReadDeadlineSeconds(unsigned seconds) { SetDeadline(seconds); }

struct RunFileReader::Impl {
  std::string path;
  Handle file;
  int version = kSchemaVersion;
  FileMeta meta;
  std::map<std::string, std::string> attributes;
  std::vector<double> time;
  std::map<std::string, std::vector<double>> parameters;
  std::vector<RunRow> runs;
  size_t run_count = 0;
  std::vector<double> draws;    // R x D
  std::vector<double> figures;  // R x F
  bool trajectories = false;
  std::vector<closed_loop::Slice> blocks, channels;
  int state_size = 0, channel_size = 0;
  std::vector<Handle> block_ds, channel_ds;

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
      RequireStored(h.get(), name);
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

  /// Reads row `slot` of each slice's dataset into a row-major N x width array.
  void ReadSlices(size_t slot, const std::vector<closed_loop::Slice>& slices, const std::vector<Handle>& ds, int width,
                  double* data, const char* group) const {
    const hsize_t N = time.size();
    for (size_t i = 0; i < slices.size(); ++i) {
      const hid_t h = ds[i].get();
      const std::vector<hsize_t> dims = Dims(h);
      Handle filespace(H5Dget_space(h), H5Sclose, "H5Dget_space");
      std::vector<hsize_t> start(dims.size(), 0), count = dims;
      start[0] = slot;
      count[0] = 1;
      Check(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr),
            "H5Sselect_hyperslab");
      const hsize_t mdims[2] = {N, static_cast<hsize_t>(width)};
      const hsize_t mstart[2] = {0, static_cast<hsize_t>(slices[i].offset)};
      const hsize_t mcount[2] = {N, static_cast<hsize_t>(slices[i].size)};
      Handle mem(H5Screate_simple(2, mdims, nullptr), H5Sclose, "H5Screate_simple");
      Check(H5Sselect_hyperslab(mem.get(), H5S_SELECT_SET, mstart, nullptr, mcount, nullptr), "H5Sselect_hyperslab");
      if (N > 0 && H5Dread(h, H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, data) < 0)
        throw FileError("'" + path + "': reading " + group + "/" + slices[i].name + " failed (damaged or truncated file?)");
    }
  }
};

RunFileReader::RunFileReader(const std::string& path, bool read_rows) : impl_(std::make_unique<Impl>()) {
  SilenceHdf5();
  Impl& d = *impl_;
  d.path = path;
  if (access(path.c_str(), R_OK) != 0) throw FileError("'" + path + "': cannot read it");
  if (H5Fis_hdf5(path.c_str()) <= 0) throw FileError("'" + path + "' is not an HDF5 file (or is truncated)");
  ReadDeadline deadline(path);
  try {
    d.file = Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, SmallMetadataCache().get()), H5Fclose, "opening the file");
    const hid_t f = d.file.get();
    CheckAttributeMessages(f, "the root group");
    const std::string schema = ReadStringAttribute(f, "schema", "");
    if (schema.empty()) throw FileError("not an atc file (no 'schema' attribute)");
    if (schema == kSchemaV1) d.version = 1;
    else if (schema == kSchemaV2) d.version = 2;
    else if (schema != kSchema)
      throw FileError("schema is '" + schema + "', expected '" + kSchema + "', '" + kSchemaV2 + "' or '" + kSchemaV1 + "'");
    for (const char* name : {"schema", "atc_version", "git_commit", "sundials_version", "sundials_build", "hdf5_version",
                             "eigen_version", "created_utc", "command_line", "kind", "save", "config_hash",
                             "shard", "controller"})
      if (H5Aexists(f, name) > 0) d.attributes[name] = ReadStringAttribute(f, name, "");
    FileMeta& m = d.meta;
    m.kind = ReadStringAttribute(f, "kind", "run");
    m.command_line = ReadStringAttribute(f, "command_line", "");
    m.save_trajectories = ReadStringAttribute(f, "save", "full") == "full";
    m.allow_unstable_gains = ReadIntAttribute(f, "allow_unstable_gains", 0) != 0;
    m.sweep_runs = ReadIntAttribute(f, "sweep_runs", 0);
    m.sweep_seed = static_cast<uint64_t>(ReadIntAttribute(f, "sweep_seed", 0));
    if (m.kind != "run" && m.kind != "sweep" && m.kind != "shard" && m.kind != "batch")
      throw FileError("attribute 'kind' is '" + m.kind.substr(0, 40) + "', expected run, sweep, shard or batch");
    if (H5Aexists(f, "save") > 0) {
      const std::string save = ReadStringAttribute(f, "save", "");
      if (save != "full" && save != "summary")
        throw FileError("attribute 'save' is '" + save.substr(0, 40) + "', expected full or summary");
    }
    if (m.allow_unstable_gains != (ReadIntAttribute(f, "allow_unstable_gains", 0) == 1))
      throw FileError("attribute 'allow_unstable_gains' must be 0 or 1");
    m.config_hash = ReadStringAttribute(f, "config_hash", "");
    m.shard = ReadStringAttribute(f, "shard", "");
    m.provenance.sundials_version = ReadStringAttribute(f, "sundials_version", "");
    m.provenance.sundials_build = ReadStringAttribute(f, "sundials_build", "");
    m.controller = d.version == 1 ? "yih_wu_2020" : ReadStringAttribute(f, "controller", "");
    if (m.controller.empty()) throw FileError("missing attribute 'controller'");
    if (!Exists(f, "config")) throw FileError("missing dataset 'config'");
    {
      Handle ds(OpenStoredDataset(f, "config"), H5Dclose, "opening config");
      m.config = ReadStringValue(ds.get(), false, "dataset '/config'");
      // An empty /config would replay the built-in defaults as if they were the file's.
      if (m.config.find_first_not_of(" \t\r\n") == std::string::npos)
        throw FileError("dataset '/config' is empty (expected the resolved configuration as INI text)");
    }
    std::vector<hsize_t> dt;
    {
      Handle t(OpenStoredDataset(f, "time"), H5Dclose, "opening time");
      const std::vector<hsize_t> shape = Dims(t.get());
      if (shape.size() != 1) throw FileError("dataset 'time' has the wrong shape");
      if (shape[0] > kMaxSamples)
        throw FileError("dataset '/time' declares " + std::to_string(shape[0]) + " samples, at most " +
                        std::to_string(kMaxSamples) + " (output.rate_hz * solver.t_final <= 1e7)");
    }
    d.time = ReadAllDoubles(f, "time", &dt);
    if (dt.size() != 1) throw FileError("dataset 'time' has the wrong shape");
    for (const auto& [name, n] : std::vector<std::pair<const char*, hsize_t>>{{"theta_d", 5}, {"theta_k", 4}}) {
      std::vector<hsize_t> dims;
      d.parameters[name] = ReadAllDoubles(f, std::string("parameters/") + name, &dims);
      if (dims != std::vector<hsize_t>{n})
        throw FileError("/parameters/" + std::string(name) + " must have shape (" + std::to_string(n) + ")");
    }

    if (!Exists(f, "runs")) throw FileError("missing dataset 'runs'");
    Handle ds(OpenStoredDataset(f, "runs"), H5Dclose, "opening runs");
    const std::vector<hsize_t> rdims = Dims(ds.get());
    if (rdims.size() != 1) throw FileError("dataset 'runs' has the wrong shape");
    RequireStored(ds.get(), "runs");
    d.run_count = rdims[0];
    Handle type = RunRowType(d.version);
    {
      Handle stored(H5Dget_type(ds.get()), H5Tclose, "reading the type of runs");
      if (H5Tget_class(stored.get()) != H5T_COMPOUND) throw FileError("dataset 'runs' is not a table");
      std::vector<std::string> wanted;
      for (int i = 0; i < H5Tget_nmembers(type.get()); ++i) {
        char* name = H5Tget_member_name(type.get(), static_cast<unsigned>(i));
        wanted.push_back(name ? name : "");
        H5free_memory(name);
      }
      if (d.version == 1) wanted.insert(wanted.end(), V1Figures().begin(), V1Figures().end());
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
                          std::to_string(off) + ") lies outside its " + std::to_string(row) + "-byte row (damaged or crafted file?)");
      }
      for (const std::string& member : wanted) {
        const int j = H5Tget_member_index(stored.get(), member.c_str());
        if (j < 0) throw FileError("dataset 'runs' has no field '" + member + "' (another layout or version?)");
        const int i = H5Tget_member_index(type.get(), member.c_str());
        const H5T_class_t want = i >= 0 ? H5Tget_member_class(type.get(), static_cast<unsigned>(i)) : H5T_FLOAT;
        const H5T_class_t got = H5Tget_member_class(stored.get(), static_cast<unsigned>(j));
        if (got != want)
          throw FileError("field '" + member + "' of dataset 'runs' is " + ClassName(got) + ", expected " +
                          ClassName(want));
      }
    }
    if (d.version == 1) m.figure_names = V1Figures();
    else if (Exists(f, "figures")) m.figure_names = ReadNames(f, "figures/names", 64);
    const size_t R = d.run_count, F = m.figure_names.size();
    if (read_rows) {
      deadline.Pause();  // the rows are data (fixed-size, no heap), as many as the file holds
      d.runs.assign(R, RunRow{});
      if (d.version == 1)
        for (RunRow& r : d.runs) r.max_V_rate = std::numeric_limits<double>::quiet_NaN();
      if (R > 0)
        Check(H5Dread(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, d.runs.data()),
              "reading runs (damaged or truncated file?)");
      for (RunRow& row : d.runs) Terminate(row);
      d.figures.assign(R * F, std::numeric_limits<double>::quiet_NaN());
      if (d.version == 1 && R > 0) {
        Handle ft = V1FigureType();
        Check(H5Dread(ds.get(), ft.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, d.figures.data()),
              "reading runs (damaged or truncated file?)");
      }
      deadline.Resume();
    }
    if (d.version >= 2 && F > 0) {
      std::vector<hsize_t> fd;
      {
        Handle fv(OpenStoredDataset(f, "figures/values"), H5Dclose, "opening /figures/values");
        RequireFloat(fv.get(), "figures/values");
        RequireStored(fv.get(), "figures/values");
        fd = Dims(fv.get());
      }
      if (fd.size() != 2 || fd[0] != R || fd[1] != F) throw FileError("/figures/values has the wrong shape");
      if (read_rows && R > 0) d.figures = ReadAllDoubles(f, "figures/values");
    }
    // The sweep a file says it belongs to must be able to hold its runs.
    const bool whole = m.kind == "sweep" || m.kind == "run";
    if (m.sweep_runs < 0 || m.sweep_runs > experiment::kMaxRuns ||
        (m.kind == "sweep" && static_cast<size_t>(m.sweep_runs) != R) ||
        (!whole && static_cast<size_t>(m.sweep_runs) < R))
      throw FileError("attribute sweep_runs = " + std::to_string(m.sweep_runs) + " does not fit the " +
                      std::to_string(R) + " runs the file holds (kind " + m.kind + ")");

    if (Exists(f, "sweep")) {
      m.draw_names = ReadNames(f, "sweep/draw_names");
      if (!Exists(f, "sweep/draws")) throw FileError("missing dataset 'sweep/draws'");
      Handle dr(OpenStoredDataset(f, "sweep/draws"), H5Dclose, "opening /sweep/draws");
      RequireFloat(dr.get(), "sweep/draws");
      RequireStored(dr.get(), "sweep/draws");
      const std::vector<hsize_t> dd = Dims(dr.get());
      if (dd.size() != 2 || dd[0] != R || dd[1] != m.draw_names.size())
        throw FileError("/sweep/draws has the wrong shape");
      if (read_rows) d.draws = ReadAllDoubles(f, "sweep/draws");
    }

    d.trajectories = Exists(f, "trajectories");
    if (m.save_trajectories && !d.trajectories) throw FileError("missing group 'trajectories'");
    if (d.trajectories) {
      std::vector<std::string> block_sets, channel_sets;
      if (d.version == 1) {
        V1Layout(&d.blocks, &d.channels, &channel_sets);
        for (const closed_loop::Slice& b : d.blocks) block_sets.push_back("trajectories/" + b.name);
      } else {
        for (const auto& [group, slices, sets] :
             {std::make_tuple("trajectories", &d.blocks, &block_sets), std::make_tuple("channels", &d.channels, &channel_sets)}) {
          if (!Exists(f, group)) throw FileError(std::string("missing group '") + group + "'");
          Handle g(H5Gopen2(f, group, H5P_DEFAULT), H5Gclose, std::string("opening /") + group);
          for (const std::string& name : ReadNamesAttribute(g.get(), std::string("/") + group)) {
            if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..")
              throw FileError(std::string("/") + group + " names a dataset '" + name + "'");
            slices->push_back({name, 0, 0, "", 1.0});
            sets->push_back(std::string(group) + "/" + name);
          }
        }
      }
      d.OpenSlices(f, block_sets, &d.blocks, &d.block_ds, &d.state_size);
      d.OpenSlices(f, channel_sets, &d.channels, &d.channel_ds, &d.channel_size);
    }
  } catch (const FileError& e) {
    throw FileError("'" + path + "': " + e.what());
  }
}

RunFileReader::~RunFileReader() = default;
const std::string& RunFileReader::path() const { return impl_->path; }
const FileMeta& RunFileReader::meta() const { return impl_->meta; }
const std::map<std::string, std::string>& RunFileReader::attributes() const { return impl_->attributes; }
const std::vector<double>& RunFileReader::time() const { return impl_->time; }
const std::vector<double>& RunFileReader::parameter(const std::string& name) const {
  const auto it = impl_->parameters.find(name);
  if (it == impl_->parameters.end()) throw FileError("'" + impl_->path + "' has no /parameters/" + name);
  return it->second;
}
int RunFileReader::schema_version() const { return impl_->version; }
const std::vector<closed_loop::Slice>& RunFileReader::blocks() const { return impl_->blocks; }
const std::vector<closed_loop::Slice>& RunFileReader::channels() const { return impl_->channels; }
const std::vector<RunRow>& RunFileReader::runs() const { return impl_->runs; }
bool RunFileReader::has_trajectories() const { return impl_->trajectories; }
size_t RunFileReader::run_count() const { return impl_->run_count; }

void ScanRuns(const std::string& path,
              const std::function<void(const RunRow&, const std::vector<double>& figures)>& fn) {
  const RunFileReader r(path, false);  // checks the file
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, SmallMetadataCache().get()), H5Fclose, "opening '" + path + "'");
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
          "'" + path + "': reading runs (damaged or truncated file?)");
    if (v1) {
      Check(H5Dread(ds.get(), v1_figures.get(), mem.get(), filespace.get(), H5P_DEFAULT, figs.data()),
            "'" + path + "': reading runs (damaged or truncated file?)");
    } else if (F > 0) {
      Handle fspace(H5Dget_space(fig_ds.get()), H5Sclose, "H5Dget_space");
      const hsize_t fstart[2] = {start, 0}, fcount[2] = {count, F};
      Check(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, fstart, nullptr, fcount, nullptr), "H5Sselect_hyperslab");
      Handle fmem(H5Screate_simple(2, fcount, nullptr), H5Sclose, "H5Screate_simple");
      Check(H5Dread(fig_ds.get(), H5T_NATIVE_DOUBLE, fmem.get(), fspace.get(), H5P_DEFAULT, figs.data()),
            "'" + path + "': reading /figures/values (damaged or truncated file?)");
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
  if (!d.trajectories) throw FileError("'" + d.path + "' holds no trajectories (save = summary)");
  if (slot >= d.run_count) throw std::out_of_range("RunFileReader::ReadSamples");
  out->Resize(static_cast<int>(d.time.size()), d.state_size, d.channel_size);
  d.ReadSlices(slot, d.blocks, d.block_ds, d.state_size, out->states.data(), "trajectories");
  d.ReadSlices(slot, d.channels, d.channel_ds, d.channel_size, out->channels.data(), d.version == 1 ? "trajectories" : "channels");
}

void CheckFileMatchesModel(const RunFileReader& in, const closed_loop::Model& model) {
  auto same = [](const std::vector<closed_loop::Slice>& a, const std::vector<closed_loop::Slice>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i)
      if (a[i].name != b[i].name || a[i].size != b[i].size || a[i].offset != b[i].offset) return false;
    return true;
  };
  const std::string& path = in.path();
  if (in.meta().controller != model.type())
    throw FileError("'" + path + "': its runs are of controller " + in.meta().controller + " but its /config says " +
                    model.type());
  if (in.has_trajectories() && (!same(in.blocks(), model.blocks()) || !same(in.channels(), model.channels())))
    throw FileError("'" + path + "': its stored blocks and channels are not those of controller.type = " + model.type());
  if (in.meta().figure_names != model.figures())
    throw FileError("'" + path + "': its /figures/names are not those of controller.type = " + model.type());
}

std::string Hdf5Version() {
  unsigned maj = 0, min = 0, rel = 0;
  H5get_libversion(&maj, &min, &rel);
  return std::to_string(maj) + "." + std::to_string(min) + "." + std::to_string(rel);
}

}  // namespace atc::io
