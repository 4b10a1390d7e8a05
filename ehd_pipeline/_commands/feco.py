"""``ehd feco STACK... -o PROFILES.h5``: FECO spectrometer images -> film profiles h(x, t).

The stack is one multi-page TIFF, several single-frame TIFF/PNG files (in
natural order) or a folder of them; its sidecar (``<stem>.feco.yaml`` beside
it or ``feco.yaml`` in its folder, or ``--sidecar``) gives frame times, pixel
size, interferometer and calibration (format: :mod:`ehd_pipeline.feco.images`
and the README). ``--calibration`` replaces the sidecar's calibration: a
mercury-lamp exposure (TIFF/PNG) or a pixel/wavelength table (YAML, JSON,
CSV). The output is an SFA profiles file (``ehd_format = sfa-profiles``) that
``ehd_pipeline.load`` reads as FilmProfiles and ``ehd fit`` fits; it also holds
the traced fringes under ``/feco`` (columns, wavelengths, per-fringe
thickness, orders, flags) and the provenance (sources with SHA-256,
calibration, orders, mica thickness) as root attributes.
"""

from __future__ import annotations

import json
import shutil
import sys

from ._options import refuse_existing

HELP = "trace FECO fringes in spectrometer images into film-thickness profiles h(x, t)"


def add_arguments(parser) -> None:
    parser.add_argument(
        "stack",
        nargs="+",
        metavar="STACK",
        help="multi-page TIFF, single-frame TIFF/PNG files, or a folder of them",
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="PROFILES.h5",
        help="the SFA profiles file to write (HDF5)",
    )
    parser.add_argument(
        "--sidecar",
        metavar="SIDECAR.yaml",
        help="the stack's sidecar (default: <stem>.feco.yaml or feco.yaml beside it)",
    )
    parser.add_argument(
        "--calibration",
        metavar="CAL",
        help="wavelength calibration: a mercury-lamp image or a pixel/wavelength "
        "table (.yaml, .json, .csv); replaces the sidecar's",
    )
    parser.add_argument(
        "--reference",
        type=int,
        metavar="FRAME",
        help="the contact (reference) frame, D = 0 at the centre (default: the "
        "sidecar's reference_frame, else the last frame); negative counts "
        "from the end",
    )
    parser.add_argument(
        "--centre-row",
        type=int,
        metavar="ROW",
        help="row of the contact centre on the slit (default: found)",
    )
    parser.add_argument(
        "--figures",
        metavar="DIR",
        help="write one diagnostic PNG per frame (image, fringes, orders, h(x))",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    parser.add_argument(
        "--force", action="store_true", help="replace an existing output file and figures"
    )


class _Bar:
    """Progress on stderr: a bar on a terminal, a line per 10 % otherwise."""

    def __init__(self, what):
        self.what, self.tty, self.last = what, sys.stderr.isatty(), -1

    def __call__(self, done, total):
        total = max(total, 1)
        if self.tty:
            w = 24
            n = int(w * done / total)
            cols = shutil.get_terminal_size((100, 20)).columns
            line = f"[{'#' * n}{'.' * (w - n)}] {self.what} {done}/{total}"
            sys.stderr.write("\r" + line[: cols - 1])
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        else:
            step = int(10 * done / total)
            if step > self.last:
                self.last = step
                print(f"ehd feco: {self.what} {done}/{total}", file=sys.stderr, flush=True)


def run(args) -> int:
    from ..feco.calibration import load_calibration
    from ..feco.images import load_feco_stack
    from ..feco.profiles import feco_profiles
    from ..io.sfa_hdf5 import write_sfa_hdf5

    refuse_existing((args.output,), args.force)
    stack = load_feco_stack(
        args.stack if len(args.stack) > 1 else args.stack[0], sidecar=args.sidecar
    )
    cal = (
        load_calibration(args.calibration, wavelength_axis=stack.sidecar["wavelength_axis"])
        if args.calibration
        else None
    )
    result = feco_profiles(
        stack,
        calibration=cal,
        reference_frame=args.reference,
        centre_row=args.centre_row,
        progress=_Bar("tracing frames"),
    )
    datasets = {
        "feco/position": (result.trace.position, "px"),
        "feco/position_err": (result.trace.position_err, "px"),
        "feco/wavelength": (result.wavelength, "m"),
        "feco/wavelength_err": (result.wavelength_err, "m"),
        "feco/thickness": (result.thickness, "m"),
        "feco/thickness_err": (result.thickness_err, "m"),
        "feco/orders": (result.orders, ""),
        "feco/flags": (result.flags, ""),
    }
    out = write_sfa_hdf5(result.profiles, args.output, datasets=datasets)
    figures = []
    if args.figures:
        from ..feco.figures import write_frame_figures

        figures = write_frame_figures(
            stack.frames,
            result,
            args.figures,
            overwrite=args.force,
            progress=_Bar("drawing figures"),
        )
    summary = result.summary()
    if args.json:
        summary.update({"output": str(out), "figures": [str(p) for p in figures]})
        print(json.dumps(summary))
    else:
        print(
            f"wrote {out}: {summary['frames']} frames x {summary['positions']} positions, "
            f"{100 * summary['resolved_fraction']:.1f} % resolved, orders "
            f"{summary['orders']}, mica {summary['mica_thickness_m'] * 1e6:.4f} um"
        )
        rms = summary.get("calibration_residual_rms_m")
        print(
            f"  wavelength calibration residual (rms): "
            f"{'n/a (no redundant points)' if rms is None else f'{rms * 1e12:.1f} pm'}; "
            f"median h_err {(summary['median_h_err_m'] or float('nan')) * 1e9:.3f} nm"
        )
        for w in summary.get("warnings", ()):
            print(f"  warning: {w}")
        for i, why in summary["flagged_frames"].items():
            print(f"  frame {i} flagged: {why}")
        if figures:
            print(f"wrote {len(figures)} figure(s) to {args.figures}")
    return 0
