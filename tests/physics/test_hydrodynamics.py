"""Hydrodynamics: Taylor force, Vinogradova slip factors, cantilever drag."""

from __future__ import annotations

from decimal import Decimal, getcontext

import numpy as np
import pytest
from scipy.integrate import quad

from ehd_pipeline.errors import EhdError
from ehd_pipeline.physics import hydrodynamics as hd


def _vinogradova_decimal(beta: float, walls: str) -> float:
    """f* in 60-digit decimal arithmetic (independent of the float implementation)."""
    getcontext().prec = 60
    b = Decimal(beta)  # b/D, exact binary value of the float
    one = Decimal(1)
    if walls == "both":
        return float((one / (3 * b)) * ((one + one / (6 * b)) * (one + 6 * b).ln() - one))
    return float(
        Decimal("0.25")
        * (one + (Decimal(3) / (2 * b)) * ((one + one / (4 * b)) * (one + 4 * b).ln() - one))
    )


def _reynolds_slip_factor(beta: float, walls: str) -> float:
    """f* = F/F0 from the slip Reynolds equation with the solver's flux mobility.

    Rigid sphere-plane, quasi-steady: r m h^3 p' = -6 mu V r^2, so
    F = 12 pi mu V R^2 int_D^inf (h - D)/(m h^3) dh and, with x = h/D,
    f* = 2 int_1^inf (x - 1)/(m(x) x^3) dx;  m = 1 + 6 beta/x (both),
    m = (x + 4 beta)/(x + beta) (one), beta = b/D.
    """
    if walls == "both":
        m = lambda x: 1.0 + 6.0 * beta / x  # noqa: E731
    else:
        m = lambda x: (x + 4.0 * beta) / (x + beta)  # noqa: E731
    f = lambda x: (x - 1.0) / (m(x) * x**3)  # noqa: E731
    brk = max(1.0 + 6 * beta, 2.0)
    return 2.0 * (
        quad(f, 1.0, brk, epsabs=0, epsrel=1e-12, limit=200)[0]
        + quad(f, brk, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]
    )


def test_taylor_force_value_and_sign():
    F = hd.taylor_force(10e-9, 5e-6, 1e-3, 1e-6)
    assert F == pytest.approx(6 * np.pi * 1e-3 * 25e-12 * 1e-6 / 10e-9, rel=1e-14)
    assert F > 0  # approach: repulsive
    assert hd.taylor_force(10e-9, 5e-6, 1e-3, -1e-6) == pytest.approx(-F)  # retraction
    D = np.array([1e-9, 2e-9])
    assert hd.taylor_force(D, 5e-6, 1e-3, 1e-6) == pytest.approx([2 * F * 5, F * 5])
    with pytest.raises(EhdError):
        hd.taylor_force(0.0, 5e-6, 1e-3, 1e-6)


@pytest.mark.parametrize("walls", ["both", "one"])
def test_slip_factor_matches_high_precision_over_16_decades(walls):
    betas = np.geomspace(1e-8, 1e8, 97)
    f = hd.slip_factor(1.0, betas, walls=walls)
    ref = np.array([_vinogradova_decimal(b, walls) for b in betas])
    assert np.max(np.abs(f / ref - 1)) < 1e-13
    # monotone decreasing in b, within (limit, 1]
    assert np.all(np.diff(f) < 0)
    assert np.all(f <= 1.0)


@pytest.mark.parametrize("walls", ["both", "one"])
def test_slip_factor_continuous_at_series_switch(walls):
    scale = 6.0 if walls == "both" else 4.0
    x0 = hd._SERIES_X
    beta = np.array([x0 * (1 - 1e-12), x0 * (1 + 1e-12)]) / scale
    f = hd.slip_factor(1.0, beta, walls=walls)
    slope = 2.0 if walls == "both" else 1.0  # |df/d(b/D)| near b = 0
    assert abs(f[1] - f[0]) < slope * (beta[1] - beta[0]) + 4e-16


def test_slip_factor_limits():
    assert hd.slip_factor(1e-8, 0.0) == 1.0
    assert hd.slip_factor(1e-8, 0.0, walls="one") == 1.0
    # small b: f = 1 - 2e + 6e^2 - 21.6e^3 (both), 1 - e + 2e^2 - 4.8e^3 (one), e = b/D
    e = 1e-4
    assert hd.slip_factor(1.0, e) == pytest.approx(1 - 2 * e + 6 * e**2 - 21.6 * e**3, rel=1e-14)
    assert hd.slip_factor(1.0, e, walls="one") == pytest.approx(
        1 - e + 2 * e**2 - 4.8 * e**3, rel=1e-14
    )
    # large b: both -> (D/3b)[ln(6b/D) - 1]; one -> 1/4 + (3D/8b)[ln(4b/D) - 1]
    # (the brief's "(D/6b) ln(6b/D)" is off by a factor 2: the leading term is D/(3b) ln(6b/D))
    for beta in (1e4, 1e6, 1e8):
        lead = (1 / (3 * beta)) * (np.log(6 * beta) - 1)
        assert hd.slip_factor(1.0, beta) == pytest.approx(lead, rel=3 / beta * np.log(beta))
        one = hd.slip_factor(1.0, beta, walls="one")
        assert one - 0.25 == pytest.approx(
            3 / (8 * beta) * (np.log(4 * beta) - 1), rel=3 / beta * np.log(beta)
        )
    assert hd.slip_factor(1.0, np.inf) == 0.0
    assert hd.slip_factor(1.0, np.inf, walls="one") == 0.25


@pytest.mark.parametrize("walls", ["both", "one"])
@pytest.mark.parametrize("beta", [1e-3, 0.1, 1.0, 10.0, 1e3])
def test_slip_factor_equals_reynolds_with_flux_mobility(walls, beta):
    assert hd.slip_factor(1e-8, beta * 1e-8, walls=walls) == pytest.approx(
        _reynolds_slip_factor(beta, walls), rel=1e-9
    )


def test_slip_mobility():
    h = np.array([1e-9, 1e-8])
    assert hd.slip_mobility(h, 2e-9) == pytest.approx(1 + 6 * 2e-9 / h)
    assert hd.slip_mobility(h, 2e-9, walls="one") == pytest.approx((h + 8e-9) / (h + 2e-9))
    assert np.all(hd.slip_mobility(h, 0.0) == 1.0)
    with pytest.raises(ValueError, match="walls"):
        hd.slip_mobility(h, 1e-9, walls="top")
    with pytest.raises(EhdError, match="slip_length"):
        hd.slip_factor(1e-9, -1e-9)


def test_cantilever_drag():
    assert hd.cantilever_drag_force(1e-3, 2e-6) == pytest.approx(2e-9)
    assert hd.cantilever_drag_force(-1e-3, 2e-6) == pytest.approx(-2e-9)
    mu, L, H, v = 1e-3, 100e-6, 20e-6, 1e-4
    D = np.array([0.0, 20e-6, 1e-3])
    F = hd.cantilever_drag_force_near_wall(D, v, mu, L, H)
    assert F == pytest.approx(6 * np.pi * mu * L**2 * v / (D + H), rel=1e-14)
    assert F[0] == pytest.approx(2 * F[1])  # 1/(D + H_eff) dependence
    with pytest.raises(EhdError):
        hd.cantilever_drag_force(1e-3, -1.0)
