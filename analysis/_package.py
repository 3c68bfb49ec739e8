"""The first import of the study scripts in this folder: the Python package atc (python/atc/,
staged into build/python/atc/ by `cmake --build build`), or one line on stderr saying how to run
the script, and exit 2. Python puts a script's own folder on sys.path, so the scripts find this
module without any edit of sys.path; the package comes from PYTHONPATH."""

import sys


def _fail(prog, message):
    print(f"{prog}: {message}", file=sys.stderr)
    sys.exit(2)


def load(prog):
    """(atc.h5, atc.study), or exit 2 with one line naming what to do."""
    try:
        import atc  # noqa: F401
    except ImportError:
        _fail(prog, "the Python package atc is not on the module path: run PYTHONPATH=build/python "
                    f"/usr/bin/python3 analysis/{prog} ... (cmake --build build stages it into build/python)")
    try:
        from atc import h5, study
    except ImportError as exc:
        _fail(prog, f"the package atc needs {exc.name or exc}: run with /usr/bin/python3 (Debian's "
                    "python3-numpy, python3-h5py, python3-scipy, python3-matplotlib)")
    return h5, study
