#include "atc/io/hdf5_file.h"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <functional>
#include <limits>
#include <thread>
#include <tuple>

#include <Eigen/Core>
#include <hdf5.h>

#include "atc/version.h"
#include "atc/experiment/registry.h"
#include "atc/solver/cvode_integrator.h"
#include "global_heap.h"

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

/// Writing an output: a failure is the machine's (disk full, I/O error), not the input's.
void CheckWrite(herr_t status, const std::string& what) {
  if (status < 0) throw WriteError("HDF5: " + what + " failed");
}

/// HDF5 prints its error stack to stderr by default; this library reports errors itself. The
/// setting is per thread in Debian's thread-safe HDF5, so every thread that calls HDF5 runs
/// this. HDF5's own atexit clean-up is turned off: after a failed write (disk full) it would
/// close the half-written file at exit and crash there.
void SilenceHdf5() {
  static const bool once = [] {
    H5dont_atexit();
    return true;
  }();
  (void)once;
  thread_local bool done = false;
  if (!done) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    done = true;
  }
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

/// A transfer property list with a small type-conversion buffer, for writing variable-length
/// strings: HDF5's default allocates and zeroes 1 MiB of conversion and background buffer for
/// every such write (in perf, 0.4 ms of the 1.2 ms it took to create a run file).
Handle SmallConversionBuffer() {
  Handle dxpl(H5Pcreate(H5P_DATASET_XFER), H5Pclose, "H5Pcreate");
  Check(H5Pset_buffer(dxpl.get(), 4096, nullptr, nullptr), "H5Pset_buffer");
  return dxpl;
}

void WriteStringDataset(hid_t loc, const char* name, const std::string& value) {
  Handle type = StringType();
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle ds(H5Dcreate2(loc, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
            H5Dclose, std::string("creating ") + name);
  const char* p = value.c_str();
  Handle dxpl = SmallConversionBuffer();
  Check(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, dxpl.get(), &p), std::string("writing ") + name);
}

/// Writes v as a contiguous 1-D float64 dataset. It is written whole right after creation, so
/// HDF5's fill pass (which would write the dataset twice) is turned off.
void WriteDoubles(hid_t loc, const char* name, const std::vector<double>& v) {
  const hsize_t n = v.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate");
  Check(H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER), "H5Pset_fill_time");
  Handle ds(H5Dcreate2(loc, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  Check(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()),
        std::string("writing ") + name);
}

