#include "atc/experiment/simulation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <stdexcept>
#include <thread>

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

void ModelSystem::Set(const closed_loop::Model& model) {
  model_ = &model;
  saw_non_finite_ = false;
  cancelled_ = false;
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
  if (cancel_ && cancel_->load(std::memory_order_relaxed)) {  // unrecoverable: CVODE returns at once
    cancelled_ = true;
    return -1;
  }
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
  using F = SolverConfig::Fault;
  if (fault_ == F::kStall) {  // slower, never wrong
    if (t >= fault_time_) std::this_thread::sleep_for(std::chrono::duration<double>(kStallSeconds));
    return inner_.CalcRhs(t, z, zdot);
  }
  const int rc = inner_.CalcRhs(t, z, zdot);
  if (!fired_ && t < fault_time_) return rc;
  if (fault_ == F::kRecoverableOnce) {
    if (fired_) return rc;
    fired_ = true;
    return 1;
  }
  fired_ = true;
  if (fault_ == F::kThrow) return -1;  // the simulator then throws (ThrowIfInjected)
  if (fault_ == F::kRecoverableAlways) return 1;
  if (fault_ == F::kUnrecoverable) return -1;
  zdot[0] = kNaN;  // a non-finite f: recoverable, as ModelSystem reports one
  injected_nan_ = true;
  return 1;
}

void FaultInjectingSystem::ThrowIfInjected() const {
  if (fault_ == SolverConfig::Fault::kThrow && fired_)
    throw std::runtime_error("solver.fault = throw: an internal error injected at t >= " + std::to_string(fault_time_) +
                             " s (TESTING ONLY)");
}

namespace {

/// The recorder of one run (what Simulator::Run used to do inline): once the integrator has
/// filled a sample's state, it computes the sample's channels from it (and, for a run that will
/// be verified, f, V, the claimed rate and |y|^2 from the same evaluation of the law:
/// CertifiedSamples), and hands each complete block of samples to RecordOptions::block. An
/// exception of the block callback stops the calls and is rethrown by Finish.
class SampleRecorder {
 public:
  SampleRecorder(const RunPlan& plan, RunResult& out, const RecordOptions& record)
      : model_(*plan.model), time_(out.time), log_(out.log), cert_(out.certified), record_(record),
        certify_(plan.config.output.verify), block_(std::max(1, record.block_samples)) {
    const int N = static_cast<int>(time_.size()), n = model_.size();
    log_.Resize(N, n, model_.channel_size());
    cert_.samples = 0;
    if (certify_) {  // sized once; a reused RunResult keeps its capacity
      cert_.f.resize(static_cast<size_t>(N) * n);
      cert_.V.resize(N);
      cert_.claimed.resize(N);
      cert_.margin_norm2.resize(N);
    }
  }

  /// Samples [0, done()) have their channels; the integrator has filled the states beyond.
  int done() const { return done_; }
  /// The channels of samples [done(), upto), handed on in blocks of block_samples (the last
  /// one shorter if upto is not on a block's end).
  void Flush(int upto) {
    while (done_ < upto) {
      const int k1 = std::min(upto, done_ + block_);
      for (int k = done_; k < k1; ++k) Channels(k);
      if (record_.block && !sink_error_) {
        try {
          record_.block(done_, k1);
        } catch (...) {
          sink_error_ = std::current_exception();
        }
      }
      done_ = k1;
    }
  }
  /// Flush up to the last complete block before `filled`.
  void FlushCompleteBlocks(int filled) {
    if (filled - done_ >= block_) Flush(filled - (filled - done_) % block_);
  }
  void Finish() const {
    if (sink_error_) std::rethrow_exception(sink_error_);
  }

 private:
  void Channels(int k) {
    if (!certify_) {
      model_.CalcChannels(time_[k], log_.state(k), log_.channel(k));
      return;
    }
    const closed_loop::CertificateSample c = model_.CalcChannelsCertified(
        time_[k], log_.state(k), log_.channel(k), cert_.f.data() + static_cast<size_t>(k) * model_.size());
    cert_.V[k] = c.V;
    cert_.claimed[k] = c.claimed();
    cert_.margin_norm2[k] = c.margin_norm2;
    cert_.samples = k + 1;
  }

