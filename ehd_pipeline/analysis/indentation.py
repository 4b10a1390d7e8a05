"""Indentation fits: Young's modulus and contact point of a sample indented after contact.

After contact a soft sample is indented: the force is that of a rigid indenter pressed to
the depth ``delta = c - tip position`` (``c`` the tip position at contact). This module
fits the registry's indentation components (``hertz``, ``sneddon_sphere``, ``cone``,
``pyramid``, ``flat_punch``, ``jkr``, ``dmt``: :mod:`ehd_pipeline.analysis._indentation_models`)
plus a constant force offset (``baseline_offset``) to one segment of a preprocessed curve
(:class:`~ehd_pipeline.analysis.stages.PreparedCurve`), with lmfit through
:class:`~ehd_pipeline.analysis.models.ForceModel` (the one fit of the package).

The contact point is a fit parameter (as in nanite): ``zero_offset`` [m] is the contact in
the separation frame of the preprocessing (``D = tip position - c_pre``), so the fitted
contact is ``c = c_pre + zero_offset``; with ``contact="fixed"`` it is held at the
preprocessing's contact (``zero_offset = 0``).

How the fit starts (no start value needed): every elastic model is linear in E at a given
contact, ``F = E g(c - tip) + b``; the weighted chi-square is profiled over the contact on a
97-point grid spanning the fitted points (E and b by weighted linear least squares at each,
E >= 0: closed-form centred sums, the whole grid as one array operation), refined by a
bounded scalar search; with effective-variance weights the profile is repeated with the
weights at that start, on a grid of +-10 % of the range around it. The best (E, b, c) is the
``start`` (the weights are computed there). The lmfit fit (which gives the covariance)
starts from the minimum of the same profile on every fitted point with the fit's own
weights, searched next to the start: its objective's minimum, so lmfit needs only a few
evaluations. The adhesive ``dmt`` is linear in (E, W, b) too; ``jkr`` starts from DMT.

Weights: the deflection noise sigma (the baseline stage's white-noise level) enters the
force and, through the tip position (tip = height + F / k), the depth: the residual noise
is sigma (1 + F'(delta) / k) (``weighting="effective_variance"``, the default; F' the
model's stiffness at the start). ``weighting="uniform"`` weights all points by sigma (as
nanite's default). The covariance is scaled by the reduced chi-square (lmfit).

Fit range (points of the segment kept): ``fit_range`` (a separation window [m] in the
preprocessing frame, negative in contact), ``max_indentation`` [m] (depth below the
preprocessing's contact) and ``max_force`` [N]; by default the whole segment up to its
maximum force (the baseline before contact included: it fixes the offset and the contact).

Findings (statuses of :data:`~ehd_pipeline.analysis.models.STATUS_PRIORITY` or notes):
too few points in contact or out of it (``too_few_points``), a start profile with E = 0 at
its best contact (``no_indentation``: no force rise the model describes), the paraboloid
beyond 10 % of the radius (a note: the sphere differs by > 1 %), bottom-effect ratio
chi beyond :data:`~ehd_pipeline.physics.contact_mechanics.BOTTOM_EFFECT_MAX_CHI` (a note).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import ConfigError, FitError
from ..physics import contact_mechanics as cm
from . import _indentation_models as im
from . import models as md

__all__ = [
    "IndentationSettings",
    "IndentationFit",
    "fit_indentation",
    "INDENTATION_MODELS",
    "is_indentation_model",
    "DEFAULT_INDENTATION_MODEL",
]

INDENTATION_MODELS = im.INDENTATION_MODELS
#: The model a compliant sample gets when the user names none.
DEFAULT_INDENTATION_MODEL = "hertz"
#: Points fewer than this in contact or out of it: ``too_few_points``.
MIN_POINTS = 10
#: Points of the start profile (the data are thinned to at most this many).
_PROFILE_POINTS = 800
#: Trial contacts of the start profile's grid (evaluated coarse to fine).
_GRID_POINTS = 97
#: Elements (trial contacts x points) of one block of the profile's grid.
_BLOCK = 16384
_WEIGHTINGS = ("effective_variance", "uniform")
_CONTACTS = ("fit", "fixed")


def is_indentation_model(model: str) -> bool:
    """True when the model string (e.g. ``"hertz"``, ``"hertz+tilt"``) has an indentation
    component."""
    return any(c.strip() in im.INDENTATION_MODELS for c in str(model).split("+"))


def split_model(model: str) -> tuple[str, tuple[str, ...]]:
    """(indentation component, baseline components) of a model string, checked."""
    parts = tuple(c.strip() for c in str(model).split("+") if c.strip())
    md.ForceModel(parts)  # unknown / overlapping components: ConfigError naming them
    ind = [c for c in parts if c in im.INDENTATION_MODELS]
    if len(ind) != 1:
        raise ConfigError(f"model {model!r} has no indentation component")
    return ind[0], tuple(c for c in parts if c != ind[0])


@dataclass(frozen=True, kw_only=True)
class IndentationSettings:
    """Settings of one indentation fit (SI units).

    Attributes
    ----------
    model : str
        A registered indentation component, optionally ``+tilt`` (``+baseline`` is always
        added).
    sample : {"half_space", "bonded", "not_bonded"}
        The bottom-effect correction (needs ``sample_thickness`` in the values).
    segment : {"approach", "retract"} or None
        None: the approach, or the retract for the adhesive models (``jkr``, ``dmt``).
    fit_range : (float or None, float or None)
        Separation window [m] in the preprocessing frame (None: open).
    max_indentation : float or None
        Deepest depth fitted below the preprocessing's contact [m].
    max_force : float or None
        Largest force fitted [N].
    contact : {"fit", "fixed"}
    weighting : {"effective_variance", "uniform"}
    max_nfev : int or None
    """

    model: str = DEFAULT_INDENTATION_MODEL
    sample: str = "half_space"
    segment: str | None = None
    fit_range: tuple = (None, None)
    max_indentation: float | None = None
    max_force: float | None = None
    contact: str = "fit"
    weighting: str = "effective_variance"
    max_nfev: int | None = None

    def __post_init__(self):
        comp, _ = split_model(self.model)
        if self.sample not in im.SAMPLES:
            raise ConfigError(
                f"indentation sample must be one of {im.SAMPLES}, got {self.sample!r}"
            )
        if comp == "jkr" and self.sample != "half_space":
            raise ConfigError("jkr has no bottom-effect correction: use sample: half_space")
        if self.segment not in (None, "approach", "retract"):
            raise ConfigError(f"segment must be approach or retract, got {self.segment!r}")
        if self.contact not in _CONTACTS:
            raise ConfigError(f"contact must be one of {_CONTACTS}, got {self.contact!r}")
        if self.weighting not in _WEIGHTINGS:
            raise ConfigError(f"weighting must be one of {_WEIGHTINGS}, got {self.weighting!r}")
        for name in ("max_indentation", "max_force"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        lo, hi = (tuple(self.fit_range) + (None, None))[:2]
        if lo is not None and hi is not None and not float(lo) < float(hi):
            raise ConfigError(f"fit_range: the minimum must be below the maximum, got {lo}, {hi}")
        object.__setattr__(self, "fit_range", (lo, hi))

    @property
    def component(self) -> str:
        return split_model(self.model)[0]

    @property
    def fitted_segment(self) -> str:
        if self.segment is not None:
            return self.segment
        return "retract" if self.component in im.ADHESIVE_MODELS else "approach"

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "sample": self.sample,
            "segment": self.fitted_segment,
            "fit_range": list(self.fit_range),
            "max_indentation": self.max_indentation,
            "max_force": self.max_force,
            "contact": self.contact,
            "weighting": self.weighting,
            "max_nfev": self.max_nfev,
        }


@dataclass(frozen=True, eq=False, kw_only=True)
class IndentationFit:
    """The outcome of :func:`fit_indentation`.

    Attributes
    ----------
    report : FitReport
        The lmfit fit in SI units (``youngs_modulus``, ``zero_offset``, ``baseline_offset``,
        ...); its status says whether the numbers can be used.
    settings : IndentationSettings
    contact_position, contact_uncertainty : float
        The fitted tip position at contact [m] and its standard error (the preprocessing's
        contact uncertainty when the contact is held).
    max_indentation : float
        The deepest depth fitted [m] (NaN when the fit failed).
    arrays : mapping of str to (ndarray, unit)
        ``separation`` (preprocessing frame) [m], ``indentation`` [m], ``force``,
        ``model_force``, ``sigma`` [N], ``residual`` ((data - model) / sigma), and the whole
        segment (``curve_separation``, ``curve_force``) for plots.
    notes : tuple of str
    start : mapping of str to float
        The start values found by the profile (SI); the weights are computed there.
    nfev_profile : int
        Trial contacts of the start profile (each an evaluation of the model on the
        profiled points; a grid counts its points), the search for lmfit's start included.
    """

    report: Any
    settings: IndentationSettings
    contact_position: float
    contact_uncertainty: float
    max_indentation: float
    arrays: Mapping[str, tuple]
    notes: tuple[str, ...] = ()
    start: Mapping[str, float] = field(default_factory=dict)
    nfev_profile: int = 0

    @property
    def status(self) -> str:
        return self.report.status

    @property
    def success(self) -> bool:
        return self.report.success

    @property
    def youngs_modulus(self) -> float:
        return self.report.value("youngs_modulus")

    def to_record(self, name: str, measurements=(0,), extra_settings=None, stages=()):
        """An :class:`~ehd_pipeline.io.results.AnalysisRecord` (parameters with their
        roles, the contact point as a derived value, arrays, settings, statistics;
        ``stages``: the preprocessing stages, as the record lists them)."""
        from ..io.results import AnalysisRecord, Parameter

        rep = self.report
        params = {n: md.parameter_record(p, rep) for n, p in rep.params.items()}
        params["contact_point"] = Parameter(self.contact_position, self.contact_uncertainty, "m")
        params["max_indentation"] = Parameter(self.max_indentation, None, "m")
        corr = np.asarray(rep.correlations, float)
        has_corr = corr.size > 0 and corr.shape == (len(rep.free),) * 2
        settings = {
            **self.settings.to_dict(),
            "method": "ehd_pipeline.analysis.indentation.fit_indentation",
            "start": dict(self.start),
            "notes": list(self.notes),
            **dict(extra_settings or {}),
        }
        sep = self.arrays.get("separation")
        if sep is not None and np.size(sep[0]):
            settings["fitted_separation"] = [float(np.min(sep[0])), float(np.max(sep[0]))]
        status = "success" if rep.status == "ok" else rep.status
        message = rep.message
        if self.notes:
            message = (message + " " if message else "") + "(" + "; ".join(self.notes) + ")"
        return AnalysisRecord(
            name,
            parameters=params,
            arrays=dict(self.arrays),
            correlations=corr if has_corr else None,
            correlated=tuple(rep.free) if has_corr else None,
            settings=settings,
            statistics={
                "chisqr": rep.chisqr,
                "redchi": rep.redchi,
                "ndata": rep.ndata,
                "nvarys": rep.nvarys,
                "nfev": rep.nfev,
                "nfev_profile": self.nfev_profile,
            },
            status=status,
            message=message,
            stages=list(stages),
            measurements=tuple(measurements),
        )


# ----------------------------------------------------------------------------- the fit
def _values_for(comp, sample, values, where):
    """The fixed values the component needs (radius / half angle, Poisson ratio, sample
    thickness, ...), all missing ones named at once."""
    need = md.MODELS[comp].parameters(**({} if comp == "jkr" else {"sample": sample}))
    out, missing = {}, []
    for n in need:
        if n in ("youngs_modulus", "work_of_adhesion"):
            continue
        v = values.get(n, md.PARAMETERS[n].default)
        if v is None:
            missing.append(f"{n} [{md.PARAMETERS[n].unit}]")
            continue
        out[n] = md.check_parameter(n, v, where)
    geom = im.GEOMETRY_OF[comp]
    nu = out.get("poisson_ratio", 0.5)
    if sample != "half_space" and geom not in ("paraboloid", "sphere") and abs(nu - 0.5) > 1e-9:
        raise ConfigError(
            f"{where}: the bottom-effect correction of the {comp} model (Garcia & Garcia "
            f"2018) holds for an incompressible sample only: poisson_ratio = 0.5, got {nu:g}"
        )
    if missing:
        hint = {
            "radius": "--radius R / probe.radius",
            "half_angle": "--fix half_angle=RAD",
            "sample_thickness": "--fix sample_thickness=H",
        }
        fixes = [hint.get(m.split(" ")[0], m) for m in missing]
        raise ConfigError(
            f"{where}: the indentation model {comp} needs {', '.join(missing)}; give "
            + ", ".join(fixes)
        )
    return out


def _select(prep, st: IndentationSettings):
    seg = st.fitted_segment
    m = np.asarray(prep.mask(seg), bool).copy()
    D = np.asarray(prep.separation, float)
    F = np.asarray(prep.force, float)
    m &= np.isfinite(D) & np.isfinite(F)
    curve = (D[m], F[m])
    lo, hi = st.fit_range
    if lo is not None:
        m &= D >= float(lo)
    if hi is not None:
        m &= D <= float(hi)
    if st.max_indentation is not None:
        m &= D >= -float(st.max_indentation)
    if st.max_force is not None:
        m &= F <= float(st.max_force)
    if seg == "approach" and np.any(m):
        # up to the maximum force (points after it, a dwell or the turn, are not indentation
        # at an increasing depth)
        idx = np.flatnonzero(m)
        imax = idx[np.argmax(F[idx])]
        m[imax + 1 :] = False
    return m, D[m], F[m], curve


def _linear(g, y, w, extra=None):
    """Weighted least squares y ~ E g (+ c extra) + b with E >= 0 (and the extra's
    coefficient >= 0 when given); (coefficients, chi2).

    The columns are scaled to unit norm before the solve: g [N/Pa] is ~1e-13 of the offset
    column, which ``lstsq``'s default singular-value cutoff (eps x rows) would otherwise
    take for rank deficiency (returning E ~ 0 at every contact where the indentation is
    shallow).
    """
    cols = [g, np.ones_like(g)] if extra is None else [g, extra, np.ones_like(g)]
    X = np.column_stack(cols) * w[:, None]
    norm = np.sqrt(np.einsum("ij,ij->j", X, X))
    norm[norm == 0] = 1.0
    Xs = X / norm
    yw = y * w
    coef, *_ = np.linalg.lstsq(Xs, yw, rcond=None)
    if coef[0] < 0 or (extra is not None and coef[1] < 0):
        keep = [len(cols) - 1] + ([1] if extra is not None and coef[1] >= 0 else [])
        if extra is not None and coef[0] >= 0:
            keep = [0, len(cols) - 1]
        sub, *_ = np.linalg.lstsq(Xs[:, keep], yw, rcond=None)
        coef = np.zeros(len(cols))
        coef[keep] = sub
    r = yw - Xs @ coef
    return coef / norm, float(r @ r)


def _dot(a, b) -> float:
    """sum(a * b) without BLAS (whose threads, woken for long vectors, cost more CPU time
    than the sum)."""
    return float(np.einsum("i,i->", a, b))


class _Profile:
    """The weighted chi-square of ``F ~ E g(z - D) + b`` profiled over the contact ``z``
    (E >= 0 and b by linear least squares at each z).

    Without adhesion the two-column least squares has a closed form (centred sums), so a
    whole grid of trial contacts is one array operation; the adhesive models (a third
    column, -2 pi R in contact, with its own sign constraint) go through :func:`_linear`
    point by point. ``count`` is the number of trial contacts evaluated.
    """

    def __init__(self, comp, sample, fixed, D, F, w):
        self.shape = "hertz" if comp in im.ADHESIVE_MODELS else comp
        self.adhesive = comp in im.ADHESIVE_MODELS
        self.sample = sample
        self.p1 = dict(fixed, youngs_modulus=1.0, work_of_adhesion=0.0)
        self.radius = fixed.get("radius")
        self.D, self.F, self.w = D, F, w
        self.W = w * w
        self.sW = float(np.sum(self.W))
        self.ybar = _dot(self.W, F) / self.sW
        self.Wyc = self.W * (F - self.ybar)
        self.syy = _dot(F - self.ybar, self.Wyc)
        self.count = 0

    def coefficients(self, z):
        """(E, b) (or (E, W, b)) at the contacts ``z`` (scalar or 1-d) and their chi2."""
        z = np.asarray(z, float)
        self.count += z.size
        if self.adhesive:
            out = [self._adhesive(float(zi)) for zi in np.atleast_1d(z)]
            coef = np.array([c for c, _ in out])
            chi = np.array([c for _, c in out])
            return (coef[0], float(chi[0])) if z.ndim == 0 else (coef, chi)
        zs = np.atleast_1d(z)
        if zs.size == 1:  # one contact: the residual itself (no cancellation)
            g = im.indentation_shape(self.shape, zs[0] - self.D, self.p1, self.sample)
            gbar = _dot(g, self.W) / self.sW
            gc = g - gbar
            sgg = _dot(gc * gc, self.W)
            sgy = _dot(g, self.Wyc)
            E = sgy / sgg if sgg > 0 and sgy > 0 else 0.0
            b = self.ybar - E * gbar
            r = (self.F - E * g - b) * self.w
            coef = np.array([E, b])
            chi = _dot(r, r)
            return (coef, chi) if z.ndim == 0 else (coef[None, :], np.array([chi]))
        # a grid: chi2 = Syy - E Sgy at the optimum, in blocks of rows (the temporaries
        # stay in the cache)
        E = np.zeros(zs.size)
        gbar = np.zeros(zs.size)
        sgy = np.zeros(zs.size)
        rows = max(1, _BLOCK // max(self.D.size, 1))
        for i in range(0, zs.size, rows):
            G = im.indentation_shape(
                self.shape, zs[i : i + rows, None] - self.D[None, :], self.p1, self.sample
            )
            gb = np.einsum("ij,j->i", G, self.W) / self.sW
            G -= gb[:, None]
            sgg = np.einsum("ij,ij,j->i", G, G, self.W)
            sy = np.einsum("ij,j->i", G, self.Wyc)
            with np.errstate(divide="ignore", invalid="ignore"):
                E[i : i + rows] = np.where((sgg > 0) & (sy > 0), sy / sgg, 0.0)
            gbar[i : i + rows] = gb
            sgy[i : i + rows] = sy
        b = self.ybar - E * gbar
        chi = self.syy - E * sgy
        return np.column_stack([E, b]), chi

    def _adhesive(self, z):
        depth = z - self.D
        g = im.indentation_shape(self.shape, depth, self.p1, self.sample)
        extra = np.where(depth >= 0, -2.0 * np.pi * self.radius, 0.0)
        return _linear(g, self.F, self.w, extra)

    def chi2(self, z):
        return self.coefficients(z)[1]


def _grid_minimum(prof, grid, stride=4):
    """(index, chi2) of the grid's best trial contact, coarse to fine.

    The chi-square is evaluated on every ``stride``-th point, then on the fine points
    between the neighbours of the two best coarse points: the fine grid's minimum unless
    a dip narrower than ``stride`` fine steps lies elsewhere below both (about a third of
    the evaluations of the whole grid).
    """
    coarse = np.arange(0, grid.size, stride)
    if coarse[-1] != grid.size - 1:
        coarse = np.append(coarse, grid.size - 1)
    _, chi_c = prof.coefficients(grid[coarse])
    fine = set()
    for kc in np.argsort(chi_c, kind="stable")[:2]:
        lo_i = coarse[max(kc - 1, 0)]
        hi_i = coarse[min(kc + 1, coarse.size - 1)]
        fine.update(range(lo_i + 1, hi_i))
    fine = np.array(sorted(fine - set(coarse.tolist())), int)
    idx, chi = coarse, chi_c
    if fine.size:
        _, chi_f = prof.coefficients(grid[fine])
        idx, chi = np.concatenate([coarse, fine]), np.concatenate([chi_c, chi_f])
    best = np.lexsort((idx, chi))[0]  # the lowest chi2, the first point on a tie
    return int(idx[best]), float(chi[best])


def _profile(comp, sample, fixed, D, F, w, lo, hi):
    """Start values (E, b, zero offset[, W]) from the chi-square profiled over the contact:
    the best point of a 97-point grid on [lo, hi] (:func:`_grid_minimum`), then a bounded
    scalar search between its neighbours (to 1e-4 of that bracket: the start and the weights computed from it do not
    need more); (values, trial contacts evaluated)."""
    from scipy.optimize import minimize_scalar

    prof = _Profile(comp, sample, fixed, D, F, w)
    grid = np.linspace(lo, hi, _GRID_POINTS)
    k, chi_k = _grid_minimum(prof, grid)
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(
        prof.chi2,
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-4 * (b - a) + 1e-15},
    )
    z = float(res.x) if res.fun <= chi_k else float(grid[k])
    coef, _ = prof.coefficients(z)
    out = {"youngs_modulus": float(coef[0]), "zero_offset": z, "baseline_offset": float(coef[-1])}
    if comp in im.ADHESIVE_MODELS:
        out["work_of_adhesion"] = float(coef[1])
    return out, prof.count


def _polish(comp, sample, fixed, D, F, w, start, step, lo, hi):
    """The start of the lmfit fit: the minimum of the chi-square profiled over the contact
    on every fitted point with the fit's weights ``w`` (1 / sigma), searched within
    ``step`` of the profile's contact (bounded to [lo, hi]); (values, trial contacts).

    The weights themselves come from the profile's start (they are not recomputed), so
    the fit is unchanged: only its starting point moves to (nearly) its optimum.
    """
    from scipy.optimize import minimize_scalar

    prof = _Profile(comp, sample, fixed, D, F, w)
    z0 = float(start["zero_offset"])
    a, b = max(lo, z0 - step), min(hi, z0 + step)
    res = minimize_scalar(
        prof.chi2, bounds=(a, b), method="bounded", options={"xatol": 1e-6 * (b - a)}
    )
    coef, chi = prof.coefficients(float(res.x))
    if not (coef[0] > 0 and chi <= prof.chi2(z0)):
        return start, prof.count
    return {
        "youngs_modulus": float(coef[0]),
        "zero_offset": float(res.x),
        "baseline_offset": float(coef[-1]),
    }, prof.count


def _stiffness(comp, sample, params, depth):
    """dF/d(depth) [N/m] of the model at ``depth`` (central differences)."""
    h = 1e-3 * max(float(np.max(np.abs(depth))), 1e-12)
    p = dict(params)
    fn = md.MODELS[comp].function
    opts = {} if comp == "jkr" else {"sample": sample}
    up = fn({"separation": -(depth + h)}, p, **opts)
    dn = fn({"separation": -(depth - h)}, p, **opts)
    return np.maximum((up - dn) / (2 * h), 0.0)


def _failed(fm, fixed, start, n, message, status, sigma=None):
    """A FitReport of a fit not made (named status), values at the start."""
    ests = {}
    for name in fm.param_names:
        v = fixed.get(name, start.get(name, np.nan))
        ests[name] = md.ParameterEstimate(
            name=name,
            unit=md.PARAMETERS[name].unit,
            value=float(v) if v is not None else np.nan,
            stderr=None,
            vary=name not in fixed,
        )
    return md.FitReport(
        params=MappingProxyType(ests),
        correlations=np.zeros((0, 0)),
        free=(),
        covariance=None,
        chisqr=np.nan,
        redchi=np.nan,
        ndata=int(n),
        nvarys=0,
        nfev=0,
        residual=np.zeros(0),
        status=status,
        success=False,
        message=message,
        sigma=sigma,
    )


def fit_indentation(
    prep,
    settings: IndentationSettings | None = None,
    *,
    values: Mapping[str, float] | None = None,
    free=(),
    where: str = "",
) -> IndentationFit:
    """Fit an indentation model to one segment of a preprocessed curve.

    Parameters
    ----------
    prep : PreparedCurve
        After the ``force``, ``split``, ``baseline`` and ``separation`` stages (the
        separation frame: the contact stage's estimate).
    settings : IndentationSettings, optional
        Default: the Hertz paraboloid on the approach, contact fitted.
    values : mapping, optional
        Parameter values in SI units: ``radius`` [m] (paraboloid, sphere, punch, jkr, dmt) or
        ``half_angle`` [rad] (cone, pyramid), ``poisson_ratio`` (default 0.5),
        ``sample_thickness`` [m] (with ``sample`` bonded / not_bonded); start values of the
        free ones (``youngs_modulus``, ``work_of_adhesion``) override the profile's.
    free : sequence of str
        Further parameters to free (e.g. ``poisson_ratio`` is held by default).
    where : str
        Where the values came from, for messages.

    Returns
    -------
    IndentationFit
        A failure is a status of its report (``too_few_points``, ``no_indentation``,
        ``failed``, ...), not an exception.

    Raises
    ------
    ConfigError
        A missing or impossible value (all missing ones named at once).
    """
    st = settings or IndentationSettings()
    values = dict(values or {})
    where = where or str(prep.curve.metadata.get("path", "indentation fit"))
    comp, extras = split_model(st.model)
    fixed = _values_for(comp, st.sample, values, where)
    fixed = {k: v for k, v in fixed.items() if k not in free}
    options = {} if comp == "jkr" else {comp: {"sample": st.sample}}
    fm = md.ForceModel((comp, "baseline") + tuple(e for e in extras if e != "baseline"), options)
    if prep.separation is None or prep.force is None:
        raise FitError(f"{where}: the indentation fit needs the force and separation stages")
    m, D, F, curve = _select(prep, st)
    seg = st.fitted_segment
    sigma0 = float(prep.baseline.noise(seg)) if prep.baseline is not None else math.nan
    if not (sigma0 > 0):
        sigma0 = float(np.std(np.diff(F)) / math.sqrt(2)) if F.size > 2 else 1.0
        sigma0 = sigma0 if sigma0 > 0 else 1e-12
    k_spring = float(prep.spring_constant or math.inf)
    arrays_curve = {
        "curve_separation": (curve[0], "m"),
        "curve_force": (curve[1], "N"),
    }
    c_pre = float(prep.contact.position) if prep.contact is not None else 0.0
    u_pre = float(prep.contact.uncertainty) if prep.contact is not None else math.nan

    def give_up(status, message, start=None, nprof=0):
        rep = _failed(fm, fixed, start or {}, D.size, message, status)
        return IndentationFit(
            report=rep,
            settings=st,
            contact_position=math.nan,
            contact_uncertainty=math.nan,
            max_indentation=math.nan,
            arrays=arrays_curve,
            notes=(),
            start=MappingProxyType(dict(start or {})),
            nfev_profile=nprof,
        )

    # the contact's search range: the fitted separations, the deepest point excluded
    n_in = int(np.count_nonzero(D < 0))
    n_out = int(np.count_nonzero(D >= 0))
    if D.size < 2 * MIN_POINTS:
        return give_up(
            "too_few_points",
            f"{D.size} points of the {seg} in the fit range (need {2 * MIN_POINTS}); widen "
            "fit_range / max_indentation / max_force",
        )
    thin = max(1, D.size // _PROFILE_POINTS)
    Dp, Fp = D[::thin], F[::thin]
    wp = np.full(Dp.size, 1.0 / sigma0)
    srt = np.sort(D)
    lo = float(srt[min(MIN_POINTS, srt.size - 1)])  # at least MIN_POINTS points indented
    hi = float(srt[-1])
    if st.contact == "fixed":
        z0 = 0.0
        start = {}
    else:
        start, nprof = _profile(comp, st.sample, fixed, Dp, Fp, wp, lo, hi)
        if st.weighting == "effective_variance" and math.isfinite(k_spring):
            kk = _stiffness(comp, st.sample, {**fixed, **start}, start["zero_offset"] - Dp)
            wp = 1.0 / (sigma0 * (1.0 + kk / k_spring))
            span = 0.1 * (hi - lo)
            z = start["zero_offset"]
            start, n2 = _profile(
                comp, st.sample, fixed, Dp, Fp, wp, max(lo, z - span), min(hi, z + span)
            )
            nprof += n2
        z0 = start["zero_offset"]
    if st.contact == "fixed":
        # E and b at the held contact by linear least squares
        p1 = dict(fixed, youngs_modulus=1.0)
        shape = "hertz" if comp in im.ADHESIVE_MODELS else comp
        g = im.indentation_shape(shape, -Dp, p1, st.sample)
        coef, _ = _linear(g, Fp, wp)
        start = {"youngs_modulus": float(coef[0]), "zero_offset": 0.0, "baseline_offset": coef[-1]}
        if comp in im.ADHESIVE_MODELS:
            start["work_of_adhesion"] = 0.0
        nprof = 1
    n_in = int(np.count_nonzero(D < z0))
    n_out = D.size - n_in
    if n_in < MIN_POINTS or n_out < MIN_POINTS:
        return give_up(
            "too_few_points",
            f"{n_in} points indented and {n_out} out of contact at the start contact "
            f"(need {MIN_POINTS} of each); the segment does not show a contact the fit range "
            "covers",
            start,
            nprof,
        )
    rise = 0.0
    if start["youngs_modulus"] > 0:  # the start model's force at the deepest point
        shape = "hertz" if comp in im.ADHESIVE_MODELS else comp
        g = im.indentation_shape(
            shape,
            np.atleast_1d(start["zero_offset"] - np.min(D)),
            dict(fixed, youngs_modulus=1.0),
            st.sample,
        )
        rise = float(start["youngs_modulus"] * g[0])
    if not rise > 3.0 * sigma0:
        return give_up(
            "no_indentation",
            f"the force does not rise after any contact in the fit range as the {comp} model "
            f"does (the best start model rises by {rise:.3g} N at the deepest point, "
            f"below 3 x the noise {sigma0:.3g} N)",
            start,
            nprof,
        )
    for n in ("youngs_modulus", "work_of_adhesion"):
        if n in values and n in fm.param_names:
            start[n] = md.check_parameter(n, values[n], where)
    if comp == "jkr":
        start["work_of_adhesion"] = max(float(start.get("work_of_adhesion", 0.0)), 1e-6)
    # weights at the start model
    sig = np.full(D.size, sigma0)
    if st.weighting == "effective_variance" and math.isfinite(k_spring):
        kk = _stiffness(comp, st.sample, {**fixed, **start}, start["zero_offset"] - D)
        sig = sigma0 * (1.0 + kk / k_spring)
    E0 = float(start["youngs_modulus"])
    bounds = {
        "youngs_modulus": (
            max(E0 * 1e-3, md.PARAMETERS["youngs_modulus"].minimum * 0 + 1e-3),
            E0 * 1e3,
        ),
        "zero_offset": (lo, hi),
    }
    if "work_of_adhesion" in fm.param_names:
        w0 = float(start.get("work_of_adhesion", 0.0))
        bounds["work_of_adhesion"] = (0.0, max(10 * w0, 1e-3))
    fx = dict(fixed)
    if st.contact == "fixed":
        fx["zero_offset"] = 0.0
        bounds.pop("zero_offset")
    vals = {k: v for k, v in start.items() if k in fm.param_names and k not in fx}
    if (
        st.contact == "fit"
        and comp not in im.ADHESIVE_MODELS
        and set(fm.param_names) - set(fixed) == {"youngs_modulus", "zero_offset", "baseline_offset"}
        and "youngs_modulus" not in values
    ):
        # lmfit's objective is the profile's on all points with the weights 1 / sig: its
        # minimum, near the start, is where lmfit starts (it then needs a few evaluations)
        step = (hi - lo) / 96 * (0.2 if st.weighting == "effective_variance" else 1.0)
        vals, n3 = _polish(comp, st.sample, fixed, D, F, 1.0 / sig, vals, step, lo, hi)
        nprof += n3
    report = _fit(fm, F, D, vals, fx, free, bounds, sig, st.max_nfev)
    notes = []
    zfit = float(report.value("zero_offset"))
    zerr = report.stderr("zero_offset")
    contact = c_pre + zfit
    cerr = float(zerr) if zerr is not None else (u_pre if st.contact == "fixed" else math.nan)
    depth = zfit - D
    dmax = float(np.max(depth)) if depth.size else math.nan
    geom = im.GEOMETRY_OF[comp]
    if geom == "paraboloid" and "radius" in fixed and dmax > 0.1 * fixed["radius"]:
        notes.append(
            f"the deepest indentation is {dmax / fixed['radius']:.2g} x the radius: a sphere "
            "differs from its paraboloid by more than 1 % there (model sneddon_sphere is exact)"
        )
    if st.sample != "half_space":
        shape = fixed.get(im._shape_name(comp))
        chi = float(np.max(cm.bottom_effect_ratio(geom, depth, fixed["sample_thickness"], shape)))
        if chi > cm.BOTTOM_EFFECT_MAX_CHI:
            notes.append(
                f"the bottom-effect ratio reaches {chi:.2g} > {cm.BOTTOM_EFFECT_MAX_CHI:g}: "
                "beyond the range of its expansion; fit a shallower max_indentation"
            )
    pvals = {n: p.value for n, p in report.params.items()}
    with np.errstate(all="ignore"):
        model = (
            fm.evaluate({"separation": D}, pvals)
            if np.all(np.isfinite(list(pvals.values())))
            else np.full(D.size, np.nan)
        )
    arrays = {
        "separation": (D, "m"),
        "indentation": (depth, "m"),
        "force": (F, "N"),
        "model_force": (model, "N"),
        **arrays_curve,
    }
    from ..io.results import residual_arrays

    arrays.update(
        residual_arrays(
            F,
            model,
            sig,
            "N",
            data_name="force",
            model_name="model_force",
            sigma_source=(
                "baseline white noise x (1 + model stiffness / spring constant)"
                if st.weighting == "effective_variance"
                else "baseline white noise"
            ),
        )
    )
    return IndentationFit(
        report=report,
        settings=st,
        contact_position=contact,
        contact_uncertainty=cerr,
        max_indentation=dmax,
        arrays=MappingProxyType(arrays),
        notes=tuple(notes),
        start=MappingProxyType({k: float(v) for k, v in start.items()}),
        nfev_profile=nprof,
    )


def _fit(fm, F, D, vals, fixed, free, bounds, sigma, max_nfev):
    return fm.fit(
        F,
        {"separation": D},
        values=vals,
        fixed=fixed,
        free=[n for n in free if n in fm.param_names],
        bounds=bounds,
        sigma=sigma,
        max_nfev=max_nfev,
    )
