"""Speed (and accuracy) of FECO tracing on a full-size stack: 200 frames of 1024 x 1024, 16 bit.

The stack is an approach of symmetric mica (2 x 2 um) in water toward
contact, D(x, t) = D0(t) + x^2 / 2R, D0 from 150 nm to 0, over a 1024-row slit
(R = 2 cm, 0.4 um per row: D up to 1.2 um at the slit ends, so fringes of
orders the contact frame does not show enter the window), rendered with the tests' forward model
(``tests/feco/render.py``: characteristic matrices, checked against ``tmm``
in the tests) on a 0.02 nm thickness grid, with shot and read noise, and
written as one multi-page TIFF. Timed, as the user runs it (``ehd feco``'s
work without the figures), by process CPU and wall time:

* ``load``: :func:`ehd_pipeline.feco.load_feco_stack` (sidecar, SHA-256,
  memory map);
* ``trace + thickness``: :func:`ehd_pipeline.feco.feco_profiles`;
* ``write``: the profiles file.

Target: under 60 s wall on 2 cores, with a progress bar. The
accuracy against the rendered truth is reported too. Writes
``reports/feco_speed.md``.

Run: ``python benchmarks/feco_speed.py [--frames 200] [--size 1024]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "reports" / "feco_speed.md"


def _render_module():
    spec = importlib.util.spec_from_file_location("feco_render", ROOT / "tests/feco/render.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["feco_render"] = mod
    spec.loader.exec_module(mod)
    return mod


def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--no-report", action="store_true")
    ap.add_argument("--diagnose", action="store_true", help="print where the errors are")
    a = ap.parse_args(argv)
    import tifffile

    from ehd_pipeline.feco import feco_profiles, load_feco_stack
    from ehd_pipeline.io.sfa_hdf5 import write_sfa_hdf5

    render = _render_module()
    n_t, n = a.frames, a.size
    radius, pixel = 2e-2, 0.4e-6
    cam = render.Camera(wavelength_first=530e-9, dispersion=0.1e-9, n_px=n)
    optics = render.Interferometer(mica_thickness=4.0e-6, medium="water")
    x = (np.arange(n) - n // 2) * pixel
    D0 = np.linspace(150e-9, 0.0, n_t)
    D = D0[:, None] + x[None, :] ** 2 / (2 * radius)
    step = 0.02e-9
    grid = np.arange(0.0, D.max() + 2 * step, step)
    t0 = time.perf_counter()
    lam = cam.fine_wavelengths()
    T_grid = np.concatenate(
        [render.spectrum_fast(lam, grid[i : i + 128], optics) for i in range(0, grid.size, 128)]
    )
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "stack.tif"
        with tifffile.TiffWriter(path, bigtiff=True) as tw:
            for i in range(n_t):
                idx = np.rint(D[i] / step).astype(int)
                tw.write(
                    render._expose(T_grid[idx], cam, rng), contiguous=True, photometric="minisblack"
                )
        D_true = np.rint(D / step) * step
        t_render = time.perf_counter() - t0
        px = [0, n // 4, n // 2, 3 * n // 4, n - 1]
        pix_lam = cam.pixel_wavelengths()
        side = {
            "frame_interval": 0.05,
            "pixel_size": pixel,
            "reference_frame": -1,
            "interferometer": {
                "model": "symmetric",
                "medium": "water",
                "silver_thickness": optics.silver_thickness,
            },
            "calibration": {"pairs": [[p, float(pix_lam[p])] for p in px]},
        }
        (tmp / "stack.feco.yaml").write_text(yaml.safe_dump(side))
        size_mb = path.stat().st_size / 1e6

        def bar(done, total):
            sys.stderr.write(f"\r  tracing {done}/{total}")
            if done == total:
                sys.stderr.write("\n")

        stack, c_load, w_load = _timed(lambda: load_feco_stack(path))
        res, c_prof, w_prof = _timed(lambda: feco_profiles(stack, progress=bar))
        _, c_write, w_write = _timed(lambda: write_sfa_hdf5(res.profiles, tmp / "p.h5"))
    h = res.profiles.h
    ok = np.isfinite(h)
    err = np.abs(h - D_true)[ok]
    wall = w_load + w_prof + w_write
    lines = [
        "# FECO tracing speed: full-size stack",
        "",
        f"`python benchmarks/feco_speed.py --frames {n_t} --size {n}` on {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; stack {n_t} x {n} x {n} "
        f"uint16, {size_mb:.0f} MB multi-page TIFF (rendered in {t_render:.0f} s, not timed).",
        "",
        "| step | CPU [s] | wall [s] |",
        "|---|---:|---:|",
        f"| load (sidecar, SHA-256, memory map) | {c_load:.2f} | {w_load:.2f} |",
        f"| trace fringes + thickness + combine | {c_prof:.2f} | {w_prof:.2f} |",
        f"| write profiles (HDF5) | {c_write:.2f} | {w_write:.2f} |",
        f"| **total** | {c_load + c_prof + c_write:.2f} | **{wall:.2f}** |",
        "",
        f"Target: < 60 s wall on 2 cores: **{'met' if wall < 60 else 'MISSED'}** "
        f"({wall / n_t * 1e3:.0f} ms per frame).",
        "",
        "Accuracy against the rendered truth (thickness grid 0.02 nm):",
        "",
        f"- resolved points: {100 * ok.mean():.2f} % of {h.size}",
        f"- |h - D|: median {np.median(err) * 1e9:.3f} nm, 99th percentile "
        f"{np.percentile(err, 99) * 1e9:.3f} nm, max {err.max() * 1e9:.3f} nm",
        f"- median reported h_err: {np.nanmedian(res.profiles.h_err) * 1e9:.3f} nm",
        f"- orders {res.orders.tolist()}, mica thickness "
        f"{res.contact.mica_thickness * 1e6:.4f} um (truth 4.0000 um)",
        f"- flagged frames: {sum(1 for f in res.trace.frame_flags if f)}",
    ]
    if a.diagnose:
        e = h - D_true
        print("error by frame (median, max) [nm]:")
        for i in range(0, n_t, max(1, n_t // 10)):
            print(
                f"  {i:4d} D0={D0[i] * 1e9:7.2f} {np.nanmedian(e[i]) * 1e9:+.3f} "
                f"{np.nanmax(np.abs(e[i])) * 1e9:.3f}"
            )
        print(
            "error by row band (median) [nm]:",
            [
                round(float(np.nanmedian(e[:, j : j + n // 8])) * 1e9, 3)
                for j in range(0, n, n // 8)
            ],
        )
        k = np.nanargmax(np.abs(e))
        print("worst point", np.unravel_index(k, e.shape), "D", D_true.flat[k] * 1e9)
        per = (res.thickness - D_true[:, :, None]) * 1e9
        print(
            "median error per fringe order:",
            dict(
                zip(
                    res.orders.tolist(),
                    np.round(np.nanmedian(per.reshape(-1, per.shape[-1]), axis=0), 3).tolist(),
                )
            ),
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if not a.no_report:
        save_report(REPORT, lines)
        print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
