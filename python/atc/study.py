"""The shared layer of atc's study scripts (analysis/*.py): one copy of each rule they all use.

    from atc import study

The INI rule (parse_ini, vector, words).  atc's own reader (src/experiment/ini.cc), line by
line: a UTF-8 byte order mark at the start is skipped; `#` starts a comment anywhere on a line
(`;` is not a comment); the blanks " \\t\\r\\n" around a line, a key and a value are trimmed;
blank lines are skipped; `[section]` prefixes the keys below it ("section.key"; keys before any
section have no prefix); `key = value` is split at the first `=`.  A line that is none of these,
an empty key, an empty section name, an empty value or a key given twice is refused (IniError,
one line naming the origin and the line, as atc refuses it).  A vector value is numbers
separated by spaces, commas or tabs (vector); a sweep spec is words separated by blanks (words).

Sweeps (swept_keys, SweepDraws).  The [sweep] section holds `runs`, `seed` and one line per
swept key, `KEY = [factor] grid V1 V2 ...` or `KEY = [factor] uniform|loguniform|normal ...`.
Each run's drawn and grid values are the columns of /sweep/draws, named in /sweep/draw_names:
a scalar key by its name, a vector key element by element (`initial.theta_k_hat[2]`); a number
as itself (after `factor`: the factor times the reference value), a word of a word grid as its
index into the grid's words, which SweepDraws maps back to the word.

Verdicts (run_verdicts).  One word per run: "pass", "fail" or "not_judged".  A /runs field
`verdict` is read when the file has it; otherwise the verdict is derived from `verified` (1 the
checks held, 0 a check failed, -1 not verified) and `outside_theory` by atc's own rule: 0 is
"fail"; 1 is "pass" within the theory and "not_judged" outside it (a sampled camera, a held
torque: the theorem's checks are only reported); -1 is "not_judged".

Statistics.  quantile(): linear interpolation between order statistics at the virtual index
q (n - 1), the definition of numpy's method="linear" and of atc's C++ summaries (Quantile in
src/cli/summaries.cc), evaluated as the C++ does, v[i] + f (v[i+1] - v[i]), so that a median
here equals `atc sweep`'s to the bit; between an infinite and another value it is the lower
one when q falls exactly on it, else the upper one (inf - inf is never formed).  wilson(): the
Wilson score interval of a binomial proportion.

Figures (add_figure_arguments, FigureOptions, save_figure, time_window).  Every study script
takes --format pdf|svg|png (comma-separated for several; default pdf,png), --dpi (raster
resolution, default 300), --tmin/--tmax (the time window of figures with a time axis) and
--no-title (no figure or axes titles: a paper's caption replaces them; panel labels that tell
panels apart stay).  save_figure writes one file per format with reproducible metadata (no
creation date), so the same data give the same bytes.

Nothing here imports matplotlib, h5py or scipy at import time: a script that refuses its input
stays fast.
"""

import argparse
import collections
import math
import os
import re
import sys
from statistics import NormalDist

import numpy as np

__all__ = [
    "StudyError", "IniError", "Ini", "parse_ini", "vector", "words", "number",
    "SweptKey", "swept_keys", "SweepDraws", "key_columns",
    "VERDICTS", "run_verdicts", "verdict_from_fields",
    "quantile", "quantile_along", "wilson", "Z95",
    "FORMATS", "ArgumentParser", "add_figure_arguments", "FigureOptions", "figure_options",
    "save_figure", "time_window", "set_title", "require_writable_dir",
]


class StudyError(Exception):
    """Bad input to a study: one line, naming what is wrong (scripts exit 2 with it)."""


class IniError(StudyError, ValueError):
    """INI text that atc's reader refuses."""


# ------------------------------------------------------------------------------ the INI rule

_BLANKS = " \t\r\n"


def _trim(s):
    return s.strip(_BLANKS)


def _show(line, limit=60):
    """A line as a message quotes it: at most `limit` characters, control characters as '?'."""
    text = "".join(c if c.isprintable() else "?" for c in line)
    return text if len(text) <= limit else text[:limit] + "..."