/// Writes `names` as a 1-D dataset of variable-length strings.
void WriteNames(hid_t loc, const char* name, const std::vector<std::string>& names) {
  Handle type = StringType();
  const hsize_t n = names.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle ds(H5Dcreate2(loc, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  std::vector<const char*> p;
  for (const std::string& s : names) p.push_back(s.c_str());
  Handle dxpl = SmallConversionBuffer();
  if (n > 0) Check(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, dxpl.get(), p.data()), std::string("writing ") + name);
}

/// Writes `names` as a 1-D attribute of variable-length strings.
void WriteNamesAttribute(hid_t obj, const char* name, const std::vector<std::string>& names) {
  Handle type = StringType();
  const hsize_t n = names.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle attr(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  std::vector<const char*> p;
  for (const std::string& s : names) p.push_back(s.c_str());
  if (n > 0) Check(H5Awrite(attr.get(), type.get(), p.data()), std::string("writing attribute ") + name);
}

void WriteDoubleAttribute(hid_t obj, const char* name, double value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  Check(H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, &value), std::string("writing attribute ") + name);
}

/// The memory type of RunRow for reading or writing /runs of a file of that schema version. In
/// atc.run/1 the claimed rate's maximum was called max_Vdot and max_V_rate did not exist.
Handle RunRowType(int version = kSchemaVersion) {
  Handle t(H5Tcreate(H5T_COMPOUND, sizeof(RunRow)), H5Tclose, "H5Tcreate");
  Handle status = StringType(sizeof(RunRow::status));
  Handle message = StringType(sizeof(RunRow::message));
  Handle failed = StringType(sizeof(RunRow::failed_checks));
  hid_t id = t.get();
#define ATC_FIELD(NAME, TYPE) Check(H5Tinsert(id, #NAME, HOFFSET(RunRow, NAME), TYPE), "H5Tinsert " #NAME)
  ATC_FIELD(run, H5T_NATIVE_INT64);
  ATC_FIELD(status, status.get());
  ATC_FIELD(message, message.get());
  ATC_FIELD(t_end, H5T_NATIVE_DOUBLE);
  ATC_FIELD(seed, H5T_NATIVE_UINT64);
  ATC_FIELD(steps, H5T_NATIVE_INT64);
  ATC_FIELD(rhs_evals, H5T_NATIVE_INT64);
  ATC_FIELD(lin_rhs_evals, H5T_NATIVE_INT64);
  ATC_FIELD(jac_evals, H5T_NATIVE_INT64);
  ATC_FIELD(err_test_fails, H5T_NATIVE_INT64);
  ATC_FIELD(nonlin_iters, H5T_NATIVE_INT64);
  ATC_FIELD(nonlin_conv_fails, H5T_NATIVE_INT64);
  ATC_FIELD(last_step, H5T_NATIVE_DOUBLE);
  ATC_FIELD(wall_time_s, H5T_NATIVE_DOUBLE);
  ATC_FIELD(final_position_error, H5T_NATIVE_DOUBLE);
  ATC_FIELD(V0, H5T_NATIVE_DOUBLE);
  ATC_FIELD(V_end, H5T_NATIVE_DOUBLE);
  ATC_FIELD(max_V_increase, H5T_NATIVE_DOUBLE);
  if (version >= 2) {
    ATC_FIELD(max_V_rate_claimed, H5T_NATIVE_DOUBLE);
    ATC_FIELD(max_V_rate, H5T_NATIVE_DOUBLE);
  } else {
    Check(H5Tinsert(id, "max_Vdot", HOFFSET(RunRow, max_V_rate_claimed), H5T_NATIVE_DOUBLE), "H5Tinsert max_Vdot");
  }
  ATC_FIELD(peak_tau, H5T_NATIVE_DOUBLE);
  ATC_FIELD(convergence_time, H5T_NATIVE_DOUBLE);
  ATC_FIELD(control_effort, H5T_NATIVE_DOUBLE);
  ATC_FIELD(verified, H5T_NATIVE_INT32);
  ATC_FIELD(failed_checks, failed.get());
  ATC_FIELD(identity_residual, H5T_NATIVE_DOUBLE);
#undef ATC_FIELD
  return t;
}

/// atc.run/1 kept yih_wu_2020's figures as columns of /runs; these are their names, the same as
/// the law's kFigures.
const std::vector<std::string>& V1Figures() {
  static const std::vector<std::string> names = {"final_e_x", "final_e_v", "final_x_tilde", "final_theta_k_rel_error",
                                                 "final_theta_d_rel_error", "min_det_ratio", "pe_index"};
  return names;
}
/// A compound of those columns, as doubles one after the other.
Handle V1FigureType() {
  const auto& names = V1Figures();
  Handle t(H5Tcreate(H5T_COMPOUND, names.size() * sizeof(double)), H5Tclose, "H5Tcreate");
  for (size_t i = 0; i < names.size(); ++i)
    Check(H5Tinsert(t.get(), names[i].c_str(), i * sizeof(double), H5T_NATIVE_DOUBLE), "H5Tinsert " + names[i]);
  return t;
}

/// The blocks and channels of an atc.run/1 file (its /trajectories held both; Vdot was the
/// claimed rate). Offsets are those of a SampleLog row.
void V1Layout(std::vector<closed_loop::Slice>* blocks, std::vector<closed_loop::Slice>* channels,
              std::vector<std::string>* channel_datasets) {
  int at = 0;
  for (const auto& [name, n] : std::vector<std::pair<const char*, int>>{
           {"q", 2}, {"qdot", 2}, {"x_hat", 2}, {"theta_d_hat", 5}, {"theta_k_hat", 4}}) {
    blocks->push_back({name, at, n, "", 1.0});
    at += n;
  }
  at = 0;
  for (const auto& [name, stored, n] : std::vector<std::tuple<const char*, const char*, int>>{
           {"x", "x", 2}, {"x_d", "x_d", 2}, {"xdot", "xdot", 2}, {"x_d_dot", "x_d_dot", 2}, {"tau", "tau", 2},
           {"V", "V", 1}, {"V_rate_claimed", "Vdot", 1}, {"x_hat_dot", "x_hat_dot", 2}, {"det_J_hat", "det_J_hat", 1}}) {
    channels->push_back({name, at, n, "", 1.0});
    channel_datasets->push_back(std::string("trajectories/") + stored);
    at += n;
  }
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

void CopyString(char* dst, size_t n, const std::string& src) {
  std::memset(dst, 0, n);
  std::memcpy(dst, src.data(), std::min(n - 1, src.size()));
}

/// Whether `path` exists in the file. Every link along it must be a hard link: a soft link, an
/// external link (another file) or a user-defined one in an input is refused, never followed.
bool Exists(hid_t loc, const char* path) {
  const std::string p = path;
  for (size_t end = p.find('/'); ; end = p.find('/', end + 1)) {
    const std::string prefix = p.substr(0, end);
    if (H5Lexists(loc, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    H5L_info_t info;
    if (H5Lget_info(loc, prefix.c_str(), &info, H5P_DEFAULT) < 0) throw FileError("cannot read the link '/" + prefix + "'");
    if (info.type != H5L_TYPE_HARD)
      throw FileError("'/" + prefix + "' is " + (info.type == H5L_TYPE_SOFT ? "a soft link" :
                      info.type == H5L_TYPE_EXTERNAL ? "an external link (to another file)" : "a user-defined link") +
                      "; atc reads only objects stored in the file itself");
    if (end == std::string::npos) return true;
  }
}

/// Opens a dataset whose path Exists() checked, refusing data stored outside the file: external
/// storage (raw data in other files) and virtual datasets (views of other datasets or files).
hid_t OpenStoredDataset(hid_t loc, const std::string& name, hid_t dapl = H5P_DEFAULT) {
  if (!Exists(loc, name.c_str())) throw FileError("missing dataset '" + name + "'");
  const hid_t ds = H5Dopen2(loc, name.c_str(), dapl);
  if (ds < 0) return ds;
  const hid_t dcpl = H5Dget_create_plist(ds);
  const bool virt = dcpl >= 0 && H5Pget_layout(dcpl) == H5D_VIRTUAL;
  const int external = dcpl >= 0 ? H5Pget_external_count(dcpl) : -1;
  if (dcpl >= 0) H5Pclose(dcpl);
  if (dcpl < 0 || virt || external != 0) {
    H5Dclose(ds);
    throw FileError("dataset '/" + name + "' " +
                    (virt ? std::string("is a virtual dataset") :
                     external > 0 ? std::string("keeps its data in external files") : std::string("is unreadable")) +
                    "; atc reads only data stored in the file itself");
  }
  return ds;
}

/// Dataset access without a chunk cache. Every chunk here is one run's row, read or written
/// whole exactly once, so caching gains nothing; HDF5's default (1 MiB per open dataset) would
/// otherwise grow with the number of files a merge keeps open.
Handle NoChunkCache() {
  Handle dapl(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose, "H5Pcreate");
  Check(H5Pset_chunk_cache(dapl.get(), 0, 0, 1.0), "H5Pset_chunk_cache");
  return dapl;
}

/// File access with a small, bounded metadata cache. HDF5's default lets each open file's cache
/// grow to 32 MiB as chunk-index nodes are visited: a merge reading every run of 15 batch files
/// grew by 10 KB per run merged (31 -> 74 MB resident from 600 to 4800 runs). Every object here
/// is visited once, in order, so a small cache loses nothing.
Handle SmallMetadataCache() {
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, "H5Pcreate");
  H5AC_cache_config_t c;
  c.version = H5AC__CURR_CACHE_CONFIG_VERSION;
  Check(H5Pget_mdc_config(fapl.get(), &c), "H5Pget_mdc_config");
  c.set_initial_size = true;
  c.initial_size = 256 * 1024;
  c.min_size = 128 * 1024;
  c.max_size = 1024 * 1024;
  Check(H5Pset_mdc_config(fapl.get(), &c), "H5Pset_mdc_config");
  return fapl;
}

// ---- checked reading: every value read from a file is checked for rank, shape, class and size
// before a byte is read, so that no file can make a read overrun its buffer or allocate without
// bound. The limits are those of README "Reliability" (the budget of a file).

constexpr size_t kMaxStringBytes = 1 << 20;  ///< an attribute or /config: at most 1 MiB of text

/// "attribute 'kind'" or "dataset '/config'", for messages.
std::string ObjectName(bool attribute, const std::string& name) {
  return attribute ? "attribute '" + name + "'" : "dataset '/" + name + "'";
}

/// The dataspace of an attribute or dataset must be scalar (one value, rank 0).
void RequireScalar(hid_t obj, bool attribute, const std::string& what) {
  Handle space(attribute ? H5Aget_space(obj) : H5Dget_space(obj), H5Sclose, "reading the dataspace of " + what);
  const H5S_class_t c = H5Sget_simple_extent_type(space.get());
  if (c == H5S_SCALAR) return;
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  throw FileError(what + " holds " + (c == H5S_NULL ? std::string("no value") : std::to_string(n) + " values") +
                  ", expected a single value");
}

std::string ClassName(H5T_class_t c) {
  switch (c) {
    case H5T_INTEGER: return "an integer";
    case H5T_FLOAT: return "a floating-point number";
    case H5T_STRING: return "a string";
    case H5T_COMPOUND: return "a compound";
    case H5T_ARRAY: return "an array type";
    case H5T_ENUM: return "an enum";
    case H5T_VLEN: return "a variable-length sequence";
    default: return "another type";
  }
}

/// One string (scalar dataspace, class string, fixed or variable length, at most
/// kMaxStringBytes) from an attribute or a dataset.
/// For an attribute, parent and name are its object and name (to find its stored form).
std::string ReadStringValue(hid_t obj, bool attribute, const std::string& what, hid_t parent = -1,
                            const char* name = nullptr) {
  RequireScalar(obj, attribute, what);
  Handle type(attribute ? H5Aget_type(obj) : H5Dget_type(obj), H5Tclose, "reading the type of " + what);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_STRING) throw FileError(what + " is " + ClassName(cls) + ", expected a string");
  if (H5Tis_variable_str(type.get()) > 0) {
    if (attribute) {
      CheckStoredAttributeStrings(parent, name, 1, kMaxStringBytes, what);
    } else {
      Handle file(H5Iget_file_id(obj), H5Fclose, "finding the file of " + what);
      CheckStoredStrings(file.get(), obj, 1, kMaxStringBytes, what);
    }
    Handle mem = StringType();
    char* p = nullptr;
    Check(attribute ? H5Aread(obj, mem.get(), &p) : H5Dread(obj, mem.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &p),
          "reading " + what);
    const size_t n = p ? std::strlen(p) : 0;
    std::string out = n <= kMaxStringBytes ? std::string(p ? p : "") : std::string();
    H5free_memory(p);
    if (n > kMaxStringBytes)
      throw FileError(what + " is " + std::to_string(n) + " bytes long, at most " + std::to_string(kMaxStringBytes));
    return out;
  }
  const size_t n = H5Tget_size(type.get());
  if (n == 0 || n > kMaxStringBytes)
    throw FileError(what + " declares a string of " + std::to_string(n) + " bytes, at most " +
                    std::to_string(kMaxStringBytes));
  Handle mem(H5Tcopy(H5T_C_S1), H5Tclose, "H5Tcopy");
  Check(H5Tset_size(mem.get(), n + 1), "H5Tset_size");  // room for a terminating NUL
  Check(H5Tset_strpad(mem.get(), H5T_STR_NULLTERM), "H5Tset_strpad");
  std::string buf(n + 1, '\0');
  Check(attribute ? H5Aread(obj, mem.get(), buf.data())
                  : H5Dread(obj, mem.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()),
        "reading " + what);
  return std::string(buf.c_str());
}

std::string ReadStringAttribute(hid_t obj, const char* name, const std::string& fallback) {
  if (H5Aexists(obj, name) <= 0) return fallback;
  const std::string what = ObjectName(true, name);
  Handle a(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, "opening " + what);
  return ReadStringValue(a.get(), true, what, obj, name);
}

/// One integer (scalar dataspace, class integer, at most 8 bytes).
long long ReadIntAttribute(hid_t obj, const char* name, long long fallback) {
  if (H5Aexists(obj, name) <= 0) return fallback;
  const std::string what = ObjectName(true, name);
  Handle a(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, "opening " + what);
  RequireScalar(a.get(), true, what);
  Handle type(H5Aget_type(a.get()), H5Tclose, "reading the type of " + what);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_INTEGER) throw FileError(what + " is " + ClassName(cls) + ", expected an integer");
  if (H5Tget_size(type.get()) > sizeof(long long)) throw FileError(what + " is an integer wider than 64 bits");
  long long v = 0;
  Check(H5Aread(a.get(), H5T_NATIVE_LLONG, &v), "reading " + what + " (out of range?)");
  return v;
}

void WriteLongLongAttribute(hid_t obj, const char* name, long long value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_LLONG, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  Check(H5Awrite(attr.get(), H5T_NATIVE_LLONG, &value), std::string("writing attribute ") + name);
}

std::vector<hsize_t> Dims(hid_t ds) {
  Handle space(H5Dget_space(ds), H5Sclose, "H5Dget_space");
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) throw FileError("unreadable dataspace");
  if (H5Sget_simple_extent_type(space.get()) != H5S_SIMPLE) throw FileError("a dataset holds no array (scalar or null dataspace)");
  std::vector<hsize_t> d(rank);
  H5Sget_simple_extent_dims(space.get(), d.data(), nullptr);
  return d;
}

