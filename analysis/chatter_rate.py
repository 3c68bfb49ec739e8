#!/usr/bin/python3
"""The hold rate below which a zero-order hold of the torque chatters (issue 27).

Runs `atc run` on a configuration (default experiments/robustness/torque.ini: the torque-limited
gains, limits 60 / 30 N m) once per actuator.rate_hz, with output.rate_hz = the hold rate (so that
every tick is a sample and the chatter figures resolve every tick), and prints per rate the
figures of the loop with effects that detect chatter (lyapunov/effects_model.h):
tau_held_change_median (median |Delta tau_held|_inf over the last second's ticks, N m) and
tau_held_flip_fraction (the fraction of those ticks whose Delta reverses sign on a joint), with
the run's steps, final |x - x_d| and ultimate bound.

    /usr/bin/python3 analysis/chatter_rate.py --atc build/bin/atc [--config FILE]
        [--rates 500,1000,...] [--change-nm 1] [--json OUT.json] [-- --solver.method=bdf ...]

A rate chatters when the median tick-to-tick change is above --change-nm (default 1 N m) and
the flip fraction above 0.5: a period-2 oscillation of the held torque at an amplitude that
matters. The flip fraction alone does not decide it: just above the threshold rate the period-2
mode is barely damped, and the small changes that remain (about 0.03 N m, measured) still
alternate at 40-50 % of the ticks; the chattering rates change by 50 N m and more, so the two
populations lie three orders of magnitude apart. The threshold printed is the interval between
the highest chattering rate and the lowest rate above it that does not.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_RATES = [500, 750, 1000, 1100, 1150, 1200, 1225, 1250, 1275, 1300, 1350, 1400, 1500, 1750, 2000, 2500, 3000]


def figures(path):
    with h5py.File(path, "r") as f:
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["figures/names"][()]]
        values = f["figures/values"][0]
        row = f["runs"][0]
        out = dict(zip(names, (float(v) for v in values)))
        out["status"] = row["status"].decode()
        out["steps"] = int(row["steps"])
        out["wall_time_s"] = float(row["wall_time_s"])
        out["final_position_error"] = float(row["final_position_error"])
        out["method"] = row["method"].decode() if "method" in row.dtype.names else ""
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--atc", default=os.path.join(HERE, "..", "build", "bin", "atc"))
    ap.add_argument("--config", default=os.path.join(HERE, "..", "experiments", "robustness", "torque.ini"))
    ap.add_argument("--rates", default=",".join(str(r) for r in DEFAULT_RATES))
    ap.add_argument("--json")
    ap.add_argument("--change-nm", type=float, default=1.0,
                    help="median |dtau_held| above which a hold chatters (N m; with flip fraction > 0.5)")
    ap.add_argument("extra", nargs="*", help="more atc run arguments (after --)")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            out = os.path.join(tmp, f"hold_{rate:g}.h5")
            cmd = [args.atc, "run", "--config", args.config, "-o", out, "-q", f"--actuator.rate_hz={rate:g}",
                   f"--output.rate_hz={rate:g}", "--output.verify=false"] + args.extra
            rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if rc.returncode not in (0, 3) or not os.path.exists(out):
                sys.exit(f"atc run at {rate:g} Hz failed ({rc.returncode}): {rc.stderr.strip()}")
            r = figures(out)
            r["rate_hz"] = rate
            rows.append(r)
    print("| hold rate (Hz) | status | median abs(dtau_held) (N m) | flip fraction | chatters | steps | ultimate bound (px) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        flips = r["tau_held_flip_fraction"]
        change = r["tau_held_change_median"]
        r["chatters"] = bool(np.isfinite(flips) and flips > 0.5 and change > args.change_nm)
        print(f"| {r['rate_hz']:g} | {r['status']} | {r['tau_held_change_median']:.3g} | {flips:.3f} | "
              f"{'yes' if r['chatters'] else 'no'} | {r['steps']:,} | {r['ultimate_bound_px']:.3g} |")
    chattering = [r["rate_hz"] for r in rows if r["chatters"]]
    if chattering:
        top = max(chattering)
        above = [r["rate_hz"] for r in rows if r["rate_hz"] > top and not r["chatters"]]
        print(f"\nchatters at and below {top:g} Hz" + (f"; not from {min(above):g} Hz on" if above else ""))
        if any(not r["chatters"] for r in rows if r["rate_hz"] < top):
            print("(not monotone: some rates below it do not chatter)")
    else:
        print("\nno rate chatters")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
