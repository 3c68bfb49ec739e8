// The /tune group of `atc tune`'s file (io/tune_file.h), added to the held-out sweep's file under
// its temporary name before it is published.
#include "atc/io/tune_file.h"

#include <stdexcept>

#include "hdf5_support.h"

namespace atc::io {
namespace {

using detail::CheckWrite;
using detail::Handle;

void WriteArray(hid_t loc, const char* name, const std::vector<double>& v, const std::vector<hsize_t>& dims) {
  size_t n = 1;
  for (hsize_t d : dims) n *= static_cast<size_t>(d);
  if (v.size() != n) throw std::invalid_argument(std::string("WriteTuneGroup: the size of ") + name + " does not match");
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose, "H5Screate_simple");
  Handle ds(H5Dcreate2(loc, name, H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose,
            std::string("creating ") + name);
  if (!v.empty())
    CheckWrite(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), std::string("writing ") + name);
}

}  // namespace

void WriteTuneGroup(const std::string& path, const TuneRecord& r) {
  const hsize_t P = r.parameters.size(), C = r.costs.size(), G = r.constraints.size(), E = r.h_cost.size(),
                H = r.o_draw.size();
  detail::SilenceHdf5();
  Handle f(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose, "opening '" + path + "' to add /tune");
  Handle g(H5Gcreate2(f.get(), "tune", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /tune");
  detail::WriteStringAttribute(g.get(), "schema", "atc.tune/1");
  detail::WriteStringAttribute(g.get(), "optimizer", r.optimizer);
  detail::WriteStringAttribute(g.get(), "aggregate", r.aggregate);
  detail::WriteStringAttribute(g.get(), "nlopt_status", r.nlopt_status);
  detail::WriteStringAttribute(g.get(), "settings", r.settings);
  detail::WriteIntAttribute(g.get(), "result_evaluation", r.result_evaluation);
  detail::WriteDoubleAttribute(g.get(), "start_train_cost", r.start_train_cost);
  detail::WriteDoubleAttribute(g.get(), "result_train_cost", r.result_train_cost);
  detail::WriteDoubleAttribute(g.get(), "holdout_start_cost", r.holdout_start_cost);
  detail::WriteDoubleAttribute(g.get(), "holdout_result_cost", r.holdout_result_cost);
  detail::WriteDoubleAttribute(g.get(), "holdout_start_mean", r.holdout_start_mean);
  detail::WriteDoubleAttribute(g.get(), "holdout_result_mean", r.holdout_result_mean);
  detail::WriteIntAttribute(g.get(), "holdout_start_failures", r.holdout_start_failures);
  detail::WriteIntAttribute(g.get(), "holdout_result_failures", r.holdout_result_failures);
  detail::WriteDoubleAttribute(g.get(), "lambda_min_start", r.lambda_min_start);
  detail::WriteDoubleAttribute(g.get(), "lambda_min_result", r.lambda_min_result);
  detail::WriteIntAttribute(g.get(), "gain_condition_start", r.gain_condition_start ? 1 : 0);
  detail::WriteIntAttribute(g.get(), "gain_condition_result", r.gain_condition_result ? 1 : 0);
  detail::WriteIntAttribute(g.get(), "with_gradient", r.with_gradient);
  detail::WriteIntAttribute(g.get(), "value_only", r.value_only);
  detail::WriteDoubleAttribute(g.get(), "gradient_cpu_seconds", r.gradient_cpu_seconds);
  detail::WriteDoubleAttribute(g.get(), "value_cpu_seconds", r.value_cpu_seconds);
  detail::WriteDoubleAttribute(g.get(), "effort0", r.effort0);
  detail::WriteDoubleAttribute(g.get(), "sensitivity_cost_ratio", r.sensitivity_cost_ratio);
  detail::WriteNames(g.get(), "parameters", r.parameters);
  detail::WriteNames(g.get(), "transform", r.transform);
  WriteArray(g.get(), "lower", r.lower, {P});
  WriteArray(g.get(), "upper", r.upper, {P});
  WriteArray(g.get(), "start", r.start, {P});
  WriteArray(g.get(), "result", r.result, {P});
  detail::WriteNames(g.get(), "costs", r.costs);
  WriteArray(g.get(), "reference", r.reference, {C});
  detail::WriteNames(g.get(), "constraints", r.constraints);
  {
    Handle h(H5Gcreate2(g.get(), "history", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /tune/history");
    WriteArray(h.get(), "start", r.h_start, {E});
    WriteArray(h.get(), "with_gradient", r.h_with_gradient, {E});
    WriteArray(h.get(), "failed", r.h_failed, {E});
    WriteArray(h.get(), "cpu_seconds", r.h_cpu, {E});
    WriteArray(h.get(), "cost", r.h_cost, {E});
    WriteArray(h.get(), "u", r.h_u, {E, P});
    WriteArray(h.get(), "p", r.h_p, {E, P});
    WriteArray(h.get(), "gradient", r.h_gradient, {E, P});
    WriteArray(h.get(), "constraint", r.h_constraint, {E, G});
    WriteArray(h.get(), "constraint_gradient", r.h_constraint_gradient, {E, G, P});
    detail::WriteNames(h.get(), "failures", r.h_failures);
  }
  {
    Handle h(H5Gcreate2(g.get(), "holdout", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, "creating /tune/holdout");
    WriteArray(h.get(), "draw", r.o_draw, {H});
    WriteArray(h.get(), "start_cost", r.o_start_cost, {H});
    WriteArray(h.get(), "result_cost", r.o_result_cost, {H});
    detail::WriteNames(h.get(), "start_status", r.o_start_status);
    detail::WriteNames(h.get(), "result_status", r.o_result_status);
    WriteArray(h.get(), "start_terms", r.o_start_terms, {H, C});
    WriteArray(h.get(), "result_terms", r.o_result_terms, {H, C});
  }
  g.Close();
  CheckWrite(H5Fflush(f.get(), H5F_SCOPE_GLOBAL), "flushing '" + path + "'");
  f.Close();
}

}  // namespace atc::io
