"""One function per report figure; each reads a results file's content and returns a Figure.

The functions take a :class:`~ehd_pipeline.io.results.ResultsFile` (from
:func:`~ehd_pipeline.io.results.read_results`) and, where a figure is about one
analysis, its name. They only plot what the results hold: nothing is fitted or
solved here. Array and parameter names are those the workflow writes
(:mod:`ehd_pipeline.workflow._afm`, :mod:`ehd_pipeline.workflow._sfa`). Units on
the axes are the ones a scientist reads (nm, nN, um, s); the data stay SI. Dense point
clouds are rasterised inside the (vector) PDF pages: small files, searchable text.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ._columns import SUMMARY_FIRST, SUMMARY_LAST  # noqa: E402

__all__ = [
    "PAGE",
    "overview_lines",
    "overview_top",
    "overview_page",
    "fit_table_layout",
    "parameter_table_page",
    "curves_figure",
    "contact_figure",
    "force_fit_figure",
    "components_figure",
    "conservative_figure",
    "ehd_curve_figure",
    "profiles_figure",
    "central_gap_figure",
    "feco_figure",
    "summary_table_pages",
    "format_value",
]

#: Page size [inch] (A4 portrait).
PAGE = (8.27, 11.69)
NM, NN, UM = 1e9, 1e9, 1e6
_COLORS = plt.get_cmap("viridis")


def _colors(n):
    return [_COLORS(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


def _page(title: str) -> Figure:
    fig = plt.figure(figsize=PAGE)
    # a long title (experiment identifiers) is set smaller rather than running off the page
    size = 13.0 if len(title) <= 80 else max(7.0, 13.0 * 80 / len(title))
    fig.suptitle(title, fontsize=size, x=0.06, ha="left", y=0.985)
    return fig


def _text_width(fig, text: str, fontsize: float) -> float:
    """Width [pixels] of ``text`` as the figure's renderer sets it."""
    from matplotlib.font_manager import FontProperties

    r = fig.canvas.get_renderer()
    w, _, _ = r.get_text_width_height_descent(text, FontProperties(size=fontsize), ismath=False)
    return float(w)


def _table(fig, rect, rows, header, fontsize=7.0, min_fontsize=4.5):
    """A table in ``rect`` (figure fraction) whose columns are as wide as their longest
    text (measured with the renderer) plus the cell padding; the font shrinks (down to
    ``min_fontsize``) rather than letting a cell's text run into the next one."""
    from matplotlib.table import Cell

    ax = fig.add_axes(rect)
    ax.axis("off")
    avail = rect[2] * fig.bbox.width
    cols = list(zip(*([header] + rows)))
    fs = fontsize
    while True:
        need = [
            max(_text_width(fig, str(t), fs) for t in col) / (1 - 2.5 * Cell.PAD) for col in cols
        ]
        if sum(need) <= avail or fs <= min_fontsize:
            break
        fs = max(min_fontsize, fs * avail / sum(need) * 0.98)
    total = sum(need)
    extra = max(avail - total, 0.0)
    widths = [(n + extra * n / total) / avail for n in need]
    tab = ax.table(
        cellText=rows,
        colLabels=header,
        loc="upper left",
        cellLoc="left",
        colLoc="left",
        colWidths=widths,
        bbox=[0, 0, 1, 1],
    )
    tab.auto_set_font_size(False)
    tab.set_fontsize(fs)
    return tab


#: SI prefixes a page may use, by unit: the value is shown in the prefixed unit whose
#: number lies in [1, 1000) where possible (1.4e-2 m -> "14 mm", not "1.4e+04 um").
_PREFIXES = {
    "m": (("pm", 1e-12), ("nm", 1e-9), ("um", 1e-6), ("mm", 1e-3), ("m", 1.0)),
    "Pa": (("Pa", 1.0), ("kPa", 1e3), ("MPa", 1e6), ("GPa", 1e9)),
    "N": (("fN", 1e-15), ("pN", 1e-12), ("nN", 1e-9), ("uN", 1e-6), ("mN", 1e-3), ("N", 1.0)),
    "s": (("us", 1e-6), ("ms", 1e-3), ("s", 1.0)),
    "V": (("mV", 1e-3), ("V", 1.0)),
    "m/s": (("nm/s", 1e-9), ("um/s", 1e-6), ("mm/s", 1e-3), ("m/s", 1.0)),
}


def unit_scale(value, unit: str) -> tuple[float, str]:
    """(factor, prefixed unit) for showing ``value`` [unit]: shown = value / factor.

    Units without a prefix table (``N/m``, ``Pa s``, ``J``...) are returned unchanged
    (factor 1).
    """
    table = _PREFIXES.get(unit)
    if not table or value is None or not np.isfinite(value) or value == 0:
        return 1.0, unit
    a = abs(float(value))
    best = table[0]
    for name, f in table:
        if a >= f * (1 - 1e-12):
            best = (name, f)
    return best[1], best[0]


def _num(x, digits=4) -> str:
    """``x`` to ``digits`` significant digits, without an exponent between 1e-3 and 1e6."""
    if x is None or not np.isfinite(x):
        return "—" if x is None or np.isnan(x) else ("inf" if x > 0 else "-inf")
    if x != 0 and 1.0 <= abs(x) < 1e6:
        return f"{x:.{max(digits, int(np.floor(np.log10(abs(x)))) + 1)}g}"
    return f"{x:.{digits}g}"


def _with_error(value, err) -> str:
    """``value ± err`` with the value rounded to the error's second significant digit;
    plain decimals where the numbers are between 1e-3 and 1e6, else exponents."""
    if err is None or not np.isfinite(err) or err <= 0 or not np.isfinite(value):
        return f"{_num(value)} ± " + ("—" if err is None or np.isnan(err) else _num(err, 2))
    dec = int(1 - np.floor(np.log10(err)))
    big = max(abs(value), err)
    if 1e-3 <= big < 1e6 and dec <= 6:
        d = max(dec, 0)
        return (
            f"{value:.{d}f} ± {err:.{d}f}"
            if dec >= 0
            else f"{round(value, dec):.0f} ± {round(err, dec):.0f}"
        )
    return f"{value:.{_digits_for(value, err)}g} ± {err:.2g}"


def _digits_for(value, err) -> int:
    """Significant digits of ``value`` that reach the second digit of ``err``."""
    if err is None or not np.isfinite(err) or err <= 0 or not np.isfinite(value) or value == 0:
        return 4
    return int(np.clip(np.floor(np.log10(abs(value))) - np.floor(np.log10(err)) + 2, 2, 8))


def format_quantity(value, unit: str = "", digits: int = 4) -> str:
    """``value`` in a sensible prefixed unit: ``format_quantity(0.014, "m") == "14 mm"``."""
    f, u = unit_scale(value, unit)
    return f"{_num(value / f, digits)} {u}".rstrip()


def format_value(value, stderr=None, unit="") -> str:
    """``value ± stderr unit`` in one prefixed unit, the value to the error's 2nd digit
    (``—`` for no error): ``format_value(9.9968e5, 1.4e3, "Pa") == "999.7 ± 1.4 kPa"``."""
    f, u = unit_scale(value, unit)
    err = None if stderr is None or not np.isfinite(stderr) else stderr / f
    return f"{_with_error(value / f, err)} {u}".rstrip()


def _arr(rec, name):
    a = rec.arrays.get(name)
    return None if a is None else np.asarray(a.values)


