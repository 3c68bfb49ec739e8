// Work-precision of CVODE's settings on the paper's 10 s tracking run: for each variant of the
// solver settings and each rtol, the error of z(10 s) against a tight reference and the wall
// time of the bare solve (one CVode call to t_final, no output; median of --reps runs, the
// variants interleaved so that the machine's noise hits them alike). Then, for each variant,
// the time it needs for a given error (log-log interpolation along its rtol curve) relative to
// the default's: < 1 is faster at equal accuracy.
//   build-bench/bin/atc_solver_tuning [--reps 5] [--json FILE] [--trajectory circle|setpoint]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

namespace {

template <typename T> using State = atc::closed_loop::ClosedLoop<atc::control::YihWu2020>::State<T>;
using atc::experiment::Config;

/// atol per block q, q', x^, theta_d^, theta_k^, relative to rtol: the blocks' magnitudes
/// (rad, rad/s, px, theta_d's units, px) times 1e-2, as analysis/work_precision.py uses.
std::vector<double> ScaledAtol(double rtol) {
  return {rtol * 1e-2, rtol * 1e-1, rtol * 10.0, rtol * 1e-2, rtol * 10.0};
}

/// A variant of the solver settings: [solver] keys as a user writes them, and optionally a
/// scalar atol = atol_factor * rtol instead of the per-block one.
struct Variant {
  std::string name;
  std::string solver_keys;  ///< INI lines of the [solver] section
  double atol_factor = 0.0;

