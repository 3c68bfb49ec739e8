#!/usr/bin/python3
"""Draw the figures of Yih & Wu (2020) from one atc run file (every schema).

    PYTHONPATH=build/python plot_paper.py RUN.h5 [--run K] [--outdir DIR] [--prefix NAME]
        [--figure N|KEY ...] [--format pdf|svg|png] [--dpi N] [--tmin S] [--tmax S] [--no-title]

Writes {prefix}_{key}.{format} for each figure below, in every --format (default: PDF and a
300 dpi PNG), into DIR (default: the directory of RUN.h5; prefix default: the file stem), and
prints each path.  --figure (repeatable, or comma-separated) draws only the figures named, by
the paper's number or by key: `--figure 5` is the dynamic estimates of a tracking run, and
`--figure 13` the same figure of a set-point run.  The paper numbers Figures 2-9 for trajectory
tracking (Section 5.3) and 10-17 for the set point (Section 5.4); a file whose trajectory.type
is setpoint takes 10-17, any other 2-9, and a number of the other range is refused.

    key                       paper  shows (notation of docs/controllers.md and the paper)
    task_path                 2 / 10 x and x_d in the image plane (px)
    position_error            3 / 11 e_x = x^ - x_d (5), px; a law without the observer x^:
                                     x - x_d
    velocity_error            4 / 12 e_v = x^' - x_d' (6), px/s; a law without the observer:
                                     x' - x_d'
    dynamic_estimates         5 / 13 theta_d^ against the true theta_d (dashed): theta_d1..3
                                     in kg m^2, theta_d4, theta_d5 in kg m
    kinematic_estimates       6 / 14 theta_k^ against the true theta_k (dashed), px/rad
    observer_position_error   7 / 15 x~ = x - x^ (4), px
    observer_velocity_error   8 / 16 x~' = x' - x^', px/s
    torques                   9 / 17 tau (N m); a symlog y axis when start-up peaks dwarf the rest
    lyapunov                  -      V and the claimed rate -V_rate_claimed, log scale

--tmin/--tmax (seconds) draw only the samples in that window, on every figure with a time axis
(all but task_path, which has none).  --no-title leaves out every title (the paper's captions
replace them); a run that did not finish ok, or a law other than the paper's, is then still
said on stderr.

The series are found by the names the file declares (/trajectories and /channels, atc.h5).
Every controller logs x, x_d, xdot, x_d_dot, tau, V and V_rate_claimed; a figure whose other
series the file's controller does not have (slotine_li_known_kinematics: no x_hat, x_hat_dot,
theta_k_hat) is skipped with a note on stderr.

Exit status: 0 ok, 2 on a bad command line or a missing, unreadable, non-atc or incomplete run
file, or a figure the file cannot have (one line on stderr, no traceback).
"""

import os
import sys

import _package

PROG = "plot_paper.py"
atc_h5, study = _package.load(PROG)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as ticker  # noqa: E402
import numpy as np  # noqa: E402

# The channels every controller logs (atc.run/2 /channels; mapped from
# /trajectories for atc.run/1): without them no figure can be drawn.
NEEDED = ("x", "x_d", "xdot", "x_d_dot", "tau", "V", "V_rate_claimed")
DEFAULT_CONTROLLER = "yih_wu_2020"
COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]

# key, tracking figure, set-point figure, the paper's captions (tracking / set point)
FIGURES = (
    ("task_path", 2, 10, "Trajectories in the task space"),
    ("position_error", 3, 11, "Tracking error in positions / Regulation error in positions"),
    ("velocity_error", 4, 12, "Tracking error in velocities / Regulation error in velocities"),
    ("dynamic_estimates", 5, 13, "Estimates of dynamic parameters"),
    ("kinematic_estimates", 6, 14, "Estimation of kinematic parameters"),
    ("observer_position_error", 7, 15, "Estimation in positions"),
    ("observer_velocity_error", 8, 16, "Estimation error in velocities"),
    ("torques", 9, 17, "Control torques"),
    ("lyapunov", None, None, "Lyapunov function and its claimed rate (not in the paper)"),
)
KEYS = [f[0] for f in FIGURES]
# theta_d = [I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2), I2 + m2 lc2^2, m2 l1 lc2, m1 lc1 + m2 l1, m2 lc2]
THETA_D_UNITS = ("kg m$^2$", "kg m$^2$", "kg m$^2$", "kg m", "kg m")
# Image coordinates 1 (u, horizontal) and 2 (v, vertical), as the paper's x_d1, x_d2.
UV = ("1", "2")


