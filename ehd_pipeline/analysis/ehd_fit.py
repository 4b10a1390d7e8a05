r"""EHD model fits: the reference solver as an lmfit model function.

Fits the wall's Young's modulus (and the layer thickness, the Kelvin-Voigt
retardation time, the zero offset, the viscosity) to

* **AFM force curves** (:func:`fit_force_curve`): force against separation
  on the approach of a colloid probe on a cantilever of stiffness ``k``
  driven at a constant base speed; and
* **SFA film profiles** h(r, t) (:func:`fit_film_profiles`,
  :class:`~ehd_pipeline.data.FilmProfiles`) with the measured drive (motor
  position against time) or a constant drive velocity;

and corrects the contact point of a curve on a soft wall for the deformation
the solver predicts (contact method ``"ehd"``, :func:`ehd_contact`,
registered in :data:`ehd_pipeline.analysis.contact.CONTACT_METHODS`).

Parameters (canonical names, SI units)
--------------------------------------
``youngs_modulus`` [Pa], ``layer_thickness`` [m] (``wall="layer"``),
``retardation_time`` [s] (Kelvin-Voigt when > 0; fixed at 0 = elastic unless
freed), ``zero_offset`` [m], ``viscosity`` [Pa s]. Each is free (named in
``free``) or fixed (value from ``values``, the data's metadata or the
default). ``poisson_ratio`` is a fixed setting (0.5 by default).

**Log space.** The parameters in ``log_space`` (default: modulus, layer
thickness, retardation time and viscosity) are fitted as ``log10`` of their
SI value (lmfit parameters ``log10_<name>``, the canonical one an lmfit
expression ``10**log10_<name>``; a bound <= 0 or infinite becomes three
decades from the start value): they are positive and may span decades,
the force responds to them roughly as a power law, and the finite-difference
step becomes a fixed *relative* step (``diff_step`` x |log10 x|, about 1 %
for the modulus) well above the solver's tolerance noise. The zero offset is
fitted in nanometres (``zero_offset_nm``). Standard errors of the canonical
parameters are propagated by lmfit (linearised: sigma_E = E ln10
sigma_log10E); correlations are invariant under these per-parameter
transforms and are reported under the canonical names.

Minimiser: lmfit ``least_squares`` (scipy's trust-region reflective method
with bounds, no bound transformation), two-point Jacobian, the covariance
scaled by the reduced chi-square (lmfit's default: honest errors when the
noise estimate is off by a constant factor). Solver calls are counted and
capped (``max_nfev`` residual evaluations; the solves are memoised by their
parameters, and in the AFM fit, where the zero offset only shifts the data
axis, evaluations that differ only in the zero offset reuse a solve; the
counter ``solver_calls`` includes the final rigid-wall run).

Influence matrix: built once per fit
------------------------------------
The solver caches the elastic influence matrix by grid and wall geometry
(:func:`ehd_pipeline.solver.influence_cache_info`). The fit fixes the grid
for all its evaluations: the grid's inner scale and outer radius follow from
the scene's stop conditions and start separation (:mod:`ehd_pipeline.solver.grid`),
which the fit sets once from the data and the bounds of the zero offset (for
SFA, where the offset moves the drive, with a fixed ``minimum_gap`` stop below
the data and a fixed ``numerics.r_max``), so changing E, tau, the viscosity or
the zero offset never changes the grid. A half-space fit over E therefore builds the matrix
exactly once (counter ``influence_builds`` = 1, or 0 when an earlier fit left
it in the cache). A fit over the layer thickness needs a new matrix for
every thickness tried: it is cached by H (LRU of 16 in the solver) and
``influence_builds`` counts the distinct thicknesses.

AFM model
---------
The scene: sphere of ``radius`` on a spring ``spring_constant`` driven at
``drive_velocity`` (base speed, > 0 approaching) from rest at a start
separation above the fitted range; the solver gives F and D (apex to the
*undeformed* wall) along the approach. The data separation ``separation``
(tip position - apparent contact, from the preprocessing) is related to the
solver's by ``D = separation - zero_offset``; the model force at each data
point is the solver's F(D) interpolated (monotone cubic, PCHIP) at that D. Only
the approach is
fitted (the part where D decreases monotonically).

SFA model
---------
The scene: surfaces of ``radius`` (``radius_of_curvature``, the equivalent
sphere of crossed cylinders) on a spring ``spring_constant``; the drive
(spring base) position in the solver's frame is

.. math:: Z(t) = Z_{nom}(t) - \delta,\qquad Z_{nom}(t) = h_c(t_0) + s\,[m(t) - m(t_0)]

with ``m`` the series ``motor_position`` (``motor_sign`` s = +1: the motor
position points away from the wall like the AFM heights, so it decreases on
approach; -1 flips it), ``h_c(t_0)`` the measured central thickness at the
first fitted profile (apex value: h - r^2/2R at the innermost finite point);
or ``Z_nom = h_c(t_0) - v (t - t_0)`` for a constant ``drive_velocity`` v.
``zero_offset`` delta is the distance of the actual drive from this nominal
one: it contains the spring deflection F(t_0)/k at the first profile (not
small in an SFA: the sphere lags the drive) and any error of the zero of
separation; the measured h (absolute, from FECO) is not shifted. Its start
value, unless given, is the delta for which a *rigid* wall (quasi-static
Reynolds drainage on the spring) reaches h_c at t_0, and its default bounds
are that +- max(h_c/2, |delta|/2). If the drive approaches at t_0, the run
starts at rest further out, with a constant-velocity lead-in long enough
for the start transient to have decayed by the first profile: a
perturbation of D decays at the rate k D/(6 pi mu R^2), so the lead-in
starts where int k D dD/(6 pi mu R^2 v) from h_c outwards reaches 10
(and at least ``lead_in`` x h_c out), plus the upper bound of delta.
A drive that is linear within 0.1 % of its span is run as a velocity drive,
any other as a table drive; either may go below the undeformed wall (Z < 0:
in an SFA the spring deflection F/k, microns, holds the surfaces apart), only
the start of the run must be out of contact.
Measured points at (t, r) are compared with the solver's h(r, t),
interpolated monotonically (PCHIP) in time and linearly in r; NaN points are
ignored, ``h_err`` (where finite, else its median) weights the residual.
``metadata["coordinate"] == "lateral"`` (signed positions along the slit,
through the contact centre) is handled by using ``|x|`` as r (the profile
is axisymmetric about the centre; an off-centre slit is not modelled).

Honest outcome
--------------
:class:`EhdFitResult` holds a :class:`~ehd_pipeline.analysis.models.FitReport`
under the canonical names with ``status``:

``ok``; ``stopped_at_cap`` (the ``max_nfev`` or ``max_time`` cap was reached);
``no_convergence``;
``singular_covariance``; ``at_bounds``; ``unidentifiable`` (the modulus is
free but the predicted deformation changes the model by less than
``deformation_threshold`` noise units, ``deformation_signal`` =
sqrt(sum(((model - rigid)/sigma)^2)): the data give at most a lower bound on
E); ``poor_fit`` (with a given noise, sigma or h_err, the reduced chi-square
exceeds ``poor_fit_redchi`` = 3: the model does not describe the data);
``poorly_determined`` (a free log-space parameter has a relative standard
error > 100 %, or no standard error); ``solver_failed`` (the best-fit solve
ended early, e.g. in contact, so the model does not cover all the data).
Several findings are all named in ``message``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import lmfit
import numpy as np
from scipy.interpolate import PchipInterpolator

from ..errors import ConfigError, FitError, SceneError
from ..solver import influence_cache_info, solve
from ..solver.scene import Scene
from . import contact as _contact
from . import models as _models
from ._ehd_settings import (
    AUTO_GRID_MAX,
    AUTO_GRID_RATIO,
    DEFORMATION_THRESHOLD,
    EHD_WALLS,
    LOG_SPACE_DEFAULT,
    POOR_FIT_REDCHI,
    EhdSettings,
    ehd_parameters,
    settings_of,
)
from ._options import Option
from .models import FitReport, ParameterEstimate, ParameterSpec

__all__ = [
    "EhdSettings",
    "LOG_SPACE_DEFAULT",
    "parameter_spec",
    "EhdFitResult",
    "fit_force_curve",
    "fit_force_curves_global",
    "force_curve_data",
    "ForceCurveData",
    "fit_film_profiles",
    "ehd_contact",
    "DEFORMATION_THRESHOLD",
    "POOR_FIT_REDCHI",
]

#: Scene key of each physical parameter.
_SCENE_KEYS = {
    "youngs_modulus": "wall.youngs_modulus",
    "layer_thickness": "wall.thickness",
    "retardation_time": "wall.retardation_time",
    "viscosity": "fluid.viscosity",
}
_PHYSICAL = ("youngs_modulus", "layer_thickness", "retardation_time", "viscosity")

#: The residuals of the EHD fits (the package's one convention, data - model).
_AFM_RESIDUAL = (
    f"{_models.RESIDUAL_DEFINITION}; model = the solver's F at D = separation - "
    "zero_offset (PCHIP in D) [+ baseline_offset + baseline_slope x separation], sigma = the "
    "baseline noise [N]"
)
_SFA_RESIDUAL = (
    f"{_models.RESIDUAL_DEFINITION} over the finite points h(r, t); model = the solver's "
    "h (PCHIP in t, linear in r), sigma = h_err [m] (its median where not finite; "
    "1 nm when absent)"
)

#: Separator of per-curve parameter names in a global fit (``zero_offset__2``).
_SEP = "__"

#: Every parameter an EHD fit can have (the registry's ``ehd`` component).
_ALL_NAMES = ehd_parameters("layer", baseline_offset=True, tilt=True)


def parameter_spec(name: str) -> ParameterSpec:
    """The :class:`~ehd_pipeline.analysis.models.ParameterSpec` of an EHD parameter
    (from the model registry, :data:`ehd_pipeline.analysis.models.PARAMETERS`); a
    per-curve name ``<name>__<i>`` of a global fit has the spec of ``<name>``."""
    name = name.split(_SEP)[0]
    if name in _ALL_NAMES:
        return _models.PARAMETERS[name]
    raise FitError(f"unknown EHD parameter {name!r}; known: {', '.join(_ALL_NAMES)}")


#: What the ``sigma`` setting of a fit means (the residual's ``sigma_source``).
_SIGMA_SOURCES = {
    "given": "the noise given with the data",
    "nominal": "a nominal value (no noise given: the standard errors are scaled "
    "by the reduced chi-square)",
    "h_err": "the FECO thickness errors h_err",
}


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class EhdFitResult:
    """Outcome of an EHD fit.

    Attributes
    ----------
    kind : {"force_curve", "film_profiles"}
    wall : str
        "half_space" or "layer".
    fit : FitReport
        Parameters (canonical names, SI) with standard errors, correlations
        of the free ones, chi-square, weighted residual (data - model)/sigma,
        ``status``/``success``/``message`` (see the module docstring).
    arrays : mapping of str to (ndarray, unit)
        Data, model and rigid-wall prediction (see :func:`fit_force_curve`,
        :func:`fit_film_profiles`).
    counters : mapping of str to int
        ``nfev`` (residual evaluations), ``solver_calls`` (including the
        rigid-wall prediction), ``influence_builds`` (influence matrices built
        during the fit and the final runs), ``influence_hits``,
        ``incomplete_solves`` (runs that ended before covering the data).
    statistics : mapping of str to float
        ``chisqr``, ``redchi``, ``deformation_signal``, ...
    settings : mapping
        The fit settings and the best-fit scene (JSON-ready).
    best_solve : SolveResult or None
        The solver run at the best-fit parameters.
    """

    kind: str
    wall: str
    fit: FitReport
    arrays: Mapping[str, tuple]
    counters: Mapping[str, int]
    statistics: Mapping[str, float]
    settings: Mapping[str, Any]
    best_solve: Any = field(default=None, repr=False)

    @property
    def status(self) -> str:
        return self.fit.status

    @property
    def success(self) -> bool:
        return self.fit.success

    @property
    def message(self) -> str:
        return self.fit.message

    @property
    def params(self) -> Mapping[str, ParameterEstimate]:
        return self.fit.params

    @property
    def nfev(self) -> int:
        return int(self.counters["nfev"])

    def value(self, name: str) -> float:
        return self.fit.params[name].value

    def stderr(self, name: str) -> float | None:
        return self.fit.params[name].stderr

    def correlation(self, a: str, b: str) -> float:
        return self.fit.correlation(a, b)

    def to_record(
        self, name: str = "fit-ehd", *, stages: Sequence = (), measurements: Sequence[int] = ()
    ):
        """An :class:`~ehd_pipeline.io.results.AnalysisRecord` for the HDF5 results file."""
        from ..io.results import AnalysisRecord, NamedArray, residual_attributes

        params = {n: _models.parameter_record(p, self.fit) for n, p in self.fit.params.items()}
        arrays = dict(self.arrays)
        if "residual" in arrays and "sigma" in arrays:
            data, unit = ("h", "m") if self.kind == "film_profiles" else ("force", "N")
            model = "model_h" if self.kind == "film_profiles" else "model_force"
            arrays["residual"] = NamedArray(
                arrays["residual"][0],
                "",
                residual_attributes(
                    unit,
                    data_name=data,
                    model_name=model,
                    sigma_source=_SIGMA_SOURCES.get(
                        str(self.settings.get("sigma", "")), str(self.settings.get("sigma", ""))
                    ),
                ),
            )
        corr = np.asarray(self.fit.correlations, float)
        stats = dict(self.statistics)
        stats.update({k: float(v) for k, v in self.counters.items()})
        return AnalysisRecord(
            name,
            parameters=params,
            arrays=arrays,
            correlations=corr if corr.size else None,
            correlated=self.fit.free if corr.size else None,
            settings=dict(self.settings),
            stages=tuple(stages),
            statistics=stats,
            status="success" if self.status == "ok" else self.status,
            message=self.message,
            measurements=tuple(measurements),
        )


# ----------------------------------------------------------------------------- the problem
class _Problem:
    """A base scene with a fixed grid, and memoised solves keyed by the physical parameters."""

    def __init__(
        self,
        scene: Scene,
        physical: Sequence[str],
        save_profiles: bool,
        scene_for=None,
        key_names: Sequence[str] = (),
    ):
        self.scene = scene
        self.physical = tuple(physical)
        self.save_profiles = save_profiles
        self._scene_for = scene_for
        self.key_names = tuple(physical) + tuple(key_names)
        self._memo: OrderedDict = OrderedDict()
        self.solver_calls = 0
        self.incomplete = 0

    def scene_for(self, values: Mapping[str, float]) -> Scene:
        changes = {}
        for n in self.physical:
            if n in values:
                changes[_SCENE_KEYS[n]] = float(values[n])
        if self._scene_for is not None:
            changes.update(self._scene_for(values))
        return self.scene.replace(**changes)

    def key(self, values):
        return tuple(float(values[n]) for n in self.key_names if n in values)

    def renumber(self, grid_points: int):
        """Use ``grid_points`` nodes from now on (the memoised solves are dropped)."""
        self.scene = self.scene.replace(**{"numerics.grid_points": int(grid_points)})
        self._memo.clear()

    def solve(self, values: Mapping[str, float], scene: Scene | None = None):
        key = ("scene", scene) if scene is not None else self.key(values)
        hit = self._memo.get(key)
        if hit is not None:
            self._memo.move_to_end(key)
            return hit
        sc = scene if scene is not None else self.scene_for(values)
        res = solve(sc, save_profiles=self.save_profiles, error_estimate=False)  # fit loop
        self.solver_calls += 1
        self._memo[key] = res
        while len(self._memo) > 8:
            self._memo.popitem(last=False)
        return res


@dataclass
class _Transform:
    internal: str
    forward: Any  # SI -> internal
    backward: str  # lmfit expression of the canonical parameter
    scale: Any  # d(SI)/d(internal) at a value
    inverse: Any  # internal -> SI


def _transform(name, log_space):
    if name in log_space:
        return _Transform(
            f"log10_{name}",
            lambda v: math.log10(v),
            f"10**log10_{name}",
            lambda v: v * math.log(10.0),
            lambda x: 10.0**x,
        )
    # linear parameters in units of their typical size: nm, pN, pN/um
    for prefix, unit, factor in (
        ("zero_offset", "nm", 1e9),
        ("baseline_offset", "pN", 1e12),
        ("baseline_slope", "pN_per_um", 1e6),
    ):
        if name == prefix or name.startswith(prefix + _SEP):
            return _Transform(
                f"{name}_{unit}",
                lambda v, f=factor: v * f,
                f"{name}_{unit}*{1.0 / factor:g}",
                lambda v, f=factor: 1.0 / f,
                lambda x, f=factor: x / f,
            )
    return _Transform(name, lambda v: v, "", lambda v: 1.0, lambda x: x)


def _make_params(names, start, free, bounds, log_space):
    """lmfit Parameters: internal free variables and canonical parameters."""
    params = lmfit.Parameters()
    transforms = {}
    for n in names:
        v = start[n]
        if n not in free:
            params.add(n, value=float(v), vary=False)
            continue
        lo, hi = bounds[n]
        if n in log_space:
            if not v > 0:
                raise FitError(
                    f"{n} is fitted in log space: its start value must be > 0, got {v!r}"
                )
            # open or non-positive bounds: three decades either side of the start
            lo = lo if lo > 0 else v * 1e-3
            hi = hi if np.isfinite(hi) else v * 1e3
            if not lo < v < hi:
                raise FitError(
                    f"the start value of {n} ({v!r}) is outside its bounds ({lo!r}, {hi!r})"
                )
            bounds[n] = (lo, hi)
        tr = _transform(n, log_space)
        transforms[n] = tr
        if tr.internal == n:
            params.add(n, value=float(np.clip(v, lo, hi)), min=lo, max=hi)
            continue
        xlo, xhi = tr.forward(lo), tr.forward(hi)
        x = tr.forward(v)
        width = xhi - xlo
        x = float(min(max(x, xlo + 1e-3 * width), xhi - 1e-3 * width))
        params.add(tr.internal, value=x, min=xlo, max=xhi)
        params.add(n, expr=tr.backward)
    return params, transforms


def _bounds_for(names, free, given, problem_defaults):
    out = {}
    given = dict(given or {})
    bad = [k for k in given if k not in names]
    if bad:
        raise FitError(
            f"bounds given for {bad}, which are not parameters of this fit ({', '.join(names)})"
        )
    for n in names:
        if n not in free:
            continue
        spec = parameter_spec(n)
        lo, hi = given.get(n, problem_defaults.get(n, (spec.minimum, spec.maximum)))
        lo = -np.inf if lo is None else float(lo)
        hi = np.inf if hi is None else float(hi)
        if not lo < hi:
            raise FitError(f"bounds of {n}: need min < max, got ({lo}, {hi})")
        out[n] = (lo, hi)
    return out


def _check_names(names, values, free):
    unknown = [k for k in list(values) + list(free) if k not in names]
    if unknown:
        raise FitError(
            f"parameter(s) {sorted(set(unknown))} are not parameters of this fit; "
            f"its parameters: {', '.join(names)}"
        )


#: The refined numerics of the discretisation check: grid nodes x 2, time tolerance / 4.
REFINE_GRID, REFINE_RTOL = 2, 0.25


def _refined(scene):
    """``scene`` with the discretisation check's finer grid and tighter time tolerance."""
    num = scene.numerics
    return scene.replace(
        **{
            "numerics.grid_points": int(REFINE_GRID * num.grid_points),
            "numerics.rtol": float(REFINE_RTOL * num.rtol),
        }
    )


