r"""Elastic influence matrices for axisymmetric normal loads (half-space, bonded layer).

Discretisation
--------------
The grid is a node set ``r`` (1-D, ``r[0] = 0``, strictly increasing, last node
``r[-1] = r_max``).  The pressure is **piecewise linear** between the nodes
and zero beyond ``r_max`` (the solver sets ``p[-1] = 0``; the matrices also
accept a non-zero last value, i.e. a pressure jumping to zero at ``r_max``).
With hat functions :math:`\phi_j` (:math:`\phi_j(r_k) = \delta_{jk}`),
:math:`p(y) = \sum_j p_j\phi_j(y)`, and the matrices give the normal surface
displacement at the nodes,

.. math:: w(r_i) = \frac{1-\nu^2}{E}\,\sum_j G_{ij}\,p_j ,

``w > 0`` into the wall (away from the fluid).  ``G`` [m] depends only on the
grid (and, for the layer, on ``H`` and :math:`\nu`), so a fit over ``E``
reuses it.  Positive pressure pushes the wall away (``w > 0``).

Half-space (:func:`half_space_influence`)
-----------------------------------------
Boussinesq's solution integrated over rings (Johnson, *Contact Mechanics*,
1985, §3.4; Boussinesq ring-load form):

.. math:: w(r) = \frac{4(1-\nu^2)}{\pi E}\int_0^\infty p(y)\,\frac{y}{y+r}\,
          K\!\left(\frac{4ry}{(r+y)^2}\right)dy ,

``K(m)`` the complete elliptic integral of the first kind (parameter ``m``),
evaluated as ``ellipkm1(1 - m)`` with ``1 - m = ((r-y)/(r+y))^2`` computed
without cancellation.  ``K`` has a logarithmic singularity at ``y = r``:
:math:`K \simeq \ln 4 - \ln|y-r| + \ln(y+r)`.  On every panel within one
panel length of ``r_i`` the term :math:`T(y) = -(\tfrac12 + \tfrac{y-r}{4r})\ln|y-r|`
(which matches the kernel's singular part to first order) is subtracted and
integrated against the linear hats **analytically**
(:math:`\int u^n\ln|u|\,du = \frac{u^{n+1}}{n+1}(\ln|u| - \frac1{n+1})`); the
remainder (a :math:`(y-r)^2\ln|y-r|` singularity, C^1) and all other panels
are integrated with Gauss-Legendre quadrature (12 points per panel within 6 panel
lengths of ``r_i``, 4 points farther away, where the kernel is smooth on the panel).
The quadrature error is ~1e-10 relative (checked against the exact
uniform-disk solution, which this discretisation represents exactly); the
error of ``G @ p`` for a general pressure is that of the linear interpolation
of ``p``: second order in the grid spacing for smooth ``p``.

Bonded layer (:func:`layer_influence`)
--------------------------------------
An elastic layer of thickness ``H`` bonded to a rigid substrate, frictionless
(shear-free) loaded surface.  In Hankel space
(:math:`\hat f(k) = \int_0^\infty f(y) J_0(ky)\,y\,dy`)

.. math:: \hat w(k) = \frac{2(1-\nu^2)}{E}\,\frac{\hat p(k)}{k}\,C(kH),\quad
          C(q) = \frac{(3-4\nu)\sinh 2q - 2q}{(3-4\nu)\cosh 2q + 2q^2 + 5 - 12\nu + 8\nu^2}

(the classical solution for a layer bonded to a rigid base; its thin-layer
limits are those used by Skotheim & Mahadevan
2005, Phys. Fluids 17, 092101, and Wang & Frechette, and are checked in the
tests).  ``C -> 1`` (half-space) as
``kH -> inf``.  The matrix is built as ``G_layer = G_half + dG`` with

.. math:: dG_{ij} = 2\int_0^\infty \left[C(kH)-1\right] J_0(kr_i)\,\hat\phi_j(k)\,dk ,

where :math:`C - 1 = -2e^{-2q}\,\frac{(3-4\nu)e^{-2q} + 2q^2 + 2q + c_5}
{(3-4\nu)(1+e^{-4q}) + 2e^{-2q}(2q^2 + c_5)}`, :math:`c_5 = 5-12\nu+8\nu^2`,
is evaluated in this overflow-free form (finite at :math:`\nu = 0.5`
exactly, where :math:`3-4\nu = 1`, :math:`c_5 = 1`).  The hat transforms
:math:`\hat\phi_j(k)` are exact (per panel,
:math:`\int y J_0(ky)dy = yJ_1(ky)/k` and
:math:`\int y^2 J_0(ky)dy = y^2J_1(ky)/k - F(ky)/k^3`,
:math:`F(x) = \int_0^x tJ_1 = \int_0^x J_0 - xJ_0(x)`), so ``dG`` is exact
for piecewise-linear ``p`` up to the ``k`` quadrature: composite
Gauss-Legendre (16 points) on panels of width :math:`\min(3.5\pi/r_{max}, 1/H)` up to
:math:`kH = 16` (the integrand has decayed by ~1e-11 there).  Limits:
Winkler :math:`w = pH(1+\nu)(1-2\nu)/(E(1-\nu))` for ``H`` much smaller than
the pressure's length scale (compressible); :math:`w = -(H^3/3G)\nabla^2 p`
for :math:`\nu = 0.5`; the half-space for ``H`` much larger.  For thin
*incompressible* layers the grid spacing must be smaller than ``H`` (the
layer responds to the kinks of the piecewise-linear pressure on the scale
``H``); for compressible thin layers any spacing works.

Cost and the local build: the number of ``k`` nodes is about ``23 r_max/H``
(at least ~50), the build ``O(N M)`` Bessel evaluations plus an
``N x N x M`` product, so this Hankel-space sum is expensive for thin layers
on wide grids (``r_max/H`` up to ~1e5 in SFA). For those,
:func:`layer_influence` builds the same matrix in real space instead
(:mod:`._layer_local`): the layer's point-load response
:math:`m(\rho/H)/(\pi\rho)` is Boussinesq's kernel times a screening function
that decays exponentially (range ~40 H), so ``G`` is banded; each row is a 1-D
integral of ``m`` against exact circle integrals of the hats (elliptic integrals of
the second kind), and the rows near the axis, where the grid may be finer than
``H``, use the Hankel sum restricted to their reach (k panels sized for
``r_i + y`` there instead of ``2 r_max``). Its cost does not depend on
``r_max/H``. :func:`layer_method` picks the cheaper construction from a cost
model; both agree to ~1e-8 of the largest entry (tests), and ``method=`` forces
one. ``benchmarks/kernel_build.py`` reports the times (N = 200 on a 24 um grid:
~0.2 s for H = 10 nm, formerly 4.5 s; an SFA grid with a 10 nm layer ~0.1 s,
formerly ~55 s). The matrix is built once per grid and cached.

Caching
-------
Both builders cache the (read-only) matrix per grid (an LRU of
``CACHE_SIZE`` entries keyed by the grid's bytes and the parameters);
:func:`kernel_cache_info` reports builds and hits (a cost counter for tests).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import special

from ..errors import ParameterError

__all__ = [
    "half_space_influence",
    "layer_influence",
    "layer_factor",
    "layer_factor_minus_one",
    "layer_method",
    "kernel_cache_info",
    "clear_kernel_cache",
    "KernelCacheInfo",
    "CACHE_SIZE",
]

#: Number of matrices kept per kind (half-space, layer) in the LRU cache.
CACHE_SIZE = 32

_NGAUSS = 12  # Gauss points per pressure panel near the singularity (half-space)
_NGAUSS_FAR = 4  # Gauss points per panel farther than _BAND panel lengths from r_i
_BAND = 6.0
_NGAUSS_K = 16  # Gauss points per k panel (layer correction)
_QMAX = 16.0  # upper limit of kH in the layer correction integral
_KPANEL = 3.5  # k panel width in units of pi/r_max (highest frequency in k: 2 r_max)
_ROWBLOCK = 32  # rows per block in the half-space build
_KCHUNK = 2048  # k nodes per block in the layer correction
_NEAR = 1.0  # singularity subtraction on panels within _NEAR panel lengths of r_i
_COST_BESSEL = 60.0  # cost model: one Bessel triple per (node, k), in units of one
# multiply-add of the N x N x M product (measured)


@dataclass(frozen=True)
class KernelCacheInfo:
    """Cost counters of the kernel cache.

    Attributes
    ----------
    half_space_builds, layer_builds : int
        Matrices actually computed (cache misses).
    half_space_hits, layer_hits : int
        Calls answered from the cache.
    """

    half_space_builds: int
    half_space_hits: int
    layer_builds: int
    layer_hits: int


class _LRU:
    def __init__(self, size):
        self.size = size
        self.data: OrderedDict = OrderedDict()
        self.builds = 0
        self.hits = 0

    def get(self, key, build):
        if key in self.data:
            self.data.move_to_end(key)
            self.hits += 1
            return self.data[key]
        value = build()
        value.flags.writeable = False
        self.builds += 1
        self.data[key] = value
        if len(self.data) > self.size:
            self.data.popitem(last=False)
        return value


_HALF = _LRU(CACHE_SIZE)
_LAYER = _LRU(CACHE_SIZE)


def kernel_cache_info() -> KernelCacheInfo:
    """Builds and hits of the kernel caches since import (or the last clear)."""
    return KernelCacheInfo(_HALF.builds, _HALF.hits, _LAYER.builds, _LAYER.hits)


def clear_kernel_cache() -> None:
    """Empty both caches (and the screening tables of the local layer build) and reset
    their counters."""
    from . import _layer_local

    _layer_local._TABLES.clear()
    for c in (_HALF, _LAYER):
        c.data.clear()
        c.builds = 0
        c.hits = 0


def _check_grid(r) -> np.ndarray:
    r = np.array(r, dtype=float)  # a private copy: inputs are never mutated
    if r.ndim != 1 or r.size < 3:
        raise ParameterError(f"grid r must be a 1-D array of at least 3 nodes, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ParameterError("grid r must be finite")
    if r[0] != 0.0:
        raise ParameterError(f"grid r must start at r[0] = 0 (the axis), got r[0] = {r[0]!r}")
    if np.any(np.diff(r) <= 0):
        raise ParameterError("grid r must be strictly increasing")
    return r


# ----------------------------------------------------------------------------- half-space
def _gauss01(n):
    t, w = special.roots_legendre(n)
    return 0.5 * (t + 1.0), 0.5 * w


def _logmoment(u, n):
    r"""Antiderivative :math:`u^{n+1}/(n+1)\,(\ln|u| - 1/(n+1))`, 0 at ``u = 0``."""
    out = np.zeros_like(u)
    nz = u != 0
    un = u[nz]
    out[nz] = un ** (n + 1) / (n + 1) * (np.log(np.abs(un)) - 1.0 / (n + 1))
    return out


def _build_half_space(r: np.ndarray) -> np.ndarray:
    n = r.size
    a = r[:-1]
    b = r[1:]
    L = b - a
    # far pairs: _NGAUSS_FAR-point Gauss on every (node, panel) pair, in row blocks
    tf, wf = _gauss01(_NGAUSS_FAR)
    wlf = wf * (1.0 - tf)
    wrf = wf * tf
    yf = a[:, None] + L[:, None] * tf[None, :]  # (P, gf)
    IL = np.empty((n, n - 1))
    IR = np.empty((n, n - 1))
    for i0 in range(0, n, _ROWBLOCK):
        ri = r[i0 : i0 + _ROWBLOCK, None, None]
        s = ri + yf[None, :, :]
        ker = (yf[None, :, :] / s) * special.ellipkm1(((yf[None, :, :] - ri) / s) ** 2)
        IL[i0 : i0 + _ROWBLOCK] = (ker @ wlf) * L[None, :]
        IR[i0 : i0 + _ROWBLOCK] = (ker @ wrf) * L[None, :]
    # band pairs (panel within _BAND panel lengths of r_i): redo with _NGAUSS points
    t, wg = _gauss01(_NGAUSS)
    wl = wg * (1.0 - t)
    wr = wg * t
    y = a[:, None] + L[:, None] * t[None, :]  # (P, g)
    dist = np.maximum(np.maximum(a[None, :] - r[:, None], r[:, None] - b[None, :]), 0.0)
    ib, pb = np.nonzero(dist <= _BAND * L[None, :])
    rb = r[ib][:, None]
    s = rb + y[pb]
    ker = (y[pb] / s) * special.ellipkm1(((y[pb] - rb) / s) ** 2)
    IL[ib, pb] = (ker @ wl) * L[pb]
    IR[ib, pb] = (ker @ wr) * L[pb]
    # near panels (within _NEAR panel lengths of r_i > 0): subtract
    # T = -(1/2 + u/(4 r)) ln|u| (u = y - r) at the Gauss points, add its exact integral
    near = (dist <= _NEAR * L[None, :]) & (r[:, None] > 0)  # (N, P)
    ii, pp = np.nonzero(near)
    if ii.size:
        rr = r[ii]
        u = y[pp] - rr[:, None]  # (n_near, g)
        with np.errstate(divide="ignore"):
            T = -(0.5 + u / (4.0 * rr[:, None])) * np.log(np.abs(u))
        Lp = L[pp]
        IL[ii, pp] -= (T @ wl) * Lp
        IR[ii, pp] -= (T @ wr) * Lp
        ua = a[pp] - rr
        ub = b[pp] - rr
        M0 = _logmoment(ub, 0) - _logmoment(ua, 0)
        M1 = _logmoment(ub, 1) - _logmoment(ua, 1)
        M2 = _logmoment(ub, 2) - _logmoment(ua, 2)
        q = 1.0 / (4.0 * rr)
        # + int phi T = - int phi (1/2 + q u) ln|u|, phi_left = (ub - u)/L, phi_right = (u - ua)/L
        IL[ii, pp] -= (0.5 * ub * M0 + (ub * q - 0.5) * M1 - q * M2) / Lp
        IR[ii, pp] -= (-0.5 * ua * M0 + (0.5 - ua * q) * M1 + q * M2) / Lp
    G = np.zeros((n, n))
    G[:, :-1] += IL
    G[:, 1:] += IR
    return (4.0 / np.pi) * G


def half_space_influence(r) -> np.ndarray:
    r"""Influence matrix of an elastic half-space (frictionless surface).

    Parameters
    ----------
    r : array_like, shape (N,)
        Radial nodes [m]: ``r[0] = 0``, strictly increasing; the pressure is
        piecewise linear between them and zero beyond ``r[-1]``.

    Returns
    -------
    ndarray, shape (N, N), read-only
        ``G`` [m] with :math:`w_i = \frac{1-\nu^2}{E}(G p)_i` (see the module
        docstring for the formula, its source and the quadrature).  Cached:
        the same grid returns the same array object.
    """
    r = _check_grid(r)
    return _HALF.get(r.tobytes(), lambda: _build_half_space(r))


# ----------------------------------------------------------------------------- layer
def _check_nu(nu) -> float:
    nu = float(nu)
    if not (-1.0 < nu <= 0.5 + 1e-12):
        raise ParameterError(
            f"poisson_ratio must satisfy -1 < nu <= 0.5 (0.5 = incompressible), got {nu!r}"
        )
    return min(nu, 0.5)


def layer_factor_minus_one(q, poisson_ratio):
    r""":math:`C(q) - 1` of the bonded layer, overflow-free for all ``q >= 0``.

    Uses :math:`C-1 = -2e^{-2q}\,[(3-4\nu)e^{-2q} + 2q^2 + 2q + c_5]/
    [(3-4\nu)(1+e^{-4q}) + 2e^{-2q}(2q^2 + c_5)]`, :math:`c_5 = 5-12\nu+8\nu^2`
    (algebraically identical to the ratio of hyperbolic functions); decays
    like :math:`e^{-2q}` and is finite at :math:`\nu = 0.5`.
    """
    nu = _check_nu(poisson_ratio)
    q = np.asarray(q, dtype=float)
    kap = 3.0 - 4.0 * nu
    c5 = 5.0 - 12.0 * nu + 8.0 * nu * nu
    e2 = np.exp(-2.0 * q)
    num = kap * e2 + 2.0 * q * q + 2.0 * q + c5
    den = kap * (1.0 + e2 * e2) + 2.0 * e2 * (2.0 * q * q + c5)
    out = -2.0 * e2 * num / den
    return out[()] if out.ndim == 0 else out


def layer_factor(q, poisson_ratio):
    r"""The layer transfer function :math:`C(q)`, ``q = kH`` (see the module docstring).

    Computed as ``1 + layer_factor_minus_one`` for ``q > 0.5`` and from the
    hyperbolic form (no overflow there) below, so that the small-``q``
    behaviour (:math:`C \approx q(1-2\nu)/(2(1-\nu)^2)`, or
    :math:`\tfrac23 q^3` at :math:`\nu = 0.5`) keeps its relative accuracy.
    """
    nu = _check_nu(poisson_ratio)
    q = np.asarray(q, dtype=float)
    kap = 3.0 - 4.0 * nu
    c5 = 5.0 - 12.0 * nu + 8.0 * nu * nu
    small = q <= 0.5
    qs = q[small]
    out = np.empty_like(q)
    # (3-4nu) sinh 2q - 2q = (kap - 1) 2q + kap (sinh 2q - 2q); sinh x - x by its series
    # (x <= 1: terms up to x^15, relative truncation < 1e-12)
    x = 2.0 * qs
    sinhm = np.zeros_like(x)
    term = x**3 / 6.0
    for m in range(1, 8):
        sinhm += term
        term = term * x * x / ((2 * m + 2) * (2 * m + 3))
    num = (kap - 1.0) * x + kap * sinhm
    den = kap * np.cosh(x) + 2.0 * qs * qs + c5
    out[small] = num / den
    out[~small] = 1.0 + layer_factor_minus_one(q[~small], nu)
    return out[()] if out.ndim == 0 else out


def _k_nodes(r_max: float, H: float):
    kmax = _QMAX / H
    dk = min(_KPANEL * np.pi / r_max, 1.0 / H)
    npan = int(np.ceil(kmax / dk))
    edges = np.linspace(0.0, kmax, npan + 1)
    # extra breakpoints on the scale 1/H near k = 0 (C varies there)
    extra = np.array([0.05, 0.1, 0.2, 0.5, 1.0, 2.0]) / H
    edges = np.unique(np.concatenate([edges, extra[extra < kmax]]))
    t, w = _gauss01(_NGAUSS_K)
    d = np.diff(edges)
    k = (edges[:-1, None] + d[:, None] * t[None, :]).ravel()
    wk = (d[:, None] * w[None, :]).ravel()
    return k, wk


def _k_count(r_max: float, H: float) -> int:
    """Number of k nodes :func:`_k_nodes` makes (without making them)."""
    kmax = _QMAX / H
    dk = min(_KPANEL * np.pi / r_max, 1.0 / H)
    return _NGAUSS_K * (int(np.ceil(kmax / dk)) + 6)


def _hat_transforms(r: np.ndarray, k: np.ndarray) -> np.ndarray:
    r"""Exact Hankel transforms :math:`\hat\phi_j(k)`, shape (N, M)."""
    x = r[:, None] * k[None, :]  # (N, M)
    kk = k[None, :]
    j1 = special.j1(x)
    U = r[:, None] * j1 / kk  # int_0^r y J0(ky) dy
    F = special.itj0y0(x)[0] - x * special.j0(x)  # int_0^x t J1(t) dt
    V = r[:, None] ** 2 * j1 / kk - F / kk**3  # int_0^r y^2 J0(ky) dy
    Iy = np.diff(U, axis=0)  # per panel (P, M)
    Iy2 = np.diff(V, axis=0)
    a = r[:-1, None]
    b = r[1:, None]
    L = b - a
    left = (b * Iy - Iy2) / L  # int (b - y)/L y J0 dy  -> node p
    right = (Iy2 - a * Iy) / L  # int (y - a)/L y J0 dy  -> node p+1
    out = np.zeros((r.size, k.size))
    out[:-1] += left
    out[1:] += right
    return out


def _build_layer(r: np.ndarray, H: float, nu: float) -> np.ndarray:
    k_all, wk_all = _k_nodes(r[-1], H)
    dG = np.zeros((r.size, r.size))
    for start in range(0, k_all.size, _KCHUNK):  # bounded memory
        k = k_all[start : start + _KCHUNK]
        wk = wk_all[start : start + _KCHUNK]
        cm1 = layer_factor_minus_one(k * H, nu)
        A = special.j0(r[:, None] * k[None, :]) * (2.0 * wk * cm1)[None, :]  # (N, m)
        B = _hat_transforms(r, k)  # (N, m)
        dG += A @ B.T
    return np.array(half_space_influence(r)) + dG


def _hankel_cost(r: np.ndarray, H: float) -> float:
    """Estimated work of the Hankel-space build (same units as ``_layer_local.local_cost``)."""
    return float(_k_count(float(r[-1]), H)) * r.size * (2.0 * _COST_BESSEL + r.size)


def layer_method(r, thickness, poisson_ratio) -> str:
    """The build :func:`layer_influence` uses by default: "hankel" or "local".

    Both are exact for piecewise-linear pressure up to quadrature (agreeing to
    ~1e-8 of the largest entry); the cheaper one by a cost estimate is chosen:
    the Hankel-space sum costs ~``23 r_max/H`` k nodes, the real-space local
    build (:mod:`._layer_local`) is independent of ``r_max/H`` but grows with
    the number of nodes within the layer's range ``~40 H`` of each node.
    """
    from . import _layer_local

    r = _check_grid(r)
    H = float(thickness)
    nu = _check_nu(poisson_ratio)
    local = _layer_local.local_cost(r, H, nu)
    return "local" if local < _hankel_cost(r, H) else "hankel"


def layer_influence(r, thickness, poisson_ratio, *, method="auto") -> np.ndarray:
    r"""Influence matrix of an elastic layer bonded to a rigid substrate.

    Parameters
    ----------
    r : array_like, shape (N,)
        Radial nodes [m], as for :func:`half_space_influence`.
    thickness : float
        Layer thickness ``H`` [m], > 0 (any value relative to the grid).
    poisson_ratio : float
        :math:`\nu`, ``-1 < nu <= 0.5``; 0.5 (incompressible) is exact.
    method : {"auto", "hankel", "local"}
        The construction (see the module docstring): "auto" (default) picks
        the cheaper by :func:`layer_method`; both give the same matrix to ~1e-8
        of its largest entry.

    Returns
    -------
    ndarray, shape (N, N), read-only
        ``G`` [m] with :math:`w_i = \frac{1-\nu^2}{E}(G p)_i` -- the same
        scaling as the half-space, so ``E`` stays outside the matrix.  Cached
        per (grid, thickness, poisson_ratio).
    """
    r = _check_grid(r)
    H = float(thickness)
    if not (H > 0 and np.isfinite(H)):
        raise ParameterError(
            f"layer thickness must be a finite positive length [m], got {thickness!r}"
        )
    nu = _check_nu(poisson_ratio)
    if method not in ("auto", "hankel", "local"):
        raise ParameterError(f"layer method must be 'auto', 'hankel' or 'local', got {method!r}")
    if method == "auto":
        method = layer_method(r, H, nu)
    key = (r.tobytes(), H, nu, method)
    if method == "local":
        from ._layer_local import layer_local

        return _LAYER.get(key, lambda: layer_local(r, H, nu))
    return _LAYER.get(key, lambda: _build_layer(r, H, nu))
