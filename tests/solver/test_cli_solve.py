"""``ehd solve``: JSON object, HDF5 output (units, scene, atomic), exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from ehd_pipeline.cli import main
from ehd_pipeline.solver.output import read_solution

SCENES = Path(__file__).resolve().parents[2] / "ehd_pipeline" / "solver" / "scenes"

SCENE = """\
probe: {radius: 5.0e-6}
fluid: {viscosity: 1.0e-3}
wall: {model: half_space, youngs_modulus: 1.0e7, poisson_ratio: 0.5}
spring: {stiffness: 1.0}
drive: {start_separation: 200.0e-9, velocity: 1.0e-4, stop: {central_gap: 50.0e-9}}
numerics: {grid_points: 40, rtol: 1.0e-3}
"""


@pytest.fixture
def scene_file(tmp_path):
    p = tmp_path / "scene.yaml"
    p.write_text(SCENE)
    return p


def test_json_object(scene_file, capsys):
    assert main(["solve", str(scene_file), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert set(obj) == {
        "success",
        "status",
        "message",
        "final",
        "counters",
        "error_estimate",
        "wall_time",
    }
    est = obj["error_estimate"]
    assert est["final_force"] == obj["final"]["force"]
    assert est["force"] == pytest.approx(est["force_grid"] + est["force_time"], rel=1e-12)
    assert set(obj["final"]) == {
        "time",
        "separation",
        "central_gap",
        "central_deformation",
        "minimum_gap",
        "force",
    }
    assert set(obj["counters"]) == {
        "steps",
        "rhs_evaluations",
        "jacobian_evaluations",
        "lu_decompositions",
    }
    assert obj["success"] is True and obj["status"] == "stop_condition"
    assert obj["final"]["central_gap"] == pytest.approx(50e-9, rel=1e-6)
    assert obj["final"]["force"] > 0 and obj["final"]["central_deformation"] > 0


def test_hdf5_output(scene_file, tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["solve", str(scene_file), "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    sol = read_solution(out)
    s, pr, u = sol["series"], sol["profiles"], sol["units"]
    assert {"t", "D", "F", "h0", "w0", "Z"} <= set(s)
    assert u["t"] == "s" and u["F"] == "N" and u["D"] == "m" and u["profiles/p"] == "Pa"
    assert pr["h"].shape == (s["t"].size, pr["r"].size) and "w" in pr
    assert sol["attrs"]["scene"]["wall"]["youngs_modulus"] == 1e7
    assert sol["attrs"]["package_version"]
    # h = D + r^2/2R + w at every saved time
    R = 5e-6
    assert np.allclose(pr["h"], s["D"][:, None] + pr["r"] ** 2 / (2 * R) + pr["w"], rtol=1e-12)
    # an existing file is kept without --force, replaced with it; no temporary left
    assert main(["solve", str(scene_file), "-o", str(out)]) == 2
    assert main(["solve", str(scene_file), "-o", str(out), "--force"]) == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    with h5py.File(out) as h5:
        assert h5.attrs["ehd_pipeline_schema"] == "ehd-solution/1"


def test_invalid_scene_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text(SCENE.replace("poisson_ratio: 0.5", "poisson_ratio: 0.7"))
    assert main(["solve", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "wall.poisson_ratio must be <= 0.5, got 0.7" in err


def test_unsuccessful_run_exit_1(tmp_path, capsys):
    p = tmp_path / "vdw.yaml"
    p.write_text(
        SCENE.replace(
            "wall: {model: half_space, youngs_modulus: 1.0e7, poisson_ratio: 0.5}",
            "wall: {model: rigid}",
        ).replace("stop: {central_gap: 50.0e-9}", "stop: {central_gap: 0.05e-9}")
        + "surface_forces: {hamaker: 1.0e-19}\n"
    )
    assert main(["solve", str(p), "--json"]) == 1
    obj = json.loads(capsys.readouterr().out)
    assert obj["success"] is False and obj["status"] in ("contact", "instability")
    assert obj["final"]["minimum_gap"] > 0 and "jump-in" in obj["message"]


@pytest.mark.parametrize("name", ["colloid_probe_half_space.yaml", "sfa_layer.yaml"])
def test_example_scenes_are_valid(name):
    from ehd_pipeline.solver.scene import load_scene

    sc = load_scene(SCENES / name)
    assert sc.wall.deformable and sc.spring is not None
