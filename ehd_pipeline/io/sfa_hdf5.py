"""SFA film-thickness profiles h(r, t) and time series in one HDF5 file.

Layout (``ehd_format = "sfa-profiles"``, version 1)::

    /                    attrs: ehd_format = "sfa-profiles", ehd_format_version = 1,
                                metadata (see below)
    /r                   (n_r,)       positions, attr unit (a length, e.g. "um")
    /t                   (n_t,)       times, attr unit (e.g. "s")
    /h                   (n_t, n_r)   film thickness, attr unit; NaN = no fringe resolved
    /h_err               (n_t, n_r)   optional, 1-sigma uncertainty of h, attr unit
    /series/time         (n_s,)       optional group of the SFA time series, each 1-D
    /series/motor_position, /series/force, /series/spring_deflection,
    /series/central_separation        (n_s,) each with attr unit

* Every dataset carries a ``unit`` attribute from the unit table of
  :mod:`ehd_pipeline.io._tabular` (e.g. ``nm``, ``um``, ``s``, ``ms``,
  ``mN``, ``N``); values are converted to SI on reading.
* Metadata are root attributes named by the keys of
  :data:`ehd_pipeline.data.METADATA` (``spring_constant``,
  ``radius_of_curvature``, ``fluid``, ``materials``, ``layer_thickness``,
  ``viscosity``, ``coordinate`` = ``radial`` | ``lateral``, ...), numbers in
  the SI unit of that table; other root attributes are kept as text under
  ``metadata["extra"]``.
* Detection is by the root attribute ``ehd_format == "sfa-profiles"``
  alone (the suffix ``.h5`` is shared with afmformats' HDF5 export and with
  our results files, whose root attribute is ``ehd_pipeline_schema``).

Errors (:class:`~ehd_pipeline.errors.FormatError`) name the file and the
dataset: a missing dataset or unit, an unknown unit, wrong shapes, NaN in t
or r, inf anywhere, t or r not strictly increasing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..data import METADATA, FilmProfiles, file_sha256
from ..errors import FormatError
from . import _tabular as tab
from .registry import FormatDescription

__all__ = ["load_sfa_hdf5", "write_sfa_hdf5", "detect_sfa_hdf5", "MARKER", "FORMAT"]

#: Value of the root attribute ``ehd_format`` that marks the layout.
MARKER = "sfa-profiles"
VERSION = 1
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_SERIES_UNITS = dict(FilmProfiles.SERIES_UNITS)
_NOT_WRITTEN = ("path", "sha256", "format", "index", "extra")


def _text(v) -> str:
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.shape == ():
        return _text(v[()])
    return str(v)


def _dataset(h5, name, si_unit, path, *, required=True, ndim=1):
    import h5py

    if name not in h5:
        if required:
            raise FormatError(f"dataset '/{name}' is missing", path)
        return None
    ds = h5[name]
    if not isinstance(ds, h5py.Dataset):
        raise FormatError(f"'/{name}' must be a dataset", path)
    if "unit" not in ds.attrs:
        raise FormatError(f"dataset '/{name}' has no 'unit' attribute [{si_unit}]", path)
    scale = tab.factor(_text(ds.attrs["unit"]), si_unit, f"dataset '/{name}'", path)[0]
    try:
        a = np.asarray(ds[()], dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"dataset '/{name}' is not numeric", path) from None
    if a.ndim != ndim:
        raise FormatError(f"dataset '/{name}' must be {ndim}-D, got shape {a.shape}", path)
    return a * scale


def load_sfa_hdf5(path, **overrides) -> list[FilmProfiles]:
    """Load SFA film profiles from the HDF5 layout of the module docstring.

    Parameters
    ----------
    path : str or Path
    **overrides
        Metadata in SI units replacing or supplying the file's.

    Returns
    -------
    list of FilmProfiles
        One element.
    """
    import h5py

    path = Path(path)
    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown metadata override(s) {unknown}; known keys: {list(METADATA)}", path
        )
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(
            f"not a readable HDF5 file (truncated or corrupt?): {exc}", path
        ) from None
    with h5:
        marker = _text(h5.attrs.get("ehd_format", ""))
        if marker != MARKER:
            raise FormatError(
                f"root attribute 'ehd_format' is {marker!r}, expected {MARKER!r}", path
            )
        try:
            r = _dataset(h5, "r", "m", path)
            t = _dataset(h5, "t", "s", path)
            h = _dataset(h5, "h", "m", path, ndim=2)
            h_err = _dataset(h5, "h_err", "m", path, required=False, ndim=2)
            series = {}
            if "series" in h5:
                g = h5["series"]
                unknown = [k for k in g if k not in _SERIES_UNITS]
                if unknown:
                    raise FormatError(
                        f"unknown time series {unknown} in '/series'; allowed: "
                        f"{list(_SERIES_UNITS)}",
                        path,
                    )
                for k in g:
                    series[k] = _dataset(h5, f"series/{k}", _SERIES_UNITS[k], path)
                    if not np.all(np.isfinite(series[k])):
                        raise FormatError(f"dataset '/series/{k}' has non-finite values", path)
                if series and "time" not in series:
                    raise FormatError("group '/series' has no 'time' dataset", path)
            attrs = {k: h5.attrs[k] for k in h5.attrs}
        except OSError as exc:  # a truncated file fails while reading datasets
            raise FormatError(
                f"cannot read the data (truncated or corrupt?): {exc}", path
            ) from None
    for name, a in (("t", t), ("r", r)):
        if not np.all(np.isfinite(a)):
            raise FormatError(f"dataset '/{name}' has NaN or inf values", path)
        if a.size > 1 and np.any(np.diff(a) <= 0):
            i = int(np.argmax(np.diff(a) <= 0))
            raise FormatError(
                f"dataset '/{name}' is not strictly increasing (at index {i + 1})", path
            )
    for name, a in (("h", h), ("h_err", h_err)):
        if a is not None and np.any(np.isinf(a)):
            raise FormatError(
                f"dataset '/{name}' has infinite values (NaN marks missing points)", path
            )
    if h.shape != (t.size, r.size):
        raise FormatError(
            f"dataset '/h' has shape {h.shape}, expected (len(t), len(r)) = {(t.size, r.size)}",
            path,
        )
    if "time" in series and series["time"].size > 1 and np.any(np.diff(series["time"]) < 0):
        raise FormatError("dataset '/series/time' decreases", path)
    meta, extra = {}, {}
    for k, v in attrs.items():
        if k in ("ehd_format", "ehd_format_version"):
            continue
        if k in METADATA and k not in ("path", "sha256", "format"):
            q = METADATA[k]
            if q.dtype is float:
                try:
                    meta[k] = float(np.asarray(v).item())
                except (TypeError, ValueError):
                    raise FormatError(
                        f"root attribute {k!r} must be a number [{q.unit}]", path
                    ) from None
            elif q.dtype is int:
                meta[k] = int(np.asarray(v).item())
            else:
                meta[k] = _text(v)
        else:
            extra[k] = _text(v)
    meta.update({k: v for k, v in overrides.items() if v is not None})
    coord = str(meta.get("coordinate", "radial" if np.all(r >= 0) else "")).lower()
    if coord not in ("radial", "lateral"):
        raise FormatError(
            "root attribute 'coordinate' must be 'radial' or 'lateral' "
            "(required when r has negative positions)",
            path,
        )
    if coord == "radial" and np.any(r < 0):
        raise FormatError("coordinate is 'radial' but '/r' has negative positions", path)
    meta.update(
        {
            "coordinate": coord,
            "format": MARKER,
            "path": str(path),
            "sha256": file_sha256(path),
            "index": 0,
        }
    )
    if extra:
        meta["extra"] = extra
    return [FilmProfiles(r=r, t=t, h=h, h_err=h_err, series=series, metadata=meta)]


def write_sfa_hdf5(
    profiles: FilmProfiles,
    path,
    *,
    r_unit: str = "um",
    h_unit: str = "nm",
    time_unit: str = "s",
    datasets=None,
) -> Path:
    """Write film profiles (and their series) in the HDF5 layout of the module docstring.

    ``metadata["extra"]`` entries become text root attributes (non-strings as
    JSON), which the reader returns under ``metadata["extra"]`` again.

    Parameters
    ----------
    profiles : FilmProfiles
    path : str or Path
        Output file (overwritten, written to a temporary name first).
    r_unit, h_unit, time_unit : str
        Units of the r, h/h_err and t datasets; series are written in SI.
    datasets : mapping of str to (array, unit), optional
        Further datasets by path (e.g. ``"feco/wavelength"``: the fringe data
        the profiles came from), in SI units, each with its ``unit`` attribute;
        they may not shadow the datasets of the layout. The reader ignores them.

    Returns
    -------
    Path
    """
    import h5py

    path = Path(path)
    scales = {
        u: tab.factor(u, si, u, None)[0]
        for u, si in ((r_unit, "m"), (h_unit, "m"), (time_unit, "s"))
    }
    with atomic_path(path, overwrite=True) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["ehd_format"] = MARKER
        h5.attrs["ehd_format_version"] = VERSION
        for k, v in profiles.metadata.items():
            if k not in _NOT_WRITTEN:
                h5.attrs[k] = v
        for k, v in dict(profiles.metadata.get("extra") or {}).items():
            if k in METADATA or k in ("ehd_format", "ehd_format_version"):
                raise FormatError(f"metadata['extra'] key {k!r} shadows a metadata key", path)
            h5.attrs[k] = v if isinstance(v, str) else json.dumps(v)
        for name, (a, unit) in dict(datasets or {}).items():
            if name.split("/")[0] in ("r", "t", "h", "h_err", "series"):
                raise FormatError(f"extra dataset {name!r} shadows a dataset of the layout", path)
            ds = h5.create_dataset(name, data=np.asarray(a), compression="gzip")
            ds.attrs["unit"] = unit
        for name, a, unit in (
            ("r", profiles.r, r_unit),
            ("t", profiles.t, time_unit),
            ("h", profiles.h, h_unit),
            ("h_err", profiles.h_err, h_unit),
        ):
            if a is None:
                continue
            ds = h5.create_dataset(name, data=np.asarray(a) / scales[unit])
            ds.attrs["unit"] = unit
        if profiles.series:
            g = h5.create_group("series")
            for k, a in profiles.series.items():
                ds = g.create_dataset(k, data=np.asarray(a))
                ds.attrs["unit"] = _SERIES_UNITS[k]
    return path


def detect_sfa_hdf5(path) -> bool:
    """True if ``path`` is HDF5 with root attribute ``ehd_format == "sfa-profiles"``."""
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != _HDF5_SIGNATURE:
                return False
        import h5py

        with h5py.File(path, "r") as h5:
            return _text(h5.attrs.get("ehd_format", "")) == MARKER
    except Exception:  # noqa: BLE001 - a detector must never raise
        return False


FORMAT = FormatDescription(
    name="sfa-hdf5",
    label="SFA film-thickness profiles (HDF5, ehd_format = sfa-profiles)",
    suffixes=(".h5", ".hdf5"),
    detect=detect_sfa_hdf5,
    loader=load_sfa_hdf5,
    kind="sfa",
)
