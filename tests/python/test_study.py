"""atc.study, the shared layer of the study scripts, against atc itself and SciPy.

    PYTHONPATH=build/python ATC_BINARY=build/bin/atc ATC_SOURCE_DIR=. \
        /usr/bin/python3 -m pytest -q -p no:cacheprovider tests/python/test_study.py

(ctest Python.Study sets the three.)  The INI rule is checked against atc's own reader and its
ToIni output: for several configurations, what parse_ini reads from a hand-written INI and from
the /config atc stores, given back to atc as --key=value overrides, makes atc store the same
/config again.  The grid decoding against the documented mixed-radix order of the runs; the
verdicts against atc analyze's per-run verdicts; quantile against numpy, SciPy and the
quantiles atc analyze reports; wilson against scipy.stats.binomtest.  About 5 s.
"""

import itertools
import json
import math
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from scipy import stats

import atc.h5
from atc import study

ATC = os.environ.get("ATC_BINARY", "")
SRC = os.path.abspath(os.environ.get("ATC_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", "..")))


@pytest.fixture(scope="module")
def atc_bin():
    assert ATC and os.access(ATC, os.X_OK), f"set ATC_BINARY to the built atc (got {ATC!r})"
    return ATC


def run_atc(atc_bin, args, check=True):
    p = subprocess.run([atc_bin] + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if check:
        assert p.returncode in (0, 3, 4, 5), f"atc {' '.join(args)}: exit {p.returncode}: {p.stderr}"
    return p


def stored_config(path):
    with h5py.File(path, "r") as f:
        c = f["/config"][()]
    return c.decode() if isinstance(c, bytes) else str(c)


# ---------------------------------------------------------------- the INI rule, by hand

HANDWRITTEN = "\ufeff" + (
    "# a comment line\n"
    "[robot]   # a comment after a section\n"
    "  m2   =   2.5   # comment after a value\n"
    "\tl1=1.1\r\n"
    "\n"
    "[camera]\n"
    "x0 = 110, 205      # a vector with a comma\n"
    "[actuator]\n"
    "tau_max = 80,\t40\n"
    "[controller]\n"
    "kp = 1#no blank before the comment\n"
    "gamma_k = 90 100 110 120\n"
    "[trajectory]\n"
    "center = 430   210\n"
    "[solver]\n"
    "t_final = 0.05\n"
    "[output]\n"
    "rate_hz = 100\n")


def test_ini_rule_by_hand():
    ini = study.parse_ini(HANDWRITTEN, "hand.ini")
    assert list(ini.sections) == ["robot", "camera", "actuator", "controller", "trajectory", "solver", "output"]
    assert ini.get("robot.m2") == "2.5"
    assert ini.get("robot.l1") == "1.1"                      # tab before, CR after
    assert ini.get("camera.x0") == "110, 205"
    assert ini.get("actuator.tau_max") == "80,\t40"
    assert ini.get("controller.kp") == "1"
    assert ini.get("trajectory.center") == "430   210"
    assert study.vector(ini.get("camera.x0")) == [110.0, 205.0]
    assert study.vector(ini.get("actuator.tau_max")) == [80.0, 40.0]
    assert study.vector(ini.get("trajectory.center")) == [430.0, 210.0]
    assert ini.section("controller")["gamma_k"] == "90 100 110 120"
    assert "robot.m1" not in ini and ini.get("robot.m1", "x") == "x"
    # ';' is no comment for atc, a key before any section has no prefix
    ini = study.parse_ini("a = 1 ; 2\n[s.]\nb = 3\n[t]\nc.d = 4\n")
    assert ini.flat == {"a": "1 ; 2", "s.b": "3", "t.c.d": "4"}


@pytest.mark.parametrize("text, what", [
    ("[robot]\nm1 1\n", "invalid line"),
    ("[]\n", "empty section name"),
    ("[ \t]\n", "empty section name"),
    ("[robot]\n = 2\n", "no key before"),
    ("[robot]\nm1 = 1\nm1 = 2\n", "given more than once"),
    ("[robot]\nm1 =   # nothing\n", "empty value"),
])
def test_ini_refusals_are_atc_refusals(atc_bin, tmp_path, text, what):
    with pytest.raises(study.IniError) as e:
        study.parse_ini(text, "bad.ini")
    msg = str(e.value)
    assert what in msg and msg.startswith("bad.ini") and "\n" not in msg
    ini = tmp_path / "bad.ini"
    ini.write_text(text)
    out = tmp_path / "bad.h5"
    p = run_atc(atc_bin, ["run", "-q", "--config", str(ini), "-o", str(out)], check=False)
    assert p.returncode == 2 and what in p.stderr and not out.exists(), p.stderr


@pytest.mark.parametrize("token, value", [
    ("1", 1.0), ("-2.5", -2.5), (".5", 0.5), ("5.", 5.0), ("1e-3", 1e-3), ("+3E2", 300.0),
    ("0x10", 16.0), ("0x1p-2", 0.25)])
def test_number(token, value):
    assert study.number(token) == value


@pytest.mark.parametrize("token", ["1_0", "nan", "inf", "-infinity", "abc", "1e", "", "0x"])
def test_number_refused(token):
    with pytest.raises(study.IniError):
        study.number(token)


# ---------------------------------------------------------------- the INI rule, against atc

SWEEP_GRIDS = (
    "[solver]\nt_final = 0.05\n[output]\nrate_hz = 100\nsave = summary\n"
    "[sweep]\nruns = 2\nseed = 5\n"
    "solver.method = grid bdf adams       # a word grid\n"
    "controller.kp = grid 0.5 1\n"
    "actuator.tau_max = grid 40 80        # a vector grid: one axis per element\n"
    "initial.theta_k_hat = factor uniform 0.8 1.2\n")

# (name, command, INI text or file under the source tree or None, extra overrides)
CONFIGS = [
    ("default", "run", None, {"solver.t_final": "0.05"}),
    ("handwritten", "run", HANDWRITTEN, {}),
    ("paper_setpoint", "run", "experiments/paper_setpoint.ini", {"solver.t_final": "0.05"}),
    ("friction_payload", "run", "experiments/robustness/friction_payload.ini",
     {"solver.t_final": "0.2", "robot.payload_time": "0.1"}),
    ("transpose_setpoint", "run", "experiments/compare/setpoint_transpose_jacobian_adaptive.ini",
     {"solver.t_final": "0.05"}),
    ("camera_sweep", "sweep", "experiments/robustness/camera.ini",
     {"solver.t_final": "0.05", "sweep.runs": "1"}),
    ("ratio_wedge_sweep", "sweep", "experiments/singularity/ratio_wedge.ini",
     {"solver.t_final": "0.05", "sweep.runs": "2"}),
    ("grid_sweep", "sweep", SWEEP_GRIDS, {}),
]


def atc_file(atc_bin, tmp_path, name, command, flat):
    """atc COMMAND with every key of `flat` as --key=value; the /config it stores."""
    out = tmp_path / f"{name}.h5"
    args = [command, "-q", "--force", "-o", str(out)] + [f"--{k}={v}" for k, v in flat.items()]
    if command == "sweep":
        args += ["--threads", "1"]
    run_atc(atc_bin, args)
    return stored_config(out)


@pytest.mark.parametrize("name, command, source, extra", CONFIGS, ids=[c[0] for c in CONFIGS])
def test_ini_rule_against_atc(atc_bin, tmp_path, name, command, source, extra):
    out = tmp_path / f"{name}_ref.h5"
    args = [command, "-q", "-o", str(out)] + [f"--{k}={v}" for k, v in extra.items()]
    text = None
    if source is not None:
        path = source if "\n" in source else os.path.join(SRC, source)
        if "\n" in source:
            path = tmp_path / f"{name}.ini"
            path.write_text(source)
        text = open(path, encoding="utf-8").read()
        args += ["--config", str(path)]
    if command == "sweep":
        args += ["--threads", "1"]
    run_atc(atc_bin, args)
    reference = stored_config(out)                  # atc's reading, as ToIni writes it

    # 1. what parse_ini reads from atc's own /config makes atc store it again
    parsed = study.parse_ini(reference, f"{name}:/config").flat
    assert atc_file(atc_bin, tmp_path, name + "_again", command, parsed) == reference
    # 2. what parse_ini reads from the INI as written (comments, blanks, commas) is what atc read
    if text is not None:
        flat = dict(study.parse_ini(text, name).flat)
        flat.update(extra)
        assert atc_file(atc_bin, tmp_path, name + "_written", command, flat) == reference
    # 3. every vector value reads as the numbers atc stores for it
    if text is not None:
        ours = study.parse_ini(text, name)
        for key, value in ours.flat.items():
            if key.startswith("sweep.") or key not in parsed or key in extra:
                continue
            try:
                v = study.vector(value, key)
            except study.IniError:
                continue  # a word
            stored = study.vector(parsed[key], key)
            # one number for a diagonal (gamma_d = 0.5) is stored as the diagonal
            assert v == stored or (len(v) == 1 and stored == v * len(stored)), key


# ---------------------------------------------------------------- draws and grids

@pytest.fixture(scope="module")
def grid_file(atc_bin, tmp_path_factory):
    d = tmp_path_factory.mktemp("grid")
    ini = d / "grid.ini"
    ini.write_text(SWEEP_GRIDS)
    out = d / "grid.h5"
    run_atc(atc_bin, ["sweep", "-q", "--config", str(ini), "-o", str(out), "--threads", "2"])
    return out


def test_grid_words_and_mixed_radix_order(grid_file):
    f = atc.h5.open_file(grid_file)
    d = study.SweepDraws(f)
    assert list(d.grids) == ["actuator.tau_max", "controller.kp", "solver.method"]  # key order
    assert d.grids["solver.method"].words == ["bdf", "adams"]
    assert d.grids["controller.kp"].words is None and d.grids["controller.kp"].values == [0.5, 1.0]
    assert d.swept["initial.theta_k_hat"].factor and d.swept["initial.theta_k_hat"].kind == "uniform"
    cols = list(d.grid_columns())
    assert cols == ["actuator.tau_max[0]", "actuator.tau_max[1]", "controller.kp", "solver.method"]
    # run K is at grid point K % G, mixed radix over the grid columns in key order, last fastest
    axes = [[40.0, 80.0], [40.0, 80.0], [0.5, 1.0], ["bdf", "adams"]]
    G = 16
    assert f.n_runs == 2 * G
    for K in range(f.n_runs):
        point, digits = K % G, []
        for a in reversed(axes):
            digits.append(point % len(a))
            point //= len(a)
        want = [a[i] for a, i in zip(axes, reversed(digits))]
        got = [d.decoded(c)[K] for c in cols]
        assert got == want, K
    assert d.key_values("actuator.tau_max")[4] == (40.0, 80.0)   # point 4: tau_max[1] moves every 4 runs
    assert d.key_values("controller.nope") is None
    with pytest.raises(study.StudyError):
        d.column("controller.nope")


def test_a_word_index_outside_the_grid_is_refused(grid_file, tmp_path):
    bad = tmp_path / "bad.h5"
    with open(grid_file, "rb") as src, open(bad, "wb") as dst:
        dst.write(src.read())
    with h5py.File(bad, "r+") as h:
        names = [n.decode() for n in h["/sweep/draw_names"][()]]
        h["/sweep/draws"][3, names.index("solver.method")] = 2.0
    d = study.SweepDraws(atc.h5.open_file(bad))
    with pytest.raises(study.StudyError, match="not an index into the grid's words"):
        d.decoded("solver.method")


# ---------------------------------------------------------------- verdicts

def test_verdict_rule():
    rows = [(1, 0), (1, 1), (0, 0), (0, 1), (-1, 0), (-1, 1)]
    want = ["pass", "not_judged", "fail", "fail", "not_judged", "not_judged"]
    runs = np.array(rows, dtype=[("verified", "<i4"), ("outside_theory", "<i4")])
    assert list(study.run_verdicts(runs)) == want
    old = np.array([(1,), (0,), (-1,)], dtype=[("verified", "<i4")])  # before outside_theory
    assert list(study.run_verdicts(old)) == ["pass", "fail", "not_judged"]
    # a verdict field wins over the fields it is derived from
    with_field = np.array([(1, 0, b"not_judged"), (0, 0, b"fail"), (1, 0, b"pass")],
                          dtype=[("verified", "<i4"), ("outside_theory", "<i4"), ("verdict", "S10")])
    assert list(study.run_verdicts(with_field)) == ["not_judged", "fail", "pass"]
    bad = np.array([(b"ok",)], dtype=[("verdict", "S10")])
    with pytest.raises(study.StudyError, match="not one of"):
        study.run_verdicts(bad)
    assert list(study.run_verdicts(np.zeros(2, dtype=[("status", "S4")]))) == ["not_judged"] * 2


def test_verdicts_agree_with_atc_analyze(atc_bin, tmp_path):
    # tau_max[0] = 30 N m is below the 36.3 N m gravity needs: margin fails there
    ini = tmp_path / "torque.ini"
    ini.write_text("[solver]\nt_final = 0.5\n[output]\nrate_hz = 200\n[controller]\nkp = 0.03\n"
                   "kv = 0.01\nalpha = 1\ngamma_d = 0.1\n"
                   "[sweep]\nruns = 2\nseed = 1\nactuator.tau_max = grid 30 60\n"
                   "initial.theta_k_hat = factor uniform 0.8 1.2\n")
    out = tmp_path / "torque.h5"
    run_atc(atc_bin, ["sweep", "-q", "--config", str(ini), "-o", str(out), "--threads", "2"])
    js = tmp_path / "torque.json"
    run_atc(atc_bin, ["analyze", str(out), "--json", str(js), "--threads", "2"])
    report = json.load(open(js))
    f = atc.h5.open_file(out)
    ours = study.run_verdicts(f)
    assert "fail" in set(ours)
    outside = f.field("outside_theory") if "outside_theory" in f.runs.dtype.names else np.zeros(f.n_runs)
    for r in report["runs"]:
        k = r["run"]
        if "verdict" in r:
            assert ours[k] == r["verdict"], k
        else:  # a report of schema 1: pass or not, and the theory of the run
            assert (ours[k] == "fail") == (not r["pass"]), k
            assert (ours[k] == "pass") == (r["pass"] and not outside[k]), k
    tau0 = np.array(study.SweepDraws(f).decoded("actuator.tau_max[0]"))
    assert set(ours[tau0 == 30.0]) == {"fail"}


# ---------------------------------------------------------------- quantiles, Wilson

def test_quantile_against_numpy_and_scipy():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 10, 51):
        for _ in range(20):
            v = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 4)
            for q in (0.0, 0.05, 0.25, 0.5, 0.9, 0.95, 1.0):
                got = study.quantile(v, q)
                assert got == pytest.approx(np.quantile(v, q, method="linear"), rel=1e-14, abs=1e-300)
                ref = stats.mstats.mquantiles(v, prob=[q], alphap=1, betap=1)[0]
                assert got == pytest.approx(ref, rel=1e-14, abs=1e-300)
                assert got == pytest.approx(stats.scoreatpercentile(v, 100 * q), rel=1e-14, abs=1e-300)


