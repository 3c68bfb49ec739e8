#pragma once
/// @file
/// Layer 7 (experiment): the plan of one run, made once, and the one way it goes.
///
///   Config ──MakeRunPlan──> RunPlan ──Simulator::Run──> RunResult ──analysis::VerifyResult──> RunVerdict
///   (validated once; the model made once)    (experiment)                (analysis)
///                                        └───────── io::RunFileWriter stores plan, result, verdict ─┘
///
/// A RunPlan is everything a run needs that does not change while it runs: the validated
/// configuration, its closed_loop::Model (made once, by the validation, and then only read: by
/// the simulator, the verifier and the file writer), the solver options for the model's blocks and
/// the sample times. `atc run`, `atc run --from`, every run of `atc sweep` (one plan per run: a
/// sweep's runs differ in their drawn configuration, so in their model) and the commands and
/// bindings to come make a plan and pass it down; nothing below the caller makes the model again.
/// A caller outside the CLI (a Python module) needs this header, experiment/simulation.h and
/// analysis/verification.h only: the plan never touches io.
///
/// The model is const and held by shared_ptr: several results may refer to one plan's model,
/// and the simulator keeps it alive for Simulator::model() after the plan is gone.

#include <memory>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/experiment/run_result.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::experiment {

struct RunPlan {
  Config config;                                    ///< validated (Validate)
  std::shared_ptr<const closed_loop::Model> model;  ///< MakeModel(config), made once
  solver::SolverOptions solver;                     ///< MakeSolverOptions(config, *model)
  std::vector<double> time;                         ///< SampleTimes(config)
};

/// Validates cfg (ConfigError naming the key, as Validate) and makes its plan. The model is the
/// one the validation made: one MakeModel per plan.
RunPlan MakeRunPlan(const Config& cfg);
/// The plan of a configuration that is already valid (tests, benchmarks, a re-simulation of a
/// stored run that was validated when it was read): no checks, one MakeModel.
RunPlan MakeRunPlanOfValidated(const Config& cfg);

/// The solver options of cfg for model's blocks (the held inputs of a loop with effects are not
/// integrated, so they have no tolerance).
/// With the event rate solver.method = auto reads, and with auto its stiffness estimate.
solver::SolverOptions MakeSolverOptions(const Config& cfg, const closed_loop::Model& model);
/// The held-input updates per second that stop and restart the integrator (camera deliveries,
/// torque ticks; 0 for a loop without held inputs): SolverOptions::event_rate_hz (issue 27).
double DeclaredEventRate(const Config& cfg, const closed_loop::Model& model);
/// solver.method = auto's stiffness estimate (SolverOptions::stiffness_hz): the spectral radius of
/// the Jacobian at t = 0 of cfg's loop with its torque limits lifted. A run that starts
/// saturated (the torque-limited gains do) has the law's feedback, and so its fast mode, cut off
/// at t = 0; unsaturated it is the stiffest the loop gets. A held torque stays held: within its
/// segments the integrator never sees the law's feedback. It makes that other model (the plan's
/// own is not it), once per plan and only for auto with events.
double StiffnessEstimate(const Config& cfg);

}  // namespace atc::experiment
