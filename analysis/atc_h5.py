"""Compatibility: the reader of atc run files is the module atc.h5 of the Python package in
python/atc/ (staged into build/python/atc/ by the build). Scripts that put analysis/ on
sys.path and `import atc_h5` keep working: this module re-exports atc.h5, from the staged
package when it is importable (PYTHONPATH=build/python), else from python/ beside this folder.
New code: `import atc.h5` with PYTHONPATH=build/python.
"""

try:
    import atc.h5 as _h5
except ModuleNotFoundError as _exc:
    if _exc.name != "atc":
        raise
    import os as _os
    import sys as _sys
    _sys.path.append(_os.path.join(_os.path.dirname(_os.path.dirname(_os.path.abspath(__file__))), "python"))
    import atc.h5 as _h5

from atc.h5 import *  # noqa: F401,F403,E402
from atc.h5 import __all__  # noqa: F401,E402

__doc__ = (__doc__ or "") + "\n" + (_h5.__doc__ or "")
