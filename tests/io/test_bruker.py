"""Bruker Nanoscope reader: the real MultiMode 8 file and synthetic force volumes."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.errors import FormatError, MissingMetadataError
from ehd_pipeline.io import bruker

SPM = "20200904_Egel4-Z1.0_00025.spm"


# -- the real file -------------------------------------------------------------
@pytest.fixture
def real_curve(shared_afm):
    path = shared_afm(SPM)
    curves = bruker.load_bruker(path)
    assert len(curves) == 1
    return curves[0]


def test_real_metadata(real_curve):
    m = real_curve.metadata
    assert m["spring_constant"] == pytest.approx(0.1332, rel=1e-12)
    assert m["sensitivity"] == pytest.approx(27.39e-9, rel=1e-9)
    assert m["ramp_size"] == pytest.approx(3.0e-6, rel=1e-6)
    assert real_curve.segment_counts == {0: 1024, 1: 1024}
    assert m["instrument"] == "MultiMode 8"
    assert m["date"] == "2020-09-04" and m["time_of_day"] == "10:05:18"
    assert m["software"].startswith("NanoScope 9.20")
    # ramp 227.2211 V x 13.203 nm/V in 227.2211 V / 462.282 V/s
    assert m["speed_approach"] == pytest.approx(462.282 * 13.203e-9, rel=1e-6)
    # 1024 points per half period of the 1.01725 Hz ramp cycle (header: Effective BW 2083.33 Hz)
    assert m["rate"] == pytest.approx(2083.33, rel=1e-4)
    assert m["extra"]["bytes per point (from Data length)"] == 4
    assert m["extra"]["Bytes/pixel (declared)"] == 2


def test_real_time_and_height(real_curve):
    c = real_curve
    app, ret = c.segment == 0, c.segment == 1
    assert np.all(np.diff(c.time) > 0)
    z_a, z_r = c.height_piezo[app], c.height_piezo[ret]
    # data.py convention: height decreases on approach, increases on retract
    assert np.all(np.diff(z_a) < 0) and np.all(np.diff(z_r) > 0)
    assert z_a[0] - z_a[-1] == pytest.approx(3.0e-6, rel=1e-6)
    assert z_a[-1] == pytest.approx(z_r[0], abs=1e-15)  # turnaround at full extension
    # one ramp cycle lasts 1 / scan rate (1.01725 Hz)
    assert c.time[-1] + (c.time[1] - c.time[0]) == pytest.approx(1 / 1.01725, rel=1e-4)


def test_real_curve_shape(real_curve):
    c = real_curve
    app = c.segment == 0
    d, f = c.deflection[app], c.force[app]
    n = d.size
    far, near = d[: n // 4], d[-n // 20 :]
    slope_far = abs(np.polyfit(np.arange(far.size), far, 1)[0])
    slope_near = np.polyfit(np.arange(near.size), near, 1)[0]
    assert slope_near > 0, "deflection must rise on contact at the end of the approach"
    assert slope_far < 0.15 * slope_near, "baseline far from the surface must be flat"
    assert np.argmax(f) >= n - 3, "approach force peaks at the end of the ramp"
    rise = f.max() - np.median(f[: n // 4])
    assert 1e-9 < rise < 20e-9, f"contact force rise {rise:.3g} N is not of nN order"
    # the relative trigger (1.2 V above the baseline) must be reached, and not far exceeded
    rise_volts = (d.max() - np.median(d[:50])) / c.metadata["sensitivity"]
    assert 1.2 <= rise_volts < 1.5
    # in contact the tip (height + deflection) moves by less than the base (data.py convention)
    tip = c.tip_position("piezo")[app]
    ratio = np.polyfit(c.height_piezo[app][-n // 20 :], tip[-n // 20 :], 1)[0]
    assert 0 < ratio < 1
    # both stored segments start at the turnaround: deflections there agree within noise
    dr = c.deflection[c.segment == 1]
    assert abs(d[-1] - dr[0]) < 0.05 * (d.max() - d.min())
    # no padding: no run of identical raw values at any segment end
    for seg in (d, dr):
        assert np.unique(seg[:5]).size > 1 and np.unique(seg[-5:]).size > 1


def test_real_overrides_and_registry(shared_afm):
    import ehd_pipeline as ehd
    from ehd_pipeline.io.registry import find_format

    path = shared_afm(SPM)
    c0 = bruker.load_bruker(path)[0]
    c1 = bruker.load_bruker(path, sensitivity=54.78e-9, spring_constant=0.2)[0]
    assert c1.metadata["spring_constant"] == 0.2
    np.testing.assert_allclose(c1.deflection, 2 * c0.deflection, rtol=1e-12)
    assert bruker.detect_bruker(path)
    if "bruker-nanoscope" in {f.name for f in ehd.io.formats().values()}:
        assert find_format(path).name == "bruker-nanoscope"


def test_real_numbered_suffix_detected(shared_afm, tmp_path):
    src = shared_afm(SPM)
    dst = tmp_path / "curve.001"
    dst.write_bytes(src.read_bytes())
    assert bruker.detect_bruker(dst)
    assert len(bruker.load_bruker(dst)[0]) == 2048


@pytest.mark.parametrize("cut", [20_000, 80_000, 85_000, 89_151])
def test_real_truncated(shared_afm, tmp_path, cut):
    data = shared_afm(SPM).read_bytes()
    p = tmp_path / "cut.spm"
    p.write_bytes(data[:cut])
    with pytest.raises(FormatError) as err:
        bruker.load_bruker(p)
    msg = str(err.value)
    assert "cut.spm" in msg
    assert ("Data length" in msg) or ("File list end" in msg)


def test_real_corrupt_offset(shared_afm, tmp_path):
    data = shared_afm(SPM).read_bytes()
    bad = data.replace(b"\\Data offset: 80960", b"\\Data offset: 99960")
    p = tmp_path / "bad.spm"
    p.write_bytes(bad)
    with pytest.raises(FormatError, match=r"bad\.spm.*Data offset"):
        bruker.load_bruker(p)


def test_real_missing_spring_constant(shared_afm, tmp_path):
    data = shared_afm(SPM).read_bytes()
    bad = data.replace(b"\\Spring Constant: 0.1332", b"\\Spring Constant: 0     ")
    p = tmp_path / "nok.spm"
    p.write_bytes(bad)
    with pytest.raises(MissingMetadataError) as err:
        bruker.load_bruker(p)
    assert err.value.keys == ("spring_constant",) and "nok.spm" in str(err.value)
    assert bruker.load_bruker(p, spring_constant=0.1)[0].metadata["spring_constant"] == 0.1


# -- synthetic files from the same header grammar ------------------------------
def make_nanoscope(
    path,
    curves,
    *,
    n_ext,
    n_ret,
    grid=None,
    bpp=4,
    declared_bpp=2,
    defl_scale=0.000375,
    defl_sens="V 50.00000 nm/V",
    zsens=10.0,
    ramp_volts=100.0,
    vel=200.0,
    spring="0.05",
    extra_lines=(),
    data_length=None,
    header_len=16384,
):
    """Write a Nanoscope force file; ``curves`` (n_curves, n_ext + n_ret) raw LSB in stored order."""
    curves = np.asarray(curves)
    lines = [
        r"\*Force file list",
        r"\Version: 0x09200000",
        r"\Date: 01:02:03 PM Mon Jan 06 2025",
        rf"\Data length: {header_len}",
        r"\*Equipment list",
        r"\Description: Synthetic",
        r"\*Scanner list",
        rf"\@Sens. Zsens: V {zsens:.5f} nm/V",
        r"\*Ciao scan list",
        r"\Operating mode: Force",
        rf"\@Sens. DeflSens: {defl_sens}",
    ]
    image_bytes = b""
    offset = header_len
    if grid is not None:
        nx, ny = grid
        image_bytes = np.zeros(nx * ny, "<i2").tobytes()
        lines += [
            r"\*Ciao image list",
            rf"\Data offset: {offset}",
            rf"\Data length: {len(image_bytes)}",
            r"\Bytes/pixel: 2",
            rf"\Samps/line: {nx}",
            rf"\Number of lines: {ny}",
            r"\Scan Size: 2000 nm",
            r"\@2:Image Data: S [Height] " + '"Height"',
        ]
        offset += len(image_bytes)
    data = curves.astype(f"<i{bpp}").tobytes()
    lines += [
        r"\*Ciao force list",
        r"\Scan rate: 1",
        rf"\Forward vel.: {vel}",
        rf"\Reverse vel.: {vel}",
        rf"\Samps/line: {n_ext} {n_ret}",
        r"\Hold Time: 0",
        r"\*Ciao force image list",
        rf"\Data offset: {offset}",
        rf"\Data length: {len(data) if data_length is None else data_length}",
        rf"\Bytes/pixel: {declared_bpp}",
        rf"\Samps/line: {n_ext} {n_ret}",
        rf"\Spring Constant: {spring}",
        r"\@4:Image Data: S [DeflectionError] " + '"Deflection Error"',
        rf"\@4:Z scale: V [Sens. DeflSens] ({defl_scale} V/LSB) 2.5 V",
        rf"\@4:Ramp Size: V [Sens. Zsens] (0.006713765 V/LSB) {ramp_volts} V",
        *extra_lines,
        r"\*File list end",
    ]
    text = ("\r\n".join(lines) + "\r\n").encode("latin-1")
    assert len(text) < header_len
    blob = text + b"\x1a" + b"\x00" * (header_len - len(text) - 1) + image_bytes + data
    path.write_bytes(blob)
    return path


def _synthetic_curves(n_curves, n_ext, n_ret, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_curves):
        contact = 100 * (i + 1)
        ext = np.maximum(0, contact - np.arange(n_ext) * 10) + 1000 * i  # stored: turnaround first
        ret = np.maximum(0, contact - np.arange(n_ret) * 10) + 1000 * i + rng.integers(0, 3, n_ret)
        out.append(np.concatenate([ext, ret]))
    return np.array(out)


def test_force_volume_layout(tmp_path):
    raw = _synthetic_curves(6, 16, 12)
    p = make_nanoscope(tmp_path / "fv.spm", raw, n_ext=16, n_ret=12, grid=(3, 2))
    curves = bruker.load_bruker(p)
    assert len(curves) == 6
    for i, c in enumerate(curves):
        m = c.metadata
        assert (m["grid_index_x"], m["grid_index_y"]) == (i % 3, i // 3)
        assert m["grid_shape_x"] == 3 and m["grid_shape_y"] == 2
        assert m["grid_size_x"] == pytest.approx(2e-6)
        assert c.segment_counts == {0: 16, 1: 12}
        volts = c.deflection / 50e-9
        # approach in time order = stored extend reversed; retract as stored
        np.testing.assert_allclose(volts[:16], raw[i, :16][::-1] * 0.000375, rtol=1e-12)
        np.testing.assert_allclose(volts[16:], raw[i, 16:] * 0.000375, rtol=1e-12)
        # ramp 100 V x 10 nm/V = 1 um, in 100 V / 200 V/s = 0.5 s per segment
        assert m["ramp_size"] == pytest.approx(1e-6)
        assert m["speed_approach"] == pytest.approx(2e-6)
        assert c.time[15] == pytest.approx(0.5 * 15 / 16)
        assert c.time[16] == pytest.approx(0.5)
        assert c.height_piezo[0] == pytest.approx(1e-6) and c.height_piezo[15] == 0.0


def test_two_byte_data_and_units(tmp_path):
    raw = _synthetic_curves(1, 8, 8)
    p = make_nanoscope(tmp_path / "s16.spm", raw, n_ext=8, n_ret=8, bpp=2, defl_sens="V 0.02 V/nm")
    c = bruker.load_bruker(p)[0]
    assert c.metadata["sensitivity"] == pytest.approx(50e-9)
    assert c.metadata["extra"]["bytes per point (from Data length)"] == 2
    np.testing.assert_allclose(c.deflection[8:], raw[0, 8:] * 0.000375 * 50e-9, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(data_length=1000), "Data length"),
        (dict(spring="abc"), "Spring Constant"),
        (dict(defl_sens="V 27 furlong/V"), "Sens. DeflSens"),
        (dict(ramp_volts=-3), "Ramp Size"),
        (dict(vel=0), "Forward vel."),
    ],
)
def test_bad_headers(tmp_path, kwargs, field):
    raw = _synthetic_curves(1, 8, 8)
    p = make_nanoscope(tmp_path / "bad.spm", raw, n_ext=8, n_ret=8, **kwargs)
    with pytest.raises(FormatError) as err:
        bruker.load_bruker(p)
    assert "bad.spm" in str(err.value) and field in str(err.value)


def test_force_volume_wrong_count(tmp_path):
    raw = _synthetic_curves(5, 8, 8)  # grid says 6
    p = make_nanoscope(tmp_path / "fv5.spm", raw, n_ext=8, n_ret=8, grid=(3, 2))
    with pytest.raises(FormatError, match="fv5.spm.*Data length.*6 curve"):
        bruker.load_bruker(p)


def test_detect(tmp_path):
    raw = _synthetic_curves(1, 8, 8)
    p = make_nanoscope(tmp_path / "x.000", raw, n_ext=8, n_ret=8)
    assert bruker.detect_bruker(p)
    image = tmp_path / "image.000"
    image.write_bytes(b"\\*File list\r\n\\Version: 0x09200000\r\n\\*Ciao image list\r\n")
    assert not bruker.detect_bruker(image)
    other = tmp_path / "other.spm"
    other.write_text("time,height\n1,2\n")
    assert not bruker.detect_bruker(other)
    with pytest.raises(FormatError, match="other.spm.*not a Bruker"):
        bruker.load_bruker(other)
    assert not bruker.detect_bruker(tmp_path / "does-not-exist.spm")


def test_parse_ciao():
    v = bruker.parse_ciao("V [Sens. DeflSens] (0.0003750000 V/LSB) 2.500000 V")
    assert (v.kind, v.soft_scale, v.hard_scale, v.hard_scale_unit, v.value, v.unit) == (
        "V",
        "Sens. DeflSens",
        0.000375,
        "V/LSB",
        2.5,
        "V",
    )
    s = bruker.parse_ciao('S [DeflectionError] "Deflection Error"')
    assert (s.kind, s.soft_scale, s.unit, s.value) == (
        "S",
        "DeflectionError",
        "Deflection Error",
        None,
    )
    z = bruker.parse_ciao("V 13.20300 nm/V")
    assert (z.soft_scale, z.hard_scale, z.value, z.unit) == (None, None, 13.203, "nm/V")
    # malformed values raise the project's FormatError (also a ValueError), as documented
    for bad, what in (("X 1.0 nm", "not a Ciao value"), ("V (abc V/LSB) 2.0 V", "hard scale")):
        with pytest.raises(FormatError, match=what):
            bruker.parse_ciao(bad)


# -- the real force volume (16 x 16) --------------------------------------------
FV = "20200903_Egel2.0_00023.spm"


@pytest.fixture(scope="module")
def fv_curves():
    from tests.conftest import shared_file

    return bruker.load_bruker(shared_file(FV))


def test_force_volume_scaling_matches_trigger_and_single_curve(fv_curves, real_curve):
    """Every curve's approach rises by the relative trigger, 1.2 V x 27.39 nm/V = 32.87 nm."""
    trigger = 1.2 * 27.39e-9
    rises, noise = [], []
    for c in fv_curves:
        d = c.deflection[c.segment == 0]
        rises.append(d.max() - np.median(d[:200]))
        noise.append(np.std(np.diff(d[:300])))
    rises = np.array(rises)
    assert np.all((rises > 0.95 * trigger) & (rises < 1.1 * trigger))
    assert np.median(rises) == pytest.approx(33.3e-9, rel=0.01)
    # the noise of the far baseline matches the single-curve file taken the next day
    d1 = real_curve.deflection[real_curve.segment == 0]
    assert np.median(noise) == pytest.approx(np.std(np.diff(d1[:300])), rel=0.3)
    m = fv_curves[0].metadata
    assert m["setpoint"] == pytest.approx(trigger * 0.1332, rel=1e-9)
    assert "8 fractional bits" in m["extra"]["sample encoding"]
    assert "fractional" not in real_curve.metadata["extra"]["sample encoding"]


