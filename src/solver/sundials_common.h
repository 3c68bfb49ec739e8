#pragma once
/// @file
/// Layer 6 (solver), internal to src/solver: what the CVODE(S) and ARKODE integrators share
/// (cvode_integrator.cc, arkode_integrator.cc): the checks of SUNDIALS' calls, the C callbacks
/// into the OdeSystem, the error handler that keeps SUNDIALS' last message, and how a solver
/// call's return flag becomes an AdvanceResult (with the step budget's own message).

#include <cstdlib>
#include <stdexcept>
#include <string>
#include <utility>

#include <nvector/nvector_serial.h>
#include <sundials/sundials_types.h>

#include "atc/solver/ode_system.h"
#include "atc/solver/settings.h"

namespace atc::solver::detail {

/// Throws for a negative (failure) flag of the SUNDIALS call named `call`.
inline void Check(int flag, const char* call) {
  if (flag < 0) throw std::runtime_error(std::string(call) + " failed with flag " + std::to_string(flag));
}
/// Throws if a SUNDIALS constructor returned NULL.
template <typename P> P* CheckPtr(P* p, const char* call) {
  if (p == nullptr) throw std::runtime_error(std::string(call) + " returned NULL");
  return p;
}

/// A return flag's name as SUNDIALS gives it (`name`, freed here), or PREFIX_FLAG_<flag>.
inline std::string FlagNameOf(char* name, const char* prefix, int flag) {
  std::string out = name ? name : (std::string(prefix) + "_FLAG_" + std::to_string(flag));
  std::free(name);
  return out;
}

// C callbacks over an integrator's Impl, whose `sys` is the OdeSystem and `last_error` the
// message kept: no exception may cross them (OdeSystem's methods are noexcept).
template <class Impl> int Rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* user) {
  return static_cast<Impl*>(user)->sys->CalcRhs(t, N_VGetArrayPointer(y), N_VGetArrayPointer(ydot));
}
template <class Impl> int Roots(sunrealtype t, N_Vector y, sunrealtype* g, void* user) {
  return static_cast<Impl*>(user)->sys->CalcRoots(t, N_VGetArrayPointer(y), g);
}
template <class Impl> void ErrHandler(int /*code*/, const char* module, const char* function, char* msg, void* user) {
  static_cast<Impl*>(user)->last_error = std::string(module) + "::" + function + ": " + msg;
}

/// One package's return codes for what an AdvanceResult tells apart.
struct ReturnCodes {
  int success, tstop, root, too_much_work;
};

/// "solver.max_steps (N) reached": the message of a run whose step budget is spent.
inline std::string BudgetMessage(long max_total_steps) {
  return "solver.max_steps (" + std::to_string(max_total_steps) + ") reached";
}

/// The result of a call refused at t because the run's step budget is spent.
inline AdvanceResult BudgetExhausted(const ReturnCodes& c, std::string flag_name, double t, long max_total_steps) {
  AdvanceResult r;
  r.kind = AdvanceResult::Kind::kFailure;
  r.flag = c.too_much_work;
  r.flag_name = std::move(flag_name);
  r.message = BudgetMessage(max_total_steps);
  r.t = t;
  return r;
}

/// *out for a call that returned flag at t: reached (at the stop time or not); a root
/// (read_roots(int*) fills root_count directions); or a failure named by flag_name(), with the
/// solver's last message, or the budget's when the flag says too much work.
template <class ReadRoots, class NameOf>
void Classify(int flag, double t, const ReturnCodes& c, int root_count, ReadRoots read_roots, NameOf flag_name,
              const std::string& last_error, long max_total_steps, AdvanceResult* out) {
  AdvanceResult& r = *out;
  r.t = t;
  r.flag = flag;
  if (flag == c.success || flag == c.tstop) {
    r.kind = AdvanceResult::Kind::kReached;
    r.tstop = flag == c.tstop;
  } else if (flag == c.root) {
    r.kind = AdvanceResult::Kind::kRoot;
    r.roots.assign(root_count, 0);
    read_roots(r.roots.data());
  } else {
    r.kind = AdvanceResult::Kind::kFailure;
    r.flag_name = flag_name();
    r.message = flag == c.too_much_work ? BudgetMessage(max_total_steps) : last_error;
  }
}

}  // namespace atc::solver::detail
