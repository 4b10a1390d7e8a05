"""FECO images rendered with an independent optics model -> feco_profiles -> the known D(x, t).

The images come from :mod:`tests.feco.render` (``tmm``, or its vectorised
characteristic-matrix twin checked against ``tmm`` here); the inversion is
:mod:`ehd_pipeline.feco`. Accuracy targets of the issue: |D - truth| < 0.5 nm
for D < 200 nm with symmetric mica, < 1 nm with a soft film in the stack.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("feco_render", HERE / "render.py")
render = importlib.util.module_from_spec(_spec)
sys.modules["feco_render"] = render  # dataclasses look their module up there
_spec.loader.exec_module(render)

tifffile = pytest.importorskip("tifffile")

PIXEL = 1.0e-6  # m per slit row at the sample
RADIUS = 2.0e-2  # m, radius of curvature of the crossed cylinders
N_SLIT = 41
CAMERA = render.Camera(wavelength_first=535e-9, dispersion=0.2e-9, n_px=400)


def _x():
    return (np.arange(N_SLIT) - N_SLIT // 2) * PIXEL


def _write_stack(
    tmp_path, frames, times, interferometer, *, calibration_pairs=True, mercury=None, reference=0
):
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, frames, photometric="minisblack")
    lam = CAMERA.pixel_wavelengths()
    side = {
        "frame_times": [float(t) for t in times],
        "pixel_size": PIXEL,
        "reference_frame": reference,
        "interferometer": interferometer,
        "metadata": {"radius_of_curvature": RADIUS},
    }
    if mercury is not None:
        tifffile.imwrite(tmp_path / "hg.tif", mercury, photometric="minisblack")
        side["calibration"] = {"mercury_image": "hg.tif", "degree": 1}
    elif calibration_pairs:
        px = [0, 100, 200, 300, 399]
        side["calibration"] = {"pairs": [[p, float(lam[p])] for p in px], "degree": 1}
    (tmp_path / "stack.feco.yaml").write_text(yaml.safe_dump(side))
    return path


def test_fast_renderer_matches_tmm():
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    lam = np.linspace(540e-9, 600e-9, 61)
    for D in (0.0, 37e-9, 180e-9):
        a = render.spectrum_tmm(lam, D, optics)
        b = render.spectrum_fast(lam, [D], optics)[0]
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)
    film = render.Interferometer(
        mica_thickness=4.0e-6, medium="tetradecane", films=(("pdms", 1.5e-6),)
    )
    np.testing.assert_allclose(
        render.spectrum_fast(lam, [55e-9], film)[0],
        render.spectrum_tmm(lam, 55e-9, film),
        rtol=1e-9,
        atol=1e-12,
    )


def _truth_symmetric():
    x = _x()
    D0 = np.array([0.0, 3e-9, 20e-9, 60e-9, 120e-9, 175e-9])  # central gaps
    D = D0[:, None] + x[None, :] ** 2 / (2 * RADIUS)  # up to ~185 nm
    return D


DIM = render.Camera(
    wavelength_first=535e-9,
    dispersion=0.2e-9,
    n_px=400,
    peak_counts=1500.0,
    resolution=0.3e-9,
    read_noise=8.0,
)


@pytest.mark.parametrize(
    "engine, camera",
    [pytest.param("tmm", CAMERA, marks=pytest.mark.slow), ("fast", DIM)],
    ids=["tmm-bright", "fast-dim-broad"],
)
def test_symmetric_mica_within_half_a_nanometre(tmp_path, engine, camera):
    from ehd_pipeline import load
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    D = _truth_symmetric()
    assert D.max() < 200e-9
    frames = render.render(D, optics, camera, engine=engine, seed=3)
    path = _write_stack(
        tmp_path,
        frames,
        np.arange(D.shape[0]) * 0.5,
        {"model": "symmetric", "medium": "water", "silver_thickness": optics.silver_thickness},
    )
    stack = load_feco_stack(path)
    res = feco_profiles(stack)
    h = res.profiles.h
    ok = np.isfinite(h)
    assert ok.mean() > 0.95, res.summary()
    err = np.abs(h - D)[ok]
    assert err.max() < 0.5e-9, f"max |D error| = {err.max() * 1e9:.3f} nm"
    # the reported errors are honest: most points within 3 sigma, none wildly off
    z = (np.abs(h - D) / res.profiles.h_err)[ok]
    # (h_err includes the model-error term, 0.3 % of D: ~0.3 nm at 100 nm)
    assert np.mean(z < 3) > 0.99 and np.median(res.profiles.h_err[ok]) < 0.4e-9
    # mica thickness of the contact frame, which fits integer orders: no warning
    assert abs(res.contact.mica_thickness - 4.0e-6) < 10e-9
    assert res.summary()["warnings"] == []
    # the output file round trip via ehd feco
    from ehd_pipeline.cli import main

    out = tmp_path / "profiles.h5"
    assert main(["feco", str(path), "-o", str(out), "--json"]) == 0
    (fp,) = load(out)
    np.testing.assert_allclose(fp.h, h, equal_nan=True)
    assert fp.metadata["coordinate"] == "lateral"
    assert json.loads(fp.metadata["extra"]["feco_orders"]) == [int(n) for n in res.orders]
    assert main(["feco", str(path), "-o", str(out)]) == 2  # no silent overwrite


def test_orders_that_enter_after_contact(tmp_path):
    # D grows to ~400 nm along the slit: fringes of higher orders enter the window that the
    # contact frame never showed; their contact wavelengths come from the fitted mica
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    pixel, n_slit, radius = 2e-6, 81, 1e-2
    x = (np.arange(n_slit) - n_slit // 2) * pixel
    D = np.array([60e-9, 20e-9, 0.0])[:, None] + x[None, :] ** 2 / (2 * radius)
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    frames = render.render(D, optics, CAMERA, seed=31)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, frames, photometric="minisblack")
    lam = CAMERA.pixel_wavelengths()
    side = {
        "frame_interval": 1.0,
        "pixel_size": pixel,
        "interferometer": {
            "model": "symmetric",
            "medium": "water",
            "silver_thickness": optics.silver_thickness,
        },
        "calibration": {"pairs": [[p, float(lam[p])] for p in (0, 200, 399)]},
    }
    (tmp_path / "stack.feco.yaml").write_text(yaml.safe_dump(side))
    res = feco_profiles(load_feco_stack(path))
    new = sorted(set(res.orders.tolist()) - set(res.info["contact_orders"]))
    assert new, "no order entered after contact: the test does not test what it says"
    for n in new:
        k = res.orders.tolist().index(n)
        d = res.thickness[..., k]
        ok = np.isfinite(d)
        assert ok.sum() > 20
        assert np.max(np.abs(d - D)[ok]) < 0.5e-9, (n, np.max(np.abs(d - D)[ok]))
    assert np.nanmax(np.abs(res.profiles.h - D)) < 0.5e-9


def test_soft_film_in_the_stack_within_one_nanometre(tmp_path):
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    films = [{"material": "pdms", "thickness": 1.5e-6}]
    optics = render.Interferometer(
        mica_thickness=4.0e-6, medium="tetradecane", films=(("pdms", 1.5e-6),)
    )
    x = _x()
    D0 = np.array([0.0, 8e-9, 45e-9, 110e-9])
    D = D0[:, None] + x[None, :] ** 2 / (2 * RADIUS)
    frames = render.render(D, optics, CAMERA, engine="fast", seed=5)
    path = _write_stack(
        tmp_path,
        frames,
        np.arange(D.shape[0]) * 1.0,
        {
            "model": "multilayer",
            "medium": "tetradecane",
            "mica": "mica",
            "silver_thickness": optics.silver_thickness,
            "films": films,
        },
    )
    res = feco_profiles(load_feco_stack(path))
    h = res.profiles.h
    ok = np.isfinite(h)
    assert ok.mean() > 0.95, res.summary()
    err = np.abs(h - D)[ok]
    assert err.max() < 1e-9, f"max |D error| = {err.max() * 1e9:.3f} nm"
    assert res.summary()["warnings"] == []


def test_mercury_calibration_end_to_end(tmp_path):
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    D = _truth_symmetric()[[0, 3]]
    frames = render.render(D, optics, CAMERA, engine="fast", seed=8)
    path = _write_stack(
        tmp_path,
        frames,
        [0.0, 1.0],
        {"model": "symmetric", "medium": "water"},
        mercury=render.mercury_frame(CAMERA),
    )
    res = feco_profiles(load_feco_stack(path))
    ok = np.isfinite(res.profiles.h)
    assert ok.mean() > 0.95
    assert np.abs(res.profiles.h - D)[ok].max() < 0.7e-9


def _ehd_dimple():
    """Profiles h(r, t) of a soft wall pushed through viscous oil by a spring: a wide dimple."""
    from ehd_pipeline import solve
    from ehd_pipeline.solver import Scene

    scene = {
        "probe": {"radius": 5e-3},
        "fluid": {"viscosity": 0.194},
        "wall": {"model": "half_space", "youngs_modulus": 1.0e7, "poisson_ratio": 0.49},
        "spring": {"stiffness": 165.0},
        "drive": {"start_separation": 2e-6, "velocity": 1e-5, "stop": {"central_gap": 50e-9}},
        "numerics": {"grid_points": 120, "rtol": 1e-5, "r_max": 300e-6},
    }
    res = solve(Scene.from_dict(scene))
    assert res.success, res.message
    return res


@pytest.mark.slow
def test_round_trip_of_a_dimpled_ehd_profile(tmp_path):
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    res = _ehd_dimple()
    pixel, n_slit = 5e-6, 61  # the slit spans +-150 um, inside the rim
    x = (np.arange(n_slit) - n_slit // 2) * pixel
    picks = [k for k in range(res.t.size) if res.h[k][0] < 150e-9][::3][-5:]
    h_true = np.array([np.interp(np.abs(x), res.r, res.h[k]) for k in picks])
    # a dimple: the centre is further than the film at the slit's ends
    assert h_true[-1, n_slit // 2] > h_true[-1].min() + 10e-9
    # reference: the flattened contact afterwards (D = 0 over the slit)
    D = np.vstack([h_true, np.zeros(n_slit)])
    optics = render.Interferometer(mica_thickness=4.0e-6, medium=1.45)
    frames = render.render(D, optics, CAMERA, engine="fast", seed=11)
    times = [float(res.t[k]) for k in picks] + [float(res.t[picks[-1]]) + 60.0]
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, frames, photometric="minisblack")
    lam = CAMERA.pixel_wavelengths()
    side = {
        "frame_times": times,
        "pixel_size": pixel,
        "reference_frame": -1,
        "interferometer": {"model": "symmetric", "medium": 1.45},
        "calibration": {"pairs": [[p, float(lam[p])] for p in (0, 200, 399)]},
    }
    (tmp_path / "stack.feco.yaml").write_text(yaml.safe_dump(side))
    out = feco_profiles(load_feco_stack(path))
    h = out.profiles.h[:-1]
    ok = np.isfinite(h)
    assert ok.mean() > 0.95
    assert np.abs(h - h_true)[ok].max() < 1e-9
    np.testing.assert_allclose(out.profiles.r, x)
    last = h[-1]
    assert last[n_slit // 2] > np.nanmin(last) + 10e-9  # the dimple is seen
    assert out.summary()["warnings"] == []


# -- bad input: flagged or refused, never a silent wrong thickness ---------------------------


def _approach(n_frames=6, d_max=120e-9):
    x = _x()
    D0 = np.linspace(d_max, 0.0, n_frames)
    return D0[:, None] + x[None, :] ** 2 / (2 * RADIUS)


def _stack_of(tmp_path, frames, reference=-1):
    from ehd_pipeline.feco import load_feco_stack

    path = _write_stack(
        tmp_path,
        frames,
        np.arange(frames.shape[0]) * 0.1,
        {"model": "symmetric", "medium": "water", "silver_thickness": 40e-9},
        reference=reference,
    )
    return load_feco_stack(path)


def test_blank_and_saturated_frames_are_flagged(tmp_path):
    from ehd_pipeline.feco import FecoResult, feco_profiles
    from ehd_pipeline.feco.profiles import FLAGS

    D = _approach(12, 60e-9)
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    frames = render.render(D, optics, CAMERA, seed=21)
    frames[4] = CAMERA.dark  # shutter closed: blank
    frames[7] = np.minimum(frames[7].astype(np.int64) * 8, 65535).astype(np.uint16)  # saturated
    res: FecoResult = feco_profiles(_stack_of(tmp_path, frames))
    flags = res.trace.frame_flags if not hasattr(res, "frame_flags") else res.frame_flags
    assert "blank" in flags[4]
    assert "saturat" in flags[7]
    for i in (4, 7):
        assert np.isnan(res.profiles.h[i]).all()
        assert (res.flags[i] & FLAGS["frame_flagged"]).all()
    good = [i for i in range(12) if i not in (4, 7)]
    h = res.profiles.h[good]
    assert np.isfinite(h).mean() > 0.95
    assert np.nanmax(np.abs(h - D[good])) < 0.5e-9
    s = res.summary()
    assert set(s["flagged_frames"]) == {4, 7}


def test_a_jump_between_frames_gets_its_orders_from_the_fringes(tmp_path):
    from ehd_pipeline.feco import feco_profiles

    D = _approach(8, 60e-9)
    D[:3] += 119e-9  # the first frames: about half a fringe spacing away from the rest
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    frames = render.render(D, optics, CAMERA, seed=22)
    res = feco_profiles(_stack_of(tmp_path, frames))
    h = res.profiles.h
    # the tracer saw the jump (its time link is only a hint there) ...
    assert any(n.startswith("jump") for n in res.trace.link_notes[:3]), res.trace.link_notes
    # ... and the orders of each frame, fixed by its own fringes, put every frame right
    assert not any(res.trace.frame_flags)
    assert np.isfinite(h).mean() > 0.95
    assert np.nanmax(np.abs(h - D)) < 0.5e-9


def test_a_reference_frame_without_fringes_is_an_error(tmp_path):
    from ehd_pipeline.errors import EhdError
    from ehd_pipeline.feco import feco_profiles

    D = _approach(4, 40e-9)
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    frames = render.render(D, optics, CAMERA, seed=23)
    frames[-1] = CAMERA.dark
    with pytest.raises(EhdError, match="reference"):
        feco_profiles(_stack_of(tmp_path, frames))


def test_a_reference_frame_out_of_contact_is_refused_or_warned_about(tmp_path):
    from ehd_pipeline.errors import FringeError
    from ehd_pipeline.feco import feco_profiles

    D = _approach(3, 30e-9)  # the contact is the last frame; take the first instead
    frames = render.render(D, render.Interferometer(silver_thickness=40e-9), CAMERA, seed=25)
    with pytest.raises(FringeError, match=r"not in contact: .* gap of (2[89]|3[01])\.\d+ "):
        feco_profiles(_stack_of(tmp_path, frames, reference=0))
    res = feco_profiles(_stack_of(tmp_path, frames, reference=0), reference_check="warn")
    (w,) = res.summary()["warnings"]
    assert "not in contact" in w
    assert res.info["reference_gap_m"] == pytest.approx(30e-9, abs=1.5e-9)


def test_missing_calibration_is_an_error(tmp_path):
    from ehd_pipeline.errors import CalibrationError
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    D = _approach(2, 20e-9)
    frames = render.render(D, render.Interferometer(), CAMERA, seed=24)
    path = _write_stack(
        tmp_path, frames, [0.0, 1.0], {"model": "symmetric"}, calibration_pairs=False
    )
    with pytest.raises(CalibrationError, match="calibration"):
        feco_profiles(load_feco_stack(path))


@pytest.mark.slow
def test_cli_figures_and_json(tmp_path, capsys):
    from ehd_pipeline.cli import main

    D = _approach(3, 30e-9)
    frames = render.render(D, render.Interferometer(silver_thickness=40e-9), CAMERA, seed=25)
    path = _write_stack(
        tmp_path,
        frames,
        [0.0, 0.1, 0.2],
        {"model": "symmetric", "medium": "water", "silver_thickness": 40e-9},
        reference=-1,
    )
    out, figs = tmp_path / "p.h5", tmp_path / "figs"
    assert main(["feco", str(path), "-o", str(out), "--figures", str(figs), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 3 and summary["resolved_fraction"] > 0.95
    assert abs(summary["mica_thickness_m"] - 4.0e-6) < 5e-9
    pngs = sorted(figs.glob("frame_*.png"))
    assert [p.name for p in pngs] == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    assert all(p.stat().st_size > 10_000 for p in pngs)
    # figures are not overwritten silently either
    out2 = tmp_path / "q.h5"
    assert main(["feco", str(path), "-o", str(out2), "--figures", str(figs)]) == 2
    import h5py

    with h5py.File(out) as h5:
        assert h5["feco/wavelength"].shape == (3, N_SLIT, len(summary["orders"]))
        assert h5["feco/wavelength"].attrs["unit"] == "m"


def test_ehd_load_reads_a_stack_as_film_profiles(tmp_path, capsys):
    import ehd_pipeline as ehd
    from ehd_pipeline.cli import main
    from ehd_pipeline.errors import ConfigError
    from ehd_pipeline.feco import feco_profiles, load_feco_stack

    D = _approach(3, 30e-9)
    frames = render.render(D, render.Interferometer(silver_thickness=40e-9), CAMERA, seed=26)
    path = _write_stack(
        tmp_path,
        frames,
        [0.0, 0.1, 0.2],
        {"model": "symmetric", "medium": "water", "silver_thickness": 40e-9},
        reference=-1,
    )
    # the SFA's own time series beside the stack travel with the profiles
    (tmp_path / "stack.series.csv").write_text(
        "time [s], motor_position [um], force [mN]\n0.0, 10.0, 0.0\n0.2, 9.5, 0.1\n"
    )
    (fp,) = ehd.load(path, viscosity=1e-3)
    np.testing.assert_allclose(fp.series["motor_position"], [10e-6, 9.5e-6])
    np.testing.assert_allclose(fp.series["force"], [0.0, 1e-4])
    ref = feco_profiles(load_feco_stack(path)).profiles
    np.testing.assert_array_equal(fp.h, ref.h)
    assert np.nanmax(np.abs(fp.h - D)) < 0.5e-9
    assert fp.metadata["format"] == "feco-stack" and fp.metadata["viscosity"] == 1e-3
    assert fp.metadata["coordinate"] == "lateral" and fp.metadata["sha256"]
    assert main(["info", str(path)]) == 0
    assert "feco-stack" in capsys.readouterr().out
    # a TIFF without a sidecar (a mercury exposure, say): the error says what is missing
    other = tmp_path / "alone" / "hg.tif"
    other.parent.mkdir()
    tifffile.imwrite(other, render.mercury_frame(CAMERA), photometric="minisblack")
    with pytest.raises(ConfigError, match="no sidecar"):
        ehd.load(other)
