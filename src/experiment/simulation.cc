#include "atc/experiment/simulation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>

#include <Eigen/Core>

#include "atc/closed_loop/closed_loop.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool AllFinite(const double* v, int n) {
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

}  // namespace

void SampleLog::Resize(int n, int states_per_sample, int channels_per_sample) {
  state_size = states_per_sample;
  channel_size = channels_per_sample;
  states.assign(static_cast<size_t>(n) * state_size, kNaN);
  channels.assign(static_cast<size_t>(n) * channel_size, kNaN);
}

void CalcFiguresOfMerit(const Config& cfg, const closed_loop::Model& model, const std::vector<double>& time,
                        const SampleLog& log, int reached, RunSummary* out) {
  namespace ch = closed_loop::channel;
  RunSummary& sum = *out;
  auto vec = [&](int k, int offset) { return Eigen::Map<const Eigen::Vector2d>(log.channel(k) + offset); };
  auto V = [&](int k) { return log.channel(k)[ch::kV]; };
  const int last = std::max(reached, 1) - 1;
  sum.final_position_error = (vec(last, ch::kX) - vec(last, ch::kXd)).norm();
  sum.V0 = V(0);
  sum.V_end = V(last);
  sum.max_V_increase = 0.0;
  sum.max_V_rate_claimed = -std::numeric_limits<double>::infinity();
  sum.peak_tau = 0.0;
  sum.control_effort = 0.0;
  sum.convergence_time = 0.0;
  double prev_tau2 = 0.0;
  for (int k = 0; k <= last; ++k) {
    const double tau2 = vec(k, ch::kTau).squaredNorm();
    if (k > 0) {
      const double h = time[k] - time[k - 1];
      sum.max_V_increase = std::max(sum.max_V_increase, V(k) - V(k - 1));
      sum.control_effort += 0.5 * h * (tau2 + prev_tau2);  // trapezoid
    }
    prev_tau2 = tau2;
    sum.max_V_rate_claimed = std::max(sum.max_V_rate_claimed, log.channel(k)[ch::kVRateClaimed]);
    sum.peak_tau = std::max(sum.peak_tau, vec(k, ch::kTau).cwiseAbs().maxCoeff());
    if ((vec(k, ch::kX) - vec(k, ch::kXd)).norm() >= cfg.output.converged_px)
      sum.convergence_time = k < last ? time[k + 1] : std::numeric_limits<double>::infinity();
  }
  // A run that stopped early has not converged, whatever its last samples say.
  if (reached < static_cast<int>(time.size())) sum.convergence_time = std::numeric_limits<double>::infinity();
  sum.figures.assign(model.figures().size(), kNaN);
  model.CalcFigures(log.View(time, std::max(reached, 1)), sum.figures.data());
}

int SampleCount(const Config& cfg) {
  return static_cast<int>(std::floor(cfg.solver.t_final * cfg.output.rate_hz + 1e-9)) + 1;
}

std::vector<double> SampleTimes(const Config& cfg) {
  std::vector<double> t(SampleCount(cfg));
  for (size_t k = 0; k < t.size(); ++k) t[k] = static_cast<double>(k) / cfg.output.rate_hz;
  return t;
}

solver::SolverOptions MakeSolverOptions(const Config& cfg, const closed_loop::Model& model) {
  std::vector<int> sizes;
  for (const closed_loop::Slice& b : model.blocks())
    if (!b.discrete) sizes.push_back(b.size);  // the held inputs are not integrated
  solver::SolverOptions o = MakeSolverOptions(cfg.solver, sizes);
  o.event_rate_hz = DeclaredEventRate(cfg, model);
  if (cfg.solver.method == solver::Method::kAuto && o.event_rate_hz > 0.0) o.stiffness_hz = StiffnessEstimate(cfg);
  return o;
}

void ModelSystem::Set(const closed_loop::Model& model) {
  model_ = &model;
  saw_non_finite_ = false;
  held_ = model.integrated_size() != model.size();
  z_.assign(held_ ? model.size() : 0, 0.0);
  f_.assign(held_ ? model.size() : 0, 0.0);
}

void ModelSystem::SetHeld(const double* z) {
  if (held_) std::copy(z, z + model_->size(), z_.begin());
}

const double* ModelSystem::Full(const double* z) {
  if (!held_) return z;
  std::copy(z, z + model_->integrated_size(), z_.begin());
  return z_.data();
}

