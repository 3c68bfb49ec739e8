"""Writes damaged and foreign HDF5 files for hostile_file_test.cc, from one good atc sweep file.

usage: /usr/bin/python3 make_hostile_files.py GOOD.h5 OUTDIR

Every file is named after what is wrong with it. Deterministic: no randomness, no clock.
"""
import os
import shutil
import sys

import h5py
import numpy as np


def main():
    good, out = sys.argv[1], sys.argv[2]
    with h5py.File(good, "r") as f:
        R, N = f["trajectories/x"].shape[:2]
        assert "sweep" in f, "the good file must be a sweep with drawn keys"

    def path(name):
        return os.path.join(out, name + ".h5")

    def variant(name, change):
        shutil.copyfile(good, path(name))
        with h5py.File(path(name), "a") as f:
            change(f)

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
    variant("schema_other_version", set_attr("schema", "atc.run/2"))
    variant("schema_is_integer", set_attr("schema", 3))
    variant("schema_missing", lambda f: f.attrs.__delitem__("schema"))

    # A dataset or group missing.
    for name in ["time", "runs", "config", "parameters/theta_d", "trajectories/x", "trajectories/V",
                 "trajectories/theta_k_hat", "sweep/draws", "sweep/draw_names", "trajectories"]:
        variant("missing_" + name.replace("/", "_"), delete(name))

    # Datasets of the wrong shape or type.
    variant("wrong_shape_x_components", replace("trajectories/x", np.zeros((R, N, 3))))
    variant("wrong_shape_x_runs", replace("trajectories/x", np.zeros((R + 1, N, 2))))
    variant("wrong_shape_x_samples", replace("trajectories/x", np.zeros((R, N - 1, 2))))
    variant("wrong_shape_x_rank", replace("trajectories/x", np.zeros((R, N))))
    variant("wrong_shape_V_rank", replace("trajectories/V", np.zeros((R, N, 1))))
    variant("wrong_type_x_string", replace("trajectories/x", "not numbers"))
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

    # The number of runs of the sweep, as stored, absurdly large.
    def huge_sweep(f):
        f.attrs["sweep_runs"] = 10 ** 15
    variant("content_sweep_runs_1e15", huge_sweep)


if __name__ == "__main__":
    main()
