#include "atc/experiment/simulation.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <limits>
#include <mutex>
#include <optional>
#include <thread>

#include <Eigen/Eigenvalues>

#include "atc/lyapunov/lyapunov.h"

namespace atc::experiment {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
using closed_loop::State;
using closed_loop::StateLayout;

template <typename V> void Put(std::vector<double>& dst, int k, const V& v) {
  const int n = static_cast<int>(v.size());
  for (int i = 0; i < n; ++i) dst[static_cast<size_t>(k) * n + i] = v[i];
}

}  // namespace

void Trajectory::Resize(int n) {
  const size_t N = static_cast<size_t>(n);
  for (auto* v : {&q, &qdot, &x, &x_hat, &x_d, &xdot, &x_hat_dot, &x_d_dot, &tau}) v->assign(2 * N, kNaN);
  theta_d_hat.assign(5 * N, kNaN);
  theta_k_hat.assign(4 * N, kNaN);
  for (auto* v : {&V, &Vdot, &det_J_hat}) v->assign(N, kNaN);
}

void CalcFiguresOfMerit(const Config& cfg, const std::vector<double>& time, const Trajectory& tr, int reached,
                        RunSummary* out) {
  RunSummary& sum = *out;
  const camera::FixedCamera cam(cfg.camera, cfg.robot.l1, cfg.robot.l2);
  const Eigen::Matrix<double, 5, 1> theta_d = model::DynamicParameters(cfg.robot);
  const double det0 = std::fabs(camera::JacobianDeterminant<double>(cfg.initial.q, cam.theta_k()));
  auto vec = [&](const std::vector<double>& v, int n, int k) {
    return Eigen::Map<const Eigen::VectorXd>(v.data() + static_cast<size_t>(k) * n, n);
  };
  const int last = std::max(reached, 1) - 1;
  sum.final_e_x = (vec(tr.x_hat, 2, last) - vec(tr.x_d, 2, last)).norm();
  sum.final_position_error = (vec(tr.x, 2, last) - vec(tr.x_d, 2, last)).norm();
  sum.final_x_tilde = (vec(tr.x, 2, last) - vec(tr.x_hat, 2, last)).norm();
  sum.final_e_v = (vec(tr.x_hat_dot, 2, last) - vec(tr.x_d_dot, 2, last)).norm();
  sum.final_theta_k_rel_error = (vec(tr.theta_k_hat, 4, last) - cam.theta_k()).norm() / cam.theta_k().norm();
  sum.final_theta_d_rel_error = (vec(tr.theta_d_hat, 5, last) - theta_d).norm() / theta_d.norm();
  sum.V0 = tr.V[0];
  sum.V_end = tr.V[last];
  sum.max_V_increase = 0.0;
  sum.max_Vdot = -std::numeric_limits<double>::infinity();
  sum.peak_tau = 0.0;
  sum.min_det_ratio = std::numeric_limits<double>::infinity();
  sum.control_effort = 0.0;
  sum.convergence_time = 0.0;
  Eigen::Matrix4d gram = Eigen::Matrix4d::Zero();
  Eigen::Matrix4d prev = Eigen::Matrix4d::Zero();
  double prev_tau2 = 0.0;
  for (int k = 0; k <= last; ++k) {
    const double tau2 = vec(tr.tau, 2, k).squaredNorm();
    const Eigen::Vector2d q = vec(tr.q, 2, k), qd = vec(tr.qdot, 2, k);
    const Eigen::Matrix<double, 2, 4> Yk = camera::KinematicRegressorMatrix<double>(q, qd);
    const Eigen::Matrix4d YtY = Yk.transpose() * Yk;
    if (k > 0) {
      const double h = time[k] - time[k - 1];
      sum.max_V_increase = std::max(sum.max_V_increase, tr.V[k] - tr.V[k - 1]);
      sum.control_effort += 0.5 * h * (tau2 + prev_tau2);  // trapezoid
      gram += 0.5 * h * (YtY + prev);
    }
    prev = YtY;
    prev_tau2 = tau2;
    sum.max_Vdot = std::max(sum.max_Vdot, tr.Vdot[k]);
    sum.peak_tau = std::max(sum.peak_tau, vec(tr.tau, 2, k).cwiseAbs().maxCoeff());
    sum.min_det_ratio = std::min(sum.min_det_ratio, std::fabs(tr.det_J_hat[k]) / det0);
    if ((vec(tr.x, 2, k) - vec(tr.x_d, 2, k)).norm() >= cfg.output.converged_px)
      sum.convergence_time = k < last ? time[k + 1] : std::numeric_limits<double>::infinity();
  }
  // A run that stopped early has not converged, whatever its last samples say.
  if (reached < static_cast<int>(time.size())) sum.convergence_time = std::numeric_limits<double>::infinity();
  const double T = time[last] - time[0];
  sum.pe_index =
      T > 0 ? Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d>(gram, Eigen::EigenvaluesOnly).eigenvalues()(0) / T : 0.0;
}

