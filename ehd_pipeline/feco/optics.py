r"""Optics of FECO interferometry: fringe orders, film thickness from fringe wavelengths.

Conventions (SI units: wavelengths and thicknesses in metres)
-------------------------------------------------------------
- Indices are complex ``n + i k`` (``k >= 0`` absorbing; fields
  :math:`e^{i(kz-\omega t)}`, as in the ``tmm`` package), normal incidence.
- Symmetric interferometer: silver | mica (T/2) | medium (D) | mica (T/2) | silver,
  ``T`` the *total* mica thickness.
- **Fringe order** ``n``: the ideal-mirror resonance :math:`2\mu_{mica}(\lambda)T = n\lambda`
  at contact (D = 0).  Orders decrease by one from one fringe to the next at
  longer wavelength.  With real silver the measured fringes sit at
  :math:`2\mu T/\lambda = n - \epsilon(\lambda)`, with :math:`2\pi\epsilon` the
  round-trip reflection phase of the two silver layers in excess of the ideal
  mirrors' (:math:`\epsilon \approx 0.2`-0.3 for silver on mica): the order is the
  nearest integer, and the thickness fitted from the contact fringes is the
  *optical* mica thickness, which includes the field's penetration into the silver
  (see :class:`MultilayerInterferometer` for the exact treatment).

Israelachvili's equation and its branch
----------------------------------------
For ideal mirrors the fringe of order ``n`` at separation ``D`` sits at
:math:`\lambda_n^D` with (Israelachvili 1973, *J. Colloid Interface Sci.* 44, 259)

.. math:: \tan\frac{2\pi\mu D}{\lambda_n^D} =
          \frac{2\bar\mu\sin x}{(1+\bar\mu^2)\cos x \pm (\bar\mu^2-1)},\qquad
          x = n\pi\Bigl(1 - \frac{\mu_{mica}(\lambda_n^D)\,\lambda_n^0}
                               {\mu_{mica}(\lambda_n^0)\,\lambda_n^D}\Bigr),

:math:`\bar\mu = \mu_{mica}/\mu`, both indices at :math:`\lambda_n^D` (the ratio of the
mica indices is the mica dispersion; without dispersion ``x = n pi (1 - lambda0/lambdaD)``).
**Parity.**  With the order convention above (ideal mirrors are *nodes* of the electric
field, :math:`r = -1`), the field of an *even* order has a node at the centre of the
cavity, where the medium is: even orders take the ``+`` sign and their shift is, to first
order, independent of the medium index, :math:`D = n\Delta\lambda/2\mu_{mica}`; odd orders
take the ``-`` sign, :math:`D = n\Delta\lambda\,\mu_{mica}/2\mu^2`.  (The usual statement,
"+ for odd n", belongs to a numbering that differs from this convention by one, or to
zero-phase mirrors; with the convention here the swapped parity misses silvered-stack
spectra computed with ``tmm`` by tens of nanometres, see ``tests/feco/test_optics.py``.)

The tangent is multivalued; :func:`israelachvili_thickness` evaluates the equivalent
branch-free form, derived from the half-cavity phase: with
:math:`\delta_1 = \pi\mu_{mica}T/\lambda` the phase across one mica sheet and
:math:`\tan\varphi = \tan\delta_1/\bar\mu` (``phi`` continuous in ``delta_1``), the mode of
order ``n`` satisfies :math:`2\pi\mu D/\lambda + 2\varphi = n\pi`, hence

.. math:: \frac{2\pi\mu D}{\lambda} = x + 2\arctan
          \frac{s(1-\bar\mu)\sin x}{(\bar\mu+1) + s(\bar\mu-1)\cos x},\qquad s = (-1)^n,

whose denominator never vanishes, so the principal ``arctan`` is the physical branch for
every ``x``: ``D`` is a smooth, increasing function of :math:`\lambda_n^D`, zero at
:math:`\lambda_n^D = \lambda_n^0` and negative just below it.

Multilayer model
----------------
:class:`MultilayerInterferometer` computes the stack with its own characteristic-matrix
(transfer-matrix) code and finds ``D`` from the exact resonance phase (see its docstring
for the phase and order convention).  Both interferometers share the interface
``fit_contact(wavelengths) -> ContactFit`` and
``thickness(wavelength, order, contact) -> Thickness``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, FringeError
from ..physics.optical import refractive_index

__all__ = [
    "ContactFit",
    "MultilayerInterferometer",
    "SymmetricInterferometer",
    "Thickness",
    "contact_orders",
    "israelachvili_thickness",
    "small_separation_thickness",
]

#: Largest accepted fractional order mismatch of a contact fringe.
MAX_ORDER_RESIDUAL = 0.25

_DINDEX_STEP = 1e-12  # [m] step of the numerical derivative of an index model


@dataclass(frozen=True)
class ContactFit:
    """Fringe orders and mica thickness from the contact (reference) fringes, D = 0.

    Attributes
    ----------
    orders : numpy.ndarray
        ``(n_fringes,)`` int, one per given wavelength, in the order given.
    mica_thickness : float
        Total mica thickness ``T`` [m] (for the symmetric model the optical
        thickness, which includes the penetration of the field into the silver).
    residual : numpy.ndarray
        ``(n_fringes,)`` fractional order mismatch before rounding (continuous
        order of the best fit minus the integer order), dimensionless.
    wavelengths : numpy.ndarray
        ``(n_fringes,)`` the contact wavelengths :math:`\\lambda_n^0` [m] given.
    """

    orders: np.ndarray
    mica_thickness: float
    residual: np.ndarray
    wavelengths: np.ndarray

    def contact_wavelength(self, order) -> np.ndarray:
        """:math:`\\lambda_n^0` [m] of ``order`` (array_like); NaN for orders not fitted."""
        order = np.asarray(order)
        out = np.full(order.shape, np.nan)
        valid = (
            np.isfinite(order) & (np.round(order) == order)
            if order.dtype.kind == "f"
            else np.ones(order.shape, dtype=bool)
        )
        for n, lam in zip(self.orders, self.wavelengths):
            out[valid & (order == n)] = lam
        return out


@dataclass(frozen=True)
class Thickness:
    """Film thickness from fringe wavelengths.

    Attributes
    ----------
    thickness : numpy.ndarray
        ``D`` [m], the broadcast shape of the inputs; NaN where there is no solution.
    dthickness_dwavelength : numpy.ndarray
        :math:`dD/d\\lambda^D` (dimensionless), same shape, for propagating the
        uncertainty of the fringe wavelength.
    """

    thickness: np.ndarray
    dthickness_dwavelength: np.ndarray


# --------------------------------------------------------------------------- indices
def _index(spec, lam) -> np.ndarray:
    """Complex index of ``spec``: a callable ``wavelength [m] -> index`` (e.g. a
    :class:`~ehd_pipeline.feco.dispersion.Cauchy` from a sidecar), else a material name
    or a number of :func:`~ehd_pipeline.physics.optical.refractive_index`."""
    if callable(spec):
        lam = np.asarray(lam, dtype=float)
        return np.broadcast_to(np.asarray(spec(lam), dtype=complex), lam.shape)
    return refractive_index(spec, lam)


def _real_index(spec, lam: np.ndarray) -> np.ndarray:
    """Real index of ``spec`` (material name, callable or number/array) at ``lam``."""
    if isinstance(spec, str):
        return refractive_index(spec, lam).real
    if callable(spec):
        return np.real(
            np.broadcast_to(np.asarray(spec(np.asarray(lam, dtype=float))), np.shape(lam))
        ).astype(float)
    return np.broadcast_to(np.asarray(spec, dtype=float), np.shape(lam))


def _real_index_derivative(spec, lam: np.ndarray) -> np.ndarray:
    """d(index)/d(lambda) [1/m]; zero for constants."""
    if isinstance(spec, str) or callable(spec):
        h = _DINDEX_STEP
        return (_real_index(spec, lam + h) - _real_index(spec, lam - h)) / (2 * h)
    return np.zeros(np.shape(lam))


def _parity_sign(order: np.ndarray) -> np.ndarray:
    """``s = (-1)**n`` as float, NaN for non-integer / non-finite orders."""
    order = np.asarray(order, dtype=float)
    s = np.where(np.mod(order, 2.0) == 0.0, 1.0, -1.0)
    return np.where(np.isfinite(order) & (np.round(order) == order), s, np.nan)


def _phase_mismatch(lam, lam0, order, mu_mica, mirror=None):
    """Phase mismatch x and dx/dlam.

    Ideal mirrors: x = n pi (1 - R), R = mu(lam) lam0 / (mu(lam0) lam).  With a
    mirror-phase function ``mirror(lam) -> (eps, deps/dlam)`` (round-trip mirror
    phase in excess of the ideal mirrors', over 2 pi):
    x = n pi (1 - R) + pi (eps(lam0) R - eps(lam)).
    """
    mu_d = _real_index(mu_mica, lam)
    mu_0 = _real_index(mu_mica, lam0)
    ratio = (mu_d / mu_0) * (lam0 / lam)
    dratio = ratio * (_real_index_derivative(mu_mica, lam) / mu_d - 1.0 / lam)
    x = order * np.pi * (1.0 - ratio)
    dx = -order * np.pi * dratio
    if mirror is not None:
        eps_d, deps_d = mirror(lam)
        eps_0, _ = mirror(lam0)
        x = x + np.pi * (eps_0 * ratio - eps_d)
        dx = dx + np.pi * (eps_0 * dratio - deps_d)
    return x, dx


def _israelachvili(lam, lam0, order, mu_medium, mu_mica, derivative: bool, mirror=None):
    lam, lam0, order = np.broadcast_arrays(
        np.asarray(lam, dtype=float), np.asarray(lam0, dtype=float), np.asarray(order, dtype=float)
    )
    s = _parity_sign(order)
    x, dx = _phase_mismatch(lam, lam0, order, mu_mica, mirror)
    mu = _real_index(mu_medium, lam)
    mum = _real_index(mu_mica, lam)
    mb = mum / mu
    den = (mb + 1.0) + s * (mb - 1.0) * np.cos(x)
    q = s * (1.0 - mb) * np.sin(x) / den
    g = x + 2.0 * np.arctan(q)
    d = lam * g / (2.0 * np.pi * mu)
    if not derivative:
        return d, None
    b = s * (mb - 1.0)
    dq_dx = -b * ((mb + 1.0) * np.cos(x) + b) / den**2
    dq_dmb = -2.0 * s * np.sin(x) / den**2
    dmu = _real_index_derivative(mu_medium, lam)
    dmb = mb * (_real_index_derivative(mu_mica, lam) / mum - dmu / mu)
    dg = dx + 2.0 * (dq_dx * dx + dq_dmb * dmb) / (1.0 + q**2)
    dd = d * (1.0 / lam - dmu / mu) + lam * dg / (2.0 * np.pi * mu)
    return d, dd


def israelachvili_thickness(
    wavelength, contact_wavelength, order, mu_medium, mu_mica
) -> np.ndarray:
    """Medium thickness ``D`` [m] from Israelachvili's exact three-layer equation.

    Parameters
    ----------
    wavelength : array_like
        :math:`\\lambda_n^D`, the fringe wavelength at separation D [m].
    contact_wavelength : array_like
        :math:`\\lambda_n^0`, the wavelength of the same order at contact [m].
    order : array_like of int
        Fringe order ``n`` (module convention: :math:`2\\mu_{mica}T = n\\lambda_n^0`).
    mu_medium, mu_mica : str, float, array_like or callable
        Refractive index of the medium and of the mica: a material name of
        :func:`~ehd_pipeline.physics.optical.refractive_index` (then dispersive:
        evaluated at :math:`\\lambda_n^D`, and for mica also at :math:`\\lambda_n^0`),
        a callable ``wavelength [m] -> real index``, or a number / array (the index at
        :math:`\\lambda_n^D`, no mica dispersion).

    Returns
    -------
    numpy.ndarray
        ``D`` [m], broadcast shape; the branch continuously connected to ``D = 0`` at
        :math:`\\lambda_n^D = \\lambda_n^0` (see the module docstring), so wavelengths a
        hair below the contact wavelength give small negative ``D``.  NaN where an
        input is NaN or the order is not an integer.

    Notes
    -----
    Ideal (lossless, ``r = -1``) mirrors; even orders take the ``+`` sign (see the
    module docstring for the parity).
    """
    return _israelachvili(wavelength, contact_wavelength, order, mu_medium, mu_mica, False)[0]


def small_separation_thickness(
    wavelength, contact_wavelength, order, mu_medium, mu_mica
) -> np.ndarray:
    """Small-``D`` limit of :func:`israelachvili_thickness` [m].

    Even orders (field node at the centre): :math:`D = \\lambda x / (2\\pi\\mu_{mica})`;
    odd orders (antinode): :math:`D = \\lambda x\\,\\mu_{mica} / (2\\pi\\mu^2)`, with ``x``
    the phase mismatch of the module docstring.  Without mica dispersion
    :math:`x = n\\pi\\Delta\\lambda/\\lambda` and these are the textbook
    :math:`D = n\\Delta\\lambda/2\\mu_{mica}` and
    :math:`D = n\\Delta\\lambda\\,\\mu_{mica}/2\\mu^2`, :math:`\\Delta\\lambda =
    \\lambda_n^D - \\lambda_n^0`.  Parameters as :func:`israelachvili_thickness`;
    agrees with it to :math:`O(D^2)`... relative :math:`O(x^2)`.
    """
    lam, lam0, order = np.broadcast_arrays(
        np.asarray(wavelength, dtype=float),
        np.asarray(contact_wavelength, dtype=float),
        np.asarray(order, dtype=float),
    )
    s = _parity_sign(order)
    x, _ = _phase_mismatch(lam, lam0, order, mu_mica)
    mu = _real_index(mu_medium, lam)
    mum = _real_index(mu_mica, lam)
    factor = np.where(s > 0, 1.0 / mum, mum / mu**2)
    factor = np.where(np.isnan(s), np.nan, factor)
    return lam * x * factor / (2.0 * np.pi)


# --------------------------------------------------------------------------- contact orders
def _sorted_contact(wavelengths) -> tuple[np.ndarray, np.ndarray]:
    lam = np.asarray(wavelengths, dtype=float).ravel()
    if lam.size < 2:
        raise FringeError(
            f"contact order assignment needs at least 2 contact fringes, got {lam.size}; "
            "check the reference frame and the fringe detection threshold"
        )
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise FringeError(
            f"contact fringe wavelengths must be positive and finite [m]; got {lam.tolist()}"
        )
    order = np.argsort(lam)
    if np.any(np.diff(lam[order]) <= 0):
        raise FringeError(
            "two contact fringes have the same wavelength "
            f"({lam[order].tolist()}); remove the duplicate"
        )
    return lam, order


def _check_consecutive(lam_sorted: np.ndarray, w: np.ndarray, residual: np.ndarray) -> None:
    """Raise FringeError unless the sorted contact fringes are consecutive orders.

    ``w`` is the order per unit thickness of each sorted fringe (proportional to the
    continuous order), so consecutive fringes have nearly equal steps of ``w``.
    """
    worst = float(np.max(np.abs(residual)))
    steps = -np.diff(w)
    ratio = float(steps.max() / steps.min()) if steps.size > 1 else 1.0
    nm = ", ".join(f"{v * 1e9:.2f}" for v in lam_sorted)
    if worst > MAX_ORDER_RESIDUAL or ratio > 1.5 or np.any(steps <= 0):
        raise FringeError(
            f"contact fringes at {nm} nm do not fit consecutive integer orders "
            f"(largest fractional order mismatch {worst:.2f}, limit {MAX_ORDER_RESIDUAL}; "
            f"fringe spacing ratio {ratio:.2f}): a fringe is missing, spurious, or belongs "
            "to the other mica polarisation, or the reference frame is not in contact; check "
            "the reference frame, the detection "
            "threshold and the mica axis"
        )


def contact_orders(wavelengths, mica="mica") -> ContactFit:
    """Fringe orders and total mica thickness from consecutive contact fringes.

    The fringes (any order of the input) are taken as consecutive orders
    ``n0, n0-1, ...`` from the shortest wavelength up, with
    :math:`2\\mu_{mica}(\\lambda_i) T = n_i\\lambda_i` (ideal mirrors, mica
    dispersion included).  ``n0`` and ``T`` are first fitted as continuous values
    (least squares in order units), ``n0`` is rounded and ``T`` refitted with the
    integer orders.

    Parameters
    ----------
    wavelengths : array_like
        Contact fringe wavelengths [m], at least two, consecutive orders.
    mica : str, float or callable
        Mica index model (default ``"mica"`` = gamma axis).

    Returns
    -------
    ContactFit

    Raises
    ------
    FringeError
        Fewer than two fringes, duplicates, non-finite values; or the fringes are not
        consecutive orders (fractional mismatch > 0.25 or uneven spacing).
    """
    lam, idx = _sorted_contact(wavelengths)
    ls = lam[idx]
    return _fit_orders(lam, idx, _real_index(mica, ls) / ls, np.zeros(ls.size))


def _fit_orders(lam, idx, w, eps) -> ContactFit:
    """Orders n_i = n0 - i of the sorted fringes with n_i = 2 T w_i + eps_i."""
    ls = lam[idx]
    i = np.arange(ls.size, dtype=float)
    # continuous fit: n0 - i - eps_i = 2T w_i  ->  [1, -w] [n0, 2T]^T = i + eps
    a = np.column_stack([np.ones_like(w), -w])
    (n0c, two_tc), *_ = np.linalg.lstsq(a, i + eps, rcond=None)
    n0 = int(np.round(n0c))
    orders_sorted = n0 - i
    residual_sorted = two_tc * w + eps - orders_sorted
    _check_consecutive(ls, two_tc * w + eps, residual_sorted)
    if np.any(orders_sorted < 1) or two_tc <= 0:
        raise FringeError(
            f"contact fringes give non-positive orders ({orders_sorted.tolist()}); "
            "the wavelengths are not FECO contact fringes of a mica interferometer"
        )
    two_t = float(np.sum((orders_sorted - eps) * w) / np.sum(w * w))
    orders = np.empty(ls.size, dtype=int)
    residual = np.empty(ls.size)
    orders[idx] = orders_sorted.astype(int)
    residual[idx] = residual_sorted
    return ContactFit(
        orders=orders, mica_thickness=two_t / 2.0, residual=residual, wavelengths=lam.copy()
    )


# --------------------------------------------------------------------------- symmetric model
class SymmetricInterferometer:
    r"""Symmetric three-layer interferometer: silver | mica | medium | mica | silver.

    Thickness from Israelachvili's exact equation with mica dispersion
    (:func:`israelachvili_thickness`), each fringe against the contact wavelength of
    its own order.

    Silver phase.  A real silver layer reflects with a phase
    :math:`\pi + \pi\epsilon(\lambda)` (from mica, :math:`\epsilon \approx 0.27` at
    550 nm for 45 nm of Johnson & Christy silver on glass), which is equivalent to an
    ideal mirror behind an extra, *wavelength-dependent* mica thickness
    :math:`\epsilon\lambda/4\mu_{mica}` per side.  The ideal-mirror equation absorbs its
    mean into the fitted mica thickness but not its dispersion: over the shift of one
    fringe (D = 200 nm) :math:`\epsilon\lambda` changes by about 0.5 nm near 520 nm,
    an error of -0.3 % of D (0.6 nm at 200 nm, larger at shorter wavelengths).  By
    default (``silver_thickness=45e-9``) that phase is included exactly: the mica
    phase :math:`2\delta_1` in Israelachvili's derivation becomes
    :math:`2\pi\mu T/\lambda + \pi\epsilon(\lambda)`, i.e.
    :math:`x = n\pi(1-R) + \pi(\epsilon(\lambda_n^0)R - \epsilon(\lambda_n^D))`,
    :math:`R = \mu(\lambda^D)\lambda^0/\mu(\lambda^0)\lambda^D`, and the contact fit
    uses :math:`2\mu T/\lambda + \epsilon = n` (``T`` then the physical mica thickness).
    ``silver_thickness=None`` gives the textbook ideal-mirror equation
    (:func:`contact_orders`, :func:`israelachvili_thickness`; ``T`` then the optical
    thickness, including the penetration into the silver).  The orders are the same
    integers either way.

    Parameters
    ----------
    medium : str, float or callable
        Medium between the mica sheets (index model, default water).
    mica : str, float or callable
        Mica index model (``"mica"`` = ``"mica_gamma"``, or ``"mica_beta"``).
    silver_thickness : float or None
        Thickness of each silver layer [m] (Johnson & Christy silver), or None for
        ideal mirrors.
    backing : str, float or complex
        Semi-infinite medium behind each silver (only used with silver).
    """

    def __init__(self, medium="water", mica="mica", *, silver_thickness=45e-9, backing="glass"):
        for spec in (medium, mica, backing):
            if isinstance(spec, str):
                _index(spec, 550e-9)  # unknown names fail here
        if silver_thickness is not None and not (
            np.isfinite(silver_thickness) and silver_thickness > 0
        ):
            raise ConfigError(f"silver_thickness must be > 0 [m] or None, got {silver_thickness!r}")
        self.medium = medium
        self.mica = mica
        self.silver_thickness = None if silver_thickness is None else float(silver_thickness)
        self.backing = backing

    def __repr__(self) -> str:
        return (
            f"SymmetricInterferometer(medium={self.medium!r}, mica={self.mica!r}, "
            f"silver_thickness={self.silver_thickness!r}, backing={self.backing!r})"
        )

    def mirror_phase(self, wavelength) -> np.ndarray:
        r""":math:`\epsilon(\lambda)`: round-trip phase of the two silvers in excess of
        ideal mirrors, over :math:`2\pi` (``2 arg(-r)/2 pi``, r the silver's reflection
        coefficient from the mica); zero for ideal mirrors."""
        lam = np.asarray(wavelength, dtype=float)
        if self.silver_thickness is None:
            return np.zeros(lam.shape)
        return _silver_excess_phase(lam, self.mica, self.silver_thickness, self.backing) / (
            2 * np.pi
        )

    def _mirror(self):
        if self.silver_thickness is None:
            return None

        def eps(lam):
            h = 1e-12
            return (
                self.mirror_phase(lam),
                (self.mirror_phase(lam + h) - self.mirror_phase(lam - h)) / (2 * h),
            )

        return eps

    def fit_contact(self, wavelengths) -> ContactFit:
        r"""Orders and mica thickness from the contact fringes.

        As :func:`contact_orders` (which it is for ideal mirrors), with the silver phase
        :math:`\epsilon` of the fringes included: :math:`2\mu_i T/\lambda_i + \epsilon_i = n_i`.
        """
        if self.silver_thickness is None:
            return contact_orders(wavelengths, self.mica)
        lam, idx = _sorted_contact(wavelengths)
        ls = lam[idx]
        return _fit_orders(lam, idx, _real_index(self.mica, ls) / ls, self.mirror_phase(ls))

    def contact_mismatch(self, wavelength, order, mica_thickness) -> np.ndarray:
        r"""Fractional order mismatch of fringes at D = 0:
        :math:`2\mu(\lambda)T/\lambda + \epsilon(\lambda) - n` (zero on the model's
        contact resonance), broadcast over the inputs."""
        lam = np.asarray(wavelength, dtype=float)
        return (
            2.0 * _real_index(self.mica, lam) * float(mica_thickness) / lam
            + self.mirror_phase(lam)
            - np.asarray(order, dtype=float)
        )

    def thickness(self, wavelength, order, contact: ContactFit) -> Thickness:
        r"""``D`` [m] and ``dD/dlambda`` of fringes of the given orders.

        Parameters
        ----------
        wavelength : array_like
            Fringe wavelengths :math:`\lambda_n^D` [m] (NaN allowed: gives NaN).
        order : array_like of int
            Their orders, broadcast with ``wavelength``; orders not among
            ``contact.orders`` give NaN (their contact wavelength is unknown).
        contact : ContactFit
            From :meth:`fit_contact`.
        """
        lam, order = np.broadcast_arrays(
            np.asarray(wavelength, dtype=float), np.asarray(order, dtype=float)
        )
        lam0 = contact.contact_wavelength(order)
        ok = np.isfinite(lam) & np.isfinite(lam0)
        d = np.full(lam.shape, np.nan)
        dd = np.full(lam.shape, np.nan)
        if np.any(ok):
            d[ok], dd[ok] = _israelachvili(
                lam[ok], lam0[ok], order[ok], self.medium, self.mica, True, self._mirror()
            )
        return Thickness(thickness=d, dthickness_dwavelength=dd)


def _silver_excess_phase(lam, mica, silver_thickness, backing) -> np.ndarray:
    """2 arg(-r) [rad] of silver (+ backing) seen from mica; 0 for an ideal mirror."""
    n_mica = _index(mica, lam)
    n_ag = _index("silver", lam)
    n_back = _index(backing, lam)
    r = _reflection(n_mica, _stack_vector([(n_ag, silver_thickness)], lam, n_back))
    return 2.0 * np.angle(-r)


# --------------------------------------------------------------------------- transfer matrices
def _layer(n: np.ndarray, d, lam: np.ndarray):
    """Characteristic matrix of one layer (index n, thickness d) at normal incidence.

    Maps (E, F) at the layer's exit face to its entrance face, F = (1/(i k0)) dE/dz:
    ``[[cos delta, -i sin(delta)/n], [-i n sin(delta), cos delta]]``, delta = k0 n d.
    """
    if np.iscomplexobj(n) and not np.any(n.imag):
        n = n.real  # transparent layer: real trigonometry (faster)
    delta = (2.0 * np.pi / lam) * n * d
    if np.iscomplexobj(delta):  # absorbing layer: one complex exponential
        e = np.exp(1j * delta)
        ei = 1.0 / e
        c = 0.5 * (e + ei)
        s = -0.5j * (e - ei)
    else:
        c = np.cos(delta)
        s = np.sin(delta)
    return c, -1j * s / n, -1j * n * s, c


def _apply(m, v):
    """Matrix (4-tuple) times vector (2-tuple)."""
    return m[0] * v[0] + m[1] * v[1], m[2] * v[0] + m[3] * v[1]


def _matmul(a, b):
    return (
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    )


def _stack_vector(layers, lam, n_exit):
    """(B, C) = M_1 ... M_N (1, n_exit) for layers [(n, d), ...] listed from the entrance."""
    v = (np.ones_like(n_exit), n_exit)
    for n, d in reversed(layers):
        v = _apply(_layer(n, d, lam), v)
    return v


def _reflection(n_in, v):
    """Amplitude reflection coefficient for incidence from n_in onto a stack with vector v."""
    b, c = v
    return (n_in * b - c) / (n_in * b + c)


@dataclass(frozen=True)
class _Precomputed:
    lam: np.ndarray
    n_mica: np.ndarray
    n_med: np.ndarray
    r_left: np.ndarray
    m_inner_left: tuple  # M(mica_L) M(films_L)
    v_right: tuple  # M(films_R) M(mica_R) M(silver) (1, n_backing)
    path0: np.ndarray  # 4 pi (mu_mica T + sum mu_f d_f) / lambda


class MultilayerInterferometer:
    r"""General multilayer interferometer, own characteristic-matrix code.

    Stack (normal incidence): backing | silver | mica (``f T``) | films | medium (D) |
    mica (``(1-f) T``) | silver | backing, with ``f = mica_fraction_left``; with
    ``film_side="right"`` the films sit between the medium and the right mica.  ``D``
    is the only unknown per point; ``T`` (total mica) comes from the contact fringes.

    Resonance phase and order convention
    ------------------------------------
    At the inner face of the left silver, :math:`r_L` is the reflection coefficient
    of the left silver (+ backing) seen from the mica and :math:`r_R(\lambda, D)` that
    of everything to the right, both for the electric field; a fringe is where the
    round trip closes, :math:`\arg(r_L r_R) = 2\pi n`.  :meth:`resonance_phase` returns
    the continuous (unwrapped) phase

    .. math:: \Phi = \frac{4\pi}{\lambda}\sum_i \mu_i d_i + \phi_{ref}
              + \operatorname{angle}\!\bigl(r_L r_R\, e^{-i(4\pi\sum\mu_i d_i/\lambda + \phi_{ref})}\bigr),

    the sum over the transparent layers between the silvers (mica, films, medium) and
    :math:`\phi_{ref} = 2\arg(-r_L)` at 600 nm (about 1.5 rad for silver on mica), so
    that only a small bounded remainder (the silver's phase dispersion and the weak
    reflections at the inner dielectric interfaces) passes through ``angle``.  For ideal
    mirrors (``r = -1``) :math:`\Phi = 4\pi\sum\mu_i d_i/\lambda` exactly, so the orders
    are those of the symmetric model, :math:`n \approx 2\sum\mu_i d_i/\lambda`; with
    silver :math:`\Phi/2\pi = 2\sum\mu_i d_i/\lambda + \epsilon` with
    :math:`2\pi\epsilon = 2\arg(-r_{silver}) \in (-\pi, \pi)`: the integer ``n`` is the
    nearest integer of the ideal-mirror order of the *optical* (penetration-corrected)
    thickness, which is also what :func:`contact_orders` returns for the symmetric model.
    Here ``T`` is the physical mica thickness (the silver is modelled explicitly).

    Parameters
    ----------
    medium : str, float or complex
        Medium in the gap (index model).
    mica : str, float or complex
        Mica index model.
    silver_thickness : float
        Thickness of each silver layer [m] (Johnson & Christy silver).
    films : sequence of (material, thickness [m])
        Layers on one mica surface, listed from that mica surface towards the medium.
    film_side : {"left", "right"}
        Which mica carries the films.
    mica_fraction_left : float
        Fraction of the total mica thickness in the left sheet (0..1).
    backing : str, float or complex
        Semi-infinite medium behind each silver (the glass discs / glue).
    """

    #: Range searched by :meth:`thickness` [m]; no solution inside -> NaN.
    D_RANGE = (-50e-9, 5e-6)

    def __init__(
        self,
        *,
        medium,
        mica="mica",
        silver_thickness=45e-9,
        films=(),
        film_side="left",
        mica_fraction_left=0.5,
        backing="glass",
    ):
        if film_side not in ("left", "right"):
            raise ConfigError(f"film_side must be 'left' or 'right', got {film_side!r}")
        if not (0.0 <= float(mica_fraction_left) <= 1.0):
            raise ConfigError(f"mica_fraction_left must be within 0..1, got {mica_fraction_left!r}")
        if not (np.isfinite(silver_thickness) and silver_thickness > 0):
            raise ConfigError(f"silver_thickness must be > 0 [m], got {silver_thickness!r}")
        parsed = []
        for item in films:
            try:
                material, d = item
            except (TypeError, ValueError):
                raise ConfigError(
                    f"each film must be (material, thickness [m]), got {item!r}"
                ) from None
            if not (np.isfinite(float(d)) and float(d) >= 0):
                raise ConfigError(f"film {material!r}: thickness must be >= 0 [m], got {d!r}")
            parsed.append((material, float(d)))
        for spec in [medium, mica, backing] + [m for m, _ in parsed]:
            _index(spec, 550e-9)  # unknown names fail here
        self.medium = medium
        self.mica = mica
        self.silver_thickness = float(silver_thickness)
        self.films = tuple(parsed)
        self.film_side = film_side
        self.mica_fraction_left = float(mica_fraction_left)
        self.backing = backing
        lam_ref = np.array([600e-9])
        r_l = self._silver_reflection(lam_ref, _index(mica, lam_ref))
        self.reference_phase = float(2.0 * np.angle(-r_l[0]))

    def __repr__(self) -> str:
        return (
            f"MultilayerInterferometer(medium={self.medium!r}, mica={self.mica!r}, "
            f"silver_thickness={self.silver_thickness!r}, films={self.films!r}, "
            f"film_side={self.film_side!r}, mica_fraction_left={self.mica_fraction_left!r}, "
            f"backing={self.backing!r})"
        )

    # ------------------------------------------------------------------ building blocks
    def _silver_reflection(self, lam, n_mica):
        n_ag = _index("silver", lam)
        n_back = _index(self.backing, lam)
        return _reflection(n_mica, _stack_vector([(n_ag, self.silver_thickness)], lam, n_back))

    def _film_layers(self, lam):
        return [(_index(m, lam), d) for m, d in self.films]

    def _layers(self, lam, thickness, mica_thickness):
        """All layers between the two backings, left to right, and the backing index."""
        n_mica = _index(self.mica, lam)
        n_med = _index(self.medium, lam)
        n_ag = _index("silver", lam)
        films = self._film_layers(lam)
        f = self.mica_fraction_left
        left = [(n_mica, f * mica_thickness)]
        right = [(n_mica, (1.0 - f) * mica_thickness)]
        if self.film_side == "left":
            left = left + films
        else:
            right = films[::-1] + right
        inner = left + [(n_med, thickness)] + right
        return [(n_ag, self.silver_thickness)] + inner + [(n_ag, self.silver_thickness)], _index(
            self.backing, lam
        )

    def _prepare(self, lam, mica_thickness) -> _Precomputed:
        n_mica = _index(self.mica, lam)
        n_med = _index(self.medium, lam)
        n_ag = _index("silver", lam)
        n_back = _index(self.backing, lam)
        films = self._film_layers(lam)
        f = self.mica_fraction_left
        mica_l = (n_mica, f * mica_thickness)
        mica_r = (n_mica, (1.0 - f) * mica_thickness)
        if self.film_side == "left":
            left_layers, right_layers = [mica_l] + films, [mica_r]
        else:
            left_layers, right_layers = [mica_l], films[::-1] + [mica_r]
        m_left = _layer(*left_layers[0], lam)
        for n, d in left_layers[1:]:
            m_left = _matmul(m_left, _layer(n, d, lam))
        v_silver = _apply(_layer(n_ag, self.silver_thickness, lam), (np.ones_like(n_back), n_back))
        r_left = _reflection(n_mica, v_silver)
        v_right = v_silver
        for n, d in reversed(right_layers):
            v_right = _apply(_layer(n, d, lam), v_right)
        opt = n_mica.real * mica_thickness + sum(n.real * d for n, d in films)
        if not np.any(n_med.imag):
            n_med = n_med.real
        return _Precomputed(
            lam=lam,
            n_mica=n_mica,
            n_med=n_med,
            r_left=r_left,
            m_inner_left=m_left,
            v_right=v_right,
            path0=4.0 * np.pi * opt / lam,
        )

    def _phase(self, p: _Precomputed, thickness, derivative: bool):
        """Phi and (optionally) dPhi/dD at the precomputed wavelengths."""
        lam, n_med = p.lam, p.n_med
        k0 = 2.0 * np.pi / lam
        delta = k0 * n_med * thickness
        c, s = np.cos(delta), np.sin(delta)
        vb, vc = p.v_right
        w = (c * vb - 1j * s / n_med * vc, -1j * n_med * s * vb + c * vc)
        b, cc = _apply(p.m_inner_left, w)
        nm = p.n_mica
        num = nm * b - cc
        den = nm * b + cc
        path = p.path0 + 4.0 * np.pi * n_med.real * thickness / lam
        base = path + self.reference_phase
        rem = np.remainder(np.angle(p.r_left * num / den) - base + np.pi, 2.0 * np.pi) - np.pi
        phi = base + rem
        if not derivative:
            return phi, None
        dw = (k0 * (-n_med * s * vb - 1j * c * vc), k0 * (-1j * n_med**2 * c * vb - n_med * s * vc))
        db, dc = _apply(p.m_inner_left, dw)
        dlog = (nm * db - dc) / num - (nm * db + dc) / den
        return phi, dlog.imag

    # ------------------------------------------------------------------ public API
    def transmission(self, wavelength, thickness, mica_thickness) -> np.ndarray:
        """Intensity transmission of the whole stack (backing to backing).

        Parameters
        ----------
        wavelength, thickness, mica_thickness : array_like
            Vacuum wavelength [m], medium thickness ``D`` [m], total mica thickness
            ``T`` [m]; broadcast together.

        Returns
        -------
        numpy.ndarray
            Transmittance (0..1), broadcast shape.
        """
        lam, d, t = np.broadcast_arrays(
            np.asarray(wavelength, dtype=float),
            np.asarray(thickness, dtype=float),
            np.asarray(mica_thickness, dtype=float),
        )
        layers, n_back = self._layers(lam, d, t)
        b, c = _stack_vector(layers, lam, n_back)
        tt = 2.0 * n_back / (n_back * b + c)  # the same (transparent) backing on both sides
        return np.abs(tt) ** 2

    def resonance_phase(self, wavelength, thickness, mica_thickness) -> np.ndarray:
        """Unwrapped round-trip phase :math:`\\Phi` [rad]; fringe of order n where Phi = 2 pi n.

        See the class docstring for the construction and the order convention.
        Inputs broadcast together (wavelength [m], ``D`` [m], total mica ``T`` [m]).
        """
        lam, d, t = np.broadcast_arrays(
            np.asarray(wavelength, dtype=float),
            np.asarray(thickness, dtype=float),
            np.asarray(mica_thickness, dtype=float),
        )
        p = self._prepare(lam, t)
        return self._phase(p, d, False)[0]

    def fit_contact(self, wavelengths) -> ContactFit:
        """Total mica thickness ``T`` and integer orders from the contact fringes (D = 0).

        The films are known; the fringes are consecutive orders ``n0, n0-1, ...`` from the
        shortest wavelength.  ``(n0, T)`` are first fitted as continuous values
        (Gauss-Newton on :math:`\\Phi(\\lambda_i, 0; T)/2\\pi = n_0 - i`), ``n0`` is rounded and
        ``T`` refitted with the integer orders.

        Raises
        ------
        FringeError
            As :func:`contact_orders`: too few / non-finite fringes, or not consecutive
            (fractional mismatch > 0.25, uneven spacing), or no positive mica thickness.
        """
        lam, idx = _sorted_contact(wavelengths)
        ls = lam[idx]
        i = np.arange(ls.size, dtype=float)
        n_mica = _index(self.mica, ls).real
        film_opt = sum(_index(m, ls).real * d for m, d in self.films)
        # starting point: ideal mirrors, films known
        w = n_mica / ls
        a = np.column_stack([np.ones_like(w), -w])
        (n0c, two_t), *_ = np.linalg.lstsq(a, i + 2.0 * film_opt / ls, rcond=None)
        t = max(two_t / 2.0, 1e-9)
        zero = np.zeros_like(ls)

        def nu(t_):
            return self._phase(self._prepare(ls, np.full_like(ls, t_)), zero, False)[0] / (
                2 * np.pi
            )

        h = 1e-10
        for _ in range(8):  # Gauss-Newton on (n0, T), continuous
            v = nu(t)
            jac = (nu(t + h) - nu(t - h)) / (2 * h)
            a = np.column_stack([np.ones_like(ls), -jac])
            (n0c, dt), *_ = np.linalg.lstsq(a, v + i, rcond=None)
            # model: v(t + dt) ~ v + jac dt = n0 - i  ->  n0 - jac dt = v + i
            t = t + dt
            if abs(dt) < 1e-14:
                break
        v = nu(t)
        n0 = int(np.round(np.mean(v + i)))
        orders_sorted = n0 - i
        residual_sorted = v - orders_sorted
        _check_consecutive(ls, v, residual_sorted)
        if t <= 0 or np.any(orders_sorted < 1):
            raise FringeError(
                f"contact fringes give no positive mica thickness (T = {t:.3g} m, orders "
                f"{orders_sorted.tolist()}); check the films and the medium"
            )
        for _ in range(8):  # refit T with the integer orders
            v = nu(t)
            jac = (nu(t + h) - nu(t - h)) / (2 * h)
            dt = -float(np.sum(jac * (v - orders_sorted)) / np.sum(jac * jac))
            t = t + dt
            if abs(dt) < 1e-14:
                break
        orders = np.empty(ls.size, dtype=int)
        residual = np.empty(ls.size)
        orders[idx] = orders_sorted.astype(int)
        residual[idx] = residual_sorted
        return ContactFit(
            orders=orders, mica_thickness=float(t), residual=residual, wavelengths=lam.copy()
        )

    def thickness(self, wavelength, order, contact: ContactFit) -> Thickness:
        """``D`` [m] and ``dD/dlambda`` solving :math:`\\Phi(\\lambda, D; T) = 2\\pi n`.

        Parameters
        ----------
        wavelength : array_like
            Fringe wavelengths [m] (NaN allowed: gives NaN).
        order : array_like of int
            Their orders, broadcast with ``wavelength``.  Any integer order is accepted
            (the model needs only ``T``, not the contact wavelength of that order);
            non-integer or NaN orders give NaN.
        contact : ContactFit
            From :meth:`fit_contact` (its ``mica_thickness`` is used).

        Returns
        -------
        Thickness
            NaN where no solution lies in :attr:`D_RANGE` (-50 nm .. 5 um).

        Notes
        -----
        Safeguarded Newton iteration (bisection inside the bracket whenever the Newton
        step leaves it), vectorised over all points; ``Phi`` increases with ``D``.
        ``dD/dlambda = -(dPhi/dlambda) / (dPhi/dD)`` at the solution.
        """
        lam, order = np.broadcast_arrays(
            np.asarray(wavelength, dtype=float), np.asarray(order, dtype=float)
        )
        shape = lam.shape
        lam = lam.ravel()
        order = order.ravel()
        d_out = np.full(lam.shape, np.nan)
        dd_out = np.full(lam.shape, np.nan)
        ok = np.isfinite(lam) & np.isfinite(order) & (np.round(order) == order)
        if np.any(ok):
            target = order[ok] + self.contact_phase_offset(order[ok], contact)
            d_ok, dd_ok = self._solve(lam[ok], target, float(contact.mica_thickness))
            d_out[ok] = d_ok
            dd_out[ok] = dd_ok
        return Thickness(
            thickness=d_out.reshape(shape), dthickness_dwavelength=dd_out.reshape(shape)
        )

    def contact_mismatch(self, wavelength, order, mica_thickness) -> np.ndarray:
        r"""Fractional order mismatch at D = 0: :math:`\Phi(\lambda, 0; T)/2\pi - n`."""
        lam, order = np.broadcast_arrays(
            np.asarray(wavelength, dtype=float), np.asarray(order, dtype=float)
        )
        p = self._prepare(lam.ravel(), np.full(lam.size, float(mica_thickness)))
        phi = self._phase(p, 0.0, False)[0].reshape(lam.shape)
        return phi / (2.0 * np.pi) - order

    def contact_phase_offset(self, order, contact: ContactFit) -> np.ndarray:
        r"""Per-order referencing :math:`\delta_n = \Phi(\lambda_n^0, 0; T)/2\pi - n`.

        The model's resonance phase at each order's own measured contact wavelength,
        minus its integer order: what the model's optical constants (silver, mica,
        films) miss at D = 0.  :meth:`thickness` solves
        :math:`\Phi(\lambda, D; T) = 2\pi(n + \delta_n)`, so that ``D = 0`` exactly at
        :math:`\lambda_n^0` and an error in the constants that is the same at contact
        and at D cancels (the symmetric model is referenced the same way through
        :math:`\lambda_n^0` in Israelachvili's equation).  Orders the contact frame did
        not show take the offset of the nearest measured order.
        """
        order = np.asarray(order, dtype=float)
        n0 = np.asarray(contact.orders, dtype=float)
        lam0 = np.asarray(contact.wavelengths, dtype=float)
        fin = np.isfinite(lam0) & (lam0 > 0)
        if not fin.any():
            return np.zeros(order.shape)
        key = (float(contact.mica_thickness), tuple(lam0[fin]), tuple(n0[fin]))
        cache = getattr(self, "_offset_cache", None)
        if cache is None or cache[0] != key:
            t = float(contact.mica_thickness)
            phi = self._phase(self._prepare(lam0[fin], np.full(fin.sum(), t)), 0.0, False)[0]
            cache = (key, n0[fin], phi / (2.0 * np.pi) - n0[fin])
            self._offset_cache = cache
        _, n_have, delta = cache
        nearest = np.abs(order.reshape(-1, 1) - n_have[None, :]).argmin(1)
        return delta[nearest].reshape(order.shape)

    def _solve(self, lam, order, t):
        p = self._prepare(lam, t)
        target = 2.0 * np.pi * order
        lo_d, hi_d = self.D_RANGE
        f_lo = self._phase(p, lo_d, False)[0] - target
        f_hi = self._phase(p, hi_d, False)[0] - target
        d = np.full(lam.shape, np.nan)
        good = (f_lo <= 0) & (f_hi >= 0)
        idx = np.flatnonzero(good)
        lo = np.full(idx.size, lo_d)
        hi = np.full(idx.size, hi_d)
        # start: explicit optical path only
        f0 = self._phase(_subset(p, idx), 0.0, False)[0] - target[idx]
        x = np.clip(-f0 * lam[idx] / (4 * np.pi * p.n_med.real[idx]), lo_d, hi_d)
        slope = np.full(idx.size, np.nan)
        active = np.arange(idx.size)
        for _ in range(100):
            if active.size == 0:
                break
            sub = _subset(p, idx[active])
            f, fp = self._phase(sub, x[active], True)
            f = f - target[idx[active]]
            slope[active] = fp
            lo[active] = np.where(f < 0, x[active], lo[active])
            hi[active] = np.where(f > 0, x[active], hi[active])
            with np.errstate(divide="ignore", invalid="ignore"):
                step = -f / fp
            new = x[active] + step
            bad = ~np.isfinite(new) | (fp <= 0) | (new < lo[active]) | (new > hi[active])
            # a Newton step below 1e-12 m leaves an error ~ step^2 / (20 nm) < 1e-16 m
            done = (f == 0) | (~bad & (np.abs(step) < 1e-12)) | (hi[active] - lo[active] < 1e-15)
            new = np.where(bad, 0.5 * (lo[active] + hi[active]), new)
            x[active] = np.where(f == 0, x[active], new)
            active = active[~done]
        d[idx] = x
        # dD/dlambda by implicit differentiation
        h = 1e-11
        pp = self._prepare(lam[idx] + h, t)
        pm = self._prepare(lam[idx] - h, t)
        dphi_dlam = (self._phase(pp, x, False)[0] - self._phase(pm, x, False)[0]) / (2 * h)
        dd = np.full(lam.shape, np.nan)
        dd[idx] = -dphi_dlam / slope  # dPhi/dD of the last iterate (within 1e-15 m)
        return d, dd


def _subset(p: _Precomputed, idx) -> _Precomputed:
    return _Precomputed(
        lam=p.lam[idx],
        n_mica=p.n_mica[idx],
        n_med=p.n_med[idx],
        r_left=p.r_left[idx],
        m_inner_left=tuple(m[idx] for m in p.m_inner_left),
        v_right=tuple(v[idx] for v in p.v_right),
        path0=p.path0[idx],
    )
