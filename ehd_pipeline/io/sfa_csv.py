r"""SFA film-thickness profiles h(r, t) (from FECO) as CSV: long and wide layouts.

Reads and writes :class:`~ehd_pipeline.data.FilmProfiles`. Both layouts are
UTF-8 text with comma (or tab, if the header row has one) delimiters, ``#``
comment lines, and ``# key: value [unit]`` metadata lines as in the generic
text format (:mod:`ehd_pipeline.io.text`): keys of
:data:`ehd_pipeline.data.METADATA` are converted to SI units (e.g.
``spring_constant`` [N/m], ``radius_of_curvature`` [m, e.g. ``2 cm``],
``viscosity`` [Pa s, e.g. ``0.97 mPa s``], ``layer_thickness``,
``temperature`` [K or °C], ``fluid``, ``materials``), other keys are kept as
text under ``metadata["extra"]``. ``# coordinate: radial`` (r >= 0, distance
from the contact axis) or ``# coordinate: lateral`` (signed position along
the spectrometer slit); when absent, ``radial`` is assumed if no r is
negative, otherwise the file must say.

Long layout
-----------
::

    # radius_of_curvature: 2 cm
    # coordinate: radial
    t [s], r [um], h [nm], h_err [nm]
    0.00, 0.0, 201.3, 0.4
    0.00, 2.5, 203.0, 0.4
    0.05, 0.0, 187.2, 0.5
    ...

Columns ``t`` (time units: ns ... s, min), ``r`` and ``h`` (lengths: pm, nm,
um/µm, mm, cm, m, Å) and optionally ``h_err`` (a length), in any order.
Rows are ordered by time (``t`` never decreases); within one time, r may
come in any order but not twice. The r grid is the sorted union of all r.
**A (t, r) pair that has no row is a missing point, filled with NaN**,
exactly like an empty ``h`` cell or ``nan`` (no fringe resolved there). So
that this filling cannot hide a broken grid, the union of r may have at
most twice as many positions as the fullest profile; otherwise the r
positions differ between times and the file is rejected (round r to a
common grid, or use the wide layout).

Wide layout
-----------
::

    # h_unit: nm
    t [s] \ r [um], 0.0, 2.5, 5.0, 7.5
    0.00, 201.3, 203.0, 209.8, nan
    0.05, 187.2, 188.0, 195.1, 204.9

The first header cell is ``t [time unit] \ r [length unit]``, the other
header cells are the r positions (strictly increasing); each row is one
time (strictly increasing) followed by h at every r; the metadata line
``# h_unit:`` gives the unit of h (required). Empty cells and ``nan`` are
missing points; there is no h_err in this layout.

Time series beside the profiles
-------------------------------
The SFA's time series (motor position, spring deflection or force, central
separation) go in a separate CSV named after the profile file with
``.series`` before the suffix: ``run7.csv`` -> ``run7.series.csv``. If that
file exists it is read into ``FilmProfiles.series``::

    time [s], motor_position [um], spring_deflection [nm], force [mN], central_separation [nm]

``time`` is required, the others optional, units from the same table;
every value must be finite and time must not decrease. (The HDF5 layout,
:mod:`ehd_pipeline.io.sfa_hdf5`, keeps the series inside the file.)

Errors are :class:`~ehd_pipeline.errors.FormatError` naming the file, the
line and the field: unknown columns or units, wrong value counts, NaN in
t or r, inf anywhere, decreasing time, duplicated (t, r), ragged grids.

Detection: the first non-comment line is a long header (cells ``t``, ``r``,
``h`` [, ``h_err``] with units) or a wide header (``t [..] \ r [..]``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..data import METADATA, FilmProfiles, file_sha256
from ..errors import FormatError
from . import _tabular as tab
from .registry import FormatDescription

__all__ = [
    "load_sfa_csv",
    "write_sfa_csv",
    "detect_sfa_csv",
    "series_path",
    "read_series",
    "LONG_COLUMNS",
    "FORMAT",
]

#: Long-layout columns -> SI unit.
LONG_COLUMNS = {"t": "s", "r": "m", "h": "m", "h_err": "m"}
_WIDE_RE = re.compile(r"^\s*t\s*\[([^\]]*)\]\s*\\\s*r\s*\[([^\]]*)\]\s*$")
_SERIES_UNITS = dict(FilmProfiles.SERIES_UNITS)
_NOT_WRITTEN = ("path", "sha256", "format", "index", "extra")


def series_path(path) -> Path:
    """The time-series file beside a profile CSV: ``run7.csv`` -> ``run7.series.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.series{path.suffix}")


def _layout(header_line: str) -> str | None:
    delim = "\t" if "\t" in header_line else ","
    first = header_line.rstrip("\r\n").split(delim)[0]
    if _WIDE_RE.match(first):
        return "wide"
    cells = tab.looks_like_cells(header_line, units=True)
    if cells and all(c.unit for c in cells):
        names = {c.name for c in cells}
        if {"t", "r", "h"} <= names <= set(LONG_COLUMNS):
            return "long"
    return None


