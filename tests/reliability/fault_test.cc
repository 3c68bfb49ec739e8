// Injected faults (solver.fault, testing only): the right-hand side fails recoverably once,
// recoverably for ever, returns NaN, or fails unrecoverably, from solver.fault_time on. A run
// survives a single recoverable failure; otherwise it stops with the right status and a complete
// file (exit 3). Inside a sweep, failing runs are recorded and the sweep goes on.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>

#include "atc/io/hdf5_file.h"
#include "../run_file.h"
#include "reliability_support.h"

namespace atc::reliability {
namespace {

const std::string kShort = " --solver.t_final=0.2 --output.rate_hz=100";

int g_injected = 0, g_survived = 0;

class ReliabilityFault : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(dir_.ok()); }
  static void TearDownTestSuite() {
    std::printf("[ measured ] faults injected: %d, handled as specified: %d\n", g_injected, g_survived);
  }
  Outcome Run(const std::string& args) { return Atc(args, scratch_.path()); }
  /// Counts an injected fault, and whether it was handled as specified (no new failure).
  void Tally(int failures_before) {
    ++g_injected;
    if (FailureCount() == failures_before) ++g_survived;
  }
  static int FailureCount() {
    const ::testing::TestResult* r = ::testing::UnitTest::GetInstance()->current_test_info()->result();
    int n = 0;
    for (int i = 0; i < r->total_part_count(); ++i) n += r->GetTestPartResult(i).failed();
    return n;
  }
  /// The file is complete: full time grid, finite samples up to t_end, NaN after it.
  static void ExpectCompleteFile(const atc::testing::RunFile& f, size_t samples) {
    EXPECT_EQ(f.time.size(), samples);
    const atc::testing::Dataset& q = f.trajectories.at("q");
    ASSERT_EQ(q.shape.size(), 3u);
    for (size_t r = 0; r < f.runs.size(); ++r) {
      const double t_end = f.runs[r].t_end;
      for (size_t k = 0; k < f.time.size(); ++k) {
        const double v = q.data[(r * f.time.size() + k) * 2];
        if (f.time[k] <= t_end - 1e-12) {
          EXPECT_TRUE(std::isfinite(v)) << "run " << r << " t = " << f.time[k] << " t_end = " << t_end;
        } else if (f.time[k] > t_end + 1e-9) {
          EXPECT_TRUE(std::isnan(v)) << "run " << r << " t = " << f.time[k] << " t_end = " << t_end;
        }
      }
    }
  }
  TempDir dir_{"fault"};
  TempDir scratch_{"fault_log"};
};

TEST_F(ReliabilityFault, RecoverableOnceIsSurvivedAndMatchesTheCleanRun) {
  const int before = FailureCount();
  ASSERT_EQ(Run("run -q -o " + Q(dir_ / "clean.h5") + kShort).exit_code, 0);
  const Outcome r = Run("run -o " + Q(dir_ / "once.h5") + kShort +
                        " --solver.fault=recoverable_once --solver.fault_time=0.05");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("status           ok"), std::string::npos) << r.out;
  const atc::testing::RunFile clean = atc::testing::ReadRunFile(dir_ / "clean.h5"), once = atc::testing::ReadRunFile(dir_ / "once.h5");
  ASSERT_EQ(once.runs.size(), 1u);
  EXPECT_STREQ(once.runs[0].status, "ok");
  EXPECT_DOUBLE_EQ(once.runs[0].t_end, 0.2);
  ExpectCompleteFile(once, 21);
  // CVODE retried the step with a smaller one: the solution agrees with the clean run to about
  // the tolerance (rtol 1e-8; measured 2e-7 of each block's magnitude).
  for (const char* name : {"q", "qdot", "x_hat", "theta_d_hat", "theta_k_hat"}) {
    const auto& a = clean.trajectories.at(name).data;
    const auto& b = once.trajectories.at(name).data;
    ASSERT_EQ(a.size(), b.size());
    double diff = 0, scale = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      diff = std::max(diff, std::fabs(a[i] - b[i]));
      scale = std::max(scale, std::fabs(a[i]));
    }
    EXPECT_LT(diff, 1e-5 * scale) << name;
  }
  Tally(before);
}

struct FatalFault {
  const char* fault;
  const char* status;
};

