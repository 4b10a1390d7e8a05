"""Global multi-velocity fit: recovery with honest errors, components, cross-check, failures.

Synthetic curves come from :mod:`ehd_pipeline.analysis.synthetic` (the force balance
integrated with the physics module's formulas) with known parameters, drag, tilt and noise.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehd_pipeline.analysis import decouple as dc
from ehd_pipeline.analysis import stages as st
from ehd_pipeline.analysis import synthetic as syn
from ehd_pipeline.errors import FitError
from ehd_pipeline.physics import surface_forces as sf

SURFACE = syn.SurfaceParameters(
    hamaker_constant=1e-20, debye_length=10e-9, surface_potential_1=-0.04, surface_potential_2=-0.04
)
TRUTH = {
    "slip_length": 5e-9,
    "hamaker_constant": 1e-20,
    "debye_length": 10e-9,
    "surface_potential_1": -0.04,
}
DRAG = 2e-6
VELOCITIES = (2e-6, 5e-6, 10e-6)
CONTACT = 1e-5
PIPELINE = [
    "force",
    "split",
    {"stage": "baseline", "options": {"tilt": "common"}},
    "velocity",
    {"stage": "contact", "options": {"method": "manual", "position": CONTACT, "uncertainty": 1e-9}},
    "separation",
]
FIXED = {"viscosity": 1e-3, "surface_potential_2": -0.04, "zero_offset": 0.0}


def _curves(seed, velocities=VELOCITIES):
    return [
        st.run_pipeline(
            syn.drainage_curve(
                v,
                surface=SURFACE,
                noise=5e-12,
                drag_coefficient=DRAG,
                tilt=1e-5,
                slip_length=TRUTH["slip_length"],
                viscosity=1e-3,
                contact_height=CONTACT,
                seed=100 * seed + i,
            ),
            PIPELINE,
        )
        for i, v in enumerate(velocities)
    ]


@pytest.fixture(scope="module")
def fitted():
    curves = _curves(seed=1)
    return curves, dc.fit_global(curves, fixed=FIXED)


@pytest.mark.slow
def test_recovers_every_parameter_within_three_standard_errors(fitted):
    curves, r = fitted
    assert r.status == "ok", r.message
    assert r.success
    assert 0.8 < r.report.redchi < 1.25
    for name, true in TRUTH.items():
        p = r.params[name]
        assert p.stderr is not None and p.stderr > 0
        assert abs(p.value - true) < 3 * p.stderr, (name, p.value, p.stderr)
    for i in range(len(curves)):
        c = r.curve_params(i)["drag_coefficient"]
        assert abs(c.value - DRAG) < 3 * c.stderr
    # correlations are a proper correlation matrix
    corr = r.report.correlations
    np.testing.assert_allclose(np.diag(corr), 1.0)
    np.testing.assert_allclose(corr, corr.T)
    assert -1 <= r.report.correlation("debye_length", "surface_potential_1") <= 1


@pytest.mark.slow
def test_components_add_up_and_conservative_force_has_a_band(fitted):
    curves, r = fitted
    assert {(c.curve, c.segment) for c in r.curves} == {
        (i, s) for i in range(3) for s in ("approach", "retract")
    }
    for c in r.curves:
        np.testing.assert_allclose(
            c.hydrodynamic + c.drag + c.conservative + c.baseline, c.total, rtol=1e-12, atol=1e-22
        )
        np.testing.assert_allclose(c.force - c.total, c.residual)
        # signs: drainage repulsive on approach, attractive on retract; drag likewise
        sign = 1 if c.segment == "approach" else -1
        assert np.all(sign * c.hydrodynamic[c.separation < 1e-6] > 0)
        assert np.all(sign * c.drag > 0)
    fs = r.conservative
    p = {n: r.params[n].value for n in r.params}
    expected = sf.surface_force_sphere_plane(
        fs.separation - p["zero_offset"],
        p["radius"],
        hamaker=p["hamaker_constant"],
        debye_length=p["debye_length"],
        potentials=(p["surface_potential_1"], p["surface_potential_2"]),
    )
    np.testing.assert_allclose(fs.force, expected, rtol=1e-10)
    assert np.all(np.isfinite(fs.stderr)) and np.all(fs.stderr > 0)
    # the band covers the truth where the force is well measured
    true = syn.conservative_force(fs.separation, 10e-6, SURFACE)
    near = fs.separation < 60e-9
    assert np.all(np.abs(fs.force[near] - true[near]) < 4 * fs.stderr[near])


@pytest.mark.slow
def test_model_free_cross_check_agrees_with_the_fit(fitted):
    _, r = fitted
    cc = r.cross_check
    assert cc is not None and cc.ndof >= 10
    assert cc.agrees and cc.p_value > 1e-3, cc.message
    # the chosen pair has the smallest noise amplification: approach/retract of one curve
    assert cc.pair[0][0] == cc.pair[1][0]
    assert np.sign(cc.velocities[0]) != np.sign(cc.velocities[1])
    json.dumps(r.to_dict())


@pytest.mark.slow
def test_cross_check_and_chi_square_detect_wrong_models():
    curves = _curves(seed=2, velocities=(2e-6, 10e-6))
    pair = ((0, "approach"), (1, "approach"))
    right = dc.fit_global(curves, fixed=FIXED, check_pair=pair)
    assert right.cross_check.agrees, right.cross_check.message
    # a conservative force without the double layer: its F_s disagrees with the data's
    no_edl = dc.fit_global(
        curves, fixed={"viscosity": 1e-3, "zero_offset": 0.0}, conservative="vdw", check_pair=pair
    )
    assert not no_edl.cross_check.agrees, no_edl.cross_check.message
    assert "NOT consistent" in no_edl.cross_check.message
    # a wrong viscosity (drainage 30 % too small) shows in the chi-square
    wrong = dc.fit_global(curves, fixed=dict(FIXED, viscosity=0.7e-3), check=False)
    assert wrong.report.redchi > 2 * right.report.redchi


@pytest.mark.slow
def test_approach_only_drag_and_offset_are_not_identifiable():
    curves = _curves(seed=3, velocities=(2e-6, 10e-6))
    r = dc.fit_global(curves, fixed=FIXED, segments=("approach",), check=False)
    assert r.status == "singular_covariance" and not r.success
    assert "drag_coefficient" in r.message and "baseline_offset" in r.message
    assert r.params["hamaker_constant"].stderr is None
    assert np.all(np.isnan(r.conservative.stderr))


def test_needs_preprocessed_curves():
    raw = syn.drainage_curve(5e-6, noise=1e-12, seed=4)
    with pytest.raises(FitError, match="PreparedCurve"):
        dc.fit_global([raw], fixed=FIXED)
    partial = st.run_pipeline(raw, ["force", "split", "baseline"])
    with pytest.raises(FitError, match="velocity"):
        dc.fit_global([partial], fixed=FIXED)


@pytest.mark.slow
def test_standard_errors_are_honest_over_noise_draws():
    pulls = {n: [] for n in TRUTH}
    for seed in range(10, 16):
        r = dc.fit_global(_curves(seed), fixed=FIXED, check=False)
        assert r.status == "ok", r.message
        for n, true in TRUTH.items():
            p = r.params[n]
            pulls[n].append((p.value - true) / p.stderr)
    z = np.array(list(pulls.values()))
    # about 68 % within one standard error, 95 % within two (6 draws x 4 parameters).
    # Measured over 20 draws (seeds 10-29): rms pulls 0.84-1.08, 65-90 % within 1 sigma,
    # 95-100 % within 2 sigma, mean pulls within +-0.3.
    assert np.mean(np.abs(z) < 1) >= 0.5
    assert np.mean(np.abs(z) < 2) >= 0.85
    assert np.all(np.abs(z) < 3.5)
    assert np.sqrt(np.mean(z**2)) < 1.4


@pytest.mark.slow
def test_real_curve_the_model_cannot_describe_stops_at_the_default_cap(shared_afm):
    """The Asylum SiN curve (adhesion, a measured height whose sensor noise is 10x the
    deflection's): its tip scatter once made every point look like a jump (no point left
    to fit), and without a cap the fit of a model that does not describe it ran > 9 min."""
    import warnings

    import ehd_pipeline as ehd

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curve = ehd.load(shared_afm("fmt-igor-fd_SiN_FD_plot.ibw"))[0]
        prep = st.run_pipeline(
            curve, ["force", "split", "baseline", "velocity", "contact", "separation"]
        )
        r = dc.fit_global([prep], fixed={"radius": 5e-6, "viscosity": 1e-3})
    # the noise of the tip is its own: most of the 2016 points stay in the fit
    assert r.report.ndata > 1500
    assert r.status == "stopped_at_cap" and not r.success
    assert r.report.nfev == dc.default_max_nfev(r.report.nvarys) == 2000
    assert "not an optimum" in r.message
