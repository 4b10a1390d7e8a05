"""Build time and accuracy of the elastic influence matrices (writes reports/kernel_build.md).

Run:  python benchmarks/kernel_build.py

Timings are the best of 3 builds with the cache cleared (on a shared 2-core machine: treat them
as upper bounds).  Accuracy: maximum nodal error of G @ p against exact solutions, relative to the
central value; the layer against a numerical inverse Hankel transform (adaptive quadrature).
"""

from __future__ import annotations

import math
import platform
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np

from ehd_pipeline.physics import reference as ref
from ehd_pipeline.solver import kernels as K

REPORT = Path(__file__).resolve().parents[1] / "reports" / "kernel_build.md"

# colloid-probe-like grid (as the solver's r = c sinh(s)): R = 5 um, D_min = 20 nm, D_start = 400 nm
R, D_MIN, D_START = 5e-6, 20e-9, 400e-9
C_IN = math.sqrt(2 * R * D_MIN) / 4
R_MAX = 12 * math.sqrt(2 * R * D_START)


def sinh_grid(n, rmax=R_MAX, c=C_IN):
    s = np.linspace(0.0, math.asinh(rmax / c), n)
    return c * np.sinh(s)


def uniform(n, rmax):
    return np.linspace(0.0, rmax, n)


def stretched(n, rmax, alpha=2.5):
    s = np.linspace(0.0, 1.0, n)
    return rmax * np.sinh(alpha * s) / np.sinh(alpha)


def best_of(fn, repeat=3):
    best = math.inf
    for _ in range(repeat):
        K.clear_kernel_cache()
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


LAYERS = ((100e-6, 0.5), (1e-6, 0.5), (100e-9, 0.3), (10e-9, 0.5))


def timings():
    rows = []
    for n in (100, 200, 400):
        r = sinh_grid(n)
        th = best_of(lambda: K.half_space_influence(r))
        row = {"N": n, "half_space": th}
        for H, nu in LAYERS:
            row[(H, nu)] = best_of(lambda: K.layer_influence(r, H, nu))
            row[("method", H, nu)] = K.layer_method(r, H, nu)
            if K.layer_method(r, H, nu) != "hankel":
                # the Hankel-space sum alone (the only build before the local one existed)
                row[("hankel", H, nu)] = best_of(
                    lambda: K.layer_influence(r, H, nu, method="hankel"), repeat=1
                )
        rows.append(row)
    return rows


def sfa_timings():
    """The SFA scene's grid (R = 2 cm, 1 um -> 20 nm, N = 200) with thin layers."""
    from ehd_pipeline.solver.core import grid_for
    from ehd_pipeline.solver.scene import load_scene

    scene = load_scene(
        Path(__file__).resolve().parents[1]
        / "ehd_pipeline"
        / "solver"
        / "scenes"
        / "sfa_layer.yaml"
    )
    scene = scene.replace(**{"numerics.grid_points": 200})
    r = np.asarray(grid_for(scene).r)
    out = []
    for H, nu in ((10e-9, 0.49), (100e-9, 0.49), (1e-6, 0.49), (5e-6, 0.49)):
        row = {
            "H": H,
            "nu": nu,
            "ratio": r[-1] / H,
            "method": K.layer_method(r, H, nu),
            "auto": best_of(lambda: K.layer_influence(r, H, nu)),
        }
        # uniform pressure on a thin compressible layer: Winkler w = H (1-2nu)/(1-nu)^2 p
        w = K.layer_influence(r, H, nu) @ np.ones(r.size)
        row["winkler"] = float(np.max(np.abs(w[:-20] / (H * (1 - 2 * nu) / (1 - nu) ** 2) - 1)))
        if row["method"] != "hankel" and H >= 10e-9:
            row["hankel"] = best_of(lambda: K.layer_influence(r, H, nu, method="hankel"), repeat=1)
            row["diff"] = float(
                np.max(
                    np.abs(
                        K.layer_influence(r, H, nu) - K.layer_influence(r, H, nu, method="hankel")
                    )
                )
                / np.max(np.abs(K.layer_influence(r, H, nu, method="hankel")))
            )
        out.append(row)
    return out, r