def _discretisation(result, free, transforms, d_residual):
    """The parameter shift [SI] a finer discretisation would cause, per free parameter.

    ``d_residual``: the weighted residual at the best fit with the refined numerics minus
    the one with the fit's (:func:`_refined`). Linearised refit with the Jacobian of the
    fit's last step: d theta = -(J^T J)^-1 J^T d r, in the internal variables, mapped to
    SI. It estimates the discretisation error of the fitted values (for the solver's
    second-order grid and time stepping the error of the fit's model is ~4/3 of this
    difference); reported beside, not inside, the standard error.
    """
    jac = getattr(result, "jac", None)
    if jac is None or d_residual is None:
        return {}
    J = np.asarray(jac, float)
    dr = np.asarray(d_residual, float)
    names = list(result.var_names)
    if J.shape != (dr.size, len(names)) or not np.all(np.isfinite(dr)):
        return {}
    dtheta = np.linalg.lstsq(J, -dr, rcond=None)[0]
    out = {}
    for n in free:
        internal = transforms[n].internal if n in transforms else n
        if internal not in names:
            continue
        scale = transforms[n].scale(result.params[n].value) if n in transforms else 1.0
        out[n] = float(abs(dtheta[names.index(internal)] * scale))
    return out


def _with_discretisation(report, term, stats, settings, scene):
    """Attach the discretisation term to the report (``uncertainty_terms``), the
    statistics (``discretisation_error_<name>``) and the settings; a finding in the
    message when it exceeds a standard error."""
    import dataclasses

    if not term:
        return report
    for n, v in term.items():
        stats[f"discretisation_error_{n}"] = v
    settings["discretisation_check"] = {
        "grid_points": int(REFINE_GRID * scene.numerics.grid_points),
        "rtol": float(REFINE_RTOL * scene.numerics.rtol),
        "method": "linearised refit of the best-fit model on the refined numerics",
    }
    big = [
        n
        for n, v in term.items()
        if report.params[n].stderr is not None and v > report.params[n].stderr
    ]
    msg = report.message
    if big:
        msg += (
            "; the discretisation error exceeds the standard error of "
            + ", ".join(
                f"{n} ({term[n]:.3g} vs {report.params[n].stderr:.3g} {report.params[n].unit})"
                for n in big
            )
            + ": raise grid_points (and lower rtol) for this fit"
        )
    return dataclasses.replace(
        report,
        message=msg,
        uncertainty_terms=MappingProxyType({"discretisation": MappingProxyType(term)}),
    )


