#include "atc/experiment/sweep.h"

#include <atomic>
#include <cmath>
#include <map>

#include <gtest/gtest.h>

namespace atc::experiment {
namespace {

Config McConfig(long runs) {
  Config c;
  ApplyIni(c,
           "[output]\nrate_hz = 10\n[solver]\nt_final = 1\n[sweep]\nruns = " + std::to_string(runs) +
               "\nseed = 7\ninitial.theta_d_hat = factor uniform 0.2 1.8\n"
               "initial.theta_k_hat = factor uniform 0.2 1.8\ncontroller.kp = normal 1 0.1 0.5 1.5\n",
           "test");
  return c;
}

TEST(SweepTest, SweptKeysRoundTripThroughTheResolvedIni) {
  const Config c = McConfig(10);
  ASSERT_EQ(c.sweep.keys.size(), 3u);
  EXPECT_EQ(c.sweep.keys[0].key, "controller.kp");  // table order, not file order
  Config back;
  ApplyIni(back, ToIni(c), "resolved");
  EXPECT_EQ(ToIni(back), ToIni(c));
  EXPECT_EQ(ConfigHash(back), ConfigHash(c));
}

TEST(SweepTest, DrawsDependOnlyOnSeedAndRun) {
  const Config c = McConfig(100);
  Draws a, b, other;
  DrawRun(c, 42, &a);
  DrawRun(c, 41, &other);
  DrawRun(c, 42, &b);
  EXPECT_EQ(a.values, b.values);
  EXPECT_NE(a.values, other.values);
  EXPECT_EQ(a.names, DrawNames(c));
  ASSERT_EQ(a.names.size(), 10u);  // kp, 5 theta_d, 4 theta_k
  EXPECT_EQ(a.names[1], "initial.theta_d_hat[0]");
  Config more = c;
  more.sweep.runs = 1000;  // the number of runs does not change a run's draws
  Draws c42;
  DrawRun(more, 42, &c42);
  EXPECT_EQ(c42.values, a.values);
  EXPECT_EQ(ConfigHash(more), ConfigHash(c));
  Config reseeded = c;
  reseeded.sweep.seed = 8;
  Draws r;
  DrawRun(reseeded, 42, &r);
  EXPECT_NE(r.values, a.values);
}

TEST(SweepTest, DistributionsHaveTheirRangesAndMeans) {
  const Config c = McConfig(1);
  const double theta_k1 = 400.0;
  double sum_factor = 0.0, sum_kp = 0.0, sum_kp2 = 0.0;
  const int n = 4000;
  for (long run = 0; run < n; ++run) {
    const Config r = DrawRun(c, run, nullptr);
    const double f = r.initial.theta_k_hat(0) / theta_k1;
    ASSERT_GE(f, 0.2);
    ASSERT_LE(f, 1.8);
    ASSERT_GE(r.controller.kp, 0.5);
    ASSERT_LE(r.controller.kp, 1.5);
    sum_factor += f;
    sum_kp += r.controller.kp;
    sum_kp2 += r.controller.kp * r.controller.kp;
  }
  EXPECT_NEAR(sum_factor / n, 1.0, 0.02);   // U(0.2, 1.8): sd of the mean 0.46/sqrt(4000) = 0.007
  EXPECT_NEAR(sum_kp / n, 1.0, 0.006);      // N(1, 0.1): sd of the mean 0.0016
  EXPECT_NEAR(std::sqrt(sum_kp2 / n - std::pow(sum_kp / n, 2)), 0.1, 0.01);
}

TEST(SweepTest, LogUniformIsUniformInTheLogarithm) {
  Config c;
  ApplyIni(c, "[sweep]\ncontroller.alpha = loguniform 1 100\n", "test");
  int below10 = 0;
  for (long run = 0; run < 2000; ++run) {
    const double a = DrawRun(c, run, nullptr).controller.alpha;
    ASSERT_GE(a, 1.0);
    ASSERT_LE(a, 100.0);
    below10 += a < 10.0;
  }
  EXPECT_NEAR(below10 / 2000.0, 0.5, 0.04);
}

TEST(SweepTest, ApplyDrawsReproducesDrawRun) {
  const Config c = McConfig(5);
  Draws d;
  const Config drawn = DrawRun(c, 3, &d);
  EXPECT_EQ(ToIni(ApplyDraws(c, d.names, d.values)), ToIni(drawn));
  EXPECT_THROW(ApplyDraws(c, {"x"}, {1.0}), ConfigError);
}

TEST(SweepTest, BadSweepSpecsAreRefusedNamingTheKey) {
  for (const char* spec : {"uniform 2 1", "uniform 1", "gaussian 0 1", "loguniform 0 1", "normal 0 -1", "factor",
                           "uniform a b", "normal 0 1 3 2"}) {
    Config c;
    try {
      ApplyIni(c, std::string("[sweep]\ncontroller.kp = ") + spec + "\n", "test");
      ADD_FAILURE() << "accepted: " << spec;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("sweep.controller.kp"), std::string::npos) << e.what();
    }
  }
  Config c;
  EXPECT_THROW(ApplyIni(c, "[sweep]\nsolver.method = uniform 0 1\n", "test"), ConfigError);
  EXPECT_THROW(ApplyIni(c, "[sweep]\ncontroller.kq = uniform 0 1\n", "test"), ConfigError);
}

TEST(SweepTest, ResultsDoNotDependOnThreadsOrOrder) {
  const Config c = McConfig(12);
  std::vector<long> runs;
  for (long r = 0; r < 12; ++r) runs.push_back(r);
  auto collect = [&](int threads, std::vector<long> order) {
    std::map<long, std::vector<double>> out;
    SweepOptions o;
    o.threads = threads;
    RunSweep(c, order, o, [&](SweepRecord& rec) { out[rec.run] = rec.result.log.states; });
    return out;
  };
  const auto one = collect(1, runs);
  std::vector<long> reversed(runs.rbegin(), runs.rend());
  const auto two = collect(2, reversed);
  ASSERT_EQ(one.size(), 12u);
  for (const auto& [run, v] : one) EXPECT_EQ(v, two.at(run)) << "run " << run;
}

TEST(SweepTest, InvalidDrawsAreRecordedAndTheSweepGoesOn) {
  Config c;
  // alpha below the bound of (26) for some runs.
  ApplyIni(c, "[solver]\nt_final = 0.2\n[output]\nrate_hz = 10\n[sweep]\nruns = 20\ncontroller.alpha = uniform 0.5 3\n",
           "test");
  std::vector<long> runs;
  for (long r = 0; r < 20; ++r) runs.push_back(r);
  int invalid = 0, ok = 0;
  SweepOptions o;
  o.threads = 2;
  RunSweep(c, runs, o, [&](SweepRecord& rec) {
    if (rec.result.summary.status == "invalid_config") {
      ++invalid;
      EXPECT_NE(rec.result.summary.message.find("(26)"), std::string::npos);
      EXPECT_EQ(rec.draws.values.size(), 1u);
      EXPECT_EQ(rec.result.log.samples(), static_cast<int>(rec.result.time.size()));
    } else {
      ok += rec.result.summary.ok();
    }
  });
  EXPECT_GT(invalid, 0);
  EXPECT_GT(ok, 0);
  EXPECT_EQ(invalid + ok, 20);
}

TEST(SweepTest, StopFlagEndsTheSweepEarly) {
  const Config c = McConfig(50);
  std::vector<long> runs;
  for (long r = 0; r < 50; ++r) runs.push_back(r);
  std::atomic<bool> stop{false};
  SweepOptions o;
  o.threads = 2;
  o.stop = &stop;
  long seen = 0;
  const long done = RunSweep(c, runs, o, [&](SweepRecord&) {
    if (++seen == 5) stop.store(true);
  });
  EXPECT_LT(done, 50);
  EXPECT_GE(done, 5);
}

}  // namespace
}  // namespace atc::experiment
