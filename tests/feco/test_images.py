"""FECO image stacks and their sidecar."""

from __future__ import annotations

import hashlib

import imageio.v3 as iio
import numpy as np
import pytest
import tifffile
import yaml

from ehd_pipeline.errors import CalibrationError, ConfigError, FormatError
from ehd_pipeline.feco.calibration import MERCURY_LINES
from ehd_pipeline.feco.images import (
    FecoStack,
    find_sidecar,
    load_feco_stack,
    read_sidecar,
)

SIDE = {"frame_interval": 0.05, "pixel_size": 1.2e-6}


def random_stack(rng, n_t=4, n_slit=12, n_px=20, dtype=np.uint16, high=4000):
    return rng.integers(0, high, (n_t, n_slit, n_px)).astype(dtype)


def write_yaml(path, doc):
    path.write_text(yaml.safe_dump(doc))
    return path


# -- reading -----------------------------------------------------------------------


@pytest.mark.parametrize("dtype, high", [(np.uint8, 256), (np.uint16, 65536)])
def test_multipage_tiff_is_read_exactly_and_memory_mapped(tmp_path, dtype, high):
    rng = np.random.default_rng(0)
    data = random_stack(rng, dtype=dtype, high=high)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, data, photometric="minisblack")
    write_yaml(tmp_path / "stack.feco.yaml", SIDE)
    stack = load_feco_stack(path)
    assert isinstance(stack, FecoStack)
    assert stack.frames.dtype == dtype and stack.frames.shape == data.shape
    np.testing.assert_array_equal(stack.frames, data)
    assert isinstance(stack.frames, np.memmap)
    assert not stack.frames.flags.writeable
    with pytest.raises(ValueError):
        stack.frames[0, 0, 0] = 1
    assert stack.bit_depth == 8 * np.dtype(dtype).itemsize
    np.testing.assert_allclose(stack.times, 0.05 * np.arange(4))
    assert stack.pixel_size == 1.2e-6
    assert stack.sources == (str(path),)
    assert stack.sha256 == (hashlib.sha256(path.read_bytes()).hexdigest(),)
    assert stack.sidecar_path == str(tmp_path / "stack.feco.yaml")
    f = stack.frame(-1)
    assert f.dtype == np.float64 and f.flags.writeable
    np.testing.assert_array_equal(f, data[-1].astype(float))
    f[0, 0] = -5  # a copy
    assert stack.frames[-1, 0, 0] == data[-1, 0, 0]
    assert len(stack) == 4


def test_compressed_tiff_is_read_too(tmp_path):
    data = random_stack(np.random.default_rng(1))
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, data, compression="zlib", photometric="minisblack")
    stack = load_feco_stack(path, sidecar=SIDE)
    np.testing.assert_array_equal(stack.frames, data)
    assert not stack.frames.flags.writeable


def test_png_sequence_natural_order_and_frame_times(tmp_path):
    rng = np.random.default_rng(2)
    data = random_stack(rng, n_t=12)
    for i, frame in enumerate(data):
        iio.imwrite(tmp_path / f"frame{i}.png", frame)
    times = [0.0, 0.1, 0.15, 0.3, 0.31, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.4]
    write_yaml(tmp_path / "feco.yaml", {"frame_times": times, "pixel_size": 2e-6})
    # shell-glob order (frame10 before frame2) is sorted naturally
    given = sorted(tmp_path.glob("frame*.png"))
    assert given[2].name == "frame10.png"
    stack = load_feco_stack(given)
    assert [p.split("/")[-1] for p in stack.sources][:3] == [
        "frame0.png",
        "frame1.png",
        "frame2.png",
    ]
    np.testing.assert_array_equal(stack.frames, data)
    np.testing.assert_array_equal(stack.times, times)
    assert len(stack.sha256) == 12 and stack.sha256[0] != stack.sha256[1]
    # a folder gives the same stack
    folder = load_feco_stack(tmp_path)
    np.testing.assert_array_equal(folder.frames, data)
    assert folder.sources == stack.sources


def test_tiff_sequence_8bit_and_skimage_png(tmp_path):
    from skimage import io as skio

    rng = np.random.default_rng(3)
    data = random_stack(rng, n_t=3, dtype=np.uint8, high=256)
    for i, frame in enumerate(data):
        tifffile.imwrite(tmp_path / f"t_{i + 1}.tif", frame)
        skio.imsave(tmp_path / f"p_{i + 1}.png", frame, check_contrast=False)
    tif = load_feco_stack([tmp_path / f"t_{i + 1}.tif" for i in range(3)], sidecar=SIDE)
    png = load_feco_stack([tmp_path / f"p_{i + 1}.png" for i in range(3)], sidecar=SIDE)
    for s in (tif, png):
        assert s.frames.dtype == np.uint8 and s.bit_depth == 8
        np.testing.assert_array_equal(s.frames, data)
        assert not s.frames.flags.writeable


