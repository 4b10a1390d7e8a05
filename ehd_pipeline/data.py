"""The data model: :class:`ForceCurve` (AFM), :class:`FilmProfiles` (SFA) and
:class:`DynamicResponse` (oscillatory G', G'' against distance).

Units and conventions
---------------------
Everything inside the package is SI: metres, seconds, newtons, pascals,
volts. Loaders convert at the file boundary and nowhere else.

Signs and zeros (written down once, here and in the README):

* **Heights** (``height_piezo``, ``height_measured``) are the cantilever base
  position along the vertical axis pointing *away* from the sample, as JPK
  writes them: they *decrease* while the probe approaches the surface.
* **Deflection** [m] is positive when the cantilever bends away from the
  sample, i.e. under a repulsive force; **force** [N] = spring constant x
  deflection, positive = repulsive.
* **Tip position** = height + deflection: both point away from the sample,
  and a repulsive force bends the tip up, towards the base. In contact the
  tip therefore moves by less than the base (the sample yields by the
  rest); ``height - deflection`` would make it move by more, which no
  cantilever in series with a sample can do. Checked on the real JPK,
  Igor and afmformats files in ``tests/io/test_jpk.py``.
* **Separation** D = tip position - tip position at contact: positive out
  of contact, zero at the contact point, negative when indenting. The
  contact point is found by the analysis stages, not by the loaders.
* **Segments**: 0 approach (extend), 1 retract, 2 pause, 3 modulation;
  further codes are format specific and documented in the loader. Codes are
  int8 in 0 ... 127; a fractional, non-finite or out-of-range code is a
  :class:`FormatError` (never cast), as is an integer metadata value that is
  fractional, negative or not a number.

Raw arrays are never mutated: the arrays a curve holds are read-only, and
every "modifying" method returns a new object. A column that can be derived
from another (force from deflection, or the other way round) is stored once
and computed on access.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from . import _calibration
from .errors import FormatError, MissingMetadataError

__all__ = [
    "SEGMENT_CODES",
    "COLUMNS",
    "METADATA",
    "ForceCurve",
    "FilmProfiles",
    "DynamicResponse",
    "file_sha256",
]

#: Segment codes of :attr:`ForceCurve.segment`.
SEGMENT_CODES = MappingProxyType({0: "approach", 1: "retract", 2: "pause", 3: "modulation"})


@dataclass(frozen=True)
class Quantity:
    """One row of a column or metadata table: label, SI unit, Python type."""

    label: str
    unit: str
    dtype: type = float


#: Columns of a force curve: name -> (label, SI unit).
COLUMNS = MappingProxyType(
    {
        "time": Quantity("Time", "s"),
        "height_piezo": Quantity("Piezo height", "m"),
        "height_measured": Quantity("Measured height", "m"),
        "deflection": Quantity("Cantilever deflection", "m"),
        "force": Quantity("Force", "N"),
        "segment": Quantity("Segment", "", int),
    }
)

#: Metadata keys of a force curve or film-profile set: key -> (label, SI unit, type).
#: Loaders map their file's keys onto these; unknown keys are kept under
#: ``extra`` (a dict of the file's own key -> value) and never lost.
METADATA = MappingProxyType(
    {
        "spring_constant": Quantity("Spring constant", "N/m"),
        "sensitivity": Quantity("Deflection sensitivity", "m/V"),
        "speed_approach": Quantity("Approach speed", "m/s"),
        "speed_retract": Quantity("Retract speed", "m/s"),
        "rate": Quantity("Sampling rate", "Hz"),
        "ramp_size": Quantity("Ramp size (z range)", "m"),
        "probe_radius": Quantity("Probe radius", "m"),
        "instrument": Quantity("Instrument", "", str),
        "software": Quantity("Acquisition software", "", str),
        "format": Quantity("File format", "", str),
        "date": Quantity("Acquisition date", "", str),
        "time_of_day": Quantity("Acquisition time", "", str),
        "path": Quantity("Source file", "", str),
        "sha256": Quantity("SHA-256 of the source file", "", str),
        "index": Quantity("Index of the curve in its file", "", int),
        "grid_index_x": Quantity("Grid column (maps)", "", int),
        "grid_index_y": Quantity("Grid row (maps)", "", int),
        "position_x": Quantity("Stage x position", "m"),
        "position_y": Quantity("Stage y position", "m"),
        "grid_size_x": Quantity("Grid width (maps)", "m"),
        "grid_size_y": Quantity("Grid height (maps)", "m"),
        "grid_shape_x": Quantity("Grid points in x (maps)", "", int),
        "grid_shape_y": Quantity("Grid points in y (maps)", "", int),
        "setpoint": Quantity("Setpoint", "N"),
        # SFA
        "radius_of_curvature": Quantity("Radius of curvature of the surfaces", "m"),
        "viscosity": Quantity("Fluid viscosity", "Pa s"),
        "temperature": Quantity("Temperature", "K"),
        "fluid": Quantity("Fluid", "", str),
        "materials": Quantity("Surface materials", "", str),
        "layer_thickness": Quantity("Soft layer thickness", "m"),
        "coordinate": Quantity("Profile coordinate (radial or lateral)", "", str),
    }
)

#: Metadata each kind of measurement needs before forces can be computed.
REQUIRED_FORCE_METADATA = ("spring_constant",)


def file_sha256(path, chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _readonly(a, dtype=None) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def _unit_of(key: str, meta: Mapping[str, Any]) -> str | None:
    """A unit other than the key's SI one stated in ``extra`` (NT-MDT: sensitivity in m/A)."""
    stated = str((meta.get("extra") or {}).get(f"{key}_unit", ""))
    return stated.split()[0] if stated else None


