"""``ehd fit``: one-off fits of files from options or a config, the same analysis as ``ehd run``."""

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehd_pipeline.cli import main
from ehd_pipeline.io.results import read_results
from ehd_pipeline.workflow import run_analysis

REPO = Path(__file__).resolve().parents[1]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
SOFT = REPO / "raw_examples" / "afm_soft_pdms"
SFA = REPO / "raw_examples" / "sfa_soft_layer_oil"
TRUTH = json.loads((RIGID / "truth.json").read_text())
RIGID_FILES = [str(p) for p in sorted(RIGID.glob("silica_v*.txt"))]

# the essentials of the rigid example as options (its experiment.yaml says the same)
RIGID_OPTIONS = [
    "--radius",
    "5e-6",
    "--viscosity",
    "8.9e-4",
    "--spring-constant",
    "0.12",
    "--electrolyte-concentration",
    "1.0",
    "--temperature",
    "298.15",
    "--fix",
    "slip_length=0",
    "--fix",
    "surface_potential_2=-0.03",
    "--free",
    "hamaker_constant",
    "--free",
    "surface_potential_1",
    "--free",
    "drag_coefficient",
    "--free",
    "zero_offset",
    "--fit-range",
    "3e-9:3e-7",
    "--edl",
    "constant_potential",
    "--contact-method",
    "constant_compliance",
    "--contact-method",
    "baseline_deviation",
]


