"""Contact mechanics against independent closed forms, published coefficients and limits.

Nothing here reuses the module's own intermediate results: Sneddon's sphere is evaluated
from its parametric equations in 50-digit decimal arithmetic, the JKR curve from the
classical load form, the bottom-effect polynomials from the printed coefficients.
"""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from ehd_pipeline.errors import EhdError, ParameterError
from ehd_pipeline.physics import contact_mechanics as cm

E = 5e3  # Young's modulus [Pa]
NU = 0.5
ES = E / (1 - NU**2)  # E* [Pa] against a rigid indenter
R = 5e-6  # probe radius [m]
W = 20e-3  # work of adhesion [J/m^2]


def _sneddon_exact(a, radius):
    """Sneddon's parametric equations at contact radius a, in 50-digit decimals:
    delta = a/2 ln((R+a)/(R-a)), F/E* = 1/2 [(a^2+R^2) ln((R+a)/(R-a)) - 2aR]."""
    with localcontext() as ctx:
        ctx.prec = 50
        a, r = Decimal(repr(a)), Decimal(repr(radius))
        log = ((r + a) / (r - a)).ln()
        delta = a / 2 * log
        f_over_es = ((a * a + r * r) * log - 2 * a * r) / 2
        return float(delta), float(f_over_es)


# ------------------------------------------------------------------ half-space forces
def test_reduced_modulus():
    for nu in (0.0, 0.3, 0.5, -0.5):
        assert cm.reduced_modulus(E, nu) == pytest.approx(E / (1 - nu * nu), rel=1e-15, abs=0)
    assert cm.reduced_modulus(3.0, 0.5) == pytest.approx(4.0, rel=1e-15, abs=0)


def test_hertz_closed_form_and_si_value():
    d = np.array([1e-9, 50e-9, 0.3e-6])
    f = cm.hertz_paraboloid_force(d, E, NU, R)
    np.testing.assert_allclose(f, 4 / 3 * ES * np.sqrt(R) * d**1.5, rtol=1e-12)
    # worked by hand in SI: E = 1 kPa, nu = 0.5, R = 1 um, delta = 100 nm:
    # F = (4/3)(4/3 * 1e3 Pa) sqrt(1e-6 m) (1e-7 m)^1.5 = 16/9 * 1e-3 * 3.16228e-11 N
    assert cm.hertz_paraboloid_force(1e-7, 1e3, 0.5, 1e-6) == pytest.approx(
        5.62183e-11, rel=1e-5, abs=0
    )
    # contact radius a = sqrt(R delta)
    np.testing.assert_allclose(cm.contact_radius("paraboloid", d, R), np.sqrt(R * d), rtol=1e-14)


X_GRID = [1e-5, 3e-4, 5e-3, 9.9e-3, 1.01e-2, 0.05, 0.2, 0.5, 0.9, 0.99]


@pytest.mark.parametrize("x", X_GRID)
def test_sneddon_sphere_against_parametric_equations(x):
    a = x * R
    delta, f_over_es = _sneddon_exact(a, R)
    assert cm.sneddon_sphere_force(delta, E, NU, R) == pytest.approx(
        ES * f_over_es, rel=1e-12, abs=0
    )
    assert cm.sneddon_sphere_contact_radius(delta, R) == pytest.approx(a, rel=1e-12, abs=0)
    assert cm.contact_radius("sphere", delta, R) == pytest.approx(a, rel=1e-12, abs=0)


def test_sneddon_contact_radius_by_root_finding():
    # invert delta(a) = a/2 ln((R+a)/(R-a)) with scipy, no decimals
    for delta in (1e-9, 0.1e-6, 1e-6, 4e-6):
        a = brentq(
            lambda a: a / 2 * np.log((R + a) / (R - a)) - delta,
            1e-15 * R,
            R * (1 - 1e-15),
            xtol=1e-24,
            rtol=1e-15,
        )
        assert cm.sneddon_sphere_contact_radius(delta, R) == pytest.approx(a, rel=1e-12, abs=0)
        assert a < R
    assert cm.sneddon_sphere_contact_radius(10 * R, R) < R  # a < R at any depth


