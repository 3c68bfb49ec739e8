#!/usr/bin/python3
"""Closed loop of Yih & Wu (2020) with non-ideal effects, built on the independent
reference analysis/reference_closed_loop.py (imported from there; its plant, camera,
regressors and Lyapunov function are reused unchanged).

Effects (all off by default), see docs/effects.md:
    tau_max      (2,)  actuator clamp: tau_applied = clip(tau_cmd, -tau_max, tau_max);
                       the adaptation laws (12)-(14) are unchanged (they never see the clamp)
    visc, coul   (2,)  friction tau_f = visc*q' + coul*tanh(q'/coul_eps); plant
                       M q'' + C q' + G = tau_applied - tau_f
    payload_m, payload_t   point mass at the tip from t = payload_t: the TRUE theta_d becomes
                       theta_d + m [l1^2 + l2^2, l2^2, l1 l2, l1, l2]  (controller unaware)
Sampled effects (piecewise integration between events) live in reference_effects.py:
    x_held  measured image position replacing x in x~ = x - x^   (4)
    x_hat_ref  x^ used in the innovation (delay-matched variant), default x^(t)
    tau_hold   a torque held constant (zero-order hold) instead of the continuous law
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import os
import sys

import numpy as np

# analysis/reference_closed_loop.py, the independent implementation of the ideal loops.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import reference_closed_loop as R
from reference_closed_loop import (IQ, IQD, IXH, ITD, ITK, NSTATE, Params, camera,
                                   coriolis, desired, gravity, inertia, jac, jac_dq, Y_k,
                                   Y_r)


@dataclass
class Effects:
    tau_max: np.ndarray | None = None
    visc: np.ndarray | None = None
    coul: np.ndarray | None = None
    coul_eps: float = 0.01
    payload_m: float = 0.0
    payload_t: float = np.inf


def true_theta_d(t, P: Params, E: Effects):
    td = P.theta_d
    if E.payload_m and t >= E.payload_t:
        l1, l2 = P.l1, P.l2
        td = td + E.payload_m * np.array([l1 ** 2 + l2 ** 2, l2 ** 2, l1 * l2, l1, l2])
    return td


def controller(t, z, P: Params, x_meas=None, x_hat_ref=None):
    """Controller signals at (t, z).  x_meas: the measurement used in x~ (default the
    true x(q)); x_hat_ref: the observer value the measurement is compared with
    (default x^(t), i.e. the state's x^).  Returns (tau_cmd, xhd, tdhd, tkhd, extras)."""
    q, qd, xh = z[IQ], z[IQD], z[IXH]
    tdh, tkh = z[ITD], z[ITK]
    xd, xdd, xddd = desired(t, P)
    x = camera(q, P) if x_meas is None else x_meas
    xt = x - (xh if x_hat_ref is None else x_hat_ref)      # (4)
    ex = xh - xd                                            # (5)
    Jh = jac(q, tkh)
    xhd = Jh @ qd + P.lam * xt                              # (14)
    ev = xhd - xdd                                          # (6)
    tkhd = P.gamma_k * (Y_k(q, qd).T @ xt)                  # (13)
    d1, d2 = jac_dq(q, tkh)
    Jhd = d1 * qd[0] + d2 * qd[1] + jac(q, tkhd)
    u = xdd - P.alpha * ex
    qrd = np.linalg.solve(Jh, u)                            # (7)
    qrdd = np.linalg.solve(Jh, xddd - P.alpha * ev - Jhd @ qrd)   # (8)
    s = qd - qrd                                            # (9)
    Yr = Y_r(q, qd, qrd, qrdd, P.g)
    tau = -Jh.T @ (P.kv * ev + P.kp * ex) + Yr @ tdh        # (11)
    tdhd = -P.gamma_d * (Yr.T @ s)                          # (12)
    detJ = Jh[0, 0] * Jh[1, 1] - Jh[0, 1] * Jh[1, 0]
    return tau, xhd, tdhd, tkhd, dict(s=s, e_x=ex, x_tilde=xt, det=detJ)


def applied_torque(tau_cmd, E: Effects):
    if E.tau_max is None:
        return tau_cmd
    return np.clip(tau_cmd, -E.tau_max, E.tau_max)


def plant_accel(t, q, qd, tau_app, P: Params, E: Effects):
    td = true_theta_d(t, P, E)
    rhs = tau_app - coriolis(q, qd, td) @ qd - gravity(q, td, P.g)
    if E.visc is not None:
        rhs = rhs - E.visc * qd
    if E.coul is not None:
        rhs = rhs - E.coul * np.tanh(qd / E.coul_eps)
    return np.linalg.solve(inertia(q, td), rhs)


def rhs(t, z, P: Params, E: Effects, x_meas=None, x_hat_ref=None, tau_hold=None):
    tau, xhd, tdhd, tkhd, _ = controller(t, z, P, x_meas, x_hat_ref)
    if tau_hold is not None:
        tau = tau_hold
    dz = np.empty(NSTATE)
    dz[IQ] = z[IQD]
    dz[IQD] = plant_accel(t, z[IQ], z[IQD], applied_torque(tau, E), P, E)
    dz[IXH] = xhd
    dz[ITD] = tdhd
    dz[ITK] = tkhd
    return dz


def det_ref(P: Params):
    """|det J(q0, theta_k)| (true theta_k) -- the reference for the singularity stop."""
    return abs(np.linalg.det(jac(P.q0, P.theta_k)))


def lyapunov_true(t, z, P: Params, E: Effects):
    """V (18) with the true parameters (payload-aware theta_d, true x(q) in x~)."""
    _, _, _, _, c = controller(t, z, P)
    s, ex, xt = c["s"], c["e_x"], c["x_tilde"]
    td = true_theta_d(t, P, E)
    M = inertia(z[IQ], td)
    tdt = z[ITD] - td
    tkt = z[ITK] - P.theta_k
    return (0.5 * s @ M @ s + 0.5 * (P.kp + P.alpha * P.kv) * ex @ ex
            + 0.5 * np.sum(tdt ** 2 / P.gamma_d) + 0.5 * np.sum(tkt ** 2 / P.gamma_k)
            + 0.5 * xt @ xt)


def make_events(P: Params, det_frac=1e-3, qd_max=1e3):
    dref = det_ref(P)

    def ev_det(t, z, *a):
        Jh = jac(z[IQ], z[ITK])
        return abs(Jh[0, 0] * Jh[1, 1] - Jh[0, 1] * Jh[1, 0]) - det_frac * dref
    ev_det.terminal = True

    def ev_qd(t, z, *a):
        return qd_max - np.max(np.abs(z[IQD]))
    ev_qd.terminal = True
    return [ev_det, ev_qd]


def integrate(P: Params, E: Effects, t0, t1, z0, method="LSODA", rtol=1e-8, atol=1e-8,
              max_step=np.inf, t_eval=None, extra=None, events=True):
    """One solve_ivp call; returns (sol, stop_reason or None)."""
    from scipy.integrate import solve_ivp
    extra = extra or {}
    f = lambda t, z: rhs(t, z, P, E, **extra)
    evs = make_events(P) if events else None
    sol = solve_ivp(f, (t0, t1), z0, method=method, rtol=rtol, atol=atol,
                    max_step=max_step, t_eval=t_eval, events=evs)
    reason = None
    if sol.status == 1:
        if len(sol.t_events[0]):
            reason = "singular J^ (|det J^| < 1e-3 |det J(q0)|)"
        elif len(sol.t_events[1]):
            reason = "|q'| > 1000 rad/s"
    elif sol.status < 0:
        reason = "integrator failure: " + sol.message
    return sol, reason
