#!/usr/bin/env bash
# The tuning studies of docs/tuning.md (experiments/tune/). Writes a NEW folder
# results/tune-<UTC time>/ (results/tune-latest points to it):
#   a_slsqp.h5 .ini .json .log     study (a): the paper's run, 2 s, SLSQP
#   a_cobyla.h5 .ini .json .log    study (a): COBYLA at equal compute (see below)
#   a/                             analysis/tune.py on both: convergence, parameters, held-out
#   b.h5 ... b/                    study (b): 60 / 30 N m, from the hand-found set
#   c.h5 ... c/                    study (c): a 250 Hz camera with one frame of latency
#   d_<law>.h5 .ini .json .log     study (d): the other tracking laws tuned as in (a)
#   d/tuned/, d/paper/             study (d): the paired comparison (experiments/compare/, tracking)
#                                  with the tuned and with the paper's gains: sweeps, compare.md, figures
#   configs/                       copies of the INI files used
#
#   scripts/run_tune.sh [a] [b] [c] [d] [-- atc tune options for (b) and (c)...]
#   scripts/run_tune.sh a                                   # study (a) only
#   scripts/run_tune.sh b c -- --tune.holdout=100           # (b) and (c) with 100 held-out draws
# Equal compute: COBYLA's tune.max_evals is SLSQP's compute in value-only evaluations: its
# value-only evaluations + its gradient evaluations x the measured cost of a sensitivity solve in
# value-only solves (/tune attribute sensitivity_cost_ratio: atc tune times both kinds at the
# start, interleaved), rounded up. (A value-only solve is the bare solve plus the quadratures.)
# ATC=path/to/atc (default build/bin/atc), PYTHON (default /usr/bin/python3), THREADS (default
# nproc). Exit 3 or 4 of atc tune (a held-out run failed / failed a check) is a result recorded
# in the file, not an error. Exit status: 0, or 1 if a tune or tune.py failed otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
ATC="${ATC:-build/bin/atc}"
PYTHON="${PYTHON:-/usr/bin/python3}"
THREADS="${THREADS:-$(nproc)}"
OUT_ROOT="${OUT_ROOT:-results}"
studies=()
extra=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    a | b | c | d) studies+=("$1") ;;
    --) shift; extra=("$@"); break ;;
    *) echo "run_tune.sh: unknown argument '$1' (studies: a b c d; atc tune options after --)" >&2; exit 2 ;;
  esac
  shift
