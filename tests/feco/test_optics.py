"""FECO optics against independent references.

References: the ``tmm`` package (an independent transfer-matrix implementation) for the
spectra of silvered stacks, and an independent ideal-mirror resonance written here for the
branch of Israelachvili's equation.
"""

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from ehd_pipeline.errors import ConfigError, FringeError
from ehd_pipeline.feco.optics import (
    ContactFit,
    MultilayerInterferometer,
    SymmetricInterferometer,
    contact_orders,
    israelachvili_thickness,
    small_separation_thickness,
)
from ehd_pipeline.physics.optical import refractive_index

tmm = pytest.importorskip("tmm")

SILVER = 45e-9
MICA_HALF = 2.0e-6


# ----------------------------------------------------------------------------- tmm helpers
def tmm_transmission(materials, thicknesses, lam):
    """tmm's T for backing | layers | backing; thicknesses of the inner layers [m]."""
    n = [complex(refractive_index(m, lam)) for m in materials]
    d = [np.inf] + [t * 1e9 for t in thicknesses] + [np.inf]
    return tmm.coh_tmm("s", n, d, 0, lam * 1e9)["T"]


def tmm_peaks(materials, thicknesses, lo=500e-9, hi=660e-9, step=0.25e-9):
    """Peak wavelengths of tmm's spectrum: coarse grid, then bounded Brent on the peak."""
    grid = np.arange(lo, hi, step)
    t = np.array([tmm_transmission(materials, thicknesses, lam) for lam in grid])
    idx = np.flatnonzero((t[1:-1] > t[:-2]) & (t[1:-1] >= t[2:])) + 1
    out = []
    for k in idx:
        res = minimize_scalar(
            lambda x: -tmm_transmission(materials, thicknesses, x * 1e-9),
            bounds=(grid[k - 1] * 1e9, grid[k + 1] * 1e9),
            method="bounded",
            options={"xatol": 1e-9},
        )
        out.append(res.x * 1e-9)
    return np.array(out)


def track(contact_lam, contact_orders_, spectra):
    """Follow each order from contact through spectra at increasing D (red shift).

    Returns {D: (orders, wavelengths)}.  Each fringe moves to the nearest peak at a
    longer wavelength; the D steps are small enough for that to be unambiguous.
    """
    prev = dict(zip(contact_orders_.tolist(), contact_lam))
    out = {}
    for d in sorted(spectra):
        peaks = spectra[d]
        cur = {}
        for n, lam in prev.items():
            ahead = peaks[peaks >= lam - 1e-12]
            if ahead.size and ahead[0] - lam < 8e-9:
                cur[n] = ahead[0]
        prev = cur
        out[d] = (np.array(list(cur)), np.array(list(cur.values())))
    return out


SYM_STACK = ["glass", "silver", "mica", "water", "mica", "silver", "glass"]
SYM_D = [0.0, 1e-9, 5e-9, 20e-9, 50e-9, 100e-9, 150e-9, 199e-9]


@pytest.fixture(scope="module")
def symmetric_spectra():
    return {d: tmm_peaks(SYM_STACK, [SILVER, MICA_HALF, d, MICA_HALF, SILVER]) for d in SYM_D}


PDMS = 1.5e-6
ML_STACK = ["glass", "silver", "mica", "pdms", "tetradecane", "mica", "silver", "glass"]
ML_D = [
    0.0,
    2e-9,
    10e-9,
    30e-9,
    60e-9,
    100e-9,
    150e-9,
    200e-9,
    250e-9,
    300e-9,
    350e-9,
    400e-9,
    450e-9,
    500e-9,
]


@pytest.fixture(scope="module")
def multilayer_spectra():
    return {
        d: tmm_peaks(ML_STACK, [SILVER, MICA_HALF, PDMS, d, MICA_HALF, SILVER], 520e-9, 640e-9)
        for d in ML_D
    }


