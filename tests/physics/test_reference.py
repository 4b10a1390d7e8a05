"""Reference formulas: small-deformation constants re-derived numerically, layer limits,
contact-mechanics closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import CubicSpline
from scipy.special import ellipk

from ehd_pipeline.physics import reference as ref
from ehd_pipeline.solver.kernels import half_space_influence

# dimensionless set-up: D = 1, R = 1/2 (so r = x = r/sqrt(2RD)), mu = V = 1
D, R, MU, V = 1.0, 0.5, 1.0, 1.0


def _stretched(n, xmax, alpha=3.0):
    s = np.linspace(0.0, 1.0, n)
    return xmax * np.sinh(alpha * s) / np.sinh(alpha)


def _first_order_force(r, w, alpha, with_gap=True, wdot=None):
    r"""F1 of the linearised Reynolds problem for a small deformation w(r) [rigid p0 input].

    h = h0 + w, dh/dt = -V + dw/dt; r h^3 p' = 12 mu int_0^r s dh/dt ds, F = -pi int r^2 p' dr.
    To first order in w:  F1 = -pi int r^2 [18 mu V r w/h0^4 + 12 mu/(r h0^3) int_0^r s wdot ds] dr.
    At constant V and w = V D^alpha f(r/sqrt(2RD)):  wdot = -V dw/dD = -V (alpha w - r w_r/2)/D.
    """
    h0 = D + r**2 / (2 * R)
    if wdot is None:
        w_r = CubicSpline(r, w)(r, 1)
        wdot = -V * (alpha * w - 0.5 * r * w_r) / D
    inner = CubicSpline(r, r * wdot).antiderivative()(r)
    rr = np.where(r > 0, r, 1.0)
    integrand = r**2 * (
        (18 * MU * V * r * w / h0**4 if with_gap else 0.0) + 12 * MU * inner / (rr * h0**3)
    )
    integrand[0] = 0.0
    return -np.pi * CubicSpline(r, integrand).integrate(0.0, r[-1])


def _rigid_p0(r):
    return ref.rigid_reynolds_pressure(r, D, R, MU, V)


def test_central_deformation_coefficient_exact():
    # w0 = 2 (1 - nu^2)/E int_0^inf p0 dr (Boussinesq at r = 0); theta = (1 - nu^2)/(pi E)
    E, nu = 3.0, 0.5
    integral = quad(_rigid_p0, 0, np.inf, epsrel=1e-13)[0]
    w0 = 2 * (1 - nu**2) / E * integral
    eps = ref.deformation_parameter(D, R, MU, V, E, nu)
    assert w0 / (D * eps) == pytest.approx(ref.CENTRAL_DEFORMATION_COEFFICIENT, rel=1e-10)
    assert ref.CENTRAL_DEFORMATION_COEFFICIENT == pytest.approx(5.234, abs=5e-4)
    assert ref.small_deformation_central_deformation(D, R, MU, V, E, nu) == pytest.approx(w0)


def test_rigid_pressure_integrates_to_taylor_force():
    F = 2 * np.pi * quad(lambda r: _rigid_p0(r) * r, 0, np.inf, epsrel=1e-12)[0]
    assert F == pytest.approx(ref.taylor_force(D, R, MU, V), rel=1e-10)


def test_small_deformation_constants_from_half_space_kernel():
    """The rigid pressure fed to the half-space kernel gives 5.234, and the first-order
    Reynolds perturbation gives 6.9853 (constant V) and 3.0832 (acceleration), to 3 digits."""
    r = _stretched(800, 60.0)
    G = half_space_influence(r)
    w = G @ _rigid_p0(r)  # (1 - nu^2)/E = 1, i.e. theta = 1/pi
    eps = 4 / np.pi * MU * V * R**1.5 / D**2.5
    F0 = ref.taylor_force(D, R, MU, V)
    assert w[0] / (D * eps) == pytest.approx(5.234, rel=5e-4)
    c_force = -_first_order_force(r, w, alpha=-1.5) / (F0 * eps)
    assert c_force == pytest.approx(ref.SMALL_DEFORMATION_FORCE_COEFFICIENT, rel=5e-4)
    # dw/dt from dV/dt: w is proportional to V, so wdot = (w / V) dV/dt; the gap term is
    # already counted at constant V
    c_acc = -_first_order_force(r, w, alpha=-1.5, with_gap=False, wdot=w / V) / (F0 * eps)
    assert c_acc == pytest.approx(ref.SMALL_DEFORMATION_ACCELERATION_COEFFICIENT, rel=5e-4)
    # the closed form uses them
    E, nu = 1e12, 0.3
    eps2 = ref.deformation_parameter(D, R, MU, V, E, nu)
    assert ref.small_deformation_force_ratio(D, R, MU, V, E, nu, acceleration=2.0) == pytest.approx(
        1 - eps2 * (6.9853 + 3.0832 * 2.0), rel=1e-14
    )


def test_winkler_force_coefficient_12_5():
    r = _stretched(1500, 60.0)
    lam = 1.0
    w = lam * _rigid_p0(r)  # w = Lambda p0, scales as D^-2
    F1 = _first_order_force(r, w, alpha=-2.0)
    c = -F1 / ref.taylor_force(D, R, MU, V) / (MU * R * lam * V / D**3)
    assert c == pytest.approx(12 / 5, rel=1e-5)
    E, nu, H = 1e9, 0.3, 1e-6
    Lam = ref.winkler_compliance(H, E, nu)
    assert Lam == pytest.approx(H * 1.3 * 0.4 / (E * 0.7), rel=1e-14)
    assert ref.winkler_force_ratio(1e-8, 1e-5, 1e-3, 1e-6, H, E, nu) == pytest.approx(
        1 - 2.4 * 1e-3 * 1e-5 * Lam * 1e-6 / 1e-24, rel=1e-12
    )


def test_incompressible_layer_force_coefficient_32_35():
    r = _stretched(1500, 60.0)
    # lap p0 for p0 = 3 mu R V / h0^2, h0 = D + r^2/2R: p0' = -6 mu V r/h0^3,
    # lap p0 = (1/r)(r p0')' = -12 mu V / h0^3 + 18 mu V r^2/(R h0^4)
    h0 = D + r**2 / (2 * R)
    lap = -12 * MU * V / h0**3 + 18 * MU * V * r**2 / (R * h0**4)
    H, G = 1.0, 1.0
    w = ref.incompressible_layer_displacement(lap, H, G)  # scales as D^-3
    F1 = _first_order_force(r, w, alpha=-3.0)
    c = -F1 / ref.taylor_force(D, R, MU, V) / (MU * H**3 * V / (G * D**4))
    assert c == pytest.approx(32 / 35, rel=1e-5)
    assert ref.shear_modulus(3.0, 0.5) == pytest.approx(1.0)


def test_uniform_disk_closed_form():
    a, p, E, nu = 2.0, 3.0, 5.0, 0.25
    s = 4 * (1 - nu**2) / (np.pi * E)
    assert ref.uniform_disk_displacement(0.0, a, p, E, nu) == pytest.approx(
        2 * (1 - nu**2) * p * a / E, rel=1e-14
    )
    # continuous at the edge, value 4(1-nu^2) p a/(pi E)
    edge = ref.uniform_disk_displacement(np.array([a * (1 - 1e-9), a * (1 + 1e-9)]), a, p, E, nu)
    assert edge == pytest.approx([s * p * a] * 2, rel=1e-7)
    # against direct quadrature of the Boussinesq ring kernel (outside: no singularity)
    for ro in (2.5, 6.0, 40.0):
        num = (
            s
            * p
            * quad(lambda y: y / (y + ro) * ellipk(4 * ro * y / (ro + y) ** 2), 0, a, epsrel=1e-12)[
                0
            ]
        )
        assert ref.uniform_disk_displacement(ro, a, p, E, nu) == pytest.approx(num, rel=1e-10)
    # far field of a point force P = p pi a^2: w = (1 - nu^2) P/(pi E r)
    assert ref.uniform_disk_displacement(1e3 * a, a, p, E, nu) == pytest.approx(
        (1 - nu**2) * p * np.pi * a**2 / (np.pi * E * 1e3 * a), rel=1e-6
    )


def test_hertz_closed_form():
    a, p0, E, nu = 1.5, 2.0, 4.0, 0.3
    estar = E / (1 - nu**2)
    total = 2 * np.pi * quad(lambda r: ref.hertz_pressure(r, a, p0) * r, 0, a)[0]
    assert total == pytest.approx(2 / 3 * np.pi * a**2 * p0, rel=1e-10)
    r = np.array([0.0, 0.5 * a, a])
    assert ref.hertz_displacement(r, a, p0, E, nu) == pytest.approx(
        np.pi * p0 * (2 * a**2 - r**2) / (4 * a * estar), rel=1e-14
    )
    edge = ref.hertz_displacement(np.array([a * (1 - 1e-10), a * (1 + 1e-10)]), a, p0, E, nu)
    assert edge[0] == pytest.approx(edge[1], rel=1e-8)
    P = 2 / 3 * np.pi * a**2 * p0
    far = ref.hertz_displacement(1e4 * a, a, p0, E, nu)
    assert far == pytest.approx(P / (np.pi * estar * 1e4 * a), rel=1e-6)


def test_gaussian_closed_form_against_hankel_quadrature():
    c, p0, E, nu = 0.7, 2.0, 3.0, 0.4
    phat = lambda k: p0 * c**2 / 2 * np.exp(-((k * c) ** 2) / 4)  # noqa: E731
    r = np.array([0.0, 0.3, 1.0, 2.5])
    # C(kH) = 1 to round-off for kH > 20 on the whole range: a half-space
    num = ref.layer_displacement_hankel(r, phat, 1e4, E, nu, k_max=40 / c)
    assert ref.gaussian_pressure_displacement(r, c, p0, E, nu) == pytest.approx(num, rel=1e-9)
    # and against the ring-kernel quadrature at the axis
    assert ref.gaussian_pressure_displacement(0.0, c, p0, E, nu) == pytest.approx(
        2 * (1 - nu**2) / E * p0 * c * np.sqrt(np.pi) / 2, rel=1e-14
    )


def test_layer_hankel_reference_thin_limits():
    """Thin layers: the exact Hankel solution tends to the Winkler / incompressible limits
    with a relative error O((H/c)^2) (next term of C(q)); the error drops 4x when H halves."""
    c, p0, E = 1.0, 1.0, 1.0
    phat = lambda k: p0 * c**2 / 2 * np.exp(-((k * c) ** 2) / 4)  # noqa: E731
    r = np.array([0.0, 0.5])
    p = p0 * np.exp(-(r**2))
    errs = {"winkler": [], "incompressible": []}
    for H in (0.02, 0.01):
        w = ref.layer_displacement_hankel(r, phat, H, E, 0.3, k_max=14)
        wink = ref.winkler_displacement(p, H, E, 0.3)
        errs["winkler"].append(np.max(np.abs(w / wink - 1)))
        assert errs["winkler"][-1] < 5 * H**2
        # incompressible: lap p = (4 r^2 - 4) p for exp(-r^2); C = (2/3) q^3 (1 - 9 q^2/5 ...)
        # gives a relative error 9/5 H^2 lap^2 p / lap p = -14.4 H^2 at r = 0
        w = ref.layer_displacement_hankel(r, phat, H, E, 0.5, k_max=14)
        wi = ref.incompressible_layer_displacement((4 * r**2 - 4) * p, H, ref.shear_modulus(E, 0.5))
        errs["incompressible"].append(np.max(np.abs(w / wi - 1)))
        assert errs["incompressible"][-1] < 15 * H**2
    for e in errs.values():
        assert e[0] / e[1] == pytest.approx(4.0, rel=0.05)
