"""Report page of one indentation fit (a ``fit-<model>`` record written by
:func:`ehd_pipeline.analysis.indentation.fit_indentation`).

The page: a text block (the curve, the model and its sample correction, E with its
standard error, the contact point, the maximum indentation, the fixed values, the fit's
statistics and message, how the model was chosen and the fit's notes), then the force
against the indentation near the contact (the whole segment's data, the fitted points,
the model, the fitted range shaded and the contact point marked), the residual
((data - model) / sigma) and the whole segment with the fitted range.

Indentation is positive into the sample: ``indentation = zero_offset - separation`` in
the preprocessing frame (the record's ``indentation`` array; the whole segment's
``curve_separation`` is converted with the same offset).
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure

from .figures import (
    NM,
    NN,
    _arr,
    _curve_label,
    _num,
    _page,
    _residual,
    format_quantity,
    format_value,
)

__all__ = ["INDENTATION_METHOD", "is_indentation_fit", "indentation_fit_figure"]

#: ``settings["method"]`` of the records this page shows.
INDENTATION_METHOD = "ehd_pipeline.analysis.indentation.fit_indentation"

_WIDTH = 118  # characters of 7 pt text across the page
_SHADE = dict(color="C0", alpha=0.08, lw=0)


def is_indentation_fit(rec) -> bool:
    """Whether a record is a single-curve indentation fit with its arrays."""
    return (
        dict(rec.settings).get("method") == INDENTATION_METHOD
        and "force" in rec.arrays
        and ("indentation" in rec.arrays or "separation" in rec.arrays)
    )


def _offset(rec):
    """``zero_offset`` [m] with ``indentation = offset - separation`` (from the arrays,
    else the parameter); NaN when neither gives it."""
    ind, sep = _arr(rec, "indentation"), _arr(rec, "separation")
    if ind is not None and sep is not None and ind.size and ind.size == sep.size:
        d = ind + sep
        d = d[np.isfinite(d)]
        if d.size:
            return float(np.median(d))
    p = rec.parameters.get("zero_offset")
    return float(p.value) if p is not None and np.isfinite(p.value) else np.nan


def _p(rec, name):
    return rec.parameters.get(name)


def _lines(res, rec) -> list[str]:
    """The text block of the page, wrapped."""
    st = dict(rec.settings)
    stats = dict(rec.statistics)
    out = []

    def add(label, text):
        out.extend(
            textwrap.wrap(
                f"{label}: {text}",
                _WIDTH,
                subsequent_indent="    ",
                break_on_hyphens=False,
            )
        )

    if rec.measurements and len(res.measurements) > rec.measurements[0]:
        add("curve", _curve_label(res, rec.measurements[0]))
    model = st.get("model", "?")
    add(
        "model",
        f"{model} (sample {st.get('sample', 'half_space')}, {st.get('segment', '?')} segment, "
        f"contact {st.get('contact', 'fit')}, weighting {st.get('weighting', '?')})",
    )
    E = _p(rec, "youngs_modulus")
    if E is not None:
        add("Young's modulus", f"E = {format_value(E.value, E.stderr, E.unit)} (statistical)")
    for name in ("work_of_adhesion",):
        p = _p(rec, name)
        if p is not None and p.role == "fitted":
            add(name.replace("_", " "), format_value(p.value, p.stderr, p.unit))
    cp, z = _p(rec, "contact_point"), _p(rec, "zero_offset")
    contact = []
    if z is not None:
        contact.append(
            f"at separation {format_value(z.value, z.stderr, 'm')} of the preprocessing frame"
        )
    if cp is not None:
        contact.append(f"tip position {format_value(cp.value, cp.stderr, 'm')}")
    if contact:
        add("contact point", "; ".join(contact))
    mi = _p(rec, "max_indentation")
    if mi is not None:
        add("max. indentation", format_quantity(mi.value, "m"))
    fixed = [
        f"{n} = {format_quantity(p.value, p.unit)}"
        for n, p in rec.parameters.items()
        if p.role == "fixed"
    ]
    if fixed:
        add("fixed", ", ".join(fixed))
    fit = [f"status {rec.status}"]
    for k, label in (("redchi", "reduced chi-square"), ("ndata", "points")):
        if k in stats and np.isfinite(stats[k]):
            fit.append(f"{label} {_num(stats[k], 4)}")
    fs = st.get("fitted_separation")
    if fs and len(fs) == 2:
        fit.append(
            f"fitted separations {format_quantity(fs[0], 'm')} to {format_quantity(fs[1], 'm')}"
        )
    limits = [
        f"{k.replace('_', ' ')} {format_quantity(st[k], u)}"
        for k, u in (("max_indentation", "m"), ("max_force", "N"))
        if st.get(k) is not None
    ]
    if limits:
        fit.append("limited to " + ", ".join(limits))
    add("fit", "; ".join(fit))
    if rec.message:
        add("message", rec.message)
    choice = st.get("model_choice")
    if isinstance(choice, dict) and choice:
        add(f"model chosen by {choice.get('by', '?')}", str(choice.get("reason", "")))
    notes = [str(n) for n in st.get("notes") or ()]
    add("notes", "; ".join(notes) if notes else "none")
    return out


def indentation_fit_figure(res, name) -> Figure:
    """The indentation fit of one curve: force against indentation, residual, whole segment."""
    rec = res.analyses[name]
    st = dict(rec.settings)
    model = st.get("model", "?")
    fig = _page(f"Indentation fit: {name} ({rec.status})")
    lines = _lines(res, rec)
    fs = 7.0 if len(lines) <= 14 else max(5.0, 7.0 * 14 / len(lines))
    fig.text(0.06, 0.958, "\n".join(lines), fontsize=fs, va="top", family="monospace")
    top = 0.958 - len(lines) * fs * 1.25 / 72 / fig.get_figheight() - 0.04
    gs = fig.add_gridspec(
        3,
        1,
        height_ratios=(3, 1.1, 1.7),
        hspace=0.42,
        left=0.1,
        right=0.95,
        top=min(0.8, top),
        bottom=0.05,
    )
    z = _offset(rec)
    sep, f = _arr(rec, "separation"), _arr(rec, "force")
    ind = _arr(rec, "indentation")
    if ind is None and sep is not None and np.isfinite(z):
        ind = z - sep
    mf = _arr(rec, "model_force")
    csep, cf = _arr(rec, "curve_separation"), _arr(rec, "curve_force")
    cind = z - csep if (csep is not None and cf is not None and np.isfinite(z)) else None
    r, rlabel = _residual(rec)
    base = _p(rec, "baseline_offset")
    f0 = base.value if base is not None and np.isfinite(base.value) else 0.0
    have = ind is not None and f is not None and ind.size > 0
    lo, hi = (float(np.nanmin(ind)), float(np.nanmax(ind))) if have else (np.nan, np.nan)

    def decorate(ax, legend=True):
        if have:
            ax.axvspan(lo * NM, hi * NM, **_SHADE, label="fitted range")
        ax.axvline(0, color="k", lw=0.6, ls=":")
        ax.plot(
            [0],
            [f0 * NN],
            marker="D",
            ms=6,
            mfc="none",
            mec="C2",
            mew=1.5,
            ls="none",
            label="contact point",
        )

    # force against indentation near the contact
    ax = fig.add_subplot(gs[0], gid="indentation")
    if cind is not None:
        ax.plot(cind * NM, cf * NN, ".", ms=1.5, color="0.75", rasterized=True, label="data")
    if have:
        ax.plot(ind * NM, f * NN, ".", ms=2, color="0.35", rasterized=True, label="data fitted")
        if mf is not None:
            o = np.argsort(ind)
            ax.plot(ind[o] * NM, mf[o] * NN, "C3-", lw=1.3, label=f"{model} model (fit)")
    decorate(ax)
    if have and hi > 0:  # as far out of contact as into the sample
        x0 = -max(hi, 0.0)
        x1 = 1.05 * hi
        ax.set_xlim(x0 * NM, x1 * NM)
        xs = [ind] + ([cind] if cind is not None else [])
        fs_ = [f] + ([cf] if cf is not None else [])
        yy = np.concatenate([fy[(xi >= x0) & (xi <= x1)] for xi, fy in zip(xs, fs_)]) * NN
        yy = yy[np.isfinite(yy)]
        if yy.size:
            pad = 0.05 * (yy.max() - yy.min() or 1.0)
            ax.set_ylim(yy.min() - pad, yy.max() + pad)
    ax.set(xlabel="indentation [nm] (into the sample: > 0)", ylabel="force [nN]")
    ax.set_title("force against indentation near the contact", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    # residual
    axr = fig.add_subplot(gs[1], sharex=ax, gid="residual")
    if have and r is not None and r.size == ind.size:
        axr.plot(ind * NM, r, ".", ms=1.5, color="C0", rasterized=True, label="data - model")
    axr.axhline(0, color="k", lw=0.4)
    if have:
        axr.axvspan(lo * NM, hi * NM, **_SHADE)
    axr.axvline(0, color="k", lw=0.6, ls=":")
    axr.set(xlabel="indentation [nm]", ylabel=rlabel)
    axr.yaxis.label.set_size(7)
    # the whole segment
    axw = fig.add_subplot(gs[2], gid="segment")
    if cind is not None:
        axw.plot(cind * NM, cf * NN, ".", ms=1.2, color="0.6", rasterized=True, label="data")
    if have and mf is not None:
        o = np.argsort(ind)
        axw.plot(ind[o] * NM, mf[o] * NN, "C3-", lw=1.0, label=f"{model} model (fit)")
    decorate(axw)
    axw.set(xlabel="indentation [nm]", ylabel="force [nN]")
    axw.set_title(f"the whole {st.get('segment', '')} segment".replace("  ", " "), fontsize=9)
    axw.legend(fontsize=7, loc="upper left")
    return fig
