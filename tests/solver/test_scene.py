"""Scene contract: validation messages name the key path and the rule."""

from __future__ import annotations

import copy

import pytest

from ehd_pipeline.errors import EhdError, SceneError
from ehd_pipeline.solver import Scene, solve
from ehd_pipeline.solver.scene import load_scene

BASE = {
    "probe": {"radius": 5.0e-6},
    "fluid": {"viscosity": 1.0e-3, "slip_length": 0.0, "slip": "both"},
    "wall": {"model": "half_space", "youngs_modulus": 1.0e6, "poisson_ratio": 0.5},
    "spring": {"stiffness": 1.0},
    "drive": {"start_separation": 400.0e-9, "velocity": 1.0e-3, "stop": {"central_gap": 20.0e-9}},
    "surface_forces": {
        "hamaker": 1.0e-20,
        "debye_length": 10.0e-9,
        "potentials": [-0.05, -0.05],
        "model": "constant_potential",
    },
    "numerics": {"grid_points": 200, "rtol": 1.0e-6},
}


def changed(path, value):
    d = copy.deepcopy(BASE)
    node = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is KeyError:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


def test_issue_example_is_valid_and_round_trips():
    sc = Scene.from_dict(BASE)
    assert sc.wall.model == "half_space" and sc.wall.compliance == pytest.approx(0.75e-6)
    assert Scene.from_dict(sc.to_dict()) == sc
    assert hash(sc) == hash(Scene.from_dict(sc.to_dict()))
    assert sc.to_dict()["surface_forces"]["potentials"] == [-0.05, -0.05]


@pytest.mark.parametrize(
    "path,value,words",
    [
        ("wall.poisson_ratio", 0.7, "wall.poisson_ratio must be <= 0.5, got 0.7"),
        ("wall.poisson_ratio", 0.5000001, "wall.poisson_ratio must be <= 0.5"),
        ("probe.radius", 0.0, "probe.radius must be > 0"),
        ("probe.radius", -1e-6, "probe.radius must be > 0"),
        ("fluid.viscosity", -1e-3, "fluid.viscosity must be > 0"),
        ("fluid.slip_length", -1e-9, "fluid.slip_length must be >= 0"),
        ("fluid.slip", "three", "fluid.slip must be one of both, one"),
        ("wall.youngs_modulus", "1 MPa", "wall.youngs_modulus must be a number in SI units (Pa)"),
        ("wall.model", "plastic", "wall.model must name exactly one of rigid, half_space, layer"),
        ("wall.youngs_modulus", KeyError, "missing required key(s) 'youngs_modulus'"),
        ("probe.radius", KeyError, "probe: missing required key(s) 'radius'"),
        ("spring.stiffness", 0.0, "spring.stiffness must be > 0"),
        ("drive.velocity", 0.0, "drive.velocity must be non-zero"),
        ("drive.start_separation", 1e-5, "drive.start_separation must be < probe.radius"),
        ("drive.stop", KeyError, "missing required key 'stop'"),
        ("drive.stop", {}, "drive.stop must name at least one of"),
        ("drive.stop", {"gap": 1e-9}, "drive.stop: unknown key(s) 'gap'"),
        ("numerics.grid_points", 10, "numerics.grid_points must be >= 16"),
        ("numerics.grid_points", 100.5, "numerics.grid_points must be an integer"),
        ("numerics.rtol", 0.5, "numerics.rtol must be <= 0.1"),
        ("surface_forces.model", "dlvo", "surface_forces.model must be one of"),
        ("surface_forces.potentials", [0.1], "surface_forces.potentials must be a pair"),
        ("probe.colour", "red", "probe: unknown key(s) 'colour'"),
    ],
)
def test_rejections_name_key_and_rule(path, value, words):
    with pytest.raises(SceneError) as exc:
        Scene.from_dict(changed(path, value))
    assert words in str(exc.value)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, EhdError)


def test_unknown_top_level_key():
    d = copy.deepcopy(BASE)
    d["cantilever"] = {}
    with pytest.raises(SceneError, match="scene: unknown key.*'cantilever'"):
        Scene.from_dict(d)


def test_a_wall_names_exactly_one_model():
    with pytest.raises(SceneError, match=r"wall \(model: rigid\): unknown key"):
        Scene.from_dict(changed("wall", {"model": "rigid", "youngs_modulus": 1e6}))
    with pytest.raises(SceneError, match=r"unknown key\(s\) 'thickness'"):
        Scene.from_dict(
            changed(
                "wall",
                {
                    "model": "half_space",
                    "youngs_modulus": 1e6,
                    "poisson_ratio": 0.3,
                    "thickness": 1e-6,
                },
            )
        )
    with pytest.raises(SceneError, match="missing required key.*'thickness'"):
        Scene.from_dict(
            changed("wall", {"model": "layer", "youngs_modulus": 1e6, "poisson_ratio": 0.3})
        )


def test_drive_rules():
    with pytest.raises(SceneError, match="retract_velocity is given without drive.turn"):
        Scene.from_dict(
            changed(
                "drive",
                {
                    "start_separation": 1e-7,
                    "velocity": 1e-6,
                    "retract_velocity": 1e-6,
                    "stop": {"time": 1.0},
                },
            )
        )
    with pytest.raises(SceneError, match="table.time must be strictly increasing"):
        Scene.from_dict(
            changed("drive", {"table": {"time": [0, 1, 1], "position": [1e-7, 5e-8, 6e-8]}})
        )
    with pytest.raises(SceneError, match="table drive.*unknown key.*'velocity'"):
        Scene.from_dict(
            changed(
                "drive", {"table": {"time": [0, 1], "position": [1e-7, 5e-8]}, "velocity": 1e-6}
            )
        )
    sc = Scene.from_dict(changed("drive", {"table": {"time": [0, 1], "position": [1e-7, 5e-8]}}))
    assert sc.drive.kind == "table" and sc.drive.start_separation == 1e-7


