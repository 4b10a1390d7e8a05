"""``ehd report RESULTS.h5 -o REPORT.pdf [--force]``: the PDF report of one run (reads, never re-fits).

The report has only the sections the run's results hold (see
:mod:`ehd_pipeline.report.pdf`); ``--png DIR`` also saves every page as a PNG.
"""

from __future__ import annotations

from ._options import refuse_existing

HELP = "write the PDF report of one run's results file"


def add_arguments(parser) -> None:
    parser.add_argument("results", metavar="RESULTS.h5")
    parser.add_argument("--force", action="store_true", help="replace existing output files")
    parser.add_argument("-o", "--output", required=True, metavar="REPORT.pdf")
    parser.add_argument("--png", metavar="DIR", help="also save each page as a PNG in DIR")


def run(args) -> int:
    from ..report.pdf import build_report

    refuse_existing((args.output,), args.force)
    out = build_report(args.results, args.output, png_dir=args.png)
    print(f"wrote {out.path}: {len(out.sections)} page(s): {', '.join(out.sections)}")
    return 0
