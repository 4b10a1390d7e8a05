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
    of h_c over three alternative windows, added in quadrature. A contact slope below
    ``hard_wall_ratio`` x k means a compliant sample: the extrapolated zero lies inside the
    onset of the force; flagged ``not_hard_wall`` with a :class:`ContactWarning`.
``onset_fit``
    The joint h_c of a local straight baseline (tilt and any slow pre-contact rise) and a
    power-law rise: F = a + b (h - h_c) + A max(h_c - h, 0)^p, A > 0, fitted from a
    baseline stretch up to where the force reaches ``high`` x its maximum, profiled over
    h_c at every data height, for p = 1 (hard wall), 1.5 (Hertz sphere) and 2 (smooth
    onset); the best-fitting p gives the position (the tip position at h_c). Uncertainty:
    the profile's Delta-chi^2 = 1 half-width (noise = the baseline scatter, inflated by the
    misfit) and, in quadrature, the largest distance to the joints of the exponents that fit
    about as well (RSS within 2 x the best): on a gradual onset the contact is defined only
    to that spread. A force that never rises ``min_force`` noise units above the local
    baseline is no contact (:class:`FitError`).
``baseline_deviation``
    The first sustained departure of the force from a *local* tilted baseline: a line
    fitted to the force before the onset, the onset being the last point above
    ``threshold`` x the baseline scatter walking out from the maximum force before
    ``consecutive`` points in a row are not; the two are iterated until the onset stops
    moving, so a slow, straight pre-contact rise belongs to the baseline. It is the onset of
    a *measurable* departure (deeper than ``onset_fit`` on a gradual onset). A departure
    that never reaches 2 x ``threshold`` or starts fewer than ``consecutive`` points before
    the end is refused (:class:`FitError`), never returned as "the last point".
    Uncertainty: half the tip-position span between the onsets at threshold/2 and 2 x
    threshold, at least one sampling step.
``consensus``
    Runs several definitions (``methods``, default onset_fit, baseline_deviation,
    constant_compliance), reports ``prefer``'s position (default ``auto``: constant
    compliance on a hard wall, onset_fit otherwise) with the uncertainty
    sqrt(u_prefer^2 + s^2), s the largest distance to another applicable definition's
    position. Not applicable, and listed in ``details["excluded"]`` with the reason:
    constant compliance on a compliant sample (flag ``not_hard_wall``: its zero lies inside
    the onset), and on a hard wall the onset methods (they mark where a long-range surface
    or drainage force becomes measurable, which is outside the wall when such forces are
    present). Definitions that differ by more than
    ``agreement`` x their combined own uncertainties set the flag ``methods_disagree`` and
    a :class:`~ehd_pipeline.errors.ContactWarning`.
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

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import ConfigError, ContactWarning, FitError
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
    "ONSET_EXPONENTS",
    "CONSENSUS_METHODS",
    "DETAIL_CHOSEN",
    "DETAIL_EXCLUDED",
    "DETAIL_COMPLIANCE_RATIO",
]

