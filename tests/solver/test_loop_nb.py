"""The compiled integrator loop (``_loop_nb.run_loop``) against the Python loop of
``stepping.Integrator.run``: the same steps, orders, counters, events and fields, to the
last bit, on every drive, stop, wall and ending the compiled loop covers; the scenes it
does not cover run the Python loop.

The Python loop is itself checked against closed forms and converged references in the
other solver tests; this file checks that the compiled loop is the same algorithm."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.solver import _loop_nb, solve, stepping
from ehd_pipeline.solver.scene import Scene

pytestmark = pytest.mark.skipif(
    not _loop_nb.available(), reason="numba (or its LAPACK binding) not importable"
)

from .test_kernels_nb import R, WALLS  # the same four walls as the kernels' tests

APPROACH = {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 10e-9}}


def scene(wall="half_space", spring=True, drive=APPROACH, n=25, **numerics):
    d = {
        "probe": {"radius": R},
        "fluid": {"viscosity": 1e-3},
        "wall": WALLS[wall],
        "drive": drive,
        "numerics": {"grid_points": n, "rtol": 1e-3, "save_profiles": True, **numerics},
    }
    if spring:
        d["spring"] = {"stiffness": 0.5}
    return Scene.from_dict(d)


def both(monkeypatch, sc, estimate=False):
    """(compiled, python) results of a scene; asserts that the compiled loop ran."""
    calls = []
    real = _loop_nb.run_loop

    def counted(*a):
        calls.append(1)
        return real(*a)

    monkeypatch.setattr(_loop_nb, "run_loop", counted)
    fast = solve(sc, error_estimate=estimate)
    assert calls, "the compiled loop did not run"
    monkeypatch.setattr(stepping, "USE_COMPILED_LOOP", False)
    ref = solve(sc, error_estimate=estimate)
    monkeypatch.setattr(stepping, "USE_COMPILED_LOOP", True)
    return fast, ref


def assert_same(fast, ref):
    assert fast.status == ref.status
    assert fast.message == ref.message
    assert fast.counters == ref.counters
    assert fast.events == ref.events
    np.testing.assert_array_equal(fast.step_orders, ref.step_orders)
    assert set(fast.series) == set(ref.series)
    for k in ref.series:
        np.testing.assert_array_equal(fast.series[k], ref.series[k], err_msg=k)
    assert set(fast.profiles) == set(ref.profiles)
    for k in ref.profiles:
        np.testing.assert_array_equal(fast.profiles[k], ref.profiles[k], err_msg=k)


@pytest.mark.parametrize("wall", sorted(WALLS))
@pytest.mark.parametrize("spring", [True, False])
def test_approach_to_a_stop(monkeypatch, wall, spring):
    fast, ref = both(monkeypatch, scene(wall, spring))
    assert ref.status == "stop_condition"
    assert_same(fast, ref)


TURN = {
    "start_separation": 100e-9,
    "velocity": 1e-4,
    "retract_velocity": 2e-4,
    "turn": {"central_gap": 10e-9},
    "stop": {"separation": 60e-9},
}
TABLE = {"table": {"time": [0.0, 4e-4, 6e-4, 1e-3], "position": [100e-9, 60e-9, 60e-9, 30e-9]}}


@pytest.mark.parametrize(
    "wall, drive", [("half_space", APPROACH), ("kelvin_voigt", TURN), ("layer", TABLE)]
)
def test_error_estimate_and_its_replays_unchanged(monkeypatch, wall, drive):
    """The error estimate's replays (compiled too: ``replay_loop``) follow the run's
    times, orders, restarts and turn: the same estimate with either loop."""
    fast, ref = both(monkeypatch, scene(wall, drive=drive), estimate=True)
    assert_same(fast, ref)
    assert fast.error_estimate is not None
    assert fast.error_estimate == ref.error_estimate


@pytest.mark.parametrize("stride", [6, 8])
def test_replay_states_same_as_python(monkeypatch, stride):
    """``Integrator.replay`` gives the same states (or the same None) from both loops,
    through steps several times the run's: with every 6th time some full steps fail and
    BDF1 half steps are inserted (counted below on the Python loop), with every 8th a step
    cannot be solved and the replay returns None."""
    sc = scene("half_space")
    res = solve(sc, error_estimate=False)
    times = [0.0] + list(res.series["t"][stride::stride])
    real = stepping.Integrator.replay
    real_step = stepping.Integrator._solve_step

    def states(flag):
        monkeypatch.setattr(stepping, "USE_COMPILED_LOOP", flag)
        seen = {"failed": 0}

        def counted_step(self, *a):
            out = real_step(self, *a)
            seen["failed"] += out[1] is None
            return out

        def spy(self, x0, st0, ts, *a, **k):
            monkeypatch.setattr(stepping.Integrator, "_solve_step", counted_step)
            seen["out"] = real(self, x0, st0, times)
            monkeypatch.setattr(stepping.Integrator, "_solve_step", real_step)
            seen["cost"] = (self.steps, self.sys.rhs_evaluations, self.lu_decompositions)
            return seen["out"]

        monkeypatch.setattr(stepping.Integrator, "replay", spy)
        solve(sc, error_estimate=True)
        monkeypatch.setattr(stepping.Integrator, "replay", real)
        return seen

    fast, ref = states(True), states(False)
    assert ref["failed"] > 0  # the Python loop met failing steps
    assert fast["failed"] == 0  # the compiled loop did not call the Python step
    assert fast["cost"] == ref["cost"]
    if stride == 8:
        assert ref["out"] is None and fast["out"] is None
        return
    assert ref["out"] is not None and len(fast["out"]) == len(ref["out"]) == len(times)
    for a, b in zip(fast["out"], ref["out"]):
        assert (a.t, a.D, a.F, a.Z) == (b.t, b.D, b.F, b.Z)
        np.testing.assert_array_equal(a.h, b.h)
        np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize(
    "drive",
    [
        # turn at a gap, retract at another speed, stop at a separation (post-turn event)
        {
            "start_separation": 100e-9,
            "velocity": 1e-4,
            "retract_velocity": 2e-4,
            "turn": {"central_gap": 10e-9},
            "stop": {"separation": 60e-9},
        },
        # turn at a time, stop on the force after the turn
        {
            "start_separation": 100e-9,
            "velocity": 1e-4,
            "turn": {"time": 8e-4},
            "stop": {"force": 1e-11},
        },
        # constant acceleration to a minimum-gap stop
        {
            "start_separation": 100e-9,
            "velocity": 5e-5,
            "acceleration": 0.2,
            "stop": {"minimum_gap": 12e-9},
        },
        # a table with kinks (BDF restarts at the knots) that ends at its last time
        {"table": {"time": [0.0, 4e-4, 6e-4, 1e-3], "position": [100e-9, 60e-9, 60e-9, 30e-9]}},
        # the same table cut by a time stop
        {
            "table": {"time": [0.0, 4e-4, 6e-4, 1e-3], "position": [100e-9, 60e-9, 60e-9, 30e-9]},
            "stop": {"time": 7e-4},
        },
        # an oscillation on an approach (the step capped by steps_per_period)
        dict(
            APPROACH,
            oscillation={"amplitude": 2e-9, "frequency": 5e3, "steps_per_period": 32},
            stop={"time": 6e-4},
        ),
        # on a turn (the turn position is the base motion's, without the oscillation)
        {
            "start_separation": 100e-9,
            "velocity": 1e-4,
            "turn": {"central_gap": 15e-9},
            "stop": {"separation": 40e-9},
            "oscillation": {"amplitude": 2e-9, "frequency": 5e3, "steps_per_period": 32},
        },
        # on a table
        {
            "table": {"time": [0.0, 4e-4, 8e-4], "position": [100e-9, 50e-9, 50e-9]},
            "oscillation": {"amplitude": 2e-9, "frequency": 5e3, "steps_per_period": 32},
        },
    ],
    ids=[
        "turn_gap",
        "turn_time_force_stop",
        "acceleration",
        "table",
        "table_time_stop",
        "oscillation",
        "oscillating_turn",
        "oscillating_table",
    ],
)
@pytest.mark.parametrize("spring", [True, False])
def test_drives_and_events(monkeypatch, drive, spring):
    fast, ref = both(monkeypatch, scene(drive=drive, spring=spring))
    assert ref.success, ref.message
    assert_same(fast, ref)


def test_contact_unreachable_and_max_steps(monkeypatch):
    # contact: the gap closes below numerics.contact_gap before the stop
    deep = dict(APPROACH, stop={"central_gap": 1e-9})
    fast, ref = both(monkeypatch, scene("rigid", spring=False, drive=deep, contact_gap=3e-9))
    assert ref.status == "contact"
    assert_same(fast, ref)
    # unreachable: retracting from 20 nm toward a 1 nm gap (the bound on the travel)
    away = {"start_separation": 20e-9, "velocity": -1e-4, "stop": {"central_gap": 1e-9}}
    fast, ref = both(monkeypatch, scene(drive=away))
    assert ref.status == "unreachable"
    assert_same(fast, ref)
    # max_steps
    fast, ref = both(monkeypatch, scene(max_steps=7))
    assert ref.status == "max_steps"
    assert_same(fast, ref)


def test_record_batches(monkeypatch):
    """A run longer than the compiled loop's record buffers returns to Python to empty
    them and resumes: the same run."""
    monkeypatch.setattr(stepping, "_RECORD_BATCH", 5)
    fast, ref = both(monkeypatch, scene("kelvin_voigt"))
    assert ref.counters.steps > 20
    assert_same(fast, ref)


@pytest.mark.parametrize(
    "extra",
    [
        {"fluid": {"viscosity": 1e-3, "slip_length": 5e-9}},
        {"surface_forces": {"hamaker": 1e-20}},
    ],
    ids=["slip", "surface_forces"],
)
def test_uncovered_scenes_run_the_python_loop(monkeypatch, extra):
    d = scene().to_dict()
    d.update(extra)

    def refuse(*a):
        raise AssertionError("the compiled loop ran a scene it does not cover")

    monkeypatch.setattr(_loop_nb, "run_loop", refuse)
    res = solve(Scene.from_dict(d), error_estimate=False)
    assert res.counters.steps > 0


def test_interp_is_numpy_interp():
    """The loop's table interpolation equals ``np.interp`` bit for bit (at knots, between
    them, outside the table, on flat and repeated segments)."""
    rng = np.random.default_rng(3)
    tk = np.array([0.0, 1e-4, 1e-4, 3e-4, 7e-4, 1e-3])
    zk = np.array([100e-9, 80e-9, 70e-9, 70e-9, 20e-9, 35e-9])
    xs = np.concatenate([tk, rng.uniform(-1e-4, 1.1e-3, 400), [-1.0, 2.0]])
    for x in xs:
        assert _loop_nb._interp(float(x), tk, zk) == np.interp(x, tk, zk), x
