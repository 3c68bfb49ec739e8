// atc._core: the compiled part of the Python package atc (python/atc/api.py wraps it; the API is
// documented in docs/python.md). Layer 10 (python), above cli: it composes the same functions as
// the commands and calls the commands themselves where a file is the result, so that Python and
// the command line cannot drift apart:
//   run      cli::SingleRunPlan -> experiment::Simulator::Run -> analysis::VerifyResultInFull
//            (or cli::RunToFile with an output file), the verdict as atc analyze's run object
//   sweep    experiment::RunSweep with analysis::VerifyResult per run, the rows io::MakeRunRow
//            makes for /runs; with an output file, cli::SweepCommand itself
//   analyze  cli::AnalyzeCommand itself, `--json -`
//   keys     experiment::ConfigKeys and the registry of laws
// Every error that the command line reports as bad input (a ConfigError, a FileError, a
// UsageError) becomes a ValueError with the one line the CLI prints after "atc: error: ". The GIL
// is released while anything is simulated, verified or read.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <mutex>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "../cli/analyze_report.h"
#include "../cli/cli_support.h"
#include "../cli/commands.h"
#include "../cli/run_path.h"
#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/output_file.h"
#include "atc/version.h"

namespace py = pybind11;


namespace atc::python {
namespace {

using Overrides = std::vector<std::pair<std::string, std::string>>;

/// The command line's refusals, as Python exceptions: bad input is a ValueError with the CLI's
/// line (without its "atc: error: " prefix), a failed write an OSError.
template <typename F>
auto Translated(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const io::WriteError& e) {
    PyErr_SetString(PyExc_OSError, cli::OneLine(e.what()).c_str());
    throw py::error_already_set();
  } catch (const experiment::ConfigError& e) {
    throw py::value_error(cli::OneLine(e.what()));
  } catch (const io::FileError& e) {
    throw py::value_error(cli::OneLine(e.what()));
  } catch (const cli::UsageError& e) {
    throw py::value_error(cli::OneLine(e.what()));
  }
}

/// The configuration of atc.run and atc.sweep: an INI file (path) or INI text (origin names it
/// in messages), then the overrides, in order, as `--section.key=value` applies them.
experiment::Config LoadConfig(const std::string& path, const std::string& ini, const std::string& origin,
                              const Overrides& overrides, bool allow_unstable_gains) {
  experiment::Config cfg;
  if (!path.empty()) experiment::ApplyIniFile(cfg, path);
  else if (!ini.empty()) experiment::ApplyIni(cfg, ini, origin);
  experiment::ApplyOverrides(cfg, overrides);
  if (allow_unstable_gains) cfg.allow_unstable_gains = true;
  return cfg;
}

/// Slice `s` of rows of width `stride` (n rows from `data`) as an array (n, s.size), or (n,) for
/// a slice of one component (as atc.h5 reads a file).
py::array_t<double> Columns(const double* data, size_t n, int stride, const closed_loop::Slice& s) {
  std::vector<py::ssize_t> shape = {static_cast<py::ssize_t>(n)};
  if (s.size != 1) shape.push_back(s.size);
  py::array_t<double> out(shape);
  double* o = out.mutable_data();
  for (size_t k = 0; k < n; ++k)
    for (int j = 0; j < s.size; ++j) *o++ = data ? data[k * stride + s.offset + j] : std::nan("");
  return out;
}

/// The figures every run has (RunSummary) by name.
py::dict SummaryDict(const experiment::RunSummary& s) {
  py::dict d;
  d["t_end"] = s.t_end;
  d["final_position_error"] = s.final_position_error;
  d["V0"] = s.V0;
  d["V_end"] = s.V_end;
  d["max_V_increase"] = s.max_V_increase;
  d["max_V_rate_claimed"] = s.max_V_rate_claimed;
  d["peak_tau"] = s.peak_tau;
  d["convergence_time"] = s.convergence_time;
  d["control_effort"] = s.control_effort;
  d["wall_time_s"] = s.wall_time_s;
  d["steps"] = s.stats.steps;
  d["rhs_evals"] = s.stats.rhs_evals;
  d["outside_theory"] = s.outside_theory;
  return d;
}

/// Serialises the uses of std::cout and std::cerr by the commands run in-process: each call
/// captures both streams for its duration (the text report and the error line).
std::mutex g_streams;

struct Captured {
  int code = 0;
  std::string out, err;
  /// The last "atc: error: " line of err, without the prefix.
  std::string error() const {
    std::string last;
    std::istringstream lines(err);
    for (std::string line; std::getline(lines, line);)
      if (line.rfind("atc: error: ", 0) == 0) last = line.substr(12);
    if (last.empty()) {
      const size_t end = err.find_last_not_of('\n');
      const size_t start = end == std::string::npos ? std::string::npos : err.rfind('\n', end);
      last = end == std::string::npos ? "exit code " + std::to_string(code)
                                       : err.substr(start == std::string::npos ? 0 : start + 1, end - start);
    }
    return last;
  }
};

/// Runs a command (cli::AnalyzeCommand, cli::SweepCommand) in this process with the GIL released
/// and its streams captured.
Captured RunCommand(int (*command)(const std::vector<std::string>&, const std::string&),
                    const std::vector<std::string>& words, const std::string& command_line) {
  Captured c;
  py::gil_scoped_release release;
  std::lock_guard<std::mutex> lock(g_streams);
  std::ostringstream out, err;
  std::streambuf* old_out = std::cout.rdbuf(out.rdbuf());
  std::streambuf* old_err = std::cerr.rdbuf(err.rdbuf());
  std::fflush(stderr);
  try {
    c.code = command(words, command_line);
  } catch (const std::exception& e) {  // main()'s own catch
    std::cerr << "atc: error: " << cli::OneLine(e.what()) << "\n";
    c.code = cli::kExitError;
  }
  std::cout.rdbuf(old_out);
  std::cerr.rdbuf(old_err);
  c.out = out.str();
  c.err = err.str();
  return c;
}

/// A command's exit code as Python sees it: 2 a ValueError, 1 a RuntimeError, the rest results.
void RaiseOnError(const Captured& c) {
  if (c.code == cli::kExitBadInput) throw py::value_error(c.error());
  if (c.code == cli::kExitError) throw std::runtime_error(c.error());
}

/// Ctrl-C during an in-memory run or sweep (called from the main thread): SIGINT sets a flag
/// that cancels the simulations within one evaluation of their right-hand side (the sweep's own
/// mechanism, experiment/simulation.h), and the call then raises KeyboardInterrupt. Python's own
/// handler is put back when the guard ends. Off the main thread nothing changes.
std::atomic<bool> g_interrupted{false};
extern "C" void OnInterrupt(int) { g_interrupted.store(true); }

class InterruptGuard {
 public:
  explicit InterruptGuard(bool on) : on_(on) {
    if (!on_) return;
    g_interrupted.store(false);
    struct sigaction sa {};
    sa.sa_handler = OnInterrupt;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_);
  }
  ~InterruptGuard() {
    if (on_) sigaction(SIGINT, &old_, nullptr);
  }
  const std::atomic<bool>* flag() const { return on_ ? &g_interrupted : nullptr; }
  InterruptGuard(const InterruptGuard&) = delete;
  InterruptGuard& operator=(const InterruptGuard&) = delete;

