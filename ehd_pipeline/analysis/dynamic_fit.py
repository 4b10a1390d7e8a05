r"""Fit the wall's modulus (and slip, layer thickness, retardation time) to G', G'' against D.

Model: :func:`ehd_pipeline.solver.oscillation.frequency_response` (linear
response of the EHD problem about the quasi-static gap) on one grid chosen
from the data's distance range and the start modulus, kept fixed during the
fit (so the influence matrix is built once, not per evaluation).

Parameters (canonical names of :data:`ehd_pipeline.analysis.models.PARAMETERS`,
SI units): ``youngs_modulus`` [Pa], ``slip_length`` [m], ``layer_thickness``
[m] (``wall="layer"``), ``retardation_time`` [s] (Kelvin-Voigt),
``zero_offset`` [m] (the model sees ``D - zero_offset``), ``radius`` [m],
``viscosity`` [Pa s].

Default parameterisation (non-degenerate): ``youngs_modulus`` and
``slip_length`` free; ``zero_offset`` fixed at 0, because far from the wall
(D >> b) slip on both walls acts as a shift of the distance by 6b
(G'' ~ 6 pi mu R^2 omega/(D + 6b)): a free zero offset and a free slip
length cannot be told apart from G'' alone (free them together only with
data at D ~ b). The layer thickness is taken from the metadata
(``layer_thickness``) and fixed unless named free.

Residual: ``(data - model)/sigma`` for G' and G'' stacked, sigma from the
data's ``storage_err``/``loss_err``; without errors, sigma = 1 % of |G| of
each point (relative weighting, the decades of G'' weigh alike) and the
covariance is scaled by the reduced chi-square (stated in the message).
A parameter ending on a physical bound (slip 0) is reported with status
``at_physical_bound`` (not a failed fit; its error is not given).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import lmfit
import numpy as np

from ..data import DynamicResponse
from ..errors import ConfigError, FitError
from .models import (
    PARAMETERS,
    FitReport,
    check_parameter,
    failed_report,
    minimize,
    physical_limits,
    summarize_fit,
)

__all__ = ["DYNAMIC_PARAMETERS", "DynamicFit", "fit_dynamic_response", "start_modulus", "to_record"]

#: Parameters of the dynamic model.
DYNAMIC_PARAMETERS = (
    "youngs_modulus",
    "slip_length",
    "layer_thickness",
    "retardation_time",
    "zero_offset",
    "radius",
    "viscosity",
)
WALLS = ("half_space", "layer")


@dataclass(frozen=True, kw_only=True)
class DynamicFit:
    """A fit of the dynamic response.

    Attributes
    ----------
    report : FitReport
        Parameters (SI), errors, status, message, chi-square.
    data : DynamicResponse
    model : OscillatoryResponse
        The best model at the data's distances.
    rigid_loss : ndarray
        ``6 pi mu R^2 omega/(D - zero_offset)`` with the fitted radius/viscosity [N/m].
    crossover_distance : float
        ``D_c = 8 R (mu omega/E*)^(2/3)`` of the fitted modulus [m].
    sigma_storage, sigma_loss : ndarray
        The sigmas used [N/m].
    wall : str
    """

    report: FitReport
    data: DynamicResponse
    model: object
    rigid_loss: np.ndarray
    crossover_distance: float
    sigma_storage: np.ndarray
    sigma_loss: np.ndarray
    wall: str


def start_modulus(resp: DynamicResponse, radius, viscosity, poisson_ratio=0.5) -> float:
    r"""A start value of E [Pa] from the far-field law ``G' = (27 sqrt2 pi^3/16) mu^2 omega^2
    R^{7/2}/(E* D^{5/2})`` on the points with ``0 < G' < 0.2 G''`` (median), else 1 MPa."""
    w = 2 * math.pi * resp.frequency
    sel = (resp.storage > 0) & (resp.storage < 0.2 * resp.loss)
    if not np.any(sel):
        return 1e6
    D = resp.distance[sel]
    Es = (
        27
        * math.sqrt(2)
        * math.pi**3
        / 16
        * viscosity**2
        * w**2
        * radius**3.5
        / (resp.storage[sel] * D**2.5)
    )
    return float(np.median(Es) * (1 - poisson_ratio**2))


