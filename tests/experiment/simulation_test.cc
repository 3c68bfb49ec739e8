#include "atc/experiment/simulation.h"

#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/closed_loop/closed_loop.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

using atc::testing::BlockValues;
using atc::testing::ChannelValues;
using atc::testing::Figure;
namespace ch = closed_loop::channel;

Config Paper(const std::string& trajectory, const std::string& type = "yih_wu_2020") {
  Config c;
  c.trajectory.type = trajectory;
  c.controller.type = type;
  return c;
}

RunResult Simulate(const Config& c) {
  Validate(c);
  Simulator sim;
  RunResult r;
  sim.Run(c, r);
  return r;
}

/// A paper run (circle or setpoint) of one registered controller type.
struct PaperCase {
  std::string type, trajectory;
};
std::vector<PaperCase> PaperCases() {
  std::vector<PaperCase> v;
  for (const ControllerType& t : Registry())
    for (const char* traj : {"circle", "setpoint"}) {
      Config c;
      c.controller.type = t.name;
      c.trajectory.type = traj;
      try {
        Validate(c);  // a set-point law refuses the circle
        v.push_back({t.name, traj});
      } catch (const ConfigError&) {
      }
    }
  return v;
}
class PaperRunTest : public ::testing::TestWithParam<PaperCase> {
 protected:
  Config config() const { return Paper(GetParam().trajectory, GetParam().type); }
  std::string label() const { return GetParam().type + " " + GetParam().trajectory; }
};

/// Along the paper's trajectories, for every type: V' <= 0 at every sample, with V' recomputed
/// from the stored state by automatic differentiation (not the logged value), and the logged
/// claimed rate (yih_wu_2020: -y^T A y) agrees with it.
TEST_P(PaperRunTest, LyapunovRateIsNonPositiveAtEverySample) {
  const Config cfg = config();
  const RunResult r = Simulate(cfg);
  ASSERT_TRUE(r.summary.ok()) << r.summary.status;
  const std::unique_ptr<closed_loop::Model> m = MakeModel(cfg);
  std::vector<double> f(m->size());
  double worst_rate = -INFINITY, worst_mismatch = 0.0, d_max = 0.0;
  for (int k = 0; k < r.samples_reached; ++k) d_max = std::max(d_max, std::fabs(r.log.channel(k)[ch::kVRateClaimed]));
  const double floor = 1e-12 * d_max;  // rounding of V' scales with the run's rates (verification.h)
  for (int k = 0; k < r.samples_reached; ++k) {
    const double vdot = m->Certify(r.time[k], r.log.state(k), f.data()).rate;
    worst_rate = std::max(worst_rate, vdot - floor);
    const double claimed = r.log.channel(k)[ch::kVRateClaimed];
    worst_mismatch = std::max(worst_mismatch, std::fabs(vdot - claimed) / (std::fabs(vdot) + floor + 1e-300));
  }
  atc::testing::Report("max V' over samples, " + label(), worst_rate);
  atc::testing::Report("max |V'_AD - claimed| / |V'| over samples, " + label(), worst_mismatch);
  EXPECT_LE(worst_rate, 0.0);
  EXPECT_LT(worst_mismatch, 1e-8);  // the verifier's identity tolerance
}

/// V(t) is non-increasing up to integration error. Tolerance: V(t_k+1) - V(t_k) <= 200 rtol V(t_k).
/// Why: the true V is non-increasing (V' = -y^T A y <= 0), so any rise comes from the error of
/// the stored states. At these tolerances the global error of every state block is at most
/// 57 rtol relative to the block's size (measured by IntegrationAccuracyTest below), and V is a
/// sum of quadratic forms, whose relative error is at most about twice that of its arguments:
/// 2 x 57 rtol = 114 rtol < 200 rtol. (Measured: V never rises between samples.)
TEST_P(PaperRunTest, LyapunovFunctionIsNonIncreasing) {
  const Config cfg = config();
  const RunResult r = Simulate(cfg);
  auto V = [&](int k) { return r.log.channel(k)[ch::kV]; };
  double worst = 0.0;
  for (int k = 0; k + 1 < r.samples_reached; ++k) {
    const double rise = V(k + 1) - V(k);
    worst = std::max(worst, rise / V(k));
    EXPECT_LE(rise, 200.0 * cfg.solver.rtol * V(k)) << "at t = " << r.time[k];
  }
  atc::testing::Report("largest relative V increase between samples, " + label(), worst);
}