def test_sphere_tends_to_hertz_with_the_series_correction():
    # With x = a/R: u = delta/R = x artanh x = x^2 + x^4/3 + x^6/5 + ...,
    # F/(E* R^2) = (1+x^2) artanh x - x = sum_k 4k/(4k^2-1) x^(2k+1)
    #            = 4/3 x^3 + 8/15 x^5 + 12/35 x^7 + ...,
    # Hertz: 4/3 u^(3/2) = 4/3 x^3 (1 + x^2/2 + 41/120 x^4 + ...), so
    # F_sphere/F_Hertz = 1 - x^2/10 - 29/840 x^4 = 1 - u/10 - u^2/840 + O(u^3)
    # (x^2 = u - u^2/3 + ...). The O(u^3) coefficient is ~7.3e-4 (decimal check).
    u = np.geomspace(1e-8, 3e-2, 40)
    ratio = cm.sneddon_sphere_force(u * R, E, NU, R) / cm.hertz_paraboloid_force(u * R, E, NU, R)
    series = 1 - u / 10 - u**2 / 840
    # (the closed form's cancellation costs ~2e-13 just above the module's series switch)
    np.testing.assert_array_less(np.abs(ratio - series), 1e-3 * u**3 + 3e-13)
    # leading order alone: (1 - ratio)/u -> 1/10, and the sphere is the softer one
    small = u < 1e-5
    np.testing.assert_allclose((1 - ratio[small]) / u[small], 0.1, rtol=2e-5)
    assert np.all(ratio < 1)
    # beyond 10 % of the radius the difference exceeds 1 %
    r10 = cm.sneddon_sphere_force(0.1 * R, E, NU, R) / cm.hertz_paraboloid_force(0.1 * R, E, NU, R)
    assert 1 - r10 > 0.01


@pytest.mark.parametrize("theta", [np.radians(10), np.radians(35), np.radians(70)])
def test_cone_sneddon_parametric(theta):
    # Sneddon 1965 in the contact radius: delta = (pi/2) a cot(theta),
    # F = (pi/2) E* a^2 cot(theta)
    a = np.array([1e-9, 0.2e-6, 2e-6])
    delta = np.pi / 2 * a / np.tan(theta)
    f = np.pi / 2 * ES * a**2 / np.tan(theta)
    np.testing.assert_allclose(cm.cone_force(delta, E, NU, theta), f, rtol=1e-12)
    np.testing.assert_allclose(cm.contact_radius("cone", delta, theta), a, rtol=1e-12)
    np.testing.assert_allclose(cm.indentation_force("cone", delta, E, NU, theta), f, rtol=1e-12)


def test_flat_punch_boussinesq():
    # F = 2 a E* delta (Sneddon 1965); the stiffness dF/d(delta) = 2 a E/(1-nu^2)
    a = 2e-6
    d = np.array([1e-9, 1e-7, 1e-6])
    for nu in (0.5, 0.3):
        f = cm.flat_punch_force(d, E, nu, a)
        np.testing.assert_allclose(f / d, 2 * a * E / (1 - nu**2), rtol=1e-12)
    np.testing.assert_array_equal(cm.contact_radius("flat_punch", [-1e-9, 0.0, 1e-9], a), [0, 0, a])