def _poor_fit(result, nominal, threshold):
    """A finding when, with a given noise, the reduced chi-square says the model misfits."""
    if nominal or not np.isfinite(result.redchi) or result.redchi <= threshold:
        return []
    return [
        (
            "poor_fit",
            f"the reduced chi-square is {result.redchi:.3g} with the given noise "
            f"(> {threshold:g}): the model does not describe these data (other forces, a "
            "wrong drive speed, contact or fit range?); the standard errors are scaled by it",
        )
    ]


def _start_values(names, values, defaults):
    start = {}
    for n in names:
        if n in values and values[n] is not None:
            start[n] = float(values[n])
        elif defaults.get(n) is not None:
            start[n] = float(defaults[n])
        else:
            spec = parameter_spec(n)
            if spec.default is None:
                raise FitError(
                    f"EHD fit: give a value for {n} [{spec.unit}] (start value if "
                    f"free, the fixed value otherwise)"
                )
            start[n] = float(spec.default)
    return start


def _wall_dict(wall, start, poisson_ratio):
    d = {
        "model": wall,
        "youngs_modulus": start["youngs_modulus"],
        "poisson_ratio": float(poisson_ratio),
    }
    if wall == "layer":
        d["thickness"] = start["layer_thickness"]
    if start.get("retardation_time", 0.0) > 0:
        d["retardation_time"] = start["retardation_time"]
    return d


def _cache_delta(before):
    now = influence_cache_info()
    return (max(now["misses"] - before["misses"], 0), max(now["hits"] - before["hits"], 0))


# ----------------------------------------------------------------------------- the one fit
@dataclass(frozen=True, kw_only=True, eq=False)
class _Setup:
    """An EHD fit problem as an adapter prepares it for :func:`_fit`.

    ``y``, ``sigma``: the fitted data and their sigma (1-d, SI); ``problems``: one
    :class:`_Problem` (scene, memoised solves) per run of the solver; ``predict(vals,
    runs)``: the model at the data from one solve per problem, and per problem whether
    its run ended before covering the data.
    """

    names: tuple
    free: tuple
    start: Mapping[str, float]
    bounds: Mapping[str, tuple]
    y: np.ndarray
    sigma: np.ndarray
    nominal: bool
    problems: Sequence
    predict: Any
    residual_definition: str
    uncovered: str


@dataclass(frozen=True, kw_only=True, eq=False)
class _Outcome:
    """What :func:`_fit` found (``best_runs`` etc. are None when the fit failed)."""

    report: FitReport
    settings: dict
    counters: dict
    stats: dict
    best: Mapping[str, float] | None = None
    best_runs: list | None = None
    rigid_runs: list | None = None
    model: np.ndarray | None = None
    rigid: np.ndarray | None = None


def _too_coarse(report: FitReport) -> float:
    """The largest discretisation term / standard error of the free parameters, over
    :data:`AUTO_GRID_RATIO` (> 1: the grid is too coarse for the noise level)."""
    term = dict(report.uncertainty_terms.get("discretisation", {}))
    ratios = [
        v / report.params[n].stderr
        for n, v in term.items()
        if report.params[n].stderr is not None and report.params[n].stderr > 0
    ]
    return max(ratios, default=0.0) / AUTO_GRID_RATIO


def _fit(setup: _Setup, s: EhdSettings) -> _Outcome:
    """The one EHD fit (:func:`_fit_once`) with the numerics chosen from the noise: with
    ``grid_points`` unset (automatic), a fit on the coarse grid of
    :meth:`EhdSettings.grid` whose discretisation term (the refined re-solve at the end)
    exceeds :data:`AUTO_GRID_RATIO` of a standard error is repeated from its optimum on a
    grid finer by the factor that second-order convergence says is needed (x 1.2, at least
    1.5), up to :data:`AUTO_GRID_MAX` nodes (``settings["numerics_passes"]``: the grids
    used)."""
    out = _fit_once(setup, s, setup.start)
    grids = [setup.problems[0].scene.numerics.grid_points]
    nfev = out.counters["nfev"]
    while (
        s.grid_points is None
        and out.best is not None
        and _too_coarse(out.report) > 1.0
        and grids[-1] < AUTO_GRID_MAX
    ):
        factor = max(1.5, 1.2 * math.sqrt(_too_coarse(out.report)))
        grids.append(min(int(math.ceil(factor * grids[-1])), AUTO_GRID_MAX))
        for p in setup.problems:
            p.renumber(grids[-1])
        out = _fit_once(setup, s, {n: out.best[n] for n in setup.names})
        nfev += out.counters["nfev"]
        out.counters["nfev"] = nfev
    out.settings["grid_points"] = grids[-1]
    out.settings["numerics_passes"] = grids
    return out


def _cheap_prefit(setup: _Setup, s: EhdSettings, start):
    """``start`` with the free parameters that need no new solve (those outside every
    problem's memo key: an AFM zero offset, baseline offsets and tilts) fitted at the start
    values of the others: one solve per problem, the rest interpolation. The full fit then
    starts at their conditional optimum instead of at zero."""
    keyed = set().union(*(p.key_names for p in setup.problems))
    cheap = [n for n in setup.free if n not in keyed]
    if not cheap or len(cheap) == len(setup.free):
        return start
    names = setup.names
    params, _ = _make_params(names, dict(start), cheap, dict(setup.bounds), s.log_space)

    def residual(pars):
        vals = {n: pars[n].value for n in names}
        runs = [p.solve(vals) for p in setup.problems]
        return (setup.y - setup.predict(vals, runs)[0]) / setup.sigma

    run = _models.minimize(
        residual,
        params,
        method="least_squares",
        max_nfev=20 * (len(cheap) + 1),
        raises=(SceneError,),
        ftol=1e-4,
        xtol=1e-4,
    )
    if run.result is None:
        return start
    out = dict(start)
    out.update({n: float(run.result.params[n].value) for n in cheap})
    return out


def _fit_once(setup: _Setup, s: EhdSettings, start) -> _Outcome:
    """One pass of the one EHD fit: one residual, (data - model)/sigma, minimised at the
    package's one minimiser (:func:`~ehd_pipeline.analysis.models.minimize`) from
    ``start``, then the best-fit and rigid-wall runs, the findings, the report from the one
    summariser (:func:`~ehd_pipeline.analysis.models.summarize_fit`) and the
    discretisation check."""
    names, free, problems = setup.names, setup.free, setup.problems
    y, sig = setup.y, setup.sigma
    units = {n: parameter_spec(n).unit for n in names}
    bounds = dict(setup.bounds)
    cache0 = influence_cache_info()  # the pre-fit's solves count too
    start = _cheap_prefit(setup, s, dict(start))
    params, transforms = _make_params(names, dict(start), free, bounds, s.log_space)

    def runs(vals, variant=None, base=None):
        if variant is None:
            return [p.solve(vals) for p in problems]
        return [p.solve(vals, scene=variant(r.scene)) for p, r in zip(problems, base)]

    def residual(pars):
        vals = {n: pars[n].value for n in names}
        return (y - setup.predict(vals, runs(vals))[0]) / sig

    run = _models.minimize(
        residual,
        params,
        method="least_squares",
        max_nfev=s.evaluation_cap(len(free)),
        max_time=s.max_time,
        raises=(SceneError,),
        diff_step=s.diff_step,
        ftol=s.ftol,
        xtol=s.xtol,
        gtol=1e-10,
    )
    settings = {
        "model": "ehd",
        "wall": s.wall,
        "poisson_ratio": s.poisson_ratio,
        "free": list(free),
        "bounds": {k: list(v) for k, v in bounds.items()},
        "log_space": [n for n in s.log_space if n in free],
        "fit_range": None if s.fit_range is None else list(s.fit_range),
        "max_nfev": s.evaluation_cap(len(free)),
        "grid_points": problems[0].scene.numerics.grid_points,
        "rtol": s.rtol,
    }

    def counters(**more):
        builds, hits = _cache_delta(cache0)
        out = {
            "solver_calls": sum(p.solver_calls for p in problems),
            "influence_builds": builds,
            "influence_hits": hits,
            "nfev": int(run.nfev),
        }
        out.update(more)
        return out

    result = run.result
    if result is None:
        report = _models.failed_report(
            params,
            units,
            None,
            run.error,
            int(y.size),
            sigma=sig,
            residual_definition=setup.residual_definition,
            names=names,
            free=free,
        )
        return _Outcome(
            report=report,
            settings=settings,
            counters=counters(nfev=0, incomplete_solves=0),
            stats={},
        )
    best = {n: result.params[n].value for n in names}
    best_runs = runs(best)
    model_y, incomplete = setup.predict(best, best_runs)
    rigid_runs = runs(best, lambda sc: sc.replace(wall={"model": "rigid"}), best_runs)
    rigid_y = setup.predict(best, rigid_runs)[0]
    failed = [i for i, (r, inc) in enumerate(zip(best_runs, incomplete)) if inc or not r.success]
    scale = math.sqrt(max(result.redchi, 1e-300)) if setup.nominal else 1.0
    signal = float(np.sqrt(np.sum(((model_y - rigid_y) / sig) ** 2)) / scale)
    findings = []
    if failed:
        which = "" if len(problems) == 1 else f" of curve(s) {', '.join(map(str, failed))}"
        r = best_runs[failed[0]]
        findings.append(
            (
                "solver_failed",
                f"the best-fit solve{which} ended early ({r.status}: {r.message}); the model "
                f"does not cover {setup.uncovered}",
            )
        )
    if "youngs_modulus" in free and signal < s.deformation_threshold:
        findings.append(
            (
                "unidentifiable",
                f"the predicted deformation changes the model by only {signal:.3g} noise units "
                f"(sqrt of the chi-square distance from the rigid-wall prediction, threshold "
                f"{s.deformation_threshold:g}): youngs_modulus is not identifiable from these "
                "data (at most a lower bound)",
            )
        )
    findings += _poor_fit(result, setup.nominal, s.poor_fit_redchi)
    report = _models.summarize_fit(
        result,
        units,
        None,
        initial=setup.start,
        cap=run.cap,
        sigma=sig,
        nfev=run.nfev,
        residual_definition=setup.residual_definition,
        transforms={
            n: (tr.internal, tr.scale(result.params[n].value))
            for n, tr in transforms.items()
            if tr.internal != n
        },
        names=names,
        bounds=bounds,
        findings=findings,
        positive=[n for n in free if n in s.log_space],
    )
    stats = {
        "chisqr": report.chisqr,
        "redchi": report.redchi,
        "ndata": float(report.ndata),
        "deformation_signal": signal,
    }
    more = {"incomplete_solves": len(failed)}
    if s.discretisation_check and report.status not in ("failed", "stopped_at_cap"):
        fine_y = setup.predict(best, runs(best, _refined, best_runs))[0]
        term = _discretisation(result, free, transforms, (model_y - fine_y) / sig)
        report = _with_discretisation(report, term, stats, settings, best_runs[0].scene)
        more["discretisation_solves"] = len(problems)
    return _Outcome(
        report=report,
        settings=settings,
        counters=counters(**more),
        stats=stats,
        best=best,
        best_runs=best_runs,
        rigid_runs=rigid_runs,
        model=model_y,
        rigid=rigid_y,
    )


