r"""Refractive-index models for the optics of FECO interferometry (SI units).

:func:`refractive_index` maps a vacuum wavelength [m] to the complex index
:math:`\tilde n = n + i k` (:math:`k \ge 0` for an absorbing material, the
convention of the fields :math:`e^{i(kz - \omega t)}`, which is also the one of
the ``tmm`` package).  Materials are given by name (see :data:`MATERIALS`) or as
a number (a constant, dispersion-free index).

Models and sources
------------------
``mica_gamma``, ``mica_beta`` (``mica`` is ``mica_gamma``)
    Muscovite mica, the two in-plane principal indices seen at normal incidence,
    as the Cauchy formulas used throughout the surface-forces literature
    (Israelachvili, J. N., *J. Colloid Interface Sci.* **44**, 259-272 (1973),
    "Thin film studies using multiple-beam interferometry"):

    .. math:: \mu_\gamma = 1.5846 + \frac{4.76\times10^{5}}{\lambda^2},\qquad
              \mu_\beta = 1.5794 + \frac{4.76\times10^{5}}{\lambda^2}
              \quad(\lambda\ \text{in \AA}).

    Valid range used here: 350-900 nm.
``silver``
    Johnson, P. B. & Christy, R. W., *Phys. Rev. B* **6**, 4370-4379 (1972),
    Table I: the 17 tabulated points from 354.2 nm to 821.1 nm; ``n`` and ``k``
    interpolated separately with a shape-preserving piecewise-cubic (PCHIP)
    interpolant in wavelength (continuous first derivative).  Outside the table
    the index is not extrapolated.
``water``
    Four-term Sellmeier fit of Daimon, M. & Masumura, A., *Appl. Opt.* **46**,
    3811-3820 (2007), for 24 degC (n = 1.3330 at 589.3 nm); 200-1100 nm.
``glass``
    Schott N-BK7 Sellmeier formula (Schott optical glass data sheet);
    300-2500 nm.
``pdms``
    Cured Sylgard-184-like poly(dimethylsiloxane): a representative two-term
    Cauchy dispersion through n = 1.4118 at 589.3 nm with an Abbe number of
    about 50 (n_F - n_C = 0.0082); the index of a particular elastomer varies by
    a few 1e-3 with the cure, so pass the measured value as a number when it is
    known.  350-1000 nm.
``tetradecane``
    n-Tetradecane: two-term Cauchy dispersion through n_D = 1.4290 (20 degC,
    CRC Handbook) with the Abbe number 59 typical of the liquid n-alkanes
    (n_F - n_C = 0.00727).  350-1000 nm.
``air``
    Constant 1.000277 (dry air at 15 degC, 101 kPa, visible; dispersion below
    2e-6 over the visible range is neglected).

Wavelengths that are NaN give NaN (so that missing fringe positions flow
through an analysis); finite wavelengths outside a material's range raise
:class:`~ehd_pipeline.errors.ConfigError` naming the range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..errors import ConfigError

__all__ = ["MATERIALS", "refractive_index", "material_range"]


# Johnson & Christy (1972), silver: wavelength [um], n, k.
_SILVER_JC = np.array(
    [
        [0.3542, 0.10, 1.419],
        [0.3679, 0.07, 1.657],
        [0.3815, 0.05, 1.864],
        [0.3974, 0.05, 2.070],
        [0.4133, 0.05, 2.275],
        [0.4305, 0.04, 2.462],
        [0.4509, 0.04, 2.657],
        [0.4714, 0.05, 2.869],
        [0.4959, 0.05, 3.093],
        [0.5209, 0.05, 3.324],
        [0.5486, 0.06, 3.586],
        [0.5821, 0.05, 3.858],
        [0.6168, 0.06, 4.152],
        [0.6595, 0.05, 4.483],
        [0.7045, 0.04, 4.838],
        [0.7560, 0.03, 5.242],
        [0.8211, 0.04, 5.727],
    ]
)
_SILVER_N = PchipInterpolator(_SILVER_JC[:, 0] * 1e-6, _SILVER_JC[:, 1])
_SILVER_K = PchipInterpolator(_SILVER_JC[:, 0] * 1e-6, _SILVER_JC[:, 2])


def _cauchy(a: float, b_um2: float) -> Callable[[np.ndarray], np.ndarray]:
    """``n = a + b / lambda^2`` with ``b`` in um^2 and lambda in metres."""

    def index(lam):
        lam_um = lam * 1e6
        return a + b_um2 / lam_um**2

    return index


def _cauchy_through(n_d: float, n_f_minus_n_c: float) -> Callable[[np.ndarray], np.ndarray]:
    """Two-term Cauchy formula through n_D (589.3 nm) with the given n_F - n_C."""
    inv2 = lambda lam_um: 1.0 / lam_um**2  # noqa: E731
    b = n_f_minus_n_c / (inv2(0.4861327) - inv2(0.6562725))
    a = n_d - b * inv2(0.5892938)
    return _cauchy(a, b)


def _sellmeier(bs, cs_um2) -> Callable[[np.ndarray], np.ndarray]:
    """``n^2 = 1 + sum B_i lambda^2 / (lambda^2 - C_i)`` with C_i in um^2."""
    bs = tuple(bs)
    cs = tuple(cs_um2)

    def index(lam):
        l2 = (lam * 1e6) ** 2
        n2 = 1.0
        for b, c in zip(bs, cs):
            n2 = n2 + b * l2 / (l2 - c)
        return np.sqrt(n2)

    return index


def _silver(lam):
    return _SILVER_N(lam) + 1j * _SILVER_K(lam)


# Cauchy coefficient 4.76e5 A^2 = 4.76e-3 um^2
_MICA_B = 4.76e5 * 1e-8


@dataclass(frozen=True)
class _Material:
    model: Callable[[np.ndarray], np.ndarray]
    lo: float  # [m]
    hi: float  # [m]


_TABLE: dict[str, _Material] = {
    "mica_gamma": _Material(_cauchy(1.5846, _MICA_B), 350e-9, 900e-9),
    "mica_beta": _Material(_cauchy(1.5794, _MICA_B), 350e-9, 900e-9),
    "silver": _Material(_silver, float(_SILVER_JC[0, 0]) * 1e-6, float(_SILVER_JC[-1, 0]) * 1e-6),
    "water": _Material(
        _sellmeier(
            (5.666959820e-1, 1.731900098e-1, 2.095951857e-2, 1.125228406e-1),
            (5.084151894e-3, 1.818488474e-2, 2.625439472e-2, 1.073842352e1),
        ),
        200e-9,
        1100e-9,
    ),
    "glass": _Material(
        _sellmeier(
            (1.03961212, 0.231792344, 1.01046945), (0.00600069867, 0.0200179144, 103.560653)
        ),
        300e-9,
        2500e-9,
    ),
    "pdms": _Material(_cauchy_through(1.4118, 0.0082), 350e-9, 1000e-9),
    "tetradecane": _Material(_cauchy_through(1.4290, 0.00727), 350e-9, 1000e-9),
    "air": _Material(lambda lam: np.full_like(lam, 1.000277), 0.0, np.inf),
}
_TABLE["mica"] = _TABLE["mica_gamma"]

_ALIASES = {"ag": "silver", "bk7": "glass", "n-bk7": "glass", "h2o": "water", "vacuum": None}

#: Names accepted by :func:`refractive_index` (besides plain numbers).
MATERIALS: tuple[str, ...] = (
    "mica",
    "mica_gamma",
    "mica_beta",
    "silver",
    "water",
    "pdms",
    "tetradecane",
    "air",
    "glass",
)


def _lookup(material: str) -> _Material | None:
    key = material.strip().lower()
    key = _ALIASES.get(key, key)
    if key is None:  # vacuum
        return None
    try:
        return _TABLE[key]
    except KeyError:
        raise ConfigError(
            f"unknown optical material {material!r}; known materials: {', '.join(MATERIALS)} "
            "(or give the refractive index as a number, e.g. 1.45)"
        ) from None


def material_range(material: str) -> tuple[float, float]:
    """Wavelength range ``(lo, hi)`` [m] in which the model of ``material`` is valid.

    Raises
    ------
    ConfigError
        Unknown material name.
    """
    m = _lookup(material)
    return (0.0, np.inf) if m is None else (m.lo, m.hi)


def refractive_index(material: str | float | complex, wavelength) -> np.ndarray:
    """Complex refractive index ``n + i k`` of ``material`` at vacuum ``wavelength``.

    Parameters
    ----------
    material : str, float or complex
        A name of :data:`MATERIALS` (case-insensitive; aliases ``ag``, ``bk7``,
        ``h2o``, ``vacuum``) or a constant index (``k >= 0`` absorbing).
    wavelength : float or array_like
        Vacuum wavelength [m].  NaN entries give NaN.

    Returns
    -------
    numpy.ndarray
        Complex index, the shape of ``wavelength``.

    Raises
    ------
    ConfigError
        Unknown material name (the message lists the known ones), a finite
        wavelength outside the material's tabulated / fitted range (the message
        names the range), or a non-positive wavelength.
    """
    lam = np.asarray(wavelength, dtype=float)
    finite = np.isfinite(lam)
    if np.any(lam[finite] <= 0) or np.any(np.isinf(lam)):
        raise ConfigError(
            f"wavelengths must be positive and finite [m]; got min {np.nanmin(lam)!r}"
        )
    if isinstance(material, (int, float, complex, np.number)) and not isinstance(material, bool):
        value = complex(material)
        if value.imag < 0:
            raise ConfigError(
                f"refractive index {material!r}: the extinction coefficient k "
                "must be >= 0 (convention n + i k)"
            )
        out = np.full(lam.shape, value, dtype=complex)
        out[~finite] = np.nan
        return out
    if not isinstance(material, str):
        raise ConfigError(
            f"optical material must be a name or a number, got {type(material).__name__}"
        )
    model = _lookup(material)
    if model is None:
        out = np.ones(lam.shape, dtype=complex)
        out[~finite] = np.nan
        return out
    vals = lam[finite]
    if vals.size and (vals.min() < model.lo or vals.max() > model.hi):
        bad = vals[(vals < model.lo) | (vals > model.hi)]
        raise ConfigError(
            f"wavelength {bad[0] * 1e9:.1f} nm is outside the range of the {material!r} index model, "
            f"{model.lo * 1e9:.1f}-{model.hi * 1e9:.1f} nm; restrict the wavelength range or give "
            "the index as a number"
        )
    out = np.full(lam.shape, np.nan + 0j, dtype=complex)
    out[finite] = model.model(vals)
    return out
