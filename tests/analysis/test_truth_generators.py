"""Self-checks of the independent truth generators (tests/analysis/_truth.py).

Each numerical solution is compared with the closed forms in their limits (the limits
being literature results, written here, not the project's functions): Poisson-Boltzmann
against its first integral, the linearised (Debye-Hueckel) solution, the contact value
and the weak-overlap form; the slip-Reynolds quadrature against Taylor and Vinogradova;
the cantilever ODE against its own force balance; the .tab files against what was written.
"""

from __future__ import annotations

import _ehd_tests_truth as T  # registered by tests/analysis/conftest.py
import numpy as np
import pytest

Y40 = -0.04 * T.E_CHARGE / (T.KB * 298.15)  # -40 mV, reduced


# ----------------------------------------------------------------------------- Poisson-Boltzmann
@pytest.mark.parametrize("d", [0.5, 2.0, 5.0, 12.0])
def test_pb_first_integral_is_constant_across_the_gap(d):
    sol = T.pb_plate_pressure(d, Y40, 0.5 * Y40)  # unequal potentials too
    # relative to the pressure, and absolutely to the solver tolerance (1e-8) times the size
    # of the two terms whose difference it is (~ y^2 ~ 2.4 near the walls)
    assert sol.spread < 1e-6 * abs(sol.pressure) + 1e-9


def test_pb_tends_to_the_linearised_solution_as_y_squared():
    # Debye-Hueckel, equal constant potentials: Pi / n0kT = y^2 / cosh^2(d / 2)
    dev = {}
    for y in (0.1, 0.4):
        dev[y] = []
        for d in (0.5, 2.0, 5.0):
            lin = y * y / np.cosh(d / 2) ** 2
            dev[y].append(T.pb_plate_pressure(d, y, y).pressure / lin - 1)
    assert max(abs(v) for v in dev[0.1]) < 1e-3
    # the non-linear correction grows as y^2 (16 x from y = 0.1 to 0.4)
    for a, b in zip(dev[0.1], dev[0.4]):
        assert 10 < b / a < 25


def test_pb_contact_value_and_weak_overlap_limit():
    # at contact the potential is y everywhere: Pi / n0kT = 2 (cosh y - 1)
    assert T.pb_plate_pressure(0.04, Y40, Y40).pressure == pytest.approx(
        2 * (np.cosh(Y40) - 1), rel=2e-3
    )
    ratio = {
        d: T.pb_plate_pressure(d, Y40, Y40).pressure / (64 * np.tanh(Y40 / 4) ** 2 * np.exp(-d))
        for d in (1.0, 5.0, 8.0, 12.0)
    }
    assert ratio[1.0] < 0.7  # far from the closed form at overlap
    assert abs(ratio[5.0] - 1) < 0.03 and abs(ratio[8.0] - 1) < 2e-3
    assert abs(ratio[12.0] - 1) < 1e-4


@pytest.mark.slow
def test_pb_sphere_plane_force_regime_of_the_weak_overlap_form():
    """Derjaguin integral of the PB pressure table: within 1.5 % of the weak-overlap form
    from 5 Debye lengths on (the fit range of test_fit_validation.py), 0.1 % from 8."""
    lam = T.debye_length(10.0, 298.15, 78.4)
    D = np.array([1.0, 5.0, 8.0]) * lam
    r = T.edl_force_pb(D, 5e-6, -0.04, -0.04, lam) / T.edl_force_weak_overlap(
        D, 5e-6, -0.04, -0.04, lam
    )
    assert r[0] < 0.85 and abs(r[1] - 1) < 0.015 and abs(r[2] - 1) < 1e-3
    # the energy per area is the integral of the pressure: dW/dh = -Pi
    h = 5.0
    eps = 1e-3
    y = T.E_CHARGE * -0.04 / (T.KB * 298.15)
    spl = T._pb_energy_spline(round(y, 12), round(y, 12))
    dw = (np.exp(spl(h + eps)) - np.exp(spl(h - eps))) / (2 * eps)
    assert -dw == pytest.approx(T.pb_plate_pressure(h, y, y).pressure, rel=1e-4)


# ----------------------------------------------------------------------------- Reynolds with slip
def _vinogradova_both(D, b):
    x = D / (6 * b)
    return (D / (3 * b)) * ((1 + x) * np.log1p(1 / x) - 1)


def _vinogradova_one(D, b):
    x = D / (4 * b)
    return 0.25 * (1 + (3 * D / (2 * b)) * ((1 + x) * np.log1p(1 / x) - 1))


@pytest.mark.parametrize("walls, closed", [("both", _vinogradova_both), ("one", _vinogradova_one)])
def test_reynolds_quadrature_matches_vinogradova(walls, closed):
    b = 5e-9
    D = b * np.logspace(-3, 3, 13)
    num = T.reynolds_slip_factor(D, b, walls)
    assert np.allclose(num, closed(D, b), rtol=1e-8, atol=0)
    # no slip: Taylor exactly; far from the wall the slip correction vanishes
    assert np.all(T.reynolds_slip_factor(D, 0.0) == 1.0)
    assert T._reynolds_integral(1e-8, 0.0, walls) == pytest.approx(0.5, rel=1e-12)
    assert num[-1] == pytest.approx(1.0, abs=1e-2)


