#pragma once
/// @file
/// Layer 8 (analysis): proves, sample by sample, that a stored run satisfies its law's Lyapunov
/// certificate (closed_loop::Model::Certify), and that it really is a solution of the stored
/// closed loop. Everything is recomputed from the stored states z_k and the stored
/// configuration, for whichever controller.type it names; the V and claimed V' the simulator
/// logged are only compared with, never used. (VerifyResult, on a run just simulated, takes f, V,
/// D and |y|^2 at the samples from the recorder, which computed them from the same states with
/// the same code: see "Cost" below.) Below, "(24)" and "-y^T A y" are yih_wu_2020's
/// instance of the certificate's claimed rate D = dissipation + defect. docs/verification.md is
/// the manual's account of the same (each check, its tolerance and why, the verdict rule, the
/// exit codes).
///
/// Notation: z_k the state at t_k, h = t_k+1 - t_k, V_k = V(t_k, z_k) of (18) with the true
/// parameters, V'_k = ∂V/∂t + ∂V/∂z · f(t_k, z_k) by forward automatic differentiation in the
/// direction (f, 1), D_k = -y_k^T A y_k of (24). The integration noise of state i is bounded by
/// nu_i = C (rtol max_k |z_b(k)| + atol_i), C = 100, with z_b the state block of i (q, q', x^,
/// theta_d^, theta_k^): CVODE keeps each local error below rtol |z_i| + atol_i, and over the
/// paper's runs the global error was measured at up to 57 rtol relative to each block's largest
/// magnitude (tests/experiment/simulation_test.cc; 47 rtol with CVODE's default Newton
/// settings); C = 100 is 1.75 times that. Its effect on V at sample k
/// is eps_k = sum_i |∂V/∂z_i(t_k, z_k)| nu_i, from the full gradient of V by forward AD.
///
/// Cost (the checks are unchanged by what follows). eps_k is needed only where V rises
/// (monotone) or a balance window is outside its quadrature tolerance, about 1500 of the 10,001
/// samples of the 1 kHz paper run. There a check first tries the lower bound
///   L_k = (1 - 1e-6) |∂V/∂z(t_k, z_k) · (s ∘ nu)| <= eps_k,
/// one directional derivative (closed_loop::Model::CalcLyapunovDirectional) with s the signs of
/// the last full gradient computed. It is a lower bound by the triangle inequality (equal to
/// eps_k when the signs are right, as they are from one sample to the next); the 1e-6 covers the
/// rounding of the two ways of computing it, at most 2.4e-14 relative at random states of every
/// registered type (tests/closed_loop/closed_loop_test.cc, which requires 1e-9). A monotone window that passes with L passes with
/// eps; a balance window is settled by L only when it passes and its reported ratio, computed
/// with L (an upper bound of the one with eps), is not above the worst so far: the verdicts,
/// the violation counts and the worst values are those of eps everywhere. The full gradient is
/// computed only where L does not settle the window. A balance window that passes on its
/// quadrature tolerance alone needs eps only when its ratio could exceed the worst so far (the
/// reported ratio is over the whole tolerance: see balance).
/// VerifyResult (atc run, atc sweep) reads f, V, the claimed rate and |y|^2 at the samples from
/// what the recorder computed with the channels (experiment::CertifiedSamples, made when
/// output.verify is on by closed_loop::Model::CalcChannelsCertified: the same evaluations of the
/// law at the same stored states, bit for bit, tests/closed_loop/closed_loop_test.cc); V' is
/// computed by the verifier as always. So for a freshly simulated run `logged` compares the
/// recorder's V and claimed rate with themselves; VerifyRun (atc analyze, stored files)
/// recomputes everything from the states.
///
/// Checks, each pass/fail with its worst sample:
///   identity   |V'_k - D_k| <= 1e-8 (|D_k| + rho): the certificate's identity holds at every
///              state, so this is a self-check of the model code and of the stored gains, at
///              rounding level. rho = 1e-12 max_k |D_k|: V' is a sum of terms that cancel down to
///              D (for transpose_jacobian_adaptive, D = -kd |q'|^2 is exactly 0 at rest while the
///              terms are not), so its rounding scales with the run's rates, not with |D_k| alone.
///   rate       V'_k <= 1e-9 (|D_k| + rho) (rounding): the derivative of V is non-positive. With
///              gains outside (26) a positive V'_k is a real violation, not noise.
///   margin     V'_k <= -lambda_min(A) |y_k|^2 + 1e-8 (|D_k| + rho) (the identity's rounding: for a
///              law whose dissipation is exactly -c |y|^2 the margin is the identity).
///   monotone   V_k+1 - V_k <= eps_k + eps_k+1.
///   balance    over [t_k-1, t_k+1]: |V_k+1 - V_k-1 - S| <= K_b |S - T| + eps_k-1 + eps_k+1, with S
///              Simpson's rule h/3 (V'_k-1 + 4 V'_k + V'_k+1) and T the trapezoid rule on the same samples:
///              V really is the integral of V'.
///   derivative per state i, the central difference (z_k+1 - z_k-1) / 2h of the stored states
///              against f averaged over [t_k-1, t_k+1] by Simpson's rule (S) at the samples:
///              |z_k+1 - z_k-1 - S_i| <= K_d |S_i - T_i| + 2 nu_i: the stored
///              trajectory is a solution of the stored closed loop.
///              |S - T| estimates the quadrature error (its largest value over the window and
///              its two neighbours, since it vanishes at inflection points); it is reliable only where the samples
///              resolve the dynamics, and they do not in the first milliseconds (the paper's gains
///              start with a 1e5 N m transient). The safety factors K_b = 20, K_d = 100 were set
///              from measurements: over the paper's runs (1 kHz) and the 1000 runs of
///              experiments/mc_initial_estimates.ini (100 Hz), the largest ratios error / |S - T|
///              in windows that the noise terms do not already cover are 2.2 (balance) and 11
///              (derivative) (4.4 and 22 with CVODE's default Newton settings); one doctored
///              sample or a run of a sign-flipped controller give 92 to 1e7.
///   Resolution guard (balance and derivative): a window is skipped, and counted as unresolved,
///              when the stored q' bends by as much as it moves across it,
///              |q'_k+1 - 2 q'_k + q'_k-1| > 0.5 (|q'_k+1 - q'_k| + |q'_k - q'_k-1|) (above the
///              noise): every state is driven by q', so no state's motion is resolved there. This
///              happens in the first 10-20 ms at 100 Hz (the paper's gains start with a 1e5 N m
///              transient) and around the fast events before a blow-up. The guard reads the
///              stored states, not f, so a single inconsistent sample, whose f jumps while the
///              stored q' stays smooth, is still judged. The two neighbours of an unresolved
///              window are skipped too (the error estimate borrows from them), and so is the last
///              window of a run that stopped early. Measured: with the guard, the 1000 runs of
///              experiments/mc_initial_estimates.ini and 100,000 shorter ones (t_final = 1 s) pass
///              every check; without it, 21 of the 1000 failed in such windows (ratios up to 15).
///   Re-integration (balance and derivative): the guard reads q' only, and the samples can alias a
///              fast motion of another state that q' does not show: cheah_liu_slotine_2006's
///              theta_k^ at 100 Hz in its first 30-60 ms (7 of the 1000 tracking runs of
///              experiments/compare/ failed derivative there, up to 8.9x the tolerance, while the
///              stored states were right). A window that fails either test is therefore
///              integrated again, from the stored z_k-1 over [t_k-1, t_k+1] at 100x tighter
///              tolerances, sampled at M = 16 sub-intervals. It counts as `reintegrated`, not as a
///              violation, when the solution reaches the stored z_k+1 within K_r 2 nu_i for every
///              state (K_r = 10) and, for balance, V's change along it equals the composite Simpson
///              rule of V' on the sub-intervals within K_b times that rule's error estimate. Measured
///              on those 7 windows: 0.34 to 1.03 of 2 nu; a doctored sample (theta_k^ + 5 px/rad)
///              is about 3000 of it, and the window ending at a doctored sample never reaches it.
///              So a re-integrated window is one whose stored end state is a solution of the
///              stored loop from its stored start state: the check is the derivative check's own
///              statement at a finer resolution, not a looser one.
///   logged     the logged V and claimed rate equal the recomputed V_k and D_k to 1e-9 relative
///              (of |V_k|, and of |D_k| + rho).
///   segments   (a loop with held inputs) the `segment` block against the events the /config
///              schedules (experiment/event_schedule.h, the simulator's own rules): segment_0 = 0,
///              every segment a whole number, and across each sample interval (t_k-1, t_k] the
///              segment grows by exactly the number of scheduled updates (frame deliveries,
///              torque ticks, the payload; coinciding ones are one) that the sample at t_k shows
///              (a sample within 1e-12 (1 + t) of an event shows the state after it). Kinks (a
///              torque reaching its limit without a hold) add to that only where the switching
///              functions tau_max_i -+ tau_i allow: in an interval with a scheduled update (it
///              straddles an event anyway), or as many as change sign (or lie within the effect
///              of nu of zero) across it, or as many as a re-integration from z_k-1 at 100x
///              tighter tolerances crosses (counted as reintegrated). Exact, no tolerance: the
///              segment decides which windows are judged, and a file must not choose them.
///   held       (a loop with held inputs) the held values against what their events give:
///              unchanged across an interval without a delivery (x_held, x_hat_at_capture,
///              xdot_held), without a tick (tau_held), bit for bit; payload_mass 0 before the
///              payload's update and robot.payload_mass from it on, bit for bit; at sample 0
///              frame 0 (x(q_0) plus its pixel noise, rounded with camera.quantize), x^(0), no
///              difference, and the law's torque at z_0, bit for bit. After a delivery, the
///              frame's x and x^ recomputed from the sample at its capture time k / fps when that
///              is a sample time (x plus the frame's noise, Events' arithmetic), and xdot_held =
///              (x_held - the previous frame) fps, bit for bit when the interval delivered one
///              frame; after a tick at a sample time, the law's torque at that sample. Those
///              recomputed values agree within 1e-6 (|value| + the block's scale: 1000 px,
///              100 N m): the sample at an event and the state the event used are the ends of two
///              interpolants (measured at most 1.2e-9 N m and 8.5e-11 px, 10^-5 of it). An event
///              whose value lies between samples is counted (between_samples), not judged.
/// Loops with effects (closed_loop/effects.h, experiment/events.h): f jumps at an event (and V
///   too, at a payload event), so no window of balance, derivative or monotone straddles one:
///   samples whose `segment` block differs have an event between them. Such windows are counted
///   (CheckResult::across_events) and skipped, with their two neighbours for balance and
///   derivative (their error estimates would borrow the jump). Re-integration starts from the
///   stored held inputs of its window. A loop outside the theory (a sampled camera, a held torque:
///   Model::outside_theory) is verified all the same, but its theorem's checks (identity, rate,
///   margin, monotone: CheckResult::theorem) are reported, not failed: the run is at best
///   `not judged` (Outcome), never a pass, and its robustness figures stand in the verdict's
///   place; balance, derivative, logged, segments, held and complete hold for any loop and still
///   fail. Since the segments are checked against the schedule, a file cannot choose the windows
///   that are skipped.
/// Counts: every check says what it judged (CheckResult::judged). A run whose checks did not all
/// judge something is not judged, never a pass (a run of two samples has no balance window; a
/// 60 Hz camera sampled at 60 Hz has every window across an event).
/// A run made by another controller (a flipped sign, say) breaks balance and derivative even
/// where V happens to decrease; a doctored sample breaks balance and derivative around it.

