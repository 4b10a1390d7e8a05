"""Per-run PDF fit reports (matplotlib); reads results objects, never re-fits.

Page checklist
--------------
Every page (:mod:`ehd_pipeline.report.figures`) is checked against this list, by eye
on the PDFs of ``raw_examples`` and, for the items a program can check, by
``tests/workflow/test_report_pages.py`` (which renders every page type from synthetic
results with long names and many parameters) and, for the indentation fit and map pages
(:mod:`ehd_pipeline.report.indentation`, :mod:`ehd_pipeline.report.maps`), by
``tests/report/test_indentation_pages.py``:

1. Units on every axis (``[nm]``, ``[nN]``, ``[um]``, ``[s]``; dimensionless
   residuals say ``(data - model) / sigma``).
2. A legend for every series, model lines included: colours name the curves (speeds),
   and a style key says which marker/line is data or model, approach or retract
   (approach: filled circles and solid lines; retract: open triangles and dashed lines).
3. Nothing clipped: no text outside the page box, no table cell whose text runs into
   the next cell (tested with matplotlib's text extents), long titles set smaller,
   long lines wrapped.
4. Value and error together: ``999.7 ± 1.4 kPa`` in one cell, rounded to the error's
   second digit; tables continue on the next page by whole rows. Where the EHD solver's
   own (discretisation) error is known it is shown in its own column beside the
   statistical one, with the total.
5. Start values labelled: the experiment's nominal wall values are printed as the fit's
   start values, and every fit table has its ``start value`` and ``bounds`` columns.
6. Sensible units: SI prefixes chosen per value (``14 mm``, not ``1.4e+04 um``).
7. Axes limited to the data: model curves drawn over the range of the data
   (w0(D) of the EHD page), markers inside the plotted window (the contact window
   holds every contact estimate), quantities shown only where they mean something
   (the radius of the minimum gap only where the dimple is resolved above twice the
   noise and inside the measured r range; the dimple view zoomed to the gap).
8. One residual sign convention everywhere: data - model (the results file's
   ``residual`` arrays carry their definition, sign and sigma).
"""