# ----------------------------------------------------------------------------- transfer matrix
@pytest.mark.parametrize(
    "films, side, medium, frac",
    [
        ((), "left", "water", 0.5),
        ((("pdms", 1.5e-6),), "left", "water", 0.5),
        ((("pdms", 0.8e-6), (1.7, 30e-9)), "right", "tetradecane", 0.3),
    ],
)
def test_transmission_equals_tmm(films, side, medium, frac):
    mi = MultilayerInterferometer(
        medium=medium, films=films, film_side=side, mica_fraction_left=frac
    )
    total = 4.1e-6
    lam = np.linspace(450e-9, 700e-9, 9)
    d = np.linspace(0, 300e-9, 9)
    ours = mi.transmission(lam, d, total)
    film_m = [m for m, _ in films]
    film_d = [t for _, t in films]
    for lam_i, d_i, t_i in zip(lam, d, ours):
        left = ["mica"] + (film_m if side == "left" else [])
        right = (film_m[::-1] if side == "right" else []) + ["mica"]
        left_d = [frac * total] + (film_d if side == "left" else [])
        right_d = (film_d[::-1] if side == "right" else []) + [(1 - frac) * total]
        ref = tmm_transmission(
            ["glass", "silver"] + left + [medium] + right + ["silver", "glass"],
            [SILVER] + left_d + [d_i] + right_d + [SILVER],
            lam_i,
        )
        assert abs(t_i - ref) < 1e-10


# ----------------------------------------------------------------------------- symmetric case
@pytest.mark.slow
def test_symmetric_against_tmm_within_half_nm(symmetric_spectra):
    sym = SymmetricInterferometer("water")
    contact = sym.fit_contact(symmetric_spectra[0.0])
    assert np.array_equal(np.diff(contact.orders), -np.ones(contact.orders.size - 1))
    assert np.max(np.abs(contact.residual)) < 0.01
    assert contact.mica_thickness == pytest.approx(2 * MICA_HALF, abs=1e-9)
    worst = 0.0
    for d, (orders, lam) in track(contact.wavelengths, contact.orders, symmetric_spectra).items():
        assert orders.size >= 5
        got = sym.thickness(lam, orders, contact).thickness
        worst = max(worst, np.max(np.abs(got - d)))
    assert worst < 0.5e-9


@pytest.mark.slow
def test_ideal_mirror_equation_orders_and_silver_phase(symmetric_spectra):
    """The textbook ideal-mirror fit gives the same integer orders and an optical mica
    thickness larger by the penetration into the silver (about 2 x 23 nm here)."""
    contact_ideal = SymmetricInterferometer("water", silver_thickness=None).fit_contact(
        symmetric_spectra[0.0]
    )
    contact = SymmetricInterferometer("water").fit_contact(symmetric_spectra[0.0])
    assert np.array_equal(contact.orders, contact_ideal.orders)
    assert 30e-9 < contact_ideal.mica_thickness - contact.mica_thickness < 70e-9
    eps = SymmetricInterferometer("water").mirror_phase(np.array([450e-9, 550e-9, 650e-9]))
    assert np.all((eps > 0.15) & (eps < 0.4)) and np.all(np.diff(eps) < 0)


@pytest.mark.slow
def test_parity_even_orders_have_the_node(symmetric_spectra):
    """Swapping the parity convention would miss the tmm fringes by many nanometres."""
    contact = contact_orders(symmetric_spectra[0.0])
    orders, lam = track(contact.wavelengths, contact.orders, symmetric_spectra)[100e-9]
    lam0 = contact.contact_wavelength(orders)
    right = israelachvili_thickness(lam, lam0, orders, "water", "mica")
    mu = refractive_index("water", lam).real
    mm = refractive_index("mica", lam).real
    mb = mm / mu
    x = orders * np.pi * (1 - mm * lam0 / (refractive_index("mica", lam0).real * lam))
    s = -((-1.0) ** orders)  # the other parity
    swapped = (
        lam
        / (2 * np.pi * mu)
        * (x + 2 * np.arctan(s * (1 - mb) * np.sin(x) / ((mb + 1) + s * (mb - 1) * np.cos(x))))
    )
    assert np.max(np.abs(right - 100e-9)) < 1e-9
    assert np.max(np.abs(swapped - 100e-9)) > 5e-9


