#!/usr/bin/env bash
# Full-trajectory sweeps against summary sweeps: wall time, peak memory and system calls of
# `atc sweep` with output.save = full and = summary, and the time to write the full file's bytes
# once (dd, and h5py writing one float64 dataset of the same size), at several sweep sizes.
#   bench/merge_speed.sh ATC OUTDIR [RUNS ...]      (default RUNS: 100 1000 10000)
# The configuration is experiments/mc_initial_estimates.ini cut to solver.t_final = 2 s at
# output.rate_hz = 100 (201 samples, 31 values per sample: 50 KB per run), 2 threads.
# Prints one table row per size; `reads` counts pread64 + read calls (strace -f -c), in a
# separate run from the timed one (strace slows the process). STRACE=0 skips the strace runs (their
# columns print "-"): the release before this merge made ~30 million reads at 10,000 runs, which
# strace takes an hour over.
set -euo pipefail
ATC="$1"; OUT="$2"; shift 2
SIZES=("$@"); [[ ${#SIZES[@]} -gt 0 ]] || SIZES=(100 1000 10000)
SRC="$(cd "$(dirname "$0")/.." && pwd)"
PY=/usr/bin/python3
mkdir -p "$OUT"
sweep() {  # sweep RUNS SAVE FILE [strace-output]
  local args=(sweep -q --config "$SRC/experiments/mc_initial_estimates.ini" --runs "$1" --threads 2
              --solver.t_final=2 --output.rate_hz=100 --output.save="$2" -o "$3")
  rm -rf "$3" "$3.parts"
  if [[ $# -gt 3 ]]; then
    strace -f -c -e trace=pread64,pwrite64,read,write -o "$4" "$ATC" "${args[@]}" || true
  else
    # exit 3 or 4 (some runs failed or failed a check) is a finished sweep too
    /usr/bin/time -f "%e %M" -o "$OUT/time.txt" "$ATC" "${args[@]}" || [[ $? -eq 3 || $? -eq 4 ]] || true
    [[ -f "$3" ]] || { echo "atc sweep wrote no $3" >&2; exit 1; }
    tail -1 "$OUT/time.txt"
  fi
}
calls() {  # calls STRACE-FILE NAME...: the summed call counts
  awk -v names="${*:2}" 'BEGIN { n = split(names, w, " "); for (i = 1; i <= n; i++) want[w[i]] = 1 }
       $NF in want { if ($4 == "-") dash = 1; else s += $4 } END { print dash ? "-" : s + 0 }' "$1"
}
printf "%6s %10s %10s %9s %9s %10s %12s %12s %12s %12s\n" runs summary_s full_s write_s ratio full_MB \
  full_reads full_writes summary_reads summary_writes
for R in "${SIZES[@]}"; do
  read -r ts ms < <(sweep "$R" summary "$OUT/s.h5")
  read -r tf mf < <(sweep "$R" full "$OUT/f.h5")
  bytes=$(stat -c %s "$OUT/f.h5")
  # Writing the same bytes once: dd through the page cache, and h5py (one contiguous dataset).
  tw=$( { /usr/bin/time -f "%e" dd if=/dev/zero of="$OUT/w.bin" bs=1M count=$(( (bytes + 1048575) / 1048576 )) status=none; } 2>&1 )
  th=$( { /usr/bin/time -f "%e" "$PY" -c "import h5py, numpy as np, sys
n = $bytes // 8
with h5py.File('$OUT/w.h5', 'w') as f: f['x'] = np.random.default_rng(0).random(n)" ; } 2>&1 )
  rm -f "$OUT/w.bin" "$OUT/w.h5"
  if [[ "${STRACE:-1}" != 0 ]]; then
    sweep "$R" summary "$OUT/s.h5" "$OUT/s.strace" >/dev/null
    sweep "$R" full "$OUT/f.h5" "$OUT/f.strace" >/dev/null
  else
    printf '%s\n' "- - - - pread64" "- - - - pwrite64" > "$OUT/f.strace"; cp "$OUT/f.strace" "$OUT/s.strace"
  fi
  ratio=$(awk -v f="$tf" -v s="$ts" -v w="$tw" 'BEGIN { printf "%.2f", (f - w) / s }')
  printf "%6s %10s %10s %9s %9s %10.1f %12s %12s %12s %12s   (h5py write %s s; peak RSS summary %s MB, full %s MB)\n" \
    "$R" "$ts" "$tf" "$tw" "$ratio" "$(awk -v b="$bytes" 'BEGIN { print b / 1e6 }')" \
    "$(calls "$OUT/f.strace" pread64 read)" "$(calls "$OUT/f.strace" pwrite64 write)" \
    "$(calls "$OUT/s.strace" pread64 read)" "$(calls "$OUT/s.strace" pwrite64 write)" "$th" \
    "$((ms / 1024))" "$((mf / 1024))"
  cp "$OUT/f.strace" "$OUT/full_$R.strace"; cp "$OUT/s.strace" "$OUT/summary_$R.strace"
  rm -f "$OUT/s.h5" "$OUT/f.h5"
done
