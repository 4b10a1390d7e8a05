"""Scene values at the edges of what the validator accepts: solved, or refused by name.

Before these bounds, ``wall.thickness`` 1e-20 m gave a ValueError, ``debye_length``
1e-300 m an OverflowError and ``hamaker`` 1e300 J NaN forces; a straight-line table
drive of 10^4 points hit max_steps after 82 s (2 points: 7 steps).
"""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.errors import EhdError, SceneError
from ehd_pipeline.solver import solve
from ehd_pipeline.solver import scene as sc

BASE = {
    "probe": {"radius": 5e-6},
    "fluid": {"viscosity": 1e-3},
    "wall": {"model": "rigid"},
    "spring": {"stiffness": 1.0},
    "drive": {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 20e-9}},
    "numerics": {"grid_points": 40, "rtol": 1e-3, "error_estimate": False},
}
LAYER = {"model": "layer", "youngs_modulus": 1e6, "poisson_ratio": 0.3}


def _scene(**parts):
    d = dict(BASE)
    d.update(parts)
    return d


@pytest.mark.parametrize(
    "parts, key",
    [
        ({"wall": {**LAYER, "thickness": 1e-20}}, "wall.thickness"),
        ({"wall": {**LAYER, "thickness": 0.0}}, "wall.thickness"),
        (
            {"surface_forces": {"debye_length": 1e-300, "potentials": [-0.05, -0.05]}},
            "surface_forces.debye_length",
        ),
        (
            {"surface_forces": {"debye_length": 1e300, "potentials": [-0.05, -0.05]}},
            "surface_forces.debye_length",
        ),
        ({"surface_forces": {"hamaker": 1e300}}, "surface_forces.hamaker"),
        ({"surface_forces": {"hamaker": -1e-15}}, "surface_forces.hamaker"),
        (
            {"surface_forces": {"debye_length": 1e-8, "potentials": [50.0, -0.05]}},
            "surface_forces.potentials",
        ),
        ({"numerics": {"grid_points": 4000}}, "numerics.grid_points"),
    ],
)
def test_extremes_are_refused_by_name(parts, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")) as err:
        sc.Scene.from_dict(_scene(**parts))
    assert isinstance(err.value, EhdError)


@pytest.mark.parametrize(
    "parts",
    [
        {"wall": {**LAYER, "thickness": sc.MIN_THICKNESS}},
        {"surface_forces": {"debye_length": sc.DEBYE_RANGE[0], "potentials": [-0.05, -0.05]}},
        {"surface_forces": {"debye_length": sc.DEBYE_RANGE[1], "potentials": [-0.05, -0.05]}},
        {"surface_forces": {"hamaker": sc.MAX_HAMAKER}},
        {"surface_forces": {"hamaker": -sc.MAX_HAMAKER}},
        {
            "surface_forces": {
                "debye_length": 1e-8,
                "potentials": [sc.MAX_POTENTIAL, -sc.MAX_POTENTIAL],
            }
        },
    ],
)
def test_the_bounds_themselves_solve_without_nan(parts):
    res = solve(_scene(**parts))
    assert res.status in ("stop_condition", "contact", "finished"), res.message
    assert np.all(np.isfinite(res.F)) and np.all(np.isfinite(res.t))


def test_largest_grid_is_accepted():
    s = sc.Scene.from_dict(_scene(numerics={"grid_points": sc.MAX_GRID_POINTS}))
    assert s.numerics.grid_points == sc.MAX_GRID_POINTS


def _table(n, kink=False):
    t = np.linspace(0.0, 3.6e-4, n)
    z = 400e-9 - 1e-3 * t
    if kink:  # halve the speed after the middle: a real knot
        m = n // 2
        z[m:] = z[m] - 0.5e-3 * (t[m:] - t[m])
    return _scene(drive={"table": {"time": t.tolist(), "position": z.tolist()}}, spring=None)


def test_straight_table_costs_what_two_points_cost():
    two, many = sc.Scene.from_dict(_table(2)), sc.Scene.from_dict(_table(10_000))
    assert len(many.drive.table_time) == 2
    assert many.drive.table_position == pytest.approx(two.drive.table_position, rel=1e-12)
    r2, rn = solve(_table(2)), solve(_table(10_000))
    assert rn.status == r2.status == "finished"
    assert len(rn.t) == len(r2.t)  # the same steps (a cost counter)
    assert rn.F[-1] == pytest.approx(r2.F[-1], rel=1e-9)


def test_a_real_kink_is_kept():
    s = sc.Scene.from_dict(_table(101, kink=True))
    assert len(s.drive.table_time) == 3 and s.drive.table_time[1] == pytest.approx(1.8e-4)