# ----------------------------------------------------------------------------- page 1
_WALL_UNITS = {"youngs_modulus": "Pa", "thickness": "m", "retardation_time": "s"}
_WALL_LABELS = {
    "youngs_modulus": "Young's modulus (nominal: the fit's start value)",
    "thickness": "layer thickness (nominal: the fit's start value)",
    "retardation_time": "retardation time (nominal: start value)",
    "poisson_ratio": "Poisson ratio",
}
_WIDTH = 112  # characters of 7.5 pt Courier across the text width (0.06-0.94 of A4)


def _wrap(label: str, text: str) -> list[str]:
    """``label`` (17 columns) then ``text`` wrapped to the page width, continuation lines
    indented under the text."""
    return textwrap.wrap(
        text,
        _WIDTH,
        initial_indent=f"{label:<17s}",
        subsequent_indent=" " * 17,
        break_on_hyphens=False,
    ) or [label]


def _wall_text(wall) -> str:
    parts = []
    for k, v in wall.items():
        label = _WALL_LABELS.get(k, k.replace("_", " "))
        if isinstance(v, (int, float)) and not isinstance(v, bool) and k in _WALL_UNITS:
            parts.append(f"{label} {format_quantity(v, _WALL_UNITS[k])}")
        elif isinstance(v, float):
            parts.append(f"{label} {v:g}")
        else:
            parts.append(f"{label} {v}")
    return ", ".join(parts)


def overview_lines(res) -> list[str]:
    """The text block of page 1 (see :func:`overview_page`), wrapped to the page width."""
    conf = dict(res.configuration)
    lines = [
        f"experiment       {conf.get('experiment', '?')}",
        f"run              {conf.get('run', '?')}",
        f"results file     {res.path.name}",
        f"created          {res.created}",
        f"package version  ehd_pipeline {res.package_version}",
        f"configuration    sha256 {res.configuration_sha256}",
        "",
    ]
    exp = conf.get("experiment_yaml", {})
    if exp:
        lines.append(f"instrument       {exp.get('instrument', '?')}")
        probe = exp.get("probe", {})
        if "radius" in probe:
            lines += _wrap(
                "probe radius",
                f"{format_quantity(probe['radius'], 'm')} {probe.get('material', '')}".rstrip(),
            )
        fluid = exp.get("fluid", {})
        fl = [f"{fluid.get('name', '')}".strip()]
        if "viscosity" in fluid:
            fl.append(f"viscosity {fluid['viscosity']:.4g} Pa s")
        if "temperature" in fluid:
            fl.append(f"T {fluid['temperature']:.5g} K")
        if "electrolyte_concentration" in fluid:
            fl.append(f"ionic strength {fluid['electrolyte_concentration']:.4g} mol/m^3")
        lines += _wrap("fluid", ", ".join(x for x in fl if x))
        wall = exp.get("wall", {})
        if wall:
            lines += _wrap("wall", _wall_text(wall))
        if exp.get("metadata"):
            lines += _wrap(
                "overrides",
                ", ".join(
                    f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                    for k, v in exp["metadata"].items()
                ),
            )
    lines += ["", "input files (sha256)"]
    for f in conf.get("inputs", []):
        lines += textwrap.wrap(
            f"{f['path']}  [{f.get('format', '?')}, {f.get('n_measurements', '?')} measurement(s)]",
            _WIDTH - 2,
            initial_indent="  ",
            subsequent_indent="      ",
        )
        lines.append(f"      {f['sha256']}")
    lines += ["", "analyses"]
    for name, rec in res.analyses.items():
        lines.append(f"  {name:<28s} {rec.status}")
        if rec.message and rec.status != "success":
            for part in textwrap.wrap(rec.message, _WIDTH - 6):
                lines.append(f"      {part}")
    return lines


_LINE = 7.5 * 1.2 / 72.0 / PAGE[1]  # height of a 7.5 pt text line, as a page fraction
_ROW = 0.0150  # height of a table row, as a page fraction
_TOP = 0.955  # top of the text below the page title
_BOTTOM = 0.035  # nothing is drawn below


def overview_top(res) -> float:
    """Where the fit tables of page 1 start (below the text block), as a page fraction."""
    return _TOP - _LINE * (len(overview_lines(res)) + 1.5)


def overview_page(res, title: str, fits=()) -> Figure:
    """Page 1: metadata and provenance (experiment, run, files with sha256, package version,
    configuration hash, every analysis with its status), then the tables of ``fits``
    (parameters with standard errors and units, fit status)."""
    fig = _page(title)
    fig.text(
        0.06,
        _TOP,
        "\n".join(overview_lines(res)),
        family="monospace",
        fontsize=7.5,
        va="top",
        linespacing=1.2,
    )
    if fits:
        _draw_fit_correlations(fig, res, fits, _draw_fit_tables(fig, res, fits, overview_top(res)))
    return fig


def _draw_correlations(fig, rec, name, y, max_free=10):
    """The correlation matrix of a fit's free parameters, where page 1 has room for it
    (at most ``max_free`` parameters); returns the new top."""
    corr, names = rec.correlations, rec.correlated
    if corr is None or not names or not 1 < len(names) <= max_free:
        return y
    h = _ROW * (len(names) + 1)
    if y - 0.03 - h < _BOTTOM:
        return y
    fig.text(
        0.06, y, f"{name}: correlations of the free parameters", fontsize=9, weight="bold", va="top"
    )
    y -= 0.022
    rows = [
        [n] + [f"{c:+.3f}" if np.isfinite(c) else "—" for c in row] for n, row in zip(names, corr)
    ]
    _table(fig, [0.06, y - h, 0.88, h], rows, [""] + [str(i + 1) for i in range(len(names))])
    # the columns are numbered in the order of the rows
    rows_label = "columns: " + ", ".join(f"{i + 1} {n}" for i, n in enumerate(names))
    lines = textwrap.wrap(rows_label, 125)
    fig.text(0.06, y - h - 0.004, "\n".join(lines), fontsize=6.5, va="top")
    return y - h - 0.01 - _LINE * len(lines) - 0.02


_COLUMNS = ["parameter", "value ± std. error", "unit", "role", "start value", "bounds"]


def _has_terms(rec) -> list[str]:
    return sorted({t for p in rec.parameters.values() for t in p.uncertainty_terms})


def _parameter_rows(rec) -> list[list[str]]:
    """One row per parameter: name, value ± statistical error, (prefixed) unit, role,
    start value and bounds in the same unit, then one column per further uncertainty
    term (the EHD solver's discretisation error) and the total."""
    rows = []
    vary = dict(rec.settings).get("vary", {})
    terms = _has_terms(rec)
    for name, p in rec.parameters.items():
        role = p.role
        if role == "derived" and name in vary:  # files written before 'role' existed
            role = "fitted" if vary[name] else "fixed"
        f, u = unit_scale(p.value, p.unit)
        err = None if p.stderr is None else p.stderr / f
        val = _with_error(p.value / f, err) if role != "fixed" else _num(p.value / f)
        start = _num(p.init / f) if np.isfinite(p.init) else "—"
        if role == "fitted" and not (np.isnan(p.min) and np.isnan(p.max)):
            bounds = f"[{_num(p.min / f, 3)}, {_num(p.max / f, 3)}]"
        else:
            bounds = "—"
        row = [name, val, u or "—", role, start, bounds]
        for t in terms:
            v = p.uncertainty_terms.get(t)
            row.append("—" if v is None else f"{v / f:.2g}")
        if terms:
            tot = p.total_stderr
            row.append("—" if tot is None else f"{tot / f:.2g}")
        rows.append(row)
    return rows