  const closed_loop::Model& model_;
  const std::vector<double>& time_;
  SampleLog& log_;
  CertifiedSamples& cert_;
  const RecordOptions& record_;
  const bool certify_;
  const int block_;
  int done_ = 0;
  std::exception_ptr sink_error_;
};

/// The stepping loop of one run: the integrator's steps from the initial state to t_final or
/// the run's stop, the frames captured within each step, the samples each step covers (from
/// its interpolant), and the restarts at events (updates of held inputs, kinks). It fills the
/// states of RunResult::log and the summary's status, message and t_end.
class Integration {
 public:
  Integration(const RunPlan& plan, solver::Integrator& cv, ModelSystem& system,
              const FaultInjectingSystem* faulty, const std::atomic<bool>* cancel, RunResult& out,
              SampleRecorder& recorder)
      : plan_(plan), model_(*plan.model), cv_(cv), system_(system), faulty_(faulty), cancel_(cancel),
        time_(out.time), log_(out.log), sum_(out.summary), recorder_(recorder), N_(static_cast<int>(time_.size())),
        n_(model_.size()), nc_(model_.integrated_size()), n_stops_(static_cast<int>(model_.stops().size())),
        t_final_(plan.config.solver.t_final) {}

  /// Integrates; returns the samples reached (the first one not reached).
  int Run() {
    Start();
    while (k_ < N_) {
      if (Cancelled()) return Cancel(k_);
      const solver::AdvanceResult r = cv_.Step(t_final_);
      const bool root = r.kind == solver::AdvanceResult::Kind::kRoot;
      bool stop_root = false;
      if (root)
        for (int i = 0; i < n_stops_; ++i) stop_root = stop_root || r.roots[i] != 0;
      if (r.kind != solver::AdvanceResult::Kind::kFailure && !StoreStep(r, root, stop_root)) break;
      if (cancelled_) return Cancel(k_);
      if (k_ >= N_) break;  // a root or failure after the last sample does not count
      if (root && !stop_root) {  // a kink: the torque reached a limit; restart on it
        RestartAtEvent(r.t, /*kink=*/true);
        continue;
      }
      if (root) {
        StopAtRoot(r);
        break;
      }
      if (r.kind == solver::AdvanceResult::Kind::kFailure) {
        if (system_.cancelled()) return Cancel(k_);
        Fail(r);
        break;
      }
      if (r.tstop && events_) RestartAtEvent(r.t, /*kink=*/false);  // an update of the held inputs: f jumps
    }
    return k_;
  }

 private:
  /// The initial state, the events of a loop with held inputs (experiment/events.h: the
  /// integrator stops on each update and restarts after it, so that f is smooth within every
  /// step), and the integrator's reset.
  void Start() {
    model_.InitialState(log_.state(0));
    if (nc_ != n_) {
      events_ = std::make_unique<Events>(plan_.config, model_);
      events_->Start(log_.state(0));
      capture_.resize(n_);
    }
    system_.SetHeld(log_.state(0));
    held_ = system_.full();  // the current full state; its held part is what f reads
    cv_.Reset(0.0, log_.state(0), plan_.solver);
    StopAtNextUpdate();
  }

  void StopAtNextUpdate() {
    if (events_ && events_->next_update() < t_final_) cv_.SetStopTime(events_->next_update());
  }

  bool Cancelled() const { return cancel_ && cancel_->load(std::memory_order_relaxed); }
  int Cancel(int reached) {
    sum_.status = status::kCancelled;
    sum_.message = "cancelled before it finished";
    return reached;
  }

  /// What a step that did not fail gives: the frames captured within it, then every sample it
  /// covers. False if the run stops here (a frame or a sample could not be made; status set).
  bool StoreStep(const solver::AdvanceResult& r, bool root, bool stop_root) {
    // The frames captured within the step, from its interpolant (a capture does not change f).
    bool captured = true;
    while (events_ && events_->next_capture() <= r.t && captured) {
      captured = cv_.Interpolate(events_->next_capture(), capture_.data());
      std::copy(held_ + nc_, held_ + n_, capture_.begin() + nc_);
      if (captured) events_->Capture(capture_.data());
    }
    if (!captured) {
      sum_.status = status::kNonFiniteState;
      sum_.message = "a camera frame could not be captured from the solver's interpolant";
      sum_.t_end = r.t;
      return false;
    }
    // Every sample the step covers (a root or an event ends the step: samples at or after it
    // are not reached, or belong to after the event); the interpolant is that of the step just
    // taken. A sample within rounding of an event (experiment/events.h: 1e-12 (1 + t)) is at
    // the event, and shows the state after it.
    const bool at_event = r.tstop || (root && !stop_root);
    const double before = at_event ? r.t - 1e-12 * (1.0 + std::fabs(r.t)) : r.t;
    auto covered = [&](int i) { return root || at_event ? time_[i] < before : time_[i] <= r.t; };
    int since_check = 0;
    while (k_ < N_ && covered(k_)) {
      if (++since_check == kSamplesPerCancelCheck) {
        since_check = 0;
        if (Cancelled()) {
          cancelled_ = true;
          return true;
        }
      }
      double* zk = log_.state(k_);
      if (!cv_.Interpolate(time_[k_], zk)) break;
      if (nc_ != n_) std::copy(held_ + nc_, held_ + n_, zk + nc_);
      if (!AllFinite(zk, n_)) break;
      ++k_;
    }
    recorder_.FlushCompleteBlocks(k_);
    if (k_ < N_ && covered(k_)) {  // interpolation failed or gave a non-finite state
      std::fill(log_.state(k_), log_.state(k_) + n_, std::numeric_limits<double>::quiet_NaN());
      sum_.status = status::kNonFiniteState;
      sum_.message = "the state is not finite";
      sum_.t_end = time_[k_];
      return false;
    }
    sum_.t_end = r.t;  // after the last sample, replaced by t_final by the caller
    return true;
  }

