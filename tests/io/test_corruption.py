"""Corrupted copies of every shared real file: a clean load or an EhdError, never a crash or a hang.

For each file in the shared data folder that :func:`ehd_pipeline.load`
dispatches on (whatever loaders are registered), hypothesis writes
corrupted copies with the same name to a temporary folder:

* truncated at a random offset,
* random byte ranges overwritten with random bytes,
* random bytes of random length,

plus the empty file. Every outcome must be a list of ForceCurve objects
or an :class:`~ehd_pipeline.errors.EhdError`; any other exception fails.
A corrupted copy is rewritten at the same path for every example, which
also checks that no loader serves stale cached content.

Hangs: a SIGALRM timer interrupts a load that runs longer than
``HANG_LIMIT_S`` (about 100 times a normal load) and the example fails.
The interrupt derives from KeyboardInterrupt, which no loader may
swallow; the timer also sets a flag in case library code catches it
anyway. This is a bound against infinite loops, not a speed requirement;
hypothesis' own ``deadline`` is off so that a busy machine cannot make
the test flaky.
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ehd_pipeline as ehd
from ehd_pipeline import EhdError, ForceCurve

#: The shared data folder (the same as tests/conftest.py's; absent -> shared_afm skips or fails).
SHARED_AFM = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "afm").resolve()
HANG_LIMIT_S = 10.0

#: Metadata the formats without calibration need, so that their parsers are exercised.
OVERRIDES = {
    ".txt": {"spring_constant": 0.1, "sensitivity": 20.0, "rate": 500.0},
    ".csv": {"rate": 1000.0},
}

FILES = (
    sorted(p.name for p in SHARED_AFM.glob("*") if p.is_file() and p.suffix != ".md")
    if SHARED_AFM.is_dir()
    else ["fmt-jpk-fd_spot3-0192.jpk-force"]
)  # skips/fails via shared_afm

#: Examples per file and kind of corruption; ``EHD_FUZZ_EXAMPLES=500`` runs a deeper, random
#: (not derandomized) search locally.
N_EXAMPLES = int(os.environ.get("EHD_FUZZ_EXAMPLES", "12"))
FUZZ = settings(
    max_examples=N_EXAMPLES,
    deadline=None,
    derandomize="EHD_FUZZ_EXAMPLES" not in os.environ,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class Hang(KeyboardInterrupt):
    """Raised by the alarm when a load takes longer than HANG_LIMIT_S."""


@contextmanager
def hang_guard(limit_s=HANG_LIMIT_S):
    if threading.current_thread() is not threading.main_thread():  # pragma: no cover
        yield {"fired": False}
        return
    state = {"fired": False}

    def on_alarm(signum, frame):
        state["fired"] = True
        raise Hang(f"load did not finish within {limit_s} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    # re-fire every second in case library code swallows the first interrupt
    signal.setitimer(signal.ITIMER_REAL, limit_s, 1.0)
    try:
        yield state
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def check_outcome(path, overrides):
    """Load ``path``: a list of ForceCurve or an EhdError; anything else fails."""
    with hang_guard() as state:
        try:
            result = ehd.load(path, **overrides)
        except EhdError:
            result = None
        except Hang:
            pytest.fail(f"{path.name}: load hung (> {HANG_LIMIT_S} s)")
    assert not state["fired"], f"{path.name}: load hung (> {HANG_LIMIT_S} s; interrupt swallowed)"
    if result is not None:
        assert isinstance(result, list) and result
        assert all(isinstance(c, ForceCurve) for c in result)
        for c in result:  # the curve is usable: derived columns raise only our errors
            try:
                c.force, c.tip_position()
            except EhdError:
                pass


@pytest.fixture(params=FILES)
def original(request, shared_afm):
    path = shared_afm(request.param)
    return path, path.read_bytes(), OVERRIDES.get(path.suffix.lower(), {})


def _copy(tmp_path, original_path, content):
    target = tmp_path / original_path.name
    target.write_bytes(content)
    return target


def test_original_loads_or_is_refused_cleanly(original, tmp_path):
    path, data, overrides = original
    check_outcome(_copy(tmp_path, path, data), overrides)


def test_empty_file(original, tmp_path):
    path, _, overrides = original
    with pytest.raises(EhdError):
        ehd.load(_copy(tmp_path, path, b""), **overrides)


@FUZZ
@given(cut=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_truncated(original, tmp_path, cut):
    path, data, overrides = original
    check_outcome(_copy(tmp_path, path, data[: int(cut * len(data))] or data[:1]), overrides)


@pytest.mark.slow  # 11 s over the shared files (4 s for the largest map); the other cases stay fast
@FUZZ
@given(
    edits=st.lists(
        st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.binary(min_size=1, max_size=64)),
        min_size=1,
        max_size=4,
    )
)
def test_overwritten(original, tmp_path, edits):
    path, data, overrides = original
    buf = bytearray(data)
    for where, junk in edits:
        start = int(where * len(buf))
        buf[start : start + len(junk)] = junk[: len(buf) - start]
    check_outcome(_copy(tmp_path, path, bytes(buf)), overrides)


@FUZZ
@given(junk=st.binary(min_size=1, max_size=4096))
def test_random_bytes_with_the_right_suffix(original, tmp_path, junk):
    path, _, overrides = original
    check_outcome(_copy(tmp_path, path, junk), overrides)


def test_hang_guard_interrupts_an_endless_loop():
    """The guard used above does fire (so a hanging loader would fail the fuzz tests)."""
    with pytest.raises(Hang):
        with hang_guard(0.2) as state:
            while True:
                pass
    assert state["fired"]
