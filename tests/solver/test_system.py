"""The discrete system: analytic Jacobian against finite differences, grid properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehd_pipeline.solver.core import _Drive, grid_for, influence_matrix
from ehd_pipeline.solver.grid import make_grid
from ehd_pipeline.solver.scene import Scene
from ehd_pipeline.solver.system import StepCoefficients, System

R = 5e-6


def system_for(wall, spring=True, forces=True, slip=5e-9, walls="both"):
    d = {
        "probe": {"radius": R},
        "fluid": {"viscosity": 1e-3, "slip_length": slip, "slip": walls},
        "wall": wall,
        "drive": {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 10e-9}},
        "numerics": {"grid_points": 24},
    }
    if spring:
        d["spring"] = {"stiffness": 0.5}
    if forces:
        d["surface_forces"] = {"hamaker": 1e-20, "debye_length": 5e-9, "potentials": [-0.03, -0.04]}
    sc = Scene.from_dict(d)
    g = grid_for(sc)
    G = influence_matrix(sc.wall, g)
    return System(sc, g, G, _Drive(sc.drive), (10e-9, 1e-4)), g


@pytest.mark.parametrize(
    "wall",
    [
        {"model": "rigid"},
        {"model": "half_space", "youngs_modulus": 1e5, "poisson_ratio": 0.5},
        {
            "model": "half_space",
            "youngs_modulus": 1e5,
            "poisson_ratio": 0.3,
            "retardation_time": 1e-4,
        },
    ],
)
@pytest.mark.parametrize("spring", [True, False])
@pytest.mark.parametrize("slip", [(5e-9, "both"), (1e-3, "both"), (1e-3, "one")])
def test_jacobian_matches_finite_differences(wall, spring, slip):
    s, g = system_for(wall, spring=spring, slip=slip[0], walls=slip[1])
    n = g.n
    rng = np.random.default_rng(0)
    dt = 2e-5
    a0 = 1.4
    hist_w = 1e-9 * rng.random(n) if s.deformable else None
    a, bw = s.kv_coefficients(a0, dt)
    co = StepCoefficients(1e-4, dt, a0, hist_w, a0 * 60e-9 - 1e-10, a, bw)
    x = np.concatenate(
        [2e-3 * (1 + rng.random(n)) / (1 + (g.r / 1e-6) ** 2), [60e-9 / s.Hs] if spring else []]
    )
    res, st = s.residual(x, co)
    J = s.jacobian(st, co)
    Jfd = fd_jacobian(s, x, co)
    scale = np.abs(Jfd).max()
    assert np.max(np.abs(J - Jfd)) < 1e-5 * scale


def fd_jacobian(s, x, co):
    """Central-difference Jacobian of ``s.residual`` at ``x`` (relative step 1e-6)."""
    cols = []
    for j in range(x.size):
        dx = 1e-6 * max(abs(x[j]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[j] += dx
        xm[j] -= dx
        cols.append((s.residual(xp, co)[0] - s.residual(xm, co)[0]) / (2 * dx))
    return np.stack(cols, axis=1)


def test_grid_geometry():
    g = make_grid(R, 10e-9, 400e-9, 50)
    assert g.r[0] == 0 and np.all(np.diff(g.r) > 0)
    assert g.r_max == pytest.approx(12 * math.sqrt(2 * R * 400e-9))
    # volumes and weights integrate r dr and r^3 dr exactly / to second order
    assert g.volumes.sum() == pytest.approx(g.r_max**2 / 2, rel=1e-14)
    assert g.weights.sum() == pytest.approx(g.r_max**2 / 2, rel=1e-14)
    f = np.exp(-((g.r / 1e-6) ** 2))
    exact = 0.5e-12
    assert g.smooth_weights @ f == pytest.approx(exact, rel=1e-6)
    assert not g.r.flags.writeable


def test_influence_matrix_is_built_once_per_grid():
    from ehd_pipeline.solver import solve
    from ehd_pipeline.solver.core import clear_influence_cache, influence_cache_info

    clear_influence_cache()
    sc = {
        "probe": {"radius": R},
        "fluid": {"viscosity": 1e-3},
        "wall": {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
        "drive": {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 50e-9}},
        "numerics": {"grid_points": 24, "rtol": 1e-3},
    }
    forces = []
    for E in (1e5, 1e6, 1e7):  # a fit loop over E: one matrix
        sc["wall"]["youngs_modulus"] = E
        forces.append(solve(sc, save_profiles=False, error_estimate=False).F[-1])
    info = influence_cache_info()
    assert info["misses"] == 1 and info["hits"] == 2
    assert 0 < forces[0] < forces[1] < forces[2]  # a softer wall: a smaller force at equal D
    sc["numerics"]["grid_points"] = 25  # another grid: another matrix
    solve(sc, save_profiles=False, error_estimate=False)
    assert influence_cache_info()["misses"] == 2


def test_integrator_reads_only_the_step_equations_protocol():
    """The Integrator uses the System only through the written StepEquations Protocol."""
    from ehd_pipeline.solver.stepping import Event, Integrator, StepEquations

    s, g = system_for(
        {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
        spring=True,
        forces=False,
    )
    assert isinstance(s, StepEquations)
    allowed = {n for n in dir(StepEquations) if not n.startswith("_")} | set(
        StepEquations.__annotations__
    )

    class Guard:
        def __init__(self, inner):
            object.__setattr__(self, "_inner", inner)

        def __getattr__(self, name):
            if name not in allowed:
                raise AssertionError(f"Integrator read System.{name}, not in StepEquations")
            return getattr(object.__getattribute__(self, "_inner"), name)

    n = g.n
    x0 = np.zeros(s.nx)
    x0[n] = 100e-9 / s.Hs
    co0 = StepCoefficients(0.0, 1.0, 1.0, np.zeros(n), 0.0, 1.0, 0.0)
    st0 = s.state(x0, co0)
    states = []
    integ = Integrator(Guard(s), 1e-3, 2000, 1e-9, lambda st, kind: states.append(st))
    ev = [Event("stop.central_gap", "central_gap", 20e-9, "stop", 20e-9)]
    status, _, st, _ = integ.run(x0, st0, 1e-4 * s.Ts, ev, [], None, 1e-10, 1e-13 * s.Ts)
    assert status == "stop_condition" and st.h[0] == pytest.approx(20e-9, rel=1e-5)
    assert integ.replay(x0, st0, integ.times[:5]) is not None
