#!/usr/bin/env python3
"""Figures and a table of an `atc tune` file (its /tune group, io/tune_file.h).

    /usr/bin/python3 analysis/tune.py T.h5 [T2.h5 ...] --out DIR [--labels A,B,...]

Writes, into DIR:
  tune_convergence.png   the training cost of every evaluation against the compute spent, in
                         bare-solve units (a value-only evaluation of N draws costs N, one with
                         gradients N x the measured ratio of their CPU seconds), best so far;
  tune_parameters.png    the parameters' path (p / p_start, log scale) over the evaluations;
  tune_holdout.png       the held-out cost per draw at the start and at the result (histograms);
  tune_summary.json      per file: start and result values, training and held-out costs, failures,
                         lambda_min at both, the evaluations and the gradient-to-value cost ratio.
Several files (e.g. SLSQP and COBYLA on the same problem) are drawn on the same axes.
Refuses (exit 2, one line) a file that is not an atc tune file.
"""
import argparse
import json
import math
import os
import sys

import numpy as np


def fail(msg):
    print(f"tune.py: error: {msg}", file=sys.stderr)
    sys.exit(2)


def s(v):
    return v.decode() if isinstance(v, bytes) else str(v)


def read(path):
    import h5py
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        fail(f"cannot open '{path}' ({e})")
    with f:
        if "tune" not in f or s(f["tune"].attrs.get("schema", "")) != "atc.tune/1":
            fail(f"'{path}' has no /tune group of schema atc.tune/1 (not written by atc tune)")
        g = f["tune"]
        h = g["history"]
        o = g["holdout"]
        d = {
            "path": path,
            "optimizer": s(g.attrs["optimizer"]),
            "parameters": [s(x) for x in g["parameters"][()]],
            "start": g["start"][()],
            "result": g["result"][()],
            "attrs": {k: (s(v) if isinstance(v, (bytes, str)) else float(v)) for k, v in g.attrs.items()},
            "h_cost": h["cost"][()],
            "h_wg": h["with_gradient"][()].astype(bool),
            "h_cpu": h["cpu_seconds"][()],
            "h_p": h["p"][()],
            "h_failed": h["failed"][()],
            "h_constraint": h["constraint"][()],
            "o_start": o["start_cost"][()],
            "o_result": o["result_cost"][()],
            "o_start_status": [s(x) for x in o["start_status"][()]],
            "o_result_status": [s(x) for x in o["result_status"][()]],
            "draws": None,
        }
        settings = d["attrs"].get("settings", "")
        for line in settings.splitlines():
            k, _, v = line.partition("=")
            if k.strip() == "draws":
                d["draws"] = int(v.strip())
        if d["draws"] is None:
            d["draws"] = 8
    return d


def compute_units(d, ratio=None):
    """Cumulative compute in bare solves: value-only = N, with gradient = N x ratio."""
    wg, cpu, n = d["h_wg"], d["h_cpu"], d["draws"]
    if ratio is None:
        ratio = gradient_ratio(d)
    per = np.where(wg, n * ratio, n)
    return np.cumsum(per), ratio