/// The values of dataset `name` must be floating-point numbers (an integer-typed or string
/// dataset is refused, not converted).
void RequireFloat(hid_t ds, const std::string& name) {
  Handle type(H5Dget_type(ds), H5Tclose, "reading the type of " + name);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_FLOAT)
    throw FileError("dataset '/" + name + "' holds " + ClassName(cls) + " values, expected floating-point numbers");
}

/// The budget of a file (README "Reliability"): /time holds at most kMaxSamples values (the
/// configuration's own limit, output.rate_hz * solver.t_final <= 1e7, plus one), and no dataset
/// declares more data than its stored bytes can hold. Both are checked before anything is
/// allocated: a 124 KB file declaring a chunked /time of 2e8 values, never written, made analyze
/// and merge allocate 1.6 GB before refusing it.
constexpr hsize_t kMaxSamples = 10000001;
/// Deflate compresses at most about 1032:1; with the shuffle filter and headroom, 1100.
constexpr double kMaxCompression = 1100.0;

void RequireStored(hid_t ds, const std::string& name) {
  Handle space(H5Dget_space(ds), H5Sclose, "H5Dget_space");
  Handle type(H5Dget_type(ds), H5Tclose, "reading the type of " + name);
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  const size_t elem = H5Tget_size(type.get());
  if (n < 0 || elem == 0) throw FileError("dataset '/" + name + "' has an unreadable size");
  const double declared = static_cast<double>(n) * static_cast<double>(elem);
  const double stored = static_cast<double>(H5Dget_storage_size(ds));
  Handle dcpl(H5Dget_create_plist(ds), H5Pclose, "reading the layout of " + name);
  const int filters = H5Pget_nfilters(dcpl.get());
  H5D_space_status_t status = H5D_SPACE_STATUS_ERROR;
  // (An extendible dataset whose chunks are all written reports "partly allocated": its last
  // chunk reaches beyond its extent. Unfiltered, the stored bytes below decide.)
  if (n > 0 && (H5Dget_space_status(ds, &status) < 0 || status == H5D_SPACE_STATUS_NOT_ALLOCATED))
    throw FileError("dataset '/" + name + "' declares " + std::to_string(n) +
                    " values but the file does not store them all (never written: damaged or crafted file?)");
  const double can_hold = filters > 0 ? kMaxCompression * stored + 65536.0 : stored;
  if (declared > can_hold) {
    // As doubles: a crafted declaration can exceed what a long long holds (hdf5_fuzzer).
    char bytes[96];
    std::snprintf(bytes, sizeof(bytes), "%.6g bytes) but the file stores %.6g", declared, stored);
    throw FileError("dataset '/" + name + "' declares " + std::to_string(n) + " values (" + bytes +
                    " bytes of it (damaged or crafted file?)");
  }
}

