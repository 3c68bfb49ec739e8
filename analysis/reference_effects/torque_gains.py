#!/usr/bin/python3
"""Part 1: Yih & Wu gains for actuator limits tau_max = (60, 30) N m on the paper's tracking run.

Usage:
    torque_gains.py run KP KV ALPHA LAM GD GK [--tmax 60 30] [--tf 10] [--max-step 1e-3]
    torque_gains.py paper            # paper's gains under 60/30 (stop on singular J^)
    torque_gains.py search           # coarse grid search (documented in torque_gains.md)
    torque_gains.py mc KP KV ALPHA LAM GD GK [--n 20]   # random initial estimates U(0.8,1.2)
    torque_gains.py figs KP KV ALPHA LAM GD GK           # figures for torque_gains.md

Integration: scipy solve_ivp LSODA, rtol = atol = 1e-8, with max_step (default 1 ms) so that
the step size cannot jump across a kink of the clamp; the kinks are not located exactly
(see torque_gains.md for the max_step sensitivity check).  Stops (terminal events): |det J^| <
1e-3 |det J(q0)| and |q'| > 1000 rad/s.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

import effects_core as EC
from reference_closed_loop import IQ, IQD, IXH, ITD, ITK, Params, camera, desired, jac

PAPER = dict(kp=1.0, kv=0.1, alpha=10.0, lam=4.0, gd=0.5, gk=100.0)


def make_params(kp, kv, alpha, lam, gd, gk, td0=None, tk0=None):
    P = Params(kp=kp, kv=kv, alpha=alpha, lam=lam,
               gamma_d=np.broadcast_to(np.asarray(gd, float), (5,)).copy(),
               gamma_k=np.broadcast_to(np.asarray(gk, float), (4,)).copy())
    if td0 is not None:
        P = dataclasses.replace(P, theta_d_hat0=np.asarray(td0, float))
    if tk0 is not None:
        P = dataclasses.replace(P, theta_k_hat0=np.asarray(tk0, float))
    return P


def condition26(P):
    return P.lam * P.kv < 4 and P.alpha > P.lam * P.kp / (4 - P.lam * P.kv)


def run(P, tmax=(60.0, 30.0), tf=10.0, max_step=1e-3, method="LSODA", rate=1000,
        keep=False):
    E = EC.Effects(tau_max=None if tmax is None else np.asarray(tmax, float))
    z0 = R_initial(P)
    te = np.linspace(0, tf, int(round(tf * rate)) + 1)
    w = time.perf_counter()
    sol, reason = EC.integrate(P, E, 0.0, tf, z0, method=method, max_step=max_step,
                               t_eval=te)
    wall = time.perf_counter() - w
    t, Z = sol.t, sol.y.T
    if reason is not None and sol.status == 1:
        te_ = [x for x in sol.t_events if len(x)][0][0]
        ze_ = [y for y in sol.y_events if len(y)][0][0]
        t = np.append(t, te_)
        Z = np.vstack([Z, ze_])
    dref = EC.det_ref(P)
    err = np.empty(len(t)); tau = np.empty((len(t), 2)); det = np.empty(len(t))
    for i, (ti, zi) in enumerate(zip(t, Z)):
        err[i] = np.linalg.norm(camera(zi[IQ], P) - desired(ti, P)[0])
        tc, _, _, _, c = EC.controller(ti, zi, P)
        tau[i] = tc
        det[i] = abs(c["det"]) / dref
    sat = np.any(np.abs(tau) > np.asarray(tmax), axis=1) if tmax is not None else np.zeros(len(t), bool)
    last = t >= t[-1] - 1.0
    satidx = np.nonzero(sat)[0]
    out = dict(
        gains=dict(kp=P.kp, kv=P.kv, alpha=P.alpha, lam=P.lam,
                   gamma_d=list(P.gamma_d), gamma_k=list(P.gamma_k)),
        cond26=bool(condition26(P)),
        t_end=float(t[-1]), stop=reason, nfev=int(sol.nfev), wall=wall,
        err_final=float(err[-1]), ult_bound=float(np.max(err[last])),
        sat_frac=float(np.mean(sat)), last_sat_t=float(t[satidx[-1]]) if len(satidx) else None,
        peak_tau=[float(v) for v in np.max(np.abs(tau), axis=0)],
        min_det_ratio=float(np.min(det)),
        tk_relerr=float(np.linalg.norm(Z[-1, ITK] - P.theta_k) / np.linalg.norm(P.theta_k)),
        td_relerr=float(np.linalg.norm(Z[-1, ITD] - P.theta_d) / np.linalg.norm(P.theta_d)),
        tk_final=[float(v) for v in Z[-1, ITK]], td_final=[float(v) for v in Z[-1, ITD]],
    )
    if keep:
        out["_t"], out["_Z"], out["_err"], out["_tau"], out["_det"] = t, Z, err, tau, det
    return out


def R_initial(P):
    import reference_closed_loop as R
    return R.initial_state(P)


def fmt(o):
    return ("cond26 %s t_end %.3f stop %s | err_f %.3g ult %.3g px | sat %.3f (last %s) | "
            "peak tau %.3g %.3g | min det %.3g | tk err %.3g td err %.3g | nfev %d %.1fs" % (
                o["cond26"], o["t_end"], o["stop"], o["err_final"], o["ult_bound"],
                o["sat_frac"], None if o["last_sat_t"] is None else "%.2f" % o["last_sat_t"],
                o["peak_tau"][0], o["peak_tau"][1], o["min_det_ratio"], o["tk_relerr"],
                o["td_relerr"], o["nfev"], o["wall"]))


def mc(gains, n=20, seed=2026, tmax=(60.0, 30.0), tf=10.0):
    rng = np.random.default_rng(seed)
    P0 = Params()
    res = []
    for i in range(n):
        td0 = P0.theta_d * rng.uniform(0.8, 1.2, 5)
        tk0 = P0.theta_k * rng.uniform(0.8, 1.2, 4)
        P = make_params(*gains, td0=td0, tk0=tk0)
        o = run(P, tmax, tf)
        ok = o["stop"] is None and o["ult_bound"] < 5.0
        o.update(ok=ok, td0=list(td0), tk0=list(tk0))
        print("%2d ok=%d %s" % (i, ok, fmt(o)), flush=True)
        res.append(o)
    frac = np.mean([o["ok"] for o in res])
    print("success fraction %.2f" % frac)
    return res, frac


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd")
    ap.add_argument("g", nargs="*", type=float)
    ap.add_argument("--tmax", nargs=2, type=float, default=[60.0, 30.0])
    ap.add_argument("--tf", type=float, default=10.0)
    ap.add_argument("--max-step", type=float, default=1e-3)
    ap.add_argument("--method", default="LSODA")
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.cmd == "run":
        P = make_params(*a.g)
        o = run(P, a.tmax, a.tf, a.max_step, a.method)
        print(fmt(o))
        if a.json:
            json.dump(o, open(a.json, "w"), indent=1)
    elif a.cmd == "paper":
        P = make_params(**PAPER)
        o = run(P, a.tmax, a.tf, a.max_step, a.method)
        print(fmt(o))
        if a.json:
            json.dump(o, open(a.json, "w"), indent=1)
    elif a.cmd == "mc":
        res, frac = mc(a.g, a.n, tmax=a.tmax, tf=a.tf)
        if a.json:
            json.dump(dict(gains=a.g, success_fraction=frac, runs=res), open(a.json, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
