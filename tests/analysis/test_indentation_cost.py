"""Cost counters and start of the indentation fit (no wall-clock figures: the CPU time per fit
is measured by ``benchmarks/indentation_speed.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.analysis import indentation as ind
from ehd_pipeline.analysis import stages as st
from ehd_pipeline.physics import contact_mechanics as cm

SPOT3 = "fmt-jpk-fd_spot3-0192.jpk-force"
SPHERE = {"radius": 10e-6, "poisson_ratio": 0.5}
CONE = {"half_angle": math.radians(25.0), "poisson_ratio": 0.5}


_PREPARED = {}


@pytest.fixture
def spot3(shared_afm):
    """spot3 after the default pipeline (prepared once per session)."""
    if SPOT3 not in _PREPARED:
        curve = ehd.load(shared_afm(SPOT3))[0]
        _PREPARED[SPOT3] = st.run_pipeline(curve, list(st.DEFAULT_PIPELINE))
    return _PREPARED[SPOT3]


@pytest.mark.parametrize(
    "model, values",
    [("hertz", SPHERE), ("sneddon_sphere", SPHERE), ("cone", CONE), ("pyramid", CONE)],
)
@pytest.mark.parametrize("weighting", ["effective_variance", "uniform"])
def test_lmfit_starts_at_its_optimum(spot3, model, values, weighting):
    """The start profile finds the fit's minimum: lmfit needs a few evaluations (a Jacobian
    and two or three steps), the profile's contact is within a standard error of the fit's."""
    fit = ind.fit_indentation(
        spot3, ind.IndentationSettings(model=model, weighting=weighting), values=values
    )
    assert fit.status == "ok"
    assert fit.report.nfev <= 20  # 37-66 when the profile's least squares lost E (< 0.3.x)
    # two grids coarse to fine (25 + up to 14 of 97 points each) and three bounded searches
    assert fit.nfev_profile <= 2 * 39 + 45
    z = fit.report.value("zero_offset")
    assert abs(fit.start["zero_offset"] - z) < fit.report.stderr("zero_offset")
    e = fit.youngs_modulus
    assert abs(fit.start["youngs_modulus"] - e) < 2 * fit.report.stderr("youngs_modulus")


def test_profile_least_squares_keeps_a_tiny_shape_column():
    """g [N/Pa] ~ 1e-13 of the offset column: the modulus is still resolved (lstsq's
    default cutoff took the unscaled column for rank deficiency and returned E ~ 0)."""
    rng = np.random.default_rng(1)
    depth = np.linspace(-1e-6, 100e-9, 1000)
    g = cm.hertz_paraboloid_force(depth, 1.0, 0.5, 10e-6)
    sigma = 1.5e-11
    y = 14e3 * g + 4e-11 + rng.normal(0.0, sigma, depth.size)
    w = np.full(depth.size, 1.0 / sigma)
    coef, chi = ind._linear(g, y, w)
    assert coef[0] == pytest.approx(14e3, rel=0.02)
    prof = ind._Profile("hertz", "half_space", {**SPHERE}, -depth, y, w)
    c1, chi1 = prof.coefficients(0.0)
    assert c1 == pytest.approx(coef, rel=1e-9) and chi1 == pytest.approx(chi, rel=1e-9)
    grid_coef, grid_chi = prof.coefficients(np.array([-2e-8, 0.0, 2e-8]))
    assert grid_coef[1] == pytest.approx(coef, rel=1e-9)
    assert grid_chi[1] == pytest.approx(chi, rel=1e-6)


def test_fixed_contact_fits(spot3):
    """The held contact gets a positive start modulus (the unscaled least squares gave
    ~1e-25 Pa, and the fit failed on inverted bounds)."""
    fit = ind.fit_indentation(
        spot3, ind.IndentationSettings(model="hertz", contact="fixed"), values=SPHERE
    )
    assert fit.status == "ok" and fit.youngs_modulus > 1e3


def test_sneddon_root_is_exact():
    """y tanh y = u to round-off over the depths of a fit and beyond (the Newton iteration
    of the sphere's contact radius)."""
    u = np.concatenate([[0.0], np.geomspace(1e-12, 1e3, 5000)])
    y, x = cm._sneddon_sphere_artanh(u)
    assert y[0] == 0 and x[0] == 0
    assert np.max(np.abs(y[1:] * np.tanh(y[1:]) - u[1:]) / u[1:]) < 4e-15
    assert np.max(np.abs(x - np.tanh(y))) < 4e-16
