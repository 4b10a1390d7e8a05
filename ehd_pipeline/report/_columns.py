"""The fixed columns of the experiment summary table (``summary.csv``), in their order.

Written by :func:`ehd_pipeline.workflow.summary.summarise` (the fixed columns first and
last, one column per fitted quantity between them) and read by the summary PDF
(:func:`ehd_pipeline.report.figures.summary_table_pages`, which lists every other
column as a quantity). No imports: the workflow reads it without loading matplotlib.
"""

SUMMARY_FIRST = (
    "experiment",
    "run",
    "analysis",
    "model",
    "status",
    "source",
    "curve_index",
    "fit_range_min [m]",
    "fit_range_max [m]",
    "contact_method",
    "contact [m]",
    "contact_error [m]",
    "chisqr",
    "redchi",
    "ndata",
)
SUMMARY_LAST = (
    "fixed_parameters",
    "message",
    "sha256",
    "configuration_sha256",
    "package_version",
    "results",
)
