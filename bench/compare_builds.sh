#!/usr/bin/env bash
# Interleaved comparison of two atc_bench binaries (e.g. a build of an earlier commit against the
# current one): each round runs both, alternating which goes first, and prints the median time
# of each benchmark per binary and the ratio new / old.
#   bash bench/compare_builds.sh OLD/atc_bench NEW/atc_bench [ROUNDS] [FILTER]
# It prints the medians of real time, then of CPU time: on a machine shared with other work a
# process also waits for a core, which real time counts and CPU time does not.
set -euo pipefail
old=$1 new=$2 rounds=${3:-5} filter=${4:-'BM_Rhs$|BM_SolveBare/rtol_exp:8/ad_jac:1/dense_ls:0'}
py=/usr/bin/python3
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for r in $(seq 1 "$rounds"); do
  if (( r % 2 )); then order="old new"; else order="new old"; fi
  for which in $order; do
    bin=$old; [ "$which" = new ] && bin=$new
    "$bin" --benchmark_filter="$filter" --benchmark_min_time=0.5 --benchmark_format=json > "$out/$which-$r.json" 2>/dev/null
  done
done
"$py" - "$out" "$rounds" <<'PY'
import json, sys, statistics, glob, os
out, rounds = sys.argv[1], int(sys.argv[2])
for field in ("real_time", "cpu_time"):
    times = {}
    for which in ("old", "new"):
        for f in glob.glob(os.path.join(out, which + "-*.json")):
            for b in json.load(open(f))["benchmarks"]:
                times.setdefault(b["name"], {}).setdefault(which, []).append(b[field] if b["time_unit"] == "ns" else b[field] * {"us": 1e3, "ms": 1e6}[b["time_unit"]])
    print(f"{'benchmark':45s} {'old (median)':>14s} {'new (median)':>14s} {'new/old':>8s}   ({rounds} interleaved rounds, {field})")
    for name, t in sorted(times.items()):
        if "old" in t and "new" in t:
            o, n = statistics.median(t["old"]), statistics.median(t["new"])
            print(f"{name:45s} {o:12.1f}ns {n:12.1f}ns {n / o:8.3f}")
PY
