#include "atc/experiment/sweep.h"

#include "atc/experiment/parallel.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>
#include <thread>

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
      EXPECT_EQ(rec.result.log.samples(), 0);  // no samples: NaN in the file
      EXPECT_EQ(rec.verdict.stored(), -1);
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

/// issue 22 §3: an exception inside one run that is not a ConfigError (here solver.fault = throw,
/// drawn so that some runs fault before t_final) is that run's result, status internal_error with
/// its message, and the sweep goes on. Before, it stopped every worker and RunSweep threw.
TEST(SweepTest, AnInternalErrorInOneRunIsThatRunsResult) {
  Config c;
  ApplyIni(c,
           "[output]\nrate_hz = 10\n[solver]\nt_final = 0.2\nfault = throw\n"
           "[sweep]\nruns = 12\nsolver.fault_time = uniform 0 0.4\n",
           "test");
  Validate(c);
  std::vector<long> runs;
  for (long r = 0; r < 12; ++r) runs.push_back(r);
  int internal = 0, ok = 0;
  SweepOptions o;
  o.threads = 2;
  long done = 0;
  ASSERT_NO_THROW(done = RunSweep(c, runs, o, [&](SweepRecord& rec) {
    const double fault_time = rec.draws.values.at(0);
    // A fault within [0, t_final] strikes (the last step may pass t_final a little).
    if (fault_time < 0.19) {
      EXPECT_EQ(rec.result.summary.status, status::kInternalError) << "run " << rec.run;
    }
    if (fault_time > 0.3) {
      EXPECT_TRUE(rec.result.summary.ok()) << "run " << rec.run;
    }
    if (rec.result.summary.status == status::kInternalError) {
      ++internal;
      EXPECT_NE(rec.result.summary.message.find("solver.fault = throw"), std::string::npos) << rec.result.summary.message;
      EXPECT_EQ(rec.result.log.samples(), 0);
      EXPECT_EQ(rec.result.summary.figures.size(), MakeModel(c)->figures().size());
    } else {
      EXPECT_TRUE(rec.result.summary.ok()) << rec.result.summary.status;
      ++ok;
    }
  }));
  EXPECT_EQ(done, 12);
  EXPECT_GT(internal, 0);
  EXPECT_GT(ok, 0);
  EXPECT_EQ(internal + ok, 12);
}

/// issue 22 §3: a sweep stops when told, also while a run is stuck. solver.fault = stall makes
/// every evaluation of f take 20 ms from t = 0.05 s on (about 19 s a run); the stop flag set while
/// it runs ends it within a bounded time, and the stuck runs are not handed to the sink (a
/// resumed sweep runs them again). Before, the runs in flight had to finish (measured: 38.8 s).
TEST(SweepTest, TheStopFlagCancelsAStuckRunWithinABoundedTime) {
  Config c;
  ApplyIni(c,
           "[output]\nrate_hz = 10\n[solver]\nt_final = 5\nfault = stall\nfault_time = 0.05\n"
           "[sweep]\nruns = 4\ncontroller.kp = uniform 0.9 1.1\n",
           "test");
  Validate(c);
  std::atomic<bool> stop{false};
  SweepOptions o;
  o.threads = 2;
  o.stop = &stop;
  std::thread timer([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    stop.store(true);
  });
  const auto start = std::chrono::steady_clock::now();
  long handed = 0;
  const long done = RunSweep(c, {0, 1, 2, 3}, o, [&](SweepRecord&) { ++handed; });
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  timer.join();
  std::printf("[ measured ] a stuck sweep stopped %.3f s after its start (the flag was set at 0.3 s)\n", seconds);
  EXPECT_EQ(done, 0);
  EXPECT_EQ(handed, 0);
  EXPECT_LT(seconds, 5.0);  // about 0.3 s plus one evaluation of f (20 ms); generous for a loaded machine
}

/// The simulator itself: a run given a flag that is already set stops at once, status cancelled,
/// and one whose flag is never set is bit for bit the run without a flag.
TEST(SweepTest, TheCancelFlagStopsARunAndOtherwiseChangesNothing) {
  Config c;
  c.solver.t_final = 0.5;
  Simulator plain, flagged;
  std::atomic<bool> flag{false};
  flagged.SetCancelFlag(&flag);
  RunResult a, b;
  plain.Run(c, a);
  flagged.Run(c, b);
  EXPECT_EQ(a.log.states, b.log.states);
  EXPECT_EQ(a.summary.stats.steps, b.summary.stats.steps);
  flag.store(true);
  flagged.Run(c, b);
  EXPECT_EQ(b.summary.status, status::kCancelled);
  EXPECT_EQ(b.samples_reached, 1);
}

