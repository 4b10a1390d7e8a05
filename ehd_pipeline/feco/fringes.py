"""FECO fringe detection (sub-pixel, with errors) and tracing along the slit and in time.

Conventions (the FECO spec): a frame is ``(n_slit, n_px)``, axis 0 = position
along the spectrometer slit (row), axis 1 = wavelength pixel (column, 0 = the
first column's centre). Fringes are bright, narrow lines (FWHM a few px) on a
smooth, broad background (lamp spectrum, dark offset).

Detection (:func:`detect_peaks`), per frame
-------------------------------------------
1. **Noise model.** The pixel variance is modelled as ``var = a + b * level``
   (read noise plus shot noise, ``level`` = the local smoothed intensity). It
   is fitted to the robust (MAD) scatter of the high-pass residual along the
   slit, ``x[i] - (x[i-1] + x[i+1]) / 2`` (variance 1.5 var for white noise),
   in bins of level. Along the slit fringes vary slowly, so the residual is
   free of them except where they are steep (a minority the MAD ignores); the
   bins reach the fringe peak levels, so ``b`` is measured even on a flat
   background. Integer-valued images get the quantisation variance 1/12 as a
   floor.
2. **Denoising**: Gaussian smoothing along the slit (``smooth_rows`` rows) and
   along the wavelength (sigma = fringe_width / 4).
3. **Background flattening**: a grey opening (erosion + dilation, flat window
   of about 4 fringe widths) of the smoothed frame along axis 1, itself
   smoothed by a box of the same width, plus a per-row offset (the median of
   the flattened row), subtracted. The opening reproduces a linear background
   exactly and removes any line narrower than the window.
4. **Detection**: local maxima along axis 1 of the smoothed, flattened frame
   above ``threshold`` times the noise of the smoothed data (the pixel noise
   times the smoothing kernels' noise-gain), at least about one fringe width
   apart (the lower of a closer pair is dropped), and far enough from the
   frame's left/right edges for the sub-pixel window.
5. **Sub-pixel refinement** on the data smoothed along the slit only (not
   along the wavelength): a weighted least-squares parabola fitted to a
   Box-Cox transform ``(y^lam - 1) / lam`` of the flattened samples within
   about +-0.7 fringe widths. A Pearson-VII line ``(1 + x^2/(m g^2))^-m`` is
   exactly a parabola for ``lam = -1/m``: the log (lam = 0) for a Gaussian,
   ``1/y`` (lam = -1) for a Lorentzian (an Airy fringe near its peak); the
   frame's ``lam`` is chosen from (0, -0.5, -1) by the fits' chi^2 on a
   subsample of peaks. Weights ``model^(2 - 2 lam) / var``, iterated twice with
   the fitted model (first-order equivalent to a least-squares line fit in
   linear space; unbiased for the matching line shape at any sub-pixel
   offset). Samples at or below zero or clipped at full scale (saturation) get
   zero weight.
6. **Error**: ``position_err`` is the 1-sigma error of the vertex ``-b / 2c``
   propagated linearly from the fit's covariance ``(X^T W X)^-1`` with the
   modelled pixel variance (times the noise-gain of the slit smoothing),
   scaled down by the frame's median fit chi^2 over its expected median when
   that is below 1 (one factor per frame): the slit high-pass overestimates the
   noise at the peaks of tilted fringes. (A ratio above 1 is mostly line-shape
   mismatch, a systematic error that is not added.)

Assumptions of the errors: pixel noise independent between pixels, with the
variance model above. Smoothing along the slit makes the errors of
neighbouring rows *correlated* (correlation ~ exp(-d^2 / (4 smooth_rows^2))
for rows d apart); the reported error is the marginal one of each row, so an
average over n adjacent rows is less precise than ``err / sqrt(n)``.
``position_err`` is statistical only: the slit smoothing shifts a curved
fringe by ``x''(row) * smooth_rows^2 / 2`` (x'' in px per row^2; negligible
near the contact centre), and a non-Gaussian line shape (e.g. Lorentzian)
adds a sub-pixel-offset-dependent bias of a few hundredths of a pixel.

Tracing (:func:`trace_fringes`)
-------------------------------
Labels are fixed in the reference frame at the centre row (label 0 = leftmost
fringe there, +1 per fringe toward larger column). Every frame is linked in
time at the centre row only, outward from the reference frame, then along the
slit outward from the centre row; all frames' along-slit linking runs at once
(vectorised over frames and labels, one step per row). See
:func:`trace_fringes` for the rules and assumptions.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.stats import chi2 as chi2_dist

from ..errors import FringeError

__all__ = ["FringeTrace", "Peaks", "detect_peaks", "trace_fringes"]

_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
_MIN_WIDTH, _MAX_WIDTH = 1.5, 40.0  # accepted fringe FWHM range [px]
_TRUNCATE = 3.0  # Gaussian smoothing kernels cut at 3 sigma


# ----------------------------------------------------------------------------- peaks
@dataclass(frozen=True)
class Peaks:
    """All peaks of one frame, as flat arrays sorted by (row, position).

    Attributes
    ----------
    row : ndarray of int
        Row (slit position index) of each peak.
    position : ndarray of float
        Sub-pixel column [px] (0 = centre of the first column).
    position_err : ndarray of float
        1-sigma statistical error of ``position`` [px].
    amplitude : ndarray of float
        Background-subtracted peak height of the fitted line [counts].
    """

    row: np.ndarray
    position: np.ndarray
    position_err: np.ndarray
    amplitude: np.ndarray

    def __len__(self) -> int:
        return int(self.row.size)


def _empty_peaks() -> Peaks:
    return Peaks(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0))


def _as_frame(frame) -> tuple[np.ndarray, float | None, bool]:
    """float32 copy of a 2-D frame, its full-scale clip level (or None), integer-valued?"""
    a = np.asarray(frame)
    if a.ndim != 2:
        raise FringeError(f"a FECO frame must be 2-D (n_slit, n_px), got shape {a.shape}")
    if a.shape[0] < 3 or a.shape[1] < 16:
        raise FringeError(f"a FECO frame must have >= 3 rows and >= 16 columns, got {a.shape}")
    integer = np.issubdtype(a.dtype, np.integer)
    x = a.astype(np.float32, copy=True)
    if not integer:
        if not np.all(np.isfinite(x)):
            raise FringeError("the FECO frame contains NaN or infinite values")
        sub = x[::17, ::13]
        integer = bool(np.all(sub == np.round(sub)))
    clip = None
    vmax = float(x.max())
    if np.issubdtype(a.dtype, np.integer) and vmax >= np.iinfo(a.dtype).max:
        clip = vmax
    else:
        n_max = int(np.count_nonzero(x == vmax))
        if n_max >= max(20, int(1e-4 * x.size)) and vmax > float(x.min()):
            clip = vmax  # many pixels share the maximum: clipped
    return x, clip, integer


def _kernel_gain(sigma: float) -> float:
    """Noise-variance gain sum(k^2) of scipy's discrete Gaussian kernel (1 if sigma == 0)."""
    if sigma <= 0:
        return 1.0
    n = int(_TRUNCATE * sigma + 0.5)
    d = np.zeros(2 * n + 1)
    d[n] = 1.0
    k = ndi.gaussian_filter1d(d, sigma, mode="constant", truncate=_TRUNCATE)
    return float(np.sum(k**2))


