"""``ehd map --preset afm|sfa [-o map.pdf] [--csv map.csv] [--force]``: deformation map.

Centre-point deformation w0/h0 and force ratio F/F_rigid at a central film
thickness of 20 nm in water, versus Young's modulus (1 kPa - 10 GPa,
half-space, nu = 0.5) for the preset's drive velocities; the computation is
:func:`ehd_pipeline.solver.deformation_map.deformation_map`. Progress goes to
stderr. Without ``-o``/``--csv`` a table is printed; points where 20 nm was not
reached (or lies outside the model) are listed with their outcome, never dropped.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ParameterError
from ._options import refuse_existing

HELP = (
    "deformation map: w0/h0 and F/F_rigid at a 20 nm film versus Young's modulus "
    "and drive velocity (AFM or SFA preset)"
)


def add_arguments(parser) -> None:
    parser.add_argument(
        "--preset",
        choices=("afm", "sfa"),
        required=True,
        help="afm: R = 5 um, k = 1 N/m, v = 0.1-1000 um/s; "
        "sfa: R = 2 cm, k = 100 N/m, v = 0.1-100 nm/s",
    )
    parser.add_argument(
        "-o", "--output", metavar="MAP.pdf", help="write the plot (PDF, PNG or SVG by the suffix)"
    )
    parser.add_argument("--csv", metavar="MAP.csv", help="write the map as CSV (SI units)")
    parser.add_argument("--force", action="store_true", help="replace existing output files")


def run(args) -> int:
    from ..solver.deformation_map import deformation_map, plot_map, write_csv

    refuse_existing((args.output, args.csv), args.force)
    if args.output and Path(args.output).suffix.lower() not in (".pdf", ".png", ".svg"):
        raise ParameterError(f"{args.output}: the plot must end in .pdf, .png or .svg")

    def progress(done, total, v, E):
        if v is None:
            print(f"\rehd map: {done}/{total} runs done", file=sys.stderr)
        elif E is None or done % 5 == 0:
            print(
                f"\rehd map: {done}/{total} runs (v = {v:g} m/s)",
                end="",
                file=sys.stderr,
                flush=True,
            )

    dmap = deformation_map(args.preset, progress=progress)
    if args.csv:
        write_csv(dmap, args.csv)
        print(f"wrote {args.csv}")
    if args.output:
        plot_map(dmap, args.output)
        print(f"wrote {args.output}")
    if not (args.csv or args.output):
        print(f"# {dmap.preset.label}; mu = {dmap.viscosity:g} Pa s; h0 = {dmap.central_gap:g} m")
        print(f"{'v [m/s]':>9} {'E [Pa]':>9} {'w0/h0':>10} {'F/F_rigid':>10}  outcome")
        for row in dmap.rows():
            print(
                f"{row['velocity [m/s]']:9.3g} {row['youngs_modulus [Pa]']:9.3g} "
                f"{row['w0_over_h0']:10.4g} {row['force_ratio']:10.4g}  {row['outcome']}"
            )
    n_bad = int((~dmap.reached).sum())
    print(
        f"{dmap.reached.sum()} of {dmap.reached.size} points reached h0 = "
        f"{dmap.central_gap:g} m ({n_bad} not: see the outcome column) in "
        f"{dmap.wall_time:.1f} s",
        file=sys.stderr,
    )
    return 0