def _fit_notes(rec) -> list[str]:
    """The fit's status line items: statistics, the window applied, the residual."""
    stats = dict(rec.statistics)
    st = dict(rec.settings)
    out = []
    figs = ", ".join(
        f"{k} = {stats[k]:.4g}" for k in ("chisqr", "redchi", "ndata", "nfev") if k in stats
    )
    if figs:
        out.append(figs)
    fr = st.get("fit_range")
    if fr and any(x is not None for x in fr):
        lo, hi = (None if x is None else x for x in list(fr) + [None] * (2 - len(fr)))
        text = (
            f"fit range applied: D from {'-inf' if lo is None else format_quantity(lo, 'm')}"
            f" to {'inf' if hi is None else format_quantity(hi, 'm')}"
        )
        fs = st.get("fitted_separation")
        if fs:
            text += (
                f"; points fitted span {format_quantity(fs[0], 'm')} to "
                f"{format_quantity(fs[1], 'm')}"
            )
        out.append(text)
    r = rec.arrays.get("residual")
    if r is not None and "definition" in r.attributes:
        a = r.attributes
        out.append(
            f"residual = {a['definition']}"
            + (f", sigma from {a['sigma_source']}" if a.get("sigma_source") else "")
        )
    corr, names = rec.correlations, rec.correlated
    if corr is not None and names and len(names) > 1 and np.all(np.isfinite(corr)):
        iu = np.triu_indices(len(names), 1)
        order = np.argsort(-np.abs(corr[iu]))[:3]
        out.append(
            "strongest correlations of the free parameters: "
            + ", ".join(f"{names[iu[0][k]]} / {names[iu[1][k]]} {corr[iu][k]:+.3f}" for k in order)
        )
    terms = _has_terms(rec)
    if terms:
        out.append(
            "std. error: statistical (from the covariance); "
            + ", ".join(f"'{t}'" for t in terms)
            + ": the solver's own error, shown separately; total: both in quadrature"
        )
    return out


def _block_lines(rec) -> list[str]:
    lines = []
    for item in _fit_notes(rec):
        lines += textwrap.wrap(item, 125)
    lines += textwrap.wrap(rec.message or "", 125)
    return lines


def fit_table_layout(res, names, first_top: float) -> list[list[tuple]]:
    """Which fit tables go on which page: ``[(name, first_row, stop_row), ...]`` per page.

    The first page's space starts at ``first_top``; a table that does not fit is
    continued on the next page (whole rows: a value and its error are never split).
    """
    pages, y = [[]], first_top
    for name in names:
        rec = res.analyses[name]
        n = max(len(rec.parameters), 1)
        head = 0.022 + _LINE * len(_block_lines(rec))
        k = 0
        while k < n:
            rows_fit = int((y - head - _BOTTOM) / _ROW) - 1  # one row for the header
            if rows_fit < min(3, n - k):
                pages.append([])
                y = _TOP
                continue
            stop = min(n, k + rows_fit)
            pages[-1].append((name, k, stop))
            y -= head + _ROW * (stop - k + 1) + 0.02
            k = stop
    return pages


def _draw_fit_tables(fig, res, blocks, y):
    for block in blocks:
        name, k, stop = block if isinstance(block, tuple) else (block, 0, None)
        rec = res.analyses[name]
        cont = " (continued)" if k > 0 else ""
        fig.text(
            0.06, y, f"{name}: fit status {rec.status}{cont}", fontsize=10, weight="bold", va="top"
        )
        y -= 0.022
        lines = _block_lines(rec)
        if lines:
            fig.text(0.06, y, "\n".join(lines), fontsize=7, va="top", linespacing=1.2)
            y -= _LINE * len(lines)
        rows = _parameter_rows(rec)[k:stop]
        if rows:
            terms = _has_terms(rec)
            cols = _COLUMNS + [f"± {t}" for t in terms] + (["± total"] if terms else [])
            h = _ROW * (len(rows) + 1)
            _table(fig, [0.06, y - h, 0.88, h], rows, cols)
            y -= h
        y -= 0.02
    return y


def parameter_table_page(res, names) -> Figure:
    """Fitted parameters with standard errors and units, fit status (continuation pages)."""
    fig = _page("Fitted parameters (continued)")
    _draw_fit_correlations(fig, res, names, _draw_fit_tables(fig, res, names, 0.95))
    return fig


def _draw_fit_correlations(fig, res, blocks, y):
    """The correlation matrices of the fits of ``blocks`` where the page has room."""
    for name in dict.fromkeys(b[0] if isinstance(b, tuple) else b for b in blocks):
        y = _draw_correlations(fig, res.analyses[name], name, y)
    return y


# ----------------------------------------------------------------------------- AFM
def _curve_label(res, i):
    m = res.measurements[i]
    v = m.metadata.get("speed_approach")
    name = str(m.metadata.get("path", i)).split("/")[-1]
    return f"{name}" + (f" ({v * UM:.3g} um/s)" if v else "")


