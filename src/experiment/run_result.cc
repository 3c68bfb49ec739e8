// The verdict's encodings (experiment/run_result.h): its name in the reports and its /runs value.
#include "atc/experiment/run_result.h"

namespace atc::experiment {

int RunVerdict::stored() const {
  switch (state) {
    case State::kPass: return 1;
    case State::kFail: return 0;
    case State::kNotJudged: return outside_theory ? 1 : -1;  // outside the theory: the encoding of atc.run/3
    case State::kNotRun: return -1;
  }
  return -1;
}

const char* RunVerdict::name() const {
  switch (state) {
    case State::kPass: return "pass";
    case State::kFail: return "fail";
    case State::kNotJudged: return "not_judged";
    case State::kNotRun: return "not_run";
  }
  return "?";
}

RunVerdict::State StoredState(int verified, bool outside_theory) {
  if (verified == 0) return RunVerdict::State::kFail;
  if (verified == 1) return outside_theory ? RunVerdict::State::kNotJudged : RunVerdict::State::kPass;
  return RunVerdict::State::kNotJudged;  // not verified, or judged nothing
}

}  // namespace atc::experiment
