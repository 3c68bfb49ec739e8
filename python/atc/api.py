"""atc's Python API: run, sweep, analyze, open and keys (docs/python.md).

    import atc
    r = atc.run("experiments/paper_tracking.ini", {"solver.t_final": 2})
    r.time, r.states["q"], r.channels["x"], r.figures, r.status, r.verdict["verdict"]

The simulations are atc's own (the compiled module atc._core, built by CMake into the staged
package): the same inputs give bit for bit the arrays that `atc run` writes. Bad input raises
ValueError with the one line `atc` prints after "atc: error: ".
"""

import json
import os
import shutil
import tempfile

import numpy as np

from . import _core
from . import h5


class FileError(h5.AtcFileError, ValueError):
    """A file atc.open cannot read: a ValueError and an atc.h5.AtcFileError."""

__all__ = ["run", "sweep", "analyze", "open", "keys", "Run", "Sweep", "FileError"]

_builtin_open = open


# ---- configuration: a path, INI text, or a dict of "section.key": value


def _value_text(key, value):
    """One override value as the command line writes it (--section.key=TEXT)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))  # the shortest text that reads back as the same double
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        items = np.asarray(value, dtype=object).ravel().tolist() if isinstance(value, np.ndarray) else list(value)
        if not items:
            return ""
        parts = []
        for v in items:
            if isinstance(v, (list, tuple, np.ndarray, dict, set)) or v is None:
                raise ValueError(f"{key}: a list of numbers or words is expected, not a nested "
                                 f"{type(v).__name__}")
            parts.append(_value_text(key, v))
        return " ".join(parts)
    raise ValueError(f"{key}: a value of type {type(value).__name__} is not a configuration value "
                     "(str, int, float, bool, or a list of them)")


def _overrides(*maps):
    out = []
    for m in maps:
        if m is None:
            continue
        items = m.items() if isinstance(m, dict) else m
        try:
            items = list(items)
        except TypeError:
            raise ValueError(f"overrides: a dict of \"section.key\": value is expected, not "
                             f"{type(m).__name__}") from None
        for item in items:
            if not (isinstance(item, tuple) and len(item) == 2):
                raise ValueError("overrides: a dict of \"section.key\": value (or (key, value) pairs) is expected")
            key, value = item
            if not isinstance(key, str):
                raise ValueError(f"overrides: key {key!r} is not a string (\"section.key\")")
            out.append((key, _value_text(key, value)))
    return out


def _config(config):
    """(path, ini_text, origin, overrides) of a config argument."""
    if config is None:
        return "", "", "", []
    if isinstance(config, dict):
        return "", "", "", _overrides(config)
    if isinstance(config, bytes):
        raise ValueError("config: a path, INI text or a dict is expected, not bytes")
    if isinstance(config, os.PathLike):
        config = os.fspath(config)
        if isinstance(config, bytes):
            raise ValueError("config: a path, INI text or a dict is expected, not a bytes path")
        return config or "", "", "", []
    if isinstance(config, str):
        if "\x00" in config:
            raise ValueError("config: the text holds a NUL byte")
        first = config.lstrip().split("\n", 1)[0]
        if "\n" in config or "=" in first or first.startswith("["):
            return "", config if config.strip() else "", "<config text>", []
        if not config:
            raise ValueError("config: an empty path")
        return config, "", "", []
    raise ValueError(f"config: a path, INI text or a dict of \"section.key\": value is expected, not "
                     f"{type(config).__name__}")


def _check_path(name, value, allow_none=True):
    if value is None and allow_none:
        return ""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value or "\x00" in value:
        raise ValueError(f"{name}: a file name is expected, not {value!r}")
    return value


def _count(name, value, lo, hi, default):
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r}: expected an integer in [{lo}, {hi}]")
    value = int(value)
    if not lo <= value <= hi:
        raise ValueError(f"{name} = {value}: expected an integer in [{lo}, {hi}]")
    return value


# ---- atc.run


class Run:
    """One simulated run (atc.run).

    time        (N,) the output grid t_k = k / output.rate_hz
    states      dict block name -> (N, k) array, (N,) for k = 1 (q, qdot, x_hat, ...)
    channels    dict channel name -> (N, k) or (N,) (x, x_d, tau, V, ...)
    figures     dict: the law's figures of merit
    summary     dict: what every run has (t_end, final_position_error, V0, peak_tau, ...)
    status      "ok", a stop condition of the law ("diverged"), or a CVODE flag name
    message     the reason when status != "ok"
    verdict     the run object of `atc analyze --json` (a dict: "verdict" pass | fail |
                not_judged, "checks", ...), or None with output.verify = false
    exit_code   what `atc run` would exit with (0, 3, 4, 5)
    config      the resolved configuration as INI text
    path        the file written (output=...), or None
    Samples after the run stopped are NaN, as in the file.
    """

    def __init__(self, d, path):
        self.time = d["time"]
        self.states = d["states"]
        self.channels = d["channels"]
        self.figures = d["figures"]
        self.summary = d["summary"]
        self.status = d["status"]
        self.message = d["message"]
        self.controller = d["controller"]
        self.config = d["config"]
        self.exit_code = d["exit_code"]
        self.samples_reached = d["samples_reached"]
        self.verdict = json.loads(d["verdict_json"]) if d["verdict_json"] is not None else None
        self.path = path or None

    @property
    def ok(self):
        return self.status == "ok"

    @property
    def t_end(self):
        return self.summary["t_end"]

    def __getitem__(self, name):
        """A block or a channel by name (as atc.h5's AtcRun)."""
        if name in self.states:
            return self.states[name]
        if name in self.channels:
            return self.channels[name]
        raise KeyError(f"no block or channel {name!r} (blocks: {', '.join(self.states)}; "
                       f"channels: {', '.join(self.channels)})")

    def __repr__(self):
        v = self.verdict["verdict"] if self.verdict else "not verified"
        return f"atc.Run({self.controller}, N={self.time.size}, status={self.status!r}, verdict={v!r})"


def run(config=None, overrides={}, *, output=None, force=False, allow_unstable_gains=False):
    """Simulates one closed loop, as `atc run` does, and returns a Run.

    config: None (the paper's tracking run), a path to an INI file, INI text, or a dict of
    "section.key": value; overrides (a dict) are applied after it, as --section.key=value.
    output: also write the run file there (as `atc run --output`; force replaces it).
    """
    path, ini, origin, base = _config(config)
    ov = base + _overrides(overrides)
    out = _check_path("output", output)
    line = "atc.run (Python)" + (f" --output {out}" if out else "")
    d = _core.run(path, ini, origin, ov, bool(allow_unstable_gains), out, bool(force), line)
    return Run(d, out)


# ---- atc.sweep


class Sweep:
    """A finished sweep (atc.sweep).

    runs          numpy structured array: the /runs table (one row per run, in run order;
                  byte strings as stored: field("status") decodes)
    draw_names    list of str: the drawn and grid values ("initial.theta_k_hat[2]")
    draws         (R, D) the values of each run
    figure_names  list of str; figures (R, F) the law's figures of each run
    time          (N,)
    states, channels  dicts of (R, N, k) arrays when trajectories were asked for, else None
    config        the base configuration as INI text
    path          the sweep file (output=...), or None
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def n_runs(self):
        return int(self.runs.shape[0])

    def field(self, name):
        col = self.runs[name]
        if col.dtype.kind == "S":
            return np.array([v.decode("utf-8", "backslashreplace") for v in col], dtype=object)
        return col

    @property
    def status(self):
        return list(self.field("status"))

    def __repr__(self):
        failed = sum(1 for s in self.status if s != "ok")
        return f"atc.Sweep({self.n_runs} runs, {failed} failed, draws {self.draw_names})"


def sweep(config, overrides={}, *, threads=None, runs=None, seed=None, trajectories=False, output=None,
          force=False, resume=False, allow_unstable_gains=False):
    """Runs the sweep of config's [sweep] section, as `atc sweep` does, and returns a Sweep.

    threads: worker threads (default: every core); runs, seed: override sweep.runs, sweep.seed.
    trajectories: keep every run's samples (in memory: states and channels of shape (R, N, k)).
    output: write the sweep file there instead, with `atc sweep` itself (force, resume as its
    flags; with trajectories the file is written with save = full), and read it back.
    """
    path, ini, origin, base = _config(config)
    ov = base + _overrides(overrides)
    threads = _count("threads", threads, 1, 1024, os.cpu_count() or 1)
    runs = _count("runs", runs, 1, 1_000_000_000, -1)
    seed = _count("seed", seed, 0, 9_000_000_000_000_000, -1)
    out = _check_path("output", output)
    if not out:
        d = _core.sweep(path, ini, origin, ov, bool(allow_unstable_gains), runs, seed, threads, bool(trajectories))
        return Sweep(path=None, states=d.pop("states", None), channels=d.pop("channels", None), **d)
    return _sweep_to_file(path, ini, ov, threads, runs, seed, trajectories, out, force, resume,
                          allow_unstable_gains)


def _sweep_to_file(path, ini, ov, threads, runs, seed, trajectories, out, force, resume, allow_unstable_gains):
    tmp = None
    try:
        if ini:
            tmp = tempfile.mkdtemp(prefix="atc-sweep-")
            path = os.path.join(tmp, "config.ini")
            with _builtin_open(path, "w", encoding="utf-8", errors="surrogateescape") as f:
                f.write(ini)
        words = ["--output", out, "--threads", str(threads), "--quiet", "--fail-on", "none"]
        if path:
            words += ["--config", path]
        if runs >= 0:
            words += ["--runs", str(runs)]
        if seed >= 0:
            words += ["--seed", str(seed)]
        for flag, on in (("--force", force), ("--resume", resume), ("--allow-unstable-gains", allow_unstable_gains)):
            if on:
                words.append(flag)
        if trajectories:
            ov = ov + [("output.save", "full")]
        words += [f"--{k}={v}" for k, v in ov]
        _core.command("sweep", words, "atc.sweep (Python) " + " ".join(words))
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    try:
        f = h5.open_file(out, trajectories=())
        names = f.trajectory_names if trajectories else ()
        if names:
            f = h5.open_file(out, trajectories=names)
    except h5.AtcFileError as e:
        raise ValueError(str(e)) from e
    states = channels = None
    if trajectories:
        states = {s.name: f.data[s.name] for s in f.blocks if s.name in f.data}
        channels = {s.name: f.data[s.name] for s in f.channels if s.name in f.data}
    return Sweep(runs=f.runs, figures=f.figures, figure_names=list(f.figure_names),
                 draw_names=list(f.draw_names or []),
                 draws=f.draws if f.draws is not None else np.zeros((f.n_runs, 0)), time=f.time,
                 config=f.config, controller=f.controller, states=states, channels=channels, path=out)


# ---- atc.analyze, atc.open, atc.keys


def analyze(path, *, runs=None, threads=None, audit=None):
    """`atc analyze PATH --json -`: the JSON report (docs/analyze-report.schema.json) as a dict.

    runs: a list such as "0,3,5-9" or a list of run indices; audit: re-simulate that many runs.
    """
    p = _check_path("path", path, allow_none=False)
    words = [p, "--json", "-", "--quiet", "--fail-on", "none"]
    if threads is not None:
        words += ["--threads", str(_count("threads", threads, 1, 1024, 1))]
    if audit is not None:
        words += ["--audit", str(_count("audit", audit, 1, 1_000_000_000, 1))]
    if runs is not None:
        if isinstance(runs, str):
            words += ["--runs", runs]
        else:
            words += ["--runs", ",".join(str(_count("runs", r, 0, 999_999_999, 0)) for r in runs)]
    code, out, err = _core.command("analyze", words, "atc analyze (Python)")
    return json.loads(out.decode("utf-8"))


def open(path, run=None, trajectories=()):  # noqa: A001 (atc.open, as the API names it)
    """atc.h5's reader: atc.h5.open_run(path, run) for one run, else atc.h5.open_file(path,
    trajectories). A file that is not atc's raises ValueError (an atc.h5.AtcFileError too)."""
    p = _check_path("path", path, allow_none=False)
    try:
        if run is not None:
            return h5.open_run(p, run=_count("run", run, 0, 999_999_999, 0))
        return h5.open_file(p, trajectories=trajectories)
    except h5.AtcFileError as e:
        raise FileError(str(e)) from e


def keys():
    """The configuration keys, in section order: name -> dict(default, unit, help, section,
    integer, types), types being the controller types that read the key (docs/configuration.md)."""
    return {k["name"]: k for k in _core.keys()}
