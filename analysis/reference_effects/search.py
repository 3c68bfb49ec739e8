#!/usr/bin/python3
"""Coarse grid search for Part 1 (gains under 60/30 N m); appends JSON lines to search.jsonl."""
import itertools, json, sys
import numpy as np
import torque_gains as T
grid = json.loads(sys.argv[1])
out = open(sys.argv[2] if len(sys.argv) > 2 else "search.jsonl", "a")
for kv, al, r, gd, gk, lam in itertools.product(grid["kv"], grid["alpha"], grid["ratio"], grid["gd"], grid["gk"], grid.get("lam", [4.0])):
    kp = r * al * kv
    P = T.make_params(kp, kv, al, lam, gd, gk)
    if not T.condition26(P):
        continue
    o = T.run(P, (60, 30), 10.0)
    print("kp %.2g kv %.2g a %.2g lam %g gd %g gk %g | %s" % (kp, kv, al, lam, gd, gk, T.fmt(o)), flush=True)
    out.write(json.dumps(o) + "\n"); out.flush()
