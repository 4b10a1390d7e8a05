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

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["PAGE", "overview_lines", "overview_top", "overview_page", "fit_table_layout",
           "parameter_table_page", "curves_figure", "contact_figure",
           "force_fit_figure", "components_figure", "conservative_figure", "ehd_curve_figure",
           "profiles_figure", "central_gap_figure", "feco_figure", "summary_table_pages",
           "format_value"]

#: Page size [inch] (A4 portrait).
PAGE = (8.27, 11.69)
NM, NN, UM = 1e9, 1e9, 1e6
_COLORS = plt.get_cmap("viridis")


def _colors(n):
    return [_COLORS(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


def _page(title: str) -> Figure:
    fig = plt.figure(figsize=PAGE)
    fig.suptitle(title, fontsize=13, x=0.06, ha="left", y=0.985)
    return fig


def format_value(value, stderr=None, unit="") -> str:
    """``value ± stderr unit`` with 4 significant digits (``-`` for no error)."""
    v = f"{value:.4g}"
    e = "—" if stderr is None or not np.isfinite(stderr) else f"{stderr:.2g}"
    return f"{v} ± {e} {unit}".rstrip()


def _arr(rec, name):
    a = rec.arrays.get(name)
    return None if a is None else np.asarray(a.values)


# ----------------------------------------------------------------------------- page 1
def overview_lines(res) -> list[str]:
    """The text block of page 1 (see :func:`overview_page`)."""
    conf = dict(res.configuration)
    lines = [f"experiment       {conf.get('experiment', '?')}",
             f"run              {conf.get('run', '?')}",
             f"results file     {res.path.name}",
             f"created          {res.created}",
             f"package version  ehd_pipeline {res.package_version}",
             f"configuration    sha256 {res.configuration_sha256}", ""]
    exp = conf.get("experiment_yaml", {})
    if exp:
        lines.append(f"instrument       {exp.get('instrument', '?')}")
        probe = exp.get("probe", {})
        if "radius" in probe:
            lines.append(f"probe radius     {probe['radius'] * UM:.4g} um "
                         f"{probe.get('material', '')}")
        fluid = exp.get("fluid", {})
        fl = [f"{fluid.get('name', '')}".strip()]
        if "viscosity" in fluid:
            fl.append(f"viscosity {fluid['viscosity']:.4g} Pa s")
        if "temperature" in fluid:
            fl.append(f"T {fluid['temperature']:.5g} K")
        if "electrolyte_concentration" in fluid:
            fl.append(f"I {fluid['electrolyte_concentration']:.4g} mol/m^3")
        lines.append("fluid            " + ", ".join(x for x in fl if x))
        wall = exp.get("wall", {})
        if wall:
            lines.append("wall             " + ", ".join(f"{k} {v}" for k, v in wall.items()))
        if exp.get("metadata"):
            lines.append("overrides        " + ", ".join(f"{k} = {v:g}" if isinstance(v, float)
                                                     else f"{k} = {v}"
                                                     for k, v in exp["metadata"].items()))
    lines += ["", "input files (sha256)"]
    for f in conf.get("inputs", []):
        lines.append(f"  {f['path']}  [{f.get('format', '?')}, {f.get('n_measurements', '?')} "
                     f"measurement(s)]")
        lines.append(f"      {f['sha256']}")
    lines += ["", "analyses"]
    for name, rec in res.analyses.items():
        lines.append(f"  {name:<28s} {rec.status}")
        if rec.message and rec.status != "success":
            for part in textwrap.wrap(rec.message, 86):
                lines.append(f"      {part}")
    return lines


def overview_top(res) -> float:
    """Where the fit tables of page 1 start (below the text block), as a page fraction."""
    return 0.955 - _LINE * (len(overview_lines(res)) + 1)


def overview_page(res, title: str, fits=()) -> Figure:
    """Page 1: metadata and provenance (experiment, run, files with sha256, package version,
    configuration hash, every analysis with its status), then the tables of ``fits``
    (parameters with standard errors and units, fit status)."""
    fig = _page(title)
    fig.text(0.06, 0.955, "\n".join(overview_lines(res)), family="monospace", fontsize=7.5,
             va="top")
    if fits:
        _draw_fit_tables(fig, res, fits, overview_top(res))
    return fig


def _parameter_rows(rec):
    rows = []
    vary = dict(rec.settings).get("vary", {})
    free = set(dict(rec.settings).get("free", []))
    for name, p in rec.parameters.items():
        fixed = (p.stderr is None) if not vary else not vary.get(name, p.stderr is not None)
        if name in free:
            fixed = False
        rows.append([name, f"{p.value:.5g}", "—" if p.stderr is None else f"{p.stderr:.2g}",
                     p.unit or "—", "fixed" if fixed else "fitted"])
    return rows


_LINE = 7.5 * 1.25 / 72.0 / PAGE[1]   # height of a 7.5 pt text line, as a page fraction
_ROW = 0.0165                        # height of a table row, as a page fraction


def _fit_block_height(rec) -> float:
    msg = textwrap.fill(rec.message or "", 110)
    return 0.02 + _LINE * (2 + msg.count("\n")) + _ROW * (len(rec.parameters) + 1) + 0.025


def fit_table_layout(res, names, first_top: float) -> list[list[str]]:
    """Which fit tables go on which page: the first page's space starts at ``first_top``."""
    pages, current, y = [], [], first_top
    for name in names:
        h = _fit_block_height(res.analyses[name])
        if current and y - h < 0.04:
            pages.append(current)
            current, y = [], 0.95
        current.append(name)
        y -= h
    if current:
        pages.append(current)
    return pages


def _draw_fit_tables(fig, res, names, y):
    for name in names:
        rec = res.analyses[name]
        stats = dict(rec.statistics)
        extra = ", ".join(f"{k} = {stats[k]:.4g}" for k in ("chisqr", "redchi", "ndata")
                          if k in stats)
        fig.text(0.06, y, f"{name}: fit status {rec.status}", fontsize=10, weight="bold",
                 va="top")
        y -= 0.02
        msg = textwrap.fill(rec.message or "", 110)
        fig.text(0.06, y, (extra + "\n" if extra else "") + msg, fontsize=7.5, va="top")
        y -= _LINE * (2 + msg.count("\n"))
        rows = _parameter_rows(rec)
        if rows:
            h = _ROW * (len(rows) + 1)
            ax = fig.add_axes([0.06, max(y - h, 0.01), 0.88, h])
            ax.axis("off")
            tab = ax.table(cellText=rows, colLabels=["parameter", "value", "std. error", "unit",
                                                     ""],
                           loc="upper left", cellLoc="left", colLoc="left",
                           colWidths=[0.38, 0.18, 0.16, 0.14, 0.12], bbox=[0, 0, 1, 1])
            tab.auto_set_font_size(False)
            tab.set_fontsize(7.5)
            y -= h
        y -= 0.025
    return y


def parameter_table_page(res, names) -> Figure:
    """Fitted parameters with standard errors and units, fit status (continuation pages)."""
    fig = _page("Fitted parameters (continued)")
    _draw_fit_tables(fig, res, names, 0.95)
    return fig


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
        ax1.plot(base * UM, m.deflection * NM, lw=0.6, color=c,
                 label=_curve_label(res, i), rasterized=True)
        sep, f = _arr(rec, "separation"), _arr(rec, "force")
        app = _arr(rec, "approach")
        if sep is None or f is None:
            continue
        app = np.ones(sep.size, bool) if app is None else app.astype(bool)
        ax2.plot(sep[app] * NM, f[app] * NN, lw=0.6, color=c)
        ax2.plot(sep[~app] * NM, f[~app] * NN, lw=0.6, color=c, ls="--")
        pos = app & (sep > 0) & (f > 0)
        ax3.loglog(sep[pos] * NM, f[pos] * NN, ".", ms=1.5, rasterized=True, color=c)
    ax1.set(xlabel="piezo height [um]", ylabel="raw deflection [nm]",
            title="raw data (as read from the files)")
    ax1.legend(fontsize=7)
    ax2.set(xlabel="separation D [nm]", ylabel="force [nN]",
            title="corrected: baseline (offset, tilt) removed, D from the contact point; "
                  "dashed = retract")
    ax2.set_xlim(-20, None)
    ax3.set(xlabel="separation D [nm]", ylabel="force [nN]",
            title="approach, log scale (positive forces)")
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
            line = ax.axvline(xc, ls=s, lw=1.0, color=f"C{list(contacts).index(method)}",
                              label=f"{method}: {xc:+.2f} ± {err} nm (tip {p.value * UM:.5f} um)")
            if p.stderr:
                ax.axvspan(xc - p.stderr * NM, xc + p.stderr * NM, alpha=0.15,
                           color=line.get_color())
        ax.set_xlim(-30, 150)
        sel = (x > -30) & (x < 150)
        if np.any(sel):
            lo, hi = np.min(f[app][sel]) * NN, np.max(f[app][sel]) * NN
            ax.set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        ax.set(xlabel=f"tip position - {next(iter(contacts), 'first point')} contact [nm]",
               ylabel="force [nN]",
               title=_curve_label(res, rec.measurements[0]))
        ax.title.set_fontsize(8)
        ax.legend(fontsize=6, loc="upper right")
        errs = dict(rec.settings).get("contact_errors", {})
        if errs:
            ax.text(0.02, 0.02, "\n".join(textwrap.fill(f"{m} failed: {e}", 60)
                                          for m, e in errs.items()),
                    transform=ax.transAxes, fontsize=5.5, color="C3", va="bottom")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def force_fit_figure(res, name) -> Figure:
    """The global fit over the data, with residuals, per curve and segment."""
    rec = res.analyses[name]
    fig = _page(f"Fit over the data: {name} ({rec.status})")
    gs = fig.add_gridspec(4, 1, height_ratios=[3, 1, 3, 1], hspace=0.35)
    sep, f, mf = _arr(rec, "separation"), _arr(rec, "force"), _arr(rec, "model_force")
    ci, seg = _arr(rec, "curve_index"), _arr(rec, "segment")
    res_ = _arr(rec, "residual")
    ci = np.zeros(sep.size, int) if ci is None else ci.astype(int)
    seg = np.zeros(sep.size, int) if seg is None else seg.astype(int)
    curves = sorted(set(ci.tolist()))
    cols = dict(zip(curves, _colors(len(curves))))
    ax = fig.add_subplot(gs[0])
    axr = fig.add_subplot(gs[1], sharex=ax)
    axl = fig.add_subplot(gs[2])
    axlr = fig.add_subplot(gs[3], sharex=axl)
    for c in curves:
        for s, mk in ((0, "."), (1, "x")):
            m = (ci == c) & (seg == s)
            if not np.any(m):
                continue
            o = np.argsort(sep[m])
            lab = _curve_label(res, c) + (" approach" if s == 0 else " retract")
            ax.plot(sep[m] * NM, f[m] * NN, mk, ms=1.5, rasterized=True, color=cols[c],
                    alpha=0.6, label=lab)
            ax.plot(sep[m][o] * NM, mf[m][o] * NN, "-", lw=0.9, color=cols[c])
            axr.plot(sep[m] * NM, res_[m] * NN, mk, ms=1.0, rasterized=True, color=cols[c])
            pos = m & (f > 0) & (mf > 0)
            o2 = np.argsort(sep[pos])
            axl.loglog(sep[pos] * NM, f[pos] * NN, mk, ms=1.5, rasterized=True, color=cols[c],
                       alpha=0.6)
            axl.loglog(sep[pos][o2] * NM, mf[pos][o2] * NN, "-", lw=0.9, color=cols[c])
            axlr.semilogx(sep[m] * NM, res_[m] * NN, mk, ms=1.0, rasterized=True, color=cols[c])
    ax.set(ylabel="force [nN]", title="data (points) and global fit (lines)")
    ax.legend(fontsize=6, ncol=2)
    axr.set(xlabel="separation D [nm]", ylabel="data - fit [nN]")
    axl.set(ylabel="force [nN]", title="log scale (where data and model are > 0)")
    axlr.set(xlabel="separation D [nm]", ylabel="data - fit [nN]")
    for a in (axr, axlr):
        a.axhline(0, color="k", lw=0.5)
    return fig


def components_figure(res, name) -> Figure:
    """The decoupled components: hydrodynamic, drag, conservative (and baseline) per curve."""
    rec = res.analyses[name]
    fig = _page(f"Decoupled force components: {name}")
    sep = _arr(rec, "separation")
    ci = _arr(rec, "curve_index").astype(int)
    seg = _arr(rec, "segment")
    seg = np.zeros(sep.size, int) if seg is None else seg.astype(int)
    kinds = [k for k in ("hydrodynamic", "drag", "conservative", "baseline")
             if f"component_{k}" in rec.arrays]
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
                    ax.plot(sep[m][o] * NM, comp[m][o] * NN, ls, lw=0.9, color=cols[c],
                            label=_curve_label(res, c) if s == 0 else None)
        ax.set(ylabel=f"{kind} [nN]")
        ax.axhline(0, color="k", lw=0.4)
        if kind in ("hydrodynamic", "conservative"):
            ax.set_xscale("log")
    axes[0].legend(fontsize=6)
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
        ax.errorbar(cd * NM, _arr(rec, "check_force_model_free") * NN,
                    yerr=_arr(rec, "check_stderr_model_free") * NN, fmt="o", ms=3, color="C1",
                    label="model-free (two velocities, extrapolated to v = 0)")
        stats = dict(rec.statistics)
        if "check_p_value" in stats:
            ax.text(0.98, 0.6, f"cross-check: chi2 = {stats.get('check_chi2', np.nan):.3g}, "
                    f"ndof = {stats.get('check_ndof', np.nan):.0f}, "
                    f"p = {stats['check_p_value']:.3g}", transform=ax.transAxes, ha="right",
                    fontsize=7)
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
    ax2.set(xlabel="separation D [nm]", ylabel="|F_s| [nN]",
            title="log scale: an exponential double layer is a straight line")
    ax2.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def ehd_curve_figure(res, name) -> Figure:
    """EHD fit of one approach: data, model, rigid prediction, residuals, deformation."""
    rec = res.analyses[name]
    fig = _page(f"EHD fit: {name} ({rec.status})")
    sep, f = _arr(rec, "separation"), _arr(rec, "force")
    mf, rf, r = _arr(rec, "model_force"), _arr(rec, "rigid_force"), _arr(rec, "residual")
    gs = fig.add_gridspec(4, 1, height_ratios=[3, 1, 3, 2], hspace=0.4)
    ax = fig.add_subplot(gs[0])
    ci = _arr(rec, "curve_index")
    if ci is not None:
        ax.remove()
        return _ehd_global_figure(res, name, fig, rec, gs, ci.astype(int))
    o = np.argsort(sep)
    ax.plot(sep * NM, f * NN, ".", ms=2, rasterized=True, color="0.4", label="data")
    if mf is not None:
        ax.plot(sep[o] * NM, mf[o] * NN, "C0-", label="EHD model (fit)")
    if rf is not None:
        ax.plot(sep[o] * NM, rf[o] * NN, "C3--", label="rigid wall, same fluid and drive")
    ax.set(ylabel="force [nN]", title=_curve_label(res, rec.measurements[0])
           if rec.measurements else "")
    ax.legend(fontsize=7)
    axr = fig.add_subplot(gs[1], sharex=ax)
    if r is not None:
        axr.plot(sep * NM, r, ".", ms=1.5, rasterized=True, color="C0")
    axr.axhline(0, color="k", lw=0.4)
    axr.set(xlabel="separation D [nm]", ylabel="(fit - data)/sigma")
    axl = fig.add_subplot(gs[2])
    pos = f > 0
    axl.loglog(sep[pos] * NM, f[pos] * NN, ".", ms=2, rasterized=True, color="0.4")
    if mf is not None:
        axl.loglog(sep[o] * NM, np.abs(mf[o]) * NN, "C0-")
    if rf is not None:
        axl.loglog(sep[o] * NM, np.abs(rf[o]) * NN, "C3--")
    axl.set(xlabel="separation D [nm]", ylabel="force [nN]", title="log scale")
    axd = fig.add_subplot(gs[3])
    md, w0 = _arr(rec, "model_separation"), _arr(rec, "model_central_deformation")
    if md is not None and w0 is not None:
        axd.plot(md * NM, w0 * NM, "C2-")
        axd.set(xlabel="separation D [nm] (best-fit run)", ylabel="central deformation w0 [nm]")
    return fig


def _ehd_global_figure(res, name, fig, rec, gs, ci) -> Figure:
    """The global EHD fit over several curves: one colour per curve (speed)."""
    sep, f = _arr(rec, "separation"), _arr(rec, "force")
    mf, rf, r = _arr(rec, "model_force"), _arr(rec, "rigid_force"), _arr(rec, "residual")
    vel = _arr(rec, "velocity")
    curves = sorted(set(ci.tolist()))
    cols = _colors(len(curves))
    ax = fig.add_subplot(gs[0])
    axr = fig.add_subplot(gs[1], sharex=ax)
    axl = fig.add_subplot(gs[2])
    axd = fig.add_subplot(gs[3])
    for c, i in zip(cols, curves):
        m = ci == i
        o = np.argsort(sep[m])
        s_, f_ = sep[m][o], f[m][o]
        v = f", {vel[m][0] * 1e6:.3g} um/s" if vel is not None else ""
        lab = f"curve {i}{v}"
        ax.plot(s_ * NM, f_ * NN, ".", ms=1.5, rasterized=True, color=c, alpha=0.5)
        ax.plot(s_ * NM, mf[m][o] * NN, "-", color=c, label=f"{lab}: EHD fit")
        ax.plot(s_ * NM, rf[m][o] * NN, "--", color=c, lw=0.8)
        axr.plot(sep[m] * NM, r[m], ".", ms=1, rasterized=True, color=c)
        pos = f_ > 0
        axl.loglog(s_[pos] * NM, f_[pos] * NN, ".", ms=1.5, rasterized=True, color=c,
                   alpha=0.5)
        axl.loglog(s_ * NM, np.abs(mf[m][o]) * NN, "-", color=c)
        axl.loglog(s_ * NM, np.abs(rf[m][o]) * NN, "--", color=c, lw=0.8)
        md = _arr(rec, f"model_separation_{i}")
        w0 = _arr(rec, f"model_central_deformation_{i}")
        if md is not None and w0 is not None:
            axd.plot(md * NM, w0 * NM, "-", color=c, label=lab)
    ax.plot([], [], "k--", lw=0.8, label="rigid wall (dashed), same fluid and drives")
    ax.set(ylabel="force [nN]", title=f"global fit over {len(curves)} curves: shared "
           "modulus and zero of separation")
    ax.legend(fontsize=6)
    axr.axhline(0, color="k", lw=0.4)
    axr.set(xlabel="separation D [nm] (common frame)", ylabel="(fit - data)/sigma")
    axl.set(xlabel="separation D [nm]", ylabel="force [nN]", title="log scale")
    axd.set(xlabel="separation D [nm] (best-fit runs)", ylabel="central deformation w0 [nm]")
    axd.legend(fontsize=6)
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
    ax.set(xlabel="r [um]", ylabel="film thickness h [nm]",
           title="points: measured (FECO); lines: EHD fit; dotted: rigid wall")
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
        elif ok.size:   # the rigid film reached the solver's stop gap earlier
            k = ok[-1]
            ax2.plot(r * UM, rh[k] * NM, "C3--",
                     label=f"rigid wall at t = {t[k]:.1f} s (its run ends there, at the stop gap)")
    ax2.set(xlabel="r [um]", ylabel="h [nm]", title="last profile (dimple: minimum off the axis)")
    ax2.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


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
        ax3 = ax2.twinx()
        ax3.plot(t, rmin * UM, "C1:", label="radius of the minimum gap (fit)")
        ax3.set_ylabel("r of minimum gap [um]")
        ax3.legend(fontsize=7, loc="lower right")
    ax2.set(xlabel="t [s]", ylabel="w0 [nm]")
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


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
    for k, (img_key, pos_key, what) in enumerate(
            (("image_reference", "position_reference", "reference (contact) frame"),
             ("image_frame", "position_frame", "frame"))):
        ax = fig.add_subplot(3, 1, k + 1)
        img = _arr(rec, img_key)
        lo, hi = np.percentile(img, [1, 99.8])
        ax.imshow(img, cmap="gray", vmin=lo, vmax=max(hi, lo + 1), aspect="auto",
                  interpolation="nearest",
                  extent=(-0.5, img.shape[1] - 0.5, x[-1] * UM, x[0] * UM))
        pos = _arr(rec, pos_key)
        for j, n in enumerate(orders):
            ok = np.isfinite(pos[:, j])
            if ok.any():
                ax.plot(pos[ok, j], x[ok] * UM, ".", ms=1.0, color=cmap(int(n) % 10))
                i0 = np.flatnonzero(ok)[0]
                ax.text(pos[i0, j], x[i0] * UM, f" {n}", color=cmap(int(n) % 10), fontsize=7,
                        va="top")
        ticks = np.linspace(0, lam.size - 1, 6)
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{np.interp(t, np.arange(lam.size), lam) * NM:.1f}" for t in ticks])
        ax.set(xlabel="wavelength [nm]", ylabel="x along the slit [um]",
               title=f"{what} {frames[k]} (t = {times[k]:.4g} s); fringe orders labelled")
    ax = fig.add_subplot(3, 1, 3)
    ax.axis("off")
    st = rec.statistics
    lines = [f"status: {rec.status}: {rec.message}",
             f"orders traced: {', '.join(str(n) for n in orders)}",
             f"mica thickness (both sheets): {st.get('mica_thickness', float('nan')) * UM:.4f} um",
             f"points resolved: {100 * st.get('resolved_fraction', float('nan')):.1f} %; "
             f"median h_err {st.get('median_h_err', float('nan')) * NM:.3f} nm",
             f"frames flagged: {int(st.get('flagged_frames', 0))}",
             f"wavelength calibration residual (rms): "
             f"{st.get('calibration_residual_rms', float('nan')) * 1e12:.1f} pm"]
    flagged = (rec.settings or {}).get("flagged_frames") or {}
    for k, why in list(flagged.items())[:6]:
        lines.append(f"  frame {k}: {why}")
    ax.text(0.0, 1.0, "\n".join(textwrap.fill(line, 110) for line in lines), va="top",
            fontsize=8, family="monospace", transform=ax.transAxes)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


# ----------------------------------------------------------------------------- summary
def summary_table_pages(df, title="Experiment summary", rows_per_page=28) -> list[Figure]:
    """The summary table over as many landscape pages as needed (parameters in columns)."""
    if df.empty:
        fig = plt.figure(figsize=PAGE[::-1])
        fig.suptitle(title)
        fig.text(0.5, 0.5, "no fits in these results", ha="center")
        return [fig]
    keep = [c for c in df.columns if c not in ("message", "sha256", "configuration_sha256",
                                               "package_version", "results")]
    fixed = {"experiment", "run", "analysis", "source", "curve_index", "status"}
    params = [c for c in keep if c not in fixed and not c.startswith("contact_")]
    pages = []
    chunk = 8  # parameter columns per page
    groups = [params[i:i + chunk] for i in range(0, len(params), chunk)] or [[]]
    for g in groups:
        cols = [c for c in ("run", "analysis", "source", "curve_index", "status") if c in df] + g
        for start in range(0, len(df), rows_per_page):
            part = df.iloc[start:start + rows_per_page]
            fig = plt.figure(figsize=PAGE[::-1])
            fig.suptitle(f"{title} ({', '.join(sorted(set(map(str, df['experiment']))))})",
                         fontsize=11, x=0.04, ha="left")
            ax = fig.add_axes([0.02, 0.03, 0.96, 0.88])
            ax.axis("off")
            cells = [[_cell(v) for v in row] for row in part[cols].itertuples(index=False)]
            tab = ax.table(cellText=cells, colLabels=[c.replace(" [", "\n[") for c in cols],
                           loc="upper left", cellLoc="left")
            tab.auto_set_font_size(False)
            tab.set_fontsize(6)
            tab.scale(1.0, 1.6)
            pages.append(fig)
    return pages


def _cell(v):
    if isinstance(v, float):
        return "" if not np.isfinite(v) else f"{v:.4g}"
    s = str(v)
    return s if len(s) <= 28 else "…" + s[-27:]
