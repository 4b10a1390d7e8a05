"""JPK archives read directly, for files afmformats refuses (private).

afmformats 0.18 reads JPK files of 2 (force-distance), 3 (creep-compliance)
or 4 (stress-relaxation) segments per curve and refuses any other protocol
("Unexpected number of segments: 9!"), although the archive layout is the
same. This module reads that layout itself (written from the files; no code
of other projects) and labels each segment by the style its header states.
It is checked against afmformats, to 1e-12, on every JPK file afmformats
reads (``tests/io/test_jpk_direct.py``), then used only where afmformats
refuses.

Archive layout
--------------
A zip of Java property files and big-endian binary channels:

* ``header.properties``: the file (``force-scan-map.*`` /
  ``force-scan-series.*`` / ``quantitative-imaging-map.*``): instrument,
  grid (``position-pattern.grid.ilength/jlength`` points,
  ``ulength/vlength`` [m], ``xcenter/ycenter`` [m]);
* ``shared-data/header.properties`` (maps): numbered blocks
  ``lcd-info.N.*`` (a channel's encoding and conversions) and
  ``force-segment-header-info.N.*`` (a segment's settings), referenced from
  the segment headers by ``<prefix>.lcd-info.*=N`` and
  ``force-segment-header.force-segment-header-info.*=N``: the block's keys
  then apply under ``<prefix>.``;
* ``index/<i>/header.properties`` (maps: the curve's position
  ``...header.position.x/y`` [m]) and
  ``[index/<i>/]segments/<s>/segment-header.properties``: the segment's
  ``num-points``, ``duration`` [s], ``settings.style`` (``extend``,
  ``retract``, ``pause``, ``modulation``) and its channels
  ``channel.<name>.*`` with ``data.file.name``;
* a channel's raw values (``type`` ``integer-data`` = int32, ``short-data``
  = int16, ``float-data`` = float32, ``double-data`` = float64; encoder
  ``signed...`` / ``unsigned...``) give volts = raw x
  ``encoder.scaling.multiplier`` + ``offset``; each conversion slot
  (``conversion-set.conversion.<slot>``) is ``value(base slot) x
  multiplier + offset``.

What the curves hold (the same as the afmformats path)
------------------------------------------------------
``deflection`` [m] = ``vDeflection`` in its ``distance`` slot (volts x
sensitivity); ``spring_constant`` = the ``force`` slot's multiplier,
``sensitivity`` = the ``distance`` slot's; ``height_piezo`` = ``height``
(or ``head-height``) in its ``calibrated`` slot; ``height_measured`` =
``strainGaugeHeight`` / ``capacitiveSensorHeight`` / ``measuredHeight`` in
its ``nominal`` slot; ``time`` from each segment's duration and points
(segments back to back, from 0); ``segment`` 0 extend, 1 retract, 2 pause,
3 modulation (:data:`STYLE_CODES`). Overrides of ``spring_constant`` and
``sensitivity`` replace those multipliers. The ``setpoint`` [N] is the
first extend segment's ``segment-settings.setpoint`` [V] x sensitivity x
spring constant; ``rate`` is that segment's points / recorded duration.
"""

from __future__ import annotations

import math
import re
import zipfile
from pathlib import Path

import numpy as np

from ..data import METADATA, ForceCurve, file_sha256
from ..errors import FormatError, MissingMetadataError
from ._afmformats import grid_index

__all__ = [
    "STYLE_CODES",
    "iter_direct",
    "load_direct",
    "read_properties",
    "segment_counts",
    "segment_styles",
]

#: JPK segment style -> our segment code (ehd_pipeline.data.SEGMENT_CODES).
STYLE_CODES = {"extend": 0, "retract": 1, "pause": 2, "modulation": 3}

