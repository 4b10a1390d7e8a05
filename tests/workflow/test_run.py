"""run_analysis end to end on a generated example: provenance, truth, honesty, errors."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
import yaml

from ehd_pipeline import __version__
from ehd_pipeline.data import file_sha256
from ehd_pipeline.errors import EhdError, FormatError, MissingMetadataError, ResultsFileError
from ehd_pipeline.io.results import read_results
from ehd_pipeline.workflow import load_experiment, run_analysis
from ehd_pipeline.workflow.summary import summarise

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
TRUTH = json.loads((RIGID / "truth.json").read_text())


@pytest.fixture(scope="module")
def velocities(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "velocities.h5"
    lines = []
    outcome = run_analysis(RIGID, "velocities", out, log=lines.append)
    return outcome, read_results(out), lines


def test_results_hold_provenance(velocities):
    outcome, res, lines = velocities
    conf = res.configuration
    assert conf["experiment"] == "afm_rigid_electrolyte" and conf["run"] == "velocities"
    assert res.package_version == __version__
    assert outcome.configuration_sha256 == res.configuration_sha256
    files = sorted(p.name for p in RIGID.glob("silica_v*.txt"))
    assert [f["path"] for f in conf["inputs"]] == files
    for f in conf["inputs"]:
        assert f["sha256"] == file_sha256(RIGID / f["path"])
    for m in res.measurements:  # the override from experiment.yaml reached every curve
        assert m.metadata["spring_constant"] == TRUTH["spring_constant"]
        assert m.metadata["sha256"] == file_sha256(RIGID / m.metadata["path"])
    assert any(line.startswith("loading silica_v00500nm_s.txt") for line in lines)
    assert not any("/" in f["path"] and f["path"].startswith("/") for f in conf["inputs"])


def test_fit_recovers_the_generator_truth(velocities):
    _, res, _ = velocities
    rec = res.analyses["fit-drainage+drag+dlvo"]
    assert rec.status == "success", rec.message
    p = rec.parameters
    psi, a = p["surface_potential_1"], p["hamaker_constant"]
    assert abs(psi.value - TRUTH["surface_potential_1"]) < max(3 * psi.stderr, 0.002)
    assert abs(a.value - TRUTH["hamaker_constant"]) < max(
        3 * a.stderr, 0.3 * TRUTH["hamaker_constant"]
    )
    assert p["hamaker_constant"].unit == "J" and p["surface_potential_1"].unit == "V"
    assert p["radius"].value == TRUTH["radius"] and p["radius"].stderr is None  # fixed
    for kind in ("hydrodynamic", "drag", "conservative"):
        assert f"component_{kind}" in rec.arrays
    assert {"fs_separation", "fs_force", "fs_lower", "fs_upper"} <= set(rec.arrays)
    for i in range(4):  # contact points by both methods, near the true contact height
        pre = res.analyses[f"preprocess-{i}"].parameters
        cc = pre["contact_constant_compliance"]
        # the hard wall decays over 0.2 nm and the fastest curve still drains at contact
        assert abs(cc.value - TRUTH["contact_height"]) < 10e-9
        assert "contact_baseline_deviation" in pre


@pytest.mark.slow
def test_same_inputs_give_the_same_configuration_hash(velocities, tmp_path):
    outcome, _, _ = velocities
    again = run_analysis(RIGID, "velocities", tmp_path / "again.h5")
    assert again.configuration_sha256 == outcome.configuration_sha256


def test_existing_output_is_kept_without_overwrite(velocities):
    outcome, _, _ = velocities
    before = outcome.path.read_bytes()
    with pytest.raises(ResultsFileError, match="exists already"):
        run_analysis(RIGID, "velocities", outcome.path)
    assert outcome.path.read_bytes() == before


def test_summary_table_has_a_row_per_curve(velocities):
    outcome, _, _ = velocities
    df = summarise([outcome.path])
    assert len(df) == 4
    assert list(df["source"]) == sorted(p.name for p in RIGID.glob("silica_v*.txt"))
    for col in (
        "hamaker_constant [J]",
        "hamaker_constant_stderr [J]",
        "chisqr",
        "contact [m]",
        "fit_range_min [m]",
        "drag_coefficient [N s/m]",
    ):
        assert col in df.columns
    # per-curve parameters land on their own rows
    assert df["drag_coefficient [N s/m]"].nunique() == 4
    assert df["hamaker_constant [J]"].nunique() == 1


def _copy(tmp_path, name="exp") -> Path:
    dst = tmp_path / name
    shutil.copytree(RIGID, dst)
    return dst


def test_missing_spring_constant_names_the_sidecar(tmp_path):
    exp = _copy(tmp_path)
    doc = yaml.safe_load((exp / "experiment.yaml").read_text())
    del doc["metadata"]
    (exp / "experiment.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(MissingMetadataError) as info:
        run_analysis(exp, "slowest", tmp_path / "out.h5")
    assert "spring_constant" in str(info.value) and "experiment.yaml" in str(info.value)
    assert not (tmp_path / "out.h5").exists()


def test_a_broken_file_fails_the_run_naming_it(tmp_path):
    exp = _copy(tmp_path)
    f = exp / "silica_v00500nm_s.txt"
    f.write_text(f.read_text()[:2000] + "garbage, here, !!\n")
    with pytest.raises(FormatError, match="silica_v00500nm_s.txt"):
        run_analysis(exp, "slowest", tmp_path / "out.h5")
    assert not (tmp_path / "out.h5").exists()
    assert not list(tmp_path.glob(".out.h5*"))  # no half-written temporary left


def test_wrong_instrument_is_a_config_error(tmp_path):
    exp = _copy(tmp_path)
    doc = yaml.safe_load((exp / "experiment.yaml").read_text())
    doc["instrument"] = "sfa"
    (exp / "experiment.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(EhdError, match="instrument: sfa|SFA runs support the model"):
        run_analysis(exp, "slowest", tmp_path / "out.h5")


def test_missing_analysis_code_is_reported_unavailable(tmp_path, monkeypatch):
    exp = _copy(tmp_path)
    doc = yaml.safe_load((exp / "experiment.yaml").read_text())
    doc["analysis"]["models"] = ["ehd"]
    # the EHD model's parameters only (names of other models are refused)
    doc["analysis"].update(free=["youngs_modulus", "zero_offset"], fixed={}, initial={})
    doc["analysis"].pop("edl_model", None)
    doc["wall"]["model"] = "half_space"
    (exp / "experiment.yaml").write_text(yaml.safe_dump(doc))
    import ehd_pipeline.analysis as analysis

    monkeypatch.setitem(sys.modules, "ehd_pipeline.analysis.ehd_fit", None)  # import fails
    monkeypatch.delattr(analysis, "ehd_fit", raising=False)
    out = run_analysis(load_experiment(exp), "slowest", tmp_path / "out.h5")
    rec = read_results(out.path).analyses["fit-ehd"]
    assert rec.status == "unavailable"
    assert "not available" in rec.message and not rec.parameters


def test_cli_run_list_and_errors(tmp_path, capsys):
    from ehd_pipeline.cli import main

    assert main(["run", str(RIGID), "--list"]) == 0
    out = capsys.readouterr().out
    assert "velocities: silica_v00500nm_s.txt" in out and "slowest:" in out
    assert main(["run", str(RIGID), "nope", "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ehd run: error:") and "no run named 'nope'" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "x.h5").exists()
    assert main(["run", str(tmp_path), "x", "-o", str(tmp_path / "x.h5")]) == 2
    assert "not an experiment folder" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_run_report_summary(tmp_path, capsys):
    from ehd_pipeline.cli import main

    h5, pdf, csv = tmp_path / "s.h5", tmp_path / "s.pdf", tmp_path / "s.csv"
    assert main(["run", str(RIGID), "slowest", "-o", str(h5)]) == 0
    assert "done in" in capsys.readouterr().out
    assert main(["report", str(h5), "-o", str(pdf)]) == 0
    assert pdf.read_bytes().startswith(b"%PDF")
    assert main(["summary", str(h5), "-o", str(csv)]) == 0
    assert "slowest" in csv.read_text()
    capsys.readouterr()
    # nothing is replaced silently: existing outputs need --force
    before = pdf.read_bytes()
    assert main(["report", str(h5), "-o", str(pdf)]) == 2
    assert "--force" in capsys.readouterr().err and pdf.read_bytes() == before
    assert main(["summary", str(h5), "-o", str(csv)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["report", str(h5), "-o", str(pdf), "--force"]) == 0
    assert main(["summary", str(h5), "-o", str(csv), "--force"]) == 0


@pytest.mark.slow
def test_soft_run_adds_the_ehd_corrected_contact(tmp_path):
    soft = REPO / "raw_examples" / "afm_soft_pdms"
    truth = json.loads((soft / "truth.json").read_text())
    res = read_results(run_analysis(soft, "v05000nm_s", tmp_path / "soft.h5").path)
    fit, pre = res.analyses["fit-ehd-0"], res.analyses["preprocess-0"]
    assert "youngs_modulus" in fit.parameters and fit.parameters["youngs_modulus"].unit == "Pa"
    assert "ehd" in pre.settings["contact_methods"]
    if fit.status == "success":  # corrected with the fitted modulus, near the true wall
        c = pre.parameters["contact_ehd"]
        assert abs(c.value - truth["contact_height"]) < 30e-9 and c.stderr > 0
    else:  # said why it was not computed
        assert "needs a successful EHD fit" in pre.settings["contact_errors"]["ehd"]


@pytest.mark.slow  # about 13 s: preprocessing, one global and three single-curve EHD fits
def test_soft_multi_speed_run_has_a_global_ehd_fit_near_the_truth(tmp_path):
    soft = REPO / "raw_examples" / "afm_soft_pdms"
    truth = json.loads((soft / "truth.json").read_text())
    res = read_results(run_analysis(soft, "speeds", tmp_path / "speeds.h5").path)
    glob = res.analyses["fit-ehd-global"]
    assert glob.status == "success", glob.message
    assert tuple(glob.measurements) == (0, 1, 2)
    E = glob.parameters["youngs_modulus"]
    assert E.stderr and abs(E.value - truth["youngs_modulus"]) <= 3 * E.stderr, E
    # one shared zero for the run, the per-curve points labelled by measurement index
    assert "zero_offset" in glob.parameters and "zero_offset__1" not in glob.parameters
    ci = glob.arrays["curve_index"].values
    assert sorted(set(int(x) for x in ci)) == [0, 1, 2]
    assert all(f"model_central_deformation_{i}" in glob.arrays for i in range(3))
    # the single-curve fits are kept, with their honest status
    assert {"fit-ehd-0", "fit-ehd-1", "fit-ehd-2"} <= set(res.analyses)
    # the EHD-corrected contacts use the global modulus
    pre = res.analyses["preprocess-0"]
    assert "contact_ehd" in pre.parameters


def test_symlinked_run_file_to_data_outside_the_folder(tmp_path):
    """Common practice: the experiment folder links to raw data kept elsewhere."""
    from ehd_pipeline.workflow.run import load_run

    data = tmp_path / "raw_data"
    data.mkdir()
    target = data / "silica_v00500nm_s.txt"
    shutil.copy(RIGID / "silica_v00500nm_s.txt", target)
    exp = tmp_path / "exp"
    exp.mkdir()
    shutil.copy(RIGID / "experiment.yaml", exp / "experiment.yaml")
    (exp / "silica_v00500nm_s.txt").symlink_to(target)
    (exp / "silica_v_again.txt").symlink_to(target)  # a second link: one input
    loaded = load_experiment(exp)
    assert [p.name for p in loaded.run("slowest").files] == ["silica_v00500nm_s.txt"]
    assert [p.name for p in loaded.run("velocities").files] == ["silica_v00500nm_s.txt"]
    measurements, inputs = load_run(loaded, "slowest")
    assert inputs == [
        {
            "path": "silica_v00500nm_s.txt",
            "sha256": file_sha256(target),
            "bytes": target.stat().st_size,
            "format": inputs[0]["format"],
            "n_measurements": len(measurements),
            "target": str(target.resolve()),
        }
    ]
    assert measurements[0].metadata["path"] == "silica_v00500nm_s.txt"


def test_results_file_describes_every_fit_parameter_and_the_residual(velocities):
    """Roles, bounds and start values of every parameter as experiment.yaml set them, the
    residual's definition with its sigma, and the fit range as applied."""
    import numpy as np

    _, res, _ = velocities
    cfg = yaml.safe_load((RIGID / "experiment.yaml").read_text())["analysis"]
    rec = res.analyses["fit-drainage+drag+dlvo"]
    p = rec.parameters
    assert p["hamaker_constant"].role == "fitted" and p["surface_potential_2"].role == "fixed"
    assert p["hamaker_constant"].init == cfg["initial"]["hamaker_constant"]
    assert (
        p["surface_potential_2"].value
        == p["surface_potential_2"].init
        == cfg["fixed"]["surface_potential_2"]
    )
    for name, q in p.items():
        assert q.role in ("fitted", "fixed"), name
        if q.role == "fitted":
            assert q.min < q.max and np.isfinite(q.init) and q.stderr is not None, name
            assert q.min <= q.value <= q.max, name
        else:
            assert q.stderr is None and q.value == q.init, name
    r = rec.arrays["residual"]
    assert r.attributes["definition"] == "(data - model) / sigma"
    assert r.attributes["sign"] == "data - model"
    sigma = rec.arrays[r.attributes["sigma"]].values
    assert rec.arrays["sigma"].unit == "N" and np.all(sigma > 0)
    data = rec.arrays[r.attributes["data"]].values
    model = rec.arrays[r.attributes["model"]].values
    np.testing.assert_allclose(r.values, (data - model) / sigma, rtol=1e-12, atol=1e-12)
    # chi-square is the sum of the squared stored residuals (the same residual)
    assert np.sum(r.values**2) == pytest.approx(rec.statistics["chisqr"], rel=1e-6)
    fr = cfg["fit_range"]
    assert rec.settings["fit_range"] == [fr["min"], fr["max"]]
    lo, hi = rec.settings["fitted_separation"]
    assert fr["min"] <= lo < hi <= fr["max"]
    df = summarise([velocities[0].path])
    assert (df["fit_range_min [m]"] == fr["min"]).all()
    assert (df["fit_range_max [m]"] == fr["max"]).all()
    assert all(
        "surface_potential_2" in f.split() and "hamaker_constant" not in f.split()
        for f in df["fixed_parameters"]
    )


@pytest.mark.parametrize(
    "key, value, name",
    [
        (
            "free",
            ["hamaker_konstant", "surface_potential_1", "drag_coefficient", "zero_offset"],
            "hamaker_konstant",
        ),
        ("fixed", {"slip_lenght": 0.0, "surface_potential_2": -0.03}, "slip_lenght"),
    ],
)
def test_misspelt_parameter_in_experiment_yaml_fails_the_run(tmp_path, key, value, name):
    """Once a misspelt name gave exit 0 and status success with the parameter held fixed."""
    from ehd_pipeline.errors import ConfigError

    exp = _copy(tmp_path)
    doc = yaml.safe_load((exp / "experiment.yaml").read_text())
    doc["analysis"][key] = value
    (exp / "experiment.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match=name) as err:
        run_analysis(exp, "slowest", tmp_path / "out.h5")
    assert "hamaker_constant" in str(err.value) or "slip_length" in str(err.value)  # allowed
    assert not (tmp_path / "out.h5").exists()
