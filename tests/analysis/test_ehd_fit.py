"""EHD model fits: synthetic data from the solver with known truth plus noise.

Data and fits use small grids (48 nodes, given explicitly: the fits' automatic numerics
would refine towards the continuum, away from these 48-node data) and loose tolerances;
each fit takes about a second. The synthetic data come from the solver itself (the
project's own generator), so these tests check the fitting machinery
(parameter recovery within standard errors, honest status, cost counters),
not the solver's accuracy (tests/solver does that).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

import ehd_pipeline as ehd
from ehd_pipeline.analysis import contact as ct
from ehd_pipeline.analysis import ehd_fit as ef
from ehd_pipeline.data import FilmProfiles
from ehd_pipeline.errors import FitError
from ehd_pipeline.solver.core import clear_influence_cache

# colloid probe
R_AFM, K_AFM, V_AFM, MU_AFM = 5e-6, 1.0, 1e-3, 1e-3
# SFA, the soft-layer example
R_SFA, K_SFA, V_SFA, MU_SFA, E_SFA, H_SFA, NU_SFA = 1.4e-2, 165.0, 137e-9, 0.194, 1e6, 40e-6, 0.49


def afm_scene(E, tau=None, wall="half_space", H=None):
    w = {"model": wall, "youngs_modulus": E, "poisson_ratio": 0.5}
    if tau:
        w["retardation_time"] = tau
    if H:
        w["thickness"] = H
    return ehd.Scene.from_dict(
        {
            "probe": {"radius": R_AFM},
            "fluid": {"viscosity": MU_AFM},
            "wall": w,
            "spring": {"stiffness": K_AFM},
            "drive": {"start_separation": 600e-9, "velocity": V_AFM, "stop": {"separation": 15e-9}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )


def afm_data(E, delta, noise, seed=0, n=150, tau=None):
    res = ehd.solve(afm_scene(E, tau))
    D = np.linspace(300e-9, 20e-9, n)
    # monotone cubic between the solver's steps, as the fits interpolate (linear
    # interpolation is 0.3-0.5 % off between the variable-order BDF's steps)
    F = PchipInterpolator(res.D[::-1], res.F[::-1])(D)
    rng = np.random.default_rng(seed)
    return D + delta, F + rng.normal(0.0, noise, n)


def within(value, truth, stderr, k=3.0):
    assert stderr is not None and stderr > 0
    assert abs(value - truth) <= k * stderr, (value, truth, stderr)


@pytest.fixture(scope="module")
def sfa_truth():
    """A soft layer approached at constant drive speed: the true run and sampled profiles."""
    Z0 = 4e-6  # far enough out for the start-from-rest transient to decay
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": R_SFA},
            "fluid": {"viscosity": MU_SFA},
            "wall": {
                "model": "layer",
                "youngs_modulus": E_SFA,
                "poisson_ratio": NU_SFA,
                "thickness": H_SFA,
            },
            "spring": {"stiffness": K_SFA},
            "drive": {"start_separation": Z0, "velocity": V_SFA, "stop": {"central_gap": 60e-9}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    assert res.success
    times = np.interp([400e-9, 250e-9, 150e-9, 100e-9, 80e-9, 65e-9], res.h0[::-1], res.t[::-1])
    r = np.linspace(0.0, 150e-6, 16)
    Ht = PchipInterpolator(res.t, res.h, axis=0)(times)
    h = np.array([np.interp(r, res.r, row) for row in Ht])
    rng = np.random.default_rng(1)
    noisy = h + rng.normal(0.0, 2e-9, h.shape)
    noisy[2, 5] = np.nan  # a fringe not resolved
    noisy[4, 0] = np.nan
    ts = np.linspace(0.0, res.t[-1], 50)
    series = {"time": ts, "motor_position": 1e-3 + (Z0 - V_SFA * ts)}  # arbitrary motor zero
    meta = {
        "radius_of_curvature": R_SFA,
        "spring_constant": K_SFA,
        "viscosity": MU_SFA,
        "layer_thickness": 30e-6,
        "coordinate": "radial",
    }
    fp = FilmProfiles(r, times, noisy, np.full(h.shape, 2e-9), series, meta)
    return {"profiles": fp, "res": res, "times": times, "r": r, "Z0": Z0}


# ----------------------------------------------------------------------------- AFM
@pytest.mark.slow
def test_afm_half_space_recovers_modulus_and_offset_with_matrix_built_once():
    noise = 5e-11
    D, F = afm_data(1e6, 2e-9, noise)
    D.setflags(write=False)
    F.setflags(write=False)
    before = (D.copy(), F.copy())
    clear_influence_cache()
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 2e6},
        max_nfev=60,
        grid_points=48,
    )
    assert out.status == "ok", out.message
    assert out.success
    within(out.value("youngs_modulus"), 1e6, out.stderr("youngs_modulus"))
    within(out.value("zero_offset"), 2e-9, out.stderr("zero_offset"))
    assert 0.5 < out.fit.redchi < 1.6
    # the half-space matrix is built once for the fit's grid and once for the
    # discretisation check's refined grid
    assert out.counters["influence_builds"] == 2 and out.counters["discretisation_solves"] == 1
    assert out.counters["solver_calls"] > 3
    # every other elastic solve reused it (the last call is the rigid prediction)
    assert out.counters["influence_hits"] == out.counters["solver_calls"] - 3
    assert out.counters["solver_calls"] <= out.nfev + 3 <= 63
    # the discretisation error is stated beside the standard error
    term = out.fit.uncertainty_terms["discretisation"]
    assert set(term) == {"youngs_modulus", "zero_offset"} and term["youngs_modulus"] > 0
    assert out.statistics["discretisation_error_youngs_modulus"] == term["youngs_modulus"]
    total = out.fit.total_uncertainty("youngs_modulus")
    assert total == pytest.approx(np.hypot(out.stderr("youngs_modulus"), term["youngs_modulus"]))
    # correlations under canonical names, rigid prediction above the soft one
    c = out.correlation("youngs_modulus", "zero_offset")
    assert -1 < c < 1 and out.fit.free == ("youngs_modulus", "zero_offset")
    model_f = out.arrays["model_force"][0]
    rigid_f = out.arrays["rigid_force"][0]
    assert rigid_f[-1] > 1.05 * model_f[-1]
    assert out.statistics["deformation_signal"] > 10
    assert np.array_equal(D, before[0]) and np.array_equal(F, before[1])
    rec = out.to_record("fit-ehd")
    assert rec.parameters["youngs_modulus"].unit == "Pa"


@pytest.mark.slow
def test_afm_stiff_wall_modulus_is_reported_unidentifiable():
    noise = 2e-10
    D, F = afm_data(1e10, 2e-9, noise, seed=3)
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1e7},
        max_nfev=40,
        grid_points=48,
    )
    assert not out.success
    assert out.status in ("unidentifiable", "at_bounds", "poorly_determined", "singular_covariance")
    assert "youngs_modulus" in out.message
    se = out.stderr("youngs_modulus")
    assert (
        out.params["youngs_modulus"].at_bound is not None
        or se is None
        or se > 0.5 * out.value("youngs_modulus")
    )
    assert out.statistics["deformation_signal"] < 10
    # the zero offset is still found (the rigid drainage fixes it)
    within(out.value("zero_offset"), 2e-9, out.stderr("zero_offset") or 1e-9, k=4)


@pytest.mark.slow
def test_afm_nfev_cap_is_honest():
    noise = 5e-11
    D, F = afm_data(1e6, 2e-9, noise)
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1e7},
        max_nfev=4,
        grid_points=48,
    )
    assert out.status == "stopped_at_cap"
    assert not out.success
    assert "max_nfev" in out.message and out.nfev == 4
    assert out.counters["solver_calls"] <= 4 + 2  # + best-fit and rigid runs


def test_afm_wall_time_cap_is_a_named_status():
    noise = 5e-11
    D, F = afm_data(1e6, 2e-9, noise)
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1e7},
        max_time=1e-6,
        grid_points=48,
    )
    assert out.status == "stopped_at_cap" and "max_time" in out.message
    assert out.nfev == 1
    e = out.params["youngs_modulus"]
    assert e.initial == pytest.approx(1e7) and e.vary and e.maximum > e.minimum > 0


def test_afm_fixed_modulus_fits_only_the_offset():
    noise = 5e-11
    D, F = afm_data(1e6, -3e-9, noise, seed=5)
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1e6},
        free=("zero_offset",),
        grid_points=48,
    )
    assert out.status == "ok", out.message
    assert out.params["youngs_modulus"].stderr is None and not out.params["youngs_modulus"].vary
    within(out.value("zero_offset"), -3e-9, out.stderr("zero_offset"))
    # no E free: no solve per zero-offset step (only the one physical parameter set)
    # the fit's solve, the rigid one, the discretisation check's
    assert out.counters["solver_calls"] == 3


def test_afm_bad_inputs_are_named():
    with pytest.raises(FitError, match="not parameters"):
        ef.fit_force_curve(
            [1e-8, 2e-8],
            [1e-9, 2e-9],
            radius=R_AFM,
            spring_constant=1.0,
            drive_velocity=1e-3,
            free=("hamaker_constant",),
        )
    with pytest.raises(FitError, match="data points"):
        ef.fit_force_curve(
            [1e-8, 2e-8], [1e-9, 2e-9], radius=R_AFM, spring_constant=1.0, drive_velocity=1e-3
        )
    # lubrication needs D << R: points beyond 0.1 R are not fitted
    far = np.linspace(0.6e-6, 2e-6, 20)
    with pytest.raises(FitError, match="separation <= 5e-07 m"):
        ef.fit_force_curve(far, 1e-10 / far, radius=R_AFM, spring_constant=1.0, drive_velocity=1e-3)


@pytest.mark.slow
def test_afm_kelvin_voigt_recovers_retardation_time():
    noise = 3e-11
    tau = 1e-4
    D, F = afm_data(1e6, 0.0, noise, seed=7, tau=tau)
    out = ef.fit_force_curve(
        D,
        F,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1.5e6, "retardation_time": 5e-5},
        free=("youngs_modulus", "retardation_time"),
        max_nfev=60,
        grid_points=48,
    )
    assert out.status in ("ok", "poorly_determined"), out.message
    within(out.value("youngs_modulus"), 1e6, out.stderr("youngs_modulus"))
    within(out.value("retardation_time"), tau, out.stderr("retardation_time"))


# ----------------------------------------------------------------------------- SFA
@pytest.mark.slow
def test_sfa_layer_recovers_modulus_and_thickness(sfa_truth):
    fp = sfa_truth["profiles"]
    clear_influence_cache()
    out = ef.fit_film_profiles(
        fp,
        wall="layer",
        poisson_ratio=NU_SFA,
        free=("youngs_modulus", "layer_thickness", "zero_offset"),
        values={"youngs_modulus": 1.5e6},
        max_nfev=60,
        grid_points=48,
    )
    assert out.kind == "film_profiles"
    assert out.status == "ok", out.message
    within(out.value("youngs_modulus"), E_SFA, out.stderr("youngs_modulus"))
    within(out.value("layer_thickness"), H_SFA, out.stderr("layer_thickness"))
    # the drive's zero: nominal Z(t0) = measured central thickness; true Z(t0) = Z0 - v t0
    t0 = sfa_truth["times"][0]
    true_offset = fp.h[0, 0] - (sfa_truth["Z0"] - V_SFA * t0)
    within(out.value("zero_offset"), true_offset, out.stderr("zero_offset"))
    # the start layer thickness came from the metadata (30 um), the drive from the series
    assert out.settings["drive"] == "velocity"
    assert out.settings["drive_velocity"] == pytest.approx(V_SFA, rel=1e-9)
    # a fit over H rebuilds the layer matrix per thickness tried (cached by H)
    assert 2 <= out.counters["influence_builds"] <= out.counters["solver_calls"]
    # arrays: model and rigid prediction at every measured position
    t = out.arrays["t"][0]
    mh, rh, h = out.arrays["model_h"][0], out.arrays["rigid_h"][0], out.arrays["h"][0]
    assert mh.shape == rh.shape == h.shape == (t.size, sfa_truth["r"].size)
    fin = np.isfinite(h)
    assert np.nanmax(np.abs(mh - h)[fin]) < 8e-9
    # the soft layer flattens: the rigid gap at the rim of the contact is smaller; the rigid
    # prediction is NaN only after its run reached the stop gap (trailing rows)
    ok = np.flatnonzero(np.isfinite(rh).all(axis=1))
    assert ok.size >= 2 and np.array_equal(ok, np.arange(ok.size))
    k = ok[-1]
    assert rh[k, 0] < mh[k, 0]
    r0 = out.arrays["rigid_h0"][0]
    assert np.array_equal(np.flatnonzero(np.isfinite(r0)), ok)
    assert r0[k] < out.arrays["model_h0"][0][k]
    assert np.isnan(out.arrays["residual"][0][2, 5])
    # the model's dimple: the minimum gap moves off the axis at the end of the run
    assert out.arrays["model_dimpled"][0].shape == t.shape
    assert out.statistics["deformation_signal"] > 10


@pytest.mark.slow
def test_sfa_fit_record_round_trips_through_the_results_file(sfa_truth, tmp_path):
    from ehd_pipeline.io.results import read_results, write_results

    fp = sfa_truth["profiles"]
    out = _half_space_sfa_fit(fp)
    rec = out.to_record("fit-ehd", measurements=(0,))
    write_results(tmp_path / "r.h5", measurements=[fp], analyses=[rec])
    back = read_results(tmp_path / "r.h5").analyses["fit-ehd"]
    assert back.parameters["youngs_modulus"].value == pytest.approx(out.value("youngs_modulus"))
    assert back.parameters["youngs_modulus"].stderr == pytest.approx(out.stderr("youngs_modulus"))
    assert back.arrays["model_h"].unit == "m"
    assert np.allclose(back.arrays["rigid_h"].values, out.arrays["rigid_h"][0], equal_nan=True)
    assert back.status == ("success" if out.success else out.status)


@pytest.mark.slow
def test_sfa_measured_two_speed_drive_runs_as_a_table():
    """A motor series with a change of speed (not linear): the solver's table drive."""
    E, Z0, t1 = 5e6, 2.0e-6, 8.0
    v1, v2 = 100e-9, 40e-9
    tab_t = [0.0, t1, 30.0]
    tab_z = [Z0, Z0 - v1 * t1, Z0 - v1 * t1 - v2 * (30.0 - t1)]
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": 1e-2},
            "fluid": {"viscosity": 0.05},
            "wall": {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5},
            "spring": {"stiffness": 200.0},
            "drive": {"table": {"time": tab_t, "position": tab_z}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    assert res.success, res.message
    times = np.linspace(4.0, 29.0, 6)
    r = np.linspace(0.0, 40e-6, 11)
    Ht = PchipInterpolator(res.t, res.h, axis=0)(times)
    h = np.array([np.interp(r, res.r, row) for row in Ht])
    h = h + np.random.default_rng(4).normal(0.0, 1e-9, h.shape)
    ts = np.linspace(0.0, 30.0, 61)
    motor = -np.interp(ts, tab_t, tab_z)  # motor_sign = -1: increases on approach
    fp = FilmProfiles(
        r,
        times,
        h,
        None,
        {"time": ts, "motor_position": motor},
        {"radius_of_curvature": 1e-2, "spring_constant": 200.0, "viscosity": 0.05},
    )
    clear_influence_cache()
    out = ef.fit_film_profiles(
        fp, motor_sign=-1, values={"youngs_modulus": 6e6}, max_nfev=40, grid_points=48
    )
    assert out.settings["drive"] == "table"
    # the zero offset moves the drive, yet the grid (and the matrix) stays the same
    assert out.counters["influence_builds"] == 2 < out.counters["solver_calls"]  # + refined
    assert out.settings["sigma"] == "nominal"
    assert out.status == "ok", out.message
    within(out.value("youngs_modulus"), E, out.stderr("youngs_modulus"))


def _half_space_sfa_fit(fp, **kw):
    return ef.fit_film_profiles(
        fp,
        wall="half_space",
        poisson_ratio=NU_SFA,
        free=("youngs_modulus", "zero_offset"),
        values={"youngs_modulus": 2e6},
        max_nfev=40,
        **kw,
        grid_points=48,
    )


@pytest.mark.slow
def test_sfa_lateral_coordinate_uses_abs_x(sfa_truth):
    fp = sfa_truth["profiles"]
    r = fp.r
    # the slit through the centre: signed positions, mirrored profile
    x = np.concatenate([-r[:0:-1], r])
    h = np.concatenate([fp.h[:, :0:-1], fp.h], axis=1)
    he = np.concatenate([fp.h_err[:, :0:-1], fp.h_err], axis=1)
    lateral = FilmProfiles(
        x, fp.t, h, he, fp.series, {**dict(fp.metadata), "coordinate": "lateral"}
    )
    fit_r = _half_space_sfa_fit(fp)
    fit_x = _half_space_sfa_fit(lateral)
    assert fit_x.settings["coordinate"] == "lateral"
    assert np.all(fit_x.arrays["r"][0] >= 0)
    assert fit_x.fit.ndata == 2 * fit_r.fit.ndata - np.count_nonzero(np.isfinite(fp.h[:, 0]))
    se = fit_r.stderr("youngs_modulus")
    assert abs(fit_x.value("youngs_modulus") - fit_r.value("youngs_modulus")) < se
    # signed positions without the coordinate are refused
    unmarked = FilmProfiles(
        x, fp.t, h, he, fp.series, {k: v for k, v in fp.metadata.items() if k != "coordinate"}
    )
    with pytest.raises(FitError, match="lateral"):
        _half_space_sfa_fit(unmarked)


@pytest.mark.slow
def test_sfa_constant_velocity_setting_matches_the_series(sfa_truth):
    fp = sfa_truth["profiles"]
    no_series = FilmProfiles(fp.r, fp.t, fp.h, fp.h_err, {}, fp.metadata)
    with pytest.raises(FitError, match="drive_velocity"):
        _half_space_sfa_fit(no_series)
    a = _half_space_sfa_fit(fp)
    b = _half_space_sfa_fit(no_series, drive_velocity=V_SFA)
    assert b.value("youngs_modulus") == pytest.approx(a.value("youngs_modulus"), rel=1e-6)


# ----------------------------------------------------------------------------- contact point
def soft_wall_contact_input(E, v, x0=2e-6, noise=2e-12, k=0.5, seed=0):
    """A dynamic approach on a soft half-space (solver data): tip = D + x0, so the
    undeformed wall is at tip position x0."""
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": R_AFM},
            "fluid": {"viscosity": MU_AFM},
            "wall": {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5},
            "spring": {"stiffness": k},
            "drive": {"start_separation": 1e-6, "velocity": v, "stop": {"central_gap": 5e-9}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    t = np.linspace(0.0, res.t[-1], 1500)
    F = np.interp(t, res.t, res.F) + np.random.default_rng(seed).normal(0.0, noise, t.size)
    Z = np.interp(t, res.t, res.Z)
    return ct.ContactInput(
        height=Z + x0,
        force=F,
        tip_position=Z + x0 + F / k,
        time=t,
        noise=noise,
        spring_constant=k,
        probe_radius=R_AFM,
        source="synthetic soft wall",
    )


@pytest.mark.slow
def test_ehd_contact_corrects_the_apparent_contact_on_a_soft_wall():
    E, x0 = 5e4, 2e-6
    data = soft_wall_contact_input(E, 50e-6, x0=x0)
    apparent = ct.find_contact(data, "constant_compliance")
    # the hard-wall extrapolation is tens of nm off on this soft wall ...
    assert abs(apparent.position - x0) > 5 * apparent.uncertainty
    assert abs(apparent.position - x0) > 20e-9
    est = ct.find_contact(
        data, "ehd", {"youngs_modulus": E, "youngs_modulus_stderr": 0.1 * E, "viscosity": MU_AFM}
    )
    # ... the EHD correction puts it back on the undeformed wall
    assert est.method == "ehd"
    assert abs(est.position - x0) < 3 * est.uncertainty
    assert abs(est.position - x0) < 2e-9
    assert est.uncertainty >= apparent.uncertainty
    d = est.details
    assert d["apparent_method"] == "constant_compliance" and d["stop_reached"] == "force"
    assert d["shift"] == pytest.approx(
        d["model_central_deformation"] - d["model_central_gap"], rel=1e-9, abs=1e-15
    )
    assert d["shift_uncertainty_from_modulus"] > 0
    # the closed-film limit shifts by the deformation alone (further out)
    closed = ct.find_contact(
        data, "ehd", {"youngs_modulus": E, "viscosity": MU_AFM, "shift": "deformation"}
    )
    assert closed.position - apparent.position == pytest.approx(
        closed.details["model_central_deformation"]
    )
    assert closed.position > est.position


@pytest.mark.slow
def test_ehd_contact_stiffer_wall_smaller_correction():
    data = soft_wall_contact_input(5e4, 50e-6)
    shifts = [
        ct.find_contact(
            data, "ehd", {"youngs_modulus": E, "viscosity": MU_AFM, "shift": "deformation"}
        ).details["shift"]
        for E in (5e4, 5e5, 1e10)
    ]
    assert shifts[0] > shifts[1] > shifts[2] >= 0
    assert shifts[2] < 1e-3 * shifts[0]


def test_force_curve_data_from_a_prepared_curve():
    from ehd_pipeline.analysis import stages as st
    from ehd_pipeline.analysis import synthetic as syn

    curve = syn.drainage_curve(
        20e-6,
        radius=5e-6,
        viscosity=1e-3,
        spring_constant=0.5,
        z_far=1e-6,
        z_near=5e-9,
        n_points=600,
        noise=2e-12,
        seed=1,
        contact_height=1e-5,
    )
    pipe = [
        "force",
        "split",
        "baseline",
        "velocity",
        {
            "stage": "contact",
            "options": {"method": "manual", "position": 1e-5, "uncertainty": 1e-9},
        },
        "separation",
    ]
    prep = st.run_pipeline(curve, pipe)
    d = ef.force_curve_data(prep, fit_range=(10e-9, 300e-9))
    assert d.separation.size == d.force.size > 20
    assert np.all((d.separation >= 10e-9) & (d.separation <= 300e-9))
    assert d.drive_velocity == pytest.approx(20e-6, rel=1e-6)
    assert d.spring_constant == 0.5 and d.radius == 5e-6
    assert d.sigma == pytest.approx(2e-12, rel=0.3)
    # the approach only: the separation decreases in time
    assert np.all(np.diff(d.separation) < 0)


def test_afm_misfit_with_given_noise_is_a_poor_fit():
    noise = 5e-11
    D, F = afm_data(1e6, 0.0, noise, seed=9)
    out = ef.fit_force_curve(
        D,
        F + 20 * noise,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=V_AFM,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 1e6},
        free=("zero_offset",),
        grid_points=48,
    )
    assert out.status == "poor_fit" and not out.success
    assert "reduced chi-square" in out.message


@pytest.mark.slow
def test_afm_ehd_fit_on_a_real_quasi_static_curve_is_honest(shared_afm):
    """A slow indentation curve (JPK, 0.04 N/m): no measurable EHD deformation."""
    from ehd_pipeline.analysis import stages as st

    curve = ehd.load(shared_afm("fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    prep = st.run_pipeline(curve, list(st.DEFAULT_PIPELINE))
    d = ef.force_curve_data(prep, fit_range=(5e-9, 1e-6))
    out = ef.fit_force_curve(
        d.separation,
        d.force,
        radius=d.radius or 5e-6,
        spring_constant=d.spring_constant,
        drive_velocity=d.drive_velocity,
        viscosity=1e-3,
        sigma=d.sigma,
        grid_points=48,
    )
    # an indentation of a gel is not EHD drainage: either the deformation is not measurable,
    # or (the zero offset may pass the smallest separation, as on a soft wall) the best fit
    # presses into the wall until the model's gap closes before the data end, or it ends on
    # the zero offset's bound with a reduced chi-square that says the model misfits (with
    # the consensus contact's frame); never a success
    assert out.status in ("unidentifiable", "solver_failed", "at_bounds") and not out.success
    if out.status == "unidentifiable":
        assert out.statistics["deformation_signal"] < 1
    elif out.status == "solver_failed":
        assert "does not cover the closest data" in out.message
    else:
        assert "zero_offset" in out.message and "poor_fit" not in out.message
        assert out.fit.redchi > 3 and "does not describe these data" in out.message
    assert out.counters["influence_builds"] <= 2  # the fit's grid, the refined check's
    assert np.all(np.isfinite(out.arrays["model_force"][0]))


@pytest.mark.slow
def test_sfa_kelvin_voigt_half_space_recovers_modulus_and_retardation_time():
    E, tau, Z0, v = 3e6, 3.0, 3e-6, 50e-9
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": 1e-2},
            "fluid": {"viscosity": 0.05},
            "wall": {
                "model": "half_space",
                "youngs_modulus": E,
                "poisson_ratio": 0.5,
                "retardation_time": tau,
            },
            "spring": {"stiffness": 200.0},
            "drive": {"start_separation": Z0, "velocity": v, "stop": {"central_gap": 40e-9}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    times = np.interp([300e-9, 200e-9, 120e-9, 80e-9, 60e-9, 45e-9], res.h0[::-1], res.t[::-1])
    r = np.linspace(0.0, 60e-6, 13)
    Ht = PchipInterpolator(res.t, res.h, axis=0)(times)
    h = np.array([np.interp(r, res.r, row) for row in Ht])
    h = h + np.random.default_rng(2).normal(0.0, 1e-9, h.shape)
    fp = FilmProfiles(
        r,
        times,
        h,
        np.full(h.shape, 1e-9),
        {},
        {"radius_of_curvature": 1e-2, "spring_constant": 200.0, "viscosity": 0.05},
    )
    out = ef.fit_film_profiles(
        fp,
        drive_velocity=v,
        free=("youngs_modulus", "retardation_time", "zero_offset"),
        values={"youngs_modulus": 5e6, "retardation_time": 1.0},
        max_nfev=60,
        grid_points=48,
    )
    assert out.status == "ok", out.message
    within(out.value("youngs_modulus"), E, out.stderr("youngs_modulus"))
    within(out.value("retardation_time"), tau, out.stderr("retardation_time"))
    assert out.settings["log_space"] == ["youngs_modulus", "retardation_time"]


# ----------------------------------------------------------------------------- global AFM fit
SPEEDS = (0.3e-3, 1e-3, 3e-3)


def multi_speed_curves(E, delta, noise, seed=0, n=120, offsets=(0.0, 0.0, 0.0)):
    """Approaches at several speeds from the solver, one common zero shifted by delta,
    optional constant force errors per curve (a baseline taken where the drainage force
    is not yet zero)."""
    rng = np.random.default_rng(seed)
    out = []
    for v, off in zip(SPEEDS, offsets):
        res = ehd.solve(afm_scene(E).replace(**{"drive.velocity": v}))
        D = np.linspace(300e-9, 20e-9, n)
        F = PchipInterpolator(res.D[::-1], res.F[::-1])(D) + off + rng.normal(0.0, noise, n)
        out.append(ef.ForceCurveData(D + delta, F, noise, K_AFM, v, R_AFM, f"v={v:g}"))
    return out


@pytest.mark.slow
def test_afm_single_curve_modulus_offset_degeneracy_is_reported_honestly():
    # slow curve, small deformation: E and the zero trade off on one curve
    noise = 5e-11
    c = multi_speed_curves(1e6, 2e-9, noise, seed=5)[0]
    out = ef.fit_force_curve(
        c.separation,
        c.force,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=c.drive_velocity,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 3e6},
        max_nfev=60,
        grid_points=48,
    )
    corr = out.correlation("youngs_modulus", "zero_offset")
    assert abs(corr) > 0.9, corr  # the degeneracy is visible in the report
    se = out.stderr("youngs_modulus")
    if out.status == "ok":  # then its error bar must cover the truth
        within(out.value("youngs_modulus"), 1e6, se)
    else:
        assert out.status in (
            "unidentifiable",
            "poorly_determined",
            "at_bounds",
            "singular_covariance",
        ), out.message
        assert "youngs_modulus" in out.message


@pytest.mark.slow
def test_afm_global_multi_speed_fit_recovers_modulus_and_shared_zero():
    noise = 5e-11
    offsets = (-2e-11, 3e-11, -6e-11)
    curves = multi_speed_curves(1e6, 2e-9, noise, seed=6, offsets=offsets)
    clear_influence_cache()
    out = ef.fit_force_curves_global(
        curves,
        radius=R_AFM,
        viscosity=MU_AFM,
        values={"youngs_modulus": 3e6},
        baseline_offset=True,
        max_nfev=80,
        grid_points=48,
    )
    assert out.status == "ok", out.message
    within(out.value("youngs_modulus"), 1e6, out.stderr("youngs_modulus"))
    within(out.value("zero_offset"), 2e-9, out.stderr("zero_offset"))
    for i, off in enumerate(offsets):
        within(out.value(f"baseline_offset__{i}"), off, out.stderr(f"baseline_offset__{i}"))
    # one grid for all curves and trial moduli: the matrix is built once (and once more
    # for the discretisation check's refined grid)
    assert out.counters["influence_builds"] == 2
    assert 0.5 < out.fit.redchi < 1.6
    ci = out.arrays["curve_index"][0]
    assert sorted(set(ci.astype(int))) == [0, 1, 2]
    assert out.arrays["model_force"][0].shape == ci.shape
    for i in range(3):
        assert out.arrays[f"model_central_deformation_{i}"][0].size > 10
    # the deformation (force deficit against the rigid wall) grows with the speed
    mf, rf = out.arrays["model_force"][0], out.arrays["rigid_force"][0]
    deficit = [np.max((rf - mf)[ci == i]) / np.max(rf[ci == i]) for i in range(3)]
    assert deficit[0] < deficit[1] < deficit[2]
    # per-curve offsets: one parameter per curve, named zero_offset__<i>
    per = ef.fit_force_curves_global(
        curves,
        radius=R_AFM,
        viscosity=MU_AFM,
        values={"youngs_modulus": 3e6},
        zero_offset="per_curve",
        max_nfev=60,
        grid_points=48,
    )
    assert {f"zero_offset__{i}" for i in range(3)} <= set(per.params)
    rec = per.to_record("fit-ehd")
    assert rec.parameters["zero_offset__1"].unit == "m"


@pytest.mark.slow
def test_afm_single_curve_baseline_offset_is_fitted():
    noise = 5e-11
    c = multi_speed_curves(1e6, 2e-9, noise, seed=7, offsets=(0.0, 0.0, -5e-11))[2]
    out = ef.fit_force_curve(
        c.separation,
        c.force,
        radius=R_AFM,
        spring_constant=K_AFM,
        drive_velocity=c.drive_velocity,
        viscosity=MU_AFM,
        sigma=noise,
        values={"youngs_modulus": 3e6},
        free=("youngs_modulus", "zero_offset", "baseline_offset"),
        grid_points=48,
    )
    assert out.status == "ok", out.message
    within(out.value("baseline_offset"), -5e-11, out.stderr("baseline_offset"))
    within(out.value("youngs_modulus"), 1e6, out.stderr("youngs_modulus"))
    assert out.params["baseline_offset"].unit == "N"


@pytest.mark.slow
def test_afm_soft_wall_undeformed_separation_goes_negative_and_modulus_is_recovered():
    """The issue's soft wall: 200 kPa half-space, R 10 um, k 0.5 N/m, water, 20 and 100 um/s,
    10 pN noise; truth from a 96-node run at rtol 1e-6, the fit on 32 nodes. The closest
    points have a negative undeformed separation (the zero offset exceeds the smallest
    separation), which a bound below the smallest separation forbade (E came out 25 % high).
    E is within 2 of its total uncertainty (statistical and discretisation in quadrature)."""
    R, K, MU, E = 10e-6, 0.5, 8.9e-4, 200e3
    rng = np.random.default_rng(4)
    runs = {}
    for v in (20e-6, 100e-6):
        runs[v] = ehd.solve(
            ehd.Scene.from_dict(
                {
                    "probe": {"radius": R},
                    "fluid": {"viscosity": MU},
                    "wall": {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5},
                    "spring": {"stiffness": K},
                    "drive": {
                        "start_separation": 2e-6,
                        "velocity": v,
                        "stop": {"force": 8e-9, "central_gap": 2e-9},
                    },
                    "numerics": {
                        "grid_points": 96,
                        "rtol": 1e-6,
                        "save_profiles": False,
                        "error_estimate": False,
                    },
                }
            )
        )
    ref = float(runs[20e-6].D[-1])  # < 0: pressed into the wall at 8 nN
    assert ref < -10e-9 and runs[20e-6].h0[-1] > 0
    curves = []
    for v, r in runs.items():
        D, F = ef._monotone_approach(np.asarray(r.D), np.asarray(r.F))
        Dq = np.linspace(D[-1] + 0.5e-9, 0.6e-6, 250)
        Fq = PchipInterpolator(D[::-1], F[::-1])(Dq)
        curves.append(
            ef.ForceCurveData(
                Dq - ref + 1e-9, Fq + rng.normal(0, 10e-12, Dq.size), 10e-12, K, v, R, f"v{v}"
            )
        )
    out = ef.fit_force_curves_global(
        curves,
        radius=R,
        viscosity=MU,
        grid_points=32,
        values={"youngs_modulus": 1e6},
        baseline_offset=True,
        max_nfev=80,
    )
    assert out.success, out.message
    d_min = min(float(c.separation.min()) for c in curves)
    assert out.value("zero_offset") > d_min  # undeformed separation < 0 at the closest
    within(out.value("zero_offset"), 1e-9 - ref, out.stderr("zero_offset"), k=4.0)
    total = out.fit.total_uncertainty("youngs_modulus")
    assert "discretisation" in out.fit.uncertainty_terms
    assert abs(out.value("youngs_modulus") - E) <= 2.0 * total, (out.value("youngs_modulus"), total)