def _fit(args, capsys):
    rc = main(["fit", *map(str, args)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _json(args, capsys):
    rc, out, err = _fit([*args, "--json"], capsys)
    lines = out.strip().splitlines()
    assert len(lines) == 1, out  # one JSON object, the log on stderr
    return rc, json.loads(lines[0]), err


@pytest.fixture(scope="module")
def global_fit(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit") / "global.h5"
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(
            [
                "fit",
                *RIGID_FILES,
                "-o",
                str(out),
                "--model",
                "drainage+drag+dlvo",
                *RIGID_OPTIONS,
                "--json",
            ]
        )
    return rc, json.loads(buf.getvalue()), err.getvalue(), out


@pytest.mark.slow
def test_global_fit_over_several_velocities_recovers_the_truth(global_fit):
    rc, doc, err, out = global_fit
    assert rc == 0 and doc["success"] and doc["status"] == "success", doc["message"]
    assert doc["analysis"] == "fit-drainage+drag+dlvo" and doc["model"] == "drainage+drag+dlvo"
    assert doc["measurements"] == [0, 1, 2, 3]  # one global fit over the four files
    assert "global fit drainage+drag+dlvo over 4 curve(s)" in err
    p = doc["parameters"]
    psi, a = p["surface_potential_1"], p["hamaker_constant"]
    assert psi["unit"] == "V" and a["unit"] == "J" and not psi["fixed"] and not a["fixed"]
    # within 3 standard errors of the generator's truth (as tests/workflow/test_rigid_truth.py)
    assert abs(psi["value"] - TRUTH["surface_potential_1"]) < 3 * psi["stderr"]
    assert abs(a["value"] - TRUTH["hamaker_constant"]) < 3 * a["stderr"]
    for i in range(4):
        d = p[f"drag_coefficient__{i}"]
        assert abs(d["value"] - TRUTH["drag_coefficient"]) < 3 * d["stderr"], i
    # fixed from the options: radius, viscosity, the --fix values, no standard error
    assert p["radius"] == {"value": 5e-6, "stderr": None, "unit": "m", "fixed": True}
    assert p["viscosity"]["value"] == 8.9e-4 and p["viscosity"]["fixed"]
    assert p["slip_length"]["value"] == 0.0 and p["surface_potential_2"]["value"] == -0.03
    # per-curve drag for each file, named by the measurement index
    assert {f"drag_coefficient__{i}" for i in range(4)} <= set(p)
    assert doc["chisqr"] > 0 and doc["ndata"] > 1000 and doc["output"] == str(out)


@pytest.mark.slow
def test_json_schema(global_fit):
    _, doc, _, _ = global_fit
    assert {
        "analysis",
        "model",
        "output",
        "parameters",
        "chisqr",
        "redchi",
        "ndata",
        "success",
        "status",
        "message",
        "measurements",
        "fits",
    } <= set(doc)
    for name, entry in doc["parameters"].items():
        assert set(entry) == {"value", "stderr", "unit", "fixed"}, name
        assert isinstance(entry["value"], float) and isinstance(entry["unit"], str)
        assert entry["stderr"] is None or entry["stderr"] > 0
        assert (entry["stderr"] is None) == entry["fixed"], name
    assert set(doc["fits"]) == {"fit-drainage+drag+dlvo"}
    assert doc["fits"]["fit-drainage+drag+dlvo"]["parameters"] == doc["parameters"]


@pytest.mark.slow
def test_the_results_file_is_the_one_ehd_run_writes(global_fit, tmp_path):
    """Options equal to the example's experiment.yaml give the same analysis as ``ehd run``."""
    _, doc, _, out = global_fit
    res = read_results(out)
    ref = read_results(run_analysis(RIGID, "velocities", tmp_path / "run.h5").path)
    assert set(res.analyses) == set(ref.analyses)
    a, b = res.analyses["fit-drainage+drag+dlvo"], ref.analyses["fit-drainage+drag+dlvo"]
    # the same optimum (experiment.yaml starts from other initial values: round-off of the
    # minimiser's stop)
    for name in ("hamaker_constant", "surface_potential_1", "zero_offset", "drag_coefficient__3"):
        assert a.parameters[name].value == pytest.approx(b.parameters[name].value, rel=1e-6)
        assert a.parameters[name].stderr == pytest.approx(b.parameters[name].stderr, rel=1e-4)
    assert set(a.arrays) == set(b.arrays) and a.stages == b.stages
    fb = b.arrays["model_force"].values
    np.testing.assert_allclose(
        a.arrays["model_force"].values, fb, rtol=0, atol=1e-5 * np.abs(fb).max()
    )
    np.testing.assert_array_equal(a.arrays["separation"].values, b.arrays["separation"].values)
    assert len(res.measurements) == 4
    assert [m.metadata["spring_constant"] for m in res.measurements] == [0.12] * 4
    conf = res.configuration
    assert conf["run"] == "fit" and [f["path"] for f in conf["inputs"]] == [
        Path(f).name for f in RIGID_FILES
    ]
    assert conf["experiment_yaml"]["probe"] == {"radius": 5e-6}


def test_single_file_drainage_only(tmp_path, capsys):
    out = tmp_path / "slow.h5"
    rc, doc, _ = _json(
        [
            RIGID_FILES[-1],
            "-o",
            out,
            "--model",
            "drainage",
            "--radius",
            "5e-6",
            "--viscosity",
            "8.9e-4",
            "--spring-constant",
            "0.12",
            "--fit-range",
            "20e-9:3e-7",
            "--segment",
            "approach",
            "--fix",
            "slip_length=0",
            "--free",
            "zero_offset",
        ],
        capsys,
    )
    assert rc == 0 and doc["analysis"] == "fit-drainage" and doc["measurements"] == [0]
    assert "hamaker_constant" not in doc["parameters"]  # no DLVO term
    assert not doc["parameters"]["zero_offset"]["fixed"]
    assert doc["parameters"]["slip_length"]["fixed"]
    rec = read_results(out).analyses["fit-drainage"]
    assert rec.settings["segments"] == ["approach"] and rec.settings["fit_range"] == [20e-9, 3e-7]
    sep = rec.arrays["separation"].values
    assert sep.min() >= 20e-9 and sep.max() <= 3e-7


@pytest.mark.slow
def test_a_fit_that_fails_says_so_with_exit_status_1(tmp_path, capsys):
    """Drainage alone on the slowest curve: slip length and zero offset are not identifiable."""
    out = tmp_path / "slowest.h5"
    rc, doc, _ = _json(
        [
            RIGID_FILES[0],
            "-o",
            out,
            "--model",
            "drainage",
            "--radius",
            "5e-6",
            "--viscosity",
            "8.9e-4",
            "--spring-constant",
            "0.12",
            "--fit-range",
            "20e-9:3e-7",
        ],
        capsys,
    )
    assert rc == 1 and not doc["success"] and doc["status"] != "success"
    assert doc["status"] in ("singular_covariance", "at_bounds") and doc["message"]
    assert read_results(out).analyses["fit-drainage"].status == doc["status"]  # written


@pytest.mark.slow
def test_soft_wall_ehd_fit_of_one_curve(tmp_path, capsys):
    truth = json.loads((SOFT / "truth.json").read_text())
    out = tmp_path / "soft.h5"
    rc, doc, _ = _json(
        [
            SOFT / "pdms_v10000nm_s.tsv",
            "-o",
            out,
            "--model",
            "ehd",
            "--wall",
            "half_space",
            "--radius",
            "1e-5",
            "--viscosity",
            "0.01",
            "--youngs-modulus",
            "3e6",
            "--free",
            "youngs_modulus",
            "--free",
            "zero_offset",
            "--fit-range",
            "5e-9:4e-7",
            "--segment",
            "approach",
            "--contact-method",
            "drainage_fit",
            "--grid-points",
            "24",
        ],
        capsys,
    )  # 24 nodes: a fast, loose fit
    assert rc == 0 and doc["success"], doc["message"]
    assert doc["analysis"] == "fit-ehd-0" and doc["model"] == "ehd"
    e = doc["parameters"]["youngs_modulus"]
    assert e["unit"] == "Pa" and not e["fixed"]
    assert abs(e["value"] - truth["youngs_modulus"]) < 3 * e["stderr"]
    rec = read_results(out).analyses["fit-ehd-0"]
    assert {"model_force", "rigid_force"} <= set(rec.arrays)


@pytest.mark.slow
def test_soft_wall_global_ehd_fit_over_three_speeds(tmp_path, capsys):
    """Three files at three speeds: the main fit is the global one (shared E and zero, ~8 s)."""
    truth = json.loads((SOFT / "truth.json").read_text())
    rc, doc, _ = _json(
        [
            *sorted(SOFT.glob("pdms_v*.tsv")),
            "-o",
            tmp_path / "g.h5",
            "--model",
            "ehd",
            "--wall",
            "half_space",
            "--radius",
            "1e-5",
            "--viscosity",
            "0.01",
            "--segment",
            "approach",
            "--contact-method",
            "drainage_fit",
            "--fit-range",
            "5e-9:4e-7",
            "--grid-points",
            "24",
        ],
        capsys,
    )
    assert rc == 0 and doc["analysis"] == "fit-ehd-global", doc["message"]
    assert doc["measurements"] == [0, 1, 2]
    assert set(doc["fits"]) == {"fit-ehd-global", "fit-ehd-0", "fit-ehd-1", "fit-ehd-2"}
    e = doc["parameters"]["youngs_modulus"]
    assert abs(e["value"] - truth["youngs_modulus"]) < 3 * e["stderr"]


@pytest.mark.slow
def test_sfa_layer_fit_instrument_from_the_files(tmp_path, capsys):
    """SFA profiles (instrument detected from the file's format) recover E and H (~10 s)."""
    truth = json.loads((SFA / "truth.json").read_text())
    rc, doc, _ = _json(
        [
            SFA / "approach_profiles.csv",
            "-o",
            tmp_path / "sfa.h5",
            "--radius",
            "0.014",
            "--viscosity",
            "0.194",
            "--wall",
            "layer",
            "--youngs-modulus",
            "2e6",
            "--poisson-ratio",
            "0.49",
            "--layer-thickness",
            "3e-5",
            "--free",
            "youngs_modulus",
            "--free",
            "layer_thickness",
            "--free",
            "zero_offset",
            "--grid-points",
            "280",
        ],
        capsys,
    )
    assert rc == 0 and doc["analysis"] == "fit-ehd", doc["message"]
    for name in ("youngs_modulus", "layer_thickness"):
        p = doc["parameters"][name]
        assert abs(p["value"] - truth[name]) < 3 * p["stderr"], (name, p)
    assert read_results(tmp_path / "sfa.h5").configuration["experiment_yaml"]["instrument"] == "sfa"


@pytest.mark.slow
def test_config_round_trip(global_fit, tmp_path, capsys):
    """The description stored in a results file, given back as --config, fits the same."""
    _, doc, _, out = global_fit
    stored = dict(read_results(out).configuration["experiment_yaml"])
    cfg = tmp_path / "fit.yaml"
    cfg.write_text(yaml.safe_dump(stored))
    rc, again, _ = _json([*RIGID_FILES, "-o", tmp_path / "again.h5", "--config", cfg], capsys)
    assert rc == 0 and again["parameters"] == doc["parameters"]
    # an option overrides the config key by key
    rc, narrow, _ = _json(
        [
            *RIGID_FILES,
            "-o",
            tmp_path / "narrow.h5",
            "--config",
            cfg,
            "--fit-range",
            "10e-9:",
            "--fix",
            "zero_offset=0",
        ],
        capsys,
    )
    rec = read_results(tmp_path / "narrow.h5").analyses["fit-drainage+drag+dlvo"]
    assert rec.settings["fit_range"] == [10e-9, None]
    assert narrow["parameters"]["zero_offset"] == {
        "value": 0.0,
        "stderr": None,
        "unit": "m",
        "fixed": True,
    }
    assert not narrow["parameters"]["hamaker_constant"]["fixed"]  # the config's free list


@pytest.mark.slow
def test_the_experiment_yaml_itself_is_a_config(tmp_path, capsys):
    rc, doc, _ = _json(
        [*RIGID_FILES[:2], "-o", tmp_path / "two.h5", "--config", RIGID / "experiment.yaml"], capsys
    )  # 'runs' ignored
    assert rc == 0 and doc["measurements"] == [0, 1]


def test_config_errors_name_the_key(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("probe: {radius: 5.0e-6}\nfluid: {viscosity: 0.0}\n")
    rc, _, err = _fit(
        [RIGID_FILES[0], "-o", tmp_path / "x.h5", "--config", cfg, "--spring-constant", "0.12"],
        capsys,
    )
    assert rc == 2 and "bad.yaml: fluid.viscosity" in err and len(err.splitlines()) == 1
    cfg.write_text("probe: {radius: 5.0e-6, colour: red}\nfluid: {viscosity: 1.0e-3}\n")
    rc, _, err = _fit([RIGID_FILES[0], "-o", tmp_path / "x.h5", "--config", cfg], capsys)
    assert rc == 2 and "probe.colour" in err
    assert not (tmp_path / "x.h5").exists()


def test_unknown_parameter_lists_the_allowed_names(tmp_path, capsys):
    rc, _, err = _fit(
        [
            RIGID_FILES[0],
            "-o",
            tmp_path / "x.h5",
            "--radius",
            "5e-6",
            "--viscosity",
            "1e-3",
            "--spring-constant",
            "0.12",
            "--model",
            "drainage+dlvo",
            "--fix",
            "hamakr=1e-20",
        ],
        capsys,
    )
    assert rc == 2 and "--fix: unknown parameter(s) hamakr" in err
    assert "allowed:" in err and "hamaker_constant" in err and "debye_length" in err
    rc, _, err = _fit(
        [
            SOFT / "pdms_v02000nm_s.tsv",
            "-o",
            tmp_path / "x.h5",
            "--radius",
            "1e-5",
            "--viscosity",
            "0.01",
            "--model",
            "ehd",
            "--free",
            "hamaker_constant",
        ],
        capsys,
    )
    assert rc == 2 and "--free: unknown parameter(s) hamaker_constant" in err
    assert "youngs_modulus" in err
    assert not (tmp_path / "x.h5").exists()


def test_unknown_model_component(tmp_path, capsys):
    rc, _, err = _fit(
        [
            RIGID_FILES[0],
            "-o",
            tmp_path / "x.h5",
            "--radius",
            "5e-6",
            "--viscosity",
            "1e-3",
            "--spring-constant",
            "0.12",
            "--model",
            "drainage+dvlo",
            "--free",
            "zero_offset",
        ],
        capsys,
    )
    assert rc == 2 and "dvlo" in err and "known:" in err


@pytest.mark.parametrize(
    "drop, message",
    [
        ("--radius", "no probe radius: give --radius R [m]"),
        ("--viscosity", "no viscosity: give --viscosity MU [Pa s]"),
        ("--spring-constant", "--spring-constant K [N/m]"),
    ],
)
def test_missing_essentials_name_the_option(tmp_path, capsys, drop, message):
    """A model named with a drainage term needs the viscosity before anything is read."""
    opts = {
        "--radius": "5e-6",
        "--viscosity": "1e-3",
        "--spring-constant": "0.12",
        "--model": "drainage+drag+dlvo",
    }
    opts.pop(drop)
    rc, _, err = _fit(
        [RIGID_FILES[0], "-o", tmp_path / "x.h5", *[x for kv in opts.items() for x in kv]], capsys
    )
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.h5").exists()


def test_existing_output_needs_force(tmp_path, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"keep")
    args = [
        RIGID_FILES[-1],
        "-o",
        out,
        "--radius",
        "5e-6",
        "--viscosity",
        "8.9e-4",
        "--spring-constant",
        "0.12",
        "--model",
        "drainage",
        "--fit-range",
        "20e-9:3e-7",
        "--fix",
        "slip_length=0",
    ]
    rc, _, err = _fit(args, capsys)
    assert rc == 2 and "--force" in err and out.read_bytes() == b"keep"
    rc, out_text, _ = _fit([*args, "--force"], capsys)
    assert rc == 0 and "fit-drainage" in out_text and read_results(out).analyses


@pytest.mark.parametrize(
    "bad, message",
    [
        ("3e-7:3e-9", "MIN must be < MAX"),
        ("abc:1e-7", "not a number"),
        ("1e-7", "expected MIN:MAX"),
        (":-1e-9", "MAX must be > 0"),
        (":", "at least one number"),
    ],
)
def test_bad_fit_range(tmp_path, capsys, bad, message):
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "fit",
                RIGID_FILES[0],
                "-o",
                str(tmp_path / "x.h5"),
                "--radius",
                "5e-6",
                "--viscosity",
                "1e-3",
                f"--fit-range={bad}",
            ]
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--fit-range" in err and message in err


def test_missing_input_file(tmp_path, capsys):
    rc, _, err = _fit(
        [tmp_path / "nope.txt", "-o", tmp_path / "x.h5", "--radius", "5e-6", "--viscosity", "1e-3"],
        capsys,
    )
    assert rc == 2 and "nope.txt" in err and "no such file" in err


@pytest.mark.slow
def test_ehd_report_reads_the_output(global_fit, tmp_path, capsys):
    _, _, _, out = global_fit
    assert main(["report", str(out), "-o", str(tmp_path / "fit.pdf")]) == 0
    text = capsys.readouterr().out
    assert "fit:fit-drainage+drag+dlvo" in text and "conservative:fit-drainage+drag+dlvo" in text
    assert (tmp_path / "fit.pdf").read_bytes().startswith(b"%PDF")


# ----------------------------------------------------------------------------- validation
def _junk(tmp_path):
    """A file no loader reads: an option error must come before any file is read."""
    p = tmp_path / "junk.txt"
    p.write_text("not a force curve\n")
    return p


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--fix", "viscosity=-1e-3"], "viscosity = -0.001 Pa s is outside its physical domain"),
        (["--fix", "radius=-1e-5"], "radius = -1e-05 m is outside its physical domain"),
        (["--fix", "radius=6e-6"], "radius given twice: --radius 5e-06 and --fix radius=6e-06"),
        (["--fix", "slip_lenght=0"], "slip_lenght'; allowed: radius"),
        (["--fix", "slip_length=0", "--free", "slip_length"], "both in --fix and --free"),
        (["--model", "drainage", "--wall", "layer"], "--wall apply to --model ehd only"),
        (["--model", "drainage", "--edl", "constant_charge"], "--edl chooses the double-layer"),
        (["--model", "ehd", "--wall", "rigid"], "--wall rigid cannot deform"),
        (["--model", "drainage+ehd"], "'ehd' is a model of its own"),
    ],
)
def test_options_are_validated_before_any_file_is_read(tmp_path, capsys, extra, message):
    rc, _, err = _fit(
        [
            _junk(tmp_path),
            "-o",
            tmp_path / "x.h5",
            "--instrument",
            "afm",
            "--radius",
            "5e-6",
            "--viscosity",
            "1e-3",
            "--spring-constant",
            "0.12",
            *extra,
        ],
        capsys,
    )
    assert rc == 2 and message in err, err
    assert "junk.txt" not in err and not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_fix_refuses_non_finite_values(tmp_path, value):
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "fit",
                str(_junk(tmp_path)),
                "-o",
                str(tmp_path / "x.h5"),
                "--radius",
                "5e-6",
                "--viscosity",
                "1e-3",
                "--fix",
                f"slip_length={value}",
            ]
        )
    assert exc.value.code == 2


