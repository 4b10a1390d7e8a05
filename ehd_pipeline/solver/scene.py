"""The scene: the solver's input contract (schema, validation, frozen dataclasses).

A scene is one YAML file (or a dict, or a :class:`Scene`) in SI units. It names
only what it needs; what it does not name is neither computed nor reported.

.. code-block:: yaml

    probe: {radius: 5.0e-6}                                  # m
    fluid: {viscosity: 1.0e-3, slip_length: 0.0, slip: both} # Pa s, m, both|one
    wall: {model: half_space, youngs_modulus: 1.0e6, poisson_ratio: 0.5}
    #     {model: layer, youngs_modulus: E, poisson_ratio: nu, thickness: H}  # Pa, -, m
    #     add retardation_time: tau (s) for a Kelvin-Voigt wall;  {model: rigid}
    spring: {stiffness: 1.0}                                  # N/m; omit: D(t) = Z(t)
    drive:
      start_separation: 400.0e-9      # m, Z(0); at rest (no pressure): D(0) = Z(0)
                                      # (+ F/k in equilibrium with surface forces)
      velocity: 1.0e-3                # m/s, approach speed (> 0 approaches, < 0 retracts)
      turn: {central_gap: 20.0e-9}    # optional: reverse when reached ...
      retract_velocity: 1.0e-3        # ... and retract at this speed (m/s, default = velocity)
      acceleration: 0.0               # optional, m/s^2: dV/dt of the approach speed,
                                      # Z = Z0 - v t - a t^2/2 (not with turn)
      stop: {central_gap: 20.0e-9}    # central_gap | minimum_gap | separation [m],
                                      # time [s], force [N]; the first reached ends the run
    #  or, instead of start_separation/velocity: table: {time: [...], position: [...]}
    surface_forces: {hamaker: 1.0e-20, debye_length: 10.0e-9, potentials: [-0.05, -0.05],
                     model: constant_potential}
    numerics: {grid_points: 200, rtol: 1.0e-6}                # optional

Conventions: ``D`` is the distance between the sphere apex and the undeformed
wall, ``Z`` the drive (spring base) position in the same frame, so that with a
spring ``D = Z + F/k`` (``F > 0`` repulsive pushes the sphere back). The
velocity drive moves ``Z(t) = Z0 - v t - a t^2/2`` with ``Z0 = start_separation``
(``a = acceleration``, default 0: constant speed; ``a < 0`` decelerates the
approach, which reverses at ``t = v/|a|``).

Validation rejects unknown keys, missing required keys, values of the wrong
type (a string such as ``"5 um"`` instead of a number in SI units) and
impossible values with a :class:`~ehd_pipeline.errors.SceneError` naming the
key path and the rule, e.g. ``wall.poisson_ratio must be <= 0.5, got 0.7``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SceneError

__all__ = [
    "WALL_MODELS",
    "STOP_KEYS",
    "Probe",
    "Fluid",
    "Wall",
    "Spring",
    "Conditions",
    "Drive",
    "SurfaceForces",
    "Numerics",
    "Scene",
    "load_scene",
]

WALL_MODELS = ("rigid", "half_space", "layer")
#: Stop/turn condition keys and their SI unit.
STOP_KEYS = {"central_gap": "m", "minimum_gap": "m", "separation": "m", "time": "s", "force": "N"}
SLIP_WALLS = ("both", "one")
EDL_MODELS = ("constant_potential", "constant_charge", "linear_superposition")


# -- small checking helpers ------------------------------------------------


def _mapping(value, path):
    if not isinstance(value, Mapping):
        raise SceneError(
            f"{path} must be a mapping (key: value pairs), got {type(value).__name__} {value!r}"
        )
    return value


def _keys(d, path, allowed, required=()):
    unknown = [k for k in d if k not in allowed]
    if unknown:
        raise SceneError(
            f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}"
        )
    missing = [k for k in required if k not in d]
    if missing:
        raise SceneError(f"{path}: missing required key(s) {', '.join(map(repr, missing))}")


def _num(
    d,
    key,
    path,
    unit,
    *,
    required=True,
    default=None,
    gt=None,
    ge=None,
    le=None,
    lt=None,
    finite=True,
):
    full = f"{path}.{key}" if path else key
    if key not in d or d[key] is None:
        if required:
            raise SceneError(f"{full} is required ({unit or 'dimensionless'})")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(
            f"{full} must be a number in SI units ({unit or 'dimensionless'}), got {v!r}"
        )
    v = float(v)
    if math.isnan(v) or (finite and math.isinf(v)):
        raise SceneError(f"{full} must be a finite number, got {v!r}")
    if gt is not None and not v > gt:
        raise SceneError(f"{full} must be > {gt:g} {unit}, got {v:g}".replace("  ", " "))
    if ge is not None and not v >= ge:
        raise SceneError(f"{full} must be >= {ge:g} {unit}, got {v:g}".replace("  ", " "))
    if le is not None and not v <= le:
        raise SceneError(f"{full} must be <= {le:g}{' ' + unit if unit else ''}, got {v:g}")
    if lt is not None and not v < lt:
        raise SceneError(f"{full} must be < {lt:g}{' ' + unit if unit else ''}, got {v:g}")
    return v


#: Physical bounds of scene values (SI units), beyond the signs checked where they are read.
MIN_THICKNESS = 1e-10  # m: wall.thickness of a layer (an atomic monolayer)
MAX_HAMAKER = 1e-17  # J: |A| (metals ~4e-19 J)
DEBYE_RANGE = (1e-10, 1e-3)  # m: debye_length (10 M salt ... far beyond pure water, ~1 um)
MAX_POTENTIAL = 1.0  # V: |surface potential| (~40 kT/e)
MAX_CHARGE = 1.0  # C/m^2: |surface charge| (~6 e/nm^2)
#: Largest numerics.grid_points (dense N x N matrices; CPU ~2 s at 500, ~6 s at 1000, ~24 s
#: at 2000 on the colloid-probe example, one core; 4000 took 264 s).
MAX_GRID_POINTS = 2000


def _merge_collinear(t: tuple, z: tuple) -> tuple[tuple, tuple]:
    """Drop the interior knots of a table drive where the velocity does not change.

    The integrator restarts (first order, a small step) at every knot, so a
    straight line written as 10^4 points would cost 10^4 restarts: knots whose
    two segments have the same velocity (to 1e-9 of the largest speed, i.e.
    round-off) are removed; the drive Z(t) is unchanged.
    """
    if len(t) <= 2:
        return t, z
    import numpy as np

    ta, za = np.asarray(t), np.asarray(z)
    v = np.diff(za) / np.diff(ta)
    scale = float(np.max(np.abs(v))) or 1.0
    keep = np.ones(ta.size, bool)
    keep[1:-1] = np.abs(np.diff(v)) > 1e-9 * scale
    return tuple(float(x) for x in ta[keep]), tuple(float(x) for x in za[keep])


def _choice(d, key, path, choices, default):
    full = f"{path}.{key}"
    v = d.get(key, default)
    if v not in choices:
        raise SceneError(f"{full} must be one of {', '.join(choices)}, got {v!r}")
    return v


# -- the dataclass tree ----------------------------------------------------


@dataclass(frozen=True)
class Probe:
    """The sphere: ``radius`` R [m]."""

    radius: float

    @classmethod
    def from_dict(cls, d, path="probe"):
        d = _mapping(d, path)
        _keys(d, path, ("radius",), ("radius",))
        R = _num(d, "radius", path, "m", gt=0.0)
        if R > 1.0:
            raise SceneError(f"{path}.radius must be <= 1 m (SI units: metres), got {R:g}")
        return cls(R)


@dataclass(frozen=True)
class Fluid:
    """Newtonian fluid: ``viscosity`` mu [Pa s], Navier ``slip_length`` b [m] on
    ``slip`` = "both" walls or "one" (the sphere or the wall, the same for the flux)."""

    viscosity: float
    slip_length: float = 0.0
    slip: str = "both"

    @classmethod
    def from_dict(cls, d, path="fluid"):
        d = _mapping(d, path)
        _keys(d, path, ("viscosity", "slip_length", "slip"), ("viscosity",))
        mu = _num(d, "viscosity", path, "Pa s", gt=0.0)
        b = _num(d, "slip_length", path, "m", required=False, default=0.0, ge=0.0)
        slip = _choice(d, "slip", path, SLIP_WALLS, "both")
        return cls(mu, b, slip)


@dataclass(frozen=True)
class Wall:
    """The wall: ``model`` rigid | half_space | layer.

    Elastic walls have ``youngs_modulus`` E [Pa] and ``poisson_ratio`` nu
    (-1 < nu <= 0.5); a ``layer`` has a ``thickness`` H [m] (bonded to a rigid
    substrate, frictionless top). ``retardation_time`` tau [s] > 0 makes the
    wall Kelvin-Voigt, ``w + tau dw/dt = K[p]``; 0 or absent = elastic.
    """

    model: str
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    thickness: float | None = None
    retardation_time: float | None = None

    @property
    def deformable(self) -> bool:
        return self.model != "rigid"

    @property
    def viscoelastic(self) -> bool:
        return self.retardation_time is not None and self.retardation_time > 0.0

    @property
    def compliance(self) -> float:
        """(1 - nu^2)/E [1/Pa] (0 for a rigid wall)."""
        if not self.deformable:
            return 0.0
        return (1.0 - self.poisson_ratio**2) / self.youngs_modulus

    @classmethod
    def from_dict(cls, d, path="wall"):
        d = _mapping(d, path)
        if "model" not in d:
            raise SceneError(
                f"{path}: missing required key 'model' (one of {', '.join(WALL_MODELS)})"
            )
        model = d["model"]
        if model not in WALL_MODELS:
            raise SceneError(
                f"{path}.model must name exactly one of {', '.join(WALL_MODELS)}, got {model!r}"
            )
        if model == "rigid":
            _keys(d, path + " (model: rigid)", ("model",))
            return cls("rigid")
        allowed = ["model", "youngs_modulus", "poisson_ratio", "retardation_time"]
        required = ["model", "youngs_modulus", "poisson_ratio"]
        if model == "layer":
            allowed.append("thickness")
            required.append("thickness")
        _keys(d, f"{path} (model: {model})", allowed, required)
        E = _num(d, "youngs_modulus", path, "Pa", gt=0.0)
        nu = _num(d, "poisson_ratio", path, "", gt=-1.0, le=0.5)
        # a continuum elastic layer is thicker than an atom (below ~1e-20 m the kernel failed)
        H = _num(d, "thickness", path, "m", ge=MIN_THICKNESS) if model == "layer" else None
        tau = _num(d, "retardation_time", path, "s", required=False, ge=0.0)
        return cls(model, E, nu, H, tau)


@dataclass(frozen=True)
class Spring:
    """The spring carrying the sphere: ``stiffness`` k [N/m]."""

    stiffness: float

    @classmethod
    def from_dict(cls, d, path="spring"):
        d = _mapping(d, path)
        _keys(d, path, ("stiffness",), ("stiffness",))
        return cls(_num(d, "stiffness", path, "N/m", gt=0.0))


@dataclass(frozen=True)
class Conditions:
    """Stop (or turn) conditions; each reached when its quantity crosses the value.

    ``central_gap`` h(0) [m], ``minimum_gap`` min h [m], ``separation`` D [m],
    ``time`` t [s], ``force`` F [N]. ``None`` = not named.
    """

    central_gap: float | None = None
    minimum_gap: float | None = None
    separation: float | None = None
    time: float | None = None
    force: float | None = None

    def named(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d, path):
        d = _mapping(d, path)
        _keys(d, path, tuple(STOP_KEYS))
        if not d:
            raise SceneError(f"{path} must name at least one of {', '.join(STOP_KEYS)}")
        vals = {}
        for k, unit in STOP_KEYS.items():
            if k == "force":
                vals[k] = _num(d, k, path, unit, required=False)
            else:
                vals[k] = _num(d, k, path, unit, required=False, gt=0.0)
        return cls(**vals)


@dataclass(frozen=True)
class Oscillation:
    """A small harmonic oscillation added to the drive: ``Z += A sin(2 pi f t)``.

    ``amplitude`` A [m] (> 0), ``frequency`` f [Hz] (> 0); numerical:
    ``steps_per_period`` (default 200, >= 16) caps the time step of the
    time-domain solver at ``1/(f steps_per_period)`` (BDF2 with a prescribed
    oscillation: amplitude and phase error ~ (2 pi/steps)^2/3, 3e-4 at 200).
    The frequency-domain response
    (:func:`ehd_pipeline.solver.oscillation.frequency_response`) needs only the
    frequency.
    """

    amplitude: float
    frequency: float
    steps_per_period: int = 200

    @classmethod
    def from_dict(cls, d, path="drive.oscillation"):
        d = _mapping(d, path)
        _keys(d, path, ("amplitude", "frequency", "steps_per_period"), ("amplitude", "frequency"))
        spp = d.get("steps_per_period", 200)
        if isinstance(spp, bool) or not isinstance(spp, int) or not 16 <= spp <= 100000:
            raise SceneError(
                f"{path}.steps_per_period must be an integer in [16, 100000], got {spp!r}"
            )
        return cls(
            _num(d, "amplitude", path, "m", gt=0.0), _num(d, "frequency", path, "Hz", gt=0.0), spp
        )


@dataclass(frozen=True)
class Drive:
    """The drive Z(t): constant velocity (optionally approach-then-retract) or a table.

    Velocity drive: ``start_separation`` Z0 [m], ``velocity`` v [m/s] (approach
    speed, ``Z = Z0 - v t``), optional ``turn`` conditions after which the
    drive retracts at ``retract_velocity`` [m/s] (> 0, default |v|), or
    instead of a turn an ``acceleration`` a [m/s^2] of the approach speed
    (``V = -dZ/dt = v + a t``, ``Z = Z0 - v t - a t^2/2``; a smooth drive with
    a known dV/dt).
    Table drive: ``table_time`` [s] and ``table_position`` Z [m], piecewise
    linear, strictly increasing times; the run starts at rest at the first row.
    ``stop`` conditions end the run (with a turn they apply after it; a
    ``time`` stop always applies). ``oscillation`` (:class:`Oscillation`)
    adds ``A sin(2 pi f t)`` to either kind.
    """

    start_separation: float
    velocity: float | None = None
    turn: Conditions | None = None
    retract_velocity: float | None = None
    table_time: tuple | None = None
    table_position: tuple | None = None
    stop: Conditions | None = None
    acceleration: float | None = None
    oscillation: Oscillation | None = None

    @property
    def kind(self) -> str:
        return "table" if self.table_time is not None else "velocity"

    @classmethod
    def from_dict(cls, d, path="drive"):
        d = _mapping(d, path)
        if "table" in d:
            _keys(d, path + " (table drive)", ("table", "stop", "oscillation"), ("table",))
            tab = _mapping(d["table"], path + ".table")
            _keys(tab, path + ".table", ("time", "position"), ("time", "position"))
            cols = {}
            for k in ("time", "position"):
                v = tab[k]
                if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
                    raise SceneError(f"{path}.table.{k} must be a list of numbers, got {v!r}")
                vals = []
                for i, x in enumerate(v):
                    if (
                        isinstance(x, bool)
                        or not isinstance(x, (int, float))
                        or not math.isfinite(x)
                    ):
                        raise SceneError(
                            f"{path}.table.{k}[{i}] must be a finite number in SI units, got {x!r}"
                        )
                    vals.append(float(x))
                cols[k] = tuple(vals)
            t, z = cols["time"], cols["position"]
            if len(t) != len(z) or len(t) < 2:
                raise SceneError(
                    f"{path}.table: time and position must have the same length "
                    f">= 2, got {len(t)} and {len(z)}"
                )
            if any(b <= a for a, b in zip(t, t[1:])):
                raise SceneError(f"{path}.table.time must be strictly increasing")
            if t[0] != 0.0:
                raise SceneError(f"{path}.table.time must start at 0, got {t[0]:g}")
            if z[0] <= 0:
                raise SceneError(
                    f"{path}.table.position[0] must be > 0 m (the run starts "
                    f"from rest out of contact), got {z[0]:g}"
                )
            if "oscillation" not in d:  # the integrator restarts at every knot; with
                t, z = _merge_collinear(t, z)  # an oscillation a knot marks the analysed
                #                                 window (oscillation.time_domain_response)
            stop = Conditions.from_dict(d["stop"], path + ".stop") if "stop" in d else None
            osc = cls._oscillation(d, path, min(z))
            return cls(z[0], table_time=t, table_position=z, stop=stop, oscillation=osc)
        _keys(
            d,
            path + " (velocity drive)",
            (
                "start_separation",
                "velocity",
                "turn",
                "retract_velocity",
                "acceleration",
                "stop",
                "oscillation",
            ),
            ("start_separation", "velocity"),
        )
        D0 = _num(d, "start_separation", path, "m", gt=0.0)
        v = _num(d, "velocity", path, "m/s")
        if v == 0.0:
            raise SceneError(
                f"{path}.velocity must be non-zero (m/s; > 0 approaches, < 0 retracts)"
            )
        turn = Conditions.from_dict(d["turn"], path + ".turn") if "turn" in d else None
        if turn is not None and v < 0:
            raise SceneError(
                f"{path}.turn needs an approach first: velocity must be > 0, got {v:g}"
            )
        rv = _num(d, "retract_velocity", path, "m/s", required=False, gt=0.0)
        if rv is not None and turn is None:
            raise SceneError(f"{path}.retract_velocity is given without {path}.turn")
        if turn is not None and rv is None:
            rv = abs(v)
        if "stop" not in d:
            raise SceneError(
                f"{path}: missing required key 'stop' (a velocity drive must name "
                f"when to end: one of {', '.join(STOP_KEYS)})"
            )
        stop = Conditions.from_dict(d["stop"], path + ".stop")
        acc = _num(d, "acceleration", path, "m/s^2", required=False)
        if acc is not None and turn is not None:
            raise SceneError(
                f"{path}.acceleration cannot be combined with {path}.turn "
                "(the retraction after a turn runs at constant speed)"
            )
        if acc == 0.0:
            acc = None
        osc = cls._oscillation(d, path, D0)
        return cls(D0, v, turn, rv, None, None, stop, acc, osc)

    @staticmethod
    def _oscillation(d, path, z_ref):
        if "oscillation" not in d or d["oscillation"] is None:
            return None
        osc = Oscillation.from_dict(d["oscillation"], path + ".oscillation")
        if osc.amplitude >= z_ref:
            raise SceneError(
                f"{path}.oscillation.amplitude must be smaller than the starting "
                f"separation ({z_ref:g} m), got {osc.amplitude:g} m"
            )
        return osc


@dataclass(frozen=True)
class SurfaceForces:
    """Disjoining pressure Pi(h) (see :mod:`ehd_pipeline.physics.surface_forces`).

    ``hamaker`` A [J] (> 0 attracts), ``debye_length`` [m], ``potentials``
    (psi1, psi2) [V] or ``charges`` (sigma1, sigma2) [C/m^2] (constant_charge
    only), ``model`` of the double layer, ``relative_permittivity`` (default
    water), ``temperature`` [K].
    """

    hamaker: float | None = None
    debye_length: float | None = None
    potentials: tuple | None = None
    charges: tuple | None = None
    model: str = "constant_potential"
    relative_permittivity: float | None = None
    temperature: float | None = None

    @classmethod
    def from_dict(cls, d, path="surface_forces"):
        d = _mapping(d, path)
        _keys(
            d,
            path,
            (
                "hamaker",
                "debye_length",
                "potentials",
                "charges",
                "model",
                "relative_permittivity",
                "temperature",
            ),
        )
        # physical bounds (1e300 J gave NaN forces, a Debye length of 1e-300 m an overflow)
        A = _num(d, "hamaker", path, "J", required=False, ge=-MAX_HAMAKER, le=MAX_HAMAKER)
        lam = _num(
            d, "debye_length", path, "m", required=False, ge=DEBYE_RANGE[0], le=DEBYE_RANGE[1]
        )
        model = _choice(d, "model", path, EDL_MODELS, "constant_potential")
        pair = {}
        for k, unit in (("potentials", "V"), ("charges", "C/m^2")):
            if k in d:
                v = d[k]
                if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != 2:
                    raise SceneError(
                        f"{path}.{k} must be a pair [first, second] in {unit}, got {v!r}"
                    )
                lim = MAX_POTENTIAL if k == "potentials" else MAX_CHARGE
                pair[k] = tuple(_num({k: x}, k, path, unit, ge=-lim, le=lim) for x in v)
        if "charges" in pair and model != "constant_charge":
            raise SceneError(f"{path}.charges needs model: constant_charge (got {model})")
        if "charges" in pair and "potentials" in pair:
            raise SceneError(f"{path}: give potentials or charges, not both")
        if lam is not None and not pair:
            raise SceneError(f"{path}.debye_length is given without potentials (V) or charges")
        if pair and lam is None:
            raise SceneError(f"{path}: potentials/charges need debye_length (m)")
        if A is None and lam is None:
            raise SceneError(
                f"{path} names no force: give hamaker (J) and/or debye_length with potentials"
            )
        eps_r = _num(d, "relative_permittivity", path, "", required=False, gt=0.0)
        T = _num(d, "temperature", path, "K", required=False, gt=0.0)
        return cls(A, lam, pair.get("potentials"), pair.get("charges"), model, eps_r, T)

    def pressure_function(self):
        """A function ``Pi(h)`` [Pa] of the film thickness h [m] (vectorised)."""
        from ..physics import surface_forces as sf

        kw = self._kwargs()
        return lambda h: sf.disjoining_pressure(h, **kw)

    def energy_function(self):
        """A function ``W(h) = int_h^inf Pi dh`` [J/m^2] (vectorised)."""
        from ..physics import surface_forces as sf

        kw = self._kwargs()
        return lambda h: sf.interaction_energy_per_area(h, **kw)

    def _kwargs(self):
        from ..physics.constants import EPSILON_0, ROOM_TEMPERATURE

        kw = dict(
            hamaker=self.hamaker,
            debye_length=self.debye_length,
            potentials=self.potentials,
            charges=self.charges,
            model=self.model,
            temperature=self.temperature or ROOM_TEMPERATURE,
        )
        if self.relative_permittivity is not None:
            kw["permittivity"] = self.relative_permittivity * EPSILON_0
        return kw


@dataclass(frozen=True)
class Numerics:
    """Numerical settings (all optional).

    ``grid_points`` N radial nodes (default 120), ``rtol`` local relative
    tolerance of the time integration (default 1e-4, at least 1e-8; the global force error is
    typically 3-8 x rtol plus the spatial error, ~1e-4 at N = 120), ``r_max`` [m] outer radius
    (default: 12 sqrt(2 R D_start)), ``contact_gap`` [m] below which the run
    stops with status "contact" (default 1e-10), ``max_steps`` (default
    20000), ``save_profiles`` keep h, p, w on the grid at every saved step
    (default true), ``error_estimate`` estimate the error of the final force
    and central deformation from replays on a coarse grid (default true),
    ``target_error`` a relative force error (1e-6 ... 0.1) the solver meets by
    choosing ``grid_points`` and ``rtol`` itself from its error estimate.
    """

    grid_points: int = 120
    rtol: float = 1.0e-4
    r_max: float | None = None
    contact_gap: float = 1.0e-10
    max_steps: int = 20000
    save_profiles: bool = True
    error_estimate: bool = True
    target_error: float | None = None

    @classmethod
    def from_dict(cls, d, path="numerics"):
        d = _mapping(d, path)
        _keys(
            d,
            path,
            (
                "grid_points",
                "rtol",
                "r_max",
                "contact_gap",
                "max_steps",
                "save_profiles",
                "error_estimate",
                "target_error",
            ),
        )
        kw = {}
        for k in ("grid_points", "max_steps"):
            if k in d:
                v = d[k]
                if isinstance(v, bool) or not isinstance(v, int):
                    raise SceneError(f"{path}.{k} must be an integer, got {v!r}")
                lo = 16 if k == "grid_points" else 1
                if v < lo:
                    raise SceneError(f"{path}.{k} must be >= {lo}, got {v}")
                if k == "grid_points" and v > MAX_GRID_POINTS:
                    raise SceneError(
                        f"{path}.grid_points must be <= {MAX_GRID_POINTS} (dense "
                        f"matrices: {MAX_GRID_POINTS} nodes take ~25 s of CPU), "
                        f"got {v}"
                    )
                kw[k] = v
        if "rtol" in d:
            # below 1e-8 the error test asks for less than the round-off of the
            # Reynolds operator and the step size collapses (measured): refuse it
            kw["rtol"] = _num(d, "rtol", path, "", ge=1e-8, le=0.1)
        if "r_max" in d:
            kw["r_max"] = _num(d, "r_max", path, "m", gt=0.0)
        if "contact_gap" in d:
            kw["contact_gap"] = _num(d, "contact_gap", path, "m", gt=0.0)
        for k in ("save_profiles", "error_estimate"):
            if k in d:
                if not isinstance(d[k], bool):
                    raise SceneError(f"{path}.{k} must be true or false, got {d[k]!r}")
                kw[k] = d[k]
        if "target_error" in d:
            kw["target_error"] = _num(d, "target_error", path, "", ge=1e-6, le=0.1)
        return cls(**kw)


_TOP = ("probe", "fluid", "wall", "spring", "drive", "surface_forces", "numerics")


@dataclass(frozen=True)
class Scene:
    """A validated scene (frozen, hashable). Build with :meth:`from_dict` or
    :func:`load_scene`; :meth:`to_dict` gives back the named keys only."""

    probe: Probe
    fluid: Fluid
    wall: Wall
    drive: Drive
    spring: Spring | None = None
    surface_forces: SurfaceForces | None = None
    numerics: Numerics = Numerics()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Scene":
        """Validate a mapping (as read from YAML) into a :class:`Scene`."""
        d = _mapping(d, "scene")
        _keys(d, "scene", _TOP, ("probe", "fluid", "wall", "drive"))
        probe = Probe.from_dict(d["probe"])
        fluid = Fluid.from_dict(d["fluid"])
        wall = Wall.from_dict(d["wall"])
        drive = Drive.from_dict(d["drive"])
        spring = Spring.from_dict(d["spring"]) if d.get("spring") is not None else None
        sf = (
            SurfaceForces.from_dict(d["surface_forces"])
            if d.get("surface_forces") is not None
            else None
        )
        num = Numerics.from_dict(d["numerics"]) if d.get("numerics") is not None else Numerics()
        R = probe.radius
        if drive.kind == "table" and spring is None and min(drive.table_position) <= 0:
            raise SceneError(
                "drive.table.position must stay > 0 m without a spring (a prescribed motion "
                "may not push the undeformed sphere into the wall), got "
                f"{min(drive.table_position):g}; with a spring the base may go below 0 while "
                "the force holds the sphere off"
            )
        zmax = max(drive.table_position) if drive.kind == "table" else drive.start_separation
        if zmax >= R:
            key = "drive.table.position" if drive.kind == "table" else "drive.start_separation"
            raise SceneError(
                f"{key} must be < probe.radius = {R:g} m (lubrication needs D << R), got {zmax:g} m"
            )
        if wall.model == "layer" and wall.poisson_ratio is not None and wall.thickness > 1.0:
            raise SceneError(
                f"wall.thickness must be <= 1 m (SI units: metres), got {wall.thickness:g}"
            )
        if num.r_max is not None and num.r_max <= math.sqrt(2 * R * zmax) / 5:
            raise SceneError(
                f"numerics.r_max must exceed sqrt(2 R D_start)/5 = "
                f"{math.sqrt(2 * R * zmax) / 5:.3g} m (the pressure must fit "
                f"inside), got {num.r_max:g}"
            )
        return cls(probe, fluid, wall, drive, spring, sf, num)

    def to_dict(self) -> dict:
        """The scene as a plain dict with only the named keys (YAML/JSON-ready)."""

        def clean(obj):
            out = {}
            for f in dataclasses.fields(obj):
                v = getattr(obj, f.name)
                if v is None:
                    continue
                if dataclasses.is_dataclass(v):
                    v = clean(v)
                elif isinstance(v, tuple):
                    v = list(v)
                out[f.name] = v
            return out

        d = {"probe": clean(self.probe), "fluid": clean(self.fluid), "wall": clean(self.wall)}
        if self.spring is not None:
            d["spring"] = clean(self.spring)
        dr = self.drive
        if dr.kind == "table":
            d["drive"] = {
                "table": {"time": list(dr.table_time), "position": list(dr.table_position)}
            }
        else:
            d["drive"] = {"start_separation": dr.start_separation, "velocity": dr.velocity}
            if dr.turn is not None:
                d["drive"]["turn"] = dr.turn.named()
                d["drive"]["retract_velocity"] = dr.retract_velocity
            if dr.acceleration is not None:
                d["drive"]["acceleration"] = dr.acceleration
        if dr.stop is not None:
            d["drive"]["stop"] = dr.stop.named()
        if dr.oscillation is not None:
            d["drive"]["oscillation"] = clean(dr.oscillation)
        if self.surface_forces is not None:
            d["surface_forces"] = clean(self.surface_forces)
        d["numerics"] = clean(self.numerics)
        return d

    def replace(self, **changes) -> "Scene":
        """A new scene with some values changed and re-validated, by dotted key.

        ``scene.replace(**{"wall.youngs_modulus": 2e6, "drive.velocity": 1e-4})``
        (convenient in fit loops and parameter scans).
        """
        d = self.to_dict()
        for key, value in changes.items():
            parts = key.split(".")
            node = d
            for p in parts[:-1]:
                node = node.setdefault(p, {})
            if value is None:
                node.pop(parts[-1], None)
            else:
                node[parts[-1]] = value
        return Scene.from_dict(d)


def load_scene(scene) -> Scene:
    """A :class:`Scene` from a Scene, a mapping, or a path to a YAML file."""
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, Mapping):
        return Scene.from_dict(scene)
    if isinstance(scene, (str, Path)):
        from .._yaml import read_yaml

        path = Path(scene)
        d = read_yaml(path, error=SceneError)  # aliases, duplicate keys, depth refused
        try:
            return Scene.from_dict(d if d is not None else {})
        except SceneError as exc:
            raise SceneError(f"{path}: {exc}") from None
    raise SceneError(
        f"a scene must be a Scene, a mapping or a path to a YAML file, got {type(scene).__name__}"
    )
