#include "atc/io/hdf5_file.h"

#include <fcntl.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <functional>

#include <Eigen/Core>
#include <hdf5.h>

#include "atc/version.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::io {
namespace {

/// Owns one HDF5 identifier and closes it with the right function.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t), const std::string& what) : id_(id), close_(close) {
    if (id_ < 0) throw FileError("HDF5: " + what + " failed");
  }
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    std::swap(id_, o.id_);
    std::swap(close_, o.close_);
    return *this;
  }
  ~Handle() { Close(); }
  void Close() {
    if (id_ >= 0 && close_) close_(id_);
    id_ = -1;
  }
  hid_t get() const { return id_; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

void Check(herr_t status, const std::string& what) {
  if (status < 0) throw FileError("HDF5: " + what + " failed");
}

/// HDF5 prints its error stack to stderr by default; this library reports errors itself.
void SilenceHdf5() {
  static const bool done = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)done;
}

Handle StringType(size_t fixed = 0) {
  Handle t(H5Tcopy(H5T_C_S1), H5Tclose, "H5Tcopy");
  Check(H5Tset_size(t.get(), fixed ? fixed : H5T_VARIABLE), "H5Tset_size");
  Check(H5Tset_cset(t.get(), H5T_CSET_UTF8), "H5Tset_cset");
  if (fixed) Check(H5Tset_strpad(t.get(), H5T_STR_NULLPAD), "H5Tset_strpad");
  return t;
}

void WriteStringAttribute(hid_t obj, const char* name, const std::string& value) {
  Handle type = StringType();
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  const char* p = value.c_str();
  Check(H5Awrite(attr.get(), type.get(), &p), std::string("writing attribute ") + name);
}

void WriteIntAttribute(hid_t obj, const char* name, long value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_LONG, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  Check(H5Awrite(attr.get(), H5T_NATIVE_LONG, &value), std::string("writing attribute ") + name);
}

void WriteStringDataset(hid_t loc, const char* name, const std::string& value) {
  Handle type = StringType();
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle ds(H5Dcreate2(loc, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
            H5Dclose, std::string("creating ") + name);
  const char* p = value.c_str();
  Check(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &p), std::string("writing ") + name);
}

/// A float64 dataset of the given shape; chunked and compressed when chunk is given.
Handle CreateDoubleDataset(hid_t loc, const char* name, const std::vector<hsize_t>& shape,
                           const std::vector<hsize_t>& chunk) {
  Handle space(H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr), H5Sclose,
               "H5Screate_simple");
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate");
  if (!chunk.empty()) {
    Check(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), "H5Pset_chunk");
    Check(H5Pset_shuffle(dcpl.get()), "H5Pset_shuffle");
    Check(H5Pset_deflate(dcpl.get(), 4), "H5Pset_deflate");
  }
  return Handle(H5Dcreate2(loc, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
                H5Dclose, std::string("creating ") + name);
}

void WriteDoubles(hid_t loc, const char* name, const std::vector<double>& v) {
  Handle ds = CreateDoubleDataset(loc, name, {v.size()}, {});
  Check(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()),
        std::string("writing ") + name);
}

