"""afmformats' own HDF5 export of force curves ``.h5``.

Layout (written by ``afmformats.AFMData.export_data(fmt="hdf5")``): root
attributes ``software = "afmformats"`` and ``software version``; one group
per curve named ``"0"``, ``"1"``, ... whose attributes are afmformats
metadata (SI units) and whose datasets are the columns ``force`` [N],
``height (measured)`` [m], ``height (piezo)`` [m], ``segment``, ``time``
[s], each with a ``unit`` attribute.

What the curves hold: ``deflection`` [m] = force / the stored spring
constant (the force follows ``spring_constant``), heights and time as
stored, segments 0 approach / 1 retract. afmformats refuses new
calibrations for this format; ``sensitivity`` overrides rescale the
deflection (x new / stored value) and ``spring_constant`` replaces the
stored value (stored values kept in ``extra``).

The suffix ``.h5`` is shared with ehd_pipeline's results files (root
attribute ``ehd_pipeline_schema``): only files with afmformats' root
attributes and a curve group ``"0"`` are this format.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import FormatError
from . import _afmformats
from .registry import FormatDescription

__all__ = ["load_afmformats_hdf5", "detect_afmformats_hdf5", "FORMAT"]

#: Largest number of points per stored byte accepted for a curve: real curves of
#: noisy floats do not compress below about a byte per point, while a corrupt
#: dataspace can claim billions of points (h5py would allocate them before reading).
_MAX_POINTS_PER_BYTE = 4


def check_file(h5, path) -> None:
    """Refuse an open HDF5 file that is not an afmformats export with sane curve groups.

    Raises
    ------
    FormatError
        An ehd_pipeline results file; missing afmformats root attributes or
        curve group ``"0"``; a root member that is not a group; a dataset
        that is not 1-D or claims more than ``_MAX_POINTS_PER_BYTE`` x the
        file size points (h5py would allocate them before reading).
    """
    import h5py

    if "ehd_pipeline_schema" in h5.attrs:
        raise FormatError(
            "this is an ehd_pipeline results file, not raw AFM data: read it with "
            "ehd_pipeline.io.results.read_results",
            path,
        )
    if not _is_afmformats(h5):
        raise FormatError(
            "not an afmformats HDF5 export: it needs the root attributes "
            "software='afmformats' and 'software version' and a curve group '0'",
            path,
        )
    limit = _MAX_POINTS_PER_BYTE * Path(path).stat().st_size
    for key, group in h5.items():
        if not isinstance(group, h5py.Group):
            raise FormatError(f"{RECIPE.label}: root member {key!r} is not a curve group", path)
        for name, ds in group.items():
            if not isinstance(ds, h5py.Dataset) or len(ds.shape) != 1:
                raise FormatError(f"{RECIPE.label}: '{key}/{name}' is not a 1-D dataset", path)
            if ds.shape[0] > limit:
                raise FormatError(
                    f"{RECIPE.label}: '{key}/{name}' claims {ds.shape[0]} "
                    f"points, more than a {limit // _MAX_POINTS_PER_BYTE}-byte "
                    "file can hold (corrupt file)",
                    path,
                )


def _is_afmformats(h5) -> bool:
    import h5py

    software = h5.attrs.get("software")
    if isinstance(software, bytes):
        software = software.decode("utf-8", "replace")
    return (
        software == "afmformats"
        and "software version" in h5.attrs
        and isinstance(h5.get("0"), h5py.Group)
    )


def _read(path, meta_override=None) -> list:
    """afmformats' datasets, read eagerly from one open file.

    afmformats' reader reopens the file for every column when given a path;
    given the open file it reads them from there. The columns are read
    before the file is closed.
    """
    import h5py

    afm_load = _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix)
    with h5py.File(path, "r") as h5:
        check_file(h5, path)
        datasets = afm_load(h5, meta_override=meta_override)
        return [
            {"data": {c: dd["data"][c] for c in dd["data"]}, "metadata": dd["metadata"]}
            for dd in datasets
        ]


RECIPE = _afmformats.AfmRecipe(
    name="afmformats-hdf5",
    label="afmformats HDF5 export",
    maker="afmformats",
    suffix=".h5",
)

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def load_afmformats_hdf5(path, **overrides) -> list:
    """Load every curve of an afmformats HDF5 export.

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Metadata in SI units (``spring_constant`` [N/m], ``sensitivity``
        [m/V], ...).

    Returns
    -------
    list of ForceCurve
        One per curve group, in afmformats' order.

    Raises
    ------
    FormatError
        Not an afmformats HDF5 file (e.g. an ehd_pipeline results file), or
        a corrupt one.
    """
    return _afmformats.load(path, RECIPE, _read, overrides)


def detect_afmformats_hdf5(path) -> bool:
    """True for an HDF5 file with afmformats' root attributes and a group ``"0"`` (never raises)."""
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != _HDF5_MAGIC:
                return False
        import h5py

        with h5py.File(path, "r") as h5:
            return "ehd_pipeline_schema" not in h5.attrs and _is_afmformats(h5)
    except Exception:  # h5py raises OSError, KeyError, RuntimeError... on corrupt files
        return False


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".h5",),
    detect=detect_afmformats_hdf5,
    loader=load_afmformats_hdf5,
    kind="afm",
)