/// The run used the compile-time LU of its own size: no silent fallback to the dense solver.
TEST_P(PaperRunTest, UsesTheFixedSizeLinearSolver) {
  Config cfg = config();
  cfg.solver.t_final = 0.1;
  Validate(cfg);
  Simulator sim;
  RunResult r;
  sim.Run(cfg, r);
  const int n = sim.model().size();
  EXPECT_EQ(sim.linear_solver_used(), "fixed LU " + std::to_string(n) + "x" + std::to_string(n));
  cfg.solver.linear_solver = solver::LinearSolver::kDense;
  sim.Run(cfg, r);
  EXPECT_EQ(sim.linear_solver_used(), "SUNDIALS dense LU");
}

INSTANTIATE_TEST_SUITE_P(Types, PaperRunTest, ::testing::ValuesIn(PaperCases()),
                         [](const auto& info) { return info.param.type + "__" + info.param.trajectory; });

/// Section 5.3: tracking and observer errors go to zero and theta_k^ converges to theta_k.
/// Thresholds are about twice what this implementation measures at rtol 1e-8
/// (|x - x_d| = 0.088 px, |x~| = 0.011 px, |theta_k^ - theta_k| / |theta_k| = 2.4e-4 at t = 10 s).
TEST(PaperClaimsTest, TrackingConvergesAndIdentifiesTheCamera) {
  const Config cfg = Paper("circle");
  const RunResult r = Simulate(cfg);
  const std::unique_ptr<closed_loop::Model> m = MakeModel(cfg);
  ASSERT_TRUE(r.summary.ok());
  EXPECT_LT(r.summary.final_position_error, 0.2);
  EXPECT_LT(Figure(*m, r.summary, "final_x_tilde"), 0.03);
  EXPECT_LT(Figure(*m, r.summary, "final_theta_k_rel_error"), 5e-4);
  const int last = r.samples_reached - 1;
  const double* c = r.log.channel(last);
  EXPECT_LT(std::hypot(c[ch::kXdot] - c[ch::kXdDot], c[ch::kXdot + 1] - c[ch::kXdDot + 1]),
            2.0);  // px/s, against a desired speed of 480-600 px/s
  EXPECT_LT(r.summary.V_end, 1e-3 * r.summary.V0);
  // theta_d^ stays bounded (no convergence to theta_d is claimed).
  for (double v : BlockValues(*m, r.log, "theta_d_hat")) EXPECT_LT(std::fabs(v), 20.0);
}

/// Section 5.4: the set-point is reached in about 0.5 s (measured here: |x - x_d| stays below
/// 5 px from t = 0.471 s on); theta_k^ need not converge (rank-deficient regressor).
TEST(PaperClaimsTest, SetPointIsReachedInAboutHalfASecond) {
  const Config cfg = Paper("setpoint");
  const RunResult r = Simulate(cfg);
  const std::unique_ptr<closed_loop::Model> m = MakeModel(cfg);
  ASSERT_TRUE(r.summary.ok());
  double settled = 0.0;
  for (int k = 0; k < r.samples_reached; ++k) {
    const double* c = r.log.channel(k);
    if (std::hypot(c[ch::kX] - c[ch::kXd], c[ch::kX + 1] - c[ch::kXd + 1]) >= 5.0)
      settled = k + 1 < r.samples_reached ? r.time[k + 1] : INFINITY;  // never past the last sample
  }
  atc::testing::Report("set-point: time after which |x - x_d| < 5 px", settled);
  EXPECT_GT(settled, 0.3);
  EXPECT_LT(settled, 0.7);
  EXPECT_LT(r.summary.final_position_error, 0.1);
  EXPECT_LT(Figure(*m, r.summary, "final_x_tilde"), 1e-3);
  EXPECT_GT(Figure(*m, r.summary, "final_theta_k_rel_error"), 0.05);  // not identified, as the paper says
}

/// The paper's runs at rtol 1e-6 and 1e-8 agree with rtol 1e-11 to within 100 rtol, block by
/// block, relative to each block's largest magnitude (measured: 35 rtol at 1e-6, 57 rtol at 1e-8,
/// in the tracking run; 25 and 47 with CVODE's default Newton settings).
TEST(IntegrationAccuracyTest, ErrorScalesWithTheTolerance) {
  for (const std::string type : {"circle", "setpoint"}) {
    Config ref_cfg = Paper(type);
    ref_cfg.solver.rtol = 1e-11;
    ref_cfg.solver.atol = {1e-13};
    const RunResult ref = Simulate(ref_cfg);
    for (double rtol : {1e-6, 1e-8}) {
      Config c = Paper(type);
      c.solver.rtol = rtol;
      c.solver.atol = {rtol * 1e-2};
      const RunResult r = Simulate(c);
      double worst = 0.0;
      const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
      for (const closed_loop::Slice& block : m->blocks()) {
        const std::vector<double> a = BlockValues(*m, r.log, block.name);
        const std::vector<double> b = BlockValues(*m, ref.log, block.name);
        double err = 0.0, scale = 0.0;
        for (size_t i = 0; i < a.size(); ++i) {
          err = std::max(err, std::fabs(a[i] - b[i]));
          scale = std::max(scale, std::fabs(b[i]));
        }
        worst = std::max(worst, err / scale);
      }
      char label[96];
      std::snprintf(label, sizeof(label), "%s: worst block error / rtol at rtol %g", type.c_str(), rtol);
      atc::testing::Report(label, worst / rtol);
      EXPECT_LT(worst, 100.0 * rtol) << type << " rtol " << rtol;
    }
  }
}

