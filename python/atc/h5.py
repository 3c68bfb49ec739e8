"""Reader for atc run files (HDF5, root attribute schema = "atc.run/4", "atc.run/3", "atc.run/2"
or "atc.run/1"; atc.run/3 and /4 have the layout of atc.run/2).

The layout written by the C++ code (include/atc/io/hdf5_file.h), field by field,
and the older schemas are described once, in docs/hdf5-schema.md.  Everything
that depends on the controller is named in the file itself; files of schema
atc.run/1 (before controller.type; always yih_wu_2020) are mapped to the same
view as atc.run/2 and /3.

Usage (PYTHONPATH=build/python, where `cmake --build build` stages the package):

    import atc.h5
    run = atc.h5.open_run("out.h5", run=0)
    run.controller, run.schema_version, run.block_names, run.channel_names
    run.time, run["x"], run["theta_d_hat"], run.theta_d, run.figures["final_e_x"]
    run.status, run.t_end, run.info (row of /runs), run.attrs, run.config

    f = atc.h5.open_file("sweep.h5", trajectories=("x", "x_d"))
    f.runs, f.status, f.n_runs, f.data["x"] (R, N, 2), f.has_trajectories,
    f.field("final_position_error"), f.figure("pe_index"), f.figures (R, F)

`blocks` and `channels` are lists of Series(name, size, unit, scale, path) in
file order; `path` is the dataset they are read from.  analysis/atc_h5.py
re-exports this module under its old name.

Every problem with the file (missing, unreadable, not an atc file, missing or
malformed dataset, run index out of range) raises AtcFileError with a
one-line message naming the file and the object.
"""

import collections
import os

import h5py
import numpy as np

__all__ = ["AtcFileError", "AtcRun", "open_run", "AtcFile", "open_file",
           "Series", "SCHEMA_V1", "SCHEMA_V2", "SCHEMA_V3", "SCHEMA_V4"]

SCHEMA_V1 = "atc.run/1"
SCHEMA_V2 = "atc.run/2"
# atc.run/3 (issue 12, effects) is atc.run/2 with more /runs fields
# (outside_theory) and figures: the same layout, read the same way.
SCHEMA_V3 = "atc.run/3"
# atc.run/4 (integration methods) is atc.run/3 with the /runs field `method` (the
# method that ran: bdf, adams, erk or dirk).
SCHEMA_V4 = "atc.run/4"

Series = collections.namedtuple("Series", "name size unit scale path")
Series.__doc__ = ("One state block or channel: name, components k, unit, "
                  "scale, and the HDF5 dataset it is stored in.")

# atc.run/1 files do not name their layout; it was fixed by that schema (and
# by its only controller, yih_wu_2020).  The same table is in
# src/io/hdf5_support.cc (V1Layout, V1Figures).
_V1_BLOCKS = (("q", 2), ("qdot", 2), ("x_hat", 2), ("theta_d_hat", 5),
              ("theta_k_hat", 4))
_V1_CHANNELS = (("x", "x", 2), ("x_d", "x_d", 2), ("xdot", "xdot", 2),
                ("x_d_dot", "x_d_dot", 2), ("tau", "tau", 2), ("V", "V", 1),
                ("V_rate_claimed", "Vdot", 1), ("x_hat_dot", "x_hat_dot", 2),
                ("det_J_hat", "det_J_hat", 1))
_V1_FIGURES = ("final_e_x", "final_e_v", "final_x_tilde",
               "final_theta_k_rel_error", "final_theta_d_rel_error",
               "min_det_ratio", "pe_index")
_V1_CONTROLLER = "yih_wu_2020"
# /runs columns renamed in atc.run/2: new name -> atc.run/1 name.
_V1_RUNS_RENAMED = {"max_V_rate_claimed": "max_Vdot"}
# Names a caller may still use from atc.run/1 days: old -> current.
_RENAMED = {"Vdot": "V_rate_claimed"}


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


def _strings(value, fname, where):
    """A 1-D list of strings (attribute or dataset value) -> list of str."""
    arr = np.asarray(value)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.dtype.kind not in "SOU":
        raise AtcFileError(f"{fname}: {where} must be a list of strings")
    out = [_plain(v) for v in arr]
    if not all(isinstance(v, str) for v in out):
        raise AtcFileError(f"{fname}: {where} must be a list of strings")
    return out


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


