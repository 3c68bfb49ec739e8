#!/usr/bin/python3
"""Draw the figures of Yih & Wu (2020) from one atc run file (atc.run/2 or /1).

    plot_paper.py RUN.h5 [--run K] [--outdir DIR] [--prefix NAME] [--format png]

Writes {prefix}_{key}.{format} for each key below into DIR (default: the
directory of RUN.h5; prefix default: the file stem) and prints each path.

    task_path                 x and x_d in the image plane     (Fig 2 / 10)
    position_error            e = x - x_d                       (Fig 3 / 11)
    velocity_error            xdot - x_d_dot                    (Fig 4 / 12)
    dynamic_estimates         theta_d_hat vs true theta_d       (Fig 5 / 13)
    kinematic_estimates       theta_k_hat vs true theta_k       (Fig 6 / 14)
    observer_position_error   x - x_hat                         (Fig 7 / 15)
    observer_velocity_error   xdot - x_hat_dot                  (Fig 8 / 16)
    torques                   tau                               (Fig 9 / 17)
    lyapunov                  V and the claimed rate -V_rate_claimed, log scale

The series are found by the names the file declares (/trajectories and
/channels, see analysis/atc_h5.py).  Every controller logs x, x_d, xdot,
x_d_dot, tau, V and V_rate_claimed; a figure whose other series the file's
controller does not have (slotine_li_known_kinematics: no x_hat, x_hat_dot,
theta_k_hat) is skipped with a note on stderr.

Exit status: 0 ok, 2 on a bad command line or a missing, unreadable,
non-atc or incomplete run file (one line on stderr, no traceback).
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as ticker  # noqa: E402
import numpy as np  # noqa: E402

from atc_h5 import AtcFileError, open_run  # noqa: E402

PROG = "plot_paper.py"
DPI = 120
# The channels every controller logs (atc.run/2 /channels; mapped from
# /trajectories for atc.run/1): without them no figure can be drawn.
NEEDED = ("x", "x_d", "xdot", "x_d_dot", "tau", "V", "V_rate_claimed")
DEFAULT_CONTROLLER = "yih_wu_2020"
COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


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


class Plotter:
    def __init__(self, run, outdir, prefix, fmt):
        self.run = run
        self.outdir = outdir
        self.prefix = prefix
        self.fmt = fmt
        self.t = run.time
        self.written = []

    # -- helpers ----------------------------------------------------------
    def title(self, text):
        r = self.run
        if r.n_runs > 1:
            text += f" (run {r.index})"
        notes = []
        if r.controller != DEFAULT_CONTROLLER:
            notes.append(f"controller {r.controller}")
        if not r.ok:
            notes.append(f"status: {r.status}, t_end = {r.t_end:.4g} s")
        if notes:
            text += "\n[" + "; ".join(notes) + "]"
        return text

    def save(self, fig, key):
        path = os.path.join(self.outdir, f"{self.prefix}_{key}.{self.fmt}")
        fig.tight_layout()
        try:
            fig.savefig(path, dpi=DPI)
        finally:
            plt.close(fig)
        self.written.append(path)
        print(path, flush=True)

    def components(self, key, y, title, labels, ylabel):
        """One axes: each column of y against time."""
        fig, ax = plt.subplots(figsize=(7, 4))
        for j, label in enumerate(labels):
            ax.plot(*finite(self.t, y[:, j]), color=COLORS[j % 10],
                    label=label, lw=1.2)
        ax.axhline(0.0, color="0.4", lw=0.6)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(self.title(title))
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
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title(self.title("Task-space path in the image plane"))
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best")
        self.save(fig, "task_path")

    def estimates(self, key, est, true, sym, title, ylabel):
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        for j in range(est.shape[1]):
            c = COLORS[j % 10]
            ax.plot(*finite(self.t, est[:, j]), color=c, lw=1.2,
                    label=rf"$\hat\theta_{{{sym}{j + 1}}}$")
            if j < true.size:
                ax.axhline(true[j], color=c, ls="--", lw=1.0,
                           label=rf"$\theta_{{{sym}{j + 1}}}$ = {true[j]:.4g}")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(self.title(title))
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", ncol=2, fontsize="small")
        self.save(fig, key)

    def torques(self):
        tau = self.run["tau"]
        fig, ax = plt.subplots(figsize=(7, 4))
        for j in range(tau.shape[1]):
            ax.plot(*finite(self.t, tau[:, j]), color=COLORS[j], lw=1.2,
                    label=rf"$\tau_{j + 1}$")
        mag = np.abs(tau[np.isfinite(tau)])
        title = "Joint torques"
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
        ax.axhline(0.0, color="0.4", lw=0.6)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(r"torque $\tau$ (N m)")
        ax.set_title(self.title(title))
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best")
        self.save(fig, "torques")

    def lyapunov(self):
        # V_rate_claimed is the certificate's claimed V' (-y^T A y for
        # yih_wu_2020; atc.run/1 called it Vdot), not V' itself.
        V, Vdot = self.run["V"], self.run["V_rate_claimed"]
        tV, v = finite(self.t, V)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        if v.size:
            head = (f"Lyapunov function: V(0) = {v[0]:.4g}, "
                    f"V(T) = {v[-1]:.4g} at T = {tV[-1]:.4g} s")
        else:
            head = "Lyapunov function: no finite samples of V"
        # Non-positive samples become NaN so that the line breaks there.
        a1.plot(tV, np.where(v > 0, v, np.nan), color=COLORS[0], lw=1.2,
                label="V(t)")
        self.log_or_note(a1, (v > 0).any(), "no positive samples of V")
        a1.set_ylabel("V (model units, log scale)")
        a1.set_title(self.title(head))

        tD, d = finite(self.t, -Vdot)
        a2.plot(tD, np.where(d > 0, d, np.nan), color=COLORS[3], lw=1.0,
                label=r"claimed $-\dot V(t)$ (gaps where it is $\leq 0$)")
        self.log_or_note(a2, (d > 0).any(),
                         r"no samples with claimed $\dot V < 0$")
        a2.set_ylabel(r"$-\dot V$ (model units / s, log scale)")
        a2.set_xlabel("time t (s)")
        a2.set_title(r"Decrease rate claimed by the certificate, "
                     r"$-\dot V_\mathrm{claimed}$")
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

    def estimate_figure(self, key, block, sym, title, ylabel):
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
        self.estimates(key, r[block], true, sym, title, ylabel)

    def all(self):
        r = self.run
        uv = ["u (horizontal)", "v (vertical)"]
        self.task_path()
        self.components("position_error", r["x"] - r["x_d"],
                        r"Task-space position error $e = x - x_d$",
                        [rf"$e_{{{c[0]}}}$, {c}" for c in uv], "error (px)")
        self.components("velocity_error", r["xdot"] - r["x_d_dot"],
                        r"Task-space velocity error $\dot x - \dot x_d$",
                        [rf"$\dot e_{{{c[0]}}}$, {c}" for c in uv],
                        "velocity error (px/s)")
        self.estimate_figure("dynamic_estimates", "theta_d_hat", "d",
                             r"Dynamic parameter estimates $\hat\theta_d$"
                             " (dashed: true)",
                             "value (SI units, per component)")
        self.estimate_figure("kinematic_estimates", "theta_k_hat", "k",
                             r"Kinematic parameter estimates $\hat\theta_k$"
                             " (dashed: true)",
                             "value (px-based units, per component)")
        if not self.skip("observer_position_error", ("x_hat",)):
            self.components("observer_position_error", r["x"] - r["x_hat"],
                            r"Observer position error $x - \hat x$",
                            [rf"$\tilde x_{{{c[0]}}}$, {c}" for c in uv],
                            "error (px)")
        if not self.skip("observer_velocity_error", ("x_hat_dot",)):
            self.components("observer_velocity_error",
                            r["xdot"] - r["x_hat_dot"],
                            r"Observer velocity error "
                            r"$\dot x - \dot{\hat x}$",
                            [rf"$\dot{{\tilde x}}_{{{c[0]}}}$, {c}"
                             for c in uv],
                            "velocity error (px/s)")
        self.torques()
        self.lyapunov()


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog=PROG, description="Plot the paper's figures from an atc run file.")
    ap.add_argument("run_file", metavar="RUN.h5", help="atc run file")
    ap.add_argument("--run", type=int, default=0, metavar="K",
                    help="run index in a file with many runs (default 0)")
    ap.add_argument("--outdir", metavar="DIR",
                    help="output directory (default: that of RUN.h5)")
    ap.add_argument("--prefix", metavar="NAME",
                    help="file name prefix (default: RUN file stem)")
    ap.add_argument("--format", default="png", choices=("png", "pdf", "svg"),
                    help="image format (default png)")
    args = ap.parse_args(argv)

    def fail(msg):
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2

    try:
        run = open_run(args.run_file, args.run)
        run.require(*NEEDED)
    except AtcFileError as exc:
        return fail(str(exc))

    outdir = args.outdir or os.path.dirname(args.run_file) or "."
    prefix = args.prefix or os.path.splitext(os.path.basename(args.run_file))[0]
    try:
        os.makedirs(outdir, exist_ok=True)
        Plotter(run, outdir, prefix, args.format).all()
    except OSError as exc:
        return fail(f"cannot write figures to {outdir}: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
