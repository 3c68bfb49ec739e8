// The solver options and the desired trajectory made from a configuration.
#include "atc/experiment/config.h"

#include "atc/closed_loop/model.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;

control::DesiredTrajectory MakeTrajectory(const TrajectoryConfig& t) {
  if (t.type == "circle") return control::DesiredTrajectory::Circle(t.center, t.radius, t.omega);
  if (t.type == "setpoint") return control::DesiredTrajectory::SetPoint(t.point);
  control::DesiredTrajectory d;
  d.set_offset(t.offset);
  const std::vector<double>* axes[2] = {&t.u_sines, &t.v_sines};
  for (int axis = 0; axis < 2; ++axis)
    for (size_t j = 0; j + 2 < axes[axis]->size(); j += 3)
      d.AddTerm(axis, {(*axes[axis])[j], (*axes[axis])[j + 1], (*axes[axis])[j + 2]});
  return d;
}

solver::SolverOptions MakeSolverOptions(const SolverConfig& s, const std::vector<int>& block_sizes) {
  solver::SolverOptions o;
  o.method = s.method;
  o.rtol = s.rtol;
  if (s.atol.size() == 1) {
    o.atol = s.atol;
  } else {  // per block: expand to one value per state component
    o.atol.clear();
    for (size_t b = 0; b < block_sizes.size() && b < s.atol.size(); ++b)
      for (int i = 0; i < block_sizes[b]; ++i) o.atol.push_back(s.atol[b]);
  }
  o.max_step = s.max_step;
  o.initial_step = s.initial_step;
  o.max_order = s.max_order;
  o.max_total_steps = s.max_steps;
  o.analytic_jacobian = s.ad_jacobian;
  o.linear_solver = s.linear_solver;
  o.jac_eval_frequency = s.jac_eval_frequency;
  o.lsetup_frequency = s.lsetup_frequency;
  o.nonlin_conv_coef = s.nonlin_conv_coef;
  o.max_nonlin_iters = s.max_nonlin_iters;
  o.stab_lim_det = s.stab_lim_det;
  o.rk_table = s.rk_table == "default" ? "" : s.rk_table;
  o.keep_jacobian_at_restart = s.keep_jacobian_at_restart;
  return o;
}

// issue 27 (arkode): what solver.method = auto reads of the run's events and stiffness.
double DeclaredEventRate(const Config& cfg, const closed_loop::Model& model) {
  if (model.integrated_size() == model.size()) return 0.0;  // no held inputs: no events
  const EffectsConfig& e = cfg.effects;
  // Deliveries of frames (every 1 / fps, shifted by the latency) and ticks of the hold stop the
  // integrator; captures do not (they are read from its interpolant), a payload is one event,
  // and kinks (Model::kink_count) are roots whose number is not known in advance.
  return (e.camera_sampled() ? e.fps : 0.0) + (e.torque_held() ? e.rate_hz : 0.0);
}

double StiffnessEstimate(const Config& cfg) {
  Config unlimited = cfg;
  unlimited.effects.tau_max.setZero();  // 0: no limit
  unlimited.effects_loop = UsesEffectsLoop(cfg);  // the same state layout, limits or not
  const std::unique_ptr<closed_loop::Model> model = MakeModel(unlimited);
  ModelSystem sys;
  sys.Set(*model);
  std::vector<double> z0(model->size());
  model->InitialState(z0.data());
  sys.SetHeld(z0.data());
  return solver::SpectralRadius(sys, 0.0, z0.data());
}

}  // namespace atc::experiment