done
[[ ${#studies[@]} -eq 0 ]] && studies=(a b c d)
if [[ ! -x "$ATC" ]]; then
  echo "run_tune.sh: $ATC not found or not executable (build first, or set ATC=)" >&2
  exit 1
fi
mkdir -p "$OUT_ROOT"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
out="$OUT_ROOT/tune-$stamp"
mkdir "$out"
ln -sfn "tune-$stamp" "$OUT_ROOT/tune-latest"
mkdir "$out/configs"
cp experiments/tune/*.ini "$out/configs/"

# tune NAME INI [options...]: exit 0, 3, 4 are results
tune() {
  local name="$1" ini="$2"; shift 2
  echo "== atc tune $name ($ini $*)"
  local code=0
  /usr/bin/time -f "%e s wall, %U s user" "$ATC" tune --config "$ini" --output "$out/$name.h5" --json "$out/$name.json" \
    --threads "$THREADS" "$@" > "$out/$name.log" 2> "$out/$name.err" || code=$?
  cat "$out/$name.log"
  tail -1 "$out/$name.err"
  if [[ $code -ne 0 && $code -ne 3 && $code -ne 4 ]]; then
    echo "run_tune.sh: atc tune $name exited $code: $(tail -2 "$out/$name.err")" >&2
    exit 1
  fi
}

for s in "${studies[@]}"; do
  case "$s" in
    a)
      tune a_slsqp experiments/tune/paper_slsqp.ini
      budget=$("$PYTHON" - "$out/a_slsqp.h5" <<'EOF'
import math, sys, h5py
t = h5py.File(sys.argv[1], "r")["tune"].attrs
ng, nv = int(t["with_gradient"]), int(t["value_only"])
ratio = float(t["sensitivity_cost_ratio"])
print(math.ceil(nv + ng * ratio))
print(f"SLSQP: {ng} gradient + {nv} value-only evaluations; a sensitivity solve costs {ratio:.3f} value-only ones "
      "(measured by atc tune at the start)", file=sys.stderr)
EOF
)
      echo "COBYLA's budget at equal compute: $budget evaluations"
      tune a_cobyla experiments/tune/paper_cobyla.ini --tune.max_evals="$budget"
      "$PYTHON" analysis/tune.py "$out/a_slsqp.h5" "$out/a_cobyla.h5" --labels SLSQP,COBYLA --out "$out/a"
      ;;
    b)
      tune b experiments/tune/torque_60_30.ini "${extra[@]}"
      "$PYTHON" analysis/tune.py "$out/b.h5" --labels "(b) 60/30 N m" --out "$out/b"
      ;;
    c)
      tune c experiments/tune/camera_250hz.ini "${extra[@]}"
      "$PYTHON" analysis/tune.py "$out/c.h5" --labels "(c) 250 Hz camera" --out "$out/c"
      ;;
    d)
      # Each comparison law that tracks, tuned as yih_wu_2020 is in (a) (transpose_jacobian_adaptive
      # is set-point only), then the paired comparison of experiments/compare/ (the circle, 10 s,
      # 1000 draws) with each law's tuned gains and with the paper's, through analysis/compare.py.
      [[ -f "$out/a_slsqp.json" ]] || tune a_slsqp experiments/tune/paper_slsqp.ini
      tune d_slotine_li experiments/tune/paper_slsqp_slotine_li.ini
      tune d_cheah_liu_slotine experiments/tune/paper_slsqp_cheah_liu_slotine.ini
      mkdir -p "$out/d/tuned" "$out/d/paper"
      files_tuned=() files_paper=()
      for pair in a_slsqp:yih_wu_2020 d_cheah_liu_slotine:cheah_liu_slotine_2006 d_slotine_li:slotine_li_known_kinematics; do
        name=${pair%%:*} type=${pair#*:}
        # the tuned values, as atc tune wrote them (--json: parameters and result.values)
        mapfile -t gains < <("$PYTHON" -c 'import json, sys
j = json.load(open(sys.argv[1]))
for p, v in zip(j["parameters"], j["result"]["values"]): print(f"--{p}={v!r}")' "$out/$name.json")
        for kind in tuned paper; do
          args=()
          [[ $kind == tuned ]] && args=("${gains[@]}")
          rc=0
          "$ATC" sweep -q --config "experiments/compare/tracking_$type.ini" --output "$out/d/$kind/$type.h5" \
            --threads "$THREADS" "${args[@]}" >"$out/d/$kind/$type.log" 2>&1 || rc=$?
          if [[ $rc -ne 0 && $rc -ne 3 && $rc -ne 4 && $rc -ne 5 ]]; then
            echo "run_tune.sh: the comparison sweep $kind/$type exited $rc: $(tail -1 "$out/d/$kind/$type.log")" >&2
            exit 1
          fi
          echo "  d/$kind/$type: exit $rc ${args[*]}"
        done
        files_tuned+=("$out/d/tuned/$type.h5")
        files_paper+=("$out/d/paper/$type.h5")
      done
      pydir="$(dirname "$ATC")/../python"
      for kind in tuned paper; do
        [[ $kind == tuned ]] && files=("${files_tuned[@]}") || files=("${files_paper[@]}")
        echo "== (d) the paired comparison with the $kind gains =="
        PYTHONPATH="$pydir${PYTHONPATH:+:$PYTHONPATH}" "$PYTHON" analysis/compare.py "${files[@]}" --outdir "$out/d/$kind" \
          2>"$out/d/$kind/compare.log" | sed -n '/^## Outcomes/,/^## Where/p'
      done
      ;;
  esac
done
echo "results in $out"
