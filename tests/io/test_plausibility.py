"""Load-time plausibility checks: real files pass, scaled copies of them are flagged."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.errors import PlausibilityWarning
from ehd_pipeline.io import _plausibility as pl
from tests.conftest import SHARED_AFM, shared_file

#: Calibration the files lack, supplied as a user would (values of the right order).
SUPPLIED = {
    "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv": {
        "spring_constant": 0.1,
        "sensitivity": 50e-9,
    },
    "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": {
        "spring_constant": 0.05,
        "sensitivity": 50e-9,
    },
    "fmt-jpk-fd_single-modified_2023.jpk-force": {"spring_constant": 0.05},
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": {
        "spring_constant": 0.05,
        "sensitivity": 50.0,
    },  # m/A of the DFL current
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": {
        "spring_constant": 0.1,
        "sensitivity": 50e-9,
    },
}

#: The only warnings the shared files deserve, and why.
EXPECTED = {
    # the approach never touched the surface: pure noise, far below the trigger set-point
    "fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force": {"setpoint"},
    "fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map": {"setpoint"},
    "fmt-jpk-fd_single-modified_2023.jpk-force": {"setpoint"},
    # approaches stopped early by the trigger: JPK records points / programmed duration
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map": {"rate"},
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map": {"rate"},
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force": {"rate"},
    "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data": {"rate"},  # curve 2: 297 of 300 points
}


def _shared_names():
    if not SHARED_AFM.is_dir():
        return ["20200904_Egel4-Z1.0_00025.spm"]  # shared_file() skips or fails with the reason
    return sorted(p.name for p in SHARED_AFM.iterdir() if p.name != "PROVENANCE.md")


def _load(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        curves = ehd.load(path, **kw)
    return curves, [w for w in caught if issubclass(w.category, PlausibilityWarning)]


def _checks(curves):
    return {
        t.split(":", 1)[0] for c in curves for t in pl.findings_of(c.metadata, calibration=False)
    }


@pytest.mark.parametrize("name", _shared_names())
def test_real_files_raise_only_the_expected_warnings(name):
    path = shared_file(name)
    curves, caught = _load(path, **SUPPLIED.get(name, {}))
    expected = EXPECTED.get(name, set())
    assert _checks(curves) == expected
    assert {str(w.message).split(": ")[2] for w in caught} == expected
    if name in ("fmt-jpk-fd_map1d_2016-11-07.jpk-force-map",):
        # the rate now agrees with the time column: re-derived where it was off by > 1 %
        for c in curves:
            dt = np.median(np.diff(c.time[c.segment == 0]))
            flagged = any(t.startswith("rate:") for t in pl.findings_of(c.metadata))
            rel = 1e-9 if flagged else pl.RATE_TOLERANCE
            assert c.metadata["rate"] == pytest.approx(1 / dt, rel=rel)


def _patched_copy(src, dst, old: bytes, new: bytes):
    blob = src.read_bytes()
    assert blob.count(old) >= 1 and len(old) == len(new)
    dst.write_bytes(blob.replace(old, new))
    return dst


def test_bruker_deflection_x256_is_flagged(tmp_path):
    src = shared_file("20200903_Egel2.0_00023.spm")
    # the hard scale of the deflection, 256 x larger (same length, so the header layout holds)
    p = _patched_copy(
        src,
        tmp_path / "x256.spm",
        b"@4:Z scale: V [Sens. DeflSens] (0.0003750000",
        b"@4:Z scale: V [Sens. DeflSens] (0.0960000000",
    )
    curves, caught = _load(p)
    assert len(curves) == 256
    assert all(
        {"setpoint", "compliance"} <= {t.split(":")[0] for t in pl.findings_of(c.metadata)}
        for c in curves
    )
    assert any("256 of its 256 curves: setpoint" in str(w.message) for w in caught)


def test_bruker_sensitivity_x1000_is_flagged(tmp_path):
    src = shared_file("20200904_Egel4-Z1.0_00025.spm")
    p = _patched_copy(
        src, tmp_path / "s1000.spm", b"@Sens. DeflSens: V 27.39000", b"@Sens. DeflSens: V 27390.00"
    )
    curves, caught = _load(p)
    assert _checks(curves) == {"compliance"} and caught
    # the same through an override
    curves, _ = _load(src, sensitivity=27.39e-6)
    assert _checks(curves) == {"compliance"}


@pytest.mark.parametrize(
    "name",
    [
        "fmt-jpk-fd_spot3-0192.jpk-force",
        "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
        "fmt-igor-fd_SiN_FD_plot.ibw",
    ],
)
def test_sensitivity_x1000_override_is_flagged(name):
    path = shared_file(name)
    s = ehd.load(path)[0].metadata["sensitivity"]
    curves, caught = _load(path, sensitivity=1000 * s)
    assert "compliance" in _checks(curves)
    assert any("compliance" in str(w.message) for w in caught)


def test_tab_force_x256_is_flagged(tmp_path):
    src = shared_file("fmt-tab-fd_version_0.13.3.tab")
    out = []
    for line in src.read_text().splitlines():
        if line and not line.startswith("#"):
            first, rest = line.split("\t", 1)
            line = f"{float(first) * 256!r}\t{rest}"
        out.append(line)
    p = tmp_path / "x256.tab"
    p.write_text("\n".join(out) + "\n")
    curves, caught = _load(p)
    assert _checks(curves) == {"setpoint", "compliance"}
    assert caught


def _curve(slope, n=400, noise=0.0):
    """Approach onto a wall at height 0: deflection = slope x indentation below z = 0."""
    z = np.linspace(1e-6, -0.2e-6, n)
    d = np.where(z < 0, -slope * z, 0.0) + noise * np.random.default_rng(1).standard_normal(n)
    return {"height_piezo": z, "deflection": d, "segment": np.zeros(n, np.int8)}


def test_compliance_limit_is_physical():
    # a hard wall (slope 1) and a soft sample pass; 3x a hard wall cannot happen
    for slope in (1.0, 0.3, 1.9):
        assert pl.check_curve(_curve(slope, noise=1e-10), {}) == []
    found = pl.check_curve(_curve(3.0, noise=1e-10), {})
    assert [f.check for f in found] == ["compliance"] and "3 x" in found[0].message
    # no contact above the noise: no slope is judged
    assert pl.check_curve(_curve(0.0, noise=1e-9), {}) == []


def test_setpoint_both_ways():
    cols = _curve(0.5)
    peak = 0.5 * 0.2e-6 * 0.1  # N at k = 0.1 N/m
    assert pl.check_curve(cols, {"spring_constant": 0.1, "setpoint": peak}) == []
    high = pl.check_curve(cols, {"spring_constant": 0.1, "setpoint": peak / 10})
    low = pl.check_curve(cols, {"spring_constant": 0.1, "setpoint": peak * 10})
    assert "scaled wrong" in high[0].message and "never reached" in low[0].message


def test_warnings_travel_to_results_and_info(tmp_path, capsys):
    from ehd_pipeline.cli import main
    from ehd_pipeline.io.results import read_results, write_results

    path = shared_file("fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force")
    curves, _ = _load(path)
    texts = pl.findings_of(curves[0].metadata)
    assert texts
    h5 = write_results(tmp_path / "r.h5", measurements=curves)
    back = read_results(h5).measurements[0]
    assert pl.findings_of(back.metadata) == texts
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"warning: {texts[0]}" in out


def test_flag_api_for_other_checks():
    extra = {}
    f = pl.Finding("sensitivity_unit", "27390 nm/V is 1000 x typical: um/V read as nm/V?")
    pl.flag(extra, f)
    pl.flag(extra, f)
    assert extra[pl.EXTRA_KEY] == [f.text]


@pytest.mark.slow
def test_ehd_info_runs_clean_on_every_shared_file(capsys):
    """``ehd info`` on all the shared instrument files in one call: exit 0, warnings shown."""
    from ehd_pipeline.cli import main

    names = [n for n in _shared_names() if n != "PROVENANCE.md"]
    paths = [str(shared_file(n)) for n in names]
    assert main(["info", *paths]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    for name in names:
        assert f"{name}:" in out
    for name, checks in EXPECTED.items():
        for check in checks:
            assert f"warning: {check}:" in out
