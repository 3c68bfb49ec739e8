// atc law check NAME: the property suite of atc's own tests, on any registered or loaded law,
// through the registry entry and the model interface (closed_loop/model.h) only: what it checks
// of a module is what it checks of a built-in law. docs/writing-a-law.md lists the checks and
// their tolerances.
#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>
#include <memory>
#include <random>

#include "atc/analysis/verification.h"
#include "atc/camera/fixed_camera.h"
#include "atc/experiment/law_modules.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"
#include "cli_support.h"
#include "law_support.h"

namespace atc::cli {
namespace {

/// Random states of a model's loop, as the project's tests draw them: q in [-pi, pi], q' in
/// [-3, 3], an estimate of a true parameter in [0.2, 1.8] times it, x^ within 40 px of x(q), any
/// other block within its scale; states near a stop (a singular J^) are drawn again. Without a
/// projection only (law check refuses one).
class Sampler {
 public:
  Sampler(const experiment::Config& cfg, unsigned long seed) : rng_(seed), cam_(cfg.camera, cfg.robot.l1, cfg.robot.l2) {
    experiment::Config probe = cfg;
    probe.solver.det_threshold = 0.1;  // away from singular Jacobians
    probe.solver.qdot_max = 1e6;
    model_ = experiment::MakeModel(probe);
  }
  double Uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }
  Eigen::VectorXd Draw() {
    const int n = model_->size();
    Eigen::VectorXd z(n), g(model_->stops().size());
    for (int tries = 0; tries < 100000; ++tries) {
      for (const closed_loop::Slice& b : model_->blocks()) {
        const closed_loop::Parameter* truth = nullptr;
        for (const closed_loop::Parameter& p : model_->true_parameters())
          if (b.name == p.name + "_hat" && static_cast<int>(p.value.size()) == b.size) truth = &p;
        for (int i = 0; i < b.size; ++i) {
          const int j = b.offset + i;
          if (b.name == "q") z(j) = Uniform(-M_PI, M_PI);
          else if (b.name == "qdot") z(j) = Uniform(-3.0, 3.0);
          else if (truth) z(j) = truth->value[i] * Uniform(0.2, 1.8);
          else if (b.name == "x_hat") z(j) = cam_.Position<double>(Eigen::Vector2d(z(0), z(1)))(i) + Uniform(-40.0, 40.0);
          else z(j) = b.scale * Uniform(-1.0, 1.0);
        }
      }
      if (g.size() == 0) return z;
      model_->CalcStops(0.0, z.data(), g.data());
      if ((g.array() > 0.0).all()) return z;
    }
    throw UsageError("atc law check: no state away from the law's stop conditions in 100000 draws");
  }
  double DrawTime() { return Uniform(0.0, 10.0); }

