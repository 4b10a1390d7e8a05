"""The lmfit model registry: canonical names, units, defaults; evaluation; honest fit status."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ehd_pipeline.analysis import models as md
from ehd_pipeline.errors import ConfigError, FitError
from ehd_pipeline.physics import hydrodynamics as hyd
from ehd_pipeline.physics import surface_forces as sf

D = np.geomspace(1e-9, 1e-6, 50)
INPUTS = {
    "separation": D,
    "velocity": np.full(D.size, -5e-6),
    "piezo_velocity": np.full(D.size, -5e-6),
}
ISSUE_NAMES = {
    "hamaker_constant": "J",
    "debye_length": "m",
    "surface_potential_1": "V",
    "surface_potential_2": "V",
    "surface_charge_1": "C/m^2",
    "surface_charge_2": "C/m^2",
    "slip_length": "m",
    "drag_coefficient": "N s/m",
    "zero_offset": "m",
    "viscosity": "Pa s",
}


def _option_sets(component):
    choices = []
    for opt in component.options:
        choices.append([(opt.name, c) for c in (opt.choices or (opt.default,))])
    for combo in itertools.product(*choices):
        yield dict(combo)


def _cases():
    for name, comp in md.MODELS.items():
        if comp.standalone:  # fitted by its own module, never summed (test below)
            continue
        for opts in _option_sets(comp):
            if (
                name in ("edl", "dlvo")
                and opts["charge"] == "charge"
                and opts["model"] != "constant_charge"
            ):
                continue
            if (
                name in ("edl", "dlvo")
                and opts["charge"] == "product"
                and opts["model"] != "linear_superposition"
            ):
                continue
            yield name, opts


def test_canonical_names_and_units_of_the_issue():
    for name, unit in ISSUE_NAMES.items():
        assert md.PARAMETERS[name].unit == unit


@pytest.mark.parametrize("name, opts", list(_cases()), ids=lambda x: str(x))
def test_every_registered_model_has_canonical_parameters_and_finite_defaults(name, opts):
    model = md.ForceModel([name], {name: opts})
    for p in model.param_names:
        spec = md.PARAMETERS[p]
        assert spec.unit is not None and spec.scale > 0
        assert spec.minimum < spec.maximum
        if spec.default is not None:
            assert spec.minimum <= spec.default <= spec.maximum
    # only the geometry (radius, half angle, sample thickness) and, of an indentation
    # model, the modulus have no default (a silent default would be wrong)
    needs = [p for p in model.param_names if md.PARAMETERS[p].default is None]
    no_default = {"radius", "youngs_modulus", "half_angle", "sample_thickness"}
    assert set(needs) <= no_default
    if "youngs_modulus" in needs:
        assert md.MODELS[name].kind == "indentation"
    given = {"radius": 5e-6, "youngs_modulus": 1e4, "half_angle": 0.3, "sample_thickness": 5e-6}
    values = model.defaults(**{n: given[n] for n in needs})
    out = model.evaluate(INPUTS, values)
    assert out.shape == D.shape and np.all(np.isfinite(out))
    # every parameter gets an lmfit parameter (scaled), free ones within bounds
    params = model.make_params(values)
    assert set(params) == set(model.param_names)


def test_the_ehd_solver_is_a_standalone_registered_model():
    comp = md.MODELS["ehd"]
    assert comp.standalone and comp.function is None and md.standalone_model("ehd") is comp
    assert md.standalone_model("drainage+dlvo") is None
    names = comp.all_parameters()
    assert set(names) == {
        "youngs_modulus",
        "layer_thickness",
        "retardation_time",
        "zero_offset",
        "viscosity",
        "baseline_offset",
        "baseline_slope",
    }
    assert all(n in md.PARAMETERS for n in names)
    assert "layer_thickness" not in comp.parameters(wall="half_space", baseline_offset=False)
    # it does not combine with force components, and says which module fits it
    for bad in (lambda: md.ForceModel("ehd"), lambda: md.standalone_model("ehd+vdw")):
        with pytest.raises(ConfigError, match="model of its own.*ehd_fit"):
            bad()
    # its settings: one dataclass, checked on construction, naming the setting
    s = comp.settings(grid_points=32, values={"youngs_modulus": 2e5})
    assert s.grid_points == 32 and s.values["youngs_modulus"] == 2e5
    for kw, word in (
        ({"wall": "rigid"}, "wall"),
        ({"grid_points": 2.5}, "grid_points"),
        ({"rtol": 0.0}, "rtol"),
        ({"viscosity": -1e-3}, "viscosity"),
    ):
        with pytest.raises(ConfigError, match=word):
            comp.settings(**kw)
    with pytest.raises(ConfigError, match="unknown setting.*grid_pionts"):
        s.with_options(grid_pionts=3)


def test_missing_parameters_and_inputs_are_named_at_once():
    model = md.ForceModel("drainage+dlvo")
    with pytest.raises(FitError) as exc:
        model.evaluate({"separation": D}, {"radius": 1e-5})
    msg = str(exc.value)
    for name in (
        "viscosity",
        "slip_length",
        "hamaker_constant",
        "debye_length",
        "surface_potential_1",
        "surface_potential_2",
        "zero_offset",
        "velocity",
    ):
        assert name in msg
    with pytest.raises(FitError, match="radius"):
        model.make_params()


def test_inputs_are_not_mutated():
    model = md.ForceModel("drainage+drag+dlvo+baseline")
    inputs = {k: v.copy() for k, v in INPUTS.items()}
    values = model.defaults(radius=1e-5, zero_offset=2e-10)
    frozen = dict(values)
    model.evaluate(inputs, values)
    for k in INPUTS:
        np.testing.assert_array_equal(inputs[k], INPUTS[k])
    assert values == frozen


def test_components_are_the_physics_module_formulas():
    R, mu, b = 7e-6, 1.1e-3, 3e-9
    model = md.ForceModel(
        "drainage+drag+dlvo+baseline",
        {"dlvo": {"model": "linear_superposition"}, "drainage": {"walls": "one"}},
    )
    v = model.defaults(
        radius=R,
        viscosity=mu,
        slip_length=b,
        drag_coefficient=2e-6,
        hamaker_constant=2e-20,
        debye_length=5e-9,
        surface_potential_1=-0.03,
        surface_potential_2=-0.06,
        baseline_offset=1e-12,
        zero_offset=1e-9,
    )
    parts = model.evaluate(INPUTS, v, by_component=True)
    Dc = D - 1e-9
    Dc = np.maximum(Dc, md.MIN_SEPARATION)
    np.testing.assert_allclose(
        parts["drainage"], hyd.taylor_force(Dc, R, mu, 5e-6) * hyd.slip_factor(Dc, b, "one")
    )
    np.testing.assert_allclose(parts["drag"], 2e-6 * 5e-6)
    np.testing.assert_allclose(
        parts["dlvo"],
        sf.vdw_force_sphere_plane(Dc, R, 2e-20)
        + sf.edl_force_sphere_plane(Dc, R, 5e-9, -0.03, -0.06, model="linear_superposition"),
    )
    np.testing.assert_allclose(parts["total"], sum(parts[c] for c in model.components))
    # approach (dD/dt < 0) is repulsive, retract attractive
    assert np.all(parts["drainage"] > 0)
    retr = dict(INPUTS, velocity=-INPUTS["velocity"])
    assert np.all(model.evaluate(retr, v, by_component=True)["drainage"] < 0)


def test_debye_length_from_ionic_strength():
    model = md.ForceModel(["edl"], {"edl": {"debye": "ionic_strength"}})
    assert "ionic_strength" in model.param_names and "debye_length" not in model.param_names
    free = md.ForceModel(["edl"])
    lam = sf.debye_length(10.0)
    a = model.evaluate({"separation": D}, model.defaults(radius=1e-5, ionic_strength=10.0))
    b = free.evaluate({"separation": D}, free.defaults(radius=1e-5, debye_length=lam))
    np.testing.assert_allclose(a, b)


@pytest.mark.parametrize(
    "spec, match",
    [
        ("nope", "unknown model component"),
        ("dlvo+vdw", "overlap"),
        ("drag+drag", "twice"),
        ("", "at least one"),
    ],
)
def test_bad_model_specs(spec, match):
    with pytest.raises(ConfigError, match=match):
        md.ForceModel(spec)


def test_fit_recovers_vdw_and_reports_singular_covariance_honestly():
    rng = np.random.default_rng(0)
    model = md.ForceModel("vdw")
    R, A = 5e-6, 2e-20
    sep = np.geomspace(3e-9, 50e-9, 200)
    truth = sf.vdw_force_sphere_plane(sep, R, A)
    sigma = 2e-12
    data = truth + rng.normal(0, sigma, sep.size)
    ok = model.fit(data, {"separation": sep}, fixed={"radius": R, "zero_offset": 0.0}, sigma=sigma)
    assert ok.status == "ok" and ok.success
    assert abs(ok.value("hamaker_constant") - A) < 3 * ok.stderr("hamaker_constant")
    # only A*R is identifiable: radius and Hamaker constant free together
    bad = model.fit(
        data,
        {"separation": sep},
        fixed={"zero_offset": 0.0},
        values={"radius": R},
        free=("radius",),
        sigma=sigma,
    )
    assert bad.status == "singular_covariance" and not bad.success
    assert "radius" in bad.message and "hamaker_constant" in bad.message
    assert bad.stderr("hamaker_constant") is None


def test_fit_reports_parameters_at_bounds():
    model = md.ForceModel("vdw")
    sep = np.geomspace(3e-9, 50e-9, 100)
    data = sf.vdw_force_sphere_plane(sep, 5e-6, 2e-20)
    rep = model.fit(
        data + 1e-13 * np.sin(np.arange(sep.size)),
        {"separation": sep},
        fixed={"radius": 5e-6, "zero_offset": 0.0},
        bounds={"hamaker_constant": (0.0, 1e-20)},
        sigma=1e-12,
    )
    assert rep.status == "at_bounds" and not rep.success
    assert rep.params["hamaker_constant"].at_bound == "maximum"
    assert "hamaker_constant" in rep.message


def test_fit_reports_no_convergence():
    model = md.ForceModel("dlvo")
    sep = np.geomspace(3e-9, 80e-9, 200)
    data = sf.surface_force_sphere_plane(
        sep, 5e-6, hamaker=1e-20, debye_length=8e-9, potentials=(-0.03, -0.04)
    )
    rep = model.fit(
        data,
        {"separation": sep},
        fixed={"radius": 5e-6, "zero_offset": 0.0},
        sigma=1e-12,
        max_nfev=3,
    )
    assert rep.status == "stopped_at_cap" and not rep.success
    assert "before convergence" in rep.message


def test_potential_product_is_the_low_potential_closed_form():
    """Weak overlap, |psi| << 4kT/e: F = 4 pi eps R kappa psi1 psi2 exp(-kappa D) (closed form,
    not the module's formula), whatever the split of the product between the surfaces."""
    from scipy.constants import epsilon_0 as VACUUM_PERMITTIVITY

    model = md.ForceModel(["edl"], {"edl": {"model": "linear_superposition", "charge": "product"}})
    assert "surface_potential_product" in model.param_names
    assert "surface_potential_1" not in model.param_names
    lam, R, eps = 10e-9, 5e-6, 78.5
    for psi1, psi2 in ((-2e-3, -3e-3), (4e-3, -1.5e-3)):
        vals = model.defaults(
            radius=R,
            debye_length=lam,
            relative_permittivity=eps,
            surface_potential_product=psi1 * psi2,
        )
        got = model.evaluate({"separation": D}, vals)
        want = 4 * np.pi * eps * VACUUM_PERMITTIVITY * R / lam * psi1 * psi2 * np.exp(-D / lam)
        np.testing.assert_allclose(got, want, rtol=2e-3)
    with pytest.raises(ConfigError, match="linear_superposition"):
        md.ForceModel(["edl"], {"edl": {"charge": "product"}})


@pytest.mark.parametrize(
    "name, value, match",
    [
        ("viscosity", -1e-3, "physical domain"),
        ("radius", -1e-5, "physical domain"),
        ("radius", 0.0, "physical domain"),
        ("slip_length", float("nan"), "finite"),
        ("debye_length", float("inf"), "finite"),
        ("viscosty", 1e-3, "allowed: .*viscosity"),
        ("hamaker_constant", "abc", "must be a number"),
    ],
)
def test_every_parameter_value_is_checked_against_its_physical_domain(name, value, match):
    with pytest.raises(ConfigError, match=match):
        md.check_parameter(name, value, "--fix")
    assert md.check_parameter("slip_length", 0.0) == 0.0
    assert md.check_parameter("hamaker_constant", -1e-20) == -1e-20


def test_slip_on_its_physical_bound_is_a_named_usable_status():
    """Drainage data without slip: the fit puts slip on its limit 0; that is
    ``at_physical_bound`` (success), and the other parameters keep standard errors."""
    model = md.ForceModel(["drainage"])
    v = -np.full(D.size, 20e-6)
    truth = model.defaults(radius=5e-6, slip_length=0.0, zero_offset=0.0)
    f = model.evaluate({"separation": D, "velocity": v}, truth)
    # 3 % more force than no-slip drainage near the wall: the data want a negative slip
    data = f * (1 + 0.03 * np.exp(-D / 20e-9))
    sigma = 0.01 * np.abs(f)
    rep = model.fit(
        data,
        {"separation": D, "velocity": v},
        fixed={"radius": 5e-6},
        values={"slip_length": 1e-9},
        sigma=sigma,
    )
    p = rep.params["slip_length"]
    assert rep.status == "at_physical_bound" and rep.success, rep.message
    assert p.at_bound == "physical_minimum" and p.value == 0.0 and p.stderr is None and p.vary
    z = rep.params["zero_offset"]
    assert z.stderr is not None and z.stderr > 0 and "slip_length" not in rep.free
    assert p.minimum == 0.0 and p.maximum == md.PARAMETERS["slip_length"].maximum


def test_caps_on_evaluations_end_with_a_named_status():
    model = md.ForceModel(["vdw"])
    y = model.evaluate({"separation": D}, model.defaults(radius=5e-6, hamaker_constant=3e-20))
    rep = model.fit(y, {"separation": D}, fixed={"radius": 5e-6}, sigma=1e-12, max_nfev=3)
    assert rep.status == "stopped_at_cap" and not rep.success and "evaluations" in rep.message
    assert rep.nfev == 3


def test_a_single_curve_fit_that_cannot_converge_stops_at_the_default_cap():
    """DLVO with both potentials, the Hamaker constant, the Debye length and the zero offset
    free, fitted to pure noise: the potentials trade along a valley (their product is all
    the data see) and leastsq wanders (measured: still not converged after 20000
    evaluations). Without a default cap ForceModel.fit ran uncapped; now it stops at
    default_max_nfev and says so, naming the cap and how to raise it; an explicit larger
    cap is honoured exactly."""
    sep = np.geomspace(1e-9, 100e-9, 300)
    noise = np.random.default_rng(1).normal(0.0, 1e-10, sep.size)
    model = md.ForceModel(["dlvo"])
    free = ("hamaker_constant", "debye_length", "surface_potential_1", "surface_potential_2")
    kw = dict(fixed={"radius": 5e-6}, free=free + ("zero_offset",), sigma=1e-11)
    rep = model.fit(noise, {"separation": sep}, **kw)
    cap = md.default_max_nfev(5)
    assert rep.nvarys == 5 and cap == 2000
    assert rep.status == "stopped_at_cap" and not rep.success
    assert rep.nfev == cap
    assert f"max_nfev = {cap}" in rep.message and "analysis: max_nfev:" in rep.message
    more = model.fit(noise, {"separation": sep}, max_nfev=cap + 500, **kw)
    assert more.status == "stopped_at_cap" and more.nfev == cap + 500
    assert f"max_nfev = {cap + 500}" in more.message


def test_minimize_applies_the_default_cap_and_keeps_an_explicit_one():
    """The cap lives in the one minimiser: None -> default_max_nfev of the free parameters
    (an explicit cap, as the EHD and dynamic fits pass, is kept as given)."""
    import lmfit

    params = lmfit.Parameters()
    for n in "abc":
        params.add(n, value=1.0)
    params["c"].set(vary=False)

    def residual(p):
        return np.array([p["a"].value - 2.0, p["b"].value + 1.0, 0.0])

    run = md.minimize(residual, params)
    assert run.max_nfev == md.default_max_nfev(2) and run.cap is None and run.cap_limit is None
    assert md.minimize(residual, params, max_nfev=7).max_nfev == 7
    capped = md.minimize(residual, params, max_nfev=2)
    assert capped.cap == "evaluations" and capped.nfev == 2 and capped.cap_limit == 2


def test_fit_report_carries_bounds_initial_values_and_the_residual_definition():
    model = md.ForceModel(["vdw"])
    y = model.evaluate({"separation": D}, model.defaults(radius=5e-6, hamaker_constant=3e-20))
    rep = model.fit(
        y * (1 + 0.01 * np.sin(D * 1e8)),
        {"separation": D},
        fixed={"radius": 5e-6},
        sigma=1e-12,
        values={"hamaker_constant": 2e-20},
    )
    a = rep.params["hamaker_constant"]
    assert a.initial == pytest.approx(2e-20) and a.minimum == -1e-18 and a.maximum == 1e-18
    r = rep.params["radius"]
    assert not r.vary and r.initial == 5e-6 and r.minimum == -np.inf
    assert (
        rep.residual_definition == "(data - model) / sigma" and "repulsive" in rep.sign_convention
    )
    assert np.all(np.asarray(rep.sigma) == 1e-12)
    with pytest.raises(TypeError):
        md.ParameterEstimate("a", "m", 1.0, None, True)  # keyword only
