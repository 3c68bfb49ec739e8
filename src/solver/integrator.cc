// The integrator factory, solver.method = auto, and the method and table names.
#include "atc/solver/integrator.h"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>

#include "atc/solver/arkode_integrator.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::solver {
namespace {

/// solver.method = auto: at each Reset, ChooseMethod picks bdf, erk or dirk for the run, and
/// every call goes to that method's integrator (made on first use and kept for later runs).
class AutoIntegrator final : public Integrator {
 public:
  AutoIntegrator(OdeSystem& sys, const SolverOptions& options) : sys_(sys), options_(options) {}

  void Reset(double t0, const double* z0, const SolverOptions& options) override {
    if (options.method != Method::kAuto)
      throw std::invalid_argument("AutoIntegrator::Reset: the method cannot change after construction");
    options_ = options;
    choice_ = ChooseMethod(sys_, t0, z0, options);
    SolverOptions o = options;
    o.method = choice_.method;
    if (o.method == Method::kBdf || o.method == Method::kAdams) o.rk_table.clear();
    std::unique_ptr<Integrator>& slot = choice_.method == Method::kBdf   ? bdf_
                                        : choice_.method == Method::kErk ? erk_
                                                                         : dirk_;
    if (!slot) slot = MakeIntegrator(sys_, o);
    active_ = slot.get();
    active_->Reset(t0, z0, o);
  }
  AdvanceResult AdvanceTo(double tout, double* z) override { return active_->AdvanceTo(tout, z); }
  AdvanceResult Step(double tout) override { return active_->Step(tout); }
  bool Interpolate(double t, double* z) override { return active_->Interpolate(t, z); }
  void SetStopTime(double t_stop) override { active_->SetStopTime(t_stop); }
  void Restart(double t0, const double* z0) override { active_->Restart(t0, z0); }
  SolverStats stats() const override { return active_ ? active_->stats() : SolverStats{}; }
  const SolverOptions& options() const override { return options_; }
  int size() const override { return sys_.size(); }
  std::string linear_solver_name() const override { return active_ ? active_->linear_solver_name() : ""; }

 private:
  OdeSystem& sys_;
  SolverOptions options_;
  MethodChoice choice_{Method::kBdf};
  std::unique_ptr<Integrator> bdf_, erk_, dirk_;
  Integrator* active_ = nullptr;
};

/// ARKODE's built-in tables (arkode_butcher_erk.h, arkode_butcher_dirk.h, SUNDIALS 6.4.1), in
/// the order of their IDs; tests/solver check the lists against ARKODE's loaders by ID.
/// ARKODE_KNOTH_WOLKE_3_3 has no embedding, so no adaptive step: left out.
const std::vector<std::string> kErkTables = {
    "ARKODE_HEUN_EULER_2_1_2",    "ARKODE_BOGACKI_SHAMPINE_4_2_3", "ARKODE_ARK324L2SA_ERK_4_2_3",
    "ARKODE_ZONNEVELD_5_3_4",     "ARKODE_ARK436L2SA_ERK_6_3_4",   "ARKODE_SAYFY_ABURUB_6_3_4",
    "ARKODE_CASH_KARP_6_4_5",     "ARKODE_FEHLBERG_6_4_5",         "ARKODE_DORMAND_PRINCE_7_4_5",
    "ARKODE_ARK548L2SA_ERK_8_4_5", "ARKODE_VERNER_8_5_6",          "ARKODE_FEHLBERG_13_7_8",
    "ARKODE_ARK437L2SA_ERK_7_3_4", "ARKODE_ARK548L2SAb_ERK_8_4_5"};
const std::vector<std::string> kDirkTables = {
    "ARKODE_SDIRK_2_1_2",          "ARKODE_BILLINGTON_3_3_2",       "ARKODE_TRBDF2_3_3_2",
    "ARKODE_KVAERNO_4_2_3",        "ARKODE_ARK324L2SA_DIRK_4_2_3",  "ARKODE_CASH_5_2_4",
    "ARKODE_CASH_5_3_4",           "ARKODE_SDIRK_5_3_4",            "ARKODE_KVAERNO_5_3_4",
    "ARKODE_ARK436L2SA_DIRK_6_3_4", "ARKODE_KVAERNO_7_4_5",         "ARKODE_ARK548L2SA_DIRK_8_4_5",
    "ARKODE_ARK437L2SA_DIRK_7_3_4", "ARKODE_ARK548L2SAb_DIRK_8_4_5", "ARKODE_ESDIRK324L2SA_4_2_3",
    "ARKODE_ESDIRK325L2SA_5_2_3",  "ARKODE_ESDIRK32I5L2SA_5_2_3",   "ARKODE_ESDIRK436L2SA_6_3_4",
    "ARKODE_ESDIRK43I6L2SA_6_3_4", "ARKODE_QESDIRK436L2SA_6_3_4",   "ARKODE_ESDIRK437L2SA_7_3_4",
    "ARKODE_ESDIRK547L2SA_7_4_5",  "ARKODE_ESDIRK547L2SA2_7_4_5"};

}  // namespace

