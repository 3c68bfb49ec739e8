#!/usr/bin/python3
"""Work-precision diagram: the atc binary (CVODE BDF) vs scipy.integrate.solve_ivp.

Both integrate the same closed loop, the paper's trajectory-tracking run (atc's
default configuration, t_final = 10 s); SciPy uses the independent numpy right-hand
side of reference_closed_loop.py (finite-difference Jacobians, as SciPy does by
default).

    PYTHONPATH=build/python /usr/bin/python3 analysis/work_precision.py --atc build/bin/atc --out DIR
        [--quick] [--extra-atc LABEL=PATH ...] [--replot DIR/work_precision.json]
        [--format pdf|svg|png] [--dpi N] [--no-title]

1. Reference z_ref = z(10 s) from atc at rtol 1e-14, atol 1e-16 (--ref-rtol), cross-
   checked against SciPy Radau at rtol 1e-12 and against atc at rtol 1e-12, atol 1e-14
   (differences printed). Measured here: atc 1e-14 and Radau 1e-12 agree to ~2e-12,
   while atc at 1e-12 is only ~1e-10 from both: too coarse a reference for errors
   near 1e-9, hence 1e-14 (--ref-rtol 1e-12 gives the atc-1e-12 reference).
2. atc at rtol 1e-4 ... 1e-12, one per decade (1e-12 so that the curve reaches 1e-9).
3. SciPy LSODA, BDF, Radau, DOP853 at rtol 1e-3 ... 1e-10.
4. DIR/work_precision.{pdf,png} (every --format; default PDF and a 300 dpi PNG; --no-title
   leaves the title out), DIR/work_precision.json, a table, and the speedup of atc over the
   fastest SciPy method at equal accuracy, 1e-4 ... 1e-9.

Tolerances: every run, atc and SciPy alike, uses atol_i = rtol * 1e-2 * scale_i with
the per-state scales of reference_closed_loop.STATE_SCALE (q 1, q' 10, x^ 1e3,
theta_d^ 1, theta_k^ 1e3), i.e. atc gets
--solver.atol="rtol*1e-2 rtol*1e-1 rtol*10 rtol*1e-2 rtol*10" (one value per block).
--atc-atol scalar:F gives atc a single atol = F * rtol instead.

Error of a run: max over the 15 states of |z_i(10) - z_ref,i| / max(|z_ref,i|, 1).

Time of a run: atc's own /runs['wall_time_s'] (in-process: setup, integration and
sample recording, no process start, no HDF5 writing), and the whole process wall time
(also reported); SciPy: wall time of the solve_ivp call. Each point is the minimum
over --repeats runs (fewer repeats for slow SciPy runs). atc writes one sample per
second (--output.rate_hz=1): more output times change CVODE's steps slightly
(CV_NORMAL with root functions), so the error at t = 10 s is also measured at
rate 1000 Hz and reported beside it.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

import _package

PROG = "work_precision.py"
_, study = _package.load(PROG)

import reference_closed_loop as ref  # noqa: E402  (beside this script)

T_FINAL = 10.0
BLOCK_ORDER = ["q", "qdot", "x_hat", "theta_d_hat", "theta_k_hat"]
BLOCK_SCALE = [1.0, 10.0, 1e3, 1.0, 1e3]      # = ref.STATE_SCALE per block
LABELS = ["q1", "q2", "q1'", "q2'", "xh1", "xh2", "td1", "td2", "td3", "td4", "td5",
          "tk1", "tk2", "tk3", "tk4"]
SCIPY_METHODS = ["LSODA", "BDF", "Radau", "DOP853"]
COLORS = {"LSODA": "tab:orange", "BDF": "tab:green", "Radau": "tab:red",
          "DOP853": "tab:purple"}
TARGETS = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9]
GOAL_SPEEDUP = 30.0


# ---------------------------------------------------------------------------
# Error measure
# ---------------------------------------------------------------------------
def rel_error(z, z_ref):
    """max_i |z_i - z_ref,i| / max(|z_ref,i|, 1)."""
    z = np.asarray(z, float)
    if not np.all(np.isfinite(z)):
        return float("inf")
    return float(np.max(np.abs(z - z_ref) / np.maximum(np.abs(z_ref), 1.0)))


# ---------------------------------------------------------------------------
# atc
# ---------------------------------------------------------------------------
def atc_atol_arg(rtol, mode):
    if mode == "scaled":
        return " ".join("%.6g" % (rtol * 1e-2 * s) for s in BLOCK_SCALE)
    if mode.startswith("scalar:"):
        return "%.6g" % (float(mode.split(":", 1)[1]) * rtol)
    raise ValueError("--atc-atol must be 'scaled' or 'scalar:F'")


def read_atc(path):
    """Final state, summary row and root attributes of run 0 of an atc file."""
    import h5py
    with h5py.File(path, "r") as h:
        tr = h["trajectories"]
        z = np.concatenate([np.asarray(tr[k][0, -1], float).ravel() for k in BLOCK_ORDER])
        run = h["runs"][0]
        names = run.dtype.names
        info = {}
        for k in names:
            v = run[k]
            if isinstance(v, bytes):
                v = v.decode("utf-8", "replace").rstrip("\0")
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, np.generic):
                v = v.item()
            info[k] = v
        attrs = {}
        for k, v in h.attrs.items():
            if isinstance(v, bytes):
                v = v.decode("utf-8", "replace")
            elif isinstance(v, np.generic):
                v = v.item()
            attrs[k] = v
        t_last = float(h["time"][-1])
    return z, info, attrs, t_last


def run_atc(atc, tmpdir, rtol, atol, rate_hz=1, tag="run"):
    """One atc run. Returns (z(10), in-process wall s, process wall s, info, attrs)."""
    out = os.path.join(tmpdir, "%s_%.0e_%d.h5" % (tag, rtol, rate_hz))
    cmd = [atc, "run", "-q", "--force", "--output", out,
           "--output.rate_hz=%g" % rate_hz, "--solver.rtol=%r" % rtol,
           "--solver.atol=%s" % atol, "--solver.t_final=%g" % T_FINAL]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall_proc = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError("atc failed (%d): %s\n%s" % (p.returncode, " ".join(cmd),
                                                        p.stderr.strip()))
    z, info, attrs, t_last = read_atc(out)
    os.unlink(out)
    if info.get("status") != "ok" or abs(t_last - T_FINAL) > 1e-12:
        raise RuntimeError("atc run at rtol %g: status %r, last sample t = %g"
                           % (rtol, info.get("status"), t_last))
    return z, float(info["wall_time_s"]), wall_proc, info, attrs


def atc_linkage(atc):
    """How the binary gets SUNDIALS: the libsundials_cvode .so it loads, or 'static'."""
    try:
        p = subprocess.run(["ldd", atc], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           text=True, timeout=30)
        libs = [l.split("=>")[-1].split("(")[0].strip() for l in p.stdout.splitlines()
                if "libsundials" in l]
        return ", ".join(libs) if libs else "static (no libsundials shared library)"
    except Exception as e:  # pragma: no cover
        return "unknown (%s)" % e


# ---------------------------------------------------------------------------
# SciPy
# ---------------------------------------------------------------------------
def run_scipy(method, rtol, atol=None):
    """solve_ivp over [0, 10] (no t_eval, no dense output): (z(10), wall s, nfev, msg)."""
    from scipy.integrate import solve_ivp
    P = ref.Params()
    z0 = ref.initial_state(P)
    ncall = [0]

    def f(t, z):
        ncall[0] += 1
        return ref.rhs(t, z, P)
    if atol is None:
        atol = ref.default_atol(rtol)
    t0 = time.perf_counter()
    sol = solve_ivp(f, (0.0, T_FINAL), z0, method=method, rtol=rtol, atol=atol)
    wall = time.perf_counter() - t0
    if sol.status != 0 or abs(sol.t[-1] - T_FINAL) > 1e-12:
        return np.full(ref.NSTATE, np.nan), wall, ncall[0], "failed: %s" % sol.message
    return sol.y[:, -1].copy(), wall, ncall[0], "ok"


# ---------------------------------------------------------------------------
# Interpolation at equal accuracy
# ---------------------------------------------------------------------------
def pareto(points):
    """(error, time) pairs -> the non-dominated ones, sorted by error ascending
    (then time is descending)."""
    pts = sorted((e, t) for e, t in points if np.isfinite(e) and e > 0 and np.isfinite(t))
    front = []
    for e, t in pts:
        if not front or t < front[-1][1]:
            front.append((e, t))
    return front


def time_at(points, target):
    """Wall time a method needs for error `target`, interpolated log-log on its
    Pareto front. Returns (time, flag): flag '' interpolated, 'loose' = every run is
    more accurate than target (time of the cheapest run: an upper bound),
    None = target not reached (time nan)."""
    front = pareto(points)
    if not front:
        return float("nan"), None
    le = np.log10([e for e, _ in front])
    lt = np.log10([t for _, t in front])
    x = np.log10(target)
    if x < le[0] - 1e-12:
        return float("nan"), None
    if x > le[-1]:
        return float(10 ** lt[-1]), "loose"
    return float(10 ** np.interp(x, le, lt)), ""


def _curve(points, label, key="wall_s"):
    """(error, time) of the successful runs of one method."""
    return [(p["error"], p[key]) for p in points
            if p["method"] == label and p.get("status") == "ok" and p.get(key)]

def speedup_table(points, atcs, methods):
    """Print and return the speedups of atcs[0] over the fastest SciPy method."""
    def curve(label, key="wall_s"):
        return _curve(points, label, key)

    print("\n== speedup of %s over the fastest SciPy method at equal accuracy "
          "(log-log interpolation on each method's Pareto front)" % atcs[0][0])
    print("   * = the curve does not reach that loose an error: its cheapest run "
          "(more accurate) is used, an upper bound on its time")
    head = "%-8s %12s %12s  %-7s %12s %9s %9s" % (
        "error", "atc", "atc(proc)", "fastest", "SciPy time", "speedup", "(proc)")
    print(head)
    speedups = []
    for e in TARGETS:
        ta, fa = time_at(curve(atcs[0][0]), e)
        tap, fap = time_at(curve(atcs[0][0], "process_wall_s"), e)
        best = (float("nan"), None, None)
        for m in methods:
            tm, fm = time_at(curve(m), e)
            if fm is not None and (not np.isfinite(best[0]) or tm < best[0]):
                best = (tm, m, fm)
        s = best[0] / ta if fa is not None and best[1] else float("nan")
        sp = best[0] / tap if fap is not None and best[1] else float("nan")
        extra = {}
        for lab, _ in atcs[1:]:
            tx, fx = time_at(curve(lab), e)
            extra[lab] = dict(time_s=tx, flag=fx,
                              speedup=best[0] / tx if fx is not None and best[1] else None)
        speedups.append(dict(error=e, atc_s=ta, atc_flag=fa, atc_process_s=tap,
                             fastest_scipy=best[1], scipy_s=best[0], scipy_flag=best[2],
                             speedup=s, speedup_process=sp, other_atc=extra))
        print("%-8.0e %11s%1s %11s%1s  %-7s %11s%1s %8.1fx %8.1fx" % (
            e, fmt_t(ta), "*" if fa == "loose" else "", fmt_t(tap),
            "*" if fap == "loose" else "", best[1] or "-", fmt_t(best[0]),
            "*" if best[2] == "loose" else "", s, sp))
    for lab, _ in atcs[1:]:
        print("   %s: %s" % (lab, "  ".join(
            "%.0e %s" % (r["error"], "-" if r["other_atc"][lab]["speedup"] is None
                         else "%.1fx" % r["other_atc"][lab]["speedup"]) for r in speedups)))
    ok = [np.isfinite(r["speedup"]) and r["speedup"] >= GOAL_SPEEDUP for r in speedups]
    worst = min((r["speedup"] for r in speedups if np.isfinite(r["speedup"])), default=np.nan)
    verdict = "MET" if all(ok) else "NOT MET"
    print("target (atc >= %gx faster than SciPy's fastest at every error 1e-4..1e-9, "
          "in-process time): %s (smallest speedup %.1fx)" % (GOAL_SPEEDUP, verdict, worst))
    return speedups, verdict, worst


def plot(points, atcs, methods, outdir, opts):
    def curve(label, key="wall_s"):
        return _curve(points, label, key)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8.5, 7.4))
    styles = ["-", "-.", ":"]
    for i, (lab, _) in enumerate(atcs):
        c = sorted(curve(lab), key=lambda p: -p[0])
        col = "tab:blue" if i == 0 else ["tab:cyan", "tab:gray", "tab:brown"][(i - 1) % 3]
        ax.plot([e for e, _ in c], [t for _, t in c], styles[min(i, 2)], marker="o",
                color=col, lw=2, label="%s (CVODE BDF), in-process time" % lab)
        if i == 0:
            cp = sorted(curve(lab, "process_wall_s"), key=lambda p: -p[0])
            ax.plot([e for e, _ in cp], [t for _, t in cp], "--", marker=".", color=col,
                    lw=1, alpha=0.7, label="%s, whole process (start + HDF5)" % lab)
            for p in points:
                if p["method"] == lab:
                    ax.annotate("%.0e" % p["rtol"], (p["error"], p["wall_s"]),
                                textcoords="offset points", xytext=(4, -11), fontsize=7,
                                color=col)
    for m in methods:
        c = sorted(curve(m), key=lambda p: -p[0])
        if not c:
            continue
        ax.plot([e for e, _ in c], [t for _, t in c], "-", marker="s", ms=4,
                color=COLORS.get(m, None), label="SciPy %s" % m)
    ax.axvspan(1e-9, 1e-4, color="0.93", zorder=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("error at t = 10 s:  max$_i$ |z$_i$ - z$_{ref,i}$| / max(|z$_{ref,i}$|, 1)"
                  "   (more accurate $\\rightarrow$)")
    ax.set_ylabel("wall time per run [s]")
    study.set_title(ax, "Work-precision, paper's tracking run (15 states, 10 s)\n"
                    "atol = rtol$\\cdot$1e-2$\\cdot$scale; numbers: atc rtol; "
                    "grey band: 1e-4 ... 1e-9", opts)
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2,
              frameon=False)
    return study.save_figure(fig, outdir, "work_precision", opts)


# ---------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------
def fmt_t(t):
    if not np.isfinite(t):
        return "-"
    return "%.3g ms" % (t * 1e3) if t < 1 else "%.3g s" % t


def main(argv=None):
    ap = study.ArgumentParser(prog=PROG, description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--atc", help="the atc binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quick", action="store_true",
                    help="fewer tolerances, one repeat for SciPy, no DOP853")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (minimum taken)")
    ap.add_argument("--atc-atol", default="scaled",
                    help="'scaled' (default: rtol*1e-2*state scale per block, as SciPy) "
                         "or 'scalar:F' (atol = F*rtol)")
    ap.add_argument("--atc-label", default=None, help="legend label of --atc")
    ap.add_argument("--extra-atc", action="append", default=[], metavar="LABEL=PATH",
                    help="another atc binary to draw (e.g. built against another SUNDIALS)")
    ap.add_argument("--ref-rtol", type=float, default=1e-14,
                    help="rtol of the atc reference run (atol = rtol*1e-2); default 1e-14: "
                         "the atc run at rtol 1e-12 is itself only ~1e-10 accurate")
    ap.add_argument("--slow", type=float, default=120.0,
                    help="a SciPy method whose last run took longer than this many seconds "
                         "is not run below rtol 1e-8")
    ap.add_argument("--replot", metavar="JSON",
                    help="only redraw DIR/work_precision.png and reprint the speedups from "
                         "a work_precision.json written before (no runs)")
    study.add_figure_arguments(ap, time_axis=False)
    a = ap.parse_args(argv)
    opts = study.figure_options(a)

    if a.replot:
        with open(a.replot) as fh:
            doc = json.load(fh)
        pts = doc["points"]
        atcs = [(d["label"], d["path"]) for d in doc["atc"]]
        methods = [m for m in SCIPY_METHODS if any(p["method"] == m for p in pts)]
        speedup_table(pts, atcs, methods)
        os.makedirs(a.out, exist_ok=True)
        for path in plot(pts, atcs, methods, a.out, opts):
            print("wrote", path)
        return 0
    if not a.atc:
        ap.error("--atc is required")
    atc = os.path.abspath(a.atc)
    if not (os.path.isfile(atc) and os.access(atc, os.X_OK)):
        ap.error("no executable atc at %s" % atc)
    atcs = [(a.atc_label or "atc", atc)]
    for spec in a.extra_atc:
        if "=" not in spec:
            ap.error("--extra-atc wants LABEL=PATH")
        lab, path = spec.split("=", 1)
        atcs.append((lab, os.path.abspath(path)))
    os.makedirs(a.out, exist_ok=True)
    tmpdir = tempfile.mkdtemp(prefix="atc_wp_")
    t_start = time.perf_counter()

    if a.quick:
        atc_rtols = [10.0 ** -k for k in range(4, 13)]
        sp_rtols = [10.0 ** -k for k in (3, 5, 7, 9)]
        methods = ["LSODA", "BDF", "Radau"]
        sp_repeats = 1
    else:
        atc_rtols = [10.0 ** -k for k in range(4, 13)]
        sp_rtols = [10.0 ** -k for k in range(3, 11)]
        methods = list(SCIPY_METHODS)
        sp_repeats = a.repeats
    atc_repeats = max(1, a.repeats)

    try:
        # ---- 1. reference --------------------------------------------------------
        print("== reference: z(%g s) of the paper's tracking run" % T_FINAL, flush=True)
        ref_atol = "%.6g" % (a.ref_rtol * 1e-2)
        z_ref, w_ref, wp_ref, info_ref, attrs = run_atc(atc, tmpdir, a.ref_rtol, ref_atol,
                                                        1, "ref")
        print("reference: atc rtol %g atol %s: %d steps, %d RHS evals, %s (in-process)" % (
            a.ref_rtol, ref_atol, info_ref["steps"], info_ref["rhs_evals"], fmt_t(w_ref)))
        z_12 = z_ref
        if a.ref_rtol != 1e-12:
            z_12 = run_atc(atc, tmpdir, 1e-12, "1e-14", 1, "ref12")[0]
        d_12 = rel_error(z_12, z_ref)
        z_rad, w_rad, n_rad, msg = run_scipy("Radau", 1e-12)
        d_ref = rel_error(z_rad, z_ref)
        d_rad12 = rel_error(z_rad, z_12)
        print("SciPy Radau rtol 1e-12 (atol 1e-14*scale): %d RHS calls, %s, %s" % (
            n_rad, fmt_t(w_rad), msg))
        print("difference (error measure below): atc rtol 1e-12 atol 1e-14 vs Radau 1e-12: "
              "%.3e" % d_rad12)
        if a.ref_rtol != 1e-12:
            print("                                  atc rtol 1e-12 atol 1e-14 vs reference: "
                  "%.3e" % d_12)
        print("difference reference vs Radau 1e-12: %.3e; per state:" % d_ref)
        diffs = np.abs(z_rad - z_ref) / np.maximum(np.abs(z_ref), 1.0)
        for i in range(0, ref.NSTATE, 5):
            print("   " + "  ".join("%-4s %9.2e" % (LABELS[j], diffs[j])
                                    for j in range(i, min(i + 5, ref.NSTATE))))
        if not np.isfinite(d_ref) or d_ref > 1e-8:
            print("WARNING: the two references differ by %.1e: errors below that are "
                  "not meaningful" % d_ref)
        print("z_ref = " + " ".join("%.12g" % v for v in z_ref), flush=True)

        points = []   # dicts

        # ---- 2. atc --------------------------------------------------------------
        for lab, exe in atcs:
            print("\n== %s (%s; SUNDIALS %s)" % (lab, exe, atc_linkage(exe)), flush=True)
            print("%-7s %10s %10s %11s %11s %7s %7s" % (
                "rtol", "error", "err@1kHz", "wall(in)", "wall(proc)", "steps", "RHS"))
            for rtol in atc_rtols:
                atol = atc_atol_arg(rtol, a.atc_atol)
                walls, procs = [], []
                for _ in range(atc_repeats):
                    z, w, wp, info, _ = run_atc(exe, tmpdir, rtol, atol, 1, "atc")
                    walls.append(w)
                    procs.append(wp)
                err = rel_error(z, z_ref)
                z1k, w1k, wp1k, info1k, _ = run_atc(exe, tmpdir, rtol, atol, 1000, "atc")
                err1k = rel_error(z1k, z_ref)
                points.append(dict(method=lab, kind="atc", rtol=rtol, atol=atol,
                                   error=err, wall_s=min(walls), walls_s=walls,
                                   process_wall_s=min(procs), process_walls_s=procs,
                                   steps=info["steps"], rhs_evals=info["rhs_evals"],
                                   jac_rhs_evals=info.get("lin_rhs_evals"),
                                   error_rate1000=err1k, wall_s_rate1000=w1k,
                                   steps_rate1000=info1k["steps"], status="ok"))
                print("%-7.0e %10.3e %10.3e %11s %11s %7d %7d" % (
                    rtol, err, err1k, fmt_t(min(walls)), fmt_t(min(procs)),
                    info["steps"], info["rhs_evals"]), flush=True)

        # ---- 3. SciPy ------------------------------------------------------------
        for m in methods:
            print("\n== SciPy solve_ivp %s (atol = rtol*1e-2*scale)" % m, flush=True)
            print("%-7s %10s %11s %9s %s" % ("rtol", "error", "wall", "RHS", "repeats"))
            last_wall = 0.0
            for rtol in sp_rtols:
                if rtol < 1e-8 * (1 + 1e-9) and last_wall > a.slow:
                    print("%-7.0e skipped: the previous run took %.0f s > %.0f s" % (
                        rtol, last_wall, a.slow), flush=True)
                    points.append(dict(method=m, kind="scipy", rtol=rtol, status="skipped",
                                       error=None, wall_s=None))
                    continue
                walls = []
                z, w, nf, msg = run_scipy(m, rtol)
                walls.append(w)
                reps = 1 if a.quick else (sp_repeats if w < 2 else (2 if w < 10 else 1))
                for _ in range(reps - 1):
                    walls.append(run_scipy(m, rtol)[1])
                last_wall = w
                err = rel_error(z, z_ref)
                points.append(dict(method=m, kind="scipy", rtol=rtol,
                                   atol="rtol*1e-2*STATE_SCALE", error=err,
                                   wall_s=min(walls), walls_s=walls, rhs_calls=nf,
                                   status=msg))
                print("%-7.0e %10.3e %11s %9d %d %s" % (
                    rtol, err, fmt_t(min(walls)), nf, len(walls),
                    "" if msg == "ok" else msg), flush=True)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)

    # ---- 4. speedups, plot, json ----------------------------------------------------
    speedups, verdict, worst = speedup_table(points, atcs, methods)
    figures = plot(points, atcs, methods, a.out, opts)

    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, float) and not np.isfinite(o):
            return None
        if isinstance(o, np.generic):
            return clean(o.item())
        return o
    import scipy
    cpu = ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(l.split(":", 1)[1].strip() for l in fh if l.startswith("model name"))
    except Exception:
        pass
    doc = dict(
        problem="paper's trajectory-tracking run (atc default config), t_final 10 s",
        error_measure="max_i |z_i(10) - z_ref,i| / max(|z_ref,i|, 1), 15 states",
        reference=dict(source="atc rtol %g atol %s" % (a.ref_rtol, ref_atol),
                       z=z_ref.tolist(), labels=LABELS, radau_1e12_z=z_rad.tolist(),
                       radau_1e12_vs_reference=d_ref, atc_steps=info_ref["steps"],
                       atc_1e12_z=z_12.tolist(), atc_1e12_vs_reference=d_12,
                       atc_1e12_vs_radau_1e12=d_rad12),
        tolerances=dict(atc_atol=a.atc_atol, scipy_atol="rtol*1e-2*STATE_SCALE",
                        state_scale=ref.STATE_SCALE.tolist()),
        timing=dict(atc="min of %d runs, /runs wall_time_s (in-process) and process wall"
                    % atc_repeats, scipy="min of 1-%d solve_ivp calls" % sp_repeats,
                    atc_output_rate_hz=1),
        atc=[dict(label=lab, path=exe, sundials=atc_linkage(exe)) for lab, exe in atcs],
        atc_attrs=attrs, quick=a.quick, points=points, speedups=speedups,
        goal=dict(speedup=GOAL_SPEEDUP, errors=[1e-4, 1e-9], verdict=verdict,
                  smallest_speedup=worst),
        machine=dict(cpu=cpu, cores=os.cpu_count(), python=platform.python_version(),
                     numpy=np.__version__, scipy=scipy.__version__),
        total_seconds=time.perf_counter() - t_start,
    )
    js = os.path.join(a.out, "work_precision.json")
    with open(js, "w") as fh:
        json.dump(clean(doc), fh, indent=1)
    print("\nwrote %s and %s (%.0f s in all)" % (", ".join(figures), js, time.perf_counter() - t_start))
    return 0


if __name__ == "__main__":
    sys.exit(main())
