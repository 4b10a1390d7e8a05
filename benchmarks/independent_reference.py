"""Independent converged F and w0 of the two solver benchmarks, compared with the project's reference.

The colloid-probe and SFA approaches of ``benchmarks/solver_accuracy.py`` are solved
by ``benchmarks/_independent_ehd.py`` (a separate implementation of the same model
with different numerics: P1 Galerkin in ``r``, tanh-sinh/Gauss quadrature of the
Boussinesq kernel, ``solve_ivp`` BDF with an analytic Jacobian) on nested ``sinh``
grids. Per case:

* grids N = 100, 200, ..., 1600 elements (family A, core length ``sqrt(2 R h_stop)/2``)
  -> observed orders from successive triples and Richardson extrapolation with the
  theoretical order 2 from the two finest;
* a second grid family (core length ``sqrt(2 R h_stop)``, N = 200, 400, 800);
* the outer radius doubled (the same grid continued outwards; Richardson from
  N = 200, 400 at both radii);
* the time tolerance: BDF rtol 1e-10 against Radau rtol 1e-11 at N = 200;
* closed-form checks of the pieces (disc and Hertz deflections, rigid-wall Taylor
  force with prescribed motion and with a spring).

The uncertainty (relative) is the sum of |extrapolated(800, 1600) -
extrapolated(400, 800)|, the family difference, the domain change and the
time-tolerance change. Results go to ``reports/independent_reference.md`` and
``reports/independent_reference.json``, with the comparison against
``reports/solver_accuracy.json`` (the project's self-referenced values).

Run: ``OMP_NUM_THREADS=1 python benchmarks/independent_reference.py`` (several
minutes of CPU on one core; ``--grids 100 200 400 800`` for about one minute).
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

import numpy as np  # noqa: E402

import _independent_ehd as ind  # noqa: E402
import _provenance  # noqa: E402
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


def study(case: ind.Case, grids=(100, 200, 400, 800, 1600)) -> dict:
    """The convergence study of one case; returns its numbers (relative uncertainties).

    Family A on every grid; family B (twice the core length) on the three grids below
    the finest, compared with family A extrapolated from the same two finest of them;
    the doubled domain on the three coarsest (the domain effect does not depend on the
    resolution at this level); Radau at rtol/10 on the second grid.
    """
    run = _Runner(case)
    t0 = time.process_time()
    a = {n: run.run(n) for n in grids}
    grids_b = grids[-4:-1]
    b = {n: run.run(n, core=1.0) for n in grids_b}
    grids_d = grids[:3]
    dom = {n: run.run(n, rmax=2 * R_MAX_FACTOR) for n in grids_d}
    n_t = grids[1]
    tight = run.run(n_t, rtol=RTOL / 10, method="Radau")
    out = {
        "case": case.__dict__,
        "grids": list(grids),
        "grids_family_b": list(grids_b),
        "grids_domain": list(grids_d),
        "grid_time": n_t,
        "runs": run.runs,
    }
    for key in ("F", "w0"):
        attr = "force" if key == "F" else "w0"
        va = {n: getattr(a[n], attr) for n in grids}
        seq = [va[n] for n in grids]
        orders = [_order(*seq[i : i + 3]) for i in range(len(seq) - 2)]
        best = _richardson(seq[-2], seq[-1])
        prev = _richardson(seq[-3], seq[-2])
        best_observed = _richardson(seq[-2], seq[-1], orders[-1])
        fam_b = _richardson(getattr(b[grids_b[-2]], attr), getattr(b[grids_b[-1]], attr))
        fam_a_same = _richardson(va[grids_b[-2]], va[grids_b[-1]])
        dom_change = _richardson(
            getattr(dom[grids_d[-2]], attr), getattr(dom[grids_d[-1]], attr)
        ) - _richardson(va[grids_d[-2]], va[grids_d[-1]])
        time_change = getattr(tight, attr) - va[n_t]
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
            "orders": orders,
            "order": orders[-1],
            "richardson_correction_rel": (best - seq[-1]) / best,
            "finest": seq[-1],
            "observed_order_extrapolation": best_observed,
            "family_b_extrapolation": fam_b,
            "values_family_a": {str(n): v for n, v in va.items()},
        }
    out["cpu_s"] = time.process_time() - t0
    return out


#: (outer radius in units of sqrt(2 R Z0), rtol) of the project's solver: its reference
#: configuration first (its default r_max = 12 sqrt(2 R Z0), rtol 1e-7)
PROJECT_CONFIGS = ((12, 1e-7), (48, 1e-7), (12, 1e-8), (48, 1e-8))
PROJECT_GRIDS = (200, 400, 800)


def project_sweep(case: ind.Case) -> list[dict]:
    """The project's solver (public API only) at larger outer radii and a tighter rtol.

    Richardson (order 2) from ``PROJECT_GRIDS[-2:]`` as in the project's reference, for
    each of ``PROJECT_CONFIGS``: shows which of the project's settings its reference
    depends on at the level of the differences found. The independent solver does not
    use this.
    """
    from ehd_pipeline.solver import solve
    from ehd_pipeline.solver.scene import Scene

    base = math.sqrt(2.0 * case.radius * case.start_separation)
    rows = []
    for factor, rtol in PROJECT_CONFIGS:
        vals = {}
        t0 = time.process_time()
        for n in PROJECT_GRIDS:
            scene = Scene.from_dict(
                {
                    "probe": {"radius": case.radius},
                    "fluid": {"viscosity": case.viscosity},
                    "wall": {
                        "model": "half_space",
                        "youngs_modulus": case.youngs_modulus,
                        "poisson_ratio": case.poisson_ratio,
                    },
                    "spring": {"stiffness": case.stiffness},
                    "drive": {
                        "start_separation": case.start_separation,
                        "velocity": case.velocity,
                        "stop": {"central_gap": case.stop_gap},
                    },
                    "numerics": {
                        "grid_points": n,
                        "rtol": rtol,
                        "r_max": factor * base,
                        "save_profiles": False,
                    },
                }
            )
            res = solve(scene, error_estimate=False)
            if not res.success:
                raise RuntimeError(f"project solver, {case.name}, N={n}: {res.message}")
            vals[n] = (float(res.F[-1]), float(res.w0[-1]))
        row = {"r_max_factor": factor, "rtol": rtol, "cpu_s": time.process_time() - t0}
        for i, key in enumerate(("F", "w0")):
            seq = [vals[n][i] for n in PROJECT_GRIDS]
            row[key] = _richardson(seq[-2], seq[-1])
            row[f"{key}_order"] = _order(*seq)
        rows.append(row)
        print(f"  project solver {case.name}: r_max {factor} rtol {rtol:g}: {row}", flush=True)
    return rows


def checks() -> list[dict]:
    """The solver's pieces against closed forms (a subset of the tests, with numbers)."""
    from scipy import special
    from scipy.integrate import solve_ivp

    rows = []
    e, nu, a, p0 = 2e6, 0.3, 1.5e-6, 1e4
    r = ind.sinh_grid(60, a, 0.2 * a)
    out = np.array([1.3, 2.0, 5.0]) * a
    w = ind.influence_matrix(r, e, nu, at=np.concatenate([r, out])) @ np.full(r.size, p0)
    pref = 4 * (1 - nu**2) * p0 / (math.pi * e)
    m = (a / out) ** 2
    exact = np.concatenate(
        [
            pref * a * special.ellipe((r / a) ** 2),
            pref * out * (special.ellipe(m) - (1 - m) * special.ellipk(m)),
        ]
    )
    rows.append(
        {
            "check": "uniform disc p0 on r < a (60 elements; inside, rim, outside; "
            "w(0) = 2(1-nu^2) p0 a/E)",
            "max_rel_error": float(np.max(np.abs(w / exact - 1))),
        }
    )
    for n in (40, 160, 640):
        r = ind.sinh_grid(n, a, 10 * a)
        p = p0 * np.sqrt(np.clip(1 - (r / a) ** 2, 0, None))
        w = ind.influence_matrix(r, e, nu) @ p
        ex = (1 - nu**2) * math.pi * p0 * (2 * a**2 - r**2) / (4 * a * e)
        rows.append(
            {
                "check": f"Hertz pressure, P1 interpolant on {n} elements (r <= a)",
                "max_rel_error": float(np.max(np.abs(w / ex - 1))),
            }
        )
    rigid = dict(
        radius=5e-6,
        viscosity=0.89e-3,
        youngs_modulus=1e12,
        poisson_ratio=0.5,
        velocity=1e-3,
        start_separation=400e-9,
        stop_gap=20e-9,
    )
    for k in (math.inf, 1.0):
        case = ind.Case("rigid", stiffness=k, **rigid)
        drag = 6 * math.pi * case.viscosity * case.radius**2
        if math.isinf(k):
            ref_force = None
        else:

            def dd(t, d):
                return -k * (d - case.start_separation + case.velocity * t) * d / drag

            def hit(t, d):
                return d[0] - case.stop_gap

            hit.terminal = True
            sol = solve_ivp(
                dd,
                (0, 1),
                [case.start_separation],
                method="Radau",
                rtol=1e-12,
                atol=1e-20,
                events=hit,
            )
            ref_force = k * (
                case.stop_gap - case.start_separation + case.velocity * sol.t_events[0][0]
            )
        errs = []
        for n in (100, 200, 400):
            res = ind.solve(
                case, n, 1e4 * case.contact_length, r_core=0.5 * case.contact_length, rtol=1e-8
            )
            ref = drag * case.velocity / res.separation if ref_force is None else ref_force
            errs.append(res.force / ref - 1)
        label = (
            "prescribed D = Z0 - v t: F = 6 pi mu R^2 v / D"
            if ref_force is None
            else "spring k = 1 N/m: Taylor ODE for D solved apart"
        )
        rows.append(
            {
                "check": f"rigid wall (E = 1e12 Pa), {label}; N = 100, 200, 400 -> "
                "Richardson(200, 400)",
                "errors": errs,
                "max_rel_error": abs(_richardson(errs[1], errs[2])),
                "order": _order(*errs),
            }
        )
    return rows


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
                "domain_check_rel": ref.get("domain_check"),  # [F, w0]: r_max doubled
            }
    return refs


