r"""Compiled (numba) kernels of :class:`.system.System`: residual and Jacobian of one step.

They cover the common path exactly: no slip (``K = h^3``, far field ``gamma = 2 h_N^2``,
``lambda = h_N``) and no surface forces (``q = p``), an elastic or Kelvin-Voigt wall or a
rigid one, a spring or a prescribed motion. Every other scene uses the numpy code of
:mod:`.system` (the reference: ``tests/solver/test_kernels_nb.py`` compares both on
random states to round-off). The operations are those of the numpy code in the same
order, so results differ by round-off only (matrix products may sum in another order).

Imported lazily by :class:`.system.System` (never at the import of the package: numba's
import costs ~0.3 s); compiled on the first call and cached on disk (``cache=True``, in
``__pycache__`` beside this module). ``EHD_NO_NUMBA=1`` in the environment, or numba not
importable, selects the numpy code everywhere (:func:`available`).
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["available", "residual_noslip", "jacobian_noslip"]

try:  # numba is optional: without it the numpy code runs
    if os.environ.get("EHD_NO_NUMBA", "").strip() not in ("", "0"):
        raise ImportError("EHD_NO_NUMBA is set")
    from numba import njit

    _HAVE = True
except ImportError:  # pragma: no cover - depends on the environment
    _HAVE = False

    def njit(*args, **kwargs):
        return lambda f: f


def available():
    """True when the compiled kernels can be used (numba importable, ``EHD_NO_NUMBA`` unset)."""
    return _HAVE


#: the one-line notice written to stderr when the solver's compiled code is being built
COMPILE_NOTICE = (
    "ehd_pipeline: compiling the solver's numba code for this installation (once, up to "
    "about 30 s; later runs load it from the cache)\n"
)


class _CompileNotice:
    """A numba compile-event listener: the first time numba compiles (not: loads from its
    cache) a function of :mod:`ehd_pipeline.solver`, say so once on stderr, since the first
    solve of an installation is otherwise silent for ~30 s (reports/solver_coldstart.md)."""

    def __init__(self, stream=None):
        self.stream = stream
        self.said = False

    def on_start(self, ev):
        if self.said:
            return
        disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if module.startswith("ehd_pipeline.solver"):
            import sys

            self.said = True
            (self.stream or sys.stderr).write(COMPILE_NOTICE)

    def on_end(self, ev):
        pass


if _HAVE:  # pragma: no branch - depends on the environment
    try:
        from numba.core import event as _event

        class _Listener(_CompileNotice, _event.Listener):
            pass

        _event.register("numba:compile", _Listener())
    except Exception:  # pragma: no cover - an older/newer numba without the event API
        pass


@njit(cache=True)
def residual_noslip(
    x,
    n,
    spring,
    deformable,
    Ps,
    Hs,
    cG,
    r2R,
    shift2,
    T8,
    beta,
    cL,
    Wq,
    R,
    rate_scale,
    k,
    Z,
    a,
    hw0,
    wrate,
    hw,
    alpha0,
    hist_D,
    dt,
):
    """Scaled residual and fields of one step (no slip, no surface forces).

    The arguments after ``x``: the system's constants (``n`` ... ``k``,
    ``System._nb_const``), then the step's (``Z`` ... ``dt``).

    ``hw0`` and ``hw`` are arrays of length ``n`` or of length 0 (no history part of the
    deformation / no deformable wall). Returns ``(ok, res, q, h, w, D, F)``; ``ok`` is
    False for an impossible iterate (a gap <= 0, NaN, a non-finite residual).
    """
    q = x[:n] * Ps
    D = x[n] * Hs if spring else Z
    h = r2R + D
    if deformable:
        w = cG @ q
        if a != 1.0:
            w *= a
        if hw0.size > 0:
            w += hw0
        h += w
    else:
        w = np.empty(0)
    res = np.empty(n + (1 if spring else 0))
    hmin = h[0]
    for i in range(1, n):
        if h[i] < hmin:
            hmin = h[i]
    if not (hmin > 0.0):
        return False, res, q, h, w, D, 0.0
    hN = h[n - 1]
    pN = q[n - 1]
    gam = 2.0 * hN * hN
    lam = hN
    F = 0.0
    for i in range(n):
        F += Wq[i] * q[i]
    F = F + R * lam * pN
    F *= 2.0 * math.pi
    prev = 0.0
    Ddot = (alpha0 * D - hist_D) / dt
    base = Ddot * rate_scale
    tot = 0.0
    for i in range(n):
        if i < n - 1:
            hf2 = h[i + 1] + h[i]
            hf2 -= shift2[i]
            fl = hf2 * hf2
            fl *= hf2
            fl *= q[i + 1] - q[i]
            fl *= T8[i]
        else:
            fl = 0.0
        if i == 0:
            L = fl
        elif i < n - 1:
            L = fl - prev
        else:
            L = -beta * gam * pN - prev
        L *= cL[i]
        prev = fl
        if deformable:
            r = w[i] * wrate
            r -= hw[i]
            r += base
        else:
            r = base
        r -= L
        res[i] = r
        tot += r
    if spring:
        res[n] = (D - Z - F / k) / Hs
        tot += res[n]
    if not math.isfinite(tot):
        return False, res, q, h, w, D, F
    return True, res, q, h, w, D, F


@njit(cache=True)
def jacobian_noslip(
    h, p, n, spring, deformable, cG, a, Ps, Hs, mu12, rs, rate_scale, alpha0, dt, T, face_shift,
    beta, V, Wq, R, k
):  # fmt: skip
    """Scaled dense Jacobian of the residual (no slip, no surface forces), as
    :meth:`.system.System.jacobian`."""
    nx = n + (1 if spring else 0)
    J = np.empty((nx, nx))
    # Reynolds tridiagonals: Lp (d/dp) and M = -Lh (d/dh)
    g = np.empty(n - 1)
    dfl = np.empty(n - 1)
    for i in range(n - 1):
        hf = 0.5 * (h[i + 1] + h[i]) - face_shift[i]
        g[i] = T[i] * hf**3
        dfl[i] = T[i] * 0.5 * (3.0 * hf**2) * (p[i + 1] - p[i])
    hN = h[n - 1]
    gam = 2.0 * hN * hN
    dgam = 4.0 * hN
    Lp1 = np.zeros(n)
    Lh1 = np.zeros(n)
    for i in range(n - 1):
        Lp1[i] -= g[i]
        Lh1[i] += dfl[i]
    for i in range(1, n):
        Lp1[i] -= g[i - 1]
        Lh1[i] -= dfl[i - 1]
    Lp1[n - 1] -= beta * gam
    Lh1[n - 1] += -beta * p[n - 1] * dgam
    # M = -Lh: lower -(-dfl) = dfl, diag -Lh1, upper -dfl
    c = Ps / mu12
    if deformable:
        fa = a * Ps / mu12
        add = (alpha0 / dt) * a * Ps * rate_scale
        for i in range(n):
            f = fa * rs[i]
            d = -Lh1[i] * f
            d += add
            for j in range(n):
                J[i, j] = cG[i, j] * d
            if i < n - 1:
                u = -dfl[i] * f
                for j in range(n):
                    J[i, j] += u * cG[i + 1, j]
            if i > 0:
                lo = dfl[i - 1] * f
                for j in range(n):
                    J[i, j] += lo * cG[i - 1, j]
    else:
        for i in range(n):
            for j in range(n):
                J[i, j] = 0.0
    for i in range(n):
        J[i, i] -= Lp1[i] * rs[i] * c
    for i in range(n - 1):
        J[i, i + 1] -= g[i] * rs[i] * c
        J[i + 1, i] -= g[i] * rs[i + 1] * c
    if spring:
        for i in range(n):
            m = -Lh1[i] * 1.0
            if i < n - 1:
                m += -dfl[i] * 1.0
            if i > 0:
                m += dfl[i - 1] * 1.0
            J[i, n] = (V[i] * alpha0 / dt + m / mu12) * rs[i] * Hs
        pm = p[n - 1]
        lam = hN
        dF_dhm = 2 * math.pi * R * (pm * 1.0 - lam * 0.0 - 0.0)
        sc = Ps / Hs
        for j in range(n):
            dq = 2 * math.pi * Wq[j]
            if j == n - 1:
                dq += 2 * math.pi * R * lam
            if deformable:
                dq += (dF_dhm * a) * cG[n - 1, j]
            J[n, j] = -dq / k * sc
        J[n, n] = 1.0 - dF_dhm / k
    return J


@njit(cache=True)
def lu_solve(lu, piv, b):
    """``A^-1 b`` from LAPACK ``getrf`` factors ``lu`` and 0-based pivots ``piv`` (as
    ``getrs``; the sums may round differently)."""
    n = b.size
    y = b.copy()
    for i in range(n):
        j = piv[i]
        if j != i:
            t = y[i]
            y[i] = y[j]
            y[j] = t
    for i in range(1, n):
        s = y[i]
        for j in range(i):
            s -= lu[i, j] * y[j]
        y[i] = s
    for i in range(n - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, n):
            s -= lu[i, j] * y[j]
        y[i] = s / lu[i, i]
    return y


@njit(cache=True)
def newton_noslip(
    x, res, lu, piv, inv_wts, eta, fresh, residual_tol, newton_tol, rargs
):  # fmt: skip
    """The simplified Newton iterations of :meth:`.stepping.Integrator._newton` (at most 12,
    factors ``lu, piv`` fixed) with the residual :func:`residual_noslip` (``rargs``: its
    arguments after ``x``).

    Returns ``(converged, x, res, q, h, w, D, F, eta, iterations, residuals)``; not
    converged when the iteration diverges, slows (rate >= 0.9 with fresh factors, 0.3 with
    old ones), leaves the feasible set or runs out of iterations.
    """
    prev = -1.0
    dx_ok = False
    nrm = np.inf
    iters = 0
    nres = 0
    q = np.empty(0)
    h = np.empty(0)
    w = np.empty(0)
    D = 0.0
    F = 0.0
    have = False
    for _ in range(12):
        if dx_ok:
            rmax = 0.0
            for i in range(res.size):
                a = abs(res[i])
                if a > rmax or a != a:
                    rmax = a
            if rmax <= residual_tol or nrm < 1e-6 * newton_tol:
                return True, x, res, q, h, w, D, F, eta, iters, nres, have
        dx = lu_solve(lu, piv, res)
        iters += 1
        s = 0.0
        for i in range(dx.size):
            dx[i] = -dx[i]
            v = dx[i] * inv_wts[i]
            s += v * v
        nrm = math.sqrt(s / dx.size)
        if not math.isfinite(nrm):
            break
        xn = x + dx
        nres += 1
        ok, rn, qn, hn, wn, Dn, Fn = residual_noslip(xn, *rargs)
        if not ok:
            break
        x, res, q, h, w, D, F = xn, rn, qn, hn, wn, Dn, Fn
        have = True
        if prev >= 0.0:
            rate = nrm / prev if prev > 0 else 0.0
            if rate >= (0.9 if fresh else 0.3):
                break
            eta = rate / (1 - rate)
        dx_ok = nrm * eta < newton_tol
        prev = nrm
    return False, x, res, q, h, w, D, F, eta, iters, nres, have


#: number of terms of :func:`lincomb` and :func:`milne_max` (BDF order 4 + 1): one compiled
#: signature (each cached signature costs ~30 ms to load in a new process)
NTERMS = 5


def pad(wts, arrs):
    """``(weights, arrays)`` padded to :data:`NTERMS` terms with zero weights (a zero term
    adds an exact zero: the sum is unchanged to the last bit)."""
    m = NTERMS - len(arrs)
    return (
        tuple(float(w) for w in wts) + (0.0,) * m,
        tuple(arrs) + (arrs[0],) * m,
    )


@njit(cache=True)
def lincomb(wts, arrs):
    """``sum_j wts[j] arrs[j]`` for a tuple of arrays of one length (as
    :func:`.stepping._combine`, element by element in the same order)."""
    a0 = arrs[0]
    out = np.empty(a0.size)
    for i in range(a0.size):
        acc = wts[0] * a0[i]
        for j in range(1, len(arrs)):
            acc = acc + wts[j] * arrs[j][i]
        out[i] = acc
    return out


@njit(cache=True)
def milne_max(e_new, wts, arrs, inv_h):
    """``max_i |(e_new - sum_j wts[j] arrs[j]) inv_h|`` (the gap part of
    :meth:`.stepping.Integrator._errors`)."""
    m = 0.0
    for i in range(e_new.size):
        acc = wts[0] * arrs[0][i]
        for j in range(1, len(arrs)):
            acc = acc + wts[j] * arrs[j][i]
        v = e_new[i] - acc
        v *= inv_h[i]
        if v > m:
            m = v
        elif -v > m:
            m = -v
    return m


@njit(cache=True)
def conserve_noslip(
    x, q, h, w, D, Z, F, n, spring, deformable, a, alpha0, hist_w, hist_D, dt, Vsum, V,
    VcG_last, cG_lastcol, beta, mu12, R, Wq, k, Ps, Hs
):  # fmt: skip
    """One projection of :meth:`.system.System.conserve` (no slip, no surface forces).

    Returns ``(changed, x, q, h, w, D, F)``; ``changed`` False leaves the inputs.
    """
    Ddot = (alpha0 * D - hist_D) / dt
    vol = Vsum * Ddot
    if deformable:
        s = 0.0
        for i in range(n):
            s += V[i] * (alpha0 * w[i] - hist_w[i])
        vol += s / dt
    hN = h[n - 1]
    pN = q[n - 1]
    gam = 2.0 * hN * hN
    dgam = 4.0 * hN
    lam = hN
    out = -beta * gam * pN / mu12
    S = vol - out
    dPhi_dh = -beta * pN * dgam
    dPhi_dp = -beta * gam
    if deformable:
        dhN_q = a * cG_lastcol[n - 1]
        dvol_q = (alpha0 / dt) * a * VcG_last
    else:
        dhN_q = 0.0
        dvol_q = 0.0
    dpN_q = 1.0
    S_q = dvol_q - (dPhi_dh * dhN_q + dPhi_dp * dpN_q) / mu12
    if not spring:
        if S_q == 0.0 or not math.isfinite(S_q):
            return False, x, q, h, w, D, F
        dqN = -S / S_q
        dD = 0.0
    else:
        P = D - Z - F / k
        S_D = (alpha0 / dt) * Vsum - dPhi_dh / mu12
        F_q = Wq[n - 1] + R * (pN * dhN_q + lam * dpN_q)
        F_D = R * pN
        c2pk = 2.0 * math.pi / k
        a11, a12 = S_q, S_D
        a21, a22 = -c2pk * F_q, 1.0 - c2pk * F_D
        det = a11 * a22 - a12 * a21
        if det == 0.0 or not math.isfinite(det):
            return False, x, q, h, w, D, F
        dqN = (-S * a22 + P * a12) / det
        dD = (-P * a11 + S * a21) / det
    qn = q.copy()
    qn[n - 1] += dqN
    hn = h.copy()
    wn = w
    shift = deformable and dqN != 0.0
    if shift:
        wn = w.copy()
    hmin = np.inf
    for i in range(n):
        hi = hn[i] + dD if dD != 0.0 else hn[i]
        if shift:
            c = a * cG_lastcol[i]
            hi = hi + c * dqN
            wn[i] = wn[i] + c * dqN
        hn[i] = hi
        if hi < hmin:
            hmin = hi
    if not math.isfinite(hn[n - 1]) or not (hmin > 0.0):
        return False, x, q, h, w, D, F
    Fn = 0.0
    for i in range(n):
        Fn += Wq[i] * qn[i]
    Fn = Fn + R * hn[n - 1] * qn[n - 1]
    Fn = 2.0 * math.pi * Fn
    xn = x.copy()
    xn[n - 1] += dqN / Ps
    if spring:
        xn[n] += dD / Hs
    return True, xn, qn, hn, wn, D + dD, Fn
