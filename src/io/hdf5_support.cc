#include "hdf5_support.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <ctime>

#include "global_heap.h"

namespace atc::io::detail {
namespace {

unsigned g_deadline_seconds = 10;
char g_deadline_line[8192];
size_t g_deadline_length = 0;

extern "C" void OnReadDeadline(int) {
  ssize_t ignored = ::write(2, g_deadline_line, g_deadline_length);
  (void)ignored;
  ::_exit(2);
}

}  // namespace

void Check(herr_t status, const std::string& what) {
  if (status < 0) throw FileError("HDF5: " + what + " failed");
}

void CheckWrite(herr_t status, const std::string& what) {
  if (status < 0) throw WriteError("HDF5: " + what + " failed");
}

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

Handle StringType(size_t fixed) {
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
  CheckWrite(H5Awrite(attr.get(), type.get(), &p), std::string("writing attribute ") + name);
}

void WriteIntAttribute(hid_t obj, const char* name, long value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_LONG, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  CheckWrite(H5Awrite(attr.get(), H5T_NATIVE_LONG, &value), std::string("writing attribute ") + name);
}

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
  CheckWrite(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, dxpl.get(), &p), std::string("writing ") + name);
}

void WriteDoubles(hid_t loc, const char* name, const std::vector<double>& v) {
  const hsize_t n = v.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate");
  CheckWrite(H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER), "H5Pset_fill_time");
  Handle ds(H5Dcreate2(loc, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  CheckWrite(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()),
        std::string("writing ") + name);
}

void WriteNames(hid_t loc, const char* name, const std::vector<std::string>& names) {
  Handle type = StringType();
  const hsize_t n = names.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle ds(H5Dcreate2(loc, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  std::vector<const char*> p;
  for (const std::string& s : names) p.push_back(s.c_str());
  Handle dxpl = SmallConversionBuffer();
  if (n > 0) CheckWrite(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, dxpl.get(), p.data()), std::string("writing ") + name);
}

void WriteNamesAttribute(hid_t obj, const char* name, const std::vector<std::string>& names) {
  Handle type = StringType();
  const hsize_t n = names.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose, "H5Screate_simple");
  Handle attr(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  std::vector<const char*> p;
  for (const std::string& s : names) p.push_back(s.c_str());
  if (n > 0) CheckWrite(H5Awrite(attr.get(), type.get(), p.data()), std::string("writing attribute ") + name);
}

void WriteDoubleAttribute(hid_t obj, const char* name, double value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("creating attribute ") + name);
  CheckWrite(H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, &value), std::string("writing attribute ") + name);
}

Handle RunRowType(int version) {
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
  if (version >= 3) ATC_FIELD(outside_theory, H5T_NATIVE_INT32);
  Handle method = StringType(sizeof(RunRow::method));
  if (version >= 4) ATC_FIELD(method, method.get());
#undef ATC_FIELD
  return t;
}

const std::vector<std::string>& V1Figures() {
  static const std::vector<std::string> names = {"final_e_x", "final_e_v", "final_x_tilde", "final_theta_k_rel_error",
                                                 "final_theta_d_rel_error", "min_det_ratio", "pe_index"};
  return names;
}

Handle V1FigureType() {
  const auto& names = V1Figures();
  Handle t(H5Tcreate(H5T_COMPOUND, names.size() * sizeof(double)), H5Tclose, "H5Tcreate");
  for (size_t i = 0; i < names.size(); ++i)
    Check(H5Tinsert(t.get(), names[i].c_str(), i * sizeof(double), H5T_NATIVE_DOUBLE), "H5Tinsert " + names[i]);
  return t;
}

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

