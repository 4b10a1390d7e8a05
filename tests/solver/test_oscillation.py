"""Oscillatory drive: G' and G'' against closed forms, grid refinement and the time-domain solver.

Closed forms (derivations in :mod:`ehd_pipeline.solver.oscillation`): the rigid-wall
Reynolds result, Vinogradova's slip factor (published closed form, in
``physics.hydrodynamics``), the first-order soft-wall corrections of a half-space
(constant 9 pi^2/512 with D_c = 8 R (mu omega/E*)^(2/3)), a thin compressible (Winkler)
and a thin incompressible bonded layer. The time-domain route integrates the full
nonlinear equations (Kelvin-Voigt as an ODE, not a complex modulus).
"""

import math

import numpy as np
import pytest

from ehd_pipeline.errors import EhdError
from ehd_pipeline.physics.hydrodynamics import slip_factor
from ehd_pipeline.solver.oscillation import (
    crossover_distance,
    frequency_response,
    rigid_loss,
    time_domain_response,
)
from ehd_pipeline.solver.scene import Scene, SceneError

R_SFA, MU, F = 5e-3, 1e-3, 100.0
OMEGA = 2 * math.pi * F
DRIVE = {"start_separation": 1e-6, "velocity": 1e-9, "stop": {"separation": 1e-8}}


def scene(wall, radius=R_SFA, **fluid):
    return Scene.from_dict(
        {
            "probe": {"radius": radius},
            "fluid": {"viscosity": MU, **fluid},
            "wall": wall,
            "drive": DRIVE,
        }
    )


HALF = {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5}


def test_rigid_wall_is_purely_dissipative():
    D = np.logspace(-9, -6, 13)
    r = frequency_response(scene({"model": "rigid"}), D, frequency=F)
    assert r.success and r.method == "frequency_domain"
    np.testing.assert_allclose(r.loss, 6 * math.pi * MU * R_SFA**2 * OMEGA / D, rtol=2e-5)
    assert np.all(np.abs(r.storage) <= 1e-9 * r.loss)
    assert r.deformation is None
    assert r.counters["kernel_builds"] == 0


@pytest.mark.parametrize("walls", ["both", "one"])
@pytest.mark.parametrize("b", [1e-9, 1e-7, 1e-5, 1e-3, 1.0])
def test_slip_follows_vinogradova(b, walls):
    D = np.logspace(-8, -6, 5)
    r = frequency_response(scene({"model": "rigid"}, slip_length=b, slip=walls), D, frequency=F)
    expected = rigid_loss(D, R_SFA, MU, F) * slip_factor(D, b, walls)
    np.testing.assert_allclose(r.loss, expected, rtol=1e-4)
    assert np.all(np.abs(r.storage) <= 1e-9 * r.loss)


def test_half_space_far_field_asymptote():
    """D >> D_c: G'/G''_rigid = (9 pi^2/512) (D_c/D)^(3/2), E* = E/(1 - nu^2)."""
    Dc = crossover_distance(R_SFA, MU, F, 1e6, 0.5)
    assert Dc == pytest.approx(8 * R_SFA * (MU * OMEGA / (1e6 / 0.75)) ** (2 / 3))
    D = Dc * np.array([10.0, 20.0, 40.0])
    r = frequency_response(scene(HALF), D, frequency=F, grid_points=400)
    G0 = rigid_loss(D, R_SFA, MU, F)
    np.testing.assert_allclose(r.storage / (G0 * (Dc / D) ** 1.5), 9 * math.pi**2 / 512, rtol=3e-4)
    np.testing.assert_allclose(r.loss, G0, rtol=1e-4)  # G'' correction is second order


def test_half_space_master_curve_is_grid_converged_and_scales():
    """Over D/D_c = 0.01 ... 100 the default grid agrees with a doubled one, and the
    curve G/G''_rigid depends on D/D_c only (change E and omega at fixed D/D_c)."""
    x = np.logspace(-2, 2, 9)
    Dc = crossover_distance(R_SFA, MU, F, 1e6, 0.5)
    r1 = frequency_response(scene(HALF), x * Dc, frequency=F)
    r2 = frequency_response(scene(HALF), x * Dc, frequency=F, grid_points=400)
    G0 = rigid_loss(x * Dc, R_SFA, MU, F)
    np.testing.assert_allclose(r1.storage / G0, r2.storage / G0, atol=2e-4)
    np.testing.assert_allclose(r1.loss / G0, r2.loss / G0, atol=2e-4)
    # another modulus and frequency with the same D/D_c
    E2, f2 = 3e5, 400.0
    Dc2 = crossover_distance(R_SFA, MU, f2, E2, 0.5)
    r3 = frequency_response(scene({**HALF, "youngs_modulus": E2}), x * Dc2, frequency=f2)
    G02 = rigid_loss(x * Dc2, R_SFA, MU, f2)
    np.testing.assert_allclose(r3.storage / G02, r1.storage / G0, atol=5e-4)
    np.testing.assert_allclose(r3.loss / G02, r1.loss / G0, atol=5e-4)
    # the soft wall dissipates less than the rigid one near it (G''/G''_rigid rises to 1
    # with D), and G'/G''_rigid peaks below D_c
    assert np.all(np.diff(r1.loss / G0) > 0) and r1.loss[-1] / G0[-1] > 0.999
    peak = np.argmax(r1.storage / G0)
    assert 0.1 <= x[peak] <= 1.0 and (r1.storage / G0)[peak] > 0.3


