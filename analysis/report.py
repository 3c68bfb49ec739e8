#!/usr/bin/python3
"""Figures and a markdown summary for one atc HDF5 file (a run or a sweep).

    PYTHONPATH=build/python report.py FILE.h5 [--outdir DIR] [--threshold PX]
        [--format pdf|svg|png] [--dpi N] [--tmin S] [--tmax S] [--no-title]

Writes into DIR (default: <dir of FILE>/<stem>_report/) and prints each path;
each figure in every --format (default PDF and a 300 dpi PNG; --tmin/--tmax
window the time axes of lyapunov_envelope and kinematic_estimates, --no-title
leaves the titles out):

    ecdf_convergence_time.png   ECDF over all runs of the convergence time:
                                the first stored sample time after which
                                |x - x_d| < PX (default 1 px) at every later
                                sample up to the end; runs that never get
                                there (including every run that stopped
                                early) sit at +inf
    ecdf_final_error.png        ECDFs over the runs with status "ok" of the
                                final |x - x_d|, |x - x_hat| (px) and of
                                |theta_k_hat(T) - theta_k| / |theta_k| and the
                                law's final_theta_d_rel_error (those the
                                file's controller has)
    lyapunov_envelope.png       V(t)/V(0): median and 5-95 % band over the
                                runs still running at t; the first 20 failed
                                runs (by index) as thin lines coloured by
                                outcome; below, the number still running
    initial_estimates_scatter.png
                                scatter matrix (lower triangle) of the
                                initial-estimate factors theta_hat(0)/theta
                                (every estimate block B = P_hat of the file
                                with a true /parameters/P: theta_d, theta_k
                                for yih_wu_2020), coloured by outcome;
                                diagonal: stacked histograms per outcome.
                                theta_hat(0) is /sweep/draws where a draw is
                                named initial.B[i], else the base
                                configuration's [initial] B (atc.run/1: the
                                /runs column B0); other draws are shown as
                                drawn values
    kinematic_estimates.png     theta_k_hat_i(t) of at most 200 runs (evenly
                                spaced run indices), coloured by outcome,
                                true value dashed (only for a controller
                                with a theta_k_hat block)
    <stem>_report.md            attributes, status counts, quantiles, links

Everything is computed from /time, /parameters, /runs, /figures, /sweep and
the blocks and channels the file declares (x, x_d, V; x_hat and theta_k_hat
where the controller has them), read with atc.h5 (every schema); the
final values are the last stored sample.  A figure the controller's series do
not allow is skipped with a note on stderr.  Quantiles are atc.study.quantile:
linear between order statistics (numpy's np.quantile(..., method="linear")),
the definition of the C++ summaries of `atc sweep` and `atc analyze`, evaluated
as the C++ does, so the medians here and there agree on the same file to the
bit; with +inf entries (runs that never converge) a quantile that falls
between a finite value and +inf is +inf, as in the C++.  The bands of
lyapunov_envelope are the same quantiles per sample (atc.study.quantile_along).

Outcome classes (scatter plot and markdown):
    converged        status ok and the convergence time is finite
    not converged    status ok, |x - x_d| not below PX for good by the end
    singular J^      status singular_jacobian_estimate
    diverged         status diverged
    solver/other     anything else (CV_TOO_MUCH_WORK, invalid_config,
                     non_finite_state, ...)

A file without the trajectories it needs (save = summary, or missing
datasets) still gets the markdown (from /runs alone: statuses and the final
errors that /runs records) and the scatter plot (ok runs in one class,
"ok, convergence unknown"); the other figures are not drawn and the script
exits 2 with a one-line error saying that they need save = full.

Exit status: 0 ok; 2 on a bad command line, a missing, unreadable or
non-atc file, or a file without trajectories (one line on stderr).
"""

import os
import sys
import time as _time

import _package

PROG = "report.py"
atc_h5, study = _package.load(PROG)
AtcFileError, open_file = atc_h5.AtcFileError, atc_h5.open_file

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as ticker  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
import numpy as np  # noqa: E402

# Channels every controller logs, needed for the trajectory figures; and the
# series only some controllers have (yih_wu_2020: both).
NEEDED = ("x", "x_d", "V")
OPTIONAL = ("x_hat", "theta_k_hat")
MAX_FAILED_LINES = 20
MAX_KIN_RUNS = 200

FIG_CONV = "ecdf_convergence_time.png"
FIG_FINAL = "ecdf_final_error.png"
FIG_LYAP = "lyapunov_envelope.png"
FIG_SCATTER = "initial_estimates_scatter.png"
FIG_KIN = "kinematic_estimates.png"

