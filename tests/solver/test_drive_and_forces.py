"""Drives (table, turn, stop conditions), surface forces and retraction."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.physics import surface_forces as sf
from ehd_pipeline.physics.hydrodynamics import taylor_force
from ehd_pipeline.solver import solve
from ehd_pipeline.solver.scene import Scene

R, MU = 5e-6, 1e-3


def scene(wall=None, drive=None, n=48, rtol=1e-4, **extra):
    return {
        "probe": {"radius": R},
        "fluid": {"viscosity": MU},
        "wall": wall or {"model": "rigid"},
        "drive": drive
        or {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 10e-9}},
        "numerics": {"grid_points": n, "rtol": rtol},
        **extra,
    }


@pytest.mark.parametrize("model", ["constant_potential", "constant_charge", "linear_superposition"])
def test_double_layer_and_vdw_force_rigid(model):
    # rigid wall: F = Taylor force + Derjaguin surface force 2 pi R W(D), exactly for
    # the parabolic gap (the solver integrates Pi(h(r)) over r with its analytic tail)
    forces = {"hamaker": 1e-20, "debye_length": 10e-9, "potentials": [-0.03, -0.05], "model": model}
    V = 1e-6
    res = solve(
        scene(
            drive={"start_separation": 100e-9, "velocity": V, "stop": {"central_gap": 5e-9}},
            n=64,
            surface_forces=forces,
        )
    )
    assert res.success and "Pi" in res.profiles
    kw = {k: forces[k] for k in ("hamaker", "debye_length", "potentials", "model")}
    expected = taylor_force(res.D, R, MU, V) + sf.surface_force_sphere_plane(res.D, R, **kw)
    sel = res.t > 0
    scale = np.abs(expected).max()
    assert np.max(np.abs(res.F[sel] - expected[sel])) < 2e-4 * scale
    # the wall is rigid: p is the hydrodynamic pressure alone, Pi = Pi(h)
    h = res.h[-1]
    assert np.allclose(res.Pi[-1], sf.disjoining_pressure(h, **kw), rtol=1e-12)


@pytest.mark.slow
def test_table_drive_equals_velocity_drive():
    vel = solve(scene(spring={"stiffness": 0.5}))
    t_end = vel.t[-1]
    # the same motion as a table with knots where the velocity does not change: the scene
    # drops them (the integrator would restart at each), the result is the velocity drive's
    ts = [0.0, 0.3 * t_end, 0.7 * t_end, t_end]
    table = {"table": {"time": ts, "position": [100e-9 - 1e-4 * t for t in ts]}}
    assert len(Scene.from_dict(scene(drive=table)).drive.table_time) == 2
    # knots with a (tiny) change of velocity are kept and hit exactly
    zs = [100e-9 - 1e-4 * t * (1 + 1e-6 * i) for i, t in enumerate(ts)]
    kinked = {"table": {"time": ts, "position": zs}}
    for drive in (table, kinked):
        tab = solve(scene(drive=drive, spring={"stiffness": 0.5}))
        assert tab.status == "finished" and tab.t[-1] == pytest.approx(t_end, rel=1e-12)
        assert tab.F[-1] == pytest.approx(vel.F[-1], rel=5e-4)
        assert tab.D[-1] == pytest.approx(vel.D[-1], rel=1e-4)
    for t in ts[1:-1]:
        assert np.min(np.abs(tab.t - t)) < 1e-12 * t_end  # knots are hit exactly


@pytest.mark.slow
def test_approach_then_retract_and_negative_pressure():
    d = {
        "start_separation": 100e-9,
        "velocity": 1e-4,
        "turn": {"central_gap": 10e-9},
        "retract_velocity": 2e-4,
        "stop": {"separation": 50e-9},
    }
    res = solve(
        scene(
            wall={"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
            drive=d,
            spring={"stiffness": 1.0},
        )
    )
    assert res.success and [e[0] for e in res.events] == ["turn", "stop"]
    i = int(np.flatnonzero(res.t == res.events[0][1])[0])
    assert res.h0[i] == pytest.approx(10e-9, rel=1e-6)
    assert res.D[-1] == pytest.approx(50e-9, rel=1e-6)
    # retraction: suction (negative pressure and force), reported as p_min
    assert res.F[-1] < 0 and res.p_min[-1] < 0
    assert res.p_min[-1] == pytest.approx(res.p[-1].min())
    # after the turn the drive moves away at 2e-4 m/s
    assert res.Z[-1] == pytest.approx(res.Z[i] + 2e-4 * (res.t[-1] - res.t[i]), rel=1e-9)


@pytest.mark.parametrize(
    "key,value", [("time", 3e-4), ("force", 2e-9), ("separation", 30e-9), ("minimum_gap", 30e-9)]
)
def test_stop_conditions_are_hit(key, value):
    d = {"start_separation": 100e-9, "velocity": 1e-4, "stop": {key: value}}
    res = solve(scene(drive=d, spring={"stiffness": 1.0}))
    assert res.status == "stop_condition", res.message
    got = {"time": res.t, "force": res.F, "separation": res.D, "minimum_gap": res.hmin}[key]
    assert got[-1] == pytest.approx(value, rel=1e-6)
    assert np.all(got[:-1] < value) if key in ("time", "force") else np.all(got[:-1] > value)


@pytest.mark.slow
def test_vdw_jump_in_ends_with_a_clear_status():
    res = solve(
        scene(
            drive={"start_separation": 100e-9, "velocity": 1e-6, "stop": {"central_gap": 0.01e-9}},
            wall={"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
            spring={"stiffness": 0.1},
            surface_forces={"hamaker": 1e-19},
        )
    )
    assert not res.success and res.status in ("contact", "instability")
    assert "jump-in" in res.message
    assert np.all(np.isfinite(res.F)) and np.all(res.hmin > 0)
    assert res.hmin[-1] == pytest.approx(1e-10, rel=1e-3)  # numerics.contact_gap


def test_turn_at_a_time():
    d = {
        "start_separation": 100e-9,
        "velocity": 1e-4,
        "turn": {"time": 5e-4},
        "stop": {"time": 8e-4},
    }
    res = solve(scene(drive=d, spring={"stiffness": 1.0}))
    assert res.status == "stop_condition" and res.t[-1] == pytest.approx(8e-4, rel=1e-12)
    assert res.events[0][0] == "turn" and res.events[0][1] == pytest.approx(5e-4, rel=1e-9)
    i = int(np.argmin(np.abs(res.t - 5e-4)))
    assert res.Z[i] == pytest.approx(100e-9 - 1e-4 * 5e-4, rel=1e-9)
    assert res.Z[-1] == pytest.approx(res.Z[i] + 1e-4 * 3e-4, rel=1e-9)


def test_table_drive_below_zero_with_a_spring():
    """With a spring the base may go below 0 while the force holds the sphere off.

    A soft spring driven past the wall: the velocity drive and the equal table
    drive (whose positions go negative) must agree, and the gap stays positive.
    """
    k, V = 1e-3, 1e-4
    drive = {"start_separation": 100e-9, "velocity": V, "stop": {"time": 2e-3}}
    vel = solve(scene(drive=drive, spring={"stiffness": k}))
    assert vel.success and vel.Z[-1] < 0 < vel.D[-1]
    ts = [0.0, 1e-3, 2e-3]
    table = {"table": {"time": ts, "position": [100e-9 - V * t for t in ts]}}
    tab = solve(scene(drive=table, spring={"stiffness": k}))
    assert tab.success and tab.D.min() > 0
    assert tab.F[-1] == pytest.approx(vel.F[-1], rel=5e-4)
    # without a spring the same table would push the undeformed sphere into the wall
    from ehd_pipeline.errors import SceneError

    with pytest.raises(SceneError, match="without a spring"):
        solve(scene(drive=table))


# -- stops validated ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "stop,key",
    [
        ({"separation": 500e-9}, "drive.stop.separation"),
        ({"central_gap": 100e-9}, "drive.stop.central_gap"),
        ({"force": 0.0}, "drive.stop.force"),
    ],
)
def test_stop_already_passed_at_the_start_is_an_error(stop, key):
    from ehd_pipeline.errors import EhdError, SceneError

    d = {"start_separation": 100e-9, "velocity": 1e-4, "stop": stop}
    with pytest.raises(SceneError, match=key.replace(".", r"\.")) as exc:
        solve(scene(drive=d, spring={"stiffness": 1.0}))
    assert isinstance(exc.value, EhdError) and isinstance(exc.value, ValueError)
    assert "at the start" in str(exc.value)


def test_turn_already_passed_is_an_error():
    from ehd_pipeline.errors import SceneError

    d = {
        "start_separation": 100e-9,
        "velocity": 1e-4,
        "turn": {"minimum_gap": 200e-9},
        "stop": {"separation": 100e-9},
    }
    with pytest.raises(SceneError, match=r"drive\.turn\.minimum_gap"):
        solve(scene(drive=d))


@pytest.mark.parametrize("spring", [None, {"stiffness": 1.0}])
def test_unreachable_stop_ends_early_with_a_named_status(spring):
    """Retracting from 20 nm with stop central_gap 1 nm once ran to t = 1e12 s and a gap of
    1e9 m; now it ends within 10 x the conditions' scale of drive travel."""
    d = {"start_separation": 20e-9, "velocity": -1e-3, "stop": {"central_gap": 1e-9}}
    extra = {"spring": spring} if spring else {}
    res = solve(scene(drive=d, **extra))
    assert res.status == "unreachable" and not res.success
    assert "central_gap = 1e-09 m" in res.message and "cannot be reached" in res.message
    assert res.D[-1] < 20e-9 + 10 * 20e-9 * 1.1  # the bound on travel: 10 L, L = 20 nm
    assert res.t[-1] < 1e-3 and res.counters.steps < 200


def test_prescribed_approach_with_strong_vdw_is_not_called_a_jump_in():
    res = solve(
        scene(
            drive={"start_separation": 100e-9, "velocity": 1e-6, "stop": {"central_gap": 0.01e-9}},
            surface_forces={"hamaker": 1e-19},
        )
    )
    assert res.status == "contact"
    assert "a jump-in)" not in res.message and "no jump-in" in res.message
