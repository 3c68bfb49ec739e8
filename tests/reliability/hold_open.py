"""Holds an HDF5 file open for writing while another command reads it.

usage: /usr/bin/python3 hold_open.py GOOD.h5 TARGET.h5 {full|half} -- COMMAND...

Creates TARGET.h5 with h5py, copies into it the attributes and all (full) or the first half
(half) of the top-level objects of GOOD.h5, flushes, runs COMMAND while the file is still open
for writing, then closes it. Exits with COMMAND's exit code (128 + signal if it was killed), so
the caller sees what the command did with a file that is still being written. Deterministic: the
command runs only once the file is in its half-written state.
"""
import subprocess
import sys

import h5py


def main():
    good, target, how = sys.argv[1], sys.argv[2], sys.argv[3]
    assert sys.argv[4] == "--"
    command = sys.argv[5:]
    f = h5py.File(target, "w")
    with h5py.File(good, "r") as g:
        for k, v in g.attrs.items():
            f.attrs[k] = v
        names = sorted(g.keys())
        if how == "half":
            names = names[: len(names) // 2]
        for name in names:
            g.copy(name, f)
    f.flush()
    try:
        r = subprocess.run(command, timeout=60)
        code = r.returncode if r.returncode >= 0 else 128 - r.returncode
    except subprocess.TimeoutExpired:
        code = 124
    f.close()
    sys.exit(code)


if __name__ == "__main__":
    main()
