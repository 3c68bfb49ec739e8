// The projection of the kinematic update (control/projection.h): the defect property for every
// set type and the mutation that breaks it, forward invariance of Omega1 along whole runs, the
// guaranteed |det J^| bound, the refused sets, and the initial projection.
#include "atc/control/projection.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"
#include "atc/analysis/verification.h"
#include "atc/experiment/simulation.h"

namespace atc::control {
namespace {

const camera::ThetaK kTruth(400.0, 480.0, 500.0, 600.0);

struct NamedSet {
  std::string name;
  ProjectionSet set;
};
/// Every set type, as the study configures it and narrower/wider.
std::vector<NamedSet> Sets() {
  return {{"box_20pct", ProjectionSet::Box(0.8 * kTruth, 1.2 * kTruth, 2.0)},
          {"box_uneven_wide_layer", ProjectionSet::Box(kTruth.cwiseProduct(camera::ThetaK(0.9, 0.85, 0.95, 0.88)),
                                                       kTruth.cwiseProduct(camera::ThetaK(1.1, 1.05, 1.12, 1.08)), 10.0)},
          {"ratio_wedge_study", ProjectionSet::RatioWedge(0.9, 1.6, 80.0, 100.0, 2.0)},
          {"ratio_wedge_narrow_wide_layer", ProjectionSet::RatioWedge(1.1, 1.3, 300.0, 200.0, 15.0)}};
}

/// A point of {lo_f < f <= hi_f} drawn around the set's bounding region (rejection sampling).
camera::ThetaK DrawIn(const ProjectionSet& s, std::mt19937_64& rng, double lo_f, double hi_f) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (;;) {
    camera::ThetaK th;
    if (s.kind == ProjectionKind::kBox) {
      for (int i = 0; i < 4; ++i) th(i) = s.lo(i) - 2 * s.Reach() + u(rng) * (s.hi(i) - s.lo(i) + 4 * s.Reach());
    } else {
      th(0) = s.m1 - 2 * s.Reach() + u(rng) * 4 * s.m1;
      th(2) = s.m3 - 2 * s.Reach() + u(rng) * 4 * s.m3;
      th(1) = th(0) * (s.rho_lo - 0.1 + u(rng) * (s.rho_hi - s.rho_lo + 0.2));
      th(3) = th(2) * (s.rho_lo - 0.1 + u(rng) * (s.rho_hi - s.rho_lo + 0.2));
    }
    const double f = s.F<double>(th);
    if (f > lo_f && f <= hi_f) return th;
  }
}

/// A point with f in (0.999, 1]: one drawn in the layer, moved along the ray from the set by bisection.
camera::ThetaK DrawOnShell(const ProjectionSet& s, std::mt19937_64& rng) {
  const camera::ThetaK th = DrawIn(s, rng, 0.5, 1.0), p = s.ProjectOnto(th, camera::ThetaK::Ones());
  double lo = 1.0, hi = 1.0;
  while (s.F<double>(p + hi * (th - p)) <= 1.0) hi *= 2.0;
  for (int k = 0; k < 200; ++k) {
    const double mid = 0.5 * (lo + hi), f = s.F<double>(p + mid * (th - p));
    if (f > 0.999 && f <= 1.0) return p + mid * (th - p);
    (f > 1.0 ? hi : lo) = mid;
  }
  return p + lo * (th - p);
}

struct DefectStats {
  double worst = -HUGE_VAL;  ///< max defect / scale (scale = |theta~|_G^-1 |tau|_G^-1), where active
  int active = 0;
};
DefectStats WorstDefect(const ProjectionSet& s, double sign, int n) {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0), lg(0.0, 3.0);
  DefectStats st;
  for (int k = 0; k < n; ++k) {
    const camera::ThetaK truth = DrawIn(s, rng, -HUGE_VAL, 0.0);                 // in Omega0
    const camera::ThetaK hat = DrawIn(s, rng, k % 2 ? 0.0 : -HUGE_VAL, 1.0);     // in Omega1, half in the layer
    camera::ThetaK gamma, tau;
    for (int i = 0; i < 4; ++i) gamma(i) = std::pow(10.0, lg(rng));
    for (int i = 0; i < 4; ++i) tau(i) = 1000.0 * u(rng);
    const ProjectedUpdate<double> p = Project<double>(s, hat, tau, gamma, sign);
    const double d = ProjectionDefect<double>(p.correction, hat, truth, gamma);
    const double scale = (hat - truth).cwiseQuotient(gamma.cwiseSqrt()).norm() * tau.cwiseQuotient(gamma.cwiseSqrt()).norm();
    if (p.active) st.worst = std::max(st.worst, d / scale);
    st.active += p.active;
  }
  return st;
}

