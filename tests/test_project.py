"""Project hygiene: CI runs the README's commands."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    """The last line of ``.ci/run`` (install, ``ruff check .``, pytest) is in the README verbatim."""
    command = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert "ruff check ." in command and "pytest" in command
    assert command in (ROOT / "README.md").read_text().splitlines()