_PREFIXES = (
    "force-scan-map",
    "force-scan-series",
    "quantitative-imaging-map",
    "quantitative-imaging-series",
)
_HEIGHT_PIEZO = ("height", "head-height")
_HEIGHT_MEASURED = ("strainGaugeHeight", "capacitiveSensorHeight", "measuredHeight")
_DTYPES = {
    "integer": ("i4", "u4"),
    "short": ("i2", "u2"),
    "float": ("f4", "f4"),
    "double": ("f8", "f8"),
    "long": ("i8", "u8"),
}
_SEG_RE = re.compile(r"^(?:index/(\d+)/)?segments/(\d+)/segment-header\.properties$")
_ESC = re.compile(r"\\(u[0-9a-fA-F]{4}|.)")


def _unescape(text: str) -> str:
    def rep(m):
        s = m.group(1)
        if s[0] == "u" and len(s) == 5:
            return chr(int(s[1:], 16))
        return {"t": "\t", "n": "\n", "r": "\r", "f": "\f"}.get(s, s)

    return _ESC.sub(rep, text)


def read_properties(text: str) -> dict[str, str]:
    """Parse Java ``.properties`` text (``key=value``, ``#`` comments, backslash escapes)."""
    out: dict[str, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].lstrip()
        i += 1
        if not line or line[0] in "#!":
            continue
        if "\\" not in line:  # the common case: no escapes, split at the first '='
            key, sep, value = line.partition("=")
            if sep and ":" not in key:
                out[key.strip()] = value.strip()
                continue
        while line.endswith("\\") and not line.endswith("\\\\") and i < len(lines):
            line = line[:-1] + lines[i].lstrip()
            i += 1
        m = re.search(r"(?<!\\)[=:]", line)
        if m is None:
            key, value = line, ""
        else:
            key, value = line[: m.start()], line[m.end() :]
        out[_unescape(key.strip())] = _unescape(value.strip())
    return out


class _Archive:
    def __init__(self, path: Path):
        self.path = path
        try:
            self.zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError, NotImplementedError, ValueError) as exc:
            raise FormatError(f"not a readable JPK archive ({exc})", path) from None
        self.names = set(self.zf.namelist())
        self.general = self._props("header.properties", required=True)
        self.shared = self._props("shared-data/header.properties", required=False)
        # shared blocks by "<mediator>.<n>." -> [(key suffix, value)], built once
        self.blocks: dict[str, list[tuple[str, str]]] = {}
        for k2, v2 in self.shared.items():
            parts = k2.split(".", 2)
            if len(parts) == 3:
                self.blocks.setdefault(f"{parts[0]}.{parts[1]}.", []).append((parts[2], v2))
        self._cache: dict[str, dict[str, str]] = {}
        segs: dict[int, list[int]] = {}
        for name in self.names:
            m = _SEG_RE.match(name)
            if m:
                segs.setdefault(int(m.group(1) or 0), []).append(int(m.group(2)))
        if not segs:
            raise FormatError("the archive holds no 'segments/<n>/segment-header.properties'", path)
        self.indexed = any(n.startswith("index/") for n in self.names)
        self.curves = {i: sorted(s) for i, s in sorted(segs.items())}

    def close(self):
        self.zf.close()

    def _props(self, name: str, required: bool) -> dict[str, str]:
        if name not in self.names:
            if required:
                raise FormatError(f"the archive lacks {name!r}", self.path)
            return {}
        cached = getattr(self, "_cache", {}).get(name)
        if cached is None:
            cached = read_properties(self.zf.read(name).decode("latin-1"))
            if hasattr(self, "_cache"):
                self._cache[name] = cached
        return dict(cached)

    def _prefix(self, index: int) -> str:
        return f"index/{index}/" if self.indexed else ""

    def segment_properties(self, index: int, segment: int) -> dict[str, str]:
        """Index, segment and general properties, shared blocks substituted."""
        prop = dict(self._props(f"{self._prefix(index)}header.properties", required=False))
        prop.update(
            self._props(
                f"{self._prefix(index)}segments/{segment}/segment-header.properties", required=True
            )
        )
        for key in [k for k in prop if k.endswith(".*")]:
            head, mediator = key[:-2].rsplit(".", 1)
            for suffix, v2 in self.blocks.get(f"{mediator}.{prop[key]}.", ()):
                prop.setdefault(f"{head}.{suffix}", v2)
        for k, v in self.general.items():
            prop.setdefault(k, v)
        return prop