class _Layout:
    """What the file declares: schema, controller, blocks, channels, figures."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def series(self):
        return list(self.blocks) + list(self.channels)

    def lookup(self, name):
        for s in self.series:
            if s.name == name:
                return s
        return None

    def missing_message(self, name):
        """One line for a block or channel `name` the file does not hold."""
        if not self.has_trajectories:
            return (f"{self.path}: no block or channel {name!r}: the file holds "
                    f"no trajectories (save = {self.save})")
        hint = ""
        if name in _RENAMED:
            hint = f" ({name} is called {_RENAMED[name]} since {SCHEMA_V2})"
        return (f"{self.path}: controller {self.controller} has no block or "
                f"channel {name!r}{hint} (blocks: "
                f"{' '.join(s.name for s in self.blocks)}; channels: "
                f"{' '.join(s.name for s in self.channels)})")


def _series_shape_ok(ds, n_runs, n, size):
    if size == 1:
        return ds.shape in ((n_runs, n), (n_runs, n, 1))
    return ds.shape == (n_runs, n, size)


def _want(n_runs, n, size):
    return (n_runs, n) if size == 1 else (n_runs, n, size)


def _layout(f, fname, attrs, n_runs, n):
    """Read and check the declarations of the file (not the sample data)."""
    schema = attrs.get("schema")
    if schema == SCHEMA_V1:
        version = 1
    elif schema == SCHEMA_V2:
        version = 2
    elif schema == SCHEMA_V3:
        version = 3
    elif schema == SCHEMA_V4:
        version = 4
    elif isinstance(schema, str) and schema.startswith("atc."):
        raise AtcFileError(f"{fname}: schema is {schema!r}, expected {SCHEMA_V4!r}, "
                           f"{SCHEMA_V3!r}, {SCHEMA_V2!r} or {SCHEMA_V1!r}")
    else:
        raise AtcFileError(f"{fname}: not an atc run file "
                           f"(root attribute schema = {schema!r})")
    save = str(attrs.get("save", "full"))

    if version == 1:
        controller = _V1_CONTROLLER
    else:
        controller = attrs.get("controller")
        if not isinstance(controller, str) or not controller:
            raise AtcFileError(f"{fname}: missing root attribute 'controller'")

    group = f.get("/trajectories")
    has_traj = isinstance(group, h5py.Group)
    if group is not None and not has_traj:
        raise AtcFileError(f"{fname}: /trajectories is not a group")
    if save == "full" and not has_traj:
        raise AtcFileError(f"{fname}: missing group /trajectories (save = full)")

    blocks, channels = [], []
    if has_traj and version == 1:
        for name, size in _V1_BLOCKS:
            blocks.append(Series(name, size, "", 1.0, f"/trajectories/{name}"))
        for name, stored, size in _V1_CHANNELS:
            channels.append(Series(name, size, "", 1.0,
                                   f"/trajectories/{stored}"))
    elif has_traj:
        for gname, out in (("trajectories", blocks), ("channels", channels)):
            g = f.get(f"/{gname}")
            if not isinstance(g, h5py.Group):
                raise AtcFileError(f"{fname}: missing group /{gname}")
            if "names" not in g.attrs:
                raise AtcFileError(f"{fname}: /{gname} has no attribute 'names'")
            names = _strings(g.attrs["names"], fname, f"attribute /{gname}/names")
            for name in names:
                if not name or "/" in name or name in (".", ".."):
                    raise AtcFileError(f"{fname}: /{gname} names a dataset "
                                       f"{name!r}")
                if any(s.name == name for s in blocks + channels):
                    raise AtcFileError(f"{fname}: /{gname} names {name!r} "
                                       "twice (or also as a block)")
                where = f"/{gname}/{name}"
                ds = _dataset(f, where, fname)
                size = ds.shape[2] if ds.ndim == 3 else 1
                unit = _plain(ds.attrs.get("unit", ""))
                scale = _plain(ds.attrs.get("scale", 1.0))
                try:
                    scale = float(scale)
                except (TypeError, ValueError):
                    raise AtcFileError(f"{fname}: {where} attribute scale = "
                                       f"{scale!r} is not a number") from None
                out.append(Series(name, int(size), str(unit), scale, where))

    # Every declared dataset must exist with shape (R, N[, k]).
    for s in blocks + channels:
        ds = _dataset(f, s.path, fname)
        if not _series_shape_ok(ds, n_runs, n, s.size):
            raise AtcFileError(f"{fname}: {s.path} has shape {ds.shape}, "
                               f"expected {_want(n_runs, n, s.size)}")

    runs_names = f["/runs"].dtype.names
    if version == 1:
        figure_names = list(_V1_FIGURES)
        absent = [c for c in figure_names if c not in runs_names]
        if absent:
            raise AtcFileError(f"{fname}: /runs has no field {absent[0]!r} "
                               f"(an {SCHEMA_V1} file keeps the figures there)")
    else:
        figure_names = []
        fig = f.get("/figures")
        if fig is not None:
            if not isinstance(fig, h5py.Group):
                raise AtcFileError(f"{fname}: /figures is not a group")
            figure_names = _strings(_dataset(f, "/figures/names", fname)[()],
                                    fname, "/figures/names")
            if len(set(figure_names)) != len(figure_names):
                raise AtcFileError(f"{fname}: /figures/names lists a name twice")
            if figure_names:
                ds = _dataset(f, "/figures/values", fname)
                want = (n_runs, len(figure_names))
                if ds.shape != want:
                    raise AtcFileError(f"{fname}: /figures/values has shape "
                                       f"{ds.shape}, expected {want}")

    return _Layout(path=fname, version=version, schema=schema,
                   controller=controller, save=save, has_trajectories=has_traj,
                   blocks=blocks, channels=channels, figure_names=figure_names)


def _figures(f, layout, rows):
    """(R', F) float64 figures of the /runs rows `rows` (a slice or index)."""
    F = len(layout.figure_names)
    if layout.version == 1:
        runs = f["/runs"]
        sel = runs[rows]
        cols = [np.asarray(sel[c], dtype=np.float64).reshape(-1)
                for c in layout.figure_names]
        return np.column_stack(cols) if cols else np.zeros((np.size(sel), 0))
    if F == 0:
        n = f["/runs"][rows].size
        return np.zeros((n, 0))
    vals = np.asarray(f["/figures/values"][rows], dtype=np.float64)
    return vals.reshape(-1, F)


def _header(f, fname):
    """Root attributes, /time, the true parameters and the /runs dataset, checked."""
    attrs = {k: _plain(v) for k, v in f.attrs.items()}
    schema = attrs.get("schema")
    if not isinstance(schema, str) or not schema.startswith("atc."):
        raise AtcFileError(f"{fname}: not an atc run file "
                           f"(root attribute schema = {schema!r})")
    time = _float_vector(f, "/time", fname)
    params = {}
    pg = f.get("/parameters")
    if isinstance(pg, h5py.Group):
        for name, obj in pg.items():
            if isinstance(obj, h5py.Dataset):
                params[name] = _float_vector(f, f"/parameters/{name}", fname)
    for name in ("theta_d", "theta_k"):
        if name not in params:
            params[name] = _float_vector(f, f"/parameters/{name}", fname)
    runs = _dataset(f, "/runs", fname)
    if runs.dtype.names is None or runs.ndim != 1:
        raise AtcFileError(f"{fname}: /runs is not a 1-D compound dataset")
    return attrs, time, params, runs


def _config(f):
    if isinstance(f.get("/config"), h5py.Dataset):
        config = _plain(f["/config"][()])
        return config if isinstance(config, str) else str(config)
    return None


def _draws(f, fname, n_runs):
    draw_names = draws = None
    if f.get("/sweep") is not None:
        draw_names = _strings(_dataset(f, "/sweep/draw_names", fname)[()],
                              fname, "/sweep/draw_names")
        ds = _dataset(f, "/sweep/draws", fname)
        want = (n_runs, len(draw_names))
        if ds.shape != want:
            raise AtcFileError(f"{fname}: /sweep/draws has shape {ds.shape}, "
                               f"expected {want}")
        draws = np.asarray(ds[()], dtype=np.float64).reshape(want)
    return draw_names, draws


class _Declared:
    """Accessors shared by AtcRun and AtcFile (need self.layout)."""

    @property
    def controller(self):
        return self.layout.controller

    @property
    def schema_version(self):
        return self.layout.version

    @property
    def blocks(self):
        """State blocks in state order: list of Series (name, size, ...)."""
        return list(self.layout.blocks)

    @property
    def channels(self):
        """Channels in file order: list of Series (name, size, ...)."""
        return list(self.layout.channels)

    @property
    def block_names(self):
        return [s.name for s in self.layout.blocks]

    @property
    def channel_names(self):
        return [s.name for s in self.layout.channels]

    @property
    def figure_names(self):
        return list(self.layout.figure_names)

    @property
    def has_trajectories(self):
        return self.layout.has_trajectories

    @property
    def trajectory_names(self):
        """Every block and channel name the file holds (blocks first)."""
        return self.block_names + self.channel_names

    def has(self, name):
        """True if the file holds the block or channel `name`."""
        return self.layout.lookup(name) is not None

    def where(self, name):
        """The dataset the block or channel `name` is stored in."""
        s = self.layout.lookup(name)
        if s is None:
            raise AtcFileError(self.layout.missing_message(name))
        return s.path

    @property
    def theta_d(self):
        return self.parameters["theta_d"]

    @property
    def theta_k(self):
        return self.parameters["theta_k"]


class AtcRun(_Declared):
    """One run of an atc run file, fully loaded into numpy arrays.

    Attributes:
        path            file name
        index           run index K (row of /runs, first axis of the samples)
        n_runs          R, number of runs in the file
        time            (N,) float64
        data            dict name -> array for this run, every block and
                        channel: (N, k) or (N,) for k = 1
        parameters      dict name -> true parameter vector (/parameters)
        theta_d, theta_k  the true parameters
        info            dict: this run's row of /runs (strings decoded; for
                        an atc.run/1 file also max_V_rate_claimed, max_V_rate)
        figures         dict figure name -> float: the law's figures of this run
        attrs           dict: root attributes (strings decoded)
        config          str or None: the /config text
        controller, schema_version, blocks, channels, block_names,
        channel_names, figure_names, has_trajectories (see _Declared)
    """

    def __init__(self, path, index, n_runs, time, data, parameters, info,
                 figures, attrs, config, layout):
        self.path = path
        self.index = index
        self.n_runs = n_runs
        self.time = time
        self.data = data
        self.parameters = parameters
        self.info = info
        self.figures = figures
        self.attrs = attrs
        self.config = config
        self.layout = layout

    def __getitem__(self, name):
        try:
            return self.data[name]
        except KeyError:
            raise AtcFileError(self.layout.missing_message(name)) from None

    def __contains__(self, name):
        return name in self.data

    def require(self, *names):
        """Raise AtcFileError naming every missing block or channel."""
        missing = [n for n in names if n not in self.data]
        if len(missing) == 1:
            raise AtcFileError(self.layout.missing_message(missing[0]))
        if missing:
            first = self.layout.missing_message(missing[0])
            raise AtcFileError(first.replace(
                f"no block or channel {missing[0]!r}",
                "no blocks or channels " + ", ".join(repr(n) for n in missing),
                1))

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
                f"controller={self.controller!r}, N={self.time.size}, "
                f"status={self.status!r})")


