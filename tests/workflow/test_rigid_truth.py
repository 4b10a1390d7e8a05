"""The multi-velocity DLVO + drainage + drag fit of ``afm_rigid_electrolyte`` against its truth.

The example (``raw_examples/generate.py``) is four approach-retract curves at 0.5, 2, 8 and
30 um/s with a jump-in and a snap-out at the wall. Every fitted parameter of the ``velocities``
run must come back within 3 standard errors of ``truth.json``: A, psi_1, the drag
coefficient of every curve and the zero offset (the true one follows from the stored
separation reference: the generator's wall is at ``contact_height``). Before the fixes
(per-segment baseline tilts, one zero offset for per-curve contacts, snap-out points with
filter-biased velocities in the fit) drag pulls reached -21 and A -3.2, psi_1 +3.6.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from ehd_pipeline.io.results import read_results
from ehd_pipeline.workflow import run_analysis

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
TRUTH = json.loads((RIGID / "truth.json").read_text())
MODEL = "fit-drainage+drag+dlvo"


@pytest.fixture(scope="module")
def fit(tmp_path_factory):
    out = tmp_path_factory.mktemp("rigid") / "velocities.h5"
    run_analysis(RIGID, "velocities", out)
    return read_results(out).analyses[MODEL]


def _pull(p, truth):
    assert p.stderr is not None and p.stderr > 0, p
    return (p.value - truth) / p.stderr


@pytest.mark.slow
def test_velocities_run_recovers_the_truth_within_3_sigma(fit):
    assert fit.status == "success", fit.message
    p = fit.parameters
    pulls = {
        "hamaker_constant": _pull(p["hamaker_constant"], TRUTH["hamaker_constant"]),
        "surface_potential_1": _pull(p["surface_potential_1"], TRUTH["surface_potential_1"]),
    }
    drags = sorted(k for k in p if k.startswith("drag_coefficient__"))
    assert len(drags) == 4
    for k in drags:
        pulls[k] = _pull(p[k], TRUTH["drag_coefficient"])
    # data separation = tip position - reference; the model's D = separation - zero_offset
    true_zero = TRUTH["contact_height"] - fit.settings["separation_reference"]
    pulls["zero_offset"] = _pull(p["zero_offset"], true_zero)
    bad = {k: round(v, 2) for k, v in pulls.items() if abs(v) > 3}
    assert not bad, pulls
    # and the fit is consistent with the noise (it was 1.45 with the biases)
    assert 0.8 < fit.statistics["redchi"] < 1.2, fit.statistics


@pytest.mark.slow
def test_fast_curves_pin_the_drag_to_a_few_percent(fit):
    # the drag offset c v is 16 and 60 pN at 8 and 30 um/s: the fit gets it to < 5 %
    p = fit.parameters
    for i in (2, 3):
        d = p[f"drag_coefficient__{i}"]
        assert abs(d.value / TRUTH["drag_coefficient"] - 1) < 0.05, d


@pytest.mark.slow
def test_one_separation_frame_from_the_slowest_curve(fit):
    # the reference is the constant-compliance contact of the 0.5 um/s curve (index 0),
    # within 2 nm of the true wall; the 30 um/s curve's own contact is 5 nm off
    assert fit.settings["separation_reference_curve"] == 0
    assert abs(fit.settings["separation_reference"] - TRUTH["contact_height"]) < 2e-9
    sep = np.asarray(fit.arrays["separation"].values)
    assert np.all(sep >= 3e-9) and np.all(sep <= 300e-9)


def _pulls(rec, truth):
    p = rec.parameters
    out = {n: _pull(p[n], truth[n]) for n in ("hamaker_constant", "surface_potential_1")}
    for k in (k for k in p if k.startswith("drag_coefficient__")):
        out[k] = _pull(p[k], truth["drag_coefficient"])
    out["zero_offset"] = _pull(
        p["zero_offset"], truth["contact_height"] - rec.settings["separation_reference"]
    )
    return out


@pytest.mark.slow
def test_errors_are_honest_over_noise_draws(tmp_path):
    # the same experiment regenerated with other seeds (noise only): every parameter within
    # 3 standard errors, and the pulls scatter like unit normals (before the jump exclusion,
    # seeds 1-5 gave A -4..-8 sigma, psi_1 +10..+14, the zero +10..+14)
    spec = importlib.util.spec_from_file_location(
        "raw_examples_generate", REPO / "raw_examples" / "generate.py"
    )
    generate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generate)
    allp, worst = [], []
    for seed in (1, 2, 3, 4, 5):
        generate.main(
            [
                "--out",
                str(tmp_path / str(seed)),
                "--only",
                "afm_rigid_electrolyte",
                "--seed",
                str(seed),
            ]
        )
        ex = tmp_path / str(seed) / "afm_rigid_electrolyte"
        run_analysis(ex, "velocities", tmp_path / f"{seed}.h5")
        rec = read_results(tmp_path / f"{seed}.h5").analyses[MODEL]
        assert rec.status == "success", rec.message
        pulls = _pulls(rec, json.loads((ex / "truth.json").read_text()))
        worst.append((seed, pulls))
        allp.extend(pulls.values())
    # every pull within the two-sided bound that n unit normals all respect with 99 %
    # probability (Bonferroni: |z| < Phi^-1(1 - 0.005/n), 3.6 for the ~30 pulls here; a
    # flat |z| < 3 fails a correct estimator in ~8 % of such seed sets)
    from scipy.stats import norm

    bound = float(norm.ppf(1 - 0.005 / len(allp)))
    assert max(abs(v) for v in allp) < bound, (bound, worst)
    rms = float(np.sqrt(np.mean(np.square(allp))))
    assert 0.5 < rms < 1.5, (rms, worst)
