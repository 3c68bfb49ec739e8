#!/usr/bin/python3
"""Do two integration methods give a robustness study the same verdicts? (issue 27)

Compares two `atc sweep` files of the same sweep (same configuration, seed and grid) run with
different solver.method, run by run (the same run index is the same draw and grid point):

    /usr/bin/python3 analysis/method_verdicts.py A.h5 B.h5 [--success-px 5]

A run succeeds as in analysis/robustness.py: status "ok" and the figure ultimate_bound_px (max
|x - x_d| over the last second) at most --success-px. Prints the runs whose success differs, the
success fraction per grid cell (the /sweep/draws grid values) in both files, the largest
difference of ultimate_bound_px between paired successful runs, each file's methods that ran
(/runs method, atc.run/4) and total wall time. Exit 0 when every cell has the same success
fraction, 1 otherwise, 2 for unusable input.
"""
from __future__ import annotations

import argparse
import collections
import sys

import h5py
import numpy as np


def load(path):
    with h5py.File(path, "r") as f:
        runs = f["runs"][()]
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["figures/names"][()]]
        figures = f["figures/values"][()]
        draw_names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["sweep/draw_names"][()]]
        draws = f["sweep/draws"][()]
    if "ultimate_bound_px" not in names:
        sys.exit(f"{path}: no figure ultimate_bound_px (not a loop with effects)")
    order = np.argsort(runs["run"])
    return {"run": runs["run"][order], "status": [s.decode() for s in runs["status"][order]],
            "bound": figures[order, names.index("ultimate_bound_px")], "draw_names": draw_names,
            "draws": draws[order], "method": [m.decode() for m in runs["method"][order]] if "method" in runs.dtype.names else [],
            "wall": runs["wall_time_s"][order]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--success-px", type=float, default=5.0)
    args = ap.parse_args()
    A, B = load(args.a), load(args.b)
    if not np.array_equal(A["run"], B["run"]) or A["draw_names"] != B["draw_names"] or not np.array_equal(A["draws"], B["draws"]):
        print("the files are not the same sweep (runs, draw names or draws differ)", file=sys.stderr)
        return 2
    grid = [i for i, n in enumerate(A["draw_names"]) if not n.startswith("initial.")]
    ok = {k: np.array([s == "ok" and b <= args.success_px for s, b in zip(X["status"], X["bound"])]) for k, X in (("a", A), ("b", B))}
    differ = np.flatnonzero(ok["a"] != ok["b"])
    cells = collections.OrderedDict()
    for i in range(len(A["run"])):
        key = tuple(A["draws"][i, j] for j in grid)
        cells.setdefault(key, []).append(i)
    same_cells = 0
    print("| " + " | ".join(A["draw_names"][j] for j in grid) + " | runs | success A | success B |")
    print("|" + "---|" * (len(grid) + 3))
    for key, idx in cells.items():
        fa, fb = ok["a"][idx].mean(), ok["b"][idx].mean()
        same_cells += fa == fb
        print("| " + " | ".join(f"{v:g}" for v in key) + f" | {len(idx)} | {fa:.2f} | {fb:.2f} |" + ("" if fa == fb else " differs"))
    both = ok["a"] & ok["b"]
    dmax = float(np.max(np.abs(A["bound"][both] - B["bound"][both]))) if both.any() else float("nan")
    print(f"\n{len(A['run'])} runs, {len(cells)} cells: {same_cells} with the same success fraction; "
          f"{len(differ)} runs whose success differs" + (f" (runs {', '.join(str(A['run'][i]) for i in differ[:20])})" if len(differ) else ""))
    print(f"largest |ultimate_bound_px A - B| over the runs that succeed in both: {dmax:.3g} px")
    for k, X, p in (("A", A, args.a), ("B", B, args.b)):
        methods = collections.Counter(X["method"]) if X["method"] else {"(no /runs method: before atc.run/4)": len(X["run"])}
        print(f"{k} {p}: methods {dict(methods)}, total wall time {X['wall'].sum():.1f} s")
    return 0 if same_cells == len(cells) else 1


if __name__ == "__main__":
    sys.exit(main())