  /// An event at t (an update of the held inputs, or a kink): the state there, the event's
  /// change of the held inputs, and the integrator restarted on it.
  void RestartAtEvent(double t, bool kink) {
    cv_.Interpolate(t, held_);
    if (kink) events_->Kink(held_);
    else events_->Update(t, held_);
    cv_.Restart(t, held_);
    StopAtNextUpdate();
  }

  void StopAtRoot(const solver::AdvanceResult& r) {
    sum_.t_end = r.t;
    for (int i = 0; i < n_stops_; ++i)
      if (r.roots[i] != 0) {
        sum_.status = model_.stops()[i].status;
        sum_.message = model_.stops()[i].message;
        return;
      }
  }

  void Fail(const solver::AdvanceResult& r) {
    if (faulty_) faulty_->ThrowIfInjected();
    sum_.t_end = r.t;
    const bool non_finite = system_.saw_non_finite() || (faulty_ && faulty_->injected_non_finite());
    sum_.status = non_finite ? status::kNonFiniteState : r.flag_name;
    sum_.message = r.flag_name + (r.message.empty() ? "" : ": " + r.message);
  }

  const RunPlan& plan_;
  const closed_loop::Model& model_;
  solver::Integrator& cv_;
  ModelSystem& system_;
  const FaultInjectingSystem* faulty_;
  const std::atomic<bool>* cancel_;
  const std::vector<double>& time_;
  SampleLog& log_;
  RunSummary& sum_;
  SampleRecorder& recorder_;
  const int N_, n_, nc_, n_stops_;
  const double t_final_;
  std::unique_ptr<Events> events_;
  std::vector<double> capture_;
  double* held_ = nullptr;
  int k_ = 1;  // the next sample to fill
  bool cancelled_ = false;
};

}  // namespace

Simulator::Simulator() = default;
Simulator::~Simulator() = default;

std::string Simulator::linear_solver_used() const { return integrator_ ? integrator_->linear_solver_name() : ""; }

void Simulator::SetCancelFlag(const std::atomic<bool>* flag) {
  cancel_ = flag;
  system_.SetCancelFlag(flag);
}

void Simulator::Prepare(const RunPlan& plan) {
  model_ = plan.model;
  const closed_loop::Model& model = *model_;
  system_.Set(model);
  solver::OdeSystem* sys = &system_;
  faulty_.reset();
  const SolverConfig& sc = plan.config.solver;
  if (sc.fault != SolverConfig::Fault::kNone) {
    faulty_ = std::make_unique<FaultInjectingSystem>(system_, sc.fault, sc.fault_time);
    sys = faulty_.get();
  }
  const solver::SolverOptions& options = plan.solver;
  if (!integrator_ || integrated_ != sys || integrator_->size() != model.size() ||
      integrator_->options().method != options.method || integrator_->options().linear_solver != options.linear_solver) {
    integrator_.reset();
    integrator_ = solver::MakeIntegrator(*sys, options);
    integrated_ = sys;
  }
}

void Simulator::Run(const Config& cfg, RunResult& out, const RecordOptions& record) {
  Run(MakeRunPlanOfValidated(cfg), out, record);
}

void Simulator::Run(const RunPlan& plan, RunResult& out, const RecordOptions& record) {
  const auto start = std::chrono::steady_clock::now();
  Prepare(plan);
  out.time = plan.time;
  RunSummary& sum = out.summary;
  sum = RunSummary{};
  SampleRecorder recorder(plan, out, record);
  Integration integration(plan, *integrator_, system_, faulty_.get(), cancel_, out, recorder);
  const int reached = integration.Run();
  out.samples_reached = reached;
  if (sum.status == status::kCancelled) return;  // not a result: its log and figures are incomplete
  recorder.Flush(reached);
  if (sum.ok()) sum.t_end = out.time.back();
  sum.outside_theory = plan.model->outside_theory();
  sum.stats = integrator_->stats();
  CalcFiguresOfMerit(plan.config, *plan.model, out.time, out.log, reached, &sum);
  sum.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  recorder.Finish();
}

}  // namespace atc::experiment
