#!/usr/bin/python3
"""Work-precision of the integration methods on hybrid runs (issue 27, docs/hybrid-methods.md).

Reads the JSON of one benchmark run of BM_SimulateEvents (bench/atc_bench.cc: every case x
method x rtol in one process) and draws, per case, the wall time of a run against the error it
reached, one curve per method (solver.method), the points of `auto` marked on the curve of the
method it chose:

    build/bin/atc_bench --benchmark_filter=BM_SimulateEvents --benchmark_repetitions=3 \\
        --benchmark_out=events.json --benchmark_out_format=json
    /usr/bin/python3 analysis/work_precision_hybrid.py events.json --out docs

Writes OUT/work_precision_hybrid.png and OUT/work_precision_hybrid.json (every point), and
prints two Markdown tables: every method at the shipped tolerance (rtol = atol = 1e-8), and at
equal accuracy (the time each method needs to reach the error bdf reaches at 1e-8, read off its
curve by log-log interpolation between its two neighbouring points; "-" if its curve does not
reach it).

Error of a run (the benchmark's counter): max_i |z_i(10) - z_ref,i| / max(|z_ref,i|, 1) over the
integrated states, z_ref the same hybrid run by bdf at rtol = atol = 1e-12 (ref_spread: that
reference against dirk's at 1e-12). Time: the median over the repetitions of one run's CPU time
(--time cpu, the default: on a shared machine the wall time also counts the waits for a core) or
wall time (--time real), Simulator::Run, output at 1 Hz, no verification.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys

CASES = {
    0: "continuous (ideal loop)",
    1: "limits 60 / 30 N m (kinks)",
    2: "2 kHz hold, with the limits",
    3: "60 Hz camera, 1 frame latency",
    4: "250 Hz camera, 1 frame latency",
}
METHODS = {0: "bdf", 1: "adams", 2: "erk", 3: "dirk", 4: "auto"}
COLORS = {"bdf": "tab:blue", "adams": "tab:orange", "erk": "tab:green", "dirk": "tab:red"}
SHIPPED = 8  # rtol = 1e-8 (experiments/robustness/torque.ini)


def load(path, clock="cpu"):
    with open(path) as f:
        data = json.load(f)
    points = {}
    for b in data["benchmarks"]:
        m = re.match(r"BM_SimulateEvents/case:(\d+)/method:(\d+)/rtol_exp:(\d+)", b["name"])
        if not m or b.get("error_occurred"):
            continue
        key = tuple(int(g) for g in m.groups())
        aggregate = b.get("aggregate_name")
        if b.get("run_type") == "aggregate" and aggregate != "median":
            continue
        # the median when repetitions were run, else the single measurement
        if key in points and aggregate != "median":
            continue
        unit = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b.get("time_unit", "ms")]
        points[key] = {
            "case": key[0], "method": METHODS[key[1]], "rtol": 10.0 ** -key[2], "rtol_exp": key[2],
            "time_ms": b["cpu_time" if clock == "cpu" else "real_time"] * unit,
            "real_ms": b["real_time"] * unit, "cpu_ms": b["cpu_time"] * unit, "steps": b.get("steps"), "rhs": b.get("rhs"), "jac": b.get("jac"),
            "error": b.get("error"), "ref_spread": b.get("ref_spread"), "events": b.get("events"),
            "ran": METHODS.get(int(b.get("method", key[1])), "?"), "err_test_fails": b.get("err_test_fails"),
        }
    if not points:
        sys.exit("no BM_SimulateEvents/case:C/method:M/rtol_exp:E results in " + path)
    return points


def curve(points, case, method):
    c = [p for p in points.values() if p["case"] == case and p["method"] == method and p["error"] and p["error"] > 0]
    return sorted(c, key=lambda p: p["rtol_exp"])


def time_at(points, case, method, target):
    """Time the method needs for error `target`: the least of its measured points that reach it
    and of the log-log interpolations between neighbouring points (by error) that bracket it."""
    c = sorted(curve(points, case, method), key=lambda p: -p["error"])  # decreasing error
    best = [p["time_ms"] for p in c if p["error"] <= target]
    for a, b in zip(c, c[1:]):
        if a["error"] > target > b["error"]:
            s = (math.log(target) - math.log(a["error"])) / (math.log(b["error"]) - math.log(a["error"]))
            best.append(math.exp(math.log(a["time_ms"]) + s * (math.log(b["time_ms"]) - math.log(a["time_ms"]))))
    return min(best) if best else None


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def tables(points):
    out = []
    cont = points.get((1, 0, SHIPPED))
    ref_ms = cont["time_ms"] if cont else None
    out.append("At the shipped tolerance (rtol = atol = 1e-8); ratio: against case 1 with bdf "
               "(the continuous run of experiments/robustness/torque.ini):\n")
    out.append("| case | method | time (ms) | ratio | steps | RHS | Jacobians | error test fails | error |")
    out.append("|---|---|---|---|---|---|---|---|---|")
    for case in sorted({p["case"] for p in points.values()}):
        for mi, method in METHODS.items():
            p = points.get((case, mi, SHIPPED))
            if not p:
                continue
            name = method if method != "auto" else "auto (" + p["ran"] + ")"
            ratio = p["time_ms"] / ref_ms if ref_ms else None
            out.append(f"| {CASES[case]} | {name} | {p['time_ms']:.3g} | {fmt(ratio, '.3g')} | {p['steps']:,.0f} | "
                       f"{p['rhs']:,.0f} | {p['jac']:,.0f} | {p['err_test_fails']:,.0f} | {p['error']:.2e} |")
    out.append("")
    out.append("At equal accuracy: the time (ms) each method needs for the error bdf reaches at 1e-8 "
               "(log-log interpolation on its curve):\n")
    out.append("| case | bdf's error at 1e-8 | reference spread | " + " | ".join(m for m in METHODS.values() if m != "auto") + " |")
    out.append("|---|---|---|" + "---|" * 4)
    for case in sorted({p["case"] for p in points.values()}):
        b = points.get((case, 0, SHIPPED))
        if not b:
            continue
        row = [fmt(time_at(points, case, m, b["error"]), ".3g") for m in ("bdf", "adams", "erk", "dirk")]
        out.append(f"| {CASES[case]} | {b['error']:.2e} | {fmt(b['ref_spread'], '.1e')} | " + " | ".join(row) + " |")
    return "\n".join(out)


def plot(points, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in (1, 2, 3, 4) if any(p["case"] == c for p in points.values())]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9.5), squeeze=False)
    cont = points.get((1, 0, SHIPPED))
    for ax, case in zip(axes.flat, cases):
        for method in ("bdf", "adams", "erk", "dirk"):
            c = curve(points, case, method)
            if not c:
                continue
            ax.plot([p["error"] for p in c], [p["time_ms"] for p in c], "o-", color=COLORS[method], label=method, lw=1.6, ms=5)
            for p in c:
                ax.annotate(f"{p['rtol_exp']}", (p["error"], p["time_ms"]), textcoords="offset points", xytext=(4, -10),
                            fontsize=7, color=COLORS[method])
        a = curve(points, case, "auto")
        if a:
            ax.plot([p["error"] for p in a], [p["time_ms"] for p in a], "*", ms=13, mfc="none", mec="black",
                    label="auto (on the method it chose: " + ", ".join(sorted({p["ran"] for p in a})) + ")")
        if cont and case in (2, 3):
            limit = 25.0 if case == 2 else 16.0
            ax.axhline(limit * cont["time_ms"], color="grey", ls="--", lw=1)
            ax.text(0.02, limit * cont["time_ms"] * 1.05, f"target {limit:g}x the continuous run (bdf, 1e-8)", transform=ax.get_yaxis_transform(),
                    fontsize=8, color="grey")
        spread = next((p["ref_spread"] for p in points.values() if p["case"] == case and p["ref_spread"]), None)
        if spread:  # the reference's own uncertainty: errors below it are not resolved
            ax.axvline(spread, color="grey", ls=":", lw=1)
            ax.text(spread, 0.02, " reference spread", transform=ax.get_xaxis_transform(), fontsize=7, color="grey",
                    rotation=90, va="bottom")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.invert_xaxis()
        ax.set_title(CASES[case], fontsize=11)
        ax.set_xlabel("error at t = 10 s: max_i |z_i - z_ref,i| / max(|z_ref,i|, 1)  (more accurate ->)", fontsize=8)
        ax.set_ylabel("time per run [ms]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    for ax in list(axes.flat)[len(cases):]:
        ax.axis("off")
    fig.suptitle("Work-precision of the hybrid runs (10 s tracking, torque-limited gains; numbers: -log10 rtol, rtol = atol)",
                 fontsize=12)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench_json")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--time", choices=("cpu", "real"), default="cpu")
    args = ap.parse_args()
    points = load(args.bench_json, args.time)
    os.makedirs(args.out, exist_ok=True)
    plot(points, os.path.join(args.out, "work_precision_hybrid.png"))
    with open(os.path.join(args.out, "work_precision_hybrid.json"), "w") as f:
        json.dump({"source": os.path.basename(args.bench_json), "cases": CASES,
                   "points": sorted(points.values(), key=lambda p: (p["case"], p["method"], p["rtol_exp"]))}, f, indent=1)
    print(tables(points))


if __name__ == "__main__":
    main()
