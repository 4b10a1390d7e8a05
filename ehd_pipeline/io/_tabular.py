"""Shared pieces of our delimited-text formats (generic AFM text, SFA CSV).

* a small unit table: for every SI unit of :mod:`ehd_pipeline.data`, the
  units a file may use and their factors to SI;
* reading ``# key: value [unit]`` metadata lines and ``name [unit]``
  header cells;
* splitting a file into comment, header and data lines with line numbers
  (1-based, for error messages).

Private: the public behaviour is documented in :mod:`ehd_pipeline.io.text`
and :mod:`ehd_pipeline.io.sfa`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _calibration
from ..data import METADATA
from ..errors import FormatError

_MU = ("µ", "μ", "u")  # micro sign, Greek mu, ASCII u


def _prefixed(base: str, prefixes: dict[str, float]) -> dict[str, float]:
    out = {}
    for p, f in prefixes.items():
        if p == "u":
            for mu in _MU:
                out[mu + base] = f
        else:
            out[p + base] = f
    return out


_LEN = _prefixed("m", {"p": 1e-12, "n": 1e-9, "u": 1e-6, "m": 1e-3, "c": 1e-2, "": 1.0})
_LEN.update({"Å": 1e-10, "A": 1e-10})

#: SI unit -> {accepted unit: factor to SI}. Temperatures also accept °C (offset).
UNITS: dict[str, dict[str, float]] = {
    "m": _LEN,
    "s": {**_prefixed("s", {"n": 1e-9, "u": 1e-6, "m": 1e-3, "": 1.0}), "min": 60.0},
    "N": _prefixed("N", {"f": 1e-15, "p": 1e-12, "n": 1e-9, "u": 1e-6, "m": 1e-3, "": 1.0}),
    "V": _prefixed("V", {"u": 1e-6, "m": 1e-3, "": 1.0}),
    "N/m": {"N/m": 1.0, "mN/m": 1e-3, "pN/nm": 1e-3, "nN/nm": 1.0, "nN/um": 1e-3, "nN/µm": 1e-3},
    "m/V": {**{f"{u}/V": f for u, f in _LEN.items()}},
    "m/s": {**{f"{u}/s": f for u, f in _LEN.items()}},
    "Hz": {"Hz": 1.0, "kHz": 1e3, "MHz": 1e6},
    "Pa s": {
        "Pa s": 1.0,
        "Pa.s": 1.0,
        "Pa*s": 1.0,
        "mPa s": 1e-3,
        "mPa.s": 1e-3,
        "mPa*s": 1e-3,
        "cP": 1e-3,
        "P": 0.1,
    },
    "K": {"K": 1.0, "°C": 1.0, "degC": 1.0, "C": 1.0},
    "": {"": 1.0},
}
_TEMPERATURE_OFFSET = {"°C": 273.15, "degC": 273.15, "C": 273.15}

_CELL_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(?:\[([^\]]*)\])?\s*$")
_META_RE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_. ]*?)\s*:\s*(.*?)\s*$")
_VALUE_UNIT_RE = re.compile(
    r"^([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf|nan)\s*(?:\[([^\]]*)\]|(\S.*))?$",
    re.IGNORECASE,
)


def allowed(si_unit: str) -> str:
    """The accepted units for ``si_unit``, for error messages."""
    return ", ".join(u or "(none)" for u in UNITS[si_unit])


def factor(unit: str, si_unit: str, what: str, path) -> tuple[float, float]:
    """(scale, offset) such that SI = value * scale + offset.

    Raises
    ------
    FormatError
        ``unit`` is not accepted for ``si_unit``; the message names ``what``
        and lists the accepted units.
    """
    unit = (unit or "").strip()
    table = UNITS[si_unit]
    if unit not in table:
        compact = unit.replace(" ", "")
        hits = [u for u in table if u.replace(" ", "") == compact]
        if not hits:
            raise FormatError(f"{what}: unknown unit {unit!r}; allowed: {allowed(si_unit)}", path)
        unit = hits[0]
    offset = _TEMPERATURE_OFFSET.get(unit, 0.0) if si_unit == "K" else 0.0
    return table[unit], offset


@dataclass(frozen=True)
class Cell:
    """One header cell ``name [unit]``."""

    name: str
    unit: str


def parse_cell(text: str, path, line_no: int) -> Cell:
    m = _CELL_RE.match(text)
    if not m:
        raise FormatError(
            f"line {line_no}: header cell {text.strip()!r} is not 'name [unit]'", path
        )
    return Cell(m.group(1), (m.group(2) or "").strip())


def looks_like_cells(line: str, *, units: bool = False) -> list | None:
    """The header cells of ``line`` if every cell is 'name [unit]', else None.

    Returns the names, or with ``units=True`` the :class:`Cell` objects.
    """
    delim = "\t" if "\t" in line else ","
    cells = []
    for c in line.rstrip("\r\n").split(delim):
        m = _CELL_RE.match(c)
        if not m:
            return None
        cells.append(Cell(m.group(1), (m.group(2) or "").strip()) if units else m.group(1))
    return cells


@dataclass
class TextFile:
    """A delimited text file split into its parts.

    Attributes
    ----------
    meta_lines : list of (line number, key, value text)
    header : (line number, text) of the first non-comment line
    blocks : list of list of (line number, text)
        Data lines, split at blank lines.
    delimiter : str
        Tab if the header line has one, comma otherwise.
    """

    path: Path
    meta_lines: list = field(default_factory=list)
    header: tuple | None = None
    blocks: list = field(default_factory=list)
    delimiter: str = ","

    def header_cells(self) -> list:
        """The header line's cells (name and unit each), parsed; errors name its line."""
        hno, hline = self.header
        return [parse_cell(c, self.path, hno) for c in hline.rstrip("\r\n").split(self.delimiter)]


