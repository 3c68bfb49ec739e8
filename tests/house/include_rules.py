#!/usr/bin/python3
"""The whiteboard rules of the layers, checked over the include graph of include/ and src/.

    model -> camera -> control -> closed_loop -> lyapunov -> sensitivity -> solver -> experiment -> analysis, io -> cli -> python

  order     a file includes no header of a higher layer; analysis and io, peers, include none of
            each other's;
  io        includes no solver, analysis or law header: it only reads and writes files (the
            simulator, the verifier and the provenance strings reach it as data); the solver's
            vocabulary, solver/settings.h (plain settings and counters, which Config names), is
            not a solver header here;
  laws      analysis, cli and python (the extension atc._core, src/python) include no law or effects
            header;
  SUNDIALS  only src/solver includes CVODE/SUNDIALS headers;
  HDF5      only src/io includes HDF5 headers.

Project includes ("...") are followed transitively; system includes (<...>) are checked where
they are written, which covers every path to them since each file in include/ and src/ is checked.
Law headers: include/atc/control/* except declarations.h (what a law declares, the vocabulary the
layers above are written in: closed_loop::Model is declared with it) and trajectory.h (the
reference trajectory, part of experiment::Config). Effects headers: closed_loop/effects.h and
lyapunov/effects_model.h.

EXEMPT lists the edges that are not followed, each with the change it waits for (none today).

  /usr/bin/python3 tests/house/include_rules.py ROOT        check the tree at ROOT (exit 1 if broken)
  /usr/bin/python3 tests/house/include_rules.py --self-test  every rule is shown to catch its breach
"""
import os
import re
import shutil
import sys
import tempfile

LAYERS = ["model", "camera", "control", "closed_loop", "lyapunov", "sensitivity", "solver", "experiment", "analysis", "io",
          "cli", "python"]
RANK = {name: i for i, name in enumerate(LAYERS)}
RANK["io"] = RANK["analysis"]  # peers
VOCABULARY = {"include/atc/control/declarations.h", "include/atc/control/trajectory.h"}
EFFECTS = {"include/atc/closed_loop/effects.h", "include/atc/lyapunov/effects_model.h"}
# Configured into the build tree: atc/version.h (no includes) and atc/experiment/law_list.h (from
# CMake's atc_law list: registered_laws.h and every law header, an experiment-layer file that only
# src/experiment/registry.cc, the tests and the benchmarks include), and atc/law_abi_generated.h (the
# build's ABI description, which law modules are checked against: experiment/law_abi.h).
GENERATED = {"atc/version.h", "atc/experiment/law_list.h", "atc/law_abi_generated.h"}

# Edges not followed (including file -> included file, or -> "*" for every include of a file).
EXEMPT = {}

# The solver's vocabulary: its settings, counters and results, plain data (no integrator, no
# SUNDIALS), which experiment::Config names. Not a solver header for io's rule, as
# control/declarations.h is no law header; what it includes is followed as usual.
SOLVER_VOCABULARY = {"include/atc/solver/settings.h"}

SUNDIALS = re.compile(r"^(cvode|cvodes|arkode|ida|idas|kinsol|sundials|sunlinsol|sunmatrix|sunnonlinsol|"
                      r"nvector|sunmemory|sunadaptcontroller)/")
HDF5 = re.compile(r"^(hdf5|hdf5_hl|H5[A-Za-z0-9_]*)\.h$")
INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]')


def layer_of(rel):
    parts = rel.split("/")
    if parts[0] == "include" and len(parts) > 2 and parts[1] == "atc" and parts[2] in RANK:
        return parts[2]
    if parts[0] == "src" and len(parts) > 1 and parts[1] in RANK:
        return parts[1]
    return None


def is_law(rel):
    return (rel.startswith("include/atc/control/") and rel not in VOCABULARY) or rel in EFFECTS