#: Key of :attr:`ContactEstimate.details` of a ``consensus`` estimate: the definition whose
#: position is reported (read through :attr:`ContactEstimate.chosen`).
DETAIL_CHOSEN = "chosen"
#: Key of a ``consensus`` estimate's details: definitions not applicable -> the reason
#: (read through :attr:`ContactEstimate.excluded`).
DETAIL_EXCLUDED = "excluded"
#: Key of a ``constant_compliance`` estimate's details: the contact slope over the spring
#: constant (read through :attr:`ContactEstimate.compliance_ratio`).
DETAIL_COMPLIANCE_RATIO = "compliance_ratio"
#: Key of :attr:`ContactEstimate.details`: ``consensus``: whether its constant-compliance
#: line is a hard wall (None when that method found no line), read through
#: :attr:`ContactEstimate.compliant`.
DETAIL_HARD_WALL = "hard_wall"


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
        Method-specific numbers (SI), e.g. the compliance slope. The keys other modules
        read are constants (:data:`DETAIL_CHOSEN`, :data:`DETAIL_EXCLUDED`,
        :data:`DETAIL_COMPLIANCE_RATIO`) read through the properties ``chosen``,
        ``excluded`` and ``compliance_ratio``.
    flags : tuple of str
        Doubts about this estimate (each also issued as a
        :class:`~ehd_pipeline.errors.ContactWarning`): ``"not_hard_wall"``,
        ``"methods_disagree"``, ``"preferred_failed"``.
    """

    method: str
    position: float
    uncertainty: float
    index: int
    segment: str
    details: Mapping[str, Any] = field(default_factory=dict)
    flags: tuple[str, ...] = ()

    def __post_init__(self):
        if not (
            np.isfinite(self.position) and np.isfinite(self.uncertainty) and self.uncertainty > 0
        ):
            raise FitError(
                f"contact method {self.method!r} produced an invalid estimate "
                f"(position {self.position!r} m, uncertainty {self.uncertainty!r} m)"
            )
        object.__setattr__(self, "details", MappingProxyType(dict(self.details)))

    @property
    def chosen(self) -> str | None:
        """``consensus``: the definition whose position is reported (None for the others)."""
        return self.details.get(DETAIL_CHOSEN)

    @property
    def excluded(self) -> Mapping[str, str]:
        """``consensus``: definitions not applicable to this curve -> the reason (e.g.
        ``constant_compliance`` on a compliant sample); empty for the other methods."""
        return MappingProxyType(dict(self.details.get(DETAIL_EXCLUDED) or {}))

    @property
    def compliance_ratio(self) -> float | None:
        """``constant_compliance``: the contact slope over the spring constant (None for the
        others)."""
        ratio = self.details.get(DETAIL_COMPLIANCE_RATIO)
        return None if ratio is None else float(ratio)

    @property
    def compliant(self) -> str:
        """Why the contact is on a compliant (indented) sample, or '' when it is not known
        to be: the constant-compliance line is flagged ``not_hard_wall`` (its slope below the
        method's ``hard_wall_ratio`` x k), directly or inside ``consensus``."""
        ratio = self.compliance_ratio
        said = f" (contact slope {ratio:.3g} x k)" if ratio is not None else ""
        if "not_hard_wall" in self.flags or self.details.get(DETAIL_HARD_WALL) is False:
            return f"the compliance line of the {self.method} contact is not a hard wall{said}"
        return ""

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "position": float(self.position),
            "uncertainty": float(self.uncertainty),
            "index": int(self.index),
            "segment": self.segment,
            "details": dict(self.details),
            "flags": list(self.flags),
        }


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
#: The method used when none is named: on a hard wall it reports the compliance line's zero,
#: on a compliant sample the onset fit, with an uncertainty that covers the other definitions
#: (see ``consensus`` above).
DEFAULT_METHOD = "consensus"

CONTACT_METHODS: dict[str, ContactMethod] = {}

