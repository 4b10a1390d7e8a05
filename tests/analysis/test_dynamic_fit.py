"""Fits of E and slip to G', G'' against D: truth from the linear response on a 5x finer
grid (a converged reference, not the fit's own discretisation), noise coverage, names and
values validated, a physical bound reported as such."""

import numpy as np
import pytest

from ehd_pipeline.analysis.dynamic_fit import fit_dynamic_response, start_modulus
from ehd_pipeline.data import DynamicResponse
from ehd_pipeline.errors import ConfigError
from ehd_pipeline.solver.oscillation import crossover_distance, frequency_response
from ehd_pipeline.solver.scene import Scene

R, MU, F, E = 5e-3, 1e-3, 100.0, 1e6
DC = crossover_distance(R, MU, F, E, 0.5)


def truth(D, slip=5e-9, wall=None):
    wall = wall or {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5}
    sc = Scene.from_dict(
        {
            "probe": {"radius": R},
            "fluid": {"viscosity": MU, "slip_length": slip},
            "wall": wall,
            "drive": {"start_separation": 1e-6, "velocity": 1e-9, "stop": {"separation": 1e-8}},
        }
    )
    return frequency_response(sc, D, frequency=F, grid_points=600)


def data(D, G, rel, seed, **meta):
    rng = np.random.default_rng(seed)
    s = rel * np.abs(G)
    return DynamicResponse(
        distance=D,
        storage=G.real + s * rng.standard_normal(D.size),
        loss=G.imag + s * rng.standard_normal(D.size),
        frequency=F,
        storage_err=s,
        loss_err=s,
        metadata={"radius_of_curvature": R, "viscosity": MU, **meta},
    )


D20 = DC * np.logspace(-1, 1.5, 20)
T20 = truth(D20)


@pytest.mark.slow
def test_noise_free_recovery_and_start_value():
    resp = data(D20, T20.G, 1e-12, 0)
    assert start_modulus(resp, R, MU) == pytest.approx(E, rel=0.05)  # far-field law
    fit = fit_dynamic_response(resp, values={"youngs_modulus": 3e6})
    p = fit.report.params
    assert fit.report.success
    assert p["youngs_modulus"].value == pytest.approx(E, rel=1e-3)  # model grid error
    assert p["slip_length"].value == pytest.approx(5e-9, rel=5e-3)
    assert fit.crossover_distance == pytest.approx(DC, rel=1e-3)
    np.testing.assert_allclose(fit.rigid_loss, 6 * np.pi * MU * R**2 * 2 * np.pi * F / D20)


@pytest.mark.slow
def test_error_coverage_over_noise_draws():
    """20 draws, 3 % noise: ~68 % of |z| < 1 and >= 90 % < 2 for E and slip."""
    z = []
    for seed in range(20):
        fit = fit_dynamic_response(data(D20, T20.G, 0.03, seed + 1), grid_points=80)
        p = fit.report.params
        for name, true in (("youngs_modulus", E), ("slip_length", 5e-9)):
            if p[name].stderr is None:  # rests on the physical bound 0
                z.append(abs(p[name].value - true) / 5e-9 < 2 and 1.5 or 3.0)
                continue
            z.append(abs(p[name].value - true) / p[name].stderr)
    z = np.asarray(z)
    assert 0.55 <= np.mean(z < 1) <= 0.80, z
    assert np.mean(z < 2) >= 0.90, z


@pytest.mark.slow
def test_data_that_want_negative_slip_end_on_the_physical_bound_not_failed():
    """No-slip truth whose distances read 0.3 % long: the best slip would be negative."""
    D = DC * np.logspace(-1, 1, 12)
    resp = data(D, truth(D, slip=0.0).G, 1e-3, 0)
    resp = DynamicResponse(
        distance=resp.distance * 1.003,
        storage=resp.storage,
        loss=resp.loss,
        frequency=F,
        storage_err=resp.storage_err,
        loss_err=resp.loss_err,
        metadata=resp.metadata,
    )
    fit = fit_dynamic_response(resp)
    assert fit.report.status == "at_physical_bound" and fit.report.success, fit.report.message
    slip = fit.report.params["slip_length"]
    assert slip.value == 0.0 and slip.stderr is None and slip.at_bound == "physical_minimum"
    assert "physical limit" in fit.report.message
    assert fit.report.params["youngs_modulus"].value == pytest.approx(E, rel=0.02)


@pytest.mark.slow
def test_bonded_layer_modulus():
    H = 10e-6  # lateral scale sqrt(2 R D) = 5-16 H: resolved by the fit's grid
    wall = {"model": "layer", "youngs_modulus": E, "poisson_ratio": 0.4, "thickness": H}
    D = DC * np.logspace(-1, 1, 12)
    resp = data(D, truth(D, slip=0.0, wall=wall).G, 1e-9, 0, layer_thickness=H)
    fit = fit_dynamic_response(
        resp,
        wall="layer",
        poisson_ratio=0.4,
        free=["youngs_modulus"],
        values={"youngs_modulus": 3e5},
    )
    assert not fit.model.warnings
    assert fit.report.params["youngs_modulus"].value == pytest.approx(E, rel=2e-3)


def test_under_resolved_thin_incompressible_layer_says_so():
    H = 2e-7
    resp = data(D20, T20.G, 0.01, 0, layer_thickness=H)
    fit = fit_dynamic_response(resp, wall="layer", free=["youngs_modulus"])
    assert fit.model.warnings and "under-resolved" in fit.report.message


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"free": ["youngs_modulus", "slip_lenght"]}, "slip_lenght"),
        ({"values": {"viscosity": -1e-3}}, "viscosity"),
        ({"values": {"radius": float("nan")}}, "finite"),
        ({"free": ["layer_thickness"]}, "wall='layer'"),
        ({"wall": "plate"}, "wall must be"),
    ],
)
def test_bad_settings_are_refused_by_name(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        fit_dynamic_response(data(D20, T20.G, 0.01, 0), **kw)


def test_missing_radius_and_viscosity_named_at_once():
    resp = DynamicResponse(distance=D20, storage=T20.storage, loss=T20.loss, frequency=F)
    with pytest.raises(ConfigError, match="radius, viscosity"):
        fit_dynamic_response(resp)


@pytest.mark.slow
def test_record_is_self_describing(tmp_path):
    """The results record: roles, bounds and start of every parameter; the residual's
    definition with a sigma array whose squares-weighted sum is the chi-square."""
    from ehd_pipeline.analysis.dynamic_fit import to_record
    from ehd_pipeline.io.results import read_results, write_results

    fit = fit_dynamic_response(data(D20, T20.G, 0.03, 3), values={"youngs_modulus": 3e6})
    path = write_results(tmp_path / "d.h5", analyses=[to_record(fit)])
    rec = read_results(path).analyses["fit-dynamic"]
    E_ = rec.parameters["youngs_modulus"]
    assert E_.role == "fitted" and E_.init == 3e6 and E_.min < E_.value < E_.max
    r, s = rec.arrays["residual"], rec.arrays["sigma"]
    assert r.attributes["sign"] == "data - model" and s.unit == "N/m"
    data_ = np.concatenate([rec.arrays["storage"].values, rec.arrays["loss"].values])
    model = np.concatenate([rec.arrays["model_storage"].values, rec.arrays["model_loss"].values])
    np.testing.assert_allclose(r.values, (data_ - model) / s.values, rtol=1e-9, atol=1e-12)
    assert np.sum(r.values**2) == pytest.approx(rec.statistics["chisqr"], rel=1e-9)