# Outcome classes: key -> (label, colour, scatter marker).
OUTCOMES = {
    "converged": ("converged", "#4c72b0", "o"),
    "unknown": ("ok, convergence unknown", "#4c72b0", "o"),
    "not_converged": ("not converged (ok)", "#ff9f1c", "s"),
    "singular": (r"singular $\hat J$", "#9b30d9", "^"),
    "diverged": ("diverged", "#d62728", "o"),
    "other": ("solver / other failure", "#202020", "X"),
}

THETA_K_LABELS = [r"$\theta_{k1} = v_1 l_1$", r"$\theta_{k2} = v_1 l_2$",
                  r"$\theta_{k3} = v_2 l_1$", r"$\theta_{k4} = v_2 l_2$"]


class UsageError(Exception):
    pass


# ---------------------------------------------------------------- numerics

quantile = study.quantile


def convergence_times(time, err, threshold):
    """First sample time after which err < threshold at every later sample,
    +inf if err is not below threshold (or NaN) at the last sample."""
    below = err < threshold                    # NaN compares False
    bad = ~below
    n = time.size
    last_bad = n - 1 - np.argmax(bad[:, ::-1], axis=1)
    tc = np.where(bad.any(axis=1), time[np.minimum(last_bad + 1, n - 1)],
                  time[0])
    tc[bad[:, -1]] = np.inf
    return tc


def classify(status, tc):
    """Outcome key per run (tc None: trajectories unavailable)."""
    out = []
    for i, s in enumerate(status):
        if s == "ok":
            if tc is None:
                out.append("unknown")
            else:
                out.append("converged" if np.isfinite(tc[i])
                           else "not_converged")
        elif s == "singular_jacobian_estimate":
            out.append("singular")
        elif s == "diverged":
            out.append("diverged")
        else:
            out.append("other")
    return np.array(out, dtype=object)


def safe_ratio(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0, a / b, np.nan)


# ---------------------------------------------------------------- plotting

def ecdf_xy(v, n_total):
    """Step coordinates of the ECDF of finite v with denominator n_total."""
    v = np.sort(v)
    y = np.arange(1, v.size + 1) / n_total
    return v, y


def save(fig, outdir, name, written, opts):
    """Writes figure `name` (its .png name) in every format of opts and prints the paths."""
    for path in study.save_figure(fig, outdir, os.path.splitext(name)[0], opts, tight=False):
        written.append(path)
        print(path)


def link(name, opts):
    """The file of figure `name` (a .png name) that the markdown links: the PNG if written."""
    stem = os.path.splitext(name)[0]
    return f"{stem}.png" if "png" in opts.formats else f"{stem}.{opts.formats[0]}"


def no_data(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes,
            fontsize=12, color="0.3")


def fig_convergence(d, outdir, written):
    tc, thr, R, t = d["tc"], d["threshold"], d["R"], d["time"]
    T = float(t[-1])
    fin = np.isfinite(tc)
    n_inf = int((~fin).sum())
    n_fail = int((np.array(d["status"]) != "ok").sum())
    x_inf = T * 1.08 if T > 0 else 1.0

    fig, ax = plt.subplots(figsize=(8, 5.2), constrained_layout=True)
    xs, ys = ecdf_xy(tc[fin], R)
    frac = fin.sum() / R
    # ECDF: start at 0, steps at each finite time, flat to the +inf slot,
    # jump to 1 there.
    px = np.concatenate([[0.0], xs, [x_inf]])
    py = np.concatenate([[0.0], ys, [frac]])
    label = f"ECDF over all {R} run{'s' if R != 1 else ''}"
    ax.step(px, py, where="post", color="#4c72b0", lw=2, label=label)
    if n_inf:
        ax.plot([x_inf, x_inf], [frac, 1.0], color="#d62728", lw=3,
                label=(f"{n_inf} never converge, at +inf "
                       f"({n_fail} stopped early, {n_inf - n_fail} ok but "
                       f"not below {thr:g} px)"))
        ax.plot([x_inf], [1.0], "o", color="#d62728")
    ax.axvline(T, color="0.5", ls=":", lw=1, label=f"end of run, T = {T:g} s")
    ax.set_xlim(0, T * 1.12 if T > 0 else 1.2)
    ticks = [tk for tk in ax.get_xticks() if 0 <= tk <= T]
    ax.set_xticks(ticks + [x_inf])
    ax.set_xticklabels([f"{tk:g}" for tk in ticks] + [r"$+\infty$"])
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("convergence time (s)")
    ax.set_ylabel("fraction of runs")
    study.set_title(ax, f"Convergence time: first t after which "
                    rf"$|x - x_d| < {thr:g}$ px until T" "\n"
                    f"{d['name']}", d["opts"], fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.95)
    save(fig, outdir, FIG_CONV, written, d['opts'])


