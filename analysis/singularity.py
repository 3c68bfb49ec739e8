#!/usr/bin/python3
"""The singularity study: the same Monte Carlo draws with and without the projection of the
kinematic update (experiments/singularity/, scripts/run_singularity.sh).

    PYTHONPATH=build/python singularity.py NONE.h5 OTHER.h5 [OTHER.h5 ...] [--outdir DIR]
        [--format pdf|svg|png] [--dpi N] [--tmin S] [--tmax S] [--no-title]

The first file is the reference (controller.projection = none). Run K of every file is paired
with run K of the first: the files must have the same number of runs and the same drawn
initial.theta_k_hat (bit for bit); otherwise ONE line naming the difference goes to stderr and
the exit status is 2 (nothing is written). Files of another trajectory (the transpose-Jacobian
set-point reference) are accepted with a note: only their outcomes are comparable.

Per file (a row of the table): runs; success fraction with its 95 % Wilson interval; failures
by status; runs that failed a Lyapunov check (/runs verified = 0); median and p95 convergence
time over the ok runs that converged (and how many did); for projected files: the guaranteed
|det J^| bound, the smallest min |det J^| / bound over all runs, runs below the bound, runs whose
q left the band (time_outside_band > 0), runs whose theta_k^ left Omega1, runs whose initial
estimate was projected, and the median time with the projection active. Paired with the first
file: runs that fail there and succeed here, and the reverse.

Written into --outdir (default: the first file's folder), each figure in every --format
(default PDF and a 300 dpi PNG; --tmin/--tmax window the time axis of det_margin_over_time,
--no-title leaves titles out); the table is printed on stdout:
    singularity.md                     the table, the list of runs that still fail and why
    scatter_initial_estimates          theta_k^(0): the factor of k2 against the ratio spread
                                       (k4^/k3^) / (k2^/k1^) (log), coloured by outcome, for the
                                       first file and for each projected file
    det_margin_over_time               |det J^|(t) (px^2) for the runs that fail
                                       without projection, without (left) and with each
                                       projection, with the guaranteed bound (needs
                                       output.save = full; skipped with a note otherwise)
Success intervals: atc.study.wilson; quantiles: atc.study.quantile (atc's summaries' definition).
Exit codes: 0 written, 2 bad input, 1 other.
"""

import collections
import math
import os
import sys

import _package

PROG = "singularity.py"
atc_h5, study = _package.load(PROG)

import numpy as np  # noqa: E402

wilson = study.wilson
quantile = study.quantile


def fmt(x, spec="%.3g"):
    if x is None:
        return "—"
    x = float(x)
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return spec % x

COLOURS = {"ok": "tab:green", "diverged": "tab:red", "singular_jacobian_estimate": "tab:purple"}


class Refused(Exception):
    pass


class Entry:
    def __init__(self, path, want_traj):
        try:
            self.f = atc_h5.open_file(path, trajectories=("det_J_hat",) if want_traj else ())
        except atc_h5.AtcFileError as exc:
            raise Refused(str(exc)) from None
        self.path = path
        try:
            self.config = study.parse_ini(self.f.config, f"{path}:/config")
        except study.IniError as exc:
            raise Refused(str(exc)) from None
        self.projection = self.config.get("controller.projection", "none")
        self.trajectory = self.config.get("trajectory.type", "circle")
        self.label = self.f.controller + ("" if self.projection == "none" else " + " + self.projection)
        if self.trajectory != "circle":
            self.label += f" ({self.trajectory})"
        self.status = np.array(self.f.status, dtype=object)
        self.ok = self.status == "ok"
        self.n = self.f.n_runs

    def figure(self, name):
        return np.asarray(self.f.figure(name), dtype=float) if name in self.f.figure_names else None

    def theta_k0(self):
        names = list(self.f.draw_names or [])
        cols = [names.index(f"initial.theta_k_hat[{i}]") for i in range(4)
                if f"initial.theta_k_hat[{i}]" in names]
        if len(cols) == 4:
            return self.f.draws[:, cols]
        cols = [i for i, n in enumerate(names) if n.startswith("initial.theta_k_hat")]
        if len(cols) != 4:
            raise Refused(f"{self.path}: no drawn initial.theta_k_hat (draw names: {' '.join(names)})")
        return self.f.draws[:, cols]


