"""Error, error estimate and CPU time of the EHD solver (writes reports/solver_accuracy.md + PNGs).

Run:  python benchmarks/solver_accuracy.py [--quick] [--baseline COMMIT]   (--from-json: re-render)

Two approaches with a spring (water, mu = 0.89e-3 Pa s, 25 C), each from rest to a stop at a
central gap of 20 nm:

- colloid probe: R = 5 um, k = 1 N/m, v = 1 mm/s, half-space E = 1 MPa, nu = 0.5, from 400 nm;
- SFA: R = 2 cm, k = 100 N/m, v = 100 nm/s, half-space E = 5 MPa, nu = 0.5, from 1 um.

For each grid size N and time tolerance rtol: the relative error of the force F and of the
central deformation w0 at the stop against a converged reference, the solver's own error
estimate (``SolveResult.error_estimate``) and the CPU time of one approach (minimum of
repeats, ``time.process_time``, influence matrix cached as in a fit loop, no profiles saved,
no error estimate: ``solve(..., error_estimate=False)``, as fit loops call it). The same
configurations are timed with the solver of a baseline commit (``--baseline``, default: the
main before issue 12) in a subprocess of the same run: "today's path" side by side.

Reference: Richardson extrapolation in N (order 2) from N = 200, 400, 800 at rtol = 1e-7;
checked by an independent extrapolation from another grid family (N = 151, 301, 601), by a
run with twice the outer radius and by rtol 1e-7 -> 2e-8; its uncertainty is the largest of
these differences (plus half the Richardson correction).

The machine has 2 cores shared with other work: the 1-minute load average is recorded before and
after each case; CPU times under load are still inflated (cache and memory contention).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np

from ehd_pipeline.solver import solve
from ehd_pipeline.solver.core import clear_influence_cache
from ehd_pipeline.solver.scene import Numerics, Scene

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "reports" / "solver_accuracy.md"
FIGURE = ROOT / "reports" / "solver_accuracy.png"
FIGURE_EST = ROOT / "reports" / "solver_accuracy_estimate.png"
DATA = ROOT / "reports" / "solver_accuracy.json"  # raw measurements (re-render: --from-json)

MU_WATER = 0.89e-3  # Pa s, water at 25 C

CASES = {
    "colloid probe": dict(R=5e-6, k=1.0, v=1e-3, E=1e6, nu=0.5, start=400e-9, stop=20e-9),
    "SFA": dict(R=2e-2, k=100.0, v=1e-7, E=5e6, nu=0.5, start=1e-6, stop=20e-9),
}
#: (error, time budget [s]) targets for the colloid-probe case
TARGETS = ((1e-3, 0.02), (1e-2, 0.05))

GRIDS = (31, 41, 51, 61, 81, 120, 161, 241)
RTOLS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)
REF_GRIDS = (200, 400, 800)
REF_GRIDS_2 = (151, 301, 601)  # independent family for the check of the reference
REF_RTOL = 1e-7
BASELINE = "e0b4b12"  # main before issue 12 (today's path, as audited)
SPEED_TOLS = (1e-2, 3e-3, 1e-3, 3e-4)  # force-error targets of the side-by-side speed table


def scene(case, n, rtol, r_max=None):
    c = CASES[case]
    num = {"grid_points": n, "rtol": rtol, "save_profiles": False}
    if r_max is not None:
        num["r_max"] = r_max
    return Scene.from_dict(
        {
            "probe": {"radius": c["R"]},
            "fluid": {"viscosity": MU_WATER},
            "wall": {"model": "half_space", "youngs_modulus": c["E"], "poisson_ratio": c["nu"]},
            "spring": {"stiffness": c["k"]},
            "drive": {
                "start_separation": c["start"],
                "velocity": c["v"],
                "stop": {"central_gap": c["stop"]},
            },
            "numerics": num,
        }
    )


def run(case, n, rtol, estimate=False, r_max=None):
    res = solve(scene(case, n, rtol, r_max), error_estimate=estimate)
    if not res.success:
        raise RuntimeError(f"{case} N={n} rtol={rtol:g}: {res.status}: {res.message}")
    return res


def tight_run(case, n):
    """A run at rtol 2e-8 (or 3e-8, 5e-8: the solver fails at rtol <= ~1e-8, see the report)."""
    for rtol in (2e-8, 3e-8, 5e-8):
        res = solve(scene(case, n, rtol))
        if res.success:
            return res, rtol
        print(f"  {case}: N = {n}, rtol = {rtol:g}: {res.status}: {res.message}", flush=True)
    raise RuntimeError(f"{case}: no tight reference run succeeded at N = {n}")


def timed(case, n, rtol, repeats):
    """(result, min CPU time [s], cold CPU time [s] incl. the influence-matrix build)."""
    clear_influence_cache()
    t0 = time.process_time()
    res = run(case, n, rtol)
    cold = time.process_time() - t0
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        res = run(case, n, rtol)
        times.append(time.process_time() - t0)
    timed.last_min = min(times) if times else cold
    return res, (min(times) if times else cold), cold


_BASELINE_SCRIPT = r"""
import inspect, json, sys, time
from ehd_pipeline.solver import solve
from ehd_pipeline.solver.scene import Scene
cfg = json.loads(sys.argv[1])
kw = {"error_estimate": False} if "error_estimate" in inspect.signature(solve).parameters else {}
out = []
for sc, reps in cfg:
    scene = Scene.from_dict(sc)
    res = solve(scene, **kw)
    ts = []
    for _ in range(reps):
        t0 = time.process_time()
        res = solve(scene, **kw)
        ts.append(time.process_time() - t0)
    out.append([min(ts), float(res.F[-1]), float(res.w0[-1]), res.counters.steps,
                res.counters.rhs_evaluations])