/// theta~^T Gamma^-1 (Proj - tau) <= 0 with the truth in Omega0 and theta^ in Omega1, for every
/// set type; with the correction's sign flipped it is positive (so this test can fail).
TEST(ProjectionTest, DefectIsNonPositiveAndTheWrongSignMakesItPositive) {
  for (const NamedSet& ns : Sets()) {
    const DefectStats good = WorstDefect(ns.set, -1.0, 20000), bad = WorstDefect(ns.set, +1.0, 20000);
    atc::testing::Report("max defect / scale where the correction is on, " + ns.name, good.worst);
    atc::testing::Report("max defect / scale with the correction's sign flipped, " + ns.name, bad.worst);
    EXPECT_LT(good.worst, 0.0) << ns.name;
    EXPECT_GT(good.active, 2000) << ns.name << ": the correction must be exercised";
    EXPECT_GT(bad.worst, 1e-3) << ns.name;
  }
}

/// Omega1 is forward invariant: on f = 1, grad f^T Proj = 0 (a finite-difference check of
/// d/dt f along Proj at points of the layer with f near 1), and P ⊂ Omega0.
TEST(ProjectionTest, TheOuterSetIsInvariantAndTheSetLiesInOmega0) {
  for (const NamedSet& ns : Sets()) {
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    double worst = -HUGE_VAL;
    for (int k = 0; k < 2000; ++k) {
      const camera::ThetaK hat = DrawOnShell(ns.set, rng);
      camera::ThetaK tau, gamma(100.0, 30.0, 300.0, 10.0);
      for (int i = 0; i < 4; ++i) tau(i) = 1000.0 * u(rng);
      const camera::ThetaK rate = Project<double>(ns.set, hat, tau, gamma).rate;
      const double h = 1e-6 / rate.norm();
      const double df = (ns.set.F<double>(hat + h * rate) - ns.set.F<double>(hat - h * rate)) / (2 * h);
      // on f = 1 exactly df = 0; at f = 1 - d it is at most (1 - f) grad f^T tau
      worst = std::max(worst, df / (tau.norm() / ns.set.width));
      const camera::ThetaK inside = DrawIn(ns.set, rng, -HUGE_VAL, 0.0);
      if (ns.set.Contains(inside)) {
        EXPECT_LE(ns.set.F<double>(inside), 0.0);
      }
    }
    atc::testing::Report("max (d/dt f) / (|tau| / eps) at f in (0.999, 1], " + ns.name, worst);
    EXPECT_LT(worst, 2e-3) << ns.name;
  }
}

/// The guaranteed bound is a lower bound of |det J(q, theta)| for theta in Omega1 and q in the
/// band (sampled: the worst sampled pair is reported against it).
TEST(ProjectionTest, GuaranteedBoundHoldsOverOmega1AndTheBand) {
  const double sigma = 0.409;
  for (const NamedSet& ns : Sets()) {
    const double bound = ns.set.GuaranteedDetBound(sigma);
    ASSERT_GT(bound, 0.0) << ns.name;
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> u(-M_PI, M_PI);
    double observed = HUGE_VAL;
    for (int k = 0; k < 40000; ++k) {
      const camera::ThetaK th = DrawIn(ns.set, rng, 0.5, 1.0);
      Eigen::Vector2d q(u(rng), u(rng));
      if (std::fabs(std::sin(q(1))) < sigma) q(1) = -std::asin(sigma) - 0.01 * std::fabs(q(1));
      observed = std::min(observed, std::fabs(camera::JacobianDeterminant<double>(q, th)));
    }
    atc::testing::Report("guaranteed |det J^| bound, " + ns.name, bound);
    atc::testing::Report("observed min |det J^| over Omega1 x band / bound, " + ns.name, observed / bound);
    EXPECT_GE(observed, bound) << ns.name;
  }
  // The number of docs/projection.md, section 3: rho in [0.9, 1.6], m = 80, 100, without a boundary
  // layer: 1290 px^2.
  EXPECT_NEAR(ProjectionSet::RatioWedge(0.9, 1.6, 80.0, 100.0, 1e-9).GuaranteedDetBound(0.409), 1290.0, 1.0);
  // and the box's half-width limit tan(phi/2) = 0.214: +-21 % is guaranteed, +-22 % is not.
  EXPECT_GT(ProjectionSet::Box(0.79 * kTruth, 1.21 * kTruth, 1e-9).GuaranteedDetBound(0.409), 0.0);
  EXPECT_LT(ProjectionSet::Box(0.78 * kTruth, 1.22 * kTruth, 1e-9).GuaranteedDetBound(0.409), 0.0);
}

