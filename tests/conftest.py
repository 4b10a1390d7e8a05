"""Shared fixtures: the real instrument files in ``../shared/data/afm``.

Tests that need them skip with a clear reason when the folder is absent,
except under CI (``CI=true``), where their absence is a failure.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_AFM = (REPO_ROOT / ".." / "shared" / "data" / "afm").resolve()


def _under_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def shared_file(name: str) -> Path:
    """Path of a shared real file; skip (locally) or fail (CI) when absent."""
    path = SHARED_AFM / name
    if not path.is_file():
        msg = (
            f"real instrument file {name} not found in {SHARED_AFM} "
            "(the shared data folder beside the repository)"
        )
        if _under_ci():
            pytest.fail(msg + "; under CI the shared data must be present")
        pytest.skip(msg)
    return path


@pytest.fixture
def shared_afm():
    """Callable fixture: ``shared_afm("file-name")`` -> Path."""
    return shared_file
