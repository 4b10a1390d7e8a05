r"""Real-space (local) influence matrix of a bonded layer, for layers thin against the grid.

The layer's surface response to a point load is the axisymmetric kernel

.. math:: c_L(\rho) = \frac{1}{\pi}\int_0^\infty C(kH)\,J_0(k\rho)\,dk
          = \frac{m(\rho/H)}{\pi\rho},\qquad
          m(s) = s\int_0^\infty C(q)J_0(qs)\,dq = 1 + s\,g(s),\quad
          g(s) = \int_0^\infty [C(q)-1]\,J_0(qs)\,dq

(units where :math:`(1-\nu^2)/E = 1`; ``C`` the transfer function of
:mod:`.kernels`; ``m = 1`` is Boussinesq's half-space). ``C`` is odd in ``q``
and analytic near the real axis, so ``m`` decays exponentially (about
:math:`e^{-0.72 s}` at :math:`\nu = 0.5`, faster for smaller :math:`\nu`): the
layer is a *local* operator of range :math:`\rho_c = s_c H`, :math:`s_c` where
:math:`|m| < 10^{-13}` (about 42 at :math:`\nu = 0.5`).

With polar coordinates centred at the node :math:`x_i = (r_i, 0)`,

.. math:: G_{ij} = \iint c_L(|x'-x_i|)\,\phi_j(|x'|)\,dA'
          = \frac1\pi\int_0^{\rho_c} m(\rho/H)\,\Phi_j(r_i,\rho)\,d\rho,\qquad
          \Phi_j(r,\rho) = \int_0^{2\pi}\phi_j(R(\alpha))\,d\alpha,

:math:`R(\alpha)^2 = r^2+\rho^2+2r\rho\cos\alpha`. ``m`` is bounded and smooth
(no singularity left), and the circle integrals of the piecewise-linear hats
are exact: with :math:`\mu_0(c) = |\{\alpha: R\le c\}| = 2(\pi-\alpha_c)`,
:math:`\cos\alpha_c = (c^2-r^2-\rho^2)/2r\rho`, and
:math:`\mu_1(c) = \int_{R\le c}R\,d\alpha = 4(r+\rho)[E(M) - E(\alpha_c/2\,|\,M)]`,
:math:`M = 4r\rho/(r+\rho)^2` (complete and incomplete elliptic integrals of the
second kind), a hat rising on :math:`[a,b]` contributes
:math:`(\Delta\mu_1 - a\Delta\mu_0)/(b-a)` and one falling
:math:`(b\Delta\mu_0 - \Delta\mu_1)/(b-a)`. :math:`\Phi_j` is analytic in
:math:`\rho` except where the circle touches a node circle
(:math:`\rho = |r_i \pm r_k|`), where it behaves like :math:`(\rho-\rho_k)^{3/2}`;
the :math:`\rho` integral uses those points as panel breaks, panels no longer
than ``H``, and Gauss-Legendre under the substitution
:math:`\rho = a + (b-a)(1-\cos\pi t)/2`, which makes the endpoint behaviour smooth.

``m(s)`` is computed once per Poisson ratio by Gauss-Legendre quadrature of
``g`` in ``q`` (to ``q = 24``, where :math:`C - 1 < 10^{-19}`), stored as
piecewise Chebyshev interpolants (degree 16 on unit intervals of ``s``,
error ~1e-14).

Cost: for each row, (panels of the ``rho`` integral) x (nodes the circles
cross), independent of ``r_max/H``: small where the grid spacing exceeds ``H``
(a few nodes per row), large where it is much finer. The rows near the axis,
where the default grids are finest, are therefore built in Hankel space
(:func:`_hankel_block`): ``G = G_half + dG`` on the columns within their reach,
with the k panels of :mod:`.kernels` sized for the largest ``r_i + y`` of the
block rather than ``2 r_max``; the split row minimises a cost model
(:func:`_split`, :func:`local_cost`), which :func:`.kernels.layer_method` also
uses to choose between this build and the plain Hankel sum.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

__all__ = ["layer_local", "screening", "range_factor", "local_cost"]

_TOL_M = 1e-13  # |m(s)| below this is dropped (relative to m(0) = 1)
_S_TABLE = 80.0  # the table of m covers [0, _S_TABLE]
_DEG = 16  # Chebyshev degree per unit interval of s
_Q_MAX = 20.0
_NG = 10  # Gauss points per rho panel
_NG_SHORT = 10  # ... on panels shorter than _SHORT H (between nearby node circles)
_SHORT = 0.25

_COST_ELLIPTIC = 60.0  # cost model: one elliptic-integral term, one Bessel triple
_COST_BESSEL = 60.0  # (units of one multiply-add of a matrix product; measured)

_TABLES: dict = {}


def _gauss01(n):
    t, w = special.roots_legendre(n)
    return 0.5 * (t + 1.0), 0.5 * w


def _table(nu):
    """(coefficients (P, DEG+1), s_c, decays) of the piecewise Chebyshev interpolant of m."""
    key = round(float(nu), 15)
    if key in _TABLES:
        return _TABLES[key]
    from .kernels import layer_factor_minus_one

    tq, wq = _gauss01(16)
    dq = 0.125
    edges = np.arange(0.0, _Q_MAX + 0.5 * dq, dq)
    q = (edges[:-1, None] + dq * tq[None, :]).ravel()
    wgt = np.tile(dq * wq, edges.size - 1) * layer_factor_minus_one(q, nu)
    x = np.cos(np.pi * (np.arange(_DEG + 1) + 0.5) / (_DEG + 1))  # Chebyshev points
    k = np.arange(_DEG + 1)
    T = np.cos(np.pi * k[:, None] * (np.arange(_DEG + 1)[None, :] + 0.5) / (_DEG + 1))
    coefs = []
    s_c = None
    block = 8  # unit pieces computed per batch
    for p0 in range(0, int(_S_TABLE), block):
        s = (np.arange(p0, p0 + block)[:, None] + 0.5 * (x[None, :] + 1.0)).ravel()
        g = special.j0(np.outer(s, q)) @ wgt
        m = (1.0 + s * g).reshape(block, _DEG + 1)
        c = (2.0 / (_DEG + 1)) * m @ T.T  # Chebyshev coefficients (DCT)
        c[:, 0] *= 0.5
        coefs.append(c)
        small = np.abs(m).max(axis=1) <= _TOL_M
        # range: the first piece from which on m stays below the tolerance
        if small[-1]:
            last_big = np.flatnonzero(~small)
            s_c = float(p0 + (last_big[-1] + 1 if last_big.size else 0))
            if s_c > p0 or p0 > 0:
                break
    coef = np.concatenate(coefs)
    decays = s_c is not None
    out = (coef, s_c if decays else float(coef.shape[0]), decays)
    _TABLES[key] = out
    return out


def range_factor(nu) -> float | None:
    """``s_c``: the layer is local within ``s_c H`` (None if ``m`` decays too slowly)."""
    coef, s_c, ok = _table(nu)
    return s_c if ok else None


def screening(s, nu):
    """``m(s)`` (see the module docstring), 0 beyond the range ``s_c``."""
    coef, s_c, _ = _table(nu)
    s = np.asarray(s, dtype=float)
    piece = np.minimum(np.floor(s).astype(int), coef.shape[0] - 1)
    x = 2.0 * (s - piece) - 1.0
    c = coef[piece]
    b1 = np.zeros_like(s)
    b2 = np.zeros_like(s)
    for kk in range(_DEG, 0, -1):
        b1, b2 = 2.0 * x * b1 - b2 + c[..., kk], b1
    out = x * b1 - b2 + c[..., 0]
    return np.where(s < s_c, out, 0.0)


def _maps(ng, ng_short):
    """Gauss nodes u and weights du/dt*w on [0, 1] for the four end types (plain,
    singular left end, singular right end, both) and two panel lengths, keyed by
    (left, right, short)."""
    out = {}
    for short, n in ((False, ng), (True, ng_short)):
        t, w = _gauss01(n)
        out[(False, False, short)] = (t, w)
        out[(True, False, short)] = (t * t, 2.0 * t * w)
        out[(False, True, short)] = (1.0 - (1.0 - t) ** 2, 2.0 * (1.0 - t) * w)
        out[(True, True, short)] = (
            0.5 * (1.0 - np.cos(np.pi * t)),
            0.5 * np.pi * np.sin(np.pi * t) * w,
        )
    return out


_MAPS = _maps(_NG, _NG_SHORT)


def _panels(breaks, H, singular_ends=True):
    """Gauss nodes and weights on the panels between ``breaks``, each split into pieces
    no longer than ``H``. Interior breaks are the tangencies of the circles (a
    (rho - b)^{3/2} behaviour): the pieces touching them use the substitutions
    rho = a + L u^2 (one end) or a sin^2 map (both ends), which make it smooth; the other
    pieces plain Gauss-Legendre (first and last break, 0 and rho_c, are regular)."""
    a = breaks[:-1]
    L = np.diff(breaks)
    nsub = np.maximum(np.ceil(L / H - 1e-9).astype(int), 1)
    idx = np.concatenate([np.arange(n) for n in nsub])
    width = np.repeat(L / nsub, nsub)
    start = np.repeat(a, nsub) + idx * width
    last = idx == np.repeat(nsub - 1, nsub)
    sing_l = np.repeat(np.arange(a.size) > 0, nsub) & (idx == 0)
    sing_r = np.repeat(np.arange(a.size) < a.size - 1, nsub) & last
    if not singular_ends:
        sing_l[:] = False
        sing_r[:] = False
    short = width < _SHORT * H
    nodes, weights = [], []
    for (sl, sr, sh), (u, du) in _MAPS.items():
        sel = (sing_l == sl) & (sing_r == sr) & (short == sh)
        if not np.any(sel):
            continue
        st, wd = start[sel], width[sel]
        nodes.append((st[:, None] + wd[:, None] * u[None, :]).ravel())
        weights.append((wd[:, None] * du[None, :]).ravel())
    return np.concatenate(nodes), np.concatenate(weights)


def _breaks(ri, r, rho_c):
    cand = [[0.0, rho_c], np.abs(ri - r), ri + r]
    if ri < rho_c:
        # the circle through the origin (rho = r_i) crosses the cone of |x| there:
        # a (rho - r_i)^2 log|rho - r_i| term for the two hats at the axis; graded panels
        cand.append(
            ri * (1.0 + np.array([-1.0, 1.0])[:, None] * 2.0 ** -np.arange(1, 11)[None, :]).ravel()
        )
    cand = np.concatenate(cand)
    cand = cand[(cand >= 0.0) & (cand <= rho_c)]
    cand = np.unique(cand)
    keep = np.concatenate([[True], np.diff(cand) > 1e-12 * max(rho_c, ri)])
    return cand[keep]


def _row_costs(r, H, s_c):
    """Estimated work of the local build per row (rho points x nodes within reach)."""
    rho_c = s_c * H
    lo = np.searchsorted(r, r - rho_c, side="left")
    hi = np.searchsorted(r, r + rho_c, side="right")
    near = (hi - lo + 2).astype(float)
    return (2.0 * near + s_c) * _NG * near * _COST_ELLIPTIC


def _block_cost(r, H, s_c, i_split):
    """(work, jmax) of the Hankel-space block for rows < i_split (nodes near the axis)."""
    if i_split <= 0:
        return 0.0, -1
    from .kernels import _k_count

    rho_c = s_c * H
    Ra = r[i_split - 1]
    jmax = int(np.searchsorted(r, Ra + rho_c, side="left"))  # r[jmax - 1] < Ra + rho_c
    jmax = min(jmax + 1, r.size - 1)
    # _k_nodes sizes the panels for the highest frequency 2 r_max: here Ra + y_max
    r_eff = 0.5 * (Ra + r[min(jmax + 1, r.size - 1)])
    nk = _k_count(r_eff, H)
    ncol = jmax + 1
    return float(nk) * ((i_split + ncol) * _COST_BESSEL + i_split * ncol), jmax


def _split(r, H, s_c):
    """Rows [0, i_split) by the Hankel block, the rest by the local build: the cheapest."""
    rows = _row_costs(r, H, s_c)
    tail = np.concatenate([np.cumsum(rows[::-1])[::-1], [0.0]])  # local work of rows >= i
    cands = np.unique(np.concatenate([np.arange(0, r.size + 1, max(r.size // 40, 1)), [r.size]]))
    best = None
    for i in cands:
        c_block, _ = _block_cost(r, H, s_c, int(i))
        c = c_block + tail[int(i)] if i < r.size else c_block
        if best is None or c < best[0]:
            best = (c, int(i))
    return best


def local_cost(r, H, nu) -> float:
    """Estimated work of :func:`layer_local` (units of one multiply-add of a matrix product)."""
    s_c = range_factor(nu)
    if s_c is None:
        return math.inf
    return _split(np.asarray(r, float), H, s_c)[0]


def layer_local(r, H, nu) -> np.ndarray:
    """The layer influence matrix from the local real-space kernel (module docstring).

    Parameters as :func:`.kernels.layer_influence` (checked there); returns a
    new (N, N) array [m].
    """
    r = np.asarray(r, float)
    n = r.size
    s_c = range_factor(nu)
    if s_c is None:  # pragma: no cover - guarded by the caller
        raise ValueError("the layer kernel does not decay fast enough for the local build")
    rho_c = s_c * H
    G = np.zeros((n, n))
    _, i_split = _split(r, H, s_c)
    if i_split > 0:
        _hankel_block(G, r, H, nu, s_c, i_split)
    else:
        _axis_row(G, r, H, nu, rho_c)
    for i in range(max(i_split, 1), n):
        ri = r[i]
        k0 = max(int(np.searchsorted(r, ri - rho_c, side="left")) - 1, 0)
        k1 = min(int(np.searchsorted(r, ri + rho_c, side="right")) + 1, n)
        rk = r[k0:k1]  # nodes within reach
        rho, wr = _panels(_breaks(ri, rk, rho_c), H)
        wm = wr * screening(rho / H, nu)
        keep = wm != 0.0
        rho, wm = rho[keep], wm[keep]
        rp = ri + rho  # (P,)
        M = 4.0 * ri * rho / rp**2
        EM = special.ellipe(M)
        cosg = (rk[None, :] ** 2 - ri * ri - rho[:, None] ** 2) / (2.0 * ri * rho[:, None])
        cosg = np.clip(cosg, -1.0, 1.0)
        ac = np.arccos(cosg)  # alpha_c in [0, pi]
        mu0 = 2.0 * (np.pi - ac)
        Einc = np.zeros_like(ac)
        cross = (ac > 0.0) & (ac < np.pi)
        Mm = np.broadcast_to(M[:, None], ac.shape)
        Einc[cross] = special.ellipeinc(0.5 * ac[cross], Mm[cross])
        Einc[ac >= np.pi] = np.broadcast_to(EM[:, None], ac.shape)[ac >= np.pi]
        mu1 = 4.0 * rp[:, None] * (EM[:, None] - Einc)
        d0 = np.diff(mu0, axis=1)  # per panel (P, K-1)
        d1 = np.diff(mu1, axis=1)
        a = rk[:-1]
        b = rk[1:]
        Lp = b - a
        falling = (b[None, :] * d0 - d1) / Lp  # -> node at a
        rising = (d1 - a[None, :] * d0) / Lp  # -> node at b
        row = np.zeros(rk.size)
        row[:-1] += wm @ falling
        row[1:] += wm @ rising
        G[i, k0:k1] = row / np.pi
    return G


def _axis_row(G, r, H, nu, rho_c):
    """Row 0 (the axis): Phi_j(0, rho) = 2 pi phi_j(rho), a plain 1-D integral."""
    n = r.size
    br = np.unique(np.concatenate([[0.0, rho_c], r[r < rho_c]]))
    rho, wr = _panels(br, H, singular_ends=False)
    wm = wr * screening(rho / H, nu)
    k = np.clip(np.searchsorted(r, rho, side="right") - 1, 0, n - 2)
    L = r[k + 1] - r[k]
    t = (rho - r[k]) / L
    inside = rho <= r[-1]
    np.add.at(G[0], k[inside], 2.0 * (wm * (1.0 - t))[inside])
    np.add.at(G[0], k[inside] + 1, 2.0 * (wm * t)[inside])


def _hankel_block(G, r, H, nu, s_c, i_split):
    """Rows [0, i_split) (near the axis, where the grid is fine against H) in Hankel space:
    G = G_half + dG on the columns within reach (zero beyond, where |m| < 1e-13), with
    the k panels of :mod:`.kernels` sized for the largest r + y of the block instead of
    2 r_max (so the cost is independent of r_max/H)."""
    from .kernels import _hat_transforms, _k_nodes, half_space_influence, layer_factor_minus_one

    _, jmax = _block_cost(r, H, s_c, i_split)
    ncol = jmax + 1
    sub = r[: min(jmax + 2, r.size)]  # nodes of the hats 0..jmax
    Ra = r[i_split - 1]
    k_all, wk_all = _k_nodes(0.5 * (Ra + sub[-1]), H)  # highest frequency Ra + y_max
    dG = np.zeros((i_split, sub.size))
    rows = r[:i_split]
    for start in range(0, k_all.size, 2048):
        k = k_all[start : start + 2048]
        wk = wk_all[start : start + 2048]
        A = special.j0(rows[:, None] * k[None, :]) * (2.0 * wk * layer_factor_minus_one(k * H, nu))
        dG += A @ _hat_transforms(sub, k).T
    Gh = half_space_influence(r)
    G[:i_split, :ncol] = Gh[:i_split, :ncol] + dG[:, :ncol]
