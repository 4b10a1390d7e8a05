"""JPK Instruments force curves, force maps, QI maps and QI series.

Suffixes ``.jpk-force`` (one curve), ``.jpk-force-map`` (force map),
``.jpk-qi-data`` (quantitative-imaging map) and ``.jpk-qi-series``. The files
are zip archives of Java property headers and integer-encoded channels.
Protocols afmformats 0.18 reads (segment styles extend-retract,
extend-pause-retract = creep-compliance, pause-extend-pause-retract =
stress-relaxation) are read with afmformats, which converts the channels to
SI units with the header's conversion sets: ``height`` (piezo, "calibrated"
slot), ``strainGaugeHeight`` / ``capacitiveSensorHeight`` /
``measuredHeight`` (measured height, "nominal" slot) and ``vDeflection``
("force" slot = volts x sensitivity x spring constant). Any other protocol
(e.g. the 9-segment extend, pause, 6 x modulation, retract map of
PyFMLab's tests, which afmformats refuses) is read by our own reader
:mod:`ehd_pipeline.io._jpk_direct`, checked against afmformats to 1e-12 on
every file afmformats reads. Every segment is labelled by its header's
``settings.style``.

What the curves hold
--------------------
* ``height_piezo``, ``height_measured`` [m]: as JPK writes them, pointing
  away from the sample (the "nominal" height is 1e-4 m - 1e-6 m/V x piezo
  volts: it decreases while the piezo extends towards the sample).
* ``deflection`` [m] = vDeflection volts x sensitivity (stored; the force
  follows from ``spring_constant``).
* ``time`` [s] from each segment's duration and number of points;
  ``segment`` 0 extend, 1 retract, 2 pause, 3 modulation, by each segment's
  style (a stress-relaxation curve is pause, extend, pause, retract:
  2, 0, 2, 1).
* Maps and QI files: ``grid_index_x/y``, ``position_x/y`` [m],
  ``grid_shape_x/y`` and ``grid_size_x/y`` [m] per curve.

A file without a spring constant or sensitivity in its header raises
:class:`~ehd_pipeline.errors.MissingMetadataError` naming both if both are
missing; ``load(path, spring_constant=..., sensitivity=...)`` supplies or
replaces them (handed to afmformats' ``meta_override``, which rewrites the
header's conversion factors).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from ..errors import FormatError
from . import _afmformats, _archive, _jpk_direct
from .registry import FormatDescription

__all__ = ["load_jpk", "iter_jpk", "detect_jpk", "FORMAT"]

SUFFIXES = (".jpk-force", ".jpk-force-map", ".jpk-qi-data", ".jpk-qi-series")

#: The first entry of a JPK archive (a zip local file header at byte 0).
_FIRST_ENTRIES = (b"header.properties", b"index/", b"segments/", b"shared-data/")


def _drop_cached_archive(path: Path) -> None:
    """Close afmformats' cached zip handle of ``path``.

    afmformats keeps up to 32 archives open, keyed by path: a file
    rewritten on disk would otherwise be read from the stale handle.
    """
    from afmformats.formats.fmt_jpk.jpk_reader import ArchiveCache

    for key in (path, str(path)):
        arc = ArchiveCache.open_archives.pop(key, None)
        if arc is not None:
            arc.close()


RECIPE = _afmformats.AfmRecipe(
    name="jpk",
    label="JPK force curve / force map / QI map",
    maker="JPK Instruments",
    suffix=".jpk-force",
    native_calibration=True,
    before=_drop_cached_archive,
    after=_drop_cached_archive,
)


def _checked(path, overrides):
    """The archive's notes (sizes, factors, aborted segments checked) and segment styles."""
    notes = _archive.check_archive(path, overrides)
    styles = _jpk_direct.segment_styles(path)
    unknown = [st for st in styles if st not in _jpk_direct.STYLE_CODES]
    if unknown:
        raise FormatError(
            f"segment style(s) {unknown} ('force-segment-header.settings.style'); "
            f"known: {', '.join(_jpk_direct.STYLE_CODES)}",
            path,
        )
    return notes, styles


def load_jpk(path, **overrides) -> list:
    """Load every curve of a JPK ``.jpk-force``, ``.jpk-force-map`` or ``.jpk-qi-data`` file.

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Metadata in SI units, e.g. ``spring_constant`` [N/m] and
        ``sensitivity`` [m/V] (these replace the header's conversion
        factors).

    Returns
    -------
    list of ForceCurve
        One per curve, in the order of the archive's index.

    Raises
    ------
    MissingMetadataError
        The header lacks the spring constant and/or the sensitivity and no
        override supplies it.
    FormatError
        The archive is not a readable JPK file.
    """
    notes, styles = _checked(path, overrides)
    if _afmformats_reads(styles):
        curves = _afmformats.load(
            path,
            RECIPE,
            _afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix),
            overrides,
            segment_codes=[_jpk_direct.STYLE_CODES[st] for st in styles],
        )
    else:
        curves = _jpk_direct.load_direct(path, _afmformats.check_overrides(overrides, path))
    return _archive.flag_curves(curves, notes, path)


def iter_jpk(path, **overrides):
    """The curves of a JPK file one at a time (for maps and QI files of any size).

    Read with our own reader (:mod:`ehd_pipeline.io._jpk_direct`, equal to
    afmformats' values to 1e-12 on every file afmformats reads), one curve's
    members per step; the archive checks of :func:`load_jpk` run first.
    ``extra["reader"]`` says which reader read the curve.
    """
    notes, _ = _checked(path, overrides)
    rates = {curve: (rate, note) for curve, rate, note in notes}
    for n, curve in enumerate(
        _jpk_direct.iter_direct(path, _afmformats.check_overrides(overrides, path))
    ):
        extra = dict(curve.metadata.get("extra") or {})
        extra["reader"] = "ehd_pipeline JPK reader (curves read one at a time)"
        fix = {}
        if n in rates:
            fix["rate"], extra["rate_source"] = rates[n]
        yield curve.with_metadata(extra=extra, **fix)


def _afmformats_reads(styles) -> bool:
    """afmformats 0.18 reads extend-retract, creep-compliance and stress-relaxation only."""
    return tuple(styles) in (
        ("extend", "retract"),
        ("extend", "pause", "retract"),
        ("pause", "extend", "pause", "retract"),
    )


def detect_jpk(path) -> bool:
    """True for a JPK zip archive (never raises).

    The first entry is a JPK header or folder; maps that start with a
    preview (``data-image.force``, ``thumbnail.png``) are recognised by their
    zip directory: a ``header.properties`` beside ``index/`` or ``segments/``.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError:
        return False
    if len(head) < 30 or not head.startswith(b"PK\x03\x04"):
        return False
    n = int.from_bytes(head[26:28], "little")
    if head[30 : 30 + n].startswith(_FIRST_ENTRIES):
        return True
    if not head[30 : 30 + n].startswith((b"data-image", b"thumbnail")):
        return False
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except (OSError, zipfile.BadZipFile, ValueError, RuntimeError, EOFError, NotImplementedError):
        return False
    return "header.properties" in names and any(
        nm.startswith(("index/", "segments/")) for nm in names
    )


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=SUFFIXES,
    detect=detect_jpk,
    loader=load_jpk,
    kind="afm",
    iterate=iter_jpk,
)