int ModelSystem::CalcRhs(double t, const double* z, double* zdot) noexcept {
  bool finite;  // checked by the model at its compile-time size
  if (held_) {
    finite = model_->CalcRhs(t, Full(z), f_.data());
    std::copy(f_.begin(), f_.begin() + model_->integrated_size(), zdot);
  } else {
    finite = model_->CalcRhs(t, z, zdot);
  }
  if (!finite) {
    saw_non_finite_ = true;
    return 1;
  }
  return 0;
}

int ModelSystem::CalcJacobian(double t, const double* z, const double* /*fz*/, double* J) noexcept {
  return model_->CalcJacobian(t, Full(z), J) ? 0 : 1;  // column-major
}

int ModelSystem::CalcRoots(double t, const double* z, double* g) noexcept {
  const double* full = Full(z);
  model_->CalcStops(t, full, g);
  if (model_->kink_count() > 0) model_->CalcKinks(t, full, g + model_->stops().size());
  return 0;
}

int FaultInjectingSystem::CalcRhs(double t, const double* z, double* zdot) noexcept {
  const int rc = inner_.CalcRhs(t, z, zdot);
  if (!fired_ && t < fault_time_) return rc;
  using F = SolverConfig::Fault;
  if (fault_ == F::kRecoverableOnce) {
    if (fired_) return rc;
    fired_ = true;
    return 1;
  }
  fired_ = true;
  if (fault_ == F::kRecoverableAlways) return 1;
  if (fault_ == F::kUnrecoverable) return -1;
  zdot[0] = kNaN;  // a non-finite f: recoverable, as ModelSystem reports one
  injected_nan_ = true;
  return 1;
}

Simulator::Simulator() = default;
Simulator::~Simulator() = default;

std::string Simulator::linear_solver_used() const { return integrator_ ? integrator_->linear_solver_name() : ""; }