def test_thin_compressible_layer_winkler_limit():
    E, nu, H = 1e6, 0.3, 1e-7
    M = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))
    D = np.logspace(-6.5, -5, 4)
    r = frequency_response(
        scene({"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H}),
        D,
        frequency=F,
    )
    expected = 6 * math.pi * MU**2 * OMEGA**2 * R_SFA**3 * H / (M * D**3)
    np.testing.assert_allclose(r.storage, expected, rtol=3e-4)


@pytest.mark.slow
def test_thin_incompressible_layer_limit():
    """w = -(H^3/3G) lap p: G' = (36 pi/5) mu^2 omega^2 R^2 H^3/(E D^4), on a grid that
    resolves H (lateral scale sqrt(2RD) = 30-60 H)."""
    R, f, E, H = 50e-6, 1000.0, 1e5, 1e-7
    w = 2 * math.pi * f
    D = np.array([1e-7, 3.16e-7])
    r = frequency_response(
        scene(
            {"model": "layer", "youngs_modulus": E, "poisson_ratio": 0.5, "thickness": H}, radius=R
        ),
        D,
        frequency=f,
        grid_points=400,
    )
    expected = 36 * math.pi / 5 * MU**2 * w**2 * R**2 * H**3 / (E * D**4)
    np.testing.assert_allclose(r.storage, expected, rtol=0.02)


def test_kelvin_voigt_is_a_complex_modulus_at_first_order():
    """Far from the wall the first-order correction carries 1/(1 + i omega tau):
    G' = K Re(c) G''_0 (D_c/D)^1.5 and G'' - G''_0 = K Im(c) G''_0 (D_c/D)^1.5."""
    tau = 1.0 / OMEGA
    Dc = crossover_distance(R_SFA, MU, F, 1e6, 0.5)
    D = np.array([20.0, 40.0]) * Dc
    kv = frequency_response(
        scene({**HALF, "retardation_time": tau}), D, frequency=F, grid_points=400
    )
    G0 = rigid_loss(D, R_SFA, MU, F)
    first = 9 * math.pi**2 / 512 * G0 * (Dc / D) ** 1.5
    c = 1.0 / (1.0 + 1j * OMEGA * tau)  # = (1 - i)/2
    # the relative size of the second-order terms is ~ (D_c/D)^1.5 < 1.2 %
    np.testing.assert_allclose(kv.storage / first, c.real, rtol=0.03)
    np.testing.assert_allclose((kv.loss - G0) / first, c.imag, rtol=0.03)


def test_bad_arguments_are_project_errors():
    sc = scene({"model": "rigid"})
    for D in ([], [0.0], [-1e-9], [np.nan]):
        with pytest.raises(EhdError, match="distances"):
            frequency_response(sc, D, frequency=F)
    with pytest.raises(EhdError, match="frequency"):
        frequency_response(sc, [1e-8])
    with pytest.raises(EhdError, match="frequency"):
        frequency_response(sc, [1e-8], frequency=-1.0)


def test_scene_oscillation_is_validated_and_round_trips():
    d = {
        "probe": {"radius": R_SFA},
        "fluid": {"viscosity": MU},
        "wall": {"model": "rigid"},
        "drive": {**DRIVE, "oscillation": {"amplitude": 1e-9, "frequency": F}},
    }
    sc = Scene.from_dict(d)
    assert sc.drive.oscillation.frequency == F
    assert Scene.from_dict(sc.to_dict()) == sc
    r = frequency_response(sc, [1e-8])  # frequency from the scene
    assert r.frequency == F and r.amplitude == 1e-9
    for bad, msg in (
        ({"amplitude": 0.0, "frequency": F}, "amplitude"),
        ({"amplitude": 1e-9}, "frequency"),
        ({"amplitude": 2e-6, "frequency": F}, "smaller than"),
        ({"amplitude": 1e-9, "frequency": F, "phase": 1}, "phase"),
        ({"amplitude": 1e-9, "frequency": F, "steps_per_period": 3}, "steps_per_period"),
    ):
        with pytest.raises(SceneError, match=msg):
            Scene.from_dict({**d, "drive": {**DRIVE, "oscillation": bad}})


def test_scene_without_oscillation_is_unchanged():
    d = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": MU},
        "wall": {"model": "rigid"},
        "drive": {"start_separation": 400e-9, "velocity": 1e-4, "stop": {"separation": 20e-9}},
    }
    assert "oscillation" not in Scene.from_dict(d).to_dict()["drive"]


@pytest.mark.slow
def test_time_domain_route_agrees_and_shows_nonlinearity():
    """The nonlinear time-domain solver (harmonic extraction) agrees with the linear route
    to 0.1 % at small amplitude on a soft wall around D_c; at an amplitude of half the gap
    the linearisation is visibly off."""
    Dc = crossover_distance(R_SFA, MU, F, 1e6, 0.5)
    D = np.array([0.5, 2.0]) * Dc
    sc = scene(HALF)
    fr = frequency_response(sc, D, frequency=F)
    td = time_domain_response(sc, D, frequency=F, amplitude=1e-3 * D.min())
    assert td.success and td.method == "time_domain"
    np.testing.assert_allclose(td.loss, fr.loss, rtol=1e-3)
    np.testing.assert_allclose(td.storage, fr.storage, rtol=1e-3, atol=1e-3 * fr.loss.min())
    np.testing.assert_allclose(td.deformation, fr.deformation, rtol=2e-3)
    big = time_domain_response(sc, D[:1], frequency=F, amplitude=0.5 * D[0])
    assert abs(big.G[0] / fr.G[0] - 1) > 0.02


@pytest.mark.slow
def test_time_domain_kelvin_voigt_agrees():
    """Kelvin-Voigt integrated in time (tau dw/dt + w = cGq) against the complex modulus."""
    Dc = crossover_distance(R_SFA, MU, F, 1e6, 0.5)
    sc = scene({**HALF, "retardation_time": 0.5 / OMEGA})
    D = np.array([1.0]) * Dc
    fr = frequency_response(sc, D, frequency=F)
    td = time_domain_response(sc, D, frequency=F, amplitude=1e-3 * D[0], periods=4, discard=2)
    np.testing.assert_allclose(td.G, fr.G, rtol=1e-3)


def test_surface_forces_on_a_rigid_wall_add_their_stiffness():
    """A conservative force adds G' = -dF_s/dD = 2 pi R Pi(D) (Derjaguin) and leaves G''."""
    sc = Scene.from_dict(
        {
            "probe": {"radius": R_SFA},
            "fluid": {"viscosity": MU},
            "wall": {"model": "rigid"},
            "drive": DRIVE,
            "surface_forces": {
                "hamaker": 1e-20,
                "debye_length": 10e-9,
                "potentials": [-0.05, -0.05],
            },
        }
    )
    D = np.array([5e-9, 10e-9, 20e-9, 40e-9])
    r = frequency_response(sc, D, frequency=F)
    assert r.success
    Pi = sc.surface_forces.pressure_function()
    np.testing.assert_allclose(r.storage, 2 * math.pi * R_SFA * Pi(D), rtol=1e-4)
    np.testing.assert_allclose(r.loss, rigid_loss(D, R_SFA, MU, F), rtol=2e-5)


@pytest.mark.slow
def test_surface_forces_on_a_soft_wall_static_equilibrium_agrees_in_time():
    """With surface forces on a deformable wall the linear route oscillates about the static
    equilibrium w = cG Pi(h) (its own Newton solve); the time-domain solver reaches that state
    by integrating the full equations from rest. At 0.01 Hz the conservative stiffness
    dominates: the soft wall lowers it below the rigid 2 pi R Pi(D) by 6-19 %, and the two
    routes agree on it to 1e-4."""
    D = np.array([15e-9, 30e-9])
    f = 0.01
    for E, drop in ((1e8, 0.05), (3e7, 0.15)):
        sc = Scene.from_dict(
            {
                "probe": {"radius": R_SFA},
                "fluid": {"viscosity": MU},
                "wall": {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5},
                "drive": DRIVE,
                "surface_forces": {
                    "hamaker": 1e-20,
                    "debye_length": 10e-9,
                    "potentials": [-0.05, -0.05],
                },
            }
        )
        derjaguin = 2 * math.pi * R_SFA * sc.surface_forces.pressure_function()(D)
        fr = frequency_response(sc, D, frequency=f)
        assert fr.success
        # softer than the rigid wall's conservative stiffness (the static deformation counts)
        assert fr.storage[0] < (1 - drop) * derjaguin[0]
        td = time_domain_response(sc, D, frequency=f, amplitude=1e-3 * D.min())
        assert td.success
        np.testing.assert_allclose(td.storage, fr.storage, rtol=1e-4)
        np.testing.assert_allclose(td.loss, fr.loss, atol=5e-4 * np.abs(fr.G).max())
