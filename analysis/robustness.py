#!/usr/bin/python3
"""Robustness maps of atc grid sweeps: success, the Lyapunov verdict and error per grid cell.

    PYTHONPATH=build/python robustness.py FILE.h5 [FILE2.h5 ...] --x KEY --y KEY [--facet KEY]
                  [--where KEY=VALUE ...] [--success-px 5] [--threshold 0.9]
                  [--threshold-table] [--out DIR] [--title TEXT]
                  [--format pdf|svg|png] [--dpi N] [--no-title]

The files are `atc sweep` files with grid keys ([sweep] KEY = [factor] grid
V1 V2 ..., experiment/sweep.h), of the same sweep (e.g. shards) or of
different ones; their runs are concatenated.  Each run's grid values are read
from /sweep/draws (columns /sweep/draw_names; a vector key element by element
as key[i]; a word grid as an index into the grid's words, which the [sweep]
section of that file's /config lists, mapped back to the word here: the
shared rule of atc.study.SweepDraws).

KEY is a grid key (controller.kp, camera.innovation), one element of a vector
grid key (actuator.tau_max[1]), or a whole vector grid key (its elements
together, e.g. "60 30").  A key that is not a grid key of a file but is set in
its /config (e.g. controller.kp of a file whose gains are fixed) takes that
value for every run of the file (noted on stderr), so sweeps with different
base configurations can be put side by side (--facet controller.kp).
--where KEY=VALUE (repeatable) keeps only the runs with that value.  Every
other grid key must be single-valued over the kept runs or is marginalised
(its runs are pooled into the cells); the output says which.

Per run, the Lyapunov verdict (atc.study.run_verdicts): "pass", "fail" or
"not judged", the /runs field verdict when the file has it, else derived from
/runs verified and outside_theory (a run outside the theory, a sampled camera
or a held torque, is not judged: its theorem checks are only reported).

Per cell (facet value, x value, y value):
    n                 runs
    success fraction  runs with status "ok", ultimate bound <= --success-px AND
                      a Lyapunov verdict "pass" or "not judged" (a run that
                      failed a check is never a success); ultimate bound = the
                      figure ultimate_bound_px (max |x - x_d| over the last
                      second) when the file has it, else final_position_error
                      of /runs (said per file)
    pass, fail, not judged   the fractions of the cell's runs with each verdict
    median final |x - x_d| (px, /runs final_position_error, over the ok runs)
    median ultimate_bound_px, V_rate_positive_fraction, peak_tau_applied (over
                      the ok runs; only when a file has the figure)
    outside theory    runs with /runs outside_theory = 1 (absent: 0)
Medians are atc.study.quantile(.., 0.5), the definition of atc's summaries.

Written into --out (default: the folder of the first file), paths on stderr;
each figure in every --format (default PDF and a 300 dpi PNG):
    robustness.md                   the table (also printed on stdout)
    robustness.json                 the same numbers
    robustness_success              heat map of the success fraction, one
                                    panel per facet value; each cell also
                                    shows its verdict fractions as a bar
                                    (pass / fail / not judged) and in text
    robustness_median_error         heat map of the median final |x - x_d|
                                    (log colour scale)
Axes: numbers in increasing order, words in the order of the grid.
--threshold-table adds (and prints) per (facet, x) value the smallest y at
which the success fraction falls below --threshold (default 0.9), or "none":
e.g. the latency at which success falls below 90 % per fps and innovation.
--no-title leaves the figures' titles out (panel labels stay); --title TEXT
starts robustness.md's heading and the figures' titles.

Exit codes: 0 written; 2 bad input (a missing key, a file without grids, a
file that is not an atc file, no run left after --where), with one line on
stderr; 1 other.
"""

import json
import math
import os
import sys

import _package

PROG = "robustness.py"
atc_h5, study = _package.load(PROG)