  void Apply(Config& c, double rtol) const {
    atc::experiment::ApplyIni(c, "[solver]\n" + solver_keys, "variant '" + name + "'");
    if (atol_factor > 0.0) c.solver.atol = {atol_factor * rtol};
  }
};

struct Point {
  double rtol = 0, error = 0, seconds = 0;
  long steps = 0, rhs = 0, jac = 0, nonlin = 0, err_fails = 0, conv_fails = 0;
  bool ok = true;
};

double Error(const State<double>& z, const State<double>& ref) {
  double e = 0.0;
  for (int i = 0; i < z.size(); ++i) e = std::max(e, std::fabs(z(i) - ref(i)) / std::max(std::fabs(ref(i)), 1.0));
  return e;
}

/// One bare solve of cfg; returns false if it did not reach t_final.
bool Solve(const Config& cfg, State<double>* z, atc::solver::SolverStats* stats, double* seconds) {
  const std::unique_ptr<atc::closed_loop::Model> model = atc::experiment::MakeModel(cfg);
  atc::experiment::ModelSystem sys;
  sys.Set(*model);
  const atc::solver::SolverOptions o = atc::experiment::MakeSolverOptions(cfg, *model);
  atc::solver::CvodeIntegrator cv(sys, o);
  State<double> z0;
  model->InitialState(z0.data());
  const auto t0 = std::chrono::steady_clock::now();
  cv.Reset(0.0, z0.data(), o);
  const auto r = cv.AdvanceTo(cfg.solver.t_final, z->data());
  *seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  *stats = cv.stats();
  return r.kind == atc::solver::AdvanceResult::Kind::kReached;
}

/// Time for error `e` along a curve (sorted by error), log-log interpolated; NaN outside it.
double TimeAt(std::vector<Point> pts, double e) {
  pts.erase(std::remove_if(pts.begin(), pts.end(), [](const Point& p) { return !p.ok; }), pts.end());
  std::sort(pts.begin(), pts.end(), [](const Point& a, const Point& b) { return a.error < b.error; });
  for (size_t i = 0; i + 1 < pts.size(); ++i) {
    const Point &a = pts[i], &b = pts[i + 1];
    if (e >= a.error && e <= b.error) {
      const double w = (std::log(e) - std::log(a.error)) / (std::log(b.error) - std::log(a.error));
      return std::exp(std::log(a.seconds) + w * (std::log(b.seconds) - std::log(a.seconds)));
    }
  }
  return NAN;
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 5;
  std::string json, trajectory = "circle";
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--reps") && i + 1 < argc) reps = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--json") && i + 1 < argc) json = argv[++i];
    else if (!std::strcmp(argv[i], "--trajectory") && i + 1 < argc) trajectory = argv[++i];
    else {
      std::fprintf(stderr, "usage: atc_solver_tuning [--reps N] [--json FILE] [--trajectory circle|setpoint]\n");
      return 2;
    }
  }
  if (trajectory != "circle" && trajectory != "setpoint") {
    std::fprintf(stderr, "atc_solver_tuning: --trajectory: allowed: circle, setpoint\n");
    return 2;
  }
  // The default is the configuration's (fixed-size LU, AD Jacobian, nonlin_conv_coef 0.01,
  // a Jacobian every 10 steps); each variant changes one thing, or restores what preceded it.
  std::vector<Variant> variants = {
      {"default", ""},
      {"CVODE's defaults (nonlin_conv_coef 0.1, jac_eval_frequency 51)",
       "nonlin_conv_coef = 0\njac_eval_frequency = 0\n"},
      {"before tuning (CVODE's defaults, dense LU)",
       "nonlin_conv_coef = 0\njac_eval_frequency = 0\nlinear_solver = dense\n"},
      {"linear_solver=dense", "linear_solver = dense\n"},
      {"jacobian=dq", "jacobian = dq\n"},
      {"atol=rtol (scalar)", "", 1.0},
      {"atol=1e-2 rtol (scalar)", "", 1e-2},
  };
  for (const char* v : {"max_order=3", "max_order=4", "jac_eval_frequency=5", "jac_eval_frequency=20",
                        "jac_eval_frequency=51", "jac_eval_frequency=200", "lsetup_frequency=5",
                        "lsetup_frequency=50", "nonlin_conv_coef=0.003", "nonlin_conv_coef=0.03",
                        "nonlin_conv_coef=0.1", "max_nonlin_iters=2", "max_nonlin_iters=5", "stab_lim_det=true"})
    variants.push_back({v, std::string(v) + "\n"});
  const std::vector<double> rtols = {1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12};

  // The reference: rtol 1e-14 with per-block atol; checked against rtol 1e-13.
  auto base = [&](double rtol) {
    Config c;
    c.trajectory.type = trajectory;
    c.solver.rtol = rtol;
    c.solver.atol = ScaledAtol(rtol);  // every variant starts from the per-block atol
    return c;
  };
  State<double> ref, ref12;
  atc::solver::SolverStats st;
  double sec = 0;
  if (!Solve(base(1e-14), &ref, &st, &sec) || !Solve(base(1e-13), &ref12, &st, &sec)) {
    std::fprintf(stderr, "atc_solver_tuning: the reference solve failed\n");
    return 1;
  }
  std::printf("trajectory %s; reference: rtol 1e-14, per-block atol; error of rtol 1e-13 against it: %.2e\n", trajectory.c_str(), Error(ref12, ref));

  std::vector<std::vector<Point>> pts(variants.size(), std::vector<Point>(rtols.size()));
  std::vector<std::vector<std::vector<double>>> times(variants.size(),
                                                      std::vector<std::vector<double>>(rtols.size()));
  for (int rep = 0; rep < reps; ++rep)
    for (size_t r = 0; r < rtols.size(); ++r)
      for (size_t v0 = 0; v0 < variants.size(); ++v0) {
        const size_t v = (v0 + rep + r) % variants.size();  // rotate the order
        Config c = base(rtols[r]);
        variants[v].Apply(c, rtols[r]);
        State<double> z;
        const bool ok = Solve(c, &z, &st, &sec);
        Point& p = pts[v][r];
        p.rtol = rtols[r];
        p.ok = ok;
        p.error = ok ? Error(z, ref) : NAN;
        p.steps = st.steps;
        p.rhs = st.rhs_evals + st.lin_rhs_evals;
        p.jac = st.jac_evals;
        p.nonlin = st.nonlin_iters;
        p.err_fails = st.err_test_fails;
        p.conv_fails = st.nonlin_conv_fails;
        times[v][r].push_back(sec);
      }
  for (size_t v = 0; v < variants.size(); ++v)
    for (size_t r = 0; r < rtols.size(); ++r) {
      std::vector<double>& t = times[v][r];
      std::nth_element(t.begin(), t.begin() + t.size() / 2, t.end());
      pts[v][r].seconds = t[t.size() / 2];
    }

  std::printf("\n| variant | rtol | error | ms | steps | RHS | Jac | Newton its | error-test fails | Newton fails |\n"
              "|---|---|---|---|---|---|---|---|---|---|\n");
  for (size_t v = 0; v < variants.size(); ++v)
    for (const Point& p : pts[v])
      std::printf("| %s | %.0e | %.2e | %.3f | %ld | %ld | %ld | %ld | %ld | %ld |\n", variants[v].name.c_str(), p.rtol,
                  p.error, 1e3 * p.seconds, p.steps, p.rhs, p.jac, p.nonlin, p.err_fails, p.conv_fails);

  const std::vector<double> errors = {1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9};
  std::printf("\nTime at equal error, relative to the default (< 1: faster):\n\n| variant |");
  for (double e : errors) std::printf(" %.0e |", e);
  std::printf(" geometric mean |\n|---|");
  for (size_t i = 0; i <= errors.size(); ++i) std::printf("---|");
  std::printf("\n");
  std::vector<double> base_t;
  for (double e : errors) base_t.push_back(TimeAt(pts[0], e));
  std::FILE* out = json.empty() ? nullptr : std::fopen(json.c_str(), "w");
  if (out) std::fprintf(out, "{\"reps\": %d, \"variants\": [\n", reps);
  for (size_t v = 0; v < variants.size(); ++v) {
    std::printf("| %s |", variants[v].name.c_str());
    double logsum = 0;
    int n = 0;
    for (size_t i = 0; i < errors.size(); ++i) {
      const double ratio = TimeAt(pts[v], errors[i]) / base_t[i];
      if (std::isfinite(ratio)) {
        std::printf(" %.3f |", ratio);
        logsum += std::log(ratio);
        ++n;
      } else {
        std::printf(" - |");
      }
    }
    std::printf(" %s |\n", n ? std::to_string(std::exp(logsum / n)).substr(0, 5).c_str() : "-");
    if (out) {
      std::fprintf(out, "  {\"name\": \"%s\", \"points\": [", variants[v].name.c_str());
      for (size_t r = 0; r < pts[v].size(); ++r) {
        const Point& p = pts[v][r];
        std::fprintf(out, "%s{\"rtol\": %g, \"error\": %.6g, \"seconds\": %.6g, \"steps\": %ld, \"rhs\": %ld, "
                     "\"jac\": %ld, \"nonlin_iters\": %ld, \"err_test_fails\": %ld, \"nonlin_conv_fails\": %ld, "
                     "\"ok\": %s}", r ? ", " : "", p.rtol, std::isfinite(p.error) ? p.error : -1.0, p.seconds, p.steps,
                     p.rhs, p.jac, p.nonlin, p.err_fails, p.conv_fails, p.ok ? "true" : "false");
      }
      std::fprintf(out, "]}%s\n", v + 1 < variants.size() ? "," : "");
    }
  }
  if (out) {
    std::fprintf(out, "]}\n");
    std::fclose(out);
  }
  return 0;
}
