"""Validation 1 (rigid wall, no slip) and 2 (slip) against closed forms.

References: Taylor's force F0 = 6 pi mu R^2 V / D (exact for the parabolic
gap D + r^2/2R on an infinite domain) and Vinogradova's slip factors, both
from :mod:`ehd_pipeline.physics.hydrodynamics` (independent of the solver).
For a rigid wall with a prescribed velocity the gap is known exactly at every
time, so the only error is the spatial discretisation: it must fall at second
order in the grid spacing.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.physics.hydrodynamics import slip_factor, taylor_force
from ehd_pipeline.solver import solve

R, MU, V = 5e-6, 1e-3, 1e-3


def rigid_scene(n, **fluid):
    return {
        "probe": {"radius": R},
        "fluid": {"viscosity": MU, **fluid},
        "wall": {"model": "rigid"},
        "drive": {"start_separation": 400e-9, "velocity": V, "stop": {"central_gap": 10e-9}},
        "numerics": {"grid_points": n},
    }


def max_rel_error(res, factor=1.0):
    F0 = taylor_force(res.D, R, MU, V) * factor
    sel = res.t > 0
    return float(np.max(np.abs(res.F[sel] / F0[sel] - 1)))


def test_taylor_force_second_order():
    errs = []
    for n in (20, 40, 80):
        res = solve(rigid_scene(n))
        assert res.success and res.status == "stop_condition"
        assert res.D[-1] == pytest.approx(10e-9, rel=1e-9)
        assert res.counters.rhs_evaluations < 400
        errs.append(max_rel_error(res))
    # second order: halving the spacing divides the error by ~4
    for a, b in zip(errs, errs[1:]):
        assert 3.3 < a / b < 4.7, errs
    assert errs[-1] < 5e-5


@pytest.mark.parametrize("walls", ["both", "one"])
@pytest.mark.parametrize("b", [2e-9, 20e-9])
def test_slip_factor(walls, b):
    n = 80
    res = solve(rigid_scene(n, slip_length=b, slip=walls))
    assert res.success
    F0 = taylor_force(res.D, R, MU, V)
    f = slip_factor(res.D, b, walls)
    sel = res.t > 0
    err = np.abs(res.F[sel] / (F0[sel] * f[sel]) - 1)
    # the no-slip discretisation error at n = 80 is ~3e-5; slip adds a
    # comparable second-order error on the scale b
    assert err.max() < 3e-4, err.max()


# -- slip far from the centre: b from 0 to "infinity" ------------------------------------


def reynolds_slip_force(D, b, walls):
    """Independent rigid-wall force per unit approach speed [N s/m] from the slip Reynolds
    equation integrated numerically (scipy quad, not the solver's closed forms):
    r K(h) dp/dr = -6 mu V r^2 with r dr = R dh gives p(h) = 6 mu V R int_h^inf ds/K(s) and
    F = 2 pi R int_D^inf p dh = 12 pi mu V R^2 int_D^inf (s - D)/K(s) ds."""
    # the substitution s = D e^u spreads the decades evenly
    return 12 * np.pi * MU * R**2 * _far_field_quadrature(D, b, walls)[1]


def _mobility(s, b, walls):
    if b == 0:
        return s**3
    if walls == "both":
        return s**3 + 6 * b * s**2
    return s**3 * (s + 4 * b) / (s + b)


def _far_field_quadrature(h, b, walls):
    """I(h) = int_h^inf ds/K and int_h^inf I = int_h^inf (s - h)/K ds by quadrature."""
    from scipy.integrate import quad

    kw = {"limit": 400, "epsabs": 0, "epsrel": 1e-12}
    I_ = quad(lambda u: h * np.exp(u) / _mobility(h * np.exp(u), b, walls), 0, 80, **kw)[0]
    J_ = quad(
        lambda u: (h * np.exp(u) - h) * h * np.exp(u) / _mobility(h * np.exp(u), b, walls),
        0,
        80,
        **kw,
    )[0]
    return I_, J_


@pytest.mark.parametrize("walls", ["both", "one"])
@pytest.mark.parametrize("b", [0.0, 1e-9, 1e-6, 1e-3, 1.0])
@pytest.mark.parametrize("h", [1e-8, 1e-6])
def test_far_field_functions_against_quadrature(walls, b, h):
    from ehd_pipeline.solver.core import grid_for
    from ehd_pipeline.solver.lubrication import Reynolds

    rey = Reynolds(grid_for(rigid_scene(20)), R, b, walls)
    I_, J_ = _far_field_quadrature(h, b, walls)
    gam, dgam, lam, dlam = rey.far_field(h)
    assert gam == pytest.approx(1 / I_, rel=1e-9)
    assert lam == pytest.approx(J_ / I_, rel=1e-9)
    eps = 1e-6 * h
    gp, _, lp, _ = rey.far_field(h + eps)
    gm, _, lm, _ = rey.far_field(h - eps)
    assert dgam == pytest.approx((gp - gm) / (2 * eps), rel=1e-6)
    assert dlam == pytest.approx((lp - lm) / (2 * eps), rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("walls", ["both", "one"])
def test_large_slip_far_field(walls):
    """b = 0 ... 1 m on one wall and on both: the force follows Vinogradova's f* (and the
    independent quadrature) at every separation; before the slip-aware far field the
    both-wall force was low by 2.9 % at 10 um, 16 % at 100 um and 57 % at 1 m."""
    for b in (0.0, 1e-9, 1e-6, 1e-5, 1e-4, 1e-3, 1.0):
        res = solve(rigid_scene(80, slip_length=b, slip=walls))
        assert res.success and res.status == "stop_condition", res.message
        sel = res.t > 0
        closed = taylor_force(res.D[sel], R, MU, V) * slip_factor(res.D[sel], b, walls)
        err = np.abs(res.F[sel] / closed - 1)
        assert err.max() < 5e-4, (walls, b, err.max())
        for i in (0, -1):
            D = res.D[sel][i]
            ref = reynolds_slip_force(D, b, walls) * V
            assert closed[i] == pytest.approx(ref, rel=1e-8)  # the two references agree
            assert res.F[sel][i] == pytest.approx(ref, rel=5e-4)
