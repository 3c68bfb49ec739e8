#!/usr/bin/env bash
# Builds and checks a law module of examples/laws as a user would (docs/writing-a-law.md): in a
# copy of its folder (the source tree is not written), atc law build, atc law check, a run of its
# configuration and atc analyze on it, and atc sens --check-gradient on its sensitivity model. Each
# step's time is printed.
#   examples/laws/check_example.sh ATC EXAMPLE_DIR
set -euo pipefail
ATC="$(realpath "$1")"
EX="$(realpath "$2")"
name="$(basename "$EX")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_law_example.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
cp -r "$EX" "$tmp/$name"
rm -rf "$tmp/$name/build" "$tmp/$name/$name.so"
step() {
  local what="$1"
  shift
  local t0 t1
  t0=$(date +%s.%N)
  "$@"
  t1=$(date +%s.%N)
  printf 'step %-28s %6.1f s\n' "$what" "$(awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }')"
}
step "atc law build" "$ATC" law build "$tmp/$name"
step "atc law check" "$ATC" law check "$name" --law-path "$tmp/$name"
step "atc run (its .ini)" "$ATC" run --config "$tmp/$name/$name.ini" --controller.law_path="$tmp/$name" --output "$tmp/run.h5" -q
step "atc analyze" env ATC_LAW_PATH="$tmp/$name" "$ATC" analyze "$tmp/run.h5"
# The module's sensitivity model (its second unit) against central differences of its own runs
# (exit 4 if they disagree): a gain, an initial estimate, the true plant and the camera.
step "atc sens --check-gradient" "$ATC" sens --config "$tmp/$name/$name.ini" --controller.law_path="$tmp/$name" --solver.t_final=2 \
  --params controller.kp,controller.alpha,initial.theta_d_hat[2],robot.l1,camera.v1 --costs tracking_ise,effort --check-gradient
echo "example $name: built, checked, run, analyzed, and its gradients checked"
