"""Mutation fuzz of every shared instrument file and every example (a bounded, fixed subset).

The cases are those of ``benchmarks/robustness.py`` (which runs >= 10^4 of them and writes
reports/robustness.md): truncations, byte flips, header number edits (0, -1, 1e300,
1e-300, nan, ...), zip members dropped, cut or inflated. Every case must end in a clean
load or an EhdError -- no foreign exception, no hang (CPU-time limit), and no load that
is impossible by the mutated file's own header (declared point counts, read independently
of the loaders; calibrations within the physical bounds).
"""

from __future__ import annotations

import importlib.util
import logging
import sys
from pathlib import Path

import numpy as np
import pytest

from ehd_pipeline.data import ForceCurve

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location(
        "_robustness_bench", ROOT / "benchmarks" / "robustness.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def bench(shared_afm):
    shared_afm("fmt-jpk-fd_spot3-0192.jpk-force")  # skip (locally) / fail (CI) without data
    return _bench()


def test_fuzz_subset_has_no_foreign_exception_hang_or_silent_wrong_load(bench):
    logging.getLogger("tifffile").setLevel(logging.CRITICAL)
    srcs = bench.sources()
    assert len(srcs) >= 30  # every shared file and example
    outcomes = bench.run_cases(4 * len(srcs), seed=17, srcs=srcs)  # every kind per file
    assert {o.kind for o in outcomes} == set(bench.KINDS)
    tally = bench.tally(outcomes)
    bad = [o for o in outcomes if o.outcome in ("foreign", "hang", "silent-wrong")]
    assert not bad, "\n".join(
        f"{o.outcome}: {o.source} {o.kind} ({o.note}): {o.detail}" for o in bad
    )
    assert tally["clean error"] > 0 and tally["loaded"] > 0


def test_the_silent_wrong_detector_sees_a_truncated_tab(bench, shared_afm, tmp_path):
    """A curve of 32 points from a .tab declaring 4028 is flagged (how it loaded before)."""
    src = shared_afm("fmt-tab-fd_version_0.13.3.tab")
    cut = tmp_path / src.name
    cut.write_bytes(src.read_bytes()[:2569])
    n = 32
    curve = ForceCurve(
        {
            "height_piezo": np.linspace(1e-6, 0, n),
            "force": np.zeros(n),
            "segment": np.zeros(n, np.int8),
        },
        {"spring_constant": 0.02},
    )
    assert "declares [4028] points per curve, loaded [32]" in bench.check_loaded(cut, [curve])
    assert (
        bench.check_loaded(
            src,
            [
                curve.replace_columns(
                    height_piezo=np.linspace(1e-6, 0, 4028),
                    force=np.zeros(4028),
                    segment=np.zeros(4028, np.int8),
                )
            ],
        )
        is None
    )


def test_the_plan_covers_every_source_and_kind(bench):
    srcs = bench.sources()
    cases = bench.plan(10_000, srcs, [1.0 + i for i in range(len(srcs))])
    assert len(cases) == 10_000
    per = {s.path: 0 for s in srcs}
    for s, _ in cases:
        per[s.path] += 1
    assert min(per.values()) >= bench.MIN_PER_SOURCE
