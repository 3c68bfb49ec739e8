#!/usr/bin/python3
"""Tolerance/method cross-check of reference_effects.json: rerun scenarios with BDF at rtol=atol=1e-8
and with LSODA at rtol=atol=1e-10; write check_effects.json."""
import json, sys
import reference_effects as RE, reference_closed_loop as R
P = R.Params()
keys = sys.argv[1].split(",") if len(sys.argv) > 1 else ["ideal", "a", "b", "c", "f", "g", "d", "e"]
try:
    out = json.load(open("check_effects.json"))
except Exception:
    out = {}
for k in keys:
    for meth, tol in (("BDF", 1e-8), ("LSODA", 1e-10)):
        RE.METHOD, RE.RTOL, RE.ATOL = meth, tol, tol
        o = RE.SCEN[k](P)
        print(k, meth, tol, json.dumps(o), flush=True)
        out["%s_%s_%g" % (k, meth, tol)] = o
        json.dump(out, open("check_effects.json", "w"), indent=1)
