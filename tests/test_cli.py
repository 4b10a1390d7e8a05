"""The ``ehd info`` and ``ehd convert`` subcommands: output, JSON schema, errors, exit status."""

import json
import subprocess
import sys

import numpy as np
import pytest

import ehd_pipeline
from ehd_pipeline import FormatError, ForceCurve, MissingMetadataError
from ehd_pipeline.cli import main
from ehd_pipeline.data import file_sha256
from ehd_pipeline.io import registry
from ehd_pipeline.io.results import read_results

BRUKER = "20200904_Egel4-Z1.0_00025.spm"
JPK_NO_K = "fmt-jpk-fd_single-modified_2023.jpk-force"


# A test double of a loader: a JSON file {"n": [n_approach, n_retract], "spring_constant": k?}
# that refuses, as real loaders do, to load without a spring constant.
def _fake_load(path, **overrides):
    spec = json.loads(path.read_text())
    meta = {"instrument": "fake", "speed_approach": 1e-6}
    if "spring_constant" in spec:
        meta["spring_constant"] = spec["spring_constant"]
    meta.update(overrides)
    missing = [k for k in ["spring_constant", *spec.get("needs", [])] if k not in meta]
    if missing:
        raise MissingMetadataError(missing, path)
    out = []
    for i, (na, nr) in enumerate(spec["curves"]):
        n = na + nr
        out.append(
            ForceCurve(
                {
                    "time": np.arange(n) * 1e-3,
                    "height_piezo": np.r_[np.linspace(2e-6, 1e-6, na), np.linspace(1e-6, 2e-6, nr)],
                    "deflection": np.linspace(0, 1e-8, n),
                    "segment": np.repeat([0, 1], [na, nr]),
                },
                {**meta, "index": i},
            )
        )
    return out


FAKE = registry.FormatDescription(
    name="fake-json",
    label="test double",
    suffixes=(".fake",),
    detect=lambda p: False,
    loader=_fake_load,
)


@pytest.fixture
def fake(tmp_path, monkeypatch):
    monkeypatch.setitem(registry.formats(), "fake-json", FAKE)

    def make(name, curves=((3, 2),), spring_constant=0.05, needs=()):
        spec = {"curves": [list(c) for c in curves], "needs": list(needs)}
        if spring_constant is not None:
            spec["spring_constant"] = spring_constant
        path = tmp_path / name
        path.write_text(json.dumps(spec))
        return path

    return make


def _json_lines(out):
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def test_info_json_schema(fake, capsys):
    a = fake("a.fake", curves=[(3, 2), (4, 4)])
    b = fake("b.fake", spring_constant=None)
    assert main(["info", "--json", str(a), str(b)]) == 0
    da, db = _json_lines(capsys.readouterr().out)
    assert da["path"] == str(a) and da["format"] == "fake-json"
    assert [c["index"] for c in da["curves"]] == [0, 1]
    c0, c1 = da["curves"]
    assert c0["n_points"] == 5 and c0["segments"] == {"0": 3, "1": 2}
    assert c1["n_points"] == 8 and c1["segments"] == {"0": 4, "1": 4}
    assert c0["spring_constant"] == 0.05 and c0["sensitivity"] is None
    assert c0["missing"] == [] and c0["kind"] == "force_curve"
    assert c0["metadata"]["instrument"] == "fake"
    # no spring constant: still described, the key listed as missing, no placeholder leaks
    (cb,) = db["curves"]
    assert cb["n_points"] == 5 and cb["segments"] == {"0": 3, "1": 2}
    assert cb["missing"] == ["spring_constant"]
    assert cb["spring_constant"] is None and "spring_constant" not in cb["metadata"]