def fig_final(d, outdir, written):
    ok = d["ok"]
    n_ok = int(ok.sum())
    thr = d["threshold"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)

    def curve(ax, v, label, color):
        v = v[np.isfinite(v)]
        nonpos = int((v <= 0).sum())
        v = v[v > 0]
        if v.size == 0:
            return
        xs, ys = ecdf_xy(v, n_ok)
        extra = f", {nonpos} exactly 0 not shown" if nonpos else ""
        # A leading point at the smallest value, height 0, so that a single
        # run still draws a visible step.
        ax.step(np.concatenate([[xs[0]], xs]), np.concatenate([[0], ys]),
                where="post", lw=2, color=color,
                label=f"{label}: median {quantile(v, .5):.3g}{extra}")

    if n_ok:
        curve(a1, d["final_e"][ok], r"final $|x - x_d|$", "#4c72b0")
        if d["final_xt"] is not None:
            curve(a1, d["final_xt"][ok], r"final $|x - \hat x|$", "#dd8452")
        a1.axvline(thr, color="0.4", ls="--", lw=1,
                   label=f"threshold {thr:g} px")
        if d["final_tk"] is not None:
            curve(a2, d["final_tk"][ok],
                  r"$|\hat\theta_k(T) - \theta_k| / |\theta_k|$", "#55a868")
        if d["final_td"] is not None:
            curve(a2, d["final_td"][ok],
                  r"final_theta_d_rel_error ($\hat\theta_d$)", "#c44e52")
        if not a2.lines:
            no_data(a2, f"controller {d['controller']} records no final "
                        "parameter error")
    else:
        no_data(a1, 'no run with status "ok"')
        no_data(a2, 'no run with status "ok"')
    for ax in (a1, a2):
        ax.set_xscale("log")
        lo_, hi_ = ax.get_xlim()
        if ax.lines and np.log10(hi_ / lo_) < 2.5:
            # few decades: label 2x and 5x too
            ax.xaxis.set_minor_locator(ticker.LogLocator(subs=(2.0, 5.0)))
            ax.xaxis.set_minor_formatter(ticker.LogFormatterSciNotation(
                labelOnlyBase=False, minor_thresholds=(np.inf, np.inf)))
            ax.tick_params(axis="x", which="minor", labelsize=8)
        ax.set_ylim(0, 1.02)
        ax.set_ylabel(f"fraction of ok runs (n = {n_ok})")
        ax.grid(alpha=0.3, which="both")
        if ax.lines:
            ax.legend(loc="upper left", fontsize=9)
    a1.set_xlabel("final error (px)")
    study.set_title(a1, "Final image-plane errors at T", d["opts"], fontsize=11)
    a2.set_xlabel(r"relative error of the estimate at T (-)")
    study.set_title(a2, "Final parameter estimate errors", d["opts"], fontsize=11)
    study.set_title(fig, f"Final errors over runs with status ok ({n_ok} of {d['R']})"
                    f" - {d['name']}", d["opts"], fontsize=12)
    save(fig, outdir, FIG_FINAL, written, d['opts'])


