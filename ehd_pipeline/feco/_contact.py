r"""Is the reference frame in contact?  The odd/even test.

Every thickness is relative to the reference frame, so a reference that is not at
D = 0 shifts every point.  The contact fringes alone carry the answer, because a gap
moves the fringes of odd and even orders differently: even orders have a node of the
field at the centre of the cavity and move with :math:`2\mu_{mica}D/n`, odd orders an
antinode and move with :math:`2\mu^2 D/(n\mu_{mica})`.  Errors in the optical constants
(mica dispersion, silver phase, a calibration slope) change the fringes' fractional
orders *smoothly* with wavelength; a gap adds a part that *alternates* with the parity.

**Statistic.**  With the fitted mica thickness ``T``, each contact fringe ``i`` has a
fractional order mismatch :math:`\nu_i` (the model's ``contact_mismatch``: zero on the
model's contact resonance).  It is fitted by weighted least squares as

.. math:: \nu_i = a + b\,x_i + c\,x_i^2 + D_{ref}\,q_i,\qquad
          q_i = \frac{\partial\nu}{\partial\lambda}\Big|_i\,
                \frac{\partial\lambda_i}{\partial D}\Big|_{D=0},

(``x`` the scaled wavelength; ``c`` only with 7 or more fringes; weights from the
contact wavelengths' errors); ``q_i`` is how fringe ``i``'s mismatch responds to a gap,
from the interferometer model itself, so ``D_ref`` is the gap of the reference frame in
metres, estimated from the parity-alternating part only.  Its error ``s`` is the
least-squares error inflated by the Birge ratio when the fit is worse than the errors.

**Decision.**  The reference is *not in contact* when
:math:`|D_{ref}| > \mathrm{CONTACT\_TOLERANCE} + 3s` (tolerance 2 nm); *untested* when
fewer than 3 contact fringes are seen (with 3 the fit has no redundancy and no Birge
ratio), or when ``s`` exceeds the tolerance (e.g. a medium whose index equals the
mica's: no parity contrast).  ``s`` includes the model-error term of
:func:`~ehd_pipeline.feco._orders.model_error` at ``D_ref``.  Measured on the tests' rendered
stacks (``tests/feco/test_issue_scenes.py``): D_ref = 0 on a true contact within
``s`` (~0.1-0.3 nm), and the gaps of 4 nm and 25 nm found within a few tenths of a nm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._orders import MODEL_REL, model_error

__all__ = [
    "CONTACT_TOLERANCE",
    "MICA_TOLERANCE",
    "ContactCheck",
    "MicaProfile",
    "check_contact",
    "mica_profile",
    "wavelength_shift_of_mica",
]

#: [m] a reference gap below this is taken as contact (and is below what the test resolves
#: on noisy data)
CONTACT_TOLERANCE = 2e-9


@dataclass(frozen=True)
class ContactCheck:
    """The odd/even contact test of the reference frame (module docstring).

    Attributes
    ----------
    gap, gap_err : float
        ``D_ref`` [m] and its 1-sigma error [m] (NaN when untested).
    n_fringes : int
        Contact fringes used.
    verdict : str
        ``"contact"``, ``"not in contact"`` or ``"untested"``.
    message : str
        One sentence for the summary (empty for ``"contact"``).
    """

    gap: float
    gap_err: float
    n_fringes: int
    verdict: str
    message: str = ""

    def to_dict(self) -> dict:
        f = lambda v: float(v) if np.isfinite(v) else None
        return {
            "reference_gap_m": f(self.gap),
            "reference_gap_err_m": f(self.gap_err),
            "reference_check": self.verdict,
            "reference_check_fringes": self.n_fringes,
            "reference_check_message": self.message,
        }


def check_contact(interferometer, contact, wavelength_err, *, reference_frame=None) -> ContactCheck:
    """The odd/even test of the contact fringes (module docstring).

    Parameters
    ----------
    interferometer
        Symmetric or multilayer model (``contact_mismatch``, ``thickness``).
    contact : ContactFit
        The reference frame's fit (orders, contact wavelengths [m], mica thickness [m]).
    wavelength_err : array_like
        1-sigma errors [m] of ``contact.wavelengths``.
    """
    lam = np.asarray(contact.wavelengths, dtype=float)
    n = np.asarray(contact.orders, dtype=float)
    err = np.asarray(wavelength_err, dtype=float)
    ok = np.isfinite(lam) & np.isfinite(err) & (err > 0)
    lam, n, err = lam[ok], n[ok], err[ok]
    where = "" if reference_frame is None else f" {reference_frame}"
    if lam.size < 3 or not hasattr(interferometer, "contact_mismatch"):
        return ContactCheck(
            np.nan,
            np.nan,
            int(lam.size),
            "untested",
            f"the reference frame{where} shows {lam.size} contact fringes; the "
            "odd/even contact test needs 3",
        )
    T = float(contact.mica_thickness)
    h = 1e-12
    nu = interferometer.contact_mismatch(lam, n, T)
    dnu = (
        interferometer.contact_mismatch(lam + h, n, T)
        - interferometer.contact_mismatch(lam - h, n, T)
    ) / (2 * h)
    th = interferometer.thickness(lam, n, contact)
    q = dnu / th.dthickness_dwavelength  # d nu / d D  [1/m]
    sig = np.abs(dnu) * err
    x = (lam - lam.mean()) / max(float(np.ptp(lam)), 1e-12)
    cols = [np.ones_like(x), x] + ([x**2] if lam.size >= 7 else []) + [q]
    X = np.column_stack(cols)
    w = 1.0 / sig
    coef, *_ = np.linalg.lstsq(X * w[:, None], nu * w, rcond=None)
    cov = np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None]))
    dof = lam.size - X.shape[1]
    chi2 = float(np.sum(((X @ coef - nu) * w) ** 2))
    birge = np.sqrt(chi2 / dof) if dof > 0 else 1.0
    gap = float(coef[-1])
    gap_err = float(np.hypot(np.sqrt(max(cov[-1, -1], 0.0)) * max(1.0, birge), model_error(gap)))
    if not np.isfinite(gap_err) or gap_err > CONTACT_TOLERANCE:
        return ContactCheck(
            gap,
            gap_err,
            int(lam.size),
            "untested",
            f"the odd/even contact test of the reference frame{where} is "
            f"inconclusive (gap {gap * 1e9:.2f} +- {gap_err * 1e9:.2f} nm; "
            "too few fringes, too noisy, or a medium with the mica's index)",
        )
    if abs(gap) > CONTACT_TOLERANCE + 3 * gap_err:
        return ContactCheck(
            gap,
            gap_err,
            int(lam.size),
            "not in contact",
            f"the reference frame{where} is not in contact: its odd and even "
            f"fringes give a gap of {gap * 1e9:.2f} +- {gap_err * 1e9:.2f} nm "
            f"(> {CONTACT_TOLERANCE * 1e9:g} nm + 3 sigma); every thickness "
            "is relative to it (choose a contact frame as reference_frame)",
        )
    return ContactCheck(gap, gap_err, int(lam.size), "contact")


#: [m] a mica thickness change along the slit (total of both sheets) below this is not
#: corrected (it moves D by less than ~0.6 nm)
MICA_TOLERANCE = 0.5e-9


@dataclass(frozen=True)
class MicaProfile:
    """Mica thickness along the slit from the contact frame (``mica_profile``).

    Attributes
    ----------
    change : ndarray, shape (n_slit,)
        Total mica thickness minus the centre row's [m] (the smooth fit; 0 when not
        significant).
    change_err : ndarray, shape (n_slit,)
        Its 1-sigma error [m].
    significant : bool
        True when the change exceeds ``MICA_TOLERANCE`` + 3 sigma somewhere: the
        fringe wavelengths are then corrected row by row.
    rows_used : int
        Rows with 3 or more contact fringes that entered the fit.
    """

    change: np.ndarray
    change_err: np.ndarray
    significant: bool
    rows_used: int


def mica_profile(interferometer, contact, orders, lam, lam_err, centre_row) -> MicaProfile:
    r"""Non-uniform mica detected from the contact frame, row by row.

    In each row of the reference frame the fringes are at the local gap ``D(r)``
    (``x^2/2R`` off a rigid contact) and the local mica ``T + dT(r)``.  The two move
    the fringes differently: a mica change moves every order's fractional mismatch by
    :math:`(\partial\nu/\partial T)\,dT`, smoothly in wavelength, a gap by
    :math:`q_i D` with the parity-alternating ``q_i`` of :func:`check_contact`.  Per row
    (3 or more fringes), the change of each order's mismatch from the centre row is
    fitted by weighted least squares as :math:`dT(r)\,\partial\nu_i/\partial T +
    D(r)\,q_i`; the per-row ``dT`` are then smoothed by a weighted fit
    :math:`dT = p_1 x + p_2 x^2` along the slit (``x`` the row offset; zero at the centre
    by construction).  A wedge (linear) and a bent sheet (quadratic) are covered.

    Parameters
    ----------
    lam, lam_err : ndarray, shape (n_slit, n_labels)
        The reference frame's fringe wavelengths [m] and errors [m].
    orders : ndarray, shape (n_labels,)
        The order of each label.
    """
    n_slit, L = lam.shape
    zero = MicaProfile(np.zeros(n_slit), np.zeros(n_slit), False, 0)
    if not hasattr(interferometer, "contact_mismatch"):
        return zero
    c = int(centre_row)
    ok = np.isfinite(lam) & np.isfinite(lam_err) & (lam_err > 0)
    if ok[c].sum() < 3:
        return zero
    n = np.broadcast_to(np.asarray(orders, dtype=float), lam.shape)
    th = interferometer.thickness(lam, n, contact)
    Dk, dDdl = th.thickness, th.dthickness_dwavelength
    # a mica change dT moves fringe k by dlambda = shift_k dT at fixed gap, so its apparent
    # D by s_k dT, s_k = dD/dlambda * shift_k (both at the row's own D: no linearisation)
    shift = wavelength_shift_of_mica(interferometer, contact, orders, lam, np.ones(n_slit))
    sk = dDdl * shift
    sig = np.abs(dDdl) * lam_err
    ok &= np.isfinite(Dk) & np.isfinite(sk) & np.isfinite(sig) & (sig > 0)
    dT = np.full(n_slit, np.nan)
    dT_err = np.full(n_slit, np.nan)
    dT_sys = np.zeros(n_slit)
    for r in range(n_slit):
        m = ok[r]
        if r == c or m.sum() < 3:
            continue
        X = np.column_stack([np.ones(int(m.sum())), sk[r, m]])  # D_k = D_r + s_k dT_r
        w = 1.0 / sig[r, m]
        coef, *_ = np.linalg.lstsq(X * w[:, None], Dk[r, m] * w, rcond=None)
        cov = np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None]))
        dof = int(m.sum()) - 2
        chi2 = float(np.sum(((X @ coef - Dk[r, m]) * w) ** 2))
        birge = np.sqrt(chi2 / dof) if dof > 0 else 1.0
        dT[r] = coef[1]
        dT_err[r] = np.sqrt(max(cov[1, 1], 0.0)) * max(1.0, birge)
        # what the model error (MODEL_REL of the row's D, different for odd and even
        # orders) could fake: systematic, the same in neighbouring rows
        contrast = float(np.ptp(sk[r, m]))
        dT_sys[r] = MODEL_REL * abs(coef[0]) / contrast if contrast > 0 else np.inf
    use = np.isfinite(dT) & np.isfinite(dT_err) & (dT_err > 0)
    if use.sum() < 6:
        return MicaProfile(np.zeros(n_slit), np.zeros(n_slit), False, int(use.sum()))
    x = (np.arange(n_slit) - c) / max(c, n_slit - 1 - c, 1)
    X = np.column_stack([x, x**2])
    w = 1.0 / dT_err[use]
    coef, *_ = np.linalg.lstsq(X[use] * w[:, None], dT[use] * w, rcond=None)
    cov = np.linalg.pinv((X[use] * w[:, None]).T @ (X[use] * w[:, None]))
    chi2 = float(np.sum(((X[use] @ coef - dT[use]) * w) ** 2))
    birge = np.sqrt(chi2 / max(int(use.sum()) - 2, 1))
    cov = cov * max(1.0, birge) ** 2
    fit = X @ coef
    sys_r = np.interp(np.arange(n_slit), np.nonzero(use)[0], dT_sys[use])
    fit_err = np.hypot(np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", X, cov, X), 0.0)), sys_r)
    significant = bool(np.any(np.abs(fit) > MICA_TOLERANCE + 3 * fit_err))
    if not significant:
        return MicaProfile(np.zeros(n_slit), fit_err, False, int(use.sum()))
    return MicaProfile(fit, fit_err, True, int(use.sum()))


def wavelength_shift_of_mica(interferometer, contact, orders, lam, change) -> np.ndarray:
    """Shift [m] of each fringe's wavelength that a mica change ``change`` (n_slit,) [m]
    causes at fixed gap: ``-(dnu/dT) / (dnu/dlambda) * dT``, shape of ``lam``
    (..., n_slit, n_labels); subtracting it refers the fringe to the centre's mica."""
    T = float(contact.mica_thickness)
    n = np.broadcast_to(np.asarray(orders, dtype=float), lam.shape)
    lv = np.where(np.isfinite(lam), lam, 550e-9)
    h, hT = 1e-13, 1e-10
    dnu_dl = (
        interferometer.contact_mismatch(lv + h, n, T)
        - interferometer.contact_mismatch(lv - h, n, T)
    ) / (2 * h)
    dnu_dT = (
        interferometer.contact_mismatch(lv, n, T + hT)
        - interferometer.contact_mismatch(lv, n, T - hT)
    ) / (2 * hT)
    return -(dnu_dT / dnu_dl) * np.asarray(change, dtype=float)[:, None]
