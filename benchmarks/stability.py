"""Stability of the EHD solver on stiff and extreme scenes (writes reports/stability.md).

Run:  python benchmarks/stability.py

A matrix of scenes: Young's modulus 1 kPa - 100 GPa, drive velocity 1 nm/s - 10 mm/s, sphere
radius 1 um - 2 cm, bonded layers 10 nm - 1 mm thick with nu = 0 - 0.5, Kelvin-Voigt retardation
times 1e-6 - 1e3 s, central gaps down to 1 nm, strong van der Waals attraction (jump-in),
double-layer repulsion, retraction (negative pressures), slip, table drives, prescribed motion.

Every case must either succeed with the conservation checks holding
(:func:`ehd_pipeline.solver.checks.conservation`: volume balance <= 0.1 rtol, F = k (D - Z) and
the force quadrature to 1e-9, all values finite, all gaps positive), or stop with a status and
a message that say why (``contact``, ``instability``, ``max_steps``), still with finite values
and positive gaps. Each case also states what is expected physically ("success" or "stop"); a
mismatch, a ``failure`` status or a violated check is flagged in the report.
"""

from __future__ import annotations

import copy
import os
import platform
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import numpy as np

from ehd_pipeline.solver import solve
from ehd_pipeline.solver.checks import conservation

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "reports" / "stability.md"

MU = 0.89e-3  # water, 25 C [Pa s]


@dataclass
class Case:
    name: str
    group: str
    scene: dict
    expect: str  # "success" or "stop"
    why: str = ""
    grid_check: bool = False  # also run at 4x the grid points: how converged is w0?


def colloid(**over):
    """Colloid-probe base: R = 5 um, k = 1 N/m, 1 mm/s, half-space 1 MPa, 400 -> 20 nm."""
    sc = {
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": MU},
        "wall": {"model": "half_space", "youngs_modulus": 1e6, "poisson_ratio": 0.5},
        "spring": {"stiffness": 1.0},
        "drive": {"start_separation": 400e-9, "velocity": 1e-3, "stop": {"central_gap": 20e-9}},
        "numerics": {"grid_points": 80, "rtol": 1e-4, "max_steps": 20000},
    }
    for key, value in over.items():
        node = sc
        parts = key.split("__")
        for p in parts[:-1]:
            node = node[p]
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = copy.deepcopy(value)
    return sc


def half(E, nu=0.5, **kw):
    return {"model": "half_space", "youngs_modulus": E, "poisson_ratio": nu, **kw}


def layer(E, nu, H, **kw):
    return {"model": "layer", "youngs_modulus": E, "poisson_ratio": nu, "thickness": H, **kw}


def sfa(**over):
    base = dict(
        probe={"radius": 2e-2},
        spring={"stiffness": 100.0},
        wall=half(5e6),
        drive={"start_separation": 1e-6, "velocity": 1e-7, "stop": {"central_gap": 20e-9}},
    )
    base.update(over)
    return colloid(**base)