State<double> StateAt(const Trajectory& t, int k) {
  State<double> z;
  const size_t K = static_cast<size_t>(k);
  for (int i = 0; i < 2; ++i) {
    z(StateLayout::kQ + i) = t.q[2 * K + i];
    z(StateLayout::kQdot + i) = t.qdot[2 * K + i];
    z(StateLayout::kXHat + i) = t.x_hat[2 * K + i];
  }
  for (int i = 0; i < 5; ++i) z(StateLayout::kThetaDHat + i) = t.theta_d_hat[5 * K + i];
  for (int i = 0; i < 4; ++i) z(StateLayout::kThetaKHat + i) = t.theta_k_hat[4 * K + i];
  return z;
}

closed_loop::ClosedLoop MakeClosedLoop(const Config& cfg) {
  const model::TwoLinkArm arm(cfg.robot);
  const camera::FixedCamera cam(cfg.camera, cfg.robot.l1, cfg.robot.l2);
  const control::AdaptiveController ctrl(cfg.controller, cfg.robot.g);
  return closed_loop::ClosedLoop(arm, cam, ctrl, MakeTrajectory(cfg.trajectory));
}

State<double> MakeInitialState(const closed_loop::ClosedLoop& loop, const Config& cfg) {
  return loop.InitialState(cfg.initial.q, cfg.initial.qdot, cfg.initial.x_tilde,
                           cfg.initial.theta_d_hat, cfg.initial.theta_k_hat);
}

int SampleCount(const Config& cfg) {
  return static_cast<int>(std::floor(cfg.solver.t_final * cfg.output.rate_hz + 1e-9)) + 1;
}

std::vector<double> SampleTimes(const Config& cfg) {
  std::vector<double> t(SampleCount(cfg));
  for (size_t k = 0; k < t.size(); ++k) t[k] = static_cast<double>(k) / cfg.output.rate_hz;
  return t;
}

void ClosedLoopSystem::Set(const Config& cfg) {
  loop_.emplace(MakeClosedLoop(cfg));
  const double det0 = camera::JacobianDeterminant<double>(cfg.initial.q, loop_->camera().theta_k());
  det_floor_sq_ = std::pow(cfg.solver.det_threshold * det0, 2);
  qdot_max_sq_ = cfg.solver.qdot_max * cfg.solver.qdot_max;
  saw_non_finite_ = false;
  fault_ = cfg.solver.fault;
  fault_time_ = cfg.solver.fault_time;
  fault_fired_ = false;
}

int ClosedLoopSystem::CalcRhs(double t, const double* z, double* zdot) noexcept {
  Eigen::Map<const State<double>> zm(z);
  Eigen::Map<State<double>> fm(zdot);
  loop_->CalcDerivatives(t, zm, fm);
  // Fault injection (tests): from the first call at t >= fault_time on, whatever t is after.
  if (fault_ != SolverConfig::Fault::kNone && (fault_fired_ || t >= fault_time_)) {
    using F = SolverConfig::Fault;
    if (fault_ == F::kRecoverableOnce && !fault_fired_) {
      fault_fired_ = true;
      return 1;
    }
    if (fault_ != F::kRecoverableOnce) fault_fired_ = true;
    if (fault_ == F::kRecoverableAlways) return 1;
    if (fault_ == F::kUnrecoverable) return -1;
    if (fault_ == F::kNaN) fm(0) = std::numeric_limits<double>::quiet_NaN();
  }
  if (!fm.allFinite()) {
    saw_non_finite_ = true;
    return 1;
  }
  return 0;
}

