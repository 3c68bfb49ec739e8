#!/usr/bin/env bash
# Sweep throughput, scaling and memory, all measured in one run (the machine is shared: compare
# the ratios, not the absolute numbers).
#   bash bench/sweep_scaling.sh [ATC] [RUNS]     (defaults: build/bin/atc, 300; ATC_BENCH_BIG=1 adds the 100k run)
# The MPI rows run atc-mpi beside ATC (ATC_MPI=... to choose another): atc itself has no MPI.
# Prints runs/s on 1 and 2 threads, for two independent single-thread processes side by side,
# and for 1 and 2 MPI ranks; the peak resident memory of a 100,000-run save=summary sweep and of
# save=full sweeps of RUNS and 4*RUNS runs; and atc analyze's throughput against the sweep's.
set -euo pipefail
atc=${1:-build/bin/atc}
atc_mpi=${ATC_MPI:-$(dirname "$atc")/atc-mpi}
runs=${2:-300}
cfg=experiments/mc_initial_estimates.ini
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

now() { date +%s.%N; }
rate() { /usr/bin/python3 -c "print(f'{$1 / ($3 - $2):.1f}')"; }
# Throughput is measured on estimates within 20 % of the truth, where every run succeeds: a
# sweep that exits non-zero (3: some runs failed) makes mpirun spend ~2 s aborting the job.
narrow=("--sweep.initial.theta_d_hat=factor uniform 0.8 1.2" "--sweep.initial.theta_k_hat=factor uniform 0.8 1.2")
sweep() { "$atc" sweep -q --config "$cfg" --output.save=summary --runs "$runs" "${narrow[@]}" "$@"; }

t0=$(now); sweep -o "$dir/t1.h5" --threads 1 || true; t1=$(now)
r1=$(rate "$runs" "$t0" "$t1")
t0=$(now); sweep -o "$dir/t2.h5" --threads 2 || true; t1=$(now)
r2=$(rate "$runs" "$t0" "$t1")
t0=$(now)
sweep -o "$dir/p1.h5" --threads 1 --seed 11 & a=$!
sweep -o "$dir/p2.h5" --threads 1 --seed 12 & b=$!
wait $a || true; wait $b || true
t1=$(now)
rp=$(rate "$((2 * runs))" "$t0" "$t1")
rm1=n/a
rm=n/a
if command -v mpirun >/dev/null && [ -x "$atc_mpi" ]; then
  mpi() {  # mpi N OUT: the same sweep on N MPI ranks
    mpirun --oversubscribe -n "$1" "$atc_mpi" sweep -q --config "$cfg" --output.save=summary --runs "$runs" \
      "${narrow[@]}" -o "$2" >/dev/null 2>&1 || true
  }
  t0=$(now); mpi 1 "$dir/m1.h5"; t1=$(now)
  rm1=$(rate "$runs" "$t0" "$t1")
  t0=$(now); mpi 2 "$dir/m2.h5"; t1=$(now)
  rm=$(rate "$runs" "$t0" "$t1")
fi
echo "sweep throughput ($runs runs of $cfg with factors U(0.8, 1.2), save=summary, runs/s):"
echo "  1 thread                         $r1"
echo "  2 threads                        $r2"
echo "  2 independent 1-thread processes $rp   (2 threads reach $(/usr/bin/python3 -c "print(f'{100*$r2/$rp:.0f}')") %)"
echo "  1 MPI rank                       $rm1"
echo "  2 MPI ranks                      $rm   (2 ranks reach $( [ "$rm" = n/a ] && echo n/a || /usr/bin/python3 -c "print(f'{100*$rm/$rp:.0f}')") %)"

peak() { /usr/bin/time -f %M "$@" 2>&1 >/dev/null | tail -1; }
echo "peak resident memory (KiB):"
if [ "${ATC_BENCH_BIG:-0}" = 1 ]; then  # about 4 minutes
  echo "  100000 runs, save=summary, t_final = 1 s: $(peak "$atc" sweep -q --config "$cfg" --output.save=summary --runs 100000 --solver.t_final=1 -o "$dir/big.h5" || true)"
fi
for n in "$runs" "$((4 * runs))"; do
  echo "  $n runs, save=full at 100 Hz:        $(peak "$atc" sweep -q --config "$cfg" --runs "$n" -o "$dir/full$n.h5" || true)   file $(du -k "$dir/full$n.h5" | cut -f1) KiB"
done

t0=$(now); "$atc" sweep -q --config "$cfg" --runs "$runs" -o "$dir/an.h5" --output.verify=false || true; t1=$(now)
samples=$(/usr/bin/python3 -c "import h5py, numpy as np; print(int(np.isfinite(h5py.File('$dir/an.h5')['trajectories/V'][:]).sum()))")
produced=$(rate "$samples" "$t0" "$t1")
out=$("$atc" analyze -q "$dir/an.h5" | head -1)
echo "analysis: the sweep produced $produced samples/s; $out"
