"""Project hygiene: CI runs the README's commands; every benchmark report records its provenance."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    """The last line of ``.ci/run`` (install, ``ruff check .``, ``ruff format --check .``,
    pytest) is in the README verbatim."""
    command = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert "ruff check ." in command and "ruff format --check ." in command
    assert "pytest" in command
    assert command in (ROOT / "README.md").read_text().splitlines()


def _load(name):
    import importlib.util

    path = ROOT / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_benchmark_writes_its_report_with_the_provenance_header():
    run = _load("run")
    names = set(run.benchmarks())
    assert {"startup", "load_speed", "solver_accuracy", "decouple_speed"} <= names
    assert not {n for n in names if n.startswith("_")} and "run" not in names
    for name, script in run.benchmarks().items():
        text = script.read_text(encoding="utf-8")
        assert "save_report(" in text or "write_report(" in text, name
        assert "REPORT.write_text" not in text, name
        assert run.summary(script), f"{name} has no docstring"


def test_runner_dry_run_and_arguments(capsys):
    run = _load("run")
    assert run.main(["--dry-run", "--only", "startup", "--", "--repeat", "2"]) == 0
    assert capsys.readouterr().out.splitlines() == ["== startup: benchmarks/startup.py --repeat 2"]
    with pytest.raises(SystemExit):  # extra arguments are for exactly one benchmark
        run.main(["--dry-run", "--", "--repeat", "2"])
    with pytest.raises(SystemExit):
        run.main(["--only", "no_such_benchmark"])


def test_save_report_puts_commit_command_machine_under_the_title(tmp_path):
    prov = _load("_provenance")
    out = prov.save_report(
        tmp_path / "r.md",
        ["# Title", "", "body"],
        argv=[str(ROOT / "benchmarks" / "startup.py"), "--repeat", "3"],
    )
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "# Title" and lines[-1] == "body"
    head = "\n".join(lines[1:7])
    assert "- Commit: `" in head and "- Machine: " in head and "Python " in head
    assert "- Command: `python benchmarks/startup.py --repeat 3`" in head
    commit = head.split("- Commit: `", 1)[1].split("`", 1)[0]
    assert commit == prov.commit() and commit != "unknown"
    with pytest.raises(ValueError, match="title"):
        prov.save_report(tmp_path / "x.md", ["no title"])