#: Segment codes are stored as int8: 0 ... 127 (negative codes are not used).
_SEGMENT_MAX = int(np.iinfo(np.int8).max)


def _segment_codes(values, source) -> np.ndarray:
    """The ``segment`` column as read-only int8, or :class:`FormatError`.

    Codes must be integers in 0 ... 127: a float code with a fractional part
    (1.9), a non-finite one, a non-number or a code outside that range is an
    error naming the first offending point, never truncated or wrapped
    (numpy's cast would turn 1.9 into 1 and 200 into -56).
    """
    try:
        a = np.asarray(values)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(f"column 'segment' must hold integer codes: {exc}", source) from None
    if a.dtype.kind not in "biuf":
        raise FormatError(
            f"column 'segment' must hold integer codes 0-{_SEGMENT_MAX}, got "
            f"values of type {a.dtype}",
            source,
        )
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) | (a != np.round(a))
        if np.any(bad):
            i = int(np.argmax(bad.ravel()))
            raise FormatError(
                f"column 'segment' must hold integer codes; point {i} is {a.ravel()[i].item()!r}",
                source,
            )
    if a.size:
        bad = (a < 0) | (a > _SEGMENT_MAX)
        if np.any(bad):
            i = int(np.argmax(bad.ravel()))
            raise FormatError(
                f"column 'segment' codes must lie in 0-{_SEGMENT_MAX} (stored as "
                f"int8); point {i} is {a.ravel()[i].item()!r}",
                source,
            )
    return _readonly(a, np.int8)


def _integer(key: str, value, source) -> int:
    """A non-negative integer metadata value (an index or a count), or :class:`FormatError`.

    Accepts Python and numpy integers, floats with no fractional part and
    decimal strings; a bool, a fractional or non-finite float, any other string
    or a negative value is an error naming the key (never truncated).
    """
    number = value
    if isinstance(value, str):
        try:
            number = int(value.strip())
        except ValueError:
            number = None
    elif isinstance(value, (bool, np.bool_)):
        number = None
    elif isinstance(value, (float, np.floating)):
        number = int(value) if math.isfinite(value) and float(value).is_integer() else None
    elif not isinstance(value, (int, np.integer)):
        number = None
    if number is None:
        raise FormatError(f"metadata {key!r} must be an integer, got {value!r}", source)
    if number < 0:
        raise FormatError(
            f"metadata {key!r} must be >= 0 (an index or a count), got {value!r}", source
        )
    return int(number)


