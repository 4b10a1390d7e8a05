"""Surface forces: Derjaguin consistency, limits, sign conventions, Debye length."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from ehd_pipeline.errors import EhdError
from ehd_pipeline.physics import surface_forces as sf
from ehd_pipeline.physics.constants import (
    AVOGADRO,
    BOLTZMANN,
    ELEMENTARY_CHARGE,
    EPSILON_0,
    ROOM_TEMPERATURE,
    WATER_RELATIVE_PERMITTIVITY,
)

LAM = 10e-9  # Debye length [m]
EPS = WATER_RELATIVE_PERMITTIVITY * EPSILON_0
MODELS = sf.EDL_MODELS


def test_debye_length_published_values():
    # 0.1 M NaCl at 25 C: 0.961 nm (Israelachvili 2011, eq. 14.37: 0.304 nm / sqrt(I[M]))
    assert sf.debye_length(100.0) == pytest.approx(0.961e-9, rel=5e-3)
    assert sf.debye_length(1.0) == pytest.approx(0.304e-9 / np.sqrt(1e-3), rel=5e-3)
    # scales as I^-1/2 and T^1/2, vectorised
    lam = sf.debye_length(np.array([1.0, 4.0]))
    assert lam[0] / lam[1] == pytest.approx(2.0, rel=1e-12)
    assert sf.debye_length(1.0, temperature=4 * ROOM_TEMPERATURE) == pytest.approx(
        2 * sf.debye_length(1.0), rel=1e-12
    )
    with pytest.raises(EhdError):
        sf.debye_length(0.0)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("psi", [(-0.03, -0.03), (-0.02, -0.05), (0.02, -0.04)])
def test_derjaguin_energy_is_integral_of_pressure(model, psi):
    radius = 5e-6
    for D in (0.5e-9, 3e-9, 15e-9, 40e-9):
        num, _ = quad(
            lambda h: sf.edl_pressure(h, LAM, *psi, model=model),
            D,
            D + 80 * LAM,
            epsabs=0.0,
            epsrel=1e-12,
            limit=200,
        )
        W = sf.edl_energy_per_area(D, LAM, *psi, model=model)
        assert W == pytest.approx(num, rel=1e-9, abs=1e-25)
        F = sf.edl_force_sphere_plane(D, radius, LAM, *psi, model=model)
        assert F == pytest.approx(2 * np.pi * radius * num, rel=1e-9, abs=1e-25)
        # and the pressure is -dW/dD (central difference)
        d = 1e-4 * D
        dW = (
            sf.edl_energy_per_area(D + d, LAM, *psi, model=model)
            - sf.edl_energy_per_area(D - d, LAM, *psi, model=model)
        ) / (2 * d)
        assert -dW == pytest.approx(
            sf.edl_pressure(D, LAM, *psi, model=model), rel=1e-6, abs=1e-12 * abs(W) / LAM
        )


def test_vdw_derjaguin_and_signs():
    A, R = 1e-20, 5e-6
    h = np.array([0.5e-9, 1e-9, 10e-9])
    # value: -A/(6 pi h^3)
    assert sf.vdw_pressure(1e-9, A) == pytest.approx(-1e-20 / (6 * np.pi * 1e-27), rel=1e-14)
    for D in h:
        # substitution h = D x (the raw SI integrand is too small for quad's absolute tolerance)
        num = D * quad(lambda x: sf.vdw_pressure(D * x, A), 1.0, np.inf, epsrel=1e-12)[0]
        assert sf.vdw_energy_per_area(D, A) == pytest.approx(num, rel=1e-9)
        assert sf.vdw_force_sphere_plane(D, R, A) == pytest.approx(2 * np.pi * R * num, rel=1e-9)
    # A > 0 attracts (negative = attractive), A < 0 repels
    assert np.all(sf.vdw_pressure(h, A) < 0)
    assert np.all(sf.vdw_force_sphere_plane(h, R, A) < 0)
    assert np.all(sf.vdw_pressure(h, -A) > 0)
    assert sf.disjoining_pressure(h, hamaker=A) == pytest.approx(sf.vdw_pressure(h, A))


@pytest.mark.parametrize("model", MODELS)
def test_large_distance_exponential_decay(model):
    psi = (-0.005, -0.008)  # small potentials: all models share one far field
    D = np.array([8, 12, 20]) * LAM
    P = sf.edl_pressure(D, LAM, *psi, model=model)
    P1 = sf.edl_pressure(D + LAM, LAM, *psi, model=model)
    assert P1 / P == pytest.approx(np.full(3, np.exp(-1.0)), rel=1e-3)
    # far field 2 eps kappa^2 psi1 psi2 exp(-kappa D) (linearised, 1:1 electrolyte)
    far = 2 * EPS / LAM**2 * psi[0] * psi[1] * np.exp(-D / LAM)
    assert P == pytest.approx(far, rel=3e-3)
    # no overflow / NaN far away or very close
    huge = sf.edl_pressure(np.array([1e-15, 5000 * LAM]), LAM, *psi, model=model)
    assert np.all(np.isfinite(huge))


def test_constant_potential_and_charge_bracket_superposition():
    psi = (-0.010, -0.015)
    D = np.linspace(0.2, 4.0, 25) * LAM
    for fn in (sf.edl_pressure, sf.edl_energy_per_area):
        cp = fn(D, LAM, *psi, model="constant_potential")
        cc = fn(D, LAM, *psi, model="constant_charge")
        lsa = fn(D, LAM, *psi, model="linear_superposition")
        assert np.all(cp < lsa) and np.all(lsa < cc)


@pytest.mark.parametrize("model", MODELS)
def test_symmetric_potentials_repulsive(model):
    D = np.geomspace(1e-12, 100 * LAM, 60)
    for psi in (0.05, -0.05, 0.001):
        assert np.all(sf.edl_pressure(D, LAM, psi, psi, model=model) > 0)
        assert np.all(sf.edl_energy_per_area(D, LAM, psi, psi, model=model) > 0)
    # opposite signs attract
    assert np.all(sf.edl_pressure(D[:40], LAM, 0.03, -0.03, model=model) < 0)


def test_constant_potential_limits_at_contact():
    # symmetric constant potential: finite at D -> 0 (W -> eps kappa psi^2);
    # constant charge diverges like 2 eps psi^2 / D (Gregory 1975)
    psi = 0.02
    W0 = sf.edl_energy_per_area(1e-6 * LAM, LAM, psi, psi, model="constant_potential")
    assert W0 == pytest.approx(EPS / LAM * psi**2, rel=1e-5)
    D = 1e-4 * LAM
    Wc = sf.edl_energy_per_area(D, LAM, psi, psi, model="constant_charge")
    assert Wc == pytest.approx(2 * EPS * psi**2 / D, rel=1e-3)


def test_linear_superposition_saturates_at_64_kT_n():
    # gamma -> 1 for large potentials: P = 64 kT n exp(-kappa D), n from the ionic strength
    ionic = 1.0  # mol/m^3
    lam = sf.debye_length(ionic)
    n = ionic * AVOGADRO
    D = 2 * lam
    P = sf.edl_pressure(D, lam, 2.0, 2.0, model="linear_superposition")
    assert P == pytest.approx(64 * BOLTZMANN * ROOM_TEMPERATURE * n * np.exp(-2.0), rel=1e-9)
    # and reduces to the linearised far field for small potentials
    kt_e = BOLTZMANN * ROOM_TEMPERATURE / ELEMENTARY_CHARGE
    g = np.tanh(0.03 / (4 * kt_e))
    assert sf.edl_pressure(D, lam, 0.03, 0.03, model="linear_superposition") == pytest.approx(
        64 * BOLTZMANN * ROOM_TEMPERATURE * n * g * g * np.exp(-2.0), rel=1e-9
    )


def test_constant_charge_from_charges():
    psi1, psi2 = -0.02, -0.03
    s1 = sf.charge_from_potential(psi1, LAM)
    s2 = sf.charge_from_potential(psi2, LAM)
    assert s1 == pytest.approx(EPS / LAM * psi1, rel=1e-14)
    D = np.array([1e-9, 5e-9, 20e-9])
    a = sf.edl_pressure(D, LAM, model="constant_charge", charge_1=s1, charge_2=s2)
    b = sf.edl_pressure(D, LAM, psi1, psi2, model="constant_charge")
    assert a == pytest.approx(b, rel=1e-12)
    tot = sf.disjoining_pressure(
        D, hamaker=1e-20, debye_length=LAM, charges=(s1, s2), model="constant_charge"
    )
    assert tot == pytest.approx(b + sf.vdw_pressure(D, 1e-20), rel=1e-12)
    F = sf.surface_force_sphere_plane(
        D, 1e-6, hamaker=1e-20, debye_length=LAM, potentials=(psi1, psi2), model="constant_charge"
    )
    assert F == pytest.approx(
        sf.edl_force_sphere_plane(D, 1e-6, LAM, psi1, psi2, model="constant_charge")
        + sf.vdw_force_sphere_plane(D, 1e-6, 1e-20),
        rel=1e-12,
    )


def test_bad_arguments_raise_value_errors():
    with pytest.raises(ValueError, match="model"):
        sf.edl_pressure(1e-9, LAM, 0.01, 0.01, model="dlvo")
    with pytest.raises(EhdError, match="constant_charge"):
        sf.edl_pressure(1e-9, LAM, model="linear_superposition", charge_1=0.01, charge_2=0.01)
    with pytest.raises(EhdError, match="potentials"):
        sf.disjoining_pressure(1e-9, debye_length=LAM)
    with pytest.raises(EhdError, match="debye_length"):
        sf.disjoining_pressure(1e-9, potentials=(0.01, 0.01))
    assert sf.disjoining_pressure(np.ones(3) * 1e-9).tolist() == [0.0, 0.0, 0.0]


def test_permittivity_relative_or_absolute():
    D = np.array([2e-9, 20e-9])
    rel = sf.edl_pressure(D, LAM, -0.02, -0.03, permittivity=40.0)
    absolute = sf.edl_pressure(D, LAM, -0.02, -0.03, permittivity=40.0 * EPSILON_0)
    assert absolute == pytest.approx(rel, rel=1e-14)
    # half the permittivity, half the pressure (at fixed Debye length)
    assert rel == pytest.approx(
        sf.edl_pressure(D, LAM, -0.02, -0.03, permittivity=80.0) / 2, rel=1e-14
    )
    assert sf.edl_pressure(D, LAM, -0.02, -0.03) == pytest.approx(
        sf.edl_pressure(D, LAM, -0.02, -0.03, permittivity=WATER_RELATIVE_PERMITTIVITY)
    )
    for bad in (0.5, 0.0, -3.0, np.inf):
        with pytest.raises(EhdError, match="permittivity"):
            sf.edl_pressure(D, LAM, -0.02, -0.03, permittivity=bad)
