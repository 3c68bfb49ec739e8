// RunPlan: the validated configuration, its model (made once), the solver options and the sample
// times of one run (include/atc/experiment/run_plan.h).
#include "atc/experiment/run_plan.h"

#include <utility>

#include "atc/experiment/registry.h"
#include "atc/lyapunov/effects_model.h"
#include "config_internal.h"

namespace atc::experiment {
namespace {

RunPlan PlanWith(const Config& cfg, std::shared_ptr<const closed_loop::Model> model) {
  RunPlan plan;
  plan.config = cfg;
  plan.model = std::move(model);
  plan.solver = MakeSolverOptions(cfg, *plan.model);
  plan.time = SampleTimes(cfg);
  return plan;
}

}  // namespace

RunPlan MakeRunPlan(const Config& cfg) { return PlanWith(cfg, detail::ValidateAndMakeModel(cfg)); }

RunPlan MakeRunPlanOfValidated(const Config& cfg) { return PlanWith(cfg, MakeModel(cfg)); }

const std::vector<std::string>& RobustnessFigureNames() {
  static const std::vector<std::string> names(lyapunov::kRobustnessFigures.begin(), lyapunov::kRobustnessFigures.end());
  return names;
}

solver::SolverOptions MakeSolverOptions(const Config& cfg, const closed_loop::Model& model) {
  std::vector<int> sizes;
  for (const closed_loop::Slice& b : model.blocks())
    if (!b.discrete) sizes.push_back(b.size);  // the held inputs are not integrated
  solver::SolverOptions o = MakeSolverOptions(cfg.solver, sizes);
  o.event_rate_hz = DeclaredEventRate(cfg, model);  // issue 27: what solver.method = auto reads
  if (cfg.solver.method == solver::Method::kAuto && o.event_rate_hz > 0.0) o.stiffness_hz = StiffnessEstimate(cfg);
  return o;
}

}  // namespace atc::experiment
