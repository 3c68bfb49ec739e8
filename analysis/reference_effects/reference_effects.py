#!/usr/bin/python3
"""Independent reference numbers for the C++ effects (docs/effects.md).

Runs the paper's tracking run (paper's gains, estimates, q(0) = [pi/4, -pi/4], x~(0) = 0) for
t_final = 2 s (0.2 s for (g)) under one effect at a time and writes reference_effects.json:
for each scenario t_end, stop reason (or null), final |x - x_d| (px, true image position),
V at t_end (paper's (18) with the TRUE parameters -- payload-aware in (b) -- and the TRUE x(q)
in x~ = x - x^), and the final theta_k^.

Stops (terminal events, checked inside every integration piece):
    |det J^| < 1e-3 |det J(q0, theta_k)|  (= 169.7 px^2/rad^2)   and   |q'| > 1000 rad/s.

Scenarios and conventions (exactly those of the brief):
 ideal  no effect (baseline, for cross-checking the machinery)
 (a) friction  tau_f = b o q' + c o tanh(q'/0.01), b = (2, 1) N m s/rad, c = (1, 0.5) N m;
     plant M q'' + C q' + G = tau - tau_f.
 (b) payload 0.5 kg point mass at the tip from t = 1 s: true theta_d += m_p [l1^2 + l2^2, l2^2,
     l1 l2, l1, l2]; the controller does not know.  Integrated in two pieces [0, 1], [1, 2].
 (c) torque clamp tau_applied = clip(tau, -(600, 300), (600, 300)); the adaptation laws are
     unchanged.  The clamp's kinks are not located; the step is bounded by max_step (1e-4 s).
 (d) camera 1000 Hz, latency 1 ms, naive innovation: frame k captured at t_k = k/1000,
     x_meas_k = x(q(t_k)), delivered at t_k + L and held until the next delivery; before the first
     delivery frame 0 is held as if delivered at t = 0.  x~ = x_held - x^(t) wherever x is used.
 (e) as (d) with the delay-matched innovation x~ = x_held - x^(t_k) (x^ stored at capture).
 (f) zero-order hold of the torque at 1 kHz: tau_j = tau(t_j, z(t_j)) (continuous, exact camera)
     is applied on [t_j, t_{j+1}); the observer (14) and the adaptation laws (12)-(13) keep
     running continuously with the current state (only the torque is held).
 (g) camera 60 Hz, no latency, naive innovation, t_final = 0.2 s.
For (d)-(g) the integration is piecewise between events (capture / delivery / torque update
instants), restarting solve_ivp at each event; the held inputs are constant inside a piece.
At an event instant the capture is processed first, then deliveries (with L = 0, frame k is
in use from t_k on).

Integrator: scipy solve_ivp LSODA, rtol = atol = 1e-8 (all states), max_step 1e-3 s
(1e-4 s in (c)).

Usage: reference_effects.py [--only a,b,...] [--out reference_effects.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import effects_core as EC
import reference_closed_loop as R
from reference_closed_loop import IQ, IXH, ITK, Params, camera, desired

RTOL = ATOL = 1e-8
METHOD = "LSODA"


def summary(name, P, E, t, z, reason, extra=None, wall=0.0, nfev=0):
    x = camera(z[IQ], P)
    o = dict(scenario=name, t_end=float(t), stop=reason,
             err_final_px=float(np.linalg.norm(x - desired(t, P)[0])),
             V_end=float(EC.lyapunov_true(t, z, P, E)),
             theta_k_hat_end=[float(v) for v in z[ITK]],
             x_tilde_true_end=float(np.linalg.norm(x - z[IXH])),
             nfev=int(nfev), wall_s=round(wall, 2))
    if extra:
        o.update(extra)
    return o


def continuous(name, P, E, tf, pieces=None, max_step=1e-3):
    """Integrate without sampled inputs; pieces = interior restart times (e.g. payload on)."""
    w = time.perf_counter()
    z = R.initial_state(P)
    bounds = [0.0] + list(pieces or []) + [tf]
    nfev = 0
    reason = None
    t = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        sol, reason = EC.integrate(P, E, a, b, z, METHOD, RTOL, ATOL, max_step=max_step)
        nfev += sol.nfev
        t, z = sol.t[-1], sol.y[:, -1]
        if reason:
            break
    return summary(name, P, E, t, z, reason, wall=time.perf_counter() - w, nfev=nfev)


def sampled(name, P, E, tf, fps=None, latency=0.0, matched=False, torque_hz=None,
            max_step=1e-3):
    """Piecewise integration with a held camera measurement and/or a held torque."""
    w = time.perf_counter()
    z = R.initial_state(P)
    ev = []          # (time, kind, index)
    if fps is not None:
        k = 0
        while k / fps <= tf + 1e-12:
            ev.append((k / fps, 0, k))                    # capture (processed first)
            if latency > 0 and k / fps + latency <= tf + 1e-12:
                ev.append((k / fps + latency, 1, k))      # delivery
            k += 1
    if torque_hz is not None:
        j = 0
        while j / torque_hz <= tf + 1e-12:
            ev.append((j / torque_hz, 2, j))
            j += 1
    ev.append((tf, 3, 0))
    ev.sort(key=lambda e: (round(e[0], 12), e[1]))
    frames = {}      # k -> (x_meas, x_hat at capture)
    held = None      # (x_meas, x_hat_at_capture)
    tau_hold = None
    nfev = 0
    t = 0.0
    reason = None
    i = 0
    n = len(ev)
    while i < n:
        te = ev[i][0]
        # advance to the event time
        if te > t + 1e-13:
            extra = {}
            if held is not None:
                extra["x_meas"] = held[0]
                if matched:
                    extra["x_hat_ref"] = held[1]
            if tau_hold is not None:
                extra["tau_hold"] = tau_hold
            sol, reason = EC.integrate(P, E, t, te, z, METHOD, RTOL, ATOL,
                                       max_step=max_step, extra=extra)
            nfev += sol.nfev
            t, z = sol.t[-1], sol.y[:, -1]
            if reason:
                break
            t = te
        # process every event at this instant (captures, then deliveries, then torque)
        while i < n and abs(ev[i][0] - te) < 1e-12:
            _, kind, k = ev[i]
            if kind == 0:
                frames[k] = (camera(z[IQ], P), z[IXH].copy())
                if latency == 0 or k == 0 and held is None:
                    # L = 0: delivered at capture; frame 0 is held from t = 0 before any delivery
                    held = frames[k]
            elif kind == 1:
                held = frames.pop(k)
            elif kind == 2:
                kw = {}
                if held is not None:
                    kw["x_meas"] = held[0]
                    if matched:
                        kw["x_hat_ref"] = held[1]
                tau_hold = EC.controller(t, z, P, **kw)[0]
            i += 1
    return summary(name, P, E, t, z, reason, wall=time.perf_counter() - w, nfev=nfev,
                   extra=dict(fps=fps, latency_s=latency, matched=matched,
                              torque_hz=torque_hz))


SCEN = {
    "ideal": lambda P: continuous("ideal", P, EC.Effects(), 2.0),
    "a": lambda P: continuous("a_friction", P, EC.Effects(visc=np.array([2.0, 1.0]),
                                                          coul=np.array([1.0, 0.5]),
                                                          coul_eps=0.01), 2.0),
    "b": lambda P: continuous("b_payload", P, EC.Effects(payload_m=0.5, payload_t=1.0), 2.0,
                              pieces=[1.0]),
    "c": lambda P: continuous("c_torque_limit_600_300", P,
                              EC.Effects(tau_max=np.array([600.0, 300.0])), 2.0,
                              max_step=1e-4),
    "f": lambda P: sampled("f_torque_zoh_1kHz", P, EC.Effects(), 2.0, torque_hz=1000.0),
    "d": lambda P: sampled("d_camera_1kHz_1ms_naive", P, EC.Effects(), 2.0, fps=1000.0,
                           latency=1e-3),
    "e": lambda P: sampled("e_camera_1kHz_1ms_matched", P, EC.Effects(), 2.0, fps=1000.0,
                           latency=1e-3, matched=True),
    "g": lambda P: sampled("g_camera_60Hz_naive", P, EC.Effects(), 0.2, fps=60.0),
}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="ideal,a,b,c,f,d,e,g")
    ap.add_argument("--out", default="reference_effects.json")
    a = ap.parse_args(argv)
    P = Params()   # paper's gains and estimates
    try:
        res = json.load(open(a.out))
    except (OSError, ValueError):
        res = {}
    for key in a.only.split(","):
        o = SCEN[key](P)
        print(json.dumps(o), flush=True)
        res[key] = o
        res["_conventions"] = __doc__
        json.dump(res, open(a.out, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
