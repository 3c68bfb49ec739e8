// `atc tune`: robust, certificate-aware gain tuning (experiment/tune.h) over the training draws
// of the [sweep] section, evaluated on held-out draws; writes T.h5 (the held-out runs at the
// result as a sweep, and /tune), T.ini beside it, and --json.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/tune.h"
#include "atc/io/output_file.h"
#include "atc/io/tune_file.h"
#include "cli_support.h"
#include "mpi_support.h"

namespace atc::cli {
namespace {

constexpr const char* kUsage =
    "usage: atc tune --config FILE --output T.h5 [--json T.json] [--threads N] [--resume] [--force]\n"
    "                [--tune.key=value ...] [--section.key=value ...]\n"
    "       mpirun -n K atc-mpi tune ...   (the draws of each evaluation are shared among the ranks)\n"
    "\n"
    "Tunes the parameters of the [tune] section (gains, initial estimates) with NLopt over the\n"
    "training draws 0 .. tune.draws-1 of the [sweep] section, each evaluation a sweep over them with\n"
    "forward sensitivities (value-only in line searches), reduced in draw order: the history has the\n"
    "same bits on any number of threads or ranks. Then evaluates tune.holdout draws of another seed\n"
    "at the start and the result. Writes:\n"
    "  T.h5    the held-out runs at the result as a sweep file (atc analyze verifies them) and /tune\n"
    "          (parameters, bounds, every evaluation, the result, lambda_min(A), the held-out table)\n"
    "  T.ini   beside it: the tuned configuration (atc run --config T.ini runs the tuned gains;\n"
    "          atc sweep --config T.ini repeats the held-out sweep)\n"
    "  --json  {parameters, start: {values, train_cost, holdout_cost}, result: {...}, evaluations}\n"
    "An interrupted tune keeps its journal in T.h5.tune/; --resume continues from the last completed\n"
    "evaluation (the same bits as an uninterrupted tune).\n"
    "exit codes: 0 success, 1 other error, 2 bad input (nothing written), 3 a held-out run at the result\n"
    "            failed, 4 one failed a Lyapunov check\n";

po::options_description TuneOptions() {
  po::options_description opts("atc tune options");
  opts.add_options()("help,h", "this help")("config", po::value<std::string>(), "INI configuration with [tune] and [sweep] (required)")(
      "output,o", po::value<std::string>(), "the HDF5 file to write, T.h5 (required); T.ini is written beside it")(
      "json", po::value<std::string>(), "write the summary as JSON here")(
      "threads", po::value<std::string>(), "worker threads (default: the number of cores; 1 per rank under MPI)")(
      "resume", "continue an interrupted tune of the same configuration from its journal")(
      "force", "replace T.h5, T.ini and --json, and discard an interrupted tune's journal")(
      "allow-unstable-gains", "run even if the start violates the law's gain condition")("quiet,q", "no progress and no summary")(
      "testing-stop-after", po::value<std::string>(),
      "TESTING ONLY: stop (exit 1, the journal kept) after this many new evaluations, as a killed tune would");
  return opts;
}

std::string ReadConfigText(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw experiment::ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw experiment::ConfigError("--config: '" + path + "' is not a regular file");
  if (st.st_size > (1 << 24)) throw experiment::ConfigError("--config: '" + path + "' is larger than 16 MiB; not a configuration");
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) throw experiment::ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  std::string text;
  char buf[65536];
  size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof(buf), f)) > 0) text.append(buf, n);
  std::fclose(f);
  return text;
}