TEST_F(ReliabilityFault, PersistentFaultsStopTheRunWithTheirStatusAndACompleteFile) {
  const FatalFault faults[] = {{"recoverable_always", "CV_REPTD_RHSFUNC_ERR"},
                               {"nan", "non_finite_state"},
                               {"unrecoverable", "CV_RHSFUNC_FAIL"}};
  for (const FatalFault& f : faults) {
    SCOPED_TRACE(f.fault);
    const int before = FailureCount();
    const std::string out = dir_ / (std::string(f.fault) + ".h5");
    const Outcome r =
        Run("run -o " + Q(out) + kShort + " --solver.fault=" + f.fault + " --solver.fault_time=0.05");
    EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
    EXPECT_TRUE(r.err.empty()) << r.err;
    EXPECT_NE(r.out.find(std::string("status           ") + f.status), std::string::npos) << r.out;
    const atc::testing::RunFile file = atc::testing::ReadRunFile(out);
    ASSERT_EQ(file.runs.size(), 1u);
    EXPECT_STREQ(file.runs[0].status, f.status);
    EXPECT_GT(file.runs[0].t_end, 0.04);
    EXPECT_LT(file.runs[0].t_end, 0.0501);
    EXPECT_NE(std::string(file.runs[0].message), "");
    ExpectCompleteFile(file, 21);
    // The failed run is still a valid input: analyze reads it (exit 0, 4, or 5 when its few
    // samples left a check nothing to judge; never 2 or a crash).
    const Outcome a = Run("analyze -q " + Q(out));
    EXPECT_TRUE(a.exit_code == 0 || a.exit_code == 4 || a.exit_code == 5) << a.exit_code << " " << a.err;
    Tally(before);
  }
}

/// At t = 0 the first call fails: CVODE cannot recover there (CV_FIRST_RHSFUNC_ERR) even for a
/// recoverable error, so every fault kind stops the run at once, with a complete file.
TEST_F(ReliabilityFault, FaultsAtTheFirstCallStopAtTimeZero) {
  const FatalFault faults[] = {{"recoverable_once", "CV_FIRST_RHSFUNC_ERR"},
                               {"recoverable_always", "CV_FIRST_RHSFUNC_ERR"},
                               {"nan", "non_finite_state"},
                               {"unrecoverable", "CV_RHSFUNC_FAIL"}};
  for (const FatalFault& f : faults) {
    SCOPED_TRACE(f.fault);
    const int before = FailureCount();
    const std::string out = dir_ / (std::string("t0_") + f.fault + ".h5");
    const Outcome r =
        Run("run -q -o " + Q(out) + kShort + " --solver.fault=" + f.fault + " --solver.fault_time=0");
    EXPECT_EQ(r.exit_code, 3) << r.err;
    const atc::testing::RunFile file = atc::testing::ReadRunFile(out);
    EXPECT_STREQ(file.runs.at(0).status, f.status);
    EXPECT_EQ(file.runs.at(0).t_end, 0.0);
    EXPECT_EQ(file.time.size(), 21u);
    Tally(before);
  }
}

