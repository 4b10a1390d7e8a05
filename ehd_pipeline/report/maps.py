"""Report page of a map fit: parameter maps (images with colour bars and units), the status
of every grid point, histograms and, for an indentation map, example curves.

One page per ``map-<model>`` record. Every image is drawn on equal-aspect axes over the
grid's physical size (um on the axes when the size is recorded, grid indices otherwise;
NaN cells are blank), and the status map shows every grid point's status in a fixed
categorical colour with a legend of the statuses present.

* An indentation map (Young's modulus maps: ``max_indentation`` among the arrays or an
  indentation model): E on a logarithmic colour scale (kPa or MPa, as the values need),
  the status map, the histogram of E in logarithmic bins with its median and
  interquartile range, the maximum indentation and three example curves (force against
  indentation, data and model, from the record's ``example_<j>_*`` arrays), each named by
  its grid position and E.
* A force-model map: the contact point and up to five fitted parameters (those with a
  standard error somewhere), each as an image with its histogram beside it, then the
  status map.

Below them, the count of every status, how the model was chosen and the record's message
(one curve per status with the reason it was not fitted, e.g. the map screen's
``compliant_sample`` or ``no_signal``), wrapped to the page, never cut.
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
from matplotlib.patches import Patch
from matplotlib.ticker import NullFormatter

from .figures import _arr, _page, format_quantity, unit_scale

__all__ = ["map_figure", "is_indentation_map", "STATUS_COLOURS"]

_UNIT_SCALE = {
    "m": (1e9, "nm"),
    "N s/m": (1e6, "uN s/m"),
    "J": (1e21, "zJ"),
    "V": (1e3, "mV"),
    "N": (1e9, "nN"),
    "Pa": (1e-3, "kPa"),
    "N/m": (1.0, "N/m"),
}

#: Fixed colour of every map status (the same status has the same colour on every page):
#: greens usable, yellows/oranges doubtful, reds and purples not fitted, greys not tried.
STATUS_COLOURS = {
    "ok": "#2ca02c",
    "at_physical_bound": "#98df8a",
    "at_bounds": "#dbdb8d",
    "stopped_at_cap": "#bcbd22",
    "singular_covariance": "#ffbb78",
    "no_convergence": "#ff7f0e",
    "time_limit": "#8c564b",
    "failed": "#d62728",
    "preprocessing_failed": "#ff9896",
    "too_few_points": "#9467bd",
    "no_indentation": "#c5b0d5",
    "no_signal": "#7f7f7f",
    "compliant_sample": "#17becf",
    "drainage_mismatch": "#e377c2",
    "not_fitted": "#c7c7c7",
}
_FALLBACK = ("#1f77b4", "#aec7e8", "#f7b6d2", "#9edae5", "#c49c94")

_FS = 7  # font size of labels and ticks
_TEXT_WIDTH = 125  # characters of 7 pt text across the page


def is_indentation_map(rec) -> bool:
    """Whether a map record holds an indentation model's fits (Young's modulus maps)."""
    if "youngs_modulus" not in rec.arrays:
        return False
    if "max_indentation" in rec.arrays:
        return True
    model = str(rec.settings.get("model", ""))
    try:
        from ..analysis.indentation import is_indentation_model

        return bool(model) and is_indentation_model(model)
    except Exception:  # an unknown name: not an indentation model
        return False


# ----------------------------------------------------------------------------- geometry
class _Grid:
    """The grid of a map record: shape, the images' extent and axis labels."""

    def __init__(self, rec):
        st = rec.statistics
        self.nx = int(st.get("grid_shape_x", 1))
        self.ny = int(st.get("grid_shape_y", 1))
        sx, sy = st.get("grid_size_x"), st.get("grid_size_y")
        x, y = _arr(rec, "x"), _arr(rec, "y")
        self.physical = bool(sx and sy and np.isfinite(sx) and np.isfinite(sy))
        if self.physical:
            x0 = y0 = 0.0
            if x is not None and y is not None and np.isfinite(x).any() and np.isfinite(y).any():
                # the x, y arrays are the grid points' centres: the cells reach half a step
                x0 = float(np.nanmin(x)) - sx / self.nx / 2
                y0 = float(np.nanmin(y)) - sy / self.ny / 2
            self.extent = (x0 * 1e6, (x0 + sx) * 1e6, y0 * 1e6, (y0 + sy) * 1e6)
            self.labels = ("x [um]", "y [um]")
        else:
            self.extent = (-0.5, self.nx - 0.5, -0.5, self.ny - 0.5)
            self.labels = ("grid x", "grid y")
        self.size = (
            f"{self.nx} x {self.ny} points over "
            f"{format_quantity(sx, 'm', 3)} x {format_quantity(sy, 'm', 3)}"
            if self.physical
            else f"{self.nx} x {self.ny} points"
        )

    def position(self, rec, j):
        """(column, row, where in um) of curve ``j`` of the map (None when not on the grid)."""
        index = _arr(rec, "index")
        if index is None:
            return None
        hit = np.argwhere(np.asarray(index) == j)
        if not hit.size:
            return None
        iy, ix = (int(v) for v in hit[0])
        text = ""
        x, y = _arr(rec, "x"), _arr(rec, "y")
        if self.physical and x is not None and y is not None:
            text = f"at x = {x[iy, ix] * 1e6:.3g} um, y = {y[iy, ix] * 1e6:.3g} um"
        return ix, iy, text

    def centre(self, ix, iy):
        """The centre of grid cell (column ``ix``, row ``iy``) in the images' coordinates."""
        x0, x1, y0, y1 = self.extent
        return (
            x0 + (ix + 0.5) * (x1 - x0) / self.nx,
            y0 + (iy + 0.5) * (y1 - y0) / self.ny,
        )


