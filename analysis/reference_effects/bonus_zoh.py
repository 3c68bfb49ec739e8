#!/usr/bin/python3
"""Bonus: the chosen gain set under 60/30 N m clamp AND a 1 kHz torque zero-order hold (10 s)."""
import json, numpy as np
import reference_effects as RE, effects_core as EC, torque_gains as T
P = T.make_params(0.03, 0.01, 1, 4, 0.1, 100)
E = EC.Effects(tau_max=np.array([60.0, 30.0]))
o = RE.sampled("chosen_gains_60_30_torque_zoh_1kHz", P, E, 10.0, torque_hz=1000.0)
print(json.dumps(o)); json.dump(o, open("bonus_zoh.json", "w"), indent=1)
