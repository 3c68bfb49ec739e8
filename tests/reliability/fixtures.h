#pragma once
// Real atc files the reliability tests feed to analyze, merge and run --from, made once per test
// process with the binary under test (a few tenths of a second in all).

#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "reliability_support.h"

namespace atc::reliability {

/// The folder {shared} of bad_inputs.tsv:
///   sweep.h5    a 2-run sweep with controller.kp drawn, 0.2 s at 100 Hz
///   run.h5      a single run, 0.2 s at 100 Hz
///   summary.h5  a 2-run sweep with output.save = summary
///   shard0.h5, shard1.h5  shards 0/2 and 1/2 of a 4-run sweep; other1.h5: shard 1/2 of another seed
///   invalid.h5  a 2-run sweep whose runs drew output.converged_px < 0 (status invalid_config)
///   absurd_rate.h5  a run with a 500 Hz torque hold, whose /config then said 1e15 Hz (crafted)
class SharedFixtures {
 public:
  static const SharedFixtures& Get() {
    static const std::unique_ptr<SharedFixtures> f(new SharedFixtures);
    return *f;
  }
  const std::string& dir() const { return dir_.path(); }
  std::string operator/(const std::string& name) const { return dir_ / name; }
  bool ok() const { return ok_; }
  const std::string& error() const { return error_; }

 private:
  SharedFixtures() : dir_("shared") {
    if (!dir_.ok()) {
      error_ = "mkdtemp failed";
      return;
    }
    const std::string common = " -q --threads 1 --solver.t_final=0.2 --output.rate_hz=100";
    const std::string kp = " '--sweep.controller.kp=factor uniform 0.9 1.1'";
    const struct {
      std::string args;
      int expected;
    } steps[] = {
        {"sweep -o " + Q(dir_ / "sweep.h5") + common + " --runs 2 --seed 1" + kp, 0},
        {"run -o " + Q(dir_ / "run.h5") + " -q --solver.t_final=0.2 --output.rate_hz=100", 0},
        {"sweep -o " + Q(dir_ / "summary.h5") + common + " --runs 2 --seed 1 --output.save=summary" + kp, 0},
        {"sweep -o " + Q(dir_ / "shard0.h5") + common + " --runs 4 --seed 1 --shard 0/2" + kp, 0},
        {"sweep -o " + Q(dir_ / "shard1.h5") + common + " --runs 4 --seed 1 --shard 1/2" + kp, 0},
        {"sweep -o " + Q(dir_ / "other1.h5") + common + " --runs 4 --seed 2 --shard 1/2" + kp, 0},
        {"sweep -o " + Q(dir_ / "invalid.h5") + common +
             " --runs 2 --seed 7 '--sweep.output.converged_px=uniform -1 0'",
         3},
    };
    TempDir scratch("fixture_log");
    for (const auto& s : steps) {
      const Outcome r = Atc(s.args, scratch.path());
      if (r.exit_code != s.expected) {
        error_ = "atc " + s.args + " exited " + std::to_string(r.exit_code) + ": " + r.err;
        return;
      }
    }
    const std::string absurd = dir_ / "absurd_rate.h5";
    const Outcome held = Atc("run -o " + Q(absurd) + " -q --solver.t_final=0.2 --output.rate_hz=100 --actuator.rate_hz=500",
                             scratch.path());
    const Outcome crafted = Shell(
        Q(kPython) + " -c " +
            Q("import sys, h5py\nf = h5py.File(sys.argv[1], 'r+')\nt = f['config'][()].decode()\n"
              "assert 'rate_hz = 500\\n' in t\ndel f['config']\n"
              "f.create_dataset('config', data=t.replace('rate_hz = 500\\n', 'rate_hz = 1e15\\n'), dtype=h5py.string_dtype())\n") +
            " " + Q(absurd),
        scratch.path());
    // (The paper's gains diverge under a held torque: exit 3, a result; the file is complete.)
    if ((held.exit_code != 0 && held.exit_code != 3) || crafted.exit_code != 0) {
      error_ = "absurd_rate.h5: " + held.err + crafted.err;
      return;
    }
    ok_ = true;
  }
  TempDir dir_;
  bool ok_ = false;
  std::string error_;
};

}  // namespace atc::reliability