def test_pyramid_bilodeau_and_equal_area_cone():
    alpha = np.radians(35)  # axis to face
    d = np.array([10e-9, 0.5e-6])
    f = cm.pyramid_force(d, E, NU, alpha)
    np.testing.assert_allclose(f, 0.7453 * ES * np.tan(alpha) * d**2, rtol=1e-12)
    # the cone of equal cross-section: square of half side z tan(alpha) (area 4 z^2 tan^2)
    # against the disc pi z^2 tan^2(theta)
    tan_theta = 2 * np.tan(alpha) / np.sqrt(np.pi)
    assert np.pi * tan_theta**2 == pytest.approx(4 * np.tan(alpha) ** 2, rel=1e-14, abs=0)
    f_cone = cm.cone_force(d, E, NU, np.arctan(tan_theta))
    # expected ratio 0.7453 / (4 / pi^1.5) = 0.7453 / 0.71830 = 1.0376: 3.8 % stiffer
    ratio = f / f_cone
    np.testing.assert_allclose(ratio, 0.7453 * np.pi**1.5 / 4, rtol=1e-12)
    np.testing.assert_allclose(ratio, 1.0376, atol=1e-4)
    # the module's pyramid contact radius is that cone's
    np.testing.assert_allclose(
        cm.contact_radius("pyramid", d, alpha),
        cm.contact_radius("cone", d, np.arctan(tan_theta)),
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        cm.contact_radius("pyramid", d, alpha), 2 / np.pi * tan_theta * d, rtol=1e-14
    )


SHAPES = {
    "paraboloid": R,
    "sphere": R,
    "cone": np.radians(30),
    "pyramid": np.radians(30),
    "flat_punch": 1e-6,
}


@pytest.mark.parametrize("geometry", list(cm.GEOMETRIES))
def test_no_contact_gives_zero_force(geometry):
    d = np.array([-1e-6, -1e-12, 0.0, -0.0])
    f = cm.indentation_force(geometry, d, E, NU, SHAPES[geometry])
    np.testing.assert_array_equal(f, 0.0)
    assert np.all(cm.indentation_force(geometry, [1e-9], E, NU, SHAPES[geometry]) > 0)
    np.testing.assert_array_equal(cm.contact_radius(geometry, d, SHAPES[geometry]), 0.0)


@pytest.mark.parametrize("geometry", list(cm.GEOMETRIES))
def test_vectorised_inputs_broadcast(geometry):
    shape0 = SHAPES[geometry]
    shapes = np.array([0.5, 1.0, 1.5]) * shape0
    d = np.array([[-1e-8], [2e-8], [3e-7], [1e-6]])  # (4, 1) against (3,)
    e = np.array([1e3, 5e3, 2e4])
    f = cm.indentation_force(geometry, d, e, NU, shapes)
    assert f.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            fij = cm.indentation_force(geometry, float(d[i, 0]), e[j], NU, float(shapes[j]))
            assert f[i, j] == pytest.approx(float(fij), rel=1e-13, abs=0)


# --------------------------------------------------------------------- bottom effect
DIMITRIADIS = {  # Dimitriadis et al. 2002, nu = 0.5, printed polynomials
    True: (1.133, 1.283, 0.769, 0.0975),
    False: (0.884, 0.781, 0.386, 0.0048),
}
GARCIA_CONE = (0.721, 0.650, 0.491, 0.225)  # Garcia & Garcia 2018, bonded, nu = 0.5
GARCIA_PUNCH = (1.133, 1.283, 0.598, -0.291)


def _poly(c, chi):
    return 1 + c[0] * chi + c[1] * chi**2 + c[2] * chi**3 + c[3] * chi**4


@pytest.mark.parametrize("bonded", [True, False])
def test_dimitriadis_coefficients_published(bonded):
    c = cm.dimitriadis_coefficients(0.5, bonded)
    printed = DIMITRIADIS[bonded]
    # printed to 3-4 digits: within half a unit of the last printed digit
    for got, want, half in zip(c, printed, (5e-4, 5e-4, 5e-4, 5e-5), strict=True):
        assert got == pytest.approx(want, abs=half)
    # the polynomial itself, chi = sqrt(R delta)/h
    h = 4e-6
    d = np.array([0.0, 50e-9, 0.4e-6, 1e-6])
    chi = np.sqrt(R * d) / h
    for geom in ("paraboloid", "sphere"):
        np.testing.assert_allclose(cm.bottom_effect_ratio(geom, d, h, R), chi, rtol=1e-14)
        np.testing.assert_allclose(
            cm.bottom_effect_factor(geom, d, h, 0.5, R, bonded), _poly(printed, chi), rtol=2e-4
        )


