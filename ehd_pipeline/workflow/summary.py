"""The experiment summary: one table of every fit of every run, read from the results files.

:func:`summarise` reads results files (it never re-fits) and returns a
:class:`pandas.DataFrame` with one row per fitted measurement of every fit
analysis (``fit-*`` records): a global fit over four curves gives four rows
that share the global parameters and carry each curve's own (per-curve drag,
baseline). Columns:

``experiment``, ``run``, ``analysis``, ``model``, ``status``, ``message``
    What was fitted and how it ended.
``source``, ``sha256``, ``curve_index``
    The measurement: its source file (relative to the experiment folder), the
    file's SHA-256 and the index of the curve in the file.
``fit_range_min [m]``, ``fit_range_max [m]``
    Separation range of the fit (empty when not restricted).
``contact [m]``, ``contact_error [m]``, ``contact_method``
    The contact point (tip position at contact) the separation axis used, and
    one ``contact_<method> [m]`` column per contact method computed.
``chisqr``, ``redchi``, ``ndata``
``<parameter> [unit]``, ``<parameter>_stderr [unit]``
    Every parameter, canonical name and SI unit; per-curve parameters
    (``drag_coefficient__2``) under their canonical name on their curve's row.
``fixed_parameters``
    The parameters held fixed in the fit (space-separated; their ``_stderr`` is empty).
``configuration_sha256``, ``package_version``, ``results``
    Provenance: the configuration hash, the package version and the results file.
"""

from __future__ import annotations

import math

import pandas as pd

from ..io.results import read_results
from ..report._columns import SUMMARY_FIRST, SUMMARY_LAST

__all__ = ["summary_rows", "summarise", "write_summary"]

_SEP = "__"


def _num(x):
    return float("nan") if x is None else float(x)


def summary_rows(path) -> list[dict]:
    """The summary rows of one results file (see the module docstring)."""
    res = read_results(path)
    conf = dict(res.configuration)
    experiment, run = conf.get("experiment", ""), conf.get("run", "")
    pre = {}
    for name, rec in res.analyses.items():
        if name.startswith("preprocess-") and rec.measurements:
            pre[rec.measurements[0]] = rec
    rows = []
    for name, rec in res.analyses.items():
        if not name.startswith("fit-"):
            continue
        settings = dict(rec.settings)
        fr = settings.get("fit_range") or [None, None]
        meas = rec.measurements or tuple(range(len(res.measurements)))
        for i in meas:
            m = res.measurements[i]
            meta = m.metadata
            row = {
                "experiment": experiment,
                "run": run,
                "analysis": name,
                "model": settings.get("model", name[4:]),
                "status": rec.status,
                "message": rec.message,
                "source": meta.get("path", ""),
                "sha256": meta.get("sha256", ""),
                "curve_index": meta.get("index", i),
                "fit_range_min [m]": _num(fr[0]) if len(fr) > 0 else math.nan,
                "fit_range_max [m]": _num(fr[1]) if len(fr) > 1 else math.nan,
            }
            p = pre.get(i)
            if p is not None:
                used = dict(p.settings).get("contact_method_used")
                for pname, par in p.parameters.items():
                    if pname.startswith("contact_"):
                        row[f"{pname} [m]"] = par.value
                key = f"contact_{used}"
                if used and key in p.parameters:
                    row["contact_method"] = used
                    row["contact [m]"] = p.parameters[key].value
                    row["contact_error [m]"] = _num(p.parameters[key].stderr)
            stats = dict(rec.statistics)
            for s in ("chisqr", "redchi", "ndata"):
                row[s] = stats.get(s, math.nan)
            fixed = []
            for pname, par in rec.parameters.items():
                base, sep, idx = pname.partition(_SEP)
                if sep:
                    if not idx.isdigit() or int(idx) != i:
                        continue
                    pname = base
                if par.role == "fixed":
                    fixed.append(pname)
                unit = f" [{par.unit}]" if par.unit else ""
                row[f"{pname}{unit}"] = par.value
                row[f"{pname}_stderr{unit}"] = _num(par.stderr)
            row["fixed_parameters"] = " ".join(fixed)
            row["configuration_sha256"] = res.configuration_sha256
            row["package_version"] = res.package_version
            row["results"] = str(path)
            rows.append(row)
        if not rec.measurements and not res.measurements:
            rows.append(
                {
                    "experiment": experiment,
                    "run": run,
                    "analysis": name,
                    "status": rec.status,
                    "message": rec.message,
                    "results": str(path),
                }
            )
    return rows


_FIRST = list(SUMMARY_FIRST)
_LAST = list(SUMMARY_LAST)


def summarise(results_files) -> pd.DataFrame:
    """One table of all fits in ``results_files`` (paths), rows in the order given."""
    rows = []
    for path in results_files:
        rows.extend(summary_rows(path))
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=_FIRST + _LAST)
    cols = [c for c in _FIRST if c in df.columns]
    cols += [c for c in df.columns if c not in _FIRST and c not in _LAST]
    cols += [c for c in _LAST if c in df.columns]
    return df[cols]


def write_summary(results_files, csv_path, pdf_path=None) -> pd.DataFrame:
    """Write the summary as CSV (and, with ``pdf_path``, a PDF table), atomically."""
    from .._atomic import atomic_path

    df = summarise(results_files)
    with atomic_path(csv_path, overwrite=True) as tmp:  # ehd summary refuses without --force
        df.to_csv(tmp, index=False)
    if pdf_path is not None:
        from ..report.pdf import summary_pdf

        summary_pdf(df, pdf_path)
    return df
