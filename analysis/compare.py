#!/usr/bin/python3
"""Paired comparison of controllers run on the same Monte Carlo draws.

    compare.py A.h5 B.h5 [C.h5 ...] [--outdir DIR] [--no-trajectories]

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

Quantiles interpolate linearly between order statistics at the virtual index
q (n - 1) (numpy's method="linear"), evaluated as atc's C++ summary does
(Quantile in src/cli/commands.cc), so the medians agree with `atc sweep`'s
summary to the bit; with +inf entries (never converged) a quantile between a
finite value and +inf is +inf, as in the C++.

Written into --outdir (default: the folder of the first file), paths printed
on stderr; the markdown table is printed on stdout:
    compare.md                        the tables below, with links to figures
    ecdf_final_position_error.png     ECDFs over the ok runs of each controller,
    ecdf_convergence_time.png         all controllers on one axis (y = fraction
    ecdf_theta_k_rel_error.png        of that controller's ok runs: a curve that
    ecdf_peak_tau.png                 ends below 1 has ok runs that never reach
    ecdf_control_effort.png           a finite value, e.g. never converged)
    error_vs_time.png                 only when every file holds trajectories
                                      (output.save = full) and not with
                                      --no-trajectories: median and 5-95 % band
                                      of |x - x_d|(t) over each controller's ok runs
Exit codes: 0 written, 2 bad input (unreadable file, files not pairable), 1 other.
"""

import argparse
import collections
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import atc_h5  # noqa: E402

from scipy import stats  # noqa: E402

plt = None  # matplotlib.pyplot, imported once the files are accepted (a refusal stays fast)

DPI = 120
Z95 = 1.959963984540054  # two-sided 95 % normal quantile

# (figure file stem, table heading, unit, where: ("runs", column) or ("figure", name), log x)
METRICS = (
    ("final_position_error", "final \\|x - x_d\\|", "px", ("runs", "final_position_error"), True),
    ("convergence_time", "convergence time", "s", ("runs", "convergence_time"), False),
    ("theta_k_rel_error", "theta_k^ rel. error", "", ("figure", "final_theta_k_rel_error"), True),
    ("peak_tau", "peak \\|tau\\|", "N m", ("runs", "peak_tau"), True),
    ("control_effort", "control effort", "N^2 m^2 s", ("runs", "control_effort"), True),
)


class Refused(Exception):
    """Bad input: one line, exit 2."""


# --------------------------------------------------------------- statistics

def quantile(values, q):
    """Quantile q (linear between order statistics at q (n - 1)), evaluated as
    Quantile in src/cli/commands.cc (same as analysis/report.py): v[i] + f
    (v[i+1] - v[i]); between an infinite and another value the lower one if q
    falls exactly on it, else the upper one.  NaN for an empty input."""
    v = np.sort(np.asarray(values, dtype=float).reshape(-1))
    n = v.size
    if n == 0:
        return math.nan
    pos = q * (n - 1)
    i = int(pos)
    if i + 1 >= n or v[i] == v[i + 1]:
        return float(v[i])
    if not (np.isfinite(v[i]) and np.isfinite(v[i + 1])):
        return float(v[i] if pos == i else v[i + 1])
    return float(v[i] + (pos - i) * (v[i + 1] - v[i]))


def wilson(k, n, z=Z95):
    """95 % Wilson score interval of a binomial proportion k / n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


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

def parse_ini(text):
    """The /config text -> {section: {key: value}} (comments and blanks dropped)."""
    out, section = collections.OrderedDict(), ""
    for raw in (text or "").splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
            out.setdefault(section, collections.OrderedDict())
            continue
        if "=" in line:
            k, v = line.split("=", 1)
            out.setdefault(section, collections.OrderedDict())[k.strip()] = " ".join(v.split())
    return out


class Entry:
    """One file: its AtcFile and what the comparison needs from it."""

    def __init__(self, path, f):
        self.path, self.f = path, f
        self.name = os.path.basename(path)
        self.controller = f.controller
        self.config = parse_ini(f.config)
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

def save(fig, outdir, name, written):
    path = os.path.join(outdir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    written.append(path)
    print(path, file=sys.stderr)


def ecdf_figure(entries, stem, heading, unit, where, logx, outdir, written):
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
    ax.set_title(f"ECDF of {title} (runs with status ok)")
    save(fig, outdir, f"ecdf_{stem}.png", written)


def error_vs_time_figure(entries, outdir, written):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for e in entries:
        x, xd = e.f.data["x"], e.f.data["x_d"]
        err = np.linalg.norm(x - xd, axis=2)[e.ok]
        if err.shape[0] == 0:
            continue
        t = e.f.time
        med = np.array([quantile(c, 0.5) for c in err.T])
        lo = np.array([quantile(c, 0.05) for c in err.T])
        hi = np.array([quantile(c, 0.95) for c in err.T])
        line, = ax.plot(t, med, label=f"{e.label} (median, 5-95 %, {err.shape[0]} ok)")
        ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|x - x_d| [px]")
    ax.set_title("|x - x_d|(t) over each controller's ok runs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, outdir, "error_vs_time.png", written)


# ---------------------------------------------------------------- markdown

def med_p95(v):
    return f"{fmt(quantile(v, 0.5))} / {fmt(quantile(v, 0.95))}"


def markdown(entries, notes, figures):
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


# -------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description="Paired comparison of atc sweeps on the same draws.")
    ap.add_argument("files", nargs="+", help="atc sweep files; the first is the reference")
    ap.add_argument("--outdir", help="folder for compare.md and the figures "
                    "(default: the folder of the first file)")
    ap.add_argument("--no-trajectories", action="store_true",
                    help="do not read trajectories (skips error_vs_time.png)")
    args = ap.parse_args(argv)

    try:
        if len(set(os.path.realpath(p) for p in args.files)) < len(args.files):
            raise Refused("a file is named twice")
        entries = load(args.files, not args.no_trajectories)
        notes = []
        for i in range(len(entries)):
            for j in range(i + 1, len(entries)):
                common = check_pairable(entries[i], entries[j])
                if i == 0:
                    notes += notes_for(entries[i], entries[j], common)
    except Refused as exc:
        print(f"compare.py: {exc}", file=sys.stderr)
        return 2

    global plt
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir = args.outdir or os.path.dirname(os.path.abspath(args.files[0]))
    os.makedirs(outdir, exist_ok=True)
    for n in notes:
        print(f"compare.py: note: {n}", file=sys.stderr)

    written = []
    for stem, heading, unit, where, logx in METRICS:
        ecdf_figure(entries, stem, heading, unit, where, logx, outdir, written)
    with_traj = [("x" in e.f.data and "x_d" in e.f.data) for e in entries]
    if not args.no_trajectories and all(with_traj):
        error_vs_time_figure(entries, outdir, written)
    elif not args.no_trajectories and any(with_traj):
        print("compare.py: note: error_vs_time.png skipped: "
              f"{entries[with_traj.index(False)].path} holds no trajectories (output.save = summary)",
              file=sys.stderr)

    md = markdown(entries, notes, written)
    path = os.path.join(outdir, "compare.md")
    with open(path + ".tmp", "w", encoding="utf-8") as out:
        out.write(md)
    os.replace(path + ".tmp", path)
    print(path, file=sys.stderr)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
