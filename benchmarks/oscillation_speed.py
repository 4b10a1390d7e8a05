"""Speed and accuracy of the oscillatory response (writes reports/oscillation_speed.md, .png).

A 100-distance response curve G'(D), G''(D) from the frequency-domain route
(target: <= 1 s on 2 cores) for a rigid wall, an elastic half-space and a
bonded layer, at two grid sizes; the error of each against the same route on a
grid 4x finer (600 nodes: a converged reference), and for the half-space the
ratio to its far-field closed form (9 pi^2/512) G''_rigid (D_c/D)^1.5. Times
are process CPU time (robust on a shared machine) and wall time, the best of
``--repeat`` runs; the first call of a wall includes its influence-matrix build
(reported separately as "cold").

Run: ``python benchmarks/oscillation_speed.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _provenance import ROOT, write_report

REPORT = ROOT / "reports" / "oscillation_speed.md"
FIGURE = ROOT / "reports" / "oscillation_speed.png"

R, MU, F = 5e-3, 1e-3, 100.0
DRIVE = {"start_separation": 1e-6, "velocity": 1e-9, "stop": {"separation": 1e-8}}
WALLS = {
    "rigid": {"model": "rigid"},
    "half_space E = 1 MPa": {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
    "layer E = 1 MPa, H = 20 um, nu = 0.4": {
        "model": "layer",
        "youngs_modulus": 1e6,
        "poisson_ratio": 0.4,
        "thickness": 20e-6,
    },
}


def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from ehd_pipeline.solver.core import clear_influence_cache
    from ehd_pipeline.solver.oscillation import crossover_distance, frequency_response, rigid_loss
    from ehd_pipeline.solver.scene import Scene

    Dc = crossover_distance(R, MU, F, 1e6, 0.5)
    D = Dc * np.logspace(-2, 2, 100)
    rows = [
        "| wall | nodes | cold CPU [s] | warm CPU [s] | warm wall [s] | max err G'/G''_r | "
        "max err G''/G''_r | target <= 1 s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    curves = {}
    for label, wall in WALLS.items():
        sc = Scene.from_dict(
            {"probe": {"radius": R}, "fluid": {"viscosity": MU}, "wall": wall, "drive": DRIVE}
        )
        ref = frequency_response(sc, D, frequency=F, grid_points=600)
        G0 = rigid_loss(D, R, MU, F)
        curves[label] = (ref.storage / G0, ref.loss / G0)
        for n in (120, 200):
            clear_influence_cache()
            _, cold, _ = _timed(lambda: frequency_response(sc, D, frequency=F, grid_points=n))
            best = (math.inf, math.inf)
            for _ in range(args.repeat):
                r, cpu, wall_t = _timed(
                    lambda: frequency_response(sc, D, frequency=F, grid_points=n)
                )
                best = min(best, (cpu, wall_t))
            e1 = float(np.max(np.abs(r.storage - ref.storage) / G0))
            e2 = float(np.max(np.abs(r.loss - ref.loss) / G0))
            ok = "yes" if cold <= 1.0 else "no"
            rows.append(
                f"| {label} | {n} | {cold:.3f} | {best[0]:.3f} | {best[1]:.3f} | "
                f"{e1:.1e} | {e2:.1e} | {ok} |"
            )
    hs = "half_space E = 1 MPa"
    x = D / Dc
    far = x >= 10
    ratio = curves[hs][0][far] / (9 * math.pi**2 / 512 * x[far] ** -1.5)
    lines = [
        "100 mean distances D = 0.01 ... 100 D_c (D_c = 8 R (mu omega/E*)^(2/3) = "
        f"{Dc * 1e6:.3g} um), R = 5 mm, mu = 1 mPa s, f = 100 Hz. Errors are max |G - G_ref| "
        "/ G''_rigid against the 600-node solution of the same route.",
        "",
        *rows,
        "",
        f"Half-space far field (D >= 10 D_c): G' / [(9 pi^2/512) G''_rigid (D_c/D)^1.5] = "
        f"{ratio.min():.5f} ... {ratio.max():.5f} (600 nodes).",
        "",
        f"![G', G'' master curves]({FIGURE.name})",
    ]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for k, (label, (g1, g2)) in enumerate(curves.items()):
            if label != "rigid":
                ax.loglog(x, g1, f"C{k}-", label=f"G' / G''_rigid, {label}")
            ax.loglog(x, g2, f"C{k}--", label=f"G'' / G''_rigid, {label}")
        ax.loglog(
            x[far],
            9 * math.pi**2 / 512 * x[far] ** -1.5,
            "k:",
            label="far field (9 pi^2/512)(D_c/D)^1.5",
        )
        ax.set(xlabel="D / D_c (half-space D_c)", ylabel="G / G''_rigid", ylim=(1e-4, 2))
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(FIGURE, dpi=120)
    except ImportError:  # pragma: no cover
        lines.pop()
    write_report(REPORT, "Oscillatory response: speed and accuracy", lines)
    print(REPORT.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
