"""NT-MDT Nova force curves exported as ``.txt`` (read with afmformats).

The export has no header and no metadata at all: three tab-separated
columns, with decimal commas or points: height [nm], deflection signal
during approach, deflection signal during retraction (the DFL signal, in
nA). afmformats reverses the approach column (so that points are in time
order), crops the constant padding the export adds at the start of each
column, and computes force [N] = signal [nA] x 1e-9 x sensitivity x spring
constant.

What the curves hold
--------------------
* ``height_piezo`` [m]: the file's height column (points away from the
  sample: it decreases during the approach); ``extra["height_piezo_source"]``.
* ``deflection`` [m] = signal x sensitivity. **Units of the sensitivity**:
  the DFL signal is a photodiode current, so for this format
  ``sensitivity`` is in **m/A** (metres per ampere of DFL signal), not m/V
  (``extra["sensitivity_unit"]``).
* ``time`` [s] = point number / ``rate`` (when ``rate`` [Hz] is supplied;
  otherwise :attr:`ForceCurve.time` raises MissingMetadataError) and
  segments 0 (approach), 1 (retract).

Nothing of the calibration is in the file: ``spring_constant`` [N/m] and
``sensitivity`` [m/A] must be supplied, and ``rate`` [Hz] for a time base,
e.g. ``load(path, spring_constant=0.06, sensitivity=50e-9, rate=1000)``; a
load without the calibration raises MissingMetadataError naming both.

The suffix ``.txt`` is shared with the generic delimited-text format: a
``.txt`` file is NT-MDT only if its first lines are exactly three
tab-separated numbers, with no header or comment line.
"""

from __future__ import annotations

import re
from types import MappingProxyType

from . import _afmformats
from .registry import FormatDescription

__all__ = ["load_ntmdt", "detect_ntmdt", "FORMAT"]

RECIPE = _afmformats.AfmRecipe(
    name="ntmdt-txt",
    label="NT-MDT Nova text export",
    maker="NT-MDT Spectrum Instruments",
    suffix=".txt",
    native_calibration=True,
    needs_calibration=True,
    single_height_is_piezo=True,
    sensitivity_unit="m/A",
    notes=MappingProxyType({"sensitivity_unit": "m/A (the DFL signal of the file is in nA)"}),
)

_NUMBER = re.compile(r"^[-+]?(\d+([.,]\d*)?|[.,]\d+)([eE][-+]?\d+)?$")


def load_ntmdt(path, **overrides) -> list:
    """Load the force curve of an NT-MDT Nova ``.txt`` export.

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Required: ``spring_constant`` [N/m] and ``sensitivity`` [m/A of DFL
        signal]; ``rate`` [Hz] for a time base; other metadata in SI units.

    Returns
    -------
    list of ForceCurve
        One curve: approach (segment 0) then retract (segment 1).

    Raises
    ------
    MissingMetadataError
        Any of the three required values is not supplied (all are named).
    FormatError
        Not three numeric columns, or a corrupt file.
    """
    return _afmformats.load(
        path, RECIPE, _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix), overrides
    )


def detect_ntmdt(path, min_lines: int = 5, max_lines: int = 20) -> bool:
    """True when the first lines (up to 2 kB) are three tab-separated numbers each (never raises).

    At least ``min_lines`` and at most ``max_lines`` lines are checked.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(2048)
        text = head.decode("ascii")
    except (OSError, UnicodeDecodeError):
        return False
    lines = text.splitlines()
    if len(head) == 2048 and lines:
        lines = lines[:-1]  # the last line may be cut
    lines = [ln for ln in lines[:max_lines] if ln.strip()]
    if len(lines) < min_lines:
        return False
    for ln in lines:
        fields = ln.strip().split("\t")
        if len(fields) != 3 or not all(_NUMBER.match(f.strip()) for f in fields):
            return False
    return True


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".txt",),
    detect=detect_ntmdt,
    loader=load_ntmdt,
    kind="afm",
)
