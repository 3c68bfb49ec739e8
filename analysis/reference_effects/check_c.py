#!/usr/bin/python3
"""Sensitivity of scenario (c) (paper gains, clamp 600/300, 2 s) to max_step and method."""
import numpy as np, json
import reference_effects as RE, effects_core as EC, reference_closed_loop as R
P = R.Params(); E = EC.Effects(tau_max=np.array([600.0, 300.0]))
out = {}
for meth, ms in (("LSODA", 5e-5), ("BDF", 1e-4)):
    RE.METHOD = meth
    o = RE.continuous("c", P, E, 2.0, max_step=ms)
    print(meth, ms, json.dumps(o), flush=True)
    out["%s_%g" % (meth, ms)] = o
json.dump(out, open("check_c.json", "w"), indent=1)
