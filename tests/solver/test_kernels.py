"""Elastic influence matrices against exact solutions, with convergence orders."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special
from scipy.integrate import quad

from ehd_pipeline.errors import EhdError
from ehd_pipeline.physics import reference as ref
from ehd_pipeline.solver import _layer_local as LL
from ehd_pipeline.solver import kernels as K

# G is in units where (1 - nu^2)/E = 1: w = G p; the reference formulas take E = 1, nu = 0.
E1, NU0 = 1.0, 0.0


def uniform(n, rmax):
    return np.linspace(0.0, rmax, n)


def stretched(n, rmax, alpha=2.5):
    """Nodes clustered at the axis (spacing ratio ~ cosh(alpha) = 6 across the grid)."""
    s = np.linspace(0.0, 1.0, n)
    return rmax * np.sinh(alpha * s) / np.sinh(alpha)


def with_node_at(a, n_in, rmax, kind):
    """n_in nodes on [0, a] (uniform or stretched), continued uniformly to rmax."""
    inner = uniform(n_in, a) if kind == "uniform" else stretched(n_in, a)
    h = inner[-1] - inner[-2]
    outer = np.arange(a + h, rmax + 0.5 * h, h)
    return np.concatenate([inner, outer])


def order(errors, ns):
    return -np.polyfit(np.log(ns), np.log(errors), 1)[0]


GRIDS = {"uniform": uniform, "stretched": stretched}


# ----------------------------------------------------------------------------- half-space
@pytest.mark.parametrize("kind", ["uniform", "stretched"])
def test_uniform_disk_is_exact(kind):
    """p = 1 on [0, a], 0 beyond, is exactly piecewise linear on a grid ending at a: the only
    error left is the quadrature (log singularity subtracted analytically)."""
    a = 2.0
    for n in (20, 80, 300):
        r = GRIDS[kind](n, a)
        w = K.half_space_influence(r) @ np.ones(n)
        exact = ref.uniform_disk_displacement(r, a, 1.0, E1, NU0)
        assert np.max(np.abs(w - exact)) / exact[0] < 1e-8


@pytest.mark.parametrize("kind", ["uniform", "stretched"])
def test_uniform_disk_embedded_first_order(kind):
    """A disk inside a larger grid: the jump is smeared over one panel, error O(h)."""
    a = 1.0
    errs, ns = [], [40, 80, 160]
    for n in ns:
        r = with_node_at(a, n, 3 * a, kind)
        p = (r <= a).astype(float)
        w = K.half_space_influence(r) @ p
        exact = ref.uniform_disk_displacement(r, a, 1.0, E1, NU0)
        errs.append(np.max(np.abs(w - exact)) / exact[0])
    assert 0.8 < order(errs, ns) < 1.3
    assert errs[-1] < 2e-2


@pytest.mark.parametrize("kind", ["uniform", "stretched"])
def test_hertz_pressure(kind):
    """Hertz: w = pi p0 (2a^2 - r^2)/(4 a E*) inside (Johnson 1985, eq. 3.41); the square-root
    edge limits the linear interpolation to order 1.5."""
    a = 1.0
    errs, ns = [], [25, 50, 100, 200]
    for n in ns:
        r = with_node_at(a, n, 2 * a, kind)
        w = K.half_space_influence(r) @ ref.hertz_pressure(r, a, 1.0)
        exact = ref.hertz_displacement(r, a, 1.0, E1, NU0)
        errs.append(np.max(np.abs(w - exact)) / exact[0])
    assert 1.3 < order(errs, ns) < 1.7
    assert errs[-1] < (5e-4 if kind == "uniform" else 1.5e-3)  # stretched: coarse at r = a


@pytest.mark.parametrize("kind", ["uniform", "stretched"])
def test_smooth_pressure_second_order(kind):
    """Gaussian pressure (closed form with I0): second order in the grid spacing."""
    errs, ns = [], [50, 100, 200, 400]
    for n in ns:
        r = GRIDS[kind](n, 6.0)
        w = K.half_space_influence(r) @ np.exp(-(r**2))
        exact = ref.gaussian_pressure_displacement(r, 1.0, 1.0, E1, NU0)
        errs.append(np.max(np.abs(w - exact)) / exact[0])
    assert 1.9 < order(errs, ns) < 2.1
    assert errs[2] < 1e-4


def test_half_space_scaling_and_symmetry_properties():
    r = stretched(60, 3.0)
    G = K.half_space_influence(r)
    # scale invariance: G(lambda r) = lambda G(r)
    assert np.allclose(K.half_space_influence(7.0 * r), 7.0 * G, rtol=1e-12, atol=0)
    # positive pressure pushes the wall away everywhere, centre row is 2 * int(phi_j)
    assert np.all(G >= 0)
    L = np.diff(r)
    hat = np.zeros(r.size)
    hat[:-1] += L / 2
    hat[1:] += L / 2
    assert G[0] == pytest.approx(2 * hat, rel=1e-13)


def test_cache_builds_once_and_is_read_only():
    K.clear_kernel_cache()
    r = stretched(101, 5e-6)
    r_copy = r.copy()
    G1 = K.half_space_influence(r)
    G2 = K.half_space_influence(list(r))  # equal grid, other container
    info = K.kernel_cache_info()
    assert (info.half_space_builds, info.half_space_hits) == (1, 1)
    assert G1 is G2
    assert np.array_equal(r, r_copy)  # input not mutated
    with pytest.raises(ValueError):
        G1[0, 0] = 1.0
    K.half_space_influence(r * 2)
    assert K.kernel_cache_info().half_space_builds == 2
    # the layer reuses the cached half-space and caches itself
    L1 = K.layer_influence(r, 1e-6, 0.5)
    L2 = K.layer_influence(r, 1e-6, 0.5)
    info = K.kernel_cache_info()
    assert L1 is L2 and (info.layer_builds, info.layer_hits) == (1, 1)
    assert info.half_space_builds == 2
    K.layer_influence(r, 1e-6, 0.3)
    assert K.kernel_cache_info().layer_builds == 2


@pytest.mark.parametrize(
    "bad", [[0.0, 1.0], [0.1, 1.0, 2.0], [0.0, 2.0, 1.0], [0.0, 1.0, np.nan], [[0.0, 1.0, 2.0]]]
)
def test_bad_grids_rejected(bad):
    with pytest.raises(EhdError, match="grid"):
        K.half_space_influence(bad)


def test_bad_layer_parameters_rejected():
    r = uniform(10, 1.0)
    with pytest.raises(ValueError, match="thickness"):
        K.layer_influence(r, 0.0, 0.3)
    with pytest.raises(ValueError, match="poisson_ratio"):
        K.layer_influence(r, 1.0, 0.51)


# ----------------------------------------------------------------------------- layer
def _C_hyperbolic(q, nu):
    """C(q) straight from the textbook ratio (valid where cosh does not overflow)."""
    k = 3 - 4 * nu
    return (k * np.sinh(2 * q) - 2 * q) / (k * np.cosh(2 * q) + 2 * q * q + 5 - 12 * nu + 8 * nu**2)


@pytest.mark.parametrize("nu", [0.0, 0.3, 0.49, 0.5])
def test_layer_factor(nu):
    q = np.geomspace(1e-2, 30, 200)
    assert K.layer_factor(q, nu) == pytest.approx(_C_hyperbolic(q, nu), rel=1e-12, abs=1e-15)
    assert K.layer_factor_minus_one(q, nu) == pytest.approx(
        _C_hyperbolic(q, nu) - 1, rel=1e-10, abs=1e-15
    )
    # small q: Winkler slope, or (2/3) q^3 when incompressible
    qs = 1e-5
    if nu < 0.5:
        assert K.layer_factor(qs, nu) == pytest.approx(
            qs * (1 - 2 * nu) / (2 * (1 - nu) ** 2), rel=1e-4
        )
    else:
        assert K.layer_factor(qs, nu) == pytest.approx(2 / 3 * qs**3, rel=1e-8)
    # huge q: no overflow, no NaN
    big = K.layer_factor_minus_one(np.array([60.0, 1e3, 1e6]), nu)
    assert np.all(np.isfinite(big)) and np.all(np.abs(big) < 1e-40)
    assert np.all(K.layer_factor(np.array([1e3, 1e6]), nu) == 1.0)


def _gaussian_layer_reference(r, H, nu):
    phat = lambda k: 0.5 * np.exp(-k * k / 4)  # noqa: E731  (p = exp(-r^2))
    return ref.layer_displacement_hankel(r, phat, H, E1, nu, k_max=14.0) / (1 - nu**2)


@pytest.mark.parametrize("method", ["hankel", "local"])
@pytest.mark.parametrize(
    "H,nu,kind", [(1.0, 0.3, "uniform"), (1.0, 0.5, "stretched"), (0.2, 0.3, "stretched")]
)
def test_layer_gaussian_against_hankel_reference(H, nu, kind, method):
    """Exact layer solution (numerical inverse Hankel transform) vs the matrix: 2nd order.

    Grids with 60, 120, 240 panels are nested, so the comparison uses common nodes."""
    ns = [60, 120, 240]
    coarse = GRIDS[kind](ns[0] + 1, 6.0)
    pick = np.array([0, 5, 10, 15])  # coarse-grid node indices
    exact = _gaussian_layer_reference(coarse[pick], H, nu)
    errs = []
    for n in ns:
        r = GRIDS[kind](n + 1, 6.0)
        assert np.allclose(r[pick * (n // ns[0])], coarse[pick], rtol=1e-13, atol=1e-15)
        w = K.layer_influence(r, H, nu, method=method) @ np.exp(-(r**2))
        errs.append(np.max(np.abs(w[pick * (n // ns[0])] - exact)) / exact[0])
    assert 1.8 < order(errs, ns) < 2.2
    assert errs[-1] < 5e-4


def test_thick_layer_reproduces_half_space():
    """H >> grid: G_layer -> G_half; the leading correction is a uniform shift
    -(2/H) p_hat(0) int_0^inf (1 - C(q)) dq (relative error of that estimate O((a/H)^2))."""
    r = stretched(120, 6.0)
    p = np.exp(-(r**2))
    w_half = K.half_space_influence(r) @ p
    one_minus_c = quad(lambda q: 1 - _C_hyperbolic(q, 0.3), 0, 40, limit=200)[0]
    # p_hat(0) of the piecewise-linear p: int p y dy with the trapezoid-exact formula
    L = np.diff(r)
    phat0 = np.sum(L * (p[:-1] * (2 * r[:-1] + r[1:]) + p[1:] * (r[:-1] + 2 * r[1:])) / 6)
    for H in (100.0, 1000.0):
        w = K.layer_influence(r, H, 0.3) @ p
        dw = w - w_half
        shift = -2 * phat0 * one_minus_c / H
        assert np.max(np.abs(dw - shift)) < 10 * abs(shift) * (6.0 / H) ** 2
        assert np.max(np.abs(w - w_half)) < 2.0 / H * w_half[0]


@pytest.mark.parametrize("method", ["hankel", "local"])
def test_thin_compressible_layer_is_winkler(method):
    """nu = 0.3, H << 1: w = p H (1+nu)(1-2nu)/(E(1-nu)) with relative error O(H^2)."""
    nu = 0.3
    r = stretched(150, 5.0)
    p = np.exp(-(r**2))
    inner = r < 1.5
    errs = []
    for H in (0.08, 0.04):
        w = (1 - nu**2) * (K.layer_influence(r, H, nu, method=method) @ p)  # E = 1
        wink = ref.winkler_displacement(p, H, E1, nu)
        errs.append(np.max(np.abs(w[inner] / wink[inner] - 1)))
        assert errs[-1] < H**2  # measured 0.26 H^2
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1)


@pytest.mark.parametrize("method", ["hankel", "local"])
def test_thin_incompressible_layer_nu_exactly_half(method):
    """nu = 0.5 exactly, H = 0.05 << 1, grid spacing < H: w = -(H^3/(3G)) lap p; the next term
    of C(q) = (2/3) q^3 (1 - 9 q^2/5) predicts the relative error -14.4 H^2 at r = 0."""
    nu, H = 0.5, 0.05
    r = uniform(401, 4.0)  # spacing 0.01 = H/5
    p = np.exp(-(r**2))
    G = K.layer_influence(r, H, nu, method=method)
    assert np.all(np.isfinite(G))
    w = (1 - nu**2) * (G @ p)  # displacement for E = 1
    lap = (4 * r**2 - 4) * p
    wi = ref.incompressible_layer_displacement(lap, H, ref.shear_modulus(E1, nu))
    assert w[0] / wi[0] - 1 == pytest.approx(-14.4 * H**2, rel=0.1)
    assert np.max(np.abs(w - wi)) / np.max(np.abs(wi)) < 15 * H**2  # measured 13.7 H^2
    # and against the exact Hankel solution
    pts = np.array([0.0, 0.5, 1.4])
    idx = np.searchsorted(r, pts)  # nodes of the uniform grid
    exact = _gaussian_layer_reference(r[idx], H, nu) * (1 - nu**2)
    assert w[idx] == pytest.approx(exact, rel=2e-3)


# ----------------------------------------------------------------------------- local layer build
@pytest.mark.parametrize("nu", [-0.5, 0.0, 0.3, 0.5])
def test_screening_function_moments(nu):
    """m(s) = s int C(q) J0(q s) dq: m(0) = 1 (Boussinesq at short range), exponential decay,
    and its integral is the Winkler slope: int_0^inf m ds = lim C(q)/q = (1-2nu)/(2(1-nu)^2)
    (0 when incompressible)."""
    s_c = LL.range_factor(nu)
    assert s_c is not None and 10 < s_c < 50
    assert LL.screening(0.0, nu) == pytest.approx(1.0, abs=1e-13)
    s = np.linspace(0.0, s_c, 4001)
    m = LL.screening(s, nu)
    assert np.all(np.abs(m[s > 0.9 * s_c]) < 1e-11)
    integral = quad(lambda x: float(LL.screening(x, nu)), 0.0, s_c, limit=400)[0]
    assert integral == pytest.approx((1 - 2 * nu) / (2 * (1 - nu) ** 2), abs=1e-10)
    # against a direct quadrature of the defining integral at a few points
    q = np.linspace(0.0, 40.0, 400001)
    for x in (0.3, 2.0, 9.0):
        g = np.trapezoid(K.layer_factor_minus_one(q, nu) * special.j0(q * x), q)
        assert LL.screening(x, nu) == pytest.approx(1 + x * g, abs=1e-8)


@pytest.mark.parametrize(
    "n,H,nu", [(121, 0.05, 0.3), (121, 0.03, 0.5), (200, 0.02, 0.0), (61, 0.1, -0.5)]
)
def test_local_and_hankel_builds_agree(n, H, nu):
    """Two independent exact constructions (Hankel-space correction of the half-space, and the
    real-space screened kernel with exact circle integrals of the hats) agree to 1e-7 of the
    largest entry (the Hankel build's own quadrature error on far entries is ~1e-8)."""
    r = stretched(n, 6.0)
    Gh = K.layer_influence(r, H, nu, method="hankel")
    Gl = K.layer_influence(r, H, nu, method="local")
    assert np.max(np.abs(Gl - Gh)) < 1e-7 * np.max(np.abs(Gh))
    p = np.exp(-(r**2))
    w = Gh @ p
    assert np.max(np.abs(Gl @ p - w)) < 1e-6 * abs(w[0])
    # banded: zero beyond the layer's range (|m| < 1e-13) up to the quadrature noise of the
    # rows near the axis, which are built in Hankel space (see _layer_local)
    s_c = LL.range_factor(nu)
    far = np.abs(r[:, None] - r[None, :]) > s_c * H + 2 * np.max(np.diff(r))
    assert np.max(np.abs(Gl[far])) <= 3e-8 * np.max(np.abs(Gh))  # Hankel-block rows: 1e-8


@pytest.mark.slow
def test_thin_layer_build_cost_does_not_grow_with_rmax_over_H():
    """The default build picks the local construction for thin layers; its estimated work
    (a cost counter of the model that chooses the method) is independent of r_max/H, while
    the Hankel sum grows like r_max/H: an SFA grid (R = 2 cm) with a 10 nm layer,
    r_max/H ~ 2e5."""
    R, d_min, d_start = 2e-2, 20e-9, 1e-6
    c = math.sqrt(2 * R * d_min) / 4
    r_max = 12 * math.sqrt(2 * R * d_start)
    r = c * np.sinh(np.linspace(0.0, math.asinh(r_max / c), 200))
    assert r_max / 10e-9 > 1e5
    assert K.layer_method(r, 10e-9, 0.5) == "local"
    cost_thin = LL.local_cost(r, 10e-9, 0.5)
    cost_thinner = LL.local_cost(r, 1e-9, 0.5)
    assert cost_thinner <= 1.5 * cost_thin
    assert K._hankel_cost(r, 10e-9) > 1e3 * cost_thin
    # a uniform pressure on a thin compressible layer: exactly Winkler, w = H (1-2nu)/(1-nu)^2
    # (in units (1-nu^2)/E = 1; no curvature of p, so no H^2 correction), away from r_max
    for nu in (0.3, 0.49):
        G = K.layer_influence(r, 10e-9, nu)
        w = G @ np.ones(r.size)
        assert w[:-20] == pytest.approx(10e-9 * (1 - 2 * nu) / (1 - nu) ** 2, rel=1e-9)
    # incompressible: uniform pressure does not deform a thin layer (w ~ H^3 lap p = 0)
    G = K.layer_influence(r, 10e-9, 0.5)
    assert np.max(np.abs((G @ np.ones(r.size))[:-20])) < 1e-9 * np.max(np.abs(G))


def test_bad_layer_method_rejected():
    with pytest.raises(ValueError, match="method"):
        K.layer_influence(uniform(10, 1.0), 0.1, 0.3, method="fast")