class Refused(Exception):
    """Bad input: one line, exit 2."""


def finite(t, y):
    """(t, y) restricted to samples where both are finite."""
    m = np.isfinite(t) & np.isfinite(y)
    return t[m], y[m]


def symlog_axis(ax, lin, peak):
    """Symlog y axis, linear for |y| < lin; ticks at 0, about +-lin and the
    decades beyond, so that labels in the linear band do not overlap."""
    ax.set_yscale("symlog", linthresh=lin, linscale=1.5)
    step = 10.0 ** np.floor(np.log10(lin))
    inner = np.floor(lin / step) * step
    decades = [10.0 ** k for k in range(int(np.ceil(np.log10(lin))),
                                        int(np.ceil(np.log10(peak))) + 1)
               if 10.0 ** k > 1.5 * lin]
    pos = [inner] + decades
    ax.set_yticks([-p for p in reversed(pos)] + [0.0] + pos)
    ax.yaxis.set_minor_locator(ticker.NullLocator())

    def label(y, _):
        if y == 0:
            return "0"
        k = np.log10(abs(y))
        if abs(k - round(k)) < 1e-9 and abs(y) > 1.5 * lin:
            return rf"${'-' if y < 0 else ''}10^{{{int(round(k))}}}$"
        return f"{y:g}"
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(label))


def experiment_of(run):
    """'setpoint' or 'tracking': trajectory.type of the run's /config (constant x_d if the
    file stores no configuration)."""
    text = run.config
    if text:
        try:
            ttype = study.parse_ini(text, f"{run.path}:/config").get("trajectory.type")
        except study.IniError:
            ttype = None
        if ttype is not None:
            return "setpoint" if ttype == "setpoint" else "tracking"
    xd = run["x_d"]
    return "setpoint" if np.allclose(xd, xd[:1]) else "tracking"


def select_figures(specs, experiment, path):
    """The keys named by --figure (numbers of the file's experiment, or keys), in table order."""
    if not specs:
        return list(KEYS)
    col = 2 if experiment == "setpoint" else 1
    other = 1 if col == 2 else 2
    rng = "10-17" if col == 2 else "2-9"
    chosen = set()
    for spec in specs:
        for item in (s.strip() for s in spec.split(",")):
            if not item:
                continue
            if item in KEYS:
                chosen.add(item)
                continue
            try:
                n = int(item)
            except ValueError:
                raise Refused(f"--figure {item!r}: not a figure number (2-17) or a key "
                              f"({', '.join(KEYS)})") from None
            hit = [f[0] for f in FIGURES if f[col] == n]
            if hit:
                chosen.add(hit[0])
                continue
            if any(f[other] == n for f in FIGURES):
                what = "set-point" if other == 2 else "tracking"
                raise Refused(f"--figure {n} is a {what} figure of the paper; {path} is a "
                              f"{'set-point' if col == 2 else 'tracking'} run "
                              f"(trajectory.type): its figures are {rng}")
            raise Refused(f"--figure {n}: the paper's figures of the run are {rng} "
                          f"(Figure 1 is the block diagram)")
    return [k for k in KEYS if k in chosen]