 private:
  bool on_;
  struct sigaction old_ {};
};

/// Whether Python calls from its main thread, the one its signal handlers run on (GIL held).
bool OnMainThread() {
  const py::module_ threading = py::module_::import("threading");
  return threading.attr("current_thread")().is(threading.attr("main_thread")());
}

void RaiseIfInterrupted(const InterruptGuard& guard) {
  if (guard.flag() && guard.flag()->load()) {
    PyErr_SetNone(PyExc_KeyboardInterrupt);
    throw py::error_already_set();
  }
}

// ---- atc.run

py::dict Run(const std::string& path, const std::string& ini, const std::string& origin, const Overrides& overrides,
             bool allow_unstable_gains, const std::string& output, bool force, const std::string& command_line) {
  experiment::RunPlan plan;
  cli::FinishedRun run;
  analysis::RunVerification verification;
  // A run into a file is not interrupted (RunToFile publishes what it ran); one in memory is.
  InterruptGuard interrupt(output.empty() && OnMainThread());
  Translated([&] {
    py::gil_scoped_release release;
    plan = cli::SingleRunPlan(LoadConfig(path, ini, origin, overrides, allow_unstable_gains));
    experiment::Simulator sim;
    if (!output.empty()) {
      io::CheckOutputPath(output, force);
      if (!path.empty()) io::RefuseInputAsOutput(output, {path});
      cli::RunFileOptions wo;
      wo.command_line = command_line;
      wo.force = force;
      cli::RunToFile(plan, sim, output, wo, &run);  // the file atc run writes, the same way
    } else {
      sim.SetCancelFlag(interrupt.flag());
      sim.Run(plan, run.result);
    }
    if (plan.config.output.verify) {
      verification = analysis::VerifyResultInFull(plan, run.result);
      if (output.empty()) run.verdict = analysis::VerifyResult(plan, run.result);
    }
    return 0;
  });
  RaiseIfInterrupted(interrupt);
  const closed_loop::Model& model = *plan.model;
  const experiment::RunResult& r = run.result;
  const size_t n = plan.time.size();
  py::dict out;
  out["time"] = py::array_t<double>(static_cast<py::ssize_t>(n), plan.time.data());
  py::dict states, channels, figures;
  for (const closed_loop::Slice& b : model.blocks())
    states[py::str(b.name)] = Columns(r.log.states.empty() ? nullptr : r.log.states.data(), n, r.log.state_size, b);
  for (const closed_loop::Slice& c : model.channels())
    channels[py::str(c.name)] =
        Columns(r.log.channels.empty() ? nullptr : r.log.channels.data(), n, r.log.channel_size, c);
  for (size_t i = 0; i < model.figures().size() && i < r.summary.figures.size(); ++i)
    figures[py::str(model.figures()[i])] = r.summary.figures[i];
  out["states"] = states;
  out["channels"] = channels;
  out["figures"] = figures;
  out["status"] = py::bytes(r.summary.status).attr("decode")("utf-8", "backslashreplace");
  out["message"] = py::bytes(r.summary.message).attr("decode")("utf-8", "backslashreplace");
  out["summary"] = SummaryDict(r.summary);
  out["samples_reached"] = r.samples_reached;
  out["controller"] = model.type();
  out["config"] = experiment::ToIni(plan.config);
  out["exit_code"] = cli::RunExitCode(r.summary, run.verdict);
  if (plan.config.output.verify) {
    cli::AnalysedRun a;
    a.row = io::MakeRunRow(0, 0, r.summary, run.verdict);
    a.v = std::move(verification);
    out["verdict_json"] = cli::AnalysedRunJson(a, model.figures());
  } else {
    out["verdict_json"] = py::none();
  }
  return out;
}

