"""The issue-11 FECO scenes: stacks an experimenter records, rendered with the tests' tmm twin.

Rendered with :mod:`render` (the characteristic-matrix twin of ``tmm``, checked against
``tmm`` in ``test_end_to_end.py::test_fast_renderer_matches_tmm`` and, for these very optical
constants, in ``test_issue_scenes.py``), with the *generator's own* optical constants: mica
``mu = 1.5757 + 5.89e5 / lambda^2`` (lambda in Angstrom, the SFA groups' Cauchy) and a Drude
silver (not the Johnson & Christy table the package uses), 48 nm per mirror on glass, mica
3.1 um per sheet, a degree-2 pixel -> wavelength map. The sidecars say only what an
experimenter knows: the silver thickness, the media and film, the mica's Cauchy coefficients
(or nothing: the package's default mica), a lamp's line positions.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
if "feco_render" not in sys.modules:
    _spec = importlib.util.spec_from_file_location("feco_render", HERE / "render.py")
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["feco_render"] = _mod
    _spec.loader.exec_module(_mod)
render = sys.modules["feco_render"]

N_ROWS = 80  # slit rows (the issue: 200; fewer keep the tests fast)
PIXEL = 1.0e-6  # m per row at the sample
RADIUS = 2.0e-2  # m, crossed cylinders
FRAME_INTERVAL = 0.5  # s
MICA_SHEET = 3.1e-6  # m per sheet
SILVER = 48e-9  # m per mirror
CAUCHY = (1.5757, 5.89e5)  # mu = a + b / lambda^2, lambda in Angstrom
#: the degree-2 map: 520 nm at column 0, 0.2 nm/px and a 0.8 nm quadratic term at the far end
CAMERA = render.Camera(
    wavelength_first=520e-9,
    dispersion=0.2e-9,
    curvature=0.8e-9 / 511**2,
    n_px=512,
    resolution=0.12e-9,
)
#: calibration lamp lines in the window (Ne and Hg) [m]
LINES = (
    np.array(
        [533.0775, 540.0562, 546.0750, 576.9598, 585.2488, 594.4834, 607.4338, 614.3063, 621.7281]
    )
    * 1e-9
)
#: central gaps [m]: the reference (contact) first, the next frame 180 nm away, then an approach
D0_FIRST = (
    np.array([0.0, 180.0, 155.0, 130.0, 108.0, 88.0, 70.0, 54.0, 40.0, 28.0, 17.0, 8.0]) * 1e-9
)


def x_rows(n_rows=N_ROWS):
    return (np.arange(n_rows) - n_rows // 2) * PIXEL


def truth(D0, n_rows=N_ROWS):
    """D(t, x) [m]: parabolic gaps x^2 / 2R above the central gaps D0."""
    return np.asarray(D0)[:, None] + x_rows(n_rows)[None, :] ** 2 / (2 * RADIUS)


def optics(*, medium="water", films=()):
    return render.Interferometer(
        mica_thickness=2 * MICA_SHEET,
        medium=medium,
        mica=render.cauchy_mica(*CAUCHY),
        silver=render.drude_silver(),
        silver_thickness=SILVER,
        films=tuple(films),
    )


def lamp_pairs(camera=CAMERA, seed=5, noise_px=0.03):
    """[[pixel, wavelength [m]], ...] of the lamp lines, positions with a little noise."""
    px = np.arange(camera.n_px, dtype=float)
    lam = camera.wavelength(px)
    pos = np.interp(LINES, lam, px)
    for _ in range(3):  # Newton on the true map
        pos = pos - (camera.wavelength(pos) - LINES) / (
            camera.dispersion + 2 * camera.curvature * pos
        )
    pos = pos + np.random.default_rng(seed).normal(0.0, noise_px, pos.size)
    return [[float(p), float(w)] for p, w in zip(pos, LINES)]


def interferometer_block(*, medium="water", films=(), mica="cauchy"):
    block = {
        "model": "multilayer" if films else "symmetric",
        "medium": medium,
        "silver_thickness": SILVER,
    }
    if mica == "cauchy":
        block["mica"] = {"cauchy": list(CAUCHY), "wavelength_unit": "angstrom"}
    if films:
        block["films"] = [{"material": m, "thickness": d} for m, d in films]
    return block


def write_stack(
    folder, frames, *, reference=0, interferometer=None, degree=2, name="stack", extra=None
):
    """The multi-page TIFF and its sidecar (what the experimenter knows)."""
    import tifffile

    folder = Path(folder)
    path = folder / f"{name}.tif"
    tifffile.imwrite(path, frames, photometric="minisblack")
    side = {
        "frame_interval": FRAME_INTERVAL,
        "pixel_size": PIXEL,
        "calibration": {"pairs": lamp_pairs(), "degree": degree},
        "interferometer": interferometer or interferometer_block(),
        "metadata": {"radius_of_curvature": RADIUS},
    }
    if reference is not None:
        side["reference_frame"] = reference
    side.update(extra or {})
    (folder / f"{name}.feco.yaml").write_text(yaml.safe_dump(side))
    return path


def render_stack(D, *, optic=None, seed=0, mica_change=None, camera=CAMERA):
    return render.render(
        D, optic or optics(), camera, engine="fast", seed=seed, mica_change=mica_change
    )
