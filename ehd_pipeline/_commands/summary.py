"""``ehd summary RESULTS.h5... -o SUMMARY.csv [--pdf SUMMARY.pdf] [--force]``: one table of all fits.

One row per fitted measurement of every fit in the given results files
(source path, curve index, model, fit range, contact point, chi-square,
every parameter with its standard error; see
:mod:`ehd_pipeline.workflow.summary`), as CSV and optionally as PDF pages.
"""

from __future__ import annotations

from ._options import refuse_existing

HELP = "summarise the fits of several results files in one table (CSV, PDF)"


def add_arguments(parser) -> None:
    parser.add_argument("results", nargs="+", metavar="RESULTS.h5")
    parser.add_argument("--force", action="store_true", help="replace existing output files")
    parser.add_argument("-o", "--output", required=True, metavar="SUMMARY.csv")
    parser.add_argument("--pdf", metavar="SUMMARY.pdf", help="also write the table as PDF pages")


def run(args) -> int:
    from ..workflow.summary import write_summary

    refuse_existing((args.output, args.pdf), args.force)
    df = write_summary(args.results, args.output, args.pdf)
    print(
        f"wrote {args.output}"
        + (f" and {args.pdf}" if args.pdf else "")
        + f": {len(df)} row(s) from {len(args.results)} results file(s)"
    )
    return 0
