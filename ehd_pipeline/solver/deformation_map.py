r"""Deformation map: does wall elasticity matter for an experiment?

For a sphere on a spring driven at constant velocity toward an elastic
half-space (``nu = 0.5``) through water, the map gives, at the moment the
central film thickness reaches ``h0 = 20 nm``:

- the centre-point deformation ``w0/h0`` (``w0 = w(r=0)``, ``h0 = D + w0``);
- the force ratio ``F/F_rigid``, ``F_rigid`` the force of the same approach
  (same spring, drive and start) on a rigid wall at the same central gap;

versus Young's modulus (1 kPa - 10 GPa) for a few drive velocities. Every
point is one :func:`~ehd_pipeline.solver.solve` run from rest at the preset's
start separation; the influence matrix is built once (it depends on the grid
only) and reused for all moduli and velocities.

Outcomes (column ``outcome``; nothing is dropped):

``ok``
    h0 = 20 nm reached, minimum gap on the axis.
``dimple``
    Reached, but the minimum gap has moved off the axis (fluid trapped at
    the centre): a large deformation, still inside the model.
``beyond_model``
    Reached, but the deformed region is not small against the sphere: the
    rim of the dimple ``r_hmin`` or the Hertz-like radius ``sqrt(2 R w0)``
    exceeds ``0.3 R``, where the parabolic gap ``r^2/2R`` and lubrication's
    small slopes fail (error > ~2 %). The numbers are given, but are not
    physics.
``rim_contact``
    Not reached: the wall is so soft that it wraps around the sphere and the
    minimum gap (at the rim of a dimple) closes to ``numerics.contact_gap``
    before the centre thins to 20 nm.
other solver statuses (``max_steps``, ``instability``, ``failure``)
    Not reached, with the solver's message.

Small-deformation reference (:mod:`ehd_pipeline.physics.reference`):
:math:`w_0/D = 5.234\,\varepsilon`, :math:`\varepsilon = 4\theta\mu V R^{3/2}/D^{5/2}`,
:math:`\theta = (1-\nu^2)/(\pi E)`, evaluated with ``D = h0`` and the actual
approach speed ``V = -dD/dt`` at the stop, which with a spring is below the
drive velocity; ``V`` is taken from the rigid run through the Taylor force,
:math:`V = F_{rigid} h_0 / (6\pi\mu R^2)` (``h0 << R``).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..physics import reference as ref
from .core import solve
from .scene import Scene

__all__ = [
    "MapPreset",
    "PRESETS",
    "DeformationMap",
    "deformation_map",
    "plot_map",
    "write_csv",
    "OUTCOMES",
    "WATER_VISCOSITY",
]

#: Water at 25 C [Pa s].
WATER_VISCOSITY = 0.89e-3
#: Possible outcomes of a map point (plus the solver's non-success statuses).
OUTCOMES = (
    "ok",
    "dimple",
    "beyond_model",
    "rim_contact",
    "max_steps",
    "instability",
    "unreachable",
    "failure",
)
_REACHED = ("ok", "dimple", "beyond_model")
#: Largest deformed radius / R inside the parabolic lubrication model.
GEOMETRY_LIMIT = 0.3


@dataclass(frozen=True)
class MapPreset:
    """An experiment class: sphere radius R [m], spring stiffness k [N/m], drive
    velocities [m/s], start separation [m] (at rest) and a label."""

    name: str
    radius: float
    stiffness: float
    velocities: tuple
    start_separation: float
    label: str


PRESETS = {
    "afm": MapPreset(
        "afm",
        5e-6,
        1.0,
        (1e-7, 1e-6, 1e-5, 1e-4, 1e-3),
        400e-9,
        "colloid-probe AFM: R = 5 um, k = 1 N/m, start 400 nm",
    ),
    "sfa": MapPreset(
        "sfa",
        2e-2,
        100.0,
        (1e-10, 1e-9, 1e-8, 1e-7),
        1e-6,
        "SFA: R = 2 cm, k = 100 N/m, start 1 um",
    ),
}

#: Default moduli: 1 kPa - 10 GPa, 3 per decade [Pa].
DEFAULT_MODULI = tuple(float(x) for x in np.logspace(3, 10, 22))


@dataclass(frozen=True, eq=False)
class DeformationMap:
    """Result of :func:`deformation_map` (arrays indexed [velocity, modulus]).

    Attributes
    ----------
    preset : MapPreset
    viscosity, central_gap, poisson_ratio : float
        mu [Pa s], the target h0 [m], nu.
    moduli : ndarray (nE,)   Young's moduli [Pa].
    velocities : ndarray (nv,)   drive velocities [m/s].
    outcome : ndarray of str (nv, nE)   see the module docstring.
    w0_over_h0, force_ratio : ndarray (nv, nE)   NaN where h0 was not reached.
    force, w0, separation, minimum_gap, r_minimum_gap : ndarray (nv, nE)
        Values at the end of the run [N, m] (also where the target was not reached).
    rigid_force : ndarray (nv,)   F_rigid at h0 [N].
    approach_speed : ndarray (nv,)   V = -dD/dt at h0 on the rigid wall [m/s].
    small_deformation : ndarray (nv, nE)   5.234 eps (the first-order w0/h0).
    steps : ndarray of int (nv, nE)
    messages : ndarray of str (nv, nE)   the solver's messages.
    wall_time : float   seconds for the whole map.
    """

    preset: MapPreset
    viscosity: float
    central_gap: float
    poisson_ratio: float
    moduli: np.ndarray
    velocities: np.ndarray
    outcome: np.ndarray
    w0_over_h0: np.ndarray
    force_ratio: np.ndarray
    force: np.ndarray
    w0: np.ndarray
    separation: np.ndarray
    minimum_gap: np.ndarray
    r_minimum_gap: np.ndarray
    rigid_force: np.ndarray
    approach_speed: np.ndarray
    small_deformation: np.ndarray
    steps: np.ndarray
    messages: np.ndarray
    wall_time: float = field(default=0.0)

    @property
    def reached(self) -> np.ndarray:
        """Boolean (nv, nE): the central gap reached the target."""
        return np.isin(self.outcome, _REACHED)

    def rows(self):
        """One dict per (velocity, modulus), SI units in the keys as ``name [unit]`` (CSV rows;
        the column naming of every table the package writes)."""
        out = []
        p = self.preset
        for i, v in enumerate(self.velocities):
            for j, E in enumerate(self.moduli):
                out.append(
                    {
                        "preset": p.name,
                        "radius [m]": p.radius,
                        "stiffness [N/m]": p.stiffness,
                        "viscosity [Pa s]": self.viscosity,
                        "central_gap [m]": self.central_gap,
                        "poisson_ratio": self.poisson_ratio,
                        "velocity [m/s]": float(v),
                        "youngs_modulus [Pa]": float(E),
                        "outcome": str(self.outcome[i, j]),
                        "w0_over_h0": float(self.w0_over_h0[i, j]),
                        "force_ratio": float(self.force_ratio[i, j]),
                        "small_deformation_w0_over_h0": float(self.small_deformation[i, j]),
                        "force [N]": float(self.force[i, j]),
                        "rigid_force [N]": float(self.rigid_force[i]),
                        "w0 [m]": float(self.w0[i, j]),
                        "separation [m]": float(self.separation[i, j]),
                        "minimum_gap [m]": float(self.minimum_gap[i, j]),
                        "r_minimum_gap [m]": float(self.r_minimum_gap[i, j]),
                        "steps": int(self.steps[i, j]),
                        "message": str(self.messages[i, j]),
                    }
                )
        return out


def _base_scene(preset, viscosity, gap, numerics):
    return {
        "probe": {"radius": preset.radius},
        "fluid": {"viscosity": viscosity},
        "wall": {"model": "rigid"},
        "spring": {"stiffness": preset.stiffness},
        "drive": {
            "start_separation": preset.start_separation,
            "velocity": 1.0,
            "stop": {"central_gap": gap},
        },
        "numerics": dict(numerics, save_profiles=False),
    }


def _classify(res, R, gap):
    if (
        res.success
        and res.events
        and res.events[-1][0] == "stop"
        and abs(res.h0[-1] / gap - 1) < 1e-3
    ):
        w0 = max(float(res.w0[-1]), 0.0)
        extent = max(float(res.r_hmin[-1]), math.sqrt(2 * R * w0))
        if extent > GEOMETRY_LIMIT * R:
            return "beyond_model", (
                f"deformed region {extent:.3g} m > {GEOMETRY_LIMIT} R: "
                "outside the parabolic lubrication model"
            )
        if res.r_hmin[-1] > 0:
            return "dimple", f"minimum gap off the axis at r = {res.r_hmin[-1]:.3g} m"
        return "ok", res.message
    if res.status == "contact":
        return "rim_contact", (
            "central gap not reached: " + res.message + f"; central gap {res.h0[-1]:.3g} m"
        )
    if res.status in OUTCOMES:
        return res.status, "central gap not reached: " + res.message
    return "failure", f"central gap not reached ({res.status}): {res.message}"


def deformation_map(
    preset="afm",
    *,
    moduli=None,
    velocities=None,
    viscosity=WATER_VISCOSITY,
    central_gap=20e-9,
    poisson_ratio=0.5,
    numerics=None,
    progress=None,
) -> DeformationMap:
    """Compute a deformation map (see the module docstring).

    Parameters
    ----------
    preset : str or MapPreset
        "afm" or "sfa" (:data:`PRESETS`) or a custom :class:`MapPreset`.
    moduli : sequence of float, optional
        Young's moduli [Pa] (default 1 kPa - 10 GPa, 3 per decade).
    velocities : sequence of float, optional
        Drive velocities [m/s] (default: the preset's).
    viscosity : float
        mu [Pa s] (default water at 25 C, 0.89 mPa s).
    central_gap : float
        Target central film thickness h0 [m] (default 20 nm).
    poisson_ratio : float
        nu of the half-space (default 0.5, incompressible).
    numerics : mapping, optional
        Scene ``numerics`` (default N = 80, rtol = 1e-4: about 0.1 % in F and w0).
    progress : callable(done, total, velocity, modulus), optional
        Called before each run (for a progress display).

    Returns
    -------
    DeformationMap
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ParameterError(
                f"unknown deformation-map preset {preset!r}; known: {', '.join(PRESETS)}"
            )
        preset = PRESETS[preset]
    E_list = np.array(DEFAULT_MODULI if moduli is None else moduli, dtype=float)
    v_list = np.array(preset.velocities if velocities is None else velocities, dtype=float)
    if E_list.ndim != 1 or E_list.size == 0 or not np.all(E_list > 0):
        raise ParameterError("moduli must be a non-empty list of positive Young's moduli (Pa)")
    if v_list.ndim != 1 or v_list.size == 0 or not np.all(v_list > 0):
        raise ParameterError(
            "velocities must be a non-empty list of positive approach velocities (m/s)"
        )
    if not 0 < central_gap < preset.start_separation:
        raise ParameterError(
            f"central_gap must lie between 0 and the start separation "
            f"{preset.start_separation:g} m, got {central_gap:g}"
        )
    num = {"grid_points": 80, "rtol": 1e-4} if numerics is None else dict(numerics)
    t0 = time.perf_counter()
    base = Scene.from_dict(_base_scene(preset, viscosity, central_gap, num))
    shape = (v_list.size, E_list.size)
    arrays = {
        k: np.full(shape, np.nan)
        for k in (
            "w0_over_h0",
            "force_ratio",
            "force",
            "w0",
            "separation",
            "minimum_gap",
            "r_minimum_gap",
            "small_deformation",
        )
    }
    outcome = np.empty(shape, dtype=object)
    messages = np.empty(shape, dtype=object)
    steps = np.zeros(shape, dtype=int)
    rigid_F = np.full(v_list.size, np.nan)
    speed = np.full(v_list.size, np.nan)
    R, mu = preset.radius, viscosity
    total = v_list.size * (E_list.size + 1)
    done = 0
    for i, v in enumerate(v_list):
        if progress is not None:
            progress(done, total, float(v), None)
        rig = solve(base.replace(**{"drive.velocity": float(v)}), error_estimate=False)
        done += 1
        if rig.success:
            rigid_F[i] = rig.F[-1]
            speed[i] = rig.F[-1] * rig.h0[-1] / (6 * math.pi * mu * R**2)
        for j, E in enumerate(E_list):
            if progress is not None:
                progress(done, total, float(v), float(E))
            sc = base.replace(
                **{
                    "drive.velocity": float(v),
                    "wall": {
                        "model": "half_space",
                        "youngs_modulus": float(E),
                        "poisson_ratio": poisson_ratio,
                    },
                }
            )
            res = solve(sc, error_estimate=False)
            done += 1
            kind, msg = _classify(res, R, central_gap)
            outcome[i, j], messages[i, j] = kind, msg
            steps[i, j] = res.counters.steps
            arrays["force"][i, j] = res.F[-1]
            arrays["w0"][i, j] = res.w0[-1]
            arrays["separation"][i, j] = res.D[-1]
            arrays["minimum_gap"][i, j] = res.hmin[-1]
            arrays["r_minimum_gap"][i, j] = res.r_hmin[-1]
            if kind in _REACHED:
                arrays["w0_over_h0"][i, j] = res.w0[-1] / res.h0[-1]
                arrays["force_ratio"][i, j] = res.F[-1] / rigid_F[i]
            if np.isfinite(speed[i]):
                arrays["small_deformation"][i, j] = (
                    ref.CENTRAL_DEFORMATION_COEFFICIENT
                    * ref.deformation_parameter(central_gap, R, mu, speed[i], E, poisson_ratio)
                )
    if progress is not None:
        progress(done, total, None, None)
    for a in (*arrays.values(), outcome, messages, steps, rigid_F, speed, E_list, v_list):
        a.setflags(write=False)
    return DeformationMap(
        preset,
        float(viscosity),
        float(central_gap),
        float(poisson_ratio),
        E_list,
        v_list,
        outcome,
        rigid_force=rigid_F,
        approach_speed=speed,
        steps=steps,
        messages=messages,
        wall_time=time.perf_counter() - t0,
        **arrays,
    )


def write_csv(dmap: DeformationMap, path) -> None:
    """Write the map as CSV (one row per velocity and modulus, SI units in the header)."""
    rows = dmap.rows()
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{x:.8g}" if isinstance(x, float) else x) for k, x in r.items()})


def _velocity_label(v):
    for unit, f in (("mm/s", 1e-3), ("um/s", 1e-6), ("nm/s", 1e-9)):
        if v >= f * (1 - 1e-9):
            return f"{v / f:g} {unit}"
    return f"{v / 1e-9:g} nm/s"


def plot_map(dmap: DeformationMap, path) -> None:
    """Plot w0/h0 and F/F_rigid versus E (PDF, PNG or SVG by the file suffix).

    Filled markers: reached and inside the model; open markers: ``beyond_model``;
    crosses at the top of the axes: the central gap was not reached
    (``rim_contact`` or a solver failure); dashed: the small-deformation
    closed form 5.234 eps.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.6))
    cmap = plt.get_cmap("plasma")
    E = dmap.moduli
    y_top = 300.0
    nv = dmap.velocities.size
    for i, v in enumerate(dmap.velocities):
        col = cmap(0.85 * i / max(1, nv - 1))
        oc = dmap.outcome[i]
        ok = np.isin(oc, ("ok", "dimple"))
        beyond = oc == "beyond_model"
        failed = ~dmap.reached[i]
        lab = _velocity_label(v)
        a1.loglog(E, dmap.w0_over_h0[i], "-", color=col, lw=1)
        a1.loglog(E[ok], dmap.w0_over_h0[i][ok], "o", color=col, ms=4, label=lab)
        a1.loglog(E[beyond], dmap.w0_over_h0[i][beyond], "o", mfc="none", color=col, ms=5)
        a1.loglog(E[failed], np.full(failed.sum(), y_top * 0.6**i), "x", color=col, ms=6)
        a1.loglog(E, dmap.small_deformation[i], "--", color=col, lw=0.7)
        a2.loglog(E, dmap.force_ratio[i], "-", color=col, lw=1)
        a2.loglog(E[ok], dmap.force_ratio[i][ok], "o", color=col, ms=4, label=lab)
        a2.loglog(E[beyond], dmap.force_ratio[i][beyond], "o", mfc="none", color=col, ms=5)
    a1.axhline(0.01, color="grey", lw=0.7, ls=":")
    a1.text(E[0], 0.012, "w0/h0 = 1 %", color="grey", fontsize=8)
    a1.set_ylim(1e-8, y_top * 2)
    a1.set_xlabel("Young's modulus E [Pa] (half-space, nu = %g)" % dmap.poisson_ratio)
    a1.set_ylabel(f"w0/h0 at h0 = {dmap.central_gap * 1e9:g} nm")
    a1.legend(fontsize=8, title="drive velocity", title_fontsize=8)
    a1.grid(True, which="major", alpha=0.3)
    a2.axhline(1.0, color="grey", lw=0.7)
    a2.set_xlabel("Young's modulus E [Pa]")
    a2.set_ylabel(f"F / F_rigid at h0 = {dmap.central_gap * 1e9:g} nm")
    a2.grid(True, which="major", alpha=0.3)
    fig.suptitle(
        f"Deformation map, {dmap.preset.label}, mu = {dmap.viscosity:g} Pa s\n"
        "dashed: 5.234 eps (small deformation); open: beyond the parabolic model "
        f"(> {GEOMETRY_LIMIT} R); x: {dmap.central_gap * 1e9:g} nm not reached",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
