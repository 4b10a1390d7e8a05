"""``ehd solve SCENE.yaml [-o OUT.h5] [--json] [--force]``: run the reference EHD solver.

Prints a one-line summary (or, with ``--json``, one JSON object:
``success, status, message, final {time, separation, central_gap,
central_deformation, minimum_gap, force}, counters {steps, rhs_evaluations,
jacobian_evaluations, lu_decompositions}, wall_time``; SI units;
``central_deformation`` is null for a rigid wall). ``-o`` writes the time
series and profiles to HDF5 (:mod:`ehd_pipeline.solver.output`). The exit
status is 0 when the run succeeded (finished or reached a stop condition), 1
when it ended otherwise (contact, instability, ...), 2 for an invalid scene.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ResultsFileError

HELP = "run the reference EHD solver on a scene (YAML) and report or save the result"


def add_arguments(parser) -> None:
    parser.add_argument("scene", metavar="SCENE.yaml", help="the scene file (SI units)")
    parser.add_argument(
        "-o", "--output", metavar="OUT.h5", help="write time series and profiles to this HDF5 file"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--force", action="store_true", help="replace OUT.h5 if it exists")


def run(args) -> int:
    from ..solver import solve
    from ..solver.output import write_solution
    from ..solver.scene import load_scene

    scene = load_scene(args.scene)
    if args.output and Path(args.output).exists() and not args.force:
        raise ResultsFileError(
            "the output file exists already; give --force to replace it", args.output
        )
    res = solve(scene, save_profiles=bool(args.output))
    if args.output:
        write_solution(args.output, res, overwrite=args.force)
    if args.json:
        print(json.dumps(res.summary()))
    else:
        f = res.final
        w0 = "" if f["central_deformation"] is None else f", w0 = {f['central_deformation']:.4g} m"
        print(f"{res.status}: {res.message}")
        print(
            f"  t = {f['time']:.6g} s, D = {f['separation']:.4g} m, "
            f"h0 = {f['central_gap']:.4g} m{w0}, hmin = {f['minimum_gap']:.4g} m, "
            f"F = {f['force']:.6g} N ({res.counters.steps} steps, "
            f"{res.wall_time:.3g} s)"
        )
        if args.output:
            print(f"wrote {args.output}")
    return 0 if res.success else 1