/// Every string field of a row read from a file ends with a NUL (a fixed-length field that
/// the file fills completely has none).
void Terminate(RunRow& row) {
  row.status[sizeof(row.status) - 1] = '\0';
  row.message[sizeof(row.message) - 1] = '\0';
  row.failed_checks[sizeof(row.failed_checks) - 1] = '\0';
}

/// Reads the whole float64 dataset `name`.
std::vector<double> ReadAllDoubles(hid_t loc, const std::string& name, std::vector<hsize_t>* dims = nullptr) {
  Handle ds(OpenStoredDataset(loc, name), H5Dclose, "opening " + name);
  RequireFloat(ds.get(), name);
  RequireStored(ds.get(), name);
  const std::vector<hsize_t> d = Dims(ds.get());
  size_t n = 1;
  for (hsize_t x : d) n *= x;
  std::vector<double> v(n);
  if (n > 0)
    Check(H5Dread(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()),
          "reading " + name + " (damaged or truncated file?)");
  if (dims) *dims = d;
  return v;
}

/// Selects row `r` of a dataset of shape (R, ...) and returns the memory space of one row.
Handle SelectRow(hid_t filespace, const std::vector<hsize_t>& dims, hsize_t r) {
  std::vector<hsize_t> start(dims.size(), 0), count = dims;
  start[0] = r;
  count[0] = 1;
  Check(H5Sselect_hyperslab(filespace, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr),
        "H5Sselect_hyperslab");
  return Handle(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose,
                "H5Screate_simple");
}

