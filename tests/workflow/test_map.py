"""Map runs: every curve fitted on its own into parameter maps; a bad curve is a status.

The grid is made of the rigid example's curves (drainage + drag + DLVO, the truth in its
truth.json) placed on a 2 x 2 grid, one of them cut to 40 points (cannot be preprocessed).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.workflow import load_experiment
from ehd_pipeline.workflow._map import STATUS_CODES, analyse_map, is_map

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
TRUTH = json.loads((RIGID / "truth.json").read_text())


def _grid_curves():
    (c,) = ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    (fast,) = ehd.load(RIGID / "silica_v02000nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    grid = dict(grid_shape_x=2, grid_shape_y=2, grid_size_x=2e-6, grid_size_y=2e-6)
    cut = c.replace_columns(**{k: v[:40] for k, v in c.columns.items()})
    curves = []
    for i, (base, gx, gy) in enumerate([(c, 0, 0), (fast, 1, 0), (c, 0, 1), (cut, 1, 1)]):
        curves.append(base.with_metadata(index=i, grid_index_x=gx, grid_index_y=gy, **grid))
    return curves


def test_map_detection():
    curves = _grid_curves()
    assert is_map(curves, {}) and is_map(curves, {"map": "auto"})
    assert not is_map(curves, {"map": False}) and not is_map(curves[:1], {})
    plain = [
        c.with_metadata() for c in ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12)
    ]
    assert not is_map(plain * 2, {}) and is_map(plain, {"map": True})


@pytest.mark.slow
def test_map_fit_gives_parameter_maps_and_statuses(tmp_path):
    exp = load_experiment(RIGID)
    run = exp.run("slowest")
    lines = []
    (rec,) = analyse_map(exp, run, _grid_curves(), ["drainage+drag+dlvo"], lines.append)
    assert rec.name == "map-drainage+drag+dlvo"
    status = rec.arrays["status"].values
    assert status.shape == (2, 2)
    names = [STATUS_CODES[int(s)] for s in status.ravel()]
    assert names[3] in ("preprocessing_failed", "failed")  # the cut curve
    assert all(n in ("ok", "at_physical_bound") for n in names[:3]), rec.message
    A = rec.arrays["hamaker_constant"].values
    dA = rec.arrays["hamaker_constant_stderr"].values
    assert rec.arrays["hamaker_constant"].unit == "J"
    assert np.isnan(A[1, 1]) and np.all(np.isfinite(A.ravel()[:3]))
    z = np.abs(A.ravel()[:3] - TRUTH["hamaker_constant"]) / dA.ravel()[:3]
    assert np.all(z < 3), z
    assert np.all(np.isfinite(rec.arrays["contact"].values.ravel()[:3]))
    np.testing.assert_allclose(rec.arrays["x"].values, [[0.5e-6, 1.5e-6]] * 2)
    assert rec.statistics["grid_size_x"] == 2e-6 and rec.statistics["n_curves"] == 4
    assert any(line.startswith("map 4/4") for line in lines)
    # the report page
    from ehd_pipeline.io.results import read_results, write_results
    from ehd_pipeline.report.pdf import build_report

    out = tmp_path / "map.h5"
    write_results(
        out,
        measurements=_grid_curves(),
        analyses=[rec],
        configuration={"experiment": "map", "run": "test"},
    )
    outcome = build_report(read_results(out), tmp_path / "map.pdf")
    assert "map:map-drainage+drag+dlvo" in outcome.sections