def test_quantile_rules():
    assert math.isnan(study.quantile([], 0.5))
    assert math.isnan(study.quantile([np.nan], 0.5))
    assert study.quantile([3.0, np.nan, 1.0], 0.5) == 2.0                 # NaN dropped
    assert study.quantile([1.0, np.inf], 0.5) == np.inf                   # never converged
    assert study.quantile([1.0, np.inf], 0.0) == 1.0
    assert study.quantile([-np.inf, 1.0], 0.5) == 1.0                     # no inf - inf
    assert study.quantile([1.0, 2.0, np.inf], 0.5) == 2.0                 # exactly on the order statistic
    # the C++ evaluation, v[i] + f (v[i+1] - v[i]), to the bit (numpy's lerp evaluates
    # v[i+1] - (1 - f) (v[i+1] - v[i]) for f >= 0.5, which can differ in the last bit)
    rng = np.random.default_rng(3)
    differs = 0
    for _ in range(200):
        v = rng.standard_normal(7)
        s = np.sort(v)
        for q in (0.05, 0.3, 0.5, 0.77, 0.95):
            pos = q * 6
            i = int(pos)
            want = float(s[i] + (pos - i) * (s[i + 1] - s[i]))
            assert study.quantile(v, q) == want
            differs += want != float(s[i + 1] - (1 - (pos - i)) * (s[i + 1] - s[i]))
    assert differs > 0  # the test tells the two evaluations apart
    m = np.array([[1.0, np.nan, 3.0, np.inf], [2.0, 5.0, np.nan, 1.0], [4.0, 4.0, np.nan, np.inf]])
    for q in (0.05, 0.5, 0.95):
        along = study.quantile_along(m, q, axis=0)
        for j in range(m.shape[1]):
            want = study.quantile(m[:, j], q)
            assert (math.isnan(want) and math.isnan(along[j])) or along[j] == want, (q, j)
    assert np.isnan(study.quantile_along(np.full((3, 2), np.nan), 0.5)).all()


