// The /sensitivities group of a run file (io/sensitivity_file.h): written into the closed run
// file under its temporary name, before it is published (cli::RunToFile's hook).
#include "atc/io/sensitivity_file.h"

#include "hdf5_support.h"

namespace atc::io {
namespace {

using detail::Check;
using detail::CheckWrite;
using detail::Handle;

void WriteArray(hid_t loc, const char* name, const std::vector<double>& v, const std::vector<hsize_t>& dims) {
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose, "H5Screate_simple");
  Handle ds(H5Dcreate2(loc, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  if (!v.empty())
    CheckWrite(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), std::string("writing ") + name);
}

double ReadDouble(hid_t obj, const char* name) {
  if (H5Aexists(obj, name) <= 0) return 0.0;
  Handle a(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, std::string("opening attribute ") + name);
  detail::RequireScalar(a.get(), true, name);
  double v = 0.0;
  Check(H5Aread(a.get(), H5T_NATIVE_DOUBLE, &v), std::string("reading attribute ") + name);
  return v;
}

}  // namespace

void WriteSensitivities(const std::string& path, const SensitivitiesRecord& r) {
  const size_t P = r.parameters.size(), C = r.costs.size();
  if (r.values.size() != P || r.cost_values.size() != C || r.gradients.size() != C * P)
    throw std::invalid_argument("WriteSensitivities: the record's sizes do not match");
  detail::SilenceHdf5();
  Handle f(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose, "opening '" + path + "' to add /sensitivities");
  Handle g(H5Gcreate2(f.get(), "sensitivities", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /sensitivities");
  detail::WriteStringAttribute(g.get(), "status", r.status);
  detail::WriteStringAttribute(g.get(), "corrector", r.corrector);
  detail::WriteDoubleAttribute(g.get(), "rtol", r.rtol);
  detail::WriteDoubleAttribute(g.get(), "cost_from", r.cost_from);
  detail::WriteDoubleAttribute(g.get(), "det_d0", r.det_d0);
  detail::WriteNames(g.get(), "parameters", r.parameters);
  detail::WriteDoubles(g.get(), "values", r.values);
  detail::WriteNames(g.get(), "costs", r.costs);
  detail::WriteDoubles(g.get(), "value", r.cost_values);
  WriteArray(g.get(), "gradient", r.gradients, {C, P});
  if (!r.state.empty()) {
    if (r.state.size() != static_cast<size_t>(r.samples) * r.state_size * P)
      throw std::invalid_argument("WriteSensitivities: the state's size does not match");
    WriteArray(g.get(), "state", r.state,
               {static_cast<hsize_t>(r.samples), static_cast<hsize_t>(r.state_size), static_cast<hsize_t>(P)});
  }
  g.Close();
  CheckWrite(H5Fflush(f.get(), H5F_SCOPE_GLOBAL), "flushing '" + path + "'");
  f.Close();
}

bool ReadSensitivities(const std::string& path, SensitivitiesRecord* rec) {
  detail::SilenceHdf5();
  Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, "opening '" + path + "'");
  if (!detail::Exists(f.get(), "sensitivities")) return false;
  Handle g(H5Gopen2(f.get(), "sensitivities", H5P_DEFAULT), H5Gclose, "opening /sensitivities");
  SensitivitiesRecord& r = *rec;
  r = SensitivitiesRecord{};
  r.status = detail::ReadStringAttribute(g.get(), "status", "");
  r.corrector = detail::ReadStringAttribute(g.get(), "corrector", "");
  r.rtol = ReadDouble(g.get(), "rtol");
  r.cost_from = ReadDouble(g.get(), "cost_from");
  r.det_d0 = ReadDouble(g.get(), "det_d0");
  r.parameters = detail::ReadNames(g.get(), "parameters", 1000);
  r.costs = detail::ReadNames(g.get(), "costs", 1000);
  r.values = detail::ReadAllDoubles(g.get(), "values");
  r.cost_values = detail::ReadAllDoubles(g.get(), "value");
  std::vector<hsize_t> dims;
  r.gradients = detail::ReadAllDoubles(g.get(), "gradient", &dims);
  const size_t P = r.parameters.size(), C = r.costs.size();
  if (r.values.size() != P || r.cost_values.size() != C || dims.size() != 2 || dims[0] != C || dims[1] != P)
    throw FileError("'" + path + "': /sensitivities is damaged (its datasets' sizes do not match)");
  if (detail::Exists(g.get(), "state")) {
    r.state = detail::ReadAllDoubles(g.get(), "state", &dims);
    if (dims.size() != 3 || dims[2] != P) throw FileError("'" + path + "': /sensitivities/state is damaged");
    r.samples = static_cast<int>(dims[0]);
    r.state_size = static_cast<int>(dims[1]);
  }
  return true;
}

}  // namespace atc::io