def compare(mine: dict, proj: dict | None) -> dict:
    """Relative differences (independent / project - 1) in units of the combined uncertainty.

    Also the finest independent grid *without* extrapolation against the project's
    value (what a fine-grid value of a second-order scheme taken as converged shows).
    """
    if not proj:
        return {}
    cmp = {}
    for key in ("F", "w0"):
        if proj.get(f"{key}_uncertainty_rel") is None:
            continue
        diff = mine[key]["value"] / proj[key] - 1.0
        comb = math.hypot(mine[key]["uncertainty_rel"], proj[f"{key}_uncertainty_rel"])
        dom = proj.get("domain_check_rel") or [None, None]
        cmp[key] = {
            "project": proj[key],
            "project_domain_change_rel": dom[0 if key == "F" else 1],
            "project_uncertainty_rel": proj[f"{key}_uncertainty_rel"],
            "relative_difference": diff,
            "combined_uncertainty_rel": comb,
            "sigmas": diff / comb,
            "agree": abs(diff) <= 2.0 * comb,
            "finest_unextrapolated_relative_difference": mine[key]["finest"] / proj[key] - 1.0,
            "unextrapolated_relative_difference": {
                n: v / proj[key] - 1.0 for n, v in mine[key]["values_family_a"].items()
            },
        }
    return cmp


