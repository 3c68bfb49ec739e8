#!/usr/bin/python3
"""Paired comparison of controllers run on the same Monte Carlo draws.

    compare.py A.h5 B.h5 [C.h5 ...] [--outdir DIR] [--no-trajectories]
               [--format pdf|svg|png] [--dpi N] [--tmin S] [--tmax S] [--no-title]

Each file is an `atc sweep` (or `atc run`) file, typically of the same [sweep]
section under different controller.type (experiments/compare/).  Run K of one
file is paired with run K of every other file.  The files must be pairable;
otherwise the script writes ONE line naming the first difference to stderr and
exits 2 (nothing is written):
    - the same number of runs;
    - the same [trajectory] section of /config (the base trajectory);
    - the same draws: /sweep/draw_names and /sweep/draws equal, over the draw
      names both files have (bit for bit; a name only one file has is noted on
      stderr and not compared).
Sections that make the figures incomparable but are not refused ([robot],
[camera], initial.q, initial.qdot, solver.t_final, output.converged_px) are
noted on stderr when they differ.

Per controller (statistics over the runs with status "ok" unless said):
    success fraction with its 95 % Wilson score interval, failures by reason
    (status), runs that failed a Lyapunov check (/runs verified = 0);
    median and p95 of final |x - x_d| (px), convergence time (s; the first t
    after which |x - x_d| stays below output.converged_px; inf = never, and
    the number that converged is given), the theta_k^ relative error
    (figure final_theta_k_rel_error, only for laws that estimate theta_k),
    peak |tau| (N m) and control effort (integral of |tau|^2 dt, N^2 m^2 s).
Paired against the FIRST file (reference A), for each other file B:
    runs that fail under A and succeed under B, and the reverse, with the
    exact McNemar p-value (two-sided binomial test on those discordant runs);
    over the runs ok under both: the median of the paired differences
    final |x - x_d| (B) - (A), its distribution-free 95 % interval (order
    statistics of the differences, binomial coverage >= 95 %), how many pairs
    B has the lower error, and the Wilcoxon signed-rank p-value.

Where each law fails, draw by draw (a run fails when its status is not "ok"):
    the matrix of draws that fail under the row's law and not under the
    column's; every pattern of failing laws with its number of draws and their
    run indices; compare_failures.csv, one line per draw that fails under some
    law (its statuses and draws); and the failure maps: the runs over the two
    most influential draw columns, one panel per law, failures coloured by
    status.  Influence of a draw column: the mutual information (bits) between
    a law's failures and the column's decile (10 equal-count bins; a column of
    at most 10 distinct values: one bin per value), the largest over the laws;
    compare.md lists it per column and law.  Initial estimates are drawn as
    factors of the truth, theta^(0) / theta.

Quantiles and Wilson intervals: atc.study (quantile: linear between order
statistics at q (n - 1), numpy's method="linear", evaluated as atc's C++
summaries, so the medians agree with `atc sweep`'s summary to the bit; +inf
entries (never converged) as there).

Written into --outdir (default: the folder of the first file), paths printed
on stderr; the markdown table is printed on stdout.  Each figure in every
--format (default PDF and a 300 dpi PNG; --no-title leaves titles out,
--tmin/--tmax window the time axis of error_vs_time):
    compare.md                        the tables below, with links to figures
    compare_failures.csv              the draws that fail under some law
    ecdf_final_position_error         ECDFs over the ok runs of each controller,
    ecdf_convergence_time             all controllers on one axis (y = fraction
    ecdf_theta_k_rel_error            of that controller's ok runs: a curve that
    ecdf_peak_tau                     ends below 1 has ok runs that never reach
    ecdf_control_effort               a finite value, e.g. never converged)
    failure_map                       where each law fails over the two most
                                      influential draw columns (with at least
                                      two paired draw columns)
    error_vs_time                     only when every file holds trajectories
                                      (output.save = full) and not with
                                      --no-trajectories: median and 5-95 % band
                                      of |x - x_d|(t) over each controller's ok runs
Exit codes: 0 written, 2 bad input (unreadable file, files not pairable), 1 other.
"""