/// The projection onto P in the Gamma^-1 metric lands in P, is the identity inside, and is the
/// closest point of P (no sampled point of P is closer) — hence it does not increase |theta~|.
TEST(ProjectionTest, InitialProjectionIsTheClosestPointOfTheSet) {
  const camera::ThetaK gamma(100.0, 30.0, 300.0, 10.0);
  for (const NamedSet& ns : Sets()) {
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> u(0.2, 1.8);
    for (int k = 0; k < 300; ++k) {
      const camera::ThetaK th = kTruth.cwiseProduct(camera::ThetaK(u(rng), u(rng), u(rng), u(rng)));
      const camera::ThetaK p = ns.set.ProjectOnto(th, gamma);
      ASSERT_TRUE(ns.set.Contains(p)) << ns.name;
      if (ns.set.Contains(th)) {
        EXPECT_EQ(p, th);
      }
      const double d = (p - th).cwiseQuotient(gamma.cwiseSqrt()).norm();
      for (int j = 0; j < 30; ++j) {
        camera::ThetaK other = DrawIn(ns.set, rng, -HUGE_VAL, 0.0);
        if (!ns.set.Contains(other)) continue;
        EXPECT_LE(d, (other - th).cwiseQuotient(gamma.cwiseSqrt()).norm() + 1e-9) << ns.name;
      }
    }
  }
}

experiment::Config Wedge() {
  experiment::Config c;
  c.controller.projection = "ratio_wedge";
  return c;
}

/// The configuration keys: an estimate outside the set starts projected (state and figure); one
/// inside starts unchanged.
TEST(ProjectionConfigTest, AnEstimateOutsideTheSetStartsProjected) {
  for (const char* type : {"yih_wu_2020", "cheah_liu_slotine_2006"}) {
    experiment::Config c = Wedge();
    c.controller.type = type;
    c.initial.theta_k_hat = {200.0, 400.0, 250.0, 300.0};  // the paper's: k2/k1 = 2 > 1.6
    experiment::Validate(c);
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    std::vector<double> z(m->size());
    m->InitialState(z.data());
    const closed_loop::Slice& b = atc::testing::SliceNamed(m->blocks(), "theta_k_hat");
    const camera::ThetaK start(z[b.offset], z[b.offset + 1], z[b.offset + 2], z[b.offset + 3]);
    const camera::ThetaK expected = experiment::InitialThetaKHat(c);
    EXPECT_EQ(start, expected) << type;
    EXPECT_NEAR(start(1) / start(0), 1.6, 1e-12) << type;  // onto the face k2 = 1.6 k1
    EXPECT_LE((start - experiment::TrueThetaK(c)).norm(), (c.initial.theta_k_hat - experiment::TrueThetaK(c)).norm());
    c.solver.t_final = 0.05;
    experiment::Simulator sim;
    experiment::RunResult r;
    sim.Run(c, r);
    EXPECT_NEAR(atc::testing::Figure(*m, r.summary, "initial_projection_distance"), (expected - c.initial.theta_k_hat).norm(),
                1e-12);
    c.initial.theta_k_hat = {300.0, 400.0, 400.0, 500.0};  // inside
    EXPECT_EQ(experiment::InitialThetaKHat(c), c.initial.theta_k_hat);
  }
}