def curves_figure(res, pre_names) -> Figure:
    """Raw deflection vs piezo height, and the corrected force vs separation (lin and log)."""
    fig = _page("Raw and corrected curves")
    ax1 = fig.add_subplot(3, 1, 1)
    ax2 = fig.add_subplot(3, 1, 2)
    ax3 = fig.add_subplot(3, 1, 3)
    cols = _colors(len(pre_names))
    for c, name in zip(cols, pre_names):
        rec = res.analyses[name]
        i = rec.measurements[0]
        m = res.measurements[i]
        base = m.height_piezo if m.height_piezo is not None else m.height_measured
        ax1.plot(
            base * UM,
            m.deflection * NM,
            lw=0.6,
            color=c,
            label=_curve_label(res, i),
            rasterized=True,
        )
        sep, f = _arr(rec, "separation"), _arr(rec, "force")
        app = _arr(rec, "approach")
        if sep is None or f is None:
            continue
        app = np.ones(sep.size, bool) if app is None else app.astype(bool)
        ax2.plot(sep[app] * NM, f[app] * NN, lw=0.6, color=c)
        ax2.plot(sep[~app] * NM, f[~app] * NN, lw=0.6, color=c, ls="--")
        pos = app & (sep > 0) & (f > 0)
        ax3.loglog(sep[pos] * NM, f[pos] * NN, ".", ms=1.5, rasterized=True, color=c)
    ax1.set(
        xlabel="piezo height [um]",
        ylabel="raw deflection [nm]",
        title="raw data (as read from the files)",
    )
    ax1.legend(fontsize=7)
    ax2.set(
        xlabel="separation D [nm]",
        ylabel="force [nN]",
        title="corrected: baseline (offset, tilt) removed, D from the contact point; "
        "dashed = retract",
    )
    ax2.set_xlim(-20, None)
    ax3.set(
        xlabel="separation D [nm]",
        ylabel="force [nN]",
        title="approach, log scale (positive forces)",
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def contact_figure(res, pre_names) -> Figure:
    """Force vs tip position near contact with the contact point of each method."""
    n = len(pre_names)
    fig = _page("Contact point by each method")
    ncol = 2 if n > 1 else 1
    nrow = int(np.ceil(n / ncol))
    styles = ["-", "--", ":", "-."]
    for k, name in enumerate(pre_names):
        rec = res.analyses[name]
        ax = fig.add_subplot(max(nrow, 2), ncol, k + 1)
        tip, f, app = _arr(rec, "tip_position"), _arr(rec, "force"), _arr(rec, "approach")
        if tip is None or f is None:
            ax.text(0.5, 0.5, "no corrected data", ha="center", transform=ax.transAxes)
            continue
        app = np.ones(tip.size, bool) if app is None else app.astype(bool)
        contacts = {p[8:]: v for p, v in rec.parameters.items() if p.startswith("contact_")}
        ref = next(iter(contacts.values())).value if contacts else float(np.min(tip[app]))
        x = (tip[app] - ref) * NM
        ax.plot(x, f[app] * NN, ".", ms=1.5, rasterized=True, color="0.4")
        for s, (method, p) in zip(styles * 3, contacts.items()):
            xc = (p.value - ref) * NM
            err = "—" if p.stderr is None else f"{p.stderr * NM:.2g}"
            line = ax.axvline(
                xc,
                ls=s,
                lw=1.0,
                color=f"C{list(contacts).index(method)}",
                label=f"{method}: {xc:+.2f} ± {err} nm (tip {p.value * UM:.5f} um)",
            )
            if p.stderr:
                ax.axvspan(
                    xc - p.stderr * NM, xc + p.stderr * NM, alpha=0.15, color=line.get_color()
                )
        # the window shows every contact estimate (a marker outside it would appear only
        # in the legend)
        xcs = [(p.value - ref) * NM for p in contacts.values()]
        lo_x = min([-30.0] + [v - 20.0 for v in xcs])
        hi_x = max([150.0] + [v + 20.0 for v in xcs])
        ax.set_xlim(lo_x, hi_x)
        sel = (x > lo_x) & (x < hi_x)
        if np.any(sel):
            lo, hi = np.min(f[app][sel]) * NN, np.max(f[app][sel]) * NN
            ax.set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        ax.set(
            xlabel=f"tip position - {next(iter(contacts), 'first point')} contact [nm]",
            ylabel="force [nN]",
        )
        ax.set_title(
            "\n".join(textwrap.wrap(_curve_label(res, rec.measurements[0]), 48)), fontsize=8
        )
        ax.legend(fontsize=6, loc="upper right")
        errs = dict(rec.settings).get("contact_errors", {})
        if errs:
            ax.text(
                0.02,
                0.02,
                "\n".join(textwrap.fill(f"{m} failed: {e}", 60) for m, e in errs.items()),
                transform=ax.transAxes,
                fontsize=5.5,
                color="C3",
                va="bottom",
            )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


#: The one residual axis label of every page (the results file's convention).
RESIDUAL_LABEL = "(data - model) / sigma"


def _residual(rec):
    """The record's residual as (values, axis label) in the one convention data - model.

    Files written before the residual carried its ``definition`` attribute held
    data - model [N] (force fits) or (model - data)/sigma (EHD fits, no unit): those
    are shown as they were defined, converted to data - model.
    """
    a = rec.arrays.get("residual")
    if a is None:
        return None, RESIDUAL_LABEL
    v = np.asarray(a.values, float)
    if "definition" in a.attributes:
        return v, RESIDUAL_LABEL
    if a.unit == "N":
        return v * NN, "data - model [nN]"
    return -v, RESIDUAL_LABEL


def _style_legend(ax, curves, cols, label_of, fontsize=6, loc="best"):
    """Legend: one colour per curve, then the marker/line key of approach and retract."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=cols[c], lw=2, label=label_of(c)) for c in curves]
    handles += [
        Line2D(
            [],
            [],
            color="k",
            marker="o",
            ms=3,
            ls="-",
            lw=0.9,
            label="approach: data (filled circles), model (solid line)",
        ),
        Line2D(
            [],
            [],
            color="k",
            marker="^",
            mfc="none",
            ms=3,
            ls="--",
            lw=0.9,
            label="retract: data (open triangles), model (dashed line)",
        ),
    ]
    ax.legend(handles=handles, fontsize=fontsize, ncol=2, loc=loc)


_SEGMENT_STYLE = {
    0: {"marker": "o", "ls": "-", "mfc": None},
    1: {"marker": "^", "ls": "--", "mfc": "none"},
}


def force_fit_figure(res, name) -> Figure:
    """The global fit over the data, with residuals, per curve and segment.

    One colour per curve (speed); approach: filled circles and a solid model line,
    retract: open triangles and a dashed model line; the legend names both.
    """
    rec = res.analyses[name]
    fig = _page(f"Fit over the data: {name} ({rec.status})")
    gs = fig.add_gridspec(4, 1, height_ratios=[3, 1, 3, 1], hspace=0.4)
    sep, f, mf = _arr(rec, "separation"), _arr(rec, "force"), _arr(rec, "model_force")
    ci, seg = _arr(rec, "curve_index"), _arr(rec, "segment")
    res_, rlabel = _residual(rec)
    ci = np.zeros(sep.size, int) if ci is None else ci.astype(int)
    seg = np.zeros(sep.size, int) if seg is None else seg.astype(int)
    curves = sorted(set(ci.tolist()))
    cols = dict(zip(curves, _colors(len(curves))))
    ax = fig.add_subplot(gs[0])
    axr = fig.add_subplot(gs[1], sharex=ax)
    axl = fig.add_subplot(gs[2])
    axlr = fig.add_subplot(gs[3], sharex=axl)
    for c in curves:
        for s in (0, 1):
            m = (ci == c) & (seg == s)
            if not np.any(m):
                continue
            st = _SEGMENT_STYLE[s]
            pts = {
                "marker": st["marker"],
                "ls": "none",
                "ms": 2.0,
                "color": cols[c],
                "rasterized": True,
                "alpha": 0.5,
                "mew": 0.5,
            }
            if st["mfc"]:
                pts["mfc"] = st["mfc"]
            o = np.argsort(sep[m])
            ax.plot(sep[m] * NM, f[m] * NN, **pts)
            ax.plot(sep[m][o] * NM, mf[m][o] * NN, ls=st["ls"], lw=1.0, color=cols[c])
            if res_ is not None:
                axr.plot(sep[m] * NM, res_[m], **{**pts, "ms": 1.2})
                axlr.semilogx(sep[m] * NM, res_[m], **{**pts, "ms": 1.2})
            pos = m & (f > 0) & (mf > 0)
            o2 = np.argsort(sep[pos])
            axl.loglog(sep[pos] * NM, f[pos] * NN, **pts)
            axl.loglog(sep[pos][o2] * NM, mf[pos][o2] * NN, ls=st["ls"], lw=1.0, color=cols[c])
    ax.set(
        xlabel="separation D [nm]",
        ylabel="force [nN]",
        title="data (markers) and global fit (lines)",
    )
    _style_legend(ax, curves, cols, lambda c: _curve_label(res, c))
    axr.set(xlabel="separation D [nm]", ylabel=rlabel)
    axl.set(
        xlabel="separation D [nm]",
        ylabel="force [nN]",
        title="log scale (where data and model are > 0)",
    )
    axlr.set(xlabel="separation D [nm]", ylabel=rlabel)
    for a in (axr, axlr):
        a.axhline(0, color="k", lw=0.5)
    fig.subplots_adjust(left=0.1, right=0.95, top=0.93, bottom=0.05)
    return fig


def components_figure(res, name) -> Figure:
    """The decoupled components: hydrodynamic, drag, conservative (and baseline) per curve."""
    rec = res.analyses[name]
    fig = _page(f"Decoupled force components: {name}")
    sep = _arr(rec, "separation")
    ci = _arr(rec, "curve_index").astype(int)
    seg = _arr(rec, "segment")
    seg = np.zeros(sep.size, int) if seg is None else seg.astype(int)
    kinds = [
        k
        for k in ("hydrodynamic", "drag", "conservative", "baseline")
        if f"component_{k}" in rec.arrays
    ]
    curves = sorted(set(ci.tolist()))
    cols = dict(zip(curves, _colors(len(curves))))
    axes = [fig.add_subplot(len(kinds) + 1, 1, k + 1) for k in range(len(kinds) + 1)]
    for ax, kind in zip(axes, kinds):
        comp = _arr(rec, f"component_{kind}")
        for c in curves:
            for s, ls in ((0, "-"), (1, "--")):
                m = (ci == c) & (seg == s)
                if np.any(m):
                    o = np.argsort(sep[m])
                    ax.plot(
                        sep[m][o] * NM,
                        comp[m][o] * NN,
                        ls,
                        lw=0.9,
                        color=cols[c],
                        label=_curve_label(res, c) if s == 0 else None,
                    )
        ax.set(ylabel=f"{kind} [nN]", xlabel="separation D [nm]")
        ax.axhline(0, color="k", lw=0.4)
        if kind in ("hydrodynamic", "conservative"):
            ax.set_xscale("log")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=cols[c], lw=2, label=_curve_label(res, c)) for c in curves]
    handles += [
        Line2D([], [], color="k", lw=0.9, label="approach"),
        Line2D([], [], color="k", lw=0.9, ls="--", label="retract"),
    ]
    axes[0].legend(handles=handles, fontsize=6, ncol=2)
    # the hydrodynamic part spans decades: |F| on log axes
    ax = axes[-1]
    if "component_hydrodynamic" in rec.arrays:
        comp = _arr(rec, "component_hydrodynamic")
        for c in curves:
            m = (ci == c) & (seg == 0) & (np.abs(comp) > 0) & (sep > 0)
            if np.any(m):
                o = np.argsort(sep[m])
                ax.loglog(sep[m][o] * NM, np.abs(comp[m][o]) * NN, lw=0.9, color=cols[c])
        ax.set(ylabel="|hydrodynamic| [nN]", title="approach, log-log")
    ax.set_xlabel("separation D [nm]  (dashed: retract)")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def conservative_figure(res, name) -> Figure:
    """F_s(D) with its band, the model-free cross-check, lin and log views."""
    rec = res.analyses[name]
    fig = _page(f"Conservative force F_s(D): {name}")
    d, fs = _arr(rec, "fs_separation"), _arr(rec, "fs_force")
    lo, hi = _arr(rec, "fs_lower"), _arr(rec, "fs_upper")
    ax = fig.add_subplot(2, 1, 1)
    ax.plot(d * NM, fs * NN, "C0-", label="F_s from the global fit")
    if lo is not None:
        ax.fill_between(d * NM, lo * NN, hi * NN, color="C0", alpha=0.3, label="±1 std. error")
    cd = _arr(rec, "check_separation")
    if cd is not None and cd.size:
        ax.errorbar(
            cd * NM,
            _arr(rec, "check_force_model_free") * NN,
            yerr=_arr(rec, "check_stderr_model_free") * NN,
            fmt="o",
            ms=3,
            color="C1",
            label="model-free (two velocities, extrapolated to v = 0)",
        )
        stats = dict(rec.statistics)
        if "check_p_value" in stats:
            ax.text(
                0.98,
                0.6,
                f"cross-check: chi2 = {stats.get('check_chi2', np.nan):.3g}, "
                f"ndof = {stats.get('check_ndof', np.nan):.0f}, "
                f"p = {stats['check_p_value']:.3g}",
                transform=ax.transAxes,
                ha="right",
                fontsize=7,
            )
    ax.axhline(0, color="k", lw=0.4)
    ax.set(xlabel="separation D [nm]", ylabel="F_s [nN]")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 1, 2)
    pos = fs > 0
    ax2.semilogy(d[pos] * NM, fs[pos] * NN, "C0-", label="F_s > 0")
    if np.any(~pos):
        ax2.semilogy(d[~pos] * NM, -fs[~pos] * NN, "C3--", label="-F_s (attractive)")
    if lo is not None:
        m = lo > 0
        ax2.fill_between(d[m] * NM, lo[m] * NN, hi[m] * NN, color="C0", alpha=0.3)
    ax2.set(
        xlabel="separation D [nm]",
        ylabel="|F_s| [nN]",
        title="log scale: an exponential double layer is a straight line",
    )
    ax2.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _uncertainty_note(rec) -> str:
    """E (and the other free parameters) with the statistical and the solver's error apart."""
    parts = []
    for n, p in rec.parameters.items():
        if p.role != "fitted" or n.startswith(("baseline_offset", "zero_offset")):
            continue
        text = f"{n} = {format_value(p.value, p.stderr, p.unit)} (statistical)"
        for t, v in p.uncertainty_terms.items():
            f, u = unit_scale(p.value, p.unit)
            text += f" ± {v / f:.2g} {u} ({t})"
        parts.append(text)
    return "; ".join(parts)


def ehd_curve_figure(res, name) -> Figure:
    """EHD fit of one approach: data, model, rigid prediction, residuals, deformation."""
    rec = res.analyses[name]
    fig = _page(f"EHD fit: {name} ({rec.status})")
    sep, f = _arr(rec, "separation"), _arr(rec, "force")
    mf, rf = _arr(rec, "model_force"), _arr(rec, "rigid_force")
    r, rlabel = _residual(rec)
    gs = fig.add_gridspec(4, 1, height_ratios=[3, 1, 3, 2], hspace=0.45)
    note = _uncertainty_note(rec)
    if note:
        fig.text(0.06, 0.955, "\n".join(textwrap.wrap(note, 120)), fontsize=7, va="top")
    ci = _arr(rec, "curve_index")
    if ci is not None:
        return _ehd_global_figure(res, name, fig, rec, gs, ci.astype(int))
    ax = fig.add_subplot(gs[0])
    o = np.argsort(sep)
    ax.plot(sep * NM, f * NN, ".", ms=2, rasterized=True, color="0.4", label="data")
    if mf is not None:
        ax.plot(sep[o] * NM, mf[o] * NN, "C0-", label="EHD model (fit)")
    if rf is not None:
        ax.plot(sep[o] * NM, rf[o] * NN, "C3--", label="rigid wall, same fluid and drive")
    ax.set(
        xlabel="separation D [nm]",
        ylabel="force [nN]",
        title=_curve_label(res, rec.measurements[0]) if rec.measurements else "",
    )
    ax.legend(fontsize=7)
    axr = fig.add_subplot(gs[1], sharex=ax)
    if r is not None:
        axr.plot(sep * NM, r, ".", ms=1.5, rasterized=True, color="C0", label="data - model")
    axr.axhline(0, color="k", lw=0.4)
    axr.set(xlabel="separation D [nm]", ylabel=rlabel)
    axl = fig.add_subplot(gs[2])
    pos = f > 0
    axl.loglog(sep[pos] * NM, f[pos] * NN, ".", ms=2, rasterized=True, color="0.4", label="data")
    if mf is not None:
        axl.loglog(sep[o] * NM, np.abs(mf[o]) * NN, "C0-", label="EHD model (fit)")
    if rf is not None:
        axl.loglog(sep[o] * NM, np.abs(rf[o]) * NN, "C3--", label="rigid wall")
    axl.set(xlabel="separation D [nm]", ylabel="force [nN]", title="log scale")
    axl.legend(fontsize=7)
    axd = fig.add_subplot(gs[3])
    md, w0 = _arr(rec, "model_separation"), _arr(rec, "model_central_deformation")
    if md is not None and w0 is not None:
        keep = (md >= np.min(sep)) & (md <= np.max(sep))  # the range of the data only
        axd.plot(md[keep] * NM, w0[keep] * NM, "C2-", label="w0 of the best-fit run")
        axd.set_xlim(np.min(sep) * NM, np.max(sep) * NM)
        axd.legend(fontsize=7)
    axd.set(xlabel="separation D [nm] (range of the data)", ylabel="central deformation w0 [nm]")
    fig.subplots_adjust(left=0.1, right=0.95, top=0.9, bottom=0.05)
    return fig


def _ehd_global_figure(res, name, fig, rec, gs, ci) -> Figure:
    """The global EHD fit over several curves: one colour per curve (speed)."""
    from matplotlib.lines import Line2D

    sep, f = _arr(rec, "separation"), _arr(rec, "force")
    mf, rf = _arr(rec, "model_force"), _arr(rec, "rigid_force")
    r, rlabel = _residual(rec)
    vel = _arr(rec, "velocity")
    curves = sorted(set(ci.tolist()))
    cols = _colors(len(curves))
    ax = fig.add_subplot(gs[0])
    axr = fig.add_subplot(gs[1], sharex=ax)
    axl = fig.add_subplot(gs[2])
    axd = fig.add_subplot(gs[3], sharex=ax)
    handles = []
    for c, i in zip(cols, curves):
        m = ci == i
        o = np.argsort(sep[m])
        s_, f_ = sep[m][o], f[m][o]
        v = f", {vel[m][0] * 1e6:.3g} um/s" if vel is not None else ""
        lab = f"curve {i}{v}"
        handles.append(Line2D([], [], color=c, lw=2, label=lab))
        ax.plot(s_ * NM, f_ * NN, ".", ms=1.5, rasterized=True, color=c, alpha=0.5)
        ax.plot(s_ * NM, mf[m][o] * NN, "-", color=c)
        ax.plot(s_ * NM, rf[m][o] * NN, "--", color=c, lw=0.8)
        if r is not None:
            axr.plot(sep[m] * NM, r[m], ".", ms=1, rasterized=True, color=c)
        pos = f_ > 0
        axl.loglog(s_[pos] * NM, f_[pos] * NN, ".", ms=1.5, rasterized=True, color=c, alpha=0.5)
        axl.loglog(s_ * NM, np.abs(mf[m][o]) * NN, "-", color=c)
        axl.loglog(s_ * NM, np.abs(rf[m][o]) * NN, "--", color=c, lw=0.8)
        md = _arr(rec, f"model_separation_{i}")
        w0 = _arr(rec, f"model_central_deformation_{i}")
        if md is not None and w0 is not None:
            keep = (md >= np.min(s_)) & (md <= np.max(s_))  # the range of this curve's data
            axd.plot(md[keep] * NM, w0[keep] * NM, "-", color=c, label=lab)
    handles += [
        Line2D([], [], color="0.3", marker=".", ls="none", label="data (points)"),
        Line2D([], [], color="0.3", ls="-", label="EHD fit (solid)"),
        Line2D(
            [], [], color="0.3", ls="--", lw=0.8, label="rigid wall, same fluid and drives (dashed)"
        ),
    ]
    ax.set(
        xlabel="separation D [nm] (common frame)",
        ylabel="force [nN]",
        title=f"global fit over {len(curves)} curves: shared modulus and zero of separation",
    )
    ax.legend(handles=handles, fontsize=6, ncol=2)
    axl.legend(handles=handles[len(curves) :], fontsize=6)
    axr.axhline(0, color="k", lw=0.4)
    axr.set(xlabel="separation D [nm] (common frame)", ylabel=rlabel)
    axl.set(xlabel="separation D [nm]", ylabel="force [nN]", title="log scale")
    axd.set(
        xlabel="separation D [nm] (best-fit runs, over the range of the data)",
        ylabel="central deformation w0 [nm]",
    )
    axd.set_xlim(np.min(sep) * NM, np.max(sep) * NM)
    axd.legend(fontsize=6)
    fig.subplots_adjust(left=0.1, right=0.95, top=0.9, bottom=0.05)
    return fig


def profiles_figure(res, name) -> Figure:
    """Measured h(r, t) at several times with the model and the rigid prediction."""
    rec = res.analyses[name]
    fig = _page(f"Film profiles h(r, t): {name} ({rec.status})")
    t, r, h = _arr(rec, "t"), _arr(rec, "r"), _arr(rec, "h")
    mh, rh = _arr(rec, "model_h"), _arr(rec, "rigid_h")
    n_show = min(6, t.size)
    idx = np.unique(np.linspace(0, t.size - 1, n_show).round().astype(int))
    cols = _colors(idx.size)
    ax = fig.add_subplot(2, 1, 1)
    for c, i in zip(cols, idx):
        ax.plot(r * UM, h[i] * NM, "o", ms=2.5, color=c, label=f"t = {t[i]:.1f} s")
        if mh is not None:
            ax.plot(r * UM, mh[i] * NM, "-", lw=1.0, color=c)
        if rh is not None:
            ax.plot(r * UM, rh[i] * NM, ":", lw=1.0, color=c)
    ax.set(
        xlabel="r [um]",
        ylabel="film thickness h [nm]",
        title="points: measured (FECO); lines: EHD fit; dotted: rigid wall",
    )
    if mh is not None:
        ax.plot([], [], "-", color="0.3", lw=1.0, label="EHD fit (lines)")
    if rh is not None:
        ax.plot([], [], ":", color="0.3", lw=1.0, label="rigid wall (dotted)")
    ax.legend(fontsize=7, ncol=2)
    ax2 = fig.add_subplot(2, 1, 2)
    last = idx[-1]
    ax2.plot(r * UM, h[last] * NM, "o", ms=3, color="0.3", label=f"measured, t = {t[last]:.1f} s")
    if mh is not None:
        ax2.plot(r * UM, mh[last] * NM, "C0-", label="EHD fit")
    if rh is not None:
        ok = np.flatnonzero(np.any(np.isfinite(rh), axis=1))
        if ok.size and ok[-1] == last:
            ax2.plot(r * UM, rh[last] * NM, "C3--", label="rigid wall")
        elif ok.size:  # the rigid film reached the solver's stop gap earlier
            k = ok[-1]
            ax2.plot(
                r * UM,
                rh[k] * NM,
                "C3--",
                label=f"rigid wall at t = {t[k]:.1f} s (its run ends there, at the stop gap)",
            )
    dim = _dimple(rec, last)
    ax2.set_ylim(dim.ylim)
    ax2.set_xlim(dim.xlim)
    ax2.set(xlabel="r [um]", ylabel="h [nm]", title="last profile, zoomed to the gap: " + dim.text)
    ax2.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


@dataclass(frozen=True)
class _Dimple:
    """What the dimple view of one profile shows (see :func:`_dimple`)."""

    resolved: bool
    depth: float  # h(r=0) - min h [m]
    noise: float  # the profile's sigma [m]
    r_min: float  # radius of the minimum [m]
    ylim: tuple  # [nm]
    xlim: tuple  # [um]
    text: str


def _noise(rec, i) -> float:
    """Median sigma [m] of profile ``i``: the record's ``sigma`` or ``h_err``, else 1 nm."""
    for key in ("sigma", "h_err"):
        a = _arr(rec, key)
        if a is not None and a.ndim == 2 and np.any(np.isfinite(a[i])):
            return float(np.nanmedian(a[i]))
    return 1e-9


def _dimple(rec, i) -> _Dimple:
    """Is profile ``i`` dimpled above its noise? And the window that shows the gap.

    Resolved when the measured minimum lies off the axis and h(r=0) - min h exceeds
    twice the noise (the median sigma of the profile). The window spans the gap region
    (h below the centre value plus a few depths) so that a dimple is visible at its scale.
    """
    r, h = _arr(rec, "r"), _arr(rec, "h")
    hi = h[i]
    ok = np.isfinite(hi)
    noise = _noise(rec, i)
    if not np.any(ok):
        return _Dimple(False, 0.0, noise, 0.0, (None, None), (None, None), "no data")
    rr, hh = r[ok], hi[ok]
    j0, jm = int(np.argmin(np.abs(rr))), int(np.argmin(hh))
    depth = float(hh[j0] - hh[jm])
    resolved = rr[jm] != rr[j0] and depth > 2.0 * noise
    scale = max(depth, 3.0 * noise, 0.05 * hh[jm])
    top = hh[j0] + 4.0 * scale
    inside = np.flatnonzero(hh <= top)
    r_hi = float(np.max(np.abs(rr[inside]))) if inside.size else float(np.max(np.abs(rr)))
    r_hi = min(float(np.max(np.abs(rr))), 1.25 * r_hi + 1e-6)
    ylim = ((hh[jm] - 2.0 * scale) * NM, top * NM)
    xlim = (min(0.0, float(np.min(rr))) * UM, r_hi * UM)
    if resolved:
        text = (
            f"dimple resolved: depth {format_quantity(depth, 'm', 3)} at r = "
            f"{format_quantity(abs(rr[jm]), 'm', 3)} (noise {format_quantity(noise, 'm', 2)})"
        )
    else:
        text = (
            f"no dimple resolved (h(0) - min h = {format_quantity(depth, 'm', 2)}, "
            f"noise {format_quantity(noise, 'm', 2)})"
        )
    return _Dimple(bool(resolved), depth, noise, float(abs(rr[jm])), ylim, xlim, text)


def central_gap_figure(res, name) -> Figure:
    """Central gap (measured, model, rigid) and central deformation against time."""
    rec = res.analyses[name]
    fig = _page(f"Central gap and deformation vs time: {name}")
    t, r, h = _arr(rec, "t"), _arr(rec, "r"), _arr(rec, "h")
    j = int(np.argmin(np.abs(r)))
    ax = fig.add_subplot(2, 1, 1)
    ax.plot(t, h[:, j] * NM, "o", ms=3, color="0.3", label="measured h(r=0)")
    mh0, rh, rh0 = _arr(rec, "model_h0"), _arr(rec, "rigid_h"), _arr(rec, "rigid_h0")
    if mh0 is not None:
        ax.plot(t, mh0 * NM, "C0-", label="EHD fit")
    if rh0 is not None:
        ax.plot(t, rh0 * NM, "C3--", label="rigid wall (until its run reaches the stop gap)")
    elif rh is not None:
        ax.plot(t, rh[:, j] * NM, "C3--", label="rigid wall")
    hmin = np.nanmin(h, axis=1)
    ax.plot(t, hmin * NM, "x", ms=3, color="C2", label="measured minimum gap")
    ax.set(xlabel="t [s]", ylabel="gap [nm]")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 1, 2)
    w0 = _arr(rec, "model_w0")
    if w0 is not None:
        ax2.plot(t, w0 * NM, "C0-", label="central deformation w0 (EHD fit)")
    rmin = _arr(rec, "model_r_hmin")
    if rmin is not None:
        show = _rmin_shown(rec, rmin)
        ax3 = ax2.twinx()
        n_ok = int(np.sum(np.isfinite(show)))
        ax3.plot(
            t,
            show * UM,
            "C1o-",
            ms=2.5,
            lw=0.8,
            label="radius of the minimum gap (fit), where the dimple is resolved"
            if n_ok
            else "radius of the minimum gap: no dimple resolved above noise",
        )
        ax3.set_ylabel("r of minimum gap [um]")
        r_max = float(np.nanmax(np.abs(r[np.any(np.isfinite(h), axis=0)]))) * UM
        ax3.set_ylim(0, r_max)
        ax3.legend(fontsize=7, loc="lower right")
    ax2.set(xlabel="t [s]", ylabel="w0 [nm]")
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _rmin_shown(rec, rmin):
    """The model's radius of the minimum gap, NaN where it means nothing: where the model
    profile's dimple (h(r=0) - min h) is not above twice the noise of the measured profile,
    and outside the measured r range (the slit)."""
    r, h, mh = _arr(rec, "r"), _arr(rec, "h"), _arr(rec, "model_h")
    out = np.full(np.shape(rmin), np.nan)
    if mh is None:
        return out
    r_max = float(np.nanmax(np.abs(r[np.any(np.isfinite(h), axis=0)])))
    j0 = int(np.argmin(np.abs(r)))
    for i in range(min(len(rmin), mh.shape[0])):
        prof = mh[i]
        if not np.any(np.isfinite(prof)):
            continue
        depth = prof[j0] - np.nanmin(prof)
        if depth > 2.0 * _noise(rec, i) and 0 < rmin[i] <= r_max:
            out[i] = rmin[i]
    return out