def fig_lyapunov(d, outdir, written):
    t, V = d["time"], d["V"]
    R = d["R"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = V / V[:, :1]
    ratio[~np.isfinite(ratio)] = np.nan
    pos = ratio[ratio > 0]
    floor = float(pos.min()) if pos.size else 1e-300
    ratio = np.where(ratio > 0, ratio, np.where(np.isnan(ratio), np.nan, floor))
    window = study.time_window(t, d["opts"])   # V(0) stays the first sample's
    t, ratio = t[window], ratio[:, window]
    running = np.isfinite(ratio).sum(axis=0)

    # per sample, over the runs still running (NaN dropped): atc's quantile
    lo, med, hi = (study.quantile_along(ratio, q, axis=0) for q in (0.05, 0.5, 0.95))

    fig, (ax, axn) = plt.subplots(
        2, 1, figsize=(9, 6.5), sharex=True, constrained_layout=True,
        gridspec_kw={"height_ratios": [4, 1]})
    if R > 1:
        ax.fill_between(t, lo, hi, color="#4c72b0", alpha=0.25, lw=0,
                        label="5-95 % band over runs still running")
        ax.plot(t, med, color="#4c72b0", lw=2,
                label="median over runs still running")
    else:
        ax.plot(t, med, color="#4c72b0", lw=2, label="the single run")
    failed = np.flatnonzero(np.array(d["status"]) != "ok")
    shown = failed[:MAX_FAILED_LINES]      # the first ones by run index
    seen = set()
    for k in shown:
        key = d["outcome"][k]
        label = None
        if key not in seen:
            seen.add(key)
            n_sh = int((d["outcome"][shown] == key).sum())
            n_all = int((d["outcome"][failed] == key).sum())
            label = (f"failed: {OUTCOMES[key][0]} ({n_sh} of {n_all} shown)"
                     if n_sh < n_all else
                     f"failed: {OUTCOMES[key][0]} ({n_all})")
        ax.plot(t, ratio[k], color=OUTCOMES[key][1], lw=0.7, alpha=0.75,
                label=label)
    ax.set_yscale("log")
    ax.set_ylabel(r"$V(t) / V(0)$ (-)")
    study.set_title(ax, f"Lyapunov function, normalised, {R} run"
                    f"{'s' if R != 1 else ''} - {d['name']}", d["opts"], fontsize=11)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper right", fontsize=9)

    axn.plot(t, running, color="0.2", lw=1.5)
    axn.set_ylim(0, R * 1.08 + 0.5)
    axn.set_ylabel("runs running")
    axn.set_xlabel("time (s)")
    axn.grid(alpha=0.3)
    study.set_time_axis(axn, t, d["opts"])
    save(fig, outdir, FIG_LYAP, written, d['opts'])


def fig_scatter(d, outdir, written):
    F = d["factors"]                     # (R, m)
    labels = d["factor_labels"]
    outcome = d["outcome"]
    R, m = F.shape
    present = [k for k in OUTCOMES if (outcome == k).any()]
    counts = {k: int((outcome == k).sum()) for k in present}
    # Majority class drawn first, small and translucent; the rest on top.
    order = sorted(present, key=lambda k: -counts[k])
    big = order[0] if order else None

    lims = []
    for j in range(m):
        v = F[:, j][np.isfinite(F[:, j])]
        if v.size == 0:
            lims.append((0.0, 1.0))
            continue
        a, b = float(v.min()), float(v.max())
        pad = 0.05 * (b - a) if b > a else max(0.05 * abs(a), 0.05)
        lims.append((a - pad, b + pad))

    side = min(18.0, max(6.0, 2.0 * m))
    fig, axes = plt.subplots(m, m, figsize=(side, side), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.05, top=0.95,
                        wspace=0.08, hspace=0.08)
    for i in range(m):
        for j in range(m):
            ax = axes[i, j]
            if j > i:
                ax.set_visible(False)
                continue
            if i == j:
                data = [F[outcome == k, j] for k in order]
                data = [v[np.isfinite(v)] for v in data]
                bins = np.linspace(*lims[j], 21)
                ax.hist(data, bins=bins, stacked=True,
                        color=[OUTCOMES[k][1] for k in order],
                        edgecolor="white", linewidth=0.3)
                ax.set_yticks([])
            else:
                for k in order:
                    sel = outcome == k
                    if k == big and counts[k] > 50:
                        ax.scatter(F[sel, j], F[sel, i], s=4, alpha=0.45,
                                   color=OUTCOMES[k][1], lw=0)
                    else:
                        ax.scatter(F[sel, j], F[sel, i], s=18, alpha=0.95,
                                   color=OUTCOMES[k][1], lw=0.3,
                                   marker=OUTCOMES[k][2], edgecolor="white")
                ax.set_ylim(*lims[i])
            ax.set_xlim(*lims[j])
            ax.tick_params(labelsize=8)
            ax.xaxis.set_major_locator(ticker.MaxNLocator(4, prune="both"))
            ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
            if i != j:
                ax.yaxis.set_major_locator(
                    ticker.MaxNLocator(4, prune="both"))
                ax.yaxis.set_major_formatter(
                    ticker.FormatStrFormatter("%g"))
            if i == m - 1:
                ax.set_xlabel(labels[j], fontsize=11)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(labels[i], fontsize=11)
            elif i != j:
                ax.set_yticklabels([])
    handles = [Line2D([], [], ls="none", ms=11,
                      marker=("o" if k == big and counts[k] > 50
                              else OUTCOMES[k][2]),
                      color=OUTCOMES[k][1],
                      label=f"{OUTCOMES[k][0]}: {counts[k]}")
               for k in present]
    big_font = 14 if m >= 7 else 10
    fig.legend(handles=handles, loc="upper right",
               bbox_to_anchor=(0.97, 0.90), fontsize=big_font,
               title=f"outcome ({R} run{'s' if R != 1 else ''})",
               title_fontsize=big_font)
    extra = ""
    if d["tc"] is not None:
        extra = (f"; converged = ok and $|x - x_d| < {d['threshold']:g}$ px "
                 "for good before T")
    fig.text(0.60, 0.70,
             "lower triangle: factor of row vs factor of column\n"
             "diagonal: stacked histograms (run counts) per outcome\n"
             r"factor = initial estimate / true value, $\hat\theta(0)/\theta$"
             f"\n{d['factor_source']}"
             f"\n{extra.lstrip('; ')}",
             fontsize=12 if m >= 7 else 8, va="top", ha="left", color="0.2")
    study.set_title(fig, "Initial-estimate factors by outcome - " + d["name"], d["opts"],
                    fontsize=16 if m >= 7 else 12)
    save(fig, outdir, FIG_SCATTER, written, d['opts'])


def fig_kinematic(d, outdir, written):
    t, TK, tk_true = d["time"], d["theta_k_hat"], d["theta_k"]
    window = study.time_window(t, d["opts"])
    t, TK = t[window], TK[:, window, :]
    R = d["R"]
    if R > MAX_KIN_RUNS:
        idx = np.unique(np.linspace(0, R - 1, MAX_KIN_RUNS).round()
                        .astype(int))
    else:
        idx = np.arange(R)
    outcome = d["outcome"][idx]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex=True,
                             constrained_layout=True)
    alpha = 0.9 if idx.size <= 3 else max(0.12, min(0.5, 20.0 / idx.size))
    lw = 1.5 if idx.size <= 3 else 0.6
    for c, ax in enumerate(axes.flat):
        Y = TK[idx, :, c]
        for k in OUTCOMES:
            sel = np.flatnonzero(outcome == k)
            if sel.size == 0:
                continue
            segs = []
            for s in sel:
                good = np.isfinite(Y[s])
                segs.append(np.column_stack([t[good], Y[s][good]]))
            ax.add_collection(LineCollection(
                segs, colors=OUTCOMES[k][1], linewidths=lw,
                alpha=alpha if k in ("converged", "unknown") else 0.8))
        ax.axhline(tk_true[c], color="k", ls="--", lw=2.5)
        v = Y[np.isfinite(Y)]
        if v.size:
            a, b = min(v.min(), tk_true[c]), max(v.max(), tk_true[c])
            pad = 0.05 * (b - a) if b > a else 0.05 * max(abs(a), 1.0)
            ax.set_ylim(a - pad, b + pad)
        study.set_time_axis(ax, t, d["opts"])
        ax.set_title(THETA_K_LABELS[c], fontsize=11)  # tells the panels apart: kept with --no-title
        ax.set_ylabel("estimate (px/rad)")
        ax.grid(alpha=0.3)
        if c >= 2:
            ax.set_xlabel("time (s)")
    present = [k for k in OUTCOMES if (outcome == k).any()]
    handles = [Line2D([], [], color=OUTCOMES[k][1], lw=1.5,
                      label=f"{OUTCOMES[k][0]} ({int((outcome == k).sum())})")
               for k in present]
    handles.append(Line2D([], [], color="k", ls="--", lw=2.5,
                          label="true value"))
    axes.flat[0].legend(handles=handles, loc="upper right", fontsize=9)
    how = ("all runs" if idx.size == R else
           f"{idx.size} of {R} runs, evenly spaced run indices")
    study.set_title(fig, r"Kinematic parameter estimates $\hat\theta_k(t)$ "
                    f"({how}) - {d['name']}", d["opts"], fontsize=12)
    save(fig, outdir, FIG_KIN, written, d['opts'])


