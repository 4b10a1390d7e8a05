"""Assemble the per-run PDF report (only the sections a run has) and the summary PDF.

:func:`build_report` reads one results file (never re-fits) and writes a
multi-page PDF with matplotlib (Agg): page 1 the metadata and provenance
(experiment, run, files with SHA-256, package version, configuration hash,
every analysis with its status) and the fitted parameters with standard errors,
units and fit status (continued on further pages when they do not fit); then,
for AFM runs, the raw and corrected curves, the
contact points by each method, each force fit over the data with residuals,
its decoupled components and F_s(D) with its band, each EHD fit, each indentation fit
(force against indentation, residual) and each map (parameter or Young's modulus maps,
the status map, example curves); for SFA runs,
the profiles with the model and the rigid prediction and the central gap and
deformation against time. A section appears only when the results hold what it
shows (a run without a fit has no fit pages). Writes are atomic.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.backends.backend_pdf import PdfPages  # noqa: E402

from .._atomic import atomic_path  # noqa: E402
from ..io.results import ResultsFile, read_results  # noqa: E402
from . import figures as fg  # noqa: E402
from .indentation import INDENTATION_METHOD  # noqa: E402

__all__ = ["ReportOutcome", "report_sections", "build_report", "summary_pdf"]


@dataclass(frozen=True)
class ReportOutcome:
    """What :func:`build_report` wrote: the PDF, its section titles (one per page), PNGs."""

    path: Path
    sections: tuple
    pngs: tuple = ()


def report_sections(res: ResultsFile) -> list[tuple[str, object]]:
    """The sections of a run's report: (title, function returning a Figure), in order."""
    conf = dict(res.configuration)
    title = f"EHD analysis report: {conf.get('experiment', '?')} / run {conf.get('run', '?')}"
    names = list(res.analyses)
    fits = [n for n in names if n.startswith("fit-") and res.analyses[n].parameters]
    pages = fg.fit_table_layout(res, fits, fg.overview_top(res)) if fits else [[]]
    sections = [("overview", lambda: fg.overview_page(res, title, pages[0]))]
    for k, more in enumerate(pages[1:]):
        sections.append(
            (f"parameters-{k + 2}", lambda more=more: fg.parameter_table_page(res, more))
        )
    for n in names:  # raw FECO images: how their fringes were traced, before any fit
        if n.startswith("feco-") and "image_reference" in res.analyses[n].arrays:
            sections.append((f"feco:{n}", lambda n=n: fg.feco_figure(res, n)))
    pre = [n for n in names if n.startswith("preprocess-") and "force" in res.analyses[n].arrays]
    if pre:
        sections.append(("curves", lambda: fg.curves_figure(res, pre)))
        if any(p.startswith("contact_") for n in pre for p in res.analyses[n].parameters):
            sections.append(("contact", lambda: fg.contact_figure(res, pre)))
    for n in names:
        if n.startswith("map-") and "contact" in res.analyses[n].arrays:
            from .maps import map_figure

            sections.append((f"map:{n}", lambda n=n: map_figure(res, n)))
    for n in names:
        rec = res.analyses[n]
        a = rec.arrays
        if not n.startswith("fit-"):
            continue
        if rec.settings.get("method") == INDENTATION_METHOD:
            from .indentation import indentation_fit_figure, is_indentation_fit

            # an indentation fit has its own page (force against indentation), never the
            # EHD page its model_force and separation arrays would otherwise select
            if is_indentation_fit(rec):
                sections.append((f"indentation:{n}", lambda n=n: indentation_fit_figure(res, n)))
        elif "model_storage" in a and "model_loss" in a:
            from .dynamic import dynamic_figure

            sections.append((f"dynamic:{n}", lambda n=n: dynamic_figure(res, n)))
        elif "component_hydrodynamic" in a or "component_conservative" in a:
            sections.append((f"fit:{n}", lambda n=n: fg.force_fit_figure(res, n)))
            sections.append((f"components:{n}", lambda n=n: fg.components_figure(res, n)))
            if "fs_force" in a:
                sections.append((f"conservative:{n}", lambda n=n: fg.conservative_figure(res, n)))
        elif "rigid_force" in a or ("model_force" in a and "separation" in a):
            sections.append((f"ehd:{n}", lambda n=n: fg.ehd_curve_figure(res, n)))
        elif "model_h" in a or ("h" in a and "t" in a and "r" in a):
            sections.append((f"profiles:{n}", lambda n=n: fg.profiles_figure(res, n)))
            sections.append((f"central_gap:{n}", lambda n=n: fg.central_gap_figure(res, n)))
    has_profile_fit = any(s.startswith("profiles:") for s, _ in sections)
    if not has_profile_fit:
        for n in names:
            if n.startswith("profiles-"):
                sections.append((f"measured:{n}", lambda n=n: fg.measured_profiles_figure(res, n)))
    return sections