const double kAutoExplicitLimit = 40.0;

std::unique_ptr<Integrator> MakeIntegrator(OdeSystem& sys, const SolverOptions& options) {
  switch (options.method) {
    case Method::kBdf:
    case Method::kAdams: return std::make_unique<CvodeIntegrator>(sys, options);
    case Method::kErk:
    case Method::kDirk: return std::make_unique<ArkodeIntegrator>(sys, options);
    case Method::kAuto: return std::make_unique<AutoIntegrator>(sys, options);
  }
  throw std::invalid_argument("MakeIntegrator: unknown method");
}

double SpectralRadius(OdeSystem& sys, double t0, const double* z0) {
  if (!sys.has_jacobian()) return 0.0;
  const int n = sys.size();
  Eigen::VectorXd f(n);
  Eigen::MatrixXd J(n, n);
  if (sys.CalcRhs(t0, z0, f.data()) != 0 || sys.CalcJacobian(t0, z0, f.data(), J.data()) != 0 || !J.allFinite())
    return 0.0;  // the run will report its own failure
  const Eigen::EigenSolver<Eigen::MatrixXd> es(J, false);
  return es.info() == Eigen::Success ? es.eigenvalues().cwiseAbs().maxCoeff() : 0.0;
}

MethodChoice ChooseMethod(OdeSystem& sys, double t0, const double* z0, const SolverOptions& options) {
  MethodChoice c{Method::kBdf};
  if (!(options.event_rate_hz > 0.0)) return c;
  c.spectral_radius = options.stiffness_hz > 0.0 ? options.stiffness_hz : SpectralRadius(sys, t0, z0);
  if (!(c.spectral_radius > 0.0)) return c;  // no estimate: bdf, as for a run without events
  c.stiffness_per_segment = c.spectral_radius / options.event_rate_hz;
  c.method = c.stiffness_per_segment <= kAutoExplicitLimit ? Method::kErk : Method::kBdf;
  return c;
}

const char* MethodName(Method m) {
  switch (m) {
    case Method::kBdf: return "bdf";
    case Method::kAdams: return "adams";
    case Method::kErk: return "erk";
    case Method::kDirk: return "dirk";
    case Method::kAuto: return "auto";
  }
  return "unknown";
}

bool HasSensitivities(Method m) { return m == Method::kBdf || m == Method::kAdams; }

const std::vector<std::string>& RkTableNames(Method m) {
  static const std::vector<std::string> none;
  return m == Method::kErk ? kErkTables : m == Method::kDirk ? kDirkTables : none;
}

const char* DefaultRkTable(Method m) {
  return m == Method::kErk ? "ARKODE_DORMAND_PRINCE_7_4_5" : m == Method::kDirk ? "ARKODE_ESDIRK436L2SA_6_3_4" : "";
}

}  // namespace atc::solver
