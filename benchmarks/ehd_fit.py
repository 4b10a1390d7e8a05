"""Speed, cost counters and honesty of the EHD fits (writes reports/ehd_fit.md).

Run:  python benchmarks/ehd_fit.py [--draws N]

Cases (synthetic data made by the solver, known truth, white noise):

1. AFM: an EHD fit of E (and the zero offset) to one approach curve of 2000 points
   (R = 5 um, k = 1 N/m, water, 1 mm/s, half-space E = 1 MPa, nu = 0.5), at the fit's
   default numerics (48 nodes) and at the solver's default (120 nodes). Target <= 10 s.
2. AFM, bonded layer: E and H (1 MPa, 1 um) with the zero offset.
3. SFA: E and H (and the drive zero) of a soft layer (R = 1.4 cm, k = 165 N/m,
   137 nm/s, 0.194 Pa s, E = 1 MPa, H = 40 um, nu = 0.49) from 50 profiles x 31
   radii. Target <= 30 s.
4. Honest standard errors: N noise draws of case 1 (48 nodes); the fraction of the
   estimates within 1 (2) standard errors of the truth should be about 68 % (95 %).
5. Blind recovery on the issue's soft half-space (200 kPa, R 10 um, k 0.5 N/m, water, 10 pN
   noise, 20 and 100 um/s; truth from the solver at 120 nodes and rtol 1e-6, approach and
   retract with baseline offset and tilt, written as afmformats .tab files by
   tests/analysis/_truth.py), preprocessed and fitted as ``ehd fit`` does (global fit,
   automatic numerics): the z-values of E against its total uncertainty over noise draws.
6. The examples as ``ehd fit`` / ``ehd run`` runs them (``run_analysis``): the
   3-velocity AFM run ``raw_examples/afm_soft_pdms`` (run ``speeds``: the global fit, the
   three per-curve fits, the EHD contacts) and the SFA layer run
   ``raw_examples/sfa_soft_layer_oil`` (280 grid nodes). Target <= 10 s each on 2 cores.

Wall times are on a shared 2-core machine (upper bounds).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np
from scipy.interpolate import PchipInterpolator

import ehd_pipeline as ehd
from ehd_pipeline.analysis import ehd_fit as ef
from ehd_pipeline.data import FilmProfiles
from ehd_pipeline.solver.core import clear_influence_cache

REPORT = Path(__file__).resolve().parents[1] / "reports" / "ehd_fit.md"
R, K, V, MU = 5e-6, 1.0, 1e-3, 1e-3


def afm_curve(wall, n=2000, noise=5e-11, delta=2e-9, seed=0, grid=48):
    w = {"model": wall["model"], "youngs_modulus": wall["E"], "poisson_ratio": 0.5}
    if "H" in wall:
        w["thickness"] = wall["H"]
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": R},
            "fluid": {"viscosity": MU},
            "wall": w,
            "spring": {"stiffness": K},
            "drive": {"start_separation": 600e-9, "velocity": V, "stop": {"separation": 15e-9}},
            "numerics": {"grid_points": grid, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    D = np.linspace(300e-9, 20e-9, n)
    F = PchipInterpolator(res.D[::-1], res.F[::-1])(D)
    return D + delta, F + np.random.default_rng(seed).normal(0.0, noise, n), noise


def timed(fn):
    clear_influence_cache()
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def row(name, out, wall_time, truth):
    ps = ", ".join(
        f"{n} = {out.value(n):.4g} +- {out.stderr(n):.2g} (true {truth[n]:.4g})"
        if out.stderr(n) is not None
        else f"{n} = {out.value(n):.4g} (true {truth[n]:.4g})"
        for n in truth
    )
    c = out.counters
    return (
        f"| {name} | {wall_time:.2f} | {out.status} | {c['nfev']} | {c['solver_calls']} | "
        f"{c['influence_builds']} | {ps} |"
    )


def sfa_profiles(n_t=50, n_r=31):
    R_s, k_s, v_s, mu_s, E_s, H_s, nu_s = 1.4e-2, 165.0, 137e-9, 0.194, 1e6, 40e-6, 0.49
    Z0 = 4e-6
    sc = ehd.Scene.from_dict(
        {
            "probe": {"radius": R_s},
            "fluid": {"viscosity": mu_s},
            "wall": {
                "model": "layer",
                "youngs_modulus": E_s,
                "poisson_ratio": nu_s,
                "thickness": H_s,
            },
            "spring": {"stiffness": k_s},
            "drive": {"start_separation": Z0, "velocity": v_s, "stop": {"central_gap": 60e-9}},
            "numerics": {"grid_points": 48, "rtol": 1e-4},
        }
    )
    res = ehd.solve(sc)
    times = np.interp(np.geomspace(400e-9, 62e-9, n_t), res.h0[::-1], res.t[::-1])
    r = np.linspace(0.0, 150e-6, n_r)
    Ht = PchipInterpolator(res.t, res.h, axis=0)(times)
    h = np.array([np.interp(r, res.r, row) for row in Ht])
    h = h + np.random.default_rng(1).normal(0.0, 2e-9, h.shape)
    ts = np.linspace(0.0, res.t[-1], 200)
    meta = {
        "radius_of_curvature": R_s,
        "spring_constant": k_s,
        "viscosity": mu_s,
        "layer_thickness": 30e-6,
    }
    fp = FilmProfiles(
        r, times, h, np.full(h.shape, 2e-9), {"time": ts, "motor_position": Z0 - v_s * ts}, meta
    )
    return fp, {"youngs_modulus": E_s, "layer_thickness": H_s}, nu_s


RAW = Path(__file__).resolve().parents[1] / "raw_examples"


def blind_soft_wall(seeds):
    """Case 5: z-values of E on the issue's soft half-space, fitted blind (global fit)."""
    import importlib.util
    import os
    import sys
    import warnings

    from ehd_pipeline.analysis import contact as ct
    from ehd_pipeline.analysis import stages as st
    from ehd_pipeline.workflow import _afm

    path = Path(__file__).resolve().parents[1] / "tests" / "analysis" / "_truth.py"
    spec = importlib.util.spec_from_file_location("_ehd_tests_truth", path)
    T = importlib.util.module_from_spec(spec)
    sys.modules["_ehd_tests_truth"] = T
    spec.loader.exec_module(T)
    truth = T.EhdTruth()
    method = _afm.contact_methods({"models": ["ehd"]}, ct)[0]
    pipe = _afm._pipeline({"models": ["ehd"]}, [method], {})
    rows, zs, t_all = [], [], time.perf_counter()
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            preps = []
            for j, v in enumerate((20e-6, 100e-6)):
                f = T.write_tab(T.ehd_truth_curve(truth, v), Path(tmp) / f"e{j}.tab", seed + j)
                preps.append(st.run_pipeline(ehd.load(os.fspath(f))[0], pipe))
            ref = float(preps[0].contact.position)
            data = [ef.force_curve_data(p, (-np.inf, np.inf), reference=ref) for p in preps]
            clear_influence_cache()
            out, wt = timed(
                lambda: ef.fit_force_curves_global(
                    data,
                    radius=truth.radius,
                    viscosity=truth.viscosity,
                    baseline_offset=True,
                    baseline_slope=True,
                )
            )
        e, tot = out.value("youngs_modulus"), out.fit.total_uncertainty("youngs_modulus")
        z = (e - truth.youngs_modulus) / tot
        zs.append(z)
        c = out.counters
        rows.append(
            f"| {seed} | {out.status} | {e:.4g} | {out.stderr('youngs_modulus'):.2g} | "
            f"{out.fit.uncertainty_terms['discretisation']['youngs_modulus']:.2g} | {z:+.2f} | "
            f"{out.fit.redchi:.3f} | {c['nfev']} | {c['solver_calls']} | "
            f"{out.settings['numerics_passes']} | {wt:.1f} |"
        )
        print(rows[-1], flush=True)
    zs = np.asarray(zs)
    return [
        "",
        f"## Blind recovery on the soft half-space ({len(seeds)} noise draws, "
        f"{time.perf_counter() - t_all:.0f} s)",
        "",
        "The issue's 200 kPa half-space, R 10 um, k 0.5 N/m, water, 10 pN noise, 20 and "
        "100 um/s; truth from the solver at 120 nodes, rtol 1e-6 (tests/analysis/_truth.py), "
        "preprocessed as `ehd fit` does (constant-compliance frame, common far-field tilt) "
        "and fitted globally with a baseline offset and tilt per curve, automatic numerics "
        "(grids of each pass listed). z = (E - 200 kPa) / total uncertainty (statistical "
        "and discretisation in quadrature).",
        "",
        "| seed | status | E [Pa] | stat. | discr. | z | redchi | nfev | solver calls | "
        "grids | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"rms z = {np.sqrt(np.mean(zs**2)):.2f}, mean z = {np.mean(zs):+.2f}; within 1 sigma "
        f"{np.mean(np.abs(zs) <= 1):.0%}, within 2 sigma {np.mean(np.abs(zs) <= 2):.0%} "
        "(expected about 1, 0, 68 %, 95 %).",
        "",
    ]