/// Sets that do not guarantee |det J^| > 0 on the band are refused, naming the keys and the bound.
TEST(ProjectionConfigTest, ASetWithoutAGuaranteeIsRefused) {
  auto refusal = [](const experiment::Config& c) -> std::string {
    try {
      experiment::Validate(c);
    } catch (const experiment::ConfigError& e) {
      return e.what();
    }
    return "";
  };
  experiment::Config box;
  box.controller.projection = "box";
  box.controller.theta_k_min = 0.7 * kTruth;  // +-30 %: beyond the 21 % limit
  box.controller.theta_k_max = 1.3 * kTruth;
  std::string e = refusal(box);
  EXPECT_NE(e.find("controller.theta_k_min"), std::string::npos) << e;
  EXPECT_NE(e.find("guaranteed lower bound"), std::string::npos) << e;
  experiment::Config wedge = Wedge();
  wedge.controller.link_ratio = {0.5, 2.0};  // spread 4 > 2.385
  e = refusal(wedge);
  EXPECT_NE(e.find("controller.link_ratio"), std::string::npos) << e;
  EXPECT_NE(e.find("rho_hi / rho_lo"), std::string::npos) << e;
  wedge.controller.link_ratio = {0.9, 1.6};
  wedge.controller.projection_width = 60.0;  // the layer eats the margin
  EXPECT_NE(refusal(wedge).find("guaranteed lower bound"), std::string::npos) << refusal(wedge);
  wedge.controller.projection_width = 2.0;
  wedge.controller.link_ratio = {1.3, 1.6};  // excludes the truth's 1.2
  EXPECT_NE(refusal(wedge).find("must contain the true theta_k"), std::string::npos) << refusal(wedge);
  experiment::Config other;
  other.controller.type = "slotine_li_known_kinematics";
  other.controller.projection = "box";
  other.explicit_keys.insert("controller.projection");
  EXPECT_NE(refusal(other).find("controller.projection is not a key of controller.type"), std::string::npos) << refusal(other);
  EXPECT_EQ(refusal(Wedge()), "");
}

/// Along whole runs (the paper's tracking run, started projected onto the set), theta_k^ never
/// leaves Omega1, |det J^| stays above the bound when q stayed in the band, and the run passes
/// every check of atc analyze, while a doctored sample of it fails them. (The 1000 draws of the
/// singularity study are run by SingularityStudy.* and scripts/run_singularity.sh.)
TEST(ProjectionRunTest, EstimateStaysInOmega1AlongWholeRuns) {
  for (const char* type : {"yih_wu_2020", "cheah_liu_slotine_2006"})
    for (const char* kind : {"box", "ratio_wedge"}) {
      experiment::Config c;
      c.controller.type = type;
      c.controller.projection = kind;
      c.solver.t_final = 3.0;
      c.output.rate_hz = 500.0;
      experiment::Validate(c);
      experiment::Simulator sim;
      experiment::RunResult r;
      sim.Run(c, r);
      const std::string name = std::string(type) + " " + kind;
      ASSERT_TRUE(r.summary.ok()) << name << ": " << r.summary.status;
      const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
      const experiment::Config& cc = c;
      const ProjectionSetup p = experiment::MakeProjection(cc);
      const std::vector<double> th = atc::testing::BlockValues(*m, r.log, "theta_k_hat");
      double max_f = -HUGE_VAL;
      for (size_t k = 0; k + 3 < th.size(); k += 4)
        max_f = std::max(max_f, p.set.F<double>(camera::ThetaK(th[k], th[k + 1], th[k + 2], th[k + 3])));
      atc::testing::Report("max f(theta_k^) along the run, " + name, max_f);
      atc::testing::Report("min |det J^| / bound, " + name, atc::testing::Figure(*m, r.summary, "min_det_over_bound"));
      atc::testing::Report("time with the projection active (s), " + name,
                           atc::testing::Figure(*m, r.summary, "projection_active_time"));
      EXPECT_LE(max_f, 1.0 + kOmega1Tolerance) << name;
      EXPECT_EQ(atc::testing::Figure(*m, r.summary, "left_omega1"), 0.0) << name;
      EXPECT_NEAR(atc::testing::Figure(*m, r.summary, "max_set_f"), max_f, 1e-12) << name;
      EXPECT_GT(atc::testing::Figure(*m, r.summary, "projection_active_time"), 0.0) << name;
      if (atc::testing::Figure(*m, r.summary, "time_outside_band") == 0.0) {
        EXPECT_GE(atc::testing::Figure(*m, r.summary, "min_det_over_bound"), 1.0) << name;
      }
      const analysis::Verdict verdict = analysis::VerifyResult(experiment::MakeRunPlanOfValidated(c), r);
      EXPECT_EQ(verdict.state, analysis::Verdict::State::kPass) << name << ": " << verdict.failed_checks << verdict.reason;
      // A doctored sample of the same run is caught (theta_k^_1 + 5 px/rad at t = 1.5 s).
      const closed_loop::Slice& b = atc::testing::SliceNamed(m->blocks(), "theta_k_hat");
      r.log.state(750)[b.offset] += 5.0;
      const analysis::RunVerification v = analysis::VerifyRun(c, r.time, r.log);
      EXPECT_FALSE(v.pass()) << name;
      EXPECT_FALSE(v.check("balance").pass) << name;
      EXPECT_FALSE(v.check("derivative").pass) << name;
    }
}

}  // namespace
}  // namespace atc::control