class Graph:
    def __init__(self, root):
        self.root = root
        self.files = []
        for top in ("include", "src"):
            for d, _, names in os.walk(os.path.join(root, top)):
                for n in sorted(names):
                    if n.endswith((".h", ".cc", ".hpp", ".cpp")):
                        self.files.append(os.path.relpath(os.path.join(d, n), root))
        self.files.sort()
        self.cache = {}
        self.problems = []

    def includes(self, rel):
        """(kind, name, resolved relative path or None) of each #include in rel."""
        if rel not in self.cache:
            out = []
            with open(os.path.join(self.root, rel), encoding="utf-8", errors="replace") as f:
                for line in f:
                    m = INCLUDE.match(line)
                    if not m:
                        continue
                    kind, name = m.group(1), m.group(2)
                    resolved = None
                    if kind == '"':
                        for cand in (os.path.join(os.path.dirname(rel), name), os.path.join("include", name)):
                            cand = os.path.normpath(cand)
                            if os.path.isfile(os.path.join(self.root, cand)):
                                resolved = cand
                                break
                        if resolved is None and name not in GENERATED:
                            self.problems.append(f'{rel}: #include "{name}" names no file of the project')
                    out.append((kind, name, resolved))
            self.cache[rel] = out
        return self.cache[rel]

    def reachable(self, start):
        """{header: the chain of files from start to it} over project includes, EXEMPT edges cut."""
        seen = {}
        stack = [(start, [start])]
        while stack:
            f, chain = stack.pop()
            if (f, "*") in EXEMPT and f != start:
                continue
            for kind, _, r in self.includes(f):
                if r is None or (f, r) in EXEMPT or r in seen or r == start:
                    continue
                seen[r] = chain + [r]
                stack.append((r, chain + [r]))
        return seen


def check(root):
    g = Graph(root)
    problems = g.problems
    for f in g.files:
        layer = layer_of(f)
        for kind, name, _ in g.includes(f):
            if kind == "<" and SUNDIALS.match(name) and not f.startswith("src/solver/"):
                problems.append(f"{f}: includes <{name}>: only src/solver includes CVODE/SUNDIALS headers")
            if kind == "<" and HDF5.match(name) and not f.startswith("src/io/"):
                problems.append(f"{f}: includes <{name}>: only src/io includes HDF5 headers")
        if layer is None:
            continue
        for h, chain in sorted(g.reachable(f).items()):
            via = "" if len(chain) == 2 else " (via " + " -> ".join(chain[1:-1]) + ")"
            hl = layer_of(h)
            if hl is not None and RANK[hl] > RANK[layer]:
                problems.append(f"{f}: includes {h}{via}: layer {layer} includes no header of the higher layer {hl}")
            elif hl is not None and {layer, hl} == {"analysis", "io"}:
                problems.append(f"{f}: includes {h}{via}: analysis and io include none of each other's headers")
            if layer == "io" and hl in ("solver", "analysis") and h not in SOLVER_VOCABULARY:
                problems.append(f"{f}: includes {h}{via}: io includes no {hl} header")
            if layer in ("io", "analysis", "cli", "python") and is_law(h):
                problems.append(f"{f}: includes {h}{via}: {layer} includes no law or effects header")
    return problems