def _check_metadata(meta: Mapping[str, Any], source) -> dict:
    out = {}
    unknown = [k for k in meta if k not in METADATA and k != "extra"]
    if unknown:
        raise FormatError(
            f"unknown metadata key(s) {', '.join(map(repr, unknown))}; "
            f"known keys are listed in ehd_pipeline.data.METADATA",
            source,
        )
    for key, value in meta.items():
        if key == "extra":
            out[key] = MappingProxyType(dict(value))
            continue
        if value is None:
            continue
        q = METADATA[key]
        if q.dtype is float:
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise FormatError(
                    f"metadata {key!r} must be a number [{q.unit}], got {value!r}", source
                ) from None
            if not math.isfinite(value):
                raise FormatError(f"metadata {key!r} is not finite ({value!r})", source)
            if key in _calibration.KEYS:  # impossible calibrations, whichever loader read them
                _calibration.check_calibration(key, value, path=source, unit=_unit_of(key, meta))
        elif q.dtype is int:
            value = _integer(key, value, source)
        else:
            value = str(value)
        out[key] = value
    return out


@dataclass(frozen=True, eq=False)
class ForceCurve:
    """One AFM force-distance curve in SI units.

    Parameters
    ----------
    columns : mapping of str to array_like
        Raw columns, each 1-D and of equal length. Names from :data:`COLUMNS`:
        ``time`` [s] (optional: without it, time = point number / the
        ``rate`` metadata), ``height_piezo`` [m] and/or ``height_measured``
        [m] (at least one: files that record only a z-sensor height have no
        piezo height), ``segment`` (required, int codes
        of :data:`SEGMENT_CODES`), and exactly one of ``deflection`` [m] or
        ``force`` [N]; the other is derived with the spring constant.
    metadata : mapping
        Keys from :data:`METADATA`, values in the units listed there.

    Notes
    -----
    Arrays are copied on construction and made read-only. Use
    :meth:`with_metadata` or :meth:`replace_columns` to get a modified copy.
    """

    columns: Mapping[str, np.ndarray]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        source = self.metadata.get("path") if isinstance(self.metadata, Mapping) else None
        cols = dict(self.columns)
        unknown = [c for c in cols if c not in COLUMNS]
        if unknown:
            raise FormatError(f"unknown column(s) {unknown}; allowed: {list(COLUMNS)}", source)
        missing = [c for c in ("segment",) if c not in cols]
        if "height_piezo" not in cols and "height_measured" not in cols:
            missing.append("height_piezo or height_measured")
        if ("deflection" in cols) == ("force" in cols):
            missing_or_both = "both" if "deflection" in cols else "neither"
            raise FormatError(
                f"a force curve stores exactly one of 'deflection' or 'force' "
                f"(the other is derived), got {missing_or_both}",
                source,
            )
        if missing:
            raise FormatError(f"missing column(s) {missing}", source)
        fixed = {}
        n = None
        for name, values in cols.items():
            if name == "segment":
                arr = _segment_codes(values, source)
            else:
                try:
                    arr = _readonly(values, dtype=np.float64)
                except (TypeError, ValueError) as exc:
                    raise FormatError(f"column {name!r} must hold numbers: {exc}", source) from None
            if arr.ndim != 1:
                raise FormatError(f"column {name!r} must be 1-D, got shape {arr.shape}", source)
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise FormatError(f"column {name!r} has {arr.size} points, expected {n}", source)
            if name != "segment" and not np.all(np.isfinite(arr)):
                bad = int(np.count_nonzero(~np.isfinite(arr)))
                raise FormatError(
                    f"column {name!r} has {bad} non-finite value(s) (NaN/inf)", source
                )
            fixed[name] = arr
        if n == 0:
            raise FormatError("the curve has no data points", source)
        t = fixed.get("time", np.zeros(1))
        if np.any(np.diff(t) < 0):
            i = int(np.argmax(np.diff(t) < 0))
            raise FormatError(f"column 'time' is not monotonic (decreases after index {i})", source)
        object.__setattr__(self, "columns", MappingProxyType(fixed))
        object.__setattr__(
            self, "metadata", MappingProxyType(_check_metadata(self.metadata, source))
        )

    # -- access -------------------------------------------------------------
    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.columns:
            return self.columns[name]
        if name == "force":
            return _readonly(self.deflection * self._k())
        if name == "deflection":
            return _readonly(self.columns["force"] / self._k())
        if name == "time":
            return self.time
        if name == "tip_position":
            return self.tip_position()
        raise KeyError(f"no column {name!r}; available: {self.available_columns}")

    def __len__(self) -> int:
        return self.columns["segment"].size

    def __repr__(self) -> str:
        name = Path(self.metadata.get("path", "?")).name
        return (
            f"ForceCurve({name!r}, index={self.metadata.get('index', 0)}, "
            f"n_points={len(self)}, segments={self.segment_counts})"
        )

    def _k(self) -> float:
        k = self.metadata.get("spring_constant")
        if k is None:
            raise MissingMetadataError(["spring_constant"], self.metadata.get("path"))
        return k

    @property
    def available_columns(self) -> tuple[str, ...]:
        names = list(self.columns)
        if "time" not in names:
            names.insert(0, "time")
        names.append("force" if "deflection" in self.columns else "deflection")
        names.append("tip_position")
        return tuple(names)

    @property
    def time(self) -> np.ndarray:
        """Time [s]: the file's own, or point number / ``rate`` for files without a time base.

        Raises
        ------
        MissingMetadataError
            The file has no time column and no sampling rate is known.
        """
        if "time" in self.columns:
            return self.columns["time"]
        rate = self.metadata.get("rate")
        if rate is None or rate <= 0:
            raise MissingMetadataError(
                ["rate"],
                self.metadata.get("path"),
                hint="the file has no time base; supply the sampling rate [Hz] as "
                "load(path, rate=...), ehd ... --meta rate=..., or in experiment.yaml "
                "under 'metadata'",
            )
        return _readonly(np.arange(len(self), dtype=np.float64) / rate)

    @property
    def height_piezo(self) -> np.ndarray | None:
        """Piezo (base) height [m], decreasing on approach; None where the file has none.

        Files that record only a z-sensor height (``height_measured``) have no
        piezo height. The analysis does not need one: it uses the measured
        height whenever there is one (:meth:`tip_position` ``"auto"``, the
        ``height`` option of the analysis stages).
        """
        return self.columns.get("height_piezo")

    @property
    def height_measured(self) -> np.ndarray | None:
        """Height from the z sensor [m], or None where the file has none."""
        return self.columns.get("height_measured")

    @property
    def segment(self) -> np.ndarray:
        """Segment code per point (see :data:`SEGMENT_CODES`)."""
        return self.columns["segment"]

    @property
    def deflection(self) -> np.ndarray:
        """Cantilever deflection [m], positive under repulsion."""
        return self["deflection"]

    @property
    def force(self) -> np.ndarray:
        """Force on the probe [N], positive = repulsive."""
        return self["force"]

    @property
    def segment_counts(self) -> dict[int, int]:
        codes, counts = np.unique(self.segment, return_counts=True)
        return {int(c): int(n) for c, n in zip(codes, counts)}

    def tip_position(self, height: str = "auto") -> np.ndarray:
        """Tip position [m] = height + deflection (see the module docstring).

        Parameters
        ----------
        height : {"auto", "measured", "piezo"}
            Which height to use; "auto" takes the measured height when the
            file has one, the piezo height otherwise.
        """
        if height == "auto":
            height = "measured" if "height_measured" in self.columns else "piezo"
        if height not in ("measured", "piezo"):
            raise ValueError(f"height must be 'auto', 'measured' or 'piezo', got {height!r}")
        z = self.columns.get(f"height_{height}")
        if z is None:
            raise KeyError(f"{self.metadata.get('path')}: the curve has no height_{height} column")
        return _readonly(z + self.deflection)

    # -- derived copies -----------------------------------------------------
    def with_metadata(self, **updates) -> "ForceCurve":
        """A copy with metadata keys updated (values in SI units)."""
        meta = dict(self.metadata)
        meta.update(updates)
        return ForceCurve(self.columns, meta)

    def replace_columns(self, **columns) -> "ForceCurve":
        """A copy with some raw columns replaced (e.g. a corrected segment column)."""
        cols = dict(self.columns)
        cols.update(columns)
        return ForceCurve(cols, self.metadata)

    def missing_metadata(self, required=REQUIRED_FORCE_METADATA) -> tuple[str, ...]:
        """The required metadata keys this curve lacks."""
        return tuple(k for k in required if k not in self.metadata)


