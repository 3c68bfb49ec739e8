#!/usr/bin/env bash
# Files of schema atc.run/3 (tests/data/schema3, written by atc at 071486c, before issue 27):
# loops with effects whose figure list is the first of today's (tau_held_change_median and
# tau_held_flip_fraction came after it) and whose /runs has no `method`.
# - `atc analyze` gives the verdicts of that release as today's verdicts say them (a pass outside
#   the theory is `not judged`, exit 5), every check's pass, and the same stored figures and
#   robustness figures, under their stored names;
# - `atc run --from` replays run 0 of each bit for bit (every stored block), into an atc.run/4
#   file with today's figures (the stored ones first, equal) and /runs `method` = bdf;
# - a copy whose figures are NOT the first of the model's (two swapped) is refused, exit 2.
#   schema3_compat_test.sh ATC PYTHON SOURCE_DIR
set -euo pipefail
ATC="$1"; PYTHON="$2"; SRC="$3"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
for name in hold_camera torque_limits camera_sweep4; do
  f="$SRC/tests/data/schema3/$name.h5"
  rc=0; "$ATC" analyze "$f" --json "$tmp/$name.json" > /dev/null || rc=$?
  "$PYTHON" - "$SRC/tests/data/schema3/$name.analyze.json" "$tmp/$name.json" "$rc" <<'PY'
import json, sys
old, new = (json.load(open(p)) for p in sys.argv[1:3])
rc = int(sys.argv[3])
assert new["schema"] == "atc.run/3", new["schema"]
assert len(old["runs"]) == len(new["runs"])
# The release's verdicts (report schema 1: pass true / false), as today's verdicts say them
# (report schema 2): a run that passed within the theory passes; one that passed outside it
# (a sampled camera, a held torque) is not judged, its checks reported (docs/verification.md).
expected = []
for a, b in zip(old["runs"], new["runs"]):
    assert (a["run"], a["status"]) == (b["run"], b["status"]), (a["run"], b["run"])
    want = "fail" if not a["pass"] else ("not_judged" if b["theory"] == "outside" else "pass")
    assert b["verdict"] == want, (a["run"], a["pass"], b["theory"], b["verdict"])
    expected.append(want)
    for name, c in a["checks"].items():
        assert b["checks"][name]["pass"] == c["pass"], (a["run"], name)
    assert a["figures"] == b["figures"], (a["run"], a["figures"], b["figures"])  # the stored names only
    assert a["robustness"] == b["robustness"], (a["run"], a["robustness"], b["robustness"])
assert new["runs_passed"] == expected.count("pass") and new["runs_failed"] == expected.count("fail"), new
want_rc = 4 if "fail" in expected else 5 if "not_judged" in expected else 0
assert rc == want_rc, f"atc analyze exited {rc}, expected {want_rc} for verdicts {expected}"
PY
  rc=0; "$ATC" run --from "$f" --run 0 --output "$tmp/$name.replay.h5" -q || rc=$?
  [[ $rc == 0 || $rc == 5 ]] || { echo "FAIL: run --from $name exited $rc"; exit 1; }
  "$PYTHON" - "$f" "$tmp/$name.replay.h5" <<'PY'
import sys
import h5py, numpy as np
with h5py.File(sys.argv[1], "r") as a, h5py.File(sys.argv[2], "r") as b:
    names = [n.decode() if isinstance(n, bytes) else n for n in a["trajectories"].attrs["names"]]
    for n in names:
        x, y = a["trajectories/" + n][0], b["trajectories/" + n][0]
        assert np.array_equal(x, y, equal_nan=True), (sys.argv[1], n, np.nanmax(np.abs(x - y)))
    assert b.attrs["schema"] in (b"atc.run/4", "atc.run/4")
    old = [n.decode() for n in a["figures/names"][()]]
    new = [n.decode() for n in b["figures/names"][()]]
    assert new[:len(old)] == old and new[len(old):] == ["tau_held_change_median", "tau_held_flip_fraction"], new
    run = int(np.flatnonzero(a["runs"]["run"] == 0)[0])
    assert np.array_equal(a["figures/values"][run], b["figures/values"][0][:len(old)], equal_nan=True)
    assert b["runs"]["method"][0] == b"bdf", b["runs"]["method"][0]
PY
  echo "ok: $name"
done
# Not a prefix: refused by name, nothing written.
cp "$SRC/tests/data/schema3/torque_limits.h5" "$tmp/swapped.h5"
"$PYTHON" - "$tmp/swapped.h5" <<'PY'
import sys
import h5py
with h5py.File(sys.argv[1], "r+") as f:
    names = list(f["figures/names"][()])
    names[-1], names[-2] = names[-2], names[-1]
    f["figures/names"][...] = names
PY
for cmd in "analyze $tmp/swapped.h5" "run --from $tmp/swapped.h5 --run 0 --output $tmp/swapped.replay.h5"; do
  rc=0; "$ATC" $cmd > "$tmp/out" 2> "$tmp/err" || rc=$?
  [[ $rc == 2 ]] || { echo "FAIL: atc $cmd exited $rc, expected 2"; exit 1; }
  grep -q "its /figures/names are not those of controller.type = yih_wu_2020" "$tmp/err" || { echo "FAIL: atc $cmd: $(cat "$tmp/err")"; exit 1; }
  [[ ! -e "$tmp/swapped.replay.h5" ]] || { echo "FAIL: a file was written"; exit 1; }
done
echo "ok: a figure list that is not the first of the model's is refused"