# ----------------------------------------------------------------------------- multilayer
@pytest.mark.slow
def test_multilayer_with_pdms_film_against_tmm(multilayer_spectra):
    mi = MultilayerInterferometer(medium="tetradecane", films=(("pdms", PDMS),))
    contact = mi.fit_contact(multilayer_spectra[0.0])
    assert np.array_equal(np.diff(contact.orders), -np.ones(contact.orders.size - 1))
    assert contact.mica_thickness == pytest.approx(2 * MICA_HALF, abs=1e-9)
    assert np.max(np.abs(contact.residual)) < 0.01
    worst = 0.0
    for d, (orders, lam) in track(contact.wavelengths, contact.orders, multilayer_spectra).items():
        assert orders.size >= 4
        got = mi.thickness(lam, orders, contact)
        worst = max(worst, np.max(np.abs(got.thickness - d)))
        phi = mi.resonance_phase(lam, got.thickness, contact.mica_thickness)
        # referenced to each order's contact wavelength: Phi = 2 pi (n + delta_n), delta_n the
        # model's phase mismatch at lambda_n^0 (small here: the same optical constants)
        delta = mi.contact_phase_offset(orders, contact)
        assert np.max(np.abs(delta)) < 0.01
        assert np.allclose(phi, 2 * np.pi * (orders + delta), rtol=0, atol=1e-9)
    assert worst < 1e-9


@pytest.mark.slow
def test_multilayer_without_films_reproduces_symmetric(symmetric_spectra):
    sym = SymmetricInterferometer("water")
    mi = MultilayerInterferometer(medium="water")
    c_sym = sym.fit_contact(symmetric_spectra[0.0])
    c_mi = mi.fit_contact(symmetric_spectra[0.0])
    assert np.array_equal(c_sym.orders, c_mi.orders)
    assert c_mi.mica_thickness == pytest.approx(c_sym.mica_thickness, abs=1e-10)
    for d, (orders, lam) in track(c_sym.wavelengths, c_sym.orders, symmetric_spectra).items():
        a = sym.thickness(lam, orders, c_sym).thickness
        b = mi.thickness(lam, orders, c_mi).thickness
        assert np.max(np.abs(a - b)) < 0.05e-9
        assert np.max(np.abs(b - d)) < 0.05e-9


def test_transmission_peaks_sit_on_the_phase_condition():
    mi = MultilayerInterferometer(medium="water", films=(("pdms", 1.0e-6),))
    t, d = 3.8e-6, 120e-9
    grid = np.arange(480e-9, 700e-9, 0.05e-9)
    spec = mi.transmission(grid, d, t)
    idx = np.flatnonzero((spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:])) + 1
    assert idx.size > 5
    for k in idx:
        res = minimize_scalar(
            lambda x: -mi.transmission(x * 1e-9, d, t),
            bounds=(grid[k - 1] * 1e9, grid[k + 1] * 1e9),
            method="bounded",
            options={"xatol": 1e-10},
        )
        order = mi.resonance_phase(res.x * 1e-9, d, t) / (2 * np.pi)
        assert abs(order - np.round(order)) < 2e-3