@dataclass(frozen=True, eq=False)
class FilmProfiles:
    """SFA film-thickness profiles h(r, t) derived from FECO, in SI units.

    Parameters
    ----------
    r : array_like, shape (n_r,)
        Radial positions [m] from the axis of the contact (or lateral
        positions along the spectrometer slit when ``metadata["coordinate"]``
        is ``"lateral"``); strictly increasing.
    t : array_like, shape (n_t,)
        Times [s] of the profiles; strictly increasing.
    h : array_like, shape (n_t, n_r)
        Film thickness [m]. NaN marks a point where no fringe was resolved.
    h_err : array_like, shape (n_t, n_r), optional
        One-standard-deviation uncertainty of ``h`` [m].
    series : mapping of str to array_like, optional
        The time series the SFA records, all on the time base
        ``series["time"]`` [s]: e.g. ``motor_position`` [m], ``force`` [N],
        ``spring_deflection`` [m], ``central_separation`` [m].
    metadata : mapping
        Keys from :data:`METADATA` (spring constant, radius of curvature,
        fluid, materials, layer thickness, viscosity, ...).
    """

    r: np.ndarray
    t: np.ndarray
    h: np.ndarray
    h_err: np.ndarray | None = None
    series: Mapping[str, np.ndarray] = field(default_factory=dict)
    metadata: Mapping[str, Any] = field(default_factory=dict)

    SERIES_UNITS = MappingProxyType(
        {
            "time": "s",
            "motor_position": "m",
            "force": "N",
            "spring_deflection": "m",
            "central_separation": "m",
        }
    )

    def __post_init__(self):
        source = self.metadata.get("path")
        r = _readonly(self.r, np.float64)
        t = _readonly(self.t, np.float64)
        h = _readonly(self.h, np.float64)
        for name, a in (("r", r), ("t", t)):
            if a.ndim != 1 or a.size == 0:
                raise FormatError(
                    f"{name!r} must be a non-empty 1-D array, got shape {a.shape}", source
                )
            if not np.all(np.isfinite(a)):
                raise FormatError(f"{name!r} has non-finite values", source)
            if a.size > 1 and np.any(np.diff(a) <= 0):
                raise FormatError(f"{name!r} must be strictly increasing", source)
        if h.shape != (t.size, r.size):
            raise FormatError(
                f"'h' must have shape (n_t, n_r) = {(t.size, r.size)}, got {h.shape}", source
            )
        if np.any(np.isinf(h)):
            raise FormatError("'h' has infinite values (use NaN for missing points)", source)
        if np.all(np.isnan(h)):
            raise FormatError("'h' has no finite value", source)
        h_err = None
        if self.h_err is not None:
            h_err = _readonly(self.h_err, np.float64)
            if h_err.shape != h.shape:
                raise FormatError(
                    f"'h_err' must have the shape of 'h' {h.shape}, got {h_err.shape}", source
                )
            if np.any(h_err[np.isfinite(h_err)] < 0):
                raise FormatError("'h_err' has negative uncertainties", source)
        series = {}
        if self.series:
            unknown = [k for k in self.series if k not in self.SERIES_UNITS]
            if unknown:
                raise FormatError(
                    f"unknown time series {unknown}; allowed: {list(self.SERIES_UNITS)}", source
                )
            if "time" not in self.series:
                raise FormatError("time series given without their 'time' base", source)
            n = None
            for k, v in self.series.items():
                a = _readonly(v, np.float64)
                if a.ndim != 1:
                    raise FormatError(f"series {k!r} must be 1-D", source)
                n = a.size if n is None else n
                if a.size != n:
                    raise FormatError(f"series {k!r} has {a.size} points, 'time' has {n}", source)
                if not np.all(np.isfinite(a)):
                    raise FormatError(f"series {k!r} has non-finite values", source)
                series[k] = a
            if np.any(np.diff(series["time"]) < 0):
                raise FormatError("series 'time' is not monotonic", source)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "h", h)
        object.__setattr__(self, "h_err", h_err)
        object.__setattr__(self, "series", MappingProxyType(series))
        object.__setattr__(
            self, "metadata", MappingProxyType(_check_metadata(self.metadata, source))
        )

    def __repr__(self) -> str:
        name = Path(self.metadata.get("path", "?")).name
        return f"FilmProfiles({name!r}, n_t={self.t.size}, n_r={self.r.size})"

    @property
    def central_thickness(self) -> np.ndarray:
        """h at the smallest |r| for every time [m] (the central film thickness)."""
        return self.h[:, int(np.argmin(np.abs(self.r)))]

    def with_metadata(self, **updates) -> "FilmProfiles":
        meta = dict(self.metadata)
        meta.update(updates)
        return dataclasses.replace(self, metadata=meta)