def cases():
    C = []
    add = C.append
    # -- Young's modulus (half-space, nu = 0.5) ----------------------------------------
    add(
        Case(
            "E = 1 kPa, 1 mm/s",
            "modulus",
            colloid(wall=half(1e3)),
            "stop",
            "the wall wraps around the sphere: the rim closes before h0 = 20 nm",
        )
    )
    add(
        Case(
            "E = 10 kPa, 1 um/s",
            "modulus",
            colloid(wall=half(1e4), drive__velocity=1e-6),
            "success",
        )
    )
    add(Case("E = 1 MPa, 1 mm/s", "modulus", colloid(), "success"))
    add(Case("E = 1 GPa, 1 mm/s", "modulus", colloid(wall=half(1e9)), "success"))
    add(
        Case(
            "E = 100 GPa, 1 mm/s",
            "modulus",
            colloid(wall=half(1e11)),
            "success",
            "nearly rigid: the stiffest (w ~ 1e-14 m) elastic case",
        )
    )
    add(
        Case(
            "E = 100 GPa, 10 mm/s, to 1 nm",
            "modulus",
            colloid(wall=half(1e11), drive__velocity=1e-2, drive__stop={"central_gap": 1e-9}),
            "success",
        )
    )
    # -- drive velocity -------------------------------------------------------------------
    add(
        Case(
            "v = 1 nm/s",
            "velocity",
            colloid(drive__velocity=1e-9),
            "success",
            "a 380 s approach with negligible deformation",
        )
    )
    add(Case("v = 1 um/s", "velocity", colloid(drive__velocity=1e-6), "success"))
    add(
        Case(
            "v = 10 mm/s",
            "velocity",
            colloid(drive__velocity=1e-2),
            "success",
            "w0/h0 ~ 4: a strong dimple",
        )
    )
    add(
        Case(
            "v = 10 mm/s, E = 100 kPa",
            "velocity",
            colloid(drive__velocity=1e-2, wall=half(1e5)),
            "stop",
            "very soft and fast: the dimple rim touches before h0 = 20 nm",
        )
    )
    # -- radius ----------------------------------------------------------------------------
    add(
        Case(
            "R = 1 um, k = 0.1 N/m",
            "radius",
            colloid(
                probe={"radius": 1e-6}, spring={"stiffness": 0.1}, drive__start_separation=200e-9
            ),
            "success",
        )
    )
    add(
        Case(
            "R = 100 um", "radius", colloid(probe={"radius": 1e-4}, drive__velocity=1e-4), "success"
        )
    )
    add(Case("R = 2 cm SFA, E = 5 MPa, 100 nm/s", "radius", sfa(), "success"))
    add(
        Case(
            "R = 2 cm SFA, rigid, to 1 nm",
            "radius",
            sfa(
                wall={"model": "rigid"},
                drive={"start_separation": 1e-6, "velocity": 1e-8, "stop": {"central_gap": 1e-9}},
            ),
            "success",
        )
    )
    # -- layers ------------------------------------------------------------------------------
    add(
        Case(
            "layer H = 10 nm, nu = 0.5",
            "layer",
            colloid(wall=layer(1e6, 0.5, 10e-9)),
            "success",
            "thin incompressible layer: nearly rigid",
        )
    )
    add(
        Case(
            "layer H = 10 nm, nu = 0, E = 10 kPa",
            "layer",
            colloid(wall=layer(1e4, 0.0, 10e-9)),
            "success",
            "thin compressible (Winkler)",
        )
    )
    add(
        Case(
            "layer H = 100 nm, nu = 0.3", "layer", colloid(wall=layer(1e6, 0.3, 100e-9)), "success"
        )
    )
    add(Case("layer H = 1 um, nu = 0.5", "layer", colloid(wall=layer(1e6, 0.5, 1e-6)), "success"))
    add(
        Case(
            "layer H = 10 um, nu = 0.25", "layer", colloid(wall=layer(1e6, 0.25, 10e-6)), "success"
        )
    )
    add(
        Case(
            "layer H = 1 mm, nu = 0.5",
            "layer",
            colloid(wall=layer(1e6, 0.5, 1e-3)),
            "success",
            "thick layer = half-space",
        )
    )
    add(
        Case(
            "SFA layer H = 5 um, nu = 0.49, turn at 20 nm",
            "layer",
            sfa(
                wall=layer(5e6, 0.49, 5e-6),
                drive={
                    "start_separation": 1e-6,
                    "velocity": 1e-7,
                    "turn": {"central_gap": 20e-9},
                    "stop": {"separation": 1e-6},
                },
            ),
            "success",
        )
    )
    add(Case("SFA layer H = 1 mm, nu = 0.5", "layer", sfa(wall=layer(5e6, 0.5, 1e-3)), "success"))
    add(
        Case(
            "SFA layer H = 100 nm, nu = 0.5",
            "layer",
            sfa(wall=layer(5e6, 0.5, 100e-9)),
            "success",
            "a thin incompressible layer 70x thinner than the inner grid spacing "
            "sqrt(2 R D_min)/4 = 7 um: stable and conservative, but w0 is not grid-converged "
            "(see the grid check below)",
            grid_check=True,
        )
    )
    add(
        Case(
            "colloid layer H = 20 nm, nu = 0.5, E = 300 Pa",
            "layer",
            colloid(wall=layer(300.0, 0.5, 20e-9), drive__velocity=1e-4),
            "success",
            "thin incompressible layer at the colloid scale (H / inner grid spacing = 0.18): "
            "see the grid check below",
            grid_check=True,
        )
    )
    # -- Poisson ratio (half-space) ----------------------------------------------------------
    for nu in (0.0, 0.25, 0.49):
        add(Case(f"half-space nu = {nu}", "poisson", colloid(wall=half(1e6, nu)), "success"))
    # -- Kelvin-Voigt ----------------------------------------------------------------------
    for tau in (1e-6, 1e-3, 1.0, 1e3):
        add(
            Case(
                f"Kelvin-Voigt tau = {tau:g} s",
                "viscoelastic",
                colloid(wall=half(1e6, retardation_time=tau)),
                "success",
            )
        )
    add(
        Case(
            "Kelvin-Voigt layer 1 um, tau = 1e-4 s, retract",
            "viscoelastic",
            colloid(
                wall=layer(1e6, 0.5, 1e-6, retardation_time=1e-4),
                drive={
                    "start_separation": 400e-9,
                    "velocity": 1e-3,
                    "turn": {"central_gap": 20e-9},
                    "stop": {"separation": 400e-9},
                },
            ),
            "success",
        )
    )
    # -- small gaps ----------------------------------------------------------------------------
    add(
        Case(
            "rigid, prescribed, to 1 nm",
            "small gap",
            colloid(
                wall={"model": "rigid"},
                spring=None,
                drive__velocity=1e-6,
                drive__stop={"central_gap": 1e-9},
            ),
            "success",
        )
    )
    add(
        Case(
            "E = 100 MPa, to 1 nm",
            "small gap",
            colloid(wall=half(1e8), drive__velocity=1e-5, drive__stop={"central_gap": 1e-9}),
            "success",
        )
    )
    add(
        Case(
            "E = 1 MPa, 1 mm/s, to 1 nm",
            "small gap",
            colloid(drive__stop={"central_gap": 1e-9}),
            "stop",
            "a dimple forms: the rim (minimum gap) closes before the centre reaches 1 nm",
        )
    )
    add(
        Case(
            "E = 1 MPa, 1 um/s, to 1 nm (minimum gap)",
            "small gap",
            colloid(drive__velocity=1e-6, drive__stop={"minimum_gap": 1e-9}),
            "success",
        )
    )
    # -- surface forces --------------------------------------------------------------------------
    add(
        Case(
            "vdW A = 1e-19 J, E = 1 MPa, prescribed 1 um/s",
            "surface forces",
            colloid(
                spring=None,
                drive__velocity=1e-6,
                drive__stop={"central_gap": 0.05e-9},
                surface_forces={"hamaker": 1e-19},
            ),
            "stop",
            "prescribed motion, but the elastic wall itself jumps toward the sphere",
        )
    )
    add(
        Case(
            "vdW A = 1e-19 J, rigid, prescribed 1 um/s, to 0.5 nm",
            "surface forces",
            colloid(
                wall={"model": "rigid"},
                spring=None,
                drive__velocity=1e-6,
                drive__stop={"central_gap": 0.5e-9},
                surface_forces={"hamaker": 1e-19},
            ),
            "success",
            "a prescribed motion against a rigid wall cannot jump: the attraction only "
            "changes the force",
        )
    )
    add(
        Case(
            "vdW A = 1e-19 J, k = 0.01 N/m, 100 nm/s, rigid",
            "surface forces",
            colloid(
                wall={"model": "rigid"},
                spring={"stiffness": 0.01},
                drive__velocity=1e-7,
                drive__start_separation=50e-9,
                drive__stop={"central_gap": 0.05e-9},
                surface_forces={"hamaker": 1e-19},
            ),
            "stop",
            "spring jump-in when dF/dD = A R/3 D^3 exceeds k (below ~25 nm), viscously "
            "limited; the stop (0.05 nm) lies below numerics.contact_gap = 0.1 nm, so the "
            "jump must end the run",
        )
    )
    add(
        Case(
            "vdW A = 1e-19 J, E = 10 kPa, k = 1 N/m, 1 um/s",
            "surface forces",
            colloid(
                wall=half(1e4),
                drive__velocity=1e-6,
                drive__start_separation=100e-9,
                drive__stop={"central_gap": 0.05e-9},
                surface_forces={"hamaker": 1e-19},
            ),
            "stop",
            "the soft wall is pulled toward the sphere (w0 < 0) and jumps into contact",
        )
    )
    add(
        Case(
            "vdW A = 1e-20 J, E = 1 GPa, k = 1 N/m, 1 um/s",
            "surface forces",
            colloid(
                wall=half(1e9),
                drive__velocity=1e-6,
                drive__start_separation=100e-9,
                drive__stop={"central_gap": 0.05e-9},
                surface_forces={"hamaker": 1e-20},
            ),
            "stop",
            "stiff spring and wall: a late jump-in (dF/dD > k below ~2.5 nm)",
        )
    )
    add(
        Case(
            "EDL -50 mV, 10 nm, + vdW 1e-20 J, to 1 nm",
            "surface forces",
            colloid(
                drive__velocity=1e-5,
                drive__stop={"central_gap": 1e-9},
                surface_forces={
                    "hamaker": 1e-20,
                    "debye_length": 10e-9,
                    "potentials": [-0.05, -0.05],
                },
            ),
            "success",
            "repulsive double layer (constant potential) dominates down to 1 nm",
        )
    )
    add(
        Case(
            "EDL constant charge, 1 nm Debye length, to 2 nm",
            "surface forces",
            colloid(
                drive__velocity=1e-5,
                drive__stop={"central_gap": 2e-9},
                surface_forces={
                    "debye_length": 1e-9,
                    "charges": [-0.01, -0.01],
                    "model": "constant_charge",
                },
            ),
            "success",
        )
    )
    # -- retraction (negative pressures) -----------------------------------------------------------
    add(
        Case(
            "retract from 20 nm, rigid, 1 mm/s",
            "retraction",
            colloid(
                wall={"model": "rigid"},
                drive={
                    "start_separation": 20e-9,
                    "velocity": -1e-3,
                    "stop": {"separation": 400e-9},
                },
            ),
            "success",
            "negative pressure (suction), no cavitation model",
        )
    )
    add(
        Case(
            "retract from 20 nm, E = 1 MPa, 1 mm/s",
            "retraction",
            colloid(
                drive={"start_separation": 20e-9, "velocity": -1e-3, "stop": {"separation": 400e-9}}
            ),
            "success",
        )
    )
    add(
        Case(
            "approach-retract E = 100 kPa, 100 um/s",
            "retraction",
            colloid(
                wall=half(1e5),
                drive={
                    "start_separation": 400e-9,
                    "velocity": 1e-4,
                    "turn": {"central_gap": 20e-9},
                    "stop": {"separation": 400e-9},
                },
            ),
            "success",
        )
    )
    add(
        Case(
            "SFA retract from 20 nm, E = 5 MPa",
            "retraction",
            sfa(drive={"start_separation": 20e-9, "velocity": -1e-7, "stop": {"separation": 1e-6}}),
            "success",
        )
    )
    # -- slip, drives ---------------------------------------------------------------------
    add(
        Case(
            "slip b = 10 nm, both walls",
            "slip",
            colloid(fluid={"viscosity": MU, "slip_length": 10e-9}),
            "success",
        )
    )
    add(
        Case(
            "slip b = 100 nm, one wall, to 5 nm",
            "slip",
            colloid(
                fluid={"viscosity": MU, "slip_length": 100e-9, "slip": "one"},
                drive__stop={"central_gap": 5e-9},
            ),
            "success",
        )
    )
    add(
        Case(
            "slip b = 100 nm, one wall, to 2 nm",
            "slip",
            colloid(
                fluid={"viscosity": MU, "slip_length": 100e-9, "slip": "one"},
                drive__stop={"central_gap": 2e-9},
            ),
            "stop",
            "as without slip (E = 1 MPa, 1 mm/s, to 1 nm), the rim of the dimple closes "
            "first (here at h0 = 2.2 nm)",
        )
    )
    add(
        Case(
            "table drive: approach, dwell, retract",
            "drive",
            colloid(
                drive={
                    "table": {
                        "time": [0, 3.8e-4, 1.0e-3, 1.4e-3],
                        "position": [400e-9, 20e-9, 20e-9, 420e-9],
                    }
                }
            ),
            "success",
            "the dwell at constant Z lets the film drain and the wall relax",
        )
    )
    add(Case("prescribed motion, E = 1 MPa, 1 mm/s", "drive", colloid(spring=None), "success"))
    add(
        Case(
            "stop at F = 10 nN, E = 1 MPa", "drive", colloid(drive__stop={"force": 1e-8}), "success"
        )
    )
    add(
        Case(
            "max_steps = 20 cap",
            "drive",
            colloid(numerics={"grid_points": 80, "rtol": 1e-4, "max_steps": 20}),
            "stop",
            "the step cap ends the run honestly",
        )
    )
    return C