int ClosedLoopSystem::CalcJacobian(double t, const double* z, const double* /*fz*/, double* J) noexcept {
  Eigen::Map<const State<double>> zm(z);
  Eigen::Map<Eigen::Matrix<double, StateLayout::kSize, StateLayout::kSize>> Jm(J);  // column-major
  Jm = loop_->Jacobian(t, zm);
  return Jm.allFinite() ? 0 : 1;
}

int ClosedLoopSystem::CalcRoots(double /*t*/, const double* z, double* g) noexcept {
  Eigen::Map<const State<double>> zm(z);
  const Eigen::Vector2d q = zm.segment<2>(StateLayout::kQ);
  const Eigen::Vector4d k = zm.segment<4>(StateLayout::kThetaKHat);
  const double det = camera::JacobianDeterminant(q, k);
  g[0] = det * det - det_floor_sq_;
  g[1] = qdot_max_sq_ - zm.segment<2>(StateLayout::kQdot).squaredNorm();
  return 0;
}

Simulator::Simulator() : system_(std::make_unique<ClosedLoopSystem>()) {}
Simulator::~Simulator() = default;

void Simulator::Record(RunResult& out, int k0, int k1) const {
  const closed_loop::ClosedLoop& loop = system_->loop();
  const camera::FixedCamera& cam = loop.camera();
  const control::Gains& gains = loop.controller().gains();
  Trajectory& tr = out.traj;
  for (int k = k0; k < k1; ++k) {
    const Eigen::Map<const State<double>> z(states_.data() + static_cast<size_t>(k) * StateLayout::kSize);
    const double t = out.time[k];
    const control::ControlTerms<double> c = loop.CalcControl(t, z);
    const Eigen::Vector2d q = z.segment<2>(StateLayout::kQ);
    const Eigen::Vector2d qd = z.segment<2>(StateLayout::kQdot);
    Put(tr.q, k, q);
    Put(tr.qdot, k, qd);
    Put(tr.x, k, c.x);
    Put(tr.x_hat, k, z.segment<2>(StateLayout::kXHat));
    Put(tr.x_d, k, c.desired.x);
    Put(tr.xdot, k, camera::ImageJacobian(c.trig, cam.theta_k()) * qd);
    Put(tr.x_hat_dot, k, c.x_hat_dot);
    Put(tr.x_d_dot, k, c.desired.xdot);
    Put(tr.tau, k, c.tau);
    Put(tr.theta_d_hat, k, z.segment<5>(StateLayout::kThetaDHat));
    Put(tr.theta_k_hat, k, z.segment<4>(StateLayout::kThetaKHat));
    tr.V[k] = lyapunov::LyapunovValueFromTerms(loop, c, z);
    tr.Vdot[k] = lyapunov::DissipationRate(c, gains);
    tr.det_J_hat[k] = c.det_J_hat;
  }
}