# ---------------------------------------------------------------- markdown

def fmt(v):
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "n/a"
    if isinstance(v, float) and np.isinf(v):
        return "+inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def md_escape(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def write_markdown(d, outdir, stem, figures, written):
    R = d["R"]
    attrs = d["attrs"]
    status = np.array(d["status"], dtype=object)
    L = [f"# atc report: `{os.path.basename(d['path'])}`", ""]
    L += [f"File: `{os.path.abspath(d['path'])}`", ""]
    L += ["| attribute | value |", "|---|---|"]
    for key in ("atc_version", "git_commit", "created_utc", "command_line",
                "schema", "controller", "kind", "save", "sweep_runs",
                "sweep_seed", "config_hash"):
        val = attrs.get(key, None)
        if key == "controller" and val is None:
            val = d["controller"]      # atc.run/1: always yih_wu_2020
        if val is None:
            L.append(f"| {key} | (absent) |")
        elif str(val) == "":
            L.append(f"| {key} | (empty) |")
        else:
            L.append(f"| {key} | `{md_escape(val)}` |")
    L += ["", f"Runs: **{R}**, {d['time'].size} stored samples, "
          f"t = {d['time'][0]:g} .. {d['time'][-1]:g} s. "
          f"Convergence threshold: {d['threshold']:g} px.", ""]

    L += ["## Outcomes", "", "| status | runs | fraction |", "|---|---:|---:|"]
    names, counts = np.unique(status, return_counts=True)
    for n, c in sorted(zip(names, counts), key=lambda p: (-p[1], p[0])):
        L.append(f"| `{md_escape(n)}` | {c} | {c / R:.1%} |")
    n_ok = int((status == "ok").sum())
    L += ["", f"Success fraction (status ok): **{n_ok}/{R} = {n_ok / R:.1%}**."]
    if d["tc"] is not None:
        n_conv = int((d["outcome"] == "converged").sum())
        L.append(f"Converged (ok and |x - x_d| < {d['threshold']:g} px at "
                 f"every sample from some time on): **{n_conv}/{R} = "
                 f"{n_conv / R:.1%}**.")
    else:
        L.append(f"Convergence time: not available ({d['why']}).")
    L.append("")

    L += ["## Quantiles", "",
          "Linear interpolation between order statistics (numpy's "
          "`np.quantile(..., method=\"linear\")`), the definition of the "
          "summaries of `atc sweep` and `atc analyze`.", "",
          "| quantity | over | n | median | p95 | max |",
          "|---|---|---:|---:|---:|---:|"]

    def row(name, over, v):
        v = np.asarray(v, dtype=float)
        v = v[~np.isnan(v)]
        L.append(f"| {name} | {over} | {v.size} | "
                 f"{fmt(quantile(v, .5))} | {fmt(quantile(v, .95))}"
                 f" | {fmt(quantile(v, 1.0))} |")

    ok = d["ok"]
    if d["tc"] is not None:
        tc = d["tc"]
        row("convergence time (s)", "all runs, +inf = never", tc)
        row("convergence time (s)", "converged runs", tc[np.isfinite(tc)])
    src = "" if d["from_traj"] else " (from /runs)"
    row("final abs(x - x_d) (px)" + src, "ok runs", d["final_e"][ok])
    if d["final_xt"] is not None:
        row("final abs(x - x_hat) (px)" + d["src_xt"], "ok runs",
            d["final_xt"][ok])
    if d["final_tk"] is not None:
        row("final theta_k rel. error (-)" + d["src_tk"], "ok runs",
            d["final_tk"][ok])
    where = "/runs" if d["schema_version"] == 1 else "/figures"
    for j, name in enumerate(d["figure_names"]):
        row(f"`{md_escape(name)}` (from {where})", "ok runs",
            d["figures"][ok, j])
    L.append("")

    bad = np.flatnonzero(status != "ok")
    if bad.size:
        L += ["## Runs that did not finish ok", "",
              "| run | status | t_end (s) | message |", "|---:|---|---:|---|"]
        for k in bad[:30]:
            L.append(f"| {d['run_ids'][k]} | `{md_escape(status[k])}` | "
                     f"{fmt(float(d['t_end'][k]))} | "
                     f"{md_escape(d['messages'][k])} |")
        if bad.size > 30:
            L.append(f"| ... | {bad.size - 30} more | | |")
        L.append("")

    L += ["## Figures", "", "| figure | shows |", "|---|---|"]
    for name, what in figures:
        name = link(name, d["opts"])
        L.append(f"| [{name}]({name}) | {what} |")
    for note in d["notes"]:
        L += ["", md_escape(note) + "."]
    if not d["from_traj"]:
        L += ["", f"Only the scatter plot is drawn: {d['why']}. The final "
              "errors above are the values recorded in the file's /runs and "
              "figures."]
    L.append("")

    path = os.path.join(outdir, f"{stem}_report.md")
    with open(path, "w") as fh:
        fh.write("\n".join(L))
    written.append(path)
    print(path)