 private:
  std::mt19937_64 rng_;
  camera::FixedCamera cam_;
  std::unique_ptr<closed_loop::Model> model_;
};

/// cfg with trajectory.type = traj; sines without terms gets a small two-axis set.
experiment::Config WithTrajectory(experiment::Config cfg, const char* traj) {
  cfg.trajectory.type = traj;
  if (std::string(traj) == "sines" && cfg.trajectory.u_sines.empty() && cfg.trajectory.v_sines.empty()) {
    cfg.trajectory.offset = {450.0, 250.0};
    cfg.trajectory.u_sines = {80.0, 2.0, 0.3, 20.0, 7.0, 1.0};
    cfg.trajectory.v_sines = {60.0, 3.0, -0.5};
  }
  return cfg;
}

struct Row {
  std::string check;
  double worst = 0.0;
  std::string tolerance;
  bool pass = true;
  std::string note;
  bool judged = true;  ///< false: nothing was checked (a trajectory type the law does not accept)
};

/// |dV/dt + grad V . f - (dissipation + defect)| relative to the sum of the magnitudes of its
/// terms (they cancel down to the claimed rate), the worst over `states` random states.
double IdentityResidual(const experiment::Config& cfg, int states, unsigned long seed) {
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  Sampler sampler(cfg, seed);
  const int n = model->size();
  Eigen::VectorXd f(n), g(n + 1);
  double worst = 0.0;
  for (int k = 0; k < states; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    const closed_loop::CertificateSample c = model->Certify(t, z.data(), f.data());
    model->CalcLyapunovGradient(t, z.data(), g.data());
    const double lhs = g.head(n).dot(f) + g(n);
    const double scale = g.head(n).cwiseProduct(f).cwiseAbs().sum() + std::fabs(g(n)) + 1e-300;
    double r = std::fabs(lhs - c.claimed()) / scale;
    r = std::max(r, std::fabs(c.rate - lhs) / scale);  // Certify's directional V' against the gradient
    if (!std::isfinite(r)) r = std::numeric_limits<double>::infinity();
    worst = std::max(worst, r);
  }
  return worst;
}

/// The configuration atc law check checks: its defaults or --config, then NAME and
/// --law-path, then the overrides; on the configured trajectory if the law accepts it, else the
/// first it accepts.
experiment::Config CheckedConfig(const Args& a) {
  experiment::Config cfg;
  if (a.has("config")) experiment::ApplyIniFile(cfg, a.str("config"));
  std::vector<std::pair<std::string, std::string>> over = a.overrides;
  over.insert(over.begin(), {"controller.type", a.positional[0]});
  if (a.has("law-path")) over.insert(over.begin(), {"controller.law_path", a.str("law-path")});
  experiment::ApplyOverrides(cfg, over);
  if (cfg.controller.projection != "none")
    throw UsageError("atc law check: controller.projection = " + cfg.controller.projection +
                     ": the random states are drawn without the set; check the law without a projection");
  if (experiment::UsesEffectsLoop(cfg)) throw UsageError("atc law check: the property suite checks the ideal loop; leave out the effects keys");
  // The trajectory types the law accepts (a set-point law refuses the others).
  std::vector<std::string> accepted;
  for (const char* traj : {"circle", "setpoint", "sines"}) {
    experiment::Config probe = WithTrajectory(cfg, traj);
    try {
      experiment::Validate(probe);
      accepted.push_back(traj);
    } catch (const experiment::ConfigError&) {
    }
  }
  if (!accepted.empty() && std::find(accepted.begin(), accepted.end(), cfg.trajectory.type) == accepted.end())
    cfg = WithTrajectory(cfg, accepted.front().c_str());
  experiment::Validate(cfg);
  return cfg;
}

/// 2. The AD Jacobian against central differences of f, at up to 50 random states.
Row JacobianRow(const experiment::Config& cfg, const closed_loop::Model& model, int states, unsigned long seed) {
  const int n = model.size(), ni = model.integrated_size();
  Sampler sampler(cfg, seed + 1);
  Eigen::MatrixXd J(ni, ni), D(ni, ni);
  Eigen::VectorXd fp(n), fm(n);
  double worst = 0.0;
  for (int k = 0; k < std::min(states, 50); ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    model.CalcJacobian(t, z.data(), J.data());
    for (int j = 0; j < ni; ++j) {
      Eigen::VectorXd zp = z, zm = z;
      const double h = 1e-6 * std::max(1.0, std::fabs(z(j)));
      zp(j) += h;
      zm(j) -= h;
      model.CalcRhs(t, zp.data(), fp.data());
      model.CalcRhs(t, zm.data(), fm.data());
      D.col(j) = (fp.head(ni) - fm.head(ni)) / (zp(j) - zm(j));
    }
    for (int i = 0; i < ni; ++i) {
      const double r = (J.row(i) - D.row(i)).cwiseAbs().maxCoeff() / (1.0 + J.row(i).cwiseAbs().maxCoeff());
      worst = std::max(worst, std::isfinite(r) ? r : std::numeric_limits<double>::infinity());
    }
  }
  return {"AD Jacobian against central differences of f", worst, "1e-5", worst < 1e-5, ""};
}

/// 3. q_r'' against d/dt q_r' along f (not applicable to a law without a reference velocity).
Row ReferenceRow(const experiment::Config& cfg, const experiment::ControllerType& type, int states, unsigned long seed) {
  Sampler sampler(cfg, seed + 2);
  double worst = 0.0;
  for (int k = 0; k < states; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double r = type.reference_residual(cfg, sampler.DrawTime(), z.data());
    if (std::isnan(r) && k == 0)
      return {"q_r'' against d/dt q_r' along f", 0.0, "-", true, "no reference velocity (not applicable)", false};
    worst = std::max(worst, std::isfinite(r) ? r : std::numeric_limits<double>::infinity());
  }
  return {"q_r'' against d/dt q_r' along f", worst, "1e-9", worst < 1e-9, ""};
}

/// 4. Every declared mutation caught: its certificate identity fails (none for a mutant, a
/// warning for a law that declares none).
std::vector<Row> MutationRows(const experiment::Config& cfg, const experiment::ControllerType& type, int states,
                              unsigned long seed) {
  std::vector<Row> rows;
  if (cfg.controller.mutation != "none") {
    rows.push_back({"mutations", 0.0, "-", true, "not run: this is the mutant " + cfg.controller.mutation, false});
    return rows;
  }
  if (type.mutations.empty()) {
    std::cerr << "atc: warning: " << type.name << " declares no mutations (kMutations): nothing shows that the suite can "
              << "fail for it; declare at least one deliberate sign error\n";
    rows.push_back({"mutations declared", 0.0, ">= 1", true, "warning: none declared", false});
  }
  for (const std::string& m : type.mutations) {
    experiment::Config mc = cfg;
    mc.controller.mutation = m;
    const double w = IdentityResidual(mc, states, seed);
    rows.push_back({"mutation " + m + " caught (its identity residual)", w, "> 1e-6", w > 1e-6, ""});
  }
  return rows;
}

/// 5. The gain condition against V': where it holds, V' <= defect (relative to V's terms).
Row GainConditionRow(const experiment::Config& cfg, const closed_loop::Model& model, int states, unsigned long seed) {
  if (!model.certificate().gain_condition_holds)
    return {"gain condition (" + model.certificate().gain_condition + ")", 0.0, "-", true,
            "does not hold for these gains: V' not judged", false};
  const int n = model.size();
  Sampler sampler(cfg, seed + 3);
  Eigen::VectorXd f(n), g(n + 1);
  double worst = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < states; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    const closed_loop::CertificateSample c = model.Certify(t, z.data(), f.data());
    model.CalcLyapunovGradient(t, z.data(), g.data());
    const double scale = g.head(n).cwiseProduct(f).cwiseAbs().sum() + std::fabs(g(n)) + 1e-300;
    const double r = (c.rate - std::max(c.defect, 0.0)) / scale;
    worst = std::max(worst, std::isfinite(r) ? r : std::numeric_limits<double>::infinity());
  }
  return {"gain condition (" + model.certificate().gain_condition + ") holds: V' - defect <= 0", worst, "<= 1e-10",
          worst <= 1e-10, ""};
}

