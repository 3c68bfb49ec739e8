#!/usr/bin/python3
"""Robustness maps of atc grid sweeps: success and error per grid cell.

    robustness.py FILE.h5 [FILE2.h5 ...] --x KEY --y KEY [--facet KEY]
                  [--where KEY=VALUE ...] [--success-px 5] [--threshold 0.9]
                  [--threshold-table] [--out DIR] [--title TEXT]

The files are `atc sweep` files with grid keys ([sweep] KEY = [factor] grid
V1 V2 ..., experiment/sweep.h), of the same sweep (e.g. shards) or of
different ones; their runs are concatenated.  Each run's grid values are read
from /sweep/draws (columns /sweep/draw_names; a vector key element by element
as key[i]; a word grid as an index into the grid's words, which the [sweep]
section of that file's /config lists, mapped back to the word here).

KEY is a grid key (controller.kp, camera.innovation), one element of a vector
grid key (actuator.tau_max[1]), or a whole vector grid key (its elements
together, e.g. "60 30").  A key that is not a grid key of a file but is set in
its /config (e.g. controller.kp of a file whose gains are fixed) takes that
value for every run of the file (noted on stderr), so sweeps with different
base configurations can be put side by side (--facet controller.kp).
--where KEY=VALUE (repeatable) keeps only the runs with that value.  Every
other grid key must be single-valued over the kept runs or is marginalised
(its runs are pooled into the cells); the output says which.

Per cell (facet value, x value, y value):
    n                 runs
    success fraction  runs with status "ok" AND ultimate bound <= --success-px;
                      ultimate bound = the figure ultimate_bound_px (max
                      |x - x_d| over the last second) when the file has it,
                      else final_position_error of /runs (said per file)
    median final |x - x_d| (px, /runs final_position_error, over the ok runs)
    median ultimate_bound_px, V_rate_positive_fraction, peak_tau_applied (over
                      the ok runs; only when a file has the figure)
    outside theory    runs with /runs outside_theory = 1 (absent: 0)

Written into --out (default: the folder of the first file), paths on stderr:
    robustness.md                   the table (also printed on stdout)
    robustness.json                 the same numbers
    robustness_success.png          heat map of the success fraction, one
                                    panel per facet value
    robustness_median_error.png     heat map of the median final |x - x_d|
                                    (log colour scale)
Axes: numbers in increasing order, words in the order of the grid.
--threshold-table adds (and prints) per (facet, x) value the smallest y at
which the success fraction falls below --threshold (default 0.9), or "none":
e.g. the latency at which success falls below 90 % per fps and innovation.

Exit codes: 0 written; 2 bad input (a missing key, a file without grids, a
file that is not an atc file, no run left after --where), with one line on
stderr; 1 other.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import atc_h5  # noqa: E402

FIG_BOUND = "ultimate_bound_px"
FIG_VRATE = "V_rate_positive_fraction"
FIG_TAU = "peak_tau_applied"
FIG_RISE = "V_rise_max_rel"
FIG_SAT = "saturation_fraction"
# (figure, column name, heading in robustness.md) of the medians over ok runs
OPTIONAL_FIGURES = (
    (FIG_BOUND, "median_ultimate_bound_px", "median ult. bound (px)"),
    (FIG_VRATE, "median_V_rate_positive_fraction", "median V'>0 frac."),
    (FIG_RISE, "median_V_rise_max_rel", "median V rise / V(0)"),
    (FIG_TAU, "median_peak_tau_applied", "median peak tau (N m)"),
    (FIG_SAT, "median_saturation_fraction", "median sat. frac."),
)


class Refused(Exception):
    """Bad input: one line on stderr, exit 2."""


# ----------------------------------------------------------------- config text

def ini_sections(text):
    """INI text of /config -> {section: {key: value}} (values as written)."""
    out, section = {}, None
    for raw in (text or "").splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
            out.setdefault(section, {})
            continue
        if "=" in line and section is not None:
            k, v = line.split("=", 1)
            out[section][k.strip()] = v.strip()
    return out


def grid_specs(sections):
    """The grid keys of a [sweep] section: {key: (words or None, values)}."""
    grids = {}
    for key, spec in sections.get("sweep", {}).items():
        tokens = spec.split()
        if tokens and tokens[0] == "factor":
            tokens = tokens[1:]
        if not tokens or tokens[0] != "grid":
            continue
        vals = tokens[1:]
        try:
            grids[key] = (None, [float(v) for v in vals])
        except ValueError:
            grids[key] = (vals, list(range(len(vals))))
    return grids


def number_or_word(text):
    try:
        return float(text)
    except ValueError:
        return text


def norm(v):
    """A grid value, comparable across files (floats to 12 digits)."""
    if isinstance(v, float):
        return float(f"{v:.12g}")
    if isinstance(v, tuple):
        return tuple(norm(e) for e in v)
    return v


def label(v):
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple):
        return " ".join(label(e) for e in v)
    return str(v)


def jsonable(v):
    if isinstance(v, tuple):
        return [jsonable(e) for e in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return jsonable(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


# ----------------------------------------------------------------- one file

class SweepFile:
    """The runs of one file: grid values by key, status, errors, figures."""

    def __init__(self, path):
        f = atc_h5.open_file(path)
        self.path = path
        self.n = f.n_runs
        self.sections = ini_sections(f.config)
        self.grids = grid_specs(self.sections)
        if not self.grids or f.draw_names is None:
            raise Refused(f"{path}: no grid keys (a sweep with [sweep] KEY = grid "
                          "V1 V2 ... is needed)")
        self.draw_names = list(f.draw_names)
        self.draws = f.draws
        self.status = np.array(f.status, dtype=object)
        self.final_error = np.asarray(f.field("final_position_error"), dtype=float)
        names = f.runs.dtype.names
        self.outside = (np.asarray(f.field("outside_theory"), dtype=int)
                        if "outside_theory" in names else np.zeros(self.n, dtype=int))
        self.has_outside_field = "outside_theory" in names
        self.figures = {name: f.figure(name) for name in f.figure_names}
        self.columns = {}  # grid column name -> (grid key, element or None)
        for key in self.grids:
            cols = [c for c in self.draw_names
                    if c == key or (c.startswith(key + "[") and c.endswith("]"))]
            if not cols:
                raise Refused(f"{path}: grid key {key} of /config [sweep] has no "
                              "column in /sweep/draw_names")
            for c in cols:
                self.columns[c] = key

    def grid_key_names(self):
        """Every name a run can be grouped by: grid keys and their elements."""
        names = []
        for key in self.grids:
            cols = self._cols(key)
            if cols != [key]:
                names.extend(cols)
            names.append(key)
        return names

    def _cols(self, key):
        return [c for c in self.draw_names if self.columns.get(c) == key]

    def _column(self, col):
        key = self.columns[col]
        words, _ = self.grids[key]
        raw = self.draws[:, self.draw_names.index(col)]
        if words is None:
            return [float(v) for v in raw]
        out = []
        for v in raw:
            i = int(round(v))
            if not 0 <= i < len(words) or i != v:
                raise Refused(f"{self.path}: /sweep/draws {col} = {v:g} is not an index "
                              f"into the grid's words ({' '.join(words)})")
            out.append(words[i])
        return out

    def values(self, key):
        """(values of every run, how they were found) or None if the key is unknown."""
        if key in self.columns:
            return [norm(v) for v in self._column(key)], "grid"
        if key in self.grids:
            cols = self._cols(key)
            per = [self._column(c) for c in cols]
            return [norm(tuple(t)) for t in zip(*per)], "grid"
        if key in self.draw_names:
            raise Refused(f"{self.path}: {key} is drawn at random, not a grid key "
                          f"(grid keys: {' '.join(self.grid_key_names())})")
        section, _, name = key.partition(".")
        base = key.split("[", 1)[0]
        bsec, _, bname = base.partition(".")
        if base != key and bname in self.sections.get(bsec, {}):
            parts = self.sections[bsec][bname].split()
            try:
                i = int(key[len(base) + 1:-1])
                v = number_or_word(parts[i])
            except (ValueError, IndexError):
                return None
            return [norm(v)] * self.n, "config"
        if name and name in self.sections.get(section, {}):
            parts = self.sections[section][name].split()
            v = (number_or_word(parts[0]) if len(parts) == 1
                 else tuple(number_or_word(p) for p in parts))
            return [norm(v)] * self.n, "config"
        return None


# ----------------------------------------------------------------- statistics

def median(a):
    a = np.asarray(a, dtype=float)
    a = a[~np.isnan(a)]
    return float(np.median(a)) if a.size else float("nan")


def axis_order(values, grid_words):
    """Distinct values in axis order: numbers increasing, else grid word order."""
    distinct = list(dict.fromkeys(values))
    def numeric(v):
        if isinstance(v, tuple):
            return all(isinstance(e, float) for e in v)
        return isinstance(v, float)
    if all(numeric(v) for v in distinct):
        return sorted(distinct)
    rank = {w: i for i, w in enumerate(grid_words)}
    return sorted(distinct, key=lambda v: (rank.get(v, len(rank)), label(v)))


def parse_where(items):
    out = []
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip() or not val.strip():
            raise Refused(f"--where {item!r}: expected KEY=VALUE")
        val = val.strip()
        parts = val.split()
        v = (number_or_word(parts[0]) if len(parts) == 1
             else tuple(number_or_word(p) for p in parts))
        out.append((key.strip(), norm(v)))
    return out


def fmt(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}"


def analyse(files, args):
    notes = []
    where = parse_where(args.where)
    keys = [("x", args.x), ("y", args.y)]
    if args.facet:
        keys.append(("facet", args.facet))
    named = [k for _, k in keys] + [k for k, _ in where]
    for i, (_, a) in enumerate(keys):
        for _, b in keys[i + 1:]:
            if a == b or a.split("[", 1)[0] == b or b.split("[", 1)[0] == a:
                raise Refused(f"--x, --y and --facet must name different keys ({a}, {b})")

    # every key's value for every run, file by file
    def gather(key, what):
        vals = []
        for sf in files:
            got = sf.values(key)
            if got is None:
                raise Refused(f"{sf.path}: no key {key} ({what}; grid keys: "
                              f"{' '.join(sf.grid_key_names())})")
            v, how = got
            if how == "config":
                notes.append(f"{key} is not a grid key of {sf.path}: its /config "
                             f"value {label(v[0]) if v else '?'} is used for every run")
            vals.extend(v)
        return vals

    cols = {key: gather(key, f"--{role}") for role, key in keys}
    for key, _ in where:
        if key not in cols:
            cols[key] = gather(key, "--where")
    n_all = sum(sf.n for sf in files)
    keep = np.ones(n_all, dtype=bool)
    for key, want in where:
        have = cols[key]
        match = np.array([h == want for h in have])
        if not match.any():
            avail = " ".join(label(v) for v in dict.fromkeys(have))
            raise Refused(f"--where {key}={label(want)}: no run has that value "
                          f"(values: {avail})")
        keep &= match
    if not keep.any():
        raise Refused("--where: no run satisfies every condition")

    # the other grid keys: single-valued or marginalised
    others = []  # grid keys, vector keys element by element
    for sf in files:
        for key in sf.grids:
            for col in sf._cols(key):
                if col not in others:
                    others.append(col)
    single, marginal = {}, {}
    for key in others:
        if key in named or key.split("[", 1)[0] in named:
            continue
        vals = []
        for sf in files:
            got = sf.values(key)
            vals.extend(got[0] if got is not None else ["(not set)"] * sf.n)
        kept = [v for v, k in zip(vals, keep) if k]
        distinct = list(dict.fromkeys(kept))
        if len(distinct) == 1:
            single[key] = distinct[0]
        else:
            marginal[key] = distinct

    # per-run data, concatenated
    status = np.concatenate([sf.status for sf in files])
    final = np.concatenate([sf.final_error for sf in files])
    outside = np.concatenate([sf.outside for sf in files])
    bound_source = {}
    bounds = []
    for sf in files:
        if FIG_BOUND in sf.figures:
            bounds.append(sf.figures[FIG_BOUND])
            bound_source[sf.path] = f"figure {FIG_BOUND}"
        else:
            bounds.append(sf.final_error)
            bound_source[sf.path] = "final_position_error (no figure ultimate_bound_px)"
    bound = np.concatenate(bounds)
    figs = {}
    for fig, _, _ in OPTIONAL_FIGURES:
        if any(fig in sf.figures for sf in files):
            figs[fig] = np.concatenate([sf.figures.get(fig, np.full(sf.n, np.nan))
                                        for sf in files])
            lacking = [sf.path for sf in files if fig not in sf.figures]
            if lacking:
                notes.append(f"figure {fig} is not in {', '.join(lacking)}: those runs "
                             "do not count in its median")
    if not all(sf.has_outside_field for sf in files):
        notes.append("/runs has no outside_theory field in "
                     + ", ".join(sf.path for sf in files if not sf.has_outside_field)
                     + " (counted as 0)")
    ok = status == "ok"
    success = ok & (bound <= args.success_px)

    words = []
    for sf in files:
        for key, (w, _) in sf.grids.items():
            if w:
                words.append((key, w))
    def order(key):
        kw = [w for k, ws in words if k == key for w in ws]
        return axis_order([v for v, k in zip(cols[key], keep) if k], kw)

    xs, ys = order(args.x), order(args.y)
    facets = order(args.facet) if args.facet else [None]
    fcol = cols[args.facet] if args.facet else [None] * n_all
    index = {}
    for i in np.flatnonzero(keep):
        index.setdefault((fcol[i], cols[args.x][i], cols[args.y][i]), []).append(i)

    cells = []
    for fv in facets:
        for xv in xs:
            for yv in ys:
                rows = index.get((fv, xv, yv))
                if not rows:
                    continue
                rows = np.array(rows)
                c = {"facet": fv, "x": xv, "y": yv, "n": int(rows.size),
                     "n_ok": int(ok[rows].sum()), "n_success": int(success[rows].sum()),
                     "success_fraction": float(success[rows].mean()),
                     "median_final_position_error": median(final[rows][ok[rows]]),
                     "n_outside_theory": int(outside[rows].sum())}
                for fig, col, _ in OPTIONAL_FIGURES:
                    if fig in figs:
                        c[col] = median(figs[fig][rows][ok[rows]])
                cells.append(c)

    thresholds = []
    for fv in facets:
        for xv in xs:
            below = None
            for yv in ys:
                c = next((c for c in cells if c["facet"] == fv and c["x"] == xv
                          and c["y"] == yv), None)
                if c is not None and c["success_fraction"] < args.threshold:
                    below = yv
                    break
            thresholds.append({"facet": fv, "x": xv, "y_below": below})

    return {"files": [sf.path for sf in files], "runs": int(keep.sum()),
            "runs_in_files": n_all, "x": args.x, "y": args.y, "facet": args.facet,
            "where": where, "success_px": args.success_px, "threshold": args.threshold,
            "ultimate_bound_source": bound_source, "single_valued": single,
            "marginalised": marginal, "x_values": xs, "y_values": ys,
            "facet_values": facets if args.facet else [], "figures": list(figs),
            "cells": cells, "thresholds": thresholds}, list(dict.fromkeys(notes))


# ----------------------------------------------------------------- output

def markdown(res, args):
    L = []
    title = f"Robustness: {res['x']} x {res['y']}" + (
        f" by {res['facet']}" if res["facet"] else "")
    if res["where"]:
        title += ", " + ", ".join(f"{k} = {label(v)}" for k, v in res["where"])
    if args.title:
        title = f"{args.title}: {title}"
    L.append(f"# {title}")
    L.append("")
    L.append(f"Files: {', '.join(res['files'])}; {res['runs']} of {res['runs_in_files']} runs"
             + (" kept by " + ", ".join(f"{k} = {label(v)}" for k, v in res["where"])
                if res["where"] else "") + ".")
    srcs = set(res["ultimate_bound_source"].values())
    if len(srcs) == 1:
        src = srcs.pop()
    else:
        src = "; ".join(f"{p}: {s}" for p, s in res["ultimate_bound_source"].items())
    L.append(f"Success: status ok and ultimate bound <= {res['success_px']:g} px; "
             f"ultimate bound = {src}.")
    if res["single_valued"]:
        L.append("Single-valued grid keys: " + ", ".join(
            f"{k} = {label(v)}" for k, v in res["single_valued"].items()) + ".")
    if res["marginalised"]:
        L.append("Marginalised (runs pooled over): " + ", ".join(
            f"{k} ({', '.join(label(v) for v in vs)})"
            for k, vs in res["marginalised"].items()) + ".")
    else:
        L.append("Marginalised: none.")
    L.append("Medians over the ok runs of each cell.")
    L.append("")
    head = ([res["facet"]] if res["facet"] else []) + [
        res["x"], res["y"], "n", "ok", "success", "median final \\|x - x_d\\| (px)"]
    extra = [(col, h) for fig, col, h in OPTIONAL_FIGURES if fig in res["figures"]]
    head += [h for _, h in extra] + ["outside theory"]
    L.append("| " + " | ".join(head) + " |")
    L.append("|" + "|".join("---" for _ in head) + "|")
    for c in res["cells"]:
        row = ([label(c["facet"])] if res["facet"] else []) + [
            label(c["x"]), label(c["y"]), str(c["n"]), str(c["n_ok"]),
            f"{c['success_fraction']:.3f}", fmt(c["median_final_position_error"])]
        row += [fmt(c[col]) for col, _ in extra] + [str(c["n_outside_theory"])]
        L.append("| " + " | ".join(row) + " |")
    if args.threshold_table:
        L.append("")
        L.append(f"## Smallest {res['y']} with success < {res['threshold']:g}")
        L.append("")
        head = ([res["facet"]] if res["facet"] else []) + [res["x"], res["y"]]
        L.append("| " + " | ".join(head) + " |")
        L.append("|" + "|".join("---" for _ in head) + "|")
        for t in res["thresholds"]:
            row = ([label(t["facet"])] if res["facet"] else []) + [
                label(t["x"]), "none" if t["y_below"] is None else label(t["y_below"])]
            L.append("| " + " | ".join(row) + " |")
    return "\n".join(L) + "\n"


def to_json(res):
    def conv(o):
        if isinstance(o, dict):
            return {k: conv(v) for k, v in o.items()}
        if isinstance(o, list):
            return [conv(v) for v in o]
        return jsonable(o)
    out = dict(res)
    out["where"] = {k: v for k, v in res["where"]}
    return json.dumps(conv(out), indent=1, allow_nan=False) + "\n"


def heatmaps(res, args, outdir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    xs, ys = res["x_values"], res["y_values"]
    facets = res["facet_values"] or [None]
    title = args.title or ""
    paths = []
    for what, col, cmap, log, unit in (
            ("success", "success_fraction", "RdYlGn", False, "success fraction"),
            ("median_error", "median_final_position_error", "viridis", True,
             "median final |x - x_d| (px)")):
        grids = []
        for fv in facets:
            g = np.full((len(ys), len(xs)), np.nan)
            for c in res["cells"]:
                if c["facet"] == fv:
                    g[ys.index(c["y"]), xs.index(c["x"])] = c[col]
            grids.append(g)
        if log:
            finite = np.concatenate([g[np.isfinite(g)] for g in grids])
            pos = finite[finite > 0]
            lo = pos.min() if pos.size else 1e-3
            hi = max(pos.max(), lo * 10) if pos.size else 1.0
            grids = [np.where(np.isfinite(g), np.maximum(g, lo), np.nan) for g in grids]
            normk = {"norm": LogNorm(vmin=lo, vmax=hi)}
        else:
            normk = {"vmin": 0.0, "vmax": 1.0}
        nf = len(facets)
        fig, axes = plt.subplots(1, nf, figsize=(1.2 + 0.9 * len(xs) * nf + 1.5 * nf,
                                                 1.6 + 0.6 * len(ys)),
                                 squeeze=False, constrained_layout=True)
        im = None
        for ax, fv, g in zip(axes[0], facets, grids):
            im = ax.imshow(np.ma.masked_invalid(g), origin="lower", aspect="auto",
                           cmap=cmap, **normk)
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([label(v) for v in xs])
            ax.set_yticks(range(len(ys)))
            ax.set_yticklabels([label(v) for v in ys])
            ax.set_xlabel(res["x"])
            ax.set_ylabel(res["y"])
            if fv is not None:
                ax.set_title(f"{res['facet']} = {label(fv)}")
            for c in res["cells"]:
                if c["facet"] != fv:
                    continue
                v = c[col]
                text = (f"{v:.2f}" if not log else fmt(v)) + f"\nn={c['n']}"
                ax.text(xs.index(c["x"]), ys.index(c["y"]), text, ha="center",
                        va="center", fontsize=7, color="black",
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", alpha=0.6, lw=0))
        fig.colorbar(im, ax=list(axes[0]), label=unit)
        desc = (f"success: status ok and ultimate bound <= {res['success_px']:g} px"
                if what == "success" else unit)
        sup = f"{title}: {desc}" if title else desc
        if res["where"]:
            sup += " (" + ", ".join(f"{k} = {label(v)}" for k, v in res["where"]) + ")"
        fig.suptitle(sup, fontsize=10)
        path = os.path.join(outdir, f"robustness_{what}.png")
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        print(f"robustness.py: {message}", file=sys.stderr)
        sys.exit(2)


def main(argv=None):
    ap = _Parser(description="Robustness maps (success, median error) of atc grid sweeps.")
    ap.add_argument("files", nargs="+", help="atc sweep files with grid keys")
    ap.add_argument("--x", required=True, help="grid key along x")
    ap.add_argument("--y", required=True, help="grid key along y")
    ap.add_argument("--facet", help="grid key: one panel per value")
    ap.add_argument("--where", action="append", default=[], metavar="KEY=VALUE",
                    help="keep only the runs with this grid value (repeatable)")
    ap.add_argument("--success-px", type=float, default=5.0,
                    help="ultimate bound (px) a successful run stays within (default 5)")
    ap.add_argument("--threshold", type=float, default=0.9,
                    help="success fraction of --threshold-table (default 0.9)")
    ap.add_argument("--threshold-table", action="store_true",
                    help="per (facet, x): the smallest y with success < --threshold")
    ap.add_argument("--out", help="output folder (default: the first file's folder)")
    ap.add_argument("--title", help="title of robustness.md, and the start of the figures' titles")
    args = ap.parse_args(argv)
    try:
        if len(set(os.path.realpath(p) for p in args.files)) != len(args.files):
            raise Refused("a file is named twice")
        files = [SweepFile(p) for p in args.files]
        res, notes = analyse(files, args)
    except (Refused, atc_h5.AtcFileError) as exc:
        print(f"robustness.py: {exc}", file=sys.stderr)
        return 2
    for n in notes:
        print(f"robustness.py: note: {n}", file=sys.stderr)
    for p, s in res["ultimate_bound_source"].items():
        print(f"robustness.py: note: ultimate bound of {p}: {s}", file=sys.stderr)
    if res["marginalised"]:
        print("robustness.py: note: marginalised over " + ", ".join(
            res["marginalised"]), file=sys.stderr)
    outdir = args.out or os.path.dirname(os.path.abspath(args.files[0]))
    os.makedirs(outdir, exist_ok=True)
    md = markdown(res, args)
    paths = []
    for name, text in (("robustness.md", md), ("robustness.json", to_json(res))):
        path = os.path.join(outdir, name)
        with open(path, "w") as f:
            f.write(text)
        paths.append(path)
    paths += heatmaps(res, args, outdir)
    sys.stdout.write(md)
    for p in paths:
        print(p, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
