"""Wavelength calibration of a FECO spectrometer image.

A calibration maps the **column** pixel index of a frame (a float, 0 = the
centre of the first column; see :mod:`ehd_pipeline.feco.images` for the frame
layout) to the **vacuum wavelength in metres** with a low-order polynomial

    lambda(p) = c_0 + c_1 p + ... + c_d p^d .

It may increase or decrease with the column. It is made either

* from given pixel/wavelength pairs (:func:`calibrate_from_pairs`), a linear
  least-squares fit; or
* from an exposure of a mercury lamp (:func:`calibrate_from_mercury`): the
  frame is averaged along the slit, the background flattened, the lines
  located to a fraction of a pixel and identified by their spacing against the
  green line 546.075 nm and the yellow doublet 576.959 / 579.065 nm (the
  close doublet, 2.106 nm apart, against the green line 30.9 nm away fixes
  both the scale and the direction of the wavelength axis).

Every calibration carries its points and residuals (fit - given) so that the
quality can be reported; ``residual_rms`` is NaN when the fit has no
redundancy (as many points as coefficients: the polynomial passes exactly
through the points and says nothing about their errors).

Calibration files (:func:`load_calibration`)
--------------------------------------------
YAML or JSON (the same block as the ``calibration`` key of the FECO sidecar)::

    pairs: [[102.31, 546.075e-9], [719.88, 576.959e-9], [762.40, 579.065e-9]]  # [px, m]
    degree: 1

or, with the wavelengths in nanometres, ``pairs_nm: [[102.31, 546.075], ...]``
instead of ``pairs``; or ``mercury_image: hg.tif`` (a path relative to the
file's folder) instead of either.

CSV, one pair per line after a header naming the wavelength unit (``nm``,
``um`` or ``m``); lines starting with ``#`` are comments, and a comment
``# degree: 2`` sets the polynomial degree (default 1)::

    pixel, wavelength [nm]
    102.31, 546.075
    719.88, 576.959
    762.40, 579.065

An image (``.tif``, ``.tiff``, ``.png``) is taken as a mercury exposure (all
pages of a multi-page TIFF are averaged).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial

from ..errors import CalibrationError, ConfigError, FormatError

__all__ = [
    "MERCURY_LINES",
    "WavelengthCalibration",
    "calibrate_from_mercury",
    "calibrate_from_pairs",
    "calibration_from_mapping",
    "load_calibration",
]

#: Vacuum wavelengths [m] of the mercury lines used for calibration: the green
#: line and the yellow doublet.
MERCURY_LINES = (546.075e-9, 576.959e-9, 579.065e-9)

#: Largest value accepted as a wavelength in metres (larger ones are surely nm).
_MAX_WAVELENGTH_M = 1e-3

_IMAGE_SUFFIXES = (".tif", ".tiff", ".png")
_UNITS = {"m": 1.0, "nm": 1e-9, "um": 1e-6, "µm": 1e-6, "μm": 1e-6}


def _frozen_array(a) -> np.ndarray:
    arr = np.array(a, dtype=np.float64, copy=True).ravel()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class WavelengthCalibration:
    """Polynomial map from column pixel to vacuum wavelength.

    Attributes
    ----------
    coefficients : ndarray, shape (degree + 1,)
        Power-series coefficients ``c_k`` of :class:`numpy.polynomial.Polynomial`
        in the pixel index (no domain scaling): lambda [m] = sum c_k p^k.
    degree : int
        Polynomial degree (>= 1).
    pixels : ndarray
        Column positions of the calibration points [px].
    wavelengths : ndarray
        Their vacuum wavelengths [m].
    residuals : ndarray
        Fit minus given wavelength at each point [m].
    residual_rms : float
        sqrt(sum residuals^2 / (n_points - degree - 1)) [m], the standard error
        of the fit; NaN when ``n_points == degree + 1`` (no redundancy, see
        :attr:`redundant`).
    source : str
        Where it came from: ``"pairs"``, ``"mercury"``, ``"mercury:<path>"``,
        a calibration file's path, ...
    held_out_rms : float
        Leave-one-line-out residual [m]: rms over the points of (the fit of the
        others at that point - its wavelength). Unlike ``residual_rms`` it tests
        the model (a missing quadratic term shows here); NaN with fewer than
        ``degree + 2`` points.
    degree_selection : str
        ``"given"``, or ``"held-out"`` when ``degree: auto`` chose the degree (1..3)
        with the smallest held-out residual.
    """

    coefficients: np.ndarray
    degree: int
    pixels: np.ndarray
    wavelengths: np.ndarray
    residuals: np.ndarray
    residual_rms: float
    source: str = "pairs"
    held_out_rms: float = math.nan
    degree_selection: str = "given"

    def __post_init__(self):
        coef = _frozen_array(self.coefficients)
        degree = int(self.degree)
        if degree < 1 or coef.size != degree + 1:
            raise CalibrationError(
                f"calibration ({self.source}): degree {self.degree} needs {degree + 1} "
                f"coefficients, got {coef.size}"
            )
        if not np.all(np.isfinite(coef)):
            raise CalibrationError(f"calibration ({self.source}): non-finite coefficients")
        pixels = _frozen_array(self.pixels)
        wavelengths = _frozen_array(self.wavelengths)
        residuals = _frozen_array(self.residuals)
        if not (pixels.size == wavelengths.size == residuals.size):
            raise CalibrationError(
                f"calibration ({self.source}): pixels, wavelengths and residuals must have one "
                f"length, got {pixels.size}, {wavelengths.size}, {residuals.size}"
            )
        for name, value in (
            ("coefficients", coef),
            ("pixels", pixels),
            ("wavelengths", wavelengths),
            ("residuals", residuals),
        ):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "degree", degree)
        rms = self.residual_rms
        object.__setattr__(self, "residual_rms", math.nan if rms is None else float(rms))
        object.__setattr__(self, "source", str(self.source))
        ho = self.held_out_rms
        object.__setattr__(self, "held_out_rms", math.nan if ho is None else float(ho))

    # -- evaluation --------------------------------------------------------
    @property
    def polynomial(self) -> Polynomial:
        """The map as a :class:`numpy.polynomial.Polynomial` (pixel -> m)."""
        return Polynomial(self.coefficients)

    @property
    def n_points(self) -> int:
        """Number of calibration points."""
        return int(self.pixels.size)

    @property
    def redundant(self) -> bool:
        """True when there are more points than coefficients (residuals are informative)."""
        return self.n_points > self.degree + 1

    @property
    def max_abs_residual(self) -> float:
        """Largest absolute residual [m] (0 for an exact fit)."""
        return float(np.max(np.abs(self.residuals))) if self.residuals.size else math.nan

    def __call__(self, pixel) -> np.ndarray:
        """Vacuum wavelength [m] at column ``pixel`` [px] (array_like, any shape)."""
        return np.polynomial.polynomial.polyval(
            np.asarray(pixel, dtype=np.float64), self.coefficients
        )

    def derivative(self, pixel) -> np.ndarray:
        """Dispersion d lambda / d pixel [m/px] at ``pixel`` (signed)."""
        dc = np.polynomial.polynomial.polyder(self.coefficients)
        return np.polynomial.polynomial.polyval(np.asarray(pixel, dtype=np.float64), dc)

    def inverse(self, wavelength) -> np.ndarray:
        """Column [px] at which the calibration gives ``wavelength`` [m].

        Exact for degree 1; otherwise Newton iterations started from the chord
        through the calibrated range. NaN where they do not converge (the
        wavelength lies where the polynomial is not monotonic or far outside
        the calibrated range).
        """
        wl = np.asarray(wavelength, dtype=np.float64)
        c = self.coefficients
        if self.degree == 1:
            return (wl - c[0]) / c[1]
        lo, hi = float(self.pixels.min()), float(self.pixels.max())
        if hi <= lo:
            lo, hi = 0.0, 1.0
        wlo, whi = self(lo), self(hi)
        x = lo + (wl - wlo) * (hi - lo) / (whi - wlo)
        scale = abs(float(whi - wlo)) / (hi - lo)  # typical |dispersion| [m/px]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for _ in range(60):
                step = (self(x) - wl) / self.derivative(x)
                x = x - step
                if np.all(np.abs(step[np.isfinite(step)]) < 1e-10):
                    break
            ok = np.isfinite(x) & (np.abs(self(x) - wl) <= 1e-9 * scale)
        return np.where(ok, x, np.nan)

    # -- provenance ----------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-able description (lists of floats; NaN residual_rms -> None)."""
        rms = self.residual_rms
        return {
            "kind": "polynomial",
            "degree": self.degree,
            "coefficients": [float(v) for v in self.coefficients],
            "pixels": [float(v) for v in self.pixels],
            "wavelengths": [float(v) for v in self.wavelengths],
            "residuals": [float(v) for v in self.residuals],
            "residual_rms": None if math.isnan(rms) else float(rms),
            "held_out_rms": None if math.isnan(self.held_out_rms) else float(self.held_out_rms),
            "degree_selection": self.degree_selection,
            "source": self.source,
            "units": {"pixel": "px", "wavelength": "m"},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> WavelengthCalibration:
        """Inverse of :meth:`to_dict` (residuals recomputed when absent)."""
        try:
            coef = d["coefficients"]
            degree = int(d.get("degree", len(coef) - 1))
            pixels = d.get("pixels", [])
            wavelengths = d.get("wavelengths", [])
        except (KeyError, TypeError) as exc:
            raise CalibrationError(
                f"not a calibration mapping ({exc}); "
                "expected the keys of WavelengthCalibration.to_dict()"
            ) from None
        kind = d.get("kind", "polynomial")
        if kind != "polynomial":
            raise CalibrationError(f"unknown calibration kind {kind!r}; only 'polynomial' exists")
        residuals = d.get("residuals")
        if residuals is None:
            residuals = np.polynomial.polynomial.polyval(
                np.asarray(pixels, float), coef
            ) - np.asarray(wavelengths, float)
        rms = d.get("residual_rms")
        return cls(
            coefficients=coef,
            degree=degree,
            pixels=pixels,
            wavelengths=wavelengths,
            residuals=residuals,
            residual_rms=math.nan if rms is None else rms,
            source=d.get("source", "dict"),
            held_out_rms=d.get("held_out_rms"),
            degree_selection=d.get("degree_selection", "given"),
        )

    def __repr__(self) -> str:
        rms = "exact" if math.isnan(self.residual_rms) else f"rms {self.residual_rms * 1e9:.4g} nm"
        return (
            f"WavelengthCalibration(degree={self.degree}, {self.n_points} points, {rms}, "
            f"source={self.source!r})"
        )


#: largest degree ``degree: auto`` tries
AUTO_MAX_DEGREE = 3


def held_out_rms(pixels, wavelengths, degree: int) -> float:
    """Leave-one-line-out residual [m] of a degree-``degree`` polynomial (NaN if too few).

    Each point is predicted by the fit of all the others; the rms of those
    prediction errors. Needs ``degree + 2`` points.
    """
    px = np.asarray(pixels, dtype=np.float64).ravel()
    wl = np.asarray(wavelengths, dtype=np.float64).ravel()
    if px.size < degree + 2:
        return math.nan
    err = []
    for i in range(px.size):
        keep = np.arange(px.size) != i
        if np.unique(px[keep]).size < degree + 1:
            return math.nan
        fit = Polynomial.fit(px[keep], wl[keep], degree)
        err.append(float(fit(px[i]) - wl[i]))
    return math.sqrt(float(np.mean(np.square(err))))


def _auto_degree(px, wl, source) -> int:
    """The degree 1..AUTO_MAX_DEGREE with the smallest held-out residual; a higher degree
    must lower it by more than 10 % (and 1e-15 m) to be taken."""
    best, best_rms = None, math.inf
    for d in range(1, AUTO_MAX_DEGREE + 1):
        r = held_out_rms(px, wl, d)
        if math.isnan(r):
            break
        if best is None or r < 0.9 * best_rms - 1e-15:
            best, best_rms = d, r
    if best is None:
        raise CalibrationError(
            f"calibration ({source}): degree: auto needs at least 3 points to "
            f"compare held-out residuals, got {px.size}; give the degree"
        )
    return best


def calibrate_from_pairs(
    pixels, wavelengths, degree: int | str = 1, source: str = "pairs"
) -> WavelengthCalibration:
    """Least-squares polynomial through pixel/wavelength pairs.

    Parameters
    ----------
    pixels : array_like, shape (n,)
        Column positions [px] (sub-pixel floats welcome).
    wavelengths : array_like, shape (n,)
        Vacuum wavelengths [m] at those columns.
    degree : int or "auto"
        Polynomial degree, >= 1 (1 = linear dispersion); ``"auto"``: the degree
        1..3 with the smallest leave-one-line-out residual (:func:`held_out_rms`).
    source : str
        Recorded in :attr:`WavelengthCalibration.source`.

    Returns
    -------
    WavelengthCalibration
        With residuals; ``residual_rms`` is NaN when ``n == degree + 1``
        (``redundant`` is False: an exact interpolation); ``held_out_rms`` the
        leave-one-line-out residual (NaN below ``degree + 2`` points).

    Raises
    ------
    CalibrationError
        Fewer than ``degree + 1`` distinct points (the message says how many
        are needed), wavelengths not in metres, non-finite values, or a
        polynomial that is not monotonic between the points.
    """
    px = np.asarray(pixels, dtype=np.float64).ravel()
    wl = np.asarray(wavelengths, dtype=np.float64).ravel()
    selection = "given"
    if isinstance(degree, str) and degree.strip().lower() == "auto":
        if px.size == wl.size and np.all(np.isfinite(px)) and np.all(np.isfinite(wl)):
            degree, selection = _auto_degree(px, wl, source), "held-out"
        else:
            degree = 1
    if (
        isinstance(degree, bool)
        or not isinstance(degree, (int, np.integer, float))
        or int(degree) != degree
        or degree < 1
    ):
        raise CalibrationError(
            f"calibration ({source}): degree must be an integer >= 1, got {degree!r}"
        )
    degree = int(degree)
    need = degree + 1
    if px.size != wl.size:
        raise CalibrationError(
            f"calibration ({source}): {px.size} pixels but {wl.size} wavelengths; "
            "give one wavelength per pixel"
        )
    if not (np.all(np.isfinite(px)) and np.all(np.isfinite(wl))):
        raise CalibrationError(f"calibration ({source}): non-finite pixel or wavelength values")
    if np.any(wl <= 0) or np.any(wl > _MAX_WAVELENGTH_M):
        raise CalibrationError(
            f"calibration ({source}): wavelengths must be in metres (e.g. 546.075e-9), got "
            f"{wl.min():.6g} .. {wl.max():.6g}; for nanometres use pairs_nm or a CSV header "
            "'wavelength [nm]'"
        )
    n_distinct = np.unique(px).size
    if px.size < need or n_distinct < need:
        raise CalibrationError(
            f"calibration ({source}): a degree-{degree} polynomial needs at least {need} "
            f"points at distinct pixels, got {n_distinct}; give more pixel/wavelength pairs "
            f"or lower the degree"
        )
    fit = Polynomial.fit(px, wl, degree)
    coef = np.zeros(need)
    conv = fit.convert().coef
    coef[: conv.size] = conv
    residuals = np.polynomial.polynomial.polyval(px, coef) - wl
    dof = px.size - need
    rms = math.sqrt(float(np.sum(residuals**2)) / dof) if dof > 0 else math.nan
    cal = WavelengthCalibration(
        coefficients=coef,
        degree=degree,
        pixels=px,
        wavelengths=wl,
        residuals=residuals,
        residual_rms=rms,
        source=source,
        held_out_rms=held_out_rms(px, wl, degree),
        degree_selection=selection,
    )
    grid = np.linspace(px.min(), px.max(), 257)
    slope = cal.derivative(grid)
    if not (np.all(slope > 0) or np.all(slope < 0)):
        raise CalibrationError(
            f"calibration ({source}): the degree-{degree} fit is not monotonic between pixels "
            f"{px.min():g} and {px.max():g}; check the pairs (a mistyped pixel or wavelength?) "
            "or lower the degree"
        )
    return cal


# -- mercury lamp ---------------------------------------------------------------


def _flatten(spectrum: np.ndarray) -> tuple[np.ndarray, float]:
    """Spectrum minus a running-median background, and the robust noise sigma."""
    from scipy import ndimage

    n = spectrum.size
    w = max(15, n // 8)
    w = min(w, n if n % 2 else n - 1)
    w |= 1
    background = ndimage.median_filter(spectrum, size=w, mode="nearest")
    background = ndimage.uniform_filter1d(background, size=max(3, w // 4) | 1, mode="nearest")
    flat = spectrum - background
    d = np.diff(flat)
    noise = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    floor = 1e-9 * float(np.max(np.abs(flat))) if flat.size else 0.0
    return flat, max(noise, floor, np.finfo(float).tiny)


def _parabola_vertex(y: np.ndarray, k: int) -> float:
    """Sub-pixel vertex of the peak at ``k``: parabola on log(y) (Gaussian), else on y."""
    if k <= 0 or k >= y.size - 1:
        return float(k)
    a, b, c = y[k - 1], y[k], y[k + 1]
    if a > 0 and b > 0 and c > 0:
        a, b, c = math.log(a), math.log(b), math.log(c)
    den = a - 2.0 * b + c
    if den >= 0:
        return float(k)
    return k + 0.5 * (a - c) / den


def _gauss_sum(x, *p):
    """b0 + b1 x + sum_j a_j exp(-(x - x_j)^2 / (2 s_j^2)); p = (b0, b1, a1, x1, s1, ...)."""
    out = p[0] + p[1] * x
    for j in range(2, len(p), 3):
        out = out + p[j] * np.exp(-0.5 * ((x - p[j + 1]) / p[j + 2]) ** 2)
    return out


def _refine(flat: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """Sub-pixel line centres: a joint fit of Gaussians (+ linear background) per cluster.

    Lines whose windows overlap (the yellow doublet) are fitted together so
    that one line's tail does not pull the other. A fit that fails or moves a
    centre by more than 1.5 px keeps the log-parabola vertex.
    """
    from scipy.optimize import curve_fit
    from scipy.signal import peak_widths

    start = np.array([_parabola_vertex(flat, int(k)) for k in peaks])
    widths = peak_widths(flat, peaks, rel_height=0.5)[0]
    sigmas = np.clip(widths / 2.3548, 0.5, None)
    pos = start.copy()
    # clusters of lines closer than 3 FWHM
    order = np.argsort(peaks)
    clusters, current = [], [order[0]]
    for a, b in zip(order[:-1], order[1:]):
        if peaks[b] - peaks[a] < 1.5 * (widths[a] + widths[b]):
            current.append(b)
        else:
            clusters.append(current)
            current = [b]
    clusters.append(current)
    x_all = np.arange(flat.size, dtype=np.float64)
    for members in clusters:
        lo = int(max(0, math.floor(peaks[members[0]] - 2.5 * widths[members[0]] - 2)))
        hi = int(min(flat.size, math.ceil(peaks[members[-1]] + 2.5 * widths[members[-1]] + 3)))
        x = x_all[lo:hi]
        y = flat[lo:hi]
        if x.size < 3 * len(members) + 3:
            continue
        xc = 0.5 * (x[0] + x[-1])
        p0 = [0.0, 0.0]
        for m in members:
            p0 += [flat[peaks[m]], start[m] - xc, sigmas[m]]
        try:
            popt, _ = curve_fit(_gauss_sum, x - xc, y, p0=p0, maxfev=4000)
        except (RuntimeError, ValueError):
            continue
        for j, m in enumerate(members):
            amp, centre, sig = popt[2 + 3 * j : 5 + 3 * j]
            centre += xc
            if (
                amp > 0
                and np.isfinite(centre)
                and abs(centre - start[m]) < 1.5
                and abs(sig) < 5 * sigmas[m] + 2
            ):
                pos[m] = centre
    return pos


def _identify(pos: np.ndarray, lines: np.ndarray):
    """Assign detected line positions to the given wavelengths by their spacing.

    Every pair of detected lines is tried as every ordered pair of reference
    lines (both directions of the wavelength axis); the linear map it defines
    predicts where the other lines must be. The assignment matching the most
    lines wins; two different assignments matching as many lines are
    ambiguous.

    Returns
    -------
    best : tuple of int
        Per reference line the index into ``pos`` (-1 when not seen), or None.
    rivals : list of tuple
        Other assignments with as many matched lines (ambiguity when non-empty).
    """
    n_p, n_l = pos.size, lines.size
    found: dict[tuple, float] = {}
    for i in range(n_p):
        for j in range(i + 1, n_p):
            dp = pos[j] - pos[i]
            if dp == 0:
                continue
            tol = max(1.0, 0.01 * abs(dp))
            for a in range(n_l):
                for b in range(n_l):
                    if a == b:
                        continue
                    scale = (lines[b] - lines[a]) / dp  # m/px, sign = direction
                    pred = pos[i] + (lines - lines[a]) / scale
                    near = np.abs(pos[None, :] - pred[:, None])  # (n_l, n_p)
                    idx = np.argmin(near, axis=1)
                    hit = near[np.arange(n_l), idx] <= tol
                    key = tuple(int(k) if h else -1 for k, h in zip(idx, hit))
                    used = [k for k in key if k >= 0]
                    if len(set(used)) != len(used):
                        continue
                    mismatch = float(np.sqrt(np.mean(near[np.arange(n_l), idx][hit] ** 2)))
                    found[key] = min(found.get(key, math.inf), mismatch)
    if not found:
        return None, []
    counts = {k: sum(1 for v in k if v >= 0) for k in found}
    best_count = max(counts.values())
    tied = sorted((k for k, c in counts.items() if c == best_count), key=lambda k: found[k])
    return (tied[0] if best_count >= 3 else None), tied[1:] if best_count >= 3 else []


def _columns(pos) -> str:
    return ", ".join(f"{p:.1f}" for p in pos) if len(pos) else "none"


def calibrate_from_mercury(
    image, lines=MERCURY_LINES, degree: int = 1, source: str = "mercury"
) -> WavelengthCalibration:
    """Calibrate from an exposure of a mercury lamp.

    Parameters
    ----------
    image : array_like, shape (n_slit, n_px) or (n_px,)
        The exposure, wavelength along axis 1 (columns) as in every frame;
        it is averaged along the slit (axis 0). A 1-D spectrum is used as is.
    lines : sequence of float
        Vacuum wavelengths [m] of the lines to identify (at least 3), by
        default :data:`MERCURY_LINES`. Other lamp lines in view are ignored.
    degree : int
        Polynomial degree; needs ``degree + 1`` identified lines (with the
        three default lines: degree 1, residuals informative, or degree 2, exact).
    source : str
        Recorded in the result (e.g. ``"mercury:<path>"``).

    Returns
    -------
    WavelengthCalibration
        Fitted through the sub-pixel line centres; ``residuals`` say how well
        the lines agree with the polynomial.

    Raises
    ------
    CalibrationError
        Fewer lines found than needed, no set of lines spaced like ``lines``,
        or two identifications that fit equally well; the message lists the
        columns of the lines found and suggests giving pixel/wavelength pairs.

    Notes
    -----
    The background is a running median over ~1/8 of the columns; the noise
    sigma is a robust (MAD) estimate from neighbouring-column differences. A
    line must stand 6 sigma (and 1 % of the brightest line) above the
    background. Centres come from a joint fit of Gaussians plus a linear
    background to each group of overlapping lines, started at the vertex of
    a parabola through the log intensities of the three brightest columns.
    """
    from scipy.signal import find_peaks

    arr = np.asarray(image, dtype=np.float64)
    if arr.ndim == 2:
        spectrum = arr.mean(axis=0)
    elif arr.ndim == 1:
        spectrum = arr
    else:
        raise CalibrationError(
            f"mercury calibration ({source}): need a 2-D frame or a 1-D "
            f"spectrum, got shape {arr.shape}"
        )
    if spectrum.size < 16 or not np.all(np.isfinite(spectrum)):
        raise CalibrationError(
            f"mercury calibration ({source}): the spectrum must have at least 16 finite columns"
        )
    ref = np.sort(np.asarray(lines, dtype=np.float64).ravel())
    if ref.size < 3 or np.any(ref <= 0) or np.any(ref > _MAX_WAVELENGTH_M):
        raise CalibrationError(
            f"mercury calibration ({source}): 'lines' must be at least 3 wavelengths in metres"
        )
    names = ", ".join(f"{v * 1e9:.3f}" for v in ref) + " nm"
    how = (
        "check that the exposure shows the lines (green 546.075 nm and the resolved yellow "
        "doublet 576.959/579.065 nm for mercury) and is not saturated, or give "
        "pixel/wavelength pairs instead (calibration: {pairs: [[px, wavelength_m], ...], "
        "degree: 1} in the sidecar, or a calibration file)"
    )
    flat, noise = _flatten(spectrum)
    height = max(6.0 * noise, 0.01 * float(flat.max()))
    peaks, _ = find_peaks(flat, height=height, prominence=height)
    need = max(3, (1 if isinstance(degree, str) else int(degree)) + 1)
    if peaks.size < 3:
        raise CalibrationError(
            f"mercury calibration ({source}): found {peaks.size} line(s) at column(s) "
            f"{_columns(peaks)} (threshold {height:.3g} counts above the background); "
            f"identifying {names} needs at least 3 lines; {how}"
        )
    pos = _refine(flat, peaks)
    best, rivals = _identify(pos, ref)
    if best is None:
        raise CalibrationError(
            f"mercury calibration ({source}): found {pos.size} lines at columns {_columns(pos)}, "
            f"but no three of them are spaced like {names}; {how}"
        )
    if rivals:
        alt = "; ".join(
            ", ".join(f"{ref[m] * 1e9:.3f} nm at {pos[k]:.1f}" for m, k in enumerate(r) if k >= 0)
            for r in [best] + rivals[:2]
        )
        raise CalibrationError(
            f"mercury calibration ({source}): the lines at columns {_columns(pos)} can be "
            f"identified in more than one way ({alt}); crop the image to the lines, or {how}"
        )
    chosen = [(pos[k], ref[m]) for m, k in enumerate(best) if k >= 0]
    if len(chosen) < need:
        raise CalibrationError(
            f"mercury calibration ({source}): a degree-{degree} polynomial needs {need} "
            f"identified lines, found {len(chosen)} ("
            + ", ".join(f"{w * 1e9:.3f} nm at column {p:.2f}" for p, w in chosen)
            + f"); lower the degree or {how}"
        )
    px, wl = np.array(chosen).T
    return calibrate_from_pairs(px, wl, degree=degree, source=source)


# -- files ------------------------------------------------------------------


def calibration_from_mapping(
    block: Mapping[str, Any],
    *,
    base_dir=None,
    source="calibration",
    degree: int | None = None,
    wavelength_axis: str = "x",
) -> WavelengthCalibration:
    """Build a calibration from the ``calibration`` block of a sidecar or file.

    Parameters
    ----------
    block : mapping
        ``{pairs: [[px, m], ...], degree}``, ``{pairs_nm: [[px, nm], ...], degree}``
        or ``{mercury_image: path, degree}`` (already schema-valid, or checked here).
    base_dir : str or Path, optional
        Folder a relative ``mercury_image`` is resolved against (default: cwd).
    source : str
        Named in errors and recorded for pairs.
    degree : int, optional
        Overrides the block's ``degree`` (default 1).
    wavelength_axis : {"x", "y"}
        Axis of the mercury image along which the wavelength runs (``y``: the
        image is transposed, as the frames are).
    """
    from .images import _validate_calibration_block

    _validate_calibration_block(block, source)
    deg = block.get("degree", 1) if degree is None else degree
    deg = deg if isinstance(deg, str) else int(deg)
    if "mercury_image" in block:
        path = Path(block["mercury_image"])
        if not path.is_absolute():
            path = Path(base_dir or ".") / path
        return _calibrate_from_image_file(path, degree=deg, wavelength_axis=wavelength_axis)
    if "pairs" in block:
        pairs, factor = block["pairs"], 1.0
    else:
        pairs, factor = block["pairs_nm"], 1e-9
    arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
    return calibrate_from_pairs(arr[:, 0], arr[:, 1] * factor, degree=deg, source=str(source))


def _calibrate_from_image_file(path: Path, *, degree: int, wavelength_axis: str = "x"):
    from .images import _read_image_file

    path = Path(path)
    if not path.is_file():
        raise FormatError(
            "mercury calibration image not found; check the path "
            "(relative paths are resolved against the sidecar's folder)",
            path,
        )
    frames, _bits = _read_image_file(path)
    image = np.asarray(frames, dtype=np.float64).mean(axis=0)
    if wavelength_axis == "y":
        image = image.T
    return calibrate_from_mercury(image, degree=degree, source=f"mercury:{path}")


def _read_csv(path: Path, degree: int | None) -> WavelengthCalibration:
    text = path.read_text("utf-8-sig")
    header, rows, file_degree = None, [], None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            m = re.match(r"#\s*degree\s*[:=]\s*(\d+)\s*$", line, re.IGNORECASE)
            if m:
                file_degree = int(m.group(1))
            continue
        cells = [c.strip() for c in re.split(r"[,;\t]", line)]
        if header is None:
            header = cells
            continue
        if len(cells) < 2:
            raise FormatError(f"line {lineno}: expected 'pixel, wavelength', got {raw!r}", path)
        try:
            rows.append((float(cells[0]), float(cells[1])))
        except ValueError:
            raise FormatError(f"line {lineno}: not two numbers: {raw!r}", path) from None
    if header is None or len(header) < 2:
        raise FormatError(
            "no header; the first line must be 'pixel, wavelength [nm]' (or [m])", path
        )
    m = re.match(r"wavelength\s*[\[(]\s*([^\])]+?)\s*[\])]", header[1], re.IGNORECASE)
    if not header[0].lower().startswith(("pixel", "px", "column")) or m is None:
        raise FormatError(
            f"header {', '.join(header)!r} not understood; it must be "
            "'pixel, wavelength [nm]' (or [um], [m])",
            path,
        )
    unit = m.group(1).lower()
    if unit not in _UNITS:
        raise FormatError(f"unknown wavelength unit {unit!r} in the header; use nm, um or m", path)
    if not rows:
        raise FormatError("no pixel/wavelength rows after the header", path)
    arr = np.array(rows)
    deg = degree if degree is not None else (file_degree or 1)
    return calibrate_from_pairs(arr[:, 0], arr[:, 1] * _UNITS[unit], degree=deg, source=str(path))


def load_calibration(
    path, *, degree: int | None = None, wavelength_axis: str = "x"
) -> WavelengthCalibration:
    """Read a wavelength calibration file (formats in the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.yaml`` / ``.yml`` / ``.json`` (pairs or a mercury image),
        ``.csv`` / ``.txt`` (pixel, wavelength with a unit in the header), or an
        image ``.tif`` / ``.tiff`` / ``.png`` of a mercury exposure.
    degree : int, optional
        Polynomial degree; overrides the file's (default 1).
    wavelength_axis : {"x", "y"}
        For images (and YAML naming one): the axis the wavelength runs along.

    Raises
    ------
    FormatError
        Missing or unreadable file, unknown suffix, bad CSV header or rows.
    ConfigError
        A YAML/JSON block breaking the calibration schema (naming the key).
    CalibrationError
        Too few points or lines, ambiguous mercury lines.
    """

    path = Path(path)
    if not path.is_file():
        raise FormatError("calibration file not found; check the path", path)
    suffix = path.suffix.lower()
    if suffix in _IMAGE_SUFFIXES:
        return _calibrate_from_image_file(path, degree=degree or 1, wavelength_axis=wavelength_axis)
    if suffix in (".csv", ".txt"):
        return _read_csv(path, degree)
    if suffix in (".yaml", ".yml", ".json"):
        from .._yaml import read_yaml

        try:
            doc = (
                json.loads(path.read_text("utf-8"))
                if suffix == ".json"
                else read_yaml(path, error=FormatError)
            )
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FormatError(f"not valid {suffix[1:].upper()} ({exc})", path) from None
        if not isinstance(doc, Mapping):
            raise ConfigError(
                f"{path}: expected a mapping with 'pairs' (or 'pairs_nm', "
                "'mercury_image') and 'degree'"
            )
        return calibration_from_mapping(
            doc,
            base_dir=path.parent,
            source=str(path),
            degree=degree,
            wavelength_axis=wavelength_axis,
        )
    raise FormatError(
        f"unknown calibration file type {suffix!r}; use .yaml, .json, .csv, .tif, .tiff or .png",
        path,
    )
