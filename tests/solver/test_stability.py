"""A representative subset of the stability matrix (benchmarks/stability.py runs it all).

Every case either succeeds with the checks holding (finite values, positive gaps,
the spring relation, the stop condition reached) or stops with a status and a
message that say why; never a NaN or a negative gap.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.solver import solve

BASE_WALL = {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5}


def case(R=5e-6, k=1.0, v=1e-3, wall=BASE_WALL, start=400e-9, stop=20e-9, forces=None):
    sc = {
        "probe": {"radius": R},
        "fluid": {"viscosity": 1e-3},
        "wall": wall,
        "drive": {"start_separation": start, "velocity": v, "stop": {"central_gap": stop}},
        "numerics": {"grid_points": 40, "rtol": 1e-3},
    }
    if k is not None:
        sc["spring"] = {"stiffness": k}
    if forces:
        sc["surface_forces"] = forces
    return sc


CASES = {
    "E=1kPa fast (rim contact)": case(wall=dict(BASE_WALL, youngs_modulus=1e3)),
    "E=100GPa": case(wall=dict(BASE_WALL, youngs_modulus=1e11)),
    "v=1nm/s": case(v=1e-9),
    "v=10mm/s E=10MPa": case(v=1e-2, wall=dict(BASE_WALL, youngs_modulus=1e7)),
    "R=1um": case(R=1e-6, start=100e-9),
    "R=2cm SFA": case(R=2e-2, k=100.0, v=1e-7, start=1e-6),
    "layer 10nm nu=0": case(
        wall={"model": "layer", "youngs_modulus": 1e6, "poisson_ratio": 0.0, "thickness": 10e-9}
    ),
    "layer 1mm nu=0.5": case(
        wall={"model": "layer", "youngs_modulus": 1e6, "poisson_ratio": 0.5, "thickness": 1e-3}
    ),
    "tau=1e-6": case(wall=dict(BASE_WALL, retardation_time=1e-6)),
    "tau=1e3": case(wall=dict(BASE_WALL, retardation_time=1e3)),
    "gap 1nm": case(wall=dict(BASE_WALL, youngs_modulus=1e9), stop=1e-9),
    "strong vdW": case(v=1e-6, stop=0.05e-9, k=0.1, forces={"hamaker": 1e-19}),
    "retraction": {
        **case(v=-1e-3, start=20e-9),
        "drive": {"start_separation": 20e-9, "velocity": -1e-3, "stop": {"separation": 400e-9}},
    },
}


@pytest.mark.parametrize("name", list(CASES))
def test_case_succeeds_or_says_why(name):
    sc = CASES[name]
    res = solve(sc, save_profiles=False)
    assert res.status in ("stop_condition", "finished", "contact", "instability")
    assert res.message
    for k in res.series:
        assert np.all(np.isfinite(res.series[k])), k
    assert np.all(res.hmin > 0) and np.all(res.h0 > 0)
    if "Z" in res.series:
        k = sc["spring"]["stiffness"]
        assert np.allclose(
            res.F, k * (res.D - res.Z), rtol=0, atol=1e-8 * max(np.abs(res.F).max(), 1e-30)
        )
    if res.success:
        stop = sc["drive"]["stop"]
        if "central_gap" in stop:
            assert res.h0[-1] == pytest.approx(stop["central_gap"], rel=1e-5)
        else:
            assert res.D[-1] == pytest.approx(stop["separation"], rel=1e-5)
    else:
        assert res.status in ("contact", "instability")
        assert "gap" in res.message
    if name == "retraction":
        assert res.p_min.min() < 0 and res.F[-1] < 0
    if name == "strong vdW":
        assert not res.success and "jump-in" in res.message
    assert res.counters.steps < 2000
