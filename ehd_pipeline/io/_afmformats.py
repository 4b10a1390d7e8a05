"""Adaptation of afmformats datasets to :class:`~ehd_pipeline.data.ForceCurve` (private).

The format modules ``jpk``, ``igor``, ``afm_workshop``, ``ntmdt``,
``chiaro``, ``afmformats_hdf5`` and ``afmformats_tab`` read their files with the
`afmformats <https://afmformats.readthedocs.io>`_ recipe loaders and hand
the datasets (``{"data": columns, "metadata": dict}``) to :func:`load`
here, which

* maps afmformats' columns and metadata keys onto ours with the tables
  :data:`COLUMN_MAP` and :data:`METADATA_MAP` (afmformats already works in
  SI units, so the maps rename and do not scale); metadata without a key
  of ours are kept under ``metadata["extra"]`` with afmformats' name;
* stores the force as **deflection** [m] = force / spring constant when the
  file states its spring constant (the deflection is what was measured;
  the force then follows the spring constant in the metadata, including a
  user-supplied one), and as **force** [N] when the file stores forces but
  no spring constant (the deflection is then derived on access and raises
  :class:`~ehd_pipeline.errors.MissingMetadataError` until a spring
  constant is supplied);
* applies metadata overrides (SI units): afmformats' own ``meta_override``
  for the formats whose recipe converts volts to newtons itself (JPK,
  AFM Workshop, NT-MDT), otherwise by rescaling the deflection
  (``sensitivity``: deflection x new / file value; ``spring_constant``:
  replaces the file's value, so force = deflection x new value);
* builds a time base from the sampling rate where the file has none;
* names every missing metadata item at once
  (:class:`~ehd_pipeline.errors.MissingMetadataError`) and turns every
  other failure of afmformats (whose errors derive from ``BaseException``)
  or of its dependencies into :class:`~ehd_pipeline.errors.FormatError`.

Loading is eager: all columns of all curves are read before :func:`load`
returns, so a corrupt data block is reported at load time.
"""

from __future__ import annotations

import gc
import math
import pathlib
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from .. import _calibration
from ..data import METADATA, ForceCurve, file_sha256
from ..errors import EhdError, FormatError, MissingMetadataError
from ._plausibility import check_curve, check_positions, flag

__all__ = ["COLUMN_MAP", "METADATA_MAP", "AfmRecipe", "recipe_loader", "check_overrides", "load"]

#: afmformats column -> our column (``force`` is handled apart, see the module docstring).
COLUMN_MAP = MappingProxyType(
    {
        "height (piezo)": "height_piezo",
        "height (measured)": "height_measured",
        "segment": "segment",
        "time": "time",
    }
)

#: afmformats metadata key -> our metadata key (both in SI units).
#: Keys absent here go to ``metadata["extra"]`` under afmformats' name;
#: :data:`DROPPED_KEYS` are replaced by our own values.
METADATA_MAP = MappingProxyType(
    {
        "spring constant": "spring_constant",
        "sensitivity": "sensitivity",
        "speed approach": "speed_approach",
        "speed retract": "speed_retract",
        "rate approach": "rate",
        "z range": "ramp_size",
        "setpoint": "setpoint",
        "instrument": "instrument",
        "software": "software",
        "date": "date",
        "time": "time_of_day",
        "grid index x": "grid_index_x",
        "grid index y": "grid_index_y",
        "grid shape x": "grid_shape_x",
        "grid shape y": "grid_shape_y",
        "grid size x": "grid_size_x",
        "grid size y": "grid_size_y",
        "position x": "position_x",
        "position y": "position_y",
    }
)

#: afmformats metadata keys that our loaders set themselves.
DROPPED_KEYS = frozenset({"path", "format"})

#: Our override key -> afmformats' ``meta_override`` key (calibration only).
CALIBRATION_KEYS = MappingProxyType(
    {
        "spring_constant": "spring constant",
        "sensitivity": "sensitivity",
    }
)
_FROM_AFM = {v: k for k, v in CALIBRATION_KEYS.items()}

#: Metadata keys a user may not override (they describe the file, not the experiment).
_NOT_OVERRIDABLE = frozenset({"path", "sha256", "format", "index", "extra"})
#: Override keys that must be positive numbers.
_POSITIVE = frozenset(
    {"spring_constant", "sensitivity", "rate", "speed_approach", "speed_retract", "probe_radius"}
)

