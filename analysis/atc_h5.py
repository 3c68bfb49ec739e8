#!/usr/bin/python3
"""Reader for atc run files (HDF5, root attribute schema = "atc.run/<n>").

Layout written by the C++ code:

    /           attrs: schema, schema_version, atc_version, git_commit, ...
    /config     scalar string: the resolved INI configuration
    /time       float64 (N,)
    /parameters/theta_d (5,), /parameters/theta_k (4,)   true values
    /trajectories/<name>  float64 (R,N,k) or (R,N); NaN after a run stopped
    /runs       compound (R,): run, status, t_end, ...

Usage:

    import atc_h5
    run = atc_h5.open_run("out.h5", run=0)
    run.time, run["x"], run.theta_d, run.status, run.t_end, run.info, run.attrs

    f = atc_h5.open_file("sweep.h5", trajectories=("x", "x_d"))
    f.runs, f.status, f.n_runs, f.data["x"] (R, N, 2), f.has_trajectories

Every problem with the file (missing, unreadable, not an atc file, missing or
malformed dataset, run index out of range) raises AtcFileError with a
one-line message.
"""

import os

import h5py
import numpy as np

__all__ = ["AtcFileError", "AtcRun", "open_run", "AtcFile", "open_file",
           "TRAJECTORY_WIDTHS"]

# Known trajectory datasets and their trailing width (None = shape (R, N)).
TRAJECTORY_WIDTHS = {
    "q": 2, "qdot": 2, "x": 2, "x_hat": 2, "x_d": 2,
    "xdot": 2, "x_hat_dot": 2, "x_d_dot": 2, "tau": 2,
    "theta_d_hat": 5, "theta_k_hat": 4,
    "V": None, "Vdot": None, "det_J_hat": None,
}


class AtcFileError(Exception):
    """The file is missing, unreadable, not an atc run file, or incomplete."""


