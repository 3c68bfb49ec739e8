#!/usr/bin/python3
"""The README and the manual in docs/ hold together.

    check_readme.py SOURCE_DIR

Checks, each with one line per failure (exit 1 on any, 0 when all hold):
- README.md has at most 300 lines;
- it has a "## Quick start" section whose first ```sh block holds exactly the two commands
  scripts/run_paper.sh and scripts/test.sh (CI runs the second one verbatim);
- every relative link of README.md and docs/*.md ([text](target), images included) names a file
  of the repository, except the pages that other branches are writing (PENDING below), which are
  listed as pending;
- docs/index.md links every page docs/*.md (no page is unreachable from the index).
"""
import os
import re
import sys

MAX_README_LINES = 300
QUICK_START = ["scripts/run_paper.sh", "scripts/test.sh"]
# Pages linked from the README and docs/index.md that are written on other branches; remove a
# name once its page is merged (the check then requires it like any other link).
PENDING = {"docs/adding-a-law.md"}

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def links(path):
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # no links inside code blocks
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor in the same page
        yield target.split("#", 1)[0]


def main():
    src = sys.argv[1]
    bad = []
    readme = os.path.join(src, "README.md")
    lines = open(readme, encoding="utf-8").read().split("\n")
    n = len(lines) - (1 if lines and lines[-1] == "" else 0)
    if n > MAX_README_LINES:
        bad.append(f"README.md has {n} lines, more than {MAX_README_LINES}: move the detail to docs/")
    text = "\n".join(lines)
    m = re.search(r"^## Quick start\n(.*?)(?=^## )", text, flags=re.S | re.M)
    if not m:
        bad.append('README.md: no "## Quick start" section')
    else:
        block = re.search(r"```sh\n(.*?)```", m.group(1), flags=re.S)
        commands = [] if not block else [l.split("#", 1)[0].strip() for l in block.group(1).split("\n")]
        commands = [c for c in commands if c]
        if commands != QUICK_START:
            bad.append(f"README.md: the Quick start commands are {commands}, not exactly {QUICK_START}")

    pages = sorted(os.path.join(src, "docs", f) for f in os.listdir(os.path.join(src, "docs")) if f.endswith(".md"))
    pending = set()
    for page in [readme] + pages:
        here = os.path.dirname(page)
        for target in links(page):
            full = os.path.normpath(os.path.join(here, target))
            rel = os.path.relpath(full, src)
            if os.path.exists(full):
                continue
            if rel in PENDING:
                pending.add(rel)
            else:
                bad.append(f"{os.path.relpath(page, src)}: the link '{target}' names no file of the repository")

    index = os.path.join(src, "docs", "index.md")
    if not os.path.exists(index):
        bad.append("docs/index.md is missing")
    else:
        linked = {os.path.normpath(os.path.join(src, "docs", t)) for t in links(index)}
        for page in pages:
            if page != index and os.path.normpath(page) not in linked:
                bad.append(f"docs/index.md does not link {os.path.relpath(page, src)}")

    for b in bad:
        print("FAIL:", b)
    for p in sorted(pending):
        print("pending (written on another branch):", p)
    if not bad:
        print(f"ok: README.md {n} lines, Quick start {QUICK_START}, every link of README.md and "
              f"{len(pages)} docs pages resolves, docs/index.md links every page")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