// ---- atc.sweep, in memory

py::dict Sweep(const std::string& path, const std::string& ini, const std::string& origin, const Overrides& overrides,
               bool allow_unstable_gains, long runs, long long seed, int threads, bool trajectories) {
  experiment::RunPlan base;
  std::vector<std::string> draw_names;
  size_t R = 0, n = 0, D = 0, F = 0;
  std::vector<io::RunRow> rows;          // in run order
  std::vector<double> figures, draws;    // R x F, R x D
  std::vector<double> states, channels;  // R x N x width
  InterruptGuard interrupt(OnMainThread());
  Translated([&] {
    py::gil_scoped_release release;
    experiment::Config cfg = LoadConfig(path, ini, origin, overrides, allow_unstable_gains);
    // The ranges of atc sweep's --runs, --seed and --threads (cli_support.h).
    if (runs >= 0) cfg.sweep.runs = cli::ParseCount<long>("runs", std::to_string(runs), 1, cli::kMaxRuns);
    if (seed >= 0) cfg.sweep.seed = cli::ParseCount<unsigned long long>("seed", std::to_string(seed), 0, cli::kMaxSeed);
    if (threads < 1 || threads > cli::kMaxThreads)
      throw cli::UsageError("--threads = '" + std::to_string(threads) + "': expected an integer in [1, " +
                            std::to_string(cli::kMaxThreads) + "]");
    if (cfg.sweep.runs <= 0)
      throw cli::UsageError("sweep.runs must be > 0 for atc sweep (set [sweep] runs = N or pass --runs N)");
    cfg.output.save_trajectories = trajectories;  // the samples are kept only if asked for
    base = experiment::MakeRunPlan(cfg);
    const experiment::Config& c = base.config;
    const long total = experiment::SweepRuns(c);
    R = static_cast<size_t>(total);
    n = base.time.size();
    draw_names = experiment::DrawNames(c);
    D = draw_names.size();
    F = base.model->figures().size();
    const int zs = base.model->size(), cs = base.model->channel_size();
    // In memory: every run's row, draws and figures, its samples if asked, and `threads` runs in flight.
    const double per_run = sizeof(io::RunRow) + 8.0 * (D + F) +
                           (trajectories ? 8.0 * static_cast<double>(n) * (zs + cs) : 0.0);
    experiment::RequireWithinBudget(
        static_cast<double>(total) * per_run +
            std::min<double>(threads, total) * experiment::RunBytes(c, *base.model, c.output.verify),
        "this sweep", std::to_string(total) + " runs of " + std::to_string(n) + " samples" +
                          (trajectories ? " with their trajectories in memory" : "") + ", " +
                          std::to_string(threads) + " thread(s)");
    std::vector<long> todo(R);
    for (size_t k = 0; k < R; ++k) todo[k] = static_cast<long>(k);
    rows.resize(R);
    figures.assign(R * F, std::nan(""));
    draws.assign(R * D, std::nan(""));
    if (trajectories) {
      states.assign(R * n * zs, std::nan(""));
      channels.assign(R * n * cs, std::nan(""));
    }
    experiment::SweepOptions opt;
    opt.threads = threads;
    opt.stop = interrupt.flag();
    if (c.output.verify)
      opt.process = [](const experiment::RunPlan& plan, experiment::SweepRecord& rec) {
        rec.verdict = analysis::VerifyResult(plan, rec.result);
      };
    experiment::RunSweep(c, todo, opt, [&](experiment::SweepRecord& rec) {
      const size_t k = static_cast<size_t>(rec.run);
      rows[k] = io::MakeRunRow(rec.run, c.sweep.seed, rec.result.summary, rec.verdict);  // the /runs row
      const std::vector<double>& fv = rec.result.summary.figures;
      std::copy(fv.begin(), fv.begin() + std::min(fv.size(), F), figures.begin() + k * F);
      const std::vector<double>& dv = rec.draws.values;
      std::copy(dv.begin(), dv.begin() + std::min(dv.size(), D), draws.begin() + k * D);
      const experiment::SampleLog& log = rec.result.log;  // empty for a run refused or failed inside
      if (trajectories && log.state_size == zs && log.channel_size == cs && log.samples() == static_cast<int>(n)) {
        std::copy(log.states.begin(), log.states.end(), states.begin() + k * n * zs);
        std::copy(log.channels.begin(), log.channels.end(), channels.begin() + k * n * cs);
      }
    });
    return 0;
  });
  RaiseIfInterrupted(interrupt);
  const closed_loop::Model& model = *base.model;
  const auto sR = static_cast<py::ssize_t>(R);
  py::dict out;
  out["runs"] = py::array_t<io::RunRow>(sR, rows.data());
  out["figures"] = py::array_t<double>({sR, static_cast<py::ssize_t>(F)}, figures.data());
  out["figure_names"] = model.figures();
  out["draw_names"] = draw_names;
  out["draws"] = py::array_t<double>({sR, static_cast<py::ssize_t>(D)}, draws.data());
  out["time"] = py::array_t<double>(static_cast<py::ssize_t>(n), base.time.data());
  out["config"] = experiment::ToIni(base.config);
  out["controller"] = model.type();
  if (trajectories) {
    auto series = [&](const std::vector<double>& data, int width, const closed_loop::Slice& s) {
      std::vector<py::ssize_t> shape = {sR, static_cast<py::ssize_t>(n)};
      if (s.size != 1) shape.push_back(s.size);
      py::array_t<double> a(shape);
      double* o = a.mutable_data();
      for (size_t i = 0; i < R * n; ++i)
        for (int j = 0; j < s.size; ++j) *o++ = data[i * width + s.offset + j];
      return a;
    };
    py::dict st, ch;
    for (const closed_loop::Slice& b : model.blocks()) st[py::str(b.name)] = series(states, model.size(), b);
    for (const closed_loop::Slice& s : model.channels()) ch[py::str(s.name)] = series(channels, model.channel_size(), s);
    out["states"] = st;
    out["channels"] = ch;
  }
  return out;
}