def _metadata(tf, path, overrides, r) -> tuple[dict, dict]:
    meta, extra = tab.metadata_from_lines(tf.meta_lines, path, skip=("h_unit",))
    extra.pop("h_unit", None)
    meta.update({k: v for k, v in overrides.items() if v is not None})
    coord = meta.get("coordinate")
    if coord is None:
        if np.any(r < 0):
            raise FormatError(
                "r has negative positions but the file does not say "
                "'# coordinate: lateral' (signed positions along the slit)",
                path,
            )
        coord = "radial"
    coord = str(coord).strip().lower()
    if coord not in ("radial", "lateral"):
        raise FormatError(
            f"metadata 'coordinate' must be 'radial' or 'lateral', got {coord!r}", path
        )
    if coord == "radial" and np.any(r < 0):
        raise FormatError(
            "coordinate is 'radial' but r has negative positions; "
            "use '# coordinate: lateral' for signed positions",
            path,
        )
    meta["coordinate"] = coord
    return meta, extra


def _check_overrides(overrides, path):
    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown metadata override(s) {unknown}; known keys: {list(METADATA)}", path
        )


def _read_long(tf, path):
    hno = tf.header[0]
    cells = tf.header_cells()
    names = [c.name for c in cells]
    unknown = [n for n in names if n not in LONG_COLUMNS]
    if unknown:
        raise FormatError(
            f"line {hno}: unknown column(s) {unknown}; allowed: {list(LONG_COLUMNS)}", path
        )
    missing = [n for n in ("t", "r", "h") if n not in names]
    if missing:
        raise FormatError(f"line {hno}: missing column(s) {missing}", path)
    if len(set(names)) != len(names):
        raise FormatError(f"line {hno}: a column is named twice ({names})", path)
    scales = {
        c.name: tab.factor(c.unit, LONG_COLUMNS[c.name], f"line {hno}, column {c.name!r}", path)[0]
        if c.unit
        else None
        for c in cells
    }
    for n, s in scales.items():
        if s is None:
            raise FormatError(
                f"line {hno}, column {n!r}: no unit; write e.g. '{n} "
                f"[{'s' if n == 't' else 'nm'}]'",
                path,
            )
    rows = [r for b in tf.blocks for r in b]
    if not rows:
        raise FormatError(f"the file has a header (line {hno}) but no data rows", path)
    cols = dict(zip(names, tab.parse_numbers(rows, len(names), tf.delimiter, path, names)))
    for n in ("t", "r"):
        bad = tab.first_bad(cols[n], rows)
        if bad is not None:
            raise FormatError(f"line {bad}, column {n!r}: empty or non-finite value", path)
    for n in ("h", "h_err"):
        if n in cols:
            bad = tab.first_bad(cols[n], rows, allow_nan=True)
            if bad is not None:
                raise FormatError(
                    f"line {bad}, column {n!r}: infinite value "
                    "(write nan or leave empty for a missing point)",
                    path,
                )
    t_all = cols["t"] * scales["t"]
    r_all = cols["r"] * scales["r"]
    dec = np.nonzero(np.diff(t_all) < 0)[0]
    if dec.size:
        raise FormatError(
            f"line {rows[dec[0] + 1][0]}, column 't': time decreases; rows must be ordered by time",
            path,
        )
    t, t_idx = np.unique(t_all, return_inverse=True)
    r, r_idx = np.unique(r_all, return_inverse=True)
    flat = t_idx * r.size + r_idx
    uniq, first, counts = np.unique(flat, return_index=True, return_counts=True)
    if np.any(counts > 1):
        j = int(np.argmax(counts > 1))
        again = np.nonzero(flat == uniq[j])[0][1]
        raise FormatError(
            f"line {rows[again][0]}: the pair (t, r) = ({t_all[again]!r} s, "
            f"{r_all[again]!r} m) appears twice",
            path,
        )
    per_t = np.bincount(t_idx, minlength=t.size)
    if r.size > 2 * per_t.max():
        raise FormatError(
            f"ragged grid: the r positions differ between times ({r.size} distinct r, at most "
            f"{per_t.max()} per time); round r to a common grid or use the wide layout",
            path,
        )
    h = np.full((t.size, r.size), np.nan)
    h[t_idx, r_idx] = cols["h"] * scales["h"]
    h_err = None
    if "h_err" in cols:
        h_err = np.full((t.size, r.size), np.nan)
        h_err[t_idx, r_idx] = cols["h_err"] * scales["h_err"]
        neg = np.nonzero(h_err[t_idx, r_idx] < 0)[0]
        if neg.size:
            raise FormatError(f"line {rows[neg[0]][0]}, column 'h_err': negative uncertainty", path)
    return t, r, h, h_err