/// 6. One short run per trajectory type, verified as atc analyze does (a type the law does not
/// accept is a row not judged).
Row ShortRunRow(const experiment::Config& cfg, const char* traj, double t_final) {
  experiment::Config rc = WithTrajectory(cfg, traj);
  rc.solver.t_final = t_final;
  rc.output.verify = true;
  Row row{std::string("short run, trajectory ") + traj + ", verified", 0.0, "verdict pass", false, ""};
  try {
    const experiment::RunPlan plan = experiment::MakeRunPlan(rc);
    experiment::Simulator sim;
    experiment::RunResult result;
    sim.Run(plan, result);
    const experiment::RunVerdict v = analysis::VerifyResult(plan, result);
    row.worst = v.identity_residual;
    row.pass = result.summary.ok() && v.state == experiment::RunVerdict::State::kPass;
    row.note = std::string("run ") + result.summary.status + ", verdict " + v.name() +
               (v.failed_checks.empty() ? "" : " (" + v.failed_checks + ")") + (v.reason.empty() ? "" : " (" + v.reason + ")");
  } catch (const experiment::ConfigError& e) {
    row.judged = false;
    row.tolerance = "-";
    row.note = std::string("not accepted by the law: ") + OneLine(e.what());
  }
  return row;
}

/// The table (check, worst residual, tolerance, pass) and its last line; true if every judged
/// row passed.
bool PrintRows(const std::vector<Row>& rows, const std::string& name) {
  size_t width = 5;
  for (const Row& r : rows) width = std::max(width, r.check.size());
  bool all = true;
  std::cout << std::string(width - 5, ' ') << "check  worst residual  tolerance  pass\n";
  for (const Row& r : rows) {
    all = all && (r.pass || !r.judged);
    char buf[64];
    std::snprintf(buf, sizeof(buf), "%14.3e", r.worst);
    std::cout << std::string(width - r.check.size(), ' ') << r.check << "  " << buf << "  " << r.tolerance
              << std::string(r.tolerance.size() < 9 ? 9 - r.tolerance.size() : 0, ' ') << "  " << (!r.judged ? "-" : r.pass ? "yes" : "NO")
              << (r.note.empty() ? "" : "  " + r.note) << "\n";
  }
  std::cout << (all ? "pass" : "FAIL") << ": " << name << "\n";
  return all;
}

}  // namespace

