"""Diagnostic figures of FECO tracing: one per frame, the image with its traced fringes.

:func:`frame_figure` shows the raw frame (wavelength across, slit position
down) with every traced fringe drawn over it in the colour of its order and
the order written beside it, and below it the film thickness h(x) of that
frame with its error band; points flagged as inconsistent or unresolved are
marked. Nothing is traced or fitted here: the figure reads a
:class:`~ehd_pipeline.feco.profiles.FecoResult`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .._atomic import atomic_path
from ..errors import ResultsFileError

__all__ = ["frame_figure", "write_frame_figures"]


def frame_figure(image, result, i: int) -> Figure:
    """The frame ``i`` with its traced fringes and orders, and its profile h(x).

    Parameters
    ----------
    image : ndarray, shape (n_slit, n_px)
        The raw frame (counts).
    result : FecoResult
    i : int
        Frame index.
    """
    trace, prof = result.trace, result.profiles
    cal = result.calibration
    n_slit, n_px = image.shape
    fig = plt.figure(figsize=(7.5, 8.0))
    gs = fig.add_gridspec(2, 1, height_ratios=[3, 2], hspace=0.3)
    ax = fig.add_subplot(gs[0])
    lo, hi = np.percentile(image, [1, 99.8])
    ax.imshow(
        image, cmap="gray", vmin=lo, vmax=max(hi, lo + 1), aspect="auto", interpolation="nearest"
    )
    rows = np.arange(n_slit)
    cmap = plt.get_cmap("tab10")
    for k, n in enumerate(result.orders):
        x = trace.position[i, :, k]
        ok = np.isfinite(x)
        if not ok.any():
            continue
        ax.plot(x[ok], rows[ok], ".", ms=1.2, color=cmap(int(n) % 10))
        j = np.flatnonzero(ok)[0]
        ax.text(x[j], rows[j], f" n={n}", color=cmap(int(n) % 10), fontsize=7, va="top")
    ax.axhline(trace.centre_row, color="w", lw=0.5, ls=":")
    flag = trace.frame_flags[i]
    title = f"frame {i} (t = {prof.t[i]:.4g} s)"
    if i == trace.reference_frame:
        title += ", reference (contact) frame"
    if flag:
        title += f" - FLAGGED: {flag}"
    ax.set_title(title, fontsize=9)
    ax.set_ylabel("slit position [row]")
    ax.set_xlim(0, n_px - 1)
    if cal is not None:
        ticks = np.linspace(0, n_px - 1, 6)
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{v * 1e9:.1f}" for v in cal(ticks)])
        ax.set_xlabel("wavelength [nm]")
    else:
        ax.set_xlabel("column [px]")
    ax2 = fig.add_subplot(gs[1])
    x_um = prof.r * 1e6
    h_nm, e_nm = prof.h[i] * 1e9, prof.h_err[i] * 1e9
    ax2.fill_between(x_um, h_nm - e_nm, h_nm + e_nm, color="C0", alpha=0.3, lw=0, label="1-sigma")
    ax2.plot(x_um, h_nm, "C0-", lw=1, label="h (weighted over fringes)")
    from .profiles import FLAGS

    bad = (result.flags[i] & FLAGS["inconsistent"]) > 0
    if bad.any():
        D = np.nanmedian(result.thickness[i], axis=-1) * 1e9
        ax2.plot(x_um[bad], D[bad], "rx", ms=3, label="fringes disagree (not used)")
    ax2.set_xlabel("lateral position x [um]")
    ax2.set_ylabel("film thickness h [nm]")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="best")
    return fig


def write_frame_figures(
    frames, result, folder, *, which=None, overwrite=False, fmt="png", progress=None
) -> list[Path]:
    """One diagnostic figure per frame into ``folder`` (``frame_0000.png``, ...).

    Parameters
    ----------
    frames : array, shape (n_t, n_slit, n_px)
        The raw frames (e.g. ``FecoStack.frames``).
    result : FecoResult
    folder : str or Path
    which : sequence of int, optional
        Frames to draw (default all).
    overwrite : bool
        Replace existing figure files; without it an existing one is an error,
        raised before anything is drawn.
    progress : callable(done, total), optional
    """
    folder = Path(folder)
    which = range(len(frames)) if which is None else list(which)
    paths = [folder / f"frame_{i:04d}.{fmt}" for i in which]
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise ResultsFileError(
            f"{len(existing)} figure file(s) exist already (first "
            f"{existing[0]}); give --force to replace them",
            folder,
        )
    for done, (i, path) in enumerate(zip(which, paths), 1):
        fig = frame_figure(np.asarray(frames[i]), result, i)
        with atomic_path(path, overwrite=True) as tmp:
            fig.savefig(tmp, format=fmt, dpi=90)
        plt.close(fig)
        if progress is not None:
            progress(done, len(paths))
    return paths