def _read_wide(tf, path):
    hno, hline = tf.header
    cells = hline.rstrip("\r\n").split(tf.delimiter)
    m = _WIDE_RE.match(cells[0])
    t_scale = tab.factor(m.group(1), "s", f"line {hno}: the unit of t", path)[0]
    r_scale = tab.factor(m.group(2), "m", f"line {hno}: the unit of r", path)[0]
    units = {key: value for _, key, value in tf.meta_lines}
    if "h_unit" not in units:
        raise FormatError(
            "the wide layout needs the unit of h in a metadata line, e.g. '# h_unit: nm'", path
        )
    h_scale = tab.factor(units["h_unit"].strip().strip("[]"), "m", "metadata 'h_unit'", path)[0]
    if len(cells) < 2:
        raise FormatError(f"line {hno}: the header has no r positions after its first cell", path)
    try:
        r = np.array([float(c) for c in cells[1:]]) * r_scale
    except ValueError:
        raise FormatError(
            f"line {hno}: the r positions of the header must be numbers", path
        ) from None
    if not np.all(np.isfinite(r)):
        raise FormatError(f"line {hno}: an r position is not finite", path)
    if np.any(np.diff(r) <= 0):
        raise FormatError(f"line {hno}: the r positions must be strictly increasing", path)
    rows = [x for b in tf.blocks for x in b]
    if not rows:
        raise FormatError(f"the file has a header (line {hno}) but no data rows", path)
    names = ["t"] + [f"h(r={c.strip()})" for c in cells[1:]]
    cols = tab.parse_numbers(rows, len(names), tf.delimiter, path, names)
    t = cols[0] * t_scale
    bad = tab.first_bad(t, rows)
    if bad is not None:
        raise FormatError(f"line {bad}, column 't': empty or non-finite value", path)
    dec = np.nonzero(np.diff(t) <= 0)[0]
    if dec.size:
        raise FormatError(
            f"line {rows[dec[0] + 1][0]}, column 't': time must increase strictly "
            "(one row per time)",
            path,
        )
    h = np.column_stack(cols[1:]) * h_scale
    if np.any(np.isinf(h)):
        i, j = np.argwhere(np.isinf(h))[0]
        raise FormatError(
            f"line {rows[i][0]}, column {names[j + 1]!r}: infinite value "
            "(write nan or leave empty for a missing point)",
            path,
        )
    return t, r, h, None


def read_series(path, owner) -> dict:
    """The SFA time series of a ``*.series.csv`` file (format above), SI units.

    ``owner``: the measurement file it belongs to (named in errors).
    """
    tf = tab.split_file(path)
    hno = tf.header[0]
    cells = tf.header_cells()
    names = [c.name for c in cells]
    unknown = [n for n in names if n not in _SERIES_UNITS]
    if unknown:
        raise FormatError(
            f"line {hno}: unknown time series {unknown}; allowed: "
            f"{list(_SERIES_UNITS)} (series of {Path(owner).name})",
            path,
        )
    if "time" not in names:
        raise FormatError(f"line {hno}: missing column 'time'", path)
    rows = [x for b in tf.blocks for x in b]
    if not rows:
        raise FormatError(f"the series file has a header (line {hno}) but no data rows", path)
    cols = tab.parse_numbers(rows, len(names), tf.delimiter, path, names)
    out = {}
    for c, values in zip(cells, cols):
        si = _SERIES_UNITS[c.name]
        if not c.unit:
            raise FormatError(f"line {hno}, column {c.name!r}: no unit [{si}]", path)
        bad = tab.first_bad(values, rows)
        if bad is not None:
            raise FormatError(f"line {bad}, column {c.name!r}: empty or non-finite value", path)
        out[c.name] = values * tab.factor(c.unit, si, f"line {hno}, column {c.name!r}", path)[0]
    dec = np.nonzero(np.diff(out["time"]) < 0)[0]
    if dec.size:
        raise FormatError(f"line {rows[dec[0] + 1][0]}, column 'time': time decreases", path)
    return out


