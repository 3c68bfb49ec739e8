#!/usr/bin/env bash
# A transpose_jacobian_adaptive sweep written by atc at 071486c, before controller.gamma_g, with
# Gamma_g spelled as entries 4-5 of controller.gamma_d (tests/data/legacy_gamma/README.md):
# today's atc writes the other shard of the same sweep with the same configuration text and
# config_hash (so atc merge joins the two), and `atc run --from` replays its run 0 bit for bit.
#   legacy_gamma_test.sh ATC PYTHON SOURCE_DIR
set -euo pipefail
ATC="$1"; PYTHON="$2"; SRC="$3"
d="$SRC/tests/data/legacy_gamma"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
"$ATC" sweep -q --threads 1 --config "$d/transpose_legacy.ini" --shard 1/2 -o "$tmp/shard1.h5"
"$ATC" merge "$tmp/merged.h5" "$d/shard0_071486c.h5" "$tmp/shard1.h5" || { echo "FAIL: atc merge refused the shards"; exit 1; }
"$ATC" run --from "$d/shard0_071486c.h5" --run 0 --output "$tmp/replay.h5" -q || { echo "FAIL: run --from"; exit 1; }
"$PYTHON" - "$d/shard0_071486c.h5" "$tmp/shard1.h5" "$tmp/replay.h5" "$tmp/merged.h5" <<'PY'
import sys
import h5py, numpy as np
def text(v):
    v = v[()] if hasattr(v, "shape") else v
    return v.decode() if isinstance(v, bytes) else str(v)
with h5py.File(sys.argv[1], "r") as old, h5py.File(sys.argv[2], "r") as new, \
     h5py.File(sys.argv[3], "r") as replay, h5py.File(sys.argv[4], "r") as merged:
    # Today's ToIni leaves out the keys of the other trajectory types (they are refused as input,
    # docs/input-ranges.md); every other line is the 071486c text, and the identity is the same.
    other = ("center =", "radius =", "omega =", "offset =")
    kept = [l for l in text(old["config"]).splitlines() if not l.startswith(other)]
    assert kept == text(new["config"]).splitlines(), "the resolved configuration changed"
    assert "gamma_g" not in text(new["config"])
    assert text(old.attrs["config_hash"]) == text(new.attrs["config_hash"]), (old.attrs["config_hash"], new.attrs["config_hash"])
    assert merged["runs"].shape[0] == 4, merged["runs"].shape
    names = [n.decode() if isinstance(n, bytes) else n for n in old["trajectories"].attrs["names"]]
    assert "theta_g_hat" in names, names
    for n in names:
        x, y = old["trajectories/" + n][0], replay["trajectories/" + n][0]
        assert np.array_equal(x, y, equal_nan=True), (n, np.nanmax(np.abs(x - y)))
    print("ok: config_hash", text(new.attrs["config_hash"]), "and run 0 bit for bit")
PY
