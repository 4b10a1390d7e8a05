"""HDF5 file of one solver run (``ehd solve -o OUT.h5``), schema ``ehd-solution/1``.

Layout::

    /                    attrs: ehd_pipeline_schema = "ehd-solution/1", package_version,
                                created (UTC ISO 8601), scene (JSON of the scene's named keys),
                                success, status, message, wall_time [s], counters (JSON),
                                error_estimate (JSON: N and m, signed, or null)
    /series/<name>       1-D, one value per saved time: t [s], D [m], F [N], h0 [m],
                         hmin [m], r_hmin [m], p_min [Pa]; w0 [m] (deformable wall),
                         Z [m] (with a spring)
    /profiles/r          the grid nodes [m]
    /profiles/<name>     (n_saved, N): h [m], p [Pa]; w [m] (deformable), Pi [Pa]
                         (surface forces)

Every dataset has a ``unit`` attribute (SI) and a ``label``. Writing is atomic
(:func:`ehd_pipeline._atomic.atomic_path`).
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import h5py
import numpy as np

from .._atomic import atomic_path
from ..errors import ResultsFileError
from .result import _DESCRIPTIONS, PROFILE_UNITS, SERIES_UNITS

__all__ = ["SOLUTION_SCHEMA", "write_solution", "read_solution"]

SOLUTION_SCHEMA = "ehd-solution/1"


def _atomic_h5(path: Path, fill, overwrite: bool) -> Path:
    with atomic_path(path, overwrite=overwrite, hint="give --force to replace it") as tmp:
        with h5py.File(tmp, "x") as h5:
            fill(h5)
    return path


def write_solution(path, result, overwrite=False) -> Path:
    """Write a :class:`~.result.SolveResult` to ``path`` (HDF5, atomically)."""
    from .. import __version__

    def fill(h5):
        h5.attrs["ehd_pipeline_schema"] = SOLUTION_SCHEMA
        h5.attrs["package_version"] = __version__
        h5.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        h5.attrs["scene"] = json.dumps(result.scene.to_dict(), sort_keys=True)
        h5.attrs["success"] = bool(result.success)
        h5.attrs["status"] = result.status
        h5.attrs["message"] = result.message
        h5.attrs["wall_time"] = float(result.wall_time)
        h5.attrs["counters"] = json.dumps(result.counters.to_dict())
        est = result.error_estimate
        # SI: N and m (signed, computed minus exact), "null" when not estimated
        h5.attrs["error_estimate"] = json.dumps(None if est is None else est.to_dict())
        g = h5.create_group("series")
        for name, arr in result.series.items():
            ds = g.create_dataset(name, data=np.asarray(arr))
            ds.attrs["unit"] = SERIES_UNITS[name]
            ds.attrs["label"] = _DESCRIPTIONS[name]
        g = h5.create_group("profiles")
        ds = g.create_dataset("r", data=np.asarray(result.r))
        ds.attrs["unit"] = "m"
        ds.attrs["label"] = _DESCRIPTIONS["r"]
        for name, arr in result.profiles.items():
            ds = g.create_dataset(name, data=np.asarray(arr), compression="gzip")
            ds.attrs["unit"] = PROFILE_UNITS[name]
            ds.attrs["label"] = _DESCRIPTIONS[name]

    return _atomic_h5(Path(path), fill, overwrite)


def read_solution(path) -> dict:
    """Read a solution file back: {"attrs": {...}, "series": {...}, "profiles": {...}}.

    Raises ResultsFileError when the file is not an ``ehd-solution/1`` file.
    """
    path = Path(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise ResultsFileError(f"cannot open as HDF5 ({exc})", path) from None
    with h5:
        if h5.attrs.get("ehd_pipeline_schema") != SOLUTION_SCHEMA:
            raise ResultsFileError(
                f"not an {SOLUTION_SCHEMA} file (root attribute ehd_pipeline_schema)", path
            )
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in h5.attrs.items()}
        attrs["scene"] = json.loads(attrs["scene"])
        attrs["counters"] = json.loads(attrs["counters"])
        if "error_estimate" in attrs:
            attrs["error_estimate"] = json.loads(attrs["error_estimate"])
        series = {k: ds[()] for k, ds in h5["series"].items()}
        units = {k: ds.attrs["unit"] for k, ds in h5["series"].items()}
        profiles = {k: ds[()] for k, ds in h5["profiles"].items()}
        units.update({f"profiles/{k}": ds.attrs["unit"] for k, ds in h5["profiles"].items()})
    return {"attrs": attrs, "series": series, "profiles": profiles, "units": units}