def test_quantile_is_atc_analyze_to_the_bit(atc_bin, tmp_path):
    out = tmp_path / "mc.h5"
    run_atc(atc_bin, ["sweep", "-q", "-o", str(out), "--threads", "2", "--runs", "40",
                      "--config", os.path.join(SRC, "experiments/mc_initial_estimates.ini"),
                      "--solver.t_final=0.3", "--output.rate_hz=100"])
    js = tmp_path / "mc.json"
    run_atc(atc_bin, ["analyze", str(out), "--json", str(js), "--threads", "2"])
    report = json.load(open(js))
    ok = [r for r in report["runs"] if r["status"] == "ok"]
    assert len(ok) >= 5
    compared = 0
    for name, q in report["quantiles"].items():
        values = [r["figures"][name] for r in ok if name in r.get("figures", {})]
        if len(values) != len(ok) or any(v is None for v in values):
            continue
        for which, p in (("median", 0.5), ("p95", 0.95)):
            assert study.quantile(values, p) == q[which], (name, which)
            compared += 1
    assert compared >= 10
    f = atc.h5.open_file(out)
    pos = f.field("final_position_error")[np.array(f.status) == "ok"]
    assert study.quantile(pos, 0.5) == report["quantiles"]["final_position_error"]["median"]


def test_wilson_against_scipy():
    for n in (1, 2, 5, 12, 100, 1000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            if k < 0:
                continue
            for level in (0.95, 0.9, 0.99):
                ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
                lo, hi = study.wilson(k, n, level)
                assert lo == pytest.approx(ci.low, rel=1e-12, abs=1e-15), (k, n, level)
                assert hi == pytest.approx(ci.high, rel=1e-12, abs=1e-15), (k, n, level)
    assert all(math.isnan(x) for x in study.wilson(0, 0))
    assert study.Z95 == pytest.approx(stats.norm.ppf(0.975), rel=1e-15)


# ---------------------------------------------------------------- figures

def parse_figure_args(argv, time_axis=True):
    ap = study.ArgumentParser(prog="x.py")
    study.add_figure_arguments(ap, time_axis=time_axis)
    return study.figure_options(ap.parse_args(argv))


def test_figure_options():
    o = parse_figure_args([])
    assert o.formats == ("pdf", "png") and o.dpi == 300 and o.title and o.tmin is None
    o = parse_figure_args(["--format", "svg,png", "--no-title", "--tmin", "1", "--tmax", "2.5"])
    assert o.formats == ("svg", "png") and not o.title and (o.tmin, o.tmax) == (1.0, 2.5)
    mask = study.time_window(np.array([0.5, 1.0, 2.0, 2.5, 3.0]), o)
    assert list(mask) == [False, True, True, True, False]
    with pytest.raises(study.StudyError, match="--tmin"):
        parse_figure_args(["--tmin", "2", "--tmax", "2"])
    with pytest.raises(SystemExit):
        parse_figure_args(["--tmin", "1"], time_axis=False)


@pytest.mark.parametrize("argv, what", [(["--format", "jpg"], "not a figure format"),
                                        (["--dpi", "0"], "positive"),
                                        (["--tmax", "nan"], "finite")])
def test_bad_figure_options_are_one_line(argv, what, capsys):
    with pytest.raises(SystemExit) as e:
        parse_figure_args(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and what in err and err.count("\n") == 1 and err.startswith("x.py: error:")


def test_save_figure_formats_dpi_and_reproducible_bytes(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def draw():
        fig, ax = plt.subplots(figsize=(2, 1))
        ax.plot([0, 1], [0, 1])
        return fig

    o = parse_figure_args(["--format", "pdf,svg,png", "--dpi", "150"])
    first = study.save_figure(draw(), str(tmp_path), "a", o)
    assert [os.path.basename(p) for p in first] == ["a.pdf", "a.svg", "a.png"]
    data = {p: open(p, "rb").read() for p in first}
    assert data[first[0]].startswith(b"%PDF") and b"<svg" in data[first[1]]
    assert data[first[2]].startswith(b"\x89PNG")
    width, height = np.frombuffer(data[first[2]][16:24], dtype=">u4")
    assert (width, height) == (300, 150)
    again = study.save_figure(draw(), str(tmp_path), "a", o)
    for p in again:
        assert open(p, "rb").read() == data[p], p


# ---------------------------------------------------------------- the package

def test_package_is_light_and_lazy():
    code = ("import sys, atc; light = 'numpy' not in sys.modules and 'h5py' not in sys.modules; "
            "import atc.study; print(light, 'h5py' in sys.modules, atc.h5.open_file.__module__)")
    p = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, check=True)
    assert p.stdout.split() == ["True", "False", "atc.h5"]


SCRIPTS = ["plot_paper.py", "compare.py", "robustness.py", "singularity.py", "report.py",
           "work_precision.py"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_scripts_without_the_package_say_how_to_run_them(script, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, os.path.join(SRC, "analysis", script), "x.h5"], cwd=tmp_path,
                       env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.returncode == 2 and p.stdout == "", p.stderr
    assert p.stderr.count("\n") == 1 and "PYTHONPATH=build/python" in p.stderr, p.stderr
    assert p.stderr.startswith(script + ":")


def test_the_old_module_name_still_works(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import atc_h5; "
            "print(atc_h5.open_run.__module__, atc_h5.SCHEMA_V3, issubclass(atc_h5.AtcFileError, Exception))")
    p = subprocess.run([sys.executable, "-c", code, os.path.join(SRC, "analysis")], cwd=tmp_path, env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.returncode == 0 and p.stdout.split() == ["atc.h5", "atc.run/3", "True"], p.stderr