void Simulator::Run(const Config& cfg, RunResult& out, const RecordOptions& record) {
  const auto start = std::chrono::steady_clock::now();
  system_->Set(cfg);
  const closed_loop::ClosedLoop& loop = system_->loop();
  const solver::SolverOptions options = MakeSolverOptions(cfg.solver);
  if (!integrator_ || integrator_->options().method != options.method ||
      integrator_->options().linear_solver != options.linear_solver)
    integrator_ = std::make_unique<solver::CvodeIntegrator>(*system_, options);

  out.time = SampleTimes(cfg);
  const int N = static_cast<int>(out.time.size());
  out.traj.Resize(N);
  states_.resize(static_cast<size_t>(N) * StateLayout::kSize);
  RunSummary& sum = out.summary;
  sum = RunSummary{};

  // The recorder: samples [done, ready) have their states and wait for the rest. Inline, it
  // runs after each step; concurrent, on its own thread, woken every block_samples samples.
  const int block = std::max(1, record.block_samples);
  std::atomic<int> ready{0};
  std::mutex mutex;
  std::condition_variable wake;
  bool finished = false;  // guarded by mutex
  std::exception_ptr sink_error;
  int done = 0;
  auto flush = [&](int upto) {
    while (done < upto) {
      const int k1 = std::min(upto, done + block);
      Record(out, done, k1);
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
  std::thread worker;
  auto stop_worker = [&](int reached) {  // hands over the last samples and waits for the worker
    if (!worker.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(mutex);
      ready.store(reached, std::memory_order_release);
      finished = true;
    }
    wake.notify_one();
    worker.join();
  };
  // Whatever leaves this function, the worker is stopped first (a joinable thread's destructor
  // would terminate the program).
  struct Joiner {
    decltype(stop_worker)& stop;
    const std::atomic<int>& ready;
    ~Joiner() { stop(ready.load()); }
  } joiner{stop_worker, ready};
  if (record.concurrent) {
    worker = std::thread([&] {
      for (;;) {
        int upto = 0;
        bool last = false;
        {
          std::unique_lock<std::mutex> lock(mutex);
          wake.wait(lock, [&] { return finished || ready.load(std::memory_order_acquire) - done >= block; });
          upto = ready.load(std::memory_order_acquire);
          last = finished;
        }
        flush(last ? upto : upto - (upto - done) % block);
        if (last) return;
      }
    });
  }
  int notified = 0;
  auto publish = [&](int upto) {  // samples [0, upto) have their states
    if (!record.concurrent) {
      if (upto - done >= block) flush(upto - (upto - done) % block);
      return;
    }
    ready.store(upto, std::memory_order_release);
    if (upto - notified >= block) {
      { std::lock_guard<std::mutex> lock(mutex); }
      wake.notify_one();
      notified = upto;
    }
  };

  const State<double> z0 = MakeInitialState(loop, cfg);
  integrator_->Reset(0.0, z0.data(), options);
  std::copy(z0.data(), z0.data() + StateLayout::kSize, states_.data());
  int k = 1;  // the next sample to fill
  publish(1);
  const double t_final = cfg.solver.t_final;
  while (k < N) {
    const solver::AdvanceResult r = integrator_->Step(t_final);
    if (r.kind != solver::AdvanceResult::Kind::kFailure) {
      // Every sample the step covers (a root ends the step: samples at or after it are not
      // reached); the interpolant is that of the step just taken.
      const bool root = r.kind == solver::AdvanceResult::Kind::kRoot;
      auto covered = [&](int i) { return root ? out.time[i] < r.t : out.time[i] <= r.t; };
      while (k < N && covered(k)) {
        double* zk = states_.data() + static_cast<size_t>(k) * StateLayout::kSize;
        if (!integrator_->Interpolate(out.time[k], zk)) break;
        if (!Eigen::Map<const State<double>>(zk).allFinite()) break;
        ++k;
      }
      publish(k);
      if (k < N && covered(k)) {  // interpolation failed or gave a non-finite state
        sum.status = status::kNonFiniteState;
        sum.message = "the state is not finite";
        sum.t_end = out.time[k];
        break;
      }
      sum.t_end = r.t;  // after the last sample, replaced by t_final below
    }
    if (k >= N) break;  // a root or failure after the last sample does not count
    if (r.kind == solver::AdvanceResult::Kind::kRoot) {
      sum.t_end = r.t;
      if (r.roots[0] != 0) {
        sum.status = status::kSingularJacobianEstimate;
        sum.message = "|det J^| fell below solver.det_threshold * |det J(q(0))|";
      } else {
        sum.status = status::kDiverged;
        sum.message = "|q'| exceeded solver.qdot_max";
      }
      break;
    }
    if (r.kind == solver::AdvanceResult::Kind::kFailure) {
      sum.t_end = r.t;
      sum.status = system_->saw_non_finite() ? status::kNonFiniteState : r.flag_name;
      sum.message = r.flag_name + (r.message.empty() ? "" : ": " + r.message);
      break;
    }
  }
  const int reached = k;
  if (record.concurrent) stop_worker(reached);
  else flush(reached);
  if (sum.ok()) sum.t_end = out.time[N - 1];
  out.samples_reached = reached;
  sum.stats = integrator_->stats();

  CalcFiguresOfMerit(cfg, out.time, out.traj, reached, &sum);
  sum.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (sink_error) std::rethrow_exception(sink_error);
}

}  // namespace atc::experiment