FIGURE_TEXT = {
    FIG_CONV: "ECDF of the convergence time over all runs; never = +inf",
    FIG_FINAL: "ECDFs of final abs(x - x_d), abs(x - x_hat) and the "
               "parameter estimates' relative errors over ok runs",
    FIG_LYAP: "V(t)/V(0): median, 5-95 % band over running runs, failed "
              "runs",
    FIG_SCATTER: "initial-estimate factors theta_hat(0)/theta, by outcome",
    FIG_KIN: "theta_k_hat(t) of up to 200 runs and the true values",
}


# ---------------------------------------------------------------- main

def _config_vectors(text):
    """[initial] KEY = numbers of the stored base configuration -> dict."""
    out = {}
    try:
        ini = study.parse_ini(text, "/config")
    except study.IniError:
        return out
    for key, val in ini.section("initial").items():
        try:
            out[key] = np.array(study.vector(val, "initial." + key))
        except study.IniError:
            pass
    return out


def factor_label(param, i):
    """Axis label of the initial-estimate factor of component i of param."""
    if param.startswith("theta_") and len(param) > 6:
        sub = param[6:]
        return rf"$\theta_{{{sub}{i + 1}}}$ factor"
    return f"{param}[{i}] factor"


def initial_factors(f):
    """(factors (R, m), labels, source note) for the scatter plot: for every
    estimate block B = P_hat with a true /parameters/P of the same size,
    B(0) / P, B(0) from the draws named initial.B[i], else the /runs column
    B0 (atc.run/1), else the base configuration's [initial] B; then every
    other draw as drawn.  Raises AtcFileError on draws that do not fit."""
    R = f.n_runs
    draws = {}
    if f.draws is not None:
        for j, name in enumerate(f.draw_names):
            draws[name] = f.draws[:, j]
    used = set()
    base = _config_vectors(f.config)
    cols, labels, sources = [], [], set()
    for blk in f.blocks:
        if not blk.name.endswith("_hat"):
            continue
        param = blk.name[:-len("_hat")]
        true = f.parameters.get(param)
        if true is None or true.size != blk.size:
            continue
        init = np.full((R, blk.size), np.nan)
        if blk.name in base and base[blk.name].size == blk.size:
            init[:] = base[blk.name]
            src = "configuration"
        else:
            src = None
        column = blk.name + "0"
        if column in f.runs.dtype.names:
            init = np.asarray(f.runs[column], dtype=float).reshape(R, -1)
            if init.shape[1] != blk.size:
                raise AtcFileError(f"{f.path}: /runs {column} has width "
                                   f"{init.shape[1]}, /parameters/{param} "
                                   f"{true.size}")
            src = f"/runs {column}"
        for i in range(blk.size):
            key = f"initial.{blk.name}[{i}]"
            if key in draws:
                init[:, i] = draws[key]
                used.add(key)
                src = "/sweep/draws"
        if src is None:
            continue
        sources.add(src)
        cols.append(safe_ratio(init, true))
        labels += [factor_label(param, i) for i in range(blk.size)]
    for name, v in draws.items():
        if name not in used:
            cols.append(v.reshape(R, 1))
            labels.append(f"{name} (drawn)")
            sources.add("/sweep/draws")
    F = np.column_stack(cols) if cols else np.zeros((R, 0))
    note = "initial estimates from " + ", ".join(sorted(sources)) if sources else ""
    return F, labels, note