def test_yaml_floats_and_path_in_message(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(
        "probe: {radius: 5.0e-6}\nfluid: {viscosity: 1.0e-3}\nwall: {model: rigid}\n"
        "drive: {start_separation: 400e-9, velocity: 1e-3, stop: {central_gap: 2e-8}}\n"
    )
    sc = load_scene(p)
    assert sc.drive.start_separation == 400e-9 and isinstance(sc.probe.radius, float)
    p.write_text(p.read_text().replace("5.0e-6", "5 um"))
    with pytest.raises(SceneError, match=r"s\.yaml: .*probe.radius must be a number in SI"):
        load_scene(p)
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.yaml")


def test_result_reports_only_what_the_scene_names():
    rigid = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 1e-3},
        "wall": {"model": "rigid"},
        "drive": {"start_separation": 100e-9, "velocity": 1e-4, "stop": {"central_gap": 50e-9}},
        "numerics": {"grid_points": 32},
    }
    res = solve(rigid)
    assert set(res.series) == {"t", "D", "F", "h0", "hmin", "r_hmin", "p_min"}
    assert set(res.profiles) == {"h", "p"}
    with pytest.raises(AttributeError, match="rigid"):
        res.w0
    with pytest.raises(AttributeError, match="no spring"):
        res.Z
    with pytest.raises(AttributeError, match="surface_forces"):
        res.Pi
    assert res.summary()["final"]["central_deformation"] is None
    sprung = dict(
        rigid,
        spring={"stiffness": 1.0},
        wall={"model": "half_space", "youngs_modulus": 1e7, "poisson_ratio": 0.5},
        surface_forces={"hamaker": 1e-21},
    )
    res = solve(sprung)
    assert {"w0", "Z"} <= set(res.series) and {"w", "Pi"} <= set(res.profiles)
    assert res.h.shape == (res.t.size, res.r.size)
    assert not res.t.flags.writeable


def test_replace_revalidates_and_keeps_the_rest():
    sc = Scene.from_dict(BASE)
    s2 = sc.replace(**{"wall.youngs_modulus": 2e6, "drive.velocity": 1e-4})
    assert s2.wall.youngs_modulus == 2e6 and s2.drive.velocity == 1e-4
    assert s2.probe == sc.probe and s2.surface_forces == sc.surface_forces
    assert sc.wall.youngs_modulus == 1e6  # the original is unchanged
    with pytest.raises(SceneError, match="wall.poisson_ratio must be <= 0.5"):
        sc.replace(**{"wall.poisson_ratio": 0.6})
    assert sc.replace(spring=None).spring is None


def test_solve_does_not_mutate_its_input():
    d = changed("numerics", {"grid_points": 24, "rtol": 1e-3})
    d["drive"]["stop"] = {"central_gap": 200e-9}
    before = copy.deepcopy(d)
    res = solve(d)
    assert res.success and d == before


def test_constant_acceleration_drive():
    """drive.acceleration (m/s^2, dV/dt of the approach speed) is optional, round-trips,
    is rejected with a turn or as a non-number, and 0 is the constant-speed drive."""
    sc = load_scene(changed("drive.acceleration", -0.2))
    assert sc.drive.acceleration == -0.2
    assert load_scene(sc.to_dict()) == sc
    assert sc.replace(**{"drive.acceleration": 0.3}).drive.acceleration == 0.3
    assert load_scene(BASE).drive.acceleration is None
    assert load_scene(changed("drive.acceleration", 0.0)) == load_scene(BASE)
    d = changed("drive.acceleration", 0.1)
    d["drive"]["turn"] = {"central_gap": 30e-9}
    with pytest.raises(SceneError, match="drive.acceleration.*turn"):
        load_scene(d)
    with pytest.raises(SceneError, match="drive.acceleration must be a number"):
        load_scene(changed("drive.acceleration", "1 m/s^2"))


@pytest.mark.parametrize("n", [31, 48, 50, 81, 200])
def test_tightest_rtol_runs_and_tighter_is_refused(n):
    """rtol = 1e-8 (the floor) converges on every grid, and agrees with rtol = 2e-8; below
    it the scene is refused, naming the key. (N = 50 used to fail: in the tiny first steps
    the residual's round-off, from the separation rate, exceeded 0.1 rtol and the step size
    collapsed; the Newton tolerance is now floored at that round-off.)"""
    sc = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 0.89e-3},
        "wall": {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
        "spring": {"stiffness": 1.0},
        "drive": {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 20e-9}},
        "numerics": {"grid_points": n, "rtol": 1e-8},
    }
    from ehd_pipeline.solver import solve

    tight = solve(sc, error_estimate=False)
    assert tight.success, tight.message
    sc["numerics"]["rtol"] = 2e-8
    loose = solve(sc, error_estimate=False)
    assert tight.final["force"] == pytest.approx(loose.final["force"], rel=2e-6)
    sc["numerics"]["rtol"] = 1e-9
    with pytest.raises(SceneError, match=r"numerics.rtol must be >= 1e-08"):
        Scene.from_dict(sc)
