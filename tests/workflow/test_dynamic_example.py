"""raw_examples/sfa_dynamic_soft_film: G', G'' (from the nonlinear time-domain solver) ->
the linear EHD fit of the film's modulus, in the workflow, and its report page."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ehd_pipeline.io.results import read_results
from ehd_pipeline.workflow import run_analysis

REPO = Path(__file__).resolve().parents[2]
DYN = REPO / "raw_examples" / "sfa_dynamic_soft_film"
TRUTH = json.loads((DYN / "truth.json").read_text())


@pytest.mark.slow
def test_oscillation_to_modulus_and_report(tmp_path):
    out = tmp_path / "dyn.h5"
    run_analysis(DYN, "oscillation_50Hz", out)
    res = read_results(out)
    (resp,) = res.measurements
    assert resp.frequency == TRUTH["frequency"] and resp.distance.size == 16
    rec = res.analyses["fit-dynamic"]
    assert rec.status == "success", rec.message
    E = rec.parameters["youngs_modulus"]
    # blind: the fit starts from the nominal 3 MPa of experiment.yaml
    assert abs(E.value - TRUTH["youngs_modulus"]) < 2.5 * E.stderr, E
    assert abs(E.value / TRUTH["youngs_modulus"] - 1) < 0.03
    assert rec.statistics["redchi"] < 2.5
    r = rec.arrays["residual"].values
    assert r.size == 32 and np.all(np.isfinite(r))
    from ehd_pipeline.report.pdf import build_report, report_sections

    assert "dynamic:fit-dynamic" in [t for t, _ in report_sections(res)]
    outcome = build_report(out, tmp_path / "dyn.pdf", png_dir=tmp_path / "png")
    assert "dynamic:fit-dynamic" in outcome.sections
    assert (tmp_path / "dyn.pdf").stat().st_size > 10_000


def test_misspelt_dynamic_parameter_is_refused_before_reading(tmp_path):
    import shutil

    import yaml

    from ehd_pipeline.errors import ConfigError

    d = tmp_path / "dyn"
    shutil.copytree(DYN, d)
    doc = yaml.safe_load((d / "experiment.yaml").read_text())
    doc["analysis"]["free"] = ["youngs_modulus", "slip_lenght"]
    (d / "experiment.yaml").write_text(yaml.safe_dump(doc))
    (d / "oscillation_50Hz.csv").write_text("not read\n")  # validation comes first
    with pytest.raises(ConfigError, match="slip_lenght"):
        run_analysis(d, "oscillation_50Hz", tmp_path / "out.h5")