void Simulator::Run(const Config& cfg, RunResult& out, const RecordOptions& record) {
  const auto start = std::chrono::steady_clock::now();
  model_ = MakeModel(cfg);
  const closed_loop::Model& model = *model_;
  system_.Set(model);
  solver::OdeSystem* sys = &system_;
  faulty_.reset();
  if (cfg.solver.fault != SolverConfig::Fault::kNone) {
    faulty_ = std::make_unique<FaultInjectingSystem>(system_, cfg.solver.fault, cfg.solver.fault_time);
    sys = faulty_.get();
  }
  const solver::SolverOptions options = MakeSolverOptions(cfg, model);
  if (!integrator_ || integrated_ != sys || integrator_->size() != model.size() ||
      integrator_->options().method != options.method || integrator_->options().linear_solver != options.linear_solver) {
    integrator_.reset();
    integrator_ = solver::MakeIntegrator(*sys, options);
    integrated_ = sys;
  }

  out.time = SampleTimes(cfg);
  const int N = static_cast<int>(out.time.size());
  const int n = model.size();
  SampleLog& log = out.log;
  log.Resize(N, n, model.channel_size());
  RunSummary& sum = out.summary;
  sum = RunSummary{};
  CertifiedSamples& cert = out.certified;
  cert.samples = 0;
  const bool certify = cfg.output.verify;
  if (certify) {  // sized once; a reused RunResult keeps its capacity
    cert.f.resize(static_cast<size_t>(N) * n);
    cert.V.resize(N);
    cert.claimed.resize(N);
    cert.margin_norm2.resize(N);
  }

  // Samples [0, done) have their channels; [done, k) only their states.
  const int block = std::max(1, record.block_samples);
  std::exception_ptr sink_error;
  int done = 0;
  auto flush = [&](int upto) {
    while (done < upto) {
      const int k1 = std::min(upto, done + block);
      for (int k = done; k < k1; ++k) {
        if (certify) {
          const closed_loop::CertificateSample c = model.CalcChannelsCertified(
              out.time[k], log.state(k), log.channel(k), cert.f.data() + static_cast<size_t>(k) * n);
          cert.V[k] = c.V;
          cert.claimed[k] = c.claimed();
          cert.margin_norm2[k] = c.margin_norm2;
          cert.samples = k + 1;
        } else {
          model.CalcChannels(out.time[k], log.state(k), log.channel(k));
        }
      }
      if (record.block && !sink_error) {
        try {
          record.block(done, k1);
        } catch (...) {
          sink_error = std::current_exception();
        }
      }
      done = k1;
    }
  };

  model.InitialState(log.state(0));
  // A loop with held inputs has events (experiment/events.h): the integrator stops on each
  // update and restarts after it, so that f is smooth within every step.
  const int nc = model.integrated_size();
  std::unique_ptr<Events> events;
  std::vector<double> capture;
  if (nc != n) {
    events = std::make_unique<Events>(cfg, model);
    events->Start(log.state(0));
    capture.resize(n);
  }
  system_.SetHeld(log.state(0));
  double* held = system_.full();  // the current full state; its held part is what f reads
  integrator_->Reset(0.0, log.state(0), options);
  const double t_final = cfg.solver.t_final;
  auto stop_at_next_update = [&] {
    if (events && events->next_update() < t_final) integrator_->SetStopTime(events->next_update());
  };
  stop_at_next_update();
  const int n_stops = static_cast<int>(model.stops().size());
  int k = 1;  // the next sample to fill
  while (k < N) {
    const solver::AdvanceResult r = integrator_->Step(t_final);
    const bool root = r.kind == solver::AdvanceResult::Kind::kRoot;
    bool stop_root = false;
    if (root)
      for (int i = 0; i < n_stops; ++i) stop_root = stop_root || r.roots[i] != 0;
    if (r.kind != solver::AdvanceResult::Kind::kFailure) {
      // The frames captured within the step, from its interpolant (a capture does not change f).
      bool captured = true;
      while (events && events->next_capture() <= r.t && captured) {
        captured = integrator_->Interpolate(events->next_capture(), capture.data());
        std::copy(held + nc, held + n, capture.begin() + nc);
        if (captured) events->Capture(capture.data());
      }
      if (!captured) {
        sum.status = status::kNonFiniteState;
        sum.message = "a camera frame could not be captured from the solver's interpolant";
        sum.t_end = r.t;
        break;
      }
      // Every sample the step covers (a root or an event ends the step: samples at or after it
      // are not reached, or belong to after the event); the interpolant is that of the step just taken.
      // A sample within rounding of an event (experiment/events.h: 1e-12 (1 + t)) is at the
      // event, and shows the state after it.
      const bool at_event = r.tstop || (root && !stop_root);
      const double before = at_event ? r.t - 1e-12 * (1.0 + std::fabs(r.t)) : r.t;
      auto covered = [&](int i) { return root || at_event ? out.time[i] < before : out.time[i] <= r.t; };
      while (k < N && covered(k)) {
        double* zk = log.state(k);
        if (!integrator_->Interpolate(out.time[k], zk)) break;
        if (nc != n) std::copy(held + nc, held + n, zk + nc);
        if (!AllFinite(zk, n)) break;
        ++k;
      }
      if (k - done >= block) flush(k - (k - done) % block);
      if (k < N && covered(k)) {  // interpolation failed or gave a non-finite state
        std::fill(log.state(k), log.state(k) + n, kNaN);
        sum.status = status::kNonFiniteState;
        sum.message = "the state is not finite";
        sum.t_end = out.time[k];
        break;
      }
      sum.t_end = r.t;  // after the last sample, replaced by t_final below
    }
    if (k >= N) break;  // a root or failure after the last sample does not count
    if (root && !stop_root) {  // a kink: the torque reached a limit; restart on it
      integrator_->Interpolate(r.t, held);
      events->Kink(held);
      integrator_->Restart(r.t, held);
      stop_at_next_update();
      continue;
    }
    if (root) {
      sum.t_end = r.t;
      for (int i = 0; i < n_stops; ++i)
        if (r.roots[i] != 0) {
          sum.status = model.stops()[i].status;
          sum.message = model.stops()[i].message;
          break;
        }
      break;
    }
    if (r.kind == solver::AdvanceResult::Kind::kFailure) {
      sum.t_end = r.t;
      const bool non_finite = system_.saw_non_finite() || (faulty_ && faulty_->injected_non_finite());
      sum.status = non_finite ? status::kNonFiniteState : r.flag_name;
      sum.message = r.flag_name + (r.message.empty() ? "" : ": " + r.message);
      break;
    }
    if (r.tstop && events) {  // an update of the held inputs: f jumps, so restart
      integrator_->Interpolate(r.t, held);
      events->Update(r.t, held);
      integrator_->Restart(r.t, held);
      stop_at_next_update();
    }
  }
  const int reached = k;
  flush(reached);
  if (sum.ok()) sum.t_end = out.time[N - 1];
  sum.outside_theory = model.outside_theory();
  out.samples_reached = reached;
  sum.stats = integrator_->stats();

  CalcFiguresOfMerit(cfg, model, out.time, log, reached, &sum);
  sum.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (sink_error) std::rethrow_exception(sink_error);
}

}  // namespace atc::experiment