/// A CVODE instance reused across runs (CVodeReInit) gives the same bits as a fresh one.
TEST(SimulatorTest, ReuseIsBitwiseIdentical) {
  Config a = Paper("circle"), b = Paper("setpoint");
  a.solver.t_final = b.solver.t_final = 2.0;
  Simulator sim;
  RunResult first, other, again;
  sim.Run(a, first);
  sim.Run(b, other);
  sim.Run(a, again);
  EXPECT_EQ(first.log.states, again.log.states);
  EXPECT_EQ(first.log.channels, again.log.channels);
  EXPECT_EQ(first.summary.stats.steps, again.summary.stats.steps);
  const RunResult fresh = Simulate(a);
  EXPECT_EQ(fresh.log.states, first.log.states);
  // Another controller type in between (another size) and back.
  Simulator mixed;
  RunResult x, y, z;
  mixed.Run(a, x);
  Config sl = a;
  sl.controller.type = "slotine_li_known_kinematics";
  mixed.Run(sl, y);
  EXPECT_EQ(y.log.state_size, 9);
  mixed.Run(a, z);
  EXPECT_EQ(x.log.states, z.log.states);
}

// Initial estimates drawn from U(0.2, 1.8) x truth that make J^ singular, and that diverge
// (found by a 200-run scan; 3 and 7 of 200 runs respectively).
Config SingularCase() {
  Config c;
  c.initial.theta_d_hat << 4.00939737271433, 1.2705026394589243, 1.2413282344942416, 1.7358727963023646,
      0.999468328420663;
  c.initial.theta_k_hat << 682.1978801036171, 250.52405815654228, 890.5751209761698, 847.9736275236658;
  return c;
}
Config DivergingCase() {
  Config c;
  c.initial.theta_d_hat << 5.272279933609266, 1.6244424852409105, 2.0353108162010702, 2.859277440345993,
      1.2044165488568652;
  c.initial.theta_k_hat << 104.07370600772461, 174.67492713990012, 519.1387158996772, 941.7679724267146;
  return c;
}

void ExpectPaddedAfterStop(const RunResult& r) {
  ASSERT_LT(r.samples_reached, static_cast<int>(r.time.size()));
  EXPECT_GT(r.time[r.samples_reached], r.summary.t_end - 1e-12);
  EXPECT_LE(r.time[r.samples_reached - 1], r.summary.t_end);
  for (size_t k = r.samples_reached; k < r.time.size(); ++k) ASSERT_TRUE(std::isnan(r.log.channel(k)[ch::kV]));
  for (int k = 0; k < r.samples_reached; ++k) ASSERT_TRUE(std::isfinite(r.log.channel(k)[ch::kV]));
}

TEST(FailureTest, SingularJacobianEstimateIsDetectedByRootFinding) {
  const Config c = SingularCase();
  const RunResult r = Simulate(c);
  EXPECT_EQ(r.summary.status, "singular_jacobian_estimate");
  EXPECT_NEAR(r.summary.t_end, 0.733, 0.01);
  ExpectPaddedAfterStop(r);
  // Stopped at the threshold: the last stored sample is above it.
  EXPECT_GT(Figure(*MakeModel(c), r.summary, "min_det_ratio"), c.solver.det_threshold);
}

TEST(FailureTest, DivergenceIsDetected) {
  const RunResult r = Simulate(DivergingCase());
  EXPECT_EQ(r.summary.status, "diverged");
  EXPECT_LT(r.summary.t_end, 1.0);
  ExpectPaddedAfterStop(r);
}

TEST(FailureTest, TooSmallQdotBoundDiverges) {
  Config c;
  c.solver.qdot_max = 1.0;
  const RunResult r = Simulate(c);
  EXPECT_EQ(r.summary.status, "diverged");
  ExpectPaddedAfterStop(r);
}