def load_sfa_csv(path, **overrides) -> list[FilmProfiles]:
    """Load SFA film-thickness profiles from a long or wide CSV (see the module docstring).

    Parameters
    ----------
    path : str or Path
    **overrides
        Metadata in SI units replacing or supplying the file's.

    Returns
    -------
    list of FilmProfiles
        One element; its ``series`` come from ``<stem>.series<suffix>`` if present.
    """
    path = Path(path)
    _check_overrides(overrides, path)
    tf = tab.split_file(path)
    layout = _layout(tf.header[1])
    if layout is None:
        raise FormatError(
            f"line {tf.header[0]}: not an SFA profile header; expected 't [s], r [um], h [nm]"
            "[, h_err [nm]]' (long) or 't [s] \\ r [um], r1, r2, ...' (wide)",
            path,
        )
    t, r, h, h_err = (_read_long if layout == "long" else _read_wide)(tf, path)
    meta, extra = _metadata(tf, path, overrides, r)
    meta.update(
        {"format": f"sfa-csv-{layout}", "path": str(path), "sha256": file_sha256(path), "index": 0}
    )
    sp = series_path(path)
    series = read_series(sp, path) if sp.is_file() else {}
    if series:
        extra["series_file"] = sp.name
    if extra:
        meta["extra"] = extra
    return [FilmProfiles(r=r, t=t, h=h, h_err=h_err, series=series, metadata=meta)]


def _meta_lines(profiles: FilmProfiles, *, skip=_NOT_WRITTEN) -> list[str]:
    lines = []
    for k, v in profiles.metadata.items():
        if k in skip:
            continue
        unit = METADATA[k].unit
        if isinstance(v, float):
            lines.append(f"# {k}: {tab.fmt_number(v)}" + (f" [{unit}]" if unit else ""))
        else:
            lines.append(f"# {k}: " + str(v).replace("\n", " "))
    return lines


def write_sfa_csv(
    profiles: FilmProfiles,
    path,
    *,
    layout: str = "long",
    r_unit: str = "um",
    h_unit: str = "nm",
    time_unit: str = "s",
) -> list[Path]:
    """Write film profiles as a long or wide CSV, and their series beside it.

    Parameters
    ----------
    profiles : FilmProfiles
    path : str or Path
        The profile file (overwritten). If ``profiles.series`` is not empty,
        :func:`series_path` of it is written too.
    layout : {"long", "wide"}
        The long layout writes every (t, r) pair, NaN included, and h_err;
        the wide layout has no h_err (refused if the profiles have one).
    r_unit, h_unit, time_unit : str
        Units from the unit table.

    Returns
    -------
    list of Path
        The files written.
    """
    path = Path(path)
    if layout not in ("long", "wide"):
        raise ValueError(f"layout must be 'long' or 'wide', got {layout!r}")
    if layout == "wide" and profiles.h_err is not None:
        raise ValueError("the wide layout has no h_err; use layout='long'")
    rs = tab.factor(r_unit, "m", "r_unit", None)[0]
    hs = tab.factor(h_unit, "m", "h_unit", None)[0]
    ts = tab.factor(time_unit, "s", "time_unit", None)[0]
    lines = ["# ehd_pipeline SFA film-thickness profiles (see ehd_pipeline.io.sfa_csv)"]
    lines += _meta_lines(profiles)
    t, r, h = profiles.t / ts, profiles.r / rs, profiles.h / hs
    f = tab.fmt_number
    if layout == "long":
        err = None if profiles.h_err is None else profiles.h_err / hs
        header = [f"t [{time_unit}]", f"r [{r_unit}]", f"h [{h_unit}]"]
        if err is not None:
            header.append(f"h_err [{h_unit}]")
        lines.append(",".join(header))
        for i in range(t.size):
            for j in range(r.size):
                row = [f(t[i]), f(r[j]), f(h[i, j])]
                if err is not None:
                    row.append(f(err[i, j]))
                lines.append(",".join(row))
    else:
        lines.append(f"# h_unit: {h_unit}")
        lines.append(",".join([f"t [{time_unit}] \\ r [{r_unit}]"] + [f(x) for x in r]))
        for i in range(t.size):
            lines.append(",".join([f(t[i])] + [f(x) for x in h[i]]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    written = [path]
    if profiles.series:
        sp = series_path(path)
        units = {
            "time": time_unit,
            "motor_position": r_unit,
            "spring_deflection": "nm",
            "central_separation": h_unit,
            "force": "mN",
        }
        names = list(profiles.series)
        scales = [tab.factor(units[n], _SERIES_UNITS[n], n, None)[0] for n in names]
        out = [",".join(f"{n} [{units[n]}]" for n in names)]
        arrays = [profiles.series[n] / s for n, s in zip(names, scales)]
        for i in range(arrays[0].size):
            out.append(",".join(f(a[i]) for a in arrays))
        sp.write_text("\n".join(out) + "\n", encoding="utf-8")
        written.append(sp)
    return written


def detect_sfa_csv(path) -> bool:
    """True if the first non-comment line is a long or wide SFA header (never raises)."""
    line = tab.first_content_line(path)
    try:
        return line is not None and _layout(line) is not None
    except ValueError:
        return False


FORMAT = FormatDescription(
    name="sfa-csv",
    label="SFA film-thickness profiles (CSV, long or wide layout)",
    suffixes=(".csv", ".tsv", ".txt"),
    detect=detect_sfa_csv,
    loader=load_sfa_csv,
    kind="sfa",
)