def _image_axes(ax, grid, title=None):
    ax.set_aspect("equal")
    ax.set_xlabel(grid.labels[0], fontsize=_FS)
    ax.set_ylabel(grid.labels[1], fontsize=_FS)
    ax.tick_params(labelsize=_FS)
    if title:
        ax.set_title(title, fontsize=_FS + 1)


def _imshow(ax, grid, v, **kw):
    return ax.imshow(
        v, origin="lower", extent=grid.extent, aspect="equal", interpolation="nearest", **kw
    )


def log_ticks(lo, hi, most=8) -> list[float]:
    """Round tick values (1, 2, 3, 5 x 10^n or finer) between ``lo`` and ``hi`` for a log
    axis: the finest set with at most ``most`` ticks and at least two."""
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        return []
    decades = range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
    best = []
    for subs in ((1, 2, 3, 4, 5, 6, 7, 8, 9), (1, 2, 3, 5), (1, 2, 5), (1, 3), (1,)):
        ticks = [
            float(f"{m * 10.0**e:.12g}")
            for e in decades
            for m in subs
            if lo * (1 - 1e-9) <= m * 10.0**e <= hi * (1 + 1e-9)
        ]
        if len(ticks) <= most:
            best = ticks
            break
    if len(best) < 2:  # a range within one step: its ends, to as few digits as tell them apart
        for d in (2, 3, 4, 6, 9):
            a, b = float(f"{lo:.{d}g}"), float(f"{hi:.{d}g}")
            if a < b:
                break
        best = sorted({a, b} | set(best))
    span = np.log(hi / lo)
    if best and np.log(hi / best[-1]) > 0.25 * span:  # the top quarter unlabelled: its end
        q = 10.0 ** (np.floor(np.log10(hi)) - 1)
        best.append(float(f"{np.floor(hi / q) * q:.12g}"))
    if best and np.log(best[0] / lo) > 0.25 * span:
        q = 10.0 ** (np.floor(np.log10(lo)) - 1)
        best.insert(0, float(f"{np.ceil(lo / q) * q:.12g}"))
    return sorted(set(best))


def _plain_log_ticks(axis, lo, hi):
    """Plain numbers (``4``, ``6``, ``10``) at round values on a log axis, no minor labels."""
    ticks = log_ticks(lo, hi)
    if ticks:
        axis.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
    axis.set_minor_formatter(NullFormatter())


# ----------------------------------------------------------------------------- status
def _status_names(rec):
    codes = list(rec.settings.get("status_codes", []))
    s = _arr(rec, "status")
    if s is None:
        return None, codes
    s = np.asarray(s, float)
    names = np.full(s.shape, "", dtype=object)
    for k in np.unique(s[np.isfinite(s)]).astype(int):
        names[s == k] = codes[k] if 0 <= k < len(codes) else f"status {k}"
    return names, codes