def self_test():
    """Each rule catches a tree that breaks it, and a clean tree passes."""
    base = {
        "include/atc/model/arm.h": "#pragma once\n",
        "include/atc/control/declarations.h": '#include "atc/model/arm.h"\n',
        "include/atc/control/trajectory.h": "\n",
        "include/atc/control/law.h": '#include "atc/control/declarations.h"\n',
        "include/atc/closed_loop/effects.h": "\n",
        "include/atc/closed_loop/model.h": '#include "atc/control/declarations.h"\n',
        "include/atc/solver/settings.h": "\n",
        "include/atc/solver/cvode_integrator.h": '#include "atc/solver/settings.h"\n',
        "src/solver/cvode_integrator.cc": '#include <cvode/cvode.h>\n#include "atc/solver/cvode_integrator.h"\n',
        "include/atc/experiment/config.h": '#include "atc/solver/settings.h"\n#include "atc/control/trajectory.h"\n',
        "include/atc/experiment/registry.h": '#include "atc/experiment/config.h"\n',
        "include/atc/experiment/run_result.h": '#include "atc/closed_loop/model.h"\n#include "atc/experiment/config.h"\n',
        "include/atc/analysis/verification.h": '#include "atc/experiment/run_result.h"\n',
        "include/atc/io/file.h": '#include "atc/experiment/run_result.h"\n',
        "src/io/file.cc": '#include <hdf5.h>\n#include "atc/io/file.h"\n#include "atc/experiment/registry.h"\n#include "local.h"\n',
        "src/io/local.h": "\n",
        "src/cli/main.cc": '#include "atc/io/file.h"\n#include "atc/analysis/verification.h"\n#include "atc/version.h"\n',
        "src/cli/commands.h": "#pragma once\n",
        "src/python/core.cc": '#include "../cli/commands.h"\n#include "atc/io/file.h"\n',
    }
    breaches = {
        "order": ("include/atc/experiment/run_result.h", '#include "atc/io/file.h"\n', "higher layer io"),
        "peers": ("src/io/file.cc", '#include "atc/analysis/verification.h"\n', "analysis and io include none"),
        "io-solver": ("include/atc/io/file.h", '#include "atc/solver/cvode_integrator.h"\n', "io includes no solver header"),
        "io-solver-via-config": ("include/atc/experiment/config.h", '#include "atc/solver/cvode_integrator.h"\n',
                                 "io includes no solver header"),
        "io-solver-via-settings": ("include/atc/solver/settings.h", '#include "atc/solver/cvode_integrator.h"\n',
                                   "io includes no solver header"),
        "registry-law": ("include/atc/experiment/registry.h", '#include "atc/closed_loop/effects.h"\n',
                         "io includes no law or effects header"),
        "io-law-transitive": ("include/atc/experiment/run_result.h", '#include "atc/control/law.h"\n',
                              "io includes no law or effects header"),
        "cli-effects": ("src/cli/main.cc", '#include "atc/closed_loop/effects.h"\n', "cli includes no law or effects header"),
        "analysis-law": ("include/atc/analysis/verification.h", '#include "atc/control/law.h"\n',
                         "analysis includes no law or effects header"),
        "sundials": ("src/io/file.cc", "#include <sundials/sundials_types.h>\n", "only src/solver includes CVODE"),
        "cvode-header": ("include/atc/solver/cvode_integrator.h", "#include <cvode/cvode.h>\n", "only src/solver includes CVODE"),
        "hdf5": ("src/cli/main.cc", "#include <H5Ppublic.h>\n", "only src/io includes HDF5"),
        "cli-python": ("src/cli/main.cc", '#include "../python/core.cc"\n', "higher layer python"),
        "python-law": ("src/python/core.cc", '#include "atc/control/law.h"\n', "python includes no law or effects header"),
        "python-hdf5": ("src/python/core.cc", "#include <hdf5.h>\n", "only src/io includes HDF5"),
        "missing": ("src/cli/main.cc", '#include "atc/io/nothing.h"\n', "names no file"),
    }

    def tree(extra=None):
        d = tempfile.mkdtemp(prefix="include_rules_")
        files = dict(base)
        if extra:
            files[extra[0]] = files[extra[0]] + extra[1]
        for rel, text in files.items():
            os.makedirs(os.path.join(d, os.path.dirname(rel)), exist_ok=True)
            with open(os.path.join(d, rel), "w") as f:
                f.write(text)
        return d

    def check_tree(extra=None):
        d = tree(extra)
        try:
            return check(d)
        finally:
            shutil.rmtree(d)

    failures = []
    clean = check_tree()
    if clean:
        failures.append("the clean tree was refused: " + "; ".join(clean))
    for name, (rel, line, expected) in breaches.items():
        found = check_tree((rel, line))
        if not any(expected in p for p in found):
            failures.append(f"breach '{name}' ({rel} + {line.strip()}) was not caught: {found}")
        else:
            print(f"self-test: breach '{name}' caught: {[p for p in found if expected in p][0]}")
    for f in failures:
        print("self-test: FAILED: " + f)
    return 1 if failures else 0


def main():
    if sys.argv[1:] == ["--self-test"]:
        return self_test()
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    problems = check(sys.argv[1])
    for p in problems:
        print("include rules: " + p)
    for (a, b), why in sorted(EXEMPT.items()):
        print(f"include rules: not followed: {a} -> {b} ({why})")
    if not problems:
        print("include rules: every rule holds")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