def _get(prop: dict, key: str, path, where: str, *, number=True):
    if key not in prop:
        raise FormatError(f"{where} lacks '{key}'", path)
    value = prop[key]
    if not number:
        return value
    try:
        x = float(value)
    except ValueError:
        raise FormatError(f"{where}: '{key}' = {value!r} is not a number", path) from None
    if not math.isfinite(x):
        raise FormatError(f"{where}: '{key}' = {value!r} is not finite", path)
    return x


def _channel_key(prop: dict, base: str, name: str) -> str | None:
    for k in (f"{base}.data.{name}", f"{base}.{name}"):
        if k in prop:
            return k
    return None


def _raw(arc: _Archive, prop: dict, channel: str, n: int, where: str) -> np.ndarray:
    base = f"channel.{channel}"
    fname = prop.get(f"{base}.data.file.name")
    member = where.rsplit("/", 1)[0] + "/" + fname if fname else None
    if member is None or member not in arc.names:
        raise FormatError(
            f"{where}: the data of channel {channel!r} "
            f"('{base}.data.file.name' = {fname!r}) is not in the archive",
            arc.path,
        )
    tkey = _channel_key(prop, base, "type")
    dtype = (prop.get(tkey) or "").lower() if tkey else ""
    enc_key = _channel_key(prop, base, "encoder.type")
    enc = (prop.get(enc_key) or "").lower() if enc_key else ""
    word = next((w for w in _DTYPES if w in dtype), None) or next(
        (w for w in _DTYPES if w in enc), None
    )
    if word is None:
        raise FormatError(
            f"{where}: channel {channel!r} has data type {dtype!r} (encoder "
            f"{enc!r}); expected integer, short, float or double data",
            arc.path,
        )
    code = _DTYPES[word][1 if enc.startswith("unsigned") else 0]
    blob = arc.zf.read(member)
    size = np.dtype(code).itemsize
    if len(blob) != n * size:
        raise FormatError(
            f"{where}: channel {channel!r} holds {len(blob)} bytes, "
            f"'num-points' = {n} needs {n * size}",
            arc.path,
        )
    values = np.frombuffer(blob, dtype=">" + code).astype(np.float64)
    mkey = _channel_key(prop, base, "encoder.scaling.multiplier")
    if mkey is not None:
        okey = _channel_key(prop, base, "encoder.scaling.offset")
        mult = _get(prop, mkey, arc.path, where)
        off = _get(prop, okey, arc.path, where) if okey else 0.0
        values = values * mult + off
    return values


def _slot_factors(
    prop: dict, channel: str, slot: str, path, where: str
) -> list[tuple[float, float]]:
    """The chain of (multiplier, offset) from the base slot (volts) to ``slot``."""
    base = f"channel.{channel}.conversion-set"
    root = prop.get(f"{base}.conversions.base", "volts")
    chain = []
    current = slot
    for _ in range(16):
        if current == root:
            return chain[::-1]
        c = f"{base}.conversion.{current}"
        mult = _get(prop, f"{c}.scaling.multiplier", path, where)
        off = float(prop.get(f"{c}.scaling.offset", "0") or 0.0)
        chain.append((mult, off))
        current = _get(prop, f"{c}.base-calibration-slot", path, where, number=False)
    raise FormatError(f"{where}: the conversion slots of channel {channel!r} form a loop", path)


def _convert(volts: np.ndarray, chain) -> np.ndarray:
    out = volts
    for mult, off in chain:
        out = out * mult + off
    return out


