"""AFM Workshop force-distance curves exported as ``.csv`` (read with afmformats).

The export is a short text header (``Force-Distance Curve``, ``Date:``,
``Time:``, ``Mode: Single``, ``Point:``, ``X, um:``, ``Y, um:``, optionally
``Force Constant, nN/nm:`` and ``Light Lever Gain, mV/nm:``) and four
comma-separated columns: ``Extend Z-Sense(nm)``, ``Extend Force(nN)`` or
``Extend T-B(V)``, ``Retract Z-Sense(nm)``, ``Retract Force(nN)`` or
``Retract T-B(V)``. afmformats negates Z-Sense (so heights point away from
the sample) and concatenates extend (segment 0) and retract (segment 1).

What the curves hold
--------------------
* ``height_piezo`` [m]: the Z-Sense (z-sensor) height, the file's only
  height (``extra["height_piezo_source"]``).
* ``force`` [N] when the file stores forces (``Force(nN)`` columns) and
  states no spring constant, as in the shared example: the curve loads
  without one, ``missing_metadata()`` reports ``spring_constant`` and the
  derived deflection (and the tip position) raise
  :class:`~ehd_pipeline.errors.MissingMetadataError` until
  ``spring_constant`` is supplied. With a spring constant (file or
  override) the deflection is stored instead.
* ``T-B(V)`` columns (photodiode volts) need ``spring_constant`` and
  ``sensitivity`` [m/V]: without them the load raises
  MissingMetadataError.
* The export has no time base and no sampling rate: with ``rate`` [Hz]
  supplied (``load(path, rate=...)``), ``time`` = point number / rate
  (``extra["time_source"]``); without it the curve loads without a time
  column and :attr:`ForceCurve.time` raises MissingMetadataError naming
  ``rate``.

The suffix ``.csv`` is shared with the generic delimited-text format: only
files whose first line is ``Force-Distance Curve`` and whose column header
names ``Z-Sense`` are AFM Workshop files.
"""

from __future__ import annotations

from . import _afmformats
from .registry import FormatDescription

__all__ = ["load_afm_workshop", "detect_afm_workshop", "FORMAT"]

RECIPE = _afmformats.AfmRecipe(
    name="afm-workshop-csv",
    label="AFM Workshop force-distance CSV",
    maker="AFM workshop",
    suffix=".csv",
    native_calibration=True,
    single_height_is_piezo=True,
)


def load_afm_workshop(path, **overrides) -> list:
    """Load the force curve of an AFM Workshop ``.csv`` export.

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Metadata in SI units; ``rate`` [Hz] for a time base (the export has
        none), ``spring_constant`` [N/m] and ``sensitivity`` [m/V] when the
        file stores photodiode volts.

    Returns
    -------
    list of ForceCurve
        One curve: extend (segment 0) then retract (segment 1).

    Raises
    ------
    MissingMetadataError
        For volt columns, the calibration not supplied.
    FormatError
        Not an AFM Workshop export, or a corrupt one.
    """
    return _afmformats.load(
        path, RECIPE, _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix), overrides
    )


def detect_afm_workshop(path) -> bool:
    """True when the first 4 kB are an AFM Workshop force-distance header (never raises)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096).decode("utf-8", "replace")
    except OSError:
        return False
    lines = [ln.strip() for ln in head.splitlines()]
    first = next((ln for ln in lines if ln), "")
    return first == "Force-Distance Curve" and any(
        "Z-Sense" in ln and ln.count(",") >= 3 for ln in lines
    )


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".csv",),
    detect=detect_afm_workshop,
    loader=load_afm_workshop,
    kind="afm",
)