@pytest.mark.parametrize(
    "analysis, message",
    [
        ({"fixed": {"viscosity": -1e-3}}, "analysis.fixed: parameter viscosity = -0.001"),
        (
            {"fixed": {"hamakr_constant": 1e-20}},
            "analysis.fixed: unknown parameter 'hamakr_constant'",
        ),
        ({"initial": {"debye_length": 0.0}}, "debye_length = 0.0 m is outside"),
        ({"free": ["slip"]}, "analysis.free: unknown parameter 'slip'"),
        ({"fixed": {"radius": 1e-5}}, "radius is given twice with different values"),
        ({"models": ["drainage+dlvo"]}, "have no drag term: add 'drag' to the model"),
    ],
)
def test_config_values_are_validated_the_same_way(tmp_path, capsys, analysis, message):
    cfg = tmp_path / "fit.yaml"
    doc = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 1e-3},
        "instrument": "afm",
        "analysis": analysis,
    }
    if "models" in analysis:  # the preprocessing keeps the drag, the model has none
        doc["analysis"]["preprocessing"] = [
            "force",
            "split",
            "baseline",
            "velocity",
            "contact",
            "separation",
        ]
    cfg.write_text(yaml.safe_dump(doc))
    rc, _, err = _fit(
        [_junk(tmp_path), "-o", tmp_path / "x.h5", "--config", cfg, "--spring-constant", "0.12"],
        capsys,
    )
    assert rc == 2 and message in err, err
    assert "allowed:" in err or "unknown" not in message
    assert not (tmp_path / "x.h5").exists()


