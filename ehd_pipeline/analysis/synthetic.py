r"""Synthetic colloid-probe force curves with known truth (rigid walls), for tests and benchmarks.

:func:`drainage_curve` integrates the force balance on the cantilever during a
triangular piezo ramp (approach, then retract at the same base speed):

.. math:: k\,(D - z) = F_s(D) + \frac{6\pi\mu R^2 f^*(D,b)}{D}\,(-\dot D) + c\,(-\dot z),

with the base height ``z`` measured from the contact height (so the deflection
is ``D - z`` and the tip position ``z + deflection`` = ``D`` above contact),
``F_s`` the DLVO force, ``f*`` Vinogradova's slip factor and ``c`` the
cantilever drag coefficient (all from :mod:`ehd_pipeline.physics`). The ODE
for ``D(t)`` is stiff near the wall and is solved with LSODA. Noise (white,
Gaussian, in force), a linear tilt of the baseline with height, a drift in time
and an offset are then added to the deflection.

:func:`contact_curve` is a quasi-static curve with a hard wall (constant
compliance in contact) and an optional double-layer repulsion, for the
contact-point methods.

The curves are :class:`~ehd_pipeline.data.ForceCurve` objects with columns
``time``, ``height_piezo``, ``deflection`` and ``segment`` (0 approach, 1
retract) and the metadata a real file would give (``spring_constant``,
``probe_radius``, speeds, rate). The absolute height of the contact is
``contact_height`` [m], so the true tip position at contact is that value.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..data import ForceCurve
from ..errors import FitError
from ..physics import hydrodynamics as hyd
from ..physics import surface_forces as sf

__all__ = ["SurfaceParameters", "conservative_force", "drainage_curve", "contact_curve"]


@dataclass(frozen=True)
class SurfaceParameters:
    """DLVO parameters of a synthetic curve (SI; ``None`` switches a term off)."""

    hamaker_constant: float | None = None
    debye_length: float | None = None
    surface_potential_1: float = 0.0
    surface_potential_2: float = 0.0
    edl_model: str = "constant_potential"


def conservative_force(D, radius, surface: SurfaceParameters):
    """The DLVO force [N] of ``surface`` at separations ``D`` [m]."""
    pots = None
    if surface.debye_length is not None:
        pots = (surface.surface_potential_1, surface.surface_potential_2)
    return sf.surface_force_sphere_plane(
        D,
        radius,
        hamaker=surface.hamaker_constant,
        debye_length=surface.debye_length,
        potentials=pots,
        model=surface.edl_model,
    )


def _ramp(speed, z_far, z_near, rate):
    t_half = (z_far - z_near) / speed
    n_half = max(int(round(t_half * rate)), 10)
    t = np.arange(2 * n_half) / rate
    z = np.where(t <= t_half, z_far - speed * t, z_near + speed * (t - t_half))
    seg = (t > t_half).astype(np.int8)
    zdot = np.where(t <= t_half, -speed, speed)
    return t, z, seg, zdot, t_half


def drainage_curve(
    speed: float,
    *,
    radius: float = 10e-6,
    viscosity: float = 1e-3,
    spring_constant: float = 0.1,
    slip_length: float = 0.0,
    walls: str = "both",
    surface: SurfaceParameters | None = None,
    drag_coefficient: float = 0.0,
    z_far: float = 2e-6,
    z_near: float = 5e-9,
    rate: float | None = None,
    n_points: int = 2000,
    noise: float = 0.0,
    tilt: float = 0.0,
    drift: float = 0.0,
    offset: float = 0.0,
    contact_height: float = 1e-5,
    seed=None,
    metadata: Mapping | None = None,
) -> ForceCurve:
    """A dynamic approach-retract curve against a rigid wall (see the module docstring).

    Parameters
    ----------
    speed : float
        Base (piezo) speed [m/s], > 0, for both approach and retract.
    radius, viscosity, spring_constant, slip_length : float
        [m], [Pa s], [N/m], [m].
    walls : {"both", "one"}
        Slipping walls.
    surface : SurfaceParameters, optional
        DLVO force (default none).
    drag_coefficient : float
        Cantilever-body drag [N s/m].
    z_far, z_near : float
        Base height above the contact height at the start / turning point [m].
    rate : float, optional
        Sampling rate [Hz]; default: ``n_points`` points over the ramp.
    noise : float
        Standard deviation of white force noise [N].
    tilt : float
        Baseline tilt [N/m] (force added per metre of base height above contact).
    drift : float
        Force drift [N/s].
    offset : float
        Constant force offset [N].
    contact_height : float
        Absolute base height of the contact [m] (the true tip position at contact).
    seed : int or numpy Generator, optional
        For the noise.
    """
    surface = surface or SurfaceParameters()
    if rate is None:
        rate = n_points * speed / (2.0 * (z_far - z_near))
    t, z, seg, zdot, t_half = _ramp(speed, z_far, z_near, rate)
    c6 = 6.0 * np.pi * viscosity * radius**2
    scale = 1e-9  # integrate D in nm

    def fs(D):
        return conservative_force(D, radius, surface)

    def rhs(tt, y):
        D = max(y[0] * scale, 1e-13)
        zz = z_far - speed * tt if tt <= t_half else z_near + speed * (tt - t_half)
        zd = -speed if tt <= t_half else speed
        fstar = 1.0 if slip_length == 0 else float(hyd.slip_factor(D, slip_length, walls))
        net = spring_constant * (D - zz) - float(fs(D)) - drag_coefficient * (-zd)
        return [-net * D / (c6 * fstar) / scale]

    # start in the steady state of the far field: deflection = (F_s + drag + drainage)/k
    D0 = z_far
    for _ in range(50):
        fstar0 = 1.0 if slip_length == 0 else float(hyd.slip_factor(D0, slip_length, walls))
        D0 = (
            z_far
            + (float(fs(D0)) + drag_coefficient * speed + c6 * fstar0 * speed / D0)
            / spring_constant
        )
    pieces = []
    y0 = [D0 / scale]
    for lo, hi, mask in ((0.0, t_half, t <= t_half), (t_half, t[-1], t > t_half)):
        te = np.append(t[mask], hi) if t[mask][-1] < hi else t[mask]
        sol = solve_ivp(
            rhs,
            (lo, hi),
            y0,
            method="Radau",
            t_eval=te,
            rtol=1e-8,
            atol=1e-6,
            max_step=(hi - lo) / 50,
        )
        if not sol.success:
            raise FitError(f"synthetic curve: the ODE solver failed ({sol.message})")
        pieces.append(sol.y[0, : np.count_nonzero(mask)])
        y0 = [sol.y[0, -1]]
    D = np.concatenate(pieces) * scale
    deflection = D - z
    rng = np.random.default_rng(seed)
    extra = offset + tilt * z + drift * t
    if noise > 0:
        extra = extra + rng.normal(0.0, noise, t.size)
    deflection = deflection + extra / spring_constant
    meta = {
        "spring_constant": spring_constant,
        "probe_radius": radius,
        "speed_approach": speed,
        "speed_retract": speed,
        "rate": rate,
        "path": f"synthetic:drainage(v={speed:g} m/s)",
        "format": "synthetic",
    }
    meta.update(metadata or {})
    return ForceCurve(
        {"time": t, "height_piezo": contact_height + z, "deflection": deflection, "segment": seg},
        meta,
    )


def contact_curve(
    *,
    spring_constant: float = 0.05,
    speed: float = 1e-6,
    z_far: float = 1e-6,
    z_near: float = -100e-9,
    n_points: int = 2000,
    compliance: float = 1.0,
    noise: float = 5e-12,
    tilt: float = 0.0,
    drift: float = 0.0,
    offset: float = 0.0,
    radius: float = 5e-6,
    surface: SurfaceParameters | None = None,
    contact_height: float = 2e-6,
    seed=None,
) -> ForceCurve:
    """A quasi-static hard-wall curve: F = k * compliance * (-z) in contact (z < 0).

    Out of contact (z > 0) the deflection solves k (D - z) = F_s(D) with
    D = z + deflection (fixed point; keep ``F_s`` repulsive and weak so that it
    has one solution). Tilt [N/m], drift [N/s], offset [N] and white noise [N]
    are added as in :func:`drainage_curve`. The true tip position at contact
    is ``contact_height``.
    """
    rate = n_points * speed / (2.0 * (z_far - z_near))
    t, z, seg, _, _ = _ramp(speed, z_far, z_near, rate)
    defl = np.where(z < 0, -compliance * z, 0.0)
    if surface is not None:
        out = z > 0
        d = np.zeros(np.count_nonzero(out))
        for _ in range(200):
            D = np.maximum(z[out] + d, 1e-10)
            d_new = conservative_force(D, radius, surface) / spring_constant
            if np.max(np.abs(d_new - d)) < 1e-15:
                break
            d = 0.5 * (d + d_new)
        defl[out] = d
    rng = np.random.default_rng(seed)
    extra = offset + tilt * z + drift * t + (rng.normal(0.0, noise, t.size) if noise else 0.0)
    defl = defl + extra / spring_constant
    meta = {
        "spring_constant": spring_constant,
        "probe_radius": radius,
        "speed_approach": speed,
        "speed_retract": speed,
        "rate": rate,
        "path": "synthetic:contact",
        "format": "synthetic",
    }
    return ForceCurve(
        {"time": t, "height_piezo": contact_height + z, "deflection": defl, "segment": seg}, meta
    )
