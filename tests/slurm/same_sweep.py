"""Exit 0 when two atc sweep files hold the same data bit for bit, 1 (naming each difference) if not.

  /usr/bin/python3 same_sweep.py A.h5 B.h5

Every dataset and every attribute of both files is compared: same names, shapes, types and bytes.
The only differences allowed are the ones that describe the process, not the data: the root
attributes created_utc and command_line, and the wall_time_s field of /runs.
"""
import sys

import h5py
import numpy as np

IGNORED_ATTRS = {"created_utc", "command_line"}
IGNORED_FIELDS = {"wall_time_s"}


def items(f):
    out = {}
    f.visititems(lambda name, obj: out.__setitem__(name, obj))
    return out


def same_array(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.hasobject:  # variable-length strings: compare the values, not the pointers
        return a.tolist() == b.tolist()
    return a.tobytes() == b.tobytes()


def compare(pa, pb):
    problems = []
    with h5py.File(pa, "r") as a, h5py.File(pb, "r") as b:
        ia, ib = items(a), items(b)
        for name in sorted(set(ia) ^ set(ib)):
            problems.append(f"/{name}: only in {'A' if name in ia else 'B'}")
        objects = [("/", a, b)] + [(f"/{n}", ia[n], ib[n]) for n in sorted(set(ia) & set(ib))]
        for name, x, y in objects:
            for key in sorted(set(x.attrs) ^ set(y.attrs)):
                problems.append(f"{name} attribute {key}: only in one file")
            for key in sorted(set(x.attrs) & set(y.attrs)):
                if name == "/" and key in IGNORED_ATTRS:
                    continue
                if not same_array(x.attrs[key], y.attrs[key]):
                    problems.append(f"{name} attribute {key}: {x.attrs[key]!r} != {y.attrs[key]!r}")
            if not isinstance(x, h5py.Dataset):
                continue
            if not isinstance(y, h5py.Dataset) or x.shape != y.shape or x.dtype != y.dtype:
                problems.append(f"{name}: shape/type {x.shape} {x.dtype} != {getattr(y, 'shape', None)} {getattr(y, 'dtype', None)}")
                continue
            dx, dy = x[()], y[()]
            if x.dtype.names:
                fields = [f for f in x.dtype.names if f not in IGNORED_FIELDS]
                for f in fields:
                    if not same_array(dx[f], dy[f]):
                        problems.append(f"{name} field {f} differs")
            elif not same_array(dx, dy):
                problems.append(f"{name} differs")
        count = len(objects)
    return problems, count


if __name__ == "__main__":
    problems, count = compare(sys.argv[1], sys.argv[2])
    for p in problems:
        print(f"same_sweep: {p}")
    print(f"same_sweep: {count} objects compared, {len(problems)} differences")
    sys.exit(1 if problems else 0)