#: Standard PDF fonts (Helvetica, Courier): small files whose text can be searched and copied.
PDF_RC = {"pdf.use14corefonts": True, "font.family": "sans-serif", "axes.unicode_minus": False}


def _atomic_pdf(path: Path, figures_iter, metadata: dict, png_dir=None):
    fm_log = logging.getLogger("matplotlib.font_manager")
    level = fm_log.level
    fm_log.setLevel(logging.ERROR)  # the core-font lookup warns about weights it maps itself
    try:
        with matplotlib.rc_context(PDF_RC):
            return _write_pdf(path, figures_iter, metadata, png_dir)
    finally:
        fm_log.setLevel(level)


def _write_pdf(path: Path, figures_iter, metadata: dict, png_dir=None):
    pngs, titles = [], []
    # the caller decides about replacing an existing report (ehd report --force)
    with atomic_path(path, overwrite=True) as tmp:
        with PdfPages(tmp, metadata=metadata) as pdf:
            for k, (title, fig) in enumerate(figures_iter):
                pdf.savefig(fig)
                if png_dir is not None:
                    png_dir.mkdir(parents=True, exist_ok=True)
                    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in title)
                    png = png_dir / f"{path.stem}-p{k + 1:02d}-{safe}.png"
                    fig.savefig(png, dpi=60)
                    pngs.append(png)
                plt.close(fig)
                titles.append(title)
    return tuple(titles), tuple(pngs)


def build_report(results, output, *, png_dir=None) -> ReportOutcome:
    """Write the PDF report of one run.

    Parameters
    ----------
    results : str, Path or ResultsFile
        The run's results file (or its content from :func:`read_results`).
    output : str or Path
        The PDF to write (replaced atomically).
    png_dir : str or Path, optional
        Also save every page as a PNG there (for a quick look or a check).
    """
    res = results if isinstance(results, ResultsFile) else read_results(results)
    conf = dict(res.configuration)
    sections = report_sections(res)
    meta = {
        "Title": f"EHD report {conf.get('experiment', '')} {conf.get('run', '')}",
        "Subject": f"configuration sha256 {res.configuration_sha256}",
        "Creator": f"ehd_pipeline {res.package_version}",
    }
    titles, pngs = _atomic_pdf(
        Path(output),
        ((t, make()) for t, make in sections),
        meta,
        None if png_dir is None else Path(png_dir),
    )
    return ReportOutcome(Path(output), titles, pngs)


def summary_pdf(df, output, *, png_dir=None) -> ReportOutcome:
    """The experiment summary table as PDF pages (landscape)."""
    pages = fg.summary_table_pages(df)
    titles, pngs = _atomic_pdf(
        Path(output),
        ((f"summary-{i + 1}", p) for i, p in enumerate(pages)),
        {"Title": "EHD experiment summary"},
        None if png_dir is None else Path(png_dir),
    )
    return ReportOutcome(Path(output), titles, pngs)
