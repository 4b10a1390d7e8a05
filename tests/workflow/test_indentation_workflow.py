"""Indentation fits through the workflow and ``ehd fit``: the default on a compliant
sample, named models, missing values named at once, maps of the modulus."""

from __future__ import annotations

import itertools
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehd_pipeline.cli import main
from ehd_pipeline.io import iter_curves
from ehd_pipeline.io.results import read_tables
from ehd_pipeline.workflow import load_experiment
from ehd_pipeline.workflow._map import STATUS_CODES, analyse_map

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
NANITE = json.loads((REPO / "tests" / "data" / "peers" / "nanite_indentation.json").read_text())


def _fit(args, capsys):
    rc = main(["fit", *map(str, args)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _nanite(name):
    f = next(x for x in NANITE["files"] if x["file"] == name)
    return next(x for x in f["curves"][0]["fits"] if x["model"] == "hertz_para")


def test_a_compliant_curve_gets_hertz_by_default_without_a_viscosity(shared_afm, tmp_path, capsys):
    """spot3 (a cell, R = 10 um) with nothing but the radius: the contact is on a compliant
    sample, so the default fit is Hertz; the record says why. With nanite's weights
    (uniform) E agrees with nanite's (14739 +- 67 Pa, its raw configuration) within 2
    combined sigma; the default weights sigma (1 + F'/k) (the deflection noise carried
    into the depth) give less weight to the deep, steep points and move E by < 4 %."""
    name = "fmt-jpk-fd_spot3-0192.jpk-force"
    out = tmp_path / "spot3.h5"
    ref = _nanite(name)
    cfg = tmp_path / "uniform.yaml"
    cfg.write_text(yaml.safe_dump({"analysis": {"indentation": {"weighting": "uniform"}}}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, stdout, err = _fit(
            [
                shared_afm(name),
                "--radius",
                "1e-5",
                "-o",
                tmp_path / "u.h5",
                "--json",
                "--config",
                cfg,
            ],
            capsys,
        )
        assert rc == 0, err
        e = json.loads(stdout)["parameters"]["youngs_modulus"]
        assert abs(e["value"] - ref["E"]) <= 2 * np.hypot(e["stderr"], ref["E_stderr"])
        rc, stdout, err = _fit([shared_afm(name), "--radius", "1e-5", "-o", out, "--json"], capsys)
    assert rc == 0, err
    summary = json.loads(stdout)
    assert summary["analysis"] == "fit-hertz" and summary["status"] == "success"
    e = summary["parameters"]["youngs_modulus"]
    assert abs(e["value"] / ref["E"] - 1) < 0.04
    assert summary["parameters"]["contact_point"]["derived"] is True
    rec = read_tables(out).file.analyses["fit-hertz"]
    choice = rec.settings["model_choice"]
    assert choice["by"] == "default" and "not a hard wall" in choice["reason"]
    assert rec.parameters["max_indentation"].value > 0
    assert "compliant sample" in stdout + err


def test_a_rigid_curve_without_viscosity_names_the_option(tmp_path, capsys):
    """The default on a hard wall is the drainage model: without a viscosity the run says
    which option is missing (exit 1, the results written)."""
    files = sorted(str(p) for p in RIGID.glob("silica_v*.txt"))[:1]
    out = tmp_path / "rigid.h5"
    rc, stdout, err = _fit(
        [*files, "--radius", "5e-6", "--spring-constant", "0.12", "-o", out],
        capsys,
    )
    assert rc == 1 and "--viscosity MU [Pa s]" in stdout + err
    assert out.exists()


def test_a_named_model_lists_every_missing_value_at_once(shared_afm, tmp_path, capsys):
    """A cone needs its half angle; a bonded sample its thickness: both named in one
    message, before any file is read."""
    name = "fmt-jpk-fd_spot3-0192.jpk-force"
    cfg = tmp_path / "fit.yaml"
    cfg.write_text(yaml.safe_dump({"analysis": {"indentation": {"sample": "bonded"}}}))
    rc, _, err = _fit(
        [
            shared_afm(name),
            "--radius",
            "1e-5",
            "--model",
            "cone",
            "--config",
            cfg,
            "-o",
            tmp_path / "x.h5",
        ],
        capsys,
    )
    assert rc == 2, err
    assert "half_angle [rad]" in err and "sample_thickness [m]" in err
    assert not (tmp_path / "x.h5").exists()


def test_a_file_without_a_time_base_is_fitted(shared_afm, tmp_path, capsys):
    """AFM Workshop curves have no time column and no rate: an indentation fit needs
    neither (nanite: 272292 +- 3610 Pa with k = 20 N/m, 10 nm/V, R = 10 um)."""
    name = "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, stdout, err = _fit(
            [
                shared_afm(name),
                "--radius",
                "1e-5",
                "--spring-constant",
                "20",
                "--sensitivity",
                "1e-8",
                "-o",
                tmp_path / "ws.h5",
                "--json",
            ],
            capsys,
        )
    assert rc == 0, err
    e = json.loads(stdout)["parameters"]["youngs_modulus"]
    ref = _nanite(name)
    assert abs(e["value"] - ref["E"]) <= 2 * np.hypot(e["stderr"], ref["E_stderr"])


def test_a_gel_force_volume_gives_a_modulus_map(shared_afm, tmp_path):
    """The Bruker gel force volume (16 x 16, 2 um): every curve read gets a Hertz modulus;
    the map record holds E with its error, the contact point, the maximal indentation and
    a status per grid point; read_tables gives one row per grid point."""
    from ehd_pipeline.io.results import write_results

    fv = shared_afm("20200903_Egel2.0_00023.spm")
    folder = tmp_path / "fv"
    folder.mkdir()
    (folder / fv.name).symlink_to(fv)
    doc = {
        "instrument": "afm",
        "probe": {"radius": 5e-6},
        "analysis": {"map_processes": 1},
        "runs": {"map": {"files": [fv.name]}},
    }
    (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
    exp = load_experiment(folder)
    lines = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (rec,) = analyse_map(
            exp,
            exp.run("map"),
            itertools.islice(iter_curves(fv), 8),
            ["drainage+drag+dlvo"],
            lines.append,
            n_curves=8,
        )
    assert rec.name == "map-hertz", rec.message
    assert rec.statistics["count_ok"] == 8, rec.message
    assert rec.settings["model_choice"]["curves"] == 8
    e = rec.arrays["youngs_modulus"]
    assert e.unit == "Pa" and e.values.shape == (16, 16)
    got = e.values[np.isfinite(e.values)]
    assert got.size == 8 and np.all((got > 1e3) & (got < 3e4))  # a kPa gel
    err = rec.arrays["youngs_modulus_stderr"].values[np.isfinite(e.values)]
    assert np.all((err > 0) & (err < 0.1 * got))
    assert np.all(rec.arrays["max_indentation"].values[np.isfinite(e.values)] > 0)
    assert len(rec.settings["examples"]) == 3
    assert any("ETA" in line for line in lines) and "8/8" in lines[-2] + lines[-1]
    status = rec.arrays["status"].values
    assert np.sum(status == STATUS_CODES.index("ok")) == 8
    out = tmp_path / "fv.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curves = list(itertools.islice(iter_curves(fv), 8))
    write_results(out, measurements=curves, analyses=[rec])
    grid = read_tables(out).maps["map-hertz"]
    assert len(grid) == 256 and (grid["status"] == "ok").sum() == 8
    row = grid[grid["index"] == 3].iloc[0]
    assert row["youngs_modulus [Pa]"] == pytest.approx(e.values[0, 3])
    assert row["x [m]"] == pytest.approx(rec.arrays["x"].values[0, 3])
