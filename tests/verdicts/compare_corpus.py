#!/usr/bin/python3
"""Compares two verdict corpora made by tests/verdicts/make_corpus.sh, bit for bit:

  compare_corpus.py OLD_DIR NEW_DIR [--ignore-report-fields F,G,...]

- every NAME.h5 of both: the /runs rows field by field (wall_time_s excepted: a timing), and
  every dataset under /trajectories, /channels, /figures, /time, as bytes;
- NAME.rc, NAME.analyze.rc: the exit codes;
- NAME.analyze.json: as text, with the "seconds" field (a timing) removed;
- NAME.analyze.txt and NAME.log: as text, with the timings removed (the banner's "X s, Y
  samples/s", "wall time" lines).
Prints one line per difference and a summary; exit 0 when there is none, else 1.
"""
import os
import re
import sys

import h5py
import numpy as np

old, new = sys.argv[1], sys.argv[2]
differences = []


def differ(what):
    differences.append(what)
    print("DIFFERS: " + what)


def text(path, kind):
    if not os.path.exists(path):
        return None
    with open(path, "rb") as f:
        t = "\n" + f.read().decode("utf-8", "backslashreplace")
    t = re.sub(r"[^\s'\"(]*/([^/\s'\"]+\.h5)", r"CORPUS/\1", t)  # the corpus folder is not compared
    if kind == "json":
        t = re.sub(r'\n *"seconds": [^\n]*', "", t)
    else:
        t = re.sub(r"samples, [0-9.e+-]+ s, [0-9.e+-]+ samples/s", "samples, (timing)", t)
        t = re.sub(r"\n[^\n]*wall time[^\n]*", "", t)
        t = re.sub(r"\n[^\n]*(elapsed|runs/s|ETA)[^\n]*", "", t)
    return t


def datasets(f):
    out = {}
    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and name != "runs":
            out[name] = obj
    f.visititems(visit)
    return out


def compare_h5(name):
    a, b = os.path.join(old, name + ".h5"), os.path.join(new, name + ".h5")
    if not (os.path.exists(a) and os.path.exists(b)):
        if os.path.exists(a) != os.path.exists(b):
            differ(f"{name}.h5 exists in only one corpus")
        return
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        ra, rb = fa["runs"][...], fb["runs"][...]
        if ra.dtype != rb.dtype or ra.shape != rb.shape:
            differ(f"{name}.h5: /runs dtype or shape {ra.dtype} {ra.shape} vs {rb.dtype} {rb.shape}")
        else:
            for field in ra.dtype.names:
                if field == "wall_time_s":
                    continue
                if ra[field].tobytes() != rb[field].tobytes():
                    rows = [i for i in range(len(ra)) if ra[field][i].tobytes() != rb[field][i].tobytes()]
                    differ(f"{name}.h5: /runs {field} differs in rows {rows[:10]}: "
                           f"{ra[field][rows[0]]!r} vs {rb[field][rows[0]]!r}")
        da, db = datasets(fa), datasets(fb)
        if set(da) != set(db):
            differ(f"{name}.h5: datasets {sorted(set(da) ^ set(db))} in only one file")
        for k in sorted(set(da) & set(db)):
            x, y = da[k][()], db[k][()]
            def raw(v):
                if isinstance(v, np.ndarray) and v.dtype != object:
                    return v.tobytes()
                return repr(v.tolist() if isinstance(v, np.ndarray) else v).encode()
            xb, yb = raw(x), raw(y)
            if xb != yb:
                differ(f"{name}.h5: /{k} differs")


names = sorted({f.rsplit(".", 1)[0] for f in os.listdir(old) if f.endswith(".rc") and not f.endswith(".analyze.rc")} |
               {f[: -len(".analyze.rc")] for f in os.listdir(old) if f.endswith(".analyze.rc")})
compared = 0
for name in names:
    compare_h5(name)
    for suffix, kind in [(".rc", "txt"), (".analyze.rc", "txt"), (".analyze.json", "json"), (".analyze.txt", "txt"),
                         (".log", "txt")]:
        ta, tb = text(os.path.join(old, name + suffix), kind), text(os.path.join(new, name + suffix), kind)
        if ta is None and tb is None:
            continue
        compared += 1
        if ta != tb:
            if ta is None or tb is None:
                differ(f"{name}{suffix} exists in only one corpus")
                continue
            la, lb = ta.splitlines(), tb.splitlines()
            first = next((i for i in range(min(len(la), len(lb))) if la[i] != lb[i]), min(len(la), len(lb)))
            differ(f"{name}{suffix}, line {first + 1}: {la[first] if first < len(la) else '<end>'!r} vs "
                   f"{lb[first] if first < len(lb) else '<end>'!r}")
print(f"compare_corpus: {len(names)} cases, {compared} outputs compared, {len(differences)} differences")
sys.exit(1 if differences else 0)
