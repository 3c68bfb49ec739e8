#!/usr/bin/env bash
# docs/configuration.md is generated from the key table: it must be exactly what
# `atc run --help-markdown` prints, so that a key added, renamed or re-documented in
# src/experiment/config_keys.cc (or a law added to the registry) cannot leave the manual stale.
#
# usage: configuration_doc_test.sh ATC SOURCE_DIR
# Exit 0: the committed file is current; 1: it is stale (the difference is shown, and the command
# that regenerates it).
set -uo pipefail
atc=${1:?usage: configuration_doc_test.sh ATC SOURCE_DIR}
src=${2:?usage: configuration_doc_test.sh ATC SOURCE_DIR}
doc="$src/docs/configuration.md"
tmp=$(mktemp -d) || exit 1
trap 'rm -rf "$tmp"' EXIT

if ! "$atc" run --help-markdown >"$tmp/configuration.md" 2>"$tmp/err"; then
  echo "FAIL: atc run --help-markdown failed:"; cat "$tmp/err"; exit 1
fi
# The generated text must be a table per section of every key --help lists.
keys=$("$atc" run --help | grep -cE '^  [a-z_]+\.[a-z_0-9]+ = ')
rows=$(grep -cE '^\| `[a-z_]+\.[a-z_0-9]+` \|' "$tmp/configuration.md")
if [[ "$keys" -eq 0 || "$keys" -ne "$rows" ]]; then
  echo "FAIL: --help lists $keys keys, --help-markdown has $rows key rows"; exit 1
fi
if [[ ! -f "$doc" ]]; then
  echo "FAIL: $doc is missing; make it with: build/bin/atc run --help-markdown > docs/configuration.md"; exit 1
fi
if ! diff -u "$doc" "$tmp/configuration.md" >"$tmp/diff"; then
  echo "FAIL: docs/configuration.md is stale; regenerate it with:"
  echo "  build/bin/atc run --help-markdown > docs/configuration.md"
  head -n 60 "$tmp/diff"
  exit 1
fi
echo "ok: docs/configuration.md is what atc run --help-markdown prints ($rows keys)"