def _plain(value):
    """HDF5 attribute/field value -> plain Python (bytes decoded to str)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace").rstrip("\0")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "SO" and value.ndim == 0:
            return _plain(value[()])
        return value
    if isinstance(value, np.generic):
        return _plain(value.item())
    return value


class AtcRun:
    """One run of an atc run file, fully loaded into numpy arrays.

    Attributes:
        path      file name
        index     run index K (row of /runs, first axis of /trajectories/*)
        n_runs    R, number of runs in the file
        time      (N,) float64
        data      dict name -> array for this run: (N, k) or (N,)
        theta_d   (5,) true dynamic parameters
        theta_k   (4,) true kinematic parameters
        info      dict: this run's row of /runs (strings decoded)
        attrs     dict: root attributes (strings decoded)
        config    str or None: the /config text
    """

    def __init__(self, path, index, n_runs, time, data, theta_d, theta_k,
                 info, attrs, config):
        self.path = path
        self.index = index
        self.n_runs = n_runs
        self.time = time
        self.data = data
        self.theta_d = theta_d
        self.theta_k = theta_k
        self.info = info
        self.attrs = attrs
        self.config = config

    def __getitem__(self, name):
        try:
            return self.data[name]
        except KeyError:
            raise AtcFileError(
                f"{self.path}: missing dataset /trajectories/{name}") from None

    def __contains__(self, name):
        return name in self.data

    def require(self, *names):
        """Raise AtcFileError naming every missing trajectory dataset."""
        missing = [n for n in names if n not in self.data]
        if missing:
            listed = ", ".join(f"/trajectories/{n}" for n in missing)
            word = "dataset" if len(missing) == 1 else "datasets"
            raise AtcFileError(f"{self.path}: missing {word} {listed}")

    @property
    def status(self):
        return str(self.info.get("status", "unknown"))

    @property
    def ok(self):
        return self.status == "ok"

    @property
    def t_end(self):
        return float(self.info.get("t_end", np.nan))

    def __repr__(self):
        return (f"AtcRun({self.path!r}, run={self.index}/{self.n_runs}, "
                f"N={self.time.size}, status={self.status!r})")


def _dataset(f, path, fname):
    obj = f.get(path)
    if obj is None:
        raise AtcFileError(f"{fname}: missing dataset {path}")
    if not isinstance(obj, h5py.Dataset):
        raise AtcFileError(f"{fname}: {path} is not a dataset")
    return obj


def _float_vector(f, path, fname):
    arr = np.asarray(_dataset(f, path, fname)[()], dtype=np.float64)
    if arr.ndim != 1:
        raise AtcFileError(f"{fname}: {path} has shape {arr.shape}, "
                           "expected a vector")
    return arr


def _with_file(path, read):
    """Open the atc file `path` and return read(f, path); every problem becomes one
    AtcFileError line."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise AtcFileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise AtcFileError(f"{path}: not a regular file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise AtcFileError(f"{path}: cannot read as HDF5 ({exc})") from None
    try:
        with f:
            return read(f, path)
    except AtcFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise AtcFileError(f"{path}: read error ({exc})") from None


def _header(f, fname):
    """Root attributes, /time, the true parameters and the /runs dataset, checked."""
    attrs = {k: _plain(v) for k, v in f.attrs.items()}
    schema = attrs.get("schema")
    if not isinstance(schema, str) or not schema.startswith("atc."):
        raise AtcFileError(f"{fname}: not an atc run file "
                           f"(root attribute schema = {schema!r})")
    time = _float_vector(f, "/time", fname)
    theta_d = _float_vector(f, "/parameters/theta_d", fname)
    theta_k = _float_vector(f, "/parameters/theta_k", fname)
    runs = _dataset(f, "/runs", fname)
    if runs.dtype.names is None or runs.ndim != 1:
        raise AtcFileError(f"{fname}: /runs is not a 1-D compound dataset")
    return attrs, time, theta_d, theta_k, runs


def open_run(path, run=0):
    """Load run `run` of the atc run file `path` into an AtcRun."""
    return _with_file(path, lambda f, fname: _read(f, fname, int(run)))


def _read(f, fname, run):
    attrs, time, theta_d, theta_k, runs = _header(f, fname)
    n = time.size
    n_runs = runs.shape[0]
    if not 0 <= run < n_runs:
        raise AtcFileError(f"{fname}: run index {run} out of range "
                           f"(file has {n_runs} run(s))")
    row = runs[run]
    info = {name: _plain(row[name]) for name in runs.dtype.names}

    group = f.get("/trajectories")
    if not isinstance(group, h5py.Group):
        raise AtcFileError(f"{fname}: missing group /trajectories")
    data = {}
    for name, ds in group.items():
        if not isinstance(ds, h5py.Dataset):
            continue
        where = f"/trajectories/{name}"
        if ds.ndim < 2 or ds.shape[0] != n_runs or ds.shape[1] != n:
            raise AtcFileError(f"{fname}: {where} has shape {ds.shape}, "
                               f"expected ({n_runs}, {n}, ...)")
        width = TRAJECTORY_WIDTHS.get(name, "any")
        if width != "any":
            want = (n_runs, n) if width is None else (n_runs, n, width)
            if ds.shape != want:
                raise AtcFileError(f"{fname}: {where} has shape {ds.shape}, "
                                   f"expected {want}")
        data[name] = np.asarray(ds[run], dtype=np.float64)

    config = None
    if isinstance(f.get("/config"), h5py.Dataset):
        config = _plain(f["/config"][()])
        if not isinstance(config, str):
            config = str(config)

    return AtcRun(fname, run, n_runs, time, data, theta_d, theta_k,
                  info, attrs, config)


class AtcFile:
    """All runs of an atc file: /runs plus selected trajectories (R, N, ...).

    Attributes:
        path         file name
        attrs        dict: root attributes (strings decoded)
        time         (N,) float64
        theta_d      (5,) true dynamic parameters
        theta_k      (4,) true kinematic parameters
        runs         numpy structured array: /runs as stored (bytes undecoded)
        n_runs       R
        status       list of R str: /runs status, decoded
        draw_names   list of str or None: /sweep/draw_names
        draws        (R, D) float64 or None: /sweep/draws
        config       str or None: the /config text
        has_trajectories  True if the group /trajectories exists
        trajectory_names  names of all datasets in /trajectories
        data         dict name -> float64 array (R, N, k) or (R, N), only for
                     the names asked for that exist in the file
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def field(self, name):
        """A /runs field as an array (byte strings decoded to str)."""
        try:
            col = self.runs[name]
        except (ValueError, KeyError):
            raise AtcFileError(
                f"{self.path}: /runs has no field {name!r}") from None
        if col.dtype.kind in "SO":
            return np.array([_plain(v) for v in col], dtype=object)
        return col

    def missing(self, *names):
        """The names among `names` that are not trajectory datasets."""
        return [n for n in names if n not in self.trajectory_names]

    def __repr__(self):
        return (f"AtcFile({self.path!r}, runs={self.n_runs}, "
                f"N={self.time.size}, loaded={sorted(self.data)})")


def open_file(path, trajectories=()):
    """Load /runs and the trajectory datasets named in `trajectories` (all
    runs) of the atc file `path`; names absent from the file are skipped
    (see AtcFile.missing).  Raises AtcFileError with a one-line message."""
    return _with_file(path, lambda f, fname: _read_all(f, fname, tuple(trajectories)))


def _read_all(f, fname, names):
    attrs, time, theta_d, theta_k, runs_ds = _header(f, fname)
    n = time.size
    runs = runs_ds[()]
    n_runs = runs.shape[0]
    if "status" in runs.dtype.names:
        status = [str(_plain(v)) for v in runs["status"]]
    else:
        status = ["unknown"] * n_runs

    draw_names = draws = None
    if isinstance(f.get("/sweep/draws"), h5py.Dataset):
        draws = np.asarray(f["/sweep/draws"][()], dtype=np.float64)
        if isinstance(f.get("/sweep/draw_names"), h5py.Dataset):
            draw_names = [str(_plain(v)) for v in f["/sweep/draw_names"][()]]

    group = f.get("/trajectories")
    has_traj = isinstance(group, h5py.Group)
    traj_names = []
    data = {}
    if has_traj:
        traj_names = [k for k, v in group.items()
                      if isinstance(v, h5py.Dataset)]
        for name in names:
            if name not in traj_names:
                continue
            ds = group[name]
            where = f"/trajectories/{name}"
            width = TRAJECTORY_WIDTHS.get(name, "any")
            if width == "any":
                ok = ds.ndim >= 2 and ds.shape[:2] == (n_runs, n)
                want = f"({n_runs}, {n}, ...)"
            else:
                want = (n_runs, n) if width is None else (n_runs, n, width)
                ok = ds.shape == want
            if not ok:
                raise AtcFileError(f"{fname}: {where} has shape {ds.shape}, "
                                   f"expected {want}")
            data[name] = np.asarray(ds[()], dtype=np.float64)

    config = None
    if isinstance(f.get("/config"), h5py.Dataset):
        config = _plain(f["/config"][()])
        if not isinstance(config, str):
            config = str(config)

    return AtcFile(path=fname, attrs=attrs, time=time, theta_d=theta_d,
                   theta_k=theta_k, runs=runs, n_runs=n_runs, status=status,
                   draw_names=draw_names, draws=draws, config=config,
                   has_trajectories=has_traj, trajectory_names=traj_names,
                   data=data)
