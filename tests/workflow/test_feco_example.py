"""raw_examples/sfa_feco_soft_oil: raw FECO images -> traced profiles -> EHD fit, in the workflow."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ehd_pipeline.io.results import read_results
from ehd_pipeline.workflow import load_experiment, run_analysis

REPO = Path(__file__).resolve().parents[2]
FECO = REPO / "raw_examples" / "sfa_feco_soft_oil"
TRUTH = json.loads((FECO / "truth.json").read_text())


def test_companion_files_are_inputs_of_the_run():
    run = load_experiment(FECO).run("approach")
    names = [p.name for p in run.companion_files()]
    assert names == ["approach.feco.yaml", "approach.series.csv", "hg_lamp.tif"]


@pytest.mark.slow
def test_images_to_modulus(tmp_path):
    out = tmp_path / "approach.h5"
    lines = []
    run_analysis(FECO, "approach", out, log=lines.append)
    res = read_results(out)
    (fp,) = res.measurements
    assert fp.metadata["format"] == "feco-stack" and fp.metadata["coordinate"] == "lateral"
    assert set(fp.series) >= {"time", "motor_position", "force"}
    assert np.isfinite(fp.h).mean() > 0.9
    # the last frame is the contact (reference): D = 0 there by construction
    assert np.nanmax(np.abs(fp.h[-1])) < 0.5e-9
    rec = res.analyses["fit-ehd"]
    assert rec.status == "success", rec.message
    E = rec.parameters["youngs_modulus"]
    # the generator's profiles come from a 160-node solve, the fit's model from a 280-node
    # one: they agree to ~0.2 % in E, more than the statistical error of FECO-precise data
    assert abs(E.value - TRUTH["youngs_modulus"]) < 0.01 * TRUTH["youngs_modulus"], E
    assert rec.statistics["redchi"] < 3
    # the tracing record and its report page
    feco = res.analyses["feco-0"]
    assert feco.status == "success", feco.message
    assert abs(feco.statistics["mica_thickness"] - TRUTH["mica_thickness"]) < 5e-9
    assert feco.arrays["image_reference"].values.shape == (fp.r.size, 320)
    from ehd_pipeline.report.pdf import build_report, report_sections

    titles = [t for t, _ in report_sections(res)]
    assert titles[:2] == ["overview", "feco:feco-0"] and "profiles:fit-ehd" in titles
    outcome = build_report(out, tmp_path / "approach.pdf", png_dir=tmp_path / "png")
    assert (tmp_path / "approach.pdf").stat().st_size > 20_000
    assert "feco:feco-0" in outcome.sections