def _result(kind, s, out, arrays, stats, settings, best=None) -> EhdFitResult:
    st = dict(out.stats)
    st.update(stats)
    se = dict(out.settings)
    se.update(settings)
    return EhdFitResult(
        kind,
        s.wall,
        out.report,
        MappingProxyType(arrays if out.best is not None else {}),
        MappingProxyType(out.counters),
        MappingProxyType(st if out.best is not None else {}),
        MappingProxyType(se),
        best,
    )


# ----------------------------------------------------------------------------- AFM
@dataclass(frozen=True, eq=False)
class ForceCurveData:
    """The approach of a force curve prepared for an EHD fit (SI units).

    Attributes
    ----------
    separation : ndarray
        Data separation [m] (tip position - apparent contact), positive out of contact.
    force : ndarray
        Force [N], positive = repulsive, baseline corrected.
    sigma : float
        Force noise [N] (the baseline noise).
    spring_constant : float  [N/m]
    drive_velocity : float
        Base (piezo) approach speed [m/s], > 0.
    radius : float or None  [m]
    source : str
    """

    separation: np.ndarray
    force: np.ndarray
    sigma: float
    spring_constant: float
    drive_velocity: float
    radius: float | None = None
    source: str = "?"


def force_curve_data(prep, fit_range=None, reference: float | None = None) -> ForceCurveData:
    """The approach of a :class:`~ehd_pipeline.analysis.stages.PreparedCurve` for
    :func:`fit_force_curve` (needs the stages force, split, baseline, contact,
    separation; the drive speed is the median base speed of the approach from the
    ``velocity`` stage, else the file's ``speed_approach``).

    ``reference`` [m], optional: a tip position used as the zero of separation
    instead of the curve's own contact (separation = tip position - reference):
    one common frame for the curves of a run, as :func:`fit_force_curves_global`
    with a shared zero offset needs."""
    for st in ("force", "split", "baseline", "separation"):
        prep._need(st)
    m = np.asarray(prep.approach, bool)
    if reference is None:
        sep = np.asarray(prep.separation)[m]
    else:
        sep = np.asarray(prep.tip_position, float)[m] - float(reference)
    f = np.asarray(prep.force)[m]
    if prep.piezo_velocity is not None:
        v = float(np.median(-np.asarray(prep.piezo_velocity)[m]))
    else:
        v = prep.curve.metadata.get("speed_approach")
    if v is None or not v > 0:
        raise FitError(
            f"{prep.source}: EHD fit needs the approach speed: run the 'velocity' "
            "stage or give the metadata 'speed_approach' [m/s]"
        )
    # the whole approach (within fit_range): on a soft wall the apparent contact of the
    # preprocessing lies inside the EHD deformation, and the points beyond it (separation
    # < 0 here, tens of nm at 20-100 um/s on 200 kPa) carry most of the information on E;
    # dropped, E's error grew ~35 x and the fit's scatter depended on the noisy contact
    keep = np.isfinite(sep)
    if fit_range is not None:
        lo, hi = fit_range
        keep &= (sep >= lo) & (sep <= hi)
    return ForceCurveData(
        sep[keep],
        f[keep],
        float(prep.baseline.noise("approach")),
        float(prep.spring_constant),
        float(v),
        prep.curve.metadata.get("probe_radius"),
        prep.source,
    )


#: Smallest central-gap stop of an AFM run [m] (below it continuum lubrication fails).
MIN_STOP_GAP = 1e-9


def _zero_offset_bounds(d_min):
    """Default bounds [m] of the AFM zero offset delta (D = separation - delta).

    On a soft wall the undeformed separation D of the closest points is negative
    (the apex is pressed into the wall while the film, the gap h = D + w, stays
    positive: -38 nm at 100 um/s on 200 kPa with a 10 nm film), so the upper bound
    is not held below the smallest separation ``d_min``: (-max(5 d_min, 50 nm),
    d_min + max(5 d_min, 50 nm)); a ``d_min`` <= 0 (data beyond the apparent contact)
    gives (d_min - reach, d_min + reach), reach = max(5 |d_min|, 50 nm)."""
    reach = max(5.0 * abs(d_min), 50e-9)
    return (min(-reach, d_min - reach), d_min + reach)


def _afm_stop(d_min, fixed_offset, f_big, sigma):
    """Stop conditions of the AFM runs, the same for every trial parameter (so the grid
    and the influence matrix are fixed): the central gap h0 at 0.2 ``d_min`` (with a
    fixed offset below the smallest data point: 0.9 of the gap that leaves, at least
    0.05 ``d_min``) or the force at twice the largest |force| plus 5 sigma, whichever
    comes first. The gap, not the undeformed separation, ends the run: D may go
    negative on a soft wall."""
    if fixed_offset is None:
        gap = 0.2 * d_min
    else:
        gap = max(0.9 * (d_min - fixed_offset), 0.05 * d_min)
    # data beyond the apparent contact (d_min <= 0) say nothing of the smallest gap: the
    # force stop ends the run, the gap stop at 1 nm only guards continuum lubrication
    gap = gap if gap >= MIN_STOP_GAP else MIN_STOP_GAP
    return {"central_gap": float(gap), "force": float(2.0 * f_big + 5.0 * sigma)}


def _monotone_approach(D, F):
    """The part of a run where D strictly decreases (running minimum)."""
    keep = np.zeros(D.size, bool)
    low = np.inf
    for i, d in enumerate(D):
        if d < low:
            keep[i] = True
            low = d
    return D[keep], F[keep]


def _afm_fit(
    curves, radius, s: EhdSettings, *, single, per_curve, baseline, tilt, start_separation
):
    """The AFM problem over one or several approaches (one scene per curve, one grid)
    and its fit; per-curve parameters ``<name>__<i>`` unless ``single``."""
    curves = list(curves)
    if not curves:
        raise FitError("EHD fit: no curves given")
    values, free = dict(s.values), tuple(s.free)
    base = ehd_parameters(s.wall, baseline and single, tilt and single)
    _check_names(base, values, free)
    if not radius > 0:
        raise FitError(f"EHD fit: radius must be > 0 m, got {radius!r}")
    d_cap = 0.1 * radius if s.max_separation is None else float(s.max_separation)
    data, n_far, nominal = [], 0, False
    for i, c in enumerate(curves):
        if not (c.spring_constant > 0 and c.drive_velocity > 0):
            raise FitError(
                f"{c.source}: EHD fit: spring_constant [N/m] and drive_velocity [m/s] "
                f"must be > 0, got {c.spring_constant!r}, {c.drive_velocity!r}"
            )
        D = np.asarray(c.separation, float).ravel()
        F = np.asarray(c.force, float).ravel()
        if D.shape != F.shape:
            raise FitError(f"separation and force differ in length ({D.size} vs {F.size})")
        keep = np.isfinite(D) & np.isfinite(F)
        if s.fit_range is not None:
            keep &= (D >= s.fit_range[0]) & (D <= s.fit_range[1])
        n_far += int(np.count_nonzero(keep & (D > d_cap)))
        keep &= D <= d_cap
        need = len(free) + 3 if single else 3
        if np.count_nonzero(keep) < need:
            raise FitError(
                f"{c.source}: EHD fit: only {np.count_nonzero(keep)} data points with 0 < "
                f"separation <= {d_cap:g} m in the fit range (curve {i}); need at least {need}"
            )
        if c.sigma is None:  # no noise given: a nominal one, errors scaled by chi-square
            nominal = True
            sg = np.full(D.shape, 1e-3 * float(np.max(np.abs(F[keep]))) or 1.0)
        else:
            sg = np.broadcast_to(np.asarray(c.sigma, float), D.shape)
        if np.any(~(sg[keep] > 0)):
            raise FitError(f"{c.source}: sigma must be > 0 everywhere")
        data.append((D[keep], F[keep], np.array(sg[keep])))

    def named(n, i):
        return n if single else f"{n}{_SEP}{i}"

    per = (per_curve or single) and "zero_offset" in free
    off_names = [named("zero_offset", i) for i in range(len(curves))] if per else ["zero_offset"]
    bl_names = [named("baseline_offset", i) for i in range(len(curves))] if baseline else []
    sl_names = [named("baseline_slope", i) for i in range(len(curves))] if tilt else []
    per_curve_kinds = ("zero_offset", "baseline_offset", "baseline_slope")
    names = tuple(n for n in base if n not in per_curve_kinds)
    names += tuple(off_names) + tuple(bl_names) + tuple(sl_names)
    bl_free = bl_names if (not single or "baseline_offset" in free) else []
    sl_free = sl_names if (not single or "baseline_slope" in free) else []
    free_all = (
        tuple(n for n in free if n not in per_curve_kinds)
        + (tuple(off_names) if "zero_offset" in free else ())
        + tuple(bl_free)
        + tuple(sl_free)
    )
    d_min = min(float(d[0].min()) for d in data)
    d_max = max(float(d[0].max()) for d in data)
    t_approach = d_max / min(c.drive_velocity for c in curves)
    defaults = {
        "youngs_modulus": 1e6,
        "retardation_time": 0.0,
        "zero_offset": 0.0,
        "viscosity": s.viscosity,
        "baseline_offset": 0.0,
        "baseline_slope": 0.0,
    }
    if "retardation_time" in free and "retardation_time" not in values:
        defaults["retardation_time"] = 0.1 * t_approach
    start0 = _start_values(tuple(dict.fromkeys(base + ("zero_offset",))), values, defaults)
    start = {n: start0[n] for n in names if n in start0}
    for n in off_names + bl_names + sl_names:
        start[n] = float(values.get(n, start0.get(n.split(_SEP)[0], 0.0)))
    given = dict(s.bounds)
    if per and not single and "zero_offset" in given:
        b = given.pop("zero_offset")
        given.update({n: b for n in off_names})
    f_big = max(float(np.max(np.abs(d[1]))) for d in data)
    default_bounds = {n: _zero_offset_bounds(d_min) for n in off_names}
    default_bounds.update({n: (-f_big, f_big) for n in bl_names})
    default_bounds.update({n: (-f_big / d_max, f_big / d_max) for n in sl_names})
    bounds = _bounds_for(names, free_all, given, default_bounds)
    off_lo = min(bounds.get(n, (start[n],) * 2)[0] for n in off_names)
    off_lo = min(off_lo, min(start[n] for n in off_names))
    stop = _afm_stop(
        d_min,
        None if "zero_offset" in free else max(start[n] for n in off_names),
        f_big,
        max(float(np.max(d[2])) for d in data),
    )
    S0 = start_separation or 1.5 * (d_max - off_lo)
    if S0 >= radius:
        S0 = 0.5 * radius
    physical = [n for n in _PHYSICAL if n in names]
    problems = []
    for c in curves:
        # the same start and stop for every curve: one grid, one influence matrix
        sc = Scene.from_dict(
            {
                "probe": {"radius": float(radius)},
                "fluid": {"viscosity": start["viscosity"]},
                "wall": _wall_dict(s.wall, start, s.poisson_ratio),
                "spring": {"stiffness": float(c.spring_constant)},
                "drive": {
                    "start_separation": float(S0),
                    "velocity": float(c.drive_velocity),
                    "stop": stop,
                },
                "numerics": {
                    "grid_points": s.grid(),
                    "rtol": float(s.rtol),
                    "save_profiles": False,
                },
            }
        )
        problems.append(_Problem(sc, physical, save_profiles=False))

    def predict(vals, runs):
        parts, incomplete = [], []
        for i, res in enumerate(runs):
            Dm, Fm = _monotone_approach(np.asarray(res.D), np.asarray(res.F))
            x = data[i][0] - vals[off_names[i] if per else "zero_offset"]
            incomplete.append(bool(x.min() < Dm[-1] - 1e-15))
            xs = np.clip(x, Dm[-1], Dm[0])
            # monotone cubic in D (linear interpolation between the solver's steps would
            # add an error of ~ (dD/D)^2 F / 4, about a noise level, that jumps with them)
            f = PchipInterpolator(Dm[::-1], Fm[::-1])(xs)
            if bl_names:
                f = f + vals[bl_names[i]]
            if sl_names:
                f = f + vals[sl_names[i]] * data[i][0]
            parts.append(f)
        return np.concatenate(parts), incomplete

    setup = _Setup(
        names=names,
        free=free_all,
        start=start,
        bounds=bounds,
        y=np.concatenate([d[1] for d in data]),
        sigma=np.concatenate([d[2] for d in data]),
        nominal=nominal,
        problems=problems,
        predict=predict,
        residual_definition=_AFM_RESIDUAL,
        uncovered="the closest data",
    )
    out = _fit(setup, s)
    settings = {
        "radius": radius,
        "sigma": "nominal" if nominal else "given",
        "start_separation": S0,
        "stop": dict(stop),
        "max_separation": d_cap,
        "dropped_far_points": n_far,
    }
    return out, setup, data, settings


