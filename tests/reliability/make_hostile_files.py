"""Writes damaged and foreign HDF5 files for hostile_file_test.cc, from one good atc sweep file.

usage: /usr/bin/python3 make_hostile_files.py GOOD.h5 OUTDIR [--only large|budget]
       /usr/bin/python3 make_hostile_files.py --excuses UNSTABLE.h5 SETPOINT.h5 GOOD.h5 CAMERA.h5 OUTDIR
           the section "files that excuse their own run" (excuse_*, excuse_test.cc) from four
           runs of the loop with effects: UNSTABLE fails rate, margin and monotone (lambda = 60,
           friction on, within the theory), SETPOINT and GOOD pass (a set point with friction;
           the circle with friction and a payload), CAMERA is a sampled camera with latency and
           noise (outside the theory)

Every file is named after what is wrong with it. Deterministic: no randomness, no clock.
`--only large` writes only the `large_*` files (valid files of 50,000-100,000 runs, ~12 MB
each, for the memory budget tests) and `--only budget` the `budget_*` files (200,000 runs):
they take seconds to write, and only their own tests read them.
"""
import os
import re
import shutil
import sys

import h5py
import numpy as np


def fnv(data):
    """64-bit FNV-1a, as experiment::ConfigHash computes it."""
    h = 1469598103934665603
    for c in data:
        h ^= c
        h = (h * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return "%016x" % h


def config_hash(text):
    """The configuration hash of a stored /config: the text, its [sweep] runs read as 0."""
    return fnv(re.sub(r"(\[sweep\]\n)runs = \d+", r"\1runs = 0", text, count=1).encode())


def set_config(f, text):
    """Replaces /config, and sets config_hash to its hash (a consistent crafted file)."""
    del f["config"]
    f["config"] = text
    f.attrs["config_hash"] = config_hash(text)


def main():
    good, out = sys.argv[1], sys.argv[2]
    if sys.argv[3:] == ["--only", "large"]:
        large(good, out)
        return
    only_budget = sys.argv[3:] == ["--only", "budget"]
    with h5py.File(good, "r") as f:
        R, N = f["channels/x"].shape[:2]
        assert "sweep" in f, "the good file must be a sweep with drawn keys"

    def path(name):
        return os.path.join(out, name + ".h5")

    def variant(name, change):
        shutil.copyfile(good, path(name))
        with h5py.File(path(name), "a") as f:
            change(f)
    variant.path = path
    if only_budget:
        budget(variant)
        return

    def replace(dataset, value):
        def change(f):
            del f[dataset]
            f[dataset] = value
        return change

    def delete(name):
        def change(f):
            del f[name]
        return change

    def set_attr(name, value):
        def change(f):
            if name in f.attrs:
                del f.attrs[name]
            f.attrs[name] = value
        return change

    # Another layout altogether.
    with h5py.File(path("foreign_layout"), "w") as f:
        f["x"] = np.arange(10.0)
        f.create_group("data")["y"] = np.zeros((3, 3))
    with h5py.File(path("foreign_schema_only"), "w") as f:
        f.attrs["schema"] = "atc.run/1"
    with h5py.File(path("foreign_empty_hdf5"), "w") as f:
        pass
    variant("schema_other_version", set_attr("schema", "atc.run/99"))
    variant("schema_v2_layout_labelled_v1", set_attr("schema", "atc.run/1"))
    variant("schema_is_integer", set_attr("schema", 3))
    variant("schema_missing", lambda f: f.attrs.__delitem__("schema"))

    # A dataset or group missing.
    for name in ["time", "runs", "config", "parameters/theta_d", "channels/x", "channels/V",
                 "trajectories/theta_k_hat", "sweep/draws", "sweep/draw_names", "trajectories", "channels", "figures/values"]:
        variant("missing_" + name.replace("/", "_"), delete(name))

    # Datasets of the wrong shape or type.
    variant("wrong_shape_x_components", replace("channels/x", np.zeros((R, N, 3))))
    variant("wrong_shape_x_runs", replace("channels/x", np.zeros((R + 1, N, 2))))
    variant("wrong_shape_x_samples", replace("channels/x", np.zeros((R, N - 1, 2))))
    variant("wrong_shape_x_rank", replace("channels/x", np.zeros((R, N))))
    variant("wrong_shape_V_rank", replace("channels/V", np.zeros((R, N, 1))))
    variant("wrong_type_x_string", replace("channels/x", "not numbers"))
    variant("wrong_shape_time_2d", replace("time", np.zeros((2, N))))
    variant("wrong_shape_time_short", replace("time", np.zeros(N - 5)))
    variant("wrong_type_time_strings", replace("time", np.array([b"t"] * N, dtype="S1")))
    variant("wrong_shape_theta_d", replace("parameters/theta_d", np.zeros(4)))
    variant("wrong_type_runs_floats", replace("runs", np.zeros(R)))

    def runs_2d(f):
        r = f["runs"][:]
        del f["runs"]
        f["runs"] = np.stack([r, r])
    variant("wrong_shape_runs_2d", runs_2d)

    def runs_short(f):
        r = f["runs"][:]
        del f["runs"]
        f["runs"] = r[: R - 1]
    variant("wrong_shape_runs_fewer_rows", runs_short)
    variant("wrong_shape_draws_1d", replace("sweep/draws", np.zeros(R)))
    variant("wrong_shape_draws_columns", replace("sweep/draws", np.zeros((R, 5))))
    variant("wrong_shape_draw_names_2d", replace("sweep/draw_names", np.zeros((2, 2))))
    variant("wrong_type_draw_names_integers", replace("sweep/draw_names", np.array([1])))
    variant("wrong_type_config_integer", replace("config", np.int32(5)))
    variant("wrong_type_config_group", lambda f: (f.__delitem__("config"), f.create_group("config")))
    variant("wrong_type_trajectories_dataset", replace("trajectories", np.zeros(3)))
    variant("wrong_content_config_not_ini", replace("config", "this is not an INI file"))
    variant("wrong_content_config_unknown_key", replace("config", "[robot]\nmass = 3\n"))
    semantic(variant, replace)
    values(variant, replace, R, N)
    outside(variant, out, R, N)
    judged(variant, R, N)
    huge(variant)
    text(variant)
    trust(variant, R)
    attributes(variant)
    grid(variant, replace, N)


def trust(variant, R):
    """`trust_*`: what a file says about itself that the readers recompute from its /config and
    refuse when it differs (issue 22 section 7). When these tests were written merge compared
    the config_hash attribute alone and never the hash of /config, checked no run's grid values
    against its index, and no reader checked the run indices of /runs: analyze and run --from
    accepted every file below, merge all but those its run list caught."""
    def attr(name, value):
        def change(f):
            del f.attrs[name]
            f.attrs[name] = value
        return change
    variant("trust_config_hash_forged", attr("config_hash", "0123456789abcdef"))

    def other_sweep(f):  # the /config of another sweep, under the file's hash
        text = f["config"][()].decode()
        assert "controller.kp = factor uniform 0.9 1.1" in text
        del f["config"]
        f["config"] = text.replace("controller.kp = factor uniform 0.9 1.1", "controller.kp = factor uniform 0.5 2")
    variant("trust_config_of_another_sweep", other_sweep)

    def grid_config(f):  # a grid sweep's /config with its right hash, over runs drawn at random
        text = f["config"][()].decode()
        text = text.replace("controller.kp = factor uniform 0.9 1.1", "controller.kp = factor grid 0.9 1.1")
        set_config(f, re.sub(r"(\[sweep\]\n)runs = \d+", r"\1runs = 1", text))
        return text
    variant("trust_grid_values_not_those_of_the_run_index", grid_config)

    def grid_swapped(f):  # the grid's own values, each at the other run
        text = grid_config(f)
        kp = float(re.search(r"\[controller\]\n(?:.*\n)*?kp = (\S+)", text).group(1))
        f["sweep/draws"][...] = np.array([[kp * 1.1], [kp * 0.9]])
    variant("trust_grid_values_of_the_other_run", grid_swapped)

    def runs_edit(fn):
        def change(f):
            r = f["runs"][:]
            fn(r)
            f["runs"][...] = r
        return change
    variant("trust_run_index_negative", runs_edit(lambda r: r.__setitem__("run", np.array([-1, 1]))))
    variant("trust_run_index_twice", runs_edit(lambda r: r.__setitem__("run", np.array([1, 1]))))
    variant("trust_run_index_beyond_sweep_runs", runs_edit(lambda r: r.__setitem__("run", np.array([0, R]))))
    variant("trust_sweep_seed_not_that_of_config", attr("sweep_seed", np.int64(2)))

    def runs_of_config(f):  # /config (and hash) with 3 runs, sweep_runs 2
        text = f["config"][()].decode()
        set_config(f, re.sub(r"(\[sweep\]\n)runs = \d+", r"\1runs = 3", text))
    variant("trust_sweep_runs_not_those_of_config", runs_of_config)

    def shard_runs(f):  # shard 1/2 of a 4-run sweep holding runs 0 and 2 (shard 0's)
        text = f["config"][()].decode()
        set_config(f, re.sub(r"(\[sweep\]\n)runs = \d+", r"\1runs = 4", text))
        f.attrs["kind"], f.attrs["shard"], f.attrs["sweep_runs"] = "shard", "1/2", np.int64(4)
        r = f["runs"][:]
        r["run"] = np.array([0, 2])
        f["runs"][...] = r
    variant("trust_run_index_of_another_shard", shard_runs)


def attributes(variant):
    """`attr_*`: root attributes outside what atc writes (issue 22 section 8), accepted by every
    reader when these tests were written: a negative sweep_seed (read as 2^64 - 1), a shard
    9/2, a shard on a whole sweep, save = summary over stored trajectories, kind = run for a file
    of 2 runs."""
    def attrs(**values):
        def change(f):
            for name, value in values.items():
                if name in f.attrs:
                    del f.attrs[name]
                f.attrs[name] = value
        return change
    variant("attr_sweep_seed_negative", attrs(sweep_seed=np.int64(-1)))
    variant("attr_shard_9_of_2", attrs(kind="shard", shard="9/2"))
    variant("attr_shard_1_of_1", attrs(kind="shard", shard="0/1"))
    variant("attr_shard_not_a_fraction", attrs(kind="shard", shard="1/two"))
    variant("attr_shard_of_a_whole_sweep", attrs(shard="0/2"))
    variant("attr_save_summary_with_trajectories", attrs(save="summary"))
    variant("attr_kind_run_with_2_runs", attrs(kind="run"))


def grid(variant, replace, N):
    """`grid_*`: a /time that is not the output grid of /config (issue 22 section 4): the memory
    estimates count samples from /config, and a longer /time made the readers allocate what
    they never estimated."""
    variant("grid_time_longer_than_config", replace("time", np.arange(N + 10) / 100.0))
    variant("grid_time_of_another_rate", replace("time", np.arange(N) / 200.0))

    def t_final(f):
        text = f["config"][()].decode()
        assert "t_final = 0.2\n" in text
        set_config(f, text.replace("t_final = 0.2\n", "t_final = 0.4\n"))
    variant("grid_config_t_final_not_that_of_time", t_final)


def summary_rows(f, R, ratio_high):
    """Replaces the file's runs by R runs in the summary layout (no trajectories): /runs,
    /figures/values and /sweep/draws of R rows, /config, sweep_runs and config_hash to match.
    With ratio_high the rows are zeros but for their index and status (they compress ~200:1),
    otherwise real rows with their numbers varied (they compress ~5:1, as a real sweep's)."""
    for g in ["trajectories", "channels"]:
        del f[g]
    f.attrs["save"] = "summary"
    text = f["config"][()].decode()
    set_config(f, re.sub(r"(\[sweep\]\n)runs = \d+", r"\1runs = %d" % R, text).replace(
        "save = full", "save = summary"))
    f.attrs["sweep_runs"] = np.int64(R)
    rows0 = f["runs"][:]
    F = f["figures/values"].shape[1]
    del f["runs"], f["figures/values"], f["sweep/draws"]
    runs = f.create_dataset("runs", shape=(R,), dtype=rows0.dtype, chunks=(256,), compression="gzip",
                            compression_opts=9 if ratio_high else 1, shuffle=True)
    figs = f.create_dataset("figures/values", shape=(R, F), dtype="f8", chunks=(256, F), compression="gzip",
                            compression_opts=9 if ratio_high else 1, shuffle=True)
    draws = f.create_dataset("sweep/draws", shape=(R, 1), dtype="f8", chunks=(256, 1), compression="gzip",
                             compression_opts=9 if ratio_high else 1, shuffle=True)
    x = np.random.default_rng(7)  # deterministic
    for a in range(0, R, 65536):
        n = min(65536, R - a)
        r = np.zeros(n, dtype=rows0.dtype) if ratio_high else np.resize(rows0, n)
        r["run"] = np.arange(a, a + n)
        r["status"] = b"ok"
        if not ratio_high:
            for name in ["t_end", "wall_time_s", "V0", "V_end", "final_position_error", "peak_tau", "control_effort"]:
                r[name] = x.random(n)
            r["seed"] = x.integers(0, 2 ** 62, n)
            r["steps"] = x.integers(100, 100000, n)
        runs[a:a + n] = r
        figs[a:a + n] = 0.0 if ratio_high else x.random((n, F))
        draws[a:a + n] = 1.0 if ratio_high else 0.9 + 0.2 * x.random((n, 1))


def budget(variant):
    """`budget_*`: tables compressed beyond what real atc files need (issue 22 section 4). The
    readers held them to 1100:1 (deflate's own limit), so a few MB declared gigabytes that every
    reader loaded whole: the bound of /runs, /figures/values and /sweep/draws is now 64:1 (real
    files: at most 30:1, docs/reliability-io.md). Here 200,000 runs in 0.5 MB: `run --from` and
    merge accepted it."""
    variant("budget_runs_compressed_beyond_what_atc_writes", lambda f: summary_rows(f, 200000, True))


def large(good, out):
    """`large_*`: valid summary sweeps of many runs, a few MB each (issue 22 section 4).
    large_100000_runs.h5: the rows need ~70 MB, which a small ATC_MEMORY_BUDGET_MB refuses before
    they are read. large_50000_runs_chunked_by_row.h5: /figures/values and /sweep/draws in chunks
    of one row, as atc wrote them before 2026-12: read whole, libhdf5 kept ~2 KB per chunk (4.4 KB
    per run in all, 1.78 GB for 400,000 runs)."""
    def make(name, R, by_row):
        path = os.path.join(out, name + ".h5")
        shutil.copyfile(good, path)
        with h5py.File(path, "a") as f:
            summary_rows(f, R, False)
            if by_row:
                for ds in ["figures/values", "sweep/draws"]:
                    v = f[ds][...]
                    del f[ds]
                    f.create_dataset(ds, data=v, chunks=(1, v.shape[1]))
    make("large_100000_runs", 100000, False)
    make("large_50000_runs_chunked_by_row", 50000, True)


def text(variant):
    """`text_*`: /runs text fields holding terminal control sequences (clear screen, set the
    window title, a bell, a carriage return) and filling the whole field with no NUL. atc printed
    them raw on stdout, and read past the end of an unterminated field."""
    def edit(field, value):
        def change(f):
            r = f["runs"][:]
            size = r.dtype[field].itemsize
            r[field] = (value * (size // len(value) + 1))[:size]  # no NUL anywhere
            f["runs"][...] = r
        return change
    variant("text_runs_status_control_bytes", edit("status", b"\x1b[2J\x07\r"))
    variant("text_runs_message_control_bytes", edit("message", b"\x1b]0;owned\x07\x00\n"))
    variant("text_runs_failed_checks_control_bytes", edit("failed_checks", b"\x1b[31m\x7f\r"))


STRING_ATTRIBUTES = ["schema", "kind", "save", "config_hash", "shard", "command_line", "atc_version", "git_commit",
                     "sundials_version", "sundials_build", "hdf5_version", "eigen_version", "created_utc"]
INT_ATTRIBUTES = ["sweep_runs", "sweep_seed", "allow_unstable_gains"]


def values(variant, replace, R, N):
    """`value_*`: every attribute and dataset the readers read, with a value of the wrong rank,
    shape, class or size. Each once made a reader read into a one-element buffer (SIGSEGV,
    SIGABRT) or convert silently."""
    vlen = h5py.string_dtype()

    def set_attr(name, value, dtype=None):
        def change(f):
            good = f.attrs[name]
            if isinstance(good, bytes):
                good = good.decode()
            del f.attrs[name]
            v = value(good) if callable(value) else value
            if dtype is None:
                f.attrs[name] = v
            else:
                f.attrs.create(name, v, dtype=dtype)
        return change

    for name in STRING_ATTRIBUTES:
        variant("value_attr_%s_array_vlen" % name, set_attr(name, lambda g: np.array([g] * 3, dtype=object), vlen))
        variant("value_attr_%s_array_fixed" % name,
                set_attr(name, lambda g: np.array([g.encode() or b"x"] * 3)))
        variant("value_attr_%s_one_element_array" % name, set_attr(name, lambda g: np.array([g], dtype=object), vlen))
        variant("value_attr_%s_integer" % name, set_attr(name, np.int64(7)))
        variant("value_attr_%s_float" % name, set_attr(name, 4.5))
        variant("value_attr_%s_empty_dataspace" % name, set_attr(name, h5py.Empty("S10")))
    # A fixed-length string attribute as long as the schema text, without its NUL.
    variant("value_attr_schema_fixed_2d", set_attr("schema", np.array([[b"atc.run/1"] * 2] * 2)))
    variant("value_attr_command_line_2MB", set_attr("command_line", "x" * (2 << 20)))
    for name in INT_ATTRIBUTES:
        variant("value_attr_%s_array" % name, set_attr(name, np.array([2, 2, 2], dtype=np.int64)))
        variant("value_attr_%s_one_element_array" % name, set_attr(name, np.array([2], dtype=np.int64)))
        variant("value_attr_%s_float" % name, set_attr(name, 4.5))
        variant("value_attr_%s_whole_float" % name, set_attr(name, 2.0))
        variant("value_attr_%s_string" % name, set_attr(name, "2"))
        variant("value_attr_%s_2d" % name, set_attr(name, np.ones((2, 2), dtype=np.int64)))

    def config_text(f):
        return f["config"][()].decode()

    def config_as(make):
        def change(f):
            text = config_text(f)
            del f["config"]
            make(f, text)
        return change
    variant("value_config_array_vlen", config_as(lambda f, t: f.create_dataset("config", data=np.array([t] * 3, dtype=object), dtype=vlen)))
    variant("value_config_array_fixed", config_as(lambda f, t: f.create_dataset("config", data=np.array([t.encode()] * 3))))
    variant("value_config_one_element_array", config_as(lambda f, t: f.create_dataset("config", data=np.array([t], dtype=object), dtype=vlen)))
    variant("value_config_2d", config_as(lambda f, t: f.create_dataset("config", data=np.array([[t] * 2] * 2, dtype=object), dtype=vlen)))
    variant("value_config_float", config_as(lambda f, t: f.create_dataset("config", data=4.5)))
    # Declared 1 GB, stored nothing: the reader would allocate the declared size.
    variant("value_config_fixed_1GB_declared", config_as(lambda f, t: f.create_dataset("config", shape=(), dtype="S1000000000")))
    variant("value_config_empty_dataspace", config_as(lambda f, t: f.create_dataset("config", data=h5py.Empty("S10"))))

    # Numbers of another class: an integer q would be converted and judged.
    variant("value_time_integers", replace("time", np.arange(N, dtype=np.int64)))
    variant("value_time_scalar", replace("time", 0.5))
    variant("value_theta_d_integers", replace("parameters/theta_d", np.ones(5, dtype=np.int32)))
    variant("value_q_integers", replace("trajectories/q", np.zeros((R, N, 2), dtype=np.int64)))
    variant("value_V_integers", replace("channels/V", np.zeros((R, N), dtype=np.int32)))
    variant("value_draws_integers", replace("sweep/draws", np.ones((R, 1), dtype=np.int64)))
    variant("value_draw_names_fixed", replace("sweep/draw_names", np.array([b"controller.kp"])))

    def runs_field(field, dtype, fill):
        def change(f):
            r = f["runs"][:]
            names = list(r.dtype.names)
            dt = [(n, dtype if n == field else r.dtype[n]) for n in names]
            out = np.zeros(r.shape, dtype=dt)
            for n in names:
                out[n] = fill if n == field else r[n]
            del f["runs"]
            f["runs"] = out
        return change
    variant("value_runs_status_integer", runs_field("status", np.int64, 1))
    variant("value_runs_run_float", runs_field("run", np.float64, 0.5))
    variant("value_runs_seed_string", runs_field("seed", "S8", b"1"))
    variant("value_runs_t_end_string", runs_field("t_end", "S8", b"0.2"))


def judged(variant, R, N):
    """`judged_*`: valid layouts whose trajectories atc analyze must judge a failure (exit 4) or
    refuse (exit 2), never pass. `judged_perturbed` (q of run 0 off by 1 %: the logged V no
    longer matches) is the reference that fails; the others hid such a failure or had nothing
    to judge, and analyze said "passed every check" (exit 0)."""
    def edit(fn):
        def change(f):
            for name in ["q", "qdot", "theta_k_hat", "V"]:
                d = f[("channels/" if name == "V" else "trajectories/") + name]
                v = d[...]
                fn(name, v)
                d[...] = v
        return change

    def perturb(name, v):
        if name == "q":
            v[0, 2:] *= 1.01

    variant("judged_perturbed", edit(perturb))

    def nan_first(name, v):
        perturb(name, v)
        if name == "qdot":
            v[0, 0, 0] = np.nan
    variant("judged_perturbed_then_nan_at_sample_0", edit(nan_first))

    def nan_middle(name, v):
        perturb(name, v)
        if name == "qdot":
            v[0, 3, 1] = np.nan
    variant("judged_perturbed_then_nan_at_sample_3", edit(nan_middle))

    def nan_only(name, v):
        if name == "theta_k_hat":
            v[1, N // 2, 0] = np.nan
    variant("judged_ok_run_with_one_nan", edit(nan_only))

    def inf_last(name, v):
        if name == "q":
            v[1, N - 1, 0] = np.inf
    variant("judged_ok_run_with_inf_at_the_end", edit(inf_last))

    def all_nan(name, v):
        v[...] = np.nan
    variant("judged_all_nan", edit(all_nan))

    def no_runs(f):
        for group in ["trajectories", "channels"]:
            for name in list(f[group]):
                d = f[group + "/" + name][...]
                attrs = dict(f[group + "/" + name].attrs)
                del f[group + "/" + name]
                f[group + "/" + name] = d[:0]
                for k, v in attrs.items():
                    f[group + "/" + name].attrs[k] = v
        r = f["runs"][...]
        del f["runs"]
        f["runs"] = r[:0]
        d = f["sweep/draws"][...]
        del f["sweep/draws"]
        f["sweep/draws"] = d[:0]
        if "figures/values" in f:
            d = f["figures/values"][...]
            del f["figures/values"]
            f["figures/values"] = d[:0]
        # A shard of the file's sweep that holds none of its runs: everything else is consistent
        # (a whole sweep of 0 runs contradicts its /config, which the readers refuse first).
        f.attrs["kind"], f.attrs["shard"] = "shard", "0/2"
    variant("judged_no_runs", no_runs)


def huge(variant):
    """`huge_*`: small files declaring datasets far larger than they store (chunked, never
    written). analyze and merge allocated the declared size (1.6 GB for /time) before refusing."""
    def declare(name, shape, chunks, dtype="f8", like=None):
        def change(f):
            dt = f[like].dtype if like else dtype
            del f[name]
            f.create_dataset(name, shape=shape, chunks=chunks, dtype=dt, maxshape=(None,) * len(shape))
        return change
    variant("huge_time_2e8_declared", declare("time", (2 * 10 ** 8,), (1 << 16,)))
    variant("huge_time_1e7_declared", declare("time", (10 ** 7,), (1 << 16,)))
    variant("huge_runs_1e7_declared", declare("runs", (10 ** 7,), (256,), like="runs"))
    variant("huge_draws_declared", declare("sweep/draws", (10 ** 7, 1), (1 << 16, 1)))
    # A variable-length string is a 16-byte reference (length, heap collection address, object
    # index) to a global heap object. libhdf5 1.10.8 allocates and zeroes the declared length
    # before it reads the heap (1.8 GB from a 25 KB file, found by hdf5_fuzzer), and copies the
    # object's own size into that buffer: a length below the object's size writes past it.
    variant("huge_config_string_length", lambda f: None)
    patch_reference(variant.path("huge_config_string_length"), dataset="config", length=0x7FFFFFF0)
    variant("huge_config_hash_attribute_string_length", lambda f: None)
    patch_reference(variant.path("huge_config_hash_attribute_string_length"), attribute="config_hash",
                    length=0x7FFFFFF0)
    variant("huge_config_string_below_its_heap_object", lambda f: None)
    patch_reference(variant.path("huge_config_string_below_its_heap_object"), dataset="config", length=8)
    variant("huge_theta_d_declared_compressed", lambda f: (f.__delitem__("parameters/theta_d"), f.create_dataset(
        "parameters/theta_d", shape=(5,), chunks=(5,), dtype="f8", compression="gzip")))


def patch_reference(path, length, dataset=None, attribute=None):
    """Sets the declared length of the variable-length string reference of `dataset` (scalar) or
    of the root attribute `attribute`: the reference is found through the heap object holding
    the attribute's value."""
    import struct
    with h5py.File(path, "r") as f:
        if dataset is not None:
            at = f[dataset].id.get_offset()
            value = None
        else:
            at = None
            value = f.attrs[attribute]
            value = value.encode() if isinstance(value, str) else bytes(value)
    data = bytearray(open(path, "rb").read())
    if at is None:
        # Find the heap object holding `value`: collections are "GCOL", version, 3 reserved,
        # size (8); objects: index (2), references (2), reserved (4), size (8), data padded to 8.
        refs = []
        c = data.find(b"GCOL")
        while c >= 0:
            size = struct.unpack_from("<Q", data, c + 8)[0]
            o = c + 16
            while o + 16 <= c + size:
                index, _, _, n = struct.unpack_from("<HHIQ", data, o)
                if index == 0:
                    break
                if bytes(data[o + 16:o + 16 + n]) == value:
                    refs.append(struct.pack("<IQI", len(value), c, index))
                o += 16 + (n + 7) // 8 * 8
            c = data.find(b"GCOL", c + 4)
        hits = [i for r in refs for i in [data.find(r)] if i >= 0]
        assert len(hits) == 1, "the reference of attribute %s was not found once" % attribute
        at = hits[0]
    struct.pack_into("<I", data, at, length)
    with open(path, "wb") as f:
        f.write(data)


SECRET = "SECRET-PRIVATE-BYTES-7c1f"


def outside(variant, out, R, N):
    """`outside_*`: files whose objects reach other files (external storage, external links,
    virtual datasets) or other places (soft links). The readers followed them: a /config kept in
    a private file made the error line print that file's bytes, and merge copied them."""
    private_text = os.path.join(out, "private.txt")
    with open(private_text, "w") as p:
        p.write(SECRET + " is not an INI line\n[robot]\n")
    size = os.path.getsize(private_text)
    private_h5 = os.path.join(out, "private.data")
    with h5py.File(private_h5, "w") as p:
        p["config"] = "[robot]\n" + SECRET + " = 1\n"
        p["time"] = np.full(N, 0.25)
        p["q"] = np.zeros((R, N, 2))
        g = p.create_group("trajectories")
        for name in ["q", "qdot", "x", "x_hat", "x_d", "xdot", "x_hat_dot", "x_d_dot", "tau"]:
            g[name] = np.zeros((R, N, 2))
    private_bin = os.path.join(out, "private.bin")
    np.full(N, 0.125).tofile(private_bin)

    def config_external(f):
        del f["config"]
        f.create_dataset("config", shape=(1,), dtype="S%d" % size, external=[(private_text, 0, size)])
    variant("outside_config_external_storage", config_external)

    def config_external_scalar(f):
        del f["config"]
        f.create_dataset("config", shape=(), dtype="S%d" % size, external=[(private_text, 0, size)])
    variant("outside_config_external_storage_scalar", config_external_scalar)

    def time_external(f):
        del f["time"]
        f.create_dataset("time", shape=(N,), dtype="f8", external=[(private_bin, 0, N * 8)])
    variant("outside_time_external_storage", time_external)

    def link(name, target):
        def change(f):
            del f[name]
            f[name] = target
        return change
    variant("outside_config_external_link", link("config", h5py.ExternalLink(private_h5, "/config")))
    variant("outside_time_external_link", link("time", h5py.ExternalLink(private_h5, "/time")))
    variant("outside_trajectories_external_link", link("trajectories", h5py.ExternalLink(private_h5, "/trajectories")))
    variant("outside_q_external_link", link("trajectories/q", h5py.ExternalLink(private_h5, "/q")))

    def soft(name):
        def change(f):
            f.move(name, name + "_elsewhere")
            f[name] = h5py.SoftLink("/" + name + "_elsewhere")
        return change
    variant("outside_config_soft_link", soft("config"))
    variant("outside_runs_soft_link", soft("runs"))
    variant("outside_parameters_soft_link", soft("parameters"))

    def virtual(name, source, shape, missing=False):
        def change(f):
            del f[name]
            layout = h5py.VirtualLayout(shape=shape, dtype="f8")
            src = os.path.join(out, "no_such_file.h5") if missing else private_h5
            layout[...] = h5py.VirtualSource(src, source, shape=shape)
            f.create_virtual_dataset(name, layout, fillvalue=0.0)
        return change
    variant("outside_time_virtual", virtual("time", "time", (N,)))
    variant("outside_time_virtual_missing_source", virtual("time", "time", (N,), missing=True))
    variant("outside_q_virtual", virtual("trajectories/q", "q", (R, N, 2)))
    variant("outside_q_virtual_missing_source", virtual("trajectories/q", "q", (R, N, 2), missing=True))


def semantic(variant, replace):
    """Files whose layout is right but whose content is not (each was accepted by some reader
    when these tests were written)."""
    # The stored configuration parses but does not validate (a mass < 0).
    def negative_mass(f):
        text = f["config"][()].decode()
        assert "\nm1 = 1\n" in text
        del f["config"]
        f["config"] = text.replace("\nm1 = 1\n", "\nm1 = -1\n")
    variant("content_config_does_not_validate", negative_mass)
    # Draw names that are no key of the configuration.
    variant("content_draw_names_unknown_key", replace("sweep/draw_names", np.array([b"robot.zz[0]"], dtype=h5py.string_dtype())))

    # A /runs table with only two of its fields: the others would read as zeros.
    def runs_two_fields(f):
        r = f["runs"][:]
        del f["runs"]
        f["runs"] = r[["run", "status"]]
    variant("content_runs_two_fields", runs_two_fields)

    # /parameters/theta_k as a 2 x 2 matrix: the reader checks only the number of elements.
    variant("wrong_shape_theta_k_2x2", replace("parameters/theta_k", np.zeros((2, 2))))

    # Attributes outside their vocabulary, and an empty /config (which replayed the defaults).
    def attr(name, value):
        def change(f):
            del f.attrs[name]
            f.attrs[name] = value
        return change
    variant("content_kind_banana", attr("kind", "banana"))
    variant("content_save_other", attr("save", "partial"))
    variant("content_allow_unstable_gains_7", attr("allow_unstable_gains", np.int64(7)))
    variant("content_config_empty", replace("config", ""))
    variant("content_config_blank", replace("config", "  \n\n"))

    # The number of runs of the sweep, as stored, absurdly large.
    def huge_sweep(f):
        f.attrs["sweep_runs"] = 10 ** 15
    variant("content_sweep_runs_1e15", huge_sweep)


# ---- Files that excuse their own run (the verifier's section: tests/reliability/excuse_test.cc).
#
# atc analyze took the held-input blocks (`segment`, which decides the windows skipped as "across
# events", and the held values) and the /config (which decides "outside the theory") from the file
# it judged, and never checked them against the physics. Each file here changes only what a
# forger would: the labels, the declared configuration, the order of the samples; the analysis
# must fail it (exit 4, naming the check) where it used to pass some or all of it.


def excuses(unstable, setpoint, good, camera, out):
    def path(name):
        return os.path.join(out, name + ".h5")

    def variant(name, source, change):
        shutil.copyfile(source, path(name))
        with h5py.File(path(name), "a") as f:
            change(f)

    def relabel(f):
        """Every sample its own segment: every window of monotone, balance, derivative `across events`."""
        seg = f["trajectories/segment"]
        v = seg[...]
        v[:, :] = np.arange(v.shape[1])[None, :]
        seg[...] = v

    def declare(extra):
        """Adds keys to the stored /config (before its [sweep] section), e.g. a 100 kHz torque hold."""
        def change(f):
            text = f["config"][()].decode()
            at = text.find("[sweep]")
            text = text[:at] + extra + text[at:] if at >= 0 else text + extra
            del f["config"]
            f["config"] = text
        return change

    def reverse(f):
        """The samples in reverse order (V rises), every trajectory and channel alike."""
        for group in ("trajectories", "channels"):
            for name in f[group]:
                d = f[group + "/" + name]
                d[...] = d[...][:, ::-1, ...]

    hold = "[actuator]\nrate_hz = 100000\n"
    both = lambda *changes: (lambda f: [c(f) for c in changes])
    # UNSTABLE fails rate, margin and monotone; relabelled, monotone is skipped (rate and margin
    # still fail). A declared 100 kHz hold puts it outside the theory (rate, margin, monotone only
    # reported); the hold's torque changes the claimed rate, so `logged` still failed those.
    variant("excuse_segments_relabelled", unstable, relabel)
    variant("excuse_segments_relabelled_hold_declared", unstable, both(relabel, declare(hold)))
    variant("excuse_hold_declared", unstable, declare(hold))
    # A set point is time-invariant: reversed in time, every sample's V, claimed rate and V' are
    # those of the run (identity, rate, margin, logged pass), and only the windows see that V rises
    # and the states run backwards. Relabelled, those windows were all skipped: exit 0.
    variant("excuse_time_reversed", setpoint, reverse)
    variant("excuse_time_reversed_relabelled", setpoint, both(reverse, relabel))
    variant("excuse_time_reversed_relabelled_hold_declared", setpoint, both(reverse, relabel, declare(hold)))

    # Held values that are not what their events give (GOOD passes as written).
    def tau_step(f):  # the held torque changed in mid-segment (no tick: it must stay the law's torque at t = 0)
        d = f["trajectories/tau_held"]
        v = d[...]
        v[:, v.shape[1] // 2:, 0] += 1.0
        d[...] = v
    variant("excuse_tau_held_changed_mid_run", good, tau_step)

    def payload_early(f):  # the payload on from the start, though payload_time says later
        d = f["trajectories/payload_mass"]
        v = d[...]
        v[:, :] = v.max()
        d[...] = v
    variant("excuse_payload_on_before_its_time", good, payload_early)

    def segment_fraction(f):
        d = f["trajectories/segment"]
        v = d[...]
        v[:, 10] += 0.5
        d[...] = v
    variant("excuse_segment_not_a_whole_number", good, segment_fraction)

    def segment_back(f):  # after the payload event, the segment falls back to 0: no event ever
        d = f["trajectories/segment"]
        v = d[...]
        v[:, :] = 0.0
        d[...] = v
    variant("excuse_segments_hide_an_event", good, segment_back)

    # The sampled camera (outside the theory, and passing what counts there): a frame's value off
    # by a pixel at a delivery whose capture is a sample, and a /config declaring another frame rate.
    def frame_off(f):
        seg = f["trajectories/segment"][...][0]
        x = f["trajectories/x_held"]
        v = x[...]
        k = int(np.nonzero(np.diff(seg))[0][0]) + 1  # the first sample after the first delivery
        v[:, k:, 0] += 1.0
        # to the end of its segment only: constant within it, so only `held` can tell
        end = k + int(np.argmax(seg[k:] != seg[k])) if (seg[k:] != seg[k]).any() else v.shape[1]
        v[:, end:, 0] -= 1.0
        x[...] = v
    variant("excuse_frame_value_off_by_a_pixel", camera, frame_off)

    def fps(f):
        text = f["config"][()].decode()
        assert "\nfps = 60\n" in text
        del f["config"]
        f["config"] = text.replace("\nfps = 60\n", "\nfps = 30\n")
    variant("excuse_config_declares_another_frame_rate", camera, fps)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--excuses":
        excuses(*sys.argv[2:7])
    else:
        main()