@pytest.mark.slow
def test_resonance_phase_is_smooth_and_monotonic_in_d():
    mi = MultilayerInterferometer(medium="air", films=(("pdms", 1.5e-6),))  # strongest contrast
    lam = np.linspace(400e-9, 800e-9, 2001)[:, None]
    d = np.linspace(-50e-9, 2e-6, 411)[None, :]
    phi = mi.resonance_phase(lam, d, 4e-6)
    assert np.all(np.diff(phi, axis=1) > 0)
    assert np.max(np.abs(np.diff(phi, axis=0))) < 1.0  # no 2 pi jumps along lambda
    path = (
        4
        * np.pi
        * (
            refractive_index("mica", 550e-9).real * 4e-6
            + refractive_index("pdms", 550e-9).real * 1.5e-6
        )
        / 550e-9
    )
    eps = mi.resonance_phase(550e-9, 0.0, 4e-6) - path  # silver phase, ~2 x 0.75 rad
    assert 0.5 < eps < 2.5


# ----------------------------------------------------------------------------- Israelachvili
def ideal_resonance_residual(lam, d, t, mu_medium, mu_mica):
    """E at the right mirror of mirror | mica t/2 | medium d | mica t/2 | mirror, E = 0 at the left."""
    e, g = 0.0, 1.0  # (E, dE/dz / k0) just right of the left mirror
    for mu, thick in ((mu_mica, t / 2), (mu_medium, d), (mu_mica, t / 2)):
        ph = 2 * np.pi * mu * thick / lam
        e, g = e * np.cos(ph) + g * np.sin(ph) / mu, -e * mu * np.sin(ph) + g * np.cos(ph)
    return e


def resonance_track(order, t, d_values, mu_medium, mu_mica):
    """lambda_n(D) of the ideal-mirror cavity, followed continuously from contact."""
    mm = (
        (lambda lam: refractive_index(mu_mica, lam).real)
        if isinstance(mu_mica, str)
        else (lambda lam: mu_mica)
    )
    md = (
        (lambda lam: refractive_index(mu_medium, lam).real)
        if isinstance(mu_medium, str)
        else (lambda lam: mu_medium)
    )
    lam = brentq(lambda x: 2 * mm(x) * t - order * x, 360e-9, 890e-9, xtol=1e-20)
    out = []
    for d in d_values:

        def f(x):
            return ideal_resonance_residual(x, d, t, md(x), mm(x))

        lo, hi = lam - 0.2e-9, lam + 3e-9
        while np.sign(f(lo)) == np.sign(f(hi)):
            hi += 1e-9
        lam = brentq(f, lo, hi, xtol=1e-22, rtol=1e-15)
        out.append(lam)
    return np.array(out)


@pytest.mark.parametrize(
    "mu_medium, mu_mica, order, d_max",
    [
        (1.33, 1.60, 26, 2.0e-6),
        (1.33, 1.60, 27, 2.0e-6),
        ("water", "mica", 30, 1.2e-6),
        ("water", "mica", 31, 1.2e-6),
    ],
)
def test_israelachvili_branch_continuous_up_to_2um(mu_medium, mu_mica, order, d_max):
    t = 4e-6
    d = np.arange(0, d_max + 1e-12, 10e-9)
    lam = resonance_track(order, t, d, mu_medium, mu_mica)
    assert np.all(np.diff(lam) > 0)
    got = israelachvili_thickness(lam, lam[0], order, mu_medium, mu_mica)
    assert np.max(np.abs(got - d)) < 1e-12
    # the tangent form of the issue, with + for even and - for odd orders
    mu = refractive_index(mu_medium, lam).real
    mm = refractive_index(mu_mica, lam).real
    mb = mm / mu
    x = order * np.pi * (1 - mm * lam[0] / (refractive_index(mu_mica, lam[0]).real * lam))
    sign = 1.0 if order % 2 == 0 else -1.0
    rhs = 2 * mb * np.sin(x) / ((1 + mb**2) * np.cos(x) + sign * (mb**2 - 1))
    lhs = np.tan(2 * np.pi * mu * got / lam)
    ok = np.abs(rhs) < 1e3
    assert np.allclose(lhs[ok], rhs[ok], rtol=1e-8, atol=1e-8)


