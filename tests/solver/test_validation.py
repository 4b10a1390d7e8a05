"""Validation of the deformable-wall solver against independent references.

3. small deformation of a half-space (perturbation theory, physics.reference);
4. thin layers (Winkler and incompressible limits) and a thick layer (= half-space);
5. Kelvin-Voigt limits; 6. conservation (volume balance, spring relation);
7. dimple formation. Each reference is a closed form of
:mod:`ehd_pipeline.physics.reference` or a limit of another wall model; the
first-order coefficients are extracted from the run by a linear fit in the
small parameter (which removes the O(eps^2) term), with the discretisation
error of the force divided out by a rigid run on the same grid (validated
separately in test_rigid.py).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from ehd_pipeline.physics import reference as ref
from ehd_pipeline.solver import solve as _solve_with_estimate

# physics against closed forms: the error estimate (tested in test_error_estimate.py) is not
# needed here and would double the cost of each run
solve = functools.partial(_solve_with_estimate, error_estimate=False)
from ehd_pipeline.solver.core import grid_for
from ehd_pipeline.solver.lubrication import Reynolds, tridiag_dense
from ehd_pipeline.solver.stepping import bdf_weights

R, MU, V = 5e-6, 1e-3, 1e-4


def prescribed(wall, n=60, rtol=1e-5, start=200e-9, stop=20e-9, **extra):
    return {
        "probe": {"radius": R},
        "fluid": {"viscosity": MU},
        "wall": wall,
        "drive": {"start_separation": start, "velocity": V, "stop": {"central_gap": stop}},
        "numerics": {"grid_points": n, "rtol": rtol},
        **extra,
    }


def first_order_coefficient(scene, param, window=2.0):
    """Fit (1 - F/F_rigid)/param = c1 + c2 param over D < window * stop; return c1, run."""
    res = solve(scene)
    assert res.success, res.message
    rig = solve(dict(scene, wall={"model": "rigid"}))
    # discretisation error of the rigid force on this grid, as a function of D
    delta = rig.F[1:] / ref.taylor_force(rig.D[1:], R, MU, V) - 1
    D = res.D
    sel = D < window * scene["drive"]["stop"]["central_gap"]
    dl = np.interp(np.log(D[sel]), np.log(rig.D[1:][::-1]), delta[::-1])
    F_rigid = ref.taylor_force(D[sel], R, MU, V) * (1 + dl)
    eps = param(D[sel])
    c = (1 - res.F[sel] / F_rigid) / eps
    A = np.vstack([np.ones_like(eps), eps]).T
    c1, _ = np.linalg.lstsq(A, c, rcond=None)[0]
    return c1, res, sel, eps


# -- 3. small deformation, half-space -------------------------------------------------


@pytest.mark.slow
def test_small_deformation_half_space():
    E, nu = 1e7, 0.5
    wall = {"model": "half_space", "youngs_modulus": E, "poisson_ratio": nu}
    sc = prescribed(wall, n=60, rtol=1e-5)
    c1, res, sel, eps = first_order_coefficient(
        sc, lambda D: ref.deformation_parameter(D, R, MU, V, E, nu)
    )
    assert 1e-4 < eps.max() < 3e-3  # small deformation indeed
    # rtol 1e-5 on forces ~ eps * 7 ~ 1e-2: coefficient good to ~1e-3 relative
    assert c1 == pytest.approx(ref.SMALL_DEFORMATION_FORCE_COEFFICIENT, rel=2e-3)
    # central deformation under the (nearly rigid) pressure: w0/D = 5.234 eps
    cw = res.w0[sel] / (eps * res.D[sel])
    A = np.vstack([np.ones_like(eps), eps]).T
    w1 = np.linalg.lstsq(A, cw, rcond=None)[0][0]
    assert w1 == pytest.approx(ref.CENTRAL_DEFORMATION_COEFFICIENT, rel=2e-3)
    assert res.counters.rhs_evaluations < 3000


def rigid_force_per_speed(scene, D):
    """Exact discrete rigid-wall force per unit approach speed at separations D [N s/m]:
    for a rigid wall the finite-volume pressure is quasi-static (L(h) p = -12 mu V vol, linear
    in V, no memory), so F_rigid = V f(D) at any dV/dt, on the scene's grid."""
    g = grid_for(scene)
    rey = Reynolds(g, R)
    out = []
    for d in np.atleast_1d(D):
        h = d + g.r**2 / (2 * R)
        Lp = tridiag_dense(*rey.jacobians(h, np.zeros(g.n))[0])
        p = np.linalg.solve(Lp, -12 * MU * np.asarray(g.volumes))
        out.append(2 * math.pi * (g.weights @ p + R * h[-1] * p[-1]))
    return np.array(out)


