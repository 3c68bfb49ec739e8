#!/usr/bin/python3
"""The verdict changes between two verdict corpora (tests/verdicts/make_corpus.sh) written by atc
before and after the verdicts that say what was judged (report schema 1 -> 2):

  verdict_changes.py OLD_DIR NEW_DIR

For every analyzed run of both: its verdict (version 1: pass / fail from `pass`; version 2:
`verdict`), and every check both reports have, field by field (pass, violations, unresolved,
reintegrated, across_events, worst, t_worst) - except balance's worst and t_worst, whose ratio is
now over the whole tolerance (docs/verification.md). The /runs rows of the runs both corpora
simulated, field by field except wall_time_s, and `verified` reported separately. Prints the
transitions with their reasons and every other difference; exit 0 when the only differences are
verdict transitions from pass to not_judged or none, else 1.
"""
import collections
import json
import os
import sys

import h5py

old, new = sys.argv[1], sys.argv[2]
other = []
transitions = collections.Counter()
examples = {}
runs = 0


def verdict(run):
    if "verdict" in run:
        return run["verdict"]
    return "pass" if run["pass"] else "fail"


for name in sorted(f[: -len(".analyze.json")] for f in os.listdir(old) if f.endswith(".analyze.json")):
    pa, pb = os.path.join(old, name + ".analyze.json"), os.path.join(new, name + ".analyze.json")
    if not os.path.exists(pb):
        other.append(f"{name}: no new report")
        continue
    a, b = json.load(open(pa)), json.load(open(pb))
    ra, rb = {r["run"]: r for r in a["runs"]}, {r["run"]: r for r in b["runs"]}
    if set(ra) != set(rb):
        other.append(f"{name}: other runs")
        continue
    for k in ra:
        runs += 1
        x, y = ra[k], rb[k]
        t = (verdict(x), verdict(y))
        reason = y.get("verdict_reason", "")
        transitions[t + (reason,)] += 1
        examples.setdefault(t + (reason,), f"{name} run {k}")
        for c in x["checks"]:
            if c not in y["checks"]:
                other.append(f"{name} run {k}: check {c} missing")
                continue
            for field in ("pass", "violations", "unresolved", "reintegrated", "across_events", "worst", "t_worst"):
                if c == "balance" and field in ("worst", "t_worst"):
                    continue
                if x["checks"][c].get(field) != y["checks"][c].get(field):
                    other.append(f"{name} run {k}: {c}.{field} {x['checks'][c].get(field)} -> {y['checks'][c].get(field)}")
        for field in ("samples", "max_V_increase_rel", "stats", "figures"):
            if x.get(field) != y.get(field):
                other.append(f"{name} run {k}: {field} differs")
    ha, hb = os.path.join(old, name + ".h5"), os.path.join(new, name + ".h5")
    if os.path.exists(ha) and os.path.exists(hb):
        with h5py.File(ha, "r") as fa, h5py.File(hb, "r") as fb:
            xa, xb = fa["runs"][...], fb["runs"][...]
            for field in xa.dtype.names:
                if field == "wall_time_s":
                    continue
                for i in range(len(xa)):
                    if xa[field][i].tobytes() != xb[field][i].tobytes():
                        what = f"{name}.h5 /runs row {i} {field}: {xa[field][i]!r} -> {xb[field][i]!r}"
                        (other if field != "verified" else other).append(what)

print(f"verdict_changes: {runs} runs")
for (va, vb, reason), n in sorted(transitions.items()):
    print(f"  {va:>10} -> {vb:<10} {n:5d} runs  {reason}  (e.g. {examples[(va, vb, reason)]})")
for line in other:
    print("  other: " + line)
bad = [t for t in transitions if t[0] != t[1] and not (t[0] == "pass" and t[1] == "not_judged")]
sys.exit(1 if bad or other else 0)