std::string Num(double v) {
  if (!std::isfinite(v)) return "null";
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
std::string Array(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Num(v[i]);
  return s + "]";
}

std::string IniPath(const std::string& output) {
  const std::filesystem::path p(output);
  std::filesystem::path ini = p;
  ini.replace_extension(".ini");
  return ini.string();
}

io::TuneRecord MakeRecord(const experiment::Config& base, const experiment::TuneSettings& s,
                          const experiment::TuneResult& r) {
  io::TuneRecord t;
  t.optimizer = s.optimizer;
  t.aggregate = s.cvar_alpha > 0.0 ? "cvar " + Num(s.cvar_alpha) : "mean";
  t.nlopt_status = r.nlopt_status;
  t.settings = s.text;
  t.result_evaluation = r.result_evaluation;
  t.start_train_cost = r.start_train_cost;
  t.result_train_cost = r.result_train_cost;
  t.holdout_start_cost = r.holdout_start_cost;
  t.holdout_result_cost = r.holdout_result_cost;
  t.holdout_start_mean = r.holdout_start_mean;
  t.holdout_result_mean = r.holdout_result_mean;
  t.holdout_start_failures = r.holdout_start_failures;
  t.holdout_result_failures = r.holdout_result_failures;
  t.lambda_min_start = r.lambda_min_start;
  t.lambda_min_result = r.lambda_min_result;
  t.gain_condition_start = r.gain_condition_start;
  t.gain_condition_result = r.gain_condition_result;
  t.with_gradient = r.with_gradient;
  t.value_only = r.value_only;
  t.gradient_cpu_seconds = r.gradient_cpu_seconds;
  t.value_cpu_seconds = r.value_cpu_seconds;
  t.effort0 = r.reference.back();
  t.sensitivity_cost_ratio = r.sensitivity_cost_ratio;
  t.parameters = s.parameters;
  for (bool l : s.log_transform) t.transform.push_back(l ? "log" : "linear");
  t.lower = s.lower;
  t.upper = s.upper;
  t.start = r.start_values;
  t.result = r.result_values;
  t.costs = experiment::TuneCostNames(s);
  t.reference.assign(r.reference.begin(), r.reference.end() - 1);
  t.constraints = experiment::TuneConstraintNames(base, s);
  const size_t P = s.parameters.size(), G = t.constraints.size();
  for (size_t k = 0; k < r.history.size(); ++k) {
    const experiment::TuneEvaluation& e = r.history[k];
    t.h_start.push_back(e.start);
    t.h_with_gradient.push_back(e.with_gradient ? 1 : 0);
    t.h_failed.push_back(e.failed);
    t.h_cpu.push_back(e.cpu_seconds);
    t.h_cost.push_back(e.cost);
    t.h_u.insert(t.h_u.end(), e.u.begin(), e.u.end());
    t.h_p.insert(t.h_p.end(), e.p.begin(), e.p.end());
    if (e.with_gradient) t.h_gradient.insert(t.h_gradient.end(), e.gradient.begin(), e.gradient.end());
    else t.h_gradient.insert(t.h_gradient.end(), P, std::nan(""));
    t.h_constraint.insert(t.h_constraint.end(), e.constraints.begin(), e.constraints.end());
    if (e.with_gradient)
      t.h_constraint_gradient.insert(t.h_constraint_gradient.end(), e.constraint_gradients.begin(), e.constraint_gradients.end());
    else t.h_constraint_gradient.insert(t.h_constraint_gradient.end(), G * P, std::nan(""));
    for (const std::string& f : e.failures) t.h_failures.push_back(std::to_string(k) + ":" + f);
  }
  for (const experiment::HoldoutRow& h : r.holdout) {
    t.o_draw.push_back(static_cast<double>(h.draw));
    t.o_start_cost.push_back(h.start_cost);
    t.o_result_cost.push_back(h.result_cost);
    t.o_start_status.push_back(h.start_status);
    t.o_result_status.push_back(h.result_status);
    t.o_start_terms.insert(t.o_start_terms.end(), h.start_terms.begin(), h.start_terms.end());
    t.o_result_terms.insert(t.o_result_terms.end(), h.result_terms.begin(), h.result_terms.end());
  }
  return t;
}

std::string JsonSummary(const experiment::TuneSettings& s, const experiment::TuneResult& r) {
  std::ostringstream js;
  js << "{\n  \"parameters\": [";
  for (size_t i = 0; i < s.parameters.size(); ++i) js << (i ? ", " : "") << Quoted(s.parameters[i]);
  js << "],\n";
  js << "  \"start\": {\"values\": " << Array(r.start_values) << ", \"train_cost\": " << Num(r.start_train_cost)
     << ", \"holdout_cost\": " << Num(r.holdout_start_cost) << ", \"holdout_mean\": " << Num(r.holdout_start_mean)
     << ", \"holdout_failures\": " << r.holdout_start_failures << ", \"lambda_min\": " << Num(r.lambda_min_start) << "},\n";
  js << "  \"result\": {\"values\": " << Array(r.result_values) << ", \"train_cost\": " << Num(r.result_train_cost)
     << ", \"holdout_cost\": " << Num(r.holdout_result_cost) << ", \"holdout_mean\": " << Num(r.holdout_result_mean)
     << ", \"holdout_failures\": " << r.holdout_result_failures << ", \"lambda_min\": " << Num(r.lambda_min_result)
     << ", \"gain_condition_holds\": " << (r.gain_condition_result ? "true" : "false") << ", \"evaluation\": " << r.result_evaluation
     << "},\n";
  js << "  \"evaluations\": {\"with_gradient\": " << r.with_gradient << ", \"value_only\": " << r.value_only
     << ", \"gradient_cpu_seconds\": " << Num(r.gradient_cpu_seconds) << ", \"value_cpu_seconds\": " << Num(r.value_cpu_seconds)
     << ", \"sensitivity_cost_ratio\": " << Num(r.sensitivity_cost_ratio) << "},\n";
  js << "  \"optimizer\": " << Quoted(s.optimizer) << ", \"nlopt_status\": " << Quoted(r.nlopt_status) << "\n}\n";
  return js.str();
}

/// The files of a tune, judged before any work: T.h5, its T.ini, --json, and the work folder
/// of an interrupted tune (--resume needs one; without it one is refused unless --force).
void CheckTuneFiles(const Args& a, const std::string& path, const std::string& output, const std::string& ini_path,
                    const std::string& work) {
  const bool force = a.has("force");
  io::CheckOutputPath(output, force);
  io::CheckOutputPath(ini_path, force, "--output (its T.ini)");
  io::RefuseInputAsOutput(output, {path});
  io::RefuseInputAsOutput(ini_path, {path}, "--output (its T.ini)");
  if (a.has("json")) {
    io::CheckOutputPath(a.str("json"), force, "--json");
    io::RefuseInputAsOutput(a.str("json"), {path}, "--json");
    if (a.str("json") == output || a.str("json") == ini_path) throw UsageError("--json names the same file as --output or its T.ini");
  }
  std::error_code ec;
  const bool exists = std::filesystem::exists(work, ec);
  if (a.has("resume") && !exists)
    throw UsageError("--resume: there is no interrupted tune of '" + output + "' (no " + work + ")");
  if (!a.has("resume") && exists && !force)
    throw UsageError("an interrupted tune of '" + output + "' left " + work +
                     "; pass --resume to continue it or --force to start over");
}

/// T.ini: the tuned configuration, with the tune's command and [tune] section as comments, and
/// the held-out sweep as its [sweep] (atc sweep --config T.ini repeats it).
std::string TunedIni(const experiment::Config& cfg, const experiment::TuneSettings& settings,
                     const experiment::TuneResult& r, const std::string& command_line) {
  const experiment::Config tuned = experiment::TunedConfig(cfg, settings, r.result_values);
  std::ostringstream ini;
  ini << "# atc tune: the tuned configuration (" << settings.optimizer << ", result of evaluation " << r.result_evaluation
      << ")\n# command: " << OneLine(command_line) << "\n# [tune] section of the tune:\n";
  std::istringstream in(settings.text);
  std::string line;
  while (std::getline(in, line)) ini << "#   " << line << "\n";
  ini << "# [sweep] below is the held-out sweep (atc sweep --config this file repeats it)\n" << experiment::ToIni(tuned);
  return ini.str();
}

/// What atc tune prints at the end: evaluations, the parameters from start to result, the
/// training and held-out costs, the certificate's margin, the files.
void PrintTuneSummary(const experiment::TuneSettings& settings, const experiment::TuneResult& r, const std::string& output,
                      const std::string& ini_path) {
  std::printf("atc tune: %s, %zu parameter(s), %ld evaluations with gradient and %ld value-only (%.1f s and %.1f s CPU)\n",
              settings.optimizer.c_str(), settings.parameters.size(), r.with_gradient, r.value_only,
              r.gradient_cpu_seconds, r.value_cpu_seconds);
  std::printf("  a sensitivity solve costs %.2f value-only solves (measured at the start)\n", r.sensitivity_cost_ratio);
  std::printf("  %-28s %14s %14s\n", "parameter", "start", "result");
  for (size_t i = 0; i < settings.parameters.size(); ++i)
    std::printf("  %-28s %14.6g %14.6g\n", settings.parameters[i].c_str(), r.start_values[i], r.result_values[i]);
  std::printf("  training cost (%ld draws): %.6g -> %.6g (NLopt: %s)\n", settings.draws, r.start_train_cost,
              r.result_train_cost, r.nlopt_status.c_str());
  std::printf("  held-out cost (%ld draws): mean %.6g -> %.6g, failures %ld -> %ld\n", settings.holdout,
              r.holdout_start_mean, r.holdout_result_mean, r.holdout_start_failures, r.holdout_result_failures);
  std::printf("  certificate margin lambda_min: %.6g -> %.6g%s\n", r.lambda_min_start, r.lambda_min_result,
              r.gain_condition_result ? "" : " (the gain condition does not hold)");
  std::printf("  wrote %s and %s\n", output.c_str(), ini_path.c_str());
}

}  // namespace