def _open(path) -> _Archive:
    return _Archive(Path(path))


def segment_styles(path, index: int = 0) -> tuple[str, ...]:
    """The ``settings.style`` of each segment of curve ``index`` (in segment order)."""
    arc = _open(path)
    try:
        first = next(iter(arc.curves)) if index == 0 else index
        return tuple(
            arc.segment_properties(first, s).get("force-segment-header.settings.style", "")
            for s in arc.curves[first]
        )
    finally:
        arc.close()


def segment_counts(path) -> int:
    """Segments of the first curve (without reading any channel)."""
    arc = _open(path)
    try:
        return len(next(iter(arc.curves.values())))
    finally:
        arc.close()


def _first(prop: dict, suffix: str):
    for p in _PREFIXES:
        if f"{p}.{suffix}" in prop:
            return prop[f"{p}.{suffix}"]
    return None


def load_direct(path, overrides: dict) -> list[ForceCurve]:
    """Every curve of a JPK archive, read directly (see the module docstring).

    Raises
    ------
    MissingMetadataError
        No spring constant / sensitivity in the header and none supplied.
    FormatError
        A malformed archive, naming the member and key.
    """
    return list(iter_direct(path, overrides))


def iter_direct(path, overrides: dict):
    """The curves of :func:`load_direct` one at a time (an iterator).

    One curve's members are read per step and its parsed headers are dropped
    after it, so what is held is one curve plus the archive's directory.
    """
    path = Path(path)
    arc = _open(path)
    try:
        sha = file_sha256(path)
        for n, i in enumerate(arc.curves):
            yield _curve(arc, i, n, overrides, sha)
            if arc.indexed:
                prefix = arc._prefix(i)
                for name in [k for k in arc._cache if k.startswith(prefix)]:
                    del arc._cache[name]
    finally:
        arc.close()


