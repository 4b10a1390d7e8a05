"""Speed and accuracy of the global DLVO + drainage fit (writes reports/decouple_speed.md).

Run:  python benchmarks/decouple_speed.py

Target: a global DLVO + drainage fit of 8 curves x 2000 points in <= 5 s on
the 2-core machine. Synthetic curves (``ehd_pipeline.analysis.synthetic``: the force balance
integrated with the physics formulas) at 8 velocities, with drag, tilt and white noise; the
preprocessing (all stages) and the fit are timed separately (best of 3; the machine is shared,
so treat the numbers as upper bounds). Also: pulls (fitted - true)/stderr over noise draws.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np

from ehd_pipeline.analysis import decouple as dc
from ehd_pipeline.analysis import stages as st
from ehd_pipeline.analysis import synthetic as syn

REPORT = Path(__file__).resolve().parents[1] / "reports" / "decouple_speed.md"
SURFACE = syn.SurfaceParameters(
    hamaker_constant=1e-20, debye_length=10e-9, surface_potential_1=-0.04, surface_potential_2=-0.04
)
TRUTH = {
    "slip_length": 5e-9,
    "hamaker_constant": 1e-20,
    "debye_length": 10e-9,
    "surface_potential_1": -0.04,
}
VELOCITIES = (1e-6, 2e-6, 3e-6, 5e-6, 7e-6, 10e-6, 14e-6, 20e-6)
PIPE = [
    "force",
    "split",
    {"stage": "baseline", "options": {"tilt": "common"}},
    "velocity",
    {"stage": "contact", "options": {"method": "manual", "position": 1e-5, "uncertainty": 1e-9}},
    "separation",
]
FIXED = {"viscosity": 1e-3, "surface_potential_2": -0.04, "zero_offset": 0.0}


def curves(seed, velocities=VELOCITIES):
    return [
        syn.drainage_curve(
            v,
            surface=SURFACE,
            noise=5e-12,
            drag_coefficient=2e-6,
            tilt=1e-5,
            slip_length=5e-9,
            n_points=2000,
            seed=100 * seed + i,
        )
        for i, v in enumerate(velocities)
    ]


def best_of(fn, n=3):
    best, out = np.inf, None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    raw = curves(0)
    t_prep, preps = best_of(lambda: [st.run_pipeline(c, PIPE) for c in raw])
    t_fit, res = best_of(lambda: dc.fit_global(preps, fixed=FIXED))
    t_fit_nocheck, _ = best_of(lambda: dc.fit_global(preps, fixed=FIXED, check=False))
    lines = [
        "# Global DLVO + drainage fit: speed and pulls",
        "",
        f"Machine: {platform.machine()}, Python {platform.python_version()}, "
        f"{len(VELOCITIES)} curves x {len(raw[0])} points "
        f"(velocities {', '.join(f'{v * 1e6:g}' for v in VELOCITIES)} um/s).",
        "",
        "| step | time [s] (best of 3) | target |",
        "|---|---|---|",
        f"| preprocessing, 8 curves (all stages) | {t_prep:.3f} | |",
        f"| global fit incl. cross-check | {t_fit:.3f} | <= 5 |",
        f"| global fit without cross-check | {t_fit_nocheck:.3f} | |",
        "",
        f"Fit: status `{res.status}`, {res.report.nvarys} free parameters, "
        f"{res.report.ndata} points, {res.report.nfev} function evaluations, "
        f"reduced chi-square {res.report.redchi:.3f}; cross-check: {res.cross_check.message}.",
        "",
        "| parameter | true | fitted | stderr | pull |",
        "|---|---|---|---|---|",
    ]
    for n, t in TRUTH.items():
        p = res.params[n]
        lines.append(
            f"| {n} | {t:.4g} | {p.value:.4g} | {p.stderr:.2g} | {(p.value - t) / p.stderr:+.2f} |"
        )
    pulls = {n: [] for n in TRUTH}
    for seed in range(1, 11):
        r = dc.fit_global(
            [st.run_pipeline(c, PIPE) for c in curves(seed, VELOCITIES[::2])],
            fixed=FIXED,
            check=False,
        )
        for n, t in TRUTH.items():
            pulls[n].append((r.params[n].value - t) / r.params[n].stderr)
    lines += [
        "",
        "Pulls over 10 noise draws (4 curves, 1-14 um/s):",
        "",
        "| parameter | mean pull | rms pull | within 1 sigma |",
        "|---|---|---|---|",
    ]
    for n, v in pulls.items():
        v = np.array(v)
        lines.append(
            f"| {n} | {v.mean():+.2f} | {np.sqrt(np.mean(v**2)):.2f} | "
            f"{np.mean(np.abs(v) < 1):.0%} |"
        )
    save_report(REPORT, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