def test_drainage_force_is_taylor_without_slip():
    D = np.array([10e-9, 100e-9])
    f = T.drainage_force(D, -1e-5, 5e-6, 1e-3)
    assert np.allclose(f, 6 * np.pi * 1e-3 * (5e-6) ** 2 * 1e-5 / D, rtol=1e-14)


# ----------------------------------------------------------------------------- the curves
@pytest.mark.slow
def test_cantilever_curve_obeys_its_force_balance_and_hard_wall():
    truth = T.Truth(points_per_segment=400)
    speed = 20e-6
    c = T.clean_curve(truth, speed)
    app = (c.segment == 0) & (c.gap > 10e-9)
    t, g, f = c.time[app], c.gap[app], c.force[app]
    dgdt = np.gradient(g, t)
    model = (
        T.drainage_force(g, dgdt, truth.radius, truth.viscosity, truth.slip_length)
        + T.surface_force(truth, g)
        + truth.drag_coefficient * speed
    )
    # the lever force equals drainage + surface force + drag (to the differentiation error)
    assert np.max(np.abs(f - model)[5:-5]) < 0.05 * truth.noise
    # in contact the tip sits on the wall: F = -k h (slope -k exactly)
    wall = (c.segment == 0) & (c.gap == 0)
    assert np.count_nonzero(wall) > 20
    assert np.allclose(c.force[wall], -truth.spring_constant * c.height[wall], rtol=1e-12)
    # the retract leaves the wall when the lever pulls harder than the adhesion there
    adhesion = T.surface_force(truth, truth.contact_gap) - truth.drag_coefficient * speed
    assert c.force.min() == pytest.approx(adhesion, rel=0.01)
    assert c.gap[-1] > 0.9 * truth.start_gap


@pytest.mark.slow
def test_tab_file_holds_what_was_written(tmp_path):
    import ehd_pipeline as ehd

    truth = T.Truth(points_per_segment=200)
    c = T.clean_curve(truth, 8e-6)
    path = T.write_tab(c, tmp_path / "c.tab", seed=3)
    force, height = T.measured(c, 3)
    curve = ehd.load(path)[0]
    assert curve.metadata["spring_constant"] == truth.spring_constant
    cols = curve.columns
    assert np.allclose(cols["deflection"] * truth.spring_constant, force, rtol=1e-6, atol=1e-16)
    assert np.allclose(cols["height_measured"], height, rtol=1e-7, atol=0)
    assert np.array_equal(cols["segment"], c.segment)
    assert np.allclose(cols["time"], c.time, rtol=1e-6, atol=1e-9)
    # the noise is the stated one and the offsets are there
    resid = (
        force - c.force - truth.baseline_offset - truth.baseline_tilt * (c.height - truth.start_gap)
    )
    assert np.std(resid) == pytest.approx(truth.noise, rel=0.1)


# ----------------------------------------------------------------------------- EHD truth
@pytest.mark.slow
def test_ehd_truth_is_converged_and_far_finer_than_the_fit():
    """The EHD reference (120 nodes, rtol 1e-6) against a finer solve (160, 1e-7), and the
    fit's model (48 nodes, rtol 1e-4) at the true parameters against the reference."""
    from ehd_pipeline.analysis import ehd_fit as ef

    speed = 100e-6
    ref = T.EhdTruth(points_per_segment=400)
    a = T.ehd_truth_curve(ref, speed)
    b = T.ehd_truth_curve(T.EhdTruth(points_per_segment=400, grid_points=160, rtol=1e-7), speed)
    app = a.segment == 0
    diff = a.force[app] - b.force[app]
    # rms 0.1 noise units; the largest difference (0.44 noise units measured) at the deepest
    # point, where the force is 14.5 nN: 3e-4 relative
    assert np.sqrt(np.mean(diff**2)) < 0.1 * ref.noise
    assert np.max(np.abs(diff)) < 0.6 * ref.noise
    assert np.max(np.abs(diff) / np.maximum(np.abs(b.force[app]), 1e-12)) < 1e-3
    # the deformation is large: the undeformed separation ends far below zero
    assert a.extra["min_gap"] < -20e-9 and a.extra["central_deformation"] > 30e-9
    fit = ef.fit_force_curve(
        a.gap[app],
        a.force[app],
        radius=ref.radius,
        spring_constant=ref.spring_constant,
        drive_velocity=speed,
        viscosity=ref.viscosity,
        sigma=ref.noise,
        values={"youngs_modulus": ref.youngs_modulus, "zero_offset": 0.0},
        free=("baseline_offset",),
        fit_range=(1e-9, 1e-6),
    )
    assert fit.fit.ndata > 100
    assert np.sqrt(fit.fit.redchi) < 0.1  # rms model - truth < 0.1 noise units
