r"""Dynamic (oscillatory) response against distance as CSV: format ``dynamic-csv``.

One file holds one frequency. Layout (comma- or tab-separated, UTF-8)::

    # ehd_format: dynamic-response
    # frequency: 120 [Hz]                  required (Hz, kHz)
    # amplitude: 1.0 [nm]                  optional drive amplitude
    # radius_of_curvature: 2.0 [mm]        any key of ehd_pipeline.data.METADATA
    # viscosity: 1.0 [mPa s]
    distance [nm], storage [N/m], loss [N/m], storage_err [N/m], loss_err [N/m]
    1000.0, 0.0012, 38.1, 0.001, 0.05
    ...

- ``distance`` (the mean separation D) is required; then either ``storage``
  and ``loss`` (G', G'' [N/m], optional ``storage_err``/``loss_err``), or the
  raw lock-in columns ``force_amplitude`` [N], ``drive_amplitude`` [m] and
  ``phase`` [deg or rad] (optional ``force_amplitude_err``, ``phase_err``):
  with ``phase`` the phase of the force relative to the separation
  oscillation, ``G = -(|F|/|delta|) e^{i phase}`` (a rigid wall in the
  lubrication regime has phase -90 deg: the repulsive force is in phase with
  the closing velocity).
- Units: lengths pm ... m, forces fN ... N, stiffness N/m, mN/m, pN/nm,
  nN/nm, nN/um; phase ``deg`` or ``rad``. Every value must be finite;
  unknown columns or units are errors listing the allowed ones.
- The marker line ``# ehd_format: dynamic-response`` tells this format
  apart from the other CSV formats (content detection).

:func:`write_dynamic_csv` writes G', G'' (and errors) in this layout;
reading it back gives the same values (to 2e-16 relative: distances are
written in nm with 12 digits where that suffices).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..data import METADATA, DynamicResponse, file_sha256
from ..errors import FormatError
from . import _tabular as tab
from .registry import FormatDescription

__all__ = ["load_dynamic_csv", "write_dynamic_csv", "detect_dynamic_csv", "MARKER"]

MARKER = "dynamic-response"
_COLUMNS = {
    "distance": "m",
    "storage": "N/m",
    "loss": "N/m",
    "storage_err": "N/m",
    "loss_err": "N/m",
    "force_amplitude": "N",
    "drive_amplitude": "m",
    "phase": "rad",
    "force_amplitude_err": "N",
    "phase_err": "rad",
}
_PHASE = {"rad": 1.0, "deg": math.pi / 180.0, "°": math.pi / 180.0}
_OWN_META = ("ehd_format", "frequency", "amplitude")
_NOT_WRITTEN = ("path", "sha256", "format", "index", "extra")


def _column_factor(cell, path, line_no):
    si = _COLUMNS.get(cell.name)
    if si is None:
        raise FormatError(
            f"line {line_no}: unknown column {cell.name!r}; allowed: {', '.join(_COLUMNS)}", path
        )
    if si == "rad":
        if cell.unit not in _PHASE:
            raise FormatError(
                f"line {line_no}: column {cell.name!r}: unknown unit "
                f"{cell.unit!r}; allowed: deg, rad",
                path,
            )
        return _PHASE[cell.unit]
    return tab.factor(cell.unit or si, si, f"line {line_no}: column {cell.name!r}", path)[0]


def _own_number(extra, key, si_unit, path, *, required):
    if key not in extra:
        if required:
            raise FormatError(
                f"missing '# {key}: value [{si_unit}]' line (the drive {key} of the measurement)",
                path,
            )
        return None
    x, unit = tab.parse_value_unit(extra.pop(key))
    if x is None or not math.isfinite(x) or x <= 0:
        raise FormatError(f"'# {key}:' must be a finite number > 0 [{si_unit}]", path)
    return x * tab.factor(unit or si_unit, si_unit, f"metadata {key!r}", path)[0]


def load_dynamic_csv(path, **overrides) -> list[DynamicResponse]:
    """Read a dynamic-response CSV (see the module docstring).

    Parameters
    ----------
    path : str or Path
    **overrides
        Metadata in SI units replacing or supplying the file's
        (``frequency`` [Hz] and ``amplitude`` [m] too).

    Returns
    -------
    list of DynamicResponse
        One element.
    """
    path = Path(path)
    tf = tab.split_file(path)
    meta, extra = tab.metadata_from_lines(tf.meta_lines, path, skip=_OWN_META)
    if extra.pop("ehd_format", None) != MARKER:
        raise FormatError(f"missing marker line '# ehd_format: {MARKER}'", path)
    freq = overrides.pop("frequency", None)
    amp = overrides.pop("amplitude", None)
    freq = freq if freq is not None else _own_number(extra, "frequency", "Hz", path, required=True)
    amp = amp if amp is not None else _own_number(extra, "amplitude", "m", path, required=False)
    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown override(s) {unknown}; allowed: frequency, amplitude and "
            "the keys of ehd_pipeline.data.METADATA",
            path,
        )
    meta.update(overrides)
    hno = tf.header[0]
    cells = tf.header_cells()
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        raise FormatError(f"line {hno}: a column is named twice ({', '.join(names)})", path)
    factors = [_column_factor(c, path, hno) for c in cells]
    rows = [r for b in tf.blocks for r in b]
    if not rows:
        raise FormatError("no data rows after the header", path)
    cols = tab.parse_numbers(rows, len(cells), tf.delimiter, path, names)
    data = {}
    for name, fac, col in zip(names, factors, cols):
        bad = tab.first_bad(col, rows)
        if bad is not None:
            raise FormatError(f"line {bad}, column {name!r}: values must be finite", path)
        data[name] = col * fac
    if "distance" not in data:
        raise FormatError(f"line {hno}: no 'distance' column", path)
    G_cols = {"storage", "loss"} & set(data)
    raw_cols = {"force_amplitude", "drive_amplitude", "phase"} & set(data)
    if G_cols and raw_cols:
        raise FormatError(
            f"line {hno}: give storage/loss or force_amplitude/drive_amplitude/phase, not both",
            path,
        )
    if G_cols:
        if G_cols != {"storage", "loss"}:
            raise FormatError(f"line {hno}: 'storage' and 'loss' come together", path)
        storage, loss = data["storage"], data["loss"]
        s_err, l_err = data.get("storage_err"), data.get("loss_err")
    elif raw_cols == {"force_amplitude", "drive_amplitude", "phase"}:
        if np.any(data["drive_amplitude"] <= 0) or np.any(data["force_amplitude"] < 0):
            raise FormatError("drive_amplitude must be > 0 and force_amplitude >= 0", path)
        mod = data["force_amplitude"] / data["drive_amplitude"]
        G = -mod * np.exp(1j * data["phase"])
        storage, loss = G.real, G.imag
        s_err = l_err = None
        if "force_amplitude_err" in data and "phase_err" in data:
            # first-order propagation of independent amplitude and phase errors
            dm = data["force_amplitude_err"] / data["drive_amplitude"]
            dp = data["phase_err"]
            c, s = np.cos(data["phase"]), np.sin(data["phase"])
            s_err = np.hypot(c * dm, mod * s * dp)
            l_err = np.hypot(s * dm, mod * c * dp)
        if amp is None:
            amp = float(np.median(data["drive_amplitude"]))
    else:
        raise FormatError(
            f"line {hno}: need 'storage' and 'loss' [N/m], or "
            "'force_amplitude', 'drive_amplitude' and 'phase'",
            path,
        )
    meta.update(
        {"format": "dynamic-csv", "path": str(path), "sha256": file_sha256(path), "index": 0}
    )
    if extra:
        meta["extra"] = extra
    order = np.argsort(data["distance"], kind="stable")
    pick = lambda a: None if a is None else a[order]
    return [
        DynamicResponse(
            distance=data["distance"][order],
            storage=storage[order],
            loss=loss[order],
            frequency=float(freq),
            storage_err=pick(s_err),
            loss_err=pick(l_err),
            amplitude=amp,
            metadata=meta,
        )
    ]


def write_dynamic_csv(resp: DynamicResponse, path, *, distance_unit: str = "nm") -> Path:
    """Write ``resp`` as a dynamic-response CSV (G', G'' in N/m); returns the path."""
    path = Path(path)
    ds = tab.factor(distance_unit, "m", "distance_unit", None)[0]
    f = tab.fmt_number
    lines = [
        "# ehd_pipeline dynamic response (see ehd_pipeline.io.dynamic_csv)",
        f"# ehd_format: {MARKER}",
        f"# frequency: {f(resp.frequency)} [Hz]",
    ]
    if resp.amplitude is not None:
        lines.append(f"# amplitude: {f(resp.amplitude)} [m]")
    for k, v in resp.metadata.items():
        if k in _NOT_WRITTEN:
            continue
        unit = METADATA[k].unit
        lines.append(f"# {k}: {f(v)} [{unit}]" if isinstance(v, float) and unit else f"# {k}: {v}")
    cols = [
        ("distance", distance_unit, resp.distance),
        ("storage", "N/m", resp.storage),
        ("loss", "N/m", resp.loss),
    ]
    if resp.storage_err is not None and resp.loss_err is not None:
        cols += [("storage_err", "N/m", resp.storage_err), ("loss_err", "N/m", resp.loss_err)]
    lines.append(", ".join(f"{n} [{u}]" for n, u, _ in cols))

    def cell(x, scale):
        """x [SI] in the column's unit: 12 digits if they read back to 2e-16 (5e-8 m as
        50 nm, not 49.99999999999999), else the shortest exact text."""
        short = f"{x / scale:.12g}"
        return short if abs(float(short) * scale - x) <= 2e-16 * abs(x) else f(x / scale)

    scales = [ds] + [1.0] * (len(cols) - 1)
    for i in range(resp.distance.size):
        lines.append(", ".join(cell(c[2][i], sc) for c, sc in zip(cols, scales)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def detect_dynamic_csv(path) -> bool:
    """True if a ``# ehd_format: dynamic-response`` line precedes the header (never raises)."""
    try:
        with open(path, encoding="utf-8-sig", errors="strict") as fh:
            for _ in range(200):
                line = fh.readline(4096)
                if not line:
                    return False
                s = line.strip()
                if s and not s.startswith("#"):
                    return False
                if s.startswith("#") and "ehd_format" in s and MARKER in s:
                    return True
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return False


FORMAT = FormatDescription(
    name="dynamic-csv",
    label="Dynamic response G', G'' against distance (CSV)",
    suffixes=(".csv", ".tsv", ".txt"),
    detect=detect_dynamic_csv,
    loader=load_dynamic_csv,
    kind="dynamic",
)
