"""The one place where calibration numbers are judged, whatever their source (private).

Spring constants, deflection sensitivities, sampling rates and speeds come
from instrument files (read by every loader), from keyword overrides of
:func:`ehd_pipeline.load`, from the command line (``--spring-constant``,
``--sensitivity``, ``--meta``) and from ``metadata:`` in ``experiment.yaml``.
All of them pass through :func:`check_calibration` here:

* **impossible** values -- not a number, NaN, +-inf, zero or negative, or a
  magnitude no instrument can have (outside :attr:`Bound.lowest` ..
  :attr:`Bound.highest`, e.g. 1e-300 or 1e300) -- are errors of the
  project's hierarchy (:class:`~ehd_pipeline.errors.FormatError`) naming
  the file, the field and the fix;
* **implausible** values -- possible but outside what AFM hardware gives
  (:attr:`Bound.plausible`), typically a unit slip such as
  ``--sensitivity 40`` meant as 40 nm/V -- are reported by
  :func:`implausibility` (the text of a
  :class:`~ehd_pipeline.errors.PlausibilityWarning`, naming the likely
  slip and the corrected value).

The bounds (SI units):

=================  ==========  =====================  =======================
key                unit        impossible outside     plausible (else a warning)
=================  ==========  =====================  =======================
spring_constant    N/m         1e-7 .. 1e7            1e-3 .. 1e3
sensitivity        m/V         1e-15 .. 1e4           1e-9 .. 1e-6 (1-1000 nm/V)
sensitivity        m/A         1e-12 .. 1e9           1 .. 1000 (NT-MDT, nm/nA)
rate               Hz          1e-3 .. 1e10           10 .. 1e8
speed_*            m/s         1e-15 .. 1e3           --
probe_radius       m           1e-10 .. 1             --
=================  ==========  =====================  =======================

This module depends on nothing but :mod:`ehd_pipeline.errors`, so the data
model, the loaders and the command line can all use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import FormatError

__all__ = [
    "BOUNDS",
    "Bound",
    "calibration_problem",
    "check_calibration",
    "implausibility",
    "override_fix",
]


@dataclass(frozen=True)
class Bound:
    """Limits of one calibration quantity (SI units).

    Parameters
    ----------
    label : str
        Human-readable name ("spring constant").
    unit : str
        SI unit of the numbers below.
    lowest, highest : float
        Values outside ``[lowest, highest]`` (and every value <= 0 or not
        finite) are impossible: an error.
    plausible : tuple of float or None
        Values outside this range are possible but implausible: a warning.
    plausible_text : str
        The plausible range as a reader would write it ("1-1000 nm/V").
    slips : tuple of (lo, hi, factor, text)
        Likely unit slips: a value in ``[lo, hi]`` was probably given in
        ``text``; ``value * factor`` is the value in :attr:`unit`.
    """

    label: str
    unit: str
    lowest: float
    highest: float
    plausible: tuple[float, float] | None = None
    plausible_text: str = ""
    slips: tuple[tuple[float, float, float, str], ...] = ()


#: (key, unit) -> Bound; ``unit`` None is the key's usual SI unit.
BOUNDS = {
    ("spring_constant", None): Bound(
        "spring constant",
        "N/m",
        1e-7,
        1e7,
        (1e-3, 1e3),
        "0.001-1000 N/m",
        ((1e3, 1e6, 1e-3, "mN/m"),),
    ),
    ("sensitivity", None): Bound(
        "deflection sensitivity",
        "m/V",
        1e-15,
        1e4,
        (1e-9, 1e-6),
        "1-1000 nm/V",
        ((1.0, 1e4, 1e-9, "nm/V"), (1e-3, 1.0, 1e-6, "um/V"), (1e-12, 1e-9, 1e3, "m/mV")),
    ),
    ("sensitivity", "m/A"): Bound(
        "deflection sensitivity",
        "m/A",
        1e-12,
        1e9,
        (1.0, 1e3),
        "1-1000 nm/nA (= m/A)",
        ((1e-9, 1e-6, 1e9, "m/nA written as m/V, or nm/V"), (1e3, 1e9, 1e-3, "nm/uA")),
    ),
    ("rate", None): Bound("sampling rate", "Hz", 1e-3, 1e10, (10.0, 1e8), "10 Hz - 100 MHz"),
    ("speed_approach", None): Bound("approach speed", "m/s", 1e-15, 1e3),
    ("speed_retract", None): Bound("retract speed", "m/s", 1e-15, 1e3),
    ("probe_radius", None): Bound("probe radius", "m", 1e-10, 1.0),
}

#: Keys judged here.
KEYS = frozenset(k for k, _ in BOUNDS)

#: How to supply each key instead of the file's value.
_FLAGS = {"spring_constant": "--spring-constant K", "sensitivity": "--sensitivity S"}


def _bound(key: str, unit: str | None) -> Bound | None:
    if unit is not None and (key, unit) in BOUNDS:
        return BOUNDS[key, unit]
    return BOUNDS.get((key, None))


def calibration_problem(key: str, value, unit: str | None = None) -> str | None:
    """Why ``value`` is impossible for ``key`` (text without the file), or None.

    Keys without a bound (see :data:`BOUNDS`) have no problem here.
    """
    b = _bound(key, unit)
    if b is None:
        return None
    if isinstance(value, bool):
        return f"{value!r} is not a number"
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return f"{_show(value)} is not a number"
    if not math.isfinite(x):
        return f"{_show(value)} is not finite"
    if x <= 0:
        return f"{x:g} {b.unit} is not positive"
    if not (b.lowest <= x <= b.highest):
        return (
            f"{x:g} {b.unit} is not a possible {b.label} (possible: "
            f"{b.lowest:g} to {b.highest:g} {b.unit}; plausible: {b.plausible_text or 'n/a'})"
        )
    return None


def _show(value, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def override_fix(key: str, unit: str | None = None) -> str:
    """How a user supplies ``key`` instead of a file's value."""
    b = _bound(key, unit)
    u = b.unit if b else ""
    flag = _FLAGS.get(key, f"--meta {key}=VALUE")
    return (
        f"supply the right value in {u}: ehd_pipeline.load(path, {key}=...), "
        f"`ehd ... {flag}`, or 'metadata: {{{key}: ...}}' in experiment.yaml"
    )


