"""Contact point (zero of separation) of a force curve: several named methods.

Every method takes a :class:`ContactInput` (the arrays of one segment, baseline
corrected, in SI units) and returns a :class:`ContactEstimate`: the **tip
position at contact** [m] (the zero of separation D = tip position - this
value, see :mod:`ehd_pipeline.data`) with a one-standard-deviation-like
uncertainty [m] that is always > 0 and states what it includes.

Methods (:data:`CONTACT_METHODS`; options in each method's table):

``constant_compliance``
    Hard-wall fit: in contact the tip cannot move further, so the force rises
    linearly with the base height, F = k s (h_c - h) (s = 1 for a rigid wall
    and a correct sensitivity). A straight line is fitted to the contiguous
    block of points around the maximum force with ``low <= F/F_max <= high``;
    its zero crossing is the contact height h_c, equal to the tip position at
    contact (the deflection is zero there). Uncertainty: the fit's standard
    error of h_c, the baseline noise divided by the slope, and half the spread
    of h_c over three alternative windows, added in quadrature (on a soft
    sample the curve is not straight and the window spread says so).
``baseline_deviation``
    Walking from the maximum force towards the far field, the last point that
    deviates from the baseline (zero) by more than ``threshold`` times the
    baseline scatter before ``consecutive`` points in a row do not (so a slow
    wobble of the far-field baseline cannot trigger it). It is the onset of a *measurable* force, which is
    the contact only when the surface forces are short ranged compared with the
    noise; long-range repulsion moves it outwards. Uncertainty: half the
    tip-position span between the onsets at threshold/2 and 2 x threshold, at
    least one sampling step.
``drainage_fit``
    The zero offset of the Reynolds (Taylor) drainage force fitted to the
    approach out of contact, F = -6 pi mu R^2 (dD/dt) f*(D) / D + const with
    D = tip - tip_c, using the measured sphere velocity dD/dt. Needs the
    ``velocity`` stage, the radius and the viscosity. Uncertainty: the fit's
    standard error (covariance scaled by the reduced chi-square).
``manual``
    A user-given tip position at contact with its uncertainty.
``ehd``
    The EHD-based correction for soft surfaces (the apparent contact on a
    compliant wall is shifted by the deformation the solver predicts, with
    the fitted modulus); registered by :mod:`ehd_pipeline.analysis.ehd_fit`
    (imported at the end of this module), documented in
    :func:`ehd_pipeline.analysis.ehd_fit.ehd_contact`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import ConfigError, FitError
from ._options import Option, resolve_options

__all__ = [
    "ContactInput",
    "ContactEstimate",
    "ContactMethod",
    "CONTACT_METHODS",
    "RESERVED_METHODS",
    "register_contact_method",
    "get_contact_method",
    "available_methods",
    "find_contact",
]


@dataclass(frozen=True, eq=False)
class ContactInput:
    """The arrays of one segment that the contact methods work on (SI units).

    Attributes
    ----------
    height : ndarray
        Base (piezo or measured) height [m], decreasing towards the sample on approach.
    force : ndarray
        Force relative to this segment's far-field baseline [N] (a drag offset
        kept by the baseline stage is removed), positive = repulsive.
    tip_position : ndarray
        height + deflection [m] with the corrected deflection.
    time : ndarray
        Time [s].
    noise : float
        Robust scatter of the force in the baseline region [N], > 0.
    spring_constant : float
        [N/m].
    velocity, piezo_velocity : ndarray or None
        Sphere velocity dD/dt and base velocity dh/dt [m/s] (``velocity`` stage).
    probe_radius : float or None
        From the file's metadata [m].
    deflection_offset : float
        Deflection [m] where ``force`` is zero (the kept drag offset / k): the
        tip position at a zero of ``force`` is height + deflection_offset.
    segment : str
        "approach" or "retract"; the arrays run in time order.
    source : str
        The file (for messages).
    """

    height: np.ndarray
    force: np.ndarray
    tip_position: np.ndarray
    time: np.ndarray
    noise: float
    spring_constant: float
    velocity: np.ndarray | None = None
    piezo_velocity: np.ndarray | None = None
    probe_radius: float | None = None
    segment: str = "approach"
    source: str = "?"
    deflection_offset: float = 0.0


@dataclass(frozen=True)
class ContactEstimate:
    """A contact point with its uncertainty.

    Attributes
    ----------
    method : str
        Name of the method in :data:`CONTACT_METHODS`.
    position : float
        Tip position at contact [m]: separation = tip position - position.
    uncertainty : float
        Uncertainty of ``position`` [m] (> 0; what it includes is documented per method).
    index : int
        Index (within the segment's arrays) of the data point nearest to the contact.
    segment : str
        The segment it was found on.
    details : mapping
        Method-specific numbers (SI), e.g. the compliance slope.
    """

    method: str
    position: float
    uncertainty: float
    index: int
    segment: str
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not (np.isfinite(self.position) and np.isfinite(self.uncertainty)
                and self.uncertainty > 0):
            raise FitError(f"contact method {self.method!r} produced an invalid estimate "
                           f"(position {self.position!r} m, uncertainty {self.uncertainty!r} m)")
        object.__setattr__(self, "details", MappingProxyType(dict(self.details)))

    def to_dict(self) -> dict:
        return {"method": self.method, "position": float(self.position),
                "uncertainty": float(self.uncertainty), "index": int(self.index),
                "segment": self.segment, "details": dict(self.details)}


@dataclass(frozen=True)
class ContactMethod:
    """A registered contact method.

    Attributes
    ----------
    name : str
    function : callable(ContactInput, **options) -> ContactEstimate
    options : tuple of Option
    requires : tuple of str
        Preprocessing stages it needs besides ``force``, ``split`` and ``baseline``.
    doc : str
    """

    name: str
    function: Callable[..., ContactEstimate]
    options: tuple[Option, ...] = ()
    requires: tuple[str, ...] = ()
    doc: str = ""


#: Registered (selectable) contact methods, by name.
CONTACT_METHODS: dict[str, ContactMethod] = {}

#: Method names reserved for methods not implemented yet -> why they are not selectable.
RESERVED_METHODS: dict[str, str] = {
    "ehd": ("the EHD-based contact correction for soft surfaces needs the EHD solver and the "
            "EHD fit (issue 4, part B) and is not implemented yet"),
}


def register_contact_method(method: ContactMethod) -> ContactMethod:
    """Add a method to :data:`CONTACT_METHODS` (a reserved name is released)."""
    if method.name in CONTACT_METHODS:
        raise ValueError(f"contact method {method.name!r} registered twice")
    RESERVED_METHODS.pop(method.name, None)
    CONTACT_METHODS[method.name] = method
    return method


def available_methods() -> tuple[str, ...]:
    """Names of the selectable contact methods."""
    return tuple(CONTACT_METHODS)


def get_contact_method(name: str) -> ContactMethod:
    """The registered method ``name``; :class:`ConfigError` for a reserved or unknown name."""
    if name in CONTACT_METHODS:
        return CONTACT_METHODS[name]
    if name in RESERVED_METHODS:
        raise ConfigError(f"contact method {name!r} is not available: {RESERVED_METHODS[name]}; "
                          f"choose one of {', '.join(available_methods())}")
    raise ConfigError(f"unknown contact method {name!r}; choose one of "
                      f"{', '.join(available_methods())}")


def find_contact(data: ContactInput, method: str = "constant_compliance",
                 options: Mapping[str, Any] | None = None) -> ContactEstimate:
    """Run contact method ``method`` with ``options`` (checked against its table)."""
    m = get_contact_method(method)
    return m.function(data, **resolve_method_options(method, options))


# ----------------------------------------------------------------------------- helpers
def _check_input(data: ContactInput, method: str, min_points: int = 10):
    n = data.force.size
    if n < min_points:
        raise FitError(f"{data.source}: contact method {method!r} needs at least {min_points} "
                       f"points on the {data.segment} segment, it has {n}")
    if not (data.noise > 0 and np.isfinite(data.noise)):
        raise FitError(f"{data.source}: contact method {method!r} needs a baseline noise > 0 "
                       f"(got {data.noise!r} N); run the baseline stage first")


def _sampling_step(x: np.ndarray) -> float:
    d = np.abs(np.diff(x))
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.0


def _line_fit(x, y):
    """Least-squares y = a + b x; returns (a, b, cov) with the residual-scaled covariance."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    xm = x.mean()
    A = np.column_stack([np.ones_like(x), x - xm])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = max(x.size - 2, 1)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    # back to y = a + b x
    a = coef[0] - coef[1] * xm
    b = coef[1]
    J = np.array([[1.0, -xm], [0.0, 1.0]])
    return a, b, J @ cov @ J.T


# ----------------------------------------------------------------------------- constant compliance
def _compliance_zero(h, f, lo, hi, imax):
    """Zero crossing h_c of the line fitted to the block around imax with lo <= f/fmax <= hi."""
    fmax = f[imax]
    inside = f >= lo * fmax
    # contiguous block containing the maximum
    start = imax
    while start > 0 and inside[start - 1]:
        start -= 1
    stop = imax
    while stop < f.size - 1 and inside[stop + 1]:
        stop += 1
    idx = np.arange(start, stop + 1)
    idx = idx[f[idx] <= hi * fmax]
    if idx.size < 4:
        return None
    a, b, cov = _line_fit(h[idx], f[idx])
    if not b < 0:
        return None
    hc = -a / b
    g = np.array([-1.0 / b, a / b ** 2])          # d hc / d(a, b)
    return hc, b, float(np.sqrt(max(g @ cov @ g, 0.0))), idx.size


def _constant_compliance(data: ContactInput, low: float, high: float, min_force: float):
    _check_input(data, "constant_compliance")
    if not low < high:
        raise ConfigError(f"contact method 'constant_compliance': option 'low' ({low}) must be "
                          f"smaller than 'high' ({high})")
    f = data.force
    h = data.height
    imax = int(np.argmax(f))
    fmax = float(f[imax])
    if not fmax > min_force * data.noise:
        raise FitError(f"{data.source}: no contact region on the {data.segment} segment: the "
                       f"force never exceeds {min_force:g} x the baseline noise "
                       f"({fmax:.3g} N vs noise {data.noise:.3g} N); use another contact method")
    main = _compliance_zero(h, f, low, high, imax)
    if main is None:
        raise FitError(f"{data.source}: constant-compliance fit failed on the {data.segment} "
                       f"segment (fewer than 4 points between {low:g} and {high:g} of the maximum "
                       f"force, or the force does not rise towards the sample)")
    hc, slope, se, npts = main
    hc_height = hc
    hc = hc + data.deflection_offset
    width = high - low
    alternatives = []
    for lo_a, hi_a in ((low, low + 0.6 * width), (low + 0.4 * width, high),
                       (max(low - 0.2 * width, 0.05), high)):
        alt = _compliance_zero(h, f, lo_a, hi_a, imax)
        if alt is not None:
            alternatives.append(alt[0])
    spread = 0.5 * (max(alternatives + [hc_height]) - min(alternatives + [hc_height]))
    noise_term = data.noise / abs(slope)
    u = float(np.sqrt(se ** 2 + noise_term ** 2 + spread ** 2))
    index = int(np.argmin(np.abs(data.tip_position - hc)))
    return ContactEstimate(
        "constant_compliance", float(hc), u, index, data.segment,
        {"slope": float(slope), "compliance_ratio": float(-slope / data.spring_constant),
         "fit_points": int(npts), "standard_error": se, "noise_term": noise_term,
         "window_spread": spread, "max_force": fmax})


register_contact_method(ContactMethod(
    "constant_compliance", _constant_compliance,
    (Option("low", 0.5, "", "lower end of the fitted window, as a fraction of the maximum force",
            minimum=0.0, maximum=1.0),
     Option("high", 0.95, "", "upper end of the fitted window, as a fraction of the maximum force",
            minimum=0.0, maximum=1.0),
     Option("min_force", 10.0, "", "the maximum force must exceed this many baseline-noise "
            "standard deviations", exclusive_minimum=True, minimum=0.0)),
    doc="hard-wall (constant-compliance) line fit extrapolated to zero force"))


# ----------------------------------------------------------------------------- baseline deviation
def _onset_from_max(z, imax, threshold, consecutive, direction):
    """Walking from ``imax`` towards the far field (``direction`` -1 or +1), the last point
    above ``threshold`` before ``consecutive`` points in a row are at or below it."""
    i = imax
    n = z.size
    while True:
        nxt = i + direction
        if nxt < 0 or nxt >= n:
            return i
        window = z[nxt: nxt + direction * consecutive: direction] if direction > 0 else \
            z[max(nxt - consecutive + 1, 0): nxt + 1]
        if np.all(window <= threshold):
            return i
        i = nxt


def _baseline_deviation(data: ContactInput, threshold: float, consecutive: int):
    _check_input(data, "baseline_deviation")
    f = data.force
    tip = data.tip_position
    z = np.abs(f) / data.noise
    imax = int(np.argmax(f))
    if not z[imax] > threshold:
        raise FitError(f"{data.source}: the force on the {data.segment} segment never departs "
                       f"from the baseline by {threshold:g} x its scatter ({data.noise:.3g} N); "
                       "use another contact method")
    # the far field is at the start of the approach and at the end of the retract
    direction = -1 if data.segment == "approach" else +1
    idx = _onset_from_max(z, imax, threshold, consecutive, direction)
    positions = [tip[idx]]
    for th in (0.5 * threshold, 2.0 * threshold):
        if z[imax] > th:
            positions.append(tip[_onset_from_max(z, imax, th, consecutive, direction)])
    step = _sampling_step(tip)
    u = max(0.5 * (max(positions) - min(positions)), step)
    if not u > 0:
        u = max(abs(float(tip[idx])) * 1e-9, 1e-12)
    return ContactEstimate("baseline_deviation", float(tip[idx]), float(u), idx, data.segment,
                           {"threshold": threshold, "noise": data.noise, "sampling_step": step})


register_contact_method(ContactMethod(
    "baseline_deviation", _baseline_deviation,
    (Option("threshold", 5.0, "", "deviation from the baseline, in units of the baseline noise",
            exclusive_minimum=True, minimum=0.0),
     Option("consecutive", 5, "", "number of consecutive points that must all deviate",
            kind="int", minimum=1)),
    doc="first sustained departure of the force from the baseline"))


# ----------------------------------------------------------------------------- drainage fit
def _drainage_fit(data: ContactInput, radius, viscosity, slip_length, walls, max_force,
                  min_points):
    from . import models  # local import: models imports nothing of this module

    _check_input(data, "drainage_fit")
    if data.velocity is None:
        raise FitError(f"{data.source}: contact method 'drainage_fit' needs the sphere velocity; "
                       "add the 'velocity' stage before 'contact'")
    if data.segment != "approach":
        raise ConfigError("contact method 'drainage_fit' works on the approach segment")
    radius = data.probe_radius if radius is None else radius
    if radius is None:
        raise FitError(f"{data.source}: contact method 'drainage_fit' needs the probe radius: "
                       "set its option 'radius' [m] or the metadata 'probe_radius'")
    f = data.force
    tip = data.tip_position
    fmax = float(np.max(f))
    limit = max_force * fmax if fmax > 0 else np.inf
    over = np.flatnonzero(f > limit)
    stop = int(over[0]) if over.size else f.size
    sel = np.arange(stop)
    sel = sel[data.velocity[sel] < 0]
    if sel.size < min_points:
        raise FitError(f"{data.source}: contact method 'drainage_fit' has only {sel.size} "
                       f"approach points below {max_force:g} x the maximum force "
                       f"(needs {min_points})")
    ref = float(np.min(tip[sel]))
    sep = tip[sel] - ref
    model = models.ForceModel(("drainage", "baseline"), options={"drainage": {"walls": walls}})
    fixed = {"radius": radius, "viscosity": viscosity, "slip_length": slip_length}
    span = float(np.ptp(sep)) + 1e-9
    res = model.fit(f[sel], {"separation": sep, "velocity": data.velocity[sel]},
                    fixed=fixed, free=("zero_offset", "baseline_offset"),
                    bounds={"zero_offset": (-10.0 * span, -1e-6 * span)}, sigma=data.noise)
    p = res.params["zero_offset"]
    if p.stderr is None or not np.isfinite(p.stderr) or not p.stderr > 0:
        raise FitError(f"{data.source}: contact method 'drainage_fit': the fit gave no finite "
                       f"standard error for the zero offset ({res.message})")
    if not res.success:
        raise FitError(f"{data.source}: contact method 'drainage_fit' did not converge: "
                       f"{res.message}")
    position = ref + p.value
    index = int(np.argmin(np.abs(tip - position)))
    return ContactEstimate("drainage_fit", float(position), float(p.stderr), index, data.segment,
                           {"fit_points": int(sel.size), "redchi": float(res.redchi),
                            "radius": float(radius), "viscosity": float(viscosity)})


register_contact_method(ContactMethod(
    "drainage_fit", _drainage_fit,
    (Option("radius", None, "m", "sphere radius (default: the file's probe_radius)",
            exclusive_minimum=True, minimum=0.0, allow_none=True),
     Option("viscosity", 8.9e-4, "Pa s", "liquid viscosity (default water at 25 degC)",
            exclusive_minimum=True, minimum=0.0),
     Option("slip_length", 0.0, "m", "slip length (fixed)", minimum=0.0),
     Option("walls", "both", "", "walls with slip", kind="str", choices=("both", "one")),
     Option("max_force", 0.5, "", "fit only the approach before the force first exceeds this "
            "fraction of its maximum", exclusive_minimum=True, minimum=0.0, maximum=1.0),
     Option("min_points", 20, "", "minimum number of fitted points", kind="int", minimum=3)),
    requires=("velocity",),
    doc="zero offset of the Reynolds drainage force fitted to the approach"))


# ----------------------------------------------------------------------------- manual
def _manual(data: ContactInput, position, uncertainty):
    index = int(np.argmin(np.abs(data.tip_position - position)))
    return ContactEstimate("manual", float(position), float(uncertainty), index, data.segment, {})


register_contact_method(ContactMethod(
    "manual", _manual,
    (Option("position", None, "m", "tip position at contact (required)", allow_none=True),
     Option("uncertainty", None, "m", "its uncertainty (required)", exclusive_minimum=True,
            minimum=0.0, allow_none=True)),
    doc="user-given tip position at contact"))


def _check_manual(opts: dict):
    missing = [k for k in ("position", "uncertainty") if opts.get(k) is None]
    if missing:
        raise ConfigError(f"contact method 'manual' needs option(s) {', '.join(missing)} [m]")


_VALIDATORS: dict[str, Callable[[dict], None]] = {"manual": _check_manual}


def resolve_method_options(method: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Check ``options`` of contact method ``method`` (used by the ``contact`` stage)."""
    m = get_contact_method(method)
    opts = resolve_options(m.options, options, f"contact method {method!r}")
    if method in _VALIDATORS:
        _VALIDATORS[method](opts)
    return opts


from . import ehd_fit as _ehd_fit  # noqa: E402,F401  (registers the "ehd" method)
