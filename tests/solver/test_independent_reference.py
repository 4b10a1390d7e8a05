"""The independent EHD solver of ``benchmarks/_independent_ehd.py`` against closed forms.

That solver is the cross-check of the project's solver (``benchmarks/independent_reference.py``
writes ``reports/independent_reference.md``); its pieces are checked here against
results that neither solver computes:

* the tanh-sinh rule against exact integrals with log singularities at either end;
* the Boussinesq matrix against the uniform-disc deflection (inside, at the rim and
  outside, elliptic integrals) and the Hertz-pressure deflection (a parabola);
* the whole time integration in the rigid-wall limit (large ``E``) against the Taylor
  force ``6 pi mu R^2 (-dD/dt)/D``: prescribed motion (``F = 6 pi mu R^2 v / D``) and a
  spring (a scalar ODE for ``D`` solved apart).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import special
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location(
        "_independent_ehd", ROOT / "benchmarks" / "_independent_ehd.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


ind = _load()


def test_it_shares_no_code_with_the_project_solver():
    text = (ROOT / "benchmarks" / "_independent_ehd.py").read_text(encoding="utf-8")
    assert "import ehd_pipeline" not in text and "from ehd_pipeline" not in text


def test_tanh_sinh_rule_integrates_end_point_log_singularities():
    u, v, w = ind._TS_LEFT, ind._TS_RIGHT, ind._TS_W
    assert np.allclose(u + v, 1.0, rtol=0, atol=1e-15)
    assert np.sum(w * np.log(u)) == pytest.approx(-1.0, rel=1e-13)
    assert np.sum(w * u * np.log(u)) == pytest.approx(-0.25, rel=1e-13)
    assert np.sum(w * u**2 * np.log(v)) == pytest.approx(-11.0 / 18.0, rel=1e-13)


E, NU, A, P0 = 2.0e6, 0.3, 1.5e-6, 1.0e4  # Pa, -, m, Pa


def test_uniform_disc_deflection_inside_at_the_rim_and_outside():
    """p = p0 on r < a: w = 4(1-nu^2) p0 a E(r^2/a^2)/(pi E) inside (2(1-nu^2) p0 a/E
    at the centre), 4(1-nu^2) p0 r [E(a^2/r^2) - (1-a^2/r^2) K(a^2/r^2)]/(pi E) outside."""
    r = ind.sinh_grid(60, A, 0.2 * A)
    out = np.array([1.3, 2.0, 5.0]) * A
    c = ind.influence_matrix(r, E, NU, at=np.concatenate([r, out]))
    w = c @ np.full(r.size, P0)  # the last basis function is a half hat: exactly the disc
    pref = 4.0 * (1.0 - NU**2) * P0 / (math.pi * E)
    inside = pref * A * special.ellipe((r / A) ** 2)
    m = (A / out) ** 2
    outside = pref * out * (special.ellipe(m) - (1.0 - m) * special.ellipk(m))
    np.testing.assert_allclose(w[: r.size], inside, rtol=1e-12)
    np.testing.assert_allclose(w[r.size :], outside, rtol=1e-12)
    assert w[0] == pytest.approx(2.0 * (1.0 - NU**2) * P0 * A / E, rel=1e-13)
    assert w[r.size - 1] == pytest.approx(pref * A, rel=1e-12)


def test_hertz_pressure_deflection_converges_to_the_parabola():
    """p = p0 sqrt(1 - r^2/a^2): w = (1-nu^2) pi p0 (2a^2 - r^2)/(4 a E) for r <= a; the
    P1 interpolant of the square-root edge converges at order ~1.5."""
    errors = []
    for n in (40, 160, 640):
        r = ind.sinh_grid(n, A, 10.0 * A)  # nearly uniform
        p = P0 * np.sqrt(np.clip(1.0 - (r / A) ** 2, 0.0, None))
        w = ind.influence_matrix(r, E, NU) @ p
        exact = (1.0 - NU**2) * math.pi * P0 * (2 * A**2 - r**2) / (4 * A * E)
        errors.append(np.max(np.abs(w / exact - 1.0)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:])) / 2.0
    assert np.all(orders > 1.3), (errors, orders)
    assert errors[-1] < 2e-4


def test_field_point_inside_an_element_is_refused():
    r = ind.sinh_grid(10, A, A)
    with pytest.raises(ValueError, match="inside an element"):
        ind.influence_matrix(r, E, NU, at=np.array([0.5 * (r[3] + r[4])]))


RIGID = dict(
    radius=5e-6,
    viscosity=0.89e-3,
    youngs_modulus=1e12,  # w ~ 2e-14 m: the rigid limit to ~1e-6 relative
    poisson_ratio=0.5,
    velocity=1e-3,
    start_separation=400e-9,
    stop_gap=20e-9,
)


def test_rigid_wall_prescribed_motion_gives_the_taylor_force():
    """k = inf, E -> inf: F = 6 pi mu R^2 v / D at the stop (lubrication theory, exact)."""
    case = ind.Case("rigid, prescribed", stiffness=math.inf, **RIGID)
    errors = []
    for n in (60, 120):
        res = ind.solve(case, n, 1e4 * case.contact_length, rtol=1e-7)
        taylor = 6 * math.pi * case.viscosity * case.radius**2 * case.velocity / res.separation
        errors.append(res.force / taylor - 1.0)
        assert res.separation + res.w0 == pytest.approx(case.stop_gap, rel=1e-9)
        assert abs(res.w0) < 1e-6 * case.stop_gap
    _assert_second_order_to_zero(errors)


def _assert_second_order_to_zero(errors):
    """Errors on grids N and 2N: ratio ~4 and the Richardson value within 5e-4."""
    ratio = errors[0] / errors[1]
    assert 3.5 < ratio < 4.5, errors
    assert abs(errors[1] + (errors[1] - errors[0]) / 3.0) < 5e-4, errors


def test_rigid_wall_with_a_spring_follows_the_taylor_ode():
    """k finite, E -> inf: D' = -k (D - Z0 + v t) D / (6 pi mu R^2) until D = h_stop."""
    case = ind.Case("rigid, spring", stiffness=1.0, **RIGID)
    drag = 6 * math.pi * case.viscosity * case.radius**2
    z0, v, k = case.start_separation, case.velocity, case.stiffness

    def dd(t, d):
        return -k * (d - z0 + v * t) * d / drag

    def hit(t, d):
        return d[0] - case.stop_gap

    hit.terminal = True
    ref = solve_ivp(dd, (0, 1.0), [z0], method="Radau", rtol=1e-12, atol=1e-20, events=hit)
    t_ref = ref.t_events[0][0]
    f_ref = k * (case.stop_gap - z0 + v * t_ref)
    assert f_ref > 1e-8  # the spring matters: F/k is comparable with D
    errors = []
    for n in (60, 120):
        res = ind.solve(case, n, 1e4 * case.contact_length, rtol=1e-7)
        errors.append(res.force / f_ref - 1.0)
        assert res.time == pytest.approx(t_ref, rel=1e-3)
    _assert_second_order_to_zero(errors)


@pytest.mark.slow
def test_colloid_probe_converges_at_second_order():
    """The EHD benchmark on three nested grids: observed order 2 (to 0.1) in F and w0."""
    case = ind.COLLOID
    rm = 1e4 * case.contact_length
    res = [ind.solve(case, n, rm, r_core=0.5 * case.contact_length) for n in (100, 200, 400)]
    for attr in ("force", "w0"):
        v = [getattr(x, attr) for x in res]
        order = math.log2((v[0] - v[1]) / (v[1] - v[2]))
        assert order == pytest.approx(2.0, abs=0.1), (attr, v)
