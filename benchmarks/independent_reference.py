"""Independent converged F and w0 of the two solver benchmarks, compared with the project's reference.

The colloid-probe and SFA approaches of ``benchmarks/solver_accuracy.py`` are solved
by ``benchmarks/_independent_ehd.py`` (a separate implementation of the same model
with different numerics: P1 Galerkin in ``r``, tanh-sinh/Gauss quadrature of the
Boussinesq kernel, ``solve_ivp`` BDF with an analytic Jacobian) on nested ``sinh``
grids. Per case:

* grids N = 100, 200, 400, 800 elements (family A, core length ``sqrt(2 R h_stop)/2``)
  -> observed order from (200, 400, 800) and Richardson extrapolation with the
  theoretical order 2;
* a second grid family (core length ``sqrt(2 R h_stop)``, N = 100, 200, 400);
* the outer radius doubled (the same grid continued outwards; Richardson from
  N = 100, 200, 400 at both radii);
* the time tolerance: BDF rtol 1e-10 against Radau rtol 1e-11 at N = 200.

The uncertainty (relative) is the sum of |extrapolated(200, 400, 800) -
extrapolated(100, 200, 400)|, the family difference, the domain change and the
time-tolerance change. Results go to ``reports/independent_reference.md`` and
``reports/independent_reference.json``, with the comparison against
``reports/solver_accuracy.json`` (the project's self-referenced values).

Run: ``OMP_NUM_THREADS=1 python benchmarks/independent_reference.py`` (about 5 min
of CPU on one core).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import _independent_ehd as ind  # noqa: E402
from _provenance import save_report  # noqa: E402

REPORT = ROOT / "reports" / "independent_reference.md"
JSON = ROOT / "reports" / "independent_reference.json"
PROJECT_JSON = ROOT / "reports" / "solver_accuracy.json"

R_MAX_FACTOR = 1e4  # outer radius in units of sqrt(2 R h_stop)
RTOL = 1e-10
ORDER = 2.0


def _richardson(coarse: float, fine: float, order: float = ORDER) -> float:
    """Extrapolation of two values on grids refined by 2 with error ~ N^-order."""
    return fine + (fine - coarse) / (2.0**order - 1.0)


def _order(v1: float, v2: float, v3: float) -> float:
    """Observed order from three values on grids refined by 2 each time."""
    return math.log2(abs((v1 - v2) / (v2 - v3)))


class _Runner:
    """Runs one case, caching the influence matrix per grid and timing every run."""

    def __init__(self, case: ind.Case):
        self.case = case
        self.length = case.contact_length
        self.runs: list[dict] = []

    def run(self, n, core=0.5, rmax=R_MAX_FACTOR, rtol=RTOL, method="BDF"):
        case = self.case
        r_max = rmax * self.length
        r_core = core * self.length
        t0 = time.process_time()
        # a larger domain continues the base grid (the nodes inside R_MAX are the same)
        grid = ind.sinh_grid(n, R_MAX_FACTOR * self.length, r_core, extend_to=r_max)
        matrix = ind.influence_matrix(grid, case.youngs_modulus, case.poisson_ratio)
        t1 = time.process_time()
        res = ind.solve(case, n, r_max, rtol=rtol, matrix=matrix, method=method, grid=grid)
        t2 = time.process_time()
        row = {
            "N": n,
            "elements": grid.size - 1,
            "core": core,
            "rmax_factor": rmax,
            "rtol": rtol,
            "method": method,
            "F": res.force,
            "w0": res.w0,
            "D": res.separation,
            "t_stop": res.time,
            "steps": res.steps,
            "jacobians": res.jacobians,
            "cpu_matrix": t1 - t0,
            "cpu_solve": t2 - t1,
        }
        self.runs.append(row)
        print(
            f"  {case.name}: N={n} core={core} rmax={rmax:g} rtol={rtol:g} {method}: "
            f"F={res.force:.10e} w0={res.w0:.10e} ({t2 - t0:.1f} s)",
            flush=True,
        )
        return res


def study(case: ind.Case, grids=(100, 200, 400, 800)) -> dict:
    """The convergence study of one case; returns its numbers (relative uncertainties)."""
    run = _Runner(case)
    t0 = time.process_time()
    a = {n: run.run(n) for n in grids}
    b = {n: run.run(n, core=1.0) for n in grids[:3]}
    dom = {n: run.run(n, rmax=2 * R_MAX_FACTOR) for n in grids[:3]}
    n_t = grids[1]
    tight = run.run(n_t, rtol=RTOL / 10, method="Radau")
    out = {"case": case.__dict__, "runs": run.runs}
    for key in ("F", "w0"):
        attr = "force" if key == "F" else "w0"
        va = [getattr(a[n], attr) for n in grids]
        order = _order(*va[-3:])
        order_coarse = _order(*va[:3])
        best = _richardson(va[-2], va[-1])
        prev = _richardson(va[-3], va[-2])
        best_observed = _richardson(va[-2], va[-1], order)
        vb = [getattr(b[n], attr) for n in grids[:3]]
        fam_b = _richardson(vb[-2], vb[-1])
        fam_a_same = _richardson(va[1], va[2])  # the same N as family B
        vd = [getattr(dom[n], attr) for n in grids[:3]]
        dom_change = _richardson(vd[-2], vd[-1]) - fam_a_same
        time_change = getattr(tight, attr) - va[1]
        parts = {
            "extrapolation": abs(best - prev) / abs(best),
            "grid_family": abs(fam_b - fam_a_same) / abs(best),
            "domain": abs(dom_change) / abs(best),
            "time": abs(time_change) / abs(best),
        }
        out[key] = {
            "value": best,
            "uncertainty_rel": sum(parts.values()),
            "uncertainty_parts_rel": parts,
            "order": order,
            "order_coarse": order_coarse,
            "richardson_correction_rel": (best - va[-1]) / best,
            "observed_order_extrapolation": best_observed,
            "family_b_extrapolation": fam_b,
            "values_family_a": dict(zip(map(str, grids), va)),
        }
    out["cpu_s"] = time.process_time() - t0
    return out


def _project_reference() -> dict | None:
    if not PROJECT_JSON.exists():
        return None
    data = json.loads(PROJECT_JSON.read_text(encoding="utf-8"))
    refs = {}
    for name, res in data.get("results", {}).items():
        ref = res.get("ref", {})
        if "F" in ref and "w0" in ref:
            refs[name] = {
                "F": ref["F"],
                "F_uncertainty_rel": ref.get("F_uncertainty"),
                "w0": ref["w0"],
                "w0_uncertainty_rel": ref.get("w0_uncertainty"),
            }
    return refs


def compare(mine: dict, proj: dict | None) -> dict:
    """Relative differences (independent / project - 1) in units of the combined uncertainty."""
    if not proj:
        return {}
    cmp = {}
    for key in ("F", "w0"):
        if proj.get(f"{key}_uncertainty_rel") is None:
            continue
        diff = mine[key]["value"] / proj[key] - 1.0
        comb = math.hypot(mine[key]["uncertainty_rel"], proj[f"{key}_uncertainty_rel"])
        cmp[key] = {
            "project": proj[key],
            "project_uncertainty_rel": proj[f"{key}_uncertainty_rel"],
            "relative_difference": diff,
            "combined_uncertainty_rel": comb,
            "sigmas": diff / comb,
            "agree": abs(diff) <= 2.0 * comb,
        }
    return cmp


def _lines(results: dict, proj: dict | None, wall: float) -> list[str]:
    lines = [
        "# Independent reference for the solver benchmarks",
        "",
        "Written by `benchmarks/independent_reference.py` with the independent solver "
        "`benchmarks/_independent_ehd.py` (P1 Galerkin Reynolds equation, Boussinesq "
        "matrix by Gauss-Legendre / tanh-sinh quadrature of the elliptic kernel, "
        "`solve_ivp` BDF with an analytic Jacobian, the stop located by an event on the "
        "dense output; it imports nothing from `ehd_pipeline`). One process, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}; "
        f"total CPU time {wall:.0f} s.",
        "",
        "Model: water mu = 0.89e-3 Pa s, no slip, half-space (nu = 0.5), a spring, "
        "from rest at Z0 to the stop h(0) = 20 nm; grids `r = c sinh(beta xi)` on "
        f"[0, r_max] with r_max = {R_MAX_FACTOR:g} sqrt(2 R h_stop) and p(r_max) = 0.",
        "",
        "Uncertainty (relative) = |extrapolated(200, 400, 800) - extrapolated(100, 200, "
        "400)| + |grid family B - family A| + |outer radius doubled| + |time tolerance "
        "tightened| (a sum of the absolute changes, not a root-sum-square).",
        "",
    ]
    verdicts = []
    for name, res in results.items():
        lines += [f"## {name}", ""]
        c = res["case"]
        lines += [
            f"R = {c['radius']:g} m, k = {c['stiffness']:g} N/m, v = {c['velocity']:g} m/s, "
            f"E = {c['youngs_modulus']:g} Pa, nu = {c['poisson_ratio']:g}, "
            f"Z0 = {c['start_separation']:g} m, h_stop = {c['stop_gap']:g} m "
            f"(CPU {res['cpu_s']:.0f} s).",
            "",
            "| run | N | core c / sqrt(2Rh) | r_max / sqrt(2Rh) | rtol | method | F [N] | "
            "w0 [m] | steps | CPU [s] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for i, row in enumerate(res["runs"]):
            lines.append(
                f"| {i + 1} | {row['elements']} | {row['core']:g} | {row['rmax_factor']:g} | "
                f"{row['rtol']:g} | {row['method']} | {row['F']:.10e} | {row['w0']:.10e} | "
                f"{row['steps']} | {row['cpu_matrix'] + row['cpu_solve']:.1f} |"
            )
        lines += [
            "",
            "| quantity | value | uncertainty (rel) | observed order (200,400,800) | "
            "order (100,200,400) | Richardson correction (rel) | extrapolation / "
            "family / domain / time (rel) |",
            "|---|---|---|---|---|---|---|",
        ]
        for key, unit in (("F", "N"), ("w0", "m")):
            q = res[key]
            p = q["uncertainty_parts_rel"]
            lines.append(
                f"| {key} | {q['value']:.9e} {unit} | {q['uncertainty_rel']:.1e} | "
                f"{q['order']:.3f} | {q['order_coarse']:.3f} | "
                f"{q['richardson_correction_rel']:.2e} | {p['extrapolation']:.1e} / "
                f"{p['grid_family']:.1e} / {p['domain']:.1e} / {p['time']:.1e} |"
            )
        lines.append("")
        cmp = res.get("comparison", {})
        if cmp:
            lines += [
                "Comparison with the project's reference (`reports/solver_accuracy.json`):",
                "",
                "| quantity | project | project unc. (rel) | independent / project - 1 | "
                "combined unc. (rel) | difference / combined | agree (within 2) |",
                "|---|---|---|---|---|---|---|",
            ]
            for key, q in cmp.items():
                lines.append(
                    f"| {key} | {q['project']:.9e} | {q['project_uncertainty_rel']:.1e} | "
                    f"{q['relative_difference']:+.2e} | {q['combined_uncertainty_rel']:.1e} | "
                    f"{q['sigmas']:+.1f} | {'yes' if q['agree'] else 'NO'} |"
                )
                verdicts.append(
                    f"{name} {key}: {q['relative_difference']:+.1e} = "
                    f"{q['sigmas']:+.1f} combined uncertainties -> "
                    f"{'agree' if q['agree'] else 'DISAGREE'}"
                )
            lines.append("")
        else:
            lines += ["No project reference found for this case.", ""]
    if verdicts:
        first = lines.index("## " + next(iter(results)))
        lines[first:first] = ["## Summary", "", *[f"- {v}" for v in verdicts], ""]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--grids",
        type=int,
        nargs=4,
        default=[100, 200, 400, 800],
        metavar="N",
        help="four element counts, each twice the previous (default 100 200 400 800)",
    )
    args = ap.parse_args(argv)
    grids = tuple(args.grids)
    if any(b != 2 * a for a, b in zip(grids, grids[1:])):
        ap.error("each grid must have twice the elements of the previous one")
    t0 = time.process_time()
    proj = _project_reference()
    results = {}
    for case in (ind.COLLOID, ind.SFA):
        res = study(case, grids)
        res["comparison"] = compare(res, (proj or {}).get(case.name))
        results[case.name] = res
    wall = time.process_time() - t0
    JSON.write_text(
        json.dumps({"results": results, "project_reference": proj, "cpu_s": wall}, indent=1) + "\n",
        encoding="utf-8",
    )
    out = save_report(REPORT, _lines(results, proj, wall))
    print(f"wrote {out} and {JSON}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