def status_map(fig, ax, rec, grid):
    """The status of every grid point in its fixed colour, with a legend of those present."""
    names, codes = _status_names(rec)
    _image_axes(ax, grid, "status of every grid point")
    if names is None:
        ax.text(0.5, 0.5, "no status array", ha="center", va="center", transform=ax.transAxes)
        return []
    present = [c for c in codes if (names == c).any()]
    present += sorted({str(n) for n in names.ravel() if n and n not in present})
    colours, spare = [], iter(_FALLBACK * 4)
    for name in present:
        colours.append(STATUS_COLOURS.get(name) or next(spare))
    img = np.full(names.shape, np.nan)
    for k, name in enumerate(present):
        img[names == name] = k
    if present:
        cmap = ListedColormap(colours)
        norm = BoundaryNorm(np.arange(len(present) + 1) - 0.5, len(present))
        _imshow(ax, grid, img, cmap=cmap, norm=norm)
    else:
        _imshow(ax, grid, img)
    handles = [
        Patch(facecolor=c, edgecolor="0.3", label=f"{n} ({int((names == n).sum())})")
        for n, c in zip(present, colours)
    ]
    if handles:
        ax.legend(
            handles=handles,
            fontsize=_FS - 1,
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            borderaxespad=0.0,
            title="status (grid points)",
            title_fontsize=_FS - 1,
        )
    return present


def _status_text(rec) -> list[str]:
    """The counts, how the model was chosen and why curves were not fitted (the record's
    message names one curve per status with its reason): every line, wrapped."""
    st = rec.statistics
    codes = rec.settings.get("status_codes", [])
    counts = ", ".join(f"{c}: {int(st[f'count_{c}'])}" for c in codes if f"count_{c}" in st)
    lines = textwrap.wrap(
        f"status of the {int(st.get('n_curves', 0))} curves: {counts or '-'}", _TEXT_WIDTH
    )
    choice = rec.settings.get("model_choice")
    if isinstance(choice, dict) and choice:
        by, reason = choice.get("by", "?"), choice.get("reason", "")
        lines += textwrap.wrap(
            f"model {rec.settings.get('model', '?')} chosen by {by}: {reason}",
            _TEXT_WIDTH,
            subsequent_indent="  ",
        )
    for part in (rec.message or "").split("\n"):
        lines += textwrap.wrap(part, _TEXT_WIDTH, subsequent_indent="  ")
    return lines


def _text_block(fig, rect, lines):
    """``lines`` in ``rect`` (figure fraction), the font shrunk so that all of them fit."""
    tx = fig.add_axes(rect)
    tx.axis("off")
    height_pt = rect[3] * fig.get_figheight() * 72
    fs = _FS if not lines else min(_FS, max(3.5, height_pt / (1.25 * len(lines))))
    tx.text(0, 1, "\n".join(lines), fontsize=fs, va="top", ha="left", transform=tx.transAxes)
    return tx


# ----------------------------------------------------------------------------- pages
def map_figure(res, name):
    """The page of one map record (an indentation map or a force-model map)."""
    rec = res.analyses[name]
    if is_indentation_map(rec):
        return indentation_map_figure(res, name)
    return _force_map_figure(res, name)