Handle RunRowType() {
  Handle t(H5Tcreate(H5T_COMPOUND, sizeof(RunRow)), H5Tclose, "H5Tcreate");
  Handle status = StringType(sizeof(RunRow::status));
  Handle message = StringType(sizeof(RunRow::message));
  const hsize_t five = 5, four = 4;
  Handle a5(H5Tarray_create2(H5T_NATIVE_DOUBLE, 1, &five), H5Tclose, "H5Tarray_create2");
  Handle a4(H5Tarray_create2(H5T_NATIVE_DOUBLE, 1, &four), H5Tclose, "H5Tarray_create2");
  hid_t id = t.get();
#define ATC_FIELD(NAME, TYPE) Check(H5Tinsert(id, #NAME, HOFFSET(RunRow, NAME), TYPE), "H5Tinsert " #NAME)
  ATC_FIELD(run, H5T_NATIVE_INT64);
  ATC_FIELD(status, status.get());
  ATC_FIELD(message, message.get());
  ATC_FIELD(t_end, H5T_NATIVE_DOUBLE);
  ATC_FIELD(seed, H5T_NATIVE_UINT64);
  ATC_FIELD(theta_d_hat0, a5.get());
  ATC_FIELD(theta_k_hat0, a4.get());
  ATC_FIELD(steps, H5T_NATIVE_INT64);
  ATC_FIELD(rhs_evals, H5T_NATIVE_INT64);
  ATC_FIELD(lin_rhs_evals, H5T_NATIVE_INT64);
  ATC_FIELD(jac_evals, H5T_NATIVE_INT64);
  ATC_FIELD(err_test_fails, H5T_NATIVE_INT64);
  ATC_FIELD(nonlin_iters, H5T_NATIVE_INT64);
  ATC_FIELD(nonlin_conv_fails, H5T_NATIVE_INT64);
  ATC_FIELD(last_step, H5T_NATIVE_DOUBLE);
  ATC_FIELD(wall_time_s, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_e_x, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_position_error, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_x_tilde, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_theta_k_rel_error, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_theta_d_rel_error, H5T_NATIVE_DOUBLE);
  ATC_FIELD(V0, H5T_NATIVE_DOUBLE);
  ATC_FIELD(V_end, H5T_NATIVE_DOUBLE);
  ATC_FIELD(max_V_increase, H5T_NATIVE_DOUBLE);
  ATC_FIELD(max_Vdot, H5T_NATIVE_DOUBLE);
  ATC_FIELD(peak_tau, H5T_NATIVE_DOUBLE);
  ATC_FIELD(min_det_ratio, H5T_NATIVE_DOUBLE);
#undef ATC_FIELD
  return t;
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string Folder(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

void CopyString(char* dst, size_t n, const std::string& src) {
  std::memset(dst, 0, n);
  std::memcpy(dst, src.data(), std::min(n - 1, src.size()));
}

/// The per-run datasets: name, components per sample, and where each run keeps them.
struct Field {
  const char* name;
  int k;  // 0: scalar per sample
  const std::vector<double> experiment::Trajectory::*member;
};
const Field kFields[] = {
    {"q", 2, &experiment::Trajectory::q},
    {"qdot", 2, &experiment::Trajectory::qdot},
    {"x", 2, &experiment::Trajectory::x},
    {"x_hat", 2, &experiment::Trajectory::x_hat},
    {"x_d", 2, &experiment::Trajectory::x_d},
    {"xdot", 2, &experiment::Trajectory::xdot},
    {"x_hat_dot", 2, &experiment::Trajectory::x_hat_dot},
    {"x_d_dot", 2, &experiment::Trajectory::x_d_dot},
    {"tau", 2, &experiment::Trajectory::tau},
    {"theta_d_hat", 5, &experiment::Trajectory::theta_d_hat},
    {"theta_k_hat", 4, &experiment::Trajectory::theta_k_hat},
    {"V", 0, &experiment::Trajectory::V},
    {"Vdot", 0, &experiment::Trajectory::Vdot},
    {"det_J_hat", 0, &experiment::Trajectory::det_J_hat},
};

void WriteContents(hid_t file, const experiment::Config& cfg,
                   const std::vector<const experiment::RunResult*>& runs, const WriteOptions& opt) {
  WriteStringAttribute(file, "schema", kSchema);
  WriteIntAttribute(file, "schema_version", kSchemaVersion);
  WriteStringAttribute(file, "atc_version", ATC_VERSION);
  WriteStringAttribute(file, "git_commit", ATC_GIT_COMMIT);
  WriteStringAttribute(file, "sundials_version", solver::CvodeIntegrator::SundialsVersion());
  WriteStringAttribute(file, "hdf5_version", Hdf5Version());
  WriteStringAttribute(file, "eigen_version", std::to_string(EIGEN_WORLD_VERSION) + "." +
                                                  std::to_string(EIGEN_MAJOR_VERSION) + "." +
                                                  std::to_string(EIGEN_MINOR_VERSION));
  WriteStringAttribute(file, "created_utc", UtcNow());
  WriteStringAttribute(file, "command_line", opt.command_line);
  WriteIntAttribute(file, "allow_unstable_gains", cfg.allow_unstable_gains ? 1 : 0);
  WriteStringDataset(file, "config", experiment::ToIni(cfg));

  const std::vector<double>& time = runs.front()->time;
  WriteDoubles(file, "time", time);
  {
    Handle params(H5Gcreate2(file, "parameters", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
                  "creating /parameters");
    const model::Vec5<double> td = model::DynamicParameters(cfg.robot);
    const camera::Vec4<double> tk = camera::KinematicParameters(cfg.camera, cfg.robot.l1, cfg.robot.l2);
    WriteDoubles(params.get(), "theta_d", std::vector<double>(td.data(), td.data() + 5));
    WriteDoubles(params.get(), "theta_k", std::vector<double>(tk.data(), tk.data() + 4));
  }

  const hsize_t R = runs.size(), N = time.size();
  Handle traj(H5Gcreate2(file, "trajectories", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
              "creating /trajectories");
  for (const Field& f : kFields) {
    std::vector<hsize_t> shape{R, N}, chunk{1, std::min<hsize_t>(N, 4096)};
    if (f.k > 0) {
      shape.push_back(f.k);
      chunk.push_back(f.k);
    }
    Handle ds = CreateDoubleDataset(traj.get(), f.name, shape, chunk);
    Handle filespace(H5Dget_space(ds.get()), H5Sclose, "H5Dget_space");
    for (hsize_t r = 0; r < R; ++r) {
      const std::vector<double>& v = runs[r]->traj.*(f.member);
      if (v.size() != N * std::max(f.k, 1)) throw std::logic_error(std::string("wrong size of ") + f.name);
      std::vector<hsize_t> start{r, 0}, count{1, N};
      if (f.k > 0) {
        start.push_back(0);
        count.push_back(f.k);
      }
      Check(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr),
            "H5Sselect_hyperslab");
      Handle mem(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose,
                 "H5Screate_simple");
      Check(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, v.data()),
            std::string("writing ") + f.name);
    }
  }

  std::vector<RunRow> rows;
  for (size_t r = 0; r < runs.size(); ++r) rows.push_back(MakeRunRow(static_cast<int64_t>(r), 0, cfg, runs[r]->summary));
  Handle type = RunRowType();
  Handle space(H5Screate_simple(1, &R, nullptr), H5Sclose, "H5Screate_simple");
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate");
  const hsize_t chunk = std::min<hsize_t>(R, 1024);
  Check(H5Pset_chunk(dcpl.get(), 1, &chunk), "H5Pset_chunk");
  Check(H5Pset_deflate(dcpl.get(), 4), "H5Pset_deflate");
  Handle ds(H5Dcreate2(file, "runs", type.get(), space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose,
            "creating /runs");
  Check(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, rows.data()), "writing /runs");
}

// ---- reading

bool Exists(hid_t loc, const char* path) { return H5Lexists(loc, path, H5P_DEFAULT) > 0; }

std::string ReadStringValue(hid_t obj, bool attribute) {
  Handle type(attribute ? H5Aget_type(obj) : H5Dget_type(obj), H5Tclose, "reading a type");
  if (H5Tget_class(type.get()) != H5T_STRING) throw FileError("expected a string");
  Handle mem = StringType();
  char* p = nullptr;
  if (H5Tis_variable_str(type.get()) > 0) {
    Check(attribute ? H5Aread(obj, mem.get(), &p) : H5Dread(obj, mem.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &p),
          "reading a string");
    std::string out = p ? p : "";
    H5free_memory(p);
    return out;
  }
  const size_t n = H5Tget_size(type.get());
  std::string buf(n, '\0');
  Check(attribute ? H5Aread(obj, type.get(), buf.data())
                  : H5Dread(obj, type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()),
        "reading a string");
  return std::string(buf.c_str());
}

Dataset ReadDoubles(hid_t loc, const std::string& name) {
  if (!Exists(loc, name.c_str())) throw FileError("missing dataset '" + name + "'");
  Handle ds(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose, "opening " + name);
  Handle space(H5Dget_space(ds.get()), H5Sclose, "H5Dget_space");
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0 || rank > 3) throw FileError("dataset '" + name + "' has an unexpected rank");
  std::vector<hsize_t> dims(rank);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  Dataset d;
  size_t n = 1;
  for (hsize_t x : dims) {
    d.shape.push_back(x);
    n *= x;
  }
  d.data.resize(n);
  if (n > 0)
    Check(H5Dread(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, d.data.data()),
          "reading " + name + " (damaged or truncated file?)");
  return d;
}

}  // namespace

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::Config& cfg, const experiment::RunSummary& s) {
  RunRow r;
  r.run = run;
  CopyString(r.status, sizeof(r.status), s.status);
  CopyString(r.message, sizeof(r.message), s.message);
  r.t_end = s.t_end;
  r.seed = seed;
  for (int i = 0; i < 5; ++i) r.theta_d_hat0[i] = cfg.initial.theta_d_hat[i];
  for (int i = 0; i < 4; ++i) r.theta_k_hat0[i] = cfg.initial.theta_k_hat[i];
  r.steps = s.stats.steps;
  r.rhs_evals = s.stats.rhs_evals;
  r.lin_rhs_evals = s.stats.lin_rhs_evals;
  r.jac_evals = s.stats.jac_evals;
  r.err_test_fails = s.stats.err_test_fails;
  r.nonlin_iters = s.stats.nonlin_iters;
  r.nonlin_conv_fails = s.stats.nonlin_conv_fails;
  r.last_step = s.stats.last_step;
  r.wall_time_s = s.wall_time_s;
  r.final_e_x = s.final_e_x;
  r.final_position_error = s.final_position_error;
  r.final_x_tilde = s.final_x_tilde;
  r.final_theta_k_rel_error = s.final_theta_k_rel_error;
  r.final_theta_d_rel_error = s.final_theta_d_rel_error;
  r.V0 = s.V0;
  r.V_end = s.V_end;
  r.max_V_increase = s.max_V_increase;
  r.max_Vdot = s.max_Vdot;
  r.peak_tau = s.peak_tau;
  r.min_det_ratio = s.min_det_ratio;
  return r;
}