// ---- the key table

py::list Keys() {
  py::list out;
  const experiment::Config defaults;
  std::vector<std::string> all;
  for (const experiment::ControllerType& t : experiment::Registry()) all.push_back(t.name);
  for (const experiment::KeySpec& k : experiment::ConfigKeys()) {
    py::dict d;
    d["name"] = k.name;
    d["section"] = k.name.substr(0, k.name.find('.'));
    d["default"] = k.get(defaults);
    d["unit"] = k.unit;
    d["help"] = k.help;
    d["integer"] = k.integer;
    // Which controller types read the key: a [controller] key only the types that list it (the
    // rule of Validate, which refuses it for the others), except type, allow_unstable_gains and
    // mutation, which every type has; every other key all of them.
    std::vector<std::string> types;
    const bool every = k.name == "controller.type" || k.name == "controller.allow_unstable_gains" ||
                       k.name == "controller.mutation";
    if (k.name.rfind("controller.", 0) == 0 && !every) {
      const std::string key = k.name.substr(std::strlen("controller."));
      for (const experiment::ControllerType& t : experiment::Registry())
        if (std::find(t.keys.begin(), t.keys.end(), key) != t.keys.end() ||
            std::find(t.keys.begin(), t.keys.end(), k.name) != t.keys.end())
          types.push_back(t.name);
    } else {
      types = all;
    }
    d["types"] = types;
    out.append(d);
  }
  return out;
}

}  // namespace
}  // namespace atc::python