// ---- the metadata deadline. libhdf5 1.10.8 loops forever on some damaged global heaps (where
// variable-length strings live), inside H5Aread/H5Dread: a 20 KB file found by hdf5_fuzzer made
// every reader hang. No HDF5 call can be interrupted, so while a file's metadata (attributes,
// /config, names: a few KB) is read an alarm runs; if it fires, the process prints one error line
// and exits 2. Only async-signal-safe calls in the handler: the line is formatted beforehand.

unsigned g_deadline_seconds = 10;
char g_deadline_line[1024];
size_t g_deadline_length = 0;

extern "C" void OnReadDeadline(int) {
  ssize_t ignored = ::write(2, g_deadline_line, g_deadline_length);
  (void)ignored;
  ::_exit(2);
}

class ReadDeadline {
 public:
  explicit ReadDeadline(const std::string& path) : seconds_(g_deadline_seconds) {
    if (seconds_ == 0) return;
    std::string p;
    for (char c : path.substr(0, 400)) p += static_cast<unsigned char>(c) < 0x20 || c == 0x7f ? '?' : c;
    const std::string line = "atc: error: '" + p + "': reading its metadata did not finish within " +
                             std::to_string(seconds_) + " s (a damaged file: libhdf5 loops on some damaged heaps)\n";
    g_deadline_length = std::min(line.size(), sizeof(g_deadline_line));
    std::memcpy(g_deadline_line, line.data(), g_deadline_length);
    struct sigaction sa {};
    sa.sa_handler = OnReadDeadline;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGALRM, &sa, &old_);
    Resume();
  }
  ~ReadDeadline() {
    if (seconds_ == 0) return;
    Pause();
    sigaction(SIGALRM, &old_, nullptr);
  }
  void Pause() {
    if (seconds_) alarm(0);
  }
  void Resume() {
    if (seconds_) alarm(seconds_);
  }
  ReadDeadline(const ReadDeadline&) = delete;
  ReadDeadline& operator=(const ReadDeadline&) = delete;

 private:
  unsigned seconds_;
  struct sigaction old_ {};
};

}  // namespace