@pytest.mark.slow
def test_small_deformation_acceleration_coefficient():
    """F/F0 = 1 - eps [6.9853 + 3.0832 D dV/dt / V^2] with a prescribed constant acceleration
    (drive.acceleration: Z = Z0 - v t - a t^2/2, so V = v + a t and dV/dt = a exactly).

    Three runs reach V = 1e-4 m/s at D = 30 nm with x = D a / V^2 = 0, -1 (decelerating) and
    +0.5 (accelerating from near rest); in the window 20.5-41 nm x spans [-2, 1].
    y = (1 - F/F_rigid)/eps is fitted by c0 + c1 x + eps (d0 + d1 x) (the eps terms absorb
    the O(eps^2) force terms, eps < 2.3e-3); F_rigid is the exact discrete rigid force on the
    same grid at the same D and V, so the spatial error divides out. Measured: c1 = 3.0835
    (rtol 1e-6; 3.0801 at rtol 1e-5, 3.0851 at N = 40), c0 = 6.9857."""
    E, nu = 1e7, 0.5
    wall = {"model": "half_space", "youngs_modulus": E, "poisson_ratio": nu}
    Vw, Dw = 1e-4, 30e-9
    X, Y, EPS = [], [], []
    for x_target, start in ((0.0, 200e-9), (-1.0, 200e-9), (0.5, 55e-9)):
        a = x_target * Vw**2 / Dw
        v0 = math.sqrt(Vw**2 - 2 * a * (start - Dw))  # V^2 = v0^2 + 2 a (Z0 - Z)
        sc = prescribed(wall, n=60, rtol=1e-6, start=start)
        sc["drive"]["velocity"] = v0
        if a:
            sc["drive"]["acceleration"] = a
        res = solve(sc)
        assert res.success, res.message
        # the drive is the exact quadratic
        assert np.allclose(res.D, start - v0 * res.t - 0.5 * a * res.t**2, rtol=1e-13, atol=1e-22)
        sel = (res.D > 20.5e-9) & (res.D < 41e-9)
        D, V = res.D[sel], v0 + a * res.t[sel]
        assert sel.sum() > 10
        eps = ref.deformation_parameter(D, R, MU, V, E, nu)
        Y.append((1 - res.F[sel] / (V * rigid_force_per_speed(sc, D))) / eps)
        X.append(D * a / V**2)
        EPS.append(eps)
    X, Y, EPS = map(np.concatenate, (X, Y, EPS))
    assert X.min() < -1.5 and X.max() > 0.9 and EPS.max() < 3e-3
    A = np.vstack([np.ones_like(X), X, EPS, EPS * X]).T
    c0, c1, *_ = np.linalg.lstsq(A, Y, rcond=None)[0]
    # time-integration error rtol (3-8 x in F) over eps ~ 1e-3 and the O(eps^2) remainder
    # both give ~1e-3 at rtol 1e-5; 2e-3 covers it
    assert c1 == pytest.approx(ref.SMALL_DEFORMATION_ACCELERATION_COEFFICIENT, rel=2e-3)
    assert c0 == pytest.approx(ref.SMALL_DEFORMATION_FORCE_COEFFICIENT, rel=1e-3)


# -- 4. layers -------------------------------------------------------------------------


