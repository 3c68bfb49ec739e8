#!/usr/bin/env bash
# A law module's run against the same law built in (docs/writing-a-law.md, Targets): builds the
# unedited copy of slotine_li_known_kinematics (atc law new --from, atc law build), then runs the
# same sweep with each, interleaved (the order alternating), and prints the medians of the CPU
# time (user + sys) and of the real time, and the ratio module / built in. The sweeps are bit for
# bit the same (tests/law/law_module_test.sh); only the cost is compared.
#   bash bench/law_module.sh BUILD/bin/atc [ROUNDS] [RUNS]
set -euo pipefail
atc=$(realpath "$1") rounds=${2:-5} runs=${3:-40}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$atc" law new bench_copy --dir "$tmp/law" --from slotine_li_known_kinematics >/dev/null
"$atc" law build "$tmp/law"
cat >"$tmp/sweep.ini" <<INI
[solver]
t_final = 10
[output]
verify = false
[sweep]
runs = $runs
seed = 3
initial.theta_d_hat = factor 0.5 1.5
INI
measure() {  # measure TYPE ROUND: "cpu real" of one sweep on one thread
  local extra=()
  [[ $1 == bench_copy ]] && extra=(--controller.law_path="$tmp/law")
  local s e
  s=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$tmp/time" "$atc" sweep --config "$tmp/sweep.ini" --controller.type="$1" "${extra[@]}" \
    --threads 1 --output "$tmp/$1-$2.h5" --force -q
  e=$(date +%s.%N)
  echo "$(awk '{print $1 + $2}' "$tmp/time") $(echo "$e - $s" | bc)"
}
: >"$tmp/results"
for r in $(seq 1 "$rounds"); do
  if (( r % 2 )); then order="slotine_li_known_kinematics bench_copy"; else order="bench_copy slotine_li_known_kinematics"; fi
  for t in $order; do echo "$t $(measure "$t" "$r")" >>"$tmp/results"; done
done
"$py" - "$tmp/results" "$rounds" "$runs" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
for i, what in ((1, "cpu"), (2, "real")):
    b = statistics.median(float(r[i]) for r in rows if r[0] == "slotine_li_known_kinematics")
    m = statistics.median(float(r[i]) for r in rows if r[0] == "bench_copy")
    print(f"{what:4s} time, median of {sys.argv[2]} interleaved sweeps of {sys.argv[3]} runs: built in {b:.3f} s, module {m:.3f} s, module / built in {m / b:.3f}")
PY