import collections
import csv
import math
import os
import sys

import _package

PROG = "compare.py"
atc_h5, study = _package.load(PROG)

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

plt = None  # matplotlib.pyplot, imported once the files are accepted (a refusal stays fast)

quantile = study.quantile
wilson = study.wilson

# (figure file stem, table heading, unit, where: ("runs", column) or ("figure", name), log x)
METRICS = (
    ("final_position_error", "final \\|x - x_d\\|", "px", ("runs", "final_position_error"), True),
    ("convergence_time", "convergence time", "s", ("runs", "convergence_time"), False),
    ("theta_k_rel_error", "theta_k^ rel. error", "", ("figure", "final_theta_k_rel_error"), True),
    ("peak_tau", "peak \\|tau\\|", "N m", ("runs", "peak_tau"), True),
    ("control_effort", "control effort", "N^2 m^2 s", ("runs", "control_effort"), True),
)
BINS = 10  # equal-count bins of a draw column for the mutual information
STATUS_COLOURS = {"diverged": "tab:red", "singular_jacobian_estimate": "tab:purple",
                  "singular_jacobian": "tab:purple"}


class Refused(Exception):
    """Bad input: one line, exit 2."""


# --------------------------------------------------------------- statistics

def median_ci(d, level=0.95):
    """Distribution-free interval [d_(k), d_(n-k+1)] for the median of d, with
    the largest k whose binomial coverage 1 - 2 P(Bin(n, 1/2) <= k-1) is >=
    level.  (nan, nan) when n is too small for any k."""
    d = np.sort(np.asarray(d, dtype=float))
    n = d.size
    if n == 0:
        return math.nan, math.nan
    alpha = (1 - level) / 2
    cdf = stats.binom.cdf(np.arange(n), n, 0.5)  # cdf[j] = P(Bin <= j)
    ks = [k for k in range(1, n // 2 + 1) if cdf[k - 1] <= alpha]
    if not ks:
        return math.nan, math.nan
    k = ks[-1]
    return float(d[k - 1]), float(d[n - k])


def mcnemar_p(b, c):
    """Exact two-sided McNemar p-value for b and c discordant pairs."""
    if b + c == 0:
        return math.nan
    return float(stats.binomtest(min(b, c), b + c, 0.5).pvalue)


def wilcoxon_p(d):
    d = np.asarray(d, dtype=float)
    if d.size == 0 or np.all(d == 0):
        return math.nan
    try:
        return float(stats.wilcoxon(d).pvalue)
    except ValueError:
        return math.nan


def fmt(x, spec="%.3g"):
    if x is None:
        return "—"
    x = float(x)
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return spec % x


def fmt_p(p):
    if p is None or math.isnan(p):
        return "—"
    return "%.2g" % p if p >= 1e-4 else "<1e-4"


# ------------------------------------------------------------------- files

def config_sections(text, origin):
    """The /config text -> {section: {key: value}} by atc's INI rule (atc.study.parse_ini),
    values with their blanks collapsed (so that "120  150" and "120 150" compare equal)."""
    try:
        ini = study.parse_ini(text, origin)
    except study.IniError as exc:
        raise Refused(str(exc)) from None
    return collections.OrderedDict(
        (sec, collections.OrderedDict((k, " ".join(v.split())) for k, v in kv.items()))
        for sec, kv in ini.sections.items())


class Entry:
    """One file: its AtcFile and what the comparison needs from it."""

    def __init__(self, path, f):
        self.path, self.f = path, f
        self.name = os.path.basename(path)
        self.controller = f.controller
        self.config = config_sections(f.config, f"{path}:/config")
        self.n = f.n_runs
        self.status = np.array(f.status, dtype=object)
        self.ok = self.status == "ok"
        self.draw_names = list(f.draw_names or [])
        self.draws = (f.draws if f.draws is not None
                      else np.zeros((self.n, 0)))
        self.label = self.controller

    def metric(self, where):
        kind, name = where
        if kind == "runs":
            return np.asarray(self.f.field(name), dtype=float)
        if name in self.f.figure_names:
            return np.asarray(self.f.figure(name), dtype=float)
        return None


def load(paths, want_traj):
    entries = []
    for p in paths:
        try:
            f = atc_h5.open_file(p, trajectories=("x", "x_d") if want_traj else ())
        except atc_h5.AtcFileError as exc:
            raise Refused(str(exc)) from None
        entries.append(Entry(p, f))
    labels = [e.controller for e in entries]
    for e in entries:
        if labels.count(e.controller) > 1:
            e.label = f"{e.controller} ({os.path.splitext(e.name)[0]})"
    if len({e.label for e in entries}) < len(entries):
        for e in entries:
            e.label = f"{e.controller} ({e.path})"
    return entries


def section_difference(a, b, section, keys=None):
    """First differing key of [section] between two configs, as text, or None."""
    sa, sb = a.config.get(section, {}), b.config.get(section, {})
    names = keys if keys is not None else list(dict.fromkeys(list(sa) + list(sb)))
    for k in names:
        va, vb = sa.get(k), sb.get(k)
        if va != vb:
            return (f"{section}.{k} = {va!r} in {a.name} but {vb!r} in {b.name}"
                    if va is not None and vb is not None else
                    f"{section}.{k} is {'only in ' + (a.name if va is not None else b.name)}")
    return None


def check_pairable(a, b):
    """Raises Refused naming the first difference that forbids pairing a and b."""
    if a.n != b.n:
        raise Refused(f"{b.path}: {b.n} runs but {a.path} has {a.n}: "
                      "runs are paired by index, the run counts must be equal")
    diff = section_difference(a, b, "trajectory")
    if diff:
        raise Refused(f"{b.path}: different base trajectory than {a.path}: {diff}")
    common = [k for k in a.draw_names if k in b.draw_names]
    for k in common:
        ca = a.draws[:, a.draw_names.index(k)]
        cb = b.draws[:, b.draw_names.index(k)]
        same = (ca == cb) | (np.isnan(ca) & np.isnan(cb))
        if not np.all(same):
            r = int(np.flatnonzero(~same)[0])
            seeds = (a.f.attrs.get("sweep_seed"), b.f.attrs.get("sweep_seed"))
            raise Refused(f"{b.path}: draws differ from {a.path}: {k} of run {r} is "
                          f"{cb[r]!r} against {ca[r]!r} (sweep seeds {seeds[1]} and "
                          f"{seeds[0]}): not the same draws")
    return common


def notes_for(a, b, common):
    notes = []
    for k in a.draw_names:
        if k not in b.draw_names:
            notes.append(f"draw {k} is only in {a.name}: not compared")
    for k in b.draw_names:
        if k not in a.draw_names:
            notes.append(f"draw {k} is only in {b.name}: not compared")
    if not common and a.n > 1:
        notes.append(f"{a.name} and {b.name} share no drawn key: runs are paired by index only")
    for section, keys in (("robot", None), ("camera", None), ("initial", ["q", "qdot"]),
                          ("solver", ["t_final"]), ("output", ["converged_px"])):
        diff = section_difference(a, b, section, keys)
        if diff:
            notes.append(f"not refused, but the figures may not be comparable: {diff}")
    return notes


# ----------------------------------------------------------------- figures

def save(fig, outdir, stem, written, opts):
    for path in study.save_figure(fig, outdir, stem, opts):
        written.append(path)
        print(path, file=sys.stderr)


def ecdf_figure(entries, stem, heading, unit, where, logx, outdir, written, opts):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    drawn = 0
    finite_all = []
    for e in entries:
        v = e.metric(where)
        if v is None:
            continue
        v = v[e.ok]
        n_ok = v.size
        fin = np.sort(v[np.isfinite(v)])
        if n_ok == 0:
            continue
        finite_all.append(fin)
        y = np.arange(1, fin.size + 1) / n_ok
        extra = "" if fin.size == n_ok else f", {n_ok - fin.size} never"
        ax.step(fin, y, where="post", label=f"{e.label} ({n_ok} ok of {e.n}{extra})")
        drawn += 1
    title = heading.replace("\\|", "|")
    if drawn == 0:
        ax.text(0.5, 0.5, f"no controller has {title}" if where[0] == "figure"
                else "no successful runs", ha="center", va="center", transform=ax.transAxes)
    else:
        vals = np.concatenate(finite_all) if finite_all else np.array([])
        if logx and vals.size and np.all(vals > 0) and vals.max() > 10 * vals.min():
            ax.set_xscale("log")
        ax.legend(fontsize=8, loc="best")
        ax.set_ylim(0, 1.02)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel(f"{title}" + (f" [{unit}]" if unit else ""))
    ax.set_ylabel("fraction of the controller's ok runs")
    study.set_title(ax, f"ECDF of {title} (runs with status ok)", opts)
    save(fig, outdir, f"ecdf_{stem}", written, opts)


def error_vs_time_figure(entries, outdir, written, opts):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for e in entries:
        x, xd = e.f.data["x"], e.f.data["x_d"]
        err = np.linalg.norm(x - xd, axis=2)[e.ok]
        if err.shape[0] == 0:
            continue
        w = study.time_window(e.f.time, opts)
        t, err = e.f.time[w], err[:, w]
        med = study.quantile_along(err, 0.5, axis=0)
        lo = study.quantile_along(err, 0.05, axis=0)
        hi = study.quantile_along(err, 0.95, axis=0)
        line, = ax.plot(t, med, label=f"{e.label} (median, 5-95 %, {err.shape[0]} ok)")
        ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_yscale("log")
    study.set_time_axis(ax, entries[0].f.time, opts)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|x - x_d| [px]")
    study.set_title(ax, "|x - x_d|(t) over each controller's ok runs", opts)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, outdir, "error_vs_time", written, opts)


# ------------------------------------------------- where each law fails

def draw_axis(A, name):
    """(values per run, axis label) of draw column `name` of the reference file: an initial
    estimate as its factor of the truth, theta^(0) / theta; any other draw as drawn."""
    v = A.draws[:, A.draw_names.index(name)]
    for block in ("theta_d_hat", "theta_k_hat", "theta_g_hat"):
        prefix = f"initial.{block}["
        if name.startswith(prefix) and name.endswith("]"):
            i = int(name[len(prefix):-1])
            param = block[:-len("_hat")]
            true = A.f.parameters.get(param)
            if true is not None and i < true.size and true[i] != 0:
                sym = param.split("_", 1)[1]
                return v / true[i], f"theta_{sym}{i + 1}^(0) / theta_{sym}{i + 1}"
    return v, name


def bins_of(v):
    """Bin index per run: one bin per value for at most BINS distinct values, else BINS
    equal-count bins (edges at the deciles; ties stay in one bin)."""
    distinct = np.unique(v)
    if distinct.size <= BINS:
        return np.searchsorted(distinct, v)
    edges = [quantile(v, k / BINS) for k in range(1, BINS)]
    return np.searchsorted(np.asarray(edges), v, side="right")


def mutual_information(fail, b):
    """I(fail; bin) in bits, from the empirical joint distribution."""
    n = fail.size
    if n == 0:
        return 0.0
    mi = 0.0
    pf = np.array([(~fail).mean(), fail.mean()])
    for k in np.unique(b):
        in_k = b == k
        pk = in_k.mean()
        for y, py in ((0, pf[0]), (1, pf[1])):
            pxy = np.mean(in_k & (fail == bool(y)))
            if pxy > 0:
                mi += pxy * math.log2(pxy / (pk * py))
    return max(mi, 0.0)


def influence(entries, common):
    """{column: [MI per law]} over the draw columns every file shares, and the columns in
    decreasing order of their largest MI (ties: draw order)."""
    A = entries[0]
    table = collections.OrderedDict()
    for name in common:
        b = bins_of(A.draws[:, A.draw_names.index(name)])
        table[name] = [mutual_information(~e.ok, b) for e in entries]
    order = sorted(table, key=lambda c: (-max(table[c]), common.index(c)))
    return table, order


def failure_patterns(entries):
    """[(laws failing, run indices)] for every combination of failing laws that occurs,
    most draws first."""
    fails = np.column_stack([~e.ok for e in entries])
    groups = collections.OrderedDict()
    for r in np.flatnonzero(fails.any(axis=1)):
        key = tuple(bool(x) for x in fails[r])
        groups.setdefault(key, []).append(int(r))
    out = [([e.label for e, x in zip(entries, key) if x], runs) for key, runs in groups.items()]
    return sorted(out, key=lambda t: (-len(t[1]), t[1][0]))


def failure_map_figure(entries, columns, outdir, written, opts):
    """One panel per law over the two draw columns: ok runs grey, failures by status."""
    A = entries[0]
    xv, xl = draw_axis(A, columns[0])
    yv, yl = draw_axis(A, columns[1])
    n = len(entries)
    ncol = min(n, 4)
    nrow = (n + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.4 * nrow), sharex=True, sharey=True,
                             squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, e in zip(axes.flat, entries):
        ax.scatter(xv[e.ok], yv[e.ok], s=5, c="0.75", lw=0, label=f"ok ({int(e.ok.sum())})")
        for st in sorted(set(e.status[~e.ok])):
            m = e.status == st
            ax.scatter(xv[m], yv[m], s=16, c=STATUS_COLOURS.get(st, "tab:orange"), lw=0.3,
                       edgecolor="white", label=f"{st} ({int(m.sum())})")
        ax.set_title(f"{e.label}: {int((~e.ok).sum())} of {e.n} fail", fontsize=9)  # tells panels apart
        ax.legend(fontsize=7, loc="best", markerscale=1.5)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel(xl)
    for ax in axes[:, 0]:
        ax.set_ylabel(yl)
    study.set_title(fig, "Where each law fails over the two most influential draws "
                    "(mutual information with the failures)", opts, fontsize=10)
    save(fig, outdir, "failure_map", written, opts)


def write_failures_csv(entries, outdir, written):
    """compare_failures.csv: the draws that fail under some law, their statuses and draws."""
    A = entries[0]
    fails = np.column_stack([~e.ok for e in entries]).any(axis=1)
    path = os.path.join(outdir, "compare_failures.csv")
    with open(path + ".tmp", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["run"] + [f"status {e.label}" for e in entries] + list(A.draw_names))
        for r in np.flatnonzero(fails):
            w.writerow([int(r)] + [e.status[r] for e in entries] + [repr(float(v)) for v in A.draws[r]])
    os.replace(path + ".tmp", path)
    written.append(path)
    print(path, file=sys.stderr)


# ---------------------------------------------------------------- markdown

def med_p95(v):
    return f"{fmt(quantile(v, 0.5))} / {fmt(quantile(v, 0.95))}"


def markdown(entries, notes, figures, where_fail):
    A = entries[0]
    traj = A.config.get("trajectory", {})
    ttype = traj.get("type", "?")
    sweep = A.config.get("sweep", {})
    lines = ["# Paired controller comparison", ""]
    lines.append(f"Trajectory: {ttype} ("
                 + ", ".join(f"{k} = {v}" for k, v in traj.items()
                             if k != "type" and (ttype != "circle" or k in ("center", "radius", "omega"))
                             and (ttype != "setpoint" or k == "point"))
                 + f"); {A.n} runs paired by index; seed {sweep.get('seed', '—')}; "
                 f"t_final {A.config.get('solver', {}).get('t_final', '?')} s; "
                 f"drawn: {', '.join(sorted({k.split('[')[0] for k in A.draw_names})) or 'nothing'}.")
    lines.append("")
    lines.append("| controller | file |")
    lines.append("|---|---|")
    for e in entries:
        lines.append(f"| {e.label} | {e.path} |")
    lines.append("")

    lines.append("## Outcomes")
    lines.append("")
    lines.append("| controller | runs | ok | success [95 % Wilson] | failures by reason | failed a Lyapunov check |")
    lines.append("|---|---|---|---|---|---|")
    for e in entries:
        k = int(e.ok.sum())
        lo, hi = wilson(k, e.n)
        reasons = collections.Counter(s for s in e.status if s != "ok")
        rtxt = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items(), key=lambda t: (-t[1], t[0]))) or "none"
        ver = np.asarray(e.f.field("verified"))
        vtxt = str(int((ver == 0).sum())) + ("" if not (ver == -1).any() else f" ({int((ver == -1).sum())} not checked)")
        lines.append(f"| {e.label} | {e.n} | {k} | {100 * k / max(e.n, 1):.1f} % "
                     f"[{100 * lo:.1f}, {100 * hi:.1f}] | {rtxt} | {vtxt} |")
    lines.append("")

    lines.append("## Over the successful runs (median / p95)")
    lines.append("")
    head = ["controller"]
    for stem, heading, unit, where, _ in METRICS:
        head.append(heading + (f" [{unit}]" if unit else ""))
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for e in entries:
        row = [e.label]
        for stem, heading, unit, where, _ in METRICS:
            v = e.metric(where)
            if v is None:
                row.append("— (not estimated)")
                continue
            v = v[e.ok]
            cell = med_p95(v)
            if stem == "convergence_time":
                cell += f" ({int(np.isfinite(v).sum())} of {v.size} converged)"
            row.append(cell)
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")

    if len(entries) > 1:
        lines.append(f"## Paired against {A.label} (A, the first file)")
        lines.append("")
        lines.append("Discordant runs: fail under one, succeed under the other (exact McNemar p). "
                     "Final error: over the runs ok under both, d = final |x - x_d| under B minus under A.")
        lines.append("")
        lines.append("| B | both ok | A fails, B ok | A ok, B fails | both fail | McNemar p | "
                     "median d [95 % CI] px | B lower | Wilcoxon p |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        ea = A.metric(("runs", "final_position_error"))
        for B in entries[1:]:
            both = A.ok & B.ok
            b_only = int((~A.ok & B.ok).sum())
            a_only = int((A.ok & ~B.ok).sum())
            neither = int((~A.ok & ~B.ok).sum())
            eb = B.metric(("runs", "final_position_error"))
            d = (eb - ea)[both]
            d = d[np.isfinite(d)]
            lo, hi = median_ci(d)
            lower = int((d < 0).sum())
            lines.append(f"| {B.label} | {int(both.sum())} | {b_only} | {a_only} | {neither} | "
                         f"{fmt_p(mcnemar_p(b_only, a_only))} | {fmt(quantile(d, 0.5))} "
                         f"[{fmt(lo)}, {fmt(hi)}] | {lower} of {d.size} | {fmt_p(wilcoxon_p(d))} |")
        lines.append("")

    lines += failure_markdown(entries, where_fail)

    if notes:
        lines.append("## Notes")
        lines.append("")
        for n in notes:
            lines.append(f"- {n}")
        lines.append("")
    lines.append("## Figures")
    lines.append("")
    for p in figures:
        lines.append(f"- [{os.path.basename(p)}]({os.path.basename(p)})")
    lines.append("")
    lines.append("Quantiles: linear between order statistics (numpy \"linear\"), as atc's summary. "
                 "Success interval: Wilson score, 95 %. Median-difference interval: order "
                 "statistics, binomial coverage >= 95 %.")
    return "\n".join(lines) + "\n"


def failure_markdown(entries, wf):
    """The sections on where the laws fail: the pairwise matrix, the patterns, the influence."""
    L = ["## Where the laws fail, draw by draw", "",
         "A run fails when its status is not ok. Row law fails, column law ok: the number of draws "
         "(the diagonal: every failure of the row's law). The draws themselves: "
         "[compare_failures.csv](compare_failures.csv).", ""]
    L.append("| fails under \\ ok under | " + " | ".join(e.label for e in entries) + " |")
    L.append("|---|" + "---|" * len(entries))
    for a in entries:
        row = []
        for b in entries:
            row.append(str(int((~a.ok).sum())) if a is b else str(int((~a.ok & b.ok).sum())))
        L.append(f"| {a.label} | " + " | ".join(row) + " |")
    L.append("")
    L.append("| laws that fail | draws | runs |")
    L.append("|---|---|---|")
    if not wf["patterns"]:
        L.append("| none | 0 | |")
    for laws, runs in wf["patterns"]:
        shown = ", ".join(str(r) for r in runs[:12]) + (f", ... ({len(runs) - 12} more)" if len(runs) > 12 else "")
        L.append(f"| {', '.join(laws)} | {len(runs)} | {shown} |")
    L.append("")
    if wf["table"]:
        L.append("## Which draws matter")
        L.append("")
        L.append(f"Mutual information (bits) between each law's failures and a draw column's decile "
                 f"({BINS} equal-count bins; one bin per value for at most {BINS} values). "
                 + (f"The failure map shows the two largest: {wf['map'][0]} and {wf['map'][1]}."
                    if wf["map"] else "No failure map: fewer than two draw columns are shared."))
        L.append("")
        L.append("| draw | " + " | ".join(e.label for e in entries) + " |")
        L.append("|---|" + "---|" * len(entries))
        for c in wf["order"]:
            L.append(f"| {c} | " + " | ".join(f"{v:.3f}" for v in wf["table"][c]) + " |")
        L.append("")
    return L


# -------------------------------------------------------------------- main

def main(argv=None):
    ap = study.ArgumentParser(prog=PROG, description="Paired comparison of atc sweeps on the same draws.")
    ap.add_argument("files", nargs="+", help="atc sweep files; the first is the reference")
    ap.add_argument("--outdir", help="folder for compare.md and the figures "
                    "(default: the folder of the first file)")
    ap.add_argument("--no-trajectories", action="store_true",
                    help="do not read trajectories (skips error_vs_time)")
    study.add_figure_arguments(ap)
    args = ap.parse_args(argv)

    try:
        opts = study.figure_options(args)
        if len(set(os.path.realpath(p) for p in args.files)) < len(args.files):
            raise Refused("a file is named twice")
        entries = load(args.files, not args.no_trajectories)
        notes = []
        for i in range(len(entries)):
            for j in range(i + 1, len(entries)):
                common = check_pairable(entries[i], entries[j])
                if i == 0:
                    notes += notes_for(entries[i], entries[j], common)
        outdir = args.outdir or os.path.dirname(os.path.abspath(args.files[0]))
        study.require_writable_dir(outdir)
    except (Refused, study.StudyError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2

    global plt
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for n in notes:
        print(f"{PROG}: note: {n}", file=sys.stderr)

    written = []
    for stem, heading, unit, where, logx in METRICS:
        ecdf_figure(entries, stem, heading, unit, where, logx, outdir, written, opts)
    with_traj = [("x" in e.f.data and "x_d" in e.f.data) for e in entries]
    if not args.no_trajectories and all(with_traj):
        error_vs_time_figure(entries, outdir, written, opts)
    elif not args.no_trajectories and any(with_traj):
        print(f"{PROG}: note: error_vs_time skipped: "
              f"{entries[with_traj.index(False)].path} holds no trajectories (output.save = summary)",
              file=sys.stderr)

    # where each law fails: over the draw columns every file holds (the same values: paired)
    common = [c for c in entries[0].draw_names if all(c in e.draw_names for e in entries[1:])]
    table, order = influence(entries, common)
    map_columns = order[:2] if len(order) >= 2 else None
    if map_columns:
        failure_map_figure(entries, map_columns, outdir, written, opts)
    else:
        print(f"{PROG}: note: failure_map skipped: fewer than two draw columns are shared by the files",
              file=sys.stderr)
    write_failures_csv(entries, outdir, written)
    where_fail = {"table": table, "order": order, "map": map_columns, "patterns": failure_patterns(entries)}

    md = markdown(entries, notes, [w for w in written if not w.endswith(".csv")], where_fail)
    path = os.path.join(outdir, "compare.md")
    with open(path + ".tmp", "w", encoding="utf-8") as out:
        out.write(md)
    os.replace(path + ".tmp", path)
    print(path, file=sys.stderr)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