def _curve(arc: _Archive, index: int, number: int, overrides: dict, sha: str) -> ForceCurve:
    path = arc.path
    cols: dict[str, list] = {
        "time": [],
        "height_piezo": [],
        "height_measured": [],
        "deflection": [],
        "segment": [],
    }
    t0 = 0.0
    extra: dict = {"reader": "ehd_pipeline JPK reader (afmformats refuses this protocol)"}
    meta: dict = {}
    styles = []
    approach = None
    k = s = None
    for seg in arc.curves[index]:
        where = f"{arc._prefix(index)}segments/{seg}/segment-header.properties"
        prop = arc.segment_properties(index, seg)
        n = int(_get(prop, "force-segment-header.num-points", path, where))
        duration = _get(prop, "force-segment-header.duration", path, where)
        style = prop.get("force-segment-header.settings.style", "")
        if style not in STYLE_CODES:
            raise FormatError(
                f"{where}: 'force-segment-header.settings.style' = {style!r}; "
                f"expected one of {', '.join(STYLE_CODES)}",
                path,
            )
        styles.append(style)
        channels = prop.get("channels.list", "").split()
        if "vDeflection" not in channels:
            raise FormatError(
                f"{where}: no vDeflection channel ('channels.list' = "
                f"{prop.get('channels.list')!r})",
                path,
            )
        volts = _raw(arc, prop, "vDeflection", n, where)
        s = overrides.get("sensitivity")
        k = overrides.get("spring_constant")
        conv = "channel.vDeflection.conversion-set.conversion"
        if s is None and f"{conv}.distance.scaling.multiplier" in prop:
            chain = _slot_factors(prop, "vDeflection", "distance", path, where)
            if len(chain) != 1 or chain[0][1] != 0.0:
                raise FormatError(
                    f"{where}: the 'distance' slot of vDeflection is not one "
                    "multiplier from volts (not verified)",
                    path,
                )
            s = chain[0][0]
        if k is None and f"{conv}.force.scaling.multiplier" in prop:
            k = _get(prop, f"{conv}.force.scaling.multiplier", path, where)
        if s is None or k is None:
            missing = [n_ for n_, v in (("spring_constant", k), ("sensitivity", s)) if v is None]
            raise MissingMetadataError(missing, path)
        cols["deflection"].append(volts * s)
        hp = next((c for c in _HEIGHT_PIEZO if c in channels), None)
        if hp is None:
            raise FormatError(
                f"{where}: no piezo height channel ({', '.join(_HEIGHT_PIEZO)})", path
            )
        cols["height_piezo"].append(
            _convert(
                _raw(arc, prop, hp, n, where), _slot_factors(prop, hp, "calibrated", path, where)
            )
        )
        hm = next((c for c in _HEIGHT_MEASURED if c in channels), None)
        if hm is not None:
            cols["height_measured"].append(
                _convert(
                    _raw(arc, prop, hm, n, where), _slot_factors(prop, hm, "nominal", path, where)
                )
            )
        cols["time"].append(np.linspace(t0, t0 + duration, n, endpoint=False))
        t0 += duration
        cols["segment"].append(np.full(n, STYLE_CODES[style], np.int8))
        if style == "extend" and approach is None:
            approach = (prop, n, duration)
    if approach is not None:
        prop, n, duration = approach
        sp = prop.get("force-segment-header.settings.segment-settings.setpoint")
        if sp is not None and math.isfinite(float(sp)):
            meta["setpoint"] = float(sp) * s * k
        meta["rate"] = n / duration
        zs = prop.get("force-segment-header.settings.segment-settings.z-start")
        ze = prop.get("force-segment-header.settings.segment-settings.z-end")
        dur = prop.get("force-segment-header.settings.segment-settings.duration")
        if zs is not None and ze is not None and dur:
            meta["speed_approach"] = abs(float(zs) - float(ze)) / float(dur)
        stamp = prop.get("force-segment-header.time-stamp", "").split()
        if len(stamp) >= 2:
            meta["date"], meta["time_of_day"] = stamp[0], stamp[1]
    out = {name: np.concatenate(v) for name, v in cols.items() if v}
    if "height_measured" in out and out["height_measured"].size != out["deflection"].size:
        del out["height_measured"]
        extra["height_measured"] = "not in every segment: not loaded"
    prop0 = arc.segment_properties(index, arc.curves[index][0])
    meta.update(
        {
            "spring_constant": k,
            "sensitivity": s,
            "software": "JPK",
            "instrument": _first(prop0, "description.instrument"),
            "format": "jpk",
            "path": str(path),
            "sha256": sha,
            "index": number,
        }
    )
    for axis, letter, length in (("x", "i", "u"), ("y", "j", "v")):
        pos = _first(prop0, f"header.position.{axis}")
        shape = _first(arc.general, f"position-pattern.grid.{letter}length")
        size = _first(arc.general, f"position-pattern.grid.{length}length")
        center = _first(arc.general, f"position-pattern.grid.{axis}center")
        if pos is not None:
            meta[f"position_{axis}"] = float(pos)
        if shape is not None and size is not None:
            meta[f"grid_shape_{axis}"] = round(float(shape))
            meta[f"grid_size_{axis}"] = float(size)
            if pos is not None and center is not None:
                meta[f"grid_index_{axis}"] = grid_index(
                    float(pos), float(size), float(center), meta[f"grid_shape_{axis}"]
                )
    meta["ramp_size"] = float(np.ptp(out["height_piezo"]))
    extra["segment styles"] = " ".join(styles)
    extra["software version"] = _first(prop0, "description.source-software")
    meta.update({kk: v for kk, v in overrides.items() if v is not None and kk in METADATA})
    meta["extra"] = {kk: v for kk, v in extra.items() if v is not None}
    from ._plausibility import check_curve, flag

    for finding in check_curve(out, meta):
        flag(meta["extra"], finding)
    return ForceCurve(out, meta)