def gradient_ratio(d):
    """A sensitivity solve's cost in value-only solves, as atc tune measured it at the start."""
    return float(d["attrs"].get("sensitivity_cost_ratio", float("nan")))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--labels", default="")
    ap.add_argument("--ratio", type=float, default=None,
                    help="bare solves per sensitivity solve (default: measured in the first file that has both kinds)")
    a = ap.parse_args()
    data = [read(p) for p in a.files]
    labels = a.labels.split(",") if a.labels else [d["optimizer"] for d in data]
    if len(labels) != len(data):
        fail("--labels: one label per file")
    ratio = a.ratio
    if ratio is None:
        for d in data:
            r = gradient_ratio(d)
            if math.isfinite(r):
                ratio = r
                break
    if ratio is None:
        ratio = 1.0
    os.makedirs(a.out, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for d, lab in zip(data, labels):
        x, _ = compute_units(d, ratio)
        c = d["h_cost"]
        feasible = np.all(d["h_constraint"] <= 1e-8, axis=1) if d["h_constraint"].size else np.ones(len(c), bool)
        best = np.minimum.accumulate(np.where(feasible, c, np.inf))
        ax.plot(x, c, ".", alpha=0.4)
        ax.step(x, best, where="post", label=f"{lab} (best feasible)")
    ax.set_xlabel(f"compute (bare solves; a sensitivity solve = {ratio:.2f})")
    ax.set_ylabel("training cost")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "tune_convergence.png"), dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(data), figsize=(5.0 * len(data), 3.8), squeeze=False)
    for ax, d, lab in zip(axes[0], data, labels):
        for i, name in enumerate(d["parameters"]):
            ax.plot(d["h_p"][:, i] / d["start"][i], label=name.replace("controller.", ""))
        ax.set_yscale("log")
        ax.set_xlabel("evaluation")
        ax.set_ylabel("p / p_start")
        ax.set_title(lab)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "tune_parameters.png"), dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(data), figsize=(5.0 * len(data), 3.8), squeeze=False)
    for ax, d, lab in zip(axes[0], data, labels):
        allv = np.concatenate([d["o_start"], d["o_result"]])
        lo, hi = max(np.min(allv), 1e-6), np.max(allv)
        bins = np.logspace(math.log10(lo), math.log10(hi) + 1e-9, 30)
        ax.hist(d["o_start"], bins=bins, alpha=0.6, label=f"start (mean {np.mean(d['o_start']):.3g})")
        ax.hist(d["o_result"], bins=bins, alpha=0.6, label=f"result (mean {np.mean(d['o_result']):.3g})")
        ax.set_xscale("log")
        ax.set_xlabel("held-out cost per draw")
        ax.set_ylabel("draws")
        ax.set_title(lab)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "tune_holdout.png"), dpi=120)
    plt.close(fig)

    summary = []
    for d, lab in zip(data, labels):
        at = d["attrs"]
        x, _ = compute_units(d, ratio)
        summary.append({
            "file": d["path"], "label": lab, "optimizer": d["optimizer"], "parameters": d["parameters"],
            "start": d["start"].tolist(), "result": d["result"].tolist(),
            "train_cost": [at["start_train_cost"], at["result_train_cost"]],
            "holdout_mean": [at["holdout_start_mean"], at["holdout_result_mean"]],
            "holdout_failures": [int(sum(st != "ok" for st in d["o_start_status"])),
                                 int(sum(st != "ok" for st in d["o_result_status"]))],
            "holdout_ratio": at["holdout_result_mean"] / at["holdout_start_mean"],
            "lambda_min": [at["lambda_min_start"], at["lambda_min_result"]],
            "evaluations": {"with_gradient": int(d["h_wg"].sum()), "value_only": int((~d["h_wg"]).sum())},
            "gradient_to_value_cpu_ratio": gradient_ratio(d),
            "compute_bare_solves": float(x[-1]) if len(x) else 0.0,
            "training_failed_draws": int(d["h_failed"].sum()),
        })
    with open(os.path.join(a.out, "tune_summary.json"), "w") as f:
        json.dump({"ratio_used": ratio, "files": summary}, f, indent=2)
    for e in summary:
        print(f"{e['label']}: held-out mean {e['holdout_mean'][0]:.4g} -> {e['holdout_mean'][1]:.4g} "
              f"(ratio {e['holdout_ratio']:.3f}), failures {e['holdout_failures']}, "
              f"evaluations {e['evaluations']}, compute {e['compute_bare_solves']:.0f} bare solves, "
              f"lambda_min {e['lambda_min'][0]:.4g} -> {e['lambda_min'][1]:.4g}")


if __name__ == "__main__":
    main()
