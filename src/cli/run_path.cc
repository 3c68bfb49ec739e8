// The one run path of atc run (src/cli/run_path.h): plan -> simulate -> verify -> write.
#include "run_path.h"

#include "atc/analysis/verification.h"
#include "atc/experiment/law_modules.h"
#include "atc/experiment/memory.h"
#include "atc/solver/cvode_integrator.h"
#include "atc/version.h"

namespace atc::cli {

experiment::RunPlan SingleRunPlan(experiment::Config cfg) {
  if (cfg.sweep.runs != 0 || !cfg.sweep.keys.empty()) experiment::Validate(cfg);
  cfg.sweep = experiment::SweepConfig{};
  experiment::RunPlan plan = experiment::MakeRunPlan(cfg);
  RequireRunBudget(plan);
  return plan;
}

void RequireRunBudget(const experiment::RunPlan& plan) {
  const experiment::Config& cfg = plan.config;
  experiment::RequireWithinBudget(experiment::RunBytes(cfg, *plan.model, cfg.output.verify), "this run",
                                  std::to_string(experiment::SampleCount(cfg)) + " samples" +
                                      (cfg.output.verify ? ", verified" : ""));
}

io::Provenance BuildProvenance(const std::string& controller_type) {
  io::Provenance p;
  p.sundials_version = solver::CvodeIntegrator::SundialsVersion();
  p.sundials_build = ATC_SUNDIALS_BUILD;
  if (const experiment::LawModule* m = experiment::FindLawModule(controller_type)) {
    p.law_module = m->name;
    p.law_module_hash = m->hash;
    p.law_module_path = m->path;
  }
  return p;
}

void RunToFile(const experiment::RunPlan& plan, experiment::Simulator& sim, const std::string& path,
               const RunFileOptions& opt, FinishedRun* out) {
  io::CheckOutputPath(path, opt.force);
  io::PendingOutput file(path, opt.force);
  const closed_loop::Model& model = *plan.model;
  io::RunFileWriter w(file.tmp(), io::MakeMeta(plan.config, model, "run", opt.command_line, BuildProvenance(plan.config.controller.type)), model,
                      plan.time, 1, plan.config.output.compress);
  file.Created();
  experiment::RunResult& r = out->result;
  sim.Run(plan, r);                                                    // experiment
  out->verdict = plan.config.output.verify ? analysis::VerifyResult(plan, r) : experiment::RunVerdict{};  // analysis
  w.WriteSamples(r.log, 0, plan.time.size());                          // io: one write per dataset
  w.AppendRow(io::MakeRunRow(0, 0, r.summary, out->verdict), r.summary.figures, {});
  w.Close();
  if (opt.before_publish) opt.before_publish(file.tmp());
  file.Commit();
}

}  // namespace atc::cli