// ---- ParallelFor

TEST(ParallelForTest, EveryIndexOnceOnEveryThreadCount) {
  for (int threads : {1, 2, 7}) {
    std::vector<std::atomic<int>> seen(100);
    std::atomic<int> bad_worker{0};
    ParallelFor(seen.size(), threads, [&](size_t i, int worker) {
      if (worker < 0 || worker >= threads) ++bad_worker;
      ++seen[i];
      return true;
    });
    for (size_t i = 0; i < seen.size(); ++i) EXPECT_EQ(seen[i].load(), 1) << i << " threads " << threads;
    EXPECT_EQ(bad_worker.load(), 0);
  }
  ParallelFor(0, 4, [](size_t, int) -> bool { throw std::logic_error("no index, no call"); });
}

/// The first exception stops new indices and is rethrown on the caller's thread; a false return
/// stops new indices and returns normally.
TEST(ParallelForTest, AnExceptionOrAStopEndsItEarly) {
  std::atomic<int> calls{0};
  // The other indices take 0.2 ms each, so that the worker that throws at index 3 is not
  // outrun by the other thread before its exception stops new indices (it was under ASan,
  // where a throw is slow: 1000 of 1000 calls).
  EXPECT_THROW(ParallelFor(1000, 2,
                           [&](size_t i, int) {
                             ++calls;
                             if (i == 3) throw std::runtime_error("run 3");
                             std::this_thread::sleep_for(std::chrono::microseconds(200));
                             return true;
                           }),
               std::runtime_error);
  EXPECT_LT(calls.load(), 1000);
  calls = 0;
  ParallelFor(1000, 2, [&](size_t i, int) {
    ++calls;
    return i < 5;
  });
  EXPECT_LT(calls.load(), 20);
}

// ---- grids

/// 2 x 2 grid points (controller.kp, controller.projection) times 3 draws of theta_k^(0).
const char* kGridIni =
    "[output]\nrate_hz = 10\n[solver]\nt_final = 1\n[controller]\nprojection = box\n[initial]\ntheta_k_hat = 400 480 500 600\n"
    "[sweep]\nruns = 3\nseed = 11\ninitial.theta_k_hat = factor uniform 0.95 1.05\n";
const char* kGrids = "controller.kp = grid 0.5 1\ncontroller.projection = grid box ratio_wedge\n";

Config GridConfig() {
  Config c;
  ApplyIni(c, std::string(kGridIni) + kGrids, "test");
  return c;
}

TEST(SweepGridTest, RunKIsDrawKOverGAtGridPointKModG) {
  const Config c = GridConfig();
  EXPECT_EQ(GridPoints(c), 4.0);
  EXPECT_EQ(SweepRuns(c), 12);
  EXPECT_EQ(DrawNames(c), (std::vector<std::string>{"controller.kp", "controller.projection", "initial.theta_k_hat[0]",
                                                    "initial.theta_k_hat[1]", "initial.theta_k_hat[2]",
                                                    "initial.theta_k_hat[3]"}));
  Config random;  // the same sweep without its grids
  ApplyIni(random, kGridIni, "test");
  for (long k = 0; k < SweepRuns(c); ++k) {
    Draws d;
    const Config r = DrawRun(c, k, &d);
    const long g = k % 4;
    EXPECT_EQ(r.controller.kp, g / 2 == 0 ? 0.5 : 1.0) << k;  // the last axis is the fastest
    EXPECT_EQ(r.controller.projection, g % 2 == 0 ? "box" : "ratio_wedge") << k;
    EXPECT_EQ(d.values[0], r.controller.kp);
    EXPECT_EQ(d.values[1], static_cast<double>(g % 2));  // a word is stored as its index
    // Paired: the random values are those of draw k / 4, at every grid point, and are the ones
    // the sweep without grids draws for its run k / 4.
    Draws plain;
    DrawRun(random, k / 4, &plain);
    EXPECT_EQ(std::vector<double>(d.values.begin() + 2, d.values.end()), plain.values) << k;
    // Replay from the stored values gives the same configuration.
    EXPECT_EQ(ToIni(ApplyDraws(c, d.names, d.values)), ToIni(r)) << k;
  }
  Draws d0, d4;
  DrawRun(c, 0, &d0);
  DrawRun(c, 4, &d4);
  EXPECT_NE(d0.values[2], d4.values[2]);  // another draw
  Config more = c;
  more.sweep.runs = 50;  // a run does not depend on the number of draws
  Draws m;
  DrawRun(more, 7, &m);
  Draws d7;
  DrawRun(c, 7, &d7);
  EXPECT_EQ(m.values, d7.values);
  EXPECT_EQ(ConfigHash(more), ConfigHash(c));
}

