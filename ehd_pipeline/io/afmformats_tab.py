"""afmformats' own tab-separated export of force curves ``.tab``.

Layout (``afmformats.AFMData.export_data(fmt="tab")``): a first line
``# afmformats <version>``, the metadata as a JSON block between
``# BEGIN METADATA`` and ``# END METADATA`` (commented with ``#``), a
commented header line naming the columns (``force``, ``height
(measured)``, ``height (piezo)``, ``segment``, ``time``) and one
tab-separated row per point.

What the curves hold: ``deflection`` [m] = force / the stored spring
constant, the heights, segments 0 / 1 (``False``/``True`` in the file),
and ``time`` [s] when afmformats reads it. Files written by afmformats
0.13.3 (like the shared example) lack the line break after the column
header, so afmformats 0.18 reads neither the ``time`` column nor the first
row; the time base is then rebuilt from the stored sampling rates
(``extra["time_source"]``; it starts at 0, the file's own times have the
same spacing but an offset). Overrides as for the HDF5 export.
"""

from __future__ import annotations

from . import _afmformats
from .registry import FormatDescription

__all__ = ["load_afmformats_tab", "detect_afmformats_tab", "FORMAT"]

RECIPE = _afmformats.AfmRecipe(
    name="afmformats-tab",
    label="afmformats tab-separated export",
    maker="afmformats",
    suffix=".tab",
)


def load_afmformats_tab(path, **overrides) -> list:
    """Load the curve of an afmformats ``.tab`` export.

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Metadata in SI units (``spring_constant`` [N/m], ``sensitivity``
        [m/V], ``rate`` [Hz], ...).

    Returns
    -------
    list of ForceCurve
        One curve.

    Raises
    ------
    FormatError
        Not an afmformats tab file, or a corrupt one.
    """
    return _afmformats.load(
        path, RECIPE, _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix), overrides
    )


def detect_afmformats_tab(path) -> bool:
    """True when the first 4 kB start with ``# afmformats`` or hold its metadata block."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096).decode("utf-8", "replace")
    except OSError:
        return False
    return head.startswith("# afmformats") or "# BEGIN METADATA" in head


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".tab",),
    detect=detect_afmformats_tab,
    loader=load_afmformats_tab,
    kind="afm",
)
