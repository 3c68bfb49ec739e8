#!/bin/bash
# Feeds the batch file a running sweep is still writing (OUT.h5.parts/batch-*.h5.tmp) to the
# readers, and a byte copy of it taken mid-write, then stops the sweep with SIGINT.
#
# usage: while_sweep_runs.sh ATC WORKDIR
#   WORKDIR/sweep/   the sweep's output folder (made here)
#   WORKDIR/out/     where the readers are told to write (must stay empty)
#   WORKDIR/res/     per reader N: N.cmd, N.rc, N.err
# Exit status: 0 if the readers ran while the batch was open, 1 if the batch never appeared.
set -u
atc=$1
work=$2
mkdir -p "$work/sweep" "$work/out" "$work/res"
# 20000 runs of 10 s on one thread take minutes (about 7 ms a run on an idle core); the first
# batch stays open all along (--checkpoint-seconds 1000), from the first finished run on. The
# sweep is stopped below with SIGINT; `timeout` bounds it if this script dies first.
timeout -s INT 120 "$atc" sweep -q --threads 1 --runs 20000 --checkpoint-seconds 1000 -o "$work/sweep/sw.h5" \
  --solver.t_final=10 --output.rate_hz=100 >"$work/sweep.log" 2>&1 </dev/null &
pid=$!
tmp=
for _ in $(seq 600); do
  tmp=$(ls "$work"/sweep/sw.h5.parts/*.h5.tmp 2>/dev/null | head -1)
  [ -n "$tmp" ] && break
  sleep 0.05
done
if [ -z "$tmp" ]; then
  kill -INT $pid 2>/dev/null
  wait $pid
  exit 1
fi
# Let the sweep append a few more runs, then copy the file as it is at this moment.
sleep 0.2
cp "$tmp" "$work/snapshot.h5"
n=0
reader() {
  n=$((n + 1))
  printf '%s\n' "$*" >"$work/res/$n.cmd"
  timeout -k 5 60 "$@" >/dev/null 2>"$work/res/$n.err" </dev/null
  echo $? >"$work/res/$n.rc"
}
for f in "$tmp" "$work/snapshot.h5"; do
  reader "$atc" analyze "$f" --json "$work/out/report.json"
  reader "$atc" merge "$work/out/merged.h5" "$f"
  reader "$atc" run --from "$f" --run 0 -o "$work/out/replay.h5"
  reader env HDF5_USE_FILE_LOCKING=FALSE "$atc" analyze "$f"
done
# Was the batch still open when the readers were done? (It is, unless the sweep ended.)
[ -e "$tmp" ] && echo open >"$work/res/still_open"
kill -INT $pid 2>/dev/null
wait $pid
exit 0