class Ini:
    """Parsed INI text: `sections` {section: {key: value}} in file order (section "" for keys
    before any [section]) and `flat` {"section.key": value}, values as written (trimmed)."""

    def __init__(self, sections, flat, origin):
        self.sections = sections
        self.flat = flat
        self.origin = origin

    def get(self, key, default=None):
        """The value of "section.key" (or of a key given before any section), or `default`."""
        return self.flat.get(key, default)

    def section(self, name):
        """{key: value} of [name] (empty if absent)."""
        return self.sections.get(name, collections.OrderedDict())

    def __contains__(self, key):
        return key in self.flat

    def __repr__(self):
        return f"Ini({self.origin!r}, {len(self.flat)} keys in {len(self.sections)} sections)"


def parse_ini(text, origin="INI"):
    """INI text (str or bytes) -> Ini, by atc's rule (see the module's docstring).  Raises
    IniError with one line "ORIGIN:LINE: what" for what atc refuses.  `None` is an empty text."""
    if text is None:
        text = ""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if text.startswith("\ufeff"):
        text = text[1:]
    sections = collections.OrderedDict()
    flat = collections.OrderedDict()
    section, prefix = "", ""
    for line_no, raw in enumerate(text.split("\n"), start=1):
        line = _trim(raw.split("#", 1)[0])
        if not line:
            continue
        where = f"{origin}:{line_no}: "
        if line.startswith("[") and line.endswith("]"):
            section = _trim(line[1:-1])
            if not section:
                raise IniError(where + f"empty section name '{_show(line)}'")
            prefix = section if section.endswith(".") else section + "."
            sections.setdefault(section, collections.OrderedDict())
            continue
        eq = line.find("=")
        if eq < 0:
            raise IniError(where + f"invalid line '{_show(line)}' (expected 'key = value', "
                           "'[section]', a '#' comment or a blank line)")
        key, value = _trim(line[:eq]), _trim(line[eq + 1:])
        if not key:
            raise IniError(where + f"no key before '=' in '{_show(line)}'")
        name = prefix + key
        if name in flat:
            raise IniError(f"{origin}: key '{name}' is given more than once")
        if not value:
            raise IniError(f"{origin}: {name} has an empty value")
        flat[name] = value
        sections.setdefault(section, collections.OrderedDict())[key] = value
    return Ini(sections, flat, origin)


_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\Z")
_HEX = re.compile(r"[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?\d+)?\Z")


def number(token, key="value"):
    """One number as atc reads it (strtod: decimal or hexadecimal, finite).  IniError if not."""
    t = token.strip()
    if _DECIMAL.match(t):
        v = float(t)
    elif _HEX.match(t):
        sign = -1.0 if t.startswith("-") else 1.0
        body = t.lstrip("+-")
        if "p" not in body.lower():
            body += "p0"
        v = sign * float.fromhex(body)
    else:
        raise IniError(f"{key} = '{_show(token)}': not a number")
    if not math.isfinite(v):
        raise IniError(f"{key} = '{_show(token)}': not a finite number")
    return v


def vector(value, key="value"):
    """A vector value -> list of float: numbers separated by spaces, commas or tabs."""
    return [number(t, key) for t in re.split(r"[ ,\t]+", value.strip(" ,\t")) if t]


def words(value):
    """A sweep spec (or any value) split at blanks, as atc splits a sweep spec."""
    return value.split()


# ------------------------------------------------------------------------------ sweeps

SweptKey = collections.namedtuple("SweptKey", "key spec factor kind values words")
SweptKey.__doc__ = """One swept key of a [sweep] section.
    key     the configuration key ("controller.kp", "initial.theta_k_hat")
    spec    the spec as written ("factor uniform 0.8 1.2", "grid bdf adams")
    factor  True for `factor` (a number drawn or listed is a factor of the reference value)
    kind    "grid", "uniform", "loguniform" or "normal"
    values  the grid's values: floats for a numeric grid, the indices 0.. of its words for a
            word grid; the distribution's parameters otherwise
    words   the grid's words (a word grid), else None"""

_SWEEP_SETTINGS = ("runs", "seed")


