#!/usr/bin/python3
"""Checks robustness.json against /runs and /sweep read directly with h5py.

    check_robustness.py SWEEP.h5 ROBUSTNESS.json SUCCESS_PX THRESHOLD [FACET]

Recomputes, from the file alone (not through analysis/atc_h5.py or
robustness.py), per (facet, controller.kp, controller.alpha) cell: the number
of runs, the ok runs, the successes (status ok, bound <= SUCCESS_PX and no
failed Lyapunov check; bound = figure ultimate_bound_px if the file has it,
else final_position_error), the runs per verdict (the /runs field verdict, else
verified 0: fail, 1: pass, or not judged with outside_theory = 1, -1: not
judged), the median final_position_error over the ok runs, and the smallest alpha per
(facet, kp) with success < THRESHOLD; and compares them with the JSON. The
facet is a word grid key (its /sweep/draws column is an index into the words
of its [sweep] line in /config) or absent. Exit 0 if all agree, 1 otherwise.
"""

import json
import sys

import h5py
import numpy as np


def main():
    path, jpath, success_px, threshold = sys.argv[1:5]
    facet = sys.argv[5] if len(sys.argv) > 5 else None
    success_px, threshold = float(success_px), float(threshold)
    with h5py.File(path, "r") as f:
        names = [n.decode() for n in f["/sweep/draw_names"][()]]
        draws = f["/sweep/draws"][()]
        runs = f["/runs"][()]
        config = f["/config"][()].decode()
        fig_names = [n.decode() for n in f["/figures/names"][()]]
        fig_values = f["/figures/values"][()]
    words = None
    if facet:
        for line in config.split("[sweep]", 1)[1].splitlines():
            k, _, v = line.partition("=")
            if k.strip() == facet:
                words = v.split()[1:]  # "grid w1 w2 ..."
    status = np.array([s.decode() for s in runs["status"]])
    final = runs["final_position_error"]
    bound = (fig_values[:, fig_names.index("ultimate_bound_px")]
             if "ultimate_bound_px" in fig_names else final)
    ok = status == "ok"
    if "verdict" in runs.dtype.names:
        verdict = np.array([v.decode() for v in runs["verdict"]])
    else:
        verified = runs["verified"].astype(int)
        outside = (runs["outside_theory"].astype(int) if "outside_theory" in runs.dtype.names
                   else np.zeros(len(verified), dtype=int))
        verdict = np.where(verified == 0, "fail",
                           np.where((verified == 1) & (outside == 0), "pass", "not_judged"))
    success = ok & (bound <= success_px) & (verdict != "fail")
    kp = draws[:, names.index("controller.kp")]
    alpha = draws[:, names.index("controller.alpha")]
    fv = ([words[int(i)] for i in draws[:, names.index(facet)]] if facet
          else [None] * len(kp))

    with open(jpath) as fh:
        res = json.load(fh)
    fails = []
    want_bound = ("figure ultimate_bound_px" if "ultimate_bound_px" in fig_names
                  else "final_position_error")
    if not list(res["ultimate_bound_source"].values())[0].startswith(want_bound):
        fails.append(f"ultimate bound source {res['ultimate_bound_source']}, want {want_bound}")
    cells = {(c["facet"], c["x"], c["y"]): c for c in res["cells"]}
    expect = {}
    for i in range(len(kp)):
        expect.setdefault((fv[i], float(kp[i]), float(alpha[i])), []).append(i)
    if set(cells) != set(expect):
        fails.append(f"cells {sorted(cells, key=str)} != {sorted(expect, key=str)}")
    for key, rows in expect.items():
        c = cells.get(key)
        if c is None:
            continue
        rows = np.array(rows)
        n_ok = int(ok[rows].sum())
        n_succ = int(success[rows].sum())
        med = float(np.median(final[rows][ok[rows]])) if n_ok else None
        got = (c["n"], c["n_ok"], c["n_success"])
        if got != (rows.size, n_ok, n_succ):
            fails.append(f"cell {key}: n, ok, success {got} != {(rows.size, n_ok, n_succ)}")
        if abs(c["success_fraction"] - n_succ / rows.size) > 1e-12:
            fails.append(f"cell {key}: success fraction {c['success_fraction']}")
        for v in ("pass", "fail", "not_judged"):
            want = int((verdict[rows] == v).sum())
            if c[f"n_{v}"] != want or abs(c[f"{v}_fraction"] - want / rows.size) > 1e-12:
                fails.append(f"cell {key}: {v} {c[f'n_{v}']} ({c[f'{v}_fraction']}) != {want}")
        m = c["median_final_position_error"]
        if (med is None) != (m is None) or (med is not None and abs(m - med) > 1e-9 * med):
            fails.append(f"cell {key}: median final error {m} != {med}")
    for t in res["thresholds"]:
        ys = sorted(y for (f_, x, y) in expect if f_ == t["facet"] and x == t["x"])
        below = next((y for y in ys
                      if success[expect[(t["facet"], t["x"], y)]].mean() < threshold), None)
        if t["y_below"] != below:
            fails.append(f"threshold {t['facet']} {t['x']}: {t['y_below']} != {below}")
    n_thr = len({(f_, x) for (f_, x, _) in expect})
    if len(res["thresholds"]) != n_thr:
        fails.append(f"{len(res['thresholds'])} threshold rows, want {n_thr}")
    if res["runs"] != len(kp):
        fails.append(f"runs {res['runs']} != {len(kp)}")
    for msg in fails:
        print(f"FAIL: {msg}", file=sys.stderr)
    if fails:
        return 1
    print(f"ok: {len(expect)} cells of {len(kp)} runs agree with /runs "
          f"({int(success.sum())} successes; verdicts: "
          + ", ".join(f"{int((verdict == v).sum())} {v}" for v in ("pass", "fail", "not_judged")) + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