def test_wavelength_axis_y_transposes(tmp_path):
    data = random_stack(np.random.default_rng(4), n_slit=7, n_px=30)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, np.ascontiguousarray(data.transpose(0, 2, 1)), photometric="minisblack")
    stack = load_feco_stack(path, sidecar={**SIDE, "wavelength_axis": "y"})
    assert stack.frames.shape == (4, 7, 30)
    np.testing.assert_array_equal(stack.frames, data)
    np.testing.assert_array_equal(stack.frame(1), data[1])


def test_twelve_bit_in_sixteen_bit_container(tmp_path):
    data = random_stack(np.random.default_rng(5), high=4096)
    data[1] = np.linspace(100, 3000, 20).astype(np.uint16)[None, :]  # a signal, no noise
    data[1, :3, :5] = 4095  # 15 of 240 pixels saturated
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, data, photometric="minisblack")
    stack = load_feco_stack(path, sidecar={**SIDE, "bits_per_sample": 12})
    assert stack.bit_depth == 12 and stack.saturation_value == 4095
    q = stack.quality(1)
    assert q.saturated_fraction == pytest.approx(15 / 240)
    assert not q.blank and not q.above_bit_depth
    assert q.saturated and not q.ok and q.reason.startswith("saturated")
    with pytest.raises(ConfigError, match="bits_per_sample"):
        load_feco_stack(path, sidecar={**SIDE, "bits_per_sample": 17})
    small = load_feco_stack(path, sidecar={**SIDE, "bits_per_sample": 10})
    assert small.quality(0).above_bit_depth and not small.quality(0).ok


def test_quality_flags_blank_and_saturated_frames():
    rng = np.random.default_rng(6)
    n_slit, n_px = 64, 256
    x = np.arange(n_px)
    fringes = 300 + 2000 * np.exp(-0.5 * ((x[None, :] % 60 - 30) / 3.0) ** 2)
    good = fringes + rng.normal(0, 10, (n_slit, n_px))
    blank = 300 + rng.normal(0, 10, (n_slit, n_px))
    zero = np.zeros((n_slit, n_px))
    saturated = np.minimum(fringes * 40, 65535) + rng.normal(0, 10, (n_slit, n_px))
    frames = np.clip(np.stack([good, blank, zero, saturated]), 0, 65535).astype(np.uint16)
    frames.setflags(write=False)
    stack = FecoStack(
        frames=frames,
        times=np.arange(4.0),
        pixel_size=1e-6,
        bit_depth=16,
        sources=(),
        sha256=(),
        sidecar={},
    )
    q = [stack.quality(i) for i in range(4)]
    assert q[0].ok and not q[0].blank and q[0].saturated_fraction == 0 and q[0].reason == ""
    assert 7 < q[0].noise < 13
    assert q[1].blank and not q[1].ok and q[1].reason == "blank"
    assert q[2].blank and q[2].maximum == 0
    assert not q[3].blank and q[3].saturated and q[3].saturated_fraction > 0.01
    assert q[3].saturated_fraction == pytest.approx(np.mean(frames[3] == 65535))
    with pytest.raises(AttributeError):
        q[0].blank = False