@pytest.mark.slow
def test_thin_compressible_layer_winkler():
    H, E, nu = 20e-9, 1e6, 0.3  # H / sqrt(2 R D) < 0.05
    lam = ref.winkler_compliance(H, E, nu)
    wall = {"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H}
    c1, res, sel, eps = first_order_coefficient(prescribed(wall), lambda D: MU * R * lam * V / D**3)
    assert c1 == pytest.approx(12 / 5, rel=5e-3)
    # the deformation is local: w0 = Lambda p0 with p0 close to the rigid 3 mu R V / D^2
    p0 = 3 * MU * R * V / res.D[-1] ** 2
    assert res.w0[-1] == pytest.approx(lam * p0, rel=2e-2)


@pytest.mark.slow
def test_thin_incompressible_layer():
    # w0 = -(H^3/3G) lap p(0) with lap p(0) = -12 mu V / D^3 for the rigid pressure.
    E, nu = 300.0, 0.5
    G = ref.shear_modulus(E, nu)
    H = 5e-9  # H / sqrt(2 R D) = 0.011: thin
    wall = {"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H}
    res = solve(prescribed(wall, n=100, rtol=1e-5, start=60e-9))
    assert res.success
    w_thin = 4 * MU * V * H**3 / (G * res.D[-1] ** 3)
    eps = w_thin / res.D[-1]
    assert 1e-4 < eps < 0.05
    # first order in eps plus the O((H/a)^2) = 1e-4 thin-layer correction
    assert res.w0[-1] == pytest.approx(w_thin, rel=3 * eps + 1e-2)
    # the force correction: F/F0 = 1 - (32/35) mu H^3 V/(G D^4), here at H/a = 0.045
    H = 20e-9
    E = 1e3
    G = ref.shear_modulus(E, nu)
    wall = {"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H}
    c1, *_ = first_order_coefficient(
        prescribed(wall, n=160, start=60e-9), lambda D: MU * H**3 * V / (G * D**4)
    )
    # the next correction is O((H/a)^2 * 20) ~ 4 %: the coefficient is 0.887 here
    assert c1 == pytest.approx(32 / 35, rel=0.06)


def test_thick_layer_is_half_space():
    E, nu = 1e6, 0.4
    half = {"model": "half_space", "youngs_modulus": E, "poisson_ratio": nu}
    thick = dict(half, model="layer", thickness=1e-3)  # 1 mm >> sqrt(2 R D) ~ 1 um
    sc = dict(prescribed(half, rtol=1e-4, start=400e-9), spring={"stiffness": 1.0})
    sc["drive"]["velocity"] = 1e-3
    a = solve(sc)
    b = solve(dict(sc, wall=thick))
    assert a.success and b.success
    assert a.w0[-1] / a.h0[-1] > 0.3  # a real (large) deformation
    assert b.F[-1] == pytest.approx(a.F[-1], rel=2e-3)
    assert b.w0[-1] == pytest.approx(a.w0[-1], rel=2e-3)


# -- 5. Kelvin-Voigt -------------------------------------------------------------------


def colloid(wall, n=60, rtol=1e-4, **drive):
    d = {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 20e-9}}
    d.update(drive)
    return {
        "probe": {"radius": R},
        "fluid": {"viscosity": MU},
        "wall": wall,
        "spring": {"stiffness": 1.0},
        "drive": d,
        "numerics": {"grid_points": n, "rtol": rtol},
    }


@pytest.mark.slow
def test_kelvin_voigt_limits_and_lag():
    wall = {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5}
    elastic = solve(colloid(wall))
    rigid = solve(colloid({"model": "rigid"}))
    t_run = elastic.t[-1]  # ~4e-4 s
    fast = solve(colloid(dict(wall, retardation_time=1e-6 * t_run)))
    slow = solve(colloid(dict(wall, retardation_time=1e6 * t_run)))
    mid = solve(colloid(dict(wall, retardation_time=0.3 * t_run)))
    for r in (elastic, rigid, fast, slow, mid):
        assert r.success, r.message
    tol = 10 * 1e-4
    assert fast.F[-1] == pytest.approx(elastic.F[-1], rel=tol)
    assert fast.w0[-1] == pytest.approx(elastic.w0[-1], rel=tol)
    assert slow.F[-1] == pytest.approx(rigid.F[-1], rel=tol)
    assert abs(slow.w0[-1]) < 1e-4 * elastic.w0[-1]
    # in between the deformation lags: smaller than the elastic one at the same gap,
    # and the force lies between the rigid and the elastic ones
    assert 0.05 * elastic.w0[-1] < mid.w0[-1] < 0.95 * elastic.w0[-1]
    lo, hi = sorted((rigid.F[-1], elastic.F[-1]))
    assert lo < mid.F[-1] < hi
    # w relaxes towards the instantaneous elastic response: w < K[q] while loading
    assert np.all(mid.w0[1:] <= elastic.w0[-1] * 1.0001)


# -- 6. conservation -------------------------------------------------------------------


def test_reynolds_operator_is_conservative():
    rng = np.random.default_rng(1)
    sc = colloid({"model": "rigid"})
    g = grid_for(sc)
    for b, slip in ((0.0, "both"), (5e-9, "both"), (5e-9, "one")):
        rey = Reynolds(g, R, b, slip)
        h = 1e-8 + g.r**2 / (2 * R) + 1e-9 * rng.random(g.n)
        p = 1e4 * rng.standard_normal(g.n)
        total = rey.apply(h, p).sum()
        inner, outer = rey.fluxes(h, p)
        scale = np.abs(inner).max()
        assert abs(total - outer) <= 1e-13 * scale


def volume_balance_residuals(res, sc, restarts):
    """Per saved step: |BDF rate of the fluid volume - flow through r_max| and its round-off
    scale (the magnitude of the terms of the BDF difference and of the outflow, including the
    round-off of the saved times). Returns (err / scale, err / max |outflow|)."""
    g = grid_for(sc)
    rey = Reynolds(g, R, sc["fluid"].get("slip_length", 0.0))
    mu = sc["fluid"]["viscosity"]
    t, h, p = res.t, res.h, res.p
    u = (h - g.r**2 / (2 * R)) @ g.volumes  # volume relative to the parabola
    outflow = np.array([rey.fluxes(h[n], p[n])[1] for n in range(t.size)]) / (12 * mu)
    err, scale = [], []
    orders = res.step_orders
    assert orders.shape == t.shape and orders[0] == 0
    for n in range(1, t.size):
        m = n - max(i for i in restarts if i < n)
        k = int(orders[n])
        assert 1 <= k <= m  # BDF restarts (order 1) at the start, the turn and the knots
        dt = t[n] - t[n - 1]
        a0, c = bdf_weights([t[n - j] for j in range(k + 1)])
        terms = abs(a0 * u[n]) + sum(abs(c[j - 1] * u[n - j]) for j in range(1, k + 1))
        rate = (a0 * u[n] - sum(c[j - 1] * u[n - j] for j in range(1, k + 1))) / dt
        err.append(abs(rate - outflow[n]))
        scale.append(terms / dt + abs(outflow[n]) * (1 + abs(t[n]) / dt))
    err = np.array(err)
    return err / np.array(scale), err / np.abs(outflow).max()


@pytest.mark.slow
def test_volume_balance_and_spring_relation():
    """The volume balance and F = k (D - Z) hold to round-off at every saved step: the
    integrator projects each converged step onto both balances (System.conserve); without
    the projection they held to the Newton tolerance only (1e-2 rtol = 1e-7 here)."""
    wall = {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5}
    rtol = 1e-5
    sc = colloid(wall, rtol=rtol, turn={"central_gap": 20e-9}, stop={"separation": 300e-9})
    res = solve(sc)
    assert res.success and [e[0] for e in res.events] == ["turn", "stop"]
    g = grid_for(sc)
    t, h, p = res.t, res.h, res.p
    # spring: F (re-integrated from the saved pressure) = k (D - Z) at every saved step,
    # to the round-off of the difference D - Z (measured 2e-15 of max F)
    F = 2 * math.pi * (p @ g.weights + R * h[:, -1] * p[:, -1])
    assert np.allclose(F, res.F, rtol=1e-13, atol=1e-13 * np.abs(F).max())
    k = 1.0
    spring_tol = (
        16 * np.finfo(float).eps * k * (np.abs(res.D) + np.abs(res.Z)) + 1e-13 * np.abs(F).max()
    )
    assert np.all(np.abs(F - k * (res.D - res.Z)) <= spring_tol)
    # volume balance: BDF rate of the fluid volume = flow through r_max, with each step's
    # own order (res.step_orders; BDF1 after the start and the turn, stepping docs).
    i_turn = int(np.flatnonzero(t == res.events[0][1])[0])
    rel, rel_out = volume_balance_residuals(res, sc, (0, i_turn))
    # round-off: measured 3e-13 of the terms (1e-9 of the largest outflow, from the
    # cancellation in the BDF difference of the volume at the smallest steps)
    assert rel.max() < 1e-11
    assert np.median(rel_out) < 1e-10 and rel_out.max() < 1e-7


@pytest.mark.slow
def test_volume_balance_prescribed_table_with_surface_forces():
    """The same on a prescribed motion (table drive, BDF1 restarts at the knots) with a
    disjoining pressure that deforms the wall (the 1x1 projection with Pi(h))."""
    wall = {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5}
    sc = {
        "probe": {"radius": R},
        "fluid": {"viscosity": MU},
        "wall": wall,
        "drive": {"table": {"time": [0.0, 1e-3, 2.5e-3], "position": [200e-9, 100e-9, 25e-9]}},
        "surface_forces": {"hamaker": 1e-20, "debye_length": 10e-9, "potentials": [-0.05, -0.05]},
        "numerics": {"grid_points": 60, "rtol": 1e-5},
    }
    res = solve(sc)
    assert res.success, res.message
    t = res.t
    i_knot = int(np.argmin(np.abs(t - 1e-3)))
    assert t[i_knot] == pytest.approx(1e-3, rel=1e-12)
    rel, rel_out = volume_balance_residuals(res, sc, (0, i_knot))
    assert rel.max() < 1e-11
    # relative to the largest outflow: 1.5e-10 with BDF up to order 4 (its history weights
    # scale the cancellation round-off of the small steps after the restarts), 1e-10 with BDF2
    assert np.median(rel_out) < 3e-10


# -- 7. dimple ----------------------------------------------------------------------------


@pytest.mark.slow
def test_dimple_formation():
    wall = {"model": "half_space", "youngs_modulus": 1e5, "poisson_ratio": 0.5}
    soft = solve(colloid(wall, n=80))
    rigid = solve(colloid({"model": "rigid"}, n=80))
    assert soft.success and rigid.success
    assert soft.h0[-1] == pytest.approx(rigid.h0[-1], rel=1e-6)
    # the minimum gap has moved off the axis: a dimple
    assert soft.r_hmin[-1] > 0.3 * math.sqrt(2 * R * 20e-9)
    assert soft.hmin[-1] < 0.99 * soft.h0[-1]
    i = int(np.argmin(soft.h[-1]))
    assert soft.h[-1][i] < soft.h[-1][0] and soft.p[-1][0] > 0
    # at equal central gap the force on the soft wall exceeds the rigid one
    assert soft.F[-1] > 1.5 * rigid.F[-1]
    # the dimple is the trapped fluid: the pressure at the rim exceeds... the
    # central pressure stays finite and positive, the deformation is largest at r = 0
    assert np.argmax(soft.w[-1]) == 0


@pytest.mark.slow  # > 5 s on the shared 2-core machine
def test_under_resolved_incompressible_thin_layer_is_flagged():
    """A 100 nm incompressible layer under an SFA sphere: w0 converges only once the grid
    spacing nears H; a coarse grid still succeeds but its message says why not to trust w0."""

    def run(H, n):
        return solve(
            {
                "probe": {"radius": 0.02},
                "fluid": {"viscosity": 0.89e-3},
                "wall": {
                    "model": "layer",
                    "youngs_modulus": 1e6,
                    "poisson_ratio": 0.5,
                    "thickness": H,
                },
                "spring": {"stiffness": 100.0},
                "drive": {
                    "start_separation": 1e-6,
                    "velocity": 1e-7,
                    "stop": {"central_gap": 20e-9},
                },
                "numerics": {"grid_points": n},
            }
        )

    coarse, fine = run(100e-9, 40), run(100e-9, 360)
    assert coarse.success and "under-resolved" in coarse.message
    assert "under-resolved" not in fine.message
    assert coarse.w0[-1] > 2.0 * fine.w0[-1]  # what the warning is about
    thick = run(40e-6, 40)  # H far above the spacing: no warning
    assert thick.success and "under-resolved" not in thick.message
