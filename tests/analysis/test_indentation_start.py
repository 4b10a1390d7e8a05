"""The start profile of the indentation fit: the linear solve at a trial contact must not
drop the modulus column when it is tiny next to the offset's (a 20 nm tip on a gel)."""

from __future__ import annotations

import warnings

import numpy as np

from ehd_pipeline.analysis import indentation as ind


def test_linear_solve_keeps_a_tiny_shape_column():
    # Hertz paraboloid of a 20 nm tip, 1 Pa: g ~ 1e-14 N at 400 nm; weights 1 / (5 pN)
    R, nu = 20e-9, 0.5
    depth = np.linspace(-1e-6, 4e-7, 1024)
    g = 4 / 3 * np.sqrt(R) / (1 - nu**2) * np.clip(depth, 0, None) ** 1.5
    E, b = 8e4, 4e-11
    y = E * g + b
    w = np.full(depth.size, 1 / 5e-12)
    coef, chi2 = ind._linear(g, y, w)
    assert np.isclose(coef[0], E, rtol=1e-9)
    assert np.isclose(coef[-1], b, rtol=1e-9)
    assert chi2 < 1e-12


def test_the_bruker_gel_force_volume_fits_with_a_20_nm_tip(shared_afm):
    """Curve 0 of the Bruker force volume with the header's 20 nm tip radius: the start
    profile found E ~ 1e-27 Pa at every contact (lstsq dropped the shape column) and the fit
    raised a FitError on its bounds. nanite 4.2.1 fits E = 81.5 kPa with the contact at a
    tip position of 0.386 um on the same curve (tests/data/peers/bruker_peers.json)."""
    import ehd_pipeline
    from ehd_pipeline.analysis.stages import run_pipeline

    curve = ehd_pipeline.load(str(shared_afm("20200903_Egel2.0_00023.spm")))[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prep = run_pipeline(curve)
    fit = ind.fit_indentation(prep, values={"radius": 20e-9, "poisson_ratio": 0.5})
    assert fit.status == "ok", fit.report.message
    assert 70e3 < fit.youngs_modulus < 95e3
    assert 0.36e-6 < fit.contact_position < 0.42e-6