def _lines(results: dict, proj: dict | None, check_rows: list[dict], wall: float) -> list[str]:
    any_res = next(iter(results.values()))
    grids = any_res["grids"]
    lines = [
        "# Independent reference for the solver benchmarks",
        "",
        "Written by `benchmarks/independent_reference.py` with the independent solver "
        "`benchmarks/_independent_ehd.py` (P1 Galerkin Reynolds equation, Boussinesq "
        "matrix by Gauss-Legendre / tanh-sinh quadrature of the elliptic kernel, "
        "`solve_ivp` BDF with an analytic Jacobian, the stop located by an event on the "
        "dense output; it imports nothing from `ehd_pipeline` and was written without "
        "reading the project's solver). One process, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}; "
        f"total CPU time {wall:.0f} s.",
        "",
        "Model: water mu = 0.89e-3 Pa s, no slip, half-space (nu = 0.5), a spring, "
        "from rest at Z0 to the stop h(0) = 20 nm; grids `r = c sinh(beta xi)` on "
        f"[0, r_max] with r_max = {R_MAX_FACTOR:g} sqrt(2 R h_stop) and p(r_max) = 0 "
        "(family A: c = sqrt(2 R h_stop)/2; family B: c = sqrt(2 R h_stop)). "
        f"Time: BDF, rtol {RTOL:g}, atol 1e-3 rtol x the Taylor pressure scale.",
        "",
        f"Value = Richardson extrapolation (order 2) of family A from N = {grids[-2]}, "
        f"{grids[-1]}. Uncertainty (relative) = |that - extrapolation from N = "
        f"{grids[-3]}, {grids[-2]}| + |family B - family A (N = "
        f"{any_res['grids_family_b'][-2]}, {any_res['grids_family_b'][-1]})| + "
        f"|outer radius doubled (same inner grid, N = {any_res['grids_domain'][-2]}, "
        f"{any_res['grids_domain'][-1]})| + |Radau rtol {RTOL / 10:g} - BDF rtol {RTOL:g} "
        f"(N = {any_res['grid_time']})|: a sum of absolute changes, not a root-sum-square.",
        "",
    ]
    verdicts = []
    body = []
    for name, res in results.items():
        body += [f"## {name}", ""]
        c = res["case"]
        body += [
            f"R = {c['radius']:g} m, k = {c['stiffness']:g} N/m, v = {c['velocity']:g} m/s, "
            f"E = {c['youngs_modulus']:g} Pa, nu = {c['poisson_ratio']:g}, "
            f"Z0 = {c['start_separation']:g} m, h_stop = {c['stop_gap']:g} m "
            f"(CPU {res['cpu_s']:.0f} s).",
            "",
            "| run | elements | core c / sqrt(2Rh) | r_max / sqrt(2Rh) | rtol | method | "
            "F [N] | w0 [m] | steps | CPU [s] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for i, row in enumerate(res["runs"]):
            body.append(
                f"| {i + 1} | {row['elements']} | {row['core']:g} | {row['rmax_factor']:g} | "
                f"{row['rtol']:g} | {row['method']} | {row['F']:.10e} | {row['w0']:.10e} | "
                f"{row['steps']} | {row['cpu_matrix'] + row['cpu_solve']:.1f} |"
            )
        body += [
            "",
            "| quantity | value | uncertainty (rel) | observed orders (successive grid "
            "triples of family A) | Richardson correction (rel) | extrapolation / family / "
            "domain / time (rel) |",
            "|---|---|---|---|---|---|",
        ]
        for key, unit in (("F", "N"), ("w0", "m")):
            q = res[key]
            p = q["uncertainty_parts_rel"]
            body.append(
                f"| {key} | {q['value']:.9e} {unit} | {q['uncertainty_rel']:.1e} | "
                f"{', '.join(f'{o:.3f}' for o in q['orders'])} | "
                f"{q['richardson_correction_rel']:.2e} | {p['extrapolation']:.1e} / "
                f"{p['grid_family']:.1e} / {p['domain']:.1e} / {p['time']:.1e} |"
            )
        body.append("")
        cmp = res.get("comparison", {})
        if cmp:
            body += [
                "Comparison with the project's reference (`reports/solver_accuracy.json`):",
                "",
                "| quantity | project | project unc. (rel) | independent / project - 1 | "
                "combined unc. (rel) | difference / combined | agree (within 2) | "
                f"finest grid N = {grids[-1]} unextrapolated / project - 1 |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for key, q in cmp.items():
                body.append(
                    f"| {key} | {q['project']:.9e} | {q['project_uncertainty_rel']:.1e} | "
                    f"{q['relative_difference']:+.2e} | {q['combined_uncertainty_rel']:.1e} | "
                    f"{q['sigmas']:+.1f} | {'yes' if q['agree'] else 'NO'} | "
                    f"{q['finest_unextrapolated_relative_difference']:+.2e} |"
                )
                verdicts.append(
                    f"{name} {key}: independent {res[key]['value']:.8e} +- "
                    f"{res[key]['uncertainty_rel']:.1e} (rel), project {q['project']:.8e} "
                    f"+- {q['project_uncertainty_rel']:.1e}: difference "
                    f"{q['relative_difference']:+.1e} = {q['sigmas']:+.1f} combined "
                    f"uncertainties -> {'agree' if q['agree'] else 'DISAGREE'}"
                )
            body.append("")
        else:
            body += ["No project reference found for this case.", ""]
        sweep = res.get("project_sweep")
        if sweep:
            body += [
                "The project's solver (public API, `ehd_pipeline.solver.solve`) extrapolated "
                f"as its reference is (Richardson from N = {PROJECT_GRIDS[-2]}, "
                f"{PROJECT_GRIDS[-1]}), at its default outer radius 12 sqrt(2 R Z0) and "
                "larger, and at its reference rtol 1e-7 and tighter; the difference to the "
                "independent value in units of the independent uncertainty:",
                "",
                "| r_max / sqrt(2 R Z0) | rtol | F [N] | project / independent - 1 | "
                "/ indep. unc. | w0 [m] | project / independent - 1 | / indep. unc. | "
                "order (F) | CPU [s] |",
                "|---|---|---|---|---|---|---|---|---|---|",
            ]
            for row in sweep:
                cells = []
                for key in ("F", "w0"):
                    d = row[key] / res[key]["value"] - 1.0
                    cells += [
                        f"{row[key]:.9e}",
                        f"{d:+.2e}",
                        f"{d / res[key]['uncertainty_rel']:+.1f}",
                    ]
                body.append(
                    f"| {row['r_max_factor']:g} | {row['rtol']:g} | {' | '.join(cells)} | "
                    f"{row['F_order']:.3f} | {row['cpu_s']:.0f} |"
                )
            body.append("")
    lines += ["## Summary", ""]
    lines += [f"- {v}" for v in verdicts] or ["- no project reference to compare with"]
    lines += [
        "",
        *_findings(results),
        "",
        "## Checks of the independent solver against closed forms",
        "",
    ]
    lines += ["| check | max relative error | observed order |", "|---|---|---|"]
    for row in check_rows:
        order = f"{row['order']:.2f}" if "order" in row else ""
        lines.append(f"| {row['check']} | {row['max_rel_error']:.1e} | {order} |")
    lines += [
        "",
        "The same checks (coarser, fast) are the tests "
        "`tests/solver/test_independent_reference.py`.",
        "",
    ]
    return lines + body


def _findings(results: dict) -> list[str]:
    """What the comparison says, in words, from this run's numbers."""
    out = ["## Findings", ""]
    cmps = {name: res.get("comparison", {}) for name, res in results.items()}
    if not any(cmps.values()):
        return out + ["- No project reference was found: nothing compared."]
    agree = all(q["agree"] for c in cmps.values() for q in c.values())
    out.append(
        "- The independent converged values "
        + ("agree" if agree else "do NOT all agree")
        + " with the project's reference within 2 combined uncertainties (table above)."
    )
    for name, cmp in cmps.items():
        if not cmp:
            continue
        mine = results[name]
        worst = max(
            cmp,
            key=lambda k: abs(cmp[k]["relative_difference"]) / mine[k]["uncertainty_rel"],
        )
        q = cmp[worst]
        ratio = abs(q["relative_difference"]) / mine[worst]["uncertainty_rel"]
        text = (
            f"- {name}: the largest difference is {worst} "
            f"{q['relative_difference']:+.1e}, {ratio:.1f} x the independent uncertainty "
            f"({mine[worst]['uncertainty_rel']:.1e}) and "
            f"{abs(q['relative_difference']) / q['project_uncertainty_rel']:.2f} x the "
            f"project's stated one ({q['project_uncertainty_rel']:.1e})"
        )
        if ratio > 2.0 and abs(q["relative_difference"]) <= 2 * q["project_uncertainty_rel"]:
            dom = q.get("project_domain_change_rel")
            similar = dom is not None and 1 / 3 <= abs(q["relative_difference"] / dom) <= 3
            doms = (
                ", ".join(
                    f"{k} {cmp[k]['project_domain_change_rel']:.1e}"
                    for k in cmp
                    if cmp[k].get("project_domain_change_rel") is not None
                )
                if similar
                else ""
            )
            text += (
                ": within the project's stated uncertainty, which is the larger of the two "
                "(the project's value is the less precise one, not in conflict)"
                + (
                    f"; the project's own doubling of its outer radius changes {doms} "
                    "(reports/solver_accuracy.md), the same size as these differences, "
                    "so its finite domain is a plausible source (tested with the "
                    "project's solver in the next points)"
                    if doms
                    else ""
                )
            )
        out.append(text + ".")
    for name, res in results.items():
        sweep = res.get("project_sweep")
        if not sweep:
            continue
        first, last = sweep[0], sweep[-1]
        parts = []
        for key in ("F", "w0"):
            d0 = first[key] / res[key]["value"] - 1.0
            d1 = last[key] / res[key]["value"] - 1.0
            parts.append(
                f"{key} {d0:+.1e} -> {d1:+.1e} ({abs(d1) / res[key]['uncertainty_rel']:.1f} x "
                "the independent uncertainty)"
            )
        shrinks = all(
            abs(last[k] / res[k]["value"] - 1) < abs(first[k] / res[k]["value"] - 1) / 3
            for k in ("F", "w0")
        )
        out.append(
            f"- {name}, the project's solver from its reference settings (r_max "
            f"{first['r_max_factor']:g} sqrt(2 R Z0), rtol {first['rtol']:g}) to r_max "
            f"{last['r_max_factor']:g} sqrt(2 R Z0), rtol {last['rtol']:g}: difference to "
            f"the independent value {'; '.join(parts)}"
            + (
                ": the difference comes from the project's outer radius and time "
                "tolerance, not from a discrepancy in the model or the spatial scheme."
                if shrinks
                else ": at the reference settings the difference was already small, and "
                "the table of the project's solver below shows the separate effects of its "
                "outer radius and rtol (they partly cancel there)."
            )
        )
    colloid = cmps.get(ind.COLLOID.name, {}).get("F")
    if colloid:
        rows = ", ".join(
            f"N = {n}: {d:+.2e}" for n, d in colloid["unextrapolated_relative_difference"].items()
        )
        out.append(
            "- The audit's '1.4e-4 above an independent converged value' (colloid-probe F) "
            "is not reproduced by the extrapolated independent value. The independent "
            "solver's UNextrapolated family-A values lie below the project's reference by "
            f"{rows} (second-order convergence from below): a fine-grid value of a "
            "second-order scheme taken as converged without extrapolation shows a "
            "difference of the audit's size at several hundred elements. This is a "
            "possible explanation of the audit's number, not a demonstrated one (its "
            "method is unknown)."
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--grids",
        type=int,
        nargs="+",
        default=[100, 200, 400, 800, 1600],
        metavar="N",
        help="at least four element counts, each twice the previous (default 100 200 400 800 1600)",
    )
    ap.add_argument(
        "--no-project-solver",
        action="store_true",
        help="skip the runs of the project's solver at larger r_max / tighter rtol",
    )
    ap.add_argument(
        "--compare-only",
        action="store_true",
        help="reuse reports/independent_reference.json (no solving) and redo only the "
        "comparison with the current reports/solver_accuracy.json",
    )
    args = ap.parse_args(argv)
    if args.compare_only:
        return _compare_only()
    grids = tuple(args.grids)
    if len(grids) < 4 or any(b != 2 * a for a, b in zip(grids, grids[1:])):
        ap.error("give at least four grids, each with twice the elements of the previous")
    t0 = time.process_time()
    proj = _project_reference()
    check_rows = checks()
    results = {}
    for case in (ind.COLLOID, ind.SFA):
        res = study(case, grids)
        res["comparison"] = compare(res, (proj or {}).get(case.name))
        if not args.no_project_solver:
            res["project_sweep"] = project_sweep(case)
        results[case.name] = res
    wall = time.process_time() - t0
    JSON.write_text(
        json.dumps(
            {
                "results": results,
                "checks": check_rows,
                "project_reference": proj,
                "cpu_s": wall,
                "run": {
                    "commit": _provenance.commit(),
                    "command": _provenance.command(),
                    "machine": _provenance.machine(),
                    "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                },
            },
            indent=1,
        )
        + "\n",
        encoding="utf-8",
    )
    out = save_report(REPORT, _lines(results, proj, check_rows, wall))
    print(f"wrote {out} and {JSON}")
    return 0


def _compare_only() -> int:
    data = json.loads(JSON.read_text(encoding="utf-8"))
    proj = _project_reference()
    results = data["results"]
    for res in results.values():
        res["comparison"] = compare(res, (proj or {}).get(res["case"]["name"]))
    data["project_reference"] = proj
    JSON.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    lines = _lines(results, proj, data["checks"], data["cpu_s"])
    run = data.get("run", {})
    lines.insert(
        2,
        "(Comparison redone with `--compare-only` against the current "
        "`reports/solver_accuracy.json`; the independent numbers are those of the run "
        f"`{run.get('command', '?')}` at commit `{run.get('commit', '?')}`, "
        f"{run.get('date', '?')}, on {run.get('machine', '?')}.)",
    )
    lines.insert(3, "")
    out = save_report(REPORT, lines)
    print(f"wrote {out} and {JSON}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
