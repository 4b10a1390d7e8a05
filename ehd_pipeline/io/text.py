r"""Our generic delimited-text format for force curves ("ehd-text"), reader and writer.

Any lab can export to it from a spreadsheet or a script; :func:`write_text`
writes it, so files round-trip.

Specification
-------------
A UTF-8 text file (suffix ``.csv``, ``.tsv`` or ``.txt``)::

    # spring_constant: 0.05 N/m
    # sensitivity: 40 [nm/V]
    # instrument: home-built colloid-probe AFM
    time [s], height_piezo [nm], deflection [nm], segment
    0.0000, 1500.0, 0.02, approach
    0.0005, 1499.0, 0.01, approach
    ...

1. **Comments and metadata.** Lines starting with ``#`` are comments. A
   comment of the form ``# key: value [unit]`` (the brackets are optional:
   ``# spring_constant: 0.05 N/m`` works too) is metadata. Keys of
   :data:`ehd_pipeline.data.METADATA` are read with their units converted
   to SI (a number without a unit is taken to be in SI already); any other
   key is kept, as text, under the curve's ``metadata["extra"]``.
2. **Header row.** The first line that is neither a comment nor blank names
   the columns, each as ``name [unit]``; the delimiter is a tab if this line
   has one, a comma otherwise (all rows use the same). Columns, each at
   most once, in any order:

   =================  ====================================  =========
   column             units                                 required
   =================  ====================================  =========
   ``time``           ns, us (µs), ms, s, min               yes
   ``height_piezo``   pm, nm, um (µm), mm, cm, m, Å         yes (or
   ``height_measured`` the same                             height_measured)
   ``deflection``     a length, or V/mV (times the          one of
                      ``sensitivity`` [m/V], from the        these
                      metadata or the ``sensitivity=``       two
                      override)
   ``force``          fN, pN, nN, uN (µN), mN, N
   ``segment``        none; 0-3 or approach, retract,       no (all 0)
                      pause, modulation
   ``curve``          none; an integer curve number         no
   =================  ====================================  =========

   Heights decrease on approach, deflection is positive under repulsion
   (the conventions of :mod:`ehd_pipeline.data`).
3. **Rows.** One value per column, every value finite (no empty cells, NaN
   or inf: a force curve has no missing points).
4. **Several curves** per file: either a ``curve`` column (rows grouped by
   its value, in order of first appearance) or, without it, blocks of rows
   separated by blank lines. Each curve's ``metadata["index"]`` is its
   ``curve`` value or block number; the file's metadata apply to all.
5. ``spring_constant`` must be in the file or supplied (keyword override),
   and ``sensitivity`` too when deflection is in volts; all missing keys are
   named at once (:class:`~ehd_pipeline.errors.MissingMetadataError`).

Errors (:class:`~ehd_pipeline.errors.FormatError`) name the file, the line
and the column: unknown column or unit (listing the allowed ones), missing
column, wrong number of values, non-numbers, non-finite values.

Detection: the first non-comment line is a header row whose cells are all
``name [unit]`` with names of the table above, including ``time`` and
``height_piezo``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data import METADATA, SEGMENT_CODES, ForceCurve, file_sha256
from ..errors import FormatError, MissingMetadataError
from . import _tabular as tab
from ._plausibility import check_curve, flag
from .registry import FormatDescription

__all__ = ["load_text", "write_text", "detect_text", "TEXT_COLUMNS", "FORMAT"]

#: Column name -> SI unit of the generic text format (``curve`` and ``segment`` have none).
TEXT_COLUMNS = {
    "time": "s",
    "height_piezo": "m",
    "height_measured": "m",
    "deflection": "m",
    "force": "N",
    "segment": "",
    "curve": "",
}
_SEGMENT_NAMES = {name: code for code, name in SEGMENT_CODES.items()}
_SEGMENT_NAMES.update({"extend": 0, "retract": 1, "approach": 0})
_NOT_WRITTEN = ("path", "sha256", "format", "index", "extra")


def _check_overrides(overrides, path):
    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown metadata override(s) {unknown}; known keys: {list(METADATA)}", path
        )


def _segment_codes(values: list[str], rows, path) -> np.ndarray:
    out = np.empty(len(values), np.int8)
    for i, v in enumerate(values):
        key = v.strip().lower()
        if key in _SEGMENT_NAMES:
            out[i] = _SEGMENT_NAMES[key]
            continue
        try:
            x = float(key)
        except ValueError:
            x = None
        if x is None or x != int(x) or int(x) not in SEGMENT_CODES:
            raise FormatError(
                f"line {rows[i][0]}, column 'segment': {v!r} is not a segment; allowed: "
                f"{', '.join(f'{c} ({n})' for c, n in SEGMENT_CODES.items())}",
                path,
            )
        out[i] = int(x)
    return out


def load_text(path, **overrides) -> list[ForceCurve]:
    """Load the force curves of a generic text file (see the module docstring).

    Parameters
    ----------
    path : str or Path
    **overrides
        Metadata in SI units replacing or supplying the file's, e.g.
        ``spring_constant`` [N/m], ``sensitivity`` [m/V].

    Returns
    -------
    list of ForceCurve
        In SI units, one per curve of the file.

    Raises
    ------
    FormatError, MissingMetadataError
    """
    path = Path(path)
    _check_overrides(overrides, path)
    tf = tab.split_file(path)
    hno = tf.header[0]
    cells = tf.header_cells()
    names = [c.name for c in cells]
    unknown = [n for n in names if n not in TEXT_COLUMNS]
    if unknown:
        raise FormatError(
            f"line {hno}: unknown column(s) {unknown}; allowed: {list(TEXT_COLUMNS)}", path
        )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FormatError(f"line {hno}: column(s) {dup} named more than once", path)
    missing = [n for n in ("time",) if n not in names]
    if "height_piezo" not in names and "height_measured" not in names:
        missing.append("height_piezo (or height_measured)")
    if ("deflection" in names) == ("force" in names):
        missing.append("deflection or force (exactly one)")
    if missing:
        raise FormatError(
            f"line {hno}: missing column(s) {missing}; the header must name "
            "time, height_piezo (or height_measured) and deflection or force",
            path,
        )
    if not tf.blocks:
        raise FormatError(f"the file has a header (line {hno}) but no data rows", path)
    meta, extra = tab.metadata_from_lines(tf.meta_lines, path)
    meta.update({k: v for k, v in overrides.items() if v is not None})
    # units (checked before reading rows, so a bad unit is reported first)
    scales = {}
    volts = False
    for c in cells:
        si = TEXT_COLUMNS[c.name]
        where = f"line {hno}, column {c.name!r}"
        if si == "":
            if c.unit:
                raise FormatError(f"{where}: takes no unit, got [{c.unit}]", path)
            continue
        if c.name == "deflection" and c.unit in tab.UNITS["V"]:
            scales[c.name] = tab.factor(c.unit, "V", where, path)[0]
            volts = True
            continue
        if not c.unit:
            raise FormatError(
                f"{where}: no unit; write it in brackets, e.g. '{c.name} "
                f"[{'nm' if si == 'm' else si}]'; allowed: {tab.allowed(si)}",
                path,
            )
        if c.name == "deflection":
            if c.unit not in tab.UNITS["m"]:
                raise FormatError(
                    f"{where}: unknown unit {c.unit!r}; allowed: {tab.allowed('m')}, "
                    f"or volts ({tab.allowed('V')}) with a sensitivity",
                    path,
                )
        scales[c.name] = tab.factor(c.unit, si, where, path)[0]
    need = [k for k in ("spring_constant",) if k not in meta]
    if volts and "sensitivity" not in meta:
        need.append("sensitivity")
    if need:
        raise MissingMetadataError(need, path)

    text_cols = {names.index(n) for n in ("segment",) if n in names}
    rows_all = [r for b in tf.blocks for r in b]
    cols = tab.parse_numbers(rows_all, len(names), tf.delimiter, path, names, text_cols=text_cols)
    data = dict(zip(names, cols))
    for name in names:
        if name in ("segment",):
            continue
        bad = tab.first_bad(data[name], rows_all)
        if bad is not None:
            raise FormatError(
                f"line {bad}, column {name!r}: empty or non-finite value "
                "(a force curve has no missing points)",
                path,
            )
    segment = (
        _segment_codes(data["segment"], rows_all, path)
        if "segment" in data
        else np.zeros(len(rows_all), np.int8)
    )
    # the groups (curves)
    if "curve" in data:
        cv = data["curve"]
        bad = np.nonzero(cv != np.round(cv))[0]
        if bad.size:
            raise FormatError(
                f"line {rows_all[bad[0]][0]}, column 'curve': {cv[bad[0]]!r} is not an integer",
                path,
            )
        labels, first = np.unique(cv, return_index=True)
        groups = [(int(lab), np.nonzero(cv == lab)[0]) for lab in labels[np.argsort(first)]]
    else:
        groups, start = [], 0
        for i, b in enumerate(tf.blocks):
            groups.append((i, np.arange(start, start + len(b))))
            start += len(b)
    sha = file_sha256(path)
    base = dict(meta)
    base.update({"format": "ehd-text", "path": str(path), "sha256": sha})
    if extra:
        base["extra"] = extra
    out = []
    for label, idx in groups:
        columns = {}
        for name in names:
            if name in ("curve", "segment"):
                continue
            values = data[name][idx] * scales[name]
            if name == "deflection" and volts:
                values = values * meta["sensitivity"]
            columns[name] = values
        columns["segment"] = segment[idx]
        t = columns["time"]
        if t.size > 1 and np.any(np.diff(t) < 0):
            i = int(np.argmax(np.diff(t) < 0))
            raise FormatError(
                f"line {rows_all[idx[i + 1]][0]}, column 'time': time decreases "
                f"(curve {label}); rows must be in time order",
                path,
            )
        m = dict(base)
        m["index"] = label
        m["extra"] = dict(base.get("extra") or {})
        for finding in check_curve(columns, m):
            flag(m["extra"], finding)
        out.append(ForceCurve(columns, m))
    return out


def _text_unit(si: str, length_unit: str, force_unit: str) -> str:
    return {"s": "s", "m": length_unit, "N": force_unit}[si]


def write_text(
    curves, path, *, delimiter: str | None = None, length_unit: str = "nm", force_unit: str = "nN"
) -> Path:
    """Write force curves in the generic text format (see the module docstring).

    Parameters
    ----------
    curves : ForceCurve or sequence of ForceCurve
        Several curves get a ``curve`` column (their ``metadata["index"]``,
        or their position when the indices repeat).
    path : str or Path
        Output file; existing files are overwritten.
    delimiter : str, optional
        ``","`` or ``"\t"``; default tab for ``.tsv``, comma otherwise.
    length_unit, force_unit : str
        Units of the height/deflection and force columns (from the unit table).

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    The raw columns are written (``force`` only when the curve stores
    force, not deflection) with 17 significant digits, so reading back gives
    the same values to rounding of the unit conversion. Metadata common to
    all curves are written as ``# key: value [unit]`` in SI units, except
    ``path``, ``sha256``, ``format``, ``index`` (which describe the source
    file) and ``extra`` (free-form, not necessarily one line of text).
    """
    path = Path(path)
    if isinstance(curves, ForceCurve):
        curves = [curves]
    curves = list(curves)
    if not curves:
        raise ValueError("write_text needs at least one curve")
    if delimiter is None:
        delimiter = "\t" if path.suffix.lower() == ".tsv" else ","
    if delimiter not in (",", "\t"):
        raise ValueError(f"delimiter must be ',' or a tab, got {delimiter!r}")
    for u, si in ((length_unit, "m"), (force_unit, "N")):
        tab.factor(u, si, "write_text unit", None)
    names = [
        n
        for n in ("time", "height_piezo", "height_measured", "deflection", "force")
        if n in curves[0].columns
    ]
    for c in curves[1:]:
        if [n for n in names] != [
            n
            for n in ("time", "height_piezo", "height_measured", "deflection", "force")
            if n in c.columns
        ]:
            raise ValueError("all curves written to one file must have the same columns")
    several = len(curves) > 1
    indices = [c.metadata.get("index", i) for i, c in enumerate(curves)]
    if len(set(indices)) != len(indices):
        indices = list(range(len(curves)))
    common = {}
    for k, v in curves[0].metadata.items():
        if k in _NOT_WRITTEN:
            continue
        if all(c.metadata.get(k) == v for c in curves[1:]):
            common[k] = v
    lines = ["# ehd_pipeline generic text format (see ehd_pipeline.io.text)"]
    for k, v in common.items():
        unit = METADATA[k].unit
        if isinstance(v, float):
            lines.append(f"# {k}: {tab.fmt_number(v)}" + (f" [{unit}]" if unit else ""))
        else:
            text = str(v).replace("\n", " ")
            lines.append(f"# {k}: {text}")
    units = {
        n: _text_unit(
            "s" if n == "time" else ("N" if n == "force" else "m"), length_unit, force_unit
        )
        for n in names
    }
    header = [f"{n} [{units[n]}]" for n in names] + ["segment"] + (["curve"] if several else [])
    lines.append(delimiter.join(header))
    scales = {
        n: tab.factor(units[n], "N" if n == "force" else ("s" if n == "time" else "m"), "", None)[0]
        for n in names
    }
    for ci, c in zip(indices, curves):
        arrays = [c.columns[n] / scales[n] for n in names]
        seg = c.segment
        for i in range(len(c)):
            row = [tab.fmt_number(a[i]) for a in arrays] + [str(int(seg[i]))]
            if several:
                row.append(str(ci))
            lines.append(delimiter.join(row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def detect_text(path) -> bool:
    """True if the first non-comment line is our header row (never raises)."""
    line = tab.first_content_line(path, max_line=65536)
    if line is None:
        return False
    try:
        names = tab.looks_like_cells(line)
    except ValueError:
        return False
    return (
        names is not None
        and all(n in TEXT_COLUMNS for n in names)
        and "time" in names
        and ("height_piezo" in names or "height_measured" in names)
    )


FORMAT = FormatDescription(
    name="ehd-text",
    label="ehd_pipeline generic delimited text (force curves)",
    suffixes=(".csv", ".tsv", ".txt"),
    detect=detect_text,
    loader=load_text,
    kind="afm",
)
