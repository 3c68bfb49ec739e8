#!/usr/bin/python3
"""Checks compare.py's account of where the laws fail against the files read with h5py alone.

    check_compare_failures.py OUTDIR A.h5 B.h5 [C.h5 ...]

Recomputes, from /runs, /sweep and /parameters (not through atc.h5 or compare.py): per pair of
laws (A, B) the draws that fail under A (status not ok) and are ok under B; every pattern of
failing laws with its run indices; the mutual information (bits) between each law's failures
and each shared draw column's decile (scipy.stats.entropy: H(fail) - H(fail | bin)); and
compares them with OUTDIR/compare.md (the matrix, the pattern table, the influence table and
the two columns named for the failure map) and OUTDIR/compare_failures.csv (one line per draw
failing under some law, its statuses). Exit 0 if all agree, 1 otherwise.
"""

import csv
import os
import re
import sys

import h5py
import numpy as np
from scipy import stats


def read(path):
    with h5py.File(path, "r") as f:
        status = np.array([s.decode() for s in f["/runs"]["status"]])
        names = [n.decode() for n in f["/sweep/draw_names"][()]] if "sweep" in f else []
        draws = f["/sweep/draws"][()] if "sweep" in f else np.zeros((status.size, 0))
        controller = f.attrs["controller"]
    controller = controller.decode() if isinstance(controller, bytes) else str(controller)
    return controller, status, names, draws


def table(md, heading_start):
    """Rows (lists of cells) of the first markdown table after a line starting with heading_start."""
    lines = md.split("\n")
    i = next(k for k, line in enumerate(lines) if line.startswith(heading_start))
    rows = []
    for line in lines[i + 1:]:
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip("|").split(" | ")])
        elif rows and not line.startswith("|"):
            break
    return rows


def bins(v):
    distinct = np.unique(v)
    if distinct.size <= 10:
        return np.searchsorted(distinct, v)
    edges = np.quantile(v, np.arange(1, 10) / 10.0)
    return np.searchsorted(edges, v, side="right")


def mutual_information(fail, b):
    h = stats.entropy([np.mean(~fail), np.mean(fail)], base=2)
    cond = 0.0
    for k in np.unique(b):
        m = b == k
        cond += m.mean() * stats.entropy([np.mean(~fail[m]), np.mean(fail[m])], base=2)
    return h - cond


def main():
    outdir, paths = sys.argv[1], sys.argv[2:]
    files = [read(p) for p in paths]
    labels = [c for c, *_ in files]
    fails = [s != "ok" for _, s, _, _ in files]
    md = open(os.path.join(outdir, "compare.md"), encoding="utf-8").read()
    bad = []

    matrix = table(md, "## Where the laws fail")
    head, body = matrix[0], matrix[1:]
    if head[1:] != labels or [r[0] for r in body] != labels:
        bad.append(f"matrix labels {head} / {[r[0] for r in body]}, want {labels}")
    for i, row in enumerate(body):
        for j, cell in enumerate(row[1:]):
            want = int(fails[i].sum()) if i == j else int((fails[i] & ~fails[j]).sum())
            if int(cell) != want:
                bad.append(f"matrix {labels[i]} fails, {labels[j]} ok: {cell}, want {want}")

    every = np.column_stack(fails)
    some = np.flatnonzero(every.any(axis=1))
    patterns = {}
    for r in some:
        patterns.setdefault(", ".join(l for l, x in zip(labels, every[r]) if x), []).append(int(r))
    rows = table(md, "| laws that fail |")
    got = {r[0]: (int(r[1]), r[2]) for r in rows}
    for key, runs in patterns.items():
        if key not in got or got[key][0] != len(runs) or not got[key][1].startswith(
                ", ".join(str(x) for x in runs[:12])):
            bad.append(f"pattern '{key}': {got.get(key)}, want {len(runs)} runs {runs[:12]}")
    if not patterns and rows != [["none", "0", ""]]:
        bad.append(f"no failures, but the pattern table is {rows}")
    elif patterns and len(got) != len(patterns):
        bad.append(f"{len(got)} patterns listed, want {len(patterns)}")

    with open(os.path.join(outdir, "compare_failures.csv"), newline="", encoding="utf-8") as fh:
        lines = list(csv.reader(fh))
    if [int(r[0]) for r in lines[1:]] != list(some):
        bad.append(f"compare_failures.csv lists runs {[r[0] for r in lines[1:]][:10]}, want {list(some)[:10]}")
    for r in lines[1:]:
        k = int(r[0])
        if r[1:1 + len(files)] != [s[k] for _, s, _, _ in files]:
            bad.append(f"compare_failures.csv run {k}: statuses {r[1:1 + len(files)]}")

    names = files[0][2]
    common = [n for n in names if all(n in f[2] for f in files[1:])]
    mi = {n: [mutual_information(fl, bins(files[0][3][:, names.index(n)])) for fl in fails] for n in common}
    if common:
        rows = {r[0]: r[1:] for r in table(md, "## Which draws matter")[1:]}
        for n, vals in mi.items():
            if n not in rows or any(abs(float(a) - b) > 1.5e-3 for a, b in zip(rows[n], vals)):
                bad.append(f"mutual information of {n}: {rows.get(n)}, want {[round(v, 3) for v in vals]}")
        order = sorted(common, key=lambda c: (-max(mi[c]), common.index(c)))
        m = re.search(r"The failure map shows the two largest: (\S+) and (\S+)\.", md)
        top = max(mi[order[0]]), max(mi[order[1]])
        if len(common) >= 2 and (not m or max(mi[m.group(1)]) < top[0] - 1e-9 or
                                 max(mi[m.group(2)]) < top[1] - 1e-9):
            bad.append(f"failure map columns {m.groups() if m else None}, want the largest: {order[:2]}")

    for b in bad:
        print(f"FAIL: {b}", file=sys.stderr)
    if bad:
        return 1
    print(f"ok: {len(files)} laws, {some.size} draws failing under some law, {len(patterns)} patterns, "
          f"{len(common)} draw columns agree with /runs and /sweep")
    return 0


if __name__ == "__main__":
    sys.exit(main())
