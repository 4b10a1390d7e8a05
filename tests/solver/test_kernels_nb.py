"""The compiled residual and Jacobian (numba, ``_kernels_nb``) against the numpy code and
finite differences, on random states for every feature combination they cover; the
scenes they do not cover (slip, surface forces) keep the numpy code."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.solver import _kernels_nb, solve
from ehd_pipeline.solver.core import _Drive, grid_for, influence_matrix
from ehd_pipeline.solver.scene import Scene
from ehd_pipeline.solver.system import StepCoefficients, System

from .test_system import fd_jacobian

pytestmark = pytest.mark.skipif(
    not _kernels_nb.available(), reason="numba not importable or EHD_NO_NUMBA set"
)

R = 5e-6
WALLS = {
    "rigid": {"model": "rigid"},
    "half_space": {"model": "half_space", "youngs_modulus": 1e5, "poisson_ratio": 0.5},
    "kelvin_voigt": {
        "model": "half_space",
        "youngs_modulus": 1e5,
        "poisson_ratio": 0.3,
        "retardation_time": 1e-4,
    },
    "layer": {
        "model": "layer",
        "youngs_modulus": 1e6,
        "poisson_ratio": 0.4,
        "thickness": 1e-6,
    },
}


def scene_dict(wall, spring=True, slip=0.0, forces=False, n=24):
    d = {
        "probe": {"radius": R},
        "fluid": {"viscosity": 1e-3, "slip_length": slip},
        "wall": wall,
        "drive": {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 10e-9}},
        "numerics": {"grid_points": n},
    }
    if spring:
        d["spring"] = {"stiffness": 0.5}
    if forces:
        d["surface_forces"] = {"hamaker": 1e-20}
    return d


def system_for(**kw):
    sc = Scene.from_dict(scene_dict(**kw))
    g = grid_for(sc)
    G = influence_matrix(sc.wall, g)
    return System(sc, g, G, _Drive(sc.drive), (10e-9, 1e-4)), g


def random_step(s, g, rng, spring):
    n = g.n
    dt = 2e-5 * (0.5 + rng.random())
    a0 = 1.0 + rng.random()
    hist_w = 1e-9 * rng.random(n) if s.deformable else None
    a, bw = s.kv_coefficients(a0, dt)
    co = StepCoefficients(1e-4, dt, a0, hist_w, a0 * 60e-9 - 1e-10 * rng.random(), a, bw)
    x = np.concatenate(
        [
            2e-3 * (1 + rng.random(n)) / (1 + (g.r / 1e-6) ** 2),
            [(40e-9 + 40e-9 * rng.random()) / s.Hs] if spring else [],
        ]
    )
    return x, co


def both_paths(s, x, co):
    """(residual, state, Jacobian) by the kernel and by the numpy code."""
    assert s.kernels is not None
    out = []
    for nb in (s.kernels, None):
        s.kernels = nb
        co.cache = None
        res, st = s.residual(x, co)
        out.append((res, st, s.jacobian(st, co)))
    s.kernels = _kernels_nb
    return out


@pytest.mark.parametrize("wall", list(WALLS))
@pytest.mark.parametrize("spring", [True, False])
def test_kernel_matches_numpy_code(wall, spring):
    s, g = system_for(wall=WALLS[wall], spring=spring)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, co = random_step(s, g, rng, spring)
        (r1, s1, J1), (r0, s0, J0) = both_paths(s, x, co)
        # rows are O(1) scaled; compare to the largest term of each row
        assert np.max(np.abs(r1 - r0)) <= 1e-12 * max(np.abs(r0).max(), 1.0)
        for f in ("q", "p", "h"):
            a1, a0 = getattr(s1, f), getattr(s0, f)
            assert np.max(np.abs(a1 - a0)) <= 1e-12 * np.abs(a0).max()
        assert (s1.w is None) == (s0.w is None)
        if s0.w is not None:
            assert np.max(np.abs(s1.w - s0.w)) <= 1e-12 * np.abs(s0.w).max()
        assert s1.F == pytest.approx(s0.F, rel=1e-12)
        assert s1.D == pytest.approx(s0.D, rel=1e-14)
        assert np.max(np.abs(J1 - J0)) <= 1e-12 * np.abs(J0).max()


@pytest.mark.parametrize("wall", list(WALLS))
@pytest.mark.parametrize("spring", [True, False])
def test_conservation_projection_matches_numpy_code(wall, spring):
    s, g = system_for(wall=WALLS[wall], spring=spring)
    rng = np.random.default_rng(4)
    for _ in range(5):
        x, co = random_step(s, g, rng, spring)
        res, st = s.residual(x, co)
        Sb = abs(s.balances(st, co)[0])  # the imbalance before the projection
        x1, s1 = s.conserve(x, st, co)
        s.kernels = None
        x0, s0 = s.conserve(x, st, co)
        S0, P0, mag = s.balances(s0, co)
        s.kernels = _kernels_nb
        S1, P1, _ = s.balances(s1, co)
        # the same remaining imbalance (one linearised projection from a random state)
        assert abs(S1 - S0) <= 1e-9 * (mag + Sb)
        if P0 is not None:
            assert abs(P1 - P0) <= 1e-12 * abs(s0.D)
        assert np.max(np.abs(x1 - x0)) <= 1e-12 * np.abs(x0).max()
        for f in ("q", "h"):
            a1, a0 = getattr(s1, f), getattr(s0, f)
            assert np.max(np.abs(a1 - a0)) <= 1e-12 * np.abs(a0).max()
        assert s1.F == pytest.approx(s0.F, rel=1e-12)
        assert s1.D == pytest.approx(s0.D, rel=1e-14)
        if s0.w is not None:
            assert np.max(np.abs(s1.w - s0.w)) <= 1e-12 * np.abs(s0.w).max()
        else:
            assert s1.w is None


@pytest.mark.parametrize("wall", ["half_space", "kelvin_voigt", "rigid"])
def test_kernel_jacobian_matches_finite_differences(wall):
    s, g = system_for(wall=WALLS[wall], spring=True)
    x, co = random_step(s, g, np.random.default_rng(2), True)
    res, st = s.residual(x, co)
    J = s.jacobian(st, co)
    Jfd = fd_jacobian(s, x, co)
    assert np.max(np.abs(J - Jfd)) < 1e-5 * np.abs(Jfd).max()


def test_impossible_iterate_rejected():
    s, g = system_for(wall=WALLS["half_space"], spring=True)
    x, co = random_step(s, g, np.random.default_rng(3), True)
    x[-1] = -1e3  # separation far below zero: negative gaps
    assert s.residual(x, co) == (None, None)
    x[-1] = np.nan
    assert s.residual(x, co) == (None, None)


@pytest.mark.parametrize("kw", [dict(slip=1e-8), dict(forces=True)])
def test_uncovered_scenes_use_the_numpy_code(kw):
    s, _ = system_for(wall=WALLS["half_space"], **kw)
    assert s.kernels is None


@pytest.mark.parametrize("wall", ["half_space", "kelvin_voigt"])
def test_whole_approach_same_as_numpy_code(monkeypatch, wall):
    sc = Scene.from_dict(scene_dict(WALLS[wall], n=31))
    fast = solve(sc, error_estimate=False)
    monkeypatch.setattr(_kernels_nb, "available", lambda: False)
    ref = solve(sc, error_estimate=False)
    assert fast.success and ref.success
    # the compiled Newton iterations follow the same rules: the same cost counters
    for c in ("steps", "rejected_steps", "rhs_evaluations", "newton_iterations"):
        assert getattr(fast.counters, c) == getattr(ref.counters, c), c
    assert fast.final["force"] == pytest.approx(ref.final["force"], rel=1e-9)
    assert fast.final["central_deformation"] == pytest.approx(
        ref.final["central_deformation"], rel=1e-9
    )


def test_the_compiled_loop_is_available_where_the_kernels_are():
    """With numba importable the compiled loop must be too (its LAPACK binding is numba's
    internal one): otherwise the solver silently runs the slower Python loop and the loop's
    own tests skip."""
    import os

    from ehd_pipeline.solver import _loop_nb, stepping

    assert _loop_nb.available()
    assert stepping.USE_COMPILED_LOOP or "EHD_NO_COMPILED_LOOP" in os.environ


def test_compilation_is_announced_once(monkeypatch):
    """The first numba compilation of a solver function (not a cache load, not another
    package's function) writes one line to stderr; later ones stay silent."""
    import io
    import types

    notice = _kernels_nb._CompileNotice(io.StringIO())

    def event(module):
        disp = types.SimpleNamespace(py_func=types.SimpleNamespace(__module__=module))
        return types.SimpleNamespace(data={"dispatcher": disp, "args": ()}, is_start=True)

    notice.on_start(event("somebody_else.module"))
    assert notice.stream.getvalue() == ""
    notice.on_start(event("ehd_pipeline.solver._loop_nb"))
    notice.on_start(event("ehd_pipeline.solver._kernels_nb"))
    assert notice.stream.getvalue() == _kernels_nb.COMPILE_NOTICE
    assert "once" in _kernels_nb.COMPILE_NOTICE and "cache" in _kernels_nb.COMPILE_NOTICE