def open_run(path, run=0):
    """Load run `run` of the atc run file `path` into an AtcRun."""
    return _with_file(path, lambda f, fname: _read(f, fname, int(run)))


def _v1_row_aliases(info):
    for new, old in _V1_RUNS_RENAMED.items():
        if new not in info and old in info:
            info[new] = info[old]
    info.setdefault("max_V_rate", float("nan"))


def _read(f, fname, run):
    attrs, time, params, runs = _header(f, fname)
    n = time.size
    n_runs = runs.shape[0]
    layout = _layout(f, fname, attrs, n_runs, n)
    if not 0 <= run < n_runs:
        raise AtcFileError(f"{fname}: run index {run} out of range "
                           f"(file has {n_runs} run(s))")
    row = runs[run]
    info = {name: _plain(row[name]) for name in runs.dtype.names}
    if layout.version == 1:
        _v1_row_aliases(info)
    figs = _figures(f, layout, slice(run, run + 1))[0]
    figures = {name: float(v) for name, v in zip(layout.figure_names, figs)}

    data = {}
    for s in layout.series:
        arr = np.asarray(f[s.path][run], dtype=np.float64)
        data[s.name] = arr.reshape(n) if s.size == 1 else arr

    return AtcRun(fname, run, n_runs, time, data, params, info, figures,
                  attrs, _config(f), layout)