#: afmformats segment numbers -> our segment codes, per imaging mode
#: (JPK creep-compliance files have extend, pause, retract).
_SEGMENT_MAPS = MappingProxyType(
    {
        "force-distance": (0, 1),
        "creep-compliance": (0, 2, 1),
    }
)


@dataclass(frozen=True)
class AfmRecipe:
    """How one of our formats uses an afmformats recipe.

    Parameters
    ----------
    name, label : str
        Our format name and label (``metadata["format"]`` is ``name``).
    maker, suffix : str
        afmformats recipe to use (its ``maker`` and ``suffix``).
    native_calibration : bool
        The recipe converts volts to newtons itself and accepts
        ``spring constant`` / ``sensitivity`` in ``meta_override``.
    needs_calibration : bool
        The file holds no calibration at all: spring constant and
        sensitivity must be supplied before it can be read.
    single_height_is_piezo : bool
        The file has one height column (afmformats calls it "height
        (measured)"); it becomes ``height_piezo`` and
        ``extra["height_piezo_source"]`` says so (AFM Workshop, NT-MDT).
        Without it, a file with only a measured height keeps it as
        ``height_measured`` (no piezo height; the analysis uses the measured
        one), and a file with only ``tip position`` gets ``height_measured``
        = tip position - deflection (``extra["height_measured_source"]``).
    sensitivity_unit : str
        Unit of ``sensitivity`` for this format (NT-MDT: m/A).
    notes : mapping
        Format facts copied into every curve's ``metadata["extra"]``.
    before, after : callable(path) or None
        Hooks run before reading and after (also on failure), e.g. to drop
        afmformats' cache of open zip archives.
    fix_metadata : callable(dict) -> dict, or None
        Applied to afmformats' metadata of each curve before it is mapped
        onto ours, for recipes that hand over values in the file's own
        units (Optics11 Chiaro: set-point in uN, speeds in um/s).
    dropped_columns : mapping of str to str, or None
        afmformats columns (its names) not taken over, each with the
        reason, which every curve records in
        ``metadata["extra"]["dropped_columns"]`` (Optics11 Chiaro: its
        "height (measured)" is the instrument's indentation depth, not a
        height).
    """

    name: str
    label: str
    maker: str
    suffix: str
    native_calibration: bool = False
    needs_calibration: bool = False
    single_height_is_piezo: bool = False
    sensitivity_unit: str = "m/V"
    notes: Mapping[str, Any] | None = None
    before: Callable[[pathlib.Path], None] | None = None
    after: Callable[[pathlib.Path], None] | None = None
    fix_metadata: Callable[[dict], dict] | None = None
    dropped_columns: Mapping[str, str] | None = None


def recipe_loader(maker: str, suffix: str) -> Callable:
    """The loader function of afmformats' recipe for ``maker`` and ``suffix``."""
    import afmformats.formats as aff

    for rec in aff.formats_available:
        if rec.maker == maker and rec.suffix == suffix:
            return rec.loader
    raise ImportError(f"afmformats {_afm_version()} has no recipe for {maker!r} {suffix!r}")


def _afm_version() -> str:
    import afmformats

    return getattr(afmformats, "__version__", "?")


def check_overrides(overrides: Mapping[str, Any], path, unit: str | None = None) -> dict:
    """Validated metadata overrides (SI units); ``None`` values mean "not given".

    Raises
    ------
    FormatError
        An unknown or non-overridable key, or a value that is not a
        positive finite number where one is needed.
    """
    out = {}
    bad = [k for k in overrides if k not in METADATA or k in _NOT_OVERRIDABLE]
    if bad:
        allowed = [k for k in METADATA if k not in _NOT_OVERRIDABLE]
        raise FormatError(
            f"unknown metadata override(s) {', '.join(map(repr, bad))}; "
            f"allowed keys (SI units): {', '.join(allowed)}",
            path,
        )
    for key, value in overrides.items():
        if value is None:
            continue
        if key in _POSITIVE:
            value = _calibration.check_calibration(
                key,
                value,
                path=path,
                source="override",
                unit=unit if key == "sensitivity" else None,
            )
        out[key] = value
    return out


