"""Issue 11: FECO on stacks rendered with optical constants the package does not use.

The scenes (:mod:`scenes`): 12 frames, mica 3.1 um per sheet with the SFA groups' Cauchy
mica, Drude silver 48 nm (the package models silver with Johnson & Christy), glass
backing, a degree-2 pixel -> wavelength map; the images from the tests' characteristic-
matrix twin of ``tmm``, checked against ``tmm`` itself for these constants below.
Targets of the issue: symmetric max |error| <= 0.5 nm, film <= 1 nm, >= 95 % of points
resolved, no point more than 5 nm off without a flag, about 99 % within 3 h_err.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenes

render = scenes.render
pytest.importorskip("tifffile")


def _run(path, **kw):
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    return feco_profiles(load_feco_stack(path), **kw)


def _check_targets(res, D, max_err, *, resolved=0.95, within=0.99):
    h, e = res.profiles.h, res.profiles.h_err
    ok = np.isfinite(h)
    assert ok.mean() >= resolved, res.summary()
    err = np.abs(h - D)[ok]
    assert err.max() <= max_err, f"max |error| {err.max() * 1e9:.3f} nm"
    z = err / e[ok]
    assert np.mean(z < 3) >= within, f"{np.mean(z < 3):.3f} within 3 h_err"
    return err


@pytest.mark.slow
def test_twin_matches_tmm_with_the_generator_constants():
    tmm = pytest.importorskip("tmm")  # noqa: F841
    optic = scenes.optics()
    lam = np.linspace(560e-9, 580e-9, 21)
    for D in (0.0, 180e-9):
        np.testing.assert_allclose(
            render.spectrum_fast(lam, [D], optic, [2e-9])[0],
            render.spectrum_tmm(lam, D, optic, 2e-9),
            rtol=1e-9,
            atol=1e-12,
        )
    film = scenes.optics(medium="tetradecane", films=(("pdms", 1.5e-6),))
    np.testing.assert_allclose(
        render.spectrum_fast(lam, [40e-9], film)[0],
        render.spectrum_tmm(lam, 40e-9, film),
        rtol=1e-9,
        atol=1e-12,
    )


@pytest.fixture(scope="module")
def symmetric_frames():
    D = scenes.truth(scenes.D0_FIRST)
    return D, scenes.render_stack(D, seed=1)


@pytest.mark.slow
def test_reference_first_then_a_jump_of_one_fringe(tmp_path, symmetric_frames):
    D, frames = symmetric_frames
    res = _run(scenes.write_stack(tmp_path, frames, reference=0))
    # the jump 0 -> 180 nm is about one fringe spacing: the orders of frame 1 are not those
    # the time link would give, and every frame is still right
    assert not any(res.trace.frame_flags), res.trace.frame_flags
    _check_targets(res, D, 0.5e-9)
    assert res.contact.mica_thickness == pytest.approx(2 * scenes.MICA_SHEET, abs=20e-9)


@pytest.mark.slow
def test_reference_last(tmp_path, symmetric_frames):
    D, frames = symmetric_frames
    # the stack reversed: an approach, a separation to 180 nm, then the contact, last
    D, frames = D[::-1], np.ascontiguousarray(frames[::-1])
    res = _run(scenes.write_stack(tmp_path, frames, reference=-1))
    assert res.trace.reference_frame == frames.shape[0] - 1
    _check_targets(res, D, 0.5e-9)


@pytest.mark.slow
def test_literature_mica_within_model_error_or_flagged(tmp_path, symmetric_frames):
    """The sidecar names no dispersion: the package's mica (a 0.5 % different index) is
    used; the error grows with D (about 0.5 %) and h_err says so."""
    D, frames = symmetric_frames
    side = scenes.interferometer_block(mica=None)
    res = _run(scenes.write_stack(tmp_path, frames, interferometer=side))
    h = res.profiles.h
    off = np.abs(h - D) > 5e-9
    assert not off.any(), "points more than 5 nm off were not flagged"
    _check_targets(res, D, 1.5e-9)


@pytest.mark.slow
def test_soft_film_in_tetradecane(tmp_path):
    films = (("pdms", 1.5e-6),)
    D0 = np.array([0.0, 140.0, 120.0, 100.0, 82.0, 66.0, 52.0, 40.0, 29.0, 19.0, 10.0, 4.0]) * 1e-9
    D = scenes.truth(D0)
    frames = scenes.render_stack(D, optic=scenes.optics(medium="tetradecane", films=films), seed=4)
    side = scenes.interferometer_block(medium="tetradecane", films=films)
    res = _run(scenes.write_stack(tmp_path, frames, interferometer=side))
    err = _check_targets(res, D, 1.0e-9)
    assert np.nanmin(res.profiles.h) > -3e-9
    assert err.size > 0


def test_calibration_degree_by_held_out_residual():
    from ehd_pipeline.feco.calibration import calibrate_from_pairs

    pairs = np.array(scenes.lamp_pairs())
    lin = calibrate_from_pairs(pairs[:, 0], pairs[:, 1], degree=1)
    auto = calibrate_from_pairs(pairs[:, 0], pairs[:, 1], degree="auto")
    assert auto.degree == 2 and auto.degree_selection == "held-out"
    # the held-out residual exposes the missing quadratic term, the fit residual less so
    assert lin.held_out_rms > 3 * auto.held_out_rms
    assert lin.held_out_rms > lin.residual_rms
    px = np.arange(scenes.CAMERA.n_px)
    true = scenes.CAMERA.wavelength(px)
    assert np.max(np.abs(auto(px) - true)) < 0.02e-9
    assert np.max(np.abs(lin(px) - true)) > 0.1e-9
    d = auto.to_dict()
    assert d["degree_selection"] == "held-out" and d["held_out_rms"] > 0


@pytest.mark.parametrize(
    "key, value, pattern",
    [
        ("medium", -1.47, r"interferometer\.medium: refractive index -1\.47 is impossible"),
        ("medium", float("nan"), r"interferometer\.medium: refractive index nan"),
        ("medium", float("inf"), r"interferometer\.medium"),
        (
            "mica",
            {"cauchy": [1.5757, 5.89e5], "wavelength_unit": "nm"},
            r"interferometer\.mica: refractive index .* impossible",
        ),
        ("mica", {"cauchy": [1.5757, float("nan")]}, r"interferometer\.mica\.cauchy"),
        ("mica", {"table": [[500, 1.58], [600, 1.57]]}, r"interferometer\.mica"),
        ("backing", "unobtainium", r"interferometer\.backing: unknown optical material"),
    ],
)
def test_impossible_indices_in_the_sidecar_name_the_key(tmp_path, key, value, pattern):
    from ehd_pipeline.errors import ConfigError
    from ehd_pipeline.feco import read_sidecar

    side = {
        "frame_interval": 0.5,
        "pixel_size": 1e-6,
        "interferometer": {"model": "symmetric", key: value},
    }
    path = tmp_path / "s.feco.yaml"
    path.write_text(yaml.safe_dump(side))
    with pytest.raises(ConfigError, match=pattern):
        read_sidecar(path)


def test_dispersion_as_data_and_as_callable():
    from ehd_pipeline.feco import SymmetricInterferometer
    from ehd_pipeline.feco.dispersion import Cauchy, index_from_config

    c = index_from_config({"cauchy": [1.5757, 5.89e5]}, "mica")
    assert isinstance(c, Cauchy)
    lam = np.array([500e-9, 600e-9])
    np.testing.assert_allclose(c(lam), 1.5757 + 5.89e5 / (lam * 1e10) ** 2)
    t = index_from_config({"table": [[450, 1.59], [550, 1.585], [650, 1.58]]}, "mica")
    assert t(np.array([550e-9]))[0] == pytest.approx(1.585)
    gen = scenes.render.cauchy_mica(*scenes.CAUCHY)
    s = SymmetricInterferometer("water", mica=gen)  # a plain callable
    assert np.isfinite(s.mirror_phase(lam)).all()


@pytest.mark.slow
@pytest.mark.parametrize(
    "medium, films",
    [("water", ()), ("tetradecane", (("pdms", 1.5e-6),))],
    ids=["symmetric", "pdms-film"],
)
def test_contact_test_tells_0_from_4_and_25_nm(tmp_path, medium, films):
    """The odd/even statistic D_ref (ehd_pipeline/feco/_contact.py) of the reference frame."""
    from ehd_pipeline.errors import FringeError

    got = {}
    for gap in (0.0, 4e-9, 25e-9):
        D = scenes.truth(np.array([gap, 60e-9, 30e-9]), 60)
        frames = scenes.render_stack(D, optic=scenes.optics(medium=medium, films=films), seed=3)
        folder = tmp_path / f"g{gap * 1e9:.0f}"
        folder.mkdir()
        side = scenes.interferometer_block(medium=medium, films=films)
        path = scenes.write_stack(folder, frames, interferometer=side)
        if gap > 0:  # refused by default: every thickness would be off by the gap
            with pytest.raises(FringeError, match="not in contact"):
                _run(path)
        res = _run(path, reference_check="warn")
        got[gap] = (
            res.info["reference_gap_m"],
            res.info["reference_gap_err_m"],
            res.info["reference_check"],
        )
    g0, s0, v0 = got[0.0]
    assert v0 == "contact" and abs(g0) < 3 * s0 and s0 < 0.5e-9
    for gap in (4e-9, 25e-9):
        g, s, v = got[gap]
        assert v == "not in contact", got
        assert abs(g - gap) < max(3 * s, 0.05 * gap), got


@pytest.mark.slow
def test_mica_wedge_found_in_the_contact_frame_and_corrected(tmp_path):
    """+-2.5 nm per sheet at the slit ends (the issue: errors up to 6.7 nm, no flag)."""
    D = scenes.truth(scenes.D0_FIRST)
    x = scenes.x_rows()
    wedge = 2.5e-9 * x / np.abs(x).max()  # per sheet
    frames = scenes.render_stack(D, seed=1, mica_change=wedge)
    res = _run(scenes.write_stack(tmp_path, frames, reference=0))
    assert res.info["mica_non_uniform"] is True
    lo, hi = res.info["mica_change_range_m"]
    assert 9e-9 < hi - lo < 11e-9  # total (both sheets): 10 nm end to end
    _check_targets(res, D, 0.5e-9)
    assert not (np.abs(res.profiles.h - D) > 5e-9).any()


@pytest.mark.slow
def test_uniform_mica_is_not_corrected(tmp_path, symmetric_frames):
    D, frames = symmetric_frames
    res = _run(scenes.write_stack(tmp_path, frames, reference=0))
    assert res.info["mica_non_uniform"] is False


@pytest.mark.slow
@pytest.mark.parametrize(
    "second, why",
    [(45e-9, "double exposure"), (8e-9, "merged fringes")],
    ids=["double-exposure", "merged"],
)
def test_a_frame_showing_two_states_is_flagged(tmp_path, symmetric_frames, second, why):
    """Frame 6 is the sum of two exposures 45 nm (separate fringes) or 8 nm (blurred into
    one line) apart: flagged, never reported as one of its states (the issue: no flag)."""
    D, frames = symmetric_frames
    other = scenes.render_stack(D[6:7] + second, seed=2).astype(float)[0]
    frames = frames.copy()
    frames[6] = np.clip(0.5 * (frames[6].astype(float) + other), 0, 65535).astype(np.uint16)
    res = _run(scenes.write_stack(tmp_path, frames, reference=0))
    assert res.trace.frame_flags[6].startswith(why), res.trace.frame_flags[6]
    assert np.isnan(res.profiles.h[6]).all()
    keep = np.arange(D.shape[0]) != 6
    assert not any(f for i, f in enumerate(res.trace.frame_flags) if i != 6)
    assert np.nanmax(np.abs(res.profiles.h[keep] - D[keep])) < 0.5e-9


@pytest.mark.slow
def test_reference_in_a_file_of_its_own(tmp_path, symmetric_frames):
    import tifffile

    D, frames = symmetric_frames
    tifffile.imwrite(tmp_path / "contact.tif", frames[:1], photometric="minisblack")
    path = scenes.write_stack(
        tmp_path,
        np.ascontiguousarray(frames[1:]),
        reference=None,
        extra={"reference_file": "contact.tif"},
    )
    res = _run(path)
    assert res.profiles.h.shape == D[1:].shape and res.trace.reference_frame is None
    assert res.summary()["reference_frame"] is None
    # the report names the reference file and shows this stack's first and last frames
    # (not frame -1 as "the reference frame")
    from types import SimpleNamespace

    from ehd_pipeline.report.figures import feco_figure
    from ehd_pipeline.workflow._sfa import _feco_record

    rec = _feco_record(0, SimpleNamespace(metadata={"format": "feco-stack"}), res)
    assert rec.settings["reference_frame"] is None
    assert rec.settings["reference_file"].endswith("contact.tif")
    assert rec.arrays["frames"].values.tolist() == [0, D.shape[0] - 2]
    fig = feco_figure(SimpleNamespace(analyses={"feco-0": rec}), "feco-0")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts] + [
        ax.get_title() for ax in fig.axes
    ]
    assert any("reference (contact) frame: from" in t and "contact.tif" in t for t in texts)
    assert not any(t.startswith("reference (contact) frame 0") for t in texts)
    assert res.info["reference"]["file"].endswith("contact.tif")
    # every frame of the stack is 180 nm or less away from the contact: the first is a jump
    _check_targets(res, D[1:], 0.5e-9)
    # the same from another stack in the Python API
    from ehd_pipeline.feco import load_feco_stack

    other = load_feco_stack(scenes.write_stack(tmp_path, frames[:2], name="ref"))
    res2 = _run(path, reference=other)
    np.testing.assert_allclose(res2.profiles.h, res.profiles.h, equal_nan=True)


@pytest.mark.slow
def test_unpolarised_doublets_one_polarisation_kept(tmp_path):
    """beta/gamma doublets (both polarisations, mu_beta = mu_gamma - 0.0052): of every pair
    the gamma member is traced (the issue: refused)."""
    D = scenes.truth(scenes.D0_FIRST)
    gamma = scenes.optics()
    beta = render.Interferometer(
        mica_thickness=gamma.mica_thickness,
        medium="water",
        mica=render.cauchy_mica(scenes.CAUCHY[0] - 0.0052, scenes.CAUCHY[1]),
        silver=gamma.silver,
        silver_thickness=gamma.silver_thickness,
    )
    both = 0.5 * (
        scenes.render_stack(D, seed=1, optic=gamma).astype(float)
        + scenes.render_stack(D, seed=2, optic=beta).astype(float)
    )
    frames = np.clip(both, 0, 65535).astype(np.uint16)
    res = _run(scenes.write_stack(tmp_path, frames, reference=0))
    assert res.info["doublets"]["kept"] == "gamma"
    _check_targets(res, D, 0.5e-9)