void CheckOutputPath(const std::string& path, bool force) {
  if (path.empty()) throw FileError("--output: a file name is required");
  const std::string folder = Folder(path);
  struct stat st {};
  if (stat(folder.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw FileError("--output '" + path + "': folder '" + folder + "' does not exist");
  if (access(folder.c_str(), W_OK) != 0)
    throw FileError("--output '" + path + "': folder '" + folder + "' is not writable");
  if (stat(path.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) throw FileError("--output '" + path + "' is a folder");
    if (!force) throw FileError("--output '" + path + "' exists already; pass --force to replace it");
  }
}

void WriteRunFile(const std::string& path, const experiment::Config& cfg,
                  const std::vector<const experiment::RunResult*>& runs, const WriteOptions& opt) {
  SilenceHdf5();
  if (runs.empty()) throw std::logic_error("WriteRunFile: no runs");
  CheckOutputPath(path, opt.force);
  const std::string tmp = path + ".tmp-" + std::to_string(getpid());
  try {
    Handle file(H5Fcreate(tmp.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT), H5Fclose,
                "creating '" + tmp + "'");
    WriteContents(file.get(), cfg, runs, opt);
    Check(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), "flushing '" + tmp + "'");
    if (H5Fclose(file.get()) < 0) {
      file = Handle();
      throw FileError("HDF5: closing '" + tmp + "' failed (disk full?)");
    }
    file = Handle();  // closed above; forget it
  } catch (...) {
    ::unlink(tmp.c_str());
    throw;
  }
  // Publish the finished file. Without --force, never replace a file that appeared meanwhile.
  const int rc = opt.force ? ::rename(tmp.c_str(), path.c_str())
                           : ::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE);
  if (rc != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw FileError("--output '" + path + "': cannot create it (" + std::strerror(err) + ")");
  }
}

