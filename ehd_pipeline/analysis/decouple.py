r"""Decoupling hydrodynamic from conservative forces: a global fit over several velocities.

Curves measured at several approach (and retract) velocities are fitted
together with one :class:`~ehd_pipeline.analysis.models.ForceModel`

.. math:: F_{ij} = F_h(D_{ij}, \dot D_{ij}; \mu, R, b) + F_{drag}(\dot h_{ij}; c_i)
          + F_s(D_{ij}; A, \lambda, \psi_1, \psi_2) + B_i ,

where ``i`` is the curve and ``j`` the point, ``D = separation - zero_offset``.
The conservative force ``F_s`` (DLVO) and the slip length are **shared** by
all curves; the hydrodynamic term scales with each point's *measured* sphere
velocity; the drag coefficient ``c_i`` and the baseline offset ``B_i`` are
**per curve** (parameters ``drag_coefficient__i``, ``baseline_offset__i``;
which ones are per curve is an argument). Approach and retract of one curve
share its ``c_i`` and ``B_i`` -- with the approach alone, a constant drag and a
constant offset cannot be told apart, and the fit says so
(``status="singular_covariance"``).

The residual of each point is (data - model)/sigma with sigma the baseline
noise of its curve and segment (from the ``baseline`` stage); the
covariance is scaled by the reduced chi-square (lmfit's default), so the
standard errors stay honest when the noise estimate is off by a constant
factor.

Model-free cross-check
----------------------
If the force is ``F = F_s(D) + \dot D\,H(D)`` (hydrodynamics linear in the
velocity), two segments ``a``, ``b`` at the same separation give
:math:`F_s = (\dot D_b G_a - \dot D_a G_b)/(\dot D_b - \dot D_a)` (the
extrapolation to zero velocity, in which ``F_s`` is the only thing that does
not cancel), with :math:`G = F - F_{drag} - B` (the fitted per-curve nuisance
terms removed). It is evaluated on log-spaced separation bins (bin means of
``G`` and of the velocity) and compared with the *same* combination of the
global fit's ``F_s`` on the same points, giving z-scores, a chi-square and its
p-value (:class:`CrossCheck`). The default pair is the one with the smallest
noise amplification :math:`\sqrt{v_a^2+v_b^2}/|v_a-v_b|` (an approach and a
retract at the same speed give 0.71).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import lmfit
import numpy as np
from scipy import stats

from ..errors import ConfigError, FitError
from .models import (
    MODELS,
    PARAMETERS,
    FitReport,
    ForceModel,
    ParameterEstimate,
    default_max_nfev,
    fit_residual,
    scale_of,
)
from .stages import PreparedCurve

__all__ = [
    "CurveComponents",
    "ConservativeForce",
    "CrossCheck",
    "DecouplingResult",
    "fit_global",
    "cross_check",
    "default_max_nfev",
]

SEP = "__"


@dataclass(frozen=True, eq=False)
class CurveComponents:
    """One fitted segment of one curve, on its own separation axis (SI units).

    Attributes
    ----------
    curve : int
        Index of the curve in the input list.
    segment : str
        "approach" or "retract".
    separation, velocity, piezo_velocity, force : ndarray
        The fitted points: D of the data [m], dD/dt and dh/dt [m/s], force [N].
    sigma : float
        Noise used for the weights [N].
    total, hydrodynamic, drag, conservative, baseline : ndarray
        The model and its parts [N] (``total`` is their sum).
    residual : ndarray
        force - total [N].
    """

    curve: int
    segment: str
    separation: np.ndarray
    velocity: np.ndarray
    piezo_velocity: np.ndarray
    force: np.ndarray
    sigma: float
    total: np.ndarray
    hydrodynamic: np.ndarray
    drag: np.ndarray
    conservative: np.ndarray
    baseline: np.ndarray
    residual: np.ndarray

    @property
    def mean_velocity(self) -> float:
        return float(np.median(self.velocity))


@dataclass(frozen=True, eq=False)
class ConservativeForce:
    """The velocity-independent force F_s on the data's separation axis.

    Attributes
    ----------
    separation : ndarray  [m] (the data's axis: F_s is evaluated at separation - zero_offset)
    force : ndarray  [N]
    stderr : ndarray  one-standard-error band [N] from the covariance (NaN when unavailable)
    """

    separation: np.ndarray
    force: np.ndarray
    stderr: np.ndarray


@dataclass(frozen=True, eq=False)
class CrossCheck:
    """Model-free F_s (zero-velocity extrapolation of two segments) vs the global fit.

    Attributes
    ----------
    pair : tuple
        ((curve, segment), (curve, segment)) used.
    velocities : tuple of float
        Median sphere velocities of the two segments [m/s].
    separation : ndarray
        Bin mean separations [m].
    force_model_free, stderr_model_free : ndarray
        The model-free F_s per bin and its standard error from the noise [N].
    force_fit, stderr_fit : ndarray
        The same combination of the global fit's F_s, and its band [N].
    z : ndarray
        (model-free - fit) / combined error.
    chi2, p_value : float
    ndof : int
    agrees : bool
        p_value > 0.001.
    message : str
    """

    pair: tuple
    velocities: tuple
    separation: np.ndarray
    force_model_free: np.ndarray
    stderr_model_free: np.ndarray
    force_fit: np.ndarray
    stderr_fit: np.ndarray
    z: np.ndarray
    chi2: float
    ndof: int
    p_value: float
    agrees: bool
    message: str

    def to_dict(self) -> dict:
        return {
            "pair": [list(p) for p in self.pair],
            "velocities": list(self.velocities),
            "chi2": self.chi2,
            "ndof": self.ndof,
            "p_value": self.p_value,
            "max_abs_z": float(np.max(np.abs(self.z))) if self.z.size else None,
            "agrees": self.agrees,
            "message": self.message,
        }


@dataclass(frozen=True, eq=False)
class DecouplingResult:
    """Result of :func:`fit_global`.

    Attributes
    ----------
    report : FitReport
        Parameters (shared under canonical names, per curve as ``name__i``) with
        standard errors, correlations, chi-square, residuals, status and message.
    model : str
        The component names, e.g. "drainage+drag+dlvo+baseline".
    curves : tuple of CurveComponents
    conservative : ConservativeForce
    cross_check : CrossCheck or None
    per_curve : tuple of str
        Canonical names of the per-curve parameters.
    n_curves : int
    pipeline_hashes : tuple of str
        The preprocessing hash of each input curve.
    """

    report: FitReport
    model: str
    curves: tuple
    conservative: ConservativeForce
    cross_check: CrossCheck | None
    per_curve: tuple
    n_curves: int
    pipeline_hashes: tuple
    notes: tuple = field(default=())

    @property
    def status(self) -> str:
        return self.report.status

    @property
    def success(self) -> bool:
        return self.report.success

    @property
    def message(self) -> str:
        return self.report.message

    @property
    def params(self) -> Mapping[str, ParameterEstimate]:
        return self.report.params

    def curve_params(self, i: int) -> dict[str, ParameterEstimate]:
        """The per-curve parameters of curve ``i`` under their canonical names."""
        return {n: self.report.params[f"{n}{SEP}{i}"] for n in self.per_curve}

    def to_dict(self) -> dict:
        """JSON-ready summary: parameters under canonical names with value and stderr."""
        return {
            "model": self.model,
            "params": {n: p.to_dict() for n, p in self.report.params.items()},
            "chisqr": self.report.chisqr,
            "redchi": self.report.redchi,
            "ndata": self.report.ndata,
            "nvarys": self.report.nvarys,
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "pipeline_hashes": list(self.pipeline_hashes),
            "cross_check": None if self.cross_check is None else self.cross_check.to_dict(),
        }


@dataclass
class _Block:
    curve: int
    segment: str
    inputs: dict
    force: np.ndarray
    sigma: float
    sigma_velocity: float = 0.0
    unit_velocity: dict | None = None
    spring_constant: float = 1.0
    shifted: dict | None = None

    def weights(self, dfdv=None, dfdd=None):
        """Per-point sigma [N] of the residual from white deflection noise (effective variance).

        The deflection noise e enters the force (k e), the separation (e) and
        the velocity (through the derivative filter, sigma_v): the residual
        carries sigma_F^2 (1 - F'/k)^2 + (dF/dv sigma_v)^2, with F' = dF/dD of
        the model (the two separation terms are the same noise, so they add
        coherently; the filtered velocity noise is independent of the point's own
        noise for an antisymmetric derivative kernel).
        """
        if dfdv is None and dfdd is None:
            return self.sigma
        var = (self.sigma * (1.0 - (0.0 if dfdd is None else dfdd) / self.spring_constant)) ** 2
        if dfdv is not None:
            var = var + (dfdv * self.sigma_velocity) ** 2
        return np.sqrt(var)


def _velocity_noise(prep: PreparedCurve, sigma_force: float) -> float:
    """Standard deviation [m/s] of the measured dD/dt from white deflection noise.

    The Savitzky-Golay derivative is a linear filter with coefficients c_j, so
    white deflection noise sigma_F/k gives sigma_v = (sigma_F/k) ||c||.
    """
    from scipy.signal import savgol_coeffs

    info = prep.info["velocity"]
    dt = float(np.median(np.diff(prep.time)))
    if not dt > 0:
        return 0.0
    c = savgol_coeffs(int(info["window"]), int(info["polyorder"]), deriv=1, delta=dt)
    return float(sigma_force / prep.spring_constant * np.sqrt(np.sum(c**2)))


def _near_turn(mask, segment, n):
    """Mask without the n points of ``segment`` next to the turning point."""
    idx = np.flatnonzero(mask)
    out = mask.copy()
    if n > 0 and idx.size:
        out[idx[-n:] if segment == "approach" else idx[:n]] = False
    return out


#: Separation [m] below which a point with a large force or a hard-contact slope is taken
#: as in contact (adhesive contact on the retract sits at 0.001-0.5 nm, not at <= 0).
HARD_CONTACT_GAP = 0.5e-9


def hard_contact(mask, separation, height, tip, force, sigma_force, gap=HARD_CONTACT_GAP):
    """Points of a segment in hard contact although their separation is (just) positive.

    A point is in contact when its separation is below ``gap`` [m] and either
    its |force| exceeds 5 x ``sigma_force`` [N] (adhesion pulling on the retract,
    load on the approach) or the tip does not move with the base (hard-contact
    slope: |d tip / d height| < 0.2 over the point's neighbours; out of contact
    it is ~1). Points at separation <= 0 are always in contact.

    Returns
    -------
    ndarray of bool
        Full length, True where in contact (within ``mask`` only).
    """
    out = np.zeros(np.shape(mask), bool)
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return out
    sep = np.asarray(separation, float)[idx]
    near = sep < gap
    big = np.abs(np.asarray(force, float)[idx]) > 5.0 * sigma_force
    slope = np.ones(idx.size)
    for run in np.split(np.arange(idx.size), np.flatnonzero(np.diff(idx) > 1) + 1):
        if run.size < 3:
            continue
        h = np.asarray(height, float)[idx[run]]
        x = np.asarray(tip, float)[idx[run]]
        # least-squares slope of tip against height over 9 neighbours (noise-robust)
        w = min(9, run.size if run.size % 2 else run.size - 1)
        k = np.ones(w) / w

        def mean(y):
            return np.convolve(np.pad(y, w // 2, mode="edge"), k, mode="valid")

        mh, mx = mean(h), mean(x)
        var = mean(h * h) - mh * mh
        with np.errstate(invalid="ignore", divide="ignore"):
            slope[run] = np.where(var > 0, (mean(h * x) - mh * mx) / var, 1.0)
    out[idx] = (sep <= 0) | (near & (big | (np.abs(slope) < 0.2)))
    return out


def _near_contact(mask, separation, tip, n, polyorder, sigma_tip, contact=None):
    """Mask without the points of a segment within n samples of a contact or a jump.

    Points at separation <= 0 (in contact), and those of ``contact`` (full-length
    bool, :func:`hard_contact`), are not fitted. The sphere jumps in
    (attraction) and snaps out (adhesion) faster than the velocity filter can
    follow, so the filtered dD/dt of the points whose filter window reaches a
    contact point or a jump is biased (a mid-snap-out point came out 20
    standard errors off). A jump is where the tip position departs from its
    local polynomial (the filter's own: ``n`` points, degree ``polyorder``)
    by more than 5 times what white noise gives: ``sigma_tip`` [m] (the deflection
    noise), or the robust scatter of the tip about that polynomial where it is larger.
    """
    from scipy.signal import savgol_coeffs, savgol_filter

    idx = np.flatnonzero(mask)
    out = mask.copy()
    if n <= 0 or idx.size == 0:
        return out
    bad = separation[idx] <= 0
    if contact is not None:
        bad |= np.asarray(contact, bool)[idx]
    w = n if n % 2 else n - 1
    if sigma_tip > 0 and polyorder < w <= idx.size:
        c0 = savgol_coeffs(w, polyorder)[w // 2]
        gain = np.sqrt(max(1.0 - c0, 1e-12))  # residual std / white-noise std
        runs = [
            r
            for r in np.split(np.arange(idx.size), np.flatnonzero(np.diff(idx) > 1) + 1)
            if r.size >= w
        ]
        resid = {
            k: tip[idx[r]] - savgol_filter(tip[idx[r]], w, polyorder, mode="interp")
            for k, r in enumerate(runs)
        }
        if resid:
            # the tip's own white scatter: a measured (sensor) height adds its noise to the
            # deflection's, so sigma_tip (from the force baseline) can be far too small
            # (Asylum SiN file: 10x, and every point looked like a jump); the robust scale
            # (MAD) of the residuals is not moved by a few jump points
            allr = np.concatenate(list(resid.values()))
            mad = 1.4826 * float(np.median(np.abs(allr - np.median(allr))))
            sigma_tip = max(sigma_tip, mad / gain)
        for k, run in enumerate(runs):
            bad[run] |= np.abs(resid[k]) > 5.0 * sigma_tip * gain
    if bad.any():
        near = np.convolve(bad.astype(float), np.ones(2 * n + 1), mode="same") > 0.5
        out[idx[near]] = False
    return out


def _blocks(
    curves, segments, fit_range, exclude_turning, velocity_noise, contact_gap=HARD_CONTACT_GAP
):
    lo, hi = fit_range
    blocks = []
    emptied = []  # why each (curve, segment) kept no point, for the error below
    for i, prep in enumerate(curves):
        if not isinstance(prep, PreparedCurve):
            raise FitError(
                f"curve {i}: expected a PreparedCurve (run the preprocessing "
                f"stages first), got {type(prep).__name__}"
            )
        missing = [s for s in ("baseline", "velocity", "separation") if s not in prep.done]
        if missing:
            raise FitError(
                f"{prep.source}: the global fit needs the stage(s) "
                f"{', '.join(missing)} (run them in the pipeline)"
            )
        n_turn = int(prep.info["velocity"]["window"]) if exclude_turning else 0
        tip = prep.tip_position
        for seg in segments:
            sigma_tip = prep.baseline.noise(seg) / prep.spring_constant
            contact = hard_contact(
                prep.mask(seg),
                prep.separation,
                prep.height,
                tip,
                prep.force - prep.baseline.kept_offset(seg),
                prep.baseline.noise(seg),
                contact_gap,
            )
            m = (
                _near_turn(prep.mask(seg), seg, n_turn)
                & (prep.separation > 0)
                & ~contact
                & _near_contact(
                    prep.mask(seg),
                    prep.separation,
                    tip,
                    n_turn,
                    int(prep.info["velocity"]["polyorder"]),
                    sigma_tip,
                    contact,
                )
            )
            usable = np.count_nonzero(m)
            if lo is not None:
                m &= prep.separation >= lo
            if hi is not None:
                m &= prep.separation <= hi
            if np.count_nonzero(m) == 0:
                seg_mask = prep.mask(seg)
                d = prep.separation[seg_mask & (prep.separation > 0)]
                span = (
                    f"separations {d.min():.3g}-{d.max():.3g} m out of contact"
                    if d.size
                    else "no positive separation"
                )
                emptied.append(
                    f"{prep.source} {seg}: {np.count_nonzero(seg_mask)} points, {usable} out "
                    f"of contact and away from the turn, {span}"
                )
                continue
            inputs = {
                "separation": prep.separation[m],
                "velocity": prep.velocity[m],
                "piezo_velocity": prep.piezo_velocity[m],
            }
            sigma = prep.baseline.noise(seg)
            sv = _velocity_noise(prep, sigma) if velocity_noise else 0.0
            unit = dict(inputs, velocity=np.ones(np.count_nonzero(m)))
            step = 1e-3 * np.maximum(inputs["separation"], 1e-10)
            shifted = dict(inputs, separation=inputs["separation"] + step)
            blocks.append(
                _Block(
                    i,
                    seg,
                    inputs,
                    np.asarray(prep.force[m], float),
                    sigma,
                    sv,
                    unit,
                    prep.spring_constant,
                    {"inputs": shifted, "step": step},
                )
            )
    if not blocks:
        rng = f"[{'-inf' if lo is None else f'{lo:.3g}'}, {'inf' if hi is None else f'{hi:.3g}'}] m"
        raise FitError(
            f"no data points in the fit range {rng} on the chosen segments ("
            + "; ".join(emptied or ["no segment chosen"])
            + "); widen the fit range (fit_range, --fit-range MIN:MAX), choose other "
            "segments (--segment), or check the contact point and the approach/retract split"
        )
    return blocks


def _radius(curves, fixed):
    if fixed.get("radius") is not None:
        return fixed
    radii = {c.curve.metadata.get("probe_radius") for c in curves}
    if None in radii or len(radii) != 1:
        raise FitError(
            "the global fit needs the probe radius: give fixed={'radius': R} [m] "
            f"(the curves' probe_radius metadata are {sorted(map(str, radii))})"
        )
    return {**fixed, "radius": radii.pop()}


def fit_global(
    curves: Sequence[PreparedCurve],
    *,
    hydrodynamic: str = "drainage",
    drag: str | None = "drag",
    conservative: str | None = "dlvo",
    options: Mapping[str, Mapping] | None = None,
    fixed: Mapping[str, float] | None = None,
    free: Sequence[str] = (),
    values: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple] | None = None,
    ties: Mapping[str, str] | None = None,
    per_curve: Sequence[str] | None = None,
    tilt: bool = True,
    segments: Sequence[str] = ("approach", "retract"),
    fit_range: tuple = (None, None),
    exclude_turning: bool = True,
    velocity_noise: bool = True,
    grid=None,
    check: bool = True,
    check_pair=None,
    check_bins: int = 25,
    max_nfev: int | None = None,
    max_time: float | None = None,
    contact_gap: float = HARD_CONTACT_GAP,
) -> DecouplingResult:
    """Global fit of curves at several velocities (see the module docstring).

    Parameters
    ----------
    curves : sequence of PreparedCurve
        Preprocessed curves (stages up to ``separation`` and ``velocity``).
    hydrodynamic, drag, conservative : str or None
        Registered components (``None`` leaves a term out); a constant
        ``baseline`` component is always added.
    options : mapping
        Component options, e.g. ``{"dlvo": {"model": "constant_charge"}}``.
    fixed, free, values, bounds, ties
        As :meth:`ForceModel.make_params` (canonical names). ``radius`` defaults
        to the curves' ``probe_radius`` metadata. Note that at separations of a
        few Debye lengths the double layer is ~ psi_1 psi_2 exp(-(D - zero_offset)/lambda):
        a free zero offset and free potentials are then (nearly) degenerate, and
        the status says so -- fix the zero offset (contact stage) or a potential.
    per_curve : sequence of str, optional
        Parameters fitted per curve (default the drag coefficient, when the
        model has a ``drag`` term, and the baseline offset); fixed ones stay
        shared.
    tilt : bool
        Add a per-curve residual baseline slope (component ``tilt``): the tilt
        the ``baseline`` stage subtracted was estimated from noisy far-field
        data, and fitting it again here propagates that uncertainty.
    segments : sequence of str
        Segments fitted.
    fit_range : (min, max)
        Separation range [m] of the fitted points (``None``: no limit; points
        at separation <= 0 are never fitted).
    velocity_noise : bool
        Weight each point by the effective variance of its residual,
        sqrt(sigma_F^2 (1 - F'/k)^2 + (dF_h/dv sigma_v)^2): the deflection noise
        is also in the separation (F' = dF/dD of the model) and, through the
        derivative filter (sigma_v from its coefficients), in the measured
        velocity; both matter close to the wall. False: plain sigma_F weights.
    exclude_turning : bool
        Leave out the ``window`` points (of the ``velocity`` stage) of each
        segment next to the turning point and next to any point in contact
        (separation <= 0): the sphere velocity reverses there, or the sphere
        jumps in or snaps out, faster than the velocity filter can follow, so
        the measured dD/dt is biased.
    grid : array_like, optional
        Separations [m] for the conservative force; default 200 log-spaced
        points over the fitted range.
    check, check_pair, check_bins
        The model-free cross-check, its pair ``((i, seg), (j, seg))`` and number of bins.
    contact_gap : float
        Per segment, points below this separation [m] with a large force or a
        hard-contact slope are in contact and left out with their filter window
        (:func:`hard_contact`): adhesive contact on the retract sits at 0.001-0.5
        nm with -7 to +17 nN and would otherwise be fitted as drainage (and set
        the zero offset's bound).
    max_nfev, max_time : int, float, optional
        Caps on residual evaluations and wall time [s] (status ``stopped_at_cap``).
        ``max_nfev`` defaults to :func:`~.models.default_max_nfev` of the free parameters
        (a model that cannot describe the data otherwise wanders for 10^5
        evaluations: an Asylum adhesion curve ran > 9 min).

    Returns
    -------
    DecouplingResult
        Its ``status`` and ``message`` say when the fit did not converge, a
        parameter ended on a bound or the covariance is singular.
    """
    for i, prep in enumerate(curves):
        if not isinstance(prep, PreparedCurve):
            raise FitError(
                f"curve {i}: expected a PreparedCurve (run the preprocessing "
                f"stages first), got {type(prep).__name__}"
            )
    fixed = _radius(curves, dict(fixed or {}))
    names = [c for c in (hydrodynamic, drag, conservative) if c is not None] + ["baseline"]
    if per_curve is None:
        per_curve = (
            ("baseline_offset",) if drag is None else ("drag_coefficient", "baseline_offset")
        )
    if tilt:
        names.append("tilt")
        if "baseline_slope" not in per_curve and "baseline_slope" not in (fixed or {}):
            per_curve = tuple(per_curve) + ("baseline_slope",)
    model = ForceModel(names, options)
    per_curve = tuple(per_curve)
    bad = [n for n in per_curve if n not in model.param_names]
    if bad:
        raise ConfigError(
            f"per-curve parameter(s) {bad} are not in the model {model.name} "
            f"({', '.join(model.param_names)})"
        )
    blocks = _blocks(
        curves, tuple(segments), fit_range, exclude_turning, velocity_noise, contact_gap
    )
    hyd_names = [c for c in model.components if MODELS[c].kind == "hydrodynamic"]
    hyd_model = (
        ForceModel(hyd_names, {c: model.options[c] for c in hyd_names})
        if hyd_names and velocity_noise
        else None
    )
    n_curves = len(curves)
    base = model.make_params(values, fixed=fixed, free=free, bounds=bounds, ties=ties)
    if base["zero_offset"].vary:
        min_sep = min(float(b.inputs["separation"].min()) for b in blocks)
        if base["zero_offset"].max >= min_sep:
            sc = scale_of("zero_offset")
            base["zero_offset"].set(max=0.999 * min_sep / sc)
            base["zero_offset"].set(value=min(base["zero_offset"].value, 0.5 * min_sep / sc))
    per_curve = tuple(n for n in per_curve if base[n].vary)
    params = lmfit.Parameters()
    for n, p in base.items():
        if n in per_curve:
            continue
        params.add(n, value=p.value, vary=p.vary, min=p.min, max=p.max)
    for n, p in base.items():
        if n in per_curve:
            for i in range(n_curves):
                start = p.value
                if n == "drag_coefficient":
                    est = curves[i].baseline.drag_coefficient
                    est = None if est is None else est / scale_of(n)
                    if est is not None and p.min < est < p.max:
                        start = est
                params.add(f"{n}{SEP}{i}", value=start, vary=True, min=p.min, max=p.max)
    for n, expr in (ties or {}).items():
        params[n].set(expr=expr)
    used = {b.curve for b in blocks}
    for n in per_curve:
        for i in range(n_curves):
            if i not in used:
                params[f"{n}{SEP}{i}"].set(vary=False)

    def values_for(pars: Mapping[str, float], i: int) -> dict:
        out = {n: pars[n] for n in model.param_names if n not in per_curve}
        for n in per_curve:
            out[n] = pars[f"{n}{SEP}{i}"]
        return out

    scales = {n: scale_of(n) for n in params}

    def dfdv(b, vals):
        if hyd_model is None:
            return None
        return hyd_model.evaluate(b.unit_velocity, {n: vals[n] for n in hyd_model.param_names})

    def residual(pars):
        v = {n: val * scales[n] for n, val in pars.valuesdict().items()}
        out = []
        for b in blocks:
            vals = values_for(v, b.curve)
            f = model.evaluate(b.inputs, vals)
            if velocity_noise:
                dfdd = (model.evaluate(b.shifted["inputs"], vals) - f) / b.shifted["step"]
                w = b.weights(dfdv(b, vals), dfdd)
            else:
                w = b.sigma
            out.append((b.force - f) / w)
        return np.concatenate(out)

    units = {n: PARAMETERS[n.split(SEP)[0]].unit for n in params}
    sigmas = np.concatenate([np.full(b.force.size, b.sigma) for b in blocks])
    definition = (
        "(data - model) / w, w = sqrt(sigma^2 (1 - dF/dD / k)^2 + (dF/dv sigma_v)^2) "
        "(effective variance; sigma = baseline noise of the curve's segment)"
        if velocity_noise
        else "(data - model) / sigma (baseline noise of the curve's segment)"
    )
    report = fit_residual(
        residual,
        params,
        units,
        scales,
        ndata=sum(b.force.size for b in blocks),
        sigma=sigmas,
        max_nfev=max_nfev,
        max_time=max_time,
        residual_definition=definition,
        failure_prefix="global ",
    )
    res = report.lmfit_result  # the lmfit result (None: the residual raised)
    final = {n: p.value for n, p in report.params.items()}
    kinds = {c: MODELS[c].kind for c in model.components}
    comps = []
    for b in blocks:
        parts = model.evaluate(b.inputs, values_for(final, b.curve), by_component=True)

        def kind_sum(kind, parts=parts, b=b):
            arrs = [parts[c] for c, k in kinds.items() if k == kind]
            return np.sum(arrs, axis=0) if arrs else np.zeros(b.force.size)

        comps.append(
            CurveComponents(
                b.curve,
                b.segment,
                b.inputs["separation"],
                b.inputs["velocity"],
                b.inputs["piezo_velocity"],
                b.force,
                b.sigma,
                parts["total"],
                kind_sum("hydrodynamic"),
                kind_sum("drag"),
                kind_sum("conservative"),
                kind_sum("baseline"),
                b.force - parts["total"],
            )
        )
    if grid is None:
        smin = min(float(c.separation.min()) for c in comps)
        smax = max(float(c.separation.max()) for c in comps)
        grid = np.geomspace(smin, smax, 200)
    grid = np.asarray(grid, float)
    cons_model = (
        ForceModel(
            [c for c in model.components if kinds[c] == "conservative"],
            {c: model.options[c] for c in model.components if kinds[c] == "conservative"},
        )
        if conservative
        else None
    )
    conservative_force = _conservative(cons_model, res, report, grid)
    check_result = None
    notes = []
    if check and conservative is not None and res is not None:
        try:
            check_result = cross_check(comps, cons_model, res, report, check_pair, check_bins)
        except FitError as exc:
            notes.append(f"cross-check not done: {exc}")
    return DecouplingResult(
        report,
        model.name,
        tuple(comps),
        conservative_force,
        check_result,
        per_curve,
        n_curves,
        tuple(c.pipeline_hash for c in curves),
        tuple(notes),
    )


def _si_values(params) -> dict:
    """Shared parameter values in SI from (scaled) lmfit Parameters."""
    return {n: p.value * scale_of(n) for n, p in params.items() if SEP not in n}


def _fs(cons_model, si_values, separation):
    return cons_model.evaluate(
        {"separation": separation}, {n: si_values[n] for n in cons_model.param_names}
    )


def _band(cons_model, res, report, separation):
    """Standard error of F_s(separation) from the covariance (central differences)."""
    nan = np.full(np.shape(separation), np.nan)
    if res is None or report.covariance is None or report.status == "singular_covariance":
        return nan
    free = list(report.free)
    cov = report.covariance  # SI
    J = np.zeros((np.size(separation), len(free)))
    for k, name in enumerate(free):
        if SEP in name:  # per-curve nuisance parameters do not enter F_s
            continue
        sc = scale_of(name)
        sd = np.sqrt(cov[k, k]) / sc
        if not (np.isfinite(sd) and sd > 0):
            return nan
        vals = []
        for sign in (+1, -1):
            pars = res.params.copy()
            pars[name].set(value=res.params[name].value + sign * 1e-3 * sd)
            pars.update_constraints()
            vals.append((pars[name].value * sc, _fs(cons_model, _si_values(pars), separation)))
        (xa, fa), (xb, fb) = vals
        if xa != xb:
            J[:, k] = (fa - fb) / (xa - xb)
    var = np.einsum("ij,jk,ik->i", J, cov, J)
    return np.sqrt(np.maximum(var, 0.0))


def _conservative(cons_model, res, report, grid) -> ConservativeForce:
    if cons_model is None:
        z = np.zeros_like(grid)
        return ConservativeForce(grid, z, z.copy())
    vals = {n: p.value for n, p in report.params.items()}
    force = _fs(cons_model, vals, grid)
    return ConservativeForce(grid, force, _band(cons_model, res, report, grid))


def _bin_means(sep, y_list, edges):
    idx = np.digitize(sep, edges) - 1
    nb = edges.size - 1
    counts = np.bincount(idx[(idx >= 0) & (idx < nb)], minlength=nb)
    out = []
    ok = (idx >= 0) & (idx < nb)
    for y in y_list:
        s = np.bincount(idx[ok], weights=y[ok], minlength=nb)
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append(s / counts)
    return counts, out


def cross_check(
    components: Sequence[CurveComponents],
    cons_model: ForceModel,
    res,
    report: FitReport,
    pair=None,
    n_bins: int = 25,
) -> CrossCheck:
    """The model-free cross-check of :func:`fit_global` (see the module docstring)."""
    by_key = {(c.curve, c.segment): c for c in components}
    if pair is None:
        best = None
        keys = list(by_key)
        for i, ka in enumerate(keys):
            for kb in keys[i + 1 :]:
                va, vb = by_key[ka].mean_velocity, by_key[kb].mean_velocity
                if va == vb:
                    continue
                amp = np.hypot(va, vb) / abs(va - vb)
                if best is None or amp < best[0]:
                    best = (amp, ka, kb)
        if best is None:
            raise FitError("the cross-check needs two segments at different velocities")
        pair = (best[1], best[2])
    pair = tuple((int(k[0]), str(k[1])) for k in pair)
    try:
        a, b = by_key[pair[0]], by_key[pair[1]]
    except KeyError as exc:
        raise FitError(f"cross-check pair {pair}: segment {exc} was not fitted") from None
    lo = max(a.separation.min(), b.separation.min())
    hi = min(a.separation.max(), b.separation.max())
    if not hi > lo:
        raise FitError(f"cross-check pair {pair}: the separation ranges do not overlap")
    edges = np.geomspace(lo, hi, n_bins + 1)
    g_a = a.force - a.drag - a.baseline
    g_b = b.force - b.drag - b.baseline
    na, (ga, va, sa, fa) = _bin_means(
        a.separation, [g_a, a.velocity, a.separation, a.conservative], edges
    )
    nb, (gb, vb, sb, fb) = _bin_means(
        b.separation, [g_b, b.velocity, b.separation, b.conservative], edges
    )
    dv = vb - va
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (na >= 3) & (nb >= 3) & (np.abs(dv) > 0.1 * np.maximum(np.abs(va), np.abs(vb)))
    if np.count_nonzero(ok) < 3:
        raise FitError(
            f"cross-check pair {pair}: fewer than 3 separation bins with enough "
            "points on both segments and different velocities"
        )
    va, vb, ga, gb, fa, fb, dv = (x[ok] for x in (va, vb, ga, gb, fa, fb, dv))
    na, nb = na[ok], nb[ok]
    sep = 0.5 * (sa[ok] + sb[ok])
    f_mf = (vb * ga - va * gb) / dv
    s_mf = np.sqrt(vb**2 * a.sigma**2 / na + va**2 * b.sigma**2 / nb) / np.abs(dv)
    f_fit = (vb * fa - va * fb) / dv
    s_fit = _band(cons_model, res, report, sep)
    s_fit_ok = np.where(np.isfinite(s_fit), s_fit, 0.0)
    z = (f_mf - f_fit) / np.sqrt(s_mf**2 + s_fit_ok**2)
    chi2 = float(np.sum(z**2))
    ndof = int(z.size)
    p = float(stats.chi2.sf(chi2, ndof))
    agrees = p > 1e-3
    msg = (
        f"model-free F_s from {pair[0]} (v = {np.median(a.velocity):.3g} m/s) and "
        f"{pair[1]} (v = {np.median(b.velocity):.3g} m/s): chi2 = {chi2:.1f} for {ndof} "
        f"bins (p = {p:.3g}), max |z| = {np.max(np.abs(z)):.2f}; "
        + (
            "consistent with the global fit"
            if agrees
            else "NOT consistent with the global fit (model or nuisance terms inadequate)"
        )
    )
    return CrossCheck(
        pair,
        (float(np.median(a.velocity)), float(np.median(b.velocity))),
        sep,
        f_mf,
        s_mf,
        f_fit,
        s_fit,
        z,
        chi2,
        ndof,
        p,
        agrees,
        msg,
    )
