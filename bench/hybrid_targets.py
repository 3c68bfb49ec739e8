#!/usr/bin/python3
"""The targets of issue 27, measured as the issue states them: each run's own wall time from
/runs (wall_time_s: Simulator::Run, recording included), against the continuous run of
experiments/robustness/torque.ini, every run in one process session, interleaved round-robin
(the machines are shared: compare within one session), median of --repeats.

    /usr/bin/python3 bench/hybrid_targets.py --atc build/bin/atc [--repeats 5] [--json OUT]

Runs (all on experiments/robustness/torque.ini, its defaults otherwise):
    continuous        the file as shipped (bdf; kinks as roots)
    hold 2 kHz        --actuator.rate_hz=2000, per method
    camera 60 Hz      --camera.fps=60 --camera.latency_frames=1 --camera.innovation=delay_matched
                      --controller.gamma_k=30 (the camera study's), per method
Two output settings: "shipped" (output.rate_hz = 1000 and verification on, as the file ships)
and "solve" (--output.rate_hz=1 --output.verify=false: the integration and its restarts alone,
as BM_SimulateEvents times them). Targets: the hold at most 25x, the camera at most 16x.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import h5py

HERE = os.path.dirname(os.path.abspath(__file__))
TORQUE = os.path.join(HERE, "..", "experiments", "robustness", "torque.ini")
CAMERA = ["--camera.fps=60", "--camera.latency_frames=1", "--camera.innovation=delay_matched", "--controller.gamma_k=30"]
RUNS = [("continuous", "bdf", [])] + \
       [("hold 2 kHz", m, ["--actuator.rate_hz=2000"]) for m in ("bdf", "erk", "dirk", "auto")] + \
       [("camera 60 Hz", m, CAMERA) for m in ("bdf", "erk", "dirk", "auto")]
OUTPUT = {"shipped": [], "solve": ["--output.rate_hz=1", "--output.verify=false"]}
TARGET = {"hold 2 kHz": 25.0, "camera 60 Hz": 16.0}


def one(atc, path, args):
    rc = subprocess.run([atc, "run", "--config", TORQUE, "-o", path, "-q", "--force"] + args,
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if rc.returncode not in (0, 3, 4, 5):  # 5: not judged (a run outside the theory, verified)
        sys.exit(f"atc run {' '.join(args)}: exit {rc.returncode}: {rc.stderr.strip()}")
    with h5py.File(path, "r") as f:
        r = f["runs"][0]
        return {"wall_time_s": float(r["wall_time_s"]), "steps": int(r["steps"]), "rhs": int(r["rhs_evals"]),
                "jac": int(r["jac_evals"]), "status": r["status"].decode(), "method": r["method"].decode()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--atc", default=os.path.join(HERE, "..", "build", "bin", "atc"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "run.h5")
        for _ in range(args.repeats):  # round-robin: every run once per round
            for out, extra in OUTPUT.items():
                for name, method, case in RUNS:
                    r = one(args.atc, path, case + extra + [f"--solver.method={method}"])
                    results.setdefault((out, name, method), []).append(r)
    table = []
    for out in OUTPUT:
        base = statistics.median(r["wall_time_s"] for r in results[(out, "continuous", "bdf")])
        print(f"\n{out}: continuous run {base * 1e3:.2f} ms (median of {args.repeats})\n")
        print("| run | method | ran | status | wall time (ms) | ratio | target | steps | RHS | Jacobians |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for name, method, _ in RUNS:
            rs = results[(out, name, method)]
            t = statistics.median(r["wall_time_s"] for r in rs)
            r = rs[0]
            target = TARGET.get(name)
            mark = "" if target is None else (f"<= {target:g}x " + ("met" if t / base <= target else "missed"))
            print(f"| {name} | {method} | {r['method']} | {r['status']} | {t * 1e3:.2f} | {t / base:.1f}x | {mark} | "
                  f"{r['steps']:,} | {r['rhs']:,} | {r['jac']:,} |")
            table.append({"output": out, "run": name, "method": method, "ran": r["method"], "status": r["status"],
                          "wall_time_ms": t * 1e3, "ratio": t / base, "steps": r["steps"], "rhs": r["rhs"], "jac": r["jac"],
                          "times_ms": [x["wall_time_s"] * 1e3 for x in rs]})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