def _afm_arrays(out, setup, data, suffix):
    """The arrays of an AFM fit: data, model, rigid prediction, residual, sigma; per run
    ``model_separation<suffix(i)>``, ``model_series_force``, ``model_central_deformation``."""
    if out.best is None:
        return {}, {}
    arrays = {
        "separation": (np.concatenate([d[0] for d in data]), "m"),
        "force": (setup.y, "N"),
        "model_force": (out.model, "N"),
        "rigid_force": (out.rigid, "N"),
        "residual": ((setup.y - out.model) / setup.sigma, ""),
        "sigma": (np.asarray(setup.sigma, float), "N"),
    }
    stats = {}
    for i, br in enumerate(out.best_runs):
        arrays[f"model_separation{suffix(i)}"] = (np.asarray(br.D), "m")
        arrays[f"model_series_force{suffix(i)}"] = (np.asarray(br.F), "N")
        arrays[f"model_central_deformation{suffix(i)}"] = (np.asarray(br.w0), "m")
        stats[f"central_deformation_at_closest{suffix(i)}"] = float(br.w0[-1])
    return arrays, stats


def fit_force_curve(
    separation,
    force,
    *,
    radius: float,
    spring_constant: float,
    drive_velocity: float,
    sigma=None,
    start_separation: float | None = None,
    settings: EhdSettings | None = None,
    **options,
) -> EhdFitResult:
    """Fit the EHD solver to the approach of an AFM force curve.

    A thin adapter of the one EHD fit (the registry's ``ehd`` model, settings
    :class:`~ehd_pipeline.analysis._ehd_settings.EhdSettings`).

    Parameters
    ----------
    separation, force : array_like
        Data separation [m] (tip position - apparent contact) and force [N]
        of the approach (any order; points with separation <= 0 or outside
        ``fit_range`` [m, m] are dropped).
    radius, spring_constant, drive_velocity : float
        Probe radius [m], cantilever stiffness [N/m], base approach speed [m/s] (> 0).
    sigma : float or array_like, optional
        Force noise [N]. Without it the residual is scaled by 1e-3 of the
        largest |force| and only the chi-square-scaled errors mean anything.
    start_separation : float, optional
        Start of the run [m] (default 1.5 x the largest corrected separation).
    settings : EhdSettings, optional
        The fit settings; ``**options`` (the same names: ``wall``, ``viscosity``,
        ``values``, ``free``, ``bounds``, ``grid_points``, ``max_nfev``, ...)
        replace single ones. ``values``: start (free) or fixed values by canonical
        name; ``youngs_modulus`` defaults to 1 MPa, ``retardation_time`` to 0
        (elastic; start 0.1 x the approach time when freed), ``zero_offset`` to 0.
        ``free`` may name ``baseline_offset`` [N] (a constant force added to the
        model: what the far-field baseline correction left, see
        :func:`fit_force_curves_global`; or fix it in ``values``). ``bounds``: the
        zero offset defaults to (-max(5 D_min, 50 nm), D_min + max(5 D_min, 50 nm)),
        D_min the smallest fitted separation: on a soft wall the undeformed
        separation D = separation - zero_offset of the closest points is negative
        while the gap stays positive (the run ends at a central gap of 0.2 D_min or
        at twice the largest force); the baseline offset to +- the largest |force|.
        ``max_separation``: points farther out are dropped (default 0.1 x radius:
        lubrication needs D << R); their number is in
        ``settings["dropped_far_points"]``. ``discretisation_check``: the best fit
        re-solved with 2 x ``grid_points`` and ``rtol`` / 4; the parameter shift
        that gives (linearised refit) is the discretisation error, separately from
        the standard error: ``fit.uncertainty_terms["discretisation"]``,
        ``statistics["discretisation_error_<name>"]``.

    Returns
    -------
    EhdFitResult
        ``arrays``: ``separation``, ``force`` (the fitted data), ``model_force``,
        ``rigid_force`` (the rigid-wall prediction with the same fluid, drive and
        zero offset), ``residual`` ((data - model)/sigma) and ``sigma`` [N],
        ``model_separation`` and ``model_series_force`` (the best-fit run: D and F along the approach),
        ``model_central_deformation`` (w0 along the run).
    """
    s = settings_of(settings, options)
    values, free = dict(s.values), tuple(s.free)
    baseline = "baseline_offset" in free or "baseline_offset" in values
    tilt = "baseline_slope" in free or "baseline_slope" in values
    D = np.asarray(separation, float).ravel()
    F = np.asarray(force, float).ravel()
    if D.shape != F.shape:
        raise FitError(f"separation and force differ in length ({D.size} vs {F.size})")
    if not (radius > 0 and spring_constant > 0 and drive_velocity > 0):
        raise FitError(
            "EHD fit: radius [m], spring_constant [N/m] and drive_velocity [m/s] "
            f"must be > 0, got {radius!r}, {spring_constant!r}, {drive_velocity!r}"
        )
    curve = ForceCurveData(D, F, sigma, spring_constant, drive_velocity, radius, "force curve")
    out, setup, data, extra = _afm_fit(
        [curve],
        radius,
        s,
        single=True,
        per_curve=False,
        baseline=baseline,
        tilt=tilt,
        start_separation=start_separation,
    )
    extra.update(data="force_curve", spring_constant=spring_constant, drive_velocity=drive_velocity)
    arrays, stats = _afm_arrays(out, setup, data, lambda i: "")
    if out.best_runs:
        extra["scene"] = out.best_runs[0].scene.to_dict()
    return _result(
        "force_curve", s, out, arrays, stats, extra, out.best_runs[0] if out.best_runs else None
    )