def _check_names(names, what):
    unknown = [n for n in names if n not in DYNAMIC_PARAMETERS]
    if unknown:
        raise ConfigError(
            f"unknown {what} parameter(s) {', '.join(map(repr, unknown))}; "
            f"the dynamic model has: {', '.join(DYNAMIC_PARAMETERS)}"
        )


def fit_dynamic_response(
    resp: DynamicResponse,
    *,
    wall: str = "half_space",
    poisson_ratio: float = 0.5,
    slip: str = "both",
    free: Sequence[str] | None = None,
    values: Mapping[str, float] | None = None,
    grid_points: int = 120,
    max_nfev: int = 200,
    max_time: float | None = 600.0,
) -> DynamicFit:
    """Fit G', G'' against distance (see the module docstring).

    Parameters
    ----------
    resp : DynamicResponse
        Data; ``radius_of_curvature`` (or ``probe_radius``), ``viscosity`` and
        for a layer ``layer_thickness`` from its metadata unless in ``values``.
    wall : {"half_space", "layer"}
    poisson_ratio : float
        Of the wall (fixed), -1 < nu <= 0.5.
    slip : {"both", "one"}
        Which walls slip.
    free : sequence of str, optional
        Free parameters (default ``youngs_modulus``, ``slip_length``).
    values : mapping, optional
        Start or fixed values [SI] of any parameter.
    grid_points : int
        Nodes of the model grid.
    max_nfev, max_time : int, float
        Caps on model evaluations and wall time [s]; reaching one ends with the
        status ``stopped_at_cap`` (the shared :func:`~.models.minimize`).

    Returns
    -------
    DynamicFit
    """
    from ..solver.oscillation import crossover_distance, frequency_response
    from ..solver.scene import Scene, SceneError

    if not isinstance(resp, DynamicResponse):
        raise ConfigError(
            f"fit_dynamic_response needs a DynamicResponse, got {type(resp).__name__}"
        )
    if wall not in WALLS:
        raise ConfigError(f"wall must be one of {', '.join(WALLS)}, got {wall!r}")
    if slip not in ("both", "one"):
        raise ConfigError(f"slip must be 'both' or 'one', got {slip!r}")
    if not (-1 < poisson_ratio <= 0.5):
        raise ConfigError(f"poisson_ratio must be in (-1, 0.5], got {poisson_ratio!r}")
    free = tuple(("youngs_modulus", "slip_length") if free is None else free)
    values = dict(values or {})
    _check_names(free, "free")
    _check_names(values, "given")
    if "layer_thickness" in free and wall != "layer":
        raise ConfigError("layer_thickness can only be free with wall='layer'")
    meta = resp.metadata
    defaults = {
        "radius": meta.get("radius_of_curvature", meta.get("probe_radius")),
        "viscosity": meta.get("viscosity"),
        "layer_thickness": meta.get("layer_thickness"),
        "slip_length": 0.0,
        "zero_offset": 0.0,
        "retardation_time": 0.0,
    }
    missing = [
        k
        for k in ("radius", "viscosity") + (("layer_thickness",) if wall == "layer" else ())
        if values.get(k, defaults[k]) is None
    ]
    if missing:
        raise ConfigError(
            f"{meta.get('path', 'the data')}: missing {', '.join(missing)}; "
            "give them in values= (SI) or in the file's metadata "
            "(radius_of_curvature [m], viscosity [Pa s], layer_thickness [m])"
        )
    v = {k: values.get(k, defaults[k]) for k in DYNAMIC_PARAMETERS if k != "youngs_modulus"}
    v = {
        k: (None if x is None else check_parameter(k, x, "dynamic fit", allowed=DYNAMIC_PARAMETERS))
        for k, x in v.items()
    }
    E0 = values.get("youngs_modulus")
    if E0 is None:
        E0 = start_modulus(resp, v["radius"], v["viscosity"], poisson_ratio)
    v["youngs_modulus"] = check_parameter("youngs_modulus", E0, "dynamic fit")
    if wall != "layer":
        v["layer_thickness"] = None
    # sigmas
    if resp.storage_err is not None and resp.loss_err is not None:
        s1, s2 = resp.storage_err, resp.loss_err
        scale_covar, weight_note = False, ""
    else:
        mag = np.abs(resp.G)
        s1 = s2 = 0.01 * mag
        scale_covar = True
        weight_note = (
            "no errors in the data: sigma = 1 % of |G| per point, covariance "
            "scaled by the reduced chi-square"
        )
    # lmfit parameters in scaled units (value / scale)
    params = lmfit.Parameters()
    scales = {}
    for name in DYNAMIC_PARAMETERS:
        if v.get(name) is None:
            continue
        spec = PARAMETERS[name]
        sc = spec.scale if name != "youngs_modulus" else v["youngs_modulus"]
        scales[name] = sc
        lo, hi = spec.minimum, spec.maximum
        if name == "youngs_modulus":  # six decades around the start
            lo, hi = max(lo, 1e-3 * v[name]), min(hi, 1e3 * v[name])
        params.add(name, value=v[name] / sc, vary=name in free, min=lo / sc, max=hi / sc)
    for name in free:
        if name not in params:
            raise ConfigError(f"{name} cannot be free here (no value: give one in values=)")
    # one grid for the whole fit: the data's range and the start modulus
    base = {
        "probe": {"radius": v["radius"]},
        "fluid": {"viscosity": v["viscosity"], "slip_length": 0.0, "slip": slip},
        "drive": {
            "start_separation": float(resp.distance.max()) * 2,
            "velocity": 1e-9,
            "stop": {"separation": float(resp.distance.min()) / 2},
        },
    }

    def scene_of(p):
        x = {k: p[k].value * scales[k] for k in p}
        wall_d = {
            "model": wall,
            "youngs_modulus": x["youngs_modulus"],
            "poisson_ratio": poisson_ratio,
        }
        if wall == "layer":
            wall_d["thickness"] = x["layer_thickness"]
        if x.get("retardation_time", 0.0) > 0:
            wall_d["retardation_time"] = x["retardation_time"]
        d = dict(base)
        d["probe"] = {"radius": x["radius"]}
        d["fluid"] = {"viscosity": x["viscosity"], "slip_length": x["slip_length"], "slip": slip}
        d["wall"] = wall_d
        return Scene.from_dict(d), x

    D = resp.distance
    Dc0 = crossover_distance(
        v["radius"], v["viscosity"], resp.frequency, v["youngs_modulus"], poisson_ratio
    )
    span = (max(float(D.min()) * 0.5, 1e-12), max(float(D.max()), 3 * Dc0))
    evals = {"n": 0}

    def model(p):
        sc, x = scene_of(p)
        Dm = D - x["zero_offset"]
        if np.any(Dm <= 0):
            return None, x
        evals["n"] += 1
        return frequency_response(
            sc, Dm, frequency=resp.frequency, grid_points=grid_points, distance_span=span
        ), x

    big = 1e6

    def residual(p):
        try:
            m, _ = model(p)
        except SceneError:
            m = None
        if m is None or not m.success:
            return np.full(2 * D.size, big)
        return np.concatenate([(resp.storage - m.storage) / s1, (resp.loss - m.loss) / s2])

    run = minimize(
        residual,
        params,
        method="least_squares",
        max_nfev=max_nfev,
        max_time=max_time,
        physical=physical_limits(params, scales),
        x_scale="jac",
        scale_covar=scale_covar,
    )
    units = {k: PARAMETERS[k].unit for k in params}
    sigma = np.concatenate([s1, s2])
    definition = "(data - model) / sigma; G' points, then G''"
    convention = (
        "G = -F_hat/delta [N/m]: G' > 0 pushes back as the gap closes, G'' > 0 "
        "dissipates; D positive out of contact"
    )
    if run.result is None:
        rep = failed_report(
            params,
            units,
            scales,
            run.error,
            2 * D.size,
            sigma=sigma,
            residual_definition=definition,
            sign_convention=convention,
        )
        raise FitError(f"the dynamic fit failed: {rep.message}")
    best, x = model(run.result.params)
    if best is None:
        raise FitError("the best fit puts a distance at or below the wall (zero_offset too large)")
    note = "; ".join(n for n in (weight_note,) + tuple(best.warnings) if n)
    rep = summarize_fit(
        run.result,
        units,
        scales,
        note,
        initial=run.initial,
        held=run.held,
        cap=run.cap,
        sigma=sigma,
        nfev=run.nfev,
        residual_definition=definition,
        sign_convention=convention,
    )
    w = 2 * math.pi * resp.frequency
    rigid = 6 * math.pi * x["viscosity"] * x["radius"] ** 2 * w / (D - x["zero_offset"])
    Dc = crossover_distance(
        x["radius"], x["viscosity"], resp.frequency, x["youngs_modulus"], poisson_ratio
    )
    return DynamicFit(
        report=rep,
        data=resp,
        model=best,
        rigid_loss=rigid,
        crossover_distance=Dc,
        sigma_storage=np.asarray(s1),
        sigma_loss=np.asarray(s2),
        wall=wall,
    )