PYBIND11_MODULE(_core, m) {
  using namespace atc;
  m.doc() = "atc's compiled core (use the functions of the package atc: docs/python.md)";
  // A read deadline is a SIGALRM that ends the process (io/hdf5_file.h): not in an interpreter.
  io::SetReadDeadlineSeconds(0);
  // The /runs row, field for field (io/hdf5_file.h): the dtype of atc.sweep's table.
  PYBIND11_NUMPY_DTYPE(atc::io::RunRow, run, status, message, t_end, seed, steps, rhs_evals, lin_rhs_evals, jac_evals,
                       err_test_fails, nonlin_iters, nonlin_conv_fails, last_step, wall_time_s, final_position_error, V0,
                       V_end, max_V_increase, max_V_rate_claimed, max_V_rate, peak_tau, convergence_time, control_effort,
                       verified, failed_checks, identity_residual, outside_theory, method);
  m.attr("version") = ATC_VERSION;
  m.attr("git_commit") = ATC_GIT_COMMIT;
  m.def("run", &python::Run, py::arg("path"), py::arg("ini"), py::arg("origin"), py::arg("overrides"),
        py::arg("allow_unstable_gains"), py::arg("output"), py::arg("force"), py::arg("command_line"));
  m.def("sweep", &python::Sweep, py::arg("path"), py::arg("ini"), py::arg("origin"), py::arg("overrides"),
        py::arg("allow_unstable_gains"), py::arg("runs"), py::arg("seed"), py::arg("threads"), py::arg("trajectories"));
  m.def("keys", &python::Keys);
  m.def(
      "command",
      [](const std::string& name, const std::vector<std::string>& words, const std::string& command_line) {
        int (*f)(const std::vector<std::string>&, const std::string&) = nullptr;
        if (name == "analyze") f = &cli::AnalyzeCommand;
        else if (name == "sweep") f = &cli::SweepCommand;
        else throw py::value_error("unknown command '" + name + "'");
        const python::Captured c = python::RunCommand(f, words, command_line);
        python::RaiseOnError(c);
        return py::make_tuple(c.code, py::bytes(c.out), py::bytes(c.err));
      },
      py::arg("name"), py::arg("words"), py::arg("command_line"),
      "Runs `atc NAME WORDS...` in this process (stdout and stderr captured); returns (exit code, stdout, "
      "stderr). Exit 2 raises ValueError with the error line, exit 1 RuntimeError.");
}