@dataclass(frozen=True, eq=False)
class DynamicResponse:
    r"""The small-amplitude oscillatory response ``G = G' + i G''`` against mean distance.

    Dynamic SFA / force-feedback AFM: at each mean separation ``D`` a small
    oscillation ``D(t) = D + Re(delta e^{i omega t})`` gives a force
    ``F_hat e^{i omega t}``; ``G = -F_hat/delta`` [N/m] (``G' > 0`` pushes back
    when the gap closes, ``G'' > 0`` dissipates; rigid wall ``G'' = 6 pi mu R^2
    omega / D``), as in :mod:`ehd_pipeline.solver.oscillation`.

    Parameters
    ----------
    distance : array_like (n,)
        Mean separation D [m] (the instrument's distance; a fit may shift its zero).
    storage, loss : array_like (n,)
        ``G'`` and ``G''`` [N/m].
    frequency : float
        Drive frequency f [Hz] (> 0).
    storage_err, loss_err : array_like (n,), optional
        One-standard-deviation uncertainties [N/m] (> 0).
    amplitude : float, optional
        Drive (separation) amplitude [m].
    metadata : mapping
        Keys of :data:`METADATA` (``radius_of_curvature`` or ``probe_radius``,
        ``viscosity``, ``fluid``, ``materials``, ``layer_thickness``, ...).
    """

    distance: np.ndarray
    storage: np.ndarray
    loss: np.ndarray
    frequency: float
    storage_err: np.ndarray | None = None
    loss_err: np.ndarray | None = None
    amplitude: float | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        source = self.metadata.get("path")
        D = _readonly(self.distance, np.float64)
        if D.ndim != 1 or D.size == 0:
            raise FormatError(
                f"'distance' must be a non-empty 1-D array, got shape {D.shape}", source
            )
        if not np.all(np.isfinite(D)):
            raise FormatError("'distance' has non-finite values", source)
        arrays = {"distance": D}
        for name in ("storage", "loss", "storage_err", "loss_err"):
            v = getattr(self, name)
            if v is None:
                arrays[name] = None
                continue
            a = _readonly(v, np.float64)
            if a.shape != D.shape:
                raise FormatError(
                    f"{name!r} must have the shape of 'distance' {D.shape}, got {a.shape}", source
                )
            if not np.all(np.isfinite(a)):
                raise FormatError(f"{name!r} has non-finite values", source)
            if name.endswith("_err") and np.any(a <= 0):
                raise FormatError(f"{name!r} must be > 0 N/m (one-sigma uncertainties)", source)
            arrays[name] = a
        f = self.frequency
        if (
            isinstance(f, bool)
            or not isinstance(f, (int, float, np.floating))
            or not math.isfinite(f)
            or f <= 0
        ):
            raise FormatError(f"'frequency' must be a finite number > 0 Hz, got {f!r}", source)
        if self.amplitude is not None and not (
            math.isfinite(self.amplitude) and self.amplitude > 0
        ):
            raise FormatError(f"'amplitude' must be > 0 m, got {self.amplitude!r}", source)
        for k, a in arrays.items():
            object.__setattr__(self, k, a)
        object.__setattr__(self, "frequency", float(f))
        object.__setattr__(
            self, "metadata", MappingProxyType(_check_metadata(self.metadata, source))
        )

    def __repr__(self) -> str:
        name = Path(self.metadata.get("path", "?")).name
        return f"DynamicResponse({name!r}, n={self.distance.size}, f={self.frequency:g} Hz)"

    @property
    def G(self) -> np.ndarray:
        """``G' + i G''`` [N/m]."""
        return self.storage + 1j * self.loss

    def with_metadata(self, **updates) -> "DynamicResponse":
        meta = dict(self.metadata)
        meta.update(updates)
        return dataclasses.replace(self, metadata=meta)