import numpy as np  # noqa: E402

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
    """The runs of one file: grid values by key, status, verdicts, errors, figures."""

    def __init__(self, path):
        f = atc_h5.open_file(path)
        self.path = path
        self.n = f.n_runs
        try:
            self.draws = study.SweepDraws(f)
            self.verdict = study.run_verdicts(f)
        except study.StudyError as exc:
            raise Refused(str(exc)) from None
        self.ini = self.draws.ini
        self.grids = self.draws.grids
        if not self.grids or f.draw_names is None:
            raise Refused(f"{path}: no grid keys (a sweep with [sweep] KEY = grid "
                          "V1 V2 ... is needed)")
        self.has_verdict_field = "verdict" in f.runs.dtype.names
        self.status = np.array(f.status, dtype=object)
        self.final_error = np.asarray(f.field("final_position_error"), dtype=float)
        names = f.runs.dtype.names
        self.outside = (np.asarray(f.field("outside_theory"), dtype=int)
                        if "outside_theory" in names else np.zeros(self.n, dtype=int))
        self.has_outside_field = "outside_theory" in names
        self.figures = {name: f.figure(name) for name in f.figure_names}
        self.columns = self.draws.grid_columns()  # grid column name -> grid key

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
        return [c for c, k in self.columns.items() if k == key]

    def _column(self, col):
        try:
            return self.draws.decoded(col)
        except study.StudyError as exc:
            raise Refused(str(exc)) from None

    def values(self, key):
        """(values of every run, how they were found) or None if the key is unknown."""
        if key in self.columns:
            return [norm(v) for v in self._column(key)], "grid"
        if key in self.grids:
            per = [self._column(c) for c in self._cols(key)]
            return [norm(tuple(t)) for t in zip(*per)], "grid"
        if key in self.draws.names:
            raise Refused(f"{self.path}: {key} is drawn at random, not a grid key "
                          f"(grid keys: {' '.join(self.grid_key_names())})")
        base = key.split("[", 1)[0]
        value = self.ini.get(base)
        if value is None:
            return None
        parts = [p for p in value.replace(",", " ").replace("\t", " ").split(" ") if p]
        if base != key:
            try:
                v = number_or_word(parts[int(key[len(base) + 1:-1])])
            except (ValueError, IndexError):
                return None
            return [norm(v)] * self.n, "config"
        v = (number_or_word(parts[0]) if len(parts) == 1
             else tuple(number_or_word(p) for p in parts))
        return [norm(v)] * self.n, "config"


# ----------------------------------------------------------------- statistics

def median(a):
    """atc's median (atc.study.quantile at 0.5) of the non-NaN values; NaN for none."""
    return study.quantile(a, 0.5)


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
    verdict = np.concatenate([sf.verdict for sf in files])
    ok = status == "ok"
    success = ok & (bound <= args.success_px) & (verdict != "fail")
    verdict_source = {sf.path: ("/runs verdict" if sf.has_verdict_field
                                else "derived from /runs verified and outside_theory")
                      for sf in files}

    words = []
    for sf in files:
        for key, g in sf.grids.items():
            if g.words:
                words.append((key, g.words))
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
                     "n_pass": int((verdict[rows] == "pass").sum()),
                     "n_fail": int((verdict[rows] == "fail").sum()),
                     "n_not_judged": int((verdict[rows] == "not_judged").sum()),
                     "median_final_position_error": median(final[rows][ok[rows]]),
                     "n_outside_theory": int(outside[rows].sum())}
                for v in study.VERDICTS:
                    c[f"{v}_fraction"] = c[f"n_{v}"] / c["n"]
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
            "ultimate_bound_source": bound_source, "verdict_source": verdict_source,
            "success_rule": "status ok, ultimate bound <= success_px, Lyapunov verdict pass or not judged",
            "single_valued": single,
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
    L.append(f"Success: status ok, ultimate bound <= {res['success_px']:g} px and a Lyapunov "
             f"verdict pass or not judged (a run that failed a check is not a success); "
             f"ultimate bound = {src}.")
    vsrc = set(res["verdict_source"].values())
    vtxt = vsrc.pop() if len(vsrc) == 1 else "; ".join(
        f"{p}: {s}" for p, s in res["verdict_source"].items())
    L.append(f"Verdicts (fractions of each cell's runs): pass, fail, not judged (outside the theory "
             f"or nothing judged); {vtxt}.")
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
        res["x"], res["y"], "n", "ok", "success", "pass", "fail", "not judged",
        "median final \\|x - x_d\\| (px)"]
    extra = [(col, h) for fig, col, h in OPTIONAL_FIGURES if fig in res["figures"]]
    head += [h for _, h in extra] + ["outside theory"]
    L.append("| " + " | ".join(head) + " |")
    L.append("|" + "|".join("---" for _ in head) + "|")
    for c in res["cells"]:
        row = ([label(c["facet"])] if res["facet"] else []) + [
            label(c["x"]), label(c["y"]), str(c["n"]), str(c["n_ok"]),
            f"{c['success_fraction']:.3f}", f"{c['pass_fraction']:.3f}", f"{c['fail_fraction']:.3f}",
            f"{c['not_judged_fraction']:.3f}", fmt(c["median_final_position_error"])]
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


VERDICT_COLOURS = (("pass", "#2166ac", "pass"), ("fail", "#d01c8b", "fail"),
                   ("not_judged", "#bababa", "not judged"))


