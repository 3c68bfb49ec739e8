#!/usr/bin/env bash
# The repository is self-contained: no tracked file refers to the material outside it that its
# first authors worked from (a folder beside the checkout). Every such reference now points to a
# page of docs/ (docs/model.md, docs/controllers.md, docs/projection.md, docs/effects.md, ...).
#
# usage: self_contained_test.sh SOURCE_DIR
# Searches the files git knows (tracked, and untracked but not ignored) when SOURCE_DIR is a git
# checkout, else every file under it except build folders. Exit 0: nothing found; 1: the offending lines are listed.
set -uo pipefail
src=${1:?usage: self_contained_test.sh SOURCE_DIR}
cd "$src" || { echo "self_contained_test: cannot enter '$src'" >&2; exit 1; }

# The patterns are assembled here so that this file does not match them itself: the folder
# beside the checkout, and the names of the sheets it held (the equations with their signs
# restored, the notes beyond the paper, the single-node Slurm notes, the paper's text).
outside="shared"
patterns=(-e "\.\./${outside}" -e "${outside}/docs" -e "${outside}/paper"
          -e "beyond-the""-paper" -e "[^/a-z_]equations""\.md" -e "^equations""\.md"
          -e "slurm-single""-node" -e "yih-wu-2020-adaptive""-task-space")

if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  # -I: text files only (the HDF5 fixtures are research data and never quote documentation).
  found=$(git grep -n -I --untracked "${patterns[@]}" -- . 2>/dev/null)
  searched="$(git ls-files --cached --others --exclude-standard | wc -l) files (tracked, and untracked but not ignored)"
else
  found=$(grep -rnI "${patterns[@]}" --exclude-dir=.git --exclude-dir='build*' --exclude-dir=results . 2>/dev/null)
  searched="the files under $src"
fi

if [[ -n "$found" ]]; then
  echo "FAIL: these lines refer to files outside the repository (point them to a page of docs/ instead):"
  echo "$found"
  echo "($(echo "$found" | wc -l) lines)"
  exit 1
fi
echo "ok: no reference to files outside the repository in $searched"
