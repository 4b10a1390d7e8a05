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


def _ehd_cli_fit(tmp_path, capsys, truth, speeds, extra=()):
    import json

    from ehd_pipeline.cli import main

    files = [
        T.write_tab(T.ehd_truth_curve(truth, v), tmp_path / f"ehd_{j}.tab", seed=11 + j)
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