def load(path, threshold):
    f = open_file(path, NEEDED + OPTIONAL)
    R = f.n_runs
    if R == 0:
        raise AtcFileError(f"{path}: /runs is empty")
    factors, factor_labels, factor_source = initial_factors(f)

    def runs_field(name, default=np.nan):
        if name in f.runs.dtype.names:
            return f.field(name)
        return np.full(R, default, dtype=object if default == "" else float)

    def figure(name):
        return f.figure(name) if name in f.figure_names else None

    d = {
        "path": path, "name": os.path.basename(path), "attrs": f.attrs,
        "controller": f.controller, "schema_version": f.schema_version,
        "R": R, "time": f.time, "theta_d": f.theta_d, "theta_k": f.theta_k,
        "status": f.status, "ok": np.array(f.status) == "ok",
        "threshold": threshold,
        "run_ids": runs_field("run"), "t_end": runs_field("t_end"),
        "messages": runs_field("message", ""),
        "figure_names": f.figure_names, "figures": f.figures,
        "final_td": figure("final_theta_d_rel_error"),
        "factors": factors, "factor_labels": factor_labels,
        "factor_source": factor_source,
        "notes": [],
    }
    missing = f.missing(*NEEDED)
    d["missing"] = missing
    d["has_traj"] = f.has_trajectories
    d["save"] = f.attrs.get("save", "?")
    if not f.has_trajectories:
        d["why"] = (f"no trajectories (save = {d['save']}): the figures "
                    "need a file written with save = full")
    elif missing:
        d["why"] = (f"controller {f.controller} has no "
                    + ", ".join(missing) + ": the figures need them")
    has = {n: n in f.data for n in OPTIONAL}
    if has["theta_k_hat"] and f.data["theta_k_hat"].shape[-1] != f.theta_k.size:
        d["notes"].append(f"/trajectories/theta_k_hat has "
                          f"{f.data['theta_k_hat'].shape[-1]} components, "
                          f"/parameters/theta_k {f.theta_k.size}: ignored")
        has["theta_k_hat"] = False
    if has["x_hat"] and f.data["x_hat"].shape[-1] != 2:
        has["x_hat"] = False
    if f.has_trajectories and not missing:
        for name, what in (("x_hat", "final abs(x - x_hat)"),
                           ("theta_k_hat", f"{FIG_KIN} and the final theta_k "
                                           "error")):
            if not has[name]:
                d["notes"].append(f"controller {f.controller} has no {name}: "
                                  f"no {what}")
    if not missing:
        x, xd = f.data["x"], f.data["x_d"]
        err = np.hypot(x[..., 0] - xd[..., 0], x[..., 1] - xd[..., 1])
        d["tc"] = convergence_times(f.time, err, threshold)
        d["final_e"] = err[:, -1]
        d["final_xt"] = d["final_tk"] = d["theta_k_hat"] = None
        if has["x_hat"]:
            xh = f.data["x_hat"]
            d["final_xt"] = np.hypot(x[:, -1, 0] - xh[:, -1, 0],
                                     x[:, -1, 1] - xh[:, -1, 1])
        if has["theta_k_hat"]:
            tkT = f.data["theta_k_hat"][:, -1, :]
            d["final_tk"] = (np.linalg.norm(tkT - f.theta_k, axis=1) /
                             np.linalg.norm(f.theta_k))
            d["theta_k_hat"] = f.data["theta_k_hat"]
        d["V"] = f.data["V"]
        d["from_traj"] = True
        d["src_xt"] = d["src_tk"] = ""
    else:
        d["tc"] = None
        d["final_e"] = np.asarray(runs_field("final_position_error"), float)
        # The law's figures (final_x_tilde, final_theta_k_rel_error, ...)
        # are listed in the markdown as they are.
        d["final_xt"] = d["final_tk"] = d["theta_k_hat"] = None
        d["from_traj"] = False
        d["src_xt"] = d["src_tk"] = ""
    d["outcome"] = classify(f.status, d["tc"])
    return d