#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"

namespace atc::analysis {

/// The checks, in report order (CheckNames()). A check is addressed by this enum or by its name,
/// never by its position in RunVerification::checks. segments and held exist only for a loop
/// with held inputs; complete only for stored data (JudgeCompleteness).
enum class Check { kIdentity, kRate, kMargin, kMonotone, kBalance, kDerivative, kLogged, kSegments, kHeld, kComplete };
/// "identity", "rate", ...: the name in the reports.
const char* CheckName(Check id);

struct CheckResult {
  Check id = Check::kIdentity;
  std::string name;
  bool pass = true;
  long judged = 0;         ///< samples (identity, rate, margin, logged, held), sample pairs (monotone),
                           ///< windows (balance, derivative), sample intervals and sample 0 (segments),
                           ///< runs (complete) that the check judged
  long violations = 0;     ///< of those, the ones that fail
  long unresolved = 0;     ///< windows skipped by the resolution guard (balance and derivative)
  long reintegrated = 0;   ///< windows that failed the quadrature test and passed re-integration
                           ///< (segments: intervals whose kinks a re-integration counted)
  long across_events = 0;  ///< windows (monotone: sample pairs) with an event inside, not judged
  long between_samples = 0;  ///< held: events whose value cannot be recomputed from a sample, not judged
  /// A check of the theorem (identity, rate, margin, monotone): outside the theory it is reported,
  /// not failed.
  bool theorem = false;
  double worst = 0.0;      ///< the check's worst value (see worst_what)
  double t_worst = 0.0;    ///< time of the worst sample
  std::string worst_what;  ///< what `worst` measures
  /// The worst value over the check's own tolerance, where the check has one (1 = at the
  /// tolerance, above 1 fails): identity, balance, derivative, logged, held; NaN for the others
  /// (rate, margin: a sign with a rounding allowance; monotone: a rise of V; segments and
  /// complete: counts).
  double ratio = std::numeric_limits<double>::quiet_NaN();
  /// Nothing judged: no verdict rests on it.
  bool judged_nothing() const { return judged == 0; }
};

/// A run's verdict (RunVerification::outcome):
///   fail        a check failed that counts: any check within the theory; outside it, the checks
///               that hold for any loop (balance, derivative, logged, segments, held, complete);
///   not_judged  no check that counts failed, and the run is outside the theory (its theorem's
///               checks are only reported: the robustness figures stand in their place), or some
///               check judged nothing (e.g. every window of balance across events);
///   pass        every check judged something and held, within the theory.
/// "pass" is never given to a run whose checks did not all judge something.
enum class Outcome { kPass, kFail, kNotJudged };
/// "pass", "fail", "not_judged".
const char* OutcomeName(Outcome o);

struct RunVerification {
  int samples = 0;  ///< samples analysed (up to the stop of the run)
  std::vector<CheckResult> checks;
  experiment::RunSummary stats;      ///< the figures of merit, recomputed from the states
  double max_V_increase_rel = 0.0;   ///< max_k (V_k+1 - V_k) / V_0
  double worst_identity_rel = 0.0;
  double max_V_rate = 0.0;           ///< max_k V'_k by AD (what can reveal a violation)
  /// The model is outside the theory (sampling, latency, noise, a held torque): the theorem's
  /// checks are reported, never failed, and the run is at best not judged.
  bool outside_theory = false;
  /// Whether a failure of c fails the run: not a theorem check of a run outside the theory.
  bool counts(const CheckResult& c) const { return !(outside_theory && c.theorem); }
  /// Some check that counts failed.
  bool failed() const;
  Outcome outcome() const;
  bool pass() const { return outcome() == Outcome::kPass; }
  /// Why a run is not judged ("outside the theory", "balance, derivative judged nothing"); "" otherwise.
  std::string not_judged_reason() const;
  const CheckResult& check(const std::string& name) const;
  const CheckResult& check(Check id) const;
  CheckResult& check(Check id);
  /// The check, or nullptr if the run has none of that kind (segments, held, complete).
  const CheckResult* find(Check id) const;
};

/// Number of leading samples (of the first n) of log with a finite state (the rest is NaN padding).
int FiniteSamples(const experiment::SampleLog& log, size_t n);

/// Verifies one stored run of configuration cfg (its own, drawn configuration for a sweep).
RunVerification VerifyRun(const experiment::Config& cfg, const std::vector<double>& time,
                          const experiment::SampleLog& log);
/// The same with the model already made (experiment::MakeModel(cfg)).
RunVerification VerifyRun(const experiment::Config& cfg, const closed_loop::Model& model,
                          const std::vector<double>& time, const experiment::SampleLog& log);

/// Samples a stored run must hold, by its /runs row: all of them if it finished ok, else those
/// before t_end (where it stopped).
int ImpliedSamples(const std::vector<double>& time, bool ok, double t_end);

/// Adds the check "complete" to v (atc analyze, on stored data): it fails if fewer samples were
/// analysable (finite, with a finite V) than `implied`, or none at all. Without it a NaN written
/// into a run, or a trajectory of NaN, made the samples after it (or all) unjudged: a pass.
void JudgeCompleteness(int implied, RunVerification* v);

/// The verdict of one run as the run's records carry it (experiment::RunVerdict, beside
/// experiment::RunSummary: /runs, the summaries of atc run and atc sweep; it lives in the
/// experiment layer so that io, which stores it, includes no analysis header). Made by analysis
/// (Judge, VerifyResult); the callers store it.
using Verdict = experiment::RunVerdict;
using experiment::StoredState;

/// The verdict of a verification.
Verdict Judge(const RunVerification& v);
/// Verifies a finished simulation of `plan`, as the simulator left it (its CertifiedSamples if
/// output.verify was on: see the header), with the plan's model (not made again), and returns
/// its verdict; the figures of merit are not recomputed. A run with no usable sample (stopped at
/// t = 0) is not judged.
Verdict VerifyResult(const experiment::RunPlan& plan, const experiment::RunResult& result);
/// The same verification in full, as `atc analyze` reports a run (the Python atc.run's verdict):
/// the checks of VerifyResult from the same recorded samples, then `complete` against the run's
/// own status and t_end (JudgeCompleteness), and the figures of merit the run computed
/// (result.summary) as its stats.
RunVerification VerifyResultInFull(const experiment::RunPlan& plan, const experiment::RunResult& result);

/// The robustness figures of a loop with effects, by name (lyapunov/effects_model.h
/// kRobustnessFigures, in the same order: experiment/run_result.h).
using experiment::RobustnessFigureNames;
/// Those that stand in a not-judged run's verdict (the first three): name, and what they measure.
const std::vector<std::pair<std::string, std::string>>& VerdictRobustnessFigures();

/// Names of the checks of the ideal loop's runs, in report order (without complete).
const std::vector<std::string>& CheckNames();

}  // namespace atc::analysis