def run_case(case):
    t0 = time.perf_counter()
    res = solve(case.scene)
    wall = time.perf_counter() - t0
    cons = conservation(res)
    rtol = res.scene.numerics.rtol
    vol_tol = 0.1 * rtol
    holds = cons.holds(vol_tol)
    honest_stop = (
        res.status in ("contact", "instability", "max_steps")
        and bool(res.message)
        and cons.finite
        and cons.positive_gap
    )
    if res.success:
        verdict = "ok" if holds else "CHECK VIOLATED"
    else:
        verdict = "ok (honest stop)" if honest_stop else f"FLAG: {res.status}"
    outcome = "success" if res.success else "stop"
    if verdict.startswith("ok") and outcome != case.expect:
        verdict = f"UNEXPECTED {outcome}"
    f = res.final
    grid = None
    if case.grid_check and res.success:
        fine = copy.deepcopy(case.scene)
        fine["numerics"]["grid_points"] *= 4
        rf = solve(fine)
        if rf.success:
            grid = (
                res.scene.numerics.grid_points,
                rf.scene.numerics.grid_points,
                res.w0[-1] / rf.w0[-1] - 1,
                res.F[-1] / rf.F[-1] - 1,
            )
    return {
        "case": case,
        "res": res,
        "wall": wall,
        "cons": cons,
        "verdict": verdict,
        "grid": grid,
        "p_min": float(np.min(res.p_min)),
        "F": f["force"],
        "h0": f["central_gap"],
        "hmin": f["minimum_gap"],
        "load": os.getloadavg()[0],
    }