def test_slightly_negative_separation_is_not_a_branch_jump():
    lam0, n = 560e-9, 24
    for dl in (-1e-13, -1e-11, -1e-10):
        for order in (n, n + 1):
            d = israelachvili_thickness(lam0 + dl, lam0, order, "water", "mica")
            small = small_separation_thickness(lam0 + dl, lam0, order, "water", "mica")
            assert -2e-9 < d < 0
            assert d == pytest.approx(small, rel=1e-4)
    assert israelachvili_thickness(lam0, lam0, n, "water", "mica") == 0.0


@pytest.mark.parametrize("order", [24, 25])
def test_small_separation_limit_is_third_order(order):
    lam0 = 560e-9
    dl = np.array([0.05e-9, 0.1e-9, 0.2e-9, 0.4e-9])
    exact = israelachvili_thickness(lam0 + dl, lam0, order, "water", "mica")
    small = small_separation_thickness(lam0 + dl, lam0, order, "water", "mica")
    err = np.abs(exact - small)
    assert np.all(err < 1e-3 * exact)
    slope = np.polyfit(np.log(dl), np.log(err), 1)[0]
    assert 2.8 < slope < 3.2
    # the textbook forms without dispersion
    mu, mm = 1.333, 1.60
    small = small_separation_thickness(lam0 + dl, lam0, order, mu, mm)
    expect = order * dl / (2 * mm) if order % 2 == 0 else order * dl * mm / (2 * mu**2)
    assert np.allclose(small, expect, rtol=1e-12)


# ----------------------------------------------------------------------------- derivatives
@pytest.mark.slow
def test_dthickness_dwavelength_matches_finite_difference(symmetric_spectra):
    h = 1e-12
    sym = SymmetricInterferometer("water")
    contact = sym.fit_contact(symmetric_spectra[0.0])
    lam = contact.wavelengths + 10e-9
    for model, c in (
        (sym, contact),
        (
            SymmetricInterferometer("water", silver_thickness=None),
            contact_orders(symmetric_spectra[0.0]),
        ),
        (MultilayerInterferometer(medium="water", films=(("pdms", 1e-6),)), None),
    ):
        if c is None:
            c = ContactFit(
                orders=contact.orders,
                mica_thickness=3.2e-6,
                residual=contact.residual,
                wavelengths=contact.wavelengths,
            )
            orders = np.round(model.resonance_phase(lam, 0.0, 3.2e-6) / (2 * np.pi))
        else:
            orders = c.orders
        got = model.thickness(lam, orders, c)
        fd = (
            model.thickness(lam + h, orders, c).thickness
            - model.thickness(lam - h, orders, c).thickness
        ) / (2 * h)
        assert np.all(np.isfinite(got.dthickness_dwavelength))
        assert np.allclose(got.dthickness_dwavelength, fd, rtol=1e-5)


# ----------------------------------------------------------------------------- contact orders
def ideal_contact_wavelengths(t, orders, mica="mica"):
    return np.array(
        [
            brentq(
                lambda x: 2 * refractive_index(mica, x).real * t - n * x, 360e-9, 890e-9, xtol=1e-22
            )
            for n in orders
        ]
    )


def test_contact_orders_ideal_mirrors():
    t = 3.7e-6
    orders = np.arange(28, 20, -1)
    lam = ideal_contact_wavelengths(t, orders)
    perm = np.array([3, 0, 7, 1, 5, 2, 6, 4])
    fit = contact_orders(lam[perm])
    assert fit.orders.dtype.kind == "i"
    assert np.array_equal(fit.orders, orders[perm])
    assert np.array_equal(fit.wavelengths, lam[perm])
    assert abs(fit.mica_thickness - t) < 1e-9
    assert np.max(np.abs(fit.residual)) < 1e-6
    beta = contact_orders(ideal_contact_wavelengths(t, orders, "mica_beta"), mica="mica_beta")
    assert abs(beta.mica_thickness - t) < 1e-9


