r"""Bruker (Digital Instruments) Nanoscope force curves and force volumes.

Written from the layout of the files themselves (the text header and the
binary block it describes); no code of other projects was used.

File layout
-----------
A Nanoscope file is a text header followed by binary data. The header is
Latin-1 text with CR LF line ends:

* ``\*Name list`` lines open a section (``\*Force file list``,
  ``\*Equipment list``, ``\*Scanner list``, ``\*Ciao scan list``,
  ``\*Ciao force list``, one ``\*Ciao force image list`` per recorded
  channel, for force volumes also ``\*Ciao image list`` for the height
  image); ``\*File list end`` closes the header, which is then padded with
  a Ctrl-Z (0x1A) and zero bytes up to ``\Data length`` of the first
  section (the header length in bytes).
* ``\key: value`` lines hold parameters. Keys starting with ``@`` are
  "Ciao" parameters, optionally with a group number (``@4:Z scale``), whose
  values read ``V [soft scale] (hard scale unit/LSB) hard value unit``
  (a value), ``C [...] number`` (a scale) or ``S [tag] "text"`` (a
  selection). A soft scale ``[Sens. DeflSens]`` names the sensitivity line
  ``\@Sens. DeflSens: V 27.39 nm/V`` that turns volts into length.

Every ``\*Ciao force image list`` gives ``\Data offset`` and ``\Data length``
[bytes] of its channel, ``\Samps/line`` (points per extend and per retract
segment, e.g. ``1024 1024``), ``\Spring Constant`` [N/m], ``@N:Image Data``
(the channel, e.g. ``"Deflection Error"``), ``@N:Z scale`` (its hard scale
[V/LSB] and its sensitivity) and ``@N:Ramp Size`` (the z ramp, in volts of
the ``Sens. Zsens`` piezo sensitivity [nm/V]). ``\*Ciao force list`` gives
the ramp velocities ``\Forward vel.`` / ``\Reverse vel.`` [V/s of the
piezo] and the ``\Scan rate`` [Hz] of the full extend + retract cycle.

What the data showed (the shared MultiMode 8 file, NanoScope 9.20)
------------------------------------------------------------------
* **Bytes per point.** The header says ``\Bytes/pixel: 2`` but ``\Data
  length: 8192`` holds 2 x 1024 points: the samples are **little-endian
  32-bit signed integers**. The loader therefore takes the width from
  ``\Data length`` / (number of curves x points per curve), which must be
  2 or 4, and records the header's claim in ``extra``.
* **Scaling.** volts = LSB x hard scale (the number in parentheses of
  ``@4:Z scale``, 0.000375 V/LSB). That hard scale is the step of a
  16-bit converter (65536 x 0.000375 V = 24.576 V, i.e. +-12.288 V), so the
  LSB it refers to is a 16-bit count, whatever width the words on disk
  have. With that scale the single curve's approach rises by 1.27 V from
  its far baseline to the turnaround, matching the recorded relative
  trigger ``@4:Trig Threshold Deflection`` of 1.2 V. Deflection [m] = volts
  x deflection sensitivity (``\@Sens. DeflSens``; a sensitivity line
  without a unit, as in this file, is read as nm/V; V/nm is inverted).
* **Force volumes: 8 fractional bits (the factor 256).** The force-volume
  file (NanoScope 9.20, ``Operating mode: Force Volume``) declares the same
  ``Bytes/pixel: 2`` and the same hard scale, and its ``\Data length``
  (2097152 = 256 curves x 2048 points x 4) again says 4 bytes per point.
  But the header does not say how a 16-bit count sits in a 32-bit word,
  and the two files differ: in the single curve the words *are* the counts
  (upper two bytes a sign extension, every low-byte value occurs); in the
  force volume **every** word's low byte is 0x00 or 0xFF (0xFF almost
  only for negative words): the words are counts x 256, a fixed-point
  number with 8 fractional bits (0xFF = a fraction of -1/256 from
  rounding). Read as counts they give a 8.5 um deflection rise on a 2 um
  ramp, 256 x the trigger and a contact slope |d deflection / dz| of 30
  (a hard wall gives at most 1); divided by 256 the rise of every one of
  the 256 curves is 32.2-34.5 nm (median 33.3 nm) against the trigger's
  1.2 V x 27.39 nm/V = 32.9 nm, and the baseline noise equals the single
  curve's. The loader therefore decides **from the bytes**: 4-byte words
  whose low bytes are all 0x00/0xFF (and that use more than 12 bits, so a
  flat or tiny signal is not mistaken for it) are divided by 256; other
  words are counts. A genuine 32-bit count signal passes this test with
  probability (2/256)^n for n points, i.e. never. ``extra["sample
  encoding"]`` says which was found, and the load-time plausibility checks
  (the trigger set-point and the contact compliance, see
  :mod:`ehd_pipeline.io._plausibility`) would flag a wrong decision.
* **Deflection Sensitivity Correction** (``\*Ciao force list``, 1.08
  here) is *not* applied to the deflection: it is the single correction
  factor of Bruker's thermal-tune spring-constant calibration (treated
  like the chi factor, squared in the denominator, per Bruker's
  application support on the Nanoscale World forum), i.e. it is already
  inside the recorded ``\Spring Constant``. It is kept in ``extra``.
* **Fields refused unless neutral.** ``@Z magnify`` and ``Z magnew force``
  (1), ``@4:Z offset``, ``@4:Z input offset``, ``@4:Volume offset`` and
  ``Force offset`` (0) and ``Invert`` (Normal) would change the numbers;
  the shared files have only the neutral values, so any other value is
  refused with a message naming the field instead of being guessed at.
* **Channel by name.** The deflection is the force image list whose
  ``@4:Image Data`` is ``"Deflection Error"`` (then ``"Deflection"``,
  ``"Vertical Deflection"``, then any single name containing
  "deflection"); two candidates of the same name are refused. Other
  channels (e.g. ``"Height Sensor"``) are listed in ``extra["channels"]``.
* **Trigger.** ``Trigger mode: Relative`` or ``Absolute`` with ``@4:Trig
  Threshold Deflection`` [V] gives ``metadata["setpoint"]`` [N] = volts x
  sensitivity x spring constant (with any override applied), which the
  plausibility check compares with the force reached.
* **Order and offsets.** Each curve is stored as the extend segment (the
  first ``Samps/line`` points) followed by the retract segment, both
  **ordered from the turnaround point outwards** ("left to right" on a
  deflection-versus-z plot): the extend segment is stored in *reverse*
  time order, the retract segment in time order. Evidence: both stored
  segments start at the highest deflection (4264 and 4204 LSB, i.e. in
  contact) and fall to their far baselines; the first stored segment is
  smooth and its far baseline lies above that of the second (hydrodynamic
  drag pushes the probe away on approach), while the second shows the
  adhesive dip below its baseline that only a retract has. The loader
  returns points in time order: approach (segment 0), then retract
  (segment 1).
* **Padding.** This file has none (no run of repeated values at either
  end of a segment, both segments hold exactly ``Samps/line`` points);
  no points are dropped. A file whose ``\Data length`` does not match the
  declared points is rejected rather than guessed at.

Heights and time
----------------
No z-sensor channel is read; ``height_piezo`` [m] is the nominal ramp:
``Ramp Size`` [V] x ``Sens. Zsens`` [nm/V], spaced linearly, zero at the
turnaround (full extension) and equal to the ramp size at the far end, so
that it *decreases on approach* as :mod:`ehd_pipeline.data` requires. The
duration of each segment is ramp [V] / velocity [V/s] (``\Forward vel.``
for the approach, ``\Reverse vel.`` for the retract), or half the period of
``\Scan rate`` when the velocities are absent; the points of a segment are
equally spaced in time and ``\Hold Time`` [s] (if any) separates the
segments. The deflection's zero is the instrument's (not a baseline).

Force volumes
-------------
A file with a ``\*Ciao image list`` (the height image of a force volume)
holds nx x ny curves (``\Samps/line`` x ``\Number of lines`` of that
image list) one after the other in the force image data, each as
[extend | retract]; curve ``i`` is grid point ``(i % nx, i // nx)``
(row-major, as recorded). ``\Scan Size`` of the image list (``2 2 ~m``:
Nanoscope writes ``~m`` for um; one number means a square) gives
``grid_size_x/y`` [m]; ``position_x/y`` [m] are pixel centres relative to
the scan centre ``\X Offset`` / ``\Y Offset`` of the ``\*Ciao scan
list``: ``offset + (index + 0.5 - n / 2) x size / n`` (which image corner
row 0 is, the header does not say). Without an image list the file is a
single curve.

Other channels (e.g. a height sensor) are listed in ``extra`` but not read.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _calibration
from ..data import METADATA, ForceCurve, file_sha256
from ..errors import FormatError, MissingMetadataError
from ._plausibility import check_curve, flag
from .registry import FormatDescription

__all__ = [
    "read_header",
    "load_bruker",
    "iter_bruker",
    "detect_bruker",
    "NanoscopeHeader",
    "CiaoValue",
    "FORMAT",
]

_MAGICS = (b"\\*Force file list", b"\\*File list")
_HEADER_SCAN = 1 << 18  # bytes detect() searches for a force image list
_KEY_RE = re.compile(r"^\\(.*?):(?:\s|$)(.*)$")
_CIAO_RE = re.compile(r"^([VCS])\s*(?:\[([^\]]*)\])?\s*(?:\(([^)]*)\))?\s*(.*)$")
_NUM_RE = re.compile(r"^[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")

#: Length units of sensitivities, in metres.
_LENGTH = {
    "pm": 1e-12,
    "nm": 1e-9,
    "um": 1e-6,
    "~m": 1e-6,
    "\u00b5m": 1e-6,
    "\u03bcm": 1e-6,
    "mm": 1e-3,
    "m": 1.0,
}


@dataclass(frozen=True)
class CiaoValue:
    """One parsed Ciao parameter ``V [soft] (hard unit/LSB) value unit``.

    Attributes
    ----------
    kind : {"V", "C", "S"}
        Value, scale or selection.
    soft_scale : str or None
        Name of the sensitivity in brackets (``"Sens. DeflSens"``).
    hard_scale : float or None
        Number in parentheses [unit per LSB].
    hard_scale_unit : str or None
        Its unit (e.g. ``"V/LSB"``).
    value : float or None
        The hard value (a number), None for selections.
    unit : str
        Unit of the hard value, or the text of a selection.
    """

    kind: str
    soft_scale: str | None
    hard_scale: float | None
    hard_scale_unit: str | None
    value: float | None
    unit: str


@dataclass(frozen=True)
class NanoscopeHeader:
    """The parsed text header: its sections in file order.

    Attributes
    ----------
    sections : tuple of (str, dict)
        Section name (without ``\\*``) and its ``key -> raw value`` dict;
        names repeat (one ``Ciao force image list`` per channel).
    length : int
        Bytes of the header up to and including ``\\*File list end``.
    """

    sections: tuple
    length: int

    def section(self, name: str) -> dict | None:
        """The first section called ``name`` (case-insensitive), or None."""
        found = self.all(name)
        return found[0] if found else None

    def all(self, name: str) -> list[dict]:
        """Every section called ``name`` (case-insensitive)."""
        return [d for n, d in self.sections if n.lower() == name.lower()]

    def find(self, key: str) -> str | None:
        """The first value of ``key`` (case-insensitive) in any section."""
        for _, d in self.sections:
            v = _get(d, key)
            if v is not None:
                return v
        return None


def _get(d: dict, key: str) -> str | None:
    key = key.lower()
    for k, v in d.items():
        if k.lower() == key:
            return v
    return None


def _get_group(d: dict, name: str) -> str | None:
    """Value of a Ciao key ``@<group>:name`` (any group) or ``@name``."""
    pat = re.compile(r"^@(?:\d+:)?" + re.escape(name) + r"$", re.IGNORECASE)
    for k, v in d.items():
        if pat.match(k):
            return v
    return None


def parse_ciao(text: str) -> CiaoValue:
    """Parse the value of a Ciao (``\\@...``) parameter.

    Raises
    ------
    FormatError
        ``text`` is not a Ciao value or its hard scale is not a number (the
        message names the text; callers add the file and the key).
    """
    m = _CIAO_RE.match(text.strip())
    if not m:
        raise FormatError(f"not a Ciao value: {text!r}")
    kind, soft, hard, rest = m.groups()
    hard_scale = hard_unit = None
    if hard:
        hm = _NUM_RE.match(hard.strip())
        if not hm:
            raise FormatError(f"hard scale {hard!r} is not a number")
        hard_scale = float(hm.group(0))
        hard_unit = hard.strip()[hm.end() :].strip() or None
    value = None
    unit = rest.strip()
    if kind in "VC":
        vm = _NUM_RE.match(unit)
        if vm:
            value = float(vm.group(0))
            unit = unit[vm.end() :].strip()
    else:
        unit = unit.strip('"')
    return CiaoValue(kind, soft.strip() if soft else None, hard_scale, hard_unit, value, unit)


def read_header(path) -> NanoscopeHeader:
    """Read and parse the text header of a Nanoscope file.

    Raises
    ------
    FormatError
        The file does not start like a Nanoscope file, or its header has no
        end (truncated).
    """
    path = Path(path)
    with open(path, "rb") as fh:
        first = fh.read(1 << 16)
    if not first.startswith(_MAGICS):
        raise FormatError(
            "not a Bruker Nanoscope file (the header must start with "
            "'\\*Force file list' or '\\*File list')",
            path,
        )
    # the header length is the first section's \Data length
    m = re.search(rb"\\Data length:\s*(\d+)", first)
    if not m:
        raise FormatError(
            "the header has no '\\Data length' in its first section "
            "(truncated or not a Nanoscope file)",
            path,
        )
    size = path.stat().st_size
    hlen = int(m.group(1))
    with open(path, "rb") as fh:
        raw = fh.read(min(max(hlen, 1), size))
    end = raw.find(b"\\*File list end")
    if end < 0:
        raise FormatError(
            f"the header has no '\\*File list end' within its declared length "
            f"('\\Data length: {hlen}' of the first section; the file has {size} bytes): "
            "the file is truncated or corrupt",
            path,
        )
    text = raw[:end].decode("latin-1")
    sections = []
    current: dict | None = None
    for line in text.splitlines():
        line = line.rstrip("\r\n")
        if line.startswith("\\*"):
            current = {}
            sections.append((line[2:].strip(), current))
            continue
        km = _KEY_RE.match(line)
        if km and current is not None:
            key = km.group(1).strip()
            if key not in current:  # the first occurrence counts
                current[key] = km.group(2).strip()
    if not sections:
        raise FormatError("the header has no sections", path)
    return NanoscopeHeader(tuple(sections), end + len(b"\\*File list end"))


def _number(value: str | None, field: str, path, *, positive=False, integer=False) -> float:
    if value is None:
        raise FormatError(f"the header lacks '\\{field}'", path)
    m = _NUM_RE.match(value.strip())
    if not m:
        raise FormatError(f"'\\{field}' is not a number ({value!r})", path)
    x = float(m.group(0))
    if not math.isfinite(x) or (positive and x <= 0) or (integer and x != int(x)):
        what = "a positive " + ("integer" if integer else "number") if positive else "finite"
        raise FormatError(f"'\\{field}' must be {what}, got {value!r}", path)
    return int(x) if integer else x


def _ciao(d: dict, name: str, path, where: str) -> CiaoValue:
    raw = _get_group(d, name)
    if raw is None:
        raise FormatError(f"the '\\*{where}' section lacks '\\@{name}'", path)
    try:
        return parse_ciao(raw)
    except ValueError as exc:
        raise FormatError(f"'\\@{name}' in '\\*{where}' is malformed: {exc}", path) from None


def _sensitivity(header: NanoscopeHeader, name: str, path) -> tuple[float, str]:
    """A ``Sens. ...`` line in metres per volt, and its raw text."""
    raw = header.find("@" + name)
    if raw is None:
        raise FormatError(f"the header lacks the sensitivity '\\@{name}'", path)
    try:
        cv = parse_ciao(raw)
    except ValueError as exc:
        raise FormatError(f"'\\@{name}' is malformed: {exc}", path) from None
    if cv.value is None or not math.isfinite(cv.value) or cv.value <= 0:
        raise FormatError(f"'\\@{name}' must be a positive number, got {raw!r}", path)
    unit = cv.unit.replace(" ", "")
    if unit in ("", "nm/V"):
        return cv.value * 1e-9, raw
    num, _, den = unit.partition("/")
    if den == "V" and num in _LENGTH:
        return cv.value * _LENGTH[num], raw
    if num == "V" and den in _LENGTH:
        return _LENGTH[den] / cv.value, raw
    raise FormatError(
        f"'\\@{name}' has unit {cv.unit!r}; expected a length per volt "
        "(nm/V, um/V) or volts per length (V/nm)",
        path,
    )


@dataclass(frozen=True)
class _Channel:
    index: int
    name: str
    tag: str
    offset: int
    length: int
    declared_bpp: int | None
    n_ext: int
    n_ret: int
    section: dict


def _channels(header: NanoscopeHeader, path) -> list[_Channel]:
    lists = header.all("Ciao force image list")
    if not lists:
        kind = "an image file" if header.sections[0][0].lower() == "file list" else "corrupt"
        raise FormatError(
            f"no '\\*Ciao force image list' section: {kind}, not a force curve or force volume",
            path,
        )
    out = []
    for i, d in enumerate(lists):
        where = f"Ciao force image list' #{i}"
        samps = _get(d, "Samps/line")
        if samps is None:
            raise FormatError(f"'\\*{where} lacks '\\Samps/line'", path)
        parts = samps.split()
        try:
            counts = [int(p) for p in parts[:2]]
        except ValueError:
            raise FormatError(
                f"'\\Samps/line' of '\\*{where} must be integers, got {samps!r}", path
            ) from None
        if not counts or any(c <= 0 for c in counts):
            raise FormatError(
                f"'\\Samps/line' of '\\*{where} must be positive, got {samps!r}", path
            )
        n_ext, n_ret = (counts[0], counts[0]) if len(counts) == 1 else counts
        sel = _get_group(d, "Image Data")
        tag = name = "unknown"
        if sel is not None:
            try:
                cv = parse_ciao(sel)
                tag, name = (cv.soft_scale or ""), cv.unit
            except ValueError:
                pass
        bpp = _get(d, "Bytes/pixel")
        out.append(
            _Channel(
                index=i,
                name=name,
                tag=tag,
                offset=_number(_get(d, "Data offset"), "Data offset", path, integer=True),
                length=_number(
                    _get(d, "Data length"), "Data length", path, positive=True, integer=True
                ),
                declared_bpp=_number(bpp, "Bytes/pixel", path, positive=True, integer=True)
                if bpp is not None
                else None,
                n_ext=n_ext,
                n_ret=n_ret,
                section=d,
            )
        )
    return out


#: Names of the cantilever deflection channel, in order of preference ("Deflection Error"
#: is the vertical photodiode signal the trigger and the contact-mode feedback act on).
_DEFLECTION_NAMES = ("deflection error", "deflection", "vertical deflection")


def _deflection_channel(channels: list[_Channel], path) -> _Channel:
    """The channel whose ``@4:Image Data`` names the deflection, chosen by name."""
    names = ", ".join(repr(c.name) for c in channels)
    for wanted in _DEFLECTION_NAMES:
        found = [c for c in channels if c.name.strip().lower() == wanted]
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise FormatError(
                f"{len(found)} force image lists have '\\@4:Image Data' "
                f"{found[0].name!r}: which one is the deflection is ambiguous",
                path,
            )
    loose = [c for c in channels if "deflection" in (c.name + " " + c.tag).lower()]
    if len(loose) == 1:
        return loose[0]
    raise FormatError(
        f"no unambiguous deflection channel among the force image lists ({names}); "
        f"'\\@4:Image Data' must name one of {', '.join(map(repr, _DEFLECTION_NAMES))}",
        path,
    )


def _lsb_values(raw: np.ndarray, bpp: int) -> tuple[np.ndarray, str]:
    """Samples in LSB of the ``Z scale`` hard scale, and how they were stored.

    See the module docstring: 4-byte samples whose low byte is always
    0x00 or 0xFF (and that use more than 12 bits) carry 8 fractional bits.
    """
    if bpp == 4 and raw.size:
        low = raw & 0xFF
        big = int(np.max(np.abs(raw.astype(np.int64)))) >= 1 << 12
        if big and bool(np.all((low == 0) | (low == 0xFF))):
            return raw.astype(np.float64) / 256.0, (
                "32-bit words with 8 fractional bits "
                "(every low byte 0x00 or 0xFF): LSB = word / 256"
            )
        return raw.astype(np.float64), "32-bit integers in LSB"
    return raw.astype(np.float64), f"{8 * bpp}-bit integers in LSB"


#: Header fields that would change the numbers and that this loader has only seen at
#: their neutral values: another value is refused rather than guessed at.
_NEUTRAL = (
    ("@Z magnify", 1.0),
    ("Z magnew force", 1.0),
    ("@4:Z offset", 0.0),
    ("@4:Z input offset", 0.0),
    ("@4:Volume offset", 0.0),
    ("Force offset", 0.0),
)


def _refuse_unverified(header: NanoscopeHeader, d: dict, path) -> None:
    for key, neutral in _NEUTRAL:
        raw = _get(d, key) if not key.startswith("@4:") else _get_group(d, key[3:])
        if raw is None:
            continue
        try:
            value = parse_ciao(raw).value if key.startswith("@") else _number(raw, key, path)
        except ValueError:
            value = None
        if value is None or value != neutral:
            raise FormatError(
                f"'\\{key}: {raw}' of the '\\*Ciao force image list' is not "
                f"{neutral:g}; this loader applies no such scale or offset (only "
                "files with the neutral value are verified): convert the file "
                "with that field at its neutral value or report it",
                path,
            )
    inv = _get(d, "Invert")
    if inv is not None and inv.strip().lower() not in ("normal", "no", "off"):
        raise FormatError(
            f"'\\Invert: {inv}' of the '\\*Ciao force image list': inverted "
            "deflection data are not verified; expected 'Normal'",
            path,
        )


def _trigger(fl: dict, sens: float, k: float, path):
    """``(setpoint [N], description)`` from the trigger threshold, or None without one."""
    mode = (_get(fl, "Trigger mode") or "").strip()
    raw = _get_group(fl, "Trig Threshold Deflection")
    if raw is None or mode.lower() not in ("relative", "absolute"):
        return None
    try:
        cv = parse_ciao(raw)
    except ValueError as exc:
        raise FormatError(f"'\\@4:Trig Threshold Deflection' is malformed: {exc}", path) from None
    if cv.value is None or not cv.value > 0 or (cv.unit or "V").strip() != "V":
        return None
    return cv.value * sens * k, (
        f"{mode} trigger at {cv.value:g} V of deflection ('\\@4:Trig Threshold Deflection')"
    )


def _offset(text: str | None, field: str, path) -> float:
    """``\\X Offset: 0 nm`` -> metres (0 when absent)."""
    if text is None:
        return 0.0
    parts = text.split()
    unit = _LENGTH.get(parts[-1]) if len(parts) == 2 else None
    if unit is None:
        raise FormatError(
            f"'\\{field}: {text}' of the '\\*Ciao scan list' is not '<number> <length unit>'", path
        )
    return _number(parts[0], field, path) * unit


def _grid(header: NanoscopeHeader, path) -> tuple[int, int] | None:
    img = header.section("Ciao image list")
    if img is None:
        return None
    nx = _number(
        _get(img, "Samps/line"),
        "Samps/line' of '\\*Ciao image list",
        path,
        positive=True,
        integer=True,
    )
    ny = _number(
        _get(img, "Number of lines"),
        "Number of lines' of '\\*Ciao image list",
        path,
        positive=True,
        integer=True,
    )
    return nx, ny


def _scan_size(text: str | None) -> tuple[float, float] | None:
    """``2000 nm`` or ``5 5 um`` -> (width, height) [m]; None if unreadable."""
    if not text:
        return None
    parts = text.split()
    try:
        numbers = [float(p) for p in parts[:-1]]
    except ValueError:
        return None
    unit = _LENGTH.get(parts[-1])
    if unit is None or not 1 <= len(numbers) <= 2:
        return None
    w = numbers[0] * unit
    return w, (numbers[1] * unit if len(numbers) == 2 else w)


def _parse_date(text: str | None) -> tuple[str | None, str | None]:
    """``10:05:18 AM Fri Sep 04 2020`` -> (``2020-09-04``, ``10:05:18``)."""
    import datetime as _dt

    if not text:
        return None, None
    for fmt in ("%I:%M:%S %p %a %b %d %Y", "%H:%M:%S %a %b %d %Y"):
        try:
            d = _dt.datetime.strptime(text.strip(), fmt)
            return d.strftime("%Y-%m-%d"), d.strftime("%H:%M:%S")
        except ValueError:
            continue
    return None, None


def _software(version: str | None) -> str | None:
    if not version:
        return None
    m = re.match(r"0x([0-9A-Fa-f]{2})([0-9A-Fa-f]{2})", version.strip())
    if m:
        # 0x0920B046 is version 9.20: the digits are read as decimal
        return f"NanoScope {int(m.group(1))}.{m.group(2)} ({version.strip()})"
    return f"NanoScope {version.strip()}"


def load_bruker(path, **overrides) -> list[ForceCurve]:
    """Load every force curve of a Nanoscope force file or force volume.

    The list of :func:`iter_bruker`'s curves (see there for the parameters).
    """
    return list(iter_bruker(path, **overrides))


def iter_bruker(path, **overrides):
    """The force curves of a Nanoscope force file or force volume, one at a time.

    The header is checked and the integer words are read (2 or 4 bytes per
    point) before the first curve; each curve's float columns are built when
    it is yielded, so a force volume is not held as floats at once.

    Parameters
    ----------
    path : str or Path
        A ``.spm`` (or ``.000``, ``.001``, ...) force file.
    **overrides
        Metadata in SI units replacing the file's values, e.g.
        ``spring_constant`` [N/m] or ``sensitivity`` [m/V] (the latter is
        then used to convert volts to deflection).

    Yields
    ------
    ForceCurve
        One per curve (grid points of a force volume in row-major order),
        points in time order: approach (segment 0) then retract (segment 1).

    Raises
    ------
    FormatError
        Malformed header, offsets or lengths outside the file, a data block
        that does not match the declared points.
    MissingMetadataError
        The file has no (positive) spring constant or deflection
        sensitivity and none was supplied.
    """
    path = Path(path)
    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown metadata override(s) {unknown}; known keys: {list(METADATA)}", path
        )
    size = path.stat().st_size
    header = read_header(path)
    channels = _channels(header, path)
    ch = _deflection_channel(channels, path)
    d = ch.section
    where = "Ciao force image list"
    n_pc = ch.n_ext + ch.n_ret
    grid = _grid(header, path)
    n_curves = 1 if grid is None else grid[0] * grid[1]
    if ch.offset < header.length:
        raise FormatError(
            f"'\\Data offset: {ch.offset}' of the '\\*{where}' points into the "
            f"header (which ends at byte {header.length})",
            path,
        )
    if ch.offset + ch.length > size:
        raise FormatError(
            f"'\\Data offset: {ch.offset}' + '\\Data length: {ch.length}' of the '\\*{where}' "
            f"exceed the file size ({size} bytes): the file is truncated",
            path,
        )
    bpp, rem = divmod(ch.length, n_curves * n_pc)
    if rem or bpp not in (2, 4):
        raise FormatError(
            f"'\\Data length: {ch.length}' of the '\\*{where}' does not hold {n_curves} curve(s) "
            f"of {ch.n_ext} + {ch.n_ret} points ('\\Samps/line') at 2 or 4 bytes per point",
            path,
        )
    raw = np.fromfile(path, dtype=f"<i{bpp}", count=n_curves * n_pc, offset=ch.offset)
    if raw.size != n_curves * n_pc:
        raise FormatError(f"'\\Data length' of the '\\*{where}': the file ends early", path)
    raw, encoding = _lsb_values(raw, bpp)
    raw = raw.reshape(n_curves, n_pc)
    _refuse_unverified(header, d, path)

    # deflection scale: LSB -> V -> m
    zscale = _ciao(d, "Z scale", path, where)
    if zscale.hard_scale is None or not math.isfinite(zscale.hard_scale) or zscale.hard_scale == 0:
        raise FormatError(f"'\\@4:Z scale' of the '\\*{where}' has no hard scale (V/LSB)", path)
    if zscale.hard_scale_unit and not zscale.hard_scale_unit.replace(" ", "").startswith("V/"):
        raise FormatError(
            f"'\\@4:Z scale' hard scale is in {zscale.hard_scale_unit!r}, expected V/LSB", path
        )
    missing = []
    if "sensitivity" in overrides:
        sens = float(overrides["sensitivity"])
    elif zscale.soft_scale:
        sens, _ = _sensitivity(header, zscale.soft_scale, path)
        sens = _calibration.check_calibration(
            "sensitivity", sens, path=path, field=f"\\@{zscale.soft_scale}"
        )
    else:
        sens = None
        missing.append("sensitivity")
    k = overrides.get("spring_constant")
    if k is None:
        k_raw = _get(d, "Spring Constant")
        if k_raw is not None:
            k = _number(k_raw, "Spring Constant", path)
            if k == 0:  # Nanoscope writes 0 for "not calibrated"
                k = None
            else:
                k = _calibration.check_calibration(
                    "spring_constant", k, path=path, field="\\@Spring Constant"
                )
        if k is None:
            missing.append("spring_constant")
    if missing:
        raise MissingMetadataError(missing, path)

    # ramp: V (of Sens. Zsens) -> m
    ramp_cv = None
    for sec, name in (
        (d, "Ramp Size"),
        (header.section("Ciao force list") or {}, "Ramp Size Zsweep"),
        (header.section("Ciao force list") or {}, "Ramp Size"),
    ):
        if _get_group(sec, name) is not None:
            ramp_cv = _ciao(sec, name, path, where)
            break
    if ramp_cv is None or ramp_cv.value is None or ramp_cv.value <= 0:
        raise FormatError(f"the '\\*{where}' lacks a positive '\\@4:Ramp Size'", path)
    zsens, _ = _sensitivity(header, ramp_cv.soft_scale or "Sens. Zsens", path)
    ramp_m = ramp_cv.value * zsens

    # timing
    fl = header.section("Ciao force list") or {}
    fwd, rev = _get(fl, "Forward vel."), _get(fl, "Reverse vel.")
    if fwd is not None and rev is not None:
        v_f = _number(fwd, "Forward vel.", path, positive=True)
        v_r = _number(rev, "Reverse vel.", path, positive=True)
        t_app, t_ret = ramp_cv.value / v_f, ramp_cv.value / v_r
    else:
        rate = _number(_get(fl, "Scan rate"), "Scan rate", path, positive=True)
        t_app = t_ret = 0.5 / rate
    hold_raw = _get(fl, "Hold Time")
    hold = _number(hold_raw, "Hold Time", path) if hold_raw is not None else 0.0
    hold = max(hold, 0.0)
    dt_a, dt_r = t_app / ch.n_ext, t_ret / ch.n_ret
    time = np.concatenate([np.arange(ch.n_ext) * dt_a, t_app + hold + np.arange(ch.n_ret) * dt_r])
    # stored from the turnaround outwards: z = 0 (full extension) ... ramp
    z_ext = np.linspace(0.0, ramp_m, ch.n_ext)
    z_ret = np.linspace(0.0, ramp_m, ch.n_ret)
    height = np.concatenate([z_ext[::-1], z_ret])
    segment = np.concatenate([np.zeros(ch.n_ext, np.int8), np.ones(ch.n_ret, np.int8)])

    date, tod = _parse_date(header.find("Date"))
    eq = header.section("Equipment list") or {}
    extra = {
        "Version": header.find("Version") or "",
        "Bytes/pixel (declared)": ch.declared_bpp,
        "bytes per point (from Data length)": bpp,
        "channel": ch.name,
        "channels": ", ".join(c.name for c in channels),
        "Z scale": _get_group(d, "Z scale"),
        "Ramp Size": _get_group(d, "Ramp Size"),
        "sample encoding": encoding,
        "Deflection Sensitivity Correction": _get(fl, "Deflection Sensitivity Correction"),
        "Deflection Sensitivity Correction (use)": (
            "not applied: the thermal-tune factor, already in the recorded spring constant"
        ),
        "Trigger mode": _get(fl, "Trigger mode"),
        "Z direction": _get(d, "Z direction"),
        "Operating mode": header.find("Operating mode"),
    }
    extra = {k2: v for k2, v in extra.items() if v is not None}
    meta = {
        "spring_constant": k,
        "sensitivity": sens,
        "speed_approach": ramp_m / t_app,
        "speed_retract": ramp_m / t_ret,
        "rate": 1.0 / dt_a,
        "ramp_size": ramp_m,
        "instrument": _get(eq, "Description") or _get(eq, "Microscope"),
        "software": _software(header.find("Version")),
        "format": "bruker-nanoscope",
        "date": date,
        "time_of_day": tod,
        "path": str(path),
        "sha256": file_sha256(path),
        "extra": extra,
    }
    k_final = float(overrides.get("spring_constant") or k)
    trigger = _trigger(fl, sens, k_final, path)
    if trigger is not None:
        meta["setpoint"], extra["trigger"] = trigger
    origin = (0.0, 0.0)
    pitch = None
    if grid is not None:
        meta["grid_shape_x"], meta["grid_shape_y"] = grid
        img = header.section("Ciao image list") or {}
        scan = _get(img, "Scan Size") or header.find("Scan Size")
        size_xy = _scan_size(scan)
        if size_xy is None:
            raise FormatError(
                f"'\\Scan Size: {scan}' of the '\\*Ciao image list' is not "
                "'<x> [<y>] <unit>' with a length unit (nm, ~m, um)",
                path,
            )
        meta["grid_size_x"], meta["grid_size_y"] = size_xy
        pitch = (size_xy[0] / grid[0], size_xy[1] / grid[1])
        scan_list = header.section("Ciao scan list") or {}
        origin = tuple(_offset(_get(scan_list, f"{a} Offset"), f"{a} Offset", path) for a in "XY")
    for i in range(n_curves):
        v = raw[i] * zscale.hard_scale  # volts
        stored = np.concatenate([v[: ch.n_ext][::-1], v[ch.n_ext :]])
        m = dict(meta)
        m["index"] = i
        if grid is not None:
            ix, iy = i % grid[0], i // grid[0]
            m["grid_index_x"], m["grid_index_y"] = ix, iy
            m["position_x"] = origin[0] + (ix + 0.5 - grid[0] / 2) * pitch[0]
            m["position_y"] = origin[1] + (iy + 0.5 - grid[1] / 2) * pitch[1]
        m.update({kk: vv for kk, vv in overrides.items() if vv is not None})
        m["sensitivity"] = sens
        cols = {
            "time": time,
            "height_piezo": height,
            "deflection": stored * sens,
            "segment": segment,
        }
        m["extra"] = dict(extra)
        for finding in check_curve(cols, m):
            flag(m["extra"], finding)
        yield ForceCurve(cols, m)


def detect_bruker(path) -> bool:
    """True for a Nanoscope force file (by its first bytes; never raises)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEADER_SCAN)
    except OSError:
        return False
    if head.startswith(_MAGICS[0]):
        return True
    return head.startswith(_MAGICS[1]) and b"\\*Ciao force image list" in head


FORMAT = FormatDescription(
    name="bruker-nanoscope",
    label="Bruker Nanoscope force curve / force volume",
    suffixes=(".spm",),
    detect=detect_bruker,
    loader=load_bruker,
    kind="afm",
    iterate=iter_bruker,
)
