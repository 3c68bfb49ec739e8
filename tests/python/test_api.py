"""atc's Python API (python/atc/api.py, the compiled atc._core) against the atc executable.

    PYTHONPATH=build/python ATC_BINARY=build/bin/atc ATC_SOURCE_DIR=. \
        /usr/bin/python3 -m pytest -q -p no:cacheprovider tests/python/test_api.py

(ctest Python.Api sets the three.)  What is checked:
- atc.run gives bit for bit the arrays of `atc run`'s file (time, every block and channel, the
  NaN after a stop included), for the paper's law, a comparison law, a loop with a sampled camera
  (held states) and a run that fails; atc.run(output=...) writes the same file; its verdict is the
  run object of `atc analyze --json -` on that file.
- a path, INI text and a dict give the same run.
- atc.sweep in memory: the /runs rows, draws, figures and trajectories of `atc sweep`'s file;
  atc.sweep(output=...) is that file; atc.analyze is `atc analyze --json -`; atc.open is atc.h5.
- atc.keys is the key table of `atc run --help-markdown`, with the types that read each key.
- bad input: each class of hostile input raises ValueError, with the CLI's own line where the
  CLI has the same input; nothing crashes the interpreter.
- the GIL is released while simulating.
- the notebook example of docs/python.md runs as written.
"""

import json
import math
import os
import re
import subprocess
import sys
import threading
import time

import h5py
import numpy as np
import pytest

import atc
import atc.h5

ATC = os.environ.get("ATC_BINARY", "")
SRC = os.path.abspath(os.environ.get("ATC_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", "..")))
SHORT = {"solver.t_final": 0.5}


@pytest.fixture(scope="module")
def atc_bin():
    assert ATC and os.access(ATC, os.X_OK), f"set ATC_BINARY to the built atc (got {ATC!r})"
    return ATC