def swept_keys(ini):
    """{key: SweptKey} of the [sweep] section of `ini` (an Ini or INI text), in file order.
    A numeric grid needs numbers; any other token makes it a word grid (the key's words)."""
    if not isinstance(ini, Ini):
        ini = parse_ini(ini)
    out = collections.OrderedDict()
    for key, spec in ini.section("sweep").items():
        if key in _SWEEP_SETTINGS:
            continue
        w = words(spec)
        factor = bool(w) and w[0] == "factor"
        if factor:
            w = w[1:]
        if not w:
            raise IniError(f"sweep.{key} = '{_show(spec)}': no distribution or grid")
        kind, args = w[0], w[1:]
        if kind == "grid":
            try:
                values, grid_words = [number(a, "sweep." + key) for a in args], None
            except IniError:
                values, grid_words = list(range(len(args))), list(args)
        else:
            values, grid_words = [number(a, "sweep." + key) for a in args], None
        out[key] = SweptKey(key, spec, factor, kind, values, grid_words)
    return out


def key_columns(draw_names, key):
    """The /sweep/draw_names columns of `key`: [key] for a scalar or word key, its elements
    ["key[0]", "key[1]", ...] for a vector key, [] if none."""
    return [c for c in draw_names if c == key or (c.startswith(key + "[") and c.endswith("]"))]


class SweepDraws:
    """The draws of a sweep file, by name, with its grid words mapped back.

        d = SweepDraws(atc.h5.open_file("sweep.h5"))
        d.names, d.values (R, D), d.column("initial.theta_k_hat[2]")   # floats
        d.swept      {key: SweptKey} of the stored [sweep] section
        d.grids      {key: SweptKey} of its grid keys
        d.grid_columns()   {column: grid key} for every column of a grid key
        d.decoded(column)  the column's values per run: floats, or the words of a word grid
        d.key_values(key)  per run: a scalar or element column decoded, or for a whole vector
                           key the tuple of its elements

    A file without draws has no names and an (R, 0) array.  Raises StudyError naming the file
    for a grid key without a column, or a stored word index outside the grid's words."""

    def __init__(self, f, config=None):
        self.path = getattr(f, "path", "?")
        self.n_runs = int(f.n_runs)
        self.names = list(f.draw_names or [])
        self.values = (np.asarray(f.draws, dtype=np.float64) if f.draws is not None
                       else np.zeros((self.n_runs, 0)))
        self.ini = parse_ini(f.config if config is None else config, f"{self.path}:/config")
        self.swept = swept_keys(self.ini)
        self.grids = collections.OrderedDict((k, s) for k, s in self.swept.items() if s.kind == "grid")
        for key in self.grids:
            if not key_columns(self.names, key):
                raise StudyError(f"{self.path}: grid key {key} of /config [sweep] has no column "
                                 "in /sweep/draw_names")

    def column(self, name):
        """The raw column `name` of /sweep/draws, (R,) float64."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise StudyError(f"{self.path}: no draw {name!r} (draws: "
                             f"{' '.join(self.names) or 'none'})") from None

    def grid_columns(self):
        """{column name: grid key} for every column of a grid key, in draw order."""
        out = collections.OrderedDict()
        for key in self.grids:
            for c in key_columns(self.names, key):
                out[c] = key
        return out

    def grid_key_of(self, column):
        return self.grid_columns().get(column)

    def decoded(self, name):
        """The values of column `name` per run: floats, or a word grid's words."""
        raw = self.column(name)
        key = self.grid_key_of(name)
        if key is None or self.grids[key].words is None:
            return [float(v) for v in raw]
        w = self.grids[key].words
        out = []
        for v in raw:
            i = int(round(v)) if math.isfinite(v) else -1
            if not 0 <= i < len(w) or i != v:
                raise StudyError(f"{self.path}: /sweep/draws {name} = {v:g} is not an index into "
                                 f"the grid's words ({' '.join(w)})")
            out.append(w[i])
        return out

    def key_values(self, key):
        """Per run: the decoded column `key` (a scalar key or one element "key[i]"), or the
        tuples of a vector key's elements.  None if the file has no such draw."""
        if key in self.names:
            return self.decoded(key)
        cols = key_columns(self.names, key)
        if not cols:
            return None
        per = [self.decoded(c) for c in cols]
        return [tuple(t) for t in zip(*per)]


# ------------------------------------------------------------------------------ verdicts

VERDICTS = ("pass", "fail", "not_judged")


def verdict_from_fields(verified, outside_theory):
    """atc's rule for one run: verified 0 -> fail; 1 -> pass, or not_judged outside the
    theory; anything else (-1: not verified) -> not_judged."""
    if verified == 0:
        return "fail"
    if verified == 1:
        return "not_judged" if outside_theory else "pass"
    return "not_judged"