RunFile ReadRunFile(const std::string& path) {
  SilenceHdf5();
  if (access(path.c_str(), R_OK) != 0) throw FileError("'" + path + "': cannot read it");
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw FileError("'" + path + "' is not an HDF5 file (or is truncated)");
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, "opening '" + path + "'");
  RunFile f;
  try {
    if (H5Aexists(file.get(), "schema") <= 0) throw FileError("no 'schema' attribute");
    {
      Handle a(H5Aopen(file.get(), "schema", H5P_DEFAULT), H5Aclose, "opening attribute schema");
      const std::string schema = ReadStringValue(a.get(), true);
      if (schema != kSchema) throw FileError("schema is '" + schema + "', expected '" + kSchema + "'");
    }
    for (const char* name : {"schema", "atc_version", "git_commit", "sundials_version", "hdf5_version",
                             "eigen_version", "created_utc", "command_line"}) {
      if (H5Aexists(file.get(), name) <= 0) continue;
      Handle a(H5Aopen(file.get(), name, H5P_DEFAULT), H5Aclose, std::string("opening attribute ") + name);
      f.attributes[name] = ReadStringValue(a.get(), true);
    }
    if (!Exists(file.get(), "config")) throw FileError("missing dataset 'config'");
    {
      Handle ds(H5Dopen2(file.get(), "config", H5P_DEFAULT), H5Dclose, "opening config");
      f.config = ReadStringValue(ds.get(), false);
    }
    f.time = ReadDoubles(file.get(), "time").data;
    f.theta_d = ReadDoubles(file.get(), "parameters/theta_d").data;
    f.theta_k = ReadDoubles(file.get(), "parameters/theta_k").data;
    for (const Field& fl : kFields) {
      Dataset d = ReadDoubles(file.get(), std::string("trajectories/") + fl.name);
      const size_t rank = fl.k > 0 ? 3 : 2;
      if (d.shape.size() != rank || d.shape[1] != f.time.size() || (fl.k > 0 && d.shape[2] != size_t(fl.k)))
        throw FileError(std::string("dataset 'trajectories/") + fl.name + "' has the wrong shape");
      f.trajectories[fl.name] = std::move(d);
    }
    if (!Exists(file.get(), "runs")) throw FileError("missing dataset 'runs'");
    Handle ds(H5Dopen2(file.get(), "runs", H5P_DEFAULT), H5Dclose, "opening runs");
    Handle space(H5Dget_space(ds.get()), H5Sclose, "H5Dget_space");
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    f.runs.resize(static_cast<size_t>(std::max<hssize_t>(n, 0)));
    Handle type = RunRowType();
    if (n > 0) Check(H5Dread(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, f.runs.data()), "reading runs");
    if (f.runs.size() != f.trajectories["V"].shape[0])
      throw FileError("/runs and /trajectories disagree on the number of runs");
  } catch (const FileError& e) {
    throw FileError("'" + path + "': " + e.what());
  }
  return f;
}

std::string Hdf5Version() {
  unsigned maj = 0, min = 0, rel = 0;
  H5get_libversion(&maj, &min, &rel);
  return std::to_string(maj) + "." + std::to_string(min) + "." + std::to_string(rel);
}

}  // namespace atc::io