int LawCheck(const std::vector<std::string>& words, const std::string&) {
  po::options_description opts("atc law check options");
  opts.add_options()("help,h", "this help")("law-path", po::value<std::string>(), "where NAME.so is (as controller.law_path)")(
      "config", po::value<std::string>(), "INI file of the gains and settings to check with (default: atc's defaults)")(
      "states", po::value<std::string>(), "random states per check (default 200)")(
      "seed", po::value<std::string>(), "seed of the random states (default 20201)")(
      "t-final", po::value<std::string>(), "length of each short run in s (default 2)");
  const Args a = Parse(words, opts, true, true, "law check");
  if (a.has("help")) {
    std::cout << "usage: atc law check NAME [--law-path DIR] [--config FILE] [--section.key=value ...]\n"
                 "the property suite of atc's tests on a built-in or module law; a table (check, worst residual, "
                 "tolerance, pass), exit 4 if a check fails\n\n"
              << opts;
    return kExitOk;
  }
  if (a.positional.size() != 1) throw UsageError("atc law check: one NAME is required (a controller.type)");
  const int states = a.has("states") ? ParseCount<int>("states", a.str("states"), 1, 1000000) : 200;
  const unsigned long seed = a.has("seed") ? ParseCount<unsigned long>("seed", a.str("seed"), 0, kMaxSeed) : 20201;
  double t_final = 2.0;
  if (a.has("t-final")) {
    t_final = std::atof(a.str("t-final").c_str());
    if (!(t_final > 0.0 && t_final <= 1000.0)) throw UsageError("--t-final = '" + a.str("t-final") + "': expected a time in (0, 1000] s");
  }
  // controller.mutation other than none checks that mutant (what shows the suite can fail); its
  // own mutations are then not run.
  const experiment::Config cfg = CheckedConfig(a);
  const experiment::ControllerType& type = experiment::FindControllerType(cfg.controller.type);
  const experiment::LawModule* module = experiment::FindLawModule(type.name);
  std::cout << "atc law check " << type.name << " (" << (module ? "module " + module->path + ", hash " + module->hash : std::string("built in"))
            << "): " << states << " random states, seed " << seed << "\n";

  std::vector<Row> rows;
  // 1. The certificate's identity.
  const double w = IdentityResidual(cfg, states, seed);
  rows.push_back({"certificate identity dV/dt + grad V . f = dissipation + defect", w, "1e-10", w < 1e-10, ""});
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  rows.push_back(JacobianRow(cfg, *model, states, seed));
  rows.push_back(ReferenceRow(cfg, type, states, seed));
  for (Row& r : MutationRows(cfg, type, states, seed)) rows.push_back(std::move(r));
  rows.push_back(GainConditionRow(cfg, *model, states, seed));
  for (const char* traj : {"circle", "setpoint", "sines"}) rows.push_back(ShortRunRow(cfg, traj, t_final));
  return PrintRows(rows, type.name) ? kExitOk : kExitCheckFailed;
}

}  // namespace atc::cli
