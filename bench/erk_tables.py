#!/usr/bin/python3
"""erk's explicit tables on the hybrid cases of BM_SimulateEventsTables (docs/hybrid-methods.md,
"erk's other tables on the hybrid cases"), through `atc run`: steps, RHS evaluations and the error
of the final integrated state against bdf at rtol 1e-12, for every table and rtol 1e-6 ... 1e-9.

    /usr/bin/python3 bench/erk_tables.py ATC [CASE ...]     (CASE: hold2k cam60 cam250; default all)

Counts and errors are deterministic; the wall time printed is /runs wall_time_s of one run.
"""
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np

BASE = ("--controller.kp=0.03 --controller.kv=0.01 --controller.alpha=1 --controller.gamma_d=0.1,0.1,0.1,0.1,0.1 "
        "--controller.gamma_k=30,30,30,30 --actuator.tau_max=60,30 --output.rate_hz=1 --output.verify=false").split()
CASES = {
    "hold2k": ["--actuator.rate_hz=2000"],
    "cam60": ["--camera.fps=60", "--camera.latency_frames=1", "--camera.innovation=delay_matched"],
    "cam250": ["--camera.fps=250", "--camera.latency_frames=1", "--camera.innovation=delay_matched"],
}
TABLES = ["ARKODE_HEUN_EULER_2_1_2", "ARKODE_BOGACKI_SHAMPINE_4_2_3", "ARKODE_ZONNEVELD_5_3_4", "ARKODE_CASH_KARP_6_4_5",
          "ARKODE_DORMAND_PRINCE_7_4_5", "ARKODE_VERNER_8_5_6", "ARKODE_FEHLBERG_13_7_8"]
BLOCKS = ["q", "qdot", "x_hat", "theta_d_hat", "theta_k_hat"]


def run(atc, case, extra, out):
    p = subprocess.run([atc, "run", *BASE, *CASES[case], *extra, "--output", out, "--force"], capture_output=True, text=True)
    if p.returncode != 0:
        lines = [l for l in p.stderr.splitlines() if "status" in l] or p.stderr.splitlines()[-1:]
        return None, None, (lines[0].strip() if lines else f"exit {p.returncode}")
    with h5py.File(out, "r") as f:
        t = f["trajectories"]
        z = np.concatenate([t[b][0, -1] for b in BLOCKS if b in t])
        return z, f["runs"][0], ""


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    atc = sys.argv[1]
    cases = sys.argv[2:] or list(CASES)
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "run.h5")
        print("case table rtol steps rhs wall_s error")
        for case in cases:
            ref, _, why = run(atc, case, "--solver.method=bdf --solver.rtol=1e-12 --solver.atol=1e-12".split(), out)
            if ref is None:
                print(f"{case}: the reference failed: {why}")
                continue
            for table in TABLES:
                for e in (6, 7, 8, 9):
                    z, r, why = run(atc, case, [f"--solver.method=erk", f"--solver.rk_table={table}",
                                                f"--solver.rtol=1e-{e}", f"--solver.atol=1e-{e}"], out)
                    if z is None:
                        print(f"{case} {table} 1e-{e} FAILED {why}", flush=True)
                        continue
                    err = np.max(np.abs(z - ref) / np.maximum(np.abs(ref), 1.0))
                    print(f"{case} {table} 1e-{e} {r['steps']} {r['rhs_evals']} {r['wall_time_s']:.4f} {err:.2e}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
