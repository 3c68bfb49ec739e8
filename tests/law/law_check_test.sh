#!/usr/bin/env bash
# atc law check on every built-in law (atc run --help lists them): each passes (exit 0, a table
# whose every row says yes); on a mutant of a built-in law (controller.mutation, the sign errors
# the laws declare) the suite fails with exit 4, naming the identity.
#   tests/law/law_check_test.sh ATC
set -euo pipefail
ATC="$(realpath "$1")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_law_check.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
mapfile -t laws < <("$ATC" run --help 2>&1 | awk '/^controller types/ {f = 1; next} f && /^  [A-Za-z0-9_]+( \(default\))?$/ {print $1}')
[[ ${#laws[@]} -ge 4 ]] || { echo "FAIL: atc run --help lists ${#laws[@]} laws" >&2; exit 1; }
for law in "${laws[@]}"; do
  rc=0
  "$ATC" law check "$law" --states 100 >"$tmp/$law.txt" 2>&1 || rc=$?
  if [[ $rc -eq 0 ]] && ! grep -q "  NO" "$tmp/$law.txt" && grep -q "^pass: $law" "$tmp/$law.txt"; then
    echo "ok: atc law check $law passes"
  else
    echo "FAIL: atc law check $law: exit $rc" >&2
    cat "$tmp/$law.txt" >&2
    fails=$((fails + 1))
  fi
done
cat "$tmp/${laws[0]}.txt"
# A mutant: the suite must fail it (exit 4), the identity row saying NO.
rc=0
"$ATC" law check slotine_li_known_kinematics --states 50 --controller.mutation=feedback_sign >"$tmp/mutant.txt" 2>&1 || rc=$?
if [[ $rc -eq 4 ]] && grep -q "certificate identity.* NO" "$tmp/mutant.txt"; then
  echo "ok: a mutant fails atc law check (exit 4): $(grep 'certificate identity' "$tmp/mutant.txt")"
else
  echo "FAIL: the mutant feedback_sign: exit $rc" >&2
  cat "$tmp/mutant.txt" >&2
  fails=$((fails + 1))
fi
[[ $fails -eq 0 ]] || exit 1
