"""Synthetic FECO spectrometer images from a known film thickness D(x, t).

The forward model of the tests, written independently of
:mod:`ehd_pipeline.feco.optics` (which inverts fringes): the transmission of
the silvered interferometer comes from the ``tmm`` package on PyPI
(:func:`spectrum_tmm`, slow: one ``tmm.coh_tmm`` call per wavelength and
thickness), or from the characteristic-matrix product below
(:func:`spectrum_fast`, vectorised), which the tests check against ``tmm``
to 1e-10 before they trust it. Only the refractive-index data (mica, silver,
water, ...) are shared with the package: they are material facts, not method.

An image row is the spectrum at one position x along the slit: the lamp
spectrum times the interferometer's transmission, integrated over the
pixel's wavelength span (oversampled), blurred by the spectrometer's
instrument function (Gaussian), plus stray light and a dark offset, with shot
and read noise, quantised to 16 bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d


@dataclass(frozen=True)
class Interferometer:
    """glass | silver | mica | films... | medium (D) | mica | silver | glass.

    Thicknesses in metres; materials are names of
    :func:`ehd_pipeline.physics.optical.refractive_index` or numbers.
    """

    mica_thickness: float = 4.0e-6  # total of both sheets [m]
    medium: object = "water"
    mica: object = "mica"
    silver_thickness: float = 40e-9
    films: tuple = ()  # ((material, thickness), ...) on the left mica
    backing: object = "glass"

    silver: object = "silver"

    def layers(self, thickness, mica_change=0.0):
        """(materials, thicknesses) from the incident to the exit medium.

        ``mica_change`` [m] is added to each sheet (a wedge: see :func:`render`)."""
        half = self.mica_thickness / 2 + mica_change
        mats = (
            [self.backing, self.silver, self.mica]
            + [m for m, _ in self.films]
            + [self.medium, self.mica, self.silver, self.backing]
        )
        ds = (
            [np.inf, self.silver_thickness, half]
            + [d for _, d in self.films]
            + [thickness, half, self.silver_thickness, np.inf]
        )
        return mats, ds


def _index(material, wavelength):
    """Complex index: a callable ``wavelength [m] -> index`` (the generator's own constants,
    e.g. :func:`cauchy_mica`, :func:`drude_silver`), else the package's material table."""
    if callable(material):
        return np.asarray(material(np.asarray(wavelength, dtype=float)), dtype=complex)
    from ehd_pipeline.physics.optical import refractive_index

    return np.asarray(refractive_index(material, wavelength), dtype=complex)


def cauchy_mica(a=1.5757, b_A2=5.89e5):
    """The SFA groups' mica dispersion mu = a + b / lambda^2 (b in Angstrom^2), a callable."""

    def index(lam):
        return a + b_A2 / (np.asarray(lam) * 1e10) ** 2

    index.__name__ = f"cauchy_mica({a}, {b_A2})"
    return index


def drude_silver(eps_inf=5.0, plasma_ev=9.0, damping_ev=0.022):
    """A Drude silver, eps = eps_inf - wp^2 / (w^2 + i g w): the generator's own constants,
    deliberately not the Johnson & Christy table the package uses (their |eps| differ by a
    few per cent in the visible), so that the tests see a realistic optical-constant error."""

    def index(lam):
        w = 1239.841984e-9 / np.asarray(lam)  # photon energy [eV]
        eps = eps_inf - plasma_ev**2 / (w**2 + 1j * damping_ev * w)
        n = np.sqrt(eps.astype(complex))
        return np.where(n.imag < 0, -n, n)

    return index


def spectrum_tmm(wavelengths, thickness, optics: Interferometer, mica_change=0.0):
    """Transmission T(lambda) for one medium thickness [m], from ``tmm``."""
    import tmm

    wavelengths = np.asarray(wavelengths, dtype=float)
    mats, ds = optics.layers(float(thickness), float(mica_change))
    idx = np.array([_index(m, wavelengths) * np.ones(wavelengths.size) for m in mats])
    d_nm = [np.inf if not np.isfinite(d) else d * 1e9 for d in ds]
    out = np.empty(wavelengths.size)
    for i, lam in enumerate(wavelengths * 1e9):
        out[i] = tmm.coh_tmm("s", list(idx[:, i]), d_nm, 0.0, lam)["T"]
    return out


def spectrum_fast(wavelengths, thickness, optics: Interferometer, mica_change=0.0):
    """Transmission T, shape (thickness.size, wavelengths.size), vectorised.

    Characteristic matrices at normal incidence, layer by layer (indices
    N = n + i k, absorbing for k > 0, hence the signs):
    ``M_j = [[cos d, -i sin d / N], [-i N sin d, cos d]]`` with
    ``d = 2 pi N t / lambda``; ``t = 2 n0 / (n0 M11 + n0 ns M12 + M21 + ns M22)``.
    """
    lam = np.asarray(wavelengths, dtype=float)[None, :]
    D = np.atleast_1d(np.asarray(thickness, dtype=float))[:, None]
    dm = np.broadcast_to(np.atleast_1d(np.asarray(mica_change, dtype=float)), D.shape[:1])[:, None]
    mats, ds = optics.layers(0.0)
    mica_at = (2, 4 + len(optics.films))
    n0 = _index(mats[0], lam)
    ns = _index(mats[-1], lam)
    m11 = np.ones((D.shape[0], lam.shape[1]), complex)
    m12 = np.zeros_like(m11)
    m21 = np.zeros_like(m11)
    m22 = np.ones_like(m11)
    medium_at = 3 + len(optics.films)
    for j in range(1, len(mats) - 1):
        N = _index(mats[j], lam)
        d = D if j == medium_at else (ds[j] + dm if j in mica_at else ds[j])
        delta = 2 * np.pi * N * d / lam
        c, s = np.cos(delta), np.sin(delta)
        a11, a12, a21, a22 = c, -1j * s / N, -1j * N * s, c
        m11, m12, m21, m22 = (
            m11 * a11 + m12 * a21,
            m11 * a12 + m12 * a22,
            m21 * a11 + m22 * a21,
            m21 * a12 + m22 * a22,
        )
    t = 2 * n0 / (n0 * m11 + n0 * ns * m12 + m21 + ns * m22)
    return (ns.real / n0.real) * np.abs(t) ** 2