def check_pairable(a, b, notes):
    if a.n != b.n:
        raise Refused(f"{b.path}: {b.n} runs but {a.path} has {a.n}: runs are paired by index")
    ta, tb = a.theta_k0(), b.theta_k0()
    same = (ta == tb) | (np.isnan(ta) & np.isnan(tb))
    if not np.all(same):
        r = int(np.flatnonzero(~same.all(axis=1))[0])
        raise Refused(f"{b.path}: drawn initial.theta_k_hat of run {r} differs from {a.path}: not the same draws")
    if a.trajectory != b.trajectory:
        notes.append(f"{b.path}: trajectory.type = {b.trajectory} (not {a.trajectory}): only outcomes are comparable")


def row(e, ref):
    n, k = e.n, int(e.ok.sum())
    lo, hi = wilson(k, n)
    fails = collections.Counter(s for s in e.status if s != "ok")
    ver = np.asarray(e.f.field("verified"))
    conv = np.asarray(e.f.field("convergence_time"), dtype=float)[e.ok]
    finite = conv[np.isfinite(conv)]
    out = collections.OrderedDict()
    out["file"] = e.label
    out["runs"] = str(n)
    out["ok"] = f"{k / n:.3f} [{lo:.3f}, {hi:.3f}]"
    out["failures"] = ", ".join(f"{s} {c}" for s, c in sorted(fails.items())) or "none"
    out["failed a check"] = str(int((ver == 0).sum()))
    out["conv. time median / p95 (s)"] = (f"{fmt(quantile(finite, 0.5))} / {fmt(quantile(finite, 0.95))} "
                                          f"({finite.size} converged)")
    bound = e.figure("det_bound")
    if bound is not None:
        ratio = e.figure("min_det_over_bound")
        out["det bound (px^2)"] = fmt(np.nanmin(bound), "%.4g")
        out["min det / bound"] = fmt(np.nanmin(ratio), "%.3g")
        out["runs below bound"] = str(int((ratio < 1.0).sum()))
        out["runs leaving band"] = str(int((e.figure("time_outside_band") > 0).sum()))
        out["left Omega1"] = str(int((e.figure("left_omega1") > 0).sum()))
        out["max f"] = fmt(np.nanmax(e.figure("max_set_f")), "%.4g")
        out["initially projected"] = str(int((e.figure("initial_projection_distance") > 0).sum()))
        out["projection active median (s)"] = fmt(quantile(e.figure("projection_active_time"), 0.5))
    if e is not ref:
        fixed = int((~ref.ok & e.ok).sum())
        broke = int((ref.ok & ~e.ok).sum())
        out["vs first: fixed / broken"] = f"{fixed} / {broke}"
    return out


def table(rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(r.get(k, "—") for k in keys) + " |")
    return "\n".join(lines)


def still_failing(e):
    lines = []
    if e.projection == "none":
        return lines
    t0 = e.theta_k0()
    ratio = e.figure("min_det_over_bound")
    outside = e.figure("time_outside_band")
    t_end = np.asarray(e.f.field("t_end"), dtype=float)
    for r in np.flatnonzero(~e.ok):
        lines.append(f"- {e.label}, run {r}: {e.status[r]} at t = {t_end[r]:.4g} s; theta_k^(0) = "
                     f"{' '.join('%.1f' % v for v in t0[r])}; min |det J^| / bound = {ratio[r]:.3g}; "
                     f"time outside the band = {outside[r]:.3g} s")
    return lines