def test_dimitriadis_general_nu():
    # the paper's alpha_0(nu), beta_0(nu) (bonded), written out here:
    # c1 = -2 a0/pi, c2 = 4 a0^2/pi^2, c3 = -8/pi^3 (a0^3 + 4 pi^2 b0/15)
    for nu in (0.3, 0.4, 0.45):
        a0 = -(1.2876 - 1.4678 * nu + 1.3442 * nu**2) / (1 - nu)
        b0 = (0.6387 - 1.0277 * nu + 1.5164 * nu**2) / (1 - nu)
        want = (
            -2 * a0 / np.pi,
            4 * a0**2 / np.pi**2,
            -8 / np.pi**3 * (a0**3 + 4 * np.pi**2 * b0 / 15),
        )
        np.testing.assert_allclose(cm.dimitriadis_coefficients(nu, True)[:3], want, rtol=1e-12)
    # compressible samples are less stiffened by the support at first order
    assert cm.dimitriadis_coefficients(0.3, True)[0] < cm.dimitriadis_coefficients(0.5, True)[0]
    # not bonded at nu = 0.5 from alpha_0 = -0.347 (3-2nu)/(1-nu), beta_0 = 0.056 (5-2nu)/(1-nu)
    a0, b0 = -0.347 * 2 / 0.5, 0.056 * 4 / 0.5
    c3 = -8 / np.pi**3 * (a0**3 + 4 * np.pi**2 * b0 / 15)
    assert cm.dimitriadis_coefficients(0.5, False)[2] == pytest.approx(c3, rel=1e-12, abs=0)
    assert c3 == pytest.approx(0.386, abs=5e-4)


def test_garcia_cone_and_flat_punch_published():
    h = 3e-6
    d = np.array([0.0, 30e-9, 0.5e-6, 1.5e-6])
    theta = np.radians(25)
    chi = d * np.tan(theta) / h
    np.testing.assert_allclose(cm.bottom_effect_ratio("cone", d, h, theta), chi, rtol=1e-14)
    np.testing.assert_allclose(
        cm.bottom_effect_factor("cone", d, h, 0.5, theta), _poly(GARCIA_CONE, chi), rtol=1e-12
    )
    a = 1e-6
    chi_p = np.where(d > 0, a / h, 0.0)
    np.testing.assert_allclose(
        cm.bottom_effect_factor("flat_punch", d, h, 0.5, a), _poly(GARCIA_PUNCH, chi_p), rtol=1e-12
    )
    assert cm.bottom_effect_factor("flat_punch", 1e-8, h, 0.5, a) == pytest.approx(
        1 + 1.133 / 3 + 1.283 / 9 + 0.598 / 27 - 0.291 / 81, rel=1e-12, abs=0
    )
    # the pyramid: its cone of equal area (tan theta = 2 tan alpha / sqrt(pi))
    alpha = np.radians(20)
    chi_pyr = d * 2 * np.tan(alpha) / np.sqrt(np.pi) / h
    np.testing.assert_allclose(
        cm.bottom_effect_factor("pyramid", d, h, 0.5, alpha),
        _poly(GARCIA_CONE, chi_pyr),
        rtol=1e-12,
    )


CASES = [(g, True) for g in cm.GEOMETRIES] + [("paraboloid", False), ("sphere", False)]


@pytest.mark.parametrize(("geometry", "bonded"), CASES)
def test_thick_sample_limit_is_uncorrected(geometry, bonded):
    shape = SHAPES[geometry]
    d = 0.5e-6
    c1 = {
        "paraboloid": DIMITRIADIS[bonded][0],
        "sphere": DIMITRIADIS[bonded][0],
        "cone": GARCIA_CONE[0],
        "pyramid": GARCIA_CONE[0],
        "flat_punch": GARCIA_PUNCH[0],
    }[geometry]
    h = np.geomspace(1e-4, 1e6, 6)
    f = np.array([cm.bottom_effect_factor(geometry, d, hh, 0.5, shape, bonded) for hh in h])
    chi = np.array([float(cm.bottom_effect_ratio(geometry, d, hh, shape)) for hh in h])
    assert np.all(np.diff(chi) < 0) and chi[-1] < 1e-11
    assert np.all(np.diff(f) < 0)  # monotone towards the half space
    np.testing.assert_allclose(f[-1], 1.0, rtol=0, atol=1e-10)
    # approach to 1 is linear in chi with the published first coefficient
    np.testing.assert_allclose((f[1:] - 1) / chi[1:], c1, rtol=2e-3)
    # applied to the force, the thick sample reproduces the half-space force
    f_half = cm.indentation_force(geometry, d, E, NU, shape)
    assert f_half * f[-1] == pytest.approx(float(f_half), rel=1e-10, abs=0)


