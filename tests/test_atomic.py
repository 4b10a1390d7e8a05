"""Temporary files of killed writes are removed by the next write of the same output."""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from ehd_pipeline import _atomic
from ehd_pipeline._atomic import atomic_path, remove_stale_temporaries
from ehd_pipeline.errors import ResultsFileError


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_next_write_removes_the_temporaries_of_dead_writers_only(tmp_path):
    out = tmp_path / "run.h5"
    host = _atomic._HOST
    killed = tmp_path / f".run.h5.{host}.{_dead_pid()}.0badc0de.tmp"
    live = tmp_path / f".run.h5.{host}.{os.getpid()}.0000beef.tmp"  # a writer still running
    other_host = tmp_path / ".run.h5.elsewhere.1.00000001.tmp"  # cannot be checked: kept
    old_format = tmp_path / ".run.h5.0123456789ab.tmp"
    unrelated = tmp_path / ".other.h5.x.1.00000002.tmp"
    for f in (killed, live, other_host, old_format, unrelated):
        f.write_bytes(b"partial")
    aged = time.time() - 2 * _atomic.STALE_AFTER_S
    os.utime(old_format, (aged, aged))
    with atomic_path(out) as tmp:
        assert tmp.name.startswith(f".run.h5.{host}.{os.getpid()}.")
        tmp.write_bytes(b"done")
    assert out.read_bytes() == b"done"
    assert not killed.exists() and not old_format.exists()
    assert live.exists() and other_host.exists() and unrelated.exists()
    assert remove_stale_temporaries(out) == []


def test_failed_write_leaves_nothing(tmp_path):
    out = tmp_path / "x.csv"
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    out.write_text("old")
    with pytest.raises(ResultsFileError), atomic_path(out):
        pass