def test_experiment_yaml_is_validated_before_its_files_are_read(tmp_path):
    """``ehd run``'s path: a bad analysis.fixed value stops the run before loading."""
    from ehd_pipeline.errors import ConfigError
    from ehd_pipeline.workflow.experiment import load_experiment

    (tmp_path / "curve.txt").write_text("junk\n")
    (tmp_path / "experiment.yaml").write_text(
        yaml.safe_dump(
            {
                "instrument": "afm",
                "probe": {"radius": 5e-6},
                "fluid": {"viscosity": 1e-3},
                "analysis": {"fixed": {"viscosity": -1e-3}},
                "runs": {"r": {"files": ["curve.txt"]}},
            }
        )
    )
    with pytest.raises(ConfigError, match="physical domain"):
        run_analysis(load_experiment(tmp_path), "r", tmp_path / "out.h5")


@pytest.mark.slow
def test_default_model_describes_data_with_drag(tmp_path, capsys):
    """The default model (drainage+drag+dlvo) on curves whose preprocessing keeps the drag:
    the drag per curve is recovered (generator 2e-6 N s/m) and chi-square ~ 1, not the
    +-57 sigma approach/retract residuals of a model without drag."""
    rc, doc, err = _json(
        [
            *RIGID_FILES,
            "-o",
            tmp_path / "d.h5",
            "--radius",
            "5e-6",
            "--viscosity",
            "8.9e-4",
            "--spring-constant",
            "0.12",
            "--electrolyte-concentration",
            "1.0",
            "--temperature",
            "298.15",
            "--fit-range",
            "3e-9:3e-7",
            "--fix",
            "zero_offset=0",
        ],
        capsys,
    )
    assert doc["analysis"] == "fit-drainage+drag+dlvo", doc
    assert "points fitted" in err
    p = doc["parameters"]
    assert "surface_potential_product" in p and "surface_potential_1" not in p
    assert p["surface_potential_product"]["stderr"] is not None  # not degenerate
    assert doc["redchi"] < 1.5, doc["message"]
    d = p["drag_coefficient__3"]
    assert abs(d["value"] - TRUTH["drag_coefficient"]) < 3 * d["stderr"]
    assert rc == (0 if doc["status"] in ("success", "at_physical_bound") else 1)
