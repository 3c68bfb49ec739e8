#include "commands.h"

#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

#include <boost/program_options.hpp>

#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"
#include "atc/lyapunov/lyapunov.h"

namespace atc::cli {
namespace po = boost::program_options;
namespace {

/// Thrown for bad input on the command line; main turns it into exit code 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

int BadInput(const std::string& what) {
  std::cerr << "atc: error: " << what << "\n";
  return kExitBadInput;
}

/// Everything `atc run` takes, parsed but not yet applied.
struct RunArgs {
  std::string config_path;
  std::string output;
  bool force = false;
  bool allow_unstable = false;
  bool help = false;
  bool quiet = false;
  std::vector<std::pair<std::string, std::string>> overrides;
};

po::options_description RunOptions() {
  po::options_description o("atc run options");
  o.add_options()("help,h", "this help")
      ("config", po::value<std::string>(), "INI configuration file (default: the paper's tracking run)")
      ("output,o", po::value<std::string>(), "HDF5 file to write (required)")
      ("force", "replace --output if it exists")
      ("allow-unstable-gains", "run even if the gains violate (26); the summary and the file say so")
      ("quiet,q", "no summary on stdout");
  return o;
}

/// Joins `--section.key VALUE` into `--section.key=VALUE`: Boost does not give values to
/// options it does not know, and configuration keys are not registered as options.
std::vector<std::string> JoinOverrideValues(const std::vector<std::string>& args) {
  std::vector<std::string> out;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    const bool is_key = a.rfind("--", 0) == 0 && a.find('.') != std::string::npos && a.find('=') == std::string::npos;
    if (is_key && i + 1 < args.size() && args[i + 1].rfind("--", 0) != 0) {
      out.push_back(a + "=" + args[i + 1]);
      ++i;
    } else {
      out.push_back(a);
    }
  }
  return out;
}

RunArgs ParseRunArgs(const std::vector<std::string>& args) {
  RunArgs r;
  const po::options_description opts = RunOptions();
  po::parsed_options parsed(&opts);
  try {
    parsed = po::command_line_parser(JoinOverrideValues(args)).options(opts).allow_unregistered().run();
  } catch (const po::error& e) {
    throw UsageError(e.what());
  }
  for (const po::option& o : parsed.options) {
    const std::string& key = o.string_key;
    auto value = [&]() -> std::string {
      if (o.value.size() != 1 || o.value[0].empty()) throw UsageError("--" + key + " needs a value");
      return o.value[0];
    };
    if (o.position_key >= 0 || key.empty()) {
      throw UsageError("unexpected argument '" + (o.value.empty() ? key : o.value[0]) + "' (see atc run --help)");
    } else if (o.unregistered) {
      // Configuration overrides: --section.key=value or --section.key value.
      const std::string& tok = o.original_tokens.front();
      if (tok.rfind("--", 0) != 0 || key.find('.') == std::string::npos)
        throw UsageError("unknown option '" + tok + "' (see atc run --help)");
      if (o.value.empty()) throw UsageError("--" + key + " needs a value (--" + key + "=VALUE)");
      r.overrides.emplace_back(key, o.value[0]);
    } else if (key == "help") {
      r.help = true;
    } else if (key == "config") {
      if (!r.config_path.empty()) throw UsageError("--config is given more than once");
      r.config_path = value();
    } else if (key == "output") {
      if (!r.output.empty()) throw UsageError("--output is given more than once");
      r.output = value();
    } else if (key == "force") {
      r.force = true;
    } else if (key == "allow-unstable-gains") {
      r.allow_unstable = true;
    } else if (key == "quiet") {
      r.quiet = true;
    }
  }
  return r;
}

void PrintSummary(std::ostream& os, const experiment::Config& cfg, const experiment::RunResult& r,
                  const std::string& output) {
  const experiment::RunSummary& s = r.summary;
  const camera::Vec4<double> tk = camera::KinematicParameters(cfg.camera, cfg.robot.l1, cfg.robot.l2);
  char buf[512];
  os << "atc run: " << output << "\n";
  os << "  status           " << s.status << (s.ok() ? "" : "  (" + s.message + ")") << "\n";
  if (cfg.allow_unstable_gains && !lyapunov::SatisfiesStabilityCondition(cfg.controller))
    os << "  WARNING          the gains violate (26) (--allow-unstable-gains): V' <= 0 is not guaranteed\n";
  std::snprintf(buf, sizeof(buf), "  t_end            %.6g s\n", s.t_end);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  final |e_x|      %.6g px   |x - x_d| %.6g px   |x~| %.6g px\n"
                "  |theta_k^ - theta_k| %.6g px (relative %.3g)   |theta_d^ - theta_d| relative %.3g\n",
                s.final_e_x, s.final_position_error, s.final_x_tilde, s.final_theta_k_rel_error * tk.norm(),
                s.final_theta_k_rel_error, s.final_theta_d_rel_error);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  V(0)             %.6g   V(T) %.6g   largest V increase between samples %.3g\n"
                "  peak |tau|       %.6g N m   min |det J^|/|det J(q0)| %.3g\n",
                s.V0, s.V_end, s.max_V_increase, s.peak_tau, s.min_det_ratio);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  solver           %ld steps, %ld RHS evals (+%ld for Jacobians), %ld Jacobians, "
                "%ld error-test fails, %ld nonlinear conv. fails, last step %.3g s\n",
                s.stats.steps, s.stats.rhs_evals, s.stats.lin_rhs_evals, s.stats.jac_evals,
                s.stats.err_test_fails, s.stats.nonlin_conv_fails, s.stats.last_step);
  os << buf;
  std::snprintf(buf, sizeof(buf), "  wall time        %.3f s\n", s.wall_time_s);
  os << buf;
}

}  // namespace