TEST(SweepGridTest, GridsRoundTripAndAreTheSweepsIdentity) {
  const Config c = GridConfig();
  Config back;
  ApplyIni(back, ToIni(c), "resolved");
  EXPECT_EQ(ToIni(back), ToIni(c));
  EXPECT_EQ(ConfigHash(back), ConfigHash(c));
  EXPECT_NE(ToIni(c).find("controller.kp = grid 0.5 1\n"), std::string::npos) << ToIni(c);
  Config other;
  ApplyIni(other, std::string(kGridIni) + "controller.kp = grid 0.5 2\ncontroller.projection = grid box ratio_wedge\n", "test");
  EXPECT_NE(ConfigHash(other), ConfigHash(c));
  Config plain;
  ApplyIni(plain, kGridIni, "test");
  EXPECT_NE(ConfigHash(plain), ConfigHash(c));
  EXPECT_THROW(ApplyDraws(c, DrawNames(c), {0.5, 2.0, 1, 1, 1, 1}), ConfigError);  // index 2 of 2 words
}

TEST(SweepGridTest, VectorsAreGriddedElementByElement) {
  Config c;
  ApplyIni(c, "[sweep]\nruns = 1\ninitial.theta_k_hat = factor grid 0.5 1\ncontroller.gamma_k = grid 10 100 1000\n", "test");
  EXPECT_EQ(GridPoints(c), 81.0 * 16.0);
  const Config r = DrawRun(c, 1, nullptr);  // the last axis (theta_k^[3]) is the fastest
  const camera::ThetaK truth = TrueThetaK(c);
  EXPECT_EQ(r.initial.theta_k_hat(0), 0.5 * truth(0));
  EXPECT_EQ(r.initial.theta_k_hat(3), 1.0 * truth(3));
  EXPECT_EQ(r.controller.gamma_k(0), 10.0);
  const Config last = DrawRun(c, SweepRuns(c) - 1, nullptr);
  EXPECT_EQ(last.controller.gamma_k(0), 1000.0);
  EXPECT_EQ(last.initial.theta_k_hat(2), truth(2));
  EXPECT_EQ(DrawNames(c).size(), 8u);
  // A grid of whole values may also be the only thing swept (no random keys).
  Config words;
  ApplyIni(words, "[sweep]\nruns = 1\nsolver.method = grid bdf adams\ntrajectory.type = grid circle setpoint sines\n", "test");
  EXPECT_EQ(SweepRuns(words), 6);
  EXPECT_EQ(DrawRun(words, 5, nullptr).trajectory.type, "sines");
  EXPECT_EQ(DrawRun(words, 5, nullptr).solver.method, solver::Method::kAdams);
}

TEST(SweepGridTest, BadGridsAreRefusedNamingTheKey) {
  const struct {
    const char* line;
    const char* must;
  } cases[] = {
      {"controller.kp = grid", "a grid needs at least one value"},
      {"controller.kp = factor grid", "a grid needs at least one value"},
      {"controller.kp = grid 1 x", "sweep.controller.kp"},
      {"controller.kp = grid 1 1", "given twice"},
      {"controller.projection = grid box wedge", "unknown word 'wedge' (allowed: none, box, ratio_wedge)"},
      {"controller.projection = factor grid box", "factor needs a numeric key"},
      {"solver.method = grid bdf 2", "unknown word '2'"},
      {"solver.max_order = grid 1 2.5", "sweep.solver.max_order"},
      {"solver.max_order = grid 1 13", "sweep.solver.max_order"},
      {"controller.type = grid yih_wu_2020 cheah_liu_slotine_2006", "controller.type cannot be swept"},
      {"output.save = grid full summary", "output.save cannot be swept"},
      {"output.verify = grid true false", "output.verify cannot be swept"},
      {"solver.t_final = grid 1 2", "solver.t_final cannot be swept"},
      {"output.rate_hz = grid 10 20", "output.rate_hz cannot be swept"},
      {"trajectory.type = uniform 0 1", "a word key takes a grid"},
  };
  for (const auto& t : cases) {
    Config c;
    try {
      ApplyIni(c, std::string("[sweep]\n") + t.line + "\n", "test");
      ADD_FAILURE() << "accepted: " << t.line;
    } catch (const ConfigError& e) {
      const std::string key = std::string(t.line).substr(0, std::string(t.line).find(' '));
      EXPECT_NE(std::string(e.what()).find("sweep." + key), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(t.must), std::string::npos) << e.what();
    }
  }
}