def _text(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace").rstrip("\0")
    return str(v)


def run_verdicts(runs, path="?"):
    """The verdict of every run: an (R,) array of "pass", "fail" or "not_judged".

    `runs` is an atc.h5.AtcFile (its /runs) or a /runs structured array.  Its field `verdict`
    is read when present; else the verdict is derived from `verified` and `outside_theory`
    (absent: within the theory) by verdict_from_fields.  A file without either is not judged."""
    if hasattr(runs, "runs") and hasattr(runs, "n_runs"):
        path = getattr(runs, "path", path)
        runs = runs.runs
    names = runs.dtype.names or ()
    n = runs.shape[0]
    if "verdict" in names:
        out = np.array([_text(v) for v in runs["verdict"]], dtype=object)
        bad = [v for v in out if v not in VERDICTS]
        if bad:
            raise StudyError(f"{path}: /runs verdict {bad[0]!r} is not one of "
                             f"{', '.join(VERDICTS)}")
        return out
    if "verified" not in names:
        return np.array(["not_judged"] * n, dtype=object)
    verified = np.asarray(runs["verified"]).astype(int)
    outside = (np.asarray(runs["outside_theory"]).astype(int) if "outside_theory" in names
               else np.zeros(n, dtype=int))
    return np.array([verdict_from_fields(int(v), bool(o)) for v, o in zip(verified, outside)],
                    dtype=object)


# ------------------------------------------------------------------------------ statistics

Z95 = 1.959963984540054  # the two-sided 95 % normal quantile


def quantile(values, q):
    """Quantile q in [0, 1] of `values` (NaN dropped; +-inf allowed): see the module's
    docstring.  NaN for no values."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = np.sort(v[~np.isnan(v)])
    n = v.size
    if n == 0:
        return math.nan
    pos = q * (n - 1)
    i = int(pos)
    if i + 1 >= n or v[i] == v[i + 1]:
        return float(v[i])
    if not (math.isfinite(v[i]) and math.isfinite(v[i + 1])):
        return float(v[i] if pos == i else v[i + 1])
    return float(v[i] + (pos - i) * (v[i + 1] - v[i]))


def quantile_along(values, q, axis=0):
    """quantile(x, q) of every slice along `axis` of a 2-D array, NaN dropped per slice, the
    same definition and evaluation, vectorised: the per-sample bands of a figure."""
    a = np.moveaxis(np.asarray(values, dtype=np.float64), axis, -1)
    s = np.sort(a, axis=-1)  # NaN last
    n = np.sum(~np.isnan(s), axis=-1)
    out = np.full(s.shape[:-1], np.nan)
    have = n > 0
    pos = q * (np.maximum(n, 1) - 1)
    i = np.floor(pos).astype(np.int64)
    j = np.minimum(i + 1, np.maximum(n - 1, 0))
    lo = np.take_along_axis(s, i[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(s, j[..., None], axis=-1)[..., 0]
    with np.errstate(invalid="ignore"):
        lin = lo + (pos - i) * (hi - lo)
    same = (j == i) | (lo == hi)
    infinite = ~(np.isfinite(lo) & np.isfinite(hi))
    res = np.where(same, lo, np.where(infinite, np.where(pos == i, lo, hi), lin))
    out[have] = res[have]
    return out


def wilson(k, n, level=0.95):
    """Wilson score interval (lo, hi) of the proportion k / n at confidence `level`; (nan, nan)
    for n = 0."""
    if n == 0:
        return math.nan, math.nan
    z = Z95 if level == 0.95 else NormalDist().inv_cdf(0.5 + level / 2)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


# ------------------------------------------------------------------------------ figures

FORMATS = ("pdf", "svg", "png")
DEFAULT_FORMATS = ("pdf", "png")
DEFAULT_DPI = 300


class ArgumentParser(argparse.ArgumentParser):
    """argparse with atc's rule for bad input: one line "PROG: error: ..." on stderr, exit 2."""

    def error(self, message):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


def _formats(text):
    out = []
    for f in (t.strip().lower() for t in text.split(",")):
        if f not in FORMATS:
            raise argparse.ArgumentTypeError(f"{f!r} is not a figure format (allowed: "
                                             f"{', '.join(FORMATS)}, comma-separated)")
        if f not in out:
            out.append(f)
    if not out:
        raise argparse.ArgumentTypeError("no figure format given")
    return tuple(out)


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return v


def _finite(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number")
    return v


def add_figure_arguments(parser, time_axis=True):
    """--format, --dpi, --no-title and (time_axis) --tmin/--tmax on an argparse parser."""
    g = parser.add_argument_group("figures")
    g.add_argument("--format", type=_formats, default=DEFAULT_FORMATS, metavar="pdf|svg|png",
                   help="figure format(s), comma-separated (default: pdf,png; PNG at --dpi)")
    g.add_argument("--dpi", type=_positive, default=DEFAULT_DPI,
                   help=f"resolution of raster formats (default {DEFAULT_DPI})")
    g.add_argument("--no-title", action="store_true",
                   help="no figure or axes titles (for a paper, whose caption replaces them)")
    if time_axis:
        g.add_argument("--tmin", type=_finite, metavar="S",
                       help="start of the time window (s) of the figures with a time axis")
        g.add_argument("--tmax", type=_finite, metavar="S",
                       help="end of the time window (s) of the figures with a time axis")
    return g


FigureOptions = collections.namedtuple("FigureOptions", "formats dpi title tmin tmax")
FigureOptions.__doc__ = ("How to draw and save figures: formats (tuple), dpi, title (False "
                         "with --no-title), the time window tmin, tmax (None: open).")


def figure_options(args):
    """FigureOptions from parsed arguments (add_figure_arguments).  StudyError if
    --tmin >= --tmax."""
    tmin, tmax = getattr(args, "tmin", None), getattr(args, "tmax", None)
    if tmin is not None and tmax is not None and not tmin < tmax:
        raise StudyError(f"--tmin {tmin:g} must be below --tmax {tmax:g}")
    return FigureOptions(tuple(args.format), float(args.dpi), not args.no_title, tmin, tmax)


def time_window(t, opts):
    """Boolean mask of the samples of `t` within [tmin, tmax]."""
    t = np.asarray(t, dtype=np.float64)
    m = np.ones(t.shape, dtype=bool)
    if opts is not None and opts.tmin is not None:
        m &= t >= opts.tmin
    if opts is not None and opts.tmax is not None:
        m &= t <= opts.tmax
    return m


def window_text(opts):
    """'t in [a, b] s' for a window, '' without one."""
    if opts is None or (opts.tmin is None and opts.tmax is None):
        return ""
    a = "-inf" if opts.tmin is None else f"{opts.tmin:g}"
    b = "inf" if opts.tmax is None else f"{opts.tmax:g}"
    return f"t in [{a}, {b}] s"


def set_time_axis(ax, t, opts):
    """x limits of a time axis: the window where given, else the samples' span."""
    t = np.asarray(t, dtype=np.float64)
    t = t[np.isfinite(t)]
    if t.size == 0:
        return
    lo = t.min() if opts is None or opts.tmin is None else opts.tmin
    hi = t.max() if opts is None or opts.tmax is None else opts.tmax
    if hi > lo:
        ax.set_xlim(lo, hi)


def set_title(target, text, opts, **kw):
    """ax.set_title(text) or fig.suptitle(text) unless --no-title."""
    if opts is not None and not opts.title:
        return
    if hasattr(target, "suptitle"):
        target.suptitle(text, **kw)
    else:
        target.set_title(text, **kw)


def require_writable_dir(path):
    """Create the folder `path` (and parents); StudyError naming it if that fails."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"cannot create the folder {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise StudyError(f"cannot write into the folder {path}")


_METADATA = {"pdf": {"CreationDate": None, "ModDate": None}, "svg": {"Date": None}, "png": {}}


def save_figure(fig, outdir, stem, opts, tight=True):
    """Write `fig` as outdir/stem.FORMAT for every format of `opts`, close it, and return the
    paths (in the order of opts.formats).  Raster formats at opts.dpi; PDF and SVG without a
    creation date (reproducible bytes)."""
    import matplotlib
    import matplotlib.pyplot as plt
    matplotlib.rcParams["svg.hashsalt"] = "atc"
    paths = []
    try:
        if tight and not fig.get_constrained_layout():
            fig.tight_layout()
        for fmt in opts.formats:
            path = os.path.join(outdir, f"{stem}.{fmt}")
            fig.savefig(path, format=fmt, dpi=opts.dpi, metadata=_METADATA[fmt])
            paths.append(path)
    finally:
        plt.close(fig)
    return paths
