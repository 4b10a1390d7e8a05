"""The EHD solver model in the model registry: its settings (one dataclass) and its
registration as the standalone component ``"ehd"`` (no solver import here: the
fits are in :mod:`ehd_pipeline.analysis.ehd_fit`, the component's ``fitter``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from ..errors import ConfigError
from . import models as _models
from ._options import Option

__all__ = ["EhdSettings", "EHD_WALLS", "LOG_SPACE_DEFAULT", "ehd_parameters"]

#: Deformable walls of the EHD model.
EHD_WALLS = ("half_space", "layer")
#: Parameters fitted as log10 of their SI value by default.
LOG_SPACE_DEFAULT = ("youngs_modulus", "layer_thickness", "retardation_time", "viscosity")
#: Automatic numerics (``EhdSettings.grid_points`` None): the first grid, the largest,
#: the discretisation term / standard error above which the fit is repeated on a finer
#: grid, and the grid used when there is no discretisation check to judge by. On the
#: issue's soft half-space (10 pN noise) 32 nodes give a discretisation term of E of a few
#: % of its standard error (48 nodes: 1-3 %) at 0.7 x the cost per solve.
AUTO_GRID_FIRST = 32
AUTO_GRID_MAX = 160
AUTO_GRID_RATIO = 0.3
AUTO_GRID_UNCHECKED = 48
#: Iterations allowed by the default evaluation cap (see ``EhdSettings.max_nfev``).
ITERATIONS_CAP = 20
#: deformation_signal below which a free modulus is called unidentifiable.
DEFORMATION_THRESHOLD = 2.0
#: Reduced chi-square (with a given noise) above which a fit is called a poor fit.
POOR_FIT_REDCHI = 3.0


def ehd_parameters(
    wall: str = "half_space", baseline_offset: bool = False, tilt: bool = False
) -> tuple[str, ...]:
    """Canonical parameters of an EHD fit (``layer_thickness`` for a layer; for a force
    curve, when asked for, the constant force ``baseline_offset`` [N] and the residual
    baseline tilt ``baseline_slope`` [N/m] x data separation that the preprocessing's
    far-field baseline left)."""
    names = ["youngs_modulus"]
    if wall == "layer":
        names.append("layer_thickness")
    names += ["retardation_time", "zero_offset", "viscosity"]
    if baseline_offset:
        names.append("baseline_offset")
    if tilt:
        names.append("baseline_slope")
    return tuple(names)


def _number(name, value, lo=None, hi=None, *, lo_open=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"EHD fit setting {name} must be a number, got {value!r}")
    v = float(value)
    bad = not math.isfinite(v)
    bad |= lo is not None and (v <= lo if lo_open else v < lo)
    bad |= hi is not None and v > hi
    bad |= integer and v != int(v)
    if bad:
        lt = "<" if lo_open else "<="
        dom = " and ".join(
            x
            for x in (
                f"{lo:g} {lt} {name}" if lo is not None else "",
                f"{name} <= {hi:g}" if hi is not None else "",
            )
            if x
        )
        raise ConfigError(
            f"EHD fit setting {name} = {value!r} is invalid; need a finite "
            f"{'integer' if integer else 'number'}{' with ' + dom if dom else ''}"
        )
    return int(v) if integer else v


@dataclass(frozen=True, kw_only=True, eq=False)
class EhdSettings:
    """Settings of an EHD fit (AFM force curves, a global fit over speeds, SFA profiles).

    Built by keyword and checked on construction (:class:`ConfigError` naming the
    setting); the fit functions take it as ``settings=`` and/or the same names as
    keywords (:meth:`with_options`).

    Attributes
    ----------
    wall : {"half_space", "layer"}
    poisson_ratio : float
        Of the wall (-1 < nu <= 0.5).
    viscosity : float or None
        [Pa s]; default the registry's (water) or the data's metadata. Fixed
        unless in ``free``.
    values : mapping of str to float
        Start (free) or fixed values [SI] by canonical name.
    free : tuple of str
        Free parameters (canonical names).
    bounds : mapping of str to (float, float)
        (min, max) [SI] per free parameter (defaults: see the fit functions).
    log_space : tuple of str
        Free parameters fitted as log10 of their SI value.
    fit_range : (float, float) or None
        Separations [m] fitted (force curves).
    max_separation : float or None
        Force curves: points farther out [m] are dropped (default 0.1 x the probe
        radius: lubrication needs D << R).
    grid_points : int or None
        Solver grid nodes of the fit; None (default): chosen from the noise, starting at
        :data:`AUTO_GRID_FIRST` nodes and refined (x 1.5, up to :data:`AUTO_GRID_MAX`)
        while the discretisation term of a free parameter exceeds
        :data:`AUTO_GRID_RATIO` of its standard error (without the discretisation check:
        :data:`AUTO_GRID_UNCHECKED`).
    rtol : float
        Time-stepping tolerance of the fit's solves.
    max_nfev : int or None
        Cap on residual evaluations (the solver calls are at most this many); default
        :data:`ITERATIONS_CAP` iterations of the two-point Jacobian, 20 x (free
        parameters + 1) (evaluations that change only a zero offset or a baseline term
        reuse a solve, so the cap scales with the parameters, not the solver cost).
    max_time : float or None
        Cap on wall time [s]. Either cap ends the fit with status ``stopped_at_cap``.
    diff_step, ftol, xtol : float
        Least-squares settings (relative finite-difference step on the internal
        variables; tolerances).
    discretisation_check : bool
        Re-solve the best fit with 2 x ``grid_points`` and ``rtol`` / 4 and state the
        parameter shift as the discretisation uncertainty term.
    deformation_threshold, poor_fit_redchi : float
        Thresholds of the ``unidentifiable`` and ``poor_fit`` findings.
    """

    wall: str = "half_space"
    poisson_ratio: float = 0.5
    viscosity: float | None = None
    values: Mapping[str, float] = field(default_factory=dict)
    free: tuple[str, ...] = ("youngs_modulus", "zero_offset")
    bounds: Mapping[str, tuple] = field(default_factory=dict)
    log_space: tuple[str, ...] = LOG_SPACE_DEFAULT
    fit_range: Any = None
    max_separation: float | None = None
    grid_points: int | None = None
    rtol: float = 1e-4
    max_nfev: int | None = None
    max_time: float | None = None
    diff_step: float = 1e-3
    ftol: float = 1e-6
    xtol: float = 1e-6
    discretisation_check: bool = True
    deformation_threshold: float = DEFORMATION_THRESHOLD
    poor_fit_redchi: float = POOR_FIT_REDCHI

    def __post_init__(self):
        put = object.__setattr__
        if self.wall not in EHD_WALLS:
            raise ConfigError(
                f"EHD fit: wall must be one of {', '.join(EHD_WALLS)}, got {self.wall!r}"
            )
        put(
            self,
            "poisson_ratio",
            _number("poisson_ratio", self.poisson_ratio, -1.0, 0.5, lo_open=True),
        )
        if self.viscosity is not None:
            put(self, "viscosity", _models.check_parameter("viscosity", self.viscosity, "EHD fit"))
        put(
            self,
            "values",
            MappingProxyType({str(k): v for k, v in dict(self.values or {}).items()}),
        )
        put(self, "free", tuple(self.free))
        put(self, "log_space", tuple(self.log_space))
        put(self, "bounds", MappingProxyType(dict(self.bounds or {})))
        if self.fit_range is not None:
            lo, hi = self.fit_range
            put(self, "fit_range", (float(lo), float(hi)))
        if self.max_separation is not None:
            put(
                self,
                "max_separation",
                _number("max_separation", self.max_separation, 0.0, lo_open=True),
            )
        if self.grid_points is not None:
            put(self, "grid_points", _number("grid_points", self.grid_points, 16, integer=True))
        put(self, "rtol", _number("rtol", self.rtol, 0.0, 0.1, lo_open=True))
        if self.max_nfev is not None:
            put(self, "max_nfev", _number("max_nfev", self.max_nfev, 1, integer=True))
        if self.max_time is not None:
            put(self, "max_time", _number("max_time", self.max_time, 0.0, lo_open=True))
        for n in ("diff_step", "ftol", "xtol"):
            put(self, n, _number(n, getattr(self, n), 0.0, 1.0, lo_open=True))
        put(
            self,
            "deformation_threshold",
            _number("deformation_threshold", self.deformation_threshold, 0.0),
        )
        put(
            self,
            "poor_fit_redchi",
            _number("poor_fit_redchi", self.poor_fit_redchi, 0.0, lo_open=True),
        )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def with_options(self, **options) -> EhdSettings:
        """A copy with ``options`` (setting names) replaced; unknown names are refused,
        all at once, listing the known ones."""
        bad = sorted(k for k in options if k not in self.names())
        if bad:
            raise ConfigError(
                f"EHD fit: unknown setting(s) {', '.join(bad)}; known: {', '.join(self.names())}"
            )
        return dataclasses.replace(self, **options) if options else self

    def parameters(self, baseline_offset: bool = False, tilt: bool = False) -> tuple[str, ...]:
        """The canonical parameters of a fit with these settings."""
        return ehd_parameters(self.wall, baseline_offset, tilt)

    def grid(self) -> int:
        """The grid nodes of the fit's first pass."""
        if self.grid_points is not None:
            return int(self.grid_points)
        return AUTO_GRID_FIRST if self.discretisation_check else AUTO_GRID_UNCHECKED

    def evaluation_cap(self, n_free: int) -> int:
        """``max_nfev``, or its default for ``n_free`` free parameters."""
        return int(self.max_nfev or ITERATIONS_CAP * (n_free + 1))

    def to_dict(self) -> dict:
        """JSON-ready settings (stored with the fit)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Mapping):
                v = {k: (list(x) if isinstance(x, tuple) else x) for k, x in v.items()}
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out


def settings_of(settings: EhdSettings | None, options: Mapping[str, Any]) -> EhdSettings:
    """``settings`` (default :class:`EhdSettings`) with the keyword ``options`` of a fit
    function applied."""
    return (settings or EhdSettings()).with_options(**dict(options))


_models.register_model(
    _models.ModelComponent(
        "ehd",
        "hydrodynamic",
        None,
        ehd_parameters,
        ("separation",),
        (
            Option("wall", "half_space", "", "deformable wall", kind="str", choices=EHD_WALLS),
            Option(
                "baseline_offset",
                False,
                "",
                "a constant force offset per force curve (what the baseline left)",
                kind="bool",
            ),
            Option(
                "tilt",
                False,
                "",
                "a residual linear baseline per force curve (what the baseline's tilt left)",
                kind="bool",
            ),
        ),
        "the EHD solver: drainage on a deformable wall",
        standalone=True,
        fitter="ehd_pipeline.analysis.ehd_fit",
        settings=EhdSettings,
    )
)