def test_colour_png_refused_unless_grey(tmp_path):
    rng = np.random.default_rng(7)
    grey = rng.integers(0, 256, (10, 16)).astype(np.uint8)
    iio.imwrite(tmp_path / "grey_rgb.png", np.stack([grey] * 3, axis=-1))
    stack = load_feco_stack(tmp_path / "grey_rgb.png", sidecar=SIDE)
    np.testing.assert_array_equal(stack.frames[0], grey)
    colour = np.stack([grey, grey // 2, grey], axis=-1)
    iio.imwrite(tmp_path / "colour.png", colour)
    with pytest.raises(FormatError, match="colour.png.*colour image"):
        load_feco_stack(tmp_path / "colour.png", sidecar=SIDE)


def test_frames_of_different_shape_or_dtype_name_the_file(tmp_path):
    tifffile.imwrite(tmp_path / "f1.tif", np.zeros((10, 12), np.uint16))
    tifffile.imwrite(tmp_path / "f2.tif", np.zeros((10, 13), np.uint16))
    tifffile.imwrite(tmp_path / "f3.tif", np.zeros((10, 12), np.uint8))
    with pytest.raises(FormatError, match="f2.tif.*shape"):
        load_feco_stack([tmp_path / "f1.tif", tmp_path / "f2.tif"], sidecar=SIDE)
    with pytest.raises(FormatError, match="f3.tif.*uint8"):
        load_feco_stack([tmp_path / "f1.tif", tmp_path / "f3.tif"], sidecar=SIDE)
    tifffile.imwrite(tmp_path / "float.tif", np.zeros((10, 12), np.float32))
    with pytest.raises(FormatError, match="float32.*8- or 16-bit"):
        load_feco_stack(tmp_path / "float.tif", sidecar=SIDE)
    with pytest.raises(FormatError, match="not found"):
        load_feco_stack(tmp_path / "missing.tif", sidecar=SIDE)


# -- sidecar -----------------------------------------------------------------------


def test_sidecar_defaults():
    side = read_sidecar(SIDE)
    assert side["wavelength_axis"] == "x" and side["reference_frame"] == -1
    assert side["centre_row"] is None and side["bits_per_sample"] is None
    assert side["calibration"] is None and side["metadata"] == {}
    assert side["interferometer"] == {
        "model": "symmetric",
        "medium": "water",
        "mica": "mica",
        "silver_thickness": 45e-9,
        "backing": "glass",
    }
    ideal = read_sidecar(
        {**SIDE, "interferometer": {"model": "symmetric", "silver_thickness": None}}
    )
    assert ideal["interferometer"]["silver_thickness"] is None
    multi = read_sidecar(
        {
            **SIDE,
            "interferometer": {
                "model": "multilayer",
                "medium": "tetradecane",
                "films": [{"material": "pdms", "thickness": 2e-6}],
            },
        }
    )["interferometer"]
    assert multi == {
        "model": "multilayer",
        "medium": "tetradecane",
        "mica": "mica",
        "silver_thickness": 45e-9,
        "films": [{"material": "pdms", "thickness": 2e-6}],
        "film_side": "left",
        "mica_fraction_left": 0.5,
        "backing": "glass",
    }


def test_sidecar_yaml_reads_exponents_without_a_dot(tmp_path):
    (tmp_path / "feco.yaml").write_text(
        "frame_interval: 2e-2\npixel_size: 1e-6\nmetadata: {viscosity: 8.9e-4, fluid: water}\n"
    )
    side = read_sidecar(tmp_path / "feco.yaml")
    assert side["pixel_size"] == 1e-6 and side["frame_interval"] == 0.02
    assert side["metadata"] == {"viscosity": 8.9e-4, "fluid": "water"}


@pytest.mark.parametrize(
    "doc, pattern",
    [
        ({**SIDE, "pixelsize": 1e-6}, r"unknown key pixelsize"),
        ({"frame_interval": 0.1}, r"missing required key pixel_size"),
        ({"pixel_size": 1e-6, "frame_interval": -0.1}, r"frame_interval: -0.1 is less than"),
        ({"pixel_size": 1e-6}, r"exactly one of frame_interval \[s\] or frame_times"),
        ({**SIDE, "frame_times": [0.0, 1.0]}, r"exactly one of frame_interval"),
        (
            {"pixel_size": 1e-6, "frame_times": [0.0, 0.2, 0.1]},
            r"frame_times must be strictly increasing",
        ),
        ({**SIDE, "wavelength_axis": "z"}, r"wavelength_axis: 'z' is not one of"),
        (
            {**SIDE, "metadata": {"viscosity": 1e-3, "colour": "red"}},
            r"unknown key metadata.colour",
        ),
        (
            {**SIDE, "interferometer": {"model": "symmetric", "films": []}},
            r"unknown key interferometer.films",
        ),
        (
            {**SIDE, "interferometer": {"model": "multilayer"}},
            r"missing required key interferometer.medium",
        ),
        (
            {
                **SIDE,
                "interferometer": {
                    "model": "multilayer",
                    "medium": "water",
                    "films": [{"material": "pdms"}],
                },
            },
            r"missing required key interferometer.films.0.thickness",
        ),
        (
            {**SIDE, "calibration": {"pairs": [[1, 5e-7], [2, 6e-7]], "mercury_image": "hg.tif"}},
            r"calibration: give exactly one of pairs",
        ),
        (
            {**SIDE, "calibration": {"pairs": [[1, 5e-7], [2, 6e-7]], "degree": 0}},
            r"calibration.degree: 0 is less than the minimum",
        ),
        ({**SIDE, "pixel_size": "1e-6"}, r"pixel_size: '1e-6' is not of type 'number'.*quotes"),
    ],
)
def test_sidecar_errors_name_the_key(doc, pattern):
    with pytest.raises(ConfigError, match=pattern):
        read_sidecar(doc)


def test_sidecar_checks_against_the_stack(tmp_path):
    path = tmp_path / "s.tif"
    tifffile.imwrite(
        path, random_stack(np.random.default_rng(8)), photometric="minisblack"
    )  # 4 frames, 12 rows
    with pytest.raises(ConfigError, match="frame_times has 3 entries but the stack has 4 frames"):
        load_feco_stack(path, sidecar={"pixel_size": 1e-6, "frame_times": [0.0, 1.0, 2.0]})
    with pytest.raises(ConfigError, match="reference_frame: 4"):
        load_feco_stack(path, sidecar={**SIDE, "reference_frame": 4})
    assert (
        load_feco_stack(path, sidecar={**SIDE, "reference_frame": -4}).sidecar["reference_frame"]
        == -4
    )
    with pytest.raises(ConfigError, match="centre_row: 12"):
        load_feco_stack(path, sidecar={**SIDE, "centre_row": 12})
    with pytest.raises(CalibrationError, match="outside the frame's 20 columns"):
        load_feco_stack(
            path, sidecar={**SIDE, "calibration": {"pairs": [[0, 540e-9], [100, 560e-9]]}}
        )


def test_sidecar_discovery(tmp_path):
    data = random_stack(np.random.default_rng(9))
    tifffile.imwrite(tmp_path / "run1.tif", data, photometric="minisblack")
    with pytest.raises(ConfigError, match=r"run1.feco.yaml.*feco.yaml.*pixel_size"):
        load_feco_stack(tmp_path / "run1.tif")
    write_yaml(tmp_path / "feco.yaml", {"frame_interval": 1.0, "pixel_size": 1e-6})
    assert find_sidecar(tmp_path / "run1.tif") == tmp_path / "feco.yaml"
    assert load_feco_stack(tmp_path / "run1.tif").times[-1] == 3.0
    write_yaml(tmp_path / "run1.feco.yaml", {"frame_interval": 2.0, "pixel_size": 1e-6})
    stack = load_feco_stack(tmp_path / "run1.tif")  # the per-file sidecar wins
    assert stack.times[-1] == 6.0 and stack.sidecar_path.endswith("run1.feco.yaml")
    # an explicit sidecar path
    other = write_yaml(tmp_path / "other.yaml", {"frame_interval": 3.0, "pixel_size": 1e-6})
    assert load_feco_stack(tmp_path / "run1.tif", sidecar=other).times[-1] == 9.0


def test_sidecar_calibration_pairs_and_mercury_image(tmp_path):
    data = random_stack(np.random.default_rng(10), n_px=600)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, f in enumerate(data):
        tifffile.imwrite(frames / f"img{i:03d}.tif", f)
    stack = load_feco_stack(
        frames,
        sidecar={**SIDE, "calibration": {"pairs_nm": [[10, 540.0], [300, 560.0], [590, 580.2]]}},
    )
    assert stack.calibration is not None and stack.calibration.degree == 1
    assert stack.calibration(300.0) == pytest.approx(560e-9, rel=1e-3)
    assert stack.wavelengths().shape == (600,)
    # a mercury exposure inside the frames folder is used for the calibration, not as a frame
    rng = np.random.default_rng(11)
    x = np.arange(600.0)
    start, dispersion = 538e-9, 0.075e-9
    spec = 500 + sum(
        a * np.exp(-0.5 * ((x - (w - start) / dispersion) / 1.4) ** 2)
        for w, a in zip(MERCURY_LINES, (3000, 1500, 1600))
    )
    hg = np.clip(spec[None, :] + rng.normal(0, 5, (12, 600)), 0, 65535).astype(np.uint16)
    tifffile.imwrite(frames / "hg.tif", hg)
    write_yaml(frames / "feco.yaml", {**SIDE, "calibration": {"mercury_image": "hg.tif"}})
    stack = load_feco_stack(frames)
    assert stack.n_frames == 4 and all("hg.tif" not in s for s in stack.sources)
    np.testing.assert_array_equal(stack.frames, data)
    assert stack.calibration.source == f"mercury:{(frames / 'hg.tif').resolve()}"
    assert stack.sidecar["calibration"]["mercury_image"] == str((frames / "hg.tif").resolve())
    centres = (np.array(MERCURY_LINES) - start) / dispersion
    assert np.max(np.abs(stack.calibration(centres) - np.array(MERCURY_LINES))) < 0.02e-9


def test_sidecar_is_read_only_and_metadata_kept(tmp_path):
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, random_stack(np.random.default_rng(12)), photometric="minisblack")
    stack = load_feco_stack(
        path, sidecar={**SIDE, "metadata": {"radius_of_curvature": 0.02, "fluid": "water"}}
    )
    assert stack.sidecar["metadata"]["radius_of_curvature"] == 0.02
    with pytest.raises(TypeError):
        stack.sidecar["pixel_size"] = 1.0
    assert not stack.times.flags.writeable