/// A sweep over the fault time: runs whose fault comes before t_final fail and are recorded, the
/// others succeed; the sweep completes, exits 3, and each failed run replays to the same status.
TEST_F(ReliabilityFault, SweepRecordsFailingRunsAndGoesOn) {
  const int before = FailureCount();
  const std::string out = dir_ / "faults.h5";
  const Outcome r = Run("sweep -o " + Q(out) + " --threads 2 --runs 12 --seed 3" + kShort +
                        " --solver.fault=recoverable_always '--sweep.solver.fault_time=uniform 0 0.4'");
  EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
  ASSERT_EQ(f.runs.size(), 12u);
  ASSERT_EQ(f.meta.draw_names, std::vector<std::string>{"solver.fault_time"});
  int failed = 0, ok = 0;
  long failed_run = -1;
  for (size_t k = 0; k < f.runs.size(); ++k) {
    const double fault_time = f.draws[k].at(0);
    const std::string status = f.runs[k].status;
    EXPECT_EQ(f.runs[k].run, static_cast<int64_t>(k));
    if (fault_time < 0.19) {  // the fault strikes inside [0, t_final]
      EXPECT_EQ(status, "CV_REPTD_RHSFUNC_ERR") << "run " << k << " fault_time " << fault_time;
      EXPECT_LE(f.runs[k].t_end, fault_time + 1e-3) << "run " << k;
      ++failed;
      failed_run = static_cast<long>(k);
    } else if (fault_time > 0.3) {  // well after t_final: never reached
      EXPECT_EQ(status, "ok") << "run " << k << " fault_time " << fault_time;
      ++ok;
    }
  }
  EXPECT_GT(failed, 0);
  EXPECT_GT(ok, 0);
  EXPECT_NE(r.out.find("CV_REPTD_RHSFUNC_ERR"), std::string::npos) << r.out;
  ExpectCompleteFile(f, 21);
  ASSERT_GE(failed_run, 0);
  const Outcome replay = Run("run -q --from " + Q(out) + " --run " + std::to_string(failed_run) + " -o " +
                             Q(dir_ / "replay.h5"));
  EXPECT_EQ(replay.exit_code, 3) << replay.err;
  EXPECT_STREQ(atc::testing::ReadRunFile(dir_ / "replay.h5").runs.at(0).status, f.runs[failed_run].status);
  std::printf("[ measured ] sweep over solver.fault_time: %d of 12 runs failed and were recorded, %d ok\n",
              failed, ok);
  Tally(before);
}

/// NaN from the right-hand side in every run of a multi-threaded sweep: all recorded.
TEST_F(ReliabilityFault, SweepOfNaNRunsRecordsEveryRun) {
  const int before = FailureCount();
  const std::string out = dir_ / "nan.h5";
  const Outcome r = Run("sweep -o " + Q(out) + " --threads 2 --runs 6 --seed 4" + kShort +
                        " --solver.fault=nan '--sweep.solver.fault_time=uniform 0.02 0.15'");
  EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
  EXPECT_NE(r.out.find("6 non_finite_state"), std::string::npos) << r.out;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
  ASSERT_EQ(f.runs.size(), 6u);
  for (const io::RunRow& row : f.runs) EXPECT_STREQ(row.status, "non_finite_state");
  ExpectCompleteFile(f, 21);
  Tally(before);
}

/// Drawn values that the configuration refuses: recorded as invalid_config with the message that
/// names the key; the valid draws run; `run --from` of an invalid run is bad input (exit 2).
TEST_F(ReliabilityFault, SweepRecordsInvalidDrawsAndGoesOn) {
  const int before = FailureCount();
  const std::string out = dir_ / "invalid.h5";
  const Outcome r = Run("sweep -o " + Q(out) + " --threads 2 --runs 10 --seed 7" + kShort +
                        " '--sweep.output.converged_px=uniform -1 1'");
  EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
  ASSERT_EQ(f.runs.size(), 10u);
  int invalid = 0, ok = 0;
  long invalid_run = -1;
  for (size_t k = 0; k < f.runs.size(); ++k) {
    const double drawn = f.draws[k].at(0);
    if (drawn <= 0) {
      EXPECT_STREQ(f.runs[k].status, "invalid_config") << k;
      EXPECT_NE(std::string(f.runs[k].message).find("output.converged_px"), std::string::npos)
          << f.runs[k].message;
      ++invalid;
      invalid_run = static_cast<long>(k);
    } else {
      EXPECT_STREQ(f.runs[k].status, "ok") << k;
      EXPECT_DOUBLE_EQ(f.runs[k].t_end, 0.2);
      ++ok;
    }
  }
  EXPECT_GT(invalid, 0);
  EXPECT_GT(ok, 0);
  ASSERT_GE(invalid_run, 0);
  const Outcome replay =
      Run("run --from " + Q(out) + " --run " + std::to_string(invalid_run) + " -o " + Q(dir_ / "r.h5"));
  EXPECT_EQ(replay.exit_code, 2);
  EXPECT_NE(replay.err.find("output.converged_px"), std::string::npos) << replay.err;
  EXPECT_FALSE(Exists(dir_ / "r.h5"));
  std::printf("[ measured ] sweep with invalid draws: %d of 10 runs invalid_config, %d ok\n", invalid, ok);
  Tally(before);
}

}  // namespace
}  // namespace atc::reliability