class AtcFile(_Declared):
    """All runs of an atc file: /runs, figures, draws, selected samples (R, N, ...).

    Attributes:
        path         file name
        attrs        dict: root attributes (strings decoded)
        time         (N,) float64
        parameters   dict name -> true parameter vector; theta_d, theta_k
        runs         numpy structured array: /runs as stored (bytes undecoded)
        n_runs       R
        status       list of R str: /runs status, decoded
        figures      (R, F) float64: the law's figures (names: figure_names)
        draw_names   list of str or None: /sweep/draw_names
        draws        (R, D) float64 or None: /sweep/draws
        config       str or None: the /config text
        data         dict name -> float64 array (R, N, k) or (R, N), only for
                     the blocks and channels asked for that the file holds
        controller, schema_version, blocks, channels, block_names,
        channel_names, figure_names, has_trajectories, trajectory_names
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def field(self, name):
        """A /runs column as an array (byte strings decoded to str).  In an
        atc.run/1 file the current names are mapped (max_V_rate_claimed is
        max_Vdot; max_V_rate is NaN)."""
        names = self.runs.dtype.names
        if name not in names and self.schema_version == 1:
            if name in _V1_RUNS_RENAMED and _V1_RUNS_RENAMED[name] in names:
                name = _V1_RUNS_RENAMED[name]
            elif name == "max_V_rate":
                return np.full(self.n_runs, np.nan)
        try:
            col = self.runs[name]
        except (ValueError, KeyError):
            raise AtcFileError(
                f"{self.path}: /runs has no field {name!r}") from None
        if col.dtype.kind in "SO":
            return np.array([_plain(v) for v in col], dtype=object)
        return col

    def figure(self, name):
        """The figure `name` of every run, (R,) float64."""
        try:
            j = self.layout.figure_names.index(name)
        except ValueError:
            where = ("/runs" if self.schema_version == 1 else "/figures/names")
            raise AtcFileError(
                f"{self.path}: controller {self.controller} has no figure "
                f"{name!r} ({where}: {' '.join(self.layout.figure_names)})"
            ) from None
        return self.figures[:, j]

    def missing(self, *names):
        """The names among `names` that are not blocks or channels of the file."""
        return [n for n in names if not self.has(n)]

    def __repr__(self):
        return (f"AtcFile({self.path!r}, controller={self.controller!r}, "
                f"runs={self.n_runs}, N={self.time.size}, "
                f"loaded={sorted(self.data)})")


def open_file(path, trajectories=()):
    """Load /runs, the figures, the draws and the blocks or channels named in
    `trajectories` (all runs) of the atc file `path`; names the file does not
    hold are skipped (see AtcFile.missing).  Raises AtcFileError with a
    one-line message."""
    if isinstance(trajectories, str):
        trajectories = (trajectories,)
    return _with_file(path, lambda f, fname: _read_all(f, fname, tuple(trajectories)))


def _read_all(f, fname, names):
    attrs, time, params, runs_ds = _header(f, fname)
    n = time.size
    runs = runs_ds[()]
    n_runs = runs.shape[0]
    layout = _layout(f, fname, attrs, n_runs, n)
    if "status" in runs.dtype.names:
        status = [str(_plain(v)) for v in runs["status"]]
    else:
        status = ["unknown"] * n_runs
    figures = _figures(f, layout, slice(None))
    draw_names, draws = _draws(f, fname, n_runs)

    data = {}
    for name in names:
        s = layout.lookup(name)
        if s is None or name in data:
            continue
        arr = np.asarray(f[s.path][()], dtype=np.float64)
        data[name] = arr.reshape(n_runs, n) if s.size == 1 else arr

    return AtcFile(path=fname, attrs=attrs, time=time, parameters=params,
                   runs=runs, n_runs=n_runs, status=status, figures=figures,
                   draw_names=draw_names, draws=draws, config=_config(f),
                   layout=layout, data=data)
