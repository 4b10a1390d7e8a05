"""The HDF5 results file: raw measurements, analyses and provenance in one schema.

Schema ``ehd-results/1``
------------------------
A results file is an HDF5 file (written with h5py) laid out as follows.
Every unit is SI; every dataset carries a ``unit`` attribute (``""`` for
dimensionless quantities and integer codes).

``/`` (root attributes, all required)
    ``ehd_pipeline_schema``
        ``"ehd-results/1"``: schema name and version. Readers refuse other
        names and newer versions.
    ``package_version``
        Version of ehd_pipeline that wrote the file.
    ``created``
        Creation time, ISO 8601 in UTC (``2026-12-13T11:30:00+00:00``).
    ``configuration``
        The configuration of the run as canonical JSON (keys sorted, no
        whitespace); ``"{}"`` when there is none.
    ``configuration_sha256``
        SHA-256 (hex) of the UTF-8 bytes of ``configuration``; checked on
        reading.

``/raw/<i>`` (one group per measurement, ``i`` = 0, 1, 2, ... in order)
    Attributes: ``ehd_kind`` (``"force_curve"``, ``"film_profiles"`` or
    ``"dynamic_response"``),
    every metadata key of the measurement that is set, under the names of
    :data:`ehd_pipeline.data.METADATA` and in the units listed there
    (e.g. ``spring_constant`` [N/m], ``sensitivity`` [m/V]); the provenance
    keys ``path`` (source file), ``sha256`` (of the source file), ``format``
    (loader name) and ``index`` (position of the measurement in its source
    file) are among them whenever the loader set them;
    ``metadata_units``: JSON object key -> unit of the metadata written;
    ``extra``: JSON object of the source file's own keys (keys become
    strings, and values that JSON cannot represent are stored as their
    ``str``).

    A force curve (``ehd_kind = "force_curve"``) holds one 1-D dataset per
    stored column of :class:`~ehd_pipeline.data.ForceCurve`, named as in
    :data:`ehd_pipeline.data.COLUMNS`: ``time`` [s], ``height_piezo`` [m],
    ``height_measured`` [m] (when measured), ``segment`` (int8 codes: 0
    approach, 1 retract, 2 pause, 3 modulation) and exactly one of
    ``deflection`` [m] or ``force`` [N] (the other is derived with the
    spring constant, so it is never stored twice).

    Film profiles (``ehd_kind = "film_profiles"``) hold ``r`` [m] (n_r),
    ``t`` [s] (n_t), ``h`` [m] (n_t x n_r, NaN where no fringe was
    resolved), optionally ``h_err`` [m] (same shape), and a group
    ``series`` with the recorded time series (``time`` [s],
    ``motor_position`` [m], ``force`` [N], ...).

    A dynamic response (``ehd_kind = "dynamic_response"``) holds
    ``distance`` [m], ``storage`` and ``loss`` [N/m] (G', G''), optionally
    ``storage_err`` and ``loss_err`` [N/m]; attributes ``frequency`` [Hz] and
    optionally ``amplitude`` [m] besides the metadata.

    Datasets of one or more elements are gzip-compressed with Fletcher-32
    checksums. Arrays are written with their exact values (float64), so a
    round trip is bit-exact.

``/analysis/<name>`` (one group per analysis; the group order is kept)
    Attributes: ``status`` (``"success"``, ``"failed"``, ...), ``message``,
    ``settings`` (JSON object: fit settings, scene, ...), ``stages`` (JSON
    array: the preprocessing stage list), ``stages_sha256`` (SHA-256 of the
    canonical JSON of the stage list; checked on reading), ``measurements``
    (int64 array of the ``/raw`` indices the analysis used; may be empty)
    and ``statistics`` (JSON object of scalar figures such as ``chisqr``,
    ``redchi``, ``nfev``).

    ``parameters/<pname>``: one float64 scalar dataset per fitted, fixed or
    derived parameter (the value) with attributes ``unit``, ``stderr`` (one
    standard error in the unit of the value; NaN when not estimated, always
    for a fixed parameter; the statistical error only), optionally
    ``uncertainty_terms`` (JSON object: further one-sigma contributions in the
    unit of the value, e.g. ``{"discretisation": ...}``, the EHD solver's own
    error), ``role`` (``"fitted"``: free in the fit,
    ``"fixed"``: held at its value, ``"derived"``: an estimate that was no
    fit parameter, e.g. a contact point), ``vary`` (bool; fitted and fixed
    parameters only), ``min`` and ``max`` (bounds of a free parameter in its
    unit, ``-inf``/``inf`` when open; NaN when not applicable) and ``init``
    (the start value of the fit; the value itself for a fixed parameter; NaN
    for derived values). Files written before these attributes existed read
    as ``role = "derived"``.

    ``correlations`` (optional): float64 (n x n) correlation matrix with the
    attribute ``parameters`` (JSON array: the names of its rows/columns).

    ``arrays/<aname>``: named numeric arrays (model curves, components,
    residuals, solver time series and fields), each with a ``unit`` and any
    further attributes of its :class:`NamedArray`.

    Residuals: one convention everywhere (reports included). A fit's
    ``residual`` array is ``(data - model) / sigma`` (dimensionless) with the
    attributes ``definition`` (that formula), ``sign`` (``"data - model"``),
    ``sigma`` (the name of the array holding sigma: ``"sigma"``, same shape,
    in the data's unit ``sigma_unit``), ``data`` and ``model`` (the names of the
    data and model arrays of the record) and ``sigma_source``; see
    :func:`residual_arrays`.

    Settings of a fit record (JSON, SI units): ``model`` and, for fits of force
    curves, ``fit_range`` (``[min, max]`` separation window that was applied [m],
    ``null`` for an open end) and ``fitted_separation`` (``[min, max]`` of the
    separations of the points actually fitted [m]), among the fit's own keys
    (film-profile fits record their ``time_range``).

Reading into pandas
-------------------
:func:`read_tables` (``ehd_pipeline.read_results``) returns the content as
:class:`pandas.DataFrame` objects (:class:`ResultsTables`), and
``ehd_pipeline.load(results.h5)`` returns the stored measurements like any
instrument file. With h5py alone::

    import h5py, json
    with h5py.File("run.h5") as f:
        for name, ds in f["analysis/fit-ehd/parameters"].items():
            a = ds.attrs
            print(name, ds[()], "+/-", a["stderr"], a["unit"], a["role"],
                  a["min"], a["max"], a["init"])
        res = f["analysis/fit-ehd/arrays/residual"]
        print(res.attrs["definition"], f["analysis/fit-ehd/arrays/sigma"][:5])
        settings = json.loads(f["analysis/fit-ehd"].attrs["settings"])

Differences from afmformats' HDF5 export
----------------------------------------
The raw curve groups follow the layout of afmformats' export (one group per
curve named ``"0"``, ``"1"``, ...; one gzip/Fletcher-32 dataset per column
with a ``unit`` attribute; metadata as group attributes), but afmformats'
reader (``afmformats.load_data`` / ``fmt_hdf5.load_hdf5``) cannot read them,
and cannot be made to without giving up this schema:

* it takes every root member as a curve (``int(name)``), so the ``raw`` and
  ``analysis`` groups at the root break it; the curves live in ``/raw``;
* it accepts only its own column names (``"height (piezo)"``,
  ``"height (measured)"``, ``"force"``, ``"time"``, ``"segment"``) and has
  no deflection column; we keep our SI names (``height_piezo``,
  ``height_measured``, ``deflection``, ...) and store deflection rather than
  a derived force;
* it rejects metadata attributes outside its own key list, which excludes
  our provenance (``sha256``, ``index``) and our key names
  (``spring_constant`` rather than ``"spring constant"``).

The column mapping is ``height_piezo`` <-> ``height (piezo)``,
``height_measured`` <-> ``height (measured)``, ``force``, ``time`` and
``segment`` unchanged (afmformats stores segment as uint8, we as int8).

Writing is atomic: the file is written to a temporary file in the target
folder and moved into place with :func:`os.replace` only when complete; on
any error the temporary file is removed and an existing file is untouched.
An existing file is never overwritten unless ``overwrite=True`` (CLI
``--force``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import h5py
import numpy as np

from .._atomic import atomic_path
from ..data import COLUMNS, METADATA, DynamicResponse, FilmProfiles, ForceCurve
from ..errors import EhdError, FormatError, ResultsFileError
from .registry import FormatDescription

__all__ = [
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "SCHEMA",
    "ROLES",
    "RESIDUAL_SIGN",
    "RESIDUAL_DEFINITION",
    "Parameter",
    "NamedArray",
    "AnalysisRecord",
    "ResultsFile",
    "write_results",
    "read_results",
    "read_tables",
    "ResultsTables",
    "residual_arrays",
    "residual_attributes",
    "is_results_file",
    "canonical_json",
    "json_sha256",
]

SCHEMA_NAME = "ehd-results"
SCHEMA_VERSION = 1
#: Value of the root attribute ``ehd_pipeline_schema``.
SCHEMA = f"{SCHEMA_NAME}/{SCHEMA_VERSION}"

_ROOT_ATTRS = (
    "ehd_pipeline_schema",
    "package_version",
    "created",
    "configuration",
    "configuration_sha256",
)
_KIND_CURVE = "force_curve"
_KIND_PROFILES = "film_profiles"
_KIND_DYNAMIC = "dynamic_response"
_DYNAMIC_UNITS = {
    "distance": "m",
    "storage": "N/m",
    "loss": "N/m",
    "storage_err": "N/m",
    "loss_err": "N/m",
}
_PROFILE_UNITS = {"r": "m", "t": "s", "h": "m", "h_err": "m"}
_COMPRESSION = {"compression": "gzip", "fletcher32": True}


# -- JSON helpers ----------------------------------------------------------
def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, _dt.date, _dt.datetime, bytes)):
        return obj.decode("utf-8", "replace") if isinstance(obj, bytes) else str(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if isinstance(obj, Mapping):
        return dict(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def canonical_json(obj) -> str:
    """``obj`` as canonical JSON: keys sorted, no whitespace, UTF-8 text.

    NumPy scalars and arrays, paths and dates are converted; NaN and
    infinities are written as Python's ``NaN``/``Infinity`` extension.

    Raises
    ------
    TypeError
        ``obj`` holds something JSON cannot represent.
    """
    return json.dumps(
        obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_json_default
    )


def json_sha256(obj) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()


def _lenient(obj):
    """``obj`` with mapping keys made strings and anything JSON cannot hold made ``str``."""
    if isinstance(obj, Mapping):
        return {str(k): _lenient(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [_lenient(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    try:
        return _lenient(_json_default(obj))
    except TypeError:
        return str(obj)


def _lenient_json(obj) -> str:
    """Canonical JSON of :func:`_lenient` of ``obj`` (never fails)."""
    return canonical_json(_lenient(obj))


def _check_name(name, what: str) -> str:
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name:
        raise ValueError(f"{what} name must be a non-empty string without '/', got {name!r}")
    return name


# -- analysis records ------------------------------------------------------
#: Where a parameter comes from: fitted (free), held fixed in the fit, or derived (an
#: estimate that was not a fit parameter, e.g. a contact point).
ROLES = ("fitted", "fixed", "derived")


def _opt_float(x) -> float:
    return math.nan if x is None else float(x)


@dataclass(frozen=True, eq=False)
class Parameter:
    """A fitted, fixed or derived value with its standard error, bounds and start.

    Parameters
    ----------
    value : float
        The value, in ``unit``.
    stderr : float or None
        One standard error, in ``unit``; None when not estimated.
    unit : str
        SI unit (``""`` for dimensionless).
    vary : bool or None
        True: a free parameter of the fit; False: held fixed at ``value``;
        None: not a fit parameter (a derived estimate).
    min, max : float
        The bounds of a free parameter in ``unit`` (``-inf``/``inf`` when
        open); NaN when not known or not applicable (fixed, derived).
    init : float
        The start value of the fit in ``unit`` (for a fixed parameter its
        value); NaN when not known or not applicable.
    uncertainty_terms : mapping of str to float
        Further one-sigma uncertainty contributions in ``unit`` besides the
        statistical ``stderr``, by name, e.g. ``{"discretisation": 1.2e3}``
        (the solver's discretisation error of an EHD fit); shown separately.
    """

    value: float
    stderr: float | None = None
    unit: str = ""
    vary: bool | None = None
    min: float = math.nan
    max: float = math.nan
    init: float = math.nan
    uncertainty_terms: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "value", float(self.value))
        err = self.stderr
        if err is not None:
            err = float(err)
            if math.isnan(err):
                err = None
        object.__setattr__(self, "stderr", err)
        object.__setattr__(self, "unit", str(self.unit))
        if self.vary is not None:
            object.__setattr__(self, "vary", bool(self.vary))
        for k in ("min", "max", "init"):
            object.__setattr__(self, k, _opt_float(getattr(self, k)))
        terms = {
            str(k): float(v) for k, v in dict(self.uncertainty_terms or {}).items() if v is not None
        }
        object.__setattr__(self, "uncertainty_terms", MappingProxyType(terms))
        if self.vary is None and not all(
            math.isnan(getattr(self, k)) for k in ("min", "max", "init")
        ):
            raise ValueError(
                "bounds and start values belong to fit parameters: give vary=True "
                "or vary=False with them"
            )

    _FIELDS = ("value", "stderr", "unit", "vary", "min", "max", "init")

    def __eq__(self, other):
        if not isinstance(other, Parameter):
            return NotImplemented
        return dict(self.uncertainty_terms) == dict(other.uncertainty_terms) and all(
            a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
            for a, b in ((getattr(self, k), getattr(other, k)) for k in self._FIELDS)
        )

    def __hash__(self):
        return hash((self.value, self.unit, self.vary))

    @property
    def total_stderr(self) -> float | None:
        """``stderr`` and the ``uncertainty_terms`` added in quadrature (None without stderr)."""
        if self.stderr is None:
            return None
        return math.sqrt(self.stderr**2 + sum(v * v for v in self.uncertainty_terms.values()))

    @property
    def role(self) -> str:
        """``"fitted"``, ``"fixed"`` or ``"derived"`` (see :data:`ROLES`)."""
        return "derived" if self.vary is None else ("fitted" if self.vary else "fixed")


def _attr_value(key, v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, str):
        return v
    raise ValueError(f"array attribute {key!r} must be a string or a number, got {v!r}")


@dataclass(frozen=True, eq=False)
class NamedArray:
    """A numeric array with its unit; the array is a read-only copy.

    ``attributes`` (str -> str, int, float or bool) are stored as attributes
    of the dataset, e.g. a residual's ``definition`` (see :func:`residual_arrays`).
    """

    values: np.ndarray
    unit: str = ""
    attributes: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        arr = np.array(self.values, copy=True)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"arrays must be numeric or boolean, got dtype {arr.dtype}")
        arr.setflags(write=False)
        object.__setattr__(self, "values", arr)
        object.__setattr__(self, "unit", str(self.unit))
        attrs = {}
        for k, v in dict(self.attributes).items():
            if not isinstance(k, str) or k in ("unit", "label"):
                raise ValueError(f"array attribute name {k!r} is reserved or not a string")
            attrs[k] = _attr_value(k, v)
        object.__setattr__(self, "attributes", MappingProxyType(attrs))


#: The one sign convention of residuals in results files and reports.
RESIDUAL_SIGN = "data - model"
#: The definition stored with every ``residual`` array (attribute ``definition``).
RESIDUAL_DEFINITION = "(data - model) / sigma"


def residual_arrays(
    data, model, sigma, unit: str, *, data_name: str, model_name: str, sigma_source: str = ""
) -> dict:
    """The ``residual`` and ``sigma`` arrays of a fit, in the results file's one convention.

    Parameters
    ----------
    data, model : array_like
        The fitted data and the model at the same points, in ``unit``.
    sigma : float or array_like
        The standard deviation of each point used to weight the fit, in ``unit``
        (broadcast to the shape of ``data``).
    unit : str
        Unit of ``data``, ``model`` and ``sigma`` (e.g. ``"N"``, ``"m"``).
    data_name, model_name : str
        The names of the arrays holding ``data`` and ``model`` in the same record.
    sigma_source : str
        Where sigma comes from (e.g. ``"baseline noise"``, ``"h_err"``).

    Returns
    -------
    dict
        ``{"residual": NamedArray((data - model) / sigma, ""), "sigma":
        NamedArray(sigma, unit)}``; the residual carries the attributes
        ``definition`` (:data:`RESIDUAL_DEFINITION`), ``sign``
        (:data:`RESIDUAL_SIGN`), ``sigma`` (``"sigma"``: the array name),
        ``sigma_unit``, ``data``, ``model`` and ``sigma_source``. NaN data
        give NaN residuals.
    """
    data = np.asarray(data, dtype=float)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), data.shape).copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (data - np.asarray(model, dtype=float)) / sig
    attrs = residual_attributes(
        unit, data_name=data_name, model_name=model_name, sigma_source=sigma_source
    )
    return {"residual": NamedArray(r, "", attrs), "sigma": NamedArray(sig, unit)}


def residual_attributes(
    unit: str, *, data_name: str, model_name: str, sigma_source: str = ""
) -> dict:
    """The attributes of a ``residual`` array (see :func:`residual_arrays`)."""
    return {
        "definition": RESIDUAL_DEFINITION,
        "sign": RESIDUAL_SIGN,
        "sigma": "sigma",
        "sigma_unit": unit,
        "data": data_name,
        "model": model_name,
        "sigma_source": sigma_source,
    }


def _as_parameter(name, p) -> Parameter:
    if isinstance(p, Parameter):
        return p
    if isinstance(p, Mapping):
        return Parameter(**p)
    if isinstance(p, (tuple, list)) and len(p) == 3:
        return Parameter(*p)
    raise TypeError(
        f"parameter {name!r}: expected Parameter, (value, stderr, unit) or a "
        f"dict with value/stderr/unit[/vary/min/max/init], got {p!r}"
    )


def _as_array(name, a) -> NamedArray:
    if isinstance(a, NamedArray):
        return a
    if isinstance(a, (tuple, list)) and len(a) == 2 and isinstance(a[1], str):
        return NamedArray(a[0], a[1])
    raise TypeError(f"array {name!r}: expected NamedArray or (array, unit), got {type(a).__name__}")


@dataclass(frozen=True, eq=False)
class AnalysisRecord:
    """One analysis (a fit, a solver run, a derived map) as stored in a results file.

    Parameters
    ----------
    name : str
        Unique name within the file (no ``/``), e.g. ``"run1/drainage+dlvo"``
        is not allowed but ``"run1-drainage+dlvo"`` is.
    parameters : mapping of str to Parameter or (value, stderr, unit)
        Fitted or derived values; their order is kept.
    arrays : mapping of str to NamedArray or (array, unit)
        Model curves, components, residuals, fields.
    correlations : array_like (n, n), optional
        Correlation matrix of the parameters named in ``correlated``.
    correlated : sequence of str, optional
        Names of the rows/columns of ``correlations``; default: all
        parameters, in order.
    settings : mapping
        JSON-serialisable settings (fit configuration, scene, bounds).
    stages : sequence
        The preprocessing stage list (JSON-serialisable items: names or dicts).
    statistics : mapping of str to float
        Scalar goodness-of-fit figures and counters (``chisqr``, ``nfev``...).
    status : str
        ``"success"``, ``"failed"`` or another short word.
    message : str
        Human-readable message (e.g. the fitter's).
    measurements : sequence of int
        Indices into the file's measurements (``/raw/<i>``) this analysis used.
    """

    name: str
    parameters: Mapping[str, Parameter] = field(default_factory=dict)
    arrays: Mapping[str, NamedArray] = field(default_factory=dict)
    correlations: np.ndarray | None = None
    correlated: tuple[str, ...] | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    stages: tuple = ()
    statistics: Mapping[str, float] = field(default_factory=dict)
    status: str = "success"
    message: str = ""
    measurements: tuple[int, ...] = ()

    def __post_init__(self):
        _check_name(self.name, "analysis")
        params = {}
        for k, p in dict(self.parameters).items():
            params[_check_name(k, "parameter")] = _as_parameter(k, p)
        arrays = {}
        for k, a in dict(self.arrays).items():
            arrays[_check_name(k, "array")] = _as_array(k, a)
        corr, names = self.correlations, self.correlated
        if corr is not None:
            corr = np.array(corr, dtype=np.float64, copy=True)
            names = tuple(params) if names is None else tuple(names)
            if corr.shape != (len(names), len(names)):
                raise ValueError(
                    f"analysis {self.name!r}: correlations have shape {corr.shape}, "
                    f"expected {(len(names), len(names))} for parameters {names}"
                )
            unknown = [n for n in names if n not in params]
            if unknown:
                raise ValueError(
                    f"analysis {self.name!r}: correlated names {unknown} are not "
                    "among its parameters"
                )
            corr.setflags(write=False)
        elif names is not None:
            raise ValueError(f"analysis {self.name!r}: 'correlated' given without 'correlations'")
        stats = {str(k): float(v) for k, v in dict(self.statistics).items()}
        settings = json.loads(canonical_json(dict(self.settings)))  # checks and copies
        stages = tuple(json.loads(canonical_json(list(self.stages))))
        meas = tuple(int(i) for i in self.measurements)
        if any(i < 0 for i in meas):
            raise ValueError(f"analysis {self.name!r}: negative measurement index in {meas}")
        object.__setattr__(self, "parameters", MappingProxyType(params))
        object.__setattr__(self, "arrays", MappingProxyType(arrays))
        object.__setattr__(self, "correlations", corr)
        object.__setattr__(self, "correlated", names)
        object.__setattr__(self, "settings", MappingProxyType(settings))
        object.__setattr__(self, "stages", stages)
        object.__setattr__(self, "statistics", MappingProxyType(stats))
        object.__setattr__(self, "status", str(self.status))
        object.__setattr__(self, "message", str(self.message))
        object.__setattr__(self, "measurements", meas)

    @property
    def stages_sha256(self) -> str:
        """SHA-256 of the canonical JSON of the stage list."""
        return json_sha256(list(self.stages))

    @property
    def success(self) -> bool:
        """True when the status is "success" or "at_physical_bound" (a parameter rests on
        its physical limit, e.g. slip length 0; the others are usable)."""
        return self.status in ("success", "at_physical_bound")


@dataclass(frozen=True, eq=False)
class ResultsFile:
    """The content of a results file, as returned by :func:`read_results`.

    Attributes
    ----------
    path : Path
    schema : str
        ``ehd_pipeline_schema`` (e.g. ``"ehd-results/1"``).
    package_version, created : str
    configuration : dict
        The parsed configuration.
    configuration_sha256 : str
    measurements : tuple of ForceCurve or FilmProfiles
        In the order of ``/raw/0``, ``/raw/1``, ...
    analyses : mapping of str to AnalysisRecord
        In the order they were written.
    attributes : mapping
        All root attributes as stored (strings).
    """

    path: Path
    schema: str
    package_version: str
    created: str
    configuration: Mapping[str, Any]
    configuration_sha256: str
    measurements: tuple
    analyses: Mapping[str, AnalysisRecord]
    attributes: Mapping[str, Any]


# -- writing ---------------------------------------------------------------
def _dataset(group, name, values, unit, label=None):
    arr = np.asarray(values)
    opts = _COMPRESSION if arr.ndim and arr.size else {}
    ds = group.create_dataset(name, data=arr, **opts)
    ds.attrs["unit"] = unit
    if label:
        ds.attrs["label"] = label
    return ds


def _write_metadata(group, metadata):
    units = {}
    for key, value in metadata.items():
        if key == "extra":
            group.attrs["extra"] = _lenient_json(dict(value))
            continue
        group.attrs[key] = value
        if METADATA[key].unit:
            units[key] = METADATA[key].unit
    group.attrs["metadata_units"] = canonical_json(units)


def _write_curve(group, curve: ForceCurve):
    group.attrs["ehd_kind"] = _KIND_CURVE
    _write_metadata(group, curve.metadata)
    for name, values in curve.columns.items():
        q = COLUMNS[name]
        _dataset(group, name, values, q.unit, q.label)


def _write_profiles(group, fp: FilmProfiles):
    group.attrs["ehd_kind"] = _KIND_PROFILES
    _write_metadata(group, fp.metadata)
    for name in ("r", "t", "h", "h_err"):
        values = getattr(fp, name)
        if values is not None:
            _dataset(group, name, values, _PROFILE_UNITS[name])
    if fp.series:
        sg = group.create_group("series", track_order=True)
        for name, values in fp.series.items():
            _dataset(sg, name, values, FilmProfiles.SERIES_UNITS[name])


def _write_dynamic(group, resp: DynamicResponse):
    group.attrs["ehd_kind"] = _KIND_DYNAMIC
    group.attrs["frequency"] = np.float64(resp.frequency)
    if resp.amplitude is not None:
        group.attrs["amplitude"] = np.float64(resp.amplitude)
    _write_metadata(group, resp.metadata)
    for name, unit in _DYNAMIC_UNITS.items():
        values = getattr(resp, name)
        if values is not None:
            _dataset(group, name, values, unit)


def _write_raw(h5, measurements, path) -> int:
    """Write the measurements one at a time (an iterator is never listed); their number."""
    raw = h5.create_group("raw")
    n = 0
    for i, m in enumerate(measurements):
        _check_measurement(i, m, path)
        n += 1
        g = raw.create_group(str(i), track_order=True)  # keeps the metadata order
        if isinstance(m, ForceCurve):
            _write_curve(g, m)
        elif isinstance(m, DynamicResponse):
            _write_dynamic(g, m)
        else:
            _write_profiles(g, m)
    return n


def _check_measurement(i, m, path):
    if not isinstance(m, (ForceCurve, FilmProfiles, DynamicResponse)):
        raise ResultsFileError(
            f"measurement {i} is a {type(m).__name__}, expected "
            "ForceCurve, FilmProfiles or DynamicResponse",
            path,
        )


def _check_indices(analyses, n, path):
    for rec in analyses:
        bad = [i for i in rec.measurements if i >= n]
        if bad:
            raise ResultsFileError(
                f"analysis {rec.name!r} refers to measurement(s) {bad}, but the file holds {n}",
                path,
            )


def _write_analyses(h5, analyses):
    top = h5.create_group("analysis", track_order=True)
    for rec in analyses:
        g = top.create_group(rec.name, track_order=True)
        g.attrs["status"] = rec.status
        g.attrs["message"] = rec.message
        g.attrs["settings"] = canonical_json(dict(rec.settings))
        g.attrs["stages"] = canonical_json(list(rec.stages))
        g.attrs["stages_sha256"] = rec.stages_sha256
        g.attrs["statistics"] = canonical_json(dict(rec.statistics))
        g.attrs["measurements"] = np.asarray(rec.measurements, dtype=np.int64)
        pg = g.create_group("parameters", track_order=True)
        for name, p in rec.parameters.items():
            ds = pg.create_dataset(name, data=np.float64(p.value))
            ds.attrs["unit"] = p.unit
            ds.attrs["stderr"] = np.float64(np.nan if p.stderr is None else p.stderr)
            ds.attrs["role"] = p.role
            if p.vary is not None:
                ds.attrs["vary"] = np.bool_(p.vary)
            for key in ("min", "max", "init"):
                ds.attrs[key] = np.float64(getattr(p, key))
            if p.uncertainty_terms:
                ds.attrs["uncertainty_terms"] = canonical_json(dict(p.uncertainty_terms))
        if rec.correlations is not None:
            ds = _dataset(g, "correlations", rec.correlations, "")
            ds.attrs["parameters"] = canonical_json(list(rec.correlated))
        ag = g.create_group("arrays", track_order=True)
        for name, a in rec.arrays.items():
            ds = _dataset(ag, name, a.values, a.unit)
            for key, value in a.attributes.items():
                ds.attrs[key] = value


def _package_version() -> str:
    from .. import __version__

    return __version__


def write_results(
    path,
    *,
    measurements: Iterable = (),
    analyses: Iterable = (),
    configuration: Mapping | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a results file (schema ``ehd-results/1``) atomically.

    Parameters
    ----------
    path : str or Path
        The output file (``.h5``). Its folder is created if needed.
    measurements : iterable of ForceCurve, FilmProfiles or DynamicResponse
        Raw measurements, stored under ``/raw/0``, ``/raw/1``, ... in order; an
        iterator (e.g. a map's curves read as a stream) is written one item at a
        time, never listed.
    analyses : iterable of AnalysisRecord
        Stored under ``/analysis/<name>``; names must be unique.
    configuration : mapping, optional
        JSON-serialisable configuration of the run (stored with its SHA-256).
    overwrite : bool
        Replace an existing file. Without it an existing file is an error.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ResultsFileError
        The file exists and ``overwrite`` is false, or the content is not
        storable (wrong types, duplicate analysis names, bad indices).
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise ResultsFileError(
            "the output file exists already; pass overwrite=True "
            "(command line: --force) to replace it",
            path,
        )
    sized = isinstance(measurements, (list, tuple))
    if sized:  # checked before the file is made; an iterator is checked as it is written
        for i, m in enumerate(measurements):
            _check_measurement(i, m, path)
    analyses = list(analyses)
    names = set()
    for rec in analyses:
        if not isinstance(rec, AnalysisRecord):
            raise ResultsFileError(
                f"analyses must be AnalysisRecord objects, got {type(rec).__name__}", path
            )
        if rec.name in names:
            raise ResultsFileError(
                f"two analyses are named {rec.name!r}; names must be unique", path
            )
        names.add(rec.name)
    if sized:
        _check_indices(analyses, len(measurements), path)
    try:
        config_json = canonical_json(dict(configuration or {}))
    except (TypeError, ValueError) as exc:
        raise ResultsFileError(
            f"the configuration is not JSON-serialisable ({exc})", path
        ) from None

    with atomic_path(path, overwrite=overwrite) as tmp:
        with h5py.File(tmp, "x") as h5:
            h5.attrs["ehd_pipeline_schema"] = SCHEMA
            h5.attrs["package_version"] = _package_version()
            h5.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            h5.attrs["configuration"] = config_json
            h5.attrs["configuration_sha256"] = hashlib.sha256(
                config_json.encode("utf-8")
            ).hexdigest()
            n = _write_raw(h5, measurements, path)
            _check_indices(analyses, n, path)  # (an error here discards the file)
            _write_analyses(h5, analyses)
    return path


# -- reading ---------------------------------------------------------------
def _attr_str(obj, name, path, where):
    if name not in obj.attrs:
        raise ResultsFileError(f"{where}: missing attribute {name!r}", path)
    value = obj.attrs[name]
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    if not isinstance(value, str):
        raise ResultsFileError(f"{where}: attribute {name!r} must be a string, got {value!r}", path)
    return value


def _attr_json(obj, name, path, where, expected=dict):
    text = _attr_str(obj, name, path, where)
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise ResultsFileError(
            f"{where}: attribute {name!r} is not valid JSON ({exc})", path
        ) from None
    if not isinstance(value, expected):
        raise ResultsFileError(
            f"{where}: attribute {name!r} must be a JSON "
            f"{'object' if expected is dict else 'array'}",
            path,
        )
    return value


def _read_dataset(group, name, path, unit=None):
    where = f"{group.name}/{name}"
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise ResultsFileError(f"{group.name}: missing dataset {name!r}", path)
    ds = group[name]
    stored = _attr_str(ds, "unit", path, where)
    if unit is not None and stored != unit:
        raise ResultsFileError(f"{where}: unit {stored!r}, the schema requires {unit!r}", path)
    return ds[()], stored


def _py(value):
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _read_metadata(group, path) -> dict:
    meta = {}
    for key, value in group.attrs.items():
        if key in ("ehd_kind", "metadata_units") or (
            key in ("frequency", "amplitude") and group.attrs.get("ehd_kind") == _KIND_DYNAMIC
        ):
            continue
        if key == "extra":
            meta["extra"] = _attr_json(group, "extra", path, group.name)
            continue
        if key not in METADATA:
            raise ResultsFileError(
                f"{group.name}: unknown metadata attribute {key!r} "
                "(not in ehd_pipeline.data.METADATA)",
                path,
            )
        meta[key] = _py(value)
    units = _attr_json(group, "metadata_units", path, group.name)
    for key, unit in units.items():
        if key in METADATA and METADATA[key].unit != unit:
            raise ResultsFileError(
                f"{group.name}: metadata {key!r} is in {unit!r}, the schema "
                f"requires {METADATA[key].unit!r}",
                path,
            )
    return meta


def _read_measurement(group, path):
    kind = _attr_str(group, "ehd_kind", path, group.name)
    meta = _read_metadata(group, path)
    try:
        if kind == _KIND_CURVE:
            cols = {}
            for name in group:
                if name not in COLUMNS:
                    raise ResultsFileError(
                        f"{group.name}: unknown column {name!r}; allowed: {list(COLUMNS)}", path
                    )
                cols[name], _ = _read_dataset(group, name, path, COLUMNS[name].unit)
            return ForceCurve(cols, meta)
        if kind == _KIND_PROFILES:
            arrays = {}
            for name in ("r", "t", "h"):
                arrays[name], _ = _read_dataset(group, name, path, _PROFILE_UNITS[name])
            if "h_err" in group:
                arrays["h_err"], _ = _read_dataset(group, "h_err", path, "m")
            series = {}
            if "series" in group:
                sg = group["series"]
                for name in sg:
                    unit = FilmProfiles.SERIES_UNITS.get(name)
                    if unit is None:
                        raise ResultsFileError(f"{sg.name}: unknown series {name!r}", path)
                    series[name], _ = _read_dataset(sg, name, path, unit)
            return FilmProfiles(series=series, metadata=meta, **arrays)
        if kind == _KIND_DYNAMIC:
            arrays = {}
            for name, unit in _DYNAMIC_UNITS.items():
                if name in group or not name.endswith("_err"):
                    arrays[name], _ = _read_dataset(group, name, path, unit)
            amp = group.attrs.get("amplitude")
            return DynamicResponse(
                frequency=float(group.attrs["frequency"]),
                amplitude=None if amp is None else float(amp),
                metadata=meta,
                **arrays,
            )
    except ResultsFileError:
        raise
    except FormatError as exc:  # the data model rejected the stored content
        raise ResultsFileError(f"{group.name}: invalid measurement ({exc})", path) from None
    raise ResultsFileError(
        f"{group.name}: attribute 'ehd_kind' is {kind!r}; expected "
        f"{_KIND_CURVE!r}, {_KIND_PROFILES!r} or {_KIND_DYNAMIC!r}",
        path,
    )


def _read_analysis(group, path, n_measurements) -> AnalysisRecord:
    w = group.name
    status = _attr_str(group, "status", path, w)
    message = _attr_str(group, "message", path, w)
    settings = _attr_json(group, "settings", path, w)
    stages = _attr_json(group, "stages", path, w, list)
    statistics = _attr_json(group, "statistics", path, w)
    stored_hash = _attr_str(group, "stages_sha256", path, w)
    if json_sha256(stages) != stored_hash:
        raise ResultsFileError(
            f"{w}: 'stages_sha256' does not match the stage list "
            "(the file was edited or is corrupt)",
            path,
        )
    if "measurements" not in group.attrs:
        raise ResultsFileError(f"{w}: missing attribute 'measurements'", path)
    meas = tuple(int(i) for i in np.atleast_1d(group.attrs["measurements"]))
    if any(i < 0 or i >= n_measurements for i in meas):
        raise ResultsFileError(
            f"{w}: measurement indices {meas} outside 0..{n_measurements - 1}", path
        )
    for sub in ("parameters", "arrays"):
        if sub not in group or not isinstance(group[sub], h5py.Group):
            raise ResultsFileError(f"{w}: missing group {sub!r}", path)
    params = {}
    for name, ds in group["parameters"].items():
        unit = _attr_str(ds, "unit", path, ds.name)
        if "stderr" not in ds.attrs:
            raise ResultsFileError(f"{ds.name}: missing attribute 'stderr'", path)
        role = _py(ds.attrs.get("role", "derived"))
        if role not in ROLES:
            raise ResultsFileError(
                f"{ds.name}: attribute 'role' is {role!r}; expected one of {', '.join(ROLES)}", path
            )
        vary = None if role == "derived" else role == "fitted"
        if "vary" in ds.attrs and vary is not None and bool(ds.attrs["vary"]) != vary:
            raise ResultsFileError(f"{ds.name}: attributes 'vary' and 'role' disagree", path)
        bounds = {k: float(ds.attrs.get(k, np.nan)) for k in ("min", "max", "init")}
        if "uncertainty_terms" in ds.attrs:
            bounds["uncertainty_terms"] = _attr_json(ds, "uncertainty_terms", path, ds.name)
        try:
            params[name] = Parameter(float(ds[()]), float(ds.attrs["stderr"]), unit, vary, **bounds)
        except ValueError as exc:
            raise ResultsFileError(f"{ds.name}: {exc}", path) from None
    arrays = {}
    for name in group["arrays"]:
        values, unit = _read_dataset(group["arrays"], name, path)
        ds = group["arrays"][name]
        attrs = {k: _py(v) for k, v in ds.attrs.items() if k not in ("unit", "label")}
        arrays[name] = NamedArray(values, unit, attrs)
    corr = correlated = None
    if "correlations" in group:
        corr, _ = _read_dataset(group, "correlations", path)
        correlated = _attr_json(
            group["correlations"], "parameters", path, f"{w}/correlations", list
        )
    try:
        return AnalysisRecord(
            name=group.name.rsplit("/", 1)[-1],
            parameters=params,
            arrays=arrays,
            correlations=corr,
            correlated=correlated,
            settings=settings,
            stages=stages,
            statistics=statistics,
            status=status,
            message=message,
            measurements=meas,
        )
    except (TypeError, ValueError) as exc:
        raise ResultsFileError(f"{w}: invalid analysis ({exc})", path) from None


def is_results_file(path) -> bool:
    """True when ``path`` is an HDF5 file with an ``ehd_pipeline_schema`` attribute."""
    try:
        with h5py.File(path, "r") as h5:
            return "ehd_pipeline_schema" in h5.attrs
    except Exception:
        return False


def read_results(path) -> ResultsFile:
    """Read and validate a results file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ResultsFile

    Raises
    ------
    ResultsFileError
        The file is missing, not HDF5, of another schema or a newer version,
        or lacks / has a wrong item; the message names the file and the item.
    """
    path = Path(path)
    if not path.is_file():
        raise ResultsFileError("results file not found; check the path", path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise ResultsFileError(f"not an HDF5 file or unreadable ({exc})", path) from None
    with h5:
        schema = (
            _attr_str(h5, "ehd_pipeline_schema", path, "root")
            if "ehd_pipeline_schema" in h5.attrs
            else None
        )
        if schema is None:
            raise ResultsFileError(
                "root attribute 'ehd_pipeline_schema' is missing: this is not "
                f"an ehd_pipeline results file (schema {SCHEMA})",
                path,
            )
        name, _, version = schema.partition("/")
        if name != SCHEMA_NAME or not version.isdigit():
            raise ResultsFileError(
                f"root attribute 'ehd_pipeline_schema' is {schema!r}, expected {SCHEMA!r}", path
            )
        if int(version) > SCHEMA_VERSION:
            raise ResultsFileError(
                f"schema version {version} is newer than this ehd_pipeline "
                f"reads ({SCHEMA}); upgrade ehd_pipeline",
                path,
            )
        attrs = {k: _attr_str(h5, k, path, "root") for k in _ROOT_ATTRS}
        config = _attr_json(h5, "configuration", path, "root")
        digest = hashlib.sha256(attrs["configuration"].encode("utf-8")).hexdigest()
        if digest != attrs["configuration_sha256"]:
            raise ResultsFileError(
                "root attribute 'configuration_sha256' does not match "
                "'configuration' (the file was edited or is corrupt)",
                path,
            )
        for group in ("raw", "analysis"):
            if group not in h5 or not isinstance(h5[group], h5py.Group):
                raise ResultsFileError(f"missing group '/{group}'", path)
        raw = h5["raw"]
        keys = list(raw)
        if sorted(keys) != sorted(str(i) for i in range(len(keys))):
            raise ResultsFileError(
                f"/raw must hold groups named 0..{len(keys) - 1}, found {sorted(keys)}", path
            )
        try:
            measurements = tuple(_read_measurement(raw[str(i)], path) for i in range(len(keys)))
            analyses = {}
            for g in h5["analysis"].values():
                rec = _read_analysis(g, path, len(measurements))
                analyses[rec.name] = rec
        except ResultsFileError:
            raise
        except (OSError, KeyError, TypeError, ValueError) as exc:  # corrupt datasets
            if isinstance(exc, EhdError):
                raise
            raise ResultsFileError(
                f"cannot read the file ({type(exc).__name__}: {exc})", path
            ) from None
        all_attrs = {k: _py(v) for k, v in h5.attrs.items()}
    return ResultsFile(
        path=path,
        schema=schema,
        package_version=attrs["package_version"],
        created=attrs["created"],
        configuration=MappingProxyType(config),
        configuration_sha256=attrs["configuration_sha256"],
        measurements=measurements,
        analyses=MappingProxyType(analyses),
        attributes=MappingProxyType(all_attrs),
    )


# -- pandas tables ---------------------------------------------------------
def _col(name: str, unit: str) -> str:
    """A table column name: ``"name [unit]"`` (``"name"`` when dimensionless)."""
    return f"{name} [{unit}]" if unit else name


@dataclass(frozen=True, eq=False)
class ResultsTables:
    """A results file as pandas DataFrames (see :func:`read_tables`).

    Column names carry their unit as ``"name [unit]"`` (the convention of
    every table the package writes); dimensionless columns have none.

    Attributes
    ----------
    analyses : pandas.DataFrame
        One row per analysis: ``analysis``, ``status``, ``message``, ``model``,
        ``measurements`` (the ``/raw`` indices, space-separated), ``fit_range_min [m]``,
        ``fit_range_max [m]`` (the separation window applied; NaN when open),
        and one column per statistic (``chisqr``, ``redchi``, ``ndata``, ...).
    parameters : pandas.DataFrame
        One row per parameter of every analysis: ``analysis``, ``parameter``,
        ``value``, ``stderr``, ``unit``, ``role`` (fitted/fixed/derived),
        ``vary`` (True/False/None), ``min``, ``max``, ``init`` (in ``unit``) and
        one ``stderr_<term>`` column per further uncertainty term (e.g.
        ``stderr_discretisation``: the EHD solver's error), NaN elsewhere.
    measurements : pandas.DataFrame
        One row per raw measurement: ``index``, ``kind`` and its metadata
        (``spring_constant [N/m]``, ``path``, ``sha256``, ...).
    arrays : dict of str to pandas.DataFrame
        Per analysis, its 1-D arrays of the most common length (the point-wise
        data, model, residual, sigma...) as columns.
    curves : dict of int to pandas.DataFrame
        The raw force curves (index into ``measurements``), one column per
        stored or derived column (``height_piezo [m]``, ``force [N]``, ...).
    maps : dict of str to pandas.DataFrame
        Per map record (``map-<model>``), one row per grid point: ``grid_index_x``,
        ``grid_index_y``, ``x [m]``, ``y [m]``, ``index`` (the measurement, -1 for none),
        ``status`` (the status name) and every grid array (``youngs_modulus [Pa]``,
        ``youngs_modulus_stderr [Pa]``, ``contact_point [m]``, ...).
    file : ResultsFile
        Everything else (film profiles, fields, correlations, settings).
    """

    analyses: Any
    parameters: Any
    measurements: Any
    arrays: Mapping[str, Any]
    curves: Mapping[int, Any]
    maps: Mapping[str, Any]
    file: ResultsFile


def _analysis_row(name, rec) -> dict:
    settings = dict(rec.settings)
    fr = settings.get("fit_range") or [None, None]
    row = {
        "analysis": name,
        "status": rec.status,
        "message": rec.message,
        "model": settings.get("model", ""),
        "measurements": " ".join(str(i) for i in rec.measurements),
        "fit_range_min [m]": _opt_float(fr[0] if len(fr) > 0 else None),
        "fit_range_max [m]": _opt_float(fr[1] if len(fr) > 1 else None),
    }
    row.update(dict(rec.statistics))
    return row


def _map_frame(rec):
    """One row per grid point of a map record (its 2-D arrays of the grid's shape)."""
    import pandas as pd

    status = rec.arrays.get("status")
    if status is None or status.values.ndim != 2:
        return None
    shape = status.values.shape
    gy, gx = np.indices(shape)
    cols = {"grid_index_x": gx.ravel(), "grid_index_y": gy.ravel()}
    codes = list(rec.settings.get("status_codes") or ())
    for k, a in rec.arrays.items():
        if a.values.shape != shape:
            continue
        v = a.values.ravel()
        if k == "status":
            cols["status"] = [
                codes[int(c)] if np.isfinite(c) and 0 <= int(c) < len(codes) else str(c) for c in v
            ]
        elif k == "index":
            cols["index"] = np.where(np.isfinite(v), v, -1).astype(int)
        else:
            cols[_col(k, a.unit)] = v
    return pd.DataFrame(cols)


def _arrays_frame(rec):
    import pandas as pd

    flat = {k: a for k, a in rec.arrays.items() if a.values.ndim == 1}
    if not flat:
        return pd.DataFrame()
    sizes = [a.values.size for a in flat.values()]
    n = max(set(sizes), key=lambda s: (sizes.count(s), s))
    return pd.DataFrame({_col(k, a.unit): a.values for k, a in flat.items() if a.values.size == n})


def read_tables(path) -> ResultsTables:
    """Read a results file into pandas DataFrames (exported as ``ehd_pipeline.read_results``).

    Parameters
    ----------
    path : str or Path
        A results file (schema ``ehd-results/1``).

    Returns
    -------
    ResultsTables
        ``analyses``, ``parameters``, ``measurements`` (DataFrames), ``arrays``
        and ``curves`` (dicts of DataFrames) and ``file`` (the
        :class:`ResultsFile`).

    Raises
    ------
    ResultsFileError
        As :func:`read_results`.

    Examples
    --------
    >>> import ehd_pipeline
    >>> t = ehd_pipeline.read_results("results/afm_soft_pdms/runs/speeds.h5")  # doctest: +SKIP
    >>> t.parameters.query("role == 'fitted'")[["analysis", "parameter", "value",
    ...                                          "stderr", "unit"]]        # doctest: +SKIP
    """
    import pandas as pd

    res = read_results(path)
    prows, arows = [], []
    for name, rec in res.analyses.items():
        arows.append(_analysis_row(name, rec))
        for pname, p in rec.parameters.items():
            row = {
                "analysis": name,
                "parameter": pname,
                "value": p.value,
                "stderr": _opt_float(p.stderr),
                "unit": p.unit,
                "role": p.role,
                "vary": p.vary,
                "min": p.min,
                "max": p.max,
                "init": p.init,
            }
            for term, v in p.uncertainty_terms.items():
                row[f"stderr_{term}"] = v
            prows.append(row)
    pcols = [
        "analysis",
        "parameter",
        "value",
        "stderr",
        "unit",
        "role",
        "vary",
        "min",
        "max",
        "init",
    ]
    mrows, curves = [], {}
    for i, m in enumerate(res.measurements):
        kind = (
            _KIND_CURVE
            if isinstance(m, ForceCurve)
            else (_KIND_DYNAMIC if isinstance(m, DynamicResponse) else _KIND_PROFILES)
        )
        row = {"index": i, "kind": kind}
        for key, value in m.metadata.items():
            if key == "extra":
                continue
            row[_col(key, METADATA[key].unit if key in METADATA else "")] = value
        mrows.append(row)
        if isinstance(m, ForceCurve):
            cols = {}
            for cname in COLUMNS:
                try:
                    values = getattr(m, cname)
                except (EhdError, AttributeError):
                    values = None
                if values is not None:
                    cols[_col(cname, COLUMNS[cname].unit)] = np.asarray(values)
            curves[i] = pd.DataFrame(cols)
    pcols += sorted({k for r in prows for k in r if k not in pcols})
    return ResultsTables(
        analyses=pd.DataFrame(arows, columns=None if arows else ["analysis"]),
        parameters=pd.DataFrame(prows, columns=pcols),
        measurements=pd.DataFrame(mrows, columns=None if mrows else ["index", "kind"]),
        arrays=MappingProxyType({n: _arrays_frame(r) for n, r in res.analyses.items()}),
        curves=MappingProxyType(curves),
        maps=MappingProxyType(
            {
                n: f
                for n, f in ((n, _map_frame(r)) for n, r in res.analyses.items())
                if f is not None
            }
        ),
        file=res,
    )


def _load_measurements(path, **overrides) -> list:
    """The registry's loader: the measurements stored in a results file."""
    items = list(read_results(path).measurements)
    return [m.with_metadata(**overrides) for m in items] if overrides else items


#: The registry's entry: ``ehd_pipeline.load(results.h5)`` returns the stored measurements.
FORMAT = FormatDescription(
    name="ehd-results",
    label="ehd_pipeline results file (HDF5, schema ehd-results/1)",
    suffixes=(".h5", ".hdf5"),
    detect=is_results_file,
    loader=_load_measurements,
)