// About 150 lines, kept in one piece: the order of its MPI steps (every rank parses, rank 0
// judges the files and its verdict is broadcast, the work folder, the barrier, the tune, the
// held-out sweep on every rank, rank 0 writes) is what keeps the ranks from waiting on each
// other, and it reads top to bottom here. The parts without MPI are the functions above.
int TuneCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = TuneOptions();
  Args a;
  experiment::Config cfg;
  experiment::TuneSettings settings;
  std::string output, ini_path, work;
  int threads = std::max(1u, std::thread::hardware_concurrency());
  if (mpi::active()) threads = 1;
  const bool root = mpi::rank() == 0;
  std::ostringstream errors;
  int input = kContinue;
  {
    // Bad input: one line (from rank 0 only) and exit 2, nothing written.
    auto* old = std::cerr.rdbuf(root ? std::cerr.rdbuf() : errors.rdbuf());
    input = GuardBadInput([&] {
      a = Parse(words, opts, false, true, "tune");
      if (a.has("help")) {
        if (root) std::cout << kUsage << "\n" << opts << "\n" << experiment::TuneKeysHelp() << "\n" << KeysHelp();
        return kExitOk;
      }
      if (!a.has("config")) throw UsageError("--config is required (a configuration with [tune] and [sweep] sections)");
      if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write, T.h5)");
      if (a.has("threads")) threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
      if (a.has("resume") && a.has("force")) throw UsageError("--resume and --force exclude each other");
      std::vector<std::pair<std::string, std::string>> tune_overrides, overrides;
      for (const auto& [k, v] : a.overrides) {
        if (experiment::IsTuneKey(k)) tune_overrides.emplace_back(k.substr(5), v);
        else overrides.emplace_back(k, v);
      }
      const std::string path = a.str("config");
      std::string rest;
      const std::string tune_text = experiment::ExtractTuneSection(ReadConfigText(path), &rest);
      experiment::ApplyIni(cfg, rest, path);
      experiment::ApplyOverrides(cfg, overrides);
      if (a.has("allow-unstable-gains")) cfg.allow_unstable_gains = true;
      experiment::Validate(cfg);
      settings = experiment::ParseTuneSettings(tune_text, path, tune_overrides, cfg);
      output = a.str("output");
      ini_path = IniPath(output);
      work = output + ".tune";
      if (ini_path == output) throw UsageError("--output '" + output + "' must end in .h5 (T.ini is written beside it)");
      // The files are rank 0's to judge: it creates the work folder right after, and a rank that
      // looked later would find it and refuse what rank 0 accepted (then rank 0 waited forever).
      if (root) CheckTuneFiles(a, path, output, ini_path, work);
      return kContinue;
    });
    std::cerr.rdbuf(old);
  }
  // Every rank parsed the same input (the same verdict); the files' verdict is rank 0's.
  input = mpi::Broadcast(input);
  if (input != kContinue) return input;
  const bool quiet = a.has("quiet") || !root;

  if (root) {
    std::error_code ec;
    if (a.has("force")) std::filesystem::remove_all(work, ec);
    std::filesystem::create_directories(work, ec);
    if (ec) {
      std::cerr << "atc: error: cannot create '" << OneLine(work) << "' (" << ec.message() << ")\n";
      return mpi::Broadcast(kExitError);
    }
  }
  mpi::Barrier();

  experiment::TuneOptions to;
  to.threads = threads;
  to.rank = mpi::rank();
  to.ranks = mpi::size();
  if (mpi::active() && mpi::size() > 1) to.exchange = [](std::vector<uint64_t>& w) { mpi::OrAll(w); };
  to.journal = work + "/journal";
  to.resume = a.has("resume");
  to.write_journal = root;
  long n = 0, fresh = 0, stop_after = -1;
  if (a.has("testing-stop-after")) stop_after = ParseCount<long>("testing-stop-after", a.str("testing-stop-after"), 1, 1000000);
  to.progress = [&](const experiment::TuneEvaluation& e) {
    ++n;
    if (!quiet) {
      double worst = -HUGE_VAL;
      for (double g : e.constraints) worst = std::max(worst, g);
      std::fprintf(stderr, "atc tune: evaluation %ld (start %d, %s%s): cost %.6g, failed draws %d", n, e.start,
                   e.with_gradient ? "gradient" : "value", e.replayed ? ", replayed" : "", e.cost, e.failed);
      if (!e.constraints.empty()) std::fprintf(stderr, ", max constraint %.3g", worst);
      std::fprintf(stderr, "\n");
    }
    if (!e.replayed && ++fresh == stop_after) throw std::runtime_error("stopped after " + std::to_string(fresh) + " evaluations (--testing-stop-after)");
  };
  experiment::TuneResult r;
  try {
    r = experiment::Tune(cfg, settings, to);
  } catch (const experiment::ConfigError& e) {
    // Refused before the first evaluation (the start stops on the nominal estimates...): bad
    // input, and nothing is left behind.
    if (root) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      std::error_code ec;
      if (!a.has("resume")) std::filesystem::remove_all(work, ec);
    }
    return kExitBadInput;
  } catch (const std::exception& e) {
    if (root) std::cerr << "atc: error: " << OneLine(e.what()) << " (the completed evaluations are in " << OneLine(work)
                        << "; fix the cause and pass --resume)\n";
    return kExitError;
  }

  // The held-out runs at the result, as a sweep (its /runs verified as atc sweep verifies them).
  const std::string ini = TunedIni(cfg, settings, r, command_line);
  const std::string holdout_ini = work + "/holdout.ini", holdout_h5 = work + "/holdout.h5";
  int sweep_code = kExitOk;
  {
    int wrote = 1;
    if (root) {
      try {
        std::error_code ec;
        std::filesystem::remove(holdout_ini, ec);
        io::WriteTextFile(holdout_ini, ini, true);
      } catch (const std::exception& e) {
        std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
        wrote = 0;
      }
    }
    if (!mpi::Broadcast(wrote)) return kExitError;
    std::vector<std::string> sw = {"--config", holdout_ini, "--output", holdout_h5, "--force", "--quiet"};
    if (!mpi::active()) sw.insert(sw.end(), {"--threads", std::to_string(threads)});
    if (a.has("allow-unstable-gains")) sw.push_back("--allow-unstable-gains");
    sweep_code = SweepCommand(sw, command_line);
    if (sweep_code != kExitOk && sweep_code != kExitRunFailed && sweep_code != kExitCheckFailed) {
      if (root) std::cerr << "atc: error: the held-out sweep at the result failed (exit " << sweep_code << ")\n";
      return kExitError;
    }
  }
  int code = sweep_code;
  if (root) {
    try {
      io::TuneRecord rec = MakeRecord(cfg, settings, r);
      io::WriteTuneGroup(holdout_h5, rec);
      io::WriteTextFile(ini_path, ini, a.has("force"));
      io::Publish(holdout_h5, output, a.has("force"));
      if (a.has("json")) io::WriteTextFile(a.str("json"), JsonSummary(settings, r), a.has("force"));
      std::error_code ec;
      std::filesystem::remove_all(work, ec);
    } catch (const std::exception& e) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      code = kExitError;
    }
    if (!quiet && code != kExitError) PrintTuneSummary(settings, r, output, ini_path);
  }
  return mpi::Broadcast(code);
}

}  // namespace atc::cli
