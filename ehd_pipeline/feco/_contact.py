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

from ._orders import model_error

__all__ = ["CONTACT_TOLERANCE", "ContactCheck", "check_contact"]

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
        f = (lambda v: float(v) if np.isfinite(v) else None)
        return {"reference_gap_m": f(self.gap), "reference_gap_err_m": f(self.gap_err),
                "reference_check": self.verdict, "reference_check_fringes": self.n_fringes,
                "reference_check_message": self.message}


def check_contact(interferometer, contact, wavelength_err, *, reference_frame=None
                  ) -> ContactCheck:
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
        return ContactCheck(np.nan, np.nan, int(lam.size), "untested",
                            f"the reference frame{where} shows {lam.size} contact fringes; the "
                            "odd/even contact test needs 3")
    T = float(contact.mica_thickness)
    h = 1e-12
    nu = interferometer.contact_mismatch(lam, n, T)
    dnu = (interferometer.contact_mismatch(lam + h, n, T)
           - interferometer.contact_mismatch(lam - h, n, T)) / (2 * h)
    th = interferometer.thickness(lam, n, contact)
    q = dnu / th.dthickness_dwavelength                 # d nu / d D  [1/m]
    sig = np.abs(dnu) * err
    x = (lam - lam.mean()) / max(float(np.ptp(lam)), 1e-12)
    cols = [np.ones_like(x), x] + ([x ** 2] if lam.size >= 7 else []) + [q]
    X = np.column_stack(cols)
    w = 1.0 / sig
    coef, *_ = np.linalg.lstsq(X * w[:, None], nu * w, rcond=None)
    cov = np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None]))
    dof = lam.size - X.shape[1]
    chi2 = float(np.sum(((X @ coef - nu) * w) ** 2))
    birge = np.sqrt(chi2 / dof) if dof > 0 else 1.0
    gap = float(coef[-1])
    gap_err = float(np.hypot(np.sqrt(max(cov[-1, -1], 0.0)) * max(1.0, birge),
                             model_error(gap)))
    if not np.isfinite(gap_err) or gap_err > CONTACT_TOLERANCE:
        return ContactCheck(gap, gap_err, int(lam.size), "untested",
                            f"the odd/even contact test of the reference frame{where} is "
                            f"inconclusive (gap {gap * 1e9:.2f} +- {gap_err * 1e9:.2f} nm; "
                            "too few fringes, too noisy, or a medium with the mica's index)")
    if abs(gap) > CONTACT_TOLERANCE + 3 * gap_err:
        return ContactCheck(gap, gap_err, int(lam.size), "not in contact",
                            f"the reference frame{where} is not in contact: its odd and even "
                            f"fringes give a gap of {gap * 1e9:.2f} +- {gap_err * 1e9:.2f} nm "
                            f"(> {CONTACT_TOLERANCE * 1e9:g} nm + 3 sigma); every thickness "
                            "is relative to it (choose a contact frame as reference_frame)")
    return ContactCheck(gap, gap_err, int(lam.size), "contact")