def test_contact_orders_reject_gaps_and_too_few():
    t = 3.7e-6
    lam = ideal_contact_wavelengths(t, [28, 27, 26, 24, 23])
    with pytest.raises(FringeError, match="consecutive"):
        contact_orders(lam)
    lam = ideal_contact_wavelengths(t, [28, 27, 26])
    with pytest.raises(FringeError, match="consecutive"):
        contact_orders(np.r_[lam, 0.5 * (lam[0] + lam[1])])  # a spurious peak
    with pytest.raises(FringeError, match="at least 2"):
        contact_orders(lam[:1])
    with pytest.raises(FringeError):
        contact_orders([lam[0], np.nan])
    with pytest.raises(FringeError, match="consecutive"):
        MultilayerInterferometer(medium="water").fit_contact(
            lam[[0, 2]].tolist() + [lam[2] + 60e-9]
        )


# ----------------------------------------------------------------------------- bad input
def test_bad_input():
    with pytest.raises(ConfigError, match="unobtainium"):
        SymmetricInterferometer("unobtainium")
    with pytest.raises(ConfigError):
        MultilayerInterferometer(medium="water", films=(("pdms",),))
    with pytest.raises(ConfigError):
        MultilayerInterferometer(medium="water", film_side="middle")
    t = 3.7e-6
    orders = np.arange(28, 22, -1)
    lam = ideal_contact_wavelengths(t, orders)
    sym = SymmetricInterferometer("water", silver_thickness=None)
    contact = sym.fit_contact(lam)
    out = sym.thickness(
        [lam[0] + 1e-9, lam[1] + 1e-9, np.nan, lam[2]], [orders[0], 99, orders[1], 27.5], contact
    )
    assert np.isfinite(out.thickness[0])
    assert np.all(np.isnan(out.thickness[1:])) and np.all(np.isnan(out.dthickness_dwavelength[1:]))
    with pytest.raises(ConfigError, match="nm"):
        sym.thickness([1200e-9], [orders[0]], contact)
    mi = MultilayerInterferometer(medium="water")
    lam = np.array(
        [
            brentq(
                lambda x: mi.resonance_phase(x, 0.0, t) - 2 * np.pi * n,
                360e-9,
                800e-9,
                xtol=1e-22,
                rtol=1e-15,
            )
            for n in orders
        ]
    )  # exact contact fringes of this model
    c = mi.fit_contact(lam)
    assert np.array_equal(c.orders, orders) and abs(c.mica_thickness - t) < 1e-12
    got = mi.thickness(
        [lam[0], lam[0], lam[0], lam[0], np.nan],
        [orders[0], orders[0] + 1, orders[0] + 40, orders[0] - 1, orders[0]],
        c,
    )
    assert abs(got.thickness[0]) < 1e-14  # contact
    assert 150e-9 < got.thickness[1] < 250e-9  # any integer order: one order up
    assert np.isnan(got.thickness[2])  # would need D > 5 um
    assert np.isnan(got.thickness[3])  # would need D < -50 nm
    assert np.isnan(got.thickness[4])
    with pytest.raises(ConfigError, match="354.2-821.1 nm"):
        mi.thickness([900e-9], [10], c)


def test_multilayer_thickness_speed():
    mi = MultilayerInterferometer(medium="water", films=(("pdms", 1.5e-6),))
    rng = np.random.default_rng(1)
    lam = rng.uniform(500e-9, 650e-9, (1024, 8))
    orders = np.round(mi.resonance_phase(lam, 100e-9, 4e-6) / (2 * np.pi))
    c = ContactFit(
        orders=np.unique(orders).astype(int),
        mica_thickness=4e-6,
        residual=np.zeros(np.unique(orders).size),
        wavelengths=np.zeros(np.unique(orders).size),
    )
    got = mi.thickness(lam, orders, c)  # (speed: benchmarks/, not a wall-clock assert)
    assert got.thickness.shape == lam.shape
    assert np.all(np.isfinite(got.thickness))
