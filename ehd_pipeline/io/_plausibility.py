"""Load-time plausibility checks of force curves (private; used by every AFM loader).

A number read from a file can be wrong without being impossible: a
deflection scaled by 256, a sensitivity typed in the wrong unit. Where the
file itself records what the data must look like (a trigger set-point, a
sampling rate next to a time column, a scan size next to positions), or
where physics bounds the data (a cantilever pressed against a hard wall
cannot deflect by more than the base moves), the loaders compare, and a
curve that disagrees carries a warning. Nothing is silently corrected,
except the sampling rate, which is re-derived from the file's own time
column (and says so).

Where the warnings go
---------------------
* ``metadata["extra"]["plausibility_warnings"]``: a list of one-line texts
  ``"<check>: <what was found, what was expected, the likely cause>"``,
  kept with the curve, written with its metadata to the HDF5 results
  (``extra`` is stored as JSON) and shown by ``ehd info``; the implausible
  calibration values (:mod:`ehd_pipeline._calibration`) join the same list as
  ``"calibration: ..."`` texts;
* :func:`ehd_pipeline.io.load` raises one :class:`PlausibilityWarning`
  (of :mod:`ehd_pipeline.errors`) per file and check, counting the curves
  concerned (``warnings.simplefilter("error", PlausibilityWarning)`` turns
  them into errors).

The checks (the factors are stated here and nowhere else)
---------------------------------------------------------
``setpoint``
    The file records a trigger set-point [N] (``metadata["setpoint"]``;
    JPK, Asylum, afmformats exports; Bruker's relative trigger threshold
    [V] x deflection sensitivity x spring constant). The force reached on
    the approach (its maximum, or its rise above the far baseline: the
    one nearer the set-point, since triggers are absolute or relative) must
    lie within a factor :data:`SETPOINT_FACTOR` of it. Far above: the force
    (deflection) data are scaled wrong. Far below: the approach never
    reached the trigger (no contact, a bad recording).
``compliance``
    In contact the deflection changes by at most as much as the base
    height (``|d deflection / d height| <= 1`` against a hard wall, less on
    a soft sample). The slope over the upper half of the approach's
    deflection rise must not exceed :data:`MAX_COMPLIANCE` (1 plus room for
    a 2x calibration error). Far above 1: deflection or sensitivity scaled
    wrong (e.g. a sensitivity in nm/V read as um/V). Skipped when the rise
    is not clearly above the baseline noise or the spring constant is
    unknown for a force-only file.
``ramp``
    Where the loader has the ramp size from the header *and* reads the
    height from the data (``ramp_from_header=True``), the height range may
    not exceed the ramp by more than :data:`RAMP_FACTOR` (an approach
    stopped early by the trigger covers less, which is normal).
``rate``
    A file with a time column *and* a recorded sampling rate: the rate
    must match 1 / (mean time step of the approach) within
    :data:`RATE_TOLERANCE`. Otherwise the rate is re-derived from the time
    column and the warning says so (JPK approaches stopped by the trigger
    record points / programmed duration, e.g. 1301.7 Hz for 1500 Hz steps).
``positions``
    Maps with positions and a grid size: the spread of the positions may
    not exceed the grid size by more than one grid pitch plus
    :data:`RATE_TOLERANCE` (the positions or the scan size are misread).

API for other loaders and checks (e.g. implausible calibration values)
----------------------------------------------------------------------
* :func:`check_curve` ``(columns, metadata, *, ramp_from_header=False)``
  -> list of :class:`Finding`; ``columns`` and ``metadata`` are the plain
  dicts a loader is about to hand to :class:`~ehd_pipeline.data.ForceCurve`
  (``metadata["rate"]`` may be replaced, see ``rate``).
* :func:`check_positions` ``(metadatas)`` -> ``{curve index: [Finding]}``
  for the curves of one map.
* :func:`flag` ``(extra, finding)`` appends a finding to an ``extra`` dict
  (use it for any new check: build ``Finding(check="...", message="...")``).
* :func:`warn_file` ``(path, curves)`` issues the Python warnings for a
  loaded file (called by :func:`ehd_pipeline.io.load`; loaders don't).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import PlausibilityWarning

__all__ = [
    "EXTRA_KEY",
    "MAX_COMPLIANCE",
    "RAMP_FACTOR",
    "RATE_TOLERANCE",
    "SETPOINT_FACTOR",
    "Finding",
    "check_curve",
    "check_positions",
    "findings_of",
    "flag",
    "warn_file",
]

#: Key of ``metadata["extra"]`` holding the warning texts of a curve.
EXTRA_KEY = "plausibility_warnings"
#: Force reached vs recorded set-point: flagged outside [1/f, f].
SETPOINT_FACTOR = 3.0
#: Largest accepted |d deflection / d height| in contact.
MAX_COMPLIANCE = 2.0
#: Largest accepted height range / recorded ramp size.
RAMP_FACTOR = 1.5
#: Relative mismatch accepted between the recorded rate and the time column.
RATE_TOLERANCE = 0.005
#: The deflection rise must exceed this many baseline-noise standard deviations for a slope.
_MIN_RISE_SNR = 10.0


@dataclass(frozen=True)
class Finding:
    """One failed plausibility check.

    Attributes
    ----------
    check : str
        Short name (``"setpoint"``, ``"compliance"``, ``"ramp"``, ``"rate"``,
        ``"positions"``, or a new one).
    message : str
        What was found against what was expected, with the likely cause.
    """

    check: str
    message: str

    @property
    def text(self) -> str:
        return f"{self.check}: {self.message}"


def flag(extra: dict, finding: Finding) -> None:
    """Append ``finding`` to ``extra[EXTRA_KEY]`` (a list of texts), once."""
    texts = list(extra.get(EXTRA_KEY, ()))
    if finding.text not in texts:
        texts.append(finding.text)
    extra[EXTRA_KEY] = texts


#: Check name of the implausible-calibration findings (:mod:`ehd_pipeline._calibration`,
#: applied by :func:`ehd_pipeline.io.load`), kept in the same list as the others.
CALIBRATION_CHECK = "calibration"
#: Key under which results written before the lists were merged kept those findings.
_LEGACY_CALIBRATION_KEY = "warnings"


def findings_of(metadata: Mapping, *, calibration: bool = True) -> list[str]:
    """The warning texts a curve carries (empty when it passed every check).

    With ``calibration`` (default) the implausible-calibration findings
    (``"calibration: ..."``) are included; without, only the data checks.
    """
    extra = metadata.get("extra") or {}
    texts = list(extra.get(EXTRA_KEY, ()))
    legacy = extra.get(_LEGACY_CALIBRATION_KEY) or ()
    texts += [
        f"{CALIBRATION_CHECK}: {t}" for t in legacy if f"{CALIBRATION_CHECK}: {t}" not in texts
    ]
    if not calibration:
        texts = [t for t in texts if not t.startswith(f"{CALIBRATION_CHECK}:")]
    return texts


def _num(value) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _approach(columns: Mapping[str, Any]) -> np.ndarray | None:
    seg = np.asarray(columns["segment"])
    sel = seg == 0
    return sel if np.count_nonzero(sel) >= 10 else None


def _baseline(y: np.ndarray) -> tuple[float, float]:
    """Mean and noise (rms of point-to-point differences / sqrt 2) of the first 20 %."""
    head = y[: max(len(y) // 5, 5)]
    if head.size < 3:
        return float(head.mean()), 0.0
    d = head[1:] - head[:-1]
    noise = math.sqrt(max(float(np.dot(d, d)) / d.size - (float(d.sum()) / d.size) ** 2, 0.0) / 2.0)
    return float(head.sum()) / head.size, noise


def _fmt(x: float, unit: str) -> str:
    return f"{x:.3g} {unit}"


def _check_setpoint(force: np.ndarray, setpoint: float) -> Finding | None:
    base, _ = _baseline(force)
    peak = float(np.max(force))
    rise = peak - base
    candidates = [v for v in (peak, rise) if v > 0]
    if not candidates:
        return Finding(
            "setpoint",
            f"the approach force never rises (maximum {_fmt(peak, 'N')}); "
            f"the file's set-point is {_fmt(setpoint, 'N')}",
        )
    best = min(candidates, key=lambda v: abs(math.log(v / setpoint)))
    ratio = best / setpoint
    if ratio > SETPOINT_FACTOR:
        return Finding(
            "setpoint",
            f"the approach force reaches {_fmt(best, 'N')}, {ratio:.3g} x the "
            f"file's trigger set-point {_fmt(setpoint, 'N')}: the force or "
            "deflection data are scaled wrong (check the deflection scale, "
            "sensitivity and spring constant)",
        )
    if ratio < 1.0 / SETPOINT_FACTOR:
        return Finding(
            "setpoint",
            f"the approach force reaches only {_fmt(best, 'N')}, "
            f"{ratio:.3g} x the file's trigger set-point "
            f"{_fmt(setpoint, 'N')}: the approach never reached the "
            "trigger (no contact, or a bad recording)",
        )
    return None


def _check_compliance(defl: np.ndarray, height: np.ndarray) -> Finding | None:
    base, noise = _baseline(defl)
    rise = float(np.max(defl)) - base
    if not rise > _MIN_RISE_SNR * max(noise, 1e-300):
        return None
    sel = defl > base + 0.5 * rise
    if np.count_nonzero(sel) < 10:
        return None
    h = height[sel]
    if np.ptp(h) <= 0:
        return None
    dh = h - h.mean()
    d = defl[sel]
    slope = abs(float(np.dot(dh, d - d.mean()) / np.dot(dh, dh)))  # least-squares slope
    if slope > MAX_COMPLIANCE:
        return Finding(
            "compliance",
            f"in contact the deflection changes {slope:.3g} x as fast as "
            f"the height (at most 1 against a hard wall, accepted up to "
            f"{MAX_COMPLIANCE:g}): deflection or sensitivity scaled wrong",
        )
    return None


def _check_rate(
    time: np.ndarray, sel: np.ndarray, rate: float
) -> tuple[float | None, Finding | None]:
    t = time[sel]
    if t.size < 3 or not t[-1] > t[0]:
        return None, None
    rate_t = (t.size - 1) / float(t[-1] - t[0])  # mean step over the approach (evenly sampled)
    if abs(rate / rate_t - 1.0) <= RATE_TOLERANCE:
        return None, None
    return rate_t, Finding(
        "rate",
        f"the recorded sampling rate {rate:.6g} Hz does not match the "
        f"time column's steps ({rate_t:.6g} Hz); the rate is taken from "
        "the time column (an approach stopped early by the trigger "
        "records points / programmed duration)",
    )


def check_curve(
    columns: Mapping[str, Any], metadata: dict, *, ramp_from_header: bool = False
) -> list[Finding]:
    """Every plausibility check that the curve's recorded quantities allow.

    Parameters
    ----------
    columns : mapping
        The columns (SI units) about to become a ForceCurve: ``segment``,
        ``height_piezo`` (or ``height_measured``) and ``deflection`` [m] or
        ``force`` [N];
        optionally ``time`` [s].
    metadata : dict
        Its metadata (SI units). ``metadata["rate"]`` is replaced by the
        time column's rate when the two disagree (see the ``rate`` check).
    ramp_from_header : bool
        ``metadata["ramp_size"]`` comes from the header while the heights
        are data (enables the ``ramp`` check).

    Returns
    -------
    list of Finding
        Empty when every applicable check passed.
    """
    out: list[Finding] = []
    sel = _approach(columns)
    if sel is None:
        return out
    k = _num(metadata.get("spring_constant"))
    defl = columns.get("deflection")
    force = columns.get("force")
    if force is None and defl is not None and k is not None:
        force = np.asarray(defl) * k
    if defl is None and force is not None and k is not None:
        defl = np.asarray(force) / k
    setpoint = _num(metadata.get("setpoint"))
    if setpoint is not None and setpoint > 0 and force is not None:
        f = _check_setpoint(np.asarray(force, dtype=float)[sel], setpoint)
        if f:
            out.append(f)
    base = columns.get("height_piezo")
    height = np.asarray(base if base is not None else columns["height_measured"], dtype=float)
    if defl is not None:
        f = _check_compliance(np.asarray(defl, dtype=float)[sel], height[sel])
        if f:
            out.append(f)
    ramp = _num(metadata.get("ramp_size"))
    if ramp_from_header and ramp is not None and ramp > 0:
        span = float(np.ptp(height))
        if span > RAMP_FACTOR * ramp:
            out.append(
                Finding(
                    "ramp",
                    f"the height spans {_fmt(span, 'm')}, {span / ramp:.3g} x the "
                    f"file's ramp size {_fmt(ramp, 'm')}: the height scale "
                    "(piezo sensitivity) is read wrong",
                )
            )
    rate = _num(metadata.get("rate"))
    if rate is not None and rate > 0 and columns.get("time") is not None:
        new_rate, f = _check_rate(np.asarray(columns["time"], dtype=float), sel, rate)
        if f:
            metadata["rate"] = new_rate
            out.append(f)
    return out


def check_positions(metadatas: Iterable[Mapping]) -> dict[int, list[Finding]]:
    """Positions of a map against its grid size: ``{index in the list: [Finding]}``."""
    metas = list(metadatas)
    out: dict[int, list[Finding]] = {}
    for axis in ("x", "y"):
        pos = [(_num(m.get(f"position_{axis}")), m) for m in metas]
        pos = [(p, m) for p, m in pos if p is not None]
        if len(pos) < 2:
            continue
        size = _num(pos[0][1].get(f"grid_size_{axis}"))
        shape = _num(pos[0][1].get(f"grid_shape_{axis}"))
        if size is None or size <= 0:
            continue
        pitch = size / shape if shape and shape > 0 else 0.0
        values = np.array([p for p, _ in pos])
        spread = float(np.ptp(values))
        if spread > (size + pitch) * (1 + RATE_TOLERANCE):
            f = Finding(
                "positions",
                f"the {axis} positions spread over {_fmt(spread, 'm')}, more "
                f"than the grid size {_fmt(size, 'm')} plus one pitch: "
                "positions or scan size are read wrong",
            )
            for i in range(len(metas)):
                out.setdefault(i, []).append(f)
    return out


def warn_file(path, curves: Iterable) -> None:
    """One :class:`PlausibilityWarning` per check for the curves of one file."""
    counts: dict[str, list] = {}
    n = 0
    for c in curves:
        n += 1
        meta = getattr(c, "metadata", None)
        if meta is None:
            continue
        for text in findings_of(meta, calibration=False):  # those warn by themselves
            check = text.split(":", 1)[0]
            counts.setdefault(check, [0, text])[0] += 1
    for check, (count, example) in counts.items():
        which = "its curve" if n == 1 else f"{count} of its {n} curves"
        warnings.warn(f"{path}: {which}: {example}", PlausibilityWarning, stacklevel=3)