def _plain(value):
    """A metadata value as a plain Python object (no numpy scalars, no Paths)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, pathlib.PurePath):
        return str(value)
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return value


def _column(data, name: str, path, dtype=np.float64) -> np.ndarray:
    try:
        arr = np.asarray(data[name], dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(f"column {name!r} is not numeric ({exc})", path) from None
    if arr.ndim != 1:
        raise FormatError(f"column {name!r} must be 1-D, got shape {arr.shape}", path)
    return arr


def _segments(data, mode, path, table=None) -> np.ndarray:
    """Our segment codes from afmformats' segment column (integers or floats).

    ``table`` (segment number -> our code), when the loader knows it from the
    file (JPK: each segment's style), replaces the per-mode default.
    """
    table = tuple(table) if table is not None else _SEGMENT_MAPS.get(mode or "force-distance")
    if table is None:
        raise FormatError(
            f"imaging mode {mode!r} is not supported (only {', '.join(_SEGMENT_MAPS)})", path
        )
    try:
        raw = np.asarray(data["segment"])
        if raw.dtype.kind not in "biu":
            raw = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(f"column 'segment' is not numeric ({exc})", path) from None
    if raw.ndim != 1:
        raise FormatError(f"column 'segment' must be 1-D, got shape {raw.shape}", path)
    if raw.size:
        lo, hi = raw.min(), raw.max()
        bad = lo < 0 or hi >= len(table)
        if raw.dtype.kind == "f":
            bad = bad or not (np.isfinite(lo) and np.isfinite(hi)) or np.any(raw != np.round(raw))
        if bad:
            raise FormatError(
                f"column 'segment' holds values other than "
                f"{list(range(len(table)))} (imaging mode "
                f"{mode or 'force-distance'!r})",
                path,
            )
    if table == tuple(range(len(table))) and raw.dtype.kind in "biu":
        return raw.astype(np.int8)
    return np.asarray(table, dtype=np.int8)[raw.astype(np.intp)]


def grid_index(pos: float, size: float, center: float, n: int) -> int:
    """Index of the nearest of ``n`` pixel centres spanning ``size`` [m] around ``center`` [m]."""
    pitch = size / n
    centres = center - size / 2 + pitch * (np.arange(n) + 0.5)
    return int(np.argmin(np.abs(centres - pos)))


def _time_base(segment: np.ndarray, rates: Mapping[int, float]) -> np.ndarray:
    """Time [s] of each point from per-segment sampling rates [Hz], starting at 0."""
    n = segment.size
    if len(set(rates.values())) == 1:
        return np.arange(n, dtype=np.float64) * (1.0 / next(iter(rates.values())))
    dt = np.empty(n)
    for code, rate in rates.items():
        dt[segment == code] = 1.0 / rate
    t = np.empty(n)
    t[0] = 0.0
    np.cumsum(dt[:-1], out=t[1:])
    return t


def _metadata_items(md, path) -> dict:
    """afmformats metadata as a plain dict, parsed by afmformats' own converters.

    Lazy values (afmformats computes ``z range`` from the data) are skipped:
    we compute them from our columns.
    """
    from afmformats.meta import DEF_ALL, LazyMetaValue, parse_time

    if not isinstance(md, Mapping):
        raise FormatError("afmformats returned metadata that are not a mapping", path)
    out = {}
    for key in list(dict.keys(md)) if isinstance(md, dict) else list(md):
        value = dict.get(md, key) if isinstance(md, dict) else md[key]
        if key in DROPPED_KEYS:
            continue
        if isinstance(value, LazyMetaValue):
            if not str(key).startswith("grid index"):
                continue  # e.g. "z range": computed from our columns instead
            try:
                value = md[key]  # afmformats computes the grid index from the positions
            except Exception:  # noqa: BLE001 - an index it cannot compute is simply absent
                continue
        if key in DEF_ALL:
            try:
                value = DEF_ALL[key][2](value.strip() if isinstance(value, str) else value)
                if key == "time":
                    value = parse_time(value)  # "1:41:26 PM" -> "13:41:26", as afmformats does
            except Exception as exc:  # afmformats' converters raise ValueError, TypeError, ...
                raise FormatError(
                    f"metadata {key!r} = {value!r} is invalid "
                    f"({type(exc).__name__}: {_short(exc, 100)})",
                    path,
                ) from None
        out[str(key)] = _plain(value)
    return out


def _convert(
    dd,
    index: int,
    recipe: AfmRecipe,
    path: pathlib.Path,
    common: dict,
    overrides: dict,
    segment_codes=None,
) -> tuple[dict, dict]:
    """Columns and metadata of one afmformats dataset (ours, SI units)."""
    if not isinstance(dd, Mapping) or "data" not in dd or "metadata" not in dd:
        raise FormatError("afmformats returned an unexpected dataset structure", path)
    data = dd["data"]
    afm_meta = _metadata_items(dd["metadata"], path)
    if recipe.fix_metadata is not None:
        afm_meta = recipe.fix_metadata(dict(afm_meta))
    meta: dict[str, Any] = {}
    extra: dict[str, Any] = dict(recipe.notes or {})
    for key, value in afm_meta.items():
        ours = METADATA_MAP.get(key)
        if ours is None:
            extra[key] = value
        else:
            meta[ours] = value

    for ax in ("x", "y"):  # afmformats fills the grid index in only on attribute access
        keys = [f"position_{ax}", f"grid_size_{ax}", f"grid_shape_{ax}"]
        center = afm_meta.get(f"grid center {ax}")
        if f"grid_index_{ax}" not in meta and center is not None and all(k in meta for k in keys):
            meta[f"grid_index_{ax}"] = grid_index(
                float(meta[keys[0]]), float(meta[keys[1]]), float(center), int(meta[keys[2]])
            )

    cols: dict[str, np.ndarray] = {}
    dropped = dict(recipe.dropped_columns or {})
    for afm_name, ours in COLUMN_MAP.items():
        if afm_name in data and ours != "segment" and afm_name not in dropped:
            cols[ours] = _column(data, afm_name, path)
    if dropped:
        extra["dropped_columns"] = {k: v for k, v in dropped.items() if k in data}
    if "segment" in data:
        cols["segment"] = _segments(data, afm_meta.get("imaging mode"), path, segment_codes)
    if "force" not in data:
        raise FormatError("the file has no force/deflection column", path)
    force = _column(data, "force", path)
    if recipe.single_height_is_piezo and "height_piezo" not in cols and "height_measured" in cols:
        cols["height_piezo"] = cols.pop("height_measured")
        extra["height_piezo_source"] = (
            "the file's only height column (a z-sensor height, afmformats' 'height (measured)')"
        )
    if "height_piezo" not in cols and "height_measured" not in cols and "tip position" not in data:
        raise FormatError(
            "the file has no height column (neither 'height (piezo)', "
            "'height (measured)' nor 'tip position')",
            path,
        )
    n = force.size
    if n == 0:
        raise FormatError("the curve has no data points", path)
    for name, arr in cols.items():
        if arr.size != n:
            raise FormatError(f"column {name!r} has {arr.size} points, 'force' has {n}", path)
    _check_point_count(afm_meta, n, path)
    for afm_key, ours in _CALIBRATION_FIELDS.items():
        if afm_key in afm_meta and overrides.get(ours) is None:
            value = _calibration.check_calibration(
                ours,
                afm_meta[afm_key],
                path=path,
                field=afm_key,
                unit=recipe.sensitivity_unit if ours == "sensitivity" else None,
            )
            if METADATA_MAP.get(afm_key) == ours:
                meta[ours] = value
    if "segment" not in cols:
        cols["segment"] = np.zeros(n, dtype=np.int8)
        extra["segment_source"] = "not in the file: all points are segment 0"

    # force -> deflection with the spring constant the data were converted with
    k_file = meta.get("spring_constant")
    s_file = meta.get("sensitivity")
    if k_file is not None:
        try:
            k_file = float(k_file)
        except (TypeError, ValueError):
            raise FormatError(f"spring constant {k_file!r} is not a number", path) from None
        if not (math.isfinite(k_file) and k_file > 0):
            raise FormatError(f"the file's spring constant ({k_file!r} N/m) is not positive", path)
        deflection = force / k_file
        s_new = overrides.get("sensitivity")
        if s_new is not None and not recipe.native_calibration:
            if s_file:
                try:
                    deflection *= s_new / float(s_file)
                except (TypeError, ValueError):
                    raise FormatError(f"sensitivity {s_file!r} is not a number", path) from None
                extra["sensitivity_in_file"] = s_file
            else:
                extra["sensitivity_override"] = (
                    "recorded only: the file states no sensitivity to rescale its deflection from"
                )
        if "spring_constant" in overrides and not recipe.native_calibration:
            extra["spring_constant_in_file"] = k_file
        cols["deflection"] = deflection
    else:
        cols["force"] = force
        if "sensitivity" in overrides:
            extra["sensitivity_override"] = "recorded only: the file stores forces in N"

    if "height_piezo" not in cols and "height_measured" not in cols:
        # only a tip position: the base height is tip - deflection (data.py's convention)
        if "deflection" not in cols:
            raise MissingMetadataError(
                ["spring_constant"],
                path,
                hint="the file has no height column, only 'tip position'; the base height "
                "(tip position - force / spring constant) needs spring_constant=... [N/m]",
            )
        tip = _column(data, "tip position", path)
        if tip.size != n:
            raise FormatError(f"column 'tip position' has {tip.size} points, 'force' has {n}", path)
        cols["height_measured"] = tip - cols["deflection"]
        extra["height_measured_source"] = (
            "derived: the file's tip position - deflection (it has no height column)"
        )
    meta.update(overrides)
    ramp_from_header = "ramp_size" in meta
    # before a time base is built from the rate (the rate check needs the file's own time column)
    for finding in check_curve(cols, meta, ramp_from_header=ramp_from_header):
        flag(extra, finding)
    if "time" not in cols:
        rates = _rates(meta, afm_meta, overrides)
        if rates is None:
            extra["time_source"] = (
                "not in the file and no sampling rate known: supply rate=... [Hz] for a time base"
            )
        else:
            cols["time"] = _time_base(cols["segment"], rates)
            extra["time_source"] = (
                "not in the file: built from the sampling rate "
                f"({', '.join(f'{r:g}' for r in sorted(set(rates.values())))} Hz), "
                "starting at 0"
            )
    if not ramp_from_header:
        meta["ramp_size"] = float(np.ptp(cols.get("height_piezo", cols.get("height_measured"))))
    meta.update(common)
    meta["index"] = index
    meta["extra"] = extra
    return cols, meta


#: afmformats metadata keys holding calibrations -> our keys (checked at load).
_CALIBRATION_FIELDS = MappingProxyType(
    {
        "spring constant": "spring_constant",
        "sensitivity": "sensitivity",
        "rate approach": "rate",
        "rate retract": "rate",
        "speed approach": "speed_approach",
        "speed retract": "speed_retract",
    }
)


def _check_point_count(afm_meta: dict, n: int, path) -> None:
    """Refuse a curve with fewer or more points than its file declares (``point count``).

    afmformats' own exports (``.tab``, ``.h5``) state the exact number of
    points of each curve; a file cut short (or edited) holds fewer.
    """
    declared = afm_meta.get("point count")
    if declared is None or isinstance(declared, bool):
        return
    try:
        declared = int(declared)
    except (TypeError, ValueError, OverflowError):
        raise FormatError(
            f"metadata 'point count' = {declared!r} is not an integer", path
        ) from None
    if declared != n:
        raise FormatError(
            f"the file declares {declared} points ('point count') but holds {n}: "
            "it is truncated or was edited; re-export the curve from the original "
            "recording",
            path,
        )


def _rates(meta: dict, afm_meta: dict, overrides: dict):
    """Sampling rate [Hz] per segment code (0 approach, 1 retract, 2 pause), or None when unknown."""
    if "rate" in overrides:
        return {0: overrides["rate"]}
    ra = meta.get("rate")
    rr = afm_meta.get("rate retract", ra)
    if ra is None:
        return None
    try:
        ra, rr = float(ra), float(rr)
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(r) and r > 0 for r in (ra, rr)):
        return None
    return {0: ra} if ra == rr else {0: ra, 1: rr, 2: ra}


def load(
    path, recipe: AfmRecipe, loader: Callable, overrides: Mapping[str, Any], segment_codes=None
) -> list:
    """Read ``path`` with an afmformats recipe ``loader`` into ForceCurve objects.

    Parameters
    ----------
    path : str or Path
        The instrument file.
    recipe : AfmRecipe
        What the format needs (see :class:`AfmRecipe`).
    loader : callable
        afmformats' recipe loader, ``loader(path, meta_override=...)``.
    overrides : mapping
        Metadata overrides in SI units (our keys); ``None`` values are ignored.
    segment_codes : sequence of int, optional
        Our segment code of each afmformats segment number (default: by
        imaging mode, :data:`_SEGMENT_MAPS`).

    Returns
    -------
    list of ForceCurve
        One per curve, in file order, each with metadata ``path``,
        ``sha256``, ``format`` and ``index``.

    Raises
    ------
    MissingMetadataError
        Metadata needed for SI units (or for the time base) are absent:
        all of them are named at once.
    FormatError
        Anything else that keeps the file from being read.
    """
    path = pathlib.Path(path)
    ov = check_overrides(overrides, path, recipe.sensitivity_unit)
    missing: list[str] = []
    if recipe.needs_calibration:
        missing += [k for k in CALIBRATION_KEYS if k not in ov]
    if recipe.needs_calibration and any(k in missing for k in CALIBRATION_KEYS):
        raise MissingMetadataError(missing, path, hint=_hint(recipe, missing))
    afm_override = {}
    if recipe.native_calibration:
        afm_override = {CALIBRATION_KEYS[k]: ov[k] for k in CALIBRATION_KEYS if k in ov}
    afm_errors = _afm_errors()
    out_of_memory = False
    try:
        if recipe.before is not None:
            recipe.before(path)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                datasets = loader(path, meta_override=afm_override)
            except afm_errors.MissingMetaDataError as exc:
                keys = [_FROM_AFM.get(k, str(k)) for k in (getattr(exc, "meta_keys", None) or [])]
                missing += [k for k in keys if k not in missing]
                raise MissingMetadataError(
                    missing or ["spring_constant", "sensitivity"], path, hint=_hint(recipe, missing)
                ) from None
            if missing:
                raise MissingMetadataError(missing, path, hint=_hint(recipe, missing))
            if not isinstance(datasets, list) or not datasets:
                raise FormatError(f"{recipe.label}: the file holds no curve", path)
            common = {"path": str(path), "sha256": file_sha256(path), "format": recipe.name}
            parts = [
                _convert(dd, i, recipe, path, common, ov, segment_codes)
                for i, dd in enumerate(datasets)
            ]
            for i, found in check_positions([meta for _, meta in parts]).items():
                for finding in found:
                    flag(parts[i][1]["extra"], finding)
        notes = sorted(
            {
                str(w.message)
                for w in caught
                if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning))
            }
        )
        curves = []
        for cols, meta in parts:
            if notes:
                meta["extra"]["reader_warnings"] = notes
            curves.append(ForceCurve(cols, meta))
        return curves
    except EhdError:
        raise
    except (KeyboardInterrupt, SystemExit, GeneratorExit):
        raise
    except MemoryError:
        out_of_memory = True  # raised below, once the frames holding the memory are gone
    except RecursionError:
        raise FormatError(
            f"{recipe.label}: the file's structure is nested too deeply (corrupt?)", path
        ) from None
    except BaseException as exc:  # afmformats' own errors derive from BaseException
        raise FormatError(
            f"{recipe.label}: afmformats {_afm_version()} cannot read the file "
            f"({type(exc).__name__}: {_short(exc)})",
            path,
        ) from exc
    finally:
        if recipe.after is not None:
            try:
                recipe.after(path)
            except Exception:  # cache cleanup must not hide the real outcome
                pass
    if out_of_memory:
        gc.collect()
        raise FormatError(
            f"{recipe.label}: the file claims more data than fits in memory (corrupt header?)", path
        )


def _short(exc: BaseException, limit: int = 300) -> str:
    text = str(exc).replace("\n", " ")
    return text if len(text) <= limit else text[:limit] + "..."


#: Metadata keys with a command-line option of the ``ehd`` tool.
_CLI_FLAGS = MappingProxyType(
    {"spring_constant": "--spring-constant K", "sensitivity": "--sensitivity S"}
)


def _hint(recipe: AfmRecipe, missing: list[str]) -> str:
    kw = ", ".join(f"{k}=..." for k in missing)
    units = ", ".join(
        f"{k} in {recipe.sensitivity_unit if k == 'sensitivity' else METADATA[k].unit}"
        for k in missing
        if k in METADATA
    )
    cli = " ".join(_CLI_FLAGS[k] for k in missing if k in _CLI_FLAGS)
    cli = f", on the command line (ehd ... {cli})" if cli else ""
    it = "it" if len(missing) == 1 else "them"
    return (
        f"the {recipe.label} file does not store {it}; supply {it} as a keyword override "
        f"(ehd_pipeline.load(path, {kw}); {units}){cli}, "
        "or in the experiment's experiment.yaml under 'metadata'"
    )


def _afm_errors():
    import afmformats.errors

    return afmformats.errors