def main(argv=None):
    ap = study.ArgumentParser(
        prog=PROG,
        description="Figures and a markdown summary of an atc HDF5 file.")
    ap.add_argument("file", metavar="FILE.h5", help="atc run or sweep file")
    ap.add_argument("--outdir", metavar="DIR",
                    help="output directory (default: <dir of FILE>/"
                         "<stem>_report/)")
    ap.add_argument("--threshold", type=float, default=1.0, metavar="PX",
                    help="convergence threshold on |x - x_d| in px "
                         "(default 1)")
    study.add_figure_arguments(ap)
    args = ap.parse_args(argv)

    def fail(msg):
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2

    def note(msg):
        print(f"{PROG}: note: {msg}", file=sys.stderr, flush=True)

    if not (np.isfinite(args.threshold) and args.threshold > 0):
        return fail(f"--threshold must be a positive number, "
                    f"got {args.threshold:g}")
    t0 = _time.perf_counter()
    try:
        opts = study.figure_options(args)
        d = load(args.file, args.threshold)
    except (AtcFileError, study.StudyError) as exc:
        return fail(str(exc))
    except MemoryError:
        return fail(f"{args.file}: not enough memory to load the trajectories")

    d["opts"] = opts
    stem = os.path.splitext(os.path.basename(args.file))[0]
    outdir = args.outdir or os.path.join(
        os.path.dirname(args.file) or ".", f"{stem}_report")
    written = []
    figs = []
    scatter = d["factors"].shape[1] > 0
    if not scatter:
        note(f"skipping {FIG_SCATTER}: no initial estimates or draws in "
             f"{args.file}")
    for n in d["notes"]:
        note(n)
    try:
        os.makedirs(outdir, exist_ok=True)
        if d["from_traj"]:
            fig_convergence(d, outdir, written)
            fig_final(d, outdir, written)
            fig_lyapunov(d, outdir, written)
            figs += [FIG_CONV, FIG_FINAL, FIG_LYAP]
        if scatter:
            fig_scatter(d, outdir, written)
            figs.append(FIG_SCATTER)
        if d["from_traj"] and d["theta_k_hat"] is not None:
            fig_kinematic(d, outdir, written)
            figs.append(FIG_KIN)
        write_markdown(d, outdir, stem, [(n, FIGURE_TEXT[n]) for n in figs],
                       written)
    except OSError as exc:
        return fail(f"cannot write to {outdir}: {exc}")
    if os.environ.get("ATC_REPORT_TIMING"):
        print(f"{PROG}: {_time.perf_counter() - t0:.2f} s", file=sys.stderr)
    if not d["from_traj"]:
        drawn = f" and {FIG_SCATTER}" if scatter else ""
        return fail(f"{args.file}: {d['why']}; wrote only the markdown "
                    f"summary{drawn}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