def scatter(entries, outdir, written, plt, opts):
    shown = [entries[0]] + [e for e in entries[1:] if e.projection != "none"]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.6 * len(shown), 4.2), sharex=True, sharey=True, squeeze=False)
    truth = np.asarray(entries[0].f.theta_k, dtype=float)
    for ax, e in zip(axes[0], shown):
        t0 = e.theta_k0()
        fk2 = t0[:, 1] / truth[1]
        spread = (t0[:, 3] / t0[:, 2]) / (t0[:, 1] / t0[:, 0])
        for s in sorted(set(e.status), key=lambda s: s != "ok"):
            m = e.status == s
            ax.scatter(fk2[m], spread[m], s=6 if s == "ok" else 14, c=COLOURS.get(s, "tab:orange"),
                       label=f"{s} ({int(m.sum())})", alpha=0.6 if s == "ok" else 0.95)
        for y in (0.419, 2.385):
            ax.axhline(y, color="0.5", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("theta_k2^(0) / theta_k2")
        ax.set_title(e.label, fontsize=9)  # tells the panels apart: kept with --no-title
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("ratio spread (k4^/k3^) / (k2^/k1^) at t = 0\n(dashed: the criterion of 2b, sigma = 0.409)")
    save(fig, outdir, "scatter_initial_estimates", written, opts)


def save(fig, outdir, stem, written, opts):
    """Writes one figure into outdir in every format and lists the files."""
    written.extend(study.save_figure(fig, outdir, stem, opts))


def det_margin(entries, outdir, written, notes, plt, opts):
    ref = entries[0]
    failing = np.flatnonzero(~ref.ok)
    usable = [e for e in entries if e.trajectory == ref.trajectory and "det_J_hat" in e.f.data]
    if ref not in usable or len(failing) == 0:
        notes.append("det_margin_over_time not drawn: no failing runs, or no stored det_J_hat "
                     "(output.save = full needed)")
        return
    fig, axes = plt.subplots(1, len(usable), figsize=(4.6 * len(usable), 4.0), sharey=True, squeeze=False)
    for ax, e in zip(axes[0], usable):
        d = np.abs(e.f.data["det_J_hat"])
        t = e.f.time
        window = study.time_window(t, opts)
        for r in failing:
            y = d[r]
            m = np.isfinite(y) & (t <= float(e.f.field("t_end")[r]) + 1e-12) & window
            ax.plot(t[m], y[m], lw=0.7, color=COLOURS.get(e.status[r], "tab:orange"), alpha=0.7)
        study.set_time_axis(ax, t, opts)
        bound = e.figure("det_bound")
        if bound is not None:
            ax.axhline(float(np.nanmin(bound)), color="k", lw=1.0, ls="--", label="guaranteed bound")
            ax.legend(fontsize=7)
        ax.set_yscale("log")
        ax.set_xlabel("t (s)")
        ax.set_title(f"{e.label}: the {len(failing)} runs that\nfail without projection", fontsize=9)
    axes[0][0].set_ylabel("|det J^| (px^2); red diverged, purple singular, green ok")
    save(fig, outdir, "det_margin_over_time", written, opts)


def image_link(stem, opts):
    """The file a markdown page shows for figure `stem`: its PNG, else its first format."""
    return f"{stem}.png" if "png" in opts.formats else f"{stem}.{opts.formats[0]}"


def main(argv):
    ap = study.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--outdir")
    study.add_figure_arguments(ap)
    args = ap.parse_args(argv)
    opts = study.figure_options(args)
    if len(args.files) < 2:
        raise Refused("need the reference (projection = none) and at least one other file")
    entries = [Entry(p, want_traj=True) for p in args.files]
    if entries[0].projection != "none":
        raise Refused(f"{entries[0].path}: the first file must be the reference without projection "
                      f"(controller.projection = {entries[0].projection})")
    notes = []
    for e in entries[1:]:
        check_pairable(entries[0], e, notes)
    outdir = args.outdir or os.path.dirname(os.path.abspath(args.files[0]))
    study.require_writable_dir(outdir)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    rows = [row(e, entries[0]) for e in entries]
    md = ["# Singularity study", "", "Files: " + ", ".join(e.path for e in entries), "", table(rows), ""]
    fails = [line for e in entries for line in still_failing(e)]
    md += ["## Runs that still fail with a projection", ""] + (fails or ["none"]) + [""]
    scatter(entries, outdir, written, plt, opts)
    det_margin(entries, outdir, written, notes, plt, opts)
    md += [f"![scatter]({image_link('scatter_initial_estimates', opts)})", ""]
    if any(os.path.basename(w).startswith("det_margin_over_time.") for w in written):
        md += [f"![det margin]({image_link('det_margin_over_time', opts)})", ""]
    text = "\n".join(md)
    path = os.path.join(outdir, "singularity.md")
    with open(path, "w") as fh:
        fh.write(text + "\n")
    written.append(path)
    print(text)
    for n in notes:
        print("note: " + n, file=sys.stderr)
    for w in written:
        print(w, file=sys.stderr)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except (Refused, study.StudyError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        sys.exit(2)