@pytest.mark.parametrize("geometry", ["cone", "pyramid", "flat_punch"])
def test_bottom_effect_outside_the_literature_raises(geometry):
    shape = SHAPES[geometry]
    with pytest.raises(ParameterError, match="bonded"):
        cm.bottom_effect_factor(geometry, 1e-7, 5e-6, 0.5, shape, bonded=False)
    with pytest.raises(ParameterError, match="poisson_ratio"):
        cm.bottom_effect_factor(geometry, 1e-7, 5e-6, 0.4, shape, bonded=True)


def test_bottom_effect_invalid_parameters():
    for h in (0.0, -1e-6, np.nan):
        with pytest.raises(ParameterError, match="sample_thickness"):
            cm.bottom_effect_factor("paraboloid", 1e-7, h, 0.5, R)
    with pytest.raises(ParameterError, match="poisson_ratio"):
        cm.dimitriadis_coefficients(0.6)
    with pytest.raises(ParameterError, match="unknown indenter geometry"):
        cm.bottom_effect_factor("wedge", 1e-7, 1e-6, 0.5, R)


# -------------------------------------------------------------------------- adhesion
def _jkr_classical(force, sign=+1):
    """(a, delta) of the classical JKR load form: a^3 = 3R/(4E*) (F + 3 pi W R
    +- sqrt(6 pi W R F + (3 pi W R)^2)), delta = a^2/R - sqrt(2 pi W a / E*)."""
    p = 3 * np.pi * W * R
    disc = np.maximum(6 * np.pi * W * R * force + p**2, 0.0)
    a = np.cbrt(3 * R / (4 * ES) * (force + p + sign * np.sqrt(disc)))
    return a, a**2 / R - np.sqrt(2 * np.pi * W * a / ES)


def test_jkr_against_classical_load_form():
    fp = np.pi * W * R
    # stable under load control: F from the pull-off -1.5 pi W R upwards
    force = -1.5 * fp + np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 40)]) * fp
    a, delta = _jkr_classical(force, +1)
    np.testing.assert_allclose(cm.jkr_force(delta, E, NU, R, W), force, rtol=1e-9, atol=1e-12 * fp)
    np.testing.assert_allclose(cm.jkr_contact_radius(delta, E, NU, R, W), a, rtol=1e-9)
    # the part only a displacement-controlled probe reaches: F in (-1.5, -5/6] pi W R,
    # the other root
    force2 = np.linspace(-1.5 + 1e-6, -5 / 6 - 1e-4, 20) * fp
    a2, delta2 = _jkr_classical(force2, -1)
    np.testing.assert_allclose(cm.jkr_force(delta2, E, NU, R, W), force2, rtol=1e-8)
    np.testing.assert_allclose(cm.jkr_contact_radius(delta2, E, NU, R, W), a2, rtol=1e-8)
    # zero load: a0^3 = 6 pi W R^2 / (4 E*/3) (Johnson 1985)
    d0 = float(_jkr_classical(0.0)[1])
    assert cm.jkr_contact_radius(d0, E, NU, R, W) == pytest.approx(
        np.cbrt(4.5 * np.pi * W * R**2 / ES), rel=1e-9, abs=0
    )


