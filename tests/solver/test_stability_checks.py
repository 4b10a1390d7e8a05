"""Stability with conservation checks: a representative subset of benchmarks/stability.py.

Each scene either succeeds with the conservation checks holding (volume balance, F = k (D - Z),
force quadrature; ehd_pipeline.solver.checks) or stops with the status physics predicts and a
message that says why; never NaN, never a non-positive gap, the step counters capped. The
full matrix (52 scenes, E 1 kPa - 100 GPa, v 1 nm/s - 10 mm/s, R 1 um - 2 cm, layers 10 nm -
1 mm, tau 1e-6 - 1e3 s, ...) is in reports/stability.md.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np
import pytest

from ehd_pipeline.errors import ParameterError
from ehd_pipeline.solver import solve
from ehd_pipeline.solver.checks import conservation
from ehd_pipeline.solver.result import STATUSES

MU = 0.89e-3
MAX_STEPS = 3000


def scene(**over):
    sc = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": MU},
        "wall": {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
        "spring": {"stiffness": 1.0},
        "drive": {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 20e-9}},
        "numerics": {"grid_points": 50, "rtol": 1e-4, "max_steps": MAX_STEPS},
    }
    for key, value in over.items():
        node = sc
        parts = key.split("__")
        for p in parts[:-1]:
            node = node[p]
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return sc


def half(E, nu=0.5, **kw):
    return {"model": "half_space", "youngs_modulus": E, "poisson_ratio": nu, **kw}


def layer(E, nu, H):
    return {"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H}


VDW = {"hamaker": 1e-19}
JUMP = {"central_gap": 0.05e-9}  # below numerics.contact_gap: a jump-in must end the run

CASES = {
    # name: (scene, expected statuses)
    "E 100 GPa": (scene(wall=half(1e11)), ("stop_condition",)),
    "E 1 kPa rim closes": (scene(wall=half(1e3)), ("contact",)),
    "v 1 nm/s": (scene(drive__velocity=1e-9), ("stop_condition",)),
    "v 10 mm/s": (scene(drive__velocity=1e-2), ("stop_condition",)),
    "SFA R 2 cm": (
        scene(
            probe={"radius": 2e-2},
            spring={"stiffness": 100.0},
            wall=half(5e6),
            drive__start_separation=1e-6,
            drive__velocity=1e-7,
        ),
        ("stop_condition",),
    ),
    "R 1 um": (
        scene(probe={"radius": 1e-6}, spring={"stiffness": 0.1}, drive__start_separation=200e-9),
        ("stop_condition",),
    ),
    "layer 100 nm nu 0.3": (scene(wall=layer(1e6, 0.3, 100e-9)), ("stop_condition",)),
    "layer 1 mm nu 0.5": (scene(wall=layer(1e6, 0.5, 1e-3)), ("stop_condition",)),
    "half-space nu 0": (scene(wall=half(1e6, 0.0)), ("stop_condition",)),
    "Kelvin-Voigt tau 1e-6 s": (scene(wall=half(1e6, retardation_time=1e-6)), ("stop_condition",)),
    "Kelvin-Voigt tau 1e3 s": (scene(wall=half(1e6, retardation_time=1e3)), ("stop_condition",)),
    "to 1 nm, E 100 MPa": (
        scene(wall=half(1e8), drive__velocity=1e-5, drive__stop={"central_gap": 1e-9}),
        ("stop_condition",),
    ),
    "vdW spring jump-in": (
        scene(
            wall={"model": "rigid"},
            spring={"stiffness": 0.01},
            drive__velocity=1e-7,
            drive__start_separation=50e-9,
            drive__stop=JUMP,
            surface_forces=VDW,
        ),
        ("contact", "instability"),
    ),
    "vdW soft wall jump-in": (
        scene(
            wall=half(1e4),
            drive__velocity=1e-6,
            drive__start_separation=100e-9,
            drive__stop=JUMP,
            surface_forces=VDW,
        ),
        ("contact", "instability"),
    ),
    "retract from 20 nm": (
        scene(drive={"start_separation": 20e-9, "velocity": -1e-3, "stop": {"separation": 400e-9}}),
        ("stop_condition",),
    ),
    "approach-retract": (
        scene(
            wall=half(1e5),
            drive={
                "start_separation": 400e-9,
                "velocity": 1e-4,
                "turn": {"central_gap": 20e-9},
                "stop": {"separation": 400e-9},
            },
        ),
        ("stop_condition",),
    ),
    "step cap": (
        scene(numerics={"grid_points": 50, "rtol": 1e-4, "max_steps": 20}),
        ("max_steps",),
    ),
}


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(name):
        if name not in cache:
            res = solve(CASES[name][0])
            cache[name] = (res, conservation(res))
        return cache[name]

    return get


@pytest.mark.parametrize("name", list(CASES))
def test_success_or_honest_status(name, runs):
    res, cons = runs(name)
    expected = CASES[name][1]
    assert res.status in STATUSES
    assert res.status in expected, (res.status, res.message)
    assert res.message and len(res.message) > 20
    # never NaN, never a non-positive gap, whatever the outcome
    assert cons.finite and cons.positive_gap
    assert np.all(res.h > 0) and np.all(res.hmin > 0)
    # counters capped
    c = res.counters
    assert c.steps <= res.scene.numerics.max_steps
    assert c.rhs_evaluations < 15 * (c.steps + c.rejected_steps + 1)  # measured <= 10
    assert c.lu_decompositions <= c.steps + c.rejected_steps + 1
    rtol = res.scene.numerics.rtol
    if res.success:
        assert cons.holds(volume_tol=0.1 * rtol), cons
    else:
        # the saved part of a stopped run still satisfies the equations
        assert cons.volume_balance <= 0.1 * rtol
        if cons.spring is not None:
            assert cons.spring <= 1e-9


def test_status_messages_say_why(runs):
    res, _ = runs("vdW spring jump-in")
    assert "attractive surface forces" in res.message and "jump-in" in res.message
    res, _ = runs("E 1 kPa rim closes")
    assert "contact_gap" in res.message and res.r_hmin[-1] > 0  # the rim, off the axis
    res, _ = runs("step cap")
    assert "max_steps = 20" in res.message


def test_retraction_reports_negative_pressure(runs):
    res, _ = runs("retract from 20 nm")
    assert res.success
    assert res.p_min.min() < 0  # suction: reported, no cavitation model
    assert res.F[-1] < 0 or res.F.min() < 0  # attractive (pulling) hydrodynamic force
    # rigid-limit size: |p| ~ 3 mu R V / h^2 at the start of the retraction
    assert abs(res.p_min.min()) < 3 * MU * 5e-6 * 1e-3 / (20e-9) ** 2 * 1.01


def test_stiff_walls_agree_with_rigid(runs):
    res, _ = runs("E 100 GPa")
    rig = solve(scene(wall={"model": "rigid"}))
    assert res.F[-1] == pytest.approx(rig.F[-1], rel=1e-4)
    assert abs(res.w0[-1]) < 1e-5 * res.h0[-1]


def _tampered(res, series=None, profiles=None):
    s = dict(res.series)
    p = dict(res.profiles)
    s.update(series or {})
    p.update(profiles or {})
    return dataclasses.replace(res, series=MappingProxyType(s), profiles=MappingProxyType(p))


def test_checks_detect_violations():
    res = solve(scene(numerics={"grid_points": 40, "rtol": 1e-4}))
    base = conservation(res)
    assert base.holds(1e-5)
    # a force off by 1e-6 breaks the spring relation and the quadrature
    bad = conservation(_tampered(res, series={"F": res.F * (1 + 1e-6)}))
    assert bad.spring > 1e-7 and bad.force_quadrature > 1e-7 and not bad.holds(1e-5)
    # a deformation 0.1 % too large at one saved step breaks the volume balance there
    w = np.array(res.w)
    k = w.shape[0] // 2
    w[k] *= 1.001
    assert conservation(_tampered(res, profiles={"w": w})).volume_balance > 1e-5
    h = np.array(res.h)
    h[k, 0] = -1e-12
    assert not conservation(_tampered(res, profiles={"h": h})).positive_gap
    F = np.array(res.F)
    F[k] = math.nan
    assert not conservation(_tampered(res, series={"F": F})).finite
    with pytest.raises(ParameterError, match="save_profiles"):
        conservation(solve(scene(numerics={"grid_points": 40, "save_profiles": False})))