def _force_map_figure(res, name):
    rec = res.analyses[name]
    grid = _Grid(rec)
    fig = _page(f"Parameter maps: {name}")
    fig.text(0.06, 0.955, grid.size, fontsize=_FS)
    free = [p for p in rec.settings.get("free", []) if p in rec.arrays][:5]
    shown = (["contact"] if "contact" in rec.arrays else []) + free
    rows = len(shown) + 1  # the status map last
    gs = fig.add_gridspec(
        rows,
        2,
        width_ratios=(1.3, 1),
        hspace=0.55,
        wspace=0.45,
        left=0.1,
        right=0.95,
        top=0.93,
        bottom=0.2,
    )
    n_all = grid.nx * grid.ny
    for k, p in enumerate(shown):
        a = rec.arrays[p]
        scale, unit = _UNIT_SCALE.get(a.unit, (1.0, a.unit))
        v = _arr(rec, p) * scale
        ax = fig.add_subplot(gs[k, 0])
        im = _imshow(ax, grid, v, cmap="viridis")
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(f"{p} [{unit}]" if unit else p, fontsize=_FS)
        cb.ax.tick_params(labelsize=_FS)
        _image_axes(ax, grid)
        hx = fig.add_subplot(gs[k, 1])
        finite = v[np.isfinite(v)]
        if finite.size:
            hx.hist(finite, bins=min(30, max(5, finite.size // 3)), color="C0")
        hx.set_xlabel(f"{p} [{unit}]" if unit else p, fontsize=_FS)
        hx.set_ylabel("curves", fontsize=_FS)
        hx.tick_params(labelsize=_FS)
        hx.set_title(f"{finite.size} of {n_all} grid points", fontsize=_FS)
    sx = fig.add_subplot(gs[rows - 1, 0], gid="status")
    status_map(fig, sx, rec, grid)
    _text_block(fig, (0.06, 0.02, 0.88, 0.14), _status_text(rec))
    return fig


def _log_stats(v):
    """(median, q25, q75, n) of the finite positive values of ``v`` (NaN when none)."""
    pos = v[np.isfinite(v) & (v > 0)]
    if not pos.size:
        return np.nan, np.nan, np.nan, 0
    q25, med, q75 = np.percentile(pos, [25, 50, 75])
    return float(med), float(q25), float(q75), int(pos.size)


def _examples(rec):
    """[(j, separation, force, model_force)] of the record's example curves."""
    out = []
    listed = list(rec.settings.get("examples", []))
    for k in range(max(len(listed), 3)):
        sep = _arr(rec, f"example_{k}_separation")
        if sep is None:
            continue
        j = int(listed[k]) if k < len(listed) else None
        out.append((j, sep, _arr(rec, f"example_{k}_force"), _arr(rec, f"example_{k}_model_force")))
    return out


def indentation_map_figure(res, name):
    """E map (log colours), status map, E histogram (log bins), maximum indentation and
    three example curves of an indentation map record."""
    rec = res.analyses[name]
    grid = _Grid(rec)
    model = rec.settings.get("model", "?")
    fig = _page(f"Young's modulus map: {name}")
    E = np.asarray(_arr(rec, "youngs_modulus"), float)
    med, q25, q75, n_pos = _log_stats(E)
    f, unit = unit_scale(med, "Pa")
    fig.text(
        0.06,
        0.958,
        f"model {model}; {grid.size}; E fitted at {n_pos} of {grid.nx * grid.ny} grid points",
        fontsize=_FS + 1,
        va="top",
    )
    gs = fig.add_gridspec(
        3,
        2,
        height_ratios=(1.2, 1.0, 0.95),
        hspace=0.42,
        wspace=0.55,
        left=0.09,
        right=0.8,
        top=0.92,
        bottom=0.25,
    )
    # E on a log colour scale
    ax = fig.add_subplot(gs[0, 0], gid="youngs_modulus")
    shown = np.where(np.isfinite(E) & (E > 0), E, np.nan) / f
    if n_pos:
        lo, hi = np.nanmin(shown), np.nanmax(shown)
        if hi <= lo:
            lo, hi = lo / 1.1, hi * 1.1
        im = _imshow(ax, grid, shown, cmap="viridis", norm=LogNorm(vmin=lo, vmax=hi))
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
        cb.set_label(f"Young's modulus E [{unit}] (log scale)", fontsize=_FS)
        cb.ax.tick_params(labelsize=_FS, which="both")
        ticks = log_ticks(lo, hi)
        if ticks:
            cb.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
        cb.ax.yaxis.set_minor_formatter(NullFormatter())
    else:
        _imshow(ax, grid, shown, cmap="viridis")
    _image_axes(ax, grid, "Young's modulus E")
    # the status of every grid point
    sx = fig.add_subplot(gs[0, 1], gid="status")
    status_map(fig, sx, rec, grid)
    # histogram of E, log bins
    hx = fig.add_subplot(gs[1, 0], gid="histogram")
    pos = shown[np.isfinite(shown)]
    if pos.size:
        lo, hi = pos.min(), pos.max()
        if hi <= lo:
            lo, hi = lo / 1.1, hi * 1.1
        bins = np.geomspace(lo, hi, min(30, max(5, pos.size // 3)) + 1)
        hx.hist(pos, bins=bins, color="C0")
        hx.axvspan(q25 / f, q75 / f, color="C1", alpha=0.2, label="interquartile range")
        hx.axvline(med / f, color="C3", lw=1.2, label="median")
        hx.legend(fontsize=_FS - 1)
    hx.set_xscale("log")
    if pos.size:
        _plain_log_ticks(hx.xaxis, lo, hi)
    hx.set_xlabel(f"Young's modulus E [{unit}]", fontsize=_FS)
    hx.set_ylabel("grid points", fontsize=_FS)
    hx.tick_params(labelsize=_FS, which="both")
    hx.set_title(
        f"median {med / f:.3g} {unit}, IQR {q25 / f:.3g} - {q75 / f:.3g} {unit} (n = {n_pos})"
        if n_pos
        else "no fitted E",
        fontsize=_FS,
    )
    # the maximum indentation (or the contact point)
    mname = "max_indentation" if "max_indentation" in rec.arrays else "contact"
    mx = fig.add_subplot(gs[1, 1])
    if mname in rec.arrays:
        v = np.asarray(_arr(rec, mname), float) * 1e9
        im = _imshow(mx, grid, v, cmap="magma")
        cb = fig.colorbar(im, ax=mx, fraction=0.046, pad=0.04)
        cb.set_label(f"{mname.replace('_', ' ')} [nm]", fontsize=_FS)
        cb.ax.tick_params(labelsize=_FS)
    _image_axes(mx, grid, mname.replace("_", " "))
    # three example curves, their places marked on the E map
    sub = gs[2, :].subgridspec(1, 3, wspace=0.38)
    zero = _arr(rec, "zero_offset")
    examples = _examples(rec)[:3]
    for k in range(3):
        ex = fig.add_subplot(sub[0, k], gid=f"example-{k}")
        ex.tick_params(labelsize=_FS - 1)
        if k >= len(examples):
            ex.text(0.5, 0.5, "no example kept", ha="center", va="center", fontsize=_FS)
            ex.set_axis_off()
            continue
        j, sep, force, model_force = examples[k]
        where = grid.position(rec, j) if j is not None else None
        e_j = E[where[1], where[0]] if where else np.nan
        z = zero[where[1], where[0]] if (where and zero is not None) else np.nan
        if where:
            cx, cy = grid.centre(where[0], where[1])
            ax.plot(cx, cy, "o", ms=7, mfc="none", mec="w", mew=1.2)
            ax.annotate(
                str(k + 1),
                (cx, cy),
                xytext=(4, 4),
                textcoords="offset points",
                color="w",
                fontsize=_FS,
                fontweight="bold",
            )
        if np.isfinite(z):
            x, xlabel = (z - sep) * 1e9, "indentation [nm]"
        else:
            x, xlabel = sep * 1e9, "separation [nm]"
        o = np.argsort(x)
        ex.plot(x, force * 1e9, ".", ms=1.2, color="0.5", rasterized=True, label="data")
        if model_force is not None:
            ex.plot(x[o], model_force[o] * 1e9, "C3-", lw=1.0, label=f"{model} model")
        if np.isfinite(z):
            ex.axvline(0, color="k", lw=0.5, ls=":", label="contact")
            depth = np.nanmax(x)
            if depth > 0:  # the contact region: as far out of contact as in
                keep = (x >= -depth) & (x <= depth)
                ex.set_xlim(-depth, 1.05 * depth)
                fk = force[keep] * 1e9
                if fk.size:
                    pad = 0.05 * (np.nanmax(fk) - np.nanmin(fk))
                    ex.set_ylim(np.nanmin(fk) - pad, np.nanmax(fk) + pad)
        ex.set_xlabel(xlabel, fontsize=_FS - 1)
        ex.set_ylabel("force [nN]", fontsize=_FS - 1)
        head = f"{k + 1}: curve {j}" if j is not None else f"{k + 1}: example {k}"
        lines = [head + (f", grid ({where[0]}, {where[1]})" if where else "")]
        if where and where[2]:
            lines.append(where[2])
        lines.append(f"E = {e_j / f:.3g} {unit}" if np.isfinite(e_j) else "E not fitted")
        ex.set_title("\n".join(lines), fontsize=_FS - 1)
        if k == 0:
            ex.legend(fontsize=_FS - 2, loc="upper left")
    _text_block(fig, (0.06, 0.02, 0.88, 0.15), _status_text(rec))
    return fig