def cli(atc_bin, args, cwd=None):
    return subprocess.run([atc_bin] + [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          cwd=cwd)


def words(overrides):
    return [f"--{k}={atc.api._value_text(k, v)}" for k, v in overrides.items()]


def read_file_arrays(path):
    """time, {block: array}, {channel: array} of run 0 of a file, as stored."""
    r = atc.h5.open_run(path, run=0)
    states = {s.name: r[s.name] for s in r.blocks}
    channels = {s.name: r[s.name] for s in r.channels}
    return r.time, states, channels, r


def same_bits(a, b):
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


# ---------------------------------------------------------------- atc.run against atc run

CASES = {
    "paper": ("experiments/paper_tracking.ini", {"solver.t_final": 1.0}),
    "slotine_li": ("experiments/compare/tracking_slotine_li_known_kinematics.ini", {"solver.t_final": 0.5}),
    "camera": ("experiments/robustness/camera.ini", {"solver.t_final": 0.5}),
    "fails": ("experiments/paper_tracking.ini", {"solver.t_final": 0.5, "solver.fault": "nan",
                                                 "solver.fault_time": 0.2}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_run_gives_the_arrays_of_atc_run_bit_for_bit(atc_bin, tmp_path, case):
    ini, ov = CASES[case]
    ov = {**ov, "output.save": "full"}  # the study configurations keep only the table
    path = os.path.join(SRC, ini)
    out = tmp_path / "cli.h5"
    p = cli(atc_bin, ["run", "-q", "--config", path, "-o", out] + words(ov))
    assert p.returncode in (0, 3, 4, 5), p.stderr
    t, states, channels, stored = read_file_arrays(out)
    r = atc.run(path, ov)
    assert r.exit_code == p.returncode
    assert same_bits(r.time, t)
    assert set(r.states) == set(states) and set(r.channels) == set(channels)
    for name in states:
        assert same_bits(r.states[name], states[name]), f"block {name} differs"
    for name in channels:
        assert same_bits(r.channels[name], channels[name]), f"channel {name} differs"
    assert r.status == stored.status
    assert r.figures.keys() == stored.figures.keys()
    for k, v in stored.figures.items():
        assert same_bits(r.figures[k], v), k
    if case == "fails":
        assert r.status != "ok" and np.isnan(r.states["q"][-1]).all()
    # output=: the file atc run writes, the same way (only the command line differs)
    mine = tmp_path / "py.h5"
    r2 = atc.run(path, ov, output=mine)
    t2, states2, channels2, _ = read_file_arrays(mine)
    for name in states:
        assert same_bits(states2[name], states[name])
    for name in channels:
        assert same_bits(channels2[name], channels[name])
    with h5py.File(out, "r") as a, h5py.File(mine, "r") as b:
        ra, rb = a["/runs"][()], b["/runs"][()]
        for field in ra.dtype.names:
            if field != "wall_time_s":
                assert ra[field].tobytes() == rb[field].tobytes(), field
        assert a["/config"][()] == b["/config"][()]
    assert r2.path == str(mine)


@pytest.mark.parametrize("case", ["paper", "camera", "fails"])
def test_verdict_is_the_run_object_of_atc_analyze(atc_bin, tmp_path, case):
    ini, ov = CASES[case]
    ov = {**ov, "output.save": "full"}
    path = os.path.join(SRC, ini)
    out = tmp_path / "run.h5"
    r = atc.run(path, ov, output=out)
    p = cli(atc_bin, ["analyze", out, "--json", "-"])
    report = json.loads(p.stdout)  # --json -: stdout is the JSON alone
    assert b"atc analyze:" in p.stderr  # and the text report went to stderr
    expected = report["runs"][0]
    assert r.verdict == expected
    assert r.verdict["verdict"] in ("pass", "fail", "not_judged")
    if case == "camera":
        assert r.verdict["verdict"] == "not_judged" and r.verdict["theory"] == "outside"
    a = atc.analyze(out)
    assert {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in report.items() if k != "seconds"}


def test_path_text_and_dict_give_the_same_run():
    text = "[solver]\nt_final = 0.3\n[controller]\nkp = 0.001  # the paper's value\n"
    a = atc.run(text)
    b = atc.run({"solver.t_final": 0.3, "controller.kp": 0.001})
    c = atc.run(None, {"solver.t_final": "0.3", "controller.kp": "0.001"})
    for x in (b, c):
        assert same_bits(a.states["q"], x.states["q"])
        assert same_bits(a.channels["x"], x.channels["x"])
    assert a.config == b.config
    d = atc.run(text, {"solver.t_final": 0.2})  # overrides after the config
    assert d.time[-1] == pytest.approx(0.2)


def ini_value(ini, section, key):
    current = None
    for line in ini.splitlines():
        line = line.split("#", 1)[0].strip()
        if line.startswith("["):
            current = line.strip("[]")
        elif "=" in line and current == section:
            k, v = (w.strip() for w in line.split("=", 1))
            if k == key:
                return v
    raise KeyError(f"{section}.{key}")


def test_values_are_written_exactly():
    # A float is passed as the shortest text that reads back as the same double: nothing rounded.
    rtol, m2 = 1e-7 / 3, np.float64(2.0) / 3
    r = atc.run({"solver.t_final": 0.1, "solver.rtol": rtol, "robot.m2": m2, "initial.q": np.array([0.7, -0.7])})
    assert float(ini_value(r.config, "solver", "rtol")) == rtol
    assert float(ini_value(r.config, "robot", "m2")) == m2
    assert [float(v) for v in re.split(r"[ ,]+", ini_value(r.config, "initial", "q"))] == [0.7, -0.7]
    assert atc.run({"solver.t_final": 0.1, "output.verify": False}).verdict is None
    assert atc.run({"solver.t_final": 0.1, "output.verify": np.bool_(True)}).verdict is not None


# ---------------------------------------------------------------- sweeps

SWEEP = os.path.join("experiments", "mc_initial_estimates.ini")
SWEEP_OV = {"solver.t_final": 0.3, "sweep.runs": 4}


def test_sweep_in_memory_is_the_file_of_atc_sweep(atc_bin, tmp_path):
    path = os.path.join(SRC, SWEEP)
    out = tmp_path / "cli.h5"
    p = cli(atc_bin, ["sweep", "-q", "--config", path, "-o", out, "--threads", 2, "--output.save=full"] + words(SWEEP_OV))
    assert p.returncode in (0, 3, 4, 5), p.stderr
    s = atc.sweep(path, SWEEP_OV, threads=2, trajectories=True)
    f = atc.h5.open_file(out, trajectories=[b.name for b in atc.h5.open_file(out).blocks] + ["x", "tau"])
    assert s.n_runs == f.n_runs == 4
    assert s.runs.dtype.names == f.runs.dtype.names
    for field in f.runs.dtype.names:
        if field != "wall_time_s":
            assert s.runs[field].tobytes() == f.runs[field].tobytes(), field
    assert s.draw_names == list(f.draw_names)
    assert same_bits(s.draws, f.draws) and same_bits(s.figures, f.figures)
    for name in ("q", "theta_k_hat"):
        assert same_bits(s.states[name], f.data[name]), name
    for name in ("x", "tau"):
        assert same_bits(s.channels[name], f.data[name]), name
    # without trajectories: the same table, no samples
    s2 = atc.sweep(path, SWEEP_OV, threads=1)
    assert s2.states is None and s2.runs["run"].tolist() == [0, 1, 2, 3]
    assert s2.runs["final_position_error"].tobytes() == s.runs["final_position_error"].tobytes()
    # into a file, with atc sweep itself
    mine = tmp_path / "py.h5"
    s3 = atc.sweep(path, SWEEP_OV, threads=2, output=mine, trajectories=True)
    assert s3.path == str(mine) and os.path.exists(mine)
    for field in f.runs.dtype.names:
        if field != "wall_time_s":
            assert s3.runs[field].tobytes() == f.runs[field].tobytes(), field
    assert same_bits(s3.states["q"], f.data["q"])
    with pytest.raises(ValueError, match="exists"):  # never overwritten silently
        atc.sweep(path, SWEEP_OV, output=mine)


def test_a_sweep_records_failed_runs_as_results():
    s = atc.sweep(os.path.join(SRC, SWEEP), {**SWEEP_OV, "solver.fault": "throw", "solver.fault_time": 0.1})
    assert set(s.status) == {"internal_error"} and s.n_runs == 4


# ---------------------------------------------------------------- analyze, open, keys


def test_open_is_the_reader_of_atc_h5(tmp_path):
    out = tmp_path / "r.h5"
    atc.run({"solver.t_final": 0.2}, output=out)
    f = atc.open(out)
    assert isinstance(f, atc.h5.AtcFile) and f.n_runs == 1
    r = atc.open(out, run=0)
    assert isinstance(r, atc.h5.AtcRun) and r.status == "ok"


def test_keys_are_the_table_of_help_markdown(atc_bin):
    md = cli(atc_bin, ["run", "--help-markdown"]).stdout.decode()
    rows = re.findall(r"^\| `([A-Za-z_0-9]+\.[A-Za-z_0-9.]+)` \| (.*?) \| (.*?) \| ", md, re.M)
    keys = atc.keys()
    assert [n for n, _, _ in rows] == list(keys)
    for name, default, unit in rows:
        k = keys[name]
        assert ("(empty)" if k["default"] == "" else f"`{k['default']}`") == default.replace("\\|", "|"), name
        assert k["unit"] == unit, name
    assert "yih_wu_2020" in keys["robot.m1"]["types"] and len(keys["robot.m1"]["types"]) >= 4
    # a [controller] key is read by the types that list it in `atc run --help`
    help_text = cli(atc_bin, ["run", "--help"]).stdout.decode()
    listed = {}
    for m in re.finditer(r"^  ([a-z_0-9]+)(?: \(default\))?\n      .*\n      keys: (.*)$", help_text, re.M):
        listed[m.group(1)] = {w.strip() for w in m.group(2).split(",")}
    assert listed
    every = {"controller.type", "controller.allow_unstable_gains", "controller.mutation"}
    for name in every:
        assert sorted(keys[name]["types"]) == sorted(listed), name
    for name, k in keys.items():
        if name.startswith("controller.") and name not in every:
            short = name[len("controller."):]
            expected = sorted(t for t, ks in listed.items() if short in ks or name in ks)
            assert sorted(k["types"]) == expected, name


# ---------------------------------------------------------------- bad input

# The same input to the CLI (as --key=value) and to atc.run: the same one line.
CLI_SAME = {
    "unknown key": {"robot.mass": 1},
    "unknown section": {"gripper.force": 1},
    "NaN": {"robot.m1": float("nan")},
    "infinity": {"robot.l2": float("inf")},
    "text for a number": {"controller.kp": "heavy"},
    "wrong vector length": {"initial.q": [1, 2, 3]},
    "negative": {"solver.rtol": -1e-6},
    "huge sizes": {"solver.t_final": 1e12, "output.rate_hz": 1e6},
    "huge integer": {"solver.max_steps": 10 ** 30},
    "a swept key that is not one": {"sweep.robot.nothing": "uniform 0 1"},
}


@pytest.mark.parametrize("case", sorted(CLI_SAME))
def test_bad_input_raises_the_cli_line(atc_bin, tmp_path, case):
    ov = CLI_SAME[case]
    p = cli(atc_bin, ["run", "-o", tmp_path / "x.h5"] + words(ov))
    assert p.returncode == 2, (case, p.stdout, p.stderr)
    line = p.stderr.decode().strip()
    assert line.startswith("atc: error: ") and "\n" not in line
    with pytest.raises(ValueError) as e:
        atc.run(ov)
    assert str(e.value) == line[len("atc: error: "):]
    assert not os.listdir(tmp_path)


def test_bad_files_raise_the_cli_line(atc_bin, tmp_path):
    folder = tmp_path / "folder"
    folder.mkdir()
    text = tmp_path / "notes.txt"
    text.write_text("not an HDF5 file\n")
    missing = tmp_path / "missing.ini"
    for config in (missing, folder):  # --config that is no file
        p = cli(atc_bin, ["run", "-o", tmp_path / "x.h5", "--config", config])
        assert p.returncode == 2
        with pytest.raises(ValueError) as e:
            atc.run(str(config))
        assert str(e.value) == p.stderr.decode().strip()[len("atc: error: "):]
    for path in (text, folder, missing):  # files that are not atc's
        p = cli(atc_bin, ["analyze", path])
        assert p.returncode == 2
        with pytest.raises(ValueError) as e:
            atc.analyze(path)
        assert str(e.value) == p.stderr.decode().strip()[len("atc: error: "):]
        with pytest.raises(ValueError):
            atc.open(path)
    with pytest.raises(ValueError, match="exists"):  # an output is never replaced without force
        atc.run({"solver.t_final": 0.1}, output=text)
    assert text.read_text() == "not an HDF5 file\n"
    with pytest.raises(ValueError):
        atc.run({"solver.t_final": 0.1}, output=folder)
    bad_ini = "[robot]\nm1 = 1\nthis is no line\n"
    with pytest.raises(ValueError, match=r"<config text>:3"):
        atc.run(bad_ini)


WRONG_TYPES = [
    ("config", 42), ("config", b"[robot]\n"), ("config", ["solver.t_final"]), ("config", 3.5),
    ("value", None), ("value", {"a": 1}), ("value", object()), ("value", [[1, 2], [3, 4]]),
    ("value", [None]), ("value", b"1"), ("key", 1), ("key", None), ("overrides", 5), ("overrides", "t_final=1"),
]


@pytest.mark.parametrize("kind,value", WRONG_TYPES, ids=[f"{k}-{type(v).__name__}" for k, v in WRONG_TYPES])
def test_wrong_types_raise_value_error(kind, value):
    with pytest.raises(ValueError):
        if kind == "config":
            atc.run(value)
        elif kind == "value":
            atc.run({"solver.t_final": value})
        elif kind == "key":
            atc.run({value: 1})
        else:
            atc.run(None, value)


@pytest.mark.parametrize("kw", [{"threads": 0}, {"threads": 10 ** 6}, {"threads": True}, {"threads": 1.5},
                                {"runs": 0}, {"runs": -1}, {"runs": 10 ** 12}, {"seed": -1}, {"seed": "x"},
                                {"output": 3}, {"output": ""}])
def test_sweep_arguments_out_of_range_raise_value_error(kw):
    with pytest.raises(ValueError):
        atc.sweep(os.path.join(SRC, SWEEP), SWEEP_OV, **kw)


def test_huge_sweeps_in_memory_are_refused_before_they_start():
    t0 = time.monotonic()
    with pytest.raises(ValueError, match="memory budget"):
        atc.sweep(os.path.join(SRC, SWEEP), {"sweep.runs": 100_000_000, "solver.t_final": 10}, trajectories=True)
    assert time.monotonic() - t0 < 5


def test_a_sweep_without_runs_is_refused_as_atc_sweep_refuses_it(atc_bin, tmp_path):
    p = cli(atc_bin, ["sweep", "-o", tmp_path / "x.h5"])
    with pytest.raises(ValueError) as e:
        atc.sweep(None)
    assert str(e.value) == p.stderr.decode().strip()[len("atc: error: "):]


# ---------------------------------------------------------------- the GIL


def test_the_gil_is_released_while_simulating():
    ticks = []
    done = threading.Event()

    def count():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    try:
        time.sleep(0.01)
        start = time.perf_counter()
        r = atc.run({"solver.t_final": 60.0})
        end = time.perf_counter()
    finally:
        done.set()
        t.join()
    during = [x for x in ticks if start < x < end]
    # The counter ticks about every ms while atc simulates; with the GIL held it would not run at
    # all (it did not: 0 or 1 ticks, with the release removed from atc._core's run).
    assert end - start > 0.05, f"the run took {end - start:.3f} s: too short to tell"
    assert len(during) >= max(10, 0.05 * (end - start) / 0.001), (len(during), end - start)
    assert r.ok


# ---------------------------------------------------------------- the notebook example


def example_lines():
    with open(os.path.join(SRC, "docs", "python.md"), encoding="utf-8") as f:
        text = f.read()
    m = re.search(r"<!-- notebook example: begin -->\n```python\n(.*?)```\n<!-- notebook example: end -->", text, re.S)
    assert m, "docs/python.md has no notebook example between its markers"
    return m.group(1)


def readme_example():
    with open(os.path.join(SRC, "README.md"), encoding="utf-8") as f:
        text = f.read()
    m = re.search(r"a notebook in five lines:\n\n```python\n(.*?)```", text, re.S)
    assert m, "README.md has no five-line notebook example"
    return m.group(1)


def test_the_readme_example_is_the_documented_one():
    assert readme_example() == example_lines()


def test_the_notebook_example_runs_as_written(tmp_path):
    code = example_lines()
    assert len(code.strip().splitlines()) == 5
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(atc.__file__))))
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert re.match(r"^ok pass \S+", p.stdout), p.stdout
    assert (tmp_path / "e_x.png").stat().st_size > 1000


# ---------------------------------------------------------------- Ctrl-C

INTERRUPTED = r"""
import os, signal, threading, time
import atc
atc.keys()  # the package imported (h5py too) before the signal comes
def later():
    time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGINT)
for what in ("sweep", "run"):
    threading.Thread(target=later).start()
    t0 = time.monotonic()
    try:
        if what == "sweep":
            atc.sweep(None, {"sweep.runs": 100000, "solver.t_final": 10,
                             "sweep.initial.theta_k_hat": "factor uniform 0.5 1.5"}, threads=1)
        else:
            atc.run({"solver.t_final": 100000, "output.rate_hz": 1})
        print(what, "not interrupted")
    except KeyboardInterrupt:
        print(what, "interrupted after %.1f s" % (time.monotonic() - t0))
print("alive")
"""


def test_ctrl_c_interrupts_a_run_or_sweep_in_memory():
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(atc.__file__))))
    p = subprocess.run([sys.executable, "-c", INTERRUPTED], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[-1] == "alive", p.stdout
    for what, line in zip(("sweep", "run"), lines):
        m = re.match(rf"{what} interrupted after ([0-9.]+) s", line)
        assert m and float(m.group(1)) < 10, p.stdout