def test_jkr_pull_off_and_jump_off():
    fp = np.pi * W * R
    assert cm.jkr_pull_off_force(R, W) == pytest.approx(-1.5 * fp, rel=1e-15, abs=0)
    assert cm.dmt_pull_off_force(R, W) == pytest.approx(-2 * fp, rel=1e-15, abs=0)
    # the force minimum along the curve is the load-controlled pull-off
    d_j, f_j = cm.jkr_jump_off(E, NU, R, W)
    res = minimize_scalar(
        lambda d: float(cm.jkr_force(d, E, NU, R, W)),
        bounds=(float(d_j), 0.0),
        method="bounded",
        options={"xatol": 1e-16},
    )
    assert res.fun == pytest.approx(-1.5 * fp, rel=1e-8, abs=0)
    # jump-off (displacement control) where d(delta)/da = 0 on
    # delta(a) = a^2/R - sqrt(2 pi W a / E*): solve it with scipy
    ddelta = lambda a: 2 * a / R - 0.5 * np.sqrt(2 * np.pi * W / (ES * a))  # noqa: E731
    ac = brentq(ddelta, 1e-12, R, xtol=1e-25, rtol=1e-15)
    delta_c = ac**2 / R - np.sqrt(2 * np.pi * W * ac / ES)
    f_c = 4 * ES * ac**3 / (3 * R) - np.sqrt(8 * np.pi * W * ES * ac**3)
    assert d_j == pytest.approx(delta_c, rel=1e-10, abs=0)
    assert f_j == pytest.approx(f_c, rel=1e-10, abs=0)
    assert f_c == pytest.approx(-5 / 6 * fp, rel=1e-10, abs=0)
    # on the curve just inside the jump-off, 0 beyond
    assert cm.jkr_force(d_j * (1 - 1e-12), E, NU, R, W) == pytest.approx(f_c, rel=1e-5, abs=0)
    assert cm.jkr_contact_radius(d_j * (1 - 1e-12), E, NU, R, W) == pytest.approx(
        ac, rel=1e-5, abs=0
    )
    beyond = d_j * np.array([1.001, 2.0, 100.0])
    np.testing.assert_array_equal(cm.jkr_force(beyond, E, NU, R, W), 0.0)
    assert np.all(np.isnan(cm.jkr_contact_radius(beyond, E, NU, R, W)))


def test_jkr_tends_to_hertz():
    d = np.array([50e-9, 0.3e-6])
    fh = cm.hertz_paraboloid_force(d, E, NU, R)
    np.testing.assert_array_equal(cm.jkr_force(d, E, NU, R, 0.0), fh)
    # at fixed depth, in s = a/a_c: delta/(a_c^2/R) = s^2 - 4 sqrt(s) and
    # F/(pi W R) = s^3/6 - s^1.5, while Hertz is (s^2 - 4 sqrt(s))^1.5 / 6
    # = s^3/6 - s^1.5 + 1 + (2/3) s^-1.5 + ...: F_JKR - F_Hertz -> -pi W R,
    # the relative difference vanishes linearly in W
    prev = np.inf
    for w in (1e-6, 1e-8, 1e-10):
        f = cm.jkr_force(d, E, NU, R, w)
        ac = np.cbrt(np.pi * w * R**2 / (8 * ES))
        s = np.array(
            [brentq(lambda s, t=t: s * s - 4 * np.sqrt(s) - t, 1, 2 * t) for t in d * R / ac**2]
        )
        dev = (f - fh) / (np.pi * w * R) - (-1 - 2 / 3 * s**-1.5)
        np.testing.assert_array_less(np.abs(dev), 2 * s**-3 + 1e-6)
        rel = np.max(np.abs(f / fh - 1))
        assert rel < prev
        prev = rel
    assert prev < 1e-5