class Plotter:
    def __init__(self, run, outdir, prefix, opts, experiment):
        self.run = run
        self.outdir = outdir
        self.prefix = prefix
        self.opts = opts
        self.experiment = experiment
        self.t = run.time
        self.window = study.time_window(run.time, opts)
        self.written = []

    # -- helpers ----------------------------------------------------------
    def number(self, key):
        f = FIGURES[KEYS.index(key)]
        return f[2] if self.experiment == "setpoint" else f[1]

    def title(self, text, key=None):
        r = self.run
        n = self.number(key) if key else None
        if n is not None:
            text += f" (the paper's Figure {n})"
        if r.n_runs > 1:
            text += f" (run {r.index})"
        notes = []
        if r.controller != DEFAULT_CONTROLLER:
            notes.append(f"controller {r.controller}")
        if not r.ok:
            notes.append(f"status: {r.status}, t_end = {r.t_end:.4g} s")
        window = study.window_text(self.opts)
        if window and key != "task_path":
            notes.append(window)
        if notes:
            text += "\n[" + "; ".join(notes) + "]"
        return text

    def series(self, y):
        """(t, y) over the time window."""
        return self.t[self.window], y[self.window]

    def save(self, fig, key):
        for path in study.save_figure(fig, self.outdir, f"{self.prefix}_{key}", self.opts):
            self.written.append(path)
            print(path, flush=True)

    def components(self, key, y, title, labels, ylabel):
        """One axes: each column of y against time."""
        fig, ax = plt.subplots(figsize=(7, 4))
        t, y = self.series(y)
        for j, label in enumerate(labels):
            ax.plot(*finite(t, y[:, j]), color=COLORS[j % 10], label=label, lw=1.2)
        ax.axhline(0.0, color="0.4", lw=0.6)
        study.set_time_axis(ax, self.t, self.opts)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        study.set_title(ax, self.title(title, key), self.opts)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best")
        self.save(fig, key)

    # -- figures ----------------------------------------------------------
    def task_path(self):
        x, xd = self.run["x"], self.run["x_d"]
        fig, ax = plt.subplots(figsize=(6.5, 5.5))
        m = np.isfinite(x).all(axis=1)
        md = np.isfinite(xd).all(axis=1)
        ax.plot(xd[md, 0], xd[md, 1], "--", color=COLORS[1], lw=1.5,
                label=r"desired $x_d$")
        ax.plot(x[m, 0], x[m, 1], "-", color=COLORS[0], lw=1.2,
                label=r"actual $x$")
        if m.any():
            i = np.argmax(m)
            ax.plot(x[i, 0], x[i, 1], "o", color=COLORS[0], ms=8,
                    mfc="none", mew=2, label=r"start $x(0)$")
        if md.any():
            i = np.argmax(md)
            ax.plot(xd[i, 0], xd[i, 1], "s", color=COLORS[1], ms=7,
                    mfc="none", mew=2, label=r"start $x_d(0)$")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(r"$x_1$, horizontal (px)")
        ax.set_ylabel(r"$x_2$, vertical (px)")
        study.set_title(ax, self.title("Task-space path in the image plane", "task_path"), self.opts)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best")
        self.save(fig, "task_path")

    def position_error(self):
        r = self.run
        if "x_hat" in r:
            y, title = r["x_hat"] - r["x_d"], r"Tracking error $e_x = \hat x - x_d$ (5)"
            labels = [rf"$e_{{x,{c}}}$" for c in UV]
        else:
            y, title = r["x"] - r["x_d"], r"Tracking error $x - x_d$ (the law has no observer $\hat x$)"
            labels = [rf"$(x - x_d)_{c}$" for c in UV]
        self.components("position_error", y, title, labels, "error (px)")

    def velocity_error(self):
        r = self.run
        if "x_hat_dot" in r:
            y, title = (r["x_hat_dot"] - r["x_d_dot"],
                        r"Tracking error $e_v = \dot{\hat x} - \dot x_d$ (6)")
            labels = [rf"$e_{{v,{c}}}$" for c in UV]
        else:
            y, title = (r["xdot"] - r["x_d_dot"],
                        r"Tracking error $\dot x - \dot x_d$ (the law has no observer $\hat x$)")
            labels = [rf"$(\dot x - \dot x_d)_{c}$" for c in UV]
        self.components("velocity_error", y, title, labels, "velocity error (px/s)")

    def estimates(self, key, est, true, sym, title, ylabel, units=None):
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        t, est = self.series(est)
        for j in range(est.shape[1]):
            c = COLORS[j % 10]
            unit = f" ({units[j]})" if units is not None and j < len(units) else ""
            ax.plot(*finite(t, est[:, j]), color=c, lw=1.2,
                    label=rf"$\hat\theta_{{{sym}{j + 1}}}${unit}")
            if j < true.size:
                ax.axhline(true[j], color=c, ls="--", lw=1.0,
                           label=rf"$\theta_{{{sym}{j + 1}}}$ = {true[j]:.4g}")
        study.set_time_axis(ax, self.t, self.opts)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        study.set_title(ax, self.title(title, key), self.opts)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", ncol=2, fontsize="small")
        self.save(fig, key)

    def torques(self):
        t, tau = self.series(self.run["tau"])
        fig, ax = plt.subplots(figsize=(7, 4))
        for j in range(tau.shape[1]):
            ax.plot(*finite(t, tau[:, j]), color=COLORS[j], lw=1.2,
                    label=rf"$\tau_{j + 1}$")
        mag = np.abs(tau[np.isfinite(tau)])
        title = "Joint torques"
        ylabel = r"torque $\tau$ (N m)"
        if mag.size:
            peak, med = mag.max(), np.median(mag)
            if peak > 100.0 * med:
                # Linear band wide enough for the bulk of the signal, so that
                # only the start-up peaks are compressed logarithmically.
                lin = np.percentile(mag, 95.0)
                if not lin > 0:
                    lin = max(peak * 1e-6, 1e-12)
                symlog_axis(ax, lin, peak)
                title += f" (symlog y, linear for |τ| < {lin:.3g} N m)"
                ylabel += f", symlog: linear below {lin:.3g}"
        ax.axhline(0.0, color="0.4", lw=0.6)
        study.set_time_axis(ax, self.t, self.opts)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        study.set_title(ax, self.title(title, "torques"), self.opts)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best")
        self.save(fig, "torques")

    def lyapunov(self):
        # V_rate_claimed is the certificate's claimed V' (-y^T A y for
        # yih_wu_2020; atc.run/1 called it Vdot), not V' itself.
        t, V = self.series(self.run["V"])
        _, Vdot = self.series(self.run["V_rate_claimed"])
        tV, v = finite(t, V)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        if v.size:
            head = (f"Lyapunov function: V = {v[0]:.4g} at t = {tV[0]:.4g} s, "
                    f"{v[-1]:.4g} at t = {tV[-1]:.4g} s")
        else:
            head = "Lyapunov function: no finite samples of V"
        # Non-positive samples become NaN so that the line breaks there.
        a1.plot(tV, np.where(v > 0, v, np.nan), color=COLORS[0], lw=1.2,
                label="V(t)")
        self.log_or_note(a1, (v > 0).any(), "no positive samples of V")
        a1.set_ylabel("V (model units, log scale)")
        study.set_title(a1, self.title(head, "lyapunov"), self.opts)

        tD, d = finite(t, -Vdot)
        a2.plot(tD, np.where(d > 0, d, np.nan), color=COLORS[3], lw=1.0,
                label=r"claimed $-\dot V(t)$ (gaps where it is $\leq 0$)")
        self.log_or_note(a2, (d > 0).any(),
                         r"no samples with claimed $\dot V < 0$")
        a2.set_ylabel(r"claimed $-\dot V$ (model units / s, log)")
        a2.set_xlabel("time t (s)")
        study.set_title(a2, r"Decrease rate claimed by the certificate, "
                            r"$-\dot V_\mathrm{claimed}$", self.opts)
        study.set_time_axis(a2, self.t, self.opts)
        for ax in (a1, a2):
            ax.grid(True, which="major", alpha=0.4)
            ax.grid(True, which="minor", alpha=0.15)
            ax.legend(loc="best")
        self.save(fig, "lyapunov")

    @staticmethod
    def log_or_note(ax, has_data, note):
        if has_data:
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, note, transform=ax.transAxes,
                    ha="center", va="center", color="0.3")

    def skip(self, key, names):
        """Note on stderr that figure `key` is not drawn; False if it can be."""
        absent = [n for n in names if n not in self.run]
        if not absent:
            return False
        what = ", ".join(absent)
        print(f"{PROG}: note: skipping {key}: controller "
              f"{self.run.controller} has no {what}", file=sys.stderr,
              flush=True)
        return True

    def estimate_figure(self, key, block, sym, title, ylabel, units=None):
        r = self.run
        if self.skip(key, (block,)):
            return
        param = block[:-len("_hat")] if block.endswith("_hat") else block
        true = r.parameters.get(param)
        if true is None:
            print(f"{PROG}: note: {key}: the file has no /parameters/{param}; "
                  "drawing the estimates without the true values",
                  file=sys.stderr, flush=True)
            true = np.zeros(0)
        self.estimates(key, r[block], true, sym, title, ylabel, units)

    def draw(self, key):
        r = self.run
        if key == "task_path":
            self.task_path()
        elif key == "position_error":
            self.position_error()
        elif key == "velocity_error":
            self.velocity_error()
        elif key == "dynamic_estimates":
            self.estimate_figure(key, "theta_d_hat", "d",
                                 r"Dynamic parameter estimates $\hat\theta_d$ (dashed: true)",
                                 r"$\hat\theta_d$ (kg m$^2$: 1-3; kg m: 4, 5)", THETA_D_UNITS)
        elif key == "kinematic_estimates":
            self.estimate_figure(key, "theta_k_hat", "k",
                                 r"Kinematic parameter estimates $\hat\theta_k$ (dashed: true)",
                                 r"$\hat\theta_k$ (px/rad)")
        elif key == "observer_position_error":
            if not self.skip(key, ("x_hat",)):
                self.components(key, r["x"] - r["x_hat"],
                                r"Observer error $\tilde x = x - \hat x$ (4)",
                                [rf"$\tilde x_{c}$" for c in UV], "error (px)")
        elif key == "observer_velocity_error":
            if not self.skip(key, ("x_hat_dot",)):
                self.components(key, r["xdot"] - r["x_hat_dot"],
                                r"Observer velocity error $\dot{\tilde x} = \dot x - \dot{\hat x}$",
                                [rf"$\dot{{\tilde x}}_{c}$" for c in UV], "velocity error (px/s)")
        elif key == "torques":
            self.torques()
        elif key == "lyapunov":
            self.lyapunov()