def measured_profiles_figure(res, name) -> Figure:
    """Measured profiles only (for runs whose fit is unavailable or failed without arrays)."""
    rec = res.analyses[name]
    fig = _page(f"Measured film profiles: {name}")
    t, r, h = _arr(rec, "t"), _arr(rec, "r"), _arr(rec, "h")
    idx = np.unique(np.linspace(0, t.size - 1, min(6, t.size)).round().astype(int))
    ax = fig.add_subplot(2, 1, 1)
    for c, i in zip(_colors(idx.size), idx):
        ax.plot(r * UM, h[i] * NM, "o-", ms=2.5, lw=0.6, color=c, label=f"t = {t[i]:.1f} s")
    ax.set(xlabel="r [um]", ylabel="h [nm]")
    ax.legend(fontsize=7, ncol=2)
    ax2 = fig.add_subplot(2, 1, 2)
    ax2.plot(t, _arr(rec, "central_gap") * NM, "o", ms=3)
    ax2.set(xlabel="t [s]", ylabel="central gap [nm]")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def feco_figure(res, name) -> Figure:
    """FECO tracing: the reference and one other frame with the traced fringes and orders."""
    rec = res.analyses[name]
    fig = _page(f"FECO fringe tracing: {name}")
    lam = _arr(rec, "column_wavelength")
    x = _arr(rec, "x")
    orders = _arr(rec, "orders").astype(int)
    frames = _arr(rec, "frames").astype(int)
    times = _arr(rec, "frame_times")
    cmap = plt.get_cmap("tab10")
    ref_file = (rec.settings or {}).get("reference_file")
    first = "frame" if ref_file else "reference (contact) frame"
    for k, (img_key, pos_key, what) in enumerate(
        (
            ("image_reference", "position_reference", first),
            ("image_frame", "position_frame", "frame"),
        )
    ):
        ax = fig.add_subplot(3, 1, k + 1)
        img = _arr(rec, img_key)
        lo, hi = np.percentile(img, [1, 99.8])
        ax.imshow(
            img,
            cmap="gray",
            vmin=lo,
            vmax=max(hi, lo + 1),
            aspect="auto",
            interpolation="nearest",
            extent=(-0.5, img.shape[1] - 0.5, x[-1] * UM, x[0] * UM),
        )
        pos = _arr(rec, pos_key)
        for j, n in enumerate(orders):
            ok = np.isfinite(pos[:, j])
            if ok.any():
                ax.plot(pos[ok, j], x[ok] * UM, ".", ms=1.0, color=cmap(int(n) % 10))
                # the order, readable, inside the image next to the fringe's first row
                i0 = np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 8]
                ax.text(
                    pos[i0, j] + 4,
                    x[i0] * UM,
                    f"n = {n}",
                    color="k",
                    fontsize=8,
                    va="center",
                    ha="left",
                    weight="bold",
                    bbox={
                        "boxstyle": "round,pad=0.2",
                        "fc": "white",
                        "ec": cmap(int(n) % 10),
                        "alpha": 0.85,
                    },
                )
        # round wavelengths as ticks, placed at their pixel columns (the calibration is
        # monotonic over the detector)
        px = np.arange(lam.size, dtype=float)
        lam_nm = lam * NM
        order = np.argsort(lam_nm)
        ticks_nm = MaxNLocator(nbins=7, steps=[1, 2, 2.5, 5, 10]).tick_values(
            float(np.min(lam_nm)), float(np.max(lam_nm))
        )
        ticks_nm = ticks_nm[(ticks_nm >= np.min(lam_nm)) & (ticks_nm <= np.max(lam_nm))]
        ax.set_xticks(np.interp(ticks_nm, lam_nm[order], px[order]))
        ax.set_xticklabels([f"{v:g}" for v in ticks_nm])
        ax.set(
            xlabel="wavelength [nm]",
            ylabel="x along the slit [um]",
            title=f"{what} {frames[k]} (t = {times[k]:.4g} s); fringe orders n labelled",
        )
    ax = fig.add_subplot(3, 1, 3)
    ax.axis("off")
    st = rec.statistics
    lines = [
        f"status: {rec.status}: {rec.message}",
        f"orders traced: {', '.join(str(n) for n in orders)}",
        "reference (contact) frame: "
        + (f"from {ref_file}" if ref_file else f"frame {frames[0]} of this stack"),
        f"mica thickness (both sheets): {st.get('mica_thickness', float('nan')) * UM:.4f} um",
        f"points resolved: {100 * st.get('resolved_fraction', float('nan')):.1f} %; "
        f"median h_err {st.get('median_h_err', float('nan')) * NM:.3f} nm",
        f"frames flagged: {int(st.get('flagged_frames', 0))}",
        f"wavelength calibration residual (rms): "
        f"{st.get('calibration_residual_rms', float('nan')) * 1e12:.1f} pm",
    ]
    flagged = (rec.settings or {}).get("flagged_frames") or {}
    for k, why in list(flagged.items())[:6]:
        lines.append(f"  frame {k}: {why}")
    ax.text(
        0.0,
        1.0,
        "\n".join(textwrap.fill(line, 88, subsequent_indent="    ") for line in lines),
        va="top",
        fontsize=8,
        family="monospace",
        transform=ax.transAxes,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


# ----------------------------------------------------------------------------- summary
_SUMMARY_META = frozenset(SUMMARY_FIRST + SUMMARY_LAST)
_SUMMARY_COLUMNS = ["run", "analysis", "curve", "quantity", "value ± std. error", "unit"]
_SUMMARY_ROWS = 52  # table rows per (portrait) page


def _split_unit(col: str) -> tuple[str, str]:
    name, sep, rest = col.partition(" [")
    return (name, rest[:-1]) if sep and rest.endswith("]") else (col, "")


def _summary_quantities(row, columns) -> list[tuple[str, str, str]]:
    """(quantity, value ± error, unit) of one summary row: fit figures, then parameters."""

    def val(c):
        v = row.get(c)
        return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else v

    out = [("status", str(row.get("status", "")), "")]
    if val("model") is not None:
        out.append(("model", str(row["model"]), ""))
    lo, hi = val("fit_range_min [m]"), val("fit_range_max [m]")
    if lo is not None or hi is not None:
        f, u = unit_scale(hi if hi is not None else lo, "m")
        out.append(
            (
                "fit range (D)",
                f"{'-inf' if lo is None else _num(lo / f)} to "
                f"{'inf' if hi is None else _num(hi / f)}",
                u,
            )
        )
    if val("contact [m]") is not None:
        f, u = unit_scale(row["contact [m]"], "m")
        out.append(
            (
                f"contact ({row.get('contact_method', '')})",
                format_value(row["contact [m]"], val("contact_error [m]"), "m").rsplit(" ", 1)[0],
                u,
            )
        )
    for k in ("chisqr", "redchi", "ndata"):
        if val(k) is not None:
            out.append((k, _num(float(row[k])), ""))
    fixed = set(str(row.get("fixed_parameters") or "").split())
    for c in columns:
        if c in _SUMMARY_META or c.startswith("contact_"):
            continue
        name, unit = _split_unit(c)
        if name.endswith("_stderr") or val(c) is None:
            continue
        f, u = unit_scale(float(row[c]), unit)
        if name in fixed:
            out.append((name, f"{_num(float(row[c]) / f)} (fixed)", u))
            continue
        err = val(f"{name}_stderr" + (f" [{unit}]" if unit else ""))
        text = format_value(float(row[c]), None if err is None else float(err), unit)
        number = text[: -len(u)].rstrip() if u and text.endswith(u) else text
        out.append((name, number, u))
    return out


def _summary_rows(df) -> list[list[list[str]]]:
    """Blocks of table rows, one block per row of ``df`` (a fitted curve)."""
    blocks = []
    for _, row in df.iterrows():
        src = str(row.get("source", "")).split("/")[-1]
        curve = f"{src} #{row.get('curve_index', '')}" if src else str(row.get("curve_index", ""))
        block = []
        for q, v, u in _summary_quantities(row.to_dict(), list(df.columns)):
            first = not block
            block.append(
                [
                    str(row.get("run", "")) if first else "",
                    str(row.get("analysis", "")) if first else "",
                    curve if first else "",
                    q,
                    v,
                    u,
                ]
            )
        blocks.append(block)
    return blocks


def summary_table_pages(
    df, title="Experiment summary", rows_per_page=_SUMMARY_ROWS
) -> list[Figure]:
    """The summary as a long table: per fitted curve its status, fit range, contact,
    chi-square and every parameter as one row ``value ± std. error`` with its unit (a value
    and its error share a cell, so they never part); as many pages as needed, a curve's
    block kept on one page when it fits on one."""
    label = (
        f"{title} ({', '.join(sorted(set(map(str, df['experiment']))))})"
        if "experiment" in df
        else title
    )
    if df.empty:
        fig = _page(title)
        fig.text(0.5, 0.5, "no fits in these results", ha="center")
        return [fig]
    pages, current = [], []
    for block in _summary_rows(df):
        if current and len(current) + len(block) > rows_per_page:
            pages.append(current)
            current = []
        while len(block) > rows_per_page:  # a block longer than a page: split by rows
            pages.append(block[:rows_per_page])
            block = block[rows_per_page:]
        current += block
    if current:
        pages.append(current)
    figs = []
    for k, rows in enumerate(pages):
        fig = _page(label + (f" - page {k + 1} of {len(pages)}" if len(pages) > 1 else ""))
        h = _ROW * (len(rows) + 1)
        _table(fig, [0.04, _TOP - 0.01 - h, 0.92, h], rows, _SUMMARY_COLUMNS, fontsize=6.5)
        figs.append(fig)
    return figs
