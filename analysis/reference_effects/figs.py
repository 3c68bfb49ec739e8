#!/usr/bin/python3
"""Figures for torque_gains.md: chosen gain set and the paper's gains under 60/30 N m."""
import sys, json
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torque_gains as T
from reference_closed_loop import ITK, ITD

g = [float(v) for v in sys.argv[1:7]]
tmax = np.array([60.0, 30.0])
runs = {"chosen": T.run(T.make_params(*g), tmax, 10.0, keep=True),
        "paper": T.run(T.make_params(**T.PAPER), tmax, 2.0, keep=True)}
for name, o in runs.items():
    t, Z, err, tau, det = o["_t"], o["_Z"], o["_err"], o["_tau"], o["_det"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    ax[0, 0].semilogy(t, err); ax[0, 0].set_ylabel("|x - x_d| (px)"); ax[0, 0].grid(True, which="both")
    for i, c in enumerate("br"):
        ax[0, 1].plot(t, tau[:, i], c, lw=0.8, label="tau_cmd %d" % (i + 1))
        ax[0, 1].plot(t, np.clip(tau[:, i], -tmax[i], tmax[i]), c + "--", lw=1.2, label="tau_applied %d" % (i + 1))
    lim = 4 * tmax[0]
    ax[0, 1].set_ylim(-lim, lim); ax[0, 1].set_ylabel("torque (N m), cmd clipped to +-%g in view" % lim)
    ax[0, 1].legend(fontsize=7); ax[0, 1].grid(True)
    ax[1, 0].semilogy(t, det); ax[1, 0].set_ylabel("|det J^| / |det J(q0)|"); ax[1, 0].grid(True, which="both")
    tk = Z[:, ITK] / T.Params().theta_k
    td = Z[:, ITD] / T.Params().theta_d
    for i in range(4):
        ax[1, 1].plot(t, tk[:, i], label="k%d^/k%d" % (i + 1, i + 1))
    for i in range(5):
        ax[1, 1].plot(t, td[:, i], ":", label="t%d^/t%d" % (i + 1, i + 1))
    ax[1, 1].set_ylim(-1, 3); ax[1, 1].legend(fontsize=6, ncol=3); ax[1, 1].grid(True)
    ax[1, 1].set_ylabel("estimate / truth")
    for a in ax.flat:
        a.set_xlabel("t (s)")
    gg = o["gains"]
    fig.suptitle("%s gains kp=%g kv=%g alpha=%g lambda=%g Gd=%g Gk=%g, tau_max 60/30: %s" % (
        name, gg["kp"], gg["kv"], gg["alpha"], gg["lam"], gg["gamma_d"][0], gg["gamma_k"][0],
        "stop t=%.3f s (%s)" % (o["t_end"], o["stop"]) if o["stop"] else "ult. bound %.2f px" % o["ult_bound"]),
        fontsize=9)
    fig.tight_layout()
    fig.savefig("fig_%s_60_30.png" % name, dpi=90)
    summ = {k: v for k, v in o.items() if not k.startswith("_")}
    json.dump(summ, open("result_%s_60_30.json" % name, "w"), indent=1)
    print(name, T.fmt(o))
