"""atc: the Python side of the adaptive task-space control testbed.

Pure-Python submodules, imported on first use (``import atc`` itself loads nothing else):

    atc.h5      the reader of atc run files (HDF5): open_run, open_file, AtcFileError
    atc.study   the shared layer of the study scripts: the INI rule, draw columns and grid
                words, run verdicts, quantiles, Wilson intervals, figure options and saving
    atc.api     run, sweep, analyze, open, keys (also as atc.run, ...): atc's simulations in
                Python, through the compiled module atc._core (docs/python.md)

`cmake --build build` stages this package into build/python/atc/; use it with
PYTHONPATH=build/python /usr/bin/python3.
"""

import importlib

_SUBMODULES = ("h5", "study", "api")
_API = ("run", "sweep", "analyze", "open", "keys", "Run", "Sweep", "FileError")


def __getattr__(name):
    if name in _API:
        return getattr(importlib.import_module(f"{__name__}.api"), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_SUBMODULES) + list(_API))