def _noise_model(
    x: np.ndarray, level: np.ndarray, integer: bool, clip: float | None = None
) -> tuple[float, float]:
    """Pixel-variance model var = a + b * level from the along-slit high-pass MAD.

    ``x`` raw frame (float32), ``level`` the smoothed frame (same shape); pixels
    whose residual involves a clipped (saturated) sample are left out.
    """
    # about 8e4 samples are plenty for 16 MAD bins
    step = max(1, int(x.shape[0] * x.shape[1] / 8e4))
    rs_ = max(1, int(round(math.sqrt(step))))
    cs_ = max(1, step // rs_)
    centre = x[1:-1:rs_, ::cs_]
    r = centre - 0.5 * (x[0:-2:rs_, ::cs_] + x[2::rs_, ::cs_])
    lev = level[1:-1:rs_, ::cs_]
    r = r.ravel()
    lev = lev.ravel()
    if clip is not None:
        keep = ((centre < clip) & (x[0:-2:rs_, ::cs_] < clip) & (x[2::rs_, ::cs_] < clip)).ravel()
        if keep.sum() >= 1000:
            r, lev = r[keep], lev[keep]
    floor = 1.0 / 12.0 if integer else 0.0
    lo, hi = np.percentile(lev, [1.0, 99.9])
    if not hi > lo:
        s = 1.4826 * np.median(np.abs(r - np.median(r))) / math.sqrt(1.5)
        return max(float(s) ** 2, floor, 1e-30), 0.0
    nb = 16
    idx = np.clip(((lev - lo) / (hi - lo) * nb).astype(np.int64), 0, nb - 1)
    counts = np.bincount(idx, minlength=nb)
    Lb, Vb, Nb = [], [], []
    for k in range(nb):
        if counts[k] < 100:
            continue
        sel = idx == k
        seg = r[sel]
        mad = np.median(np.abs(seg - np.median(seg)))
        Vb.append((1.4826 * mad) ** 2 / 1.5)
        Lb.append(float(np.median(lev[sel])))
        Nb.append(counts[k])
    Lb, Vb, Nb = (np.array(Lb, dtype=float), np.array(Vb, dtype=float), np.array(Nb, dtype=float))
    pos_ = Vb > 0
    Lb, Vb, Nb = Lb[pos_], Vb[pos_], Nb[pos_]
    if Lb.size == 0:
        s = 1.4826 * np.median(np.abs(r - np.median(r))) / math.sqrt(1.5)
        return max(float(s) ** 2, floor, 1e-30), 0.0
    if Lb.size < 3 or (Lb.max() - Lb.min()) < 0.05 * max(abs(float(np.median(Lb))), 1e-30):
        return max(float(np.median(Vb)), floor, 1e-30), 0.0
    # weighted line fit, relative precision of a MAD variance ~ 1.6 / sqrt(n)
    w = Nb / np.maximum(Vb, 1e-30) ** 2
    keep = np.ones(Lb.size, bool)
    for _ in range(2):
        A = np.stack([np.ones(keep.sum()), Lb[keep]], axis=1) * np.sqrt(w[keep])[:, None]
        coef = np.linalg.lstsq(A, Vb[keep] * np.sqrt(w[keep]), rcond=None)[0]
        res = (Vb - (coef[0] + coef[1] * Lb)) / np.maximum(Vb, 1e-30) * np.sqrt(Nb) / 1.6
        keep = np.abs(res) < 5.0
        if keep.sum() < 3:
            break
    a, b = float(coef[0]), float(coef[1])
    if b < 0:
        a, b = float(np.median(Vb)), 0.0
    # a negative intercept is a fit artefact (read noise is a floor): at every level
    # >= 0 the model keeps at least half the smallest variance measured
    a = max(a, floor, 0.5 * float(Vb.min()))
    return a, b


def _opening_background(s: np.ndarray, width: int) -> np.ndarray:
    """Grey opening along axis 1 with a flat window, box-smoothed (keeps linear trends).

    For speed the opening runs on pairs of columns (the pair minimum, window halved)
    when the window is wide; the box smoothing of the result is at full resolution.
    """
    n_px = s.shape[1]
    if width >= 15 and n_px >= 64:
        m = n_px // 2
        s2 = np.minimum(s[:, 0 : 2 * m : 2], s[:, 1 : 2 * m : 2])
        w2 = (width // 2) | 1
        e = ndi.minimum_filter1d(s2, w2, axis=1, mode="nearest")
        o2 = ndi.maximum_filter1d(e, w2, axis=1, mode="nearest")
        o = np.empty_like(s)
        o[:, 0 : 2 * m : 2] = o2
        o[:, 1 : 2 * m : 2] = o2
        if n_px > 2 * m:
            o[:, -1] = o2[:, -1]
    else:
        e = ndi.minimum_filter1d(s, width, axis=1, mode="nearest")
        o = ndi.maximum_filter1d(e, width, axis=1, mode="nearest")
    # box over twice the window: the opening follows the noise minima locally
    return ndi.uniform_filter1d(o, 2 * width + 1, axis=1, mode="nearest")


def _smooth_rows(x: np.ndarray, sigma: float) -> tuple[np.ndarray, int]:
    """Gaussian smoothing along axis 0 (kernel cut at _TRUNCATE sigma, as scipy's).

    The first and last ``n`` rows (n = kernel half-width) are left unsmoothed.
    Returns (smoothed copy, n). Shifted-slice sums: much faster than a strided
    scipy filter along axis 0.
    """
    n_rows = x.shape[0]
    n = int(_TRUNCATE * sigma + 0.5) if sigma > 0 else 0
    if n == 0 or n_rows <= 2 * n:
        return x.copy(), 0
    k = np.exp(-0.5 * (np.arange(-n, n + 1) / sigma) ** 2)
    k /= k.sum()
    out = x * x.dtype.type(k[n])
    tmp = np.empty_like(x)
    for d in range(1, n + 1):
        t = tmp[: n_rows - 2 * d]
        np.add(x[: n_rows - 2 * d], x[2 * d :], out=t)
        t *= x.dtype.type(k[n + d])
        out[d : n_rows - d] += t
    out[:n] = x[:n]
    out[n_rows - n :] = x[n_rows - n :]
    return out, n


def _opening_width(fw: float) -> int:
    """Flat window [px] of the background opening: about 4 FWHM (odd)."""
    return int(max(9, round(4.0 * fw))) | 1


def _edge_margin(fw: float) -> int:
    """Columns at each frame edge where no peak is reported: the background window
    must see clean background on both sides of a line."""
    return _opening_width(fw) // 2 + 1


def _estimate_width(x: np.ndarray) -> float:
    """Median FWHM [px] of the strongest lines in a subset of rows; NaN if none."""
    n_slit, n_px = x.shape
    rows = x[:: max(1, n_slit // 64)].astype(np.float32)
    sg = 0.7
    s = ndi.gaussian_filter1d(rows, sg, axis=1)
    w = int(min(61, max(15, n_px // 8))) | 1
    f = s - _opening_background(s, w)
    f -= np.median(f, axis=1, keepdims=True)
    d = np.diff(rows, axis=1)
    mad = np.median(np.abs(d - np.median(d, axis=1, keepdims=True)), axis=1)
    noise = np.maximum(1.4826 * mad / math.sqrt(2), 1e-12)
    h = 25
    mx = ndi.maximum_filter1d(f, 7, axis=1)
    cand = (f == mx) & (f > 10.0 * noise[:, None] * math.sqrt(_kernel_gain(sg)))
    cand[:, :h] = False
    cand[:, -h:] = False
    r, c = np.nonzero(cand)
    if r.size == 0:
        return float("nan")
    amp = f[r, c]
    top = np.argsort(amp)[::-1][:400]
    r, c, amp = r[top], c[top], amp[top]
    win = f[r[:, None], c[:, None] + np.arange(-h, h + 1)[None, :]]
    half = amp[:, None] / 2.0
    right = win[:, h:]
    left = win[:, h::-1]
    out = []
    for side in (right, left):
        below = side < half
        ok = below.any(axis=1)
        k = np.argmax(below, axis=1)
        k = np.maximum(k, 1)
        v0 = side[np.arange(side.shape[0]), k - 1]
        v1 = side[np.arange(side.shape[0]), k]
        frac = (v0 - half[:, 0]) / np.where(v0 - v1 == 0, 1, v0 - v1)
        out.append(np.where(ok, k - 1 + frac, np.nan))
    fwhm = out[0] + out[1]
    fwhm = fwhm[np.isfinite(fwhm)]
    if fwhm.size < 3:
        return float("nan")
    meas = float(np.median(fwhm))
    fw = math.sqrt(max(meas**2 - (_FWHM_PER_SIGMA * sg) ** 2, _MIN_WIDTH**2))
    return float(np.clip(fw, _MIN_WIDTH, _MAX_WIDTH))


def _weighted_parabola(w: np.ndarray, y: np.ndarray, u: np.ndarray):
    """Batched weighted LS fit y ~ c0 + c1 u + c2 u^2 (rows of w, y; u shared).

    Returns the coefficients (n, 3) (NaN where singular) and the covariance's
    upper triangle (c00, c01, c02, c11, c12, c22) as a tuple of (n,) arrays,
    i.e. the inverse normal matrix (the covariance when w = 1 / variance).
    """
    u2 = u * u
    S0 = w.sum(axis=1)
    S1 = w @ u
    S2 = w @ u2
    S3 = w @ (u2 * u)
    S4 = w @ (u2 * u2)
    wy = w * y
    T0 = wy.sum(axis=1)
    T1 = wy @ u
    T2 = wy @ u2
    # inverse of the symmetric matrix [[S0,S1,S2],[S1,S2,S3],[S2,S3,S4]] by cofactors
    A00 = S2 * S4 - S3 * S3
    A01 = S2 * S3 - S1 * S4
    A02 = S1 * S3 - S2 * S2
    A11 = S0 * S4 - S2 * S2
    A12 = S1 * S2 - S0 * S3
    A22 = S0 * S2 - S1 * S1
    det = S0 * A00 + S1 * A01 + S2 * A02
    scale = np.maximum(S0 * S2 * S4, 1e-300)
    ok = det > 1e-10 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    C = (A00 * d, A01 * d, A02 * d, A11 * d, A12 * d, A22 * d)
    c0 = C[0] * T0 + C[1] * T1 + C[2] * T2
    c1 = C[1] * T0 + C[3] * T1 + C[4] * T2
    c2 = C[2] * T0 + C[4] * T1 + C[5] * T2
    return np.stack([c0, c1, c2], axis=1), C


_SHAPES = (0.0, -0.5, -1.0)  # Box-Cox exponents tried: Gaussian, Pearson VII m=2, Lorentzian


def _transform(y: np.ndarray, lam: float) -> np.ndarray:
    """Box-Cox transform (y^lam - 1) / lam (log y for lam = 0); y > 0."""
    if lam == 0:
        return np.log(y)
    if lam == -1.0:
        return 1.0 - 1.0 / y
    if lam == -0.5:
        return 2.0 - 2.0 / np.sqrt(y)
    return (y**lam - 1.0) / lam


def _untransform(z: np.ndarray, lam: float) -> np.ndarray:
    """Inverse of :func:`_transform` (0 outside its range)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if lam == 0:
            y = np.exp(np.clip(z, -700, 700))
        else:
            base = 1.0 + lam * z
            if lam == -1.0:
                y = 1.0 / base
            elif lam == -0.5:
                y = 1.0 / (base * base)
            else:
                y = np.abs(base) ** (1.0 / lam)
            y = np.where(base > 0, y, np.inf)
    return np.where(np.isfinite(y), y, 0.0)


def _weight_power(yhat: np.ndarray, lam: float) -> np.ndarray:
    """yhat^(2 - 2 lam): the inverse variance factor of the transformed samples."""
    y2 = yhat * yhat
    if lam == 0:
        return y2
    if lam == -0.5:
        return y2 * yhat
    if lam == -1.0:
        return y2 * y2
    return yhat ** (2.0 - 2.0 * lam)


@dataclass(frozen=True)
class _LineFits:
    """Sub-pixel fits of many lines (arrays, one entry per line)."""

    offset: np.ndarray  # vertex x0 relative to the window centre [px]
    offset_err: np.ndarray  # its 1-sigma error [px]
    amplitude: np.ndarray  # background-subtracted peak height [counts]
    chi2: np.ndarray  # linear-space chi^2 of the fit
    dof: np.ndarray  # its degrees of freedom
    good: np.ndarray  # validity mask


@dataclass(frozen=True)
class _Detection:
    """A frame's peaks and the line shape (Box-Cox exponent) they were fitted with."""

    peaks: "Peaks"
    shape: float | None
    line_chi2: float = float("nan")  # median chi^2 / its expected median of the line fits


def _fit_lines(y, var, usable, yhat0, u, lam, n_iter=2) -> _LineFits:
    """Sub-pixel vertex of each line: a parabola in Box-Cox-transformed space.

    A Pearson-VII line A (1 + x^2 / (m g^2))^(-m) is exactly a parabola after the
    transform z = T(y) with lam = -1/m (the log for a Gaussian, m -> inf). The
    first pass fits T(y) on the positive samples with weights (dz/dy)^-2 / var =
    yhat^(2 - 2 lam) / var (yhat = the smoothed data); the next pass (by default
    one) is a Gauss-Newton step of the least-squares fit in *linear* space (the working
    response z_fit + (y - y_fit) dz/dy, all unclipped samples, negative ones
    too), which removes the transform's low-SNR bias. ``usable``: samples not
    clipped. Returns the fits (:class:`_LineFits`).
    """
    valid = usable & (y > 0)
    z = _transform(np.where(valid, y, 1.0), lam)
    wgt = np.where(valid, _weight_power(yhat0, lam) / var, 0.0)
    coef, C = _weighted_parabola(wgt, z, u)
    for _ in range(n_iter - 1):
        zfit = coef[:, :1] + coef[:, 1:2] * u + coef[:, 2:3] * (u * u)
        yfit = _untransform(zfit, lam)
        peak = np.max(yfit, axis=1, keepdims=True)
        use = usable & (yfit > 1e-6 * peak)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            dzdy = np.where(use, yfit ** (lam - 1.0) if lam else 1.0 / yfit, 0.0)
            zw = np.where(use, zfit + (y - yfit) * dzdy, 0.0)
        wgt = np.where(use, _weight_power(yfit, lam) / var, 0.0)
        coef, C = _weighted_parabola(wgt, zw, u)
        valid = use
    good = np.isfinite(coef).all(axis=1) & (coef[:, 2] < 0) & (valid.sum(axis=1) >= 3)
    c1, c2 = coef[:, 1], coef[:, 2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x0 = -c1 / (2.0 * c2)
        g1 = -1.0 / (2.0 * c2)
        g2 = c1 / (2.0 * c2**2)
        err = np.sqrt(g1 * g1 * C[3] + 2.0 * g1 * g2 * C[4] + g2 * g2 * C[5])
        amp = _untransform(coef[:, 0] - c1**2 / (4.0 * c2), lam)
        yfit = _untransform(coef[:, :1] + coef[:, 1:2] * u + coef[:, 2:3] * (u * u), lam)
        res2 = np.where(valid, (y - yfit) ** 2 / var, 0.0).sum(axis=1)
    good &= np.isfinite(x0) & (np.abs(x0) <= 1.0) & np.isfinite(err) & (err > 0)
    good &= np.isfinite(amp) & (amp > 0)
    dof = valid.sum(axis=1) - 3
    # a parabola through (almost) as many samples as it has coefficients has no
    # meaningful error (it came out as ~0: infinite weight downstream), and a line
    # below 3 sigma of the row's own noise at its centre is no line
    centre = var[:, var.shape[1] // 2]
    good &= (dof >= 2) & (amp > 3.0 * np.sqrt(centre))
    return _LineFits(offset=x0, offset_err=err, amplitude=amp, chi2=res2, dof=dof, good=good)


def _chi2_ratio(res2, dof, good) -> float:
    """Median over the peaks of chi^2 / its expected median (1 for a right noise model).

    The along-slit noise model is inflated at the fringe peaks where fringes are
    tilted (the slit high-pass then sees the line); the fit residuals measure the
    scatter at the peaks themselves. A ratio above 1 mostly means line-shape
    mismatch (systematic, e.g. unsubtracted Lorentzian tails), not scatter, so the
    caller only applies ratios below 1. 1 with fewer than 20 usable peaks.
    """
    use = good & (dof >= 2) & np.isfinite(res2)
    if use.sum() < 20:
        return 1.0
    ud, inv = np.unique(dof[use], return_inverse=True)
    return float(np.median(res2[use] / chi2_dist.ppf(0.5, ud)[inv]))


def detect_peaks(frame, *, fringe_width=None, threshold=5.0, smooth_rows=1.0) -> Peaks:
    """Detect the fringe peaks of one frame with sub-pixel positions and 1-sigma errors.

    Parameters
    ----------
    frame : array_like, shape (n_slit, n_px)
        One FECO frame (any real dtype; integer images are treated as quantised).
        Axis 0 = slit position (row), axis 1 = wavelength pixel (column).
    fringe_width : float, optional
        Fringe FWHM [px]; estimated from the frame (median FWHM of its strongest
        lines) if None.
    threshold : float
        Detection threshold in robust noise sigmas of the smoothed, flattened data.
    smooth_rows : float
        Gaussian sigma [rows] of the smoothing along the slit (0 = none). The
        errors of neighbouring rows are then correlated (see the module docstring).

    Returns
    -------
    Peaks
        Sorted by row, then position. Empty for a blank frame.

    Notes
    -----
    The method, the noise model and the assumptions behind ``position_err`` are
    described in the module docstring. Peaks within about 2 fringe widths of the
    left/right frame edge are not reported (the background window would be cut).
    """
    x, clip, integer = _as_frame(frame)
    return _detect(x, clip, integer, fringe_width, threshold, smooth_rows).peaks


def _detect(x, clip, integer, fringe_width, threshold, smooth_rows, shape=None) -> _Detection:
    """:func:`detect_peaks` on a frame already converted by :func:`_as_frame`.

    ``shape``: the Box-Cox exponent of the line shape, chosen per frame if None.
    Returns (Peaks, shape used).
    """
    n_slit, n_px = x.shape
    if not float(x.max()) > float(x.min()):
        return _Detection(_empty_peaks(), shape)
    fw = _estimate_width(x) if fringe_width is None else float(fringe_width)
    if not np.isfinite(fw):
        return _Detection(_empty_peaks(), shape)
    if not fw > 0:
        raise FringeError(f"fringe_width must be a positive FWHM in px, got {fringe_width!r}")
    fw = float(np.clip(fw, _MIN_WIDTH, _MAX_WIDTH))
    sr = max(float(smooth_rows), 0.0)
    sc = max(0.5, fw / 4.0)

    # the first/last rows are not smoothed along the slit: a one-sided kernel would
    # pull a tilted fringe toward the edge row's position
    xr, n_edge = _smooth_rows(x, sr)
    gain_rows = np.full(n_slit, _kernel_gain(sr))
    if n_edge:
        gain_rows[:n_edge] = 1.0
        gain_rows[-n_edge:] = 1.0
    s = ndi.gaussian_filter1d(xr, sc, axis=1, mode="nearest", truncate=_TRUNCATE)
    a, b = _noise_model(x, s, integer, clip)
    gain_r = _kernel_gain(sr)
    gain_c = _kernel_gain(sc)

    width = _opening_width(fw)
    bg = _opening_background(s, width)
    f = s - bg
    off = np.median(f[:, ::8] if n_px >= 256 else f, axis=1, keepdims=True)
    bg += off
    f -= off

    h = int(max(2, round(0.7 * fw)))
    # local maxima along axis 1 (strict on the left, >= on the right: one per plateau)
    m = np.zeros(f.shape, bool)
    core = f[:, 1:-1]
    m[:, 1:-1] = (core > f[:, :-2]) & (core >= f[:, 2:])
    edge = _edge_margin(fw)
    m[:, :edge] = False
    m[:, n_px - edge :] = False
    var_min = max(a + b * float(s.min()), 1e-30)
    m &= f > threshold * math.sqrt(var_min * gain_r * gain_c)
    r, c = np.nonzero(m)
    if r.size == 0:
        return _Detection(_empty_peaks(), shape)
    lev = s[r, c]
    sig_s = np.sqrt(np.maximum(a + b * lev, var_min) * gain_rows[r] * gain_c)
    keep = f[r, c] > threshold * sig_s
    r, c = r[keep], c[keep]
    # minimum separation 1.5 fringe widths (closer lines are not resolved; a noise bump
    # on a line's flank is no second line): drop the lower of a closer pair (same row)
    sep = max(2.0, 1.5 * fw)
    for _ in range(3):
        if r.size < 2:
            break
        close = (r[1:] == r[:-1]) & ((c[1:] - c[:-1]) < sep)
        if not close.any():
            break
        fv = f[r, c]
        drop = np.zeros(r.size, bool)
        i = np.nonzero(close)[0]
        lower_left = fv[i] < fv[i + 1]
        drop[i[lower_left]] = True
        drop[i[~lower_left] + 1] = True
        r, c = r[~drop], c[~drop]
    if r.size == 0:
        return _Detection(_empty_peaks(), shape)
    if sr > 0:
        # a fringe tilted by more than its width per row leaves ghost copies of the
        # neighbouring rows' line in the slit-smoothed row: keep only peaks that the
        # row's own (unsmoothed along the slit) spectrum has a maximum near
        k = int(max(1, round(0.5 * fw)))
        raw = ndi.gaussian_filter1d(x, sc, axis=1, mode="nearest", truncate=_TRUNCATE)
        win = c[:, None] + np.arange(-k, k + 1)[None, :]
        j = np.argmax(raw[r[:, None], np.clip(win, 0, n_px - 1)], axis=1)
        real = (j > 0) & (j < 2 * k)
        r, c = r[real], c[real]
        if r.size == 0:
            return _Detection(_empty_peaks(), shape)

    # sub-pixel: weighted LS parabola on log of the slit-smoothed, flattened samples
    u = np.arange(-h, h + 1, dtype=np.float64)
    cols = c[:, None] + u.astype(np.int64)[None, :]
    # on the row's own samples, not the slit-smoothed ones: smoothing a curved fringe
    # shifts it by ~ x''(row) smooth_rows^2 / 2 where it is flatter than its width per
    # row (0.2 px for a sphere of R = 1 cm imaged at 2 um per row), and not where it is
    # steep: a bias that would vary along the slit
    y = (x[r[:, None], cols] - bg[r[:, None], cols]).astype(np.float64)
    level = np.maximum(s[r[:, None], cols].astype(np.float64), 0.0)
    var = np.maximum(a + b * level, var_min) * np.ones((r.size, 1))
    usable = np.ones(y.shape, bool)
    if clip is not None:
        usable = x[r[:, None], cols] < clip
    yhat0 = np.maximum(f[r[:, None], cols].astype(np.float64), 0.0)
    # line shape: the Box-Cox exponent that makes the lines parabolas (0 = Gaussian,
    # -1 = Lorentzian), chosen on a subsample of peaks by the fits' chi^2
    lam = 0.0 if shape is None else float(shape)
    if shape is None and r.size >= 100:
        sub = np.linspace(0, r.size - 1, min(r.size, 1500)).astype(np.int64)
        best = None
        for lam_try in _SHAPES:
            fit = _fit_lines(y[sub], var[sub], usable[sub], yhat0[sub], u, lam_try)
            q = _chi2_ratio(fit.chi2, fit.dof, fit.good)
            if best is None or q < best[0]:
                best = (q, lam_try)
        lam = best[1]
    fit = _fit_lines(y, var, usable, yhat0, u, lam)
    x0, err, amp, good = fit.offset, fit.offset_err, fit.amplitude, fit.good
    # only a smaller scatter than modelled is corrected (see _chi2_ratio)
    ratio = _chi2_ratio(fit.chi2, fit.dof, good)
    err = err * math.sqrt(float(np.clip(ratio, 1.0 / 16.0, 1.0)))
    pos = c + x0
    r, pos, err, amp = r[good], pos[good], err[good], amp[good]
    if r.size > 1 and not np.all((np.diff(r) > 0) | (np.diff(pos) > 0)):
        o = np.lexsort((pos, r))
        r, pos, err, amp = r[o], pos[o], err[o], amp[o]
    return _Detection(Peaks(r.astype(np.int64), pos, err, amp), lam, float(ratio))


# ----------------------------------------------------------------------------- tracing
@dataclass(frozen=True)
class FringeTrace:
    """Fringes traced through a FECO stack.

    Attributes
    ----------
    labels : ndarray of int, shape (n_labels,)
        Relative fringe label, +1 per fringe toward larger column; label 0 is the
        leftmost fringe at the centre row of the reference frame. Fringes that
        enter later (or are only seen away from the centre) have labels < 0 or
        beyond the reference frame's last one.
    position : ndarray, shape (n_t, n_slit, n_labels)
        Sub-pixel column [px] of each fringe; NaN where it is not seen (outside
        the window, unresolved, ambiguous, or the frame is flagged "blank"/"lost").
    position_err : ndarray, same shape
        1-sigma statistical error [px] (from :func:`detect_peaks`).
    reference_frame : int or None
        The frame (index >= 0) in which the labels were fixed; None when the
        reference was another file or stack (``feco_profiles(reference=...)``,
        sidecar ``reference_file``), traced with this one and then dropped.
    centre_row : int
        The row at which labels are fixed and frames are linked in time.
    frame_flags : tuple of str
        Per frame ``""`` or a reason: ``"blank: ..."`` and ``"lost: ..."`` frames
        have NaN positions; ``"saturated: ..."`` frames keep their positions
        (clipped samples are left out of the sub-pixel fits) but are flagged.
    n_peaks : ndarray of int, shape (n_t,)
        Peaks detected per frame.
    link_notes : tuple of str
        Per frame ``""`` or why its time link is only a guess (``"jump: ..."``: with
        ``follow_jumps`` a frame whose fringes moved further than ``max_shift`` keeps the
        best-fitting labels; they may be off by whole fringes, which the order assignment
        of :func:`~ehd_pipeline.feco.feco_profiles` decides).
    line_chi2 : ndarray, shape (n_t,)
        Per frame, the median chi^2 of the sub-pixel line fits over its expected
        median (~1 for lines of the reference's shape; merged or split fringes fit
        a single line worse).
    doublets : float or None
        The pair separation threshold [px] when beta/gamma doublets were found and
        one member of each kept (see ``doublets`` of :func:`trace_fringes`).
    """

    labels: np.ndarray
    position: np.ndarray
    position_err: np.ndarray
    reference_frame: int | None
    centre_row: int
    frame_flags: tuple
    n_peaks: np.ndarray
    link_notes: tuple = ()
    line_chi2: np.ndarray | None = None
    doublets: float | None = None


_TOL = 0.3  # acceptance of a predicted position [local fringe spacings]
_MAX_SHIFT = 0.4  # default max_shift [local fringe spacings]
_GAP_ROWS = 6  # rows a fringe may stay unseen and still be predicted along the slit
_MIN_RUN = 5  # shortest accepted run of consecutive rows of one fringe
_ADJ = (0.55, 1.6)  # accepted distance to a labelled neighbour [its spacing], new labels
_CHUNK = 48  # frames linked along the slit together
_SAT_FRACTION = 1e-3  # flag "saturated" above this fraction of clipped pixels


def _fill_nearest(v: np.ndarray, default: float) -> np.ndarray:
    """Fill NaNs of the 1-D ``v`` with the nearest finite value (``default`` if none)."""
    ok = np.isfinite(v)
    if not ok.any():
        return np.full(v.shape, default)
    i = np.arange(v.size)
    src = i[ok]
    k = np.clip(np.searchsorted(src, i), 1, max(src.size - 1, 1))
    if src.size == 1:
        return np.full(v.shape, v[src[0]])
    left, right = src[k - 1], src[k]
    pick = np.where(np.abs(i - left) <= np.abs(right - i), left, right)
    return v[pick]


def _gaps(x: np.ndarray, default: float) -> np.ndarray:
    """Spacing between consecutive labels (L-1,) from positions (L,), NaNs filled by nearest."""
    g = np.diff(x)
    g = np.where(g > 0, g, np.nan)
    return _fill_nearest(g, default)


def _label_spacing(gap: np.ndarray) -> np.ndarray:
    """Per-label local spacing (..., L) from the gaps (..., L-1): mean of the two sides."""
    sp = np.empty(gap.shape[:-1] + (gap.shape[-1] + 1,))
    sp[..., 1:-1] = 0.5 * (gap[..., :-1] + gap[..., 1:])
    sp[..., 0] = gap[..., 0]
    sp[..., -1] = gap[..., -1]
    return sp


def _order_conflicts(match: np.ndarray, pj: np.ndarray, n: int):
    """Labels whose peak index is not strictly increasing with the label (rows of 2-D arrays).

    Returns (bad, prev, nxt): bad marks both sides of every duplicate or inversion;
    prev/nxt are the largest matched peak index at smaller labels and the smallest
    at larger labels (-1 / n+1 where none).
    """
    a = np.where(match, pj, -1)
    prevmax = np.maximum.accumulate(a, axis=1)
    prev = np.concatenate([np.full((a.shape[0], 1), -1), prevmax[:, :-1]], axis=1)
    b = np.where(match, pj, n + 1)
    nextmin = np.minimum.accumulate(b[:, ::-1], axis=1)[:, ::-1]
    nxt = np.concatenate([nextmin[:, 1:], np.full((a.shape[0], 1), n + 1)], axis=1)
    bad = match & ((pj <= prev) | (pj >= nxt))
    return bad, prev, nxt


def _match_nearest(P: np.ndarray, pred: np.ndarray):
    """Nearest element of the sorted 1-D ``P`` to each ``pred``: (index, signed distance)."""
    j = np.clip(np.searchsorted(P, pred), 1, max(P.size - 1, 1))
    if P.size == 1:
        j = np.zeros(pred.shape, dtype=np.int64)
        return j, P[j] - pred
    jl, jr = j - 1, j
    dl, dr = pred - P[jl], P[jr] - pred
    use_r = np.abs(dr) < np.abs(dl)
    idx = np.where(use_r, jr, jl)
    return idx, P[idx] - pred


def _centre_link(P, X1, X2, dt1, dt12, max_shift, n_px, margin):
    """Label the centre-row peaks ``P`` (sorted) of one frame from the last good frame(s).

    X1 / X2: centre-row positions (L,) of the last and the previous good frame, dt1 =
    t - t1 and dt12 = t1 - t2 in frames. Returns (X, flag); X is None if the frame is lost.
    """
    L = X1.size
    fin = np.isfinite(X1)
    default = float(np.median(np.diff(X1[fin]))) if fin.sum() > 1 else 10.0
    gap = _gaps(X1, default)
    sp = _label_spacing(gap)
    pred = X1
    if X2 is not None and dt12 != 0:
        v = (X1 - X2) / dt12
        vf = np.isfinite(v)
        if vf.sum() >= 2:
            pred = X1 + np.where(vf, v, np.median(v[vf])) * dt1
    # the frame's common shift: of the candidate shifts (each fringe to its nearest
    # and second-nearest peak) the one that fits most fringes best; ties (an equally
    # spaced comb) go to the smaller shift
    pf = pred[fin]
    j = np.clip(np.searchsorted(P, pf), 0, P.size - 1)
    cand = np.unique(np.concatenate([P[j] - pf, P[np.maximum(j - 1, 0)] - pf]))
    res = np.abs(_match_nearest(P, pf[None, :] + cand[:, None])[1])
    scale = float(np.median(sp[fin]))
    # truncated mean: a fringe off by more than the acceptance counts once, so an
    # alias that fits only the fringes of one parity loses against the true shift
    cost = np.mean(np.minimum(res, _TOL * scale), axis=1)
    ok_c = cost <= cost.min() + 0.02 * scale
    delta = float(cand[ok_c][np.argmin(np.abs(cand[ok_c]))])
    if max_shift is None:
        score, limit, unit = abs(delta) / scale, _MAX_SHIFT, "fringe spacings"
    else:
        score, limit, unit = abs(delta), float(max_shift), "px"
    if score > limit:
        return None, (
            f"lost: fringes moved by {score:.2f} {unit} at the centre row relative "
            f"to the prediction from the last good frame (> max_shift {limit:g} "
            f"{unit})"
        )
    pred = pred + delta
    X = np.full(L, np.nan)
    pj = np.full(L, -1, dtype=np.int64)
    j, dd = _match_nearest(P, np.where(fin, pred, 0.0))
    ok = fin & (np.abs(dd) < _TOL * sp)
    pj[ok] = j[ok]
    bad, _, _ = _order_conflicts(ok[None], pj[None], P.size)
    ok &= ~bad[0]
    pj[~ok] = -1
    # new fringes by adjacency, outward on both sides, and single gaps between labels
    claimed = np.zeros(P.size, bool)
    claimed[pj[ok]] = True
    changed = True
    while changed:
        changed = False
        lab = np.nonzero(pj >= 0)[0]
        if lab.size == 0:
            break
        for k, step in ((lab[0], -1), (lab[-1], +1)):
            kk, jj = k + step, pj[k] + step
            if 0 <= kk < L and 0 <= jj < P.size and not claimed[jj]:
                g = gap[min(k, kk)]
                ratio = abs(P[jj] - P[pj[k]]) / g
                if _ADJ[0] <= ratio <= _ADJ[1]:
                    pj[kk] = jj
                    claimed[jj] = True
                    changed = True
        for a_, b_ in zip(lab[:-1], lab[1:]):
            if b_ - a_ == 2 and pj[b_] - pj[a_] == 2 and not claimed[pj[a_] + 1]:
                pj[a_ + 1] = pj[a_] + 1
                claimed[pj[a_] + 1] = True
                changed = True
    have = pj >= 0
    X[have] = P[pj[have]]
    inside = fin & (pred > margin) & (pred < n_px - 1 - margin)
    expected = int(inside.sum())
    n_ok = int((have & fin).sum())
    if n_ok < max(2, 0.5 * expected):
        return None, (
            f"lost: only {n_ok} of the {expected} expected fringes found at the centre row"
        )
    return X, ""


def _link_slit(peaks_list, seeds, c, n_slit, n_px, gap0):
    """Link the fringes of F frames along the slit outward from row ``c`` (vectorised).

    peaks_list: F Peaks; seeds: (F, L) positions at row c (exact peak positions, NaN
    where none); gap0: (F, L-1) initial spacings. Returns positions and errors
    (F, n_slit, L) float32, NaN where not linked.
    """
    F, L = seeds.shape
    W = 2.0 * n_px + 16.0
    grp = np.concatenate([p.row + f * n_slit for f, p in enumerate(peaks_list)]).astype(np.int64)
    pos = np.concatenate([p.position for p in peaks_list])
    err = np.concatenate([p.position_err for p in peaks_list])
    keys = grp * W + pos
    N = keys.size
    out_x = np.full((F, n_slit, L), np.nan, np.float32)
    out_e = np.full((F, n_slit, L), np.nan, np.float32)
    if N == 0:
        return out_x, out_e
    fidx = np.arange(F)[:, None]
    # the seeds are peaks of row c: find them (exact keys)
    sfin = np.isfinite(seeds)
    q = (fidx * n_slit + c) * W + np.where(sfin, seeds, 0.0)
    js = np.clip(np.searchsorted(keys, q - 1e-3), 0, N - 1)
    sfin &= np.abs(keys[js] - q) < 1e-3  # (seeds may be float32-rounded)
    out_x[:, c, :] = np.where(sfin, pos[js], np.nan)
    out_e[:, c, :] = np.where(sfin, err[js], np.nan)
    keys_l, keys_r = np.r_[keys, np.inf], np.r_[-np.inf, keys]
    grp_pad = np.r_[grp, -1]
    lo_adj, hi_adj = _ADJ
    for direction in (+1, -1):
        lx = np.where(sfin, pos[js], np.nan)
        lr = np.where(sfin, float(c), np.nan)
        sl = np.zeros((F, L))
        gap = gap0.copy()
        rows = range(c + 1, n_slit) if direction > 0 else range(c - 1, -1, -1)
        for r in rows:
            age = np.abs(r - lr)
            act = np.isfinite(lx) & (age <= _GAP_ROWS)
            pred = lx + sl * (r - lr)
            sp = _label_spacing(gap)
            tol = _TOL * sp
            gW = (fidx * n_slit + r) * W
            q = gW + np.where(act, pred, -2.0 * n_px)
            j = np.searchsorted(keys, q)
            dl = q - keys_r[j]  # keys[j-1]
            dr = keys_l[j] - q  # keys[j]
            use_r = dr < dl
            jn = np.where(use_r, j, j - 1)
            dn = np.where(use_r, dr, dl)
            match = act & (dn < tol)
            pj = np.where(match, jn, -1)
            bad, prev, nxt = _order_conflicts(match, pj, N)
            if bad.any():
                match &= ~bad
                pj = np.where(match, pj, -1)
                _, prev, nxt = _order_conflicts(match, pj, N)
            # adjacency: label k from a matched k-1 (right) or k+1 (left)
            g_row = fidx * n_slit + r
            pad_pj = np.concatenate([np.full((F, 1), -1), pj, np.full((F, 1), -1)], axis=1)
            cr = pad_pj[:, :-2] + 1  # from k-1
            okr = (~match) & (pad_pj[:, :-2] >= 0)
            crc = np.clip(cr, 0, N)
            okr &= (cr < N) & (grp_pad[crc] == g_row) & (cr < nxt)
            cl = pad_pj[:, 2:] - 1  # from k+1
            okl = (~match) & (pad_pj[:, 2:] >= 0)
            clc = np.clip(cl, 0, N)
            okl &= (cl >= 0) & (grp_pad[clc] == g_row) & (cl > prev)
            if okr.any() or okl.any():
                gleft = np.concatenate([gap[:, :1], gap], axis=1)  # gap to k-1
                gright = np.concatenate([gap, gap[:, -1:]], axis=1)  # gap to k+1
                posp = np.r_[pos, np.nan]
                dist_r = posp[crc] - posp[np.clip(pad_pj[:, :-2], 0, N)]
                okr &= (dist_r >= lo_adj * gleft) & (dist_r <= hi_adj * gleft)
                dist_l = posp[np.clip(pad_pj[:, 2:], 0, N)] - posp[clc]
                okl &= (dist_l >= lo_adj * gright) & (dist_l <= hi_adj * gright)
                both = okr & okl
                okr &= ~(both & (cr != cl))
                okl &= ~(both & (cr != cl))
                new = okr | okl
                cand = np.where(okr, cr, cl)
                # an active label re-acquired this way must be near its prediction
                near = np.abs(posp[np.clip(cand, 0, N)] - pred) < 2.0 * tol
                new &= ~act | near
                if new.any():
                    m2 = match | new
                    pj2 = np.where(new, cand, pj)
                    bad2, _, _ = _order_conflicts(m2, pj2, N)
                    new &= ~bad2
                    match = match | new
                    pj = np.where(new, cand, pj)
            if not match.any():
                if not act.any():
                    # nothing left to follow in any frame of this chunk
                    break
                continue
            x = np.where(match, pos[np.maximum(pj, 0)], np.nan)
            out_x[:, r, :] = x
            out_e[:, r, :] = np.where(match, err[np.maximum(pj, 0)], np.nan)
            # state: slopes (new labels take the neighbour's), last positions, spacings
            had = match & np.isfinite(lx)
            with np.errstate(invalid="ignore", divide="ignore"):
                s_new = (x - lx) / (r - lr)
            s_nb = np.where(
                np.isfinite(np.roll(lx, 1, axis=1)), np.roll(sl, 1, axis=1), np.roll(sl, -1, axis=1)
            )
            sl = np.where(
                had, np.where(age <= 1.5, 0.5 * sl + 0.5 * s_new, s_new), np.where(match, s_nb, sl)
            )
            lx = np.where(match, x, lx)
            lr = np.where(match, float(r), lr)
            both = match[:, 1:] & match[:, :-1]
            gnew = x[:, 1:] - x[:, :-1]
            gap = np.where(both & (gnew > 0), 0.7 * gap + 0.3 * gnew, gap)
    _drop_short_runs(out_x, out_e, _MIN_RUN)
    return out_x, out_e


def _doublet_split(P: np.ndarray) -> float | None:
    """Largest separation [px] of a doublet member pair in the sorted row ``P``, or None.

    Unpolarised light shows every order as a beta/gamma pair about 0.1 order spacings
    apart. The row is a doublet row when its gaps alternate short/long with the short
    ones below 0.4 times the long ones; the threshold is their geometric mean.
    """
    g = np.diff(P)
    if g.size < 3:
        return None
    a, b = g[0::2], g[1::2]
    short, long_ = (a, b) if np.median(a) < np.median(b) else (b, a)
    if short.size == 0 or long_.size == 0 or np.max(short) > 0.4 * np.min(long_):
        return None
    return float(np.sqrt(np.max(short) * np.min(long_)))


def _keep_member(pk: "Peaks", split: float, keep: str, n_px: int) -> "Peaks":
    """Of every pair of peaks closer than ``split`` px in a row, keep the ``keep``
    ("high": larger column, "low": smaller) member; single peaks stay, except within
    ``split`` of the frame's edge on the kept side (their partner may be beyond it)."""
    if len(pk) < 2:
        return pk
    same = pk.row[1:] == pk.row[:-1]
    close = same & (np.diff(pk.position) < split)
    drop = np.zeros(len(pk), bool)
    paired = np.zeros(len(pk), bool)
    paired[:-1] |= close
    paired[1:] |= close
    if keep == "high":
        drop[:-1] |= close  # the lower member of a close pair
        drop |= ~paired & (pk.position > n_px - 1 - split)
    else:
        drop[1:] |= close
        drop |= ~paired & (pk.position < split)
    k = ~drop
    return Peaks(pk.row[k], pk.position[k], pk.position_err[k], pk.amplitude[k])


def _drop_short_runs(x: np.ndarray, e: np.ndarray, min_run: int) -> None:
    """NaN (in place) runs of fewer than ``min_run`` consecutive finite rows (axis 1)."""
    F, R, L = x.shape
    m = np.isfinite(x).transpose(0, 2, 1).reshape(-1, R)
    mp = np.concatenate([np.zeros((m.shape[0], 1), bool), m], axis=1)
    start = mp[:, 1:] & ~mp[:, :-1]
    rid = np.cumsum(start.ravel()).reshape(m.shape) * m
    length = np.bincount(rid.ravel())
    short = m & (length[rid] < min_run)
    if short.any():
        short = short.reshape(F, L, R).transpose(0, 2, 1)
        x[short] = np.nan
        e[short] = np.nan


def _find_centre(pos: np.ndarray, start: int) -> int:
    """Row where the reference frame's fringes sit at the smallest column on average.

    ``pos`` (n_slit, L) linked positions. The mean displacement of the fringes
    relative to row ``start`` is minimised; the centre is the midpoint of the run of
    rows within max(0.3 px, 4 noise) of the minimum (a flat contact region).
    """
    d = pos - pos[start][None, :]
    n = np.isfinite(d).sum(axis=1)
    with np.errstate(invalid="ignore"):
        curve = np.where(
            n > 0, np.nansum(np.where(np.isfinite(d), d, 0.0), axis=1) / np.maximum(n, 1), np.nan
        )
    ok = np.isfinite(curve)
    if ok.sum() < 5:
        return start
    rows = np.arange(curve.size)
    # light smoothing over 5 rows, NaN-aware
    v = np.where(ok, curve, 0.0)
    k = np.ones(5)
    num = np.convolve(v, k, mode="same")
    den = np.convolve(ok.astype(float), k, mode="same")
    sm = np.where(ok, num / np.maximum(den, 1), np.nan)
    dd = np.diff(curve[ok], 2)
    noise = 1.4826 * float(np.median(np.abs(dd - np.median(dd)))) / math.sqrt(6) if dd.size else 0
    m = int(np.nanargmin(sm))
    tol = max(0.3, 4.0 * noise)
    low = ok & (sm <= sm[m] + tol)
    # contiguous run (ignoring NaN rows) around m
    lo = m
    while lo - 1 >= 0 and (low[lo - 1] or not ok[lo - 1]):
        lo -= 1
    hi = m
    while hi + 1 < curve.size and (low[hi + 1] or not ok[hi + 1]):
        hi += 1
    sel = rows[lo : hi + 1][low[lo : hi + 1]]
    return int(round(0.5 * (sel[0] + sel[-1])))


def trace_fringes(
    frames,
    *,
    reference_frame=-1,
    centre_row=None,
    fringe_width=None,
    threshold=5.0,
    max_shift=None,
    follow_jumps=False,
    doublets=None,
    progress=None,
) -> FringeTrace:
    """Detect and trace the fringes of a FECO stack with fixed relative labels.

    Parameters
    ----------
    frames : array_like, shape (n_t, n_slit, n_px)
        The frames (e.g. ``FecoStack.frames``; a memmap is read frame by frame).
    reference_frame : int
        The frame whose centre row fixes the labels (may be negative: from the end).
    centre_row : int, optional
        Row at which labels are fixed and frames linked in time. Default: the row
        where the reference frame's fringes sit at the smallest column on average
        (the contact centre; the midpoint of a flat contact region).
    fringe_width : float, optional
        Fringe FWHM [px]; estimated once from the reference frame if None.
    threshold : float
        Detection threshold [robust noise sigmas], see :func:`detect_peaks`.
    max_shift : float, optional
        Largest accepted frame-to-frame motion [px] of the fringes at the centre
        row (median over fringes) relative to the prediction from the last good
        frame(s). Default: 0.4 times the local fringe spacing.
    follow_jumps : bool
        False: a frame that moved further is flagged "lost" (NaN). True: it keeps the
        labels of the best-fitting shift, with a ``link_notes`` entry; its labels are then
        only a hint (consecutive within the frame, possibly off by whole fringes).
    doublets : {"high", "low"}, optional
        Unpolarised images show each order as a beta/gamma doublet. When the reference
        frame's centre row is made of pairs (short/long gaps alternating, short < 0.4
        long), keep the member at the higher (``"high"``) or lower column of every
        pair closer than the geometric mean of the two gaps, in every frame and row
        (``FringeTrace.doublets`` then records the threshold). None: no pairing.
    progress : callable(done, total), optional
        Called after each frame (the last call once everything is linked).

    Returns
    -------
    FringeTrace

    Raises
    ------
    FringeError
        No fringes in the reference frame, or an impossible argument.

    Notes
    -----
    Method and assumptions:

    * **Along the slit** fringes are continuous and never cross (fringe orders
      are ordered in wavelength at every position). In each row a fringe is
      predicted linearly from its last rows; the nearest peak within 0.3 local
      spacings is accepted; two labels claiming one peak, or out-of-order links,
      leave both NaN (unresolved/ambiguous is a gap, not a guess). A fringe unseen
      for more than 6 rows is no longer predicted. A peak next to a labelled one,
      at 0.55-1.6 times the local spacing and not claimed, gets the neighbouring
      label +-1: fringes entering the window away from the centre (slit ends,
      a dimple's ring), or coming back after leaving it, are labelled by adjacency.
      Runs shorter than 5 rows are discarded (spurious peaks).
    * **In time** frames are linked only at the centre row, outward from the
      reference frame. The prediction is the linear extrapolation from the last
      two good frames (the last good frame's positions when there is only one).
      The frame's common "shift" relative to it is the candidate shift (each
      fringe to its nearest and second-nearest peak) with the smallest
      truncated mean residual over the fringes; near-ties (an equally spaced
      comb, or two-fringe aliases of an alternating one) go to the smallest
      shift. A shift above ``max_shift`` flags the frame "lost" (positions NaN)
      and the next frames are linked to the last good one; otherwise every
      fringe is matched within 0.3 spacings of prediction + shift. Assumed:
      the fringes move between frames by less than ~0.4 spacings relative to
      the prediction. The alternating odd/even spacings let a shift of half a
      spacing or more be told from the neighbour's opposite motion; with
      equal spacings a jump of 0.6-1 spacing cannot be detected from
      positions alone and would be taken for the smaller opposite motion.
    * New fringes at the centre row are labelled by adjacency (as above), from
      the outermost labelled ones. Labels therefore count fringes, and
      consecutive labels are consecutive orders only if no fringe is missed
      between them (a missed one leaves a distance of two spacings, which is
      not accepted).
    * A frame with fewer than 10 % of the reference frame's peaks, or none at
      the centre row, is "blank"; one where fewer than half the expected fringes
      are found at the centre row is "lost". Frames with more than 0.1 % of
      pixels at full scale are flagged "saturated" (positions kept).
    * Peaks are detected with one fringe width and one line shape (both from the
      reference frame) for the whole stack, in worker threads (numpy/scipy release
      the GIL); linking runs in the calling thread.
    * The errors of neighbouring rows are correlated by the slit smoothing
      (``smooth_rows = 1``, see :func:`detect_peaks`).
    """
    n_t = len(frames)
    if n_t == 0:
        raise FringeError("trace_fringes needs at least one frame")
    first = np.asarray(frames[0])
    if first.ndim != 2:
        raise FringeError(f"frames must be (n_t, n_slit, n_px); a frame has shape {first.shape}")
    n_slit, n_px = first.shape
    if not -n_t <= int(reference_frame) < n_t:
        raise FringeError(f"reference_frame {reference_frame} is outside the {n_t} frames")
    ref = int(reference_frame) % n_t
    if centre_row is not None and not 0 <= int(centre_row) < n_slit:
        raise FringeError(f"centre_row {centre_row} is outside the {n_slit} rows")
    if max_shift is not None and not float(max_shift) > 0:
        raise FringeError(f"max_shift must be a positive number of pixels, got {max_shift!r}")

    xref, clip_ref, int_ref = _as_frame(frames[ref])
    if fringe_width is None:
        fw = _estimate_width(xref)
        if not np.isfinite(fw):
            raise FringeError(
                f"no fringes found in the reference frame {ref} to estimate the "
                "fringe width from (pass fringe_width=FWHM_px, or check "
                "reference_frame)"
            )
    else:
        fw = float(fringe_width)
        if not fw > 0:
            raise FringeError(f"fringe_width must be a positive FWHM in px, got {fringe_width!r}")

    shape = None

    def work(i):
        x, clip, integer = (xref, clip_ref, int_ref) if i == ref else _as_frame(frames[i])
        if x.shape != (n_slit, n_px):
            raise FringeError(f"frame {i} has shape {x.shape}, frame 0 {(n_slit, n_px)}")
        sat = 0.0 if clip is None else float(np.count_nonzero(x >= clip)) / x.size
        det_ = _detect(x, clip, integer, fw, threshold, 1.0, shape)
        pk_ = det_.peaks if split is None else _keep_member(det_.peaks, split, doublets, n_px)
        return pk_, sat, det_.line_chi2

    # the line shape is chosen once, in the reference frame
    det = _detect(xref, clip_ref, int_ref, fw, threshold, 1.0, None)
    pk_ref, shape = det.peaks, det.shape
    sat_ref = 0.0 if clip_ref is None else float(np.count_nonzero(xref >= clip_ref)) / xref.size
    if len(pk_ref) == 0:
        raise FringeError(
            f"no fringes found in the reference frame {ref} (threshold "
            f"{threshold} sigma); check reference_frame and threshold"
        )
    margin = _edge_margin(fw)
    # --- labels in the reference frame: provisional along-slit link, centre row
    start = n_slit // 2 if centre_row is None else int(centre_row)
    split = None
    if doublets is not None:
        if doublets not in ("high", "low"):
            raise FringeError(f"doublets must be 'high', 'low' or None, got {doublets!r}")
        rows_with = pk_ref.row[pk_ref.row == start]
        split = (
            _doublet_split(np.sort(pk_ref.position[pk_ref.row == start]))
            if rows_with.size
            else None
        )
        if split is not None:
            pk_ref = _keep_member(pk_ref, split, doublets, n_px)
    rows_ref = pk_ref.row
    P0 = pk_ref.position[rows_ref == start]
    if P0.size < 1:
        # start at the row with the most peaks near the middle instead
        counts = np.bincount(rows_ref, minlength=n_slit)
        if centre_row is not None:
            raise FringeError(f"no fringes at centre_row {centre_row} of the reference frame {ref}")
        start = int(np.argmax(counts))
        P0 = pk_ref.position[rows_ref == start]
    spacing0 = float(np.median(np.diff(P0))) if P0.size > 1 else float(n_px) / 4
    # label index space: E_win labels on each side of those in view can appear along
    # the slit of one frame; the global space leaves room for many more over time
    E_win = int(min(400, math.ceil(n_px / max(spacing0 * 0.5, 1.0)))) + 2
    E = max(E_win, 2000)
    L = P0.size + 2 * E
    w_lo, w_hi = E - E_win, E + P0.size + E_win
    seeds = np.full((1, w_hi - w_lo), np.nan)
    seeds[0, E_win : E_win + P0.size] = P0
    gap0 = _gaps(seeds[0], spacing0)[None]
    xr_, _ = _link_slit([pk_ref], seeds, start, n_slit, n_px, gap0)
    if centre_row is None:
        c = _find_centre(xr_[0].astype(np.float64), start)
    else:
        c = start
    Xc = np.full(L, np.nan)
    Xc[w_lo:w_hi] = xr_[0, c]
    if np.isfinite(Xc).sum() < 1:
        raise FringeError(
            f"no fringe could be traced through the centre row {c} of the reference frame {ref}"
        )
    base = int(np.nonzero(np.isfinite(Xc))[0][0])  # label 0

    flags = [""] * n_t
    notes = [""] * n_t
    n_peaks = np.zeros(n_t, dtype=np.int64)
    line_chi2 = np.full(n_t, np.nan)
    results = {}  # frame -> (x, e) float32 (n_slit, L)
    pending = []  # (frame, peaks, seed)
    spacing_ref = float(np.nanmedian(np.diff(Xc))) if np.isfinite(Xc).sum() > 1 else spacing0

    def flush():
        if not pending:
            return
        sd = np.stack([p[2] for p in pending])
        have = np.nonzero(np.isfinite(sd).any(axis=0))[0]
        lo_ = max(0, int(have[0]) - E_win)
        hi_ = min(L, int(have[-1]) + 1 + E_win)
        sd = sd[:, lo_:hi_]
        g0 = np.stack([_gaps(s_, spacing_ref) for s_ in sd])
        xs, es = _link_slit([p[1] for p in pending], sd, c, n_slit, n_px, g0)
        for k, p in enumerate(pending):
            results[p[0]] = (xs[k], es[k], lo_)
        pending.clear()

    order = [ref] + list(range(ref + 1, n_t)) + list(range(ref - 1, -1, -1))
    n_ref = len(pk_ref)
    hist = {}
    n_workers = max(1, min(4, os.cpu_count() or 1))
    done = 0
    with ThreadPoolExecutor(max_workers=n_workers) as ex:
        it = iter(ex.map(work, order[1:]))
        for t in order:
            if t == ref:
                pk, sat, line_chi2[t] = pk_ref, sat_ref, det.line_chi2
            else:
                pk, sat, line_chi2[t] = next(it)
            n_peaks[t] = len(pk)
            if t == ref:
                X, flag = Xc, ""
                hist = {"fwd": [(ref, Xc)], "bwd": [(ref, Xc)]}
            else:
                side = "fwd" if t > ref else "bwd"
                h_ = hist[side]
                if side == "bwd" and len(h_) == 1 and len(hist["fwd"]) > 1:
                    h_.append(hist["fwd"][1])  # velocity from ref -> ref+1
                t1, X1 = h_[0]
                t2, X2 = h_[1] if len(h_) > 1 else (None, None)
                P = pk.position[pk.row == c]
                if len(pk) < 0.1 * n_ref or P.size == 0:
                    X, flag = (
                        None,
                        (
                            f"blank: {len(pk)} peaks ({P.size} at the centre row), "
                            f"reference frame {n_ref}"
                        ),
                    )
                else:
                    dt12 = 0 if t2 is None else t1 - t2
                    X, flag = _centre_link(P, X1, X2, t - t1, dt12, max_shift, n_px, margin)
                    if X is None and follow_jumps and flag.startswith("lost: fringes moved"):
                        X, _ = _centre_link(P, X1, X2, t - t1, dt12, math.inf, n_px, margin)
                        if X is not None:
                            notes[t] = "jump: " + flag[len("lost: ") :]
                            flag = ""
                if X is not None:
                    h_.insert(0, (t, X))
                    del h_[2:]
            if X is not None and sat > _SAT_FRACTION:
                flag = (
                    f"saturated: {100 * sat:.2f} % of pixels at full scale (clipped "
                    "samples left out of the sub-pixel fits)"
                )
            flags[t] = flag
            if X is not None:
                pending.append((t, pk, X))
                if len(pending) >= _CHUNK:
                    flush()
            done += 1
            if progress is not None and done < n_t:
                progress(done, n_t)
    flush()

    # --- assemble, keep the labels seen anywhere
    used = np.zeros(L, bool)
    for xs, _, lo_ in results.values():
        used[lo_ : lo_ + xs.shape[1]] |= np.isfinite(xs).any(axis=0)
    if not used.any():
        raise FringeError("no fringe could be traced in any frame")
    idx = np.nonzero(used)[0]
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    labels = np.arange(lo, hi) - base
    pos = np.full((n_t, n_slit, hi - lo), np.nan)
    perr = np.full((n_t, n_slit, hi - lo), np.nan)
    for t, (xs, es, lo_) in results.items():
        a_, b_ = max(lo, lo_), min(hi, lo_ + xs.shape[1])
        pos[t, :, a_ - lo : b_ - lo] = xs[:, a_ - lo_ : b_ - lo_]
        perr[t, :, a_ - lo : b_ - lo] = es[:, a_ - lo_ : b_ - lo_]
    for a_ in (labels, pos, perr, n_peaks):
        a_.setflags(write=False)
    if progress is not None:
        progress(n_t, n_t)
    return FringeTrace(
        labels=labels,
        position=pos,
        position_err=perr,
        reference_frame=ref,
        centre_row=int(c),
        frame_flags=tuple(flags),
        n_peaks=n_peaks,
        link_notes=tuple(notes),
        line_chi2=line_chi2,
        doublets=split,
    )
