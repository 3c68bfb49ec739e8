#include "atc/analysis/audit.h"

#include "atc/experiment/simulation.h"

namespace atc::analysis {

AuditResult AuditRun(const experiment::Config& cfg, const RunVerification& v) {
  experiment::Config tight = cfg;
  tight.solver.rtol /= 100.0;
  for (double& x : tight.solver.atol) x /= 100.0;
  tight.output.verify = false;  // VerifyRun below recomputes: the recorder need not keep f for it
  experiment::Simulator sim;
  experiment::RunResult r;
  sim.Run(tight, r);
  const RunVerification t = VerifyRun(tight, r.time, r.log);
  AuditResult out;
  bool any_real = false;
  auto verdict = [&](const std::string& name, double before, double after, bool after_pass) {
    const bool noise = after_pass || (before > 0 && after < 0.1 * before);
    out.checks.emplace_back(name, noise ? "noise (shrinks with the tolerance)" : "real (persists at 100x tighter tolerance)");
    any_real |= !noise;
  };
  bool any_failed = false;
  for (const CheckResult& c : v.checks) {
    if (c.pass) continue;
    any_failed = true;
    if (c.id == Check::kComplete) {  // the stored data, not the solver: a re-simulation cannot tell
      out.checks.emplace_back(c.name, "real (the stored trajectory lacks samples its row implies)");
      any_real = true;
      continue;
    }
    if (c.id == Check::kSegments || c.id == Check::kHeld) {  // exact statements about the file, not noise
      out.checks.emplace_back(c.name, "real (the stored held inputs are not what the /config's events give)");
      any_real = true;
      continue;
    }
    const CheckResult& ct = t.check(c.id);
    if (c.name == "rate" || c.name == "margin") verdict(c.name, c.worst, ct.worst, ct.pass);
    else verdict(c.name, static_cast<double>(c.violations), static_cast<double>(ct.violations), ct.pass);
  }
  if (!any_failed) verdict("monotone (largest V rise)", v.max_V_increase_rel, t.max_V_increase_rel, t.max_V_increase_rel <= 0.0);
  out.verdict = any_real ? "real violation" : "integration noise";
  return out;
}

}  // namespace atc::analysis