def heatmaps(res, args, outdir, opts):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Patch, Rectangle

    xs, ys = res["x_values"], res["y_values"]
    facets = res["facet_values"] or [None]
    title = args.title or ""
    paths = []
    px = res["success_px"]
    for what, col, cmap, log, unit in (
            ("success", "success_fraction", "RdYlGn", False,
             f"success fraction\n(status ok, ultimate bound <= {px:g} px,\n"
             "Lyapunov verdict pass or not judged)"),
            ("median_error", "median_final_position_error", "viridis", True,
             "median final |x - x_d| (px)")):
        verdicts = what == "success"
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
        cell_w = 1.3 if verdicts else 0.9
        cell_h = 0.85 if verdicts else 0.6
        width = 1.2 + cell_w * len(xs) * nf + 1.9 * nf
        fig = plt.figure(figsize=(max(width, 7.0) if verdicts else width,
                                  1.6 + cell_h * len(ys) + (0.55 if verdicts else 0.0)),
                         constrained_layout=True)
        rows = fig.add_gridspec(2 if verdicts else 1, nf,
                                height_ratios=[1.6 + cell_h * len(ys), 0.5] if verdicts else None)
        axes = [fig.add_subplot(rows[0, i]) for i in range(nf)]
        im = None
        for ax, fv, g in zip(axes, facets, grids):
            im = ax.imshow(np.ma.masked_invalid(g), origin="lower", aspect="auto",
                           cmap=cmap, **normk)
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([label(v) for v in xs])
            ax.set_yticks(range(len(ys)))
            ax.set_yticklabels([label(v) for v in ys])
            ax.set_xlabel(res["x"])
            ax.set_ylabel(res["y"])
            if fv is not None:  # tells the panels apart: kept with --no-title
                ax.set_title(f"{res['facet']} = {label(fv)}")
            for c in res["cells"]:
                if c["facet"] != fv:
                    continue
                i, j = xs.index(c["x"]), ys.index(c["y"])
                v = c[col]
                if verdicts:
                    text = (f"{v:.2f}  n={c['n']}\nP {c['pass_fraction']:.2f} "
                            f"F {c['fail_fraction']:.2f} N {c['not_judged_fraction']:.2f}")
                    ax.text(i, j + 0.12, text, ha="center", va="center", fontsize=6.5, color="black",
                            bbox=dict(boxstyle="round,pad=0.15", fc="white", alpha=0.65, lw=0))
                    x0, w, y0, h = i - 0.42, 0.84, j - 0.36, 0.14
                    for name, colour, _ in VERDICT_COLOURS:
                        share = c[f"{name}_fraction"] * w
                        if share > 0:
                            ax.add_patch(Rectangle((x0, y0), share, h, fc=colour, ec="none"))
                        x0 += share
                    ax.add_patch(Rectangle((i - 0.42, y0), w, h, fc="none", ec="black", lw=0.5))
                else:
                    text = fmt(v) + f"\nn={c['n']}"
                    ax.text(i, j, text, ha="center", va="center", fontsize=7, color="black",
                            bbox=dict(boxstyle="round,pad=0.15", fc="white", alpha=0.6, lw=0))
        fig.colorbar(im, ax=axes, label=unit)
        if verdicts:
            lax = fig.add_subplot(rows[1, :])
            lax.axis("off")
            lax.legend(handles=[Patch(fc=colour, ec="black", lw=0.5, label=text)
                                for _, colour, text in VERDICT_COLOURS],
                       loc="center", ncol=3, fontsize=8, frameon=False,
                       title="bar and P / F / N: the fractions of the cell's runs by Lyapunov verdict\n"
                             "(not judged: outside the theory, or nothing judged)",
                       title_fontsize=8)
        desc = ("success and Lyapunov verdict per cell" if verdicts else unit)
        sup = f"{title}: {desc}" if title else desc
        if res["where"]:
            sup += " (" + ", ".join(f"{k} = {label(v)}" for k, v in res["where"]) + ")"
        study.set_title(fig, sup, opts, fontsize=10)
        paths += study.save_figure(fig, outdir, f"robustness_{what}", opts, tight=False)
    return paths


def main(argv=None):
    ap = study.ArgumentParser(prog=PROG, description="Robustness maps (success, verdicts, median error) "
                              "of atc grid sweeps.")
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
    study.add_figure_arguments(ap, time_axis=False)
    args = ap.parse_args(argv)
    try:
        opts = study.figure_options(args)
        if len(set(os.path.realpath(p) for p in args.files)) != len(args.files):
            raise Refused("a file is named twice")
        files = [SweepFile(p) for p in args.files]
        res, notes = analyse(files, args)
        outdir = args.out or os.path.dirname(os.path.abspath(args.files[0]))
        study.require_writable_dir(outdir)
    except (Refused, atc_h5.AtcFileError, study.StudyError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    for n in notes:
        print(f"{PROG}: note: {n}", file=sys.stderr)
    for p, s in res["ultimate_bound_source"].items():
        print(f"{PROG}: note: ultimate bound of {p}: {s}", file=sys.stderr)
    for p, s in res["verdict_source"].items():
        print(f"{PROG}: note: verdicts of {p}: {s}", file=sys.stderr)
    if res["marginalised"]:
        print(f"{PROG}: note: marginalised over " + ", ".join(
            res["marginalised"]), file=sys.stderr)
    md = markdown(res, args)
    paths = []
    for name, text in (("robustness.md", md), ("robustness.json", to_json(res))):
        path = os.path.join(outdir, name)
        with open(path, "w") as f:
            f.write(text)
        paths.append(path)
    paths += heatmaps(res, args, outdir, opts)
    sys.stdout.write(md)
    for p in paths:
        print(p, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