def to_record(fit: DynamicFit, name: str = "fit-dynamic", *, measurements=()):
    """An :class:`~ehd_pipeline.io.results.AnalysisRecord` of a dynamic fit.

    Arrays: ``distance`` [m], ``storage``, ``loss`` (data), ``storage_err``,
    ``loss_err`` (the sigmas used), ``model_storage``, ``model_loss``,
    ``rigid_loss`` [N/m], ``residual`` (``(data - model)/sigma``, G' then
    G'', with its definition attributes) and ``sigma`` [N/m] (the same order),
    ``model_deformation`` (|w0|/|delta|, a layer or half-space).
    Statistics: ``crossover_distance`` [m], ``frequency`` [Hz], chi-square.
    """
    from ..io.results import AnalysisRecord, NamedArray, residual_attributes

    from .models import parameter_record

    rep = fit.report
    m = fit.model
    arrays = {
        "distance": (fit.data.distance, "m"),
        "storage": (fit.data.storage, "N/m"),
        "loss": (fit.data.loss, "N/m"),
        "storage_err": (fit.sigma_storage, "N/m"),
        "loss_err": (fit.sigma_loss, "N/m"),
        "model_storage": (m.storage, "N/m"),
        "model_loss": (m.loss, "N/m"),
        "rigid_loss": (fit.rigid_loss, "N/m"),
        "residual": NamedArray(
            np.asarray(rep.residual),
            "",
            residual_attributes(
                "N/m",
                data_name="storage, loss",
                model_name="model_storage, model_loss",
                sigma_source="storage_err, loss_err (G' points, then G'')",
            ),
        ),
        "sigma": (
            np.concatenate(
                [np.asarray(fit.sigma_storage, float), np.asarray(fit.sigma_loss, float)]
            ),
            "N/m",
        ),
    }
    if m.deformation is not None:
        arrays["model_deformation"] = (np.abs(m.deformation), "")
    corr = np.asarray(rep.correlations, float)
    stats = {
        "crossover_distance": fit.crossover_distance,
        "frequency": fit.data.frequency,
        "chisqr": rep.chisqr,
        "redchi": rep.redchi,
        "ndata": rep.ndata,
        "nfev": rep.nfev,
    }
    return AnalysisRecord(
        name,
        parameters={n: parameter_record(p, rep) for n, p in rep.params.items()},
        arrays=arrays,
        correlations=corr if corr.size else None,
        correlated=rep.free if corr.size else None,
        settings={
            "model": "dynamic",
            "wall": fit.wall,
            "free": list(rep.free),
            "residual": "(data - model)/sigma; G' points, then G''",
        },
        statistics=stats,
        status="success" if rep.success else rep.status,
        message=rep.message,
        measurements=tuple(measurements),
    )
