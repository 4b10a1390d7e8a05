"""The solver's result object: status, counters, time series and profiles.

A :class:`SolveResult` holds only the fields that exist for its scene: no
``w``/``w0`` for a rigid wall, no ``Z`` (drive position) without a spring,
no ``Pi`` (disjoining pressure) without surface forces. Asking for an absent
field raises an ``AttributeError`` that says why. :meth:`SolveResult.fields`
lists what there is, with units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

__all__ = ["STATUSES", "SERIES_UNITS", "PROFILE_UNITS", "Counters", "ErrorEstimate", "SolveResult"]

#: Possible values of :attr:`SolveResult.status`.
STATUSES = (
    "finished",
    "stop_condition",
    "contact",
    "instability",
    "max_steps",
    "unreachable",
    "failure",
)

#: Time series (one value per saved time): name -> unit.
SERIES_UNITS = MappingProxyType(
    {
        "t": "s",
        "D": "m",
        "Z": "m",
        "F": "N",
        "h0": "m",
        "w0": "m",
        "hmin": "m",
        "r_hmin": "m",
        "p_min": "Pa",
    }
)
#: Profiles on the grid (saved time x node): name -> unit.
PROFILE_UNITS = MappingProxyType({"h": "m", "p": "Pa", "w": "m", "Pi": "Pa"})

_DESCRIPTIONS = {
    "t": "time",
    "D": "separation of the sphere apex from the undeformed wall",
    "Z": "drive (spring base) position",
    "F": "force on the sphere (positive = repulsive)",
    "h0": "central gap h(r=0)",
    "w0": "central wall deformation w(r=0)",
    "hmin": "minimum gap over r",
    "r_hmin": "radius of the minimum gap",
    "p_min": "minimum hydrodynamic pressure over r",
    "h": "gap h(r, t)",
    "p": "hydrodynamic pressure p(r, t)",
    "w": "wall deformation w(r, t) (> 0 pushed away)",
    "Pi": "disjoining pressure Pi(h(r, t))",
    "r": "radial grid nodes",
}
_WHY = {
    "w": "the wall is rigid: there is no deformation",
    "w0": "the wall is rigid: there is no deformation",
    "Z": "the scene has no spring: the sphere follows the drive (D = Z)",
    "Pi": "the scene names no surface_forces",
}


@dataclass(frozen=True)
class Counters:
    """Cost counters of a run."""

    steps: int
    rejected_steps: int
    rhs_evaluations: int
    jacobian_evaluations: int
    lu_decompositions: int
    newton_iterations: int

    def to_dict(self, brief=False) -> dict:
        d = {
            "steps": self.steps,
            "rhs_evaluations": self.rhs_evaluations,
            "jacobian_evaluations": self.jacobian_evaluations,
            "lu_decompositions": self.lu_decompositions,
        }
        if not brief:
            d["rejected_steps"] = self.rejected_steps
            d["newton_iterations"] = self.newton_iterations
        return d


@dataclass(frozen=True, kw_only=True)
class ErrorEstimate:
    """A-posteriori estimate of the error of a run's final force and central deformation.

    Errors are signed, *computed minus exact* (SI units: N and m), at the end
    of the run (at the stop condition), split into the spatial (grid) and the
    time-integration part; method in :mod:`ehd_pipeline.solver._estimate`
    (Richardson from replays of the run on a nested coarse grid).

    Attributes
    ----------
    force, force_grid, force_time : float
        Estimated error of the final force [N]: total = grid + time.
    central_deformation, central_deformation_grid, central_deformation_time : float or None
        The same for the final central deformation w0 [m] (None: rigid wall).
    final_force, final_central_deformation : float or None
        The run's final values they refer to [N], [m].
    coarse_grid_points : int
        Nodes of the coarse replays.
    replayed_steps : int
        Time steps the replays took (their cost).
    """

    force: float
    force_grid: float
    force_time: float
    central_deformation: float | None
    central_deformation_grid: float | None
    central_deformation_time: float | None
    final_force: float
    final_central_deformation: float | None
    coarse_grid_points: int
    replayed_steps: int

    @property
    def force_relative(self) -> float:
        """|estimated force error| / |F| (dimensionless)."""
        return _rel(self.force, self.final_force)

    @property
    def central_deformation_relative(self) -> float | None:
        """|estimated w0 error| / |w0| (None: rigid wall)."""
        return _rel(self.central_deformation, self.final_central_deformation)

    def to_dict(self) -> dict:
        """Plain dict (the fields plus the relative errors), for JSON."""
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        d["force_relative"] = self.force_relative
        d["central_deformation_relative"] = self.central_deformation_relative
        return d


def _rel(err, value):
    if err is None or value is None:
        return None
    if value == 0:
        return 0.0 if err == 0 else float("inf")
    return abs(err / value)


@dataclass(frozen=True, eq=False, kw_only=True)
class SolveResult:
    """Outcome of :func:`ehd_pipeline.solve`.

    Attributes
    ----------
    success : bool
        True for status "finished" or "stop_condition".
    status : str
        One of :data:`STATUSES`.
    message : str
        What happened, in words (why it stopped).
    counters : Counters
    wall_time : float
        Seconds spent in the solver.
    scene : Scene
    r : ndarray
        Grid nodes [m].
    t, D, F, h0, hmin, r_hmin, p_min : ndarray
        Time series at the saved times (SI units, see :data:`SERIES_UNITS`);
        plus ``w0`` (deformable wall) and ``Z`` (with a spring).
    h, p : ndarray (n_saved, N)
        Profiles (when ``numerics.save_profiles``); plus ``w`` (deformable)
        and ``Pi`` (surface forces).
    events : tuple of (str, float)
        Turn/stop conditions reached, with their times [s].
    error_estimate : ErrorEstimate or None
        Estimated error of the final force and central deformation (grid and
        time parts); None for an unsuccessful run, with
        ``numerics.error_estimate: false``, or when a replay failed (then
        :attr:`message` says so).
    step_orders : ndarray of int or None
        BDF order of the step that led to each saved time (0 for the start).

    Built by keyword only.
    """

    success: bool
    status: str
    message: str
    counters: Counters
    wall_time: float
    scene: object
    r: np.ndarray
    series: MappingProxyType = field(repr=False)
    profiles: MappingProxyType = field(repr=False)
    events: tuple = ()
    error_estimate: ErrorEstimate | None = None
    step_orders: np.ndarray | None = field(default=None, repr=False)

    def __getattr__(self, name):
        # only called when normal lookup fails
        series = object.__getattribute__(self, "series")
        if name in series:
            return series[name]
        profiles = object.__getattribute__(self, "profiles")
        if name in profiles:
            return profiles[name]
        if name in _WHY:
            raise AttributeError(f"SolveResult has no {name!r}: {_WHY[name]}")
        if name in PROFILE_UNITS:
            raise AttributeError(
                f"SolveResult has no {name!r}: profiles were not saved "
                "(numerics.save_profiles: false)"
            )
        raise AttributeError(f"SolveResult has no attribute {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self.series) | set(self.profiles))

    def fields(self) -> dict:
        """Available series and profiles: name -> (unit, description)."""
        out = {"r": ("m", _DESCRIPTIONS["r"])}
        for k in self.series:
            out[k] = (SERIES_UNITS[k], _DESCRIPTIONS[k])
        for k in self.profiles:
            out[k] = (PROFILE_UNITS[k], _DESCRIPTIONS[k])
        return out

    @property
    def final(self) -> dict:
        """Values at the last saved time (SI units)."""
        s = self.series
        d = {
            "time": float(s["t"][-1]),
            "separation": float(s["D"][-1]),
            "central_gap": float(s["h0"][-1]),
        }
        # null (None) for a rigid wall: the scene has no deformation
        d["central_deformation"] = float(s["w0"][-1]) if "w0" in s else None
        d["minimum_gap"] = float(s["hmin"][-1])
        d["force"] = float(s["F"][-1])
        return d

    def summary(self) -> dict:
        """The JSON object of ``ehd solve --json``."""
        est = self.error_estimate
        return {
            "success": bool(self.success),
            "status": self.status,
            "message": self.message,
            "final": self.final,
            "counters": self.counters.to_dict(brief=True),
            "error_estimate": None if est is None else est.to_dict(),
            "wall_time": float(self.wall_time),
        }

    def __repr__(self):
        f = self.final
        return (
            f"SolveResult(status={self.status!r}, steps={self.counters.steps}, "
            f"t={f['time']:.4g} s, D={f['separation']:.4g} m, F={f['force']:.4g} N)"
        )
