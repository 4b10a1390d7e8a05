"""Wavelength calibration: pairs, mercury-lamp exposures, calibration files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import tifffile

from ehd_pipeline.errors import CalibrationError, ConfigError, FormatError
from ehd_pipeline.feco.calibration import (
    MERCURY_LINES,
    WavelengthCalibration,
    calibrate_from_mercury,
    calibrate_from_pairs,
    load_calibration,
)

GREEN, YELLOW1, YELLOW2 = MERCURY_LINES


def hg_frame(
    rng,
    *,
    start,
    dispersion,
    n_px=1024,
    n_slit=48,
    fwhm=3.2,
    noise=8.0,
    lines=MERCURY_LINES,
    amplitudes=(2500.0, 1200.0, 1400.0),
    extra=(),
):
    """Synthetic mercury exposure: Gaussian lines at exactly known sub-pixel columns.

    The wavelength at column p is ``start + dispersion * p`` (linear), on a
    sloped, curved background with Gaussian noise. Returns (image, true column
    of each line).
    """
    x = np.arange(n_px, dtype=float)
    spectrum = 300.0 + 0.2 * x + 150.0 * np.sin(x / n_px * np.pi)
    centres = []
    for wl, amp in list(zip(lines, amplitudes)) + list(extra):
        c = (wl - start) / dispersion
        centres.append(c)
        spectrum = spectrum + amp * np.exp(-0.5 * ((x - c) / (fwhm / 2.3548)) ** 2)
    image = spectrum[None, :] + rng.normal(0.0, noise, (n_slit, n_px))
    return image, np.array(centres[: len(lines)])


# -- pairs -------------------------------------------------------------------------


def test_pairs_recover_a_quadratic_exactly():
    coef = np.array([540e-9, 0.055e-9, 1.5e-15])
    px = np.array([10.0, 200.5, 480.25, 700.0, 1010.0])
    wl = np.polynomial.polynomial.polyval(px, coef)
    cal = calibrate_from_pairs(px, wl, degree=2)
    assert cal.degree == 2 and cal.redundant and cal.n_points == 5
    np.testing.assert_allclose(cal.coefficients, coef, rtol=1e-7)
    assert np.max(np.abs(cal.residuals)) < 1e-18
    assert cal.residual_rms < 1e-18
    q = np.linspace(0, 1023, 11)
    np.testing.assert_allclose(
        cal(q), np.polynomial.polynomial.polyval(q, coef), rtol=0, atol=1e-18
    )
    np.testing.assert_allclose(cal.derivative(q), coef[1] + 2 * coef[2] * q, rtol=1e-7)
    np.testing.assert_allclose(cal.inverse(cal(q)), q, atol=1e-6)


def test_pairs_report_residuals_with_noise():
    rng = np.random.default_rng(3)
    px = np.linspace(0, 1000, 12)
    sigma = 0.02e-9
    truth = 500e-9 - 0.07e-9 * px  # decreasing with column
    wl = truth + rng.normal(0, sigma, px.size)
    cal = calibrate_from_pairs(px, wl, degree=1)
    np.testing.assert_allclose(cal.residuals, cal(px) - wl, atol=1e-22)
    assert cal.derivative(0.0) < 0
    # standard error of a 2-parameter fit ~ sigma (chi-square with 10 dof)
    assert 0.4 * sigma < cal.residual_rms < 1.7 * sigma
    expected = math.sqrt(np.sum(cal.residuals**2) / (px.size - 2))
    assert cal.residual_rms == pytest.approx(expected)
    np.testing.assert_allclose(cal.inverse(cal(px)), px, atol=1e-9)


def test_exact_fit_has_no_rms_and_too_few_points_say_how_many():
    cal = calibrate_from_pairs([100.0, 900.0], [550e-9, 600e-9])
    assert not cal.redundant and math.isnan(cal.residual_rms)
    assert cal(500.0) == pytest.approx(575e-9)
    with pytest.raises(CalibrationError, match="at least 3 points"):
        calibrate_from_pairs([100.0, 900.0], [550e-9, 600e-9], degree=2)
    with pytest.raises(CalibrationError, match="at least 2 points"):
        calibrate_from_pairs([100.0, 100.0], [550e-9, 600e-9])


def test_pairs_in_nanometres_are_refused_with_a_hint():
    with pytest.raises(CalibrationError, match="metres.*pairs_nm"):
        calibrate_from_pairs([100.0, 900.0], [550.0, 600.0])


def test_non_monotonic_fit_is_refused():
    with pytest.raises(CalibrationError, match="not monotonic"):
        calibrate_from_pairs([0.0, 500.0, 1000.0], [550e-9, 600e-9, 550e-9], degree=2)


def test_dict_round_trip():
    cal = calibrate_from_pairs(
        [10.0, 300.0, 800.0, 1000.0], [540e-9, 560e-9, 590.2e-9, 603e-9], degree=2, source="pairs"
    )
    d = cal.to_dict()
    d2 = json.loads(json.dumps(d))  # JSON-able
    back = WavelengthCalibration.from_dict(d2)
    for name in ("coefficients", "pixels", "wavelengths", "residuals"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name))
    assert back.degree == 2 and back.source == "pairs"
    assert back.residual_rms == cal.residual_rms
    exact = calibrate_from_pairs([0.0, 1000.0], [550e-9, 600e-9])
    d = json.loads(json.dumps(exact.to_dict()))
    assert d["residual_rms"] is None
    assert math.isnan(WavelengthCalibration.from_dict(d).residual_rms)
    with pytest.raises(CalibrationError):
        WavelengthCalibration.from_dict({"degree": 1})


def test_calibration_is_immutable():
    cal = calibrate_from_pairs([0.0, 1000.0], [550e-9, 600e-9])
    with pytest.raises(ValueError):
        cal.coefficients[0] = 0.0
    with pytest.raises(AttributeError):
        cal.degree = 3


# -- mercury -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "start, dispersion",
    [
        (520.3e-9, 0.0613e-9),  # wavelength increases with column
        (600.0e-9, -0.0587e-9),  # decreases
        (544.0e-9, 0.0381e-9),  # higher resolution, lines spread over the chip
    ],
)
def test_mercury_recovers_the_dispersion(start, dispersion):
    rng = np.random.default_rng(11)
    image, centres = hg_frame(rng, start=start, dispersion=dispersion)
    cal = calibrate_from_mercury(image)
    assert cal.redundant and cal.n_points == 3
    lines = np.array(MERCURY_LINES)
    truth = start + dispersion * centres
    np.testing.assert_allclose(truth, lines)  # the synthetic frame is what we think
    assert np.max(np.abs(cal(centres) - lines)) < 0.02e-9
    assert np.sign(cal.derivative(500.0)) == np.sign(dispersion)
    assert cal.derivative(500.0) == pytest.approx(dispersion, rel=2e-3)
    # located to a fraction of a pixel, and the residuals are reported
    order = np.argsort(cal.wavelengths)
    np.testing.assert_allclose(cal.pixels[order], centres[np.argsort(lines)], atol=0.1)
    assert cal.residuals.shape == (3,) and np.isfinite(cal.residual_rms)
    assert cal.residual_rms < 0.02e-9


def test_mercury_ignores_other_lamp_lines_in_view():
    rng = np.random.default_rng(5)
    # a wide range: 404.7, 435.8 and 491.6 nm are in view too
    image, centres = hg_frame(
        rng,
        start=380e-9,
        dispersion=0.25e-9,
        fwhm=2.5,
        extra=[(404.656e-9, 800.0), (435.833e-9, 2000.0), (491.607e-9, 300.0)],
    )
    cal = calibrate_from_mercury(image)
    np.testing.assert_allclose(np.sort(cal.wavelengths), np.sort(MERCURY_LINES))
    assert np.max(np.abs(cal(centres) - np.array(MERCURY_LINES))) < 0.03e-9


def test_mercury_one_line_only_is_an_error_naming_what_was_found():
    rng = np.random.default_rng(2)
    image, _ = hg_frame(rng, start=520e-9, dispersion=0.06e-9, lines=(GREEN,), amplitudes=(2000.0,))
    with pytest.raises(CalibrationError, match=r"found 1 line.*pairs"):
        calibrate_from_mercury(image)


def test_mercury_unresolved_pattern_is_an_error():
    rng = np.random.default_rng(4)
    # three lines, but not spaced like the green line and the yellow doublet
    image, _ = hg_frame(rng, start=500e-9, dispersion=0.06e-9, lines=(520e-9, 540e-9, 560e-9))
    with pytest.raises(CalibrationError, match="spaced like"):
        calibrate_from_mercury(image)


def test_mercury_ambiguous_identification_is_an_error():
    rng = np.random.default_rng(8)
    # the same green+doublet pattern twice (e.g. a second diffraction order shifted in)
    a = 530e-9
    shift = 10e-9
    image, _ = hg_frame(
        rng,
        start=a,
        dispersion=0.06e-9,
        extra=[(w + shift, amp) for w, amp in zip(MERCURY_LINES, (2500.0, 1200.0, 1400.0))],
    )
    with pytest.raises(CalibrationError, match="more than one way"):
        calibrate_from_mercury(image)


def test_mercury_degree_needing_more_lines_says_so():
    rng = np.random.default_rng(9)
    image, _ = hg_frame(rng, start=520e-9, dispersion=0.06e-9)
    with pytest.raises(CalibrationError, match="needs 4 identified lines, found 3"):
        calibrate_from_mercury(image, degree=3)
    exact = calibrate_from_mercury(image, degree=2)
    assert not exact.redundant and math.isnan(exact.residual_rms)


# -- files ---------------------------------------------------------------------------


def test_load_calibration_yaml_json_and_nm(tmp_path):
    pairs = [[100.0, 546.075e-9], [620.0, 576.959e-9], [655.5, 579.065e-9]]
    (tmp_path / "cal.yaml").write_text(
        "pairs: [[100.0, 546.075e-9], [620.0, 576.959e-9], [655.5, 579.065e-9]]\ndegree: 1\n"
    )
    cal = load_calibration(tmp_path / "cal.yaml")
    ref = calibrate_from_pairs(*np.array(pairs).T)
    np.testing.assert_allclose(cal.coefficients, ref.coefficients, rtol=1e-12)
    assert str(tmp_path / "cal.yaml") in cal.source
    (tmp_path / "cal.json").write_text(
        json.dumps({"pairs_nm": [[p, w * 1e9] for p, w in pairs], "degree": 2})
    )
    cal2 = load_calibration(tmp_path / "cal.json")
    assert cal2.degree == 2 and not cal2.redundant
    np.testing.assert_allclose(cal2(np.array(pairs)[:, 0]), np.array(pairs)[:, 1], rtol=1e-12)
    (tmp_path / "bad.yaml").write_text("pairs: [[1, 5.0e-7], [2, 6.0e-7]]\npixels: 3\n")
    with pytest.raises(ConfigError, match="unknown key pixels"):
        load_calibration(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("degree: 1\n")
    with pytest.raises(ConfigError, match="exactly one of pairs"):
        load_calibration(tmp_path / "bad2.yaml")


def test_load_calibration_csv(tmp_path):
    (tmp_path / "cal.csv").write_text(
        "# measured 2024-05-01\npixel, wavelength [nm]\n100.0, 546.075\n620.0, 576.959\n655.5, 579.065\n"
    )
    cal = load_calibration(tmp_path / "cal.csv")
    np.testing.assert_allclose(np.sort(cal.wavelengths), MERCURY_LINES)
    assert cal.degree == 1 and cal.redundant
    (tmp_path / "m.csv").write_text(
        "# degree: 2\npixel,wavelength [m]\n100.0,546.075e-9\n620.0,576.959e-9\n655.5,579.065e-9\n"
    )
    cal_m = load_calibration(tmp_path / "m.csv")
    assert cal_m.degree == 2
    np.testing.assert_allclose(cal_m(100.0), 546.075e-9, rtol=1e-12)
    (tmp_path / "nounit.csv").write_text("pixel, wavelength\n1, 500\n2, 600\n")
    with pytest.raises(FormatError, match="header"):
        load_calibration(tmp_path / "nounit.csv")


@pytest.mark.parametrize("suffix", [".tif", ".png"])
def test_load_calibration_from_a_mercury_image(tmp_path, suffix):
    rng = np.random.default_rng(21)
    start, dispersion = 535.0e-9, 0.0571e-9
    image, centres = hg_frame(rng, start=start, dispersion=dispersion, n_px=800, n_slit=40)
    counts = np.clip(np.round(image * 10), 0, 65535).astype(np.uint16)
    path = tmp_path / f"hg{suffix}"
    if suffix == ".tif":
        tifffile.imwrite(path, counts)
    else:
        import imageio.v3 as iio

        iio.imwrite(path, counts)
    cal = load_calibration(path)
    assert cal.source == f"mercury:{path}"
    assert np.max(np.abs(cal(centres) - np.array(MERCURY_LINES))) < 0.02e-9
    # wavelength along the rows
    tpath = tmp_path / f"hg_t{suffix}"
    if suffix == ".tif":
        tifffile.imwrite(tpath, np.ascontiguousarray(counts.T))
    else:
        import imageio.v3 as iio

        iio.imwrite(tpath, np.ascontiguousarray(counts.T))
    cal_t = load_calibration(tpath, wavelength_axis="y")
    np.testing.assert_allclose(cal_t.coefficients, cal.coefficients, rtol=1e-9)


def test_load_calibration_missing_and_unknown(tmp_path):
    with pytest.raises(FormatError, match="not found"):
        load_calibration(tmp_path / "nope.yaml")
    (tmp_path / "cal.xyz").write_text("x")
    with pytest.raises(FormatError, match="unknown calibration file type"):
        load_calibration(tmp_path / "cal.xyz")
