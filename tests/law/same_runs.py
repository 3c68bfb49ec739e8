"""Whether two atc files hold the same runs bit for bit: every dataset under /trajectories,
/channels, /figures/values, /time, /parameters and every /runs field except wall_time_s (which
measures the machine) and message. Exit 0 when equal, 1 with the first difference otherwise.

usage: same_runs.py A.h5 B.h5"""
import sys

import h5py
import numpy as np


def datasets(f):
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and name.split("/")[0] in ("trajectories", "channels", "figures", "time", "parameters"):
            out[name] = obj[()]

    f.visititems(visit)
    return out


def main(a, b):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        da, db = datasets(fa), datasets(fb)
        if sorted(da) != sorted(db):
            print(f"different datasets: {sorted(set(da) ^ set(db))}")
            return 1
        for k in sorted(da):
            x, y = np.asarray(da[k]), np.asarray(db[k])
            if x.dtype.kind == "f":
                if x.shape != y.shape or x.tobytes() != y.tobytes():
                    print(f"{k} differs")
                    return 1
            elif not np.array_equal(x, y):
                print(f"{k} differs")
                return 1
        ra, rb = fa["runs"][()], fb["runs"][()]
        for field in ra.dtype.names:
            if field in ("wall_time_s", "message"):
                continue
            if ra[field].tobytes() != rb[field].tobytes():
                print(f"/runs {field} differs")
                return 1
        n = len(da)
    print(f"same runs: {n} datasets and /runs ({len(ra)} rows) bit for bit")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