def accuracy():
    out = []
    for n in (50, 100, 200, 400):
        row = {"N": n}
        for kind, grid in (("uniform", uniform), ("stretched", stretched)):
            r = grid(n, 6.0)
            G = K.half_space_influence(r)
            ex = ref.gaussian_pressure_displacement(r, 1.0, 1.0, 1.0, 0.0)
            row[f"gauss_{kind}"] = np.max(np.abs(G @ np.exp(-(r**2)) - ex)) / ex[0]
            # Hertz: node at a = 1, grid continued to 2
            inner = grid(n // 2, 1.0)
            h = inner[-1] - inner[-2]
            rh = np.concatenate([inner, np.arange(1.0 + h, 2.0 + 0.5 * h, h)])
            exh = ref.hertz_displacement(rh, 1.0, 1.0, 1.0, 0.0)
            wh = K.half_space_influence(rh) @ ref.hertz_pressure(rh, 1.0, 1.0)
            row[f"hertz_{kind}"] = np.max(np.abs(wh - exh)) / exh[0]
            rd = grid(n, 1.0)
            exd = ref.uniform_disk_displacement(rd, 1.0, 1.0, 1.0, 0.0)
            row[f"disk_{kind}"] = (
                np.max(np.abs(K.half_space_influence(rd) @ np.ones(n) - exd)) / exd[0]
            )
        out.append(row)
    return out


def layer_accuracy():
    phat = lambda k: 0.5 * np.exp(-k * k / 4)  # noqa: E731  p = exp(-r^2)
    cases = ((1.0, 0.5), (0.1, 0.3), (0.1, 0.5))
    base = 60
    coarse = stretched(base + 1, 6.0)
    pick = np.array([0, 5, 10, 15])
    exact = {
        c: ref.layer_displacement_hankel(coarse[pick], phat, c[0], 1.0, c[1], k_max=14.0)
        / (1 - c[1] ** 2)
        for c in cases
    }
    rows = []
    for n in (60, 120, 240, 480):
        r = stretched(n + 1, 6.0)
        row = {"N": n + 1}
        for c in cases:
            w = K.layer_influence(r, c[0], c[1]) @ np.exp(-(r**2))
            row[c] = np.max(np.abs(w[pick * (n // base)] - exact[c])) / exact[c][0]
        rows.append(row)
    return rows


def main():
    t = timings()
    sfa, r_sfa = sfa_timings()
    a = accuracy()
    la = layer_accuracy()
    lines = [
        "# Elastic influence matrices: build time and accuracy",
        "",
        "Written by `benchmarks/kernel_build.py` ("
        + time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        + f", Python {platform.python_version()}, numpy {np.__version__}, "
        "shared 2-core machine: timings are best of 3 (the Hankel-sum-alone column: 1 run) "
        "and upper bounds).",
        "",
        "## Build time [s]",
        "",
        f"Solver-like grid r = c sinh(s), c = sqrt(2 R D_min)/4 = {C_IN * 1e9:.0f} nm, "
        f"r_max = 12 sqrt(2 R D_start) = {R_MAX * 1e6:.1f} um (R = 5 um, D_min = 20 nm, "
        "D_start = 400 nm). Layer times include the half-space part. Targets: half-space "
        "N = 200 < 0.1 s, layer < 1 s.",
        "",
        "Default build (`layer_influence`, method chosen by the cost model: H = Hankel-space "
        "sum, L = local real-space build with a Hankel block near the axis); in brackets the "
        "Hankel-space sum alone (the only build before the local one, 1 run).",
        "",
        "| N | half-space | layer H = 100 um, nu = 0.5 | layer 1 um, 0.5 | layer 100 nm, 0.3 | layer 10 nm, 0.5 |",
        "|---|---|---|---|---|---|",
    ]
    for row in t:
        cells = [f"{row['half_space']:.3f}"]
        for key in LAYERS:
            c = f"{row[key]:.3f} {row[('method',) + key][0].upper()}"
            if ("hankel",) + key in row:
                c += f" [{row[('hankel',) + key]:.3f}]"
            cells.append(c)
        lines.append(f"| {row['N']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The Hankel-space sum costs ~23 r_max/H k nodes (16-point Gauss panels of width "
        "3.5 pi/r_max up to kH = 16): thin layers on wide grids were the expensive case. The "
        "local build's cost does not depend on r_max/H (the layer is a banded operator of "
        "range ~40 H); the default picks the cheaper. Both agree to ~1e-8 of the largest "
        "entry (tests/solver/test_kernels.py). Matrices are built once per grid and cached.",
        "",
        f"SFA grid (scene `sfa_layer.yaml`, R = 2 cm, 1 um -> 20 nm, N = 200, "
        f"r_max = {r_sfa[-1] * 1e3:.2f} mm):",
        "",
        "| H | nu | r_max/H | method | build [s] | Hankel sum alone [s] | max difference / max entry | uniform p: max abs(w/Winkler - 1) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in sfa:
        lines.append(
            f"| {row['H'] * 1e9:.0f} nm | {row['nu']} | {row['ratio']:.2g} | "
            f"{row['method']} | {row['auto']:.3f} | "
            + (f"{row['hankel']:.1f}" if "hankel" in row else "-")
            + " | "
            + (f"{row['diff']:.1e}" if "diff" in row else "-")
            + f" | {row['winkler']:.1e} |"
        )
    lines += [
        "",
        "The difference between the builds for the thinnest layers is the Hankel sum's error: "
        "there the correction is dG = -G_half + (a local remainder 1e3-1e4 times smaller), and "
        "the k-quadrature error of G_half's cancellation remains. The local build reproduces an "
        "adaptive quadrature of the defining integral (entry [50, 50], 10 nm: 1e-14) and, for a "
        "uniform pressure (last column; nodes away from r_max), the Winkler limit, which a "
        "layer thin against the loaded region must obey (the H^2 corrections vanish for uniform "
        "pressure).",
        "",
        "## Half-space accuracy (max nodal error / central value)",
        "",
        "Gaussian p = exp(-r^2) on [0, 6] (closed form with I0), Hertz pressure (node at r = a, "
        "grid to 2a), uniform disk on a grid ending at its edge (exactly piecewise linear: the "
        "quadrature error alone). Stretched: r = 6 sinh(2.5 s)/sinh(2.5).",
        "",
        "| N | Gauss uniform | Gauss stretched | Hertz uniform | Hertz stretched | disk uniform | disk stretched |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in a:
        lines.append(
            f"| {row['N']} | "
            + " | ".join(
                f"{row[k]:.2e}"
                for k in (
                    "gauss_uniform",
                    "gauss_stretched",
                    "hertz_uniform",
                    "hertz_stretched",
                    "disk_uniform",
                    "disk_stretched",
                )
            )
            + " |"
        )
    ng = [row["N"] for row in a]

    def order(key):
        return -np.polyfit(np.log(ng), np.log([row[key] for row in a]), 1)[0]

    lines += [
        "",
        f"Observed orders: Gaussian {order('gauss_uniform'):.2f} (uniform), "
        f"{order('gauss_stretched'):.2f} (stretched); Hertz {order('hertz_uniform'):.2f} / "
        f"{order('hertz_stretched'):.2f} (square-root edge). Disk: quadrature error only.",
        "",
        "## Layer accuracy (Gaussian pressure vs inverse Hankel transform, stretched grid)",
        "",
        "| N | H = 1, nu = 0.5 | H = 0.1, nu = 0.3 | H = 0.1, nu = 0.5 |",
        "|---|---|---|---|",
    ]
    for row in la:
        lines.append(
            f"| {row['N']} | "
            + " | ".join(f"{row[c]:.2e}" for c in ((1.0, 0.5), (0.1, 0.3), (0.1, 0.5)))
            + " |"
        )
    lines += [
        "",
        "Thin incompressible layers need a grid spacing below H near the loaded region (the "
        "layer responds to the kinks of the piecewise-linear pressure on the scale H): compare "
        "the H = 0.1, nu = 0.5 column at coarse N.",
        "",
    ]
    save_report(REPORT, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
