"""Indentation fits against nanite on nanite's own files (the values nanite 4.2.1 fitted,
recorded with the command that made them in ``tests/data/peers/nanite_indentation.json``
by ``benchmarks/_peer_indentation.py``; nanite is not a dependency of the project).

The comparison uses nanite's ``raw`` configuration (its ``tests/test_indent.py``: tip
position only, a constant force offset, the contact point free, the whole approach, no
weights) and the same radius and Poisson ratio, so the project's fit is run the same way:
a constant baseline (``degree: 0``; the project's default removes the baseline's tilt,
which nanite does not: that moves E by 1-3 % on the two tilted-baseline files, tested
below), uniform weights, the contact free.

Frames: nanite's tip position is height + F_raw / k with the raw force (its offset
included); the project's is height + (F_raw - b) / k after the baseline stage removed
the offset b, so nanite's contact = the project's + b / k.

Files left out, each for a stated reason (:data:`NOT_COMPARED`).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import pytest

import ehd_pipeline as ehd
from ehd_pipeline.analysis import indentation as ind
from ehd_pipeline.analysis import stages as st

PEERS = Path(__file__).resolve().parents[1] / "data" / "peers" / "nanite_indentation.json"
NANITE = json.loads(PEERS.read_text())

#: The calibrations nanite's comparison supplied (afmformats' test values), per file.
OVERRIDES = {
    "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv": {
        "spring_constant": 20.0,
        "sensitivity": 1e-8,
    },
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": {
        "spring_constant": 0.055,
        "sensitivity": 61.0,
    },
}

#: Files nanite fitted that are not compared, and why.
NOT_COMPARED = {
    "fmt-igor-fd_SiN_FD_plot.ibw": "the file has no approach/retract split and nanite fits "
    "all its points (approach and retract together); the project fits the approach",
    "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force": "creep compliance: nanite's recording "
    "joins segments 0 and 2 and drops the pauses; not the same points",
    "fmt-jpk-sr_cell1-0008.jpk-force": "stress relaxation: segments joined as for creep",
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": "nanite's fit reports a zero "
    "standard error (its covariance failed): no uncertainty to compare within",
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": "nanite's raw fit reports a zero "
    "standard error (its covariance failed)",
    "fmt-jpk-fd_single-modified_2023.jpk-force": "no contact is found (the force never "
    "exceeds 10 x the noise); nanite fits E = 4 Pa to noise",
    "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data": "no contact is found (force < 10 x the "
    "noise); nanite's E has a 20-30 % error",
    "fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force": "a bad recording (nanite's tests say so)",
    "fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map": "a bad recording (nanite's tests say so)",
    "fmt-chiaro-txt_AEBP1_Indentation_002.zip": "compared below with its own radius",
}


def _cases():
    out = []
    for f in NANITE["files"]:
        if f["file"] in NOT_COMPARED:
            continue
        for c in f["curves"][:2]:
            fit = next(x for x in c["fits"] if x["model"] == "hertz_para" and x["config"] == "raw")
            out.append(
                pytest.param(f["file"], c["index"], fit, id=f"{f['file'][:40]}-{c['index']}")
            )
    return out


def _fit(path, index, radius, baseline, overrides=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # plausibility and contact warnings of real files
        curve = ehd.load(path, **(overrides or {}))[index]
        pipe = [
            "force",
            "split",
            {"stage": "baseline", "options": {**baseline, "drag": "subtract"}},
            "velocity",
            {"stage": "contact", "options": {"method": "consensus"}},
            "separation",
        ]
        prep = st.run_pipeline(curve, pipe)
        res = ind.fit_indentation(
            prep,
            ind.IndentationSettings(weighting="uniform"),
            values={"radius": radius, "poisson_ratio": 0.5},
        )
    return prep, res


def test_the_peer_values_were_made_by_nanite_itself():
    """The recorded values come from nanite (its own spot3 test value reproduced)."""
    sc = NANITE["self_check"]
    assert sc["reproduced"] and NANITE["versions"]["nanite"] == "4.2.1"
    assert sc["E"] == pytest.approx(sc["expected_E"], abs=1.0)
    assert "peer_indentation.py" in NANITE["command"]


@pytest.mark.parametrize("name, index, fit", _cases())
def test_hertz_modulus_and_contact_agree_with_nanite(shared_afm, name, index, fit):
    prep, res = _fit(shared_afm(name), index, fit["R"], {"degree": 0}, OVERRIDES.get(name))
    assert res.success, res.report.message
    e, de = res.youngs_modulus, res.report.stderr("youngs_modulus")
    combined = math.hypot(de, fit["E_stderr"])
    assert abs(e - fit["E"]) <= 2 * combined, (e, fit["E"], combined)
    # the contact in nanite's frame (raw force offset included in its tip position)
    b = prep.baseline.fits["approach"].offset
    cp = res.contact_position + b / prep.spring_constant
    dcp = math.hypot(res.contact_uncertainty, fit["contact_point_stderr"])
    assert abs(cp - fit["contact_point_abs"]) <= 2 * dcp + 1e-10, (cp, fit["contact_point_abs"])


@pytest.mark.parametrize(
    "name",
    [
        "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force",
        "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force",
    ],
)
def test_tilted_baselines_are_where_the_project_and_nanite_differ(shared_afm, name):
    """On the two tilted-baseline files the project's default (the tilt removed) differs
    from nanite's constant offset beyond the errors; with a constant baseline it agrees."""
    f = next(x for x in NANITE["files"] if x["file"] == name)
    fit = next(x for x in f["curves"][0]["fits"] if x["model"] == "hertz_para")
    _, flat = _fit(shared_afm(name), 0, fit["R"], {"degree": 0})
    _, tilt = _fit(shared_afm(name), 0, fit["R"], {"tilt": "common"})
    comb = math.hypot(flat.report.stderr("youngs_modulus"), fit["E_stderr"])
    assert abs(flat.youngs_modulus - fit["E"]) <= 2 * comb
    comb = math.hypot(tilt.report.stderr("youngs_modulus"), fit["E_stderr"])
    assert abs(tilt.youngs_modulus - fit["E"]) > 2 * comb
    assert 0.005 < abs(tilt.youngs_modulus / fit["E"] - 1) < 0.05


def test_chiaro_modulus_with_its_header_radius_agrees_with_nanite(shared_afm):
    """The Chiaro file states its probe radius (27.5 um) in its header; nanite fitted with
    it (constant baseline, the same raw configuration)."""
    name = "fmt-chiaro-txt_AEBP1_Indentation_002.zip"
    f = next(x for x in NANITE["files"] if x["file"] == name)
    fit = next(x for x in f["curves"][0]["fits"] if x["model"] == "hertz_para")
    assert fit["R"] == pytest.approx(27.5e-6)
    _, res = _fit(shared_afm(name), 0, fit["R"], {"degree": 0})
    comb = math.hypot(res.report.stderr("youngs_modulus"), fit["E_stderr"])
    assert abs(res.youngs_modulus - fit["E"]) <= 2 * comb
    # the instrument's own Hertz fit in the header: E(nu = 0.5) = 117.007 Pa, and the
    # reduced modulus E / (1 - nu^2) it states beside it
    head = f["header"]
    assert head["E_eff_Pa"] == pytest.approx(head["E_nu0.5_Pa"] / 0.75, rel=1e-5)
    assert res.youngs_modulus == pytest.approx(head["E_nu0.5_Pa"], rel=0.005)