void SetReadDeadlineSeconds(unsigned seconds) { g_deadline_seconds = seconds; }

FileMeta MakeMeta(const experiment::Config& cfg, const closed_loop::Model& model, const std::string& kind,
                  const std::string& command_line) {
  FileMeta m;
  m.kind = kind;
  m.command_line = command_line;
  m.config = experiment::ToIni(cfg);
  m.allow_unstable_gains = cfg.allow_unstable_gains;
  m.save_trajectories = cfg.output.save_trajectories;
  m.controller = model.type();
  m.figure_names = model.figures();
  return m;
}

// ---- writing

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
  /// and possible (fixed size, no compression); chunked otherwise.
  Handle Create(hid_t loc, const char* name, hid_t type, std::vector<hsize_t> rest, bool compress,
                bool contiguous = false) {
    std::vector<hsize_t> dims{capacity}, max{extendible ? H5S_UNLIMITED : capacity}, chunk{1};
    for (hsize_t r : rest) {
      dims.push_back(r);
      max.push_back(r);
      chunk.push_back(std::max<hsize_t>(1, std::min<hsize_t>(r, 4096)));
    }
    if (rest.empty()) chunk[0] = 256;  // rows of /runs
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
    Handle dapl = NoChunkCache();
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
    const std::vector<hsize_t> dims = EnsureRow(ds);
    Handle filespace(H5Dget_space(ds), H5Sclose, "H5Dget_space");
    std::vector<hsize_t> start(dims.size(), 0), n = dims;
    start[0] = count;
    n[0] = 1;
    start[1] = k0;
    n[1] = k1 - k0;
    CheckWrite(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, n.data(), nullptr),
          "H5Sselect_hyperslab");
    const hsize_t mdims[2] = {N, static_cast<hsize_t>(width)};
    const hsize_t mstart[2] = {k0, static_cast<hsize_t>(sl.offset)};
    const hsize_t mcount[2] = {k1 - k0, static_cast<hsize_t>(sl.size)};
    Handle mem(H5Screate_simple(2, mdims, nullptr), H5Sclose, "H5Screate_simple");
    CheckWrite(H5Sselect_hyperslab(mem.get(), H5S_SELECT_SET, mstart, nullptr, mcount, nullptr), "H5Sselect_hyperslab");
    CheckWrite(H5Dwrite(ds, H5T_NATIVE_DOUBLE, mem.get(), filespace.get(), H5P_DEFAULT, data),
          "writing a run (disk full?)");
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
  d.file = Handle(H5Fcreate(path.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, SmallMetadataCache().get()), H5Fclose,
                  "creating '" + path + "'");
  const hid_t f = d.file.get();
  WriteStringAttribute(f, "schema", kSchema);
  WriteIntAttribute(f, "schema_version", kSchemaVersion);
  WriteStringAttribute(f, "atc_version", ATC_VERSION);
  WriteStringAttribute(f, "git_commit", ATC_GIT_COMMIT);
  WriteStringAttribute(f, "sundials_version", solver::CvodeIntegrator::SundialsVersion());
  WriteStringAttribute(f, "sundials_build", ATC_SUNDIALS_BUILD);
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
  d.runs = d.Create(f, "runs", d.row_type.get(), {}, compress);
  if (d.F > 0) {
    Handle figures(H5Gcreate2(f, "figures", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /figures");
    WriteNames(figures.get(), "names", model.figures());
    d.figures = d.Create(figures.get(), "values", H5T_NATIVE_DOUBLE, {d.F}, compress);
  }
  if (d.D > 0) {
    Handle sweep(H5Gcreate2(f, "sweep", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /sweep");
    WriteNames(sweep.get(), "draw_names", meta.draw_names);
    d.draws = d.Create(sweep.get(), "draws", H5T_NATIVE_DOUBLE, {d.D}, compress);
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

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::RunSummary& s) {
  RunRow r;
  r.run = run;
  CopyString(r.status, sizeof(r.status), s.status);
  CopyString(r.message, sizeof(r.message), s.message);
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
  r.max_V_rate = s.max_V_rate;
  r.peak_tau = s.peak_tau;
  r.convergence_time = s.convergence_time;
  r.control_effort = s.control_effort;
  r.verified = s.verified;
  CopyString(r.failed_checks, sizeof(r.failed_checks), s.failed_checks);
  r.identity_residual = s.identity_residual;
  return r;
}

void SimulateToFile(experiment::Simulator& sim, const experiment::Config& cfg, const std::string& path,
                    const WriteOptions& opt, experiment::RunResult* result,
                    const std::function<void(experiment::RunResult&)>& before_row) {
  CheckOutputPath(path, opt.force);
  PendingOutput out(path, opt.force);
  experiment::RunResult& r = *result;
  const std::vector<double> time = experiment::SampleTimes(cfg);
  const size_t N = time.size();
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);  // its declarations
  RunFileWriter w(out.tmp(), MakeMeta(cfg, *model, "run", opt.command_line), *model, time, 1, cfg.output.compress);
  out.Created();
  sim.Run(cfg, r);
  w.WriteSamples(r.log, 0, N);  // one write per dataset
  if (before_row) before_row(r);
  w.AppendRow(MakeRunRow(0, 0, r.summary), r.summary.figures, {});
  w.Close();
  out.Commit();
}

// ---- reading

namespace {

/// Reads the attribute `names` of a group: a 1-D string attribute of at most `max` entries.
std::vector<std::string> ReadNamesAttribute(hid_t obj, const std::string& where, size_t max = 64) {
  if (H5Aexists(obj, "names") <= 0) throw FileError(where + " has no attribute 'names'");
  Handle a(H5Aopen(obj, "names", H5P_DEFAULT), H5Aclose, "opening " + where + "/names");
  Handle type(H5Aget_type(a.get()), H5Tclose, "reading a type");
  Handle space(H5Aget_space(a.get()), H5Sclose, "reading a dataspace");
  hsize_t n = 0;
  if (H5Tget_class(type.get()) != H5T_STRING || H5Tis_variable_str(type.get()) <= 0 ||
      H5Sget_simple_extent_ndims(space.get()) != 1 || H5Sget_simple_extent_dims(space.get(), &n, nullptr) != 1 || n > max)
    throw FileError("attribute " + where + "/names must be a list of at most " + std::to_string(max) + " strings");
  CheckStoredAttributeStrings(obj, "names", n, kMaxStringBytes, "attribute " + where + "/names");
  std::vector<char*> p(n, nullptr);
  Handle mem = StringType();
  if (n > 0) Check(H5Aread(a.get(), mem.get(), p.data()), "reading " + where + "/names");
  std::vector<std::string> out;
  for (char* c : p) {
    out.push_back(c ? c : "");
    H5free_memory(c);
  }
  return out;
}

/// Reads a 1-D dataset of variable-length strings of at most `max` entries.
std::vector<std::string> ReadNames(hid_t loc, const std::string& name, size_t max = 100000) {
  Handle ds(OpenStoredDataset(loc, name), H5Dclose, "opening /" + name);
  const std::vector<hsize_t> nd = Dims(ds.get());
  Handle type(H5Dget_type(ds.get()), H5Tclose, "reading a type");
  if (nd.size() != 1 || nd[0] > max || H5Tget_class(type.get()) != H5T_STRING || H5Tis_variable_str(type.get()) <= 0)
    throw FileError("/" + name + " must be a list of at most " + std::to_string(max) + " strings");
  {
    Handle file(H5Iget_file_id(ds.get()), H5Fclose, "finding the file of /" + name);
    CheckStoredStrings(file.get(), ds.get(), nd[0], kMaxStringBytes, "dataset '/" + name + "'");
  }
  std::vector<char*> p(nd[0], nullptr);
  Handle st = StringType();
  if (nd[0] > 0) Check(H5Dread(ds.get(), st.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, p.data()), "reading /" + name);
  std::vector<std::string> out;
  for (char* c : p) {
    out.push_back(c ? c : "");
    H5free_memory(c);
  }
  return out;
}

}  // namespace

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
    const std::string schema = ReadStringAttribute(f, "schema", "");
    if (schema.empty()) throw FileError("not an atc file (no 'schema' attribute)");
    if (schema == kSchemaV1) d.version = 1;
    else if (schema != kSchema)
      throw FileError("schema is '" + schema + "', expected '" + kSchema + "' or '" + kSchemaV1 + "'");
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
    if (m.sweep_runs < 0 || m.sweep_runs > 1000000000LL ||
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
