"""experiment.yaml: schema validation errors name the key; runs resolve files; discovery."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ehd_pipeline.errors import ConfigError
from ehd_pipeline.workflow import (
    discover_experiments,
    experiment_schema,
    load_experiment,
    validate_experiment,
)

REPO = Path(__file__).resolve().parents[2]

VALID = {
    "instrument": "afm",
    "probe": {"radius": 5e-6},
    "fluid": {"viscosity": 8.9e-4, "temperature": 298.15, "electrolyte_concentration": 1.0},
    "wall": {"material": "silica", "model": "rigid"},
    "metadata": {"spring_constant": 0.1},
    "analysis": {"models": ["drainage+dlvo"], "fit_range": {"min": 1e-9, "max": 3e-7}},
    "runs": {"fast": {"files": ["*.txt"]}},
}


def _with(path, value):
    """A copy of VALID with the dotted key ``path`` set to ``value`` (None deletes it)."""
    import copy

    doc = copy.deepcopy(VALID)
    keys = path.split(".")
    d = doc
    for k in keys[:-1]:
        d = d[k]
    if value is None:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value
    return doc


def test_valid_document_passes():
    assert validate_experiment(VALID) is VALID


@pytest.mark.parametrize(
    "path, value, needle",
    [
        ("probe", None, "missing required key probe"),
        ("probe.radius", None, "missing required key probe.radius"),
        ("probe.radius", -1.0, "probe.radius"),
        ("probe.diameter", 1e-5, "unknown key probe.diameter"),
        ("fluid.viscosity", "water", "fluid.viscosity"),
        ("fluid.viscosity", 0.0, "fluid.viscosity"),
        ("instrument", "stm", "instrument"),
        ("wall.model", "jelly", "wall.model"),
        ("wall.poisson_ratio", 0.7, "wall.poisson_ratio"),
        ("metadata.spring_constant", -0.1, "metadata.spring_constant"),
        ("metadata.colour", "red", "unknown key metadata.colour"),
        ("analysis.fit_range.max", -1.0, "analysis.fit_range.max"),
        ("analysis.models", [], "analysis.models"),
        ("runs.fast.files", [], "runs.fast.files"),
        ("runs.fast", {"file": ["a.txt"]}, "runs.fast"),
        ("runs", {}, "runs"),
        ("colour", "red", "unknown key colour"),
    ],
)
def test_schema_errors_name_the_key(path, value, needle):
    with pytest.raises(ConfigError) as exc:
        validate_experiment(_with(path, value), "exp/experiment.yaml")
    msg = str(exc.value)
    assert needle in msg
    assert msg.startswith("exp/experiment.yaml: ")


def test_yaml_numbers_without_a_dot_are_numbers_and_quoted_ones_get_a_hint(tmp_path):
    folder = tmp_path / "e"
    folder.mkdir()
    (folder / "a.txt").write_text("x")
    (folder / "experiment.yaml").write_text(
        "instrument: afm\nprobe: {radius: 5e-6}\nfluid: {viscosity: 1.0e-3}\n"
        "runs: {r: {files: [a.txt]}}\n"
    )
    assert load_experiment(folder).config["probe"]["radius"] == 5e-6
    (folder / "experiment.yaml").write_text(
        "instrument: afm\nprobe: {radius: '5e-6'}\nfluid: {viscosity: 1.0e-3}\n"
        "runs: {r: {files: [a.txt]}}\n"
    )
    with pytest.raises(
        ConfigError,
        match=r"probe\.radius: '5e-6' is not of type 'number'.*"
        r"remove the quotes",
    ):
        load_experiment(folder)


def test_bad_run_name_is_refused():
    doc = _with("runs", {"bad/name": {"files": ["a.txt"]}})
    with pytest.raises(ConfigError, match="run name 'bad/name'"):
        validate_experiment(doc)


def test_schema_ships_with_the_package():
    schema = experiment_schema()
    assert set(schema["required"]) == {"instrument", "probe", "runs"}


def _write(folder: Path, doc, files=("a.txt", "b.txt")) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in files:
        (folder / f).write_text("x\n")
    (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
    return folder


def test_runs_resolve_globs_and_merge_analysis(tmp_path):
    doc = _with(
        "runs",
        {
            "all": {"files": ["*.txt"]},
            "one": {"files": ["b.txt"], "analysis": {"fit_range": {"max": 1e-7}}},
        },
    )
    exp = load_experiment(_write(tmp_path / "e1", doc), root=tmp_path)
    assert exp.ident == "e1"
    assert [p.name for p in exp.run("all").files] == ["a.txt", "b.txt"]
    one = exp.run("one")
    assert one.analysis["fit_range"] == {"min": 1e-9, "max": 1e-7}  # updated key by key
    assert one.analysis["models"] == ["drainage+dlvo"]
    with pytest.raises(ConfigError, match="no run named 'nope'"):
        exp.run("nope")


def test_a_pattern_matching_nothing_names_the_key(tmp_path):
    doc = _with("runs", {"r": {"files": ["a.txt", "missing_*.txt"]}})
    with pytest.raises(
        ConfigError, match=r"runs\.r\.files\[1\]: 'missing_\*\.txt' matches no file"
    ):
        load_experiment(_write(tmp_path / "e", doc))


def test_patterns_may_not_leave_the_folder(tmp_path):
    doc = _with("runs", {"r": {"files": ["../e/a.txt"]}})
    with pytest.raises(ConfigError, match="stay inside"):
        load_experiment(_write(tmp_path / "e", doc))


def test_invalid_yaml_and_missing_sidecar(tmp_path):
    (tmp_path / "e").mkdir()
    with pytest.raises(ConfigError, match="not an experiment folder"):
        load_experiment(tmp_path / "e")
    (tmp_path / "e" / "experiment.yaml").write_text("probe: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_experiment(tmp_path / "e")


def test_discovery_finds_nested_folders_and_skips_hidden(tmp_path):
    _write(tmp_path / "a", VALID)
    _write(tmp_path / "group" / "b", VALID)
    _write(tmp_path / "_scratch" / "c", VALID)
    _write(tmp_path / ".hidden", VALID)
    found = [p.relative_to(tmp_path).as_posix() for p in discover_experiments(tmp_path)]
    assert found == ["a", "group/b"]


def test_the_raw_examples_are_valid():
    idents = [
        load_experiment(f, root=REPO / "raw_examples").ident
        for f in discover_experiments(REPO / "raw_examples")
    ]
    assert idents == [
        "afm_rigid_electrolyte",
        "afm_soft_pdms",
        "sfa_dynamic_soft_film",
        "sfa_feco_soft_oil",
        "sfa_soft_layer_oil",
    ]


def test_workflow_config_schema_names_the_key(tmp_path):
    from snakemake.utils import validate

    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    validate(dict(config), str(REPO / "config" / "config.schema.yaml"))
    bad = dict(config, output_dir="elsewhere")
    with pytest.raises(Exception, match="output_dir"):
        validate(bad, str(REPO / "config" / "config.schema.yaml"))
    bad = dict(config, results="/tmp/out")
    with pytest.raises(Exception, match="results"):
        validate(bad, str(REPO / "config" / "config.schema.yaml"))