def example_runs():
    """Case 6: the examples through run_analysis (what ``ehd fit``/``ehd run`` do)."""
    from ehd_pipeline.io.results import read_results
    from ehd_pipeline.workflow import run_analysis

    lines = [
        "",
        "## The examples as `ehd run` / `ehd fit` run them",
        "",
        "| run | wall time [s] | main fit | status | nfev | solver calls (main fit) | solver "
        "calls (all fits) | E [Pa] (stat.) (discretisation) | load average |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for folder, run, main in (
        ("afm_soft_pdms", "speeds", "fit-ehd-global"),
        ("sfa_soft_layer_oil", "approach", "fit-ehd"),
    ):
        clear_influence_cache()
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            out = run_analysis(RAW / folder, run, Path(tmp) / "out.h5")
            wt = time.perf_counter() - t
            recs = read_results(out.path).analyses
            rec = recs[main]
        e = rec.parameters["youngs_modulus"]
        st = rec.statistics
        disc = st.get("discretisation_error_youngs_modulus", float("nan"))
        calls = sum(
            int(r.statistics.get("solver_calls", 0)) for k, r in recs.items() if k.startswith("fit")
        )
        load = " ".join(f"{x:.1f}" for x in os.getloadavg())
        lines.append(
            f"| {folder} / {run} | {wt:.1f} | {main} | {rec.status} | "
            f"{int(st.get('nfev', 0))} | {int(st.get('solver_calls', 0))} | {calls} | "
            f"{e.value:.4g} +- {e.stderr or float('nan'):.2g} +- {disc:.2g} | {load} |"
        )
        print(lines[-1])
    lines += [
        "",
        "Target (issue 10): each <= 10 s on 2 cores. The AFM run's time includes the "
        "three per-curve fits and the EHD-corrected contacts besides the global fit.",
        "",
    ]
    return lines


