"""Contact-point methods: synthetic curves with known contact (tilt + noise), and every real file."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.analysis import contact as ct
from ehd_pipeline.analysis import stages as st
from ehd_pipeline.analysis import synthetic as syn
from ehd_pipeline.errors import ConfigError, ContactWarning, FitError

PRE = ["force", "split", "baseline"]


def _contact(curve, method, **options):
    return st.run_pipeline(
        curve, PRE + [{"stage": "contact", "options": {"method": method, **options}}]
    )


def test_ehd_method_is_registered_and_needs_the_modulus():
    # registered by ehd_pipeline.analysis.ehd_fit (tested in test_ehd_fit.py)
    assert "ehd" not in ct.RESERVED_METHODS
    assert set(ct.available_methods()) >= {
        "constant_compliance",
        "baseline_deviation",
        "drainage_fit",
        "manual",
        "ehd",
    }
    prep = st.run_pipeline(syn.contact_curve(seed=0), PRE)
    with pytest.raises(ConfigError, match="youngs_modulus"):
        ct.find_contact(st.contact_input(prep), "ehd")


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "tilt, drift, drag", [(0.0, 0.0, "keep"), (3e-4, 0.0, "keep"), (3e-4, 2e-10, "subtract")]
)
def test_constant_compliance_on_tilted_noisy_hard_wall(seed, tilt, drift, drag):
    # (a time drift shifts the retract offset like a drag would: with drift, subtract it)
    true = 2e-6
    curve = syn.contact_curve(
        tilt=tilt, noise=10e-12, drift=drift, offset=-1e-9, contact_height=true, seed=seed
    )
    prep = st.run_pipeline(
        curve,
        [
            "force",
            "split",
            {"stage": "baseline", "options": {"drag": drag}},
            {"stage": "contact", "options": {"method": "constant_compliance"}},
        ],
    )
    est = prep.contact
    assert est.uncertainty > 0
    # stated tolerance: within 3 uncertainties, and the uncertainty stays below 1 nm here
    assert abs(est.position - true) < 3 * est.uncertainty
    assert est.uncertainty < 1e-9
    assert est.details["compliance_ratio"] == pytest.approx(1.0, rel=0.02)


@pytest.mark.parametrize("seed", [0, 1])
def test_baseline_deviation_on_tilted_noisy_hard_wall(seed):
    true = 2e-6
    curve = syn.contact_curve(tilt=3e-4, noise=10e-12, contact_height=true, seed=seed)
    est = _contact(curve, "baseline_deviation").contact
    # the onset of a measurable force: within 5 sampling steps outside the contact
    step = est.details["sampling_step"]
    assert est.uncertainty >= step > 0
    assert -2 * step < est.position - true < 5 * est.details["noise"] / 0.05 + 5 * step


def test_a_long_range_repulsion_is_not_taken_for_the_contact():
    # a double-layer repulsion (Debye length 20 nm) rises slowly before the hard wall: the
    # local tilted baseline follows it, so the onset methods find the wall, not the tail
    surf = syn.SurfaceParameters(
        debye_length=20e-9, surface_potential_1=-0.08, surface_potential_2=-0.08
    )
    curve = syn.contact_curve(surface=surf, noise=5e-12, contact_height=2e-6, seed=3)
    prep = st.run_pipeline(curve, PRE)
    data = st.contact_input(prep)
    far = data.force[data.tip_position > 2e-6 + 20e-9]
    assert far.max() > 20 * data.noise  # the tail is far above the noise
    for method in ("baseline_deviation", "onset_fit", "constant_compliance", "consensus"):
        est = ct.find_contact(data, method)
        assert abs(est.position - 2e-6) < 3 * est.uncertainty + 1e-9, method
        assert est.uncertainty < 10e-9, method


def test_drainage_fit_recovers_the_zero_of_separation():
    true = 1e-5
    curve = syn.drainage_curve(
        10e-6, noise=5e-12, z_near=30e-9, contact_height=true, viscosity=1e-3, seed=4, tilt=1e-5
    )
    prep = st.run_pipeline(
        curve,
        [
            "force",
            "split",
            {"stage": "baseline", "options": {"tilt": "common"}},
            "velocity",
            {"stage": "contact", "options": {"method": "drainage_fit", "viscosity": 1e-3}},
        ],
    )
    est = prep.contact
    assert est.method == "drainage_fit"
    assert 0 < est.uncertainty < 5e-9
    assert abs(est.position - true) < 3 * est.uncertainty + 1e-9


def test_contact_methods_name_their_failure():
    flat = syn.contact_curve(z_near=50e-9, seed=5)  # never touches
    with pytest.raises(FitError, match="no contact region"):
        _contact(flat, "constant_compliance")
    with pytest.raises(FitError, match="never departs"):
        _contact(flat, "baseline_deviation")
    with pytest.raises(FitError, match="velocity"):
        prep = st.run_pipeline(flat, PRE)
        ct.find_contact(st.contact_input(prep), "drainage_fit", {"radius": 1e-5})


def test_stable_under_resampling():
    from ehd_pipeline.data import ForceCurve

    curve = syn.contact_curve(tilt=1e-4, noise=10e-12, seed=6, n_points=4000)
    half = ForceCurve({k: v[::2] for k, v in curve.columns.items()}, curve.metadata)
    for method in ("constant_compliance", "baseline_deviation", "onset_fit", "consensus"):
        a = _contact(curve, method).contact
        b = _contact(half, method).contact
        assert abs(a.position - b.position) < 2 * np.hypot(a.uncertainty, b.uncertainty)


# ----------------------------------------------------------------------------- real files
#: name -> (load overrides, has a contact region). Overrides supply what the file lacks.
REAL = {
    "fmt-jpk-fd_spot3-0192.jpk-force": ({}, True),
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map": ({}, True),
    "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data": ({}, False),
    "fmt-jpk-fd_single-modified_2023.jpk-force": ({"spring_constant": 0.05}, False),
    "fmt-igor-fd_SiN_FD_plot.ibw": ({}, True),
    # force already in N; k (not in the file) only sets the deflection: a stiff lever assumed
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": (
        {"spring_constant": 40.0, "rate": 1000.0},
        True,
    ),
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": (
        {"spring_constant": 0.1, "sensitivity": 50e-9, "rate": 1000.0},
        True,
    ),
    "fmt-hdf5-fd_version_0.13.3.h5": ({}, True),
    "fmt-tab-fd_version_0.13.3.tab": ({}, True),
    "20200904_Egel4-Z1.0_00025.spm": ({}, True),
    # the remaining real files with a contact (Chiaro: test_consensus_on_the_chiaro_curve)
    "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force": ({}, True),
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map": ({}, True),
    "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series": ({}, True),
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force": ({}, True),
    "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force": ({}, True),
    "fmt-jpk-sr_cell1-0008.jpk-force": ({}, True),
}


def _check_real_estimate(prep, est):
    a = prep.approach
    tip = prep.tip_position[a]
    force = prep.force[a] - prep.baseline.kept_offset("approach")
    assert est.uncertainty > 0 and np.isfinite(est.position)
    assert tip.min() <= est.position <= tip.max()
    # between the far-field baseline region and the maximum force
    imax = int(np.argmax(force))
    far_edge = prep.baseline.fits["approach"].region[0]
    h = prep.height[a]
    assert h[est.index] <= far_edge
    assert est.index <= imax
    # beyond the estimate (towards the maximum) the force has left the baseline
    scatter = prep.baseline.scatter("approach")
    assert force[imax] > 10 * scatter
    assert np.mean(force[est.index : imax + 1]) > 3 * scatter


#: files added to REAL later: their tests take 0.3-0.8 s each, so they run in the slow tier
SLOW_REAL = {
    "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force",
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map",
    "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series",
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force",
    "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force",
    "fmt-jpk-sr_cell1-0008.jpk-force",
}


def _real_params(names):
    return [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_REAL else n for n in names]


@pytest.mark.parametrize("name", _real_params(sorted(REAL)))
def test_contact_on_real_files(shared_afm, name):
    overrides, has_contact = REAL[name]
    curves = ehd.load(shared_afm(name), **overrides)
    for curve in curves:
        if has_contact:
            for method in ("constant_compliance", "baseline_deviation", "onset_fit", "consensus"):
                prep = _contact(curve, method)
                _check_real_estimate(prep, prep.contact)
        else:
            # documented: no force rises 10 x above the baseline scatter on these approaches;
            # no method may return a point (e.g. the last one) as a contact
            for method in ("constant_compliance", "onset_fit", "consensus"):
                with pytest.raises(FitError, match="no contact region"):
                    _contact(curve, method)
            with pytest.raises(FitError, match="never departs|no confirmed contact"):
                _contact(curve, "baseline_deviation")


def test_reserved_methods_are_refused_until_registered(monkeypatch):
    monkeypatch.setitem(ct.RESERVED_METHODS, "future", "not implemented yet (test)")
    assert "future" not in ct.available_methods()
    prep = st.run_pipeline(syn.contact_curve(seed=0), PRE)
    with pytest.raises(ConfigError, match="'future' is not available: not implemented"):
        ct.find_contact(st.contact_input(prep), "future")
    with pytest.raises(ConfigError, match="not available"):
        st.validate_pipeline(PRE + [{"stage": "contact", "options": {"method": "future"}}])


@pytest.mark.parametrize("name", _real_params(sorted(n for n, (_, c) in REAL.items() if c)))
def test_real_contacts_are_stable_under_resampling(shared_afm, name):
    from ehd_pipeline.data import ForceCurve

    overrides, _ = REAL[name]
    curve = ehd.load(shared_afm(name), **overrides)[0]
    half = ForceCurve({k: v[::2] for k, v in curve.columns.items()}, curve.metadata)
    for method in ("constant_compliance", "baseline_deviation", "onset_fit", "consensus"):
        a = _contact(curve, method).contact
        b = _contact(half, method).contact
        assert abs(a.position - b.position) < 3 * np.hypot(a.uncertainty, b.uncertainty), method


def test_consensus_on_the_chiaro_curve(shared_afm):
    curve = ehd.load(shared_afm("fmt-chiaro-txt_AEBP1_Indentation_002.zip"))[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactWarning)
        prep = _contact(curve, "consensus")
    est = prep.contact
    tip = prep.tip_position[prep.approach]
    assert tip.min() <= est.position <= tip.max()
    # the gradual onset of this cell curve: the definitions spread over ~2.6 um and the
    # consensus uncertainty covers every usable one, and the contact the Chiaro software chose
    usable = set(est.details["positions"]) - set(est.details["excluded"])
    assert {"onset_fit", "baseline_deviation"} <= usable
    for name in usable:
        assert abs(est.details["positions"][name] - est.position) <= est.uncertainty
    assert est.details["method_spread"] > 0.3e-6
    instrument = curve.metadata["extra"]["instrument contact tip position"]
    assert abs(est.position - instrument) <= est.uncertainty


def test_consensus_on_repeated_heights(shared_afm):
    # the Chiaro's indentation depth taken as a height (what the loader once did) is 0 for
    # 11 503 points: the onset profile's normal equations were singular at some joints and a
    # raw numpy LinAlgError escaped. Rebuilt from the curve: -Indentation = min(0, tip - c)
    curve = ehd.load(shared_afm("fmt-chiaro-txt_AEBP1_Indentation_002.zip"))[0]
    c = curve.metadata["extra"]["instrument contact tip position"]
    flat = curve.replace_columns(height_measured=np.minimum(0.0, curve.tip_position() - c))
    assert flat.height_measured.size - np.unique(flat.height_measured).size > 10_000
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactWarning)
        prep = _contact(flat, "consensus")
    tip = prep.tip_position[prep.approach]
    assert tip.min() <= prep.contact.position <= tip.max()


# ----------------------------------------------------------------------------- trust
def test_consensus_on_a_hard_wall_agrees_and_stays_tight():
    curve = syn.contact_curve(tilt=3e-4, noise=10e-12, contact_height=2e-6, seed=7)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ContactWarning)  # nothing to doubt here
        est = _contact(curve, "consensus").contact
    assert est.flags == ()
    assert set(est.details["positions"]) == {
        "onset_fit",
        "baseline_deviation",
        "constant_compliance",
    }
    # a hard wall: the compliance line is the contact; the onset methods are listed
    assert est.details["chosen"] == "constant_compliance"
    assert set(est.details["excluded"]) == {"onset_fit", "baseline_deviation"}
    assert abs(est.position - 2e-6) < 3 * est.uncertainty
    assert est.uncertainty < 3e-9
    # without long-range forces the onsets agree with the wall within their uncertainties
    for m, pos in est.details["positions"].items():
        u = est.details["uncertainties"][m]
        assert abs(pos - 2e-6) < 3 * u + 1e-9, m


def test_consensus_options_are_checked_before_running():
    for opts, msg in (
        ({"methods": "onset_fit,frechet"}, "unknown: frechet"),
        ({"methods": "onset_fit", "prefer": "baseline_deviation"}, "not in 'methods'"),
    ):
        with pytest.raises(ConfigError, match=msg):
            st.validate_pipeline(
                PRE + [{"stage": "contact", "options": {"method": "consensus", **opts}}]
            )


def _prepared(shared_afm, name, index=0, **overrides):
    curve = ehd.load(shared_afm(name), **overrides)[index]
    prep = st.run_pipeline(curve, PRE)
    return st.contact_input(prep)


def _consensus(data):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ContactWarning)
        est = ct.find_contact(data, "consensus")
    return est, [w for w in caught if issubclass(w.category, ContactWarning)]


#: Published contact points (indices into the approach) of nanite's methods on the files it
#: ships (AFM-analysis/nanite tests, commit 77636dd): test_poc.py for spot3 (six methods),
#: test_preproc.py for the tilted-baseline files (piecewise line + polynomial fit; the
#: slope-corrected baseline ends there).
NANITE_POC = {
    "fmt-jpk-fd_spot3-0192.jpk-force": {
        "gradient_zero_crossing": 1895,
        "fit_constant_line": 1919,
        "fit_constant_polynomial": 1898,
        "fit_line_polynomial": 1899,
        "frechet_direct_path": 1903,
        "deviation_from_baseline": 1908,
    },
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force": {
        "fit_line_polynomial": 15602
    },
    "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force": {
        "fit_line_polynomial": 3201
    },
}


@pytest.mark.parametrize("name", sorted(NANITE_POC))
def test_contact_uncertainty_covers_nanite_methods(shared_afm, name):
    data = _prepared(shared_afm, name)
    est, _ = _consensus(data)
    for method, index in NANITE_POC[name].items():
        # the tip position at nanite's contact index lies within 2 of our uncertainties
        off = abs(data.tip_position[index] - est.position)
        assert off <= 2 * est.uncertainty, (method, off, est.uncertainty)
    # and the uncertainty covers the spread of our own definitions
    for pos in est.details["positions"].values() if not est.details["excluded"] else ():
        assert abs(pos - est.position) <= est.uncertainty * (1 + 1e-12)
    for m, pos in est.details["positions"].items():
        if m not in est.details["excluded"]:
            assert abs(pos - est.position) <= est.uncertainty * (1 + 1e-12), m


def test_spot3_onset_methods_land_among_nanite_methods(shared_afm):
    name = "fmt-jpk-fd_spot3-0192.jpk-force"
    data = _prepared(shared_afm, name)
    lo, hi = min(NANITE_POC[name].values()), max(NANITE_POC[name].values())
    for method in ("onset_fit", "baseline_deviation"):
        est = ct.find_contact(data, method)
        assert lo - 3 <= est.index <= hi + 3, method
    # nanite's deviation_from_baseline (2 x the maximum baseline excursion) gives 1908
    bd = ct.find_contact(data, "baseline_deviation")
    assert abs(bd.index - 1908) <= 3


def test_shifted_baseline_file_flags_disagreeing_definitions(shared_afm):
    # the onset joint and the first 5-sigma departure differ by ~100 nm on this soft sample,
    # far beyond either's own uncertainty: the consensus says so and covers it
    data = _prepared(
        shared_afm, "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force"
    )
    est, caught = _consensus(data)
    assert "methods_disagree" in est.flags and caught
    pos = est.details["positions"]
    assert abs(pos["onset_fit"] - pos["baseline_deviation"]) > 50e-9
    assert est.uncertainty >= abs(pos["onset_fit"] - pos["baseline_deviation"])
    assert "disagree beyond their uncertainties" in str(caught[0].message)


@pytest.mark.parametrize(
    "name, index",
    [
        ("20200904_Egel4-Z1.0_00025.spm", 0),
        ("fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force", 0),
        ("fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force", 0),
        ("fmt-jpk-fd_map1d_2016-11-07.jpk-force-map", 0),
    ],
)
def test_soft_samples_constant_compliance_is_flagged_not_trusted(shared_afm, name, index):
    data = _prepared(shared_afm, name, index)
    with pytest.warns(ContactWarning, match="compliant"):
        cc = ct.find_contact(data, "constant_compliance")
    assert "not_hard_wall" in cc.flags and cc.details["compliance_ratio"] < 0.8
    est, _ = _consensus(data)
    assert "constant_compliance" in est.details["excluded"]
    # the hard-wall extrapolation lies deeper (smaller tip position) than the onset, by
    # more than its own stated uncertainty: that is why it is excluded
    assert est.position - cc.position > cc.uncertainty
    # model-free check of the onset: the force rises at least 3 x more steeply (against the
    # base height) between 2 and 6 uncertainties inside the consensus contact than between
    # 2 and 6 uncertainties outside it
    u, tip = est.uncertainty, data.tip_position
    slopes = []
    for lo, hi in ((2, 6), (-6, -2)):
        m = (tip >= est.position + lo * u) & (tip <= est.position + hi * u)
        m &= np.arange(tip.size) <= int(np.argmax(data.force))
        assert np.count_nonzero(m) >= 5
        slopes.append(-np.polyfit(data.height[m], data.force[m], 1)[0])
    assert slopes[1] > 3 * max(slopes[0], 0.0) and slopes[1] > 0


def test_slow_pre_contact_rise_is_not_the_contact(shared_afm):
    # Bruker force volume on a gel: the force creeps up over ~1 um before the steep contact
    data = _prepared(shared_afm, "20200903_Egel2.0_00023.spm")
    of = ct.find_contact(data, "onset_fit")
    bd = ct.find_contact(data, "baseline_deviation")
    far = data.force[: data.force.size // 4]
    before = data.force[max(of.index - 20, 0) : of.index]
    assert np.mean(before) - np.mean(far) > 5 * data.noise  # a real rise before contact
    # the deviation onset is not fired early on it (within 3 uncertainties of the joint)
    assert bd.position - of.position < 3 * np.hypot(bd.uncertainty, of.uncertainty)