TEST(SweepGridTest, ValidateRefusesTooManyRunsAndGridsThatChangeTheStoredShape) {
  Config big;
  ApplyIni(big, "[sweep]\nruns = 100000\ninitial.theta_d_hat = factor grid 0.5 0.75 1 1.25 1.5 1.75 2 2.25 2.5 3\n", "test");
  EXPECT_EQ(GridPoints(big), 1e5);
  try {
    Validate(big);
    ADD_FAILURE() << "1e10 runs accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("sweep.runs"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("initial.theta_d_hat"), std::string::npos) << e.what();
  }
  big.sweep.runs = 10000;
  EXPECT_NO_THROW(Validate(big));  // exactly 1e9
  // The projection adds channels and figures: none and box cannot share one file.
  Config shape;
  ApplyIni(shape, "[sweep]\nruns = 2\ncontroller.projection = grid none box\n", "test");
  try {
    Validate(shape);
    ADD_FAILURE() << "none and box accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("sweep.controller.projection"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("'box'"), std::string::npos) << e.what();
  }
  // Also a grid of one value, and a grid on an empty list (no element to set).
  for (const char* line : {"controller.projection = grid box", "trajectory.u_sines = grid 1 2"}) {
    Config one;
    ApplyIni(one, std::string("[sweep]\nruns = 2\n") + line + "\n", "test");
    const std::string key = std::string("sweep.") + std::string(line).substr(0, std::string(line).find(' '));
    try {
      Validate(one);
      ADD_FAILURE() << "accepted: " << line;
    } catch (const ConfigError& e) {
      EXPECT_EQ(std::string(e.what()).rfind(key + " = ", 0), 0u) << e.what();
    }
  }
  EXPECT_NO_THROW(Validate(GridConfig()));
}

TEST(SweepGridTest, AGridSweepEqualsItsRunsOneByOne) {
  const Config c = GridConfig();
  std::vector<long> runs;
  for (long r = 0; r < SweepRuns(c); ++r) runs.push_back(r);
  std::map<long, std::vector<double>> swept;
  std::map<long, Draws> draws;
  SweepOptions o;
  o.threads = 2;
  RunSweep(c, runs, o, [&](SweepRecord& rec) {
    EXPECT_TRUE(rec.result.summary.ok()) << rec.run << ": " << rec.result.summary.message;
    swept[rec.run] = rec.result.log.states;
    draws[rec.run] = rec.draws;
  });
  ASSERT_EQ(swept.size(), 12u);
  Simulator sim;
  for (long k = 0; k < 12; ++k) {
    // The run as a plain configuration: the grid values as keys, theta_k^(0) as drawn.
    const std::vector<double>& v = draws[k].values;
    char theta[200];
    std::snprintf(theta, sizeof(theta), "%.17g %.17g %.17g %.17g", v[2], v[3], v[4], v[5]);
    Config one;
    ApplyIni(one,
             std::string("[output]\nrate_hz = 10\n[solver]\nt_final = 1\n[controller]\nkp = ") +
                 (k % 4 < 2 ? "0.5" : "1") + "\nprojection = " + (k % 2 ? "ratio_wedge" : "box") +
                 "\n[initial]\ntheta_k_hat = " + theta + "\n",
             "one");
    Validate(one);
    RunResult r;
    sim.Run(one, r);
    EXPECT_EQ(r.log.states, swept[k]) << "run " << k;
  }
}

}  // namespace
}  // namespace atc::experiment
