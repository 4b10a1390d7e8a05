"""Report page of a dynamic (oscillatory) fit: G' and G'' against D on log-log axes.

Shows the measured G' and G'' with their error bars, the fitted model (the
linear EHD response), the rigid-wall line ``G'' = 6 pi mu R^2 omega/D`` and the
crossover distance ``D_c = 8 R (mu omega/E*)^(2/3)`` of the fitted modulus
(a vertical line); below, the normalised residual ``(data - model)/sigma``.
Distances in nm, stiffnesses in N/m.
"""

from __future__ import annotations

import numpy as np

from .figures import NM, RESIDUAL_LABEL, _arr, _page, format_quantity, format_value


def dynamic_figure(res, name):
    """The G', G'' page of a ``fit-dynamic`` record."""
    rec = res.analyses[name]
    fig = _page(f"Dynamic response G', G'' vs distance: {name}")
    D = _arr(rec, "distance") * NM
    gs = fig.add_gridspec(
        2, 1, height_ratios=(3, 1), hspace=0.08, left=0.12, right=0.95, top=0.9, bottom=0.08
    )
    ax = fig.add_subplot(gs[0])
    s1, s2 = _arr(rec, "storage"), _arr(rec, "loss")
    e1, e2 = _arr(rec, "storage_err"), _arr(rec, "loss_err")
    pos1 = s1 > 0
    ax.errorbar(
        D[pos1],
        s1[pos1],
        yerr=None if e1 is None else e1[pos1],
        fmt="o",
        ms=4,
        color="C0",
        label="G' measured (in phase, elastic)",
    )
    ax.errorbar(
        D, s2, yerr=e2, fmt="s", ms=4, color="C3", mfc="none", label="G'' measured (dissipative)"
    )
    ax.plot(D, _arr(rec, "model_storage"), "C0-", label="G' EHD fit")
    ax.plot(D, _arr(rec, "model_loss"), "C3-", label="G'' EHD fit")
    rigid = _arr(rec, "rigid_loss")
    if rigid is not None:
        ax.plot(D, rigid, "k--", lw=1, label="rigid wall 6 pi mu R^2 omega / D")
    Dc = rec.statistics.get("crossover_distance")
    if Dc and np.isfinite(Dc):
        ax.axvline(Dc * NM, color="0.4", ls=":", lw=1)
        ax.text(
            Dc * NM,
            0.04,
            f" D_c = {format_quantity(Dc, 'm', 3)}",
            transform=ax.get_xaxis_transform(),
            fontsize=8,
            color="0.3",
        )
    ax.set(xscale="log", yscale="log", ylabel="G', G'' [N/m]")
    ax.tick_params(labelbottom=False)
    p = rec.parameters
    lines = []
    for k in ("youngs_modulus", "slip_length", "layer_thickness", "retardation_time"):
        if k in p and (
            p[k].stderr is not None
            and np.isfinite(p[k].stderr)
            or k in rec.settings.get("free", ())
        ):
            lines.append(f"{k} = {format_value(p[k].value, p[k].stderr, p[k].unit)}")
    f = rec.statistics.get("frequency")
    if f:
        lines.append(
            f"frequency = {f:g} Hz; reduced chi2 = {rec.statistics.get('redchi', np.nan):.3g}"
        )
    ax.text(
        0.98,
        0.98,
        "\n".join(lines),
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize=8,
        bbox={"fc": "white", "ec": "0.7"},
    )
    ax.legend(fontsize=7, loc="lower left")
    ax2 = fig.add_subplot(gs[1], sharex=ax)
    r = _arr(rec, "residual")
    if r is not None and r.size == 2 * D.size:
        ax2.plot(D, r[: D.size], "o", ms=3, color="C0", label="G'")
        ax2.plot(D, r[D.size :], "s", ms=3, color="C3", mfc="none", label="G''")
        ax2.axhline(0, color="0.5", lw=0.8)
        ax2.legend(fontsize=7, ncol=2, loc="upper right")
    ax2.set(xscale="log", xlabel="mean distance D [nm]", ylabel=RESIDUAL_LABEL)
    return fig
