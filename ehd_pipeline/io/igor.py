"""Asylum Research (MFP-3D, Cypher) force curves in Igor binary waves ``.ibw`` (read with afmformats).

afmformats reads the wave with ``igor2`` and its note (``key: value``
lines): ``SpringConstant`` [N/m], ``InvOLS`` (sensitivity [m/V]),
``NumPtsPerSec`` [Hz], ``ApproachVelocity`` / ``RetractVelocity`` [m/s].
The wave's columns ``Raw``/``Height`` (piezo) and ``ZSnsr``/``ZSensor``
(measured) are heights pointing towards the sample; afmformats negates
them, so they point away from it as in our convention. ``Defl`` [m] is
stored as ``deflection``.

What the curves hold
--------------------
* The file does not separate approach and retract: every point is
  segment 0 (``extra["segment_source"]`` says so); the analysis splits
  the curve at the turnaround.
* ``time`` [s] = point number / ``NumPtsPerSec`` (the wave has no time
  column; ``extra["time_source"]``).
* Overrides: afmformats refuses new calibrations for this format, so
  ``sensitivity`` rescales the deflection (x new / ``InvOLS``) and
  ``spring_constant`` replaces ``SpringConstant`` (force = deflection x k);
  the file's values are kept in ``extra``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import FormatError
from . import _afmformats
from .registry import FormatDescription

__all__ = ["load_igor", "detect_igor", "FORMAT"]

#: Igor binary-wave version -> (BinHeader size, number of uint32 section sizes after
#: the version field [and where they sit]): the sections of the file are the wave
#: (``wfmSize``) and, depending on the version, formula, note, units, labels,
#: string indices and options.
_BIN_HEADERS = {
    1: (8, ((2, 1),)),  # wfmSize
    2: (16, ((2, 3),)),  # wfmSize, noteSize, pictSize
    3: (20, ((2, 4),)),  # wfmSize, noteSize, formulaSize, pictSize
    5: (64, ((4, 15),)),  # wfmSize, formula, note, dataEUnits, dimEUnits[4],
}  # dimLabels[4], sIndices, options1, options2


def check_header(path) -> None:
    """Refuse a binary wave whose header claims more bytes than the file has.

    igor2 trusts the header's section sizes (it builds a struct format of
    that many characters): a corrupt size of a few GB would exhaust the
    memory before any error is raised, so the sizes are checked first.

    Raises
    ------
    FormatError
        Unknown version, a truncated header, or sections larger than the file.
    """
    size = Path(path).stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(64)
    if len(head) < 8:
        raise FormatError(
            f"{RECIPE.label}: the file is too short for a header ({size} bytes)", path
        )
    for order in ("little", "big"):
        version = int.from_bytes(head[:2], order)
        if version in _BIN_HEADERS:
            break
    else:
        raise FormatError(
            f"{RECIPE.label}: unknown binary-wave version (first bytes "
            f"{head[:2].hex()}); versions 1, 2, 3 and 5 exist",
            path,
        )
    header_size, ((start, count),) = _BIN_HEADERS[version]
    if len(head) < header_size:
        raise FormatError(
            f"{RECIPE.label}: truncated header ({len(head)} < {header_size} bytes)", path
        )
    sizes = [int.from_bytes(head[start + 4 * i : start + 4 * i + 4], order) for i in range(count)]
    if sum(sizes) + header_size > size:
        raise FormatError(
            f"{RECIPE.label} version {version}: the header's section sizes "
            f"({sum(sizes)} bytes, wave {sizes[0]}) exceed the file size ({size} "
            "bytes): truncated or corrupt file",
            path,
        )


RECIPE = _afmformats.AfmRecipe(
    name="asylum-ibw",
    label="Asylum Research Igor binary wave",
    maker="Asylum Research",
    suffix=".ibw",
    before=lambda path: _before(path),
    after=lambda path: _after(path),
)

#: igor2 logs a failed read at ERROR level with the whole data block as text
#: (kilobytes of bytes repr on stderr); the error itself reaches the user as
#: our FormatError, so the logger is muted while we read.
_IGOR2_LOGGER = "igor2.binarywave"


def _before(path) -> None:
    logging.getLogger(_IGOR2_LOGGER).disabled = True
    check_header(path)


def _after(path) -> None:
    logging.getLogger(_IGOR2_LOGGER).disabled = False


def load_igor(path, **overrides) -> list:
    """Load the force curve of an Asylum Research ``.ibw`` file.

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
        One curve (all points segment 0).

    Raises
    ------
    FormatError
        Not a force-curve wave, or a corrupt file.
    """
    return _afmformats.load(
        path, RECIPE, _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix), overrides
    )


#: Igor binary-wave version -> bytes covered by the header checksum
#: (BinHeader + WaveHeader of that version).
_CHECKSUM_BYTES = {1: 8 + 110, 2: 16 + 110, 3: 20 + 110, 5: 64 + 320}


def detect_igor(path) -> bool:
    """True for an Igor binary wave: known version and a valid header checksum (reads 384 bytes).

    Igor writes the headers so that their 16-bit words sum to 0 (mod 2^16).
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(_CHECKSUM_BYTES[5])
    except OSError:
        return False
    if len(head) < 2:
        return False
    for order in ("<", ">"):
        version = int.from_bytes(head[:2], "little" if order == "<" else "big")
        n = _CHECKSUM_BYTES.get(version)
        if n is not None and len(head) >= n:
            words = np.frombuffer(head[:n], dtype=f"{order}u2").astype(np.int64)
            if int(words.sum()) % 65536 == 0:
                return True
    return False


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".ibw",),
    detect=detect_igor,
    loader=load_igor,
    kind="afm",
)