TEST(FailureTest, StepLimitNamesTheCvodeFlag) {
  Config c;
  c.solver.max_steps = 200;
  const RunResult r = Simulate(c);
  EXPECT_EQ(r.summary.status, "CV_TOO_MUCH_WORK");
  EXPECT_LE(r.summary.stats.steps, 200);
  EXPECT_NE(r.summary.message.find("solver.max_steps"), std::string::npos);
  ExpectPaddedAfterStop(r);
}

/// The output grid does not change the solution: the steps are those of one CVode call to
/// t_final, and the last sample equals that call's interpolated state.
TEST(SimulatorTest, OutputGridDoesNotChangeTheSteps) {
  Config c = Paper("circle");
  c.solver.t_final = 2.0;
  const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
  ModelSystem sys;
  sys.Set(*m);
  const solver::SolverOptions o = MakeSolverOptions(c, *m);
  solver::CvodeIntegrator cv(sys, o);
  Eigen::VectorXd z0(m->size()), bare(m->size());
  m->InitialState(z0.data());
  cv.Reset(0.0, z0.data(), o);
  ASSERT_EQ(cv.AdvanceTo(c.solver.t_final, bare.data()).kind, solver::AdvanceResult::Kind::kReached);
  for (double rate : {1.0, 1000.0}) {
    c.output.rate_hz = rate;
    const RunResult r = Simulate(c);
    ASSERT_TRUE(r.summary.ok());
    EXPECT_EQ(r.summary.stats.steps, cv.stats().steps) << rate;
    EXPECT_EQ(r.summary.stats.rhs_evals, cv.stats().rhs_evals) << rate;
    const Eigen::Map<const Eigen::VectorXd> last(r.log.state(r.samples_reached - 1), m->size());
    EXPECT_LE((last - bare).cwiseAbs().maxCoeff(), 1e-9 * bare.cwiseAbs().maxCoeff()) << rate;
  }
}

/// Equal bit for bit (NaN padding included).
bool SameBits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

/// Recording block by block gives the same bits as one block, for a run that finishes and for
/// one stopped by a root; the block callback sees every sample once, in order.
TEST(SimulatorTest, BlockRecordingIsBitwiseIdentical) {
  Config finishing = Paper("circle");
  finishing.solver.t_final = 2.0;
  for (const Config& c : {finishing, SingularCase()}) {
    Simulator sim;
    RunResult whole, blocked;
    sim.Run(c, whole);
    RecordOptions ro;
    ro.block_samples = 37;
    std::vector<std::pair<int, int>> blocks;
    ro.block = [&](int k0, int k1) { blocks.emplace_back(k0, k1); };
    sim.Run(c, blocked, ro);
    SCOPED_TRACE(whole.summary.status);
    EXPECT_EQ(whole.summary.status, blocked.summary.status);
    EXPECT_EQ(whole.samples_reached, blocked.samples_reached);
    EXPECT_TRUE(SameBits(whole.log.states, blocked.log.states));
    EXPECT_TRUE(SameBits(whole.log.channels, blocked.log.channels));
    EXPECT_EQ(whole.summary.control_effort, blocked.summary.control_effort);
    ASSERT_FALSE(blocks.empty());
    int next = 0;
    for (const auto& [k0, k1] : blocks) {
      EXPECT_EQ(k0, next);
      EXPECT_GT(k1, k0);
      EXPECT_LE(k1 - k0, 37);
      next = k1;
    }
    EXPECT_EQ(next, blocked.samples_reached);
  }
}

/// An exception from the block callback (a failed write) stops the calls and comes out of Run.
TEST(SimulatorTest, BlockCallbackErrorIsRethrown) {
  Config c = Paper("circle");
  c.solver.t_final = 1.0;
  {
    Simulator sim;
    RunResult r;
    RecordOptions ro;
    ro.block_samples = 100;
    int calls = 0;
    ro.block = [&](int, int) {
      ++calls;
      throw std::runtime_error("disk full");
    };
    EXPECT_THROW(sim.Run(c, r, ro), std::runtime_error);
    EXPECT_EQ(calls, 1);
    RunResult again;  // the simulator is still usable
    sim.Run(c, again);
    EXPECT_TRUE(again.summary.ok());
  }
}

TEST(SimulatorTest, GridIsTheOutputRate) {
  Config c;
  c.solver.t_final = 1.0;
  c.output.rate_hz = 250.0;
  const RunResult r = Simulate(c);
  ASSERT_EQ(r.time.size(), 251u);
  EXPECT_EQ(r.time[250], 1.0);
  EXPECT_EQ(r.log.states.size(), 15u * 251u);
  EXPECT_EQ(r.log.samples(), 251);
}

}  // namespace
}  // namespace atc::experiment
