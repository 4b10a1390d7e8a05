"""Checks of zip archives made before anything is inflated (private).

Every zip file :func:`ehd_pipeline.load` opens (JPK, AFM Workshop maps,
Chiaro exports, ...) first passes :func:`check_zip_bounds`: each member's
declared uncompressed size at most :data:`MEMBER_CAP`, all of them at most
:data:`ARCHIVE_CAP` (a reader of the :mod:`zipfile` module never inflates a
member beyond its declared size). JPK archives are checked further:

A JPK file (``.jpk-force``, ``.jpk-force-map``, ``.jpk-qi-data``) is a zip
archive of Java property headers and raw channel data. :func:`check_archive`
reads only the zip directory and the (small) property headers and refuses,
with a :class:`~ehd_pipeline.errors.FormatError` naming the member or field:

* a channel member whose declared uncompressed size exceeds what its segment
  header declares (``num-points`` x 8 bytes, the widest JPK encoding) or the
  absolute cap :data:`MEMBER_CAP`; an archive inflating to more than
  :data:`ARCHIVE_CAP` in all; a property header above :data:`HEADER_CAP` --
  all before a byte is inflated (a zip bomb of 414 kB holding a 400 MiB
  member is refused in milliseconds, not after 14-40 s and 3.4 GB);
* conversion factors that are not finite, zero, or of absurd magnitude
  (every ``...scaling.multiplier`` and ``...scaling.offset``); the
  ``distance`` (sensitivity, m/V) and ``force`` (spring constant, N/m)
  multipliers of the deflection channel go through
  :func:`ehd_pipeline._calibration.check_calibration` unless an override
  replaces them;
* a segment that recorded almost none of the points its settings declare
  (fewer than :data:`MIN_SEGMENT_POINTS`, or under 1 %): an aborted
  recording such as nanite's "bad bead" files (1 of 4100 points per
  segment), which afmformats would return as a 2-point curve "at 0.5 Hz".

A segment that recorded fewer points than declared but enough to be a curve
(an extend segment stopped by its setpoint trigger) is normal; afmformats
then computes the ``rate`` metadata from the *planned* duration (too low,
e.g. 271 Hz for 2005 Hz): :func:`flag_curves` replaces it by the recorded
points / the recorded duration.
"""

from __future__ import annotations

import math
import re
import zipfile
from pathlib import Path

from .. import _calibration
from ..errors import FormatError

__all__ = ["ARCHIVE_CAP", "HEADER_CAP", "MEMBER_CAP", "MIN_SEGMENT_POINTS", "check_archive"]

#: Largest uncompressed channel member accepted [bytes] (256 MiB: 32 M doubles).
MEMBER_CAP = 256 * 2**20
#: Largest uncompressed archive accepted [bytes].
ARCHIVE_CAP = 2 * 2**30
#: Largest property header accepted [bytes].
HEADER_CAP = 16 * 2**20
#: Bytes per point of the widest JPK channel encoding (double).
_POINT_BYTES = 8
#: A segment with fewer recorded points is an aborted recording.
MIN_SEGMENT_POINTS = 10
#: Magnitude limits of a conversion factor.
_FACTOR_RANGE = (1e-30, 1e30)

_SEGMENT = re.compile(r"^(?:index/(?P<curve>\d+)/)?segments/(?P<seg>\d+)/")


def check_zip_bounds(path) -> None:
    """Refuse a zip archive whose members declare more than the caps (no-op for other files).

    Raises
    ------
    FormatError
        A member above :data:`MEMBER_CAP` or a total above :data:`ARCHIVE_CAP`.
    """
    try:
        with open(path, "rb") as fh:
            if fh.read(4) != b"PK\x03\x04":
                return
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, ValueError, NotImplementedError, EOFError):
        return  # not a readable zip (NotImplementedError: a corrupt version field): the loader reports it
    with zf:
        _bounds(zf.infolist(), path)


def _bounds(infos, path) -> None:
    total = sum(i.file_size for i in infos)
    if total > ARCHIVE_CAP:
        raise FormatError(
            f"the archive declares {total} bytes uncompressed, more than the cap "
            f"of {ARCHIVE_CAP}; refused before inflating",
            path,
        )
    big = next((i for i in infos if i.file_size > MEMBER_CAP), None)
    if big is not None:
        raise FormatError(
            f"archive member {big.filename!r} declares {big.file_size} bytes "
            f"uncompressed, more than the cap of {MEMBER_CAP}; refused before "
            "inflating (corrupt file or zip bomb)",
            path,
        )


def _properties(zf: zipfile.ZipFile, info: zipfile.ZipInfo, path) -> dict[str, str]:
    if info.file_size > HEADER_CAP:
        raise FormatError(
            f"JPK archive member {info.filename!r} declares {info.file_size} "
            f"bytes, more than a property header can hold ({HEADER_CAP}); the "
            "archive is corrupt",
            path,
        )
    text = zf.read(info).decode("latin-1")
    out = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line[0] in "#!":
            continue
        key, sep, value = line.partition("=")
        if sep:
            out[key.strip().replace("\\", "")] = value.strip()
    return out


def _int(props: dict, key: str, where: str, path) -> int | None:
    raw = props.get(key)
    if raw is None:
        return None
    try:
        value = int(raw)
    except ValueError:
        raise FormatError(f"{where}: {key}={raw!r} is not an integer", path) from None
    if value < 0:
        raise FormatError(f"{where}: {key}={value} is negative", path)
    return value


#: Conversion slots of the deflection channel that are calibrations: slot -> our key.
_CALIBRATION_SLOTS = {
    ".conversion.distance.scaling.multiplier": "sensitivity",
    ".conversion.force.scaling.multiplier": "spring_constant",
}


