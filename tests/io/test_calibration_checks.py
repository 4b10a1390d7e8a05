"""Calibrations read from files are checked at load like user overrides.

Impossible values (<= 0, NaN, inf, absurd magnitudes) are FormatErrors naming
the file and the field; implausible ones (unit slips) are PlausibilityWarnings
naming the likely slip; declared point counts are compared with what was
read; JPK archives are checked before they are inflated. The inputs are
edited copies of the real shared instrument files.
"""

from __future__ import annotations

import json
import re
import time
import warnings
import zipfile

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline import _calibration
from ehd_pipeline.errors import EhdError, FormatError, PlausibilityWarning

TAB = "fmt-tab-fd_version_0.13.3.tab"
H5 = "fmt-hdf5-fd_version_0.13.3.h5"
JPK = "fmt-jpk-fd_spot3-0192.jpk-force"
MAP2X2 = "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
NTMDT = "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt"

TEXT = """# spring_constant: {k}
# sensitivity: {s}
time [s], height_piezo [nm], deflection [V], segment
0.0, 1500.0, 0.02, approach
0.001, 1499.0, 0.03, approach
0.002, 1498.0, 0.05, retract
"""


def _text(tmp_path, k="0.05 N/m", s="40 nm/V"):
    p = tmp_path / "curve.csv"
    p.write_text(TEXT.format(k=k, s=s))
    return p


@pytest.mark.parametrize("k", ["-1 N/m", "0 N/m", "1e-300", "1e300", "-0.05"])
def test_text_spring_constant_impossible(tmp_path, k):
    with pytest.raises(FormatError) as err:
        ehd.load(_text(tmp_path, k=k))
    msg = str(err.value)
    assert "curve.csv" in msg and "line 1" in msg and "spring_constant" in msg
    assert "--spring-constant" in msg  # the fix


@pytest.mark.parametrize("s", ["-40 nm/V", "0", "1e-300", "1e300"])
def test_text_sensitivity_impossible(tmp_path, s):
    with pytest.raises(FormatError, match=r"line 2.*sensitivity"):
        ehd.load(_text(tmp_path, s=s))


def test_text_good_calibration_loads_without_warning(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlausibilityWarning)
        curve = ehd.load(_text(tmp_path))[0]
    assert curve.metadata["spring_constant"] == 0.05
    # 0.02 V x 40 nm/V
    assert curve.deflection[0] == pytest.approx(0.8e-9)


def test_override_unit_slip_is_a_warning_naming_the_slip(shared_afm):
    path = shared_afm(JPK)
    with pytest.warns(PlausibilityWarning, match=r"40 m/V.*nm/V.*4e-08"):
        curves = ehd.load(path, sensitivity=40.0)
    # kept with the data checks' findings, under one key, as a "calibration" finding
    texts = curves[0].metadata["extra"]["plausibility_warnings"]
    assert any(w.startswith("calibration: ") and "nm/V" in w for w in texts)
    assert "warnings" not in curves[0].metadata["extra"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlausibilityWarning)
        ehd.load(path, sensitivity=40e-9)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), 1e-300, 1e300])
def test_impossible_overrides_are_errors(shared_afm, bad):
    with pytest.raises(FormatError, match="override spring_constant"):
        ehd.load(shared_afm(JPK), spring_constant=bad)


def test_ntmdt_sensitivity_is_judged_in_m_per_ampere(shared_afm):
    path = shared_afm(NTMDT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlausibilityWarning)
        ehd.load(path, spring_constant=0.1, sensitivity=20.0, rate=500.0)  # 20 nm/nA
    with pytest.warns(PlausibilityWarning, match="m/A"):
        ehd.load(path, spring_constant=0.1, sensitivity=2e-8, rate=500.0)


# -- afmformats' own exports ---------------------------------------------------
def _tab_with(tmp_path, shared_afm, **edits):
    text = shared_afm(TAB).read_text()
    for key, value in edits.items():
        text, n = re.subn(rf'"{key}": [^,\n]+', f'"{key}": {value}', text, count=1)
        assert n == 1, key
    p = tmp_path / TAB
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "key, value, ours",
    [
        ("sensitivity", "-9.1e-08", "sensitivity"),
        ("sensitivity", "0.0", "sensitivity"),
        ("spring constant", "-0.0223", "spring_constant"),
        ("spring constant", "1e300", "spring_constant"),
        ("rate approach", "0.0", "rate"),
        ("rate retract", "-2000.0", "rate"),
        ("rate approach", "1e-300", "rate"),
    ],
)
def test_tab_impossible_calibration(tmp_path, shared_afm, key, value, ours):
    with pytest.raises(FormatError) as err:
        ehd.load(_tab_with(tmp_path, shared_afm, **{key: value}))
    assert f"'{key}'" in str(err.value) and ours in str(err.value) and TAB in str(err.value)


def test_truncated_tab_is_refused(tmp_path, shared_afm):
    """Cut at byte 2569 the file held 32 of its declared 4028 points and loaded."""
    data = shared_afm(TAB).read_bytes()
    p = tmp_path / TAB
    p.write_bytes(data[:2569])
    with pytest.raises(FormatError, match=r"declares 4028 points .* holds 32"):
        ehd.load(p)