def fit_force_curves_global(
    curves: Sequence[ForceCurveData],
    *,
    radius: float,
    zero_offset: str = "shared",
    baseline_offset: bool = False,
    baseline_slope: bool = False,
    settings: EhdSettings | None = None,
    **options,
) -> EhdFitResult:
    r"""One EHD fit over the approaches of several curves of a run (several speeds).

    A thin adapter of the one EHD fit (the registry's ``ehd`` model, settings
    :class:`~ehd_pipeline.analysis._ehd_settings.EhdSettings`).

    Why a global fit: on one curve the modulus and the zero of separation are
    nearly degenerate (a softer wall and a contact further in both lower the
    force at small apparent separation; correlation ~ -0.95 to -1, so a
    single-curve fit is often ``unidentifiable`` or biased). The deformation
    grows with the approach speed (the drainage pressure scales with V), a
    shift of the zero does not: curves at several speeds separate the two.

    Shared and per-curve parameters. ``youngs_modulus``, ``layer_thickness``,
    ``retardation_time`` and ``viscosity`` (when free) are material and
    fluid properties: shared. ``zero_offset``: by default (``"shared"``) one
    offset for the run. The curves of one run are taken on one spot of one
    surface, so the undeformed wall sits at one tip position; the wall is
    elastic (it recovers between curves) and the solver's D is measured from
    the *undeformed* wall, so a speed-dependent apparent contact is the
    deformation the model predicts, not a different zero. This needs the
    separations of all curves in one frame (tip position minus one common
    reference, :func:`force_curve_data` with ``reference``), not each
    relative to its own apparent contact, which moves with the speed exactly
    as the deformation does and would bring the degeneracy back. Use
    ``"per_curve"`` (names ``zero_offset__<i>``) only when the piezo drifts
    between curves (different spots, thermal drift of the z axis); that
    gives up the shared-zero constraint and with it most of the separation
    of E from the offsets.

    Parameters
    ----------
    curves : sequence of ForceCurveData
        The approaches (separation [m] in the common frame, force [N],
        sigma [N], spring constant [N/m], base speed [m/s] each).
    radius : float
        Probe radius [m] (one probe per run).
    zero_offset : {"shared", "per_curve"}
    baseline_offset : bool
        Fit a constant force offset per curve (``baseline_offset__<i>`` [N],
        added to the model). The baseline correction takes the force in a
        far-field region as zero, but the drainage force of the sphere there
        is not (6 pi mu R^2 V / D is tens of pN at D of a few um for R =
        10 um, V = 10 um/s, growing with V and seen as a drag-like offset of
        opposite sign on approach and retract); the correction then leaves a
        speed-dependent constant force error near the wall, which biases E and
        the zero unless fitted. A constant does not mimic the 1/D drainage or
        the deformation, so it costs little precision.
    baseline_slope : bool
        Fit a residual linear baseline per curve too (``baseline_slope__<i>`` [N/m] x
        the data separation). The preprocessing's tilt comes from a far-field region
        with noise: its random error is a force error linear in separation and common
        to all fitted points of the curve (a few pN over a micron with 10 pN noise),
        which the fit's covariance does not see unless the slope is fitted; left out,
        the stated error of E was ~1.4 x too small over noise draws.
    settings, **options
        As in :func:`fit_force_curve` (``free`` names canonical parameters;
        with ``"per_curve"`` a free ``zero_offset`` becomes one per curve).

    Returns
    -------
    EhdFitResult
        ``kind = "force_curves"``. ``arrays``: the concatenated fitted data
        ``separation`` (common frame), ``force``, ``model_force``,
        ``rigid_force``, ``residual`` ((data - model)/sigma), ``sigma`` [N], with
        ``curve_index`` (position in ``curves``) and ``velocity`` [m/s] per point; per curve ``i`` the
        best-fit run ``model_separation_<i>``, ``model_series_force_<i>``,
        ``model_central_deformation_<i>``. ``statistics``: chi-square, the
        deformation signal of all curves, ``central_deformation_at_closest_<i>``.

    Notes
    -----
    Elastic matrix once per fit: every curve's scene gets the same start
    separation and stop separation (and grid points, radius, wall), so the
    solver's grid, and with it the influence matrix, is the same for all
    curves and all trial parameters (``influence_builds`` = 1 for a half-space
    fit). The solves are memoised per curve by the physical parameters: a
    change of a zero offset only shifts the data axis.
    """
    s = settings_of(settings, options)
    if zero_offset not in ("shared", "per_curve"):
        raise ConfigError(f"zero_offset must be 'shared' or 'per_curve', got {zero_offset!r}")
    curves = list(curves)
    missing = [c.source for c in curves if c.sigma is None]
    if missing:
        raise FitError(f"global EHD fit: give the force noise sigma [N] of {', '.join(missing)}")
    out, setup, data, extra = _afm_fit(
        curves,
        radius,
        s,
        single=False,
        per_curve=zero_offset == "per_curve",
        baseline=bool(baseline_offset),
        tilt=bool(baseline_slope),
        start_separation=None,
    )
    extra.update(
        data="force_curves",
        zero_offset=zero_offset,
        baseline_offset=bool(baseline_offset),
        baseline_slope=bool(baseline_slope),
        spring_constants=[c.spring_constant for c in curves],
        drive_velocities=[c.drive_velocity for c in curves],
        sources=[c.source for c in curves],
    )
    arrays, stats = _afm_arrays(out, setup, data, lambda i: f"_{i}")
    if out.best_runs:
        arrays["curve_index"] = (
            np.concatenate([np.full(d[0].size, i) for i, d in enumerate(data)]),
            "",
        )
        arrays["velocity"] = (
            np.concatenate([np.full(d[0].size, c.drive_velocity) for d, c in zip(data, curves)]),
            "m/s",
        )
        stats["n_curves"] = float(len(data))
        extra["scene"] = out.best_runs[0].scene.to_dict()
    return _result(
        "force_curves", s, out, arrays, stats, extra, out.best_runs[0] if out.best_runs else None
    )


# ----------------------------------------------------------------------------- SFA
def _profile_coordinates(profiles):
    """|r| [m] of the profile positions (lateral positions -> |x|)."""
    r = np.asarray(profiles.r, float)
    coord = profiles.metadata.get("coordinate", "radial")
    if coord not in ("radial", "lateral"):
        raise FitError(
            f"{profiles.metadata.get('path', '?')}: metadata 'coordinate' must be "
            f"'radial' or 'lateral', got {coord!r}"
        )
    if coord == "radial" and np.any(r < 0):
        raise FitError(
            f"{profiles.metadata.get('path', '?')}: negative r positions with "
            "coordinate 'radial'; set metadata coordinate='lateral' for signed "
            "positions along the slit"
        )
    return np.abs(r), coord


def _interp_weights(grid_r, r):
    """Matrix W (N x n_r) with (f on the grid) @ W = f linearly interpolated at r."""
    N = grid_r.size
    W = np.zeros((N, r.size))
    j = np.clip(np.searchsorted(grid_r, r, side="right") - 1, 0, N - 2)
    a = (r - grid_r[j]) / (grid_r[j + 1] - grid_r[j])
    W[j, np.arange(r.size)] = 1.0 - a
    W[j + 1, np.arange(r.size)] += a
    return W


def _drive_from_series(profiles, t0, t_last, motor_sign):
    s = profiles.series
    if "motor_position" not in s or "time" not in s:
        raise FitError(
            f"{profiles.metadata.get('path', '?')}: the SFA fit needs the drive: the "
            "series 'motor_position' vs 'time', or a constant drive_velocity [m/s] "
            "in the fit settings"
        )
    ts = np.asarray(s["time"], float)
    m = motor_sign * np.asarray(s["motor_position"], float)
    if ts[0] > t0 or ts[-1] < t_last:
        raise FitError(
            f"{profiles.metadata.get('path', '?')}: the motor series covers "
            f"{ts[0]:g}-{ts[-1]:g} s but the fitted profiles span {t0:g}-{t_last:g} s"
        )
    inside = (ts > t0) & (ts < t_last)
    tt = np.concatenate([[t0], ts[inside], [t_last]])
    zz = np.interp(tt, ts, m) - float(np.interp(t0, ts, m))
    return tt, zz