def test_info_with_spring_constant_option(fake, capsys):
    b = fake("b.fake", spring_constant=None)
    assert main(["info", "--json", "--spring-constant", "0.2", str(b)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    assert d["curves"][0]["spring_constant"] == 0.2 and d["curves"][0]["missing"] == []


def test_info_text_output(fake, capsys):
    b = fake("b.fake", spring_constant=None)
    assert main(["info", str(b)]) == 0
    out = capsys.readouterr().out
    assert "fake-json" in out and "approach 3, retract 2" in out
    assert "missing: spring_constant" in out and "--spring-constant K [N/m]" in out


def test_info_reports_bad_files_and_continues(fake, tmp_path, capsys):
    good = fake("a.fake")
    unknown = tmp_path / "notes.xyz"
    unknown.write_text("hello")
    missing = tmp_path / "nope.fake"
    assert main(["info", "--json", str(missing), str(unknown), str(good)]) == 2
    cap = capsys.readouterr()
    d_missing, d_unknown, d_good = _json_lines(cap.out)
    assert "not found" in d_missing["error"] and "unknown file format" in d_unknown["error"]
    assert d_good["curves"][0]["n_points"] == 5
    *errors, last = cap.err.strip().splitlines()
    assert len(errors) == 2 and all(e.startswith("ehd info: error: ") for e in errors)
    assert str(missing) in errors[0] and str(unknown) in errors[1]
    assert last.startswith("ehd info: 2 of 3 files could not be read and were skipped")
    assert last.endswith(f"{missing}, {unknown}") and str(good) not in last
    assert "Traceback" not in cap.err


def test_info_on_a_globbed_data_folder_skips_its_notes(shared_afm, capsys):
    """`ehd info folder/*` on the real data folder: its PROVENANCE.md is named as skipped with
    the reason, the instrument file beside it is described, the exit status is 2."""
    notes = shared_afm("PROVENANCE.md")
    ibw = shared_afm("fmt-igor-fd_SiN_FD_plot.ibw")
    assert main(["info", str(notes), str(ibw)]) == 2
    cap = capsys.readouterr()
    assert f"{ibw}: asylum-ibw" in cap.out and "2016 points" in cap.out
    error, last = cap.err.strip().splitlines()
    assert error.startswith(f"ehd info: error: {notes}: unknown file format (suffix '.md'")
    assert "1 of 2 files could not be read and were skipped" in last and str(notes) in last


def test_debug_shows_the_exception(tmp_path):
    with pytest.raises(FormatError):
        main(["--debug", "info", str(tmp_path / "nope.fake")])
    with pytest.raises(FormatError):
        main(["info", "--debug", str(tmp_path / "nope.fake")])


def test_convert_all_curves_of_all_files_into_one_file(fake, tmp_path, capsys):
    a = fake("a.fake", curves=[(3, 2), (4, 4)])
    b = fake("b.fake", spring_constant=None)
    out = tmp_path / "res" / "out.h5"
    assert main(["convert", str(a), str(b), "-o", str(out), "--spring-constant", "0.07"]) == 0
    assert "3 measurement(s) from 2 file(s)" in capsys.readouterr().out
    res = read_results(out)
    expected = _fake_load(a, spring_constant=0.07) + _fake_load(b, spring_constant=0.07)
    assert len(res.measurements) == 3
    for m, e in zip(res.measurements, expected):
        for col, values in e.columns.items():
            np.testing.assert_array_equal(m.columns[col], values)
        assert m.metadata["spring_constant"] == 0.07
    # provenance filled in where the loader gave none
    assert [m.metadata["path"] for m in res.measurements] == [str(a), str(a), str(b)]
    assert [m.metadata["index"] for m in res.measurements] == [0, 1, 0]
    assert res.measurements[2].metadata["sha256"] == file_sha256(b)
    assert res.measurements[0].metadata["format"] == "fake-json"
    cfg = res.configuration
    assert cfg["command"] == "ehd convert"
    assert cfg["metadata_overrides"] == {"spring_constant": 0.07}
    assert [i["sha256"] for i in cfg["inputs"]] == [file_sha256(a), file_sha256(b)]


def test_convert_missing_metadata_names_key_and_option(fake, tmp_path, capsys):
    b = fake("b.fake", spring_constant=None)
    out = tmp_path / "out.h5"
    assert main(["convert", str(b), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "spring_constant" in err and "--spring-constant" in err and str(b) in err
    assert not out.exists() and list(tmp_path.iterdir()) == [b]


def test_convert_refuses_existing_output_without_force(fake, tmp_path, capsys):
    a = fake("a.fake")
    out = tmp_path / "out.h5"
    assert main(["convert", str(a), "-o", str(out)]) == 0
    before = out.read_bytes()
    assert main(["convert", str(a), "-o", str(out), "--spring-constant", "1"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and str(out) in err
    assert out.read_bytes() == before
    assert main(["convert", str(a), "-o", str(out), "--spring-constant", "1", "--force"]) == 0
    assert read_results(out).measurements[0].metadata["spring_constant"] == 1.0


def test_convert_bad_inputs(fake, tmp_path, capsys):
    out = tmp_path / "out.h5"
    unknown = tmp_path / "x.unknownsuffix"
    unknown.write_bytes(b"\x00\x01")
    for bad, words in ((tmp_path / "missing.fake", "not found"), (unknown, "unknown file format")):
        assert main(["convert", str(bad), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("ehd convert: error: ") and words in err and str(bad) in err
        assert len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("value", ["-1", "0", "abc", "nan"])
def test_bad_option_values_are_usage_errors(fake, value, capsys):
    with pytest.raises(SystemExit) as info:
        main(["info", "--spring-constant", value, "x.fake"])
    assert info.value.code == 2
    assert "--spring-constant" in capsys.readouterr().err


def test_results_file_is_described_by_info(fake, tmp_path, capsys):
    a = fake("a.fake", curves=[(3, 2), (1, 1)])
    out = tmp_path / "out.h5"
    main(["convert", str(a), "-o", str(out)])
    capsys.readouterr()
    assert main(["info", "--json", str(out)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    assert d["format"] == "ehd-results/1" and d["analyses"] == []
    assert [c["n_points"] for c in d["curves"]] == [5, 2]


def test_installed_entry_point_one_line_error(tmp_path):
    """Through a real process: exit status 2, one line, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "ehd_pipeline.cli", "info", str(tmp_path / "gone.jpk-force")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"ehd info: error: {tmp_path / 'gone.jpk-force'}: file not found; check the path"
    ]


# -- real instrument files ----------------------------------------------------
def test_info_and_convert_real_bruker_file(shared_afm, tmp_path, capsys):
    path = shared_afm(BRUKER)
    assert main(["info", "--json", str(path)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    (c,) = d["curves"]
    # PROVENANCE.md: 1024 approach + 1024 retract, k = 0.1332 N/m, 27.39 nm/V
    assert c["segments"] == {"0": 1024, "1": 1024} and c["n_points"] == 2048
    assert c["spring_constant"] == pytest.approx(0.1332)
    assert c["sensitivity"] == pytest.approx(27.39e-9)
    assert c["missing"] == []
    out = tmp_path / "bruker.h5"
    assert main(["convert", str(path), "-o", str(out)]) == 0
    (back,) = read_results(out).measurements
    (orig,) = ehd_pipeline.load(path)
    for col, values in orig.columns.items():
        np.testing.assert_array_equal(back.columns[col], values)
    assert back.metadata["sha256"] == file_sha256(path)
    np.testing.assert_array_equal(back.force, orig.force)


def test_real_jpk_file_without_spring_constant(shared_afm, tmp_path, capsys):
    path = shared_afm(JPK_NO_K)
    assert main(["info", "--json", str(path)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    (c,) = d["curves"]
    assert c["missing"] == ["spring_constant"] and c["spring_constant"] is None
    assert c["segments"] == {"0": 10000, "1": 10000}
    out = tmp_path / "jpk.h5"
    assert main(["convert", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "spring_constant" in err and "--spring-constant" in err
    assert main(["convert", str(path), "-o", str(out), "--spring-constant", "0.05"]) == 0
    (back,) = read_results(out).measurements
    assert back.metadata["spring_constant"] == 0.05 and len(back) == 20000


def test_info_and_convert_on_results_files_with_film_profiles(fake, tmp_path, capsys):
    from ehd_pipeline import FilmProfiles
    from ehd_pipeline.io.results import write_results

    fp = FilmProfiles(
        np.linspace(0, 1e-5, 5),
        np.array([0.0, 1.0, 2.0]),
        np.full((3, 5), 1e-7),
        series={"time": [0.0, 1.0], "force": [0.0, 1e-6]},
        metadata={"radius_of_curvature": 0.014},
    )
    sfa = write_results(tmp_path / "sfa.h5", measurements=[fp])
    assert main(["info", "--json", str(sfa)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    (c,) = d["curves"]
    assert c["kind"] == "film_profiles" and (c["n_t"], c["n_r"], c["n_points"]) == (3, 5, 15)
    assert c["series"] == ["time", "force"] and c["missing"] == []
    assert c["metadata"] == {"radius_of_curvature": 0.014}
    # results files are valid inputs of convert: merge them with an instrument file
    a = fake("a.fake")
    merged = tmp_path / "merged.h5"
    assert main(["convert", str(sfa), str(a), "-o", str(merged)]) == 0
    res = read_results(merged)
    assert isinstance(res.measurements[0], FilmProfiles)
    np.testing.assert_array_equal(res.measurements[0].h, fp.h)
    assert res.measurements[0].metadata["path"] == str(sfa)
    assert res.configuration["inputs"][0]["format"] == "ehd-results"
    assert isinstance(res.measurements[1], ForceCurve)


def test_generic_text_file_lacking_metadata(tmp_path, capsys):
    """With the registered text loader: deflection in volts, no k and no sensitivity in the file."""
    path = tmp_path / "curve.txt"
    path.write_text(
        "# instrument: home-built\n"
        "time [s], height_piezo [nm], deflection [V], segment\n"
        "0.0, 1500.0, 0.00, approach\n0.1, 1400.0, 0.10, approach\n"
        "0.2, 1300.0, 0.50, approach\n0.3, 1400.0, 0.20, retract\n"
        "0.4, 1500.0, 0.00, retract\n"
    )
    assert main(["info", "--json", str(path)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    (c,) = d["curves"]
    assert c["missing"] == ["sensitivity", "spring_constant"]
    assert c["segments"] == {"0": 3, "1": 2}
    assert c["spring_constant"] is None and c["sensitivity"] is None
    out = tmp_path / "out.h5"
    assert main(["convert", str(path), "-o", str(out), "--spring-constant", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "'sensitivity'" in err and "--sensitivity S [m/V]" in err
    assert (
        main(
            [
                "convert",
                str(path),
                "-o",
                str(out),
                "--spring-constant",
                "0.1",
                "--sensitivity",
                "2e-8",
            ]
        )
        == 0
    )
    (curve,) = read_results(out).measurements
    np.testing.assert_allclose(
        curve.deflection, np.array([0, 0.1, 0.5, 0.2, 0]) * 2e-8, rtol=1e-12, atol=1e-30
    )
    np.testing.assert_allclose(curve.force, 0.1 * curve.deflection, rtol=1e-12)
    assert curve.metadata["sha256"] == file_sha256(path)


def test_other_missing_metadata_via_meta_option(fake, tmp_path, capsys):
    a = fake("a.fake", needs=["rate"])
    assert main(["info", "--json", str(a)]) == 0
    (d,) = _json_lines(capsys.readouterr().out)
    assert d["curves"][0]["missing"] == ["rate"] and "rate" not in d["curves"][0]["metadata"]
    out = tmp_path / "out.h5"
    assert main(["convert", str(a), "-o", str(out)]) == 2
    assert "--meta rate=VALUE [Hz]" in capsys.readouterr().err
    assert (
        main(
            [
                "convert",
                str(a),
                "-o",
                str(out),
                "--meta",
                "rate=2000",
                "--meta",
                "instrument=home-built",
                "--meta",
                "grid-index-x=3",
            ]
        )
        == 0
    )
    meta = read_results(out).measurements[0].metadata
    assert (meta["rate"], meta["instrument"], meta["grid_index_x"]) == (2000.0, "home-built", 3)


@pytest.mark.parametrize(
    "bad", ["colour=red", "rate", "rate=fast", "rate=inf", "index=1.5", "spring_constant=-1"]
)
def test_bad_meta_options_are_usage_errors(bad, capsys):
    with pytest.raises(SystemExit) as info:
        main(["convert", "x.fake", "-o", "y.h5", "--meta", bad])
    assert info.value.code == 2
    assert "--meta" in capsys.readouterr().err


def test_info_hides_metadata_derived_from_placeholders(shared_afm):
    """The edited JPK file lacks k: its setpoint in N (volts x k x sensitivity) is unknown too."""
    from ehd_pipeline._commands.info import describe

    path = shared_afm("fmt-jpk-fd_single-modified_2023.jpk-force")
    (curve,) = describe(path)["curves"]
    assert curve["missing"] == ["spring_constant"]
    assert "setpoint" not in curve["metadata"] and "spring_constant" not in curve["metadata"]
    (with_k,) = describe(path, {"spring_constant": 0.05})["curves"]
    assert with_k["missing"] == [] and with_k["metadata"]["setpoint"] > 0


# -- import cost: the parser build and ``import ehd_pipeline`` stay light ------------------
HEAVY = ("numpy", "scipy", "h5py", "lmfit", "matplotlib", "pandas", "numba")


def _imported_heavy(code: str) -> dict:
    """Run ``code`` in a fresh interpreter; the heavy top-level packages it imported."""
    probe = (
        code + "\nimport json, sys\n"
        f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_help_of_every_subcommand_imports_no_heavy_package():
    """``ehd --help`` and ``ehd COMMAND --help`` build the whole parser and format every
    help text without importing numpy, scipy, h5py, lmfit, matplotlib or pandas (those
    load inside a command's ``run``); a top-level heavy import in any ``_commands``
    module fails this test."""
    code = (
        "import argparse\n"
        "from ehd_pipeline.cli import SUBCOMMANDS, build_parser\n"
        "parser = build_parser()\n"
        "text = parser.format_help()\n"
        "sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))\n"
        "assert set(sub.choices) == set(SUBCOMMANDS), sorted(sub.choices)\n"
        "for p in sub.choices.values():\n"
        "    text += p.format_help()\n"
    )
    assert _imported_heavy(code) == []
    # the probe does see a heavy import when there is one
    assert _imported_heavy(code + "import ehd_pipeline.io.results\n") == ["h5py", "numpy"]


def test_import_package_is_light_and_public_names_resolve():
    assert _imported_heavy("import ehd_pipeline") == []
    assert (
        _imported_heavy("from ehd_pipeline import EhdError, FormatError, MissingMetadataError")
        == []
    )
    # the lazily exported names are the real objects, importable and listed
    from ehd_pipeline.data import FilmProfiles, ForceCurve as FC
    from ehd_pipeline.io.registry import load
    from ehd_pipeline.solver.core import solve
    from ehd_pipeline.solver.scene import Scene

    assert (ehd_pipeline.load, ehd_pipeline.solve, ehd_pipeline.Scene) == (load, solve, Scene)
    assert (ehd_pipeline.ForceCurve, ehd_pipeline.FilmProfiles) == (FC, FilmProfiles)
    assert set(ehd_pipeline.__all__) <= set(dir(ehd_pipeline))
    assert isinstance(ehd_pipeline.__version__, str) and ehd_pipeline.__version__
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        ehd_pipeline.nonexistent  # noqa: B018


def test_version_option_prints_the_installed_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"ehd_pipeline {ehd_pipeline.__version__}\n"
    assert ehd_pipeline.io.formats is registry.formats  # subpackages are attributes


def test_convert_force_only_file_needs_no_spring_constant(shared_afm, tmp_path, capsys):
    """The AFM Workshop CSV stores force in N (PROVENANCE.md): nothing to convert with k."""
    path = shared_afm("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv")
    out = tmp_path / "aw.h5"
    assert main(["convert", str(path), "-o", str(out)]) == 0
    (back,) = read_results(out).measurements
    orig = ehd_pipeline.load(path)[0]
    assert "spring_constant" not in back.metadata and len(back) == 2030
    np.testing.assert_array_equal(back.force, orig.force)
    with pytest.raises(MissingMetadataError):  # a deflection still needs k, and says so
        back.deflection