hid_t OpenStoredDataset(hid_t loc, const std::string& name, hid_t dapl) {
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

Handle NoChunkCache() {
  Handle dapl(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose, "H5Pcreate");
  Check(H5Pset_chunk_cache(dapl.get(), 0, 0, 1.0), "H5Pset_chunk_cache");
  return dapl;
}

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

std::string ObjectName(bool attribute, const std::string& name) {
  return attribute ? "attribute '" + name + "'" : "dataset '/" + name + "'";
}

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

std::string ReadStringValue(hid_t obj, bool attribute, const std::string& what, hid_t parent,
                            const char* name) {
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
  CheckWrite(H5Awrite(attr.get(), H5T_NATIVE_LLONG, &value), std::string("writing attribute ") + name);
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

void RequireFloat(hid_t ds, const std::string& name) {
  Handle type(H5Dget_type(ds), H5Tclose, "reading the type of " + name);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_FLOAT)
    throw FileError("dataset '/" + name + "' holds " + ClassName(cls) + " values, expected floating-point numbers");
}

void RequireStored(hid_t ds, const std::string& name, double max_ratio) {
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
  const double can_hold = filters > 0 ? max_ratio * stored + 65536.0 : stored;
  if (declared > can_hold) {
    // As doubles: a crafted declaration can exceed what a long long holds (hdf5_fuzzer).
    char bytes[160];
    if (filters > 0)
      std::snprintf(bytes, sizeof(bytes), "%.6g bytes) but the file stores %.6g bytes of it, compressed; at most %.0f:1 is "
                    "accepted", declared, stored, max_ratio);
    else
      std::snprintf(bytes, sizeof(bytes), "%.6g bytes) but the file stores %.6g bytes of it", declared, stored);
    throw FileError("dataset '/" + name + "' declares " + std::to_string(n) + " values (" + bytes +
                    " (damaged or crafted file?)");
  }
}

void Terminate(RunRow& row) {
  row.status[sizeof(row.status) - 1] = '\0';
  row.message[sizeof(row.message) - 1] = '\0';
  row.failed_checks[sizeof(row.failed_checks) - 1] = '\0';
}

std::vector<double> ReadAllDoubles(hid_t loc, const std::string& name, std::vector<hsize_t>* dims) {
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

void ReadRowBlocks(hid_t ds, hid_t type, size_t row_bytes, hsize_t rows, void* out, const std::string& what) {
  if (rows == 0) return;
  std::vector<hsize_t> dims = Dims(ds);
  if (dims.empty() || dims[0] != rows) throw FileError("dataset '/" + what + "' has the wrong shape");
  Handle filespace(H5Dget_space(ds), H5Sclose, "H5Dget_space");
  std::vector<hsize_t> start(dims.size(), 0), count = dims;
  for (hsize_t r = 0; r < rows; r += kRowBlock) {
    start[0] = r;
    count[0] = std::min(kRowBlock, rows - r);
    Check(H5Sselect_hyperslab(filespace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr),
          "H5Sselect_hyperslab");
    Handle mem(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose, "H5Screate_simple");
    Check(H5Dread(ds, type, mem.get(), filespace.get(), H5P_DEFAULT, static_cast<char*>(out) + r * row_bytes),
          "reading " + what + " (damaged or truncated file?)");
  }
}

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

std::vector<std::string> ReadNamesAttribute(hid_t obj, const std::string& where, size_t max) {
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

std::vector<std::string> ReadNames(hid_t loc, const std::string& name, size_t max) {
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

ReadDeadline::ReadDeadline(const std::string& path) : seconds_(g_deadline_seconds) {
  if (seconds_ == 0) return;
  const std::string p = experiment::ShowValue(ShowPath(path), 4096);  // printed raw by the handler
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
ReadDeadline::~ReadDeadline() {
  if (seconds_ == 0) return;
  Pause();
  sigaction(SIGALRM, &old_, nullptr);
}
void ReadDeadline::Pause() {
  if (seconds_) alarm(0);
}
void ReadDeadline::Resume() {
  if (seconds_) alarm(seconds_);
}

void SetDeadline(unsigned seconds) { g_deadline_seconds = seconds; }

}  // namespace atc::io::detail
