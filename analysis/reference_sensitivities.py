#!/usr/bin/python3
"""Independent reference gradients of atc's costs (atc sens): central differences of the
independent Python implementations of the closed loop, Richardson-extrapolated.

The loop is reference_closed_loop.py's (yih_wu_2020, written from the paper's equations alone)
and, with a torque clamp, reference_effects/effects_core.py's (written from the effects'
definitions); nothing is shared with the C++. The costs are integrated as extra states of the
same ODE (SciPy's Radau, error control on every component), from their definitions:

    tracking_ise   int_{cost_from}^T |x - x_d|^2 dt        x = x(q) the true image position
    final_error    |x(T) - x_d(T)|
    effort         int_0^T |tau_applied|^2 dt
    torque_excess  int_0^T sum_j max(0, |tau_cmd,j| - tau_max,j)^2 dt
    det_margin     int_0^T max(0, d0 - |det J(q, theta_k^)| / |det J(q0, theta_k)|)^2 dt

With a clamp, the integration stops at every kink (tau_cmd,j = +-tau_max,j, located by
solve_ivp's events) and restarts there, so that no step straddles one.

A gradient is  g = (4 D(h/2) - D(h)) / 3,  D(h) = (c(p + h) - c(p - h)) / (2 h),  h = step |p|
(an absolute step for p = 0): the truncation error is O(h^4), and the solver's noise is about
rtol |c| / h.

Usage:
    reference_sensitivities.py compute [--scenario ideal|clamp|all] [--t-final T] [--rtol R]
        [--step S] [--params kp,kv,...] [--out FILE.json]
    reference_sensitivities.py compare FILE.json ATC.json [--tol 1e-5]
        compare atc sens --json output with a stored reference (same params and costs)

Parameters: kp kv alpha lambda (controller.*), and the initial estimates theta_k_hat0[i],
theta_d_hat0[i], x_tilde0[i] (atc's initial.theta_k_hat[i] etc.).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "reference_effects"))

import reference_closed_loop as R  # noqa: E402
import effects_core as EC  # noqa: E402

COSTS = ["tracking_ise", "final_error", "effort", "torque_excess", "det_margin"]
NQ = 4  # quadratures: tracking_ise, effort, torque_excess, det_margin

# atc parameter name -> (Params field, index or None)
ATC_NAMES = {
    "controller.kp": ("kp", None), "controller.kv": ("kv", None),
    "controller.alpha": ("alpha", None), "controller.lambda": ("lam", None),
}
for _i in range(4):
    ATC_NAMES["initial.theta_k_hat[%d]" % _i] = ("theta_k_hat0", _i)
for _i in range(5):
    ATC_NAMES["initial.theta_d_hat[%d]" % _i] = ("theta_d_hat0", _i)
for _i in range(2):
    ATC_NAMES["initial.x_tilde[%d]" % _i] = ("x_tilde0", _i)


def get_param(P, name):
    field, i = ATC_NAMES[name]
    v = getattr(P, field)
    return float(v if i is None else v[i])


def set_param(P, name, value):
    field, i = ATC_NAMES[name]
    if i is None:
        return dataclasses.replace(P, **{field: value})
    v = np.array(getattr(P, field), float).copy()
    v[i] = value
    return dataclasses.replace(P, **{field: v})


def augmented_rhs(P, E, cost_from, d0, det0):
    def f(t, y):
        z = y[:R.NSTATE]
        tau_cmd, xhd, tdhd, tkhd, extra = EC.controller(t, z, P)
        tau = EC.applied_torque(tau_cmd, E)
        dz = np.empty(R.NSTATE + NQ)
        dz[R.IQ] = z[R.IQD]
        dz[R.IQD] = EC.plant_accel(t, z[R.IQ], z[R.IQD], tau, P, E)
        dz[R.IXH] = xhd
        dz[R.ITD] = tdhd
        dz[R.ITK] = tkhd
        x = R.camera(z[R.IQ], P)
        e = x - R.desired(t, P)[0]
        dz[R.NSTATE + 0] = e @ e if t >= cost_from else 0.0
        dz[R.NSTATE + 1] = tau @ tau
        excess = 0.0
        if E.tau_max is not None:
            over = np.abs(tau_cmd) - E.tau_max
            excess = float(np.sum(np.where(over > 0, over, 0.0) ** 2))
        dz[R.NSTATE + 2] = excess
        short = d0 - abs(extra["det"]) / det0
        dz[R.NSTATE + 3] = short * short if short > 0 else 0.0
        return dz
    return f


def kink_events(P, E):
    """g = tau_cmd_j - s tau_max_j for j = 0, 1 and s = +1, -1 (terminal)."""
    evs = []
    for j in range(2):
        for s in (1.0, -1.0):
            def g(t, y, j=j, s=s):
                tau_cmd = EC.controller(t, y[:R.NSTATE], P)[0]
                return tau_cmd[j] - s * E.tau_max[j]
            g.terminal = True
            g.direction = 0.0
            evs.append(g)
    return evs


def costs(P, E, t_final, rtol, cost_from=0.0, d0=0.2):
    """The five costs of one run (dict), by Radau with the quadratures as states."""
    from scipy.integrate import solve_ivp
    det0 = abs(np.linalg.det(R.jac(P.q0, P.theta_k)))
    f = augmented_rhs(P, E, cost_from, d0, det0)
    y = np.concatenate([R.initial_state(P), np.zeros(NQ)])
    atol = np.concatenate([R.default_atol(rtol), rtol * 1e-2 * np.ones(NQ)])
    stops = sorted(set([t for t in (cost_from,) if 0.0 < t < t_final] + [t_final]))
    evs = kink_events(P, E) if E.tau_max is not None else None
    t = 0.0
    pieces = 0
    for t_stop in stops:
        while t < t_stop:
            sol = solve_ivp(f, (t, t_stop), y, method="Radau", rtol=rtol, atol=atol, events=evs)
            if sol.status < 0:
                raise RuntimeError("Radau failed: " + sol.message)
            pieces += 1
            t_new, y = sol.t[-1], sol.y[:, -1]
            if sol.status == 1 and evs is not None:
                # A kink: restart there; the crossed function can only cross back next.
                for k, te in enumerate(sol.t_events):
                    if len(te):
                        before = evs[k](t, sol.y[:, 0]) if len(sol.y[0]) else 0.0
                        evs[k].direction = 1.0 if before > 0 else -1.0  # it crossed the other way
                    else:
                        evs[k].direction = 0.0
                if t_new <= t:  # no progress (an event at the start): step past it without events
                    sol = solve_ivp(f, (t, min(t + 1e-9, t_stop)), y, method="Radau", rtol=rtol, atol=atol)
                    t_new, y = sol.t[-1], sol.y[:, -1]
            t = t_new
    z = y[:R.NSTATE]
    e = R.camera(z[R.IQ], P) - R.desired(t_final, P)[0]
    q = y[R.NSTATE:]
    return dict(tracking_ise=float(q[0]), final_error=float(np.linalg.norm(e)), effort=float(q[1]),
                torque_excess=float(q[2]), det_margin=float(q[3]), pieces=pieces)


def gradient(P, E, t_final, rtol, name, step, **kw):
    p = get_param(P, name)
    h = step * (abs(p) if abs(p) >= 1e-3 else 1.0)

    def D(hh):
        up = costs(set_param(P, name, p + hh), E, t_final, rtol, **kw)
        dn = costs(set_param(P, name, p - hh), E, t_final, rtol, **kw)
        return {c: (up[c] - dn[c]) / (2 * hh) for c in COSTS}
    d1, d2 = D(h), D(h / 2)
    return {c: (4 * d2[c] - d1[c]) / 3 for c in COSTS}, {c: d2[c] - d1[c] for c in COSTS}


SCENARIOS = {
    "ideal": dict(effects=EC.Effects(), atc_overrides=[]),
    "clamp": dict(effects=EC.Effects(tau_max=np.array([600.0, 300.0])),
                  atc_overrides=["--actuator.tau_max=600,300"]),
}


def cmd_compute(a):
    params = a.params.split(",")
    for n in params:
        if n not in ATC_NAMES:
            print("reference_sensitivities.py: unknown parameter %r (allowed: %s)" % (n, ", ".join(ATC_NAMES)),
                  file=sys.stderr)
            return 2
    names = list(SCENARIOS) if a.scenario == "all" else [a.scenario]
    out = dict(description="central differences (Richardson) of the independent Python loop, Radau",
               command="analysis/reference_sensitivities.py compute --scenario %s --t-final %g --rtol %g --step %g "
                       "--cost-from %g --d0 %g --params %s" % (a.scenario, a.t_final, a.rtol, a.step, a.cost_from,
                                                               a.d0, a.params),
               t_final=a.t_final, rtol=a.rtol, step=a.step, cost_from=a.cost_from, d0=a.d0,
               params=params, scenarios={})
    for sc in names:
        E = SCENARIOS[sc]["effects"]
        P = R.Params(mode="tracking")
        w = time.perf_counter()
        base = costs(P, E, a.t_final, a.rtol, cost_from=a.cost_from, d0=a.d0)
        grads, spread = {}, {}
        for n in params:
            g, s = gradient(P, E, a.t_final, a.rtol, n, a.step, cost_from=a.cost_from, d0=a.d0)
            grads[n], spread[n] = g, s
            print("%s %s: %s" % (sc, n, " ".join("%s %.10g" % (c, g[c]) for c in COSTS)), flush=True)
        out["scenarios"][sc] = dict(
            atc_overrides=SCENARIOS[sc]["atc_overrides"] + ["--solver.t_final=%g" % a.t_final],
            values={n: get_param(P, n) for n in params},
            costs={c: dict(value=base[c], gradient=[grads[n][c] for n in params],
                           richardson_change=[spread[n][c] for n in params]) for c in COSTS},
            pieces=base["pieces"], wall_s=round(time.perf_counter() - w, 1))
    text = json.dumps(out, indent=1)
    if a.out:
        with open(a.out + ".tmp", "w") as fh:
            fh.write(text + "\n")
        os.replace(a.out + ".tmp", a.out)
    else:
        print(text)
    return 0


def cmd_compare(a):
    """Exit 0 if atc's gradients (atc sens --json) agree with the reference within --tol."""
    ref = json.load(open(a.reference))
    got = json.load(open(a.atc))
    sc = ref["scenarios"][a.scenario]
    worst = 0.0
    bad = []
    for c, entry in got["costs"].items():
        if c not in sc["costs"]:
            continue
        for i, n in enumerate(got["params"]):
            if n not in ref["params"]:
                continue
            gr = sc["costs"][c]["gradient"][ref["params"].index(n)]
            ga = entry["gradient"][i]
            # relative, with a floor of a 1e-6 relative change of the cost per unit relative change of p
            floor = 1e-6 * abs(sc["costs"][c]["value"]) / max(abs(sc["values"][n]), 1.0)
            err = 0.0 if ga == gr else abs(ga - gr) / max(abs(gr), floor)
            worst = max(worst, err)
            flag = err <= a.tol
            print("%-14s %-24s atc %18.11g  reference %18.11g  rel %.2e %s" % (c, n, ga, gr, err, "" if flag else "DISAGREE"))
            if not flag:
                bad.append((c, n))
        vr, va = sc["costs"][c]["value"], entry["value"]
        err = 0.0 if va == vr else abs(va - vr) / max(abs(vr), 1e-300)
        print("%-14s %-24s atc %18.11g  reference %18.11g  rel %.2e (value)" % (c, "", va, vr, err))
    print("worst gradient relative error %.3e (tolerance %.0e)" % (worst, a.tol))
    return 1 if bad else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("compute")
    s.add_argument("--scenario", choices=list(SCENARIOS) + ["all"], default="all")
    s.add_argument("--t-final", type=float, default=1.0)
    s.add_argument("--rtol", type=float, default=1e-11)
    s.add_argument("--step", type=float, default=1e-3)
    s.add_argument("--cost-from", type=float, default=0.0)
    s.add_argument("--d0", type=float, default=0.2)
    s.add_argument("--params", default="controller.kp,controller.kv,controller.alpha,controller.lambda,"
                                         "initial.theta_k_hat[0]")
    s.add_argument("--out", default=None)
    s = sub.add_parser("compare")
    s.add_argument("reference")
    s.add_argument("atc")
    s.add_argument("--scenario", default="ideal")
    s.add_argument("--tol", type=float, default=1e-5)
    a = ap.parse_args(argv)
    return cmd_compute(a) if a.cmd == "compute" else cmd_compare(a)


if __name__ == "__main__":
    sys.exit(main())