def esc(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def write_report(rows, load_start, load_end, elapsed):
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    n = len(rows)
    succ = [r for r in rows if r["res"].success]
    stops = {}
    for r in rows:
        if not r["res"].success:
            stops[r["res"].status] = stops.get(r["res"].status, 0) + 1
    flagged = [r for r in rows if not r["verdict"].startswith("ok")]
    L = [
        "# Solver stability on stiff and extreme scenes\n",
        f"Written by `benchmarks/stability.py` ({now}, Python {platform.python_version()}, "
        f"numpy {np.__version__}; {elapsed:.0f} s in all). Load average (1 min) "
        f"{load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end (2 shared cores: "
        "wall times are upper bounds and include the influence-matrix build of a new grid).\n",
        f"**{n} cases: {len(succ)} succeed with the conservation checks holding, "
        + ", ".join(f"{v} stop with status `{k}`" for k, v in sorted(stops.items()))
        + f"; {len(flagged)} flagged"
        + (
            " (" + "; ".join(f"{r['case'].name}: {r['verdict']}" for r in flagged) + ")"
            if flagged
            else ""
        )
        + ".**\n",
        "Checks (`ehd_pipeline.solver.checks.conservation`, from the saved states): *volume* "
        "= max over steps of |BDF rate of the fluid volume - outflow at r_max| / max outflow, "
        "beyond the round-off of the saved times (a jump-in takes steps of a few ulp of t) "
        "(required <= 0.1 rtol; *volume raw* includes that round-off; 0 means the residual is "
        "entirely explained by round-off: the solver projects each step onto the exact "
        "balance); *spring* = max |F - k (D - Z)| / max |F| beyond the "
        "round-off of D - Z (<= 1e-9; - without a spring); *force* = max |F - 2 pi "
        "(quadrature of the saved p, Pi + tails)| / max |F| "
        "(<= 1e-9); every value finite and every gap > 0 (also for runs that stop). Colloid "
        "base: R = 5 um, k = 1 N/m, water 0.89 mPa s, half-space 1 MPa, nu = 0.5, 400 -> 20 nm "
        "at 1 mm/s, N = 80, rtol = 1e-4; SFA base: R = 2 cm, k = 100 N/m, 5 MPa, 1 um -> 20 "
        "nm at 100 nm/s. *expect*: what physics says should happen (success, or a stop such "
        "as contact/jump-in). p_min: the most negative hydrodynamic pressure of the run (no "
        "cavitation model: suction is reported, not limited).\n",
        "| group | case | expect | status | verdict | steps | rejected | rhs evals | wall [s] "
        "| volume | volume raw | spring | force | p_min [Pa] | final h0 [m] | final F [N] "
        "| message |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c, res, cons = r["case"], r["res"], r["cons"]
        spring = "-" if cons.spring is None else f"{cons.spring:.1e}"
        L.append(
            f"| {c.group} | {esc(c.name)} | {c.expect} | `{res.status}` | {r['verdict']} "
            f"| {res.counters.steps} | {res.counters.rejected_steps} "
            f"| {res.counters.rhs_evaluations} | {r['wall']:.2f} "
            f"| {cons.volume_balance:.1e} | {cons.volume_balance_raw:.1e} | {spring} "
            f"| {cons.force_quadrature:.1e} "
            f"| {r['p_min']:.3g} | {r['h0']:.3g} | {r['F']:.3g} | {esc(res.message)} |"
        )
    L.append("")
    notes = [r for r in rows if r["case"].why]
    if notes:
        L.append("Notes on the cases:\n")
        for r in notes:
            L.append(f"- *{esc(r['case'].name)}*: {r['case'].why}.")
        L.append("")
    checked = [r for r in rows if r["grid"] is not None]
    if checked:
        L.append("Grid check (the same scene at 4x the grid points; relative change):\n")
        for r in checked:
            n1, n2, dw, dF = r["grid"]
            L.append(
                f"- *{esc(r['case'].name)}*: N = {n1} -> {n2}: w0 changes by {dw:+.1e}, "
                f"F by {dF:+.1e}."
            )
        L.append(
            "\nA thin incompressible layer responds to the pressure on the scale H; when H is "
            "far below the inner grid spacing the elastic response is under-resolved and "
            "w0 is too large (the grid does not adapt to H; the result's message carries a "
            "warning when the spacing in the loaded region exceeds 20 H). The force is barely affected while "
            "w << h. At the colloid scale (H comparable to the spacing) w0 is converged; the "
            "force still changes by the amount listed, more than the ~3e-4 grid error "
            "of the half-space at N = 80 (reports/solver_accuracy.md).\n"
        )
    L.append(
        "A representative subset of these scenes runs in the test suite "
        "(`tests/solver/test_stability.py`, and with the conservation checks "
        "`tests/solver/test_stability_checks.py`).\n"
    )
    save_report(REPORT, L)


def main():
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    rows = []
    for case in cases():
        r = run_case(case)
        rows.append(r)
        print(
            f"{case.group:15s} {case.name:50s} {r['res'].status:15s} {r['verdict']:20s} "
            f"{r['res'].counters.steps:6d} {r['wall']:7.2f} s  {r['res'].message[:80]}",
            flush=True,
        )
    write_report(rows, load_start, os.getloadavg(), time.perf_counter() - t0)
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main()