def _rigid_offset_estimate(h_c, tt, zz, v_init, lead_in, radius, mu, k):
    """Start value of the SFA zero offset: the drive offset delta for which a rigid
    wall (quasi-static Reynolds drainage on the spring, 6 pi mu R^2 (-dD/dt)/D =
    k (D - Z)) reaches the measured central thickness h_c at t0."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    c6 = 6.0 * math.pi * mu * radius**2
    if not v_init > 0:
        return 0.0

    def D_at_t0(delta):
        L = max(lead_in * h_c, math.sqrt(h_c**2 + 20.0 * c6 * v_init / k) - h_c)
        L += max(delta, 0.0)
        T = L / v_init
        Zs = h_c - delta + L

        def rhs(tau, y):
            Z = Zs - v_init * tau
            D = max(y[0], 1e-12)
            return [-k * D * (D - Z) / c6]

        sol = solve_ivp(rhs, (0.0, T), [Zs], method="LSODA", rtol=1e-8, atol=1e-12 * h_c)
        return float(sol.y[0, -1]) - h_c

    hi = max(h_c, c6 * v_init / (k * h_c))
    try:
        lo_v, hi_v = D_at_t0(-0.5 * h_c), D_at_t0(10 * hi)
        if lo_v * hi_v > 0:
            return 0.0
        return float(brentq(D_at_t0, -0.5 * h_c, 10 * hi, xtol=1e-3 * h_c))
    except (ValueError, RuntimeError):
        return 0.0


def fit_film_profiles(
    profiles,
    *,
    radius: float | None = None,
    spring_constant: float | None = None,
    drive_velocity: float | None = None,
    motor_sign: float = 1.0,
    time_range=None,
    r_range=None,
    lead_in: float = 0.25,
    settings: EhdSettings | None = None,
    **options,
) -> EhdFitResult:
    """Fit the EHD solver to SFA film profiles h(r, t) (see the module docstring).

    Parameters
    ----------
    profiles : FilmProfiles
        Measured h [m] (NaN = no fringe), optional ``h_err`` [m], the series
        ``motor_position`` vs ``time`` (unless ``drive_velocity`` is given),
        metadata ``radius_of_curvature``, ``spring_constant``, ``viscosity``,
        ``layer_thickness`` (used when not given here), ``coordinate``.
    radius, spring_constant : float, optional
        [m], [N/m]; default: the profiles' metadata (and the viscosity [Pa s], unless
        the settings give it).
    drive_velocity : float, optional
        Constant approach speed of the drive [m/s] (> 0 approaches), instead of
        the motor series.
    motor_sign : {1, -1}
        +1: the motor position points away from the wall (decreases on approach).
    settings, **options
        As in :func:`fit_force_curve` (a thin adapter of the same one EHD fit); the
        zero offset is the distance of the actual drive from the nominal one (module
        docstring), started at the rigid-wall estimate unless given.
    time_range : (float, float), optional
        Profiles fitted [s]; ``r_range``: (min, max) of |r| fitted [m].
    lead_in : float
        Minimum lead-in distance of the run before the first profile, in
        units of h_c(t_0) (used when the drive approaches at t_0; longer when
        the transient needs it, see the module docstring).

    Returns
    -------
    EhdFitResult
        ``arrays``: ``t``, ``r`` (|r| used), ``h`` (measured, fitted times),
        ``model_h``, ``rigid_h`` (n_t x n_r, at every position, also where h
        is NaN; the rigid prediction is NaN after its run reached the
        minimum-gap stop), ``residual`` ((data - model)/sigma, NaN where not fitted),
        ``sigma`` [m] (NaN where not fitted),
        ``model_h0``, ``rigid_h0`` (central gaps), ``model_w0``,
        ``model_r_hmin`` (radius of the minimum gap: > 0 = dimpled),
        ``model_dimpled`` and ``measured_dimpled`` (1/0
        per time: the minimum lies off the axis, for the data by more than
        2 sigma). ``statistics``: ``model_dimple_onset_time`` and
        ``measured_dimple_onset_time`` [s] (NaN: never), chi-square,
        ``deformation_signal``.
    """
    s = settings_of(settings, options)
    wall = s.wall
    if motor_sign not in (1, -1, 1.0, -1.0):
        raise ConfigError(f"motor_sign must be +1 or -1, got {motor_sign!r}")
    values = dict(s.values)
    free = tuple(s.free)
    names = ehd_parameters(wall)
    _check_names(names, values, free)
    meta = profiles.metadata
    source = meta.get("path", "?")
    radius = radius if radius is not None else meta.get("radius_of_curvature")
    spring_constant = (
        spring_constant if spring_constant is not None else meta.get("spring_constant")
    )
    viscosity = s.viscosity if s.viscosity is not None else meta.get("viscosity")
    missing = [
        n
        for n, v in (("radius_of_curvature", radius), ("spring_constant", spring_constant))
        if v is None
    ]
    if missing:
        raise FitError(
            f"{source}: the SFA fit needs {', '.join(missing)}: give it as an "
            "argument or in the profiles' metadata"
        )
    if wall == "layer" and "layer_thickness" not in values and meta.get("layer_thickness"):
        values["layer_thickness"] = float(meta["layer_thickness"])
    r_abs, coord = _profile_coordinates(profiles)
    t_all = np.asarray(profiles.t, float)
    tsel = np.ones(t_all.size, bool)
    if time_range is not None:
        tsel &= (t_all >= time_range[0]) & (t_all <= time_range[1])
    rsel = np.ones(r_abs.size, bool)
    if r_range is not None:
        rsel &= (r_abs >= r_range[0]) & (r_abs <= r_range[1])
    t = t_all[tsel]
    h = np.asarray(profiles.h, float)[np.ix_(tsel, rsel)]
    r = r_abs[rsel]
    if profiles.h_err is not None:
        he = np.asarray(profiles.h_err, float)[np.ix_(tsel, rsel)]
        fin = np.isfinite(he) & (he > 0)
        if not np.any(fin):
            he = None
        else:
            he = np.where(fin, he, float(np.median(he[fin])))
    else:
        he = None
    nominal = he is None
    sig = np.full(h.shape, 1e-9) if nominal else he
    mask = np.isfinite(h)
    if t.size < 1 or np.count_nonzero(mask) < len(free) + 3:
        raise FitError(
            f"{source}: the SFA fit has {np.count_nonzero(mask)} finite points in "
            f"the selected range; need at least {len(free) + 3}"
        )
    # the first fitted profile: central thickness (apex) h_c(t0)
    rows = np.flatnonzero(mask.any(axis=1))
    t, h, sig, mask = t[rows], h[rows], sig[rows], mask[rows]
    t0, t_last = float(t[0]), float(t[-1])
    j = int(np.flatnonzero(mask[0])[np.argmin(r[mask[0]])])
    h_c = float(h[0, j] - r[j] ** 2 / (2.0 * radius))
    mu0 = viscosity if viscosity is not None else parameter_spec("viscosity").default
    mu_start = float(values.get("viscosity", mu0))
    # the nominal drive Zrel(t) (0 at t0) and the approach speed at t0
    if drive_velocity is not None:
        if drive_velocity == 0:
            raise ConfigError("drive_velocity must be non-zero [m/s]")
        linear, v_init = True, float(drive_velocity)
        tt = np.array([t0, t_last]) if t_last > t0 else np.array([t0, t0 + 1.0])
        zz = -v_init * (tt - t0)
    else:
        tt, zz = _drive_from_series(profiles, t0, max(t_last, t0), motor_sign)
        if tt.size < 2 or tt[-1] <= tt[0]:
            raise FitError(
                f"{source}: one profile time only and no drive_velocity: the drive speed is unknown"
            )
        slope, icpt = np.polyfit(tt, zz, 1)
        span = max(float(np.ptp(zz)), 1e-30)
        linear = float(np.max(np.abs(zz - (slope * tt + icpt)))) <= 1e-3 * span
        v_init = -float(slope) if linear else -float((zz[1] - zz[0]) / (tt[1] - tt[0]))
    # lead-in: the run starts at rest L further out (fixed for all trial offsets)
    defaults = {"youngs_modulus": 1e6, "retardation_time": 0.0, "viscosity": mu0}
    if "zero_offset" not in values:
        defaults["zero_offset"] = _rigid_offset_estimate(
            h_c, tt, zz, v_init, lead_in, radius, mu_start, spring_constant
        )
    if "retardation_time" in free and "retardation_time" not in values:
        defaults["retardation_time"] = 0.1 * max(t_last - t0, 1e-6)
    start = _start_values(names, values, defaults)
    d0 = start["zero_offset"]
    half = max(0.5 * h_c, 0.5 * abs(d0))
    bounds = _bounds_for(names, free, s.bounds, {"zero_offset": (d0 - half, d0 + half)})
    off_lo, off_hi = bounds.get("zero_offset", (d0, d0))
    L = 0.0
    if v_init > 0:
        # the start-from-rest transient decays like exp(-int k D dD / (6 pi mu R^2 v)):
        # start where that integral up to h_c is >= 10 (and >= lead_in x h_c out)
        c6v = 6.0 * math.pi * mu_start * radius**2 * v_init
        L = max(lead_in * h_c, math.sqrt(h_c**2 + 20.0 * c6v / spring_constant) - h_c)
        L += max(off_hi, d0, 0.0)
    t_start = t0 - (L / v_init if v_init > 0 else 0.0)
    Z_ref = h_c
    Z_start = Z_ref + L
    t_data = t - t_start
    z_top = Z_start - min(off_lo, start["zero_offset"])
    fine = 0.2 * float(np.nanmin(np.where(mask, h, np.nan)))
    table_positions = None
    if not linear:
        # with the spring the drive may go below the undeformed wall (the spring
        # deflection F/k holds the surfaces apart); only the start must be out of contact
        table_positions = Z_ref + zz
    fine = max(fine, 1.01e-3 * z_top)
    r_max = max(12.0 * math.sqrt(2.0 * radius * z_top), 1.2 * float(r.max()))
    if r_max >= radius:
        r_max = 0.5 * radius
    if float(r.max()) >= r_max:
        raise FitError(
            f"{source}: profile positions up to {r.max():g} m exceed the model "
            f"domain ({r_max:g} m); limit r_range"
        )
    if linear:
        drive = {
            "start_separation": float(Z_start - start["zero_offset"]),
            "velocity": float(v_init),
            "stop": {"time": float(t_data[-1]), "minimum_gap": float(fine)},
        }

        def scene_for(vals):
            return {"drive.start_separation": float(Z_start - vals["zero_offset"])}
    else:
        times = [0.0] + list(tt - t_start) if L > 0 else list(tt - t_start)
        pos0 = [Z_start] + list(table_positions) if L > 0 else list(table_positions)
        times, pos0 = [float(x) for x in times], np.asarray(pos0, float)

        def table(off):
            return {"time": times, "position": [float(x) for x in pos0 - off]}

        drive = {"table": table(start["zero_offset"]), "stop": {"minimum_gap": float(fine)}}

        def scene_for(vals):
            return {"drive.table": table(vals["zero_offset"])}

    scene = Scene.from_dict(
        {
            "probe": {"radius": float(radius)},
            "fluid": {"viscosity": start["viscosity"]},
            "wall": _wall_dict(wall, start, s.poisson_ratio),
            "spring": {"stiffness": float(spring_constant)},
            "drive": drive,
            "numerics": {
                "grid_points": s.grid(),
                "rtol": float(s.rtol),
                "r_max": r_max,
            },
        }
    )
    physical = [n for n in _PHYSICAL if n in names]
    problem = _Problem(
        scene, physical, save_profiles=True, scene_for=scene_for, key_names=("zero_offset",)
    )
    state = {"W": None}

    @dataclass(frozen=True)
    class _Profiles:
        """The model at the measured (t, r): h [m], whether the run ended before the last
        profile, the run's unique times, their indices and the query times [s]."""

        h: np.ndarray
        incomplete: bool
        times: np.ndarray
        index: np.ndarray
        query: np.ndarray

    def model_full(res) -> _Profiles:
        grid_r = np.asarray(res.r)
        if state["W"] is None or state["W"].shape[0] != grid_r.size:
            state["W"] = _interp_weights(grid_r, r)
        ts, idx = np.unique(np.asarray(res.t), return_index=True)
        hp = np.asarray(res.h)[idx]
        tq = t_data
        incomplete = tq[-1] > ts[-1] * (1 + 1e-9) + 1e-300
        tq = np.minimum(tq, ts[-1])
        if ts.size >= 2:
            Ht = PchipInterpolator(ts, hp, axis=0)(tq)
        else:
            Ht = np.repeat(hp[:1], tq.size, axis=0)
        return _Profiles(Ht @ state["W"], bool(incomplete), ts, idx, tq)

    def predict(vals, runs):
        m = model_full(runs[0])
        return m.h[mask], [m.incomplete]

    hm, sm = h[mask], sig[mask]
    setup = _Setup(
        names=names,
        free=free,
        start=start,
        bounds=bounds,
        y=hm,
        sigma=sm,
        nominal=nominal,
        problems=[problem],
        predict=predict,
        residual_definition=_SFA_RESIDUAL,
        uncovered="the last profiles",
    )
    out = _fit(setup, s)
    extra = {
        "data": "film_profiles",
        "coordinate": coord,
        "radius": float(radius),
        "spring_constant": float(spring_constant),
        "drive": "velocity" if linear else "table",
        "drive_velocity": float(v_init),
        "motor_sign": float(motor_sign),
        "lead_in": lead_in,
        "t_start": t_start,
        "nominal_drive_at_t0": Z_ref,
        "time_range": None if time_range is None else list(time_range),
        "r_range": None if r_range is None else list(r_range),
        "sigma": "nominal" if nominal else "h_err",
    }
    if out.best is None:
        return _result("film_profiles", s, out, {}, {}, extra)
    best_res, rigid_res = out.best_runs[0], out.rigid_runs[0]
    best_m = model_full(best_res)
    model_h, ts, idx, tq = best_m.h, best_m.times, best_m.index, best_m.query
    rigid_m = model_full(rigid_res)
    rigid_h, ts_r, idx_r, tq_r = rigid_m.h, rigid_m.times, rigid_m.index, rigid_m.query
    rigid_h0 = np.interp(tq_r, ts_r, np.asarray(rigid_res.h0)[idx_r])
    # the rigid run stops at the minimum-gap stop (a rigid film thins faster): NaN after
    # its end in the stored prediction, not its last profile repeated
    rigid_over = t_data > ts_r[-1] * (1 + 1e-9) + 1e-300
    rigid_show = np.array(rigid_h, float)
    rigid_show[rigid_over] = np.nan
    rigid_h0 = np.where(rigid_over, np.nan, rigid_h0)

    def series_at(name):
        return np.interp(tq, ts, np.asarray(getattr(best_res, name))[idx])

    r_hmin = np.asarray(best_res.r_hmin)[idx]
    j_near = np.clip(np.searchsorted(ts, tq), 0, ts.size - 1)
    model_r_hmin = r_hmin[j_near]
    model_dimpled = (model_r_hmin > 0).astype(float)
    measured_dimpled = np.zeros(t.size)
    for i in range(t.size):
        fin = np.flatnonzero(mask[i])
        if fin.size < 2:
            continue
        ic = fin[np.argmin(r[fin])]
        im = fin[np.argmin(h[i, fin])]
        if r[im] > r[ic] and h[i, im] < h[i, ic] - 2.0 * math.hypot(sig[i, im], sig[i, ic]):
            measured_dimpled[i] = 1.0

    def onset(flags):
        hit = np.flatnonzero(flags > 0)
        return float(t[hit[0]]) if hit.size else float("nan")

    stats = {
        "model_dimple_onset_time": onset(model_dimpled),
        "measured_dimple_onset_time": onset(measured_dimpled),
    }
    res_full = np.full(h.shape, np.nan)
    res_full[mask] = (hm - model_h[mask]) / sm
    sig_full = np.full(h.shape, np.nan)
    sig_full[mask] = sm
    extra["scene"] = best_res.scene.to_dict()
    arrays = {
        "t": (t, "s"),
        "r": (r, "m"),
        "h": (h, "m"),
        "model_h": (model_h, "m"),
        "rigid_h": (rigid_show, "m"),
        "rigid_h0": (rigid_h0, "m"),
        "residual": (res_full, ""),
        "sigma": (sig_full, "m"),
        "model_h0": (series_at("h0"), "m"),
        "model_w0": (series_at("w0"), "m"),
        "model_r_hmin": (model_r_hmin, "m"),
        "model_dimpled": (model_dimpled, ""),
        "measured_dimpled": (measured_dimpled, ""),
    }
    return _result("film_profiles", s, out, arrays, stats, extra, best_res)