def check_calibration(
    key: str,
    value,
    *,
    path=None,
    field: str | None = None,
    source: str = "file",
    unit: str | None = None,
) -> float:
    """``value`` as a float [SI] if it is a possible ``key``; else raise.

    Parameters
    ----------
    key : str
        Our metadata key (``spring_constant``, ``sensitivity``, ``rate``, ...).
    value : object
        The number as read or given.
    path : path-like or None
        The file it was read from (or is applied to).
    field : str or None
        The file's own name of the field (``"spring constant"``,
        ``"vDeflection...force.scaling.multiplier"``); default ``key``.
    source : {"file", "override"}
        Read from the file, or given by the user.
    unit : str or None
        The unit of ``value`` when it is not the key's usual one
        (NT-MDT sensitivities are in m/A).

    Raises
    ------
    FormatError
        Naming the file, the field, what is wrong and the fix.
    """
    why = calibration_problem(key, value, unit)
    if why is None:
        b = _bound(key, unit)
        return float(value) if b is not None else value
    if source == "file":
        msg = (
            f"the file's {field or key!r} ({key}) is impossible: {why}; the file's "
            f"calibration is corrupt or was edited: correct it, or {override_fix(key, unit)}"
        )
    else:
        msg = f"metadata override {key}={_show(value)} is impossible: {why}; " + override_fix(
            key, unit
        )
    raise FormatError(msg, path)


def implausibility(
    key: str, value, *, field: str | None = None, source: str = "file", unit: str | None = None
) -> str | None:
    """A warning text when a possible ``value`` of ``key`` is implausible, else None.

    The text names the value, where it came from, the plausible range and
    the likely unit slip with the corrected value.
    """
    b = _bound(key, unit)
    if b is None or b.plausible is None or calibration_problem(key, value, unit) is not None:
        return None
    x = float(value)
    lo, hi = b.plausible
    if lo <= x <= hi:
        return None
    where = f"the file's {field or key!r}" if source == "file" else f"the override {key}"
    text = f"{where} = {x:g} {b.unit} is an implausible {b.label} (usual: {b.plausible_text})"
    for s_lo, s_hi, factor, slip in b.slips:
        if s_lo <= x < s_hi:
            text += (
                f"; was it given in {slip}? Then the value in {b.unit} is "
                f"{x * factor:.4g} ({key}={x * factor:.4g})"
            )
            break
    return text
