"""The a-posteriori error estimate of every SolveResult and ``numerics.target_error``.

True errors come from closed forms (rigid wall: Taylor / Vinogradova) or from runs on a far
finer grid at a far tighter tolerance (the validation cases and a subset of the stability
matrix of benchmarks/stability.py): the estimate's grid and time parts are each compared with
the true grid error (same rtol-free reference) and the true time error, within a factor 3.
"""

from __future__ import annotations

import functools
import math
import sys

import pytest

from ehd_pipeline.errors import SceneError
from ehd_pipeline.physics.hydrodynamics import slip_factor, taylor_force
from ehd_pipeline.solver import solve

MU = 0.89e-3


def within3(est, true, floor):
    """|est| within a factor 3 of |true| with the same sign (both below ``floor``: fine)."""
    if abs(true) < floor:
        assert abs(est) < 3 * floor, (est, true, floor)
        return
    assert 1 / 3 <= est / true <= 3, (est, true)


def rigid(n, b=0.0, walls="both"):
    return {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 1e-3, "slip_length": b, "slip": walls},
        "wall": {"model": "rigid"},
        "drive": {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 10e-9}},
        "numerics": {"grid_points": n},
    }


@pytest.mark.parametrize(
    "n,b,walls", [(29, 0.0, "both"), (41, 0.0, "both"), (41, 1e-5, "both"), (41, 1e-6, "one")]
)
def test_rigid_grid_error_against_the_closed_form(n, b, walls):
    res = solve(rigid(n, b, walls))
    est = res.error_estimate
    assert res.success and est is not None
    exact = taylor_force(10e-9, 5e-6, 1e-3, 1e-3) * slip_factor(10e-9, b, walls)
    true = res.F[-1] - exact
    assert est.force_time == 0.0  # rigid + prescribed: no time error
    assert est.central_deformation is None  # nothing the scene does not name
    within3(est.force_grid, true, 1e-7 * exact)
    assert est.force == est.force_grid
    assert est.final_force == res.F[-1]
    assert est.coarse_grid_points == max((n - 1) // 2 + 1, min(n - 4, 25))
    d = res.summary()["error_estimate"]
    assert d["force_relative"] == pytest.approx(abs(est.force / res.F[-1]))


def test_no_estimate_when_switched_off_or_unsuccessful():
    sc = rigid(25)
    sc["numerics"]["error_estimate"] = False
    assert solve(sc).error_estimate is None
    assert solve(rigid(25), error_estimate=False).error_estimate is None
    sc = rigid(25)
    sc["numerics"]["max_steps"] = 3
    res = solve(sc)
    assert res.status == "max_steps" and res.error_estimate is None


@pytest.mark.parametrize(
    "bad,words",
    [
        ({"target_error": 0.5}, "<= 0.1"),
        ({"target_error": 1e-9}, ">= 1e-06"),
        ({"error_estimate": "yes"}, "true or false"),
    ],
)
def test_numerics_keys_validated(bad, words):
    sc = rigid(25)
    sc["numerics"].update(bad)
    with pytest.raises(SceneError, match=words):
        solve(sc)


# -- validation cases (colloid probe, SFA) ------------------------------------------------

CASES = {
    "colloid probe": {"R": 5e-6, "k": 1.0, "v": 1e-3, "E": 1e6, "start": 400e-9},
    "SFA": {"R": 2e-2, "k": 100.0, "v": 1e-7, "E": 5e6, "start": 1e-6},
}


def case(name, n, rtol, **num):
    c = CASES[name]
    return {
        "probe": {"radius": c["R"]},
        "fluid": {"viscosity": MU},
        "wall": {"model": "half_space", "youngs_modulus": c["E"], "poisson_ratio": 0.5},
        "spring": {"stiffness": c["k"]},
        "drive": {
            "start_separation": c["start"],
            "velocity": c["v"],
            "stop": {"central_gap": 20e-9},
        },
        "numerics": {"grid_points": n, "rtol": rtol, "save_profiles": False, **num},
    }


def reference(scene_of, n_fine=321, rtol_fine=1e-6):
    """Far finer reference: Richardson (order 2) from N = (n_fine+1)/2 and n_fine at
    rtol_fine; returns (F, w0)."""
    a = solve(scene_of((n_fine + 1) // 2, rtol_fine), error_estimate=False)
    b = solve(scene_of(n_fine, rtol_fine), error_estimate=False)
    assert a.success and b.success
    rho2 = ((n_fine - 1) / ((n_fine + 1) // 2 - 1)) ** 2

    def rich(qa, qb):
        return qb + (qb - qa) / (rho2 - 1)

    return rich(a.F[-1], b.F[-1]), rich(a.w0[-1], b.w0[-1])


def check_components(scene_of, n, rtol, ref, rtol_tight=1e-6, floor=5e-5):
    res = solve(scene_of(n, rtol))
    tight = solve(scene_of(n, rtol_tight), error_estimate=False)
    assert res.success and tight.success
    est = res.error_estimate
    F_ref, w_ref = ref
    within3(est.force_grid / F_ref, (tight.F[-1] - F_ref) / F_ref, floor)
    within3(est.force_time / F_ref, (res.F[-1] - tight.F[-1]) / F_ref, floor)
    within3(est.central_deformation_grid / w_ref, (tight.w0[-1] - w_ref) / w_ref, floor)
    within3(est.central_deformation_time / w_ref, (res.w0[-1] - tight.w0[-1]) / w_ref, floor)
    return res, est


@functools.cache
def case_reference(name):
    return reference(lambda n, rtol: case(name, n, rtol))


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_validation_cases_estimate_within_a_factor_3(name):
    def scene_of(n, rtol):
        return case(name, n, rtol)

    ref = case_reference(name)
    for n, rtol in ((31, 1e-2), (61, 1e-3), (121, 1e-4)):
        res, est = check_components(scene_of, n, rtol, ref)
        true = res.F[-1] - ref[0]
        if (
            abs(est.force_grid) < 0.3 * abs(est.force_time)
            or abs(est.force_time) < 0.3 * abs(est.force_grid)
            or est.force_grid * est.force_time > 0
        ):  # no cancellation of the parts
            within3(est.force, true, 5e-5 * ref[0])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_target_error_is_met(name):
    ref = case_reference(name)
    for target in (1e-2, 1e-3):
        res = solve(case(name, 120, 1e-4, target_error=target))
        assert res.success and "target_error" in res.message and "NOT met" not in res.message
        assert abs(res.F[-1] / ref[0] - 1) <= target


# -- the stability matrix (benchmarks/stability.py scenes), a representative subset -------


def _stability_scene(name):
    import importlib.util
    from pathlib import Path

    bench = Path(__file__).resolve().parents[2] / "benchmarks"
    path = bench / "stability.py"
    if str(bench) not in sys.path:  # the benchmark imports its sibling _provenance
        sys.path.insert(0, str(bench))
    spec = importlib.util.spec_from_file_location("_stability_bench", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("_stability_bench", mod)  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return {c.name: c for c in mod.cases()}[name].scene


STABILITY_SUBSET = [
    "v = 10 mm/s",
    "layer H = 100 nm, nu = 0.3",
    "R = 100 um",
    "SFA layer H = 5 um, nu = 0.49, turn at 20 nm",
]


@pytest.mark.slow
@pytest.mark.parametrize("name", STABILITY_SUBSET)
def test_stability_scenes_estimate_within_a_factor_3(name):
    import copy

    base = _stability_scene(name)

    def scene_of(n, rtol):
        sc = copy.deepcopy(base)
        sc["numerics"] = {"grid_points": n, "rtol": rtol, "save_profiles": False}
        return sc

    ref = reference(scene_of, n_fine=241, rtol_fine=1e-6)
    check_components(scene_of, 41, 1e-3, ref, floor=1e-4)


@pytest.mark.slow
def test_strong_deformation_is_flagged_with_its_estimate():
    """E = 100 kPa (w0/h0 ~ 10): once 0.3 % off at the default numerics and silent (BDF2);
    with BDF up to order 4 the default is 8e-5 off (no warning), and a coarse grid whose
    error exceeds 0.1 % (N = 61, rtol = 1e-3: 0.5 %) is flagged with its estimate."""
    sc = case("colloid probe", 120, 1e-4)
    sc["wall"]["youngs_modulus"] = 1e5
    ref = reference(
        lambda n, rtol: dict(sc, numerics={"grid_points": n, "rtol": rtol, "save_profiles": False})
    )
    res = solve(sc)
    assert res.success
    true = res.F[-1] / ref[0] - 1
    assert abs(true) < 1e-3  # the documented ~1e-4 class
    assert abs(res.error_estimate.force / ref[0]) < 1e-3
    assert "warning: estimated relative error" not in res.message
    coarse = dict(sc, numerics={"grid_points": 61, "rtol": 1e-3, "save_profiles": False})
    res = solve(coarse)
    assert res.success
    est = res.error_estimate
    true = res.F[-1] / ref[0] - 1
    assert abs(true) > 1e-3
    within3(est.force / ref[0], true, 1e-4)
    assert "warning: estimated relative error" in res.message
    assert not math.isnan(est.force_relative)
