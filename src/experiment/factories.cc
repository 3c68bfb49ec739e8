// The solver options and the desired trajectory made from a configuration.
#include "atc/experiment/config.h"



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
  return o;
}

}  // namespace atc::experiment