@dataclass(frozen=True)
class Camera:
    """Spectrometer and camera: wavelength axis, lamp, noise."""

    wavelength_first: float = 540e-9  # wavelength at column 0 [m]
    dispersion: float = 0.125e-9  # [m/px]; negative: wavelength decreases with column
    curvature: float = 0.0  # [m/px^2]: lambda = first + dispersion p + curvature p^2
    n_px: int = 512
    resolution: float = 0.15e-9  # instrument function sigma [m]
    lamp_centre: float = 580e-9
    lamp_width: float = 120e-9
    peak_counts: float = 30000.0  # counts at T = 1 ... scaled by `gain`
    transmission_scale: float = 1.0  # counts = peak_counts * T / transmission_scale
    dark: float = 300.0
    stray: float = 0.01  # stray light, fraction of the lamp
    read_noise: float = 6.0  # [counts]
    shot_noise: bool = True
    oversample: int = 3

    def wavelength(self, px):
        """Vacuum wavelength [m] at (fractional) column ``px``: the true pixel map."""
        px = np.asarray(px, dtype=float)
        return self.wavelength_first + self.dispersion * px + self.curvature * px**2

    def pixel_wavelengths(self):
        return self.wavelength(np.arange(self.n_px))

    def fine_wavelengths(self):
        k = self.oversample
        px = (np.arange(self.n_px * k) + 0.5) / k - 0.5
        return self.wavelength(px)

    def lamp(self, lam):
        return np.exp(-0.5 * ((lam - self.lamp_centre) / self.lamp_width) ** 2)


def _expose(T_fine, camera: Camera, rng):
    """Fine transmission spectra (..., n_px*oversample) -> noisy 16-bit counts."""
    lam = camera.fine_wavelengths()
    signal = camera.lamp(lam) * (T_fine / camera.transmission_scale + camera.stray)
    sigma_px = camera.resolution / abs(camera.dispersion) * camera.oversample
    signal = gaussian_filter1d(signal, sigma_px, axis=-1, mode="nearest")
    signal = signal.reshape(signal.shape[:-1] + (camera.n_px, camera.oversample)).mean(-1)
    counts = camera.peak_counts * signal + camera.dark
    if rng is not None:
        if camera.shot_noise:
            counts = rng.poisson(np.clip(counts, 0, None)).astype(float)
        counts = counts + rng.normal(0.0, camera.read_noise, counts.shape)
    return np.clip(np.rint(counts), 0, 65535).astype(np.uint16)


def render(
    D,
    optics: Interferometer,
    camera: Camera = Camera(),
    *,
    engine="fast",
    seed=0,
    noise=True,
    mica_change=None,
):
    """Frames (n_t, n_slit, n_px) uint16 for film thicknesses D (n_t, n_slit) [m].

    ``engine="tmm"`` computes each distinct thickness with ``tmm`` (slow);
    ``"fast"`` with :func:`spectrum_fast`. ``mica_change`` (n_slit,) [m]: added to each
    mica sheet at each row (a non-uniform mica, e.g. a wedge).
    """
    D = np.atleast_2d(np.asarray(D, dtype=float))
    lam = camera.fine_wavelengths()
    dm = (
        np.zeros(D.shape)
        if mica_change is None
        else np.broadcast_to(np.asarray(mica_change, dtype=float)[None, :], D.shape)
    )
    key = np.stack([np.round(D, 15), np.round(dm, 15)], -1).reshape(-1, 2)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = np.asarray(inv).ravel()
    if engine == "tmm":
        T_u = np.array([spectrum_tmm(lam, d, optics, m) for d, m in uniq])
    elif engine == "fast":
        T_u = np.concatenate(
            [
                spectrum_fast(lam, uniq[i : i + 256, 0], optics, uniq[i : i + 256, 1])
                for i in range(0, uniq.shape[0], 256)
            ]
        )
    else:
        raise ValueError(engine)
    T = T_u[inv.reshape(D.shape)]
    rng = np.random.default_rng(seed) if noise else None
    return _expose(T, camera, rng)


def mercury_frame(camera: Camera = Camera(), n_slit=32, *, seed=1, lines=None):
    """A mercury-lamp exposure: the lines as Gaussians of the instrument width."""
    from ehd_pipeline.feco.calibration import MERCURY_LINES

    lines = MERCURY_LINES if lines is None else lines
    lam = camera.pixel_wavelengths()
    s = max(camera.resolution, 0.6 * abs(camera.dispersion))
    spec = sum(np.exp(-0.5 * ((lam - l0) / s) ** 2) for l0 in lines)
    rng = np.random.default_rng(seed)
    img = 20000 * spec[None, :] * np.ones((n_slit, 1)) + camera.dark
    img = img + rng.normal(0, camera.read_noise, img.shape)
    return np.clip(np.rint(img), 0, 65535).astype(np.uint16)


def parabolic_profile(x, D0, radius):
    """D(x) = D0 + x^2 / (2 R) [m] for slit positions x [m]."""
    return D0 + np.asarray(x) ** 2 / (2 * radius)