def split_file(path, *, max_bytes: int | None = None) -> TextFile:
    """Split a text file into metadata lines, header line and data blocks.

    Raises
    ------
    FormatError
        The file is not UTF-8 text, is empty or has no header line.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            text = fh.read() if max_bytes is None else fh.read(max_bytes)
    except UnicodeDecodeError as exc:
        raise FormatError(
            f"not UTF-8 text (byte {exc.start}); save the file as UTF-8", path
        ) from None
    tf = TextFile(path)
    current: list = []
    for no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            m = _META_RE.match(stripped)
            if m:
                tf.meta_lines.append((no, m.group(1).strip(), m.group(2)))
            continue
        if tf.header is None:
            if stripped:
                tf.header = (no, line)
                tf.delimiter = "\t" if "\t" in line else ","
            continue
        if not stripped:
            if current:
                tf.blocks.append(current)
                current = []
            continue
        current.append((no, line))
    if current:
        tf.blocks.append(current)
    if tf.header is None:
        raise FormatError(
            "the file has no header line (and no data); expected a header row "
            "naming the columns with units, e.g. 'time [s], height_piezo [nm], ...'",
            path,
        )
    return tf


def first_content_line(path, *, max_line: int = 1 << 20, max_lines: int = 10_000) -> str | None:
    """The first line that is neither blank nor a ``#`` comment, or None (never raises).

    For the content sniffers of the text formats: reads at most ``max_lines``
    lines of at most ``max_line`` characters; a file that is not UTF-8 text
    gives None.
    """
    try:
        with open(path, encoding="utf-8-sig", errors="strict") as fh:
            for _ in range(max_lines):
                line = fh.readline(max_line)
                if not line:
                    return None
                s = line.strip()
                if s and not s.startswith("#"):
                    return line
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return None


def parse_value_unit(text: str) -> tuple[float | None, str]:
    """``'0.05 N/m'`` or ``'0.05 [N/m]'`` -> (0.05, 'N/m'); (None, text) for text values."""
    m = _VALUE_UNIT_RE.match(text.strip())
    if not m:
        return None, text.strip()
    unit = (m.group(2) if m.group(2) is not None else (m.group(3) or "")).strip()
    return float(m.group(1)), unit


def metadata_from_lines(meta_lines, path, *, skip=()) -> tuple[dict, dict]:
    """Metadata in SI units from ``# key: value [unit]`` lines.

    Keys of :data:`~ehd_pipeline.data.METADATA` are converted (numbers with
    a unit from :data:`UNITS`; a bare number is taken to be in SI); other
    keys go to the returned ``extra`` dict as text. Keys in ``skip`` are
    returned in ``extra`` too (the caller handles them).

    Raises
    ------
    FormatError
        A known numeric key without a number, or with an unknown unit.
    """
    meta, extra = {}, {}
    for no, key, value in meta_lines:
        if key in skip or key not in METADATA:
            extra[key] = value
            continue
        q = METADATA[key]
        if q.dtype is float:
            x, unit = parse_value_unit(value)
            if x is None or not math.isfinite(x):
                raise FormatError(
                    f"line {no}: metadata {key!r} must be a finite number "
                    f"[{q.unit}], got {value!r}",
                    path,
                )
            scale, offset = factor(unit or q.unit, q.unit, f"line {no}: metadata {key!r}", path)
            meta[key] = x * scale + offset
            if key in _calibration.KEYS:
                _calibration.check_calibration(
                    key, meta[key], path=path, field=f"line {no}: # {key}"
                )
        elif q.dtype is int:
            try:
                meta[key] = int(value)
            except ValueError:
                raise FormatError(
                    f"line {no}: metadata {key!r} must be an integer, got {value!r}", path
                ) from None
        else:
            meta[key] = value
    return meta, extra


def parse_numbers(rows, n_cols: int, delimiter: str, path, names, *, text_cols=()) -> list:
    """Columns of floats from data lines; errors name the line and the column.

    ``text_cols`` (indices) are returned as lists of stripped strings.
    """
    cols = [[] for _ in range(n_cols)]
    for no, line in rows:
        cells = line.rstrip("\r\n").split(delimiter)
        if len(cells) != n_cols:
            raise FormatError(
                f"line {no}: {len(cells)} values, but the header names {n_cols} "
                f"columns ({', '.join(names)})",
                path,
            )
        for j, c in enumerate(cells):
            if j in text_cols:
                cols[j].append(c.strip())
                continue
            try:
                cols[j].append(float(c) if c.strip() else math.nan)
            except ValueError:
                raise FormatError(
                    f"line {no}, column {names[j]!r}: {c.strip()!r} is not a number", path
                ) from None
    return [c if j in text_cols else np.asarray(c, dtype=np.float64) for j, c in enumerate(cols)]


def first_bad(values: np.ndarray, rows, *, allow_nan=False) -> int | None:
    """Line number of the first non-finite (or infinite, if ``allow_nan``) value."""
    bad = np.isinf(values) if allow_nan else ~np.isfinite(values)
    if not np.any(bad):
        return None
    return rows[int(np.argmax(bad))][0]


def fmt_number(x: float) -> str:
    """Shortest text that reads back to the same float."""
    return "nan" if math.isnan(x) else repr(float(x))
