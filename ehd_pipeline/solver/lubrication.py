r"""Finite-volume Reynolds operator with slip mobility (axisymmetric, conservative).

The thin-film equation :math:`\partial_t h = \frac{1}{12\mu r}\partial_r(r\,K(h)\,\partial_r p)`,
:math:`K = m(h)\,h^3`, integrated over the control volume of node ``i``
(faces :math:`r_{i\pm1/2}`, :math:`V_i = \int r\,dr`) reads

.. math:: V_i\,\dot h_i = \frac{1}{12\mu}\left(\Phi_{i+1/2} - \Phi_{i-1/2}\right),\qquad
          \Phi_{i+1/2} = r_{i+1/2}\,\bar K_{i+1/2}\,\frac{p_{i+1}-p_i}{r_{i+1}-r_i},

with :math:`\bar K = K(h_{i+1/2})` at the face gap
:math:`h_{i+1/2} = (h_i + h_{i+1})/2 - (r_{i+1}-r_i)^2/8R`, the linear mean
corrected by the exact curvature of the parabolic gap (so a rigid gap is
evaluated exactly at the face; this lowers the error constant of the
second-order scheme about tenfold), :math:`\Phi_{-1/2} = 0`
on the axis and at the outer node the rigid far-field (Robin) flux
:math:`\Phi_{out} = r_{max} K(h_N)\,\partial_r p`.

Far field (with slip): beyond ``r_max`` the wall is taken rigid, so
:math:`\dot h = -V` is uniform and Reynolds integrates to
:math:`r K(h)\,\partial_r p = -6\mu V r^2`, i.e. with :math:`r\,dr = R\,dh`

.. math:: p(h) = 6\mu V R\,I(h),\qquad I(h) = \int_h^\infty \frac{ds}{K(s)},

so :math:`\partial_r p = -r\,p/(R\,K\,I)` and
:math:`\Phi_{out} = -(r_{max}^2/R)\,\gamma(h_N)\,p_N` with :math:`\gamma = 1/I`
(:meth:`Reynolds.far_field`); the force beyond ``r_max`` is
:math:`2\pi\int p\,r\,dr = 2\pi R\,\lambda(h_N)\,p_N`,
:math:`\lambda = \int_{h_N}^\infty I\,dh / I(h_N)`. In closed form, with
:math:`\phi(x) = (x - \ln(1+x))/x^2` and :math:`\psi(x) = \ln(1+x)/x - \phi(x)`:
no slip :math:`I = 1/2h^2`, :math:`\int I = 1/2h` (:math:`\gamma = 2h^2`,
:math:`\lambda = h`); slip on both walls (:math:`x = 6b/h`)
:math:`I = \phi(x)/h^2`, :math:`\int I = \psi(x)/h`; slip on one wall
(:math:`x = 4b/h`) :math:`I = (1/8 + 3\phi(x)/4)/h^2`,
:math:`\int I = (1/8 + 3\psi(x)/4)/h`. Derivatives:
:math:`\gamma' = \gamma^2/K`, :math:`\lambda' = \lambda\gamma/K - 1`. This is
exact for the parabolic rigid gap at any slip length (a no-slip far field
``p ~ 1/h^2`` under-estimates the force by 16 % at b = 100 um with slip on
both walls, because the slip pressure decays only as 1/(b h) out to h ~ 6b).
The sum over all nodes telescopes: :math:`\sum_i V_i \dot h_i = \Phi_{out}/12\mu`
exactly (to round-off), i.e. the fluid volume :math:`2\pi\sum V_i h_i` changes only
by the flow through ``r_max``.

Mobility (Vinogradova 1995): ``m = 1 + 6b/h`` for slip length ``b`` on both
surfaces, ``m = (h + 4b)/(h + b)`` for one; the same formulas as
:func:`ehd_pipeline.physics.hydrodynamics.slip_mobility`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Reynolds", "slip_phi_psi"]


_NSER = 24
# phi(x) = sum_{n>=2} (-1)^n x^(n-2)/n ; psi(x) = sum_{k>=0} (-1)^k x^k/((k+1)(k+2))
_PHI_C = np.array([(-1.0) ** n / n for n in range(2, 2 + _NSER)])
_PSI_C = np.array([(-1.0) ** k / ((k + 1) * (k + 2)) for k in range(_NSER)])
_SER_X = 0.05  # series below (truncation 0.05^24 ~ 6e-32), closed form above
_PHI_C_LIST = [float(c) for c in _PHI_C]
_PSI_C_LIST = [float(c) for c in _PSI_C]


def _phi_psi_scalar(x):
    """:func:`slip_phi_psi` for one float."""
    if x < _SER_X:
        phi = psi = 0.0
        for c in _PHI_C_LIST[::-1]:
            phi = phi * x + c
        for c in _PSI_C_LIST[::-1]:
            psi = psi * x + c
        return phi, psi
    l1 = math.log1p(x)
    phi = (x - l1) / (x * x)
    return phi, l1 / x - phi


def _series(c, x):
    acc = np.zeros_like(x)
    for ck in c[::-1]:
        acc = acc * x + ck
    return acc


def slip_phi_psi(x):
    r""":math:`\phi(x) = (x - \ln(1+x))/x^2` and :math:`\psi(x) = \ln(1+x)/x - \phi(x)`
    for ``x >= 0`` (arrays), without cancellation (series for small x).

    ``phi(0) = psi(0) = 1/2``; ``phi ~ 1/x``, ``psi ~ (ln x - 1)/x`` for large x.
    """
    x = np.asarray(x, dtype=float)
    small = x < _SER_X
    xs = np.where(small, x, 1.0)
    xl = np.where(small, 1.0, x)
    l1 = np.log1p(xl)
    phi_l = (xl - l1) / (xl * xl)
    psi_l = l1 / xl - phi_l
    phi = np.where(small, _series(_PHI_C, xs), phi_l)
    psi = np.where(small, _series(_PSI_C, xs), psi_l)
    return phi, psi


class Reynolds:
    """The discrete Reynolds operator on a grid.

    Parameters
    ----------
    grid : Grid
        The radial grid (:mod:`.grid`).
    radius : float
        Sphere radius R [m] (for the far-field condition).
    slip_length : float
        b [m] (0: no slip).
    slip : {"both", "one"}
    """

    def __init__(self, grid, radius, slip_length=0.0, slip="both"):
        self.grid = grid
        r = grid.r
        self.R = float(radius)
        self.b = float(slip_length)
        self.slip = slip
        self.T = grid.faces[1:-1] / np.diff(r)  # r_face / dr, N-1 inner faces
        self.rmax = float(r[-1])
        self.face_shift = np.diff(r) ** 2 / (8.0 * self.R)

    # K(h) = m(h) h^3 and dK/dh
    def mobility(self, h):
        """``K = m(h) h^3`` [m^3] and ``dK/dh`` [m^2]."""
        b = self.b
        if b == 0.0:
            return h**3, 3.0 * h**2
        if self.slip == "both":
            return h**3 + 6.0 * b * h**2, 3.0 * h**2 + 12.0 * b * h
        num = h + 4.0 * b
        den = h + b
        K = h**3 * num / den
        dK = 3.0 * h**2 * num / den + h**3 * (1.0 / den - num / den**2)
        return K, dK

    def face_gap(self, h):
        """Gap at the inner faces [m] (mean corrected by the parabolic curvature)."""
        return 0.5 * (h[1:] + h[:-1]) - self.face_shift

    def far_field(self, h):
        r"""Far-field functions at gaps ``h`` [m] (arrays; see the module docstring).

        Returns ``(gamma, dgamma, lam, dlam)``: the outer conductance
        :math:`\gamma = 1/I(h)` [m^2] (outer flux :math:`-(r_{max}^2/R)\gamma p_N`),
        its derivative [m], the tail length :math:`\lambda` [m] (force beyond
        ``r_max``: :math:`2\pi R\lambda p_N`) and its derivative (dimensionless).
        """
        h = np.asarray(h, dtype=float)
        b = self.b
        if b == 0.0:
            return 2.0 * h * h, 4.0 * h, h, np.ones_like(h)
        K, _ = self.mobility(h)
        if self.slip == "both":
            phi, psi = slip_phi_psi(6.0 * b / h)
            inv_h2I, J_h = phi, psi  # h^2 I and h int I
        else:
            phi, psi = slip_phi_psi(4.0 * b / h)
            inv_h2I, J_h = 0.125 + 0.75 * phi, 0.125 + 0.75 * psi
        gamma = h * h / inv_h2I
        lam = h * J_h / inv_h2I
        return gamma, gamma * gamma / K, lam, lam * gamma / K - 1.0

    def far_field_scalar(self, h):
        """:meth:`far_field` for one gap ``h`` [m] (floats, no array overhead)."""
        h = float(h)
        b = self.b
        if b == 0.0:
            return 2.0 * h * h, 4.0 * h, h, 1.0
        if self.slip == "both":
            phi, psi = _phi_psi_scalar(6.0 * b / h)
            K = h * h * (h + 6.0 * b)
        else:
            phi, psi = _phi_psi_scalar(4.0 * b / h)
            phi, psi = 0.125 + 0.75 * phi, 0.125 + 0.75 * psi
            K = h * h * h * (h + 4.0 * b) / (h + b)
        gamma = h * h / phi
        lam = h * psi / phi
        return gamma, gamma * gamma / K, lam, lam * gamma / K - 1.0

    def fluxes(self, h, p):
        """Face fluxes: inner faces (N-1,) and the outer flux [m^3 Pa / m ...].

        ``Phi`` such that ``V_i dh_i/dt = (Phi_{i+1/2} - Phi_{i-1/2})/(12 mu)``;
        the outer flux is positive when fluid flows in (dh/dt > 0).
        """
        Kf, _ = self.mobility(self.face_gap(h))
        inner = self.T * Kf * (p[1:] - p[:-1])
        return inner, self.fluxes_outer(h[-1], p[-1])

    def fluxes_outer(self, hN, pN):
        """The outer (Robin) flux alone, from the outer node's gap and pressure."""
        gamma = self.far_field_scalar(hN)[0]
        return float(-(self.rmax**2) * gamma * pN / self.R)

    def tail_length(self, hN):
        """``lambda(h_N)`` [m]: the force beyond ``r_max`` is ``2 pi R lambda p_N``."""
        return self.far_field(hN)[2]

    def apply(self, h, p):
        """``L(h) p`` = flux differences (N,) so that ``V dh/dt = L(h) p / (12 mu)``."""
        inner, outer = self.fluxes(h, p)
        out = np.empty_like(p)
        out[0] = inner[0]
        out[1:-1] = inner[1:] - inner[:-1]
        out[-1] = outer - inner[-1]
        return out

    def jacobians(self, h, p):
        """Tridiagonal derivatives of ``L(h) p``: w.r.t. p and w.r.t. h.

        Returns ``(Lp, Lh)``, each a tuple ``(lower, diag, upper)`` of the
        sub-, main and super-diagonals (lengths N-1, N, N-1).
        """
        T = self.T
        Kf, dKf = self.mobility(self.face_gap(h))
        g = T * Kf  # face conductance
        n = h.size
        # d/dp
        dp_diag = np.zeros(n)
        dp_diag[:-1] -= g
        dp_diag[1:] -= g
        gam, dgam, _, _ = self.far_field_scalar(h[-1])
        beta = self.rmax**2 / self.R
        dp_diag[-1] -= beta * gam
        Lp = (g.copy(), dp_diag, g.copy())
        # d/dh: inner flux_f = T * 0.5 (K_i + K_{i+1}) (p_{i+1} - p_i)
        dpf = p[1:] - p[:-1]
        dfl_dhi = T * 0.5 * dKf * dpf  # d flux_f / d h_i
        dfl_dhj = dfl_dhi  # d flux_f / d h_{i+1}
        h_diag = np.zeros(n)
        h_up = np.zeros(n - 1)
        h_lo = np.zeros(n - 1)
        # row i gets +flux_{i+1/2} - flux_{i-1/2}
        h_diag[:-1] += dfl_dhi
        h_up += dfl_dhj
        h_diag[1:] -= dfl_dhj
        h_lo -= dfl_dhi
        # outer flux: -beta gamma(h) p
        h_diag[-1] += -beta * p[-1] * dgam
        Lh = (h_lo, h_diag, h_up)
        return Lp, Lh


def tridiag_dense(lower, diag, upper):
    """A dense matrix from three diagonals."""
    n = diag.size
    A = np.zeros((n, n))
    idx = np.arange(n)
    A[idx, idx] = diag
    A[idx[:-1], idx[:-1] + 1] = upper
    A[idx[1:], idx[1:] - 1] = lower
    return A


def tridiag_matmul(lower, diag, upper, M):
    """``T @ M`` for a tridiagonal T (three diagonals) and a dense M (N x k)."""
    out = diag[:, None] * M
    out[:-1] += upper[:, None] * M[1:]
    out[1:] += lower[:, None] * M[:-1]
    return out


def tridiag_matvec(lower, diag, upper, x):
    """``T @ x`` for a tridiagonal T."""
    out = diag * x
    out[:-1] += upper * x[1:]
    out[1:] += lower * x[:-1]
    return out
