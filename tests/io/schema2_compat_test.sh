#!/usr/bin/env bash
# Files of schema atc.run/2 (tests/data/schema2, written by atc at cc267c9, before the effects):
# `atc analyze` gives the verdicts of that release (exit code, per run: status, pass, and every
# check's pass), and `atc run --from` replays run 0 of each bit for bit (every stored block).
#   schema2_compat_test.sh ATC PYTHON SOURCE_DIR
set -euo pipefail
ATC="$1"; PYTHON="$2"; SRC="$3"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
for name in paper_tracking cheah_tracking sweep6; do
  f="$SRC/tests/data/schema2/$name.h5"
  rc=0; "$ATC" analyze "$f" --json "$tmp/$name.json" > /dev/null || rc=$?
  [[ $rc == 0 ]] || { echo "FAIL: atc analyze $name exited $rc (the release: 0)"; exit 1; }
  "$PYTHON" - "$SRC/tests/data/schema2/$name.analyze.json" "$tmp/$name.json" <<'PY'
import json, sys
old, new = (json.load(open(p)) for p in sys.argv[1:3])
assert new["schema"] == "atc.run/2", new["schema"]
assert old["runs_passed"] == new["runs_passed"], (old["runs_passed"], new["runs_passed"])
assert len(old["runs"]) == len(new["runs"])
for a, b in zip(old["runs"], new["runs"]):
    assert (a["run"], a["status"], a["pass"]) == (b["run"], b["status"], b["pass"]), (a["run"], b["run"])
    for name, c in a["checks"].items():
        assert b["checks"][name]["pass"] == c["pass"], (a["run"], name)
PY
  "$ATC" run --from "$f" --run 0 --output "$tmp/$name.replay.h5" -q || { echo "FAIL: run --from $name"; exit 1; }
  "$PYTHON" - "$f" "$tmp/$name.replay.h5" <<'PY'
import sys
import h5py, numpy as np
with h5py.File(sys.argv[1], "r") as a, h5py.File(sys.argv[2], "r") as b:
    names = [n.decode() if isinstance(n, bytes) else n for n in a["trajectories"].attrs["names"]]
    for n in names:
        x, y = a["trajectories/" + n][0], b["trajectories/" + n][0]
        assert np.array_equal(x, y, equal_nan=True), (sys.argv[1], n, np.nanmax(np.abs(x - y)))
    assert b.attrs["schema"] in (b"atc.run/4", "atc.run/4")
PY
  echo "ok: $name"
done