def test_h5_impossible_sensitivity(tmp_path, shared_afm):
    h5py = pytest.importorskip("h5py")
    p = tmp_path / H5
    p.write_bytes(shared_afm(H5).read_bytes())
    with h5py.File(p, "r+") as h5:
        group = h5[next(iter(h5))]
        key = "sensitivity"
        assert key in group.attrs, dict(group.attrs)
        group.attrs[key] = -group.attrs[key]
    with pytest.raises(FormatError, match="'sensitivity'"):
        ehd.load(p)


# -- JPK archives --------------------------------------------------------------
def _rewrite_zip(src, dst, edit):
    """Copy a zip, passing each member's (name, bytes) through ``edit`` (None drops it)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            out = edit(info.filename, zin.read(info))
            if out is not None:
                zout.writestr(info.filename, out)
    return dst


@pytest.mark.parametrize("value", ["0.0", "-0.043493666407368466", "NaN", "1.0E300"])
def test_jpk_force_multiplier_impossible(tmp_path, shared_afm, value):
    key = b"vDeflection.conversion-set.conversion.force.scaling.multiplier="

    def edit(name, data):
        return re.sub(re.escape(key) + rb"[^\n]+", key + value.encode(), data)

    p = _rewrite_zip(shared_afm(JPK), tmp_path / JPK, edit)
    with pytest.raises(FormatError, match="force.scaling.multiplier"):
        ehd.load(p)
    # an override replaces the file's spring constant: then the file's value does not matter
    if value != "NaN" and value != "1.0E300":
        assert ehd.load(p, spring_constant=0.05)[0].metadata["spring_constant"] == 0.05


def test_jpk_member_larger_than_its_header_is_refused_before_inflating(tmp_path, shared_afm):
    """A channel member inflating far beyond its declared points: refused from the zip directory."""

    def edit(name, data):
        if name.endswith("segments/0/channels/vDeflection.dat"):
            return bytes(64 * 2**20)  # 64 MiB of zeros (~64 kB compressed), 2000 points declared
        return data

    p = _rewrite_zip(shared_afm(JPK), tmp_path / JPK, edit)
    assert p.stat().st_size < 2**20
    t0 = time.process_time()
    with pytest.raises(FormatError, match=r"vDeflection.dat.*refused before inflating"):
        ehd.load(p)
    assert time.process_time() - t0 < 1.0  # cost bound: nothing was inflated


def test_aborted_jpk_recording_is_refused(tmp_path, shared_afm):
    """Like nanite's "bad bead" files: 1 of the declared points recorded per segment."""

    def edit(name, data):
        if name.endswith("segment-header.properties"):
            data = re.sub(rb"(num-points)=2000", rb"\1=1", data)
            data += b"\nforce-segment-header.settings.segment-settings.num-points=4100\n"
            return data
        if name.endswith(".dat"):
            return data[:2]  # one 16-bit sample
        return data

    p = _rewrite_zip(shared_afm(JPK), tmp_path / JPK, edit)
    with pytest.raises(FormatError, match=r"recorded 1 of the 4100 points.*aborted"):
        ehd.load(p)


def test_jpk_rate_of_a_segment_cut_short_follows_the_time_column(shared_afm):
    """afmformats divides the recorded points by the planned duration (271 Hz for 2005 Hz)."""
    curves = ehd.load(shared_afm(MAP2X2))
    for c in curves:
        dt = np.diff(c.time[c.segment == 0])
        assert c.metadata["rate"] == pytest.approx(1.0 / np.median(dt), rel=1e-6)
    assert "recorded" in curves[2].metadata["extra"]["rate_source"]


# -- the shared table ----------------------------------------------------------
def test_bounds_table_is_consistent():
    for (key, unit), b in _calibration.BOUNDS.items():
        assert 0 < b.lowest < b.highest
        if b.plausible:
            assert b.lowest < b.plausible[0] < b.plausible[1] < b.highest
        assert _calibration.calibration_problem(key, b.lowest, unit) is None
        assert _calibration.calibration_problem(key, b.highest * 10, unit)
        assert _calibration.calibration_problem(key, "x", unit)


def test_every_error_is_ours(tmp_path):
    for k in ["nan", "inf", "-inf", "abc"]:
        with pytest.raises(EhdError):
            ehd.load(_text(tmp_path, k=k))
    assert json.dumps(sorted(_calibration.KEYS))


def test_any_zip_member_above_the_cap_is_refused_before_inflating(
    tmp_path, shared_afm, monkeypatch
):
    """Every zip (not only a JPK channel) is bounded by the absolute member and archive caps."""
    from ehd_pipeline.io import _archive

    monkeypatch.setattr(_archive, "MEMBER_CAP", 2**20)

    def edit(name, data):
        return data + b"\n" * (2 * 2**20) if name == "header.properties" else data

    p = _rewrite_zip(shared_afm(JPK), tmp_path / JPK, edit)
    with pytest.raises(
        FormatError,
        match=r"'header.properties' declares \d+ bytes uncompressed, "
        r"more than the cap",
    ):
        ehd.load(p)
    monkeypatch.setattr(_archive, "ARCHIVE_CAP", 2**20)
    monkeypatch.setattr(_archive, "MEMBER_CAP", 2**30)
    with pytest.raises(FormatError, match="the archive declares"):
        ehd.load(p)
