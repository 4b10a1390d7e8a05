"""AFM Workshop force maps: a ``.zip`` of one force-distance ``.csv`` per grid point.

Each member is an AFM Workshop force-distance export (see
:mod:`ehd_pipeline.io.afm_workshop`) with ``Mode: Mapping``, a ``Point:``
number and its stage position ``X, um:`` / ``Y, um:``. The map is read with
afmformats' recipe (maker "AFM workshop", suffix ``.zip``), which orders the
curves by member and derives the grid from the positions: ``grid_shape_x/y``
(distinct positions), ``grid_size_x/y`` [m] (position range plus one pitch),
``grid_index_x/y`` and ``position_x/y`` [m] per curve.

What the curves hold is as for the single CSV export: the Z-Sense height
(a z sensor, afmformats' "height (measured)") is the only height and becomes
``height_piezo`` (``extra["height_piezo_source"]`` says so); ``T-B(V)``
photodiode columns need ``spring_constant`` [N/m] and ``sensitivity`` [m/V];
there is no time base (``rate`` [Hz] builds one).
"""

from __future__ import annotations

import zipfile

from . import _afmformats
from .registry import FormatDescription

__all__ = ["FORMAT", "detect_afm_workshop_map", "load_afm_workshop_map"]

RECIPE = _afmformats.AfmRecipe(
    name="afm-workshop-map",
    label="AFM Workshop force map (zip of CSV)",
    maker="AFM workshop",
    suffix=".zip",
    native_calibration=True,
    needs_calibration=True,
    single_height_is_piezo=True,
)

#: Members read when detecting (the first bytes of each).
_DETECT_MEMBERS = 4


def load_afm_workshop_map(path, **overrides) -> list:
    """Load every curve of an AFM Workshop force-map ``.zip``.

    Parameters
    ----------
    path : str or Path
        The archive.
    **overrides
        ``spring_constant`` [N/m] and ``sensitivity`` [m/V] (the CSVs store
        photodiode volts and no calibration); ``rate`` [Hz] for a time base.

    Returns
    -------
    list of ForceCurve
        One per member, extend (segment 0) then retract (segment 1).

    Raises
    ------
    MissingMetadataError
        Spring constant and/or sensitivity not supplied (both named).
    FormatError
        Not an AFM Workshop map, or a corrupt one.
    """
    return _afmformats.load(
        path, RECIPE, _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix), overrides
    )


def detect_afm_workshop_map(path) -> bool:
    """True for a zip whose members are CSVs starting ``Force-Distance Curve`` (never raises)."""
    try:
        with zipfile.ZipFile(path) as zf:
            infos = [i for i in zf.infolist() if not i.is_dir()]
            if not infos or not all(i.filename.lower().endswith(".csv") for i in infos):
                return False
            for info in infos[:_DETECT_MEMBERS]:
                with zf.open(info) as fh:
                    head = fh.read(64).decode("utf-8", "replace").lstrip("\ufeff").lstrip()
                if not head.startswith("Force-Distance Curve"):
                    return False
            return True
    except (OSError, zipfile.BadZipFile, ValueError, RuntimeError, EOFError, NotImplementedError):
        return False


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".zip",),
    detect=detect_afm_workshop_map,
    loader=load_afm_workshop_map,
    kind="afm",
)
