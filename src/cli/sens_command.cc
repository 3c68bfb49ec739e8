// `atc sens`: the costs of one run and their gradients with respect to declared parameters, by
// forward sensitivities (experiment/sensitivity.h); --check-gradient against central
// differences of atc itself.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/sensitivity.h"
#include "atc/experiment/run_result.h"
#include "atc/experiment/simulation.h"
#include "atc/io/output_file.h"
#include "atc/io/sensitivity_file.h"
#include "cli_support.h"
#include "run_path.h"

namespace atc::cli {
namespace {

constexpr const char* kUsage =
    "usage: atc sens [--config FILE] --params K1,K2,... [--costs C1,C2,...] [--json OUT.json] [--output OUT.h5]\n"
    "                [--check-gradient] [--section.key=value ...]\n"
    "\n"
    "Prints each cost's value, its gradient with respect to the parameters and the log-sensitivities\n"
    "(p / c) dc/dp, from forward sensitivities of the run (CVODES, error control on). Parameters are\n"
    "configuration keys, an entry of a vector as KEY[i]:\n"
    "  the law's gains (controller.kp, controller.gamma_k[2], ...), the initial estimates it reads\n"
    "  (initial.theta_d_hat[i], initial.theta_k_hat[i], initial.x_tilde[i]), and the true plant and\n"
    "  camera: robot.m1 m2 l1 l2 lc1 lc2 I1 I2, robot.payload_mass (with a payload), camera.v1,\n"
    "  camera.v2, camera.x0[i]. Anything else is refused, naming the law's differentiable keys.\n"
    "Costs (x the true image position, tau the applied torque, T = solver.t_final):\n"
    "  tracking_ise   int_{cost_from}^T |x - x_d|^2 dt (px^2 s)\n"
    "  final_error    |x(T) - x_d(T)| (px)\n"
    "  effort         int_0^T |tau|^2 dt (N^2 m^2 s)\n"
    "  torque_excess  int_0^T sum_j max(0, |tau_cmd,j| - tau_max,j)^2 dt (N^2 m^2 s)\n"
    "  det_margin     int_0^T max(0, d0 - |det J^| / |det J(q(0))|)^2 dt (s)\n"
    "A run that stops (singular J^, diverged) is reported and not differentiated (exit 3).\n"
    "exit codes: 0 success, 1 other error, 2 bad input (nothing written), 3 the run stopped,\n"
    "            4 --check-gradient: the gradients disagree with central differences (or could not be checked)\n";

/// The tolerance of --check-gradient (docs/sensitivities.md): relative, against a floor.
constexpr double kCheckTolerance = 1e-4;
/// The central differences' relative step (and half of it), and how much tighter their rtol is.
constexpr double kCheckStep = 1e-3;
constexpr double kCheckRtolFactor = 1e-2, kCheckRtolMax = 1e-12, kCheckRtolMin = 1e-13;

po::options_description SensOptions() {
  po::options_description opts("atc sens options");
  opts.add_options()("help,h", "this help")(
      "config", po::value<std::string>(), "INI configuration file (default: the paper's tracking run)")(
      "params", po::value<std::string>(), "comma-separated parameters (required), e.g. controller.kp,initial.theta_k_hat[2]")(
      "costs", po::value<std::string>(), "comma-separated costs (default tracking_ise,final_error,effort)")(
      "cost-from", po::value<std::string>(), "s: tracking_ise integrates from this time on (default 0)")(
      "det-d0", po::value<std::string>(), "d0 of det_margin, a fraction of |det J(q(0))| (default 0.2)")(
      "corrector", po::value<std::string>(), "the sensitivities' corrector: staggered (default) | simultaneous")(
      "json", po::value<std::string>(), "write the values and gradients as JSON here")(
      "output,o", po::value<std::string>(), "write the run's HDF5 file with /sensitivities here (output.save = full adds dz/dp)")(
      "check-gradient", "compare with central differences of atc (Richardson, rtol 1e-12); exit 4 if they disagree")(
      "force", "replace --json and --output if they exist")(
      "allow-unstable-gains", "run even if the gains violate the law's gain condition")("quiet,q", "print only errors")(
      "testing-mutation", po::value<std::string>(),
      "TESTING ONLY: a deliberate fault of the sensitivities (flip_dfdp, state_only_restart, skip_held_jump), so that "
      "--check-gradient can be shown to catch it");
  return opts;
}

std::vector<std::string> SplitCommas(const std::string& option, const std::string& text) {
  std::vector<std::string> out;
  std::string cur;
  for (size_t i = 0; i <= text.size(); ++i) {
    if (i == text.size() || text[i] == ',') {
      const size_t a = cur.find_first_not_of(" \t"), b = cur.find_last_not_of(" \t");
      if (a == std::string::npos) throw UsageError("--" + option + " = '" + text + "': an empty name");
      out.push_back(cur.substr(a, b - a + 1));
      cur.clear();
    } else {
      cur += text[i];
    }
  }
  return out;
}

double ParseNumberOption(const std::string& option, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(v))
    throw UsageError("--" + option + " = '" + text + "': expected a finite number");
  return v;
}

std::string Num(double v) {
  if (std::isnan(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

std::string Quoted(const std::string& s) {
  std::string out = "\"";
  for (char ch : s) {
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

/// (p / c) dc/dp: the relative change of c per relative change of p (NaN for c = 0).
double LogSensitivity(double p, double c, double g) { return c != 0.0 ? p * g / c : std::nan(""); }


/// The request of atc sens's command line (after --params .. --testing-mutation), for cfg.
experiment::SensitivityRequest RequestOf(const Args& a, const experiment::Config& cfg) {
  experiment::SensitivityRequest req;
  req.parameters = SplitCommas("params", a.str("params"));
  if (a.has("costs")) req.costs = SplitCommas("costs", a.str("costs"));
  if (a.has("cost-from")) req.cost_from = ParseNumberOption("cost-from", a.str("cost-from"));
  if (a.has("det-d0")) req.det_d0 = ParseNumberOption("det-d0", a.str("det-d0"));
  if (a.has("corrector")) {
    const std::string c = a.str("corrector");
    if (c == "staggered") req.corrector = solver::SensitivityCorrector::kStaggered;
    else if (c == "simultaneous") req.corrector = solver::SensitivityCorrector::kSimultaneous;
    else throw UsageError("--corrector = '" + c + "': allowed: staggered, simultaneous");
  }
  if (a.has("testing-mutation")) {
    const std::string m = a.str("testing-mutation");
    if (m == "flip_dfdp") req.testing_flip_parameter_derivative = true;
    else if (m == "state_only_restart") req.testing_state_only_restart = true;
    else if (m == "skip_held_jump") req.testing_skip_held_jump = true;
    else throw UsageError("--testing-mutation = '" + m + "': allowed: flip_dfdp, state_only_restart, skip_held_jump");
  }
  req.sample_sensitivities = a.has("output") && cfg.output.save_trajectories;
  return req;
}

/// The values, gradients and log-sensitivities of r, as atc sens prints them.
void PrintResult(const experiment::Config& cfg, const experiment::SensitivityResult& r,
                 const std::vector<std::string>& names) {
  const size_t P = names.size();
  std::printf("atc sens: %s, %zu parameter%s, %s (%.3g s of simulated time)\n", cfg.controller.type.c_str(), P,
              P == 1 ? "" : "s", r.ok() ? "ok" : r.status.c_str(), cfg.solver.t_final);
  std::printf("  solver: %ld steps, %ld restarts, %ld sensitivity right-hand sides, %.3f s\n", r.stats.steps, r.restarts,
              r.sensitivity_stats.sens_rhs_evals, r.wall_time_s);
  if (!r.ok()) {
    std::printf("  the run stopped at t = %.6g s: %s (%s); it is not differentiated\n", r.t_end, r.status.c_str(),
                r.message.c_str());
    return;
  }
  for (const experiment::CostValue& c : r.costs) {
    std::printf("  %s = %.10g\n", c.name.c_str(), c.value);
    std::printf("    %-28s %16s %16s %12s\n", "parameter", "value", "d cost / d p", "(p/c) dc/dp");
    for (size_t i = 0; i < P; ++i)
      std::printf("    %-28s %16.9g %16.9g %12.6g\n", names[i].c_str(), r.values[i], c.gradient[i],
                  LogSensitivity(r.values[i], c.value, c.gradient[i]));
  }
}

/// --check-gradient: r against central differences of atc itself at a tightened rtol (*fd_rtol),
/// printed unless quiet. For a run that stopped there is nothing to check, which is not a pass.
experiment::GradientCheck CheckGradient(const experiment::Config& cfg, const experiment::SensitivityRequest& req,
                                        const experiment::SensitivityResult& r, bool quiet, double* fd_rtol,
                                        bool* failed) {
  experiment::GradientCheck check;
  if (!r.ok()) {
    *failed = true;
    if (!quiet) std::printf("  gradient check: not judged (the run stopped)\n");
    return check;
  }
  experiment::Config tight = cfg;
  // 100x tighter, and at most 1e-12: at 1e-10 the differences of a small log-sensitivity
  // still carry ~1e-4 of the solver's own (smooth in p) error.
  tight.solver.rtol = std::max(std::min(cfg.solver.rtol * kCheckRtolFactor, kCheckRtolMax), kCheckRtolMin);
  *fd_rtol = tight.solver.rtol;
  for (double& v : tight.solver.atol) v *= *fd_rtol / cfg.solver.rtol;
  experiment::SensitivityEvaluator fd;
  experiment::SensitivityRequest fr = req;  // value-only: the testing mutations do not reach it
  fr.sample_sensitivities = false;
  fr.testing_flip_parameter_derivative = fr.testing_state_only_restart = fr.testing_skip_held_jump = false;
  fd.Prepare(tight, fr);
  check = experiment::CheckGradients(r, fd, kCheckStep, kCheckTolerance);
  *failed = !check.pass();
  if (quiet) return check;
  std::printf("  check against central differences of atc (steps %.0e and %.0e relative, Richardson; rtol %.0e):\n"
              "  agree when |AD - FD| <= %.0e |FD| + 2 spread, spread = |D(h) - D(h/2)| (the differences' own noise)\n",
              kCheckStep, kCheckStep / 2, *fd_rtol, kCheckTolerance);
  for (const experiment::GradientCheck::Entry& c : check.entries) {
    if (!c.judged)
      std::printf("    %-14s %-24s not judged: a difference run stopped\n", c.cost.c_str(), c.parameter.c_str());
    else
      std::printf("    %-14s %-24s AD %17.10g  FD %17.10g  spread %8.1e  rel. error %8.1e  %s\n", c.cost.c_str(),
                  c.parameter.c_str(), c.ad, c.fd, c.spread, c.error, c.agree ? "agree" : "DISAGREE");
  }
  std::printf("  gradient check: %s\n", *failed ? "FAILED (or not judged)" : "pass");
  return check;
}

/// --json's text: params, values, status, controller, costs (value, gradient, log-sensitivity)
/// and, with --check-gradient, its rows.
std::string SensJson(const experiment::Config& cfg, const experiment::SensitivityResult& r,
                     const std::vector<std::string>& names, bool with_check, const experiment::GradientCheck& check,
                     bool check_failed, double fd_rtol) {
  const size_t P = names.size();
  std::ostringstream js;
  js << "{\n  \"params\": [";
  for (size_t i = 0; i < P; ++i) js << (i ? ", " : "") << Quoted(names[i]);
  js << "],\n  \"values\": [";
  for (size_t i = 0; i < P; ++i) js << (i ? ", " : "") << Num(r.values[i]);
  js << "],\n  \"status\": " << Quoted(r.status) << ",\n  \"controller\": " << Quoted(cfg.controller.type)
     << ",\n  \"costs\": {";
  for (size_t c = 0; c < r.costs.size(); ++c) {
    const experiment::CostValue& cv = r.costs[c];
    js << (c ? "," : "") << "\n    " << Quoted(cv.name) << ": {\"value\": " << Num(cv.value) << ", \"gradient\": [";
    for (size_t i = 0; i < P; ++i) js << (i ? ", " : "") << Num(cv.gradient[i]);
    js << "], \"log_sensitivity\": [";
    for (size_t i = 0; i < P; ++i) js << (i ? ", " : "") << Num(LogSensitivity(r.values[i], cv.value, cv.gradient[i]));
    js << "]}";
  }
  js << "\n  }";
  if (with_check) {
    js << ",\n  \"check_gradient\": {\"tolerance\": " << Num(kCheckTolerance) << ", \"step\": " << Num(kCheckStep)
       << ", \"rtol\": " << Num(fd_rtol) << ", \"pass\": " << (check_failed ? "false" : "true") << ", \"rows\": [";
    for (size_t k = 0; k < check.entries.size(); ++k) {
      const experiment::GradientCheck::Entry& c = check.entries[k];
      js << (k ? "," : "") << "\n    {\"cost\": " << Quoted(c.cost) << ", \"param\": " << Quoted(c.parameter)
         << ", \"ad\": " << Num(c.ad) << ", \"fd\": " << (c.judged ? Num(c.fd) : "null")
         << ", \"spread\": " << (c.judged ? Num(c.spread) : "null")
         << ", \"relative_error\": " << (c.judged ? Num(c.error) : "null") << ", \"agree\": " << (c.agree ? "true" : "false")
         << "}";
    }
    js << "]}";
  }
  js << "\n}\n";
  return js.str();
}

/// --output: the run as atc run writes it (the one run path: plan, simulate, verify, write),
/// with /sensitivities added before the file is published.
void WriteSensOutput(const experiment::Config& cfg, const experiment::SensitivityRequest& req,
                     const experiment::SensitivityResult& r, const std::vector<std::string>& names,
                     const std::string& output, bool force, const std::string& command_line) {
  io::SensitivitiesRecord rec;
  rec.status = r.status;
  rec.corrector = req.corrector == solver::SensitivityCorrector::kStaggered ? "staggered" : "simultaneous";
  rec.rtol = cfg.solver.rtol;
  rec.cost_from = req.cost_from;
  rec.det_d0 = req.det_d0;
  rec.parameters = names;
  rec.values = r.values;
  for (const experiment::CostValue& c : r.costs) {
    rec.costs.push_back(c.name);
    rec.cost_values.push_back(c.value);
    rec.gradients.insert(rec.gradients.end(), c.gradient.begin(), c.gradient.end());
  }
  if (!r.sample_sensitivities.empty()) {
    rec.state = r.sample_sensitivities;
    rec.samples = experiment::SampleCount(cfg);
    rec.state_size = static_cast<int>(rec.state.size() / (static_cast<size_t>(rec.samples) * names.size()));
  }
  const experiment::RunPlan plan = experiment::MakeRunPlan(cfg);
  experiment::Simulator sim;
  FinishedRun run;
  RunFileOptions wo;
  wo.command_line = command_line;
  wo.force = force;
  wo.before_publish = [&rec](const std::string& tmp) { io::WriteSensitivities(tmp, rec); };
  RunToFile(plan, sim, output, wo, &run);
}

}  // namespace

int SensCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = SensOptions();
  Args a;
  experiment::Config cfg;
  experiment::SensitivityRequest req;
  experiment::SensitivityEvaluator ev;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, false, true, "sens");
    if (a.has("help")) {
      std::cout << kUsage << "\n" << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (!a.has("params")) throw UsageError("--params is required (e.g. --params controller.kp,controller.kv; see atc sens --help)");
    cfg = LoadConfig(a);
    experiment::Validate(cfg);
    cfg.sweep = experiment::SweepConfig{};
    req = RequestOf(a, cfg);
    ev.Prepare(cfg, req);
    std::vector<std::string> inputs;
    if (a.has("config")) inputs.push_back(a.str("config"));
    for (const char* opt : {"json", "output"}) {
      if (!a.has(opt)) continue;
      io::CheckOutputPath(a.str(opt), a.has("force"), std::string("--") + opt);
      io::RefuseInputAsOutput(a.str(opt), inputs, std::string("--") + opt);
    }
    if (a.has("json") && a.has("output") && a.str("json") == a.str("output"))
      throw UsageError("--json and --output name the same file");
    return kContinue;
  });
  if (input != kContinue) return input;
  const bool quiet = a.has("quiet");

  const experiment::SensitivityResult r = ev.Evaluate(ev.configured_values(), true);
  const std::vector<std::string>& names = ev.parameter_names();
  if (!quiet) PrintResult(cfg, r, names);
  experiment::GradientCheck check;
  bool check_failed = false;
  double fd_rtol = 0.0;
  if (a.has("check-gradient")) check = CheckGradient(cfg, req, r, quiet, &fd_rtol, &check_failed);
  try {
    if (a.has("json"))
      io::WriteTextFile(a.str("json"), SensJson(cfg, r, names, a.has("check-gradient"), check, check_failed, fd_rtol),
                        a.has("force"));
    if (a.has("output")) {
      WriteSensOutput(cfg, req, r, names, a.str("output"), a.has("force"), command_line);
      if (!quiet) std::printf("  wrote %s (the run as atc run writes it, and /sensitivities)\n", a.str("output").c_str());
    }
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  }
  if (!r.ok()) return kExitRunFailed;
  if (check_failed) return kExitCheckFailed;
  return kExitOk;
}

}  // namespace atc::cli