def _check_factors(props: dict, where: str, path, overrides: dict) -> None:
    for key, raw in props.items():
        if not key.endswith((".scaling.multiplier", ".scaling.offset")):
            continue
        ours = next((k for slot, k in _CALIBRATION_SLOTS.items() if key.endswith(slot)), None)
        if ours is not None:
            if overrides.get(ours) is None:  # an override replaces the file's value
                _calibration.check_calibration(ours, raw, path=path, field=f"{where}: {key}")
            continue
        try:
            x = float(raw)
        except ValueError:
            raise FormatError(f"{where}: {key}={raw!r} is not a number", path) from None
        multiplier = key.endswith(".multiplier")
        if (
            not math.isfinite(x)
            or abs(x) > _FACTOR_RANGE[1]
            or (multiplier and not _FACTOR_RANGE[0] <= abs(x))
        ):
            raise FormatError(
                f"{where}: the conversion factor {key}={raw} is "
                f"{'not finite' if not math.isfinite(x) else 'absurd'} (a "
                f"multiplier is non-zero with magnitude {_FACTOR_RANGE[0]:g} to "
                f"{_FACTOR_RANGE[1]:g}); the file is corrupt",
                path,
            )


def check_archive(path, overrides: dict | None = None) -> list[tuple[int, str]]:
    """Check a JPK archive's sizes, conversion factors and point counts before reading it.

    Parameters
    ----------
    path : path-like
        The JPK file.
    overrides : dict or None
        Metadata overrides (SI units); an overridden ``sensitivity`` or
        ``spring_constant`` is not required of the file.

    Returns
    -------
    list of (int, float, str)
        ``(curve index, sampling rate [Hz], note)`` for each approach
        segment that recorded fewer points than its settings declare, but
        enough to be kept.

    Raises
    ------
    FormatError
        An oversized member, a corrupt conversion factor, or an aborted
        recording (see the module docstring).
    """
    path = Path(path)
    overrides = overrides or {}
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise FormatError(f"not a readable zip archive ({exc})", path) from None
    with zf:
        infos = zf.infolist()
        _bounds(infos, path)
        by_name = {i.filename: i for i in infos}
        notes = []
        curve_headers = {}
        for info in infos:
            name = info.filename
            if not name.endswith(".properties"):
                continue
            props = _properties(zf, info, path)
            _check_factors(props, name, path, overrides)
            m = re.match(r"^(?:index/(\d+)/)?header\.properties$", name)
            if m:  # only the planned point counts are needed of a curve's header
                curve_headers[int(m.group(1) or 0)] = {
                    k: v for k, v in props.items() if k.endswith("-k-length")
                }
        for info in infos:
            m = _SEGMENT.match(info.filename)
            if not (m and info.filename.endswith("segment-header.properties")):
                continue
            where = info.filename
            props = _properties(zf, info, path)
            curve, seg = int(m.group("curve") or 0), int(m.group("seg"))
            recorded = _int(props, "force-segment-header.num-points", where, path)
            base = info.filename.rsplit("/", 1)[0]
            for key, member in props.items():
                ch = re.match(r"^channel\.(.+)\.data\.file\.name$", key)
                if not ch or f"{base}/{member}" not in by_name:
                    continue
                points = _int(props, f"channel.{ch.group(1)}.data.num-points", where, path)
                points = recorded if points is None else points
                size = by_name[f"{base}/{member}"].file_size
                limit = (
                    MEMBER_CAP if points is None else min(MEMBER_CAP, max(points, 1) * _POINT_BYTES)
                )
                if size > limit:
                    raise FormatError(
                        f"archive member '{base}/{member}' declares {size} bytes "
                        f"uncompressed, but its header declares {points} points (at most "
                        f"{limit} bytes); refused before inflating (corrupt file or zip bomb)",
                        path,
                    )
            planned = _int(
                props, "force-segment-header.settings.segment-settings.num-points", where, path
            )
            if planned is None:
                head = curve_headers.get(curve, {})
                k = {0: "extend", 1: "retract"}.get(seg)
                if k is not None:
                    planned = _int(
                        head, f"force-scan-series.header.force-settings.{k}-k-length", where, path
                    )
            if recorded is None or not planned or recorded >= planned:
                continue
            said = (
                f"curve {curve}, segment {seg} recorded {recorded} of the {planned} points "
                f"its settings declare ({where}: force-segment-header.num-points)"
            )
            if recorded < MIN_SEGMENT_POINTS or 100 * recorded < planned:
                raise FormatError(
                    f"{said}: the recording was aborted and holds no usable "
                    "curve; record it again or leave the file out",
                    path,
                )
            duration = props.get("force-segment-header.duration")
            try:
                rate = recorded / float(duration) if seg == 0 else None
            except (TypeError, ValueError, ZeroDivisionError):
                rate = None
            if rate is not None and math.isfinite(rate) and rate > 0:
                note = (
                    f"{said}; sampling rate {rate:.6g} Hz = recorded points / recorded "
                    "duration (afmformats divides by the planned duration)"
                )
                notes.append((curve, rate, note))
    return notes


def flag_curves(curves: list, notes: list, path) -> list:
    """``curves`` with the sampling rate of each segment cut short corrected.

    ``notes`` are ``(curve index, rate [Hz], text)`` from :func:`check_archive`;
    the text goes to ``extra["rate_source"]``.
    """
    out = list(curves)
    for curve, rate, note in notes:
        if 0 <= curve < len(out):
            extra = dict(out[curve].metadata.get("extra") or {})
            extra["rate_source"] = note
            out[curve] = out[curve].with_metadata(rate=rate, extra=extra)
    return out
