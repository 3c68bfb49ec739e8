#!/usr/bin/env bash
# Under AddressSanitizer (scripts/sanitize.sh's build, where `atc law build` compiles a module with
# atc's own sanitizer flags): a law module that reads past its declared state is caught by the
# checks a user runs, `atc law check` and `atc run`, not left to return numbers.
#   tests/law/law_overread_test.sh ATC
# - the control: a module made with `atc law new ok --from slotine_li_known_kinematics` and not
#   edited passes atc law check under ASan (exit 0), so what follows is the edit's doing;
# - the over-read: the same module, one line edited so that its torque reads own.coeff(kStates),
#   the entry after its last declared state (Eigen's coeff() has no bounds check, as a raw
#   pointer has none). Its own block is the last of the loop's state, so the read is past the
#   state vector: atc law check and atc run must both fail with ASan's buffer-overflow report
#   naming the module's source line, and atc run must leave no output file.
# The temporary folder is removed on exit.
set -euo pipefail
if [[ $# -ne 1 ]]; then
  echo "usage: $0 ATC" >&2
  exit 2
fi
ATC="$(realpath "$1")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_law_overread.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
unset ATC_LAW_PATH
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }
# The module is loaded into a sanitized atc; leaks of the test's own early exit are not the point.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=0:halt_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

grep -q -- '-fsanitize=address' "$(dirname "$(dirname "$ATC")")/atc-law-build.txt" 2>/dev/null ||
  { echo "law_overread_test.sh: $ATC is not a sanitizer build (its atc-law-build.txt lacks -fsanitize=address)" >&2; exit 2; }

# The control.
"$ATC" law new ok --dir "$tmp/ok" --from slotine_li_known_kinematics >/dev/null
"$ATC" law build "$tmp/ok" --no-sensitivities >/dev/null
rc=0
"$ATC" law check ok --law-path "$tmp/ok" --states 20 >"$tmp/ok.txt" 2>&1 || rc=$?
if [[ $rc -eq 0 ]] && grep -q "^pass: ok" "$tmp/ok.txt"; then
  pass "the unedited module passes atc law check under ASan"
else
  fail "the unedited module: atc law check exit $rc"
  cat "$tmp/ok.txt" >&2
fi

# The over-read: one line of the copy edited.
"$ATC" law new past --dir "$tmp/past" --from slotine_li_known_kinematics >/dev/null
header="$tmp/past/past.h"
line='const model::Vec5<T> theta_d_hat = own.template segment<5>(0);'
grep -qF "$line" "$header" || { echo "law_overread_test.sh: $header lacks the line to edit: '$line'" >&2; exit 1; }
sed -i "s|$line|$line const T past_the_end = own.coeff(kStates);|" "$header"
sed -i 's|c.tau = fb \* (c.J.transpose()|c.tau = past_the_end * model::Vec2<T>::Zero() + fb * (c.J.transpose()|' "$header"
grep -q 'past_the_end \* model' "$header" || { echo "law_overread_test.sh: the torque line of $header was not edited" >&2; exit 1; }
"$ATC" law build "$tmp/past" --no-sensitivities >/dev/null
edited=$(grep -n 'own.coeff(kStates)' "$header" | cut -d: -f1)

# caught WHAT CMD...: a non-zero exit, ASan's overflow report, a frame at the edited line.
caught() {
  local what="$1"
  shift
  local rc=0
  "$@" >"$tmp/stdout" 2>"$tmp/stderr" || rc=$?
  if [[ $rc -eq 0 ]]; then fail "$what: exit 0, the over-read was not caught"; return; fi
  if ! grep -qE 'ERROR: AddressSanitizer: (stack|heap|global)-buffer-overflow' "$tmp/stderr"; then
    fail "$what: exit $rc without ASan's buffer-overflow report"
    tail -20 "$tmp/stderr" >&2
    return
  fi
  if ! grep -qE "past\.h:$edited" "$tmp/stderr"; then
    fail "$what: ASan's report does not name past.h:$edited"
    grep -E '^ +#[0-9]' "$tmp/stderr" | head -8 >&2
    return
  fi
  pass "$what caught (exit $rc): $(grep -oE 'AddressSanitizer: [a-z-]+' "$tmp/stderr" | head -1) at past.h:$edited"
}
caught "atc law check of the over-reading module" "$ATC" law check past --law-path "$tmp/past" --states 20
cat >"$tmp/run.ini" <<INI
[solver]
t_final = 0.2
[controller]
type = past
law_path = $tmp/past
INI
caught "atc run of the over-reading module" "$ATC" run --config "$tmp/run.ini" --output "$tmp/out.h5"
[[ -e "$tmp/out.h5" ]] && fail "atc run of the over-reading module left $tmp/out.h5"
[[ $fails -eq 0 ]] || exit 1
echo "law_overread_test.sh: all passed"
