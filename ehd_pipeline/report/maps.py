"""Report page of a map fit: parameter maps (images with colour bars and units) and histograms.

One page per ``map-<model>`` record: the contact point and up to five fitted
parameters (those with a standard error somewhere), each as an image over the
grid's physical size (um on the axes when the size is recorded, grid indices
otherwise; NaN cells are blank) with its histogram beside it, the count of
every status and the record's message (one curve per status with the reason it was not
fitted, e.g. the map screen's ``compliant_sample`` or ``no_signal``).
"""

from __future__ import annotations

import textwrap

import numpy as np

from .figures import _arr, _page

_UNIT_SCALE = {
    "m": (1e9, "nm"),
    "N s/m": (1e6, "uN s/m"),
    "J": (1e21, "zJ"),
    "V": (1e3, "mV"),
    "N": (1e9, "nN"),
    "Pa": (1e-3, "kPa"),
    "N/m": (1.0, "N/m"),
}


def map_figure(res, name):
    """The parameter maps of one map record."""
    rec = res.analyses[name]
    st = rec.statistics
    fig = _page(f"Parameter maps: {name}")
    free = [p for p in rec.settings.get("free", []) if p in rec.arrays][:5]
    shown = ["contact"] + free
    nx, ny = int(st.get("grid_shape_x", 1)), int(st.get("grid_shape_y", 1))
    sx, sy = st.get("grid_size_x"), st.get("grid_size_y")
    extent = (0, sx * 1e6, 0, sy * 1e6) if sx and sy else (-0.5, nx - 0.5, -0.5, ny - 0.5)
    axis_label = ("x [um]", "y [um]") if sx and sy else ("grid x", "grid y")
    rows = len(shown)
    gs = fig.add_gridspec(
        rows + 1,
        2,
        width_ratios=(1.3, 1),
        hspace=0.55,
        wspace=0.35,
        left=0.1,
        right=0.95,
        top=0.92,
        bottom=0.05,
        height_ratios=[1] * rows + [0.35],
    )
    for k, p in enumerate(shown):
        a = rec.arrays[p]
        scale, unit = _UNIT_SCALE.get(a.unit, (1.0, a.unit))
        v = _arr(rec, p) * scale
        ax = fig.add_subplot(gs[k, 0])
        im = ax.imshow(
            v, origin="lower", extent=extent, aspect="auto", cmap="viridis", interpolation="nearest"
        )
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(f"{p} [{unit}]" if unit else p, fontsize=7)
        ax.set_xlabel(axis_label[0], fontsize=7)
        ax.set_ylabel(axis_label[1], fontsize=7)
        ax.tick_params(labelsize=7)
        hx = fig.add_subplot(gs[k, 1])
        finite = v[np.isfinite(v)]
        if finite.size:
            hx.hist(finite, bins=min(30, max(5, finite.size // 3)), color="C0")
        hx.set_xlabel(f"{p} [{unit}]" if unit else p, fontsize=7)
        hx.set_ylabel("curves", fontsize=7)
        hx.tick_params(labelsize=7)
        hx.set_title(f"{finite.size} of {nx * ny} grid points", fontsize=7)
    codes = rec.settings.get("status_codes", [])
    counts = ", ".join(f"{c}: {int(st[f'count_{c}'])}" for c in codes if f"count_{c}" in st)
    tx = fig.add_subplot(gs[rows, :])
    tx.axis("off")
    # the counts, then why curves were not fitted (the record's message names one curve
    # per status with its reason), wrapped to the page and cut to a few lines
    why = textwrap.wrap(rec.message or "", 120)
    text = "\n".join(
        textwrap.wrap(f"status of the {int(st.get('n_curves', 0))} curves: {counts}", 120)
        + why[:6]
        + (["..."] if len(why) > 6 else [])
    )
    tx.text(0, 0.5, text, fontsize=7, va="center")
    return fig