def main(argv=None):
    ap = study.ArgumentParser(prog=PROG, description="Plot the paper's figures from an atc run file.")
    ap.add_argument("run_file", metavar="RUN.h5", help="atc run file")
    ap.add_argument("--run", type=int, default=0, metavar="K",
                    help="run index in a file with many runs (default 0)")
    ap.add_argument("--outdir", metavar="DIR",
                    help="output directory (default: that of RUN.h5)")
    ap.add_argument("--prefix", metavar="NAME",
                    help="file name prefix (default: RUN file stem)")
    ap.add_argument("--figure", action="append", default=[], metavar="N|KEY",
                    help="draw only this figure: the paper's number (2-9 tracking, 10-17 set point) "
                         f"or a key ({', '.join(KEYS)}); repeatable or comma-separated")
    study.add_figure_arguments(ap)
    args = ap.parse_args(argv)

    def fail(msg):
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2

    try:
        opts = study.figure_options(args)
        run = atc_h5.open_run(args.run_file, args.run)
        run.require(*NEEDED)
        experiment = experiment_of(run)
        keys = select_figures(args.figure, experiment, args.run_file)
        outdir = args.outdir or os.path.dirname(args.run_file) or "."
        study.require_writable_dir(outdir)
    except (atc_h5.AtcFileError, study.StudyError, Refused) as exc:
        return fail(str(exc))

    if not opts.title and (run.controller != DEFAULT_CONTROLLER or not run.ok):
        print(f"{PROG}: note: {args.run_file} run {run.index}: controller {run.controller}, "
              f"status {run.status}, t_end = {run.t_end:.4g} s (no titles to say it)",
              file=sys.stderr)
    prefix = args.prefix or os.path.splitext(os.path.basename(args.run_file))[0]
    plotter = Plotter(run, outdir, prefix, opts, experiment)
    try:
        for key in keys:
            plotter.draw(key)
    except OSError as exc:
        return fail(f"cannot write figures to {outdir}: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
