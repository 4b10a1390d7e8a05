"""The Optics11 Chiaro export against afmformats and against its own raw columns.

The export's ``Indentation (nm)`` column is the instrument's indentation depth past its
own contact point (0 out of contact), not a height (``ehd_pipeline/io/chiaro.py``): the
curve holds the piezo height only, and ``tip_position()`` = height_piezo + deflection is
afmformats' ``tip position`` (-Piezo + Cantilever), same sign, same zero.

Bound: the load is printed to 1e-6 uN (1 pN), so the deflection force / k differs from the
``Cantilever`` column by at most 0.5 pN / 0.019 N/m = 0.026 nm; the tip positions are
asserted equal to 0.05 nm.
"""

from __future__ import annotations

import warnings
import zipfile

import afmformats
import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.analysis.stages import run_pipeline

NAME = "fmt-chiaro-txt_AEBP1_Indentation_002.zip"
TIP_TOL = 0.05e-9  # [m], see the module docstring


@pytest.fixture
def chiaro_file(shared_afm, tmp_path):
    """(the zip, its extracted .txt, the raw columns by header name)."""
    path = shared_afm(NAME)
    with zipfile.ZipFile(path) as zf:
        (member,) = zf.namelist()
        txt = zf.extract(member, tmp_path)
    lines = open(txt, encoding="ISO-8859-1").read().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("Time (s)\tLoad"))
    names = lines[head].split("\t")
    rows = np.array([[float(x) for x in line.split("\t")] for line in lines[head + 1 :] if line])
    return path, txt, dict(zip(names, rows.T))


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ehd.errors.PlausibilityWarning)  # none expected
        (curve,) = ehd.load(path)
    return curve


def test_tip_position_is_afmformats_tip_position(chiaro_file):
    path, txt, _ = chiaro_file
    curve = _load(path)
    (theirs,) = afmformats.load_data(txt)
    tip = curve.tip_position()
    assert np.max(np.abs(tip - theirs["tip position"])) < TIP_TOL
    # the default is the piezo height: there is no measured height
    assert curve.height_measured is None
    np.testing.assert_array_equal(curve.height_piezo, theirs["height (piezo)"])
    np.testing.assert_array_equal(tip, curve.tip_position("piezo"))
    assert "height (measured)" in curve.metadata["extra"]["dropped_columns"]
    # what taking afmformats' "height (measured)" (-Indentation) as the height gave
    wrong = theirs["height (measured)"] + curve.deflection
    assert np.max(np.abs(wrong - theirs["tip position"])) > 70e-6


def test_heights_and_tip_position_from_the_raw_columns(chiaro_file):
    path, _, raw = chiaro_file
    curve = _load(path)
    k = curve.metadata["spring_constant"]
    assert k == 0.019
    # Load = k x Cantilever to the printed precision; Piezo increases towards the sample
    np.testing.assert_allclose(
        raw["Load (uN)"] * 1e-6 / k, raw["Cantilever (nm)"] * 1e-9, atol=TIP_TOL
    )
    np.testing.assert_allclose(curve.height_piezo, -raw["Piezo (nm)"] * 1e-9, rtol=1e-15, atol=0)
    tip = (raw["Cantilever (nm)"] - raw["Piezo (nm)"]) * 1e-9
    assert np.max(np.abs(curve.tip_position() - tip)) < TIP_TOL
    # the Indentation column is max(0, instrument contact - tip position): not a height
    contact = curve.metadata["extra"]["instrument contact tip position"]
    assert contact == pytest.approx(-73.0789116e-6, abs=1e-12)
    indentation = np.maximum(0.0, contact - tip)
    assert np.max(np.abs(indentation - raw["Indentation (nm)"] * 1e-9)) < 1e-14
    assert np.count_nonzero(raw["Indentation (nm)"]) == 2323  # of 13827 points


def test_approach_retract_split_and_setpoint(chiaro_file):
    path, _, raw = chiaro_file
    curve = _load(path)
    peak = int(np.argmax(raw["Load (uN)"]))
    assert peak == 12663 and raw["Time (s)"][peak] == pytest.approx(12.663)
    assert curve.segment_counts == {0: peak + 1, 1: curve.segment.size - peak - 1}
    assert np.all(curve.segment[: peak + 1] == 0) and np.all(curve.segment[peak + 1 :] == 1)
    # the approach moves the base towards the sample (heights decrease), the retract away
    h, seg = curve.height_piezo, curve.segment
    assert h[seg == 0][-1] - h[seg == 0][0] == pytest.approx(-88.011e-6, abs=1e-9)
    assert h[seg == 1][-1] - h[seg == 1][0] > 88e-6
    # Max load 0.050 uN is the set-point; the approach peaks at 0.04924 uN (P[max] 0.049)
    assert curve.metadata["setpoint"] == pytest.approx(50e-9, rel=1e-12)
    assert curve.force.max() == pytest.approx(49.24e-9, rel=1e-12)
    assert curve.force[peak] == curve.force.max()
    assert "plausibility_warnings" not in curve.metadata["extra"]


def test_default_pipeline_runs_on_the_piezo_height(chiaro_file):
    path, _, _ = chiaro_file
    curve = _load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # contact-method doubts on this soft cell
        prep = run_pipeline(curve)
    np.testing.assert_array_equal(prep.height, curve.height_piezo)
    tip = prep.tip_position[prep.approach]
    est = prep.contact
    assert tip.min() <= est.position <= tip.max()
    # the contact the Chiaro software chose lies within the estimate's uncertainty
    contact = curve.metadata["extra"]["instrument contact tip position"]
    assert abs(est.position - contact) <= est.uncertainty