std::string KeysHelp() {
  std::ostringstream os;
  const experiment::Config defaults;
  os << "configuration keys (INI [section] key = value, or --section.key=value; vectors are space- or\n"
        "comma-separated; defaults are the paper's trajectory-tracking run):\n";
  std::string section;
  for (const experiment::KeySpec& k : experiment::ConfigKeys()) {
    const std::string sec = k.name.substr(0, k.name.find('.'));
    if (sec != section) os << "\n  [" << (section = sec) << "]\n";
    std::string def = k.get(defaults);
    os << "  " << k.name << " = " << (def.empty() ? "(empty)" : def) << (k.unit.empty() ? "" : "  [" + k.unit + "]")
       << "\n      " << k.help << "\n";
  }
  return os.str();
}

int RunCommand(const std::vector<std::string>& args, const std::string& command_line) {
  RunArgs a;
  experiment::Config cfg;
  try {
    a = ParseRunArgs(args);
    if (a.help) {
      std::cout << "usage: atc run --config FILE --output OUT.h5 [options] [--section.key=value ...]\n\n"
                << RunOptions() << "\n" << KeysHelp();
      return kExitOk;
    }
    if (a.output.empty()) throw UsageError("--output is required (the HDF5 file to write)");
    if (!a.config_path.empty()) experiment::ApplyIniFile(cfg, a.config_path);
    experiment::ApplyOverrides(cfg, a.overrides);
    if (a.allow_unstable) cfg.allow_unstable_gains = true;
    experiment::Validate(cfg);
    io::CheckOutputPath(a.output, a.force);
  } catch (const UsageError& e) {
    return BadInput(e.what());
  } catch (const experiment::ConfigError& e) {
    return BadInput(e.what());
  } catch (const io::FileError& e) {
    return BadInput(e.what());
  }

  experiment::Simulator sim;
  experiment::RunResult result;
  sim.Run(cfg, result);
  io::WriteOptions wo;
  wo.command_line = command_line;
  wo.force = a.force;
  try {
    io::WriteRunFile(a.output, cfg, {&result}, wo);
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitError;
  }
  if (!a.quiet) PrintSummary(std::cout, cfg, result, a.output);
  return result.summary.ok() ? kExitOk : kExitRunFailed;
}

}  // namespace atc::cli