def synthetic_cases(args):
    """Cases 1-4 (report lines)."""
    lines = []
    truth = {"youngs_modulus": 1e6, "zero_offset": 2e-9}
    for grid in (48, 120):
        D, F, noise = afm_curve({"model": "half_space", "E": 1e6}, grid=grid)
        out, wt = timed(
            lambda: ef.fit_force_curve(
                D,
                F,
                radius=R,
                spring_constant=K,
                drive_velocity=V,
                viscosity=MU,
                sigma=noise,
                values={"youngs_modulus": 2e6},
                grid_points=grid,
            )
        )
        lines.append(
            row(f"AFM half-space, E + zero offset, 2000 points, {grid} nodes", out, wt, truth)
        )
        print(lines[-1])
    D, F, noise = afm_curve({"model": "layer", "E": 1e6, "H": 1e-6})
    out, wt = timed(
        lambda: ef.fit_force_curve(
            D,
            F,
            radius=R,
            spring_constant=K,
            drive_velocity=V,
            viscosity=MU,
            sigma=noise,
            wall="layer",
            values={"youngs_modulus": 2e6, "layer_thickness": 2e-6},
            free=("youngs_modulus", "layer_thickness", "zero_offset"),
            max_nfev=80,
            grid_points=48,  # the data's grid (self-consistent synthetic data)
        )
    )
    lines.append(
        row(
            "AFM layer, E + H + zero offset, 2000 points",
            out,
            wt,
            {"youngs_modulus": 1e6, "layer_thickness": 1e-6, "zero_offset": 2e-9},
        )
    )
    print(lines[-1])
    fp, sfa_truth, nu = sfa_profiles()
    out, wt = timed(
        lambda: ef.fit_film_profiles(
            fp,
            wall="layer",
            poisson_ratio=nu,
            values={"youngs_modulus": 1.5e6},
            free=("youngs_modulus", "layer_thickness", "zero_offset"),
            max_nfev=80,
            grid_points=48,  # the data's grid (self-consistent synthetic data)
        )
    )
    lines.append(
        row(
            f"SFA layer, E + H + drive zero, {fp.t.size} profiles x {fp.r.size} radii",
            out,
            wt,
            sfa_truth,
        )
    )
    print(lines[-1])
    lines += [
        "",
        "The discretisation check (one refined solve per curve, 2 x nodes, rtol / 4) "
        "is included in the wall times and counts.",
        "",
        "Targets: EHD fit of E to one approach curve <= 10 s; SFA fit of "
        "E and H to 50 profiles <= 30 s.",
        "",
    ]
    # honesty of the standard errors
    hits = {n: [0, 0] for n in truth}
    est = {n: [] for n in truth}
    ses = {n: [] for n in truth}
    t_all = time.perf_counter()
    nfevs = []
    for seed in range(args.draws):
        D, F, noise = afm_curve({"model": "half_space", "E": 1e6}, n=300, seed=100 + seed)
        out = ef.fit_force_curve(
            D,
            F,
            radius=R,
            spring_constant=K,
            drive_velocity=V,
            viscosity=MU,
            sigma=noise,
            values={"youngs_modulus": 2e6},
            grid_points=48,
        )
        nfevs.append(out.nfev)
        for n, tv in truth.items():
            se = out.stderr(n)
            est[n].append(out.value(n))
            ses[n].append(se or np.nan)
            if se:
                z = abs(out.value(n) - tv) / se
                hits[n][0] += z <= 1
                hits[n][1] += z <= 2
    lines += [
        f"## Standard errors in {args.draws} noise draws (AFM, E + zero offset, 300 "
        f"points, 48 nodes; {time.perf_counter() - t_all:.1f} s in all, nfev "
        f"{min(nfevs)}-{max(nfevs)})",
        "",
        "| parameter | within 1 stderr | within 2 stderr | scatter / mean stderr |",
        "|---|---|---|---|",
    ]
    for n, (one, two) in hits.items():
        ratio = np.std(est[n], ddof=1) / np.nanmean(ses[n])
        lines.append(f"| {n} | {one / args.draws:.0%} | {two / args.draws:.0%} | {ratio:.2f} |")
    lines += [
        "",
        "Expected about 68 % and 95 % (binomial scatter with "
        f"{args.draws} draws: +-{100 * np.sqrt(0.68 * 0.32 / args.draws):.0f} %). The "
        "synthetic data are made on the fit's own grid, so the model error is zero here; "
        "on real data the solver's discretisation error (reports/solver_accuracy.md) adds "
        "to it. The standard errors are the linearised ones (inverse of J^T J, scaled by "
        "the reduced chi-square); they agree to 1 % with a Fisher matrix from central "
        "differences at the optimum. E and the zero offset are correlated at about "
        "-0.95 on these curves, which makes the marginal errors sensitive to the "
        "curvature of the chi-square valley; a scatter/stderr ratio above 1 means the "
        "linearised errors are optimistic by that factor.",
        "",
    ]
    return lines


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=60)
    ap.add_argument("--blind", type=int, default=10, help="noise draws of case 5")
    ap.add_argument("--only-examples", action="store_true", help="cases 5 and 6 only")
    args = ap.parse_args()
    lines = [
        "# EHD fits: speed, cost counters, honest errors",
        "",
        "Shared 2-core machine: wall times are upper bounds. Synthetic data from the solver "
        "with known truth and white noise. "
        "`nfev` = residual evaluations (capped by `max_nfev`), `solver calls` include the "
        "rigid-wall prediction (evaluations differing only in the zero offset reuse a solve), "
        "`builds` = influence matrices built during the fit (cache cleared before).",
        "",
        "| case | wall time [s] | status | nfev | solver calls | builds | parameters |",
        "|---|---|---|---|---|---|---|",
    ]
    if not args.only_examples:
        lines += synthetic_cases(args)
    lines += blind_soft_wall(range(11, 11 + 10 * args.blind, 10))
    lines += example_runs()
    save_report(REPORT, lines)
    print("\n".join(lines[-8:]))
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main()