def test_force_volume_grid_and_positions(fv_curves):
    assert len(fv_curves) == 256
    pitch = 2e-6 / 16
    for i in (0, 1, 16, 255):
        m = fv_curves[i].metadata
        assert (m["grid_shape_x"], m["grid_shape_y"]) == (16, 16)
        assert m["grid_size_x"] == m["grid_size_y"] == pytest.approx(2e-6, rel=1e-12)
        assert (m["grid_index_x"], m["grid_index_y"]) == (i % 16, i // 16)
        assert m["position_x"] == pytest.approx((i % 16 + 0.5 - 8) * pitch, abs=1e-15)
        assert m["position_y"] == pytest.approx((i // 16 + 0.5 - 8) * pitch, abs=1e-15)
    xs = [c.metadata["position_x"] for c in fv_curves]
    assert max(xs) - min(xs) == pytest.approx(2e-6 - pitch)


def test_pyfmlab_header_facts(fv_curves, real_curve):
    """Mirrors PyFMReader's tests/test_pyafmreader.py test_load_NANOSC_{single_curve,FV}_header.

    Their facts in our units: zscan_sens 13.203 nm/V, defl_sens 27.39 nm/V, spring constant
    0.1332 N/m, 1024 + 1024 points, forward/reverse velocity 462.282 (single) / 308.188 (FV)
    V/s, ramp 227.2211 V (single) / 151.4807 V (FV), FV grid 16 x 16 over 2e-6 m x 2e-6 m,
    instrument MultiMode 8, version 0x0920B046, trigger mode Relative.
    """
    for c, vel, ramp_v in ((real_curve, 462.282, 227.2211), (fv_curves[0], 308.188, 151.4807)):
        m = c.metadata
        assert m["sensitivity"] == pytest.approx(27.39e-9, rel=1e-12)
        assert m["spring_constant"] == pytest.approx(0.1332, rel=1e-12)
        assert c.segment_counts == {0: 1024, 1: 1024}
        assert m["speed_approach"] == pytest.approx(vel * 13.203e-9, rel=1e-9)
        assert m["speed_retract"] == pytest.approx(vel * 13.203e-9, rel=1e-9)
        assert m["ramp_size"] == pytest.approx(ramp_v * 13.203e-9, rel=1e-9)
        assert m["instrument"] == "MultiMode 8"
        assert m["extra"]["Version"] == "0x0920B046"
        assert m["extra"]["Trigger mode"] == "Relative"
        assert m["extra"]["Deflection Sensitivity Correction"] == "1.08"
        assert m["extra"]["Bytes/pixel (declared)"] == 2
    assert "grid_shape_x" not in real_curve.metadata
    m = fv_curves[0].metadata
    assert (m["grid_shape_x"], m["grid_shape_y"]) == (16, 16)
    assert (m["grid_size_x"], m["grid_size_y"]) == (pytest.approx(2e-6), pytest.approx(2e-6))


@pytest.mark.parametrize(
    "line, field",
    [
        (r"\@Z magnify: C [4:Z scale] 2.000000", "Z magnify"),
        (r"\@4:Z offset: V [Sens. DeflSens] (0.0003750000 V/LSB) 0.5 V", "Z offset"),
        (r"\Invert: Inverted", "Invert"),
    ],
)
def test_unverified_scale_fields_are_refused(tmp_path, line, field):
    raw = _synthetic_curves(1, 8, 8)
    p = make_nanoscope(tmp_path / "z.spm", raw, n_ext=8, n_ret=8, extra_lines=(line,))
    with pytest.raises(FormatError, match=field):
        bruker.load_bruker(p)


def test_channel_chosen_by_name(tmp_path):
    raw = _synthetic_curves(1, 8, 8)
    p = make_nanoscope(tmp_path / "two.spm", raw, n_ext=8, n_ret=8)
    blob = p.read_bytes()
    # a second force image list, of the height sensor, listed first
    height = (
        r"\*Ciao force image list"
        "\r\n"
        r"\Data offset: 16384"
        "\r\n"
        rf"\Data length: {raw.size * 4}"
        "\r\n"
        r"\Samps/line: 8 8"
        "\r\n"
        r'\@4:Image Data: S [ZSensor] "Height Sensor"'
        "\r\n"
    ).encode()
    i = blob.index(rb"\*Ciao force image list")
    q = tmp_path / "two_channels.spm"
    q.write_bytes(blob[:i] + height + blob[i : 16384 - len(height)] + blob[16384:])
    c = bruker.load_bruker(q)[0]
    assert c.metadata["extra"]["channel"] == "Deflection Error"
    assert c.metadata["extra"]["channels"] == "Height Sensor, Deflection Error"
