"""Blind EHD fits of curves from the solver on a far finer grid (tests/analysis/_truth.py).

The truth: approach and retract on a soft wall from the EHD solver at 120 grid nodes and
rtol 1e-6 (the fits use 48 and 1e-4), with 10 pN white noise, a baseline offset and tilt
and an unknown height offset, written as afmformats ``.tab`` files; fitted with ``ehd fit``
as a user would, knowing only the probe, the liquid and the wall model.
"""

from __future__ import annotations

import warnings

import _ehd_tests_truth as T  # registered by tests/analysis/conftest.py
import pytest

# ----------------------------------------------------------------------------- EHD, blind
#: the issue's soft wall: 200 kPa half-space, R 10 um, k 0.5 N/m, water, 10 pN noise; the
#: truth from the project's solver on a 120-node grid at rtol 1e-6 (the fit: 48, 1e-4)
EHD_HALF_SPACE = T.EhdTruth()
#: a bonded layer 5 um thick of the same material
EHD_LAYER = T.EhdTruth(layer_thickness=5e-6)


def _ehd_cli_fit(tmp_path, capsys, truth, speeds, extra=(), seed=11):
    import json

    from ehd_pipeline.cli import main

    files = [
        T.write_tab(T.ehd_truth_curve(truth, v), tmp_path / f"ehd_{j}.tab", seed=seed + j)
        for j, v in enumerate(speeds)
    ]
    wall = "half_space" if truth.layer_thickness is None else "layer"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(
            [
                "fit",
                *map(str, files),
                "-o",
                str(tmp_path / "ehd.h5"),
                "--model",
                "ehd",
                "--wall",
                wall,
                "--radius",
                str(truth.radius),
                "--viscosity",
                str(truth.viscosity),
                "--segment",
                "approach",
                *extra,
                "--json",
            ]
        )
    out = capsys.readouterr().out.strip().splitlines()
    return rc, json.loads(out[-1])


def _z(params, truth_value):
    e = params["youngs_modulus"]
    assert e["stderr"] is not None and e["stderr"] > 0, e
    return (e["value"] - truth_value) / e["stderr"]


@pytest.mark.slow
def test_blind_ehd_recovery_on_a_bonded_layer(tmp_path, capsys):
    """A 5 um bonded layer (thickness known, fixed), 100 um/s: E within 2 sigma."""
    truth = EHD_LAYER
    rc, doc = _ehd_cli_fit(
        tmp_path, capsys, truth, (100e-6,), ("--fix", f"layer_thickness={truth.layer_thickness}")
    )
    z = _z(doc["parameters"], truth.youngs_modulus)
    assert abs(z) < 2, (z, doc["status"], doc["parameters"]["youngs_modulus"])
    assert doc["success"], doc["message"]


def _total_z(rec, truth_value, name="youngs_modulus"):
    """(value - truth) / total uncertainty (statistical and discretisation in quadrature)."""
    p = rec.parameters[name]
    assert p.stderr is not None and p.stderr > 0, (rec.name, rec.status, rec.message)
    assert "discretisation" in p.uncertainty_terms, rec.name  # the refined-grid re-solve
    total = (p.stderr**2 + sum(v**2 for v in p.uncertainty_terms.values())) ** 0.5
    return (p.value - truth_value) / total


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 41])
def test_blind_ehd_recovery_on_the_soft_half_space_at_both_speeds(tmp_path, capsys, seed):
    """The issue's soft wall at 20 and 100 um/s (truth: 120 nodes, rtol 1e-6; the fit: its
    automatic numerics from 32 nodes, rtol 1e-4), fitted blind from .tab files over the
    whole approach (the points beyond the apparent contact carry most of the information
    on E): the global fit over both speeds recovers E within 2 total standard uncertainties
    (statistical and discretisation), converged, with the baseline terms the preprocessing
    leaves (an offset, and a tilt whose far-field estimate carries a random error common
    to all points of a curve) fitted per curve; E to better than 0.2 %. Each speed's own fit
    (E and the zero offset nearly degenerate on one curve) within 3 of its total error bar.
    Two fixed noise draws; the coverage over more is in reports/ehd_fit.md."""
    from ehd_pipeline.io.results import read_results

    truth = EHD_HALF_SPACE
    rc, doc = _ehd_cli_fit(tmp_path, capsys, truth, (20e-6, 100e-6), seed=seed)
    assert rc == 0 and doc["analysis"] == "fit-ehd-global", doc["message"]
    res = read_results(tmp_path / "ehd.h5")
    for name, k in (("fit-ehd-global", 2.0), ("fit-ehd-0", 3.0), ("fit-ehd-1", 3.0)):
        rec = res.analyses[name]
        assert {"baseline_offset", "baseline_slope"} <= {k.split("__")[0] for k in rec.parameters}
        assert rec.status == "success", (name, rec.status, rec.message)
        assert rec.statistics["redchi"] < 1.5, name  # the model describes the data
        z = _total_z(rec, truth.youngs_modulus)
        assert abs(z) < k, (name, z, rec.parameters["youngs_modulus"])
    e = res.analyses["fit-ehd-global"].parameters["youngs_modulus"]
    assert e.stderr < 2e-3 * truth.youngs_modulus