def test_dmt():
    d = np.array([-1e-7, -1e-12, 0.0, 1e-8, 0.3e-6])
    fh = 4 / 3 * ES * np.sqrt(R) * np.maximum(d, 0) ** 1.5
    want = np.where(d >= 0, fh - 2 * np.pi * W * R, 0.0)
    np.testing.assert_allclose(cm.dmt_force(d, E, NU, R, W), want, rtol=1e-12, atol=0)
    # W -> 0: Hertz, the difference exactly the constant 2 pi W R
    np.testing.assert_allclose(cm.dmt_force(d, E, NU, R, 0.0), fh, rtol=1e-12, atol=0)
    w = 1e-9
    np.testing.assert_allclose(
        cm.dmt_force(d[2:], E, NU, R, w) - fh[2:], -2 * np.pi * w * R, rtol=1e-6
    )
    # pull-off: the most negative force of the curve
    assert np.min(cm.dmt_force(d, E, NU, R, W)) == pytest.approx(cm.dmt_pull_off_force(R, W), abs=0)


def test_adhesion_vectorised():
    d = np.array([[0.0], [1e-8], [1e-7]])
    r = np.array([1e-6, 5e-6])
    f = cm.dmt_force(d, E, NU, r, W)
    assert f.shape == (3, 2)
    assert f[2, 1] == pytest.approx(float(cm.dmt_force(1e-7, E, NU, 5e-6, W)), rel=1e-14, abs=0)
    fj = cm.jkr_force(np.array([0.0, 1e-8, 1e-7]), E, NU, R, W)
    assert fj.shape == (3,)
    assert fj[1] == pytest.approx(float(cm.jkr_force(1e-8, E, NU, R, W)), rel=1e-14, abs=0)


# ------------------------------------------------------------------- invalid inputs
RADIUS_CALLS = {
    "hertz": lambda r: cm.hertz_paraboloid_force(1e-7, E, NU, r),
    "sphere": lambda r: cm.sneddon_sphere_force(1e-7, E, NU, r),
    "sphere_a": lambda r: cm.sneddon_sphere_contact_radius(1e-7, r),
    "punch": lambda r: cm.flat_punch_force(1e-7, E, NU, r),
    "jkr": lambda r: cm.jkr_force(1e-7, E, NU, r, W),
    "jkr_a": lambda r: cm.jkr_contact_radius(1e-7, E, NU, r, W),
    "dmt": lambda r: cm.dmt_force(1e-7, E, NU, r, W),
    "contact_radius": lambda r: cm.contact_radius("paraboloid", 1e-7, r),
    "bottom": lambda r: cm.bottom_effect_factor("sphere", 1e-7, 1e-5, 0.5, r),
}


@pytest.mark.parametrize("call", list(RADIUS_CALLS))
@pytest.mark.parametrize("radius", [-1e-6, 0.0, np.nan, np.inf, np.array([1e-6, -1e-6])])
def test_bad_radius_raises(call, radius):
    with pytest.raises(ParameterError, match="radius"):
        RADIUS_CALLS[call](radius)


ANGLE_CALLS = {
    "cone": lambda t: cm.cone_force(1e-7, E, NU, t),
    "pyramid": lambda t: cm.pyramid_force(1e-7, E, NU, t),
    "contact_radius": lambda t: cm.contact_radius("cone", 1e-7, t),
    "indentation_force": lambda t: cm.indentation_force("pyramid", 1e-7, E, NU, t),
    "bottom": lambda t: cm.bottom_effect_factor("cone", 1e-7, 1e-5, 0.5, t),
}


@pytest.mark.parametrize("call", list(ANGLE_CALLS))
@pytest.mark.parametrize("angle", [0.0, -0.3, np.pi / 2, 2.0, np.nan])
def test_bad_half_angle_raises(call, angle):
    with pytest.raises(ParameterError, match="half_angle"):
        ANGLE_CALLS[call](angle)


def test_other_invalid_inputs():
    for nu in (0.51, -1.0, np.nan):
        with pytest.raises(ParameterError, match="poisson_ratio"):
            cm.hertz_paraboloid_force(1e-7, E, nu, R)
    with pytest.raises(ParameterError, match="work_of_adhesion"):
        cm.jkr_force(1e-7, E, NU, R, -1e-3)
    with pytest.raises(ParameterError, match="geometry"):
        cm.indentation_force("wedge", 1e-7, E, NU, R)
    # ParameterError is one of ours and a ValueError
    assert issubclass(ParameterError, EhdError) and issubclass(ParameterError, ValueError)