#: Method names registered by another module on import -> why they are not selectable
#: before it (registering the method releases the name).
RESERVED_METHODS: dict[str, str] = {
    "ehd": (
        "the EHD-based contact correction for soft surfaces is registered by "
        "ehd_pipeline.analysis.ehd_fit (it needs the EHD solver); import that module first"
    ),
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
        raise ConfigError(
            f"contact method {name!r} is not available: {RESERVED_METHODS[name]}; "
            f"choose one of {', '.join(available_methods())}"
        )
    raise ConfigError(
        f"unknown contact method {name!r}; choose one of {', '.join(available_methods())}"
    )


def find_contact(
    data: ContactInput,
    method: str = DEFAULT_METHOD,
    options: Mapping[str, Any] | None = None,
) -> ContactEstimate:
    """Run contact method ``method`` with ``options`` (checked against its table)."""
    m = get_contact_method(method)
    return m.function(data, **resolve_method_options(method, options))


# ----------------------------------------------------------------------------- helpers
def _check_input(data: ContactInput, method: str, min_points: int = 10):
    n = data.force.size
    if n < min_points:
        raise FitError(
            f"{data.source}: contact method {method!r} needs at least {min_points} "
            f"points on the {data.segment} segment, it has {n}"
        )
    if not (data.noise > 0 and np.isfinite(data.noise)):
        raise FitError(
            f"{data.source}: contact method {method!r} needs a baseline noise > 0 "
            f"(got {data.noise!r} N); run the baseline stage first"
        )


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
    g = np.array([-1.0 / b, a / b**2])  # d hc / d(a, b)
    return hc, b, float(np.sqrt(max(g @ cov @ g, 0.0))), idx.size


def _constant_compliance(
    data: ContactInput, low: float, high: float, min_force: float, hard_wall_ratio: float
):
    _check_input(data, "constant_compliance")
    if not low < high:
        raise ConfigError(
            f"contact method 'constant_compliance': option 'low' ({low}) must be "
            f"smaller than 'high' ({high})"
        )
    f = data.force
    h = data.height
    imax = int(np.argmax(f))
    fmax = float(f[imax])
    if not fmax > min_force * data.noise:
        raise FitError(
            f"{data.source}: no contact region on the {data.segment} segment: the "
            f"force never exceeds {min_force:g} x the baseline noise "
            f"({fmax:.3g} N vs noise {data.noise:.3g} N); use another contact method"
        )
    main = _compliance_zero(h, f, low, high, imax)
    if main is None:
        raise FitError(
            f"{data.source}: constant-compliance fit failed on the {data.segment} "
            f"segment (fewer than 4 points between {low:g} and {high:g} of the maximum "
            f"force, or the force does not rise towards the sample)"
        )
    hc, slope, se, npts = main
    hc_height = hc
    hc = hc + data.deflection_offset
    width = high - low
    alternatives = []
    for lo_a, hi_a in (
        (low, low + 0.6 * width),
        (low + 0.4 * width, high),
        (max(low - 0.2 * width, 0.05), high),
    ):
        alt = _compliance_zero(h, f, lo_a, hi_a, imax)
        if alt is not None:
            alternatives.append(alt[0])
    spread = 0.5 * (max(alternatives + [hc_height]) - min(alternatives + [hc_height]))
    noise_term = data.noise / abs(slope)
    u = float(np.sqrt(se**2 + noise_term**2 + spread**2))
    index = int(np.argmin(np.abs(data.tip_position - hc)))
    ratio = float(-slope / data.spring_constant)
    hard = ratio >= hard_wall_ratio
    flags = ()
    if not hard:
        flags = ("not_hard_wall",)
        warnings.warn(
            f"{data.source}: constant_compliance on the {data.segment} segment: the "
            f"contact slope is {ratio:.3g} x the spring constant (a hard wall gives "
            f"about 1; limit {hard_wall_ratio:g}): the sample is compliant and the "
            "extrapolated zero lies inside the onset of the force, not at the "
            "contact; use contact method 'consensus', 'onset_fit' or 'ehd'",
            ContactWarning,
            stacklevel=3,
        )
    return ContactEstimate(
        "constant_compliance",
        float(hc),
        u,
        index,
        data.segment,
        {
            "slope": float(slope),
            DETAIL_COMPLIANCE_RATIO: ratio,
            "hard_wall": hard,
            "fit_points": int(npts),
            "standard_error": se,
            "noise_term": noise_term,
            "window_spread": spread,
            "max_force": fmax,
        },
        flags,
    )


register_contact_method(
    ContactMethod(
        "constant_compliance",
        _constant_compliance,
        (
            Option(
                "low",
                0.5,
                "",
                "lower end of the fitted window, as a fraction of the maximum force",
                minimum=0.0,
                maximum=1.0,
            ),
            Option(
                "high",
                0.95,
                "",
                "upper end of the fitted window, as a fraction of the maximum force",
                minimum=0.0,
                maximum=1.0,
            ),
            Option(
                "min_force",
                10.0,
                "",
                "the maximum force must exceed this many baseline-noise standard deviations",
                exclusive_minimum=True,
                minimum=0.0,
            ),
            Option(
                "hard_wall_ratio",
                0.8,
                "",
                "a contact slope below this fraction of the spring "
                "constant is a compliant sample: flagged 'not_hard_wall' with a ContactWarning",
                exclusive_minimum=True,
                minimum=0.0,
            ),
        ),
        doc="hard-wall (constant-compliance) line fit extrapolated to zero force",
    )
)


# ----------------------------------------------------------------------------- onset geometry
def _far_to_max(data: ContactInput) -> np.ndarray:
    """Indices of the segment from the far field up to the maximum force (inclusive).

    The far field is the start of the approach and the end of the retract.
    """
    order = np.arange(data.force.size)
    if data.segment == "retract":
        order = order[::-1]
    imax = int(np.argmax(data.force[order]))
    return order[: imax + 1]


@dataclass(frozen=True)
class _Window:
    """Where the onset is searched, in :func:`_far_to_max` order: baseline from ``start``,
    the force first stays above ``low`` x max at ``guess`` and reaches ``high`` x max at
    ``stop`` (inclusive)."""

    start: int
    guess: int
    stop: int


def _onset_window(
    f: np.ndarray, low: float, high: float, min_baseline: int = 50, baseline_factor: int = 3
) -> _Window:
    fmax = f[-1]
    below = np.flatnonzero(f < low * fmax)
    guess = int(below[-1]) + 1 if below.size else 0
    reach = np.flatnonzero(f[guess:] >= high * fmax)
    stop = guess + int(reach[0]) if reach.size else f.size - 1
    stop = min(max(stop, guess + 5), f.size - 1)
    rise = max(stop - guess, 5)
    start = max(0, guess - max(baseline_factor * rise, min_baseline))
    return _Window(start, guess, stop)


def _no_contact(data: ContactInput, method: str, fmax: float, min_force: float):
    return FitError(
        f"{data.source}: no contact region on the {data.segment} segment: the "
        f"force never exceeds {min_force:g} x the baseline noise above its local "
        f"baseline ({fmax:.3g} N vs noise {data.noise:.3g} N); contact method "
        f"{method!r} finds no contact on this curve"
    )


# ----------------------------------------------------------------------------- onset fit
#: Onset exponents of :func:`_onset_fit`: hard wall, Hertz sphere, smooth (quadratic) onset.
ONSET_EXPONENTS = (1.0, 1.5, 2.0)
#: An onset exponent whose residual sum of squares is within this factor of the best one's
#: counts as an equally good definition (its position enters the definition spread).
RSS_FACTOR = 2.0


@dataclass(frozen=True)
class _Profile:
    """Best joint of a line + power-law onset for one exponent (in window coordinates)."""

    exponent: float
    joint: int
    height: float
    force: float
    rss: float
    stat: float


def _power_profile(h, y, p, scale):
    """Profile the joint of F = a + b (h - h_c) + A max(h_c - h, 0)^p (A > 0) over the data
    heights; ``y`` is the force in units of the noise. Returns (candidates, rss, coef)."""
    n = h.size
    x = (h - h.mean()) / scale
    cand = np.arange(5, n - 3)
    if cand.size > 1500:  # a few thousand candidates at most
        cand = cand[np.unique(np.linspace(0, cand.size - 1, 1500).astype(int))]
    hc = x[cand][:, None]
    d = np.clip(hc - x[None, :], 0.0, None) ** p
    Sx, Sxx, Sy = x.sum(), x @ x, y.sum()
    Sxy, Syy = x @ y, y @ y
    sd = d.sum(1)
    G = np.empty((cand.size, 3, 3))
    G[:, 0, 0] = n
    G[:, 0, 1] = G[:, 1, 0] = Sx - n * hc[:, 0]
    G[:, 0, 2] = G[:, 2, 0] = sd
    G[:, 1, 1] = Sxx - 2 * hc[:, 0] * Sx + n * hc[:, 0] ** 2
    G[:, 1, 2] = G[:, 2, 1] = d @ x - hc[:, 0] * sd
    G[:, 2, 2] = (d * d).sum(1)
    r = np.stack([np.full(cand.size, Sy), Sxy - hc[:, 0] * Sy, d @ y], axis=1)
    ok = G[:, 2, 2] > 0
    coef = np.full((cand.size, 3), np.nan)
    try:
        coef[ok] = np.linalg.solve(G[ok], r[ok][..., None])[..., 0]
    except np.linalg.LinAlgError:
        # a joint with < 3 independent columns (e.g. repeated heights on a stepped
        # piezo): the least-squares solution of the normal equations (pseudo-inverse)
        # still gives that joint's minimum RSS
        coef[ok] = (np.linalg.pinv(G[ok], hermitian=True) @ r[ok][..., None])[..., 0]
    rss = Syy - np.einsum("ij,ij->i", coef, r)
    rss[~ok | ~(coef[:, 2] > 0)] = np.inf
    return cand, rss, coef


def _profile_onset(h, y, p, step) -> _Profile:
    scale = float(np.ptp(h)) or 1.0
    cand, rss, coef = _power_profile(h, y, p, scale)
    if not np.any(np.isfinite(rss)):
        return None
    k = int(np.argmin(rss))
    dof = max(h.size - 4, 1)
    s2 = max(1.0, rss[k] / dof)  # misfit inflates the scatter, never deflates it
    inside = cand[(rss - rss[k]) / s2 <= 1.0]
    stat = max(float(np.max(np.abs(h[inside] - h[cand[k]]))), 0.5 * step)
    return _Profile(p, int(cand[k]), float(h[cand[k]]), float(coef[k, 0]), float(rss[k]), stat)


def _onset_fit(data: ContactInput, exponent, low, high, min_force):
    _check_input(data, "onset_fit")
    if not low < high:
        raise ConfigError(
            f"contact method 'onset_fit': option 'low' ({low}) must be smaller than 'high' ({high})"
        )
    order = _far_to_max(data)
    f = data.force[order]
    h = data.height[order]
    win = _onset_window(f, low, high)
    sl = slice(win.start, win.stop + 1)
    hw, yw = h[sl], f[sl] / data.noise
    if hw.size < 12:
        raise FitError(
            f"{data.source}: contact method 'onset_fit': only {hw.size} points "
            f"between the baseline and {high:g} x the maximum force on the "
            f"{data.segment} segment (needs 12)"
        )
    step = _sampling_step(hw)
    exps = ONSET_EXPONENTS if exponent is None else (float(exponent),)
    profiles = [pr for pr in (_profile_onset(hw, yw, p, step) for p in exps) if pr is not None]
    if not profiles:
        raise FitError(
            f"{data.source}: contact method 'onset_fit': no onset with a rising "
            f"force was found on the {data.segment} segment"
        )
    best = min(profiles, key=lambda pr: pr.rss)
    # the maximum force above the local baseline (line a + b (h - h_c) before the joint)
    pre = slice(0, best.joint + 1)
    a, b, _ = _line_fit(hw[pre] - best.height, yw[pre]) if best.joint >= 3 else (0.0, 0.0, None)
    rise = float(f[-1] / data.noise - (a + b * (h[-1] - best.height)))
    if not rise > min_force:
        raise _no_contact(data, "onset_fit", rise * data.noise, min_force)

    def tip_at(pr):
        return pr.height + pr.force * data.noise / data.spring_constant + data.deflection_offset

    position = tip_at(best)
    # exponents that describe the data about as well as the best one (residual sum of
    # squares within ``RSS_FACTOR`` of it) are equally reasonable onset definitions
    alike = [pr for pr in profiles if pr.rss <= RSS_FACTOR * best.rss]
    spread = max(abs(tip_at(pr) - position) for pr in alike)
    u = float(np.hypot(best.stat, spread))
    index = int(order[win.start + best.joint])
    return ContactEstimate(
        "onset_fit",
        float(position),
        u,
        index,
        data.segment,
        {
            "exponent": best.exponent,
            "statistical_uncertainty": best.stat,
            "definition_spread": float(spread),
            "alike_exponents": tuple(pr.exponent for pr in alike),
            "positions": {f"{pr.exponent:g}": float(tip_at(pr)) for pr in profiles},
            "reduced_chisqr": {
                f"{pr.exponent:g}": float(pr.rss / max(hw.size - 4, 1)) for pr in profiles
            },
            "joint_height": best.height,
            "fit_points": int(hw.size),
            "noise": data.noise,
            "rise_over_noise": rise,
            "sampling_step": step,
        },
    )


register_contact_method(
    ContactMethod(
        "onset_fit",
        _onset_fit,
        (
            Option(
                "exponent",
                None,
                "",
                "onset exponent p (default: the best-fitting of 1, 1.5 and "
                "2; the others give the definition spread)",
                exclusive_minimum=True,
                minimum=0.0,
                allow_none=True,
            ),
            Option(
                "low",
                0.1,
                "",
                "the onset is searched before the force last rises through this "
                "fraction of its maximum",
                exclusive_minimum=True,
                minimum=0.0,
                maximum=1.0,
            ),
            Option(
                "high",
                0.5,
                "",
                "the fit ends where the force reaches this fraction of its maximum",
                exclusive_minimum=True,
                minimum=0.0,
                maximum=1.0,
            ),
            Option(
                "min_force",
                10.0,
                "",
                "the force must rise this many baseline-noise standard "
                "deviations above its local baseline",
                exclusive_minimum=True,
                minimum=0.0,
            ),
        ),
        doc="joint of a local tilted baseline and a power-law rise (p = 1, 1.5, 2)",
    )
)


# ----------------------------------------------------------------------------- baseline deviation
def _onset_from_max(z, imax, threshold, consecutive, direction):
    """Walking from ``imax`` towards the far field (``direction`` -1 or +1), the last point
    above ``threshold`` before ``consecutive`` points in a row are at or below it; None when
    the walk reaches the end of the data without such a run (no far field below threshold)."""
    i = imax
    n = z.size
    while True:
        nxt = i + direction
        if nxt < 0 or nxt >= n:
            return None
        window = (
            z[nxt : nxt + direction * consecutive : direction]
            if direction > 0
            else z[max(nxt - consecutive + 1, 0) : nxt + 1]
        )
        if np.all(window <= threshold):
            return i
        i = nxt


def _local_deviation_onset(h, f, noise, start, guess, threshold, consecutive):
    """Onset of a sustained deviation from a straight local baseline (far field first).

    The baseline is a line fitted to the force from ``start`` up to the current onset; the
    onset is the last point above ``threshold`` x noise walking out from the maximum; the
    two are iterated until the onset stops moving (so a slow, straight pre-contact rise is
    part of the baseline, not the contact). Returns (onset index or None, line coefficients).
    """
    end = max(guess, start + 10)
    onset = None
    a = b = 0.0
    for _ in range(20):
        lo = min(start, max(end - 50, 0))
        a, b, _ = _line_fit(h[lo:end], f[lo:end])
        z = (f - (a + b * h)) / noise
        onset = _onset_from_max(z, f.size - 1, threshold, consecutive, -1)
        if onset is None or onset == end or onset < 10:
            break
        end = onset
    return onset, (a, b)


def _baseline_deviation(data: ContactInput, threshold: float, consecutive: int):
    _check_input(data, "baseline_deviation")
    order = _far_to_max(data)
    f = data.force[order]
    h = data.height[order]
    tip = data.tip_position[order]
    win = _onset_window(f, 0.1, 0.5)
    onsets = {}
    line = (0.0, 0.0)
    for th in (threshold, 0.5 * threshold, 2.0 * threshold):
        i, ln = _local_deviation_onset(h, f, data.noise, win.start, win.guess, th, consecutive)
        if th == threshold:
            line = ln
        if i is not None:
            onsets[th] = i
    rise = float((f[-1] - (line[0] + line[1] * h[-1])) / data.noise)
    if threshold not in onsets or rise <= 2.0 * threshold:
        raise FitError(
            f"{data.source}: the force on the {data.segment} segment never departs "
            f"from its local baseline by a sustained {threshold:g} x its scatter "
            f"(maximum {rise:.3g} x {data.noise:.3g} N; confirmation needs "
            f"{2 * threshold:g} x); use another contact method"
        )
    idx = onsets[threshold]
    if f.size - idx < consecutive:
        raise FitError(
            f"{data.source}: baseline_deviation: the departure on the "
            f"{data.segment} segment starts only {f.size - idx} point(s) before the "
            f"maximum force (needs {consecutive}): no confirmed contact"
        )
    positions = [tip[i] for i in onsets.values()]
    step = _sampling_step(tip)
    u = max(0.5 * (max(positions) - min(positions)), step)
    if not u > 0:
        u = max(abs(float(tip[idx])) * 1e-9, 1e-12)
    return ContactEstimate(
        "baseline_deviation",
        float(tip[idx]),
        float(u),
        int(order[idx]),
        data.segment,
        {
            "threshold": threshold,
            "noise": data.noise,
            "sampling_step": step,
            "baseline_slope": float(line[1]),
            "rise_over_noise": rise,
        },
    )


register_contact_method(
    ContactMethod(
        "baseline_deviation",
        _baseline_deviation,
        (
            Option(
                "threshold",
                5.0,
                "",
                "deviation from the baseline, in units of the baseline noise",
                exclusive_minimum=True,
                minimum=0.0,
            ),
            Option(
                "consecutive",
                5,
                "",
                "number of consecutive points that must all deviate",
                kind="int",
                minimum=1,
            ),
        ),
        doc="first sustained departure of the force from its local tilted baseline",
    )
)


# ----------------------------------------------------------------------------- drainage fit
def _drainage_fit(data: ContactInput, radius, viscosity, slip_length, walls, max_force, min_points):
    from . import models  # local import: models imports nothing of this module

    _check_input(data, "drainage_fit")
    if data.velocity is None:
        raise FitError(
            f"{data.source}: contact method 'drainage_fit' needs the sphere velocity; "
            "add the 'velocity' stage before 'contact'"
        )
    if data.segment != "approach":
        raise ConfigError("contact method 'drainage_fit' works on the approach segment")
    radius = data.probe_radius if radius is None else radius
    if radius is None:
        raise FitError(
            f"{data.source}: contact method 'drainage_fit' needs the probe radius: "
            "set its option 'radius' [m] or the metadata 'probe_radius'"
        )
    f = data.force
    tip = data.tip_position
    fmax = float(np.max(f))
    limit = max_force * fmax if fmax > 0 else np.inf
    over = np.flatnonzero(f > limit)
    stop = int(over[0]) if over.size else f.size
    sel = np.arange(stop)
    sel = sel[data.velocity[sel] < 0]
    if sel.size < min_points:
        raise FitError(
            f"{data.source}: contact method 'drainage_fit' has only {sel.size} "
            f"approach points below {max_force:g} x the maximum force "
            f"(needs {min_points})"
        )
    ref = float(np.min(tip[sel]))
    sep = tip[sel] - ref
    model = models.ForceModel(("drainage", "baseline"), options={"drainage": {"walls": walls}})
    fixed = {"radius": radius, "viscosity": viscosity, "slip_length": slip_length}
    span = float(np.ptp(sep)) + 1e-9
    res = model.fit(
        f[sel],
        {"separation": sep, "velocity": data.velocity[sel]},
        fixed=fixed,
        free=("zero_offset", "baseline_offset"),
        bounds={"zero_offset": (-10.0 * span, -1e-6 * span)},
        sigma=data.noise,
    )
    p = res.params["zero_offset"]
    if p.stderr is None or not np.isfinite(p.stderr) or not p.stderr > 0:
        raise FitError(
            f"{data.source}: contact method 'drainage_fit': the fit gave no finite "
            f"standard error for the zero offset ({res.message})"
        )
    if not res.success:
        raise FitError(
            f"{data.source}: contact method 'drainage_fit' did not converge: {res.message}"
        )
    position = ref + p.value
    index = int(np.argmin(np.abs(tip - position)))
    return ContactEstimate(
        "drainage_fit",
        float(position),
        float(p.stderr),
        index,
        data.segment,
        {
            "fit_points": int(sel.size),
            "redchi": float(res.redchi),
            "radius": float(radius),
            "viscosity": float(viscosity),
        },
    )


register_contact_method(
    ContactMethod(
        "drainage_fit",
        _drainage_fit,
        (
            Option(
                "radius",
                None,
                "m",
                "sphere radius (default: the file's probe_radius)",
                exclusive_minimum=True,
                minimum=0.0,
                allow_none=True,
            ),
            Option(
                "viscosity",
                8.9e-4,
                "Pa s",
                "liquid viscosity (default water at 25 degC)",
                exclusive_minimum=True,
                minimum=0.0,
            ),
            Option("slip_length", 0.0, "m", "slip length (fixed)", minimum=0.0),
            Option("walls", "both", "", "walls with slip", kind="str", choices=("both", "one")),
            Option(
                "max_force",
                0.5,
                "",
                "fit only the approach before the force first exceeds this fraction of its maximum",
                exclusive_minimum=True,
                minimum=0.0,
                maximum=1.0,
            ),
            Option("min_points", 20, "", "minimum number of fitted points", kind="int", minimum=3),
        ),
        requires=("velocity",),
        doc="zero offset of the Reynolds drainage force fitted to the approach",
    )
)


# ----------------------------------------------------------------------------- consensus
#: Methods that the ``consensus`` method may combine (the others need a user value or a fit).
CONSENSUS_METHODS = ("onset_fit", "baseline_deviation", "constant_compliance", "drainage_fit")


def _method_list(text: str) -> tuple[str, ...]:
    return tuple(dict.fromkeys(m.strip() for m in str(text).split(",") if m.strip()))


def _consensus(data: ContactInput, methods: str, prefer: str, agreement: float):
    names = _method_list(methods)
    runs: dict[str, ContactEstimate] = {}
    failed: dict[str, str] = {}
    excluded: dict[str, str] = {}
    with warnings.catch_warnings(record=True) as caught:  # reported once, below
        warnings.simplefilter("always", ContactWarning)
        for name in names:
            try:
                runs[name] = find_contact(data, name)
            except (FitError, ConfigError) as exc:
                failed[name] = str(exc)
    del caught
    cc = runs.get("constant_compliance")
    hard = cc is not None and "not_hard_wall" not in cc.flags
    for name, est in runs.items():
        if name == "constant_compliance" and not hard:
            excluded[name] = (
                f"not a contact definition on this compliant sample (contact "
                f"slope {est.compliance_ratio:.3g} x k)"
            )
        elif hard and name in ("onset_fit", "baseline_deviation"):
            excluded[name] = (
                "a hard wall: the compliance line defines the contact; the onset "
                "of the force marks where a long-range (surface or hydrodynamic) "
                "force becomes measurable, at or outside the contact"
            )
    usable = {n: e for n, e in runs.items() if n not in excluded}
    flags: list[str] = []
    if prefer == "auto":
        prefer = "constant_compliance" if hard else "onset_fit"
    chosen = prefer if prefer in usable else next(iter(usable), None)
    if chosen is None and cc is not None and not hard:
        # a compliant sample on which no onset is found (a creep or stress-relaxation
        # ramp too slow or too noisy for the onset criteria): the compliance line's zero
        # is the one contact there is, flagged not_hard_wall (an indentation fit finds its
        # own contact; force models are screened out as compliant_sample)
        usable = {"constant_compliance": cc}
        chosen = "constant_compliance"
        excluded.pop("constant_compliance", None)
        flags.append("not_hard_wall")
    if chosen is None:
        why = "; ".join(f"{n}: {m}" for n, m in {**failed, **excluded}.items())
        raise FitError(
            f"{data.source}: contact method 'consensus': no method found a contact "
            f"on the {data.segment} segment ({why})"
        )
    if chosen != prefer:
        flags.append("preferred_failed")
    best = usable[chosen]
    offsets = {n: float(e.position - best.position) for n, e in usable.items()}
    spread = max((abs(d) for n, d in offsets.items() if n != chosen), default=0.0)
    u = float(np.hypot(best.uncertainty, spread))
    disagree = sorted(
        n
        for n, e in usable.items()
        if n != chosen and abs(offsets[n]) > agreement * np.hypot(e.uncertainty, best.uncertainty)
    )
    if disagree:
        flags.append("methods_disagree")
        parts = ", ".join(
            f"{n} {offsets[n] * 1e9:+.4g} nm (+/- {usable[n].uncertainty * 1e9:.3g})"
            for n in disagree
        )
        warnings.warn(
            f"{data.source}: contact points on the {data.segment} segment disagree "
            f"beyond their uncertainties: relative to {chosen} "
            f"(+/- {best.uncertainty * 1e9:.3g} nm): {parts}; the reported "
            f"uncertainty {u * 1e9:.3g} nm includes the spread",
            ContactWarning,
            stacklevel=3,
        )
    if "preferred_failed" in flags:
        warnings.warn(
            f"{data.source}: contact method 'consensus': the preferred method "
            f"{prefer!r} gave no contact ({failed.get(prefer) or excluded.get(prefer)})"
            f"; {chosen!r} is used",
            ContactWarning,
            stacklevel=3,
        )
    return ContactEstimate(
        "consensus",
        float(best.position),
        u,
        best.index,
        data.segment,
        {
            DETAIL_CHOSEN: chosen,
            "own_uncertainty": float(best.uncertainty),
            "method_spread": float(spread),
            "positions": {n: float(e.position) for n, e in runs.items()},
            "uncertainties": {n: float(e.uncertainty) for n, e in runs.items()},
            DETAIL_EXCLUDED: excluded,
            DETAIL_HARD_WALL: None if cc is None else bool(hard),
            **({} if cc is None else {DETAIL_COMPLIANCE_RATIO: cc.compliance_ratio}),
            "failed": failed,
            "disagreeing": disagree,
        },
        tuple(flags),
    )


register_contact_method(
    ContactMethod(
        "consensus",
        _consensus,
        (
            Option(
                "methods",
                "onset_fit,baseline_deviation,constant_compliance",
                "",
                "comma-separated contact definitions to compare (of "
                + ", ".join(CONSENSUS_METHODS)
                + "), each with its defaults",
                kind="str",
            ),
            Option(
                "prefer",
                "auto",
                "",
                "the definition whose position is reported (auto: "
                "constant_compliance on a hard wall, else onset_fit)",
                kind="str",
                choices=("auto",) + CONSENSUS_METHODS,
            ),
            Option(
                "agreement",
                2.0,
                "",
                "definitions differing by more than this many combined "
                "uncertainties are flagged 'methods_disagree'",
                exclusive_minimum=True,
                minimum=0.0,
            ),
        ),
        doc="the preferred contact definition, with an uncertainty covering the spread of the "
        "others and a flag when they disagree",
    )
)


# ----------------------------------------------------------------------------- manual
def _manual(data: ContactInput, position, uncertainty):
    index = int(np.argmin(np.abs(data.tip_position - position)))
    return ContactEstimate("manual", float(position), float(uncertainty), index, data.segment, {})


register_contact_method(
    ContactMethod(
        "manual",
        _manual,
        (
            Option("position", None, "m", "tip position at contact (required)", allow_none=True),
            Option(
                "uncertainty",
                None,
                "m",
                "its uncertainty (required)",
                exclusive_minimum=True,
                minimum=0.0,
                allow_none=True,
            ),
        ),
        doc="user-given tip position at contact",
    )
)


def _check_manual(opts: dict):
    missing = [k for k in ("position", "uncertainty") if opts.get(k) is None]
    if missing:
        raise ConfigError(f"contact method 'manual' needs option(s) {', '.join(missing)} [m]")


def _check_consensus(opts: dict):
    names = _method_list(opts["methods"])
    bad = [n for n in names if n not in CONSENSUS_METHODS]
    if bad or not names:
        raise ConfigError(
            f"contact method 'consensus': option 'methods' "
            f"({opts['methods']!r}) must list methods of "
            f"{', '.join(CONSENSUS_METHODS)}" + (f"; unknown: {', '.join(bad)}" if bad else "")
        )
    if opts["prefer"] != "auto" and opts["prefer"] not in names:
        raise ConfigError(
            f"contact method 'consensus': the preferred method "
            f"{opts['prefer']!r} is not in 'methods' ({opts['methods']!r})"
        )


_VALIDATORS: dict[str, Callable[[dict], None]] = {
    "manual": _check_manual,
    "consensus": _check_consensus,
}


def resolve_method_options(method: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Check ``options`` of contact method ``method`` (used by the ``contact`` stage)."""
    m = get_contact_method(method)
    opts = resolve_options(m.options, options, f"contact method {method!r}")
    if method in _VALIDATORS:
        _VALIDATORS[method](opts)
    return opts


from . import ehd_fit as _ehd_fit  # noqa: E402,F401  (registers the "ehd" method)