print(json.dumps(out))
"""


def baseline_times(case, configs, commit, reps):
    """CPU time, F, w0 of (N, rtol) configurations with the solver of ``commit`` (a subprocess
    on an exported tree of that commit: today's path side by side)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        arch = subprocess.run(
            ["git", "-C", str(ROOT), "archive", commit, "ehd_pipeline"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=arch, check=True)
        cfg = []
        for n, rtol in configs:
            d = scene(case, n, rtol).to_dict()
            d["numerics"].pop("error_estimate", None)  # unknown to older commits
            d["numerics"].pop("target_error", None)
            cfg.append([d, reps])
        env = dict(os.environ, PYTHONPATH=tmp, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        outp = subprocess.run(
            [sys.executable, "-c", _BASELINE_SCRIPT, json.dumps(cfg)],
            check=True,
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp,
        )
    return {tuple(k): v for k, v in zip(configs, json.loads(outp.stdout.splitlines()[-1]))}


def _richardson(vals, grids):
    """Richardson (order 2) from three grids; returns per quantity (value, order, correction)."""
    out = {}
    for j, name in enumerate(("F", "w0")):
        a, b, c = (vals[n][j] for n in grids)
        rho = (grids[2] - 1) / (grids[1] - 1)
        order = (
            math.log(abs((a - b) / (b - c))) / math.log(rho) if c != b and a != b else float("nan")
        )
        rich = c + (c - b) / (rho**2 - 1.0)
        out[name] = (rich, order, abs(rich - c) / abs(rich))
    return out


def reference(case, quick):
    fams = ((100, 200, 400), (75, 151, 301)) if quick else (REF_GRIDS, REF_GRIDS_2)
    vals = {}
    for n in sorted(set(fams[0]) | set(fams[1])):
        r = run(case, n, REF_RTOL)
        vals[n] = (float(r.F[-1]), float(r.w0[-1]))
        print(
            f"  reference {case}: N = {n}: F = {r.F[-1]:.10g} N, w0 = {r.w0[-1]:.10g} m, "
            f"{r.counters.steps} steps",
            flush=True,
        )
    grids = fams[0]
    out = {"grids": grids, "grids2": fams[1], "values": vals}
    r1, r2 = _richardson(vals, fams[0]), _richardson(vals, fams[1])
    for name in ("F", "w0"):
        out[name], out[name + "_order"], out[name + "_richardson"] = r1[name]
        out[name + "_family2"] = r2[name][0]
        out[name + "_order2"] = r2[name][1]
    n2 = grids[1]
    # domain: twice the default outer radius (12 sqrt(2 R D_start))
    c = CASES[case]
    rmax = 24.0 * math.sqrt(2.0 * c["R"] * c["start"])
    big = run(case, n2, REF_RTOL, r_max=rmax)
    out["domain_check"] = (abs(big.F[-1] / vals[n2][0] - 1), abs(big.w0[-1] / vals[n2][1] - 1))
    # time-integration part: rtol 1e-7 -> 2e-8 on the middle grid
    t7 = run(case, n2, REF_RTOL)
    t8, out["tight_rtol"] = tight_run(case, n2)
    out["time_check"] = (
        abs(t8.F[-1] / t7.F[-1] - 1),
        abs(t8.w0[-1] / t7.w0[-1] - 1),
        t8.counters.steps,
    )
    # the solver's own estimate at the finest reference grid
    est = run(case, grids[2], REF_RTOL, estimate=True).error_estimate
    out["estimate_fine"] = (
        est.force / est.final_force,
        est.central_deformation / est.final_central_deformation,
    )
    # uncertainty: half the Richardson correction + the largest of the independent checks
    for j, name in enumerate(("F", "w0")):
        fam = abs(out[name + "_family2"] / out[name] - 1)
        out[name + "_family_diff"] = fam
        out[name + "_uncertainty"] = 0.5 * out[name + "_richardson"] + max(
            fam, out["domain_check"][j], 2 * out["time_check"][j]
        )
    return out


def sweep(case, ref, quick, baseline):
    grids = GRIDS[::2] if quick else GRIDS
    rtols = RTOLS[::2] if quick else RTOLS
    rows = []
    reps = 1 if quick else 3
    old = (
        baseline_times(case, [(n, rt) for n in grids for rt in rtols], baseline, reps)
        if baseline
        else {}
    )
    for n in grids:
        for rtol in rtols:
            est = run(case, n, rtol, estimate=True)
            e = est.error_estimate
            res, tmin, cold = timed(case, n, rtol, reps)
            row = {
                "N": n,
                "rtol": rtol,
                "t": tmin,
                "cold": cold,
                "tmin": tmin,
                "eF": abs(res.F[-1] / ref["F"] - 1),
                "ew": abs(res.w0[-1] / ref["w0"] - 1),
                "sF": float(res.F[-1] / ref["F"] - 1),
                "sw": float(res.w0[-1] / ref["w0"] - 1),
                "estF": e.force / e.final_force,
                "estw": e.central_deformation / e.final_central_deformation,
                "estF_grid": e.force_grid / e.final_force,
                "estF_time": e.force_time / e.final_force,
                "t_est": est.wall_time,
                "steps": res.counters.steps,
                "lu": res.counters.lu_decompositions,
                "rhs": res.counters.rhs_evaluations,
                "load": os.getloadavg()[0],
            }
            if (n, rtol) in old:
                t_old, F_old, w_old, steps_old, rhs_old = old[(n, rtol)]
                row.update(
                    t_old=t_old,
                    eF_old=abs(F_old / ref["F"] - 1),
                    ew_old=abs(w_old / ref["w0"] - 1),
                    steps_old=steps_old,
                    rhs_old=rhs_old,
                )
            rows.append(row)
            print(
                f"  {case}: N = {n:3d} rtol = {rtol:.0e}: eF = {row['eF']:.2e} "
                f"(est {row['estF']:+.2e}) t = {tmin:.4f} s"
                + (
                    f" (baseline {row['t_old']:.4f} s, eF {row['eF_old']:.2e})"
                    if "t_old" in row
                    else ""
                ),
                flush=True,
            )
    # separate error components: grid error at tight rtol, time error on one grid
    comp_grid = {n: run(case, n, REF_RTOL).F[-1] / ref["F"] - 1 for n in grids}  # signed
    n_t = 120
    tight = tight_run(case, n_t)[0].F[-1]
    comp_time = {rt: run(case, n_t, rt).F[-1] / tight - 1 for rt in rtols}  # signed
    return rows, comp_grid, comp_time


def fastest(rows, err_key, tol, bound=None):
    ok = [r for r in rows if r[err_key] <= tol and (bound is None or bound(r) <= tol)]
    return min(ok, key=lambda r: r["t"]) if ok else None


def _target(data, tol):
    """(fastest row with force error <= tol, fastest whose |grid| + |time| error bound <= tol)."""
    cg, ct = data["comp_grid"], data["comp_time"]

    def bound(r):
        return abs(cg.get(r["N"], 1.0)) + abs(ct.get(r["rtol"], 1.0))

    return fastest(data["rows"], "eF", tol), fastest(data["rows"], "eF", tol, bound)


def plot(results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), sharex=True)
    cmap = plt.get_cmap("viridis")
    for j, (case, data) in enumerate(results.items()):
        rows = data["rows"]
        grids = sorted({r["N"] for r in rows})
        for i, (key, label) in enumerate((("eF", "force F"), ("ew", "central deformation w0"))):
            ax = axes[i, j]
            for g_i, n in enumerate(grids):
                sel = sorted((r for r in rows if r["N"] == n), key=lambda r: -r["rtol"])
                ax.loglog(
                    [r["t"] for r in sel],
                    [max(r[key], 1e-8) for r in sel],
                    "o-",
                    color=cmap(g_i / max(1, len(grids) - 1)),
                    ms=4,
                    label=f"N = {n}",
                )
            if case == "colloid probe" and key == "eF":
                for tol, budget in TARGETS:
                    ax.fill_between([1e-4, budget], 1e-8, tol, color="tab:red", alpha=0.08)
                    ax.plot([budget, budget], [1e-8, tol], "r--", lw=0.8)
                    ax.plot([1e-4, budget], [tol, tol], "r--", lw=0.8)
                    ax.text(
                        budget,
                        tol,
                        f"target {tol:.1%} in {budget} s ",
                        color="r",
                        fontsize=8,
                        va="bottom",
                        ha="right",
                    )
            unc = data["ref"]["F_uncertainty" if key == "eF" else "w0_uncertainty"]
            ax.axhline(unc, color="grey", lw=0.8, ls=":")
            ax.set_ylim(1e-7, 0.3)
            ax.set_xlim(5e-3, 2.0)
            ax.set_title(f"{case}: {label}")
            ax.set_ylabel("relative error at the stop (h0 = 20 nm)")
            ax.grid(True, which="both", alpha=0.3)
            if i == 1:
                ax.set_xlabel(
                    "CPU time per approach [s] (min of repeats; lines: rtol 1e-2 ... 1e-5)"
                )
            if i == 0 and j == 0:
                ax.legend(fontsize=7, ncol=2)
    fig.suptitle(
        "EHD solver work-precision (dotted: reference uncertainty; values clipped at 1e-8)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)
    # estimated against true error
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, (key, est_key, label) in zip(
        axes, (("sF", "estF", "force F"), ("sw", "estw", "central deformation w0"))
    ):
        for case, data in results.items():
            rows = data["rows"]
            unc = data["ref"]["F_uncertainty" if key == "sF" else "w0_uncertainty"]
            ax.loglog(
                [max(abs(r[key]), 1e-8) for r in rows],
                [max(abs(r[est_key]), 1e-8) for r in rows],
                "o" if case == "SFA" else "s",
                ms=4,
                alpha=0.8,
                label=case,
            )
            ax.axvline(unc, color="grey", lw=0.6, ls=":")
        xs = np.array([1e-7, 1e-1])
        ax.plot(xs, xs, "k-", lw=0.8, label="estimate = true")
        ax.plot(xs, 3 * xs, "k--", lw=0.6, label="factor 3")
        ax.plot(xs, xs / 3, "k--", lw=0.6)
        ax.set_xlim(1e-7, 1e-1)
        ax.set_ylim(1e-7, 1e-1)
        ax.set_xlabel(f"true relative error of {label} (against the reference)")
        ax.set_ylabel("estimated relative error (SolveResult.error_estimate)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "Error estimate against true error, all (N, rtol) of the sweep (dotted: "
        "reference uncertainty)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(FIGURE_EST, dpi=110)
    plt.close(fig)


def fmt_e(x):
    return f"{x:.1e}"


def _encode(data):
    ref = dict(data["ref"], values={str(n): v for n, v in data["ref"]["values"].items()})
    return {
        "ref": ref,
        "rows": data["rows"],
        "comp_grid": {str(n): v for n, v in data["comp_grid"].items()},
        "comp_time": {repr(x): v for x, v in data["comp_time"].items()},
    }


def _decode(data):
    ref = dict(
        data["ref"],
        values={int(n): tuple(v) for n, v in data["ref"]["values"].items()},
        grids=tuple(data["ref"]["grids"]),
        time_check=tuple(data["ref"]["time_check"]),
    )
    return {
        "ref": ref,
        "rows": data["rows"],
        "comp_grid": {int(n): v for n, v in data["comp_grid"].items()},
        "comp_time": {float(x): v for x, v in data["comp_time"].items()},
    }


BASELINE_USED = [BASELINE]
KERNELS_USED = [None]  # whether the solver timed used the compiled kernels (set by main)
LOOP_USED = [None]  # whether it used the compiled integrator loop (set by main)


def _speedups(data):
    """[(force error target, fastest row now, fastest row of the baseline, CPU ratio)] over
    the targets both paths meet in the sweep."""
    rows = [r for r in data["rows"] if "t_old" in r]
    out = []
    for tol in SPEED_TOLS:
        new = fastest(rows, "eF", tol)
        old = [r for r in rows if r["eF_old"] <= tol]
        old = min(old, key=lambda r: r["t_old"]) if old else None
        out.append((tol, new, old, old["t_old"] / new["t"] if new and old else None))
    return out


def _speed_lines(case, data):
    """Side-by-side CPU time against the baseline at equal error (markdown lines)."""
    rows = [r for r in data["rows"] if "t_old" in r]
    if not rows:
        return ["(no baseline measured)\n"]
    L = [
        "| force error target | fastest now (N, rtol) | CPU [s] | its error "
        "| fastest baseline (N, rtol) | CPU [s] | its error | speed-up |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for tol, new, old, ratio in _speedups(data):
        if new is None or old is None:
            L.append(
                f"| {tol:.2%} | {'-' if new is None else 'found'} | | | "
                f"{'-' if old is None else 'found'} | | | - |"
            )
            continue
        L.append(
            f"| {tol:.2%} | N = {new['N']}, rtol = {new['rtol']:.0e} | {new['t']:.4f} | "
            f"{new['eF']:.1e} | N = {old['N']}, rtol = {old['rtol']:.0e} | "
            f"{old['t_old']:.4f} | {old['eF_old']:.1e} | "
            f"**{ratio:.1f}x** |"
        )
    same = [r["t_old"] / r["t"] for r in rows]
    L.append("")
    L.append(
        f"Same (N, rtol), both paths: CPU time ratio baseline / now {min(same):.1f} - "
        f"{max(same):.1f} (median {sorted(same)[len(same) // 2]:.1f}); right-hand-side "
        f"evaluations per approach at the default numerics: "
        + ", ".join(
            f"{r['rhs_old']} -> {r['rhs']}"
            for r in rows
            if r["N"] == Numerics().grid_points and r["rtol"] == Numerics().rtol
        )
        + ".\n"
    )
    return L


def _estimate_lines(case, data):
    rows = data["rows"]
    ref = data["ref"]
    L = []
    for key, est_key, name, unc in (
        ("sF", "estF", "F", ref["F_uncertainty"]),
        ("sw", "estw", "w0", ref["w0_uncertainty"]),
    ):
        judged = [r for r in rows if abs(r[key]) > 3 * unc]
        ok = [r for r in judged if 1 / 3 <= r[est_key] / r[key] <= 3]
        worst = max(
            judged,
            key=lambda r: max(
                abs(r[est_key] / r[key]), abs(r[key] / r[est_key]) if r[est_key] else 1e9
            ),
            default=None,
        )
        txt = (
            f"{name}: estimate within a factor 3 of the true error (same sign) in "
            f"{len(ok)} of {len(judged)} configurations whose true error exceeds 3 x the "
            "reference uncertainty"
        )
        if worst is not None:
            txt += (
                f"; worst: N = {worst['N']}, rtol = {worst['rtol']:.0e}, true "
                f"{worst[key]:+.1e}, estimated {worst[est_key]:+.1e}"
            )
        L.append("- " + txt + ".")
    L.append("")
    return L


INDEPENDENT = ROOT / "reports" / "independent_reference.json"  # benchmarks/independent_reference.py


def _reference_reading(results):
    """The reading of the reference: this solver's own checks, and the independent
    implementation's values (``reports/independent_reference.json``) where they exist."""
    text = (
        "- The reference is that of the solver's model (parabolic gap D + r^2/2R, "
        "lubrication, half-space, a spring, from rest): three extrapolations of this solver "
        "(a second grid family, twice the outer radius, a tighter rtol) agree with it to the "
        "stated uncertainty. "
    )
    if not INDEPENDENT.exists():
        return text + "(No independent reference found: run benchmarks/independent_reference.py.)\n"
    ind = json.loads(INDEPENDENT.read_text(encoding="utf-8"))["results"]
    parts = []
    low800 = None
    for case, data in results.items():
        if case not in ind:
            continue
        ref = data["ref"]
        dF = ind[case]["F"]["value"] / ref["F"] - 1
        dw = ind[case]["w0"]["value"] / ref["w0"] - 1
        parts.append(
            f"{case}: {dF:+.1e} (F, stated uncertainty {ref['F_uncertainty']:.1e}), "
            f"{dw:+.1e} (w0, {ref['w0_uncertainty']:.1e})"
        )
        fam = ind[case]["F"].get("values_family_a", {})
        if case == "colloid probe" and "800" in fam:
            low800 = fam["800"] / ref["F"] - 1
    text += (
        "An independent implementation of the same model, written without reading this "
        "solver (`benchmarks/_independent_ehd.py`: P1 Galerkin Reynolds equation, Boussinesq "
        "matrix by Gauss-Legendre and tanh-sinh quadrature, scipy's BDF with an event; "
        "`reports/independent_reference.md`), gives extrapolated values that differ from "
        "this reference by " + "; ".join(parts) + ". "
    )
    if low800 is not None:
        text += (
            "The difference of 1.4e-4 against another converged value reported in issue 12 "
            "for the colloid probe is not reproduced; the independent solver's own "
            f"unextrapolated F at N = 800 lies {abs(low800):.2e} "
            f"{'below' if low800 < 0 else 'above'} the reference (second-order convergence), "
            "so a fine-grid value taken as converged without extrapolation shows a difference "
            "of that size (a possible explanation; the audit's method is not known)."
        )
    return text + "\n"


def write_report(results, load_start, load_end, quick, elapsed, now):
    L = []
    L.append("# Solver error, error estimate and CPU time\n")
    L.append(
        f"Written by `benchmarks/solver_accuracy.py`{' --quick' if quick else ''} ({now}, "
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()}-core machine shared with other work; run time "
        f"{elapsed:.0f} s).\n"
    )
    L.append(
        f"Load average (1, 5, 15 min) at the start: {load_start[0]:.2f}, "
        f"{load_start[1]:.2f}, {load_start[2]:.2f}; at the end: {load_end[0]:.2f}, "
        f"{load_end[1]:.2f}, {load_end[2]:.2f}. With 2 cores a load above ~1 means other "
        "processes competed for the CPU while timing: the CPU times below (minimum of 3 "
        "repeats, `time.process_time`) are then inflated by cache and memory contention "
        "(both paths alike, they are measured in the same run).\n"
    )
    L.append(
        f"Water, mu = {MU_WATER} Pa s (25 C); half-space, nu = 0.5; a spring; from rest to "
        "a stop at a central gap h0 = 20 nm (located to 1e-3 rtol). CPU time = one "
        "approach with the influence matrix already cached (as in a fit loop: it depends "
        "only on the grid), `save_profiles: false` and no error estimate (as fit loops "
        "call the solver); the column *cold* of the default row includes the matrix "
        "build. *Baseline* = the same configurations with the solver of commit "
        f"`{BASELINE_USED[0]}` (main before issue 12: today's path), timed in a subprocess of "
        "this run.\n"
    )
    L.append(f"Default numerics: N = {Numerics().grid_points}, rtol = {Numerics().rtol:g}.\n")
    L.append("![work-precision diagram](solver_accuracy.png)\n")
    L.append("![estimated against true error](solver_accuracy_estimate.png)\n")
    L.append("## Summary\n")
    for case, data in results.items():
        rows = data["rows"]
        d = next(
            (r for r in rows if r["N"] == Numerics().grid_points and r["rtol"] == Numerics().rtol),
            None,
        )
        parts = []
        for tol, budget in TARGETS:
            best, robust = _target(data, tol)
            if best is None:
                parts.append(f"{tol:.1%}: not reached by any configuration")
                continue
            met = best["t"] <= budget
            txt = (
                f"{tol:.1%} force error: fastest N = {best['N']}, rtol = {best['rtol']:.0e} "
                f"in {best['t']:.3f} s (error {best['eF']:.1e})"
            )
            if robust is not None:
                txt += (
                    f", without relying on error cancellation N = {robust['N']}, rtol = "
                    f"{robust['rtol']:.0e} in {robust['t']:.3f} s"
                )
            if case == "colloid probe":
                ok_r = robust is not None and robust["t"] <= budget
                txt += f" -> target ({budget} s) **{'met' if met and ok_r else 'NOT met'}**" + (
                    ""
                    if met and ok_r
                    else f" ({max(best['t'], robust['t'] if robust else best['t']) / budget:.1f}"
                    "x the budget)"
                )
            parts.append(txt)
        if d is not None:
            parts.append(
                f"default numerics (N = {d['N']}, rtol = {d['rtol']:g}): force error "
                f"{d['eF']:.1e}, w0 error {d['ew']:.1e} in {d['t']:.3f} s -> "
                f"0.1 % **{'reached' if d['eF'] <= 1e-3 else 'NOT reached'}**"
            )
        L.append(f"- **{case}**: " + "; ".join(parts) + ".")
    L.append("")
    for case, data in results.items():
        c = CASES[case]
        ref, rows = data["ref"], data["rows"]
        L.append(f"## {case}\n")
        L.append(
            f"R = {c['R']:g} m, k = {c['k']:g} N/m, v = {c['v']:g} m/s, E = {c['E']:g} Pa, "
            f"nu = {c['nu']}, start separation {c['start']:g} m, stop h0 = "
            f"{c['stop']:g} m.\n"
        )
        if case == "SFA":
            L.append(
                "Why these separations: an SFA approach typically starts about 1 um "
                "apart (the Taylor force there, 6 pi mu R^2 v / D ~ 7e-7 N, deflects the "
                "100 N/m spring by 7 nm, under 5 % of its final deflection), and stops "
                "at the same 20 nm central gap as the colloid case, where this 5 MPa wall "
                "is strongly deformed (w0 > h0), the demanding regime.\n"
            )
        L.append(
            f"Reference: F = {ref['F']:.9g} N, w0 = {ref['w0']:.9g} m "
            f"(w0/h0 = {ref['w0'] / c['stop']:.3f}).\n"
        )
        g = ref["grids"]
        L.append("| N (rtol 1e-7) | F [N] | w0 [m] |\n|---|---|---|")
        for n in g:
            L.append(f"| {n} | {ref['values'][n][0]:.10g} | {ref['values'][n][1]:.10g} |")
        L.append(f"| Richardson (order 2) | {ref['F']:.10g} | {ref['w0']:.10g} |\n")
        L.append(
            f"Self-convergence: observed order in N from N = {g[0]}, {g[1]}, {g[2]}: "
            f"{ref['F_order']:.2f} (F), {ref['w0_order']:.2f} (w0) (the scheme is second "
            f"order); Richardson correction {ref['F_richardson']:.1e} (F), "
            f"{ref['w0_richardson']:.1e} (w0) relative; rtol 1e-7 -> "
            f"{ref['tight_rtol']:g} at N = {g[1]} "
            f"changes F by {ref['time_check'][0]:.1e} and w0 by {ref['time_check'][1]:.1e} "
            f"({ref['time_check'][2]} steps). Independent checks: Richardson from "
            f"another grid family (N = {', '.join(str(n) for n in ref['grids2'])}, order "
            f"{ref['F_order2']:.2f}) gives F = {ref['F_family2']:.9g} N, w0 = "
            f"{ref['w0_family2']:.9g} m (differences {ref['F_family_diff']:.1e}, "
            f"{ref['w0_family_diff']:.1e}); twice the outer radius changes F by "
            f"{ref['domain_check'][0]:.1e} and w0 by {ref['domain_check'][1]:.1e} (at "
            f"N = {g[1]}); the solver's own estimate at N = {g[2]}: "
            f"{ref['estimate_fine'][0]:+.1e} (F), {ref['estimate_fine'][1]:+.1e} (w0), "
            f"to compare with the Richardson correction. Estimated reference uncertainty "
            f"(half the correction + the largest check): "
            f"{ref['F_uncertainty']:.1e} (F), {ref['w0_uncertainty']:.1e} (w0)"
            + (
                ": well below the 0.1 % and 1 % errors judged here.\n"
                if max(ref["F_uncertainty"], ref["w0_uncertainty"]) < 1e-4
                else ": NOT small against the 0.1 % target: treat errors below ~1e-4 as "
                "unresolved.\n"
            )
        )
        rtols = sorted({r["rtol"] for r in rows}, reverse=True)
        grids = sorted({r["N"] for r in rows})
        by = {(r["N"], r["rtol"]): r for r in rows}
        for key, label in (
            ("eF", "Relative force error"),
            ("ew", "Relative w0 error"),
            (
                "estF",
                "Estimated relative force error (signed; true: sign of "
                "F/F_ref - 1 in the next table)",
            ),
            ("sF", "True signed force error F/F_ref - 1"),
            ("t", "CPU time per approach [s] (min of repeats)"),
            (
                "t_old",
                "Baseline CPU time per approach [s] (same configurations, "
                "solver of the baseline commit)",
            ),
        ):
            if not all(key in r for r in rows):
                continue
            L.append(f"{label}:\n")
            L.append("| N \\ rtol | " + " | ".join(f"{x:.0e}" for x in rtols) + " |")
            L.append("|---" * (len(rtols) + 1) + "|")
            for n in grids:
                vals = [by[(n, x)][key] for x in rtols]
                L.append(
                    f"| {n} | "
                    + " | ".join(
                        (
                            f"{v:.4f}"
                            if key.startswith("t")
                            else (f"{v:+.1e}" if key in ("estF", "sF") else fmt_e(v))
                        )
                        for v in vals
                    )
                    + " |"
                )
            L.append("")
        n_s = Numerics().grid_points if Numerics().grid_points in grids else grids[0]
        L.append(
            f"Steps per approach at N = {n_s} (nearly independent of N), now"
            + (" (baseline)" if "steps_old" in by[(n_s, rtols[0])] else "")
            + ": "
            + ", ".join(
                f"rtol {x:.0e}: {by[(n_s, x)]['steps']}"
                + (f" ({by[(n_s, x)]['steps_old']})" if "steps_old" in by[(n_s, x)] else "")
                for x in rtols
            )
            + ". Load average "
            "during the sweep: " + f"{min(r['load'] for r in rows):.2f} - "
            f"{max(r['load'] for r in rows):.2f}.\n"
        )
        cg, ct = data["comp_grid"], data["comp_time"]
        L.append(
            "Speed against the baseline at equal error (each path's fastest configuration "
            "of the sweep meeting the force error against the reference):\n"
        )
        L.extend(_speed_lines(case, data))
        L.append("Error estimate against the true error (figure above):\n")
        L.extend(_estimate_lines(case, data))
        L.append(
            "Error components of F (signed, F/F_ref - 1): grid error at rtol = 1e-7: "
            + ", ".join(f"N = {n}: {v:+.1e}" for n, v in cg.items())
            + "; time-integration error at N = 120 (against rtol = 2e-8 or the "
            "next that succeeds): "
            + ", ".join(f"rtol {x:.0e}: {v:+.1e}" for x, v in ct.items())
            + "."
        )
        sg = {int(math.copysign(1, v)) for v in cg.values() if v}
        st = {int(math.copysign(1, v)) for v in ct.values() if v}
        if len(sg) == 1 and len(st) == 1 and sg != st:
            L.append(
                "The grid and time errors have opposite signs: they partly cancel, so some "
                "coarse configurations are more accurate than either component alone; the "
                "last column of the target table does not rely on that cancellation (it "
                "requires |grid error| + |time error| below the target).\n"
            )
        else:
            L.append("The grid and time errors have the same sign (they add).\n")
        d = by.get((Numerics().grid_points, Numerics().rtol))
        if d is not None:
            L.append(
                f"Default numerics (N = {d['N']}, rtol = {d['rtol']:g}): force error "
                f"{d['eF']:.1e}, w0 error {d['ew']:.1e}, {d['t']:.3f} s per approach "
                f"(cold, with the matrix build: {d['cold']:.3f} s): the 0.1 % target "
                f"{'is' if d['eF'] <= 1e-3 else 'is NOT'} reached.\n"
            )
        L.append("Targets (force error, time per approach):\n")
        L.append(
            "| target | fastest configuration meeting the error | its force error "
            "| its time (median) | met? "
            "| fastest with grid + time error bound below the target |"
        )
        L.append("|---|---|---|---|---|---|")
        for tol, budget in TARGETS:
            best, robust = _target(data, tol)
            if best is None:
                L.append(f"| {tol:.1%} in {budget} s | none | - | - | no | - |")
                continue
            met = best["t"] <= budget
            rb = (
                "none"
                if robust is None
                else f"N = {robust['N']}, rtol = {robust['rtol']:.0e}: {robust['t']:.3f} s "
                f"({'within' if robust['t'] <= budget else 'over'} budget)"
            )
            verdict = "**yes**" if met else f"**no**: {best['t'] / budget:.1f}x over"
            if case != "colloid probe":
                verdict = "(informative)" + (" within" if met else " over") + " the colloid budget"
            L.append(
                f"| {tol:.1%} in {budget} s | N = {best['N']}, rtol = "
                f"{best['rtol']:.0e} | {best['eF']:.1e} (w0 {best['ew']:.1e}) | "
                f"{best['t']:.3f} s (min {best['tmin']:.3f}) | {verdict} | {rb} |"
            )
        L.append("")
    L.append("## Reading the numbers\n")
    speed = []
    for case, data in results.items():
        ups = [(tol, x) for tol, _, _, x in _speedups(data) if x is not None]
        if ups:
            speed.append(
                f"{case} {min(x for _, x in ups):.1f}-{max(x for _, x in ups):.1f}x ("
                + ", ".join(f"{tol:.2%}: {x:.1f}x" for tol, x in ups)
                + ")"
            )
    all_ups = [x for data in results.values() for _, _, _, x in _speedups(data) if x is not None]
    n_met = sum(x >= 5 for x in all_ups)
    aim = f"met at {n_met} of {len(all_ups)} targets (both cases)"
    L.append(
        "- The integrator is variable-step, variable-order BDF (orders 1-4, "
        "`SolveResult.step_orders`) with at most a 10 % change of the central and minimum "
        "gap per step. At loose rtol (1e-2 ... 1e-3) that limit, not the error control, sets "
        "the steps of the final phase of the approach (gap and force changing fastest), so "
        "the time error stays near 1e-4 or below there and the step count grows slowly with "
        "rtol (the steps line under each case: about x1.25 per decade, the baseline's BDF2 "
        "x2); at rtol 1e-2 it takes more steps than the baseline, whose time error there "
        "was ~5e-3. The cost per step depends on N (dense LU of the N x N "
        "Jacobian, reused while the simplified Newton iteration converges, and N^2 products "
        "with the influence matrix).\n"
        "- The grid error is second order in N; at the loose tolerances it dominates, so the "
        "fastest configuration for a target is set mainly by N.\n"
        "- The influence matrix is built once per grid (cached): the *cold* time of a "
        "first call adds the build (milliseconds for a half-space at N <= 240).\n"
        "- The tightest accepted tolerance, `numerics.rtol` = 1e-8, runs on these cases "
        "(tests/solver/test_scene.py); the reference uses rtol = 1e-7 and checks it "
        "against 2e-8.\n"
        + _reference_reading(results)
        + f"- Speed at equal force error against `{BASELINE_USED[0]}`: "
        + ("; ".join(speed) if speed else "no baseline measured")
        + f". The issue's aim of >= 5x is {aim}. "
        + (
            "The solver path measured here runs the compiled integrator loop (numba, "
            "`ehd_pipeline/solver/_loop_nb.py`: the whole variable-order BDF loop with its "
            "error control, the simplified Newton iterations, the LU factorisation (LAPACK "
            "dgetrf), the volume/spring projection, the events and the step-size and order "
            "choice; the same steps, counters and fields as the Python loop bit for bit, "
            "`tests/solver/test_loop_nb.py`) on the compiled kernels of "
            "`ehd_pipeline/solver/_kernels_nb.py`, for scenes without slip and surface "
            "forces (the Python loop otherwise or with "
            "`EHD_NO_COMPILED_LOOP=1`; the numpy code with `EHD_NO_NUMBA=1`). The cost per "
            "approach now grows with N (the dense LU of the Jacobian and the N^2 products "
            "with the influence matrix) instead of being set by Python per step. The cold "
            "start (compilation without the on-disk cache, cache load in every new process) "
            "is measured in `reports/solver_coldstart.md` (`benchmarks/solver_coldstart.py`). "
            if LOOP_USED[0]
            else "The solver path measured here uses the compiled kernels (numba, "
            "`ehd_pipeline/solver/_kernels_nb.py`) with the Python integrator loop. "
            if KERNELS_USED[0]
            else "This run used the numpy code (numba not importable or `EHD_NO_NUMBA` set). "
        )
        + "Measured and not kept: moving the Jacobian to a new alpha0/dt instead of "
        "reassembling it (fewer Jacobians, but more Newton iterations and a worse error "
        "estimate on the validation cases), a larger gap-change limit far from the wall "
        "(20 % fewer steps, but sparser saved series: linear interpolation of F(D) between "
        "them 0.5 % off).\n"
        "- The error estimate replays the run's steps (with their orders) on a coarse grid "
        "(twice, once with halved steps) and costs about 1-2x the run: column *t_est* of "
        "the JSON; fit loops switch it off.\n"
    )
    save_report(REPORT, L)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer configurations (smoke test)")
    ap.add_argument(
        "--baseline",
        default=BASELINE,
        help="commit whose solver is timed side by side ('' to skip)",
    )
    ap.add_argument(
        "--from-json",
        action="store_true",
        help="re-render the report and plot from reports/solver_accuracy.json",
    )
    args = ap.parse_args(argv)
    from ehd_pipeline.solver import _kernels_nb, _loop_nb, stepping  # imports numba

    if args.from_json:
        saved = json.loads(DATA.read_text(encoding="utf-8"))
        results = {case: _decode(d) for case, d in saved["results"].items()}
        BASELINE_USED[0] = saved.get("baseline", BASELINE)
        # older JSON without the key: this environment's setting
        KERNELS_USED[0] = saved.get("kernels", _kernels_nb.available())
        LOOP_USED[0] = saved.get("compiled_loop", False)
        plot(results)
        write_report(
            results,
            saved["load_start"],
            saved["load_end"],
            saved["quick"],
            saved["elapsed"],
            saved["written"],
        )
        print(f"re-rendered {REPORT} and {FIGURE} from {DATA}")
        return
    t0 = time.perf_counter()
    BASELINE_USED[0] = args.baseline
    KERNELS_USED[0] = _kernels_nb.available()
    LOOP_USED[0] = _loop_nb.available() and stepping.USE_COMPILED_LOOP
    load_start = os.getloadavg()
    results = {}
    for case in CASES:
        print(f"{case}: load {os.getloadavg()[0]:.2f}", flush=True)
        ref = reference(case, args.quick)
        rows, cg, ct = sweep(case, ref, args.quick, args.baseline)
        results[case] = {"ref": ref, "rows": rows, "comp_grid": cg, "comp_time": ct}
    load_end = os.getloadavg()
    elapsed = time.perf_counter() - t0
    written = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    DATA.write_text(
        json.dumps(
            {
                "results": {c: _encode(d) for c, d in results.items()},
                "load_start": load_start,
                "load_end": load_end,
                "quick": args.quick,
                "elapsed": elapsed,
                "written": written,
                "baseline": args.baseline,
                "kernels": KERNELS_USED[0],
                "compiled_loop": LOOP_USED[0],
            },
            indent=1,
        ),
        encoding="utf-8",
    )
    plot(results)
    write_report(results, load_start, load_end, args.quick, elapsed, written)
    print(f"wrote {REPORT} and {FIGURE}")


if __name__ == "__main__":
    main()