# ----------------------------------------------------------------------------- contact point
def ehd_contact(
    data,
    *,
    youngs_modulus,
    youngs_modulus_stderr=0.0,
    poisson_ratio=0.5,
    wall="half_space",
    layer_thickness=None,
    retardation_time=0.0,
    viscosity=8.9e-4,
    radius=None,
    velocity=None,
    base_method="constant_compliance",
    shift="separation",
    contact_force=None,
    contact_gap=1e-9,
    grid_points=48,
    rtol=1e-4,
):
    r"""EHD-corrected contact point of a curve on a soft wall (contact method ``"ehd"``).

    The base method (``base_method``, default constant compliance) gives the
    *apparent* contact x_a (tip position) with uncertainty u_a; ``F_c`` is the
    measured force there (``contact_force`` overrides it; at least 3 x the
    baseline noise). The solver, with the fitted ``youngs_modulus`` (and
    wall, layer thickness, retardation time), the spring constant of the
    curve, the base approach speed (``velocity``, default the median
    -dh/dt of the segment) and ``viscosity``, runs the approach from rest at
    min(0.2 R, 2 um) until the force reaches F_c (or the central gap
    ``contact_gap``). Then

    * ``shift="separation"`` (default): the solver says the sphere apex is
      D(F_c) = h0 - w0 from the *undeformed* wall when the force is F_c
      (h0 the remaining film, w0 the central deformation), so the
      undeformed wall is at position = x_a - D(F_c) (tip positions point away
      from the sample). This holds whatever the base method marks (the
      film need not have closed);
    * ``shift="deformation"``: the limit of a closed film (h0 = 0 at the
      apparent contact, as a hard-wall extrapolation assumes): position =
      x_a + w0(F_c).

    Uncertainty: u_a, the change of the shift when E moves by
    ``youngs_modulus_stderr`` (one more solve), the solver tolerance
    (rtol x shift) and (``separation``) the change of D along the model
    curve when F_c moves by the baseline noise, in quadrature.

    Returns
    -------
    ContactEstimate
        ``details``: apparent position and method, shift [m], contact force
        [N], the model's central gap, separation and deformation at the stop,
        solver status.
    """
    if shift not in ("deformation", "separation"):
        raise ConfigError(
            f"contact method 'ehd': shift must be 'deformation' or 'separation', got {shift!r}"
        )
    if base_method == "ehd":
        raise ConfigError("contact method 'ehd': base_method cannot be 'ehd' itself")
    if wall not in EHD_WALLS:
        raise ConfigError(f"contact method 'ehd': wall must be one of {EHD_WALLS}, got {wall!r}")
    if wall == "layer" and layer_thickness is None:
        raise ConfigError("contact method 'ehd': wall 'layer' needs the option layer_thickness [m]")
    apparent = _contact.find_contact(data, base_method)
    radius = data.probe_radius if radius is None else radius
    if radius is None:
        raise FitError(
            f"{data.source}: contact method 'ehd' needs the probe radius: set its "
            "option 'radius' [m] or the metadata 'probe_radius'"
        )
    if velocity is None:
        t = np.asarray(data.time, float)
        hgt = np.asarray(data.height, float)
        ok = np.diff(t) > 0
        speeds = -np.diff(hgt)[ok] / np.diff(t)[ok]
        velocity = float(np.median(speeds)) if speeds.size else float("nan")
    if not (velocity > 0):
        raise FitError(
            f"{data.source}: contact method 'ehd' needs an approaching base speed "
            f"(> 0 m/s), got {velocity!r}; set the option 'velocity'"
        )
    f_meas = float(np.asarray(data.force)[apparent.index])
    F_c = float(contact_force) if contact_force is not None else max(f_meas, 3.0 * data.noise)
    start = min(0.2 * radius, 2e-6)
    w = {
        "model": wall,
        "youngs_modulus": float(youngs_modulus),
        "poisson_ratio": float(poisson_ratio),
    }
    if wall == "layer":
        w["thickness"] = float(layer_thickness)
    if retardation_time:
        w["retardation_time"] = float(retardation_time)
    scene = Scene.from_dict(
        {
            "probe": {"radius": float(radius)},
            "fluid": {"viscosity": float(viscosity)},
            "wall": w,
            "spring": {"stiffness": float(data.spring_constant)},
            "drive": {
                "start_separation": start,
                "velocity": float(velocity),
                "stop": {"force": F_c, "central_gap": float(contact_gap)},
            },
            "numerics": {
                "grid_points": int(grid_points),
                "rtol": float(rtol),
                "save_profiles": False,
            },
        }
    )

    def run(E):
        res = solve(scene.replace(**{"wall.youngs_modulus": float(E)}), save_profiles=False)
        if not res.success:
            raise FitError(
                f"{data.source}: contact method 'ehd': the solver run ended with "
                f"{res.status}: {res.message}"
            )
        s = float(res.w0[-1]) if shift == "deformation" else -float(res.D[-1])
        return s, res

    s, res = run(youngs_modulus)
    u_E = 0.0
    if youngs_modulus_stderr and youngs_modulus_stderr > 0:
        s2, _ = run(youngs_modulus + youngs_modulus_stderr)
        u_E = abs(s2 - s)
    u = math.sqrt(apparent.uncertainty**2 + u_E**2 + (rtol * abs(s)) ** 2)
    position = apparent.position + s
    index = int(np.argmin(np.abs(np.asarray(data.tip_position) - position)))
    reached = "force" if abs(float(res.F[-1]) - F_c) <= 1e-3 * F_c else "central_gap"
    # the noise of the contact force moves the point along the model curve
    Dm, Fm = _monotone_approach(np.asarray(res.D), np.asarray(res.F))
    F_lo = max(F_c - data.noise, float(Fm[0]))
    u_F = abs(float(np.interp(F_lo, Fm, Dm)) - float(Dm[-1])) if np.all(np.diff(Fm) > 0) else 0.0
    u = math.hypot(u, u_F) if shift == "separation" else u
    return _contact.ContactEstimate(
        "ehd",
        float(position),
        float(u),
        index,
        data.segment,
        {
            "apparent_position": float(apparent.position),
            "apparent_method": base_method,
            "apparent_uncertainty": float(apparent.uncertainty),
            "shift": float(s),
            "shift_uncertainty_from_modulus": float(u_E),
            "contact_force": F_c,
            "stop_reached": reached,
            "model_central_gap": float(res.h0[-1]),
            "model_separation": float(res.D[-1]),
            "model_central_deformation": float(res.w0[-1]),
            "youngs_modulus": float(youngs_modulus),
            "velocity": float(velocity),
            "solver_status": res.status,
        },
    )


def _ehd_contact_method(data, **options):
    if options.get("youngs_modulus") is None:
        raise ConfigError(
            "contact method 'ehd' needs the option youngs_modulus [Pa] (the "
            "fitted modulus, e.g. from fit_force_curve)"
        )
    return ehd_contact(data, **options)


_EHD_CONTACT_OPTIONS = (
    Option(
        "youngs_modulus",
        None,
        "Pa",
        "fitted Young's modulus of the wall (required)",
        exclusive_minimum=True,
        minimum=0.0,
        allow_none=True,
    ),
    Option("youngs_modulus_stderr", 0.0, "Pa", "its standard error (propagated)", minimum=0.0),
    Option("poisson_ratio", 0.5, "", "Poisson ratio of the wall", minimum=-1.0, maximum=0.5),
    Option("wall", "half_space", "", "wall model", kind="str", choices=("half_space", "layer")),
    Option(
        "layer_thickness",
        None,
        "m",
        "layer thickness (wall 'layer')",
        exclusive_minimum=True,
        minimum=0.0,
        allow_none=True,
    ),
    Option(
        "retardation_time", 0.0, "s", "Kelvin-Voigt retardation time (0 = elastic)", minimum=0.0
    ),
    Option("viscosity", 8.9e-4, "Pa s", "liquid viscosity", exclusive_minimum=True, minimum=0.0),
    Option(
        "radius",
        None,
        "m",
        "probe radius (default: the file's probe_radius)",
        exclusive_minimum=True,
        minimum=0.0,
        allow_none=True,
    ),
    Option(
        "velocity",
        None,
        "m/s",
        "base approach speed (default: median -dh/dt)",
        exclusive_minimum=True,
        minimum=0.0,
        allow_none=True,
    ),
    Option(
        "base_method",
        "constant_compliance",
        "",
        "method giving the apparent contact",
        kind="str",
        choices=("constant_compliance", "baseline_deviation", "drainage_fit"),
    ),
    Option(
        "shift",
        "separation",
        "",
        "correction: - predicted separation D = h0 - w0 at the "
        "contact force, or + predicted deformation w0 (closed film)",
        kind="str",
        choices=("separation", "deformation"),
    ),
    Option(
        "contact_force",
        None,
        "N",
        "force at the apparent contact (default: measured)",
        exclusive_minimum=True,
        minimum=0.0,
        allow_none=True,
    ),
    Option(
        "contact_gap",
        1e-9,
        "m",
        "central gap at which the model run stops at the latest",
        exclusive_minimum=True,
        minimum=0.0,
    ),
    Option("grid_points", 48, "", "solver grid points", kind="int", minimum=16),
    Option(
        "rtol", 1e-4, "", "solver time tolerance", exclusive_minimum=True, minimum=0.0, maximum=0.1
    ),
)


def _check_ehd_contact_options(opts: dict):
    if opts.get("youngs_modulus") is None:
        raise ConfigError(
            "contact method 'ehd' needs the option youngs_modulus [Pa] (the "
            "fitted modulus, e.g. from fit_force_curve)"
        )
    if opts.get("wall") == "layer" and opts.get("layer_thickness") is None:
        raise ConfigError("contact method 'ehd': wall 'layer' needs the option layer_thickness [m]")


# checked when a pipeline is validated, before anything runs
_contact._VALIDATORS["ehd"] = _check_ehd_contact_options
if "ehd" not in _contact.CONTACT_METHODS:
    _contact.register_contact_method(
        _contact.ContactMethod(
            "ehd",
            _ehd_contact_method,
            _EHD_CONTACT_OPTIONS,
            requires=(),
            doc="apparent contact shifted by the wall deformation the EHD solver predicts",
        )
    )
