r"""Compiled (numba) integrator loop: :meth:`.stepping.Integrator.run` without Python per step.

The same variable-step, variable-order BDF (1-4) with error control, the same simplified
Newton iterations with reused LU factors, the same projection, the same event location
(Illinois) and the same step-size and order rules as :class:`.stepping.Integrator`,
operation for operation, so a run gives the same steps, counters and fields as the Python
loop, bit for bit (``tests/solver/test_loop_nb.py`` compares both). It covers what the
compiled kernels of :mod:`._kernels_nb` cover (no slip, no surface forces) with a drive
the loop can evaluate itself: constant velocity (with an optional constant acceleration
and a turn) or a table of positions, either with an oscillation. Every other scene runs
the Python loop.

The LU factorisation is LAPACK's ``dgetrf`` through numba's own LAPACK binding (the one
behind ``np.linalg.inv``; the same library and routine as ``scipy.linalg`` uses, so the
factors are identical); the compiled functions are cached on disk (``cache=True``).

Accepted states go to caller-owned buffers; when they are full the loop returns
(:data:`BUFFER_FULL`) with its whole state in the arrays it was given, and the caller
empties the buffers (calls ``on_step``) and calls it again.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels_nb as _k
from .system import roundoff_floor

__all__ = ["available", "replay_loop", "run_loop"]

try:  # numba's LAPACK binding (internal API, guarded: without it the Python loop runs)
    if not _k.available():
        raise ImportError("the compiled kernels are not available")
    from numba import types
    from numba.np.linalg import _LAPACK

    _GETRF = _LAPACK().numba_xxgetrf(types.float64)
    _HAVE = True
except Exception:  # pragma: no cover - depends on the environment / numba version
    _GETRF = None
    _HAVE = False

njit = _k.njit
_KIND_D = ord("d")  # LAPACK kind code of float64
#: the Newton tolerance's round-off floor: the numpy code's own function, compiled
_roundoff_floor = njit(cache=True)(roundoff_floor)

#: return codes of :func:`run_loop`
BUFFER_FULL, MAX_STEPS, COLLAPSE, LOCATE_FAILED, CONTACT, STOP, UNREACHABLE, FINISHED = range(8)
#: event keys and kinds (as :class:`.stepping.Event`)
KEYS = {"central_gap": 0, "minimum_gap": 1, "separation": 2, "force": 3, "time": 4}
KINDS = {"stop": 0, "post_turn": 1, "turn": 2, "contact": 3}
#: record kinds of the buffers (``on_step``'s ``kind``)
RECORD_KINDS = ("step", "turn", "stop", "contact")
#: the float control array ``ctl``: its entries and their indices ``C_*``
CONTROLS = ("rtol", "F_scale", "residual_tol", "newton_tol", "gap_change", "min_dt", "max_dt",
            "t_end", "dt", "eta", "lu_dt")  # fmt: skip
(C_RTOL, C_FSCALE, C_RESTOL, C_NEWTOL, C_GAPCH, C_MINDT, C_MAXDT, C_TEND, C_DT, C_ETA,
 C_LUDT) = range(len(CONTROLS))  # fmt: skip
#: indices of the integer state array ``ist``
I_MAXSTEPS, I_MAXORDER, I_K, I_SAME, I_TURNED, I_NPT, I_LUVALID, I_EVENT = range(8)
#: indices of the counters ``cnt``
N_STEPS, N_REJECTED, N_LU, N_NEWTON, N_RHS, N_JAC = range(6)


def available():
    """True when the compiled loop can run (numba and its LAPACK binding importable)."""
    return _HAVE


@njit(cache=True)
def _base_position(t, drv, tk, zk):
    """Drive position Z(t) [m] without the oscillation (:meth:`.core._Drive._base_position`).
    ``drv`` = (kind 0 velocity / 1 table, start, velocity, acceleration (NaN: none),
    retract velocity, turn time (NaN: none), position at the turn, oscillation amplitude
    (0: none), oscillation frequency)."""
    if drv[0] == 1.0:
        return _interp(t, tk, zk)
    if not math.isnan(drv[5]) and t > drv[5]:
        return drv[6] + drv[4] * (t - drv[5])
    if not math.isnan(drv[3]):
        return drv[1] - (drv[2] + 0.5 * drv[3] * t) * t
    return drv[1] - drv[2] * t


@njit(cache=True)
def _position(t, drv, tk, zk):
    """Drive position Z(t) [m] (:meth:`.core._Drive.position`): the base motion plus
    ``A sin(2 pi f t)``."""
    z = _base_position(t, drv, tk, zk)
    if drv[7] != 0.0:
        z += drv[7] * math.sin(2.0 * math.pi * drv[8] * t)
    return z


@njit(cache=True)
def _interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` for a scalar ``x`` (numpy's formulas, in its order: the
    same result to the last bit; a loop instead of numba's ``np.interp``, which costs
    seconds to compile)."""
    m = xp.size
    if x > xp[m - 1]:
        return fp[m - 1]
    if x < xp[0]:
        return fp[0]
    lo, hi = 0, m - 1  # largest j with xp[j] <= x
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = m - 1 if xp[m - 1] <= x else lo
    if j == m - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if math.isnan(r):
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(r) and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@njit(cache=True)
def _amin(a):
    """The smallest element of a non-empty 1-d array (a loop: cheaper to compile)."""
    m = a[0]
    for i in range(1, a.size):
        if a[i] < m:
            m = a[i]
    return m


@njit(cache=True)
def _lagrange(ts, t):
    """Weights of the polynomial through values at times ``ts`` evaluated at ``t``."""
    m = ts.size
    out = np.empty(m)
    for i in range(m):
        li = 1.0
        for j in range(m):
            if j != i:
                li *= (t - ts[j]) / (ts[i] - ts[j])
        out[i] = li
    return out


@njit(cache=True)
def _value(key, target, t, h, D, F):
    """An event's ``g = value - target`` at a state."""
    if key == 0:
        v = h[0]
    elif key == 1:
        v = _amin(h)
    elif key == 2:
        v = D
    elif key == 3:
        v = F
    else:
        v = t
    return v - target


@njit(cache=True)
def _reached(ref, g):
    """``Event.reached``: the sign of ``g`` differs from the armed sign ``ref`` (0: unarmed)."""
    if ref == 0.0:
        return False
    return g == 0.0 or math.copysign(1.0, g) != ref


@njit(cache=True)
def _factor(err, k):
    """Step-size factor for an error estimate at order ``k`` (``Integrator._factor``)."""
    if err == 0:
        return 4.0
    return max(0.2, 0.9 * err ** (-1.0 / (k + 1)))


@njit(cache=True)
def _solve_step(P, drv, tk, zk, hT, hD, hQ, hW, hH, npt, x, dt, k, lu, pv, ctl, ist, cnt):
    """One implicit step of order ``k`` from the history (``_solve_step`` of the
    integrator). Returns ``(ok, x, q, h, w, D, F, Z)``."""
    (n, spring, deformable, Ps, Hs, cG, r2R, shift2, T8, beta, cL, Wq, R, rate_scale, kspr,
     tau, mu12, rowsc, T, face_shift, V, Vsum, VcG_last, cG_lastcol) = P  # fmt: skip
    nx = n + 1 if spring else n
    rtol = ctl[C_RTOL]
    last = npt - 1
    tn = hT[last] + dt
    # BDF weights (stepping.bdf_weights)
    c = np.zeros(k)
    if k == 1:
        a0 = 1.0
        c[0] = 1.0
    else:
        ts = np.empty(k + 1)
        ts[0] = tn
        for j in range(k):
            ts[j + 1] = hT[last - j]
        t0 = ts[0]
        dtt = t0 - ts[1]
        s = 0.0
        for m in range(1, k + 1):
            s += 1.0 / (t0 - ts[m])
        a0 = dtt * s
        for j in range(1, k + 1):
            num = 1.0
            den = 1.0
            for m in range(1, k + 1):
                if m != j:
                    num *= t0 - ts[m]
                    den *= ts[j] - ts[m]
            den *= ts[j] - t0
            c[j - 1] = -dtt * num / den
    empty = np.empty(0)
    hist_w = empty
    if deformable:
        hist_w = np.empty(n)
        for i in range(n):
            acc = c[0] * hW[last, i]
            for j in range(1, k):
                acc = acc + c[j] * hW[last - j, i]
            hist_w[i] = acc
    hist_D = 0.0
    for j in range(k):
        hist_D += c[j] * hD[last - j]
    if tau > 0.0:
        a = 1.0 / (1.0 + tau * a0 / dt)
        bw = a * tau / dt
    else:
        a = 1.0
        bw = 0.0
    Z = _position(tn, drv, tk, zk)
    hw = empty
    hw0 = empty
    if deformable:
        hw = hist_w * (rate_scale / dt)
        if bw != 0.0:
            hw0 = bw * hist_w
    wrate = a0 / dt * rate_scale
    # predictor: the polynomial through the last k + 1 points
    if npt >= 2:
        m = min(k + 1, npt)
        tsu = np.empty(m)
        for j in range(m):
            tsu[j] = hT[npt - m + j]
        wts = _lagrange(tsu, tn)
        x0 = np.empty(nx)
        for i in range(n):
            acc = wts[0] * hQ[npt - m, i]
            for j in range(1, m):
                acc = acc + wts[j] * hQ[npt - m + j, i]
            x0[i] = acc / Ps
        if spring:
            accD = wts[0] * hD[npt - m]
            for j in range(1, m):
                accD = accD + wts[j] * hD[npt - m + j]
            x0[n] = accD / Hs
    else:
        x0 = x.copy()
    # Newton (stepping.Integrator._newton)
    fail = (False, x, empty, empty, empty, 0.0, 0.0, Z)
    cnt[N_RHS] += 1
    rargs = (n, spring, deformable, Ps, Hs, cG, r2R, shift2, T8, beta, cL, Wq, R, rate_scale,
             kspr, Z, a, hw0, wrate, hw, a0, hist_D, dt)  # fmt: skip
    ok, res0, q0, h0a, w0a, D0, F0 = _k.residual_noslip(x0, *rargs)
    if not ok:
        return fail
    xmax = 0.0
    for i in range(n):
        v = abs(x0[i])
        if v > xmax or v != v:
            xmax = v
    wq = rtol * (xmax + 1e-6)
    inv_wts = np.empty(nx)
    for i in range(nx):
        inv_wts[i] = 1.0 / wq
    if spring:
        inv_wts[n] = 1.0 / (rtol * hH[last, 0] / Hs)
    # the residual tolerance, or the round-off of the rows (System.residual_floor)
    tol = max(ctl[C_RESTOL], _roundoff_floor(hist_D, dt, rate_scale))
    for attempt in range(2):
        fresh = False
        if ist[I_LUVALID] == 0 or attempt == 1 or abs(dt / ctl[C_LUDT] - 1) > 0.3:
            cnt[N_JAC] += 1
            J = _k.jacobian_noslip(
                h0a, q0, n, spring, deformable, cG, a, Ps, Hs, mu12, rowsc, rate_scale, a0, dt,
                T, face_shift, beta, V, Wq, R, kspr,
            )  # fmt: skip
            for i in range(nx):
                for j in range(nx):
                    lu[i, j] = J[i, j]
            info = _GETRF(_KIND_D, nx, nx, lu.ctypes, nx, pv.ctypes)
            for i in range(nx):
                pv[i] -= 1  # 0-based, as scipy's getrf returns them
            if info != 0:
                ist[I_LUVALID] = 0
                return fail
            ist[I_LUVALID] = 1
            cnt[N_LU] += 1
            ctl[C_LUDT] = dt
            fresh = True
        if fresh:
            ctl[C_ETA] = max(ctl[C_ETA], 1e-16) ** 0.8
        out = _k.newton_noslip(
            x0, res0, lu, pv, inv_wts, ctl[C_ETA], fresh, tol, ctl[C_NEWTOL], rargs,
        )  # fmt: skip
        conv, xn, _, qn, hn, wn, Dn, Fn, eta, iters, nres, _ = out
        ctl[C_ETA] = eta
        cnt[N_RHS] += nres
        cnt[N_NEWTON] += iters
        if conv:
            okc, xc, qc, hc, wc, Dc, Fc = _k.conserve_noslip(
                xn, qn, hn, wn, Dn, Z, Fn, n, spring, deformable, a, a0, hist_w, hist_D, dt,
                Vsum, V, VcG_last, cG_lastcol, beta, mu12, R, Wq, kspr, Ps, Hs,
            )  # fmt: skip
            if okc:
                return True, xc, qc, hc, wc, Dc, Fc, Z
            return True, xn, qn, hn, wn, Dn, Fn, Z
        if fresh:
            return fail
    return fail


@njit(cache=True)
def _error(j, npt, tn, h, w, D, F, hT, hD, hF, hE, deformable, spring, rtol, F_scale):
    """Weighted local-error estimate of order ``j`` (``_errors`` of the integrator):
    ``(valid, value)``."""
    if npt < 2 or not (deformable or spring):
        return True, 0.0
    if j < 1 or j + 1 > npt:
        return False, 0.0
    m = j + 1
    tsu = np.empty(m)
    for i in range(m):
        tsu[i] = hT[npt - m + i]
    wts = _lagrange(tsu, tn)
    S = 0.0
    for i in range(j):
        S += 1.0 / (tn - hT[npt - 1 - i])
    fac = 1.0 / (S * (tn - hT[npt - 1 - j]))
    n = h.size
    e1m = 0.0
    if deformable:
        for i in range(n):
            acc = wts[0] * hE[npt - m, i]
            for jj in range(1, m):
                acc = acc + wts[jj] * hE[npt - m + jj, i]
            e_new = w[i] + D if spring else w[i]
            v = e_new - acc
            v *= 1.0 / (rtol * h[i])
            if v > e1m:
                e1m = v
            elif -v > e1m:
                e1m = -v
        e1 = fac * e1m
    else:
        acc = wts[0] * hD[npt - m]
        for jj in range(1, m):
            acc = acc + wts[jj] * hD[npt - m + jj]
        eh = D - acc
        mx = -np.inf
        mn = np.inf
        for i in range(n):
            v = eh * (1.0 / (rtol * h[i]))
            if v > mx:
                mx = v
            if v < mn:
                mn = v
        e1 = fac * max(mx, -mn)
    accF = wts[0] * hF[npt - m]
    for jj in range(1, m):
        accF = accF + wts[jj] * hF[npt - m + jj]
    e2 = fac * abs(F - accF) * (1.0 / (rtol * (abs(F) + F_scale)))
    return True, (e2 if e2 > e1 else e1)


@njit(cache=True)
def _push(hT, hD, hF, hZ, hQ, hW, hH, hE, npt, keep, t, q, h, w, D, F, Z, deformable, spring):
    """Append an accepted state to the history (at most ``keep`` points); returns npt."""
    n = q.size
    if npt == keep:
        for r in range(keep - 1):
            _copy_row(hT, hD, hF, hZ, hQ, hW, hH, hE, r + 1, r, n)
        i = keep - 1
    else:
        i = npt
        npt += 1
    hT[i] = t
    hD[i] = D
    hF[i] = F
    hZ[i] = Z
    for j in range(n):
        hQ[i, j] = q[j]
        hH[i, j] = h[j]
    if deformable:
        for j in range(n):
            hW[i, j] = w[j]
            hE[i, j] = w[j] + D if spring else w[j]
    return npt


@njit(cache=True)
def _accept(hist, buf, row, npt, keep, x, xn, t, q, h, w, D, F, Z, deformable, spring, cnt):
    """Accept a step: count it, append it to the history, take its unknowns into ``x`` and
    write its state to row ``row`` of the record buffers. Returns the history's size."""
    hT, hD, hF, hZ, hQ, hW, hH, hE = hist
    bT, bD, bZ, bF, bQ, bH, bW = buf
    cnt[N_STEPS] += 1
    npt = _push(hT, hD, hF, hZ, hQ, hW, hH, hE, npt, keep, t, q, h, w, D, F, Z, deformable, spring)
    for j in range(x.size):
        x[j] = xn[j]
    bT[row] = t
    bD[row] = D
    bZ[row] = Z
    bF[row] = F
    for j in range(q.size):
        bQ[row, j] = q[j]
        bH[row, j] = h[j]
        if deformable:
            bW[row, j] = w[j]
    return npt


@njit(cache=True)
def _copy_row(hT, hD, hF, hZ, hQ, hW, hH, hE, src, dst, n):
    """History point ``src`` copied to ``dst``."""
    hT[dst] = hT[src]
    hD[dst] = hD[src]
    hF[dst] = hF[src]
    hZ[dst] = hZ[src]
    for j in range(n):
        hQ[dst, j] = hQ[src, j]
        hW[dst, j] = hW[src, j]
        hH[dst, j] = hH[src, j]
        hE[dst, j] = hE[src, j]


@njit(cache=True)
def _restart(hT, hD, hF, hZ, hQ, hW, hH, hE, npt):
    """Keep only the last point of the history (BDF restarts at order 1)."""
    _copy_row(hT, hD, hF, hZ, hQ, hW, hH, hE, npt - 1, 0, hQ.shape[1])
    return 1


@njit(cache=True)
def run_loop(
    P, drv, tk, zk, hist, x, lu, pv, ctl, ist, cnt, ev, eref, bps, bnd, buf, bord, bkind, brst
):  # fmt: skip
    """Integrate until the run ends or the buffers are full.

    ``P``: the system's constants (:meth:`.system.System.loop_args`); ``drv, tk, zk``: the
    drive (:func:`_position`); ``hist`` = (hT, hD, hF, hZ, hQ, hW, hH, hE): the BDF
    history (``ist[I_NPT]`` points, oldest first); ``x`` the unknowns of the last step
    (updated in place); ``lu, pv`` the LU factors (Fortran order) and pivots; ``ctl``,
    ``ist``, ``cnt``: float controls, integer state and counters (indices ``C_*``,
    ``I_*``, ``N_*``); ``ev`` = (keys, targets, kinds, scales) and ``eref`` the armed
    signs (0: not armed) of the events; ``bps`` the breakpoints; ``bnd`` = (has bound,
    D0, h0 at the start, largest travel, largest time); ``buf`` = (t, D, Z, F, q, h, w)
    and ``bord, bkind, brst``: the record buffers (order, kind, BDF restart after it).

    Returns ``(code, records)``: a code of this module and the number of records written.
    """
    hT, hD, hF, hZ, hQ, hW, hH, hE = hist
    ekey, etarget, ekind, escale = ev
    cap = buf[0].size
    spring = P[1]
    deformable = P[2]
    rtol = ctl[C_RTOL]
    F_scale = ctl[C_FSCALE]
    min_dt = ctl[C_MINDT]
    max_steps = ist[I_MAXSTEPS]
    max_order = ist[I_MAXORDER]
    keep = max_order + 2
    t_end = ctl[C_TEND]
    has_end = not math.isnan(t_end)
    nrec = 0
    nev = ekey.size
    while True:
        if nrec == cap:
            return BUFFER_FULL, nrec
        npt = ist[I_NPT]
        dt = ctl[C_DT]
        k = ist[I_K]
        same = ist[I_SAME]
        turned = ist[I_TURNED] != 0
        if cnt[N_STEPS] >= max_steps:
            return MAX_STEPS, nrec
        last = npt - 1
        t = hT[last]
        # breakpoints (table knots, time stop) are hit exactly
        have_b = False
        tb = np.inf
        for b in bps:
            if b > t * (1 + 1e-12) + 1e-300 and b < tb:
                tb = b
                have_b = True
        if has_end and (not have_b or t_end < tb):
            tb = t_end
            have_b = True
        landing = False
        t_land = 0.0
        if have_b:
            if t + dt >= tb - 1e-9 * dt or t + 1.1 * dt > tb:
                dt = tb - t
                landing = True
                t_land = tb
        k = min(k, npt)
        ok, xn, q, h, w, D, F, Z = _solve_step(
            P, drv, tk, zk, hT, hD, hQ, hW, hH, npt, x, dt, k, lu, pv, ctl, ist, cnt
        )
        tn = t + dt
        want_lo = k > 2
        want_hi = same + 1 > k and k < max_order
        lo_ok, e_low, hi_ok = False, 0.0, False
        e_high = 0.0
        if ok:
            e_ok, err = _error(k, npt, tn, h, w, D, F, hT, hD, hF, hE, deformable, spring,
                               rtol, F_scale)  # fmt: skip
            if not e_ok:  # first step after a restart: no estimate yet
                err = 0.0
            if want_lo:
                lo_ok, e_low = _error(k - 1, npt, tn, h, w, D, F, hT, hD, hF, hE, deformable,
                                      spring, rtol, F_scale)  # fmt: skip
            if want_hi:
                hi_ok, e_high = _error(k + 1, npt, tn, h, w, D, F, hT, hD, hF, hE, deformable,
                                       spring, rtol, F_scale)  # fmt: skip
        else:
            err = np.inf
        if not ok or err > 1.0:
            cnt[N_REJECTED] += 1
            if not ok:
                dt *= 0.25
            else:
                if k > 2 and e_low < err:  # the lower order would have done better
                    k, same, err = k - 1, 0, e_low
                dt *= max(0.2, 0.9 * err ** (-1.0 / (k + 1)))
            ctl[C_DT] = dt
            ist[I_K] = k
            ist[I_SAME] = same
            if dt < min_dt:
                return COLLAPSE, nrec
            continue
        # events
        hit = -1
        t_hit = 0.0
        for e in range(nev):
            if ekind[e] == 1 and not turned:
                continue
            if eref[e] == 0.0:
                continue
            g = _value(ekey[e], etarget[e], tn, h, D, F)
            if _reached(eref[e], g):
                g0 = _value(ekey[e], etarget[e], t, hH[last], hD[last], hF[last])
                tev = t + dt * (g0 / (g0 - g) if g0 != g else 1.0)
                if hit < 0 or tev < t_hit:
                    hit, t_hit = e, tev
        if hit >= 0:  # locate it (Illinois), as Integrator._locate
            key, target, tol = ekey[hit], etarget[hit], 1e-3 * rtol * escale[hit]
            ref = eref[hit]
            a_, ga = 0.0, _value(key, target, t, hH[last], hD[last], hF[last])
            b_, gb = dt, _value(key, target, tn, h, D, F)
            side = 0
            best = (xn, q, h, w, D, F, Z, dt)
            for _ in range(40):
                if abs(gb) <= tol and _reached(ref, gb) or (b_ - a_) <= 1e-13 * max(b_, 1e-300):
                    break
                if ga == gb:
                    cc = 0.5 * (a_ + b_)
                else:
                    cc = b_ - gb * (b_ - a_) / (gb - ga)
                if not (a_ < cc < b_):
                    cc = 0.5 * (a_ + b_)
                okc, xc, qc, hc, wc, Dc, Fc, Zc = _solve_step(
                    P, drv, tk, zk, hT, hD, hQ, hW, hH, npt, x, cc, k, lu, pv, ctl, ist, cnt
                )
                if not okc:
                    ist[I_EVENT] = hit
                    return LOCATE_FAILED, nrec
                gc = _value(key, target, t + cc, hc, Dc, Fc)
                if _reached(ref, gc):
                    b_, gb, best = cc, gc, (xc, qc, hc, wc, Dc, Fc, Zc, cc)
                    if side == -1:
                        ga *= 0.5
                    side = -1
                else:
                    a_, ga = cc, gc
                    if side == 1:
                        gb *= 0.5
                    side = 1
                if abs(gc) <= tol and _reached(ref, gc):
                    best = (xc, qc, hc, wc, Dc, Fc, Zc, cc)
                    break
            xn, q, h, w, D, F, Z, dt_ev = best
            tn = t + dt_ev
        # accept
        npt = _accept(hist, buf, nrec, npt, keep, x, xn, tn, q, h, w, D, F, Z, deformable, spring,
                      cnt)  # fmt: skip
        ist[I_NPT] = npt
        bord[nrec] = k
        bkind[nrec] = 0
        brst[nrec] = False
        nrec += 1
        if hit >= 0:
            kind = ekind[hit]
            ist[I_EVENT] = hit
            if kind == 3:
                bkind[nrec - 1] = 3
                return CONTACT, nrec
            if kind == 2:  # turn: the drive turns, BDF restarts at order 1
                bkind[nrec - 1] = 1
                brst[nrec - 1] = True
                drv[6] = _base_position(tn, drv, tk, zk)
                drv[5] = tn
                ist[I_TURNED] = 1
                for e in range(nev):
                    if ekind[e] == 2:
                        eref[e] = 0.0
                    elif ekind[e] == 1:
                        g = _value(ekey[e], etarget[e], tn, h, D, F)
                        eref[e] = 0.0 if g == 0.0 else math.copysign(1.0, g)
                ist[I_NPT] = _restart(hT, hD, hF, hZ, hQ, hW, hH, hE, npt)
                ist[I_K] = 1
                ist[I_SAME] = 0
                ctl[C_DT] = max(dt * 1e-3, min_dt * 10)
                continue
            bkind[nrec - 1] = 2
            return STOP, nrec
        if bnd[0] != 0.0:
            travel = max(D - bnd[1], h[0] - bnd[2])
            if travel > bnd[3] or tn > bnd[4]:
                return UNREACHABLE, nrec
        for e in range(nev):  # arm conditions that started exactly at zero
            if eref[e] == 0.0 and (ekind[e] == 0 or ekind[e] == 3 or (ekind[e] == 1 and turned)):
                g = _value(ekey[e], etarget[e], tn, h, D, F)
                eref[e] = 0.0 if g == 0.0 else math.copysign(1.0, g)
        if has_end and tn >= t_end * (1 - 1e-12):
            return FINISHED, nrec
        if landing and t_land != t_end:  # drive velocity may jump at a knot: restart BDF1
            brst[nrec - 1] = True
            ist[I_NPT] = _restart(hT, hD, hF, hZ, hQ, hW, hH, hE, npt)
            ist[I_K] = 1
            ist[I_SAME] = 0
            ctl[C_DT] = max(dt * 1e-3, min_dt * 10)
            continue
        # next order and step size
        same += 1
        kn = k
        best_f = _factor(err, k)
        if lo_ok and _factor(e_low, k - 1) > best_f:
            kn, best_f = k - 1, _factor(e_low, k - 1)
        elif hi_ok and _factor(e_high, k + 1) > best_f:
            kn, best_f = k + 1, _factor(e_high, k + 1)
        if kn != k:
            k, same = kn, 0
        growth = 4.0 if k == 1 else (2.0 if k <= 3 else (1.6 if k == 4 else 1.4))
        fac = min(best_f, growth)
        if 1.0 <= fac < 1.2:
            fac = 1.0
        dt_new = dt * fac
        po = npt - 2
        hmin_old = _amin(hH[po])
        hmin_new = _amin(h)
        for pair in range(2):
            if pair == 0:
                av, bv = hH[po, 0], h[0]
            else:
                av, bv = hmin_old, hmin_new
            change = abs(bv - av)
            if change > 0:
                dt_new = min(dt_new, dt * ctl[C_GAPCH] * min(av, bv) / change)
        dt = max(dt_new, min_dt * 10)
        if not math.isnan(ctl[C_MAXDT]):
            dt = min(dt, ctl[C_MAXDT])
        ctl[C_DT] = dt
        ist[I_K] = k
        ist[I_SAME] = same


@njit(cache=True)
def replay_loop(
    P, drv, tk, zk, hist, x, lu, pv, ctl, ist, cnt, times, restart, turn_time, orders, buf
):
    """Integrate through the given times without error control or events
    (:meth:`.stepping.Integrator.replay`): step ``i`` to ``times[i]`` at order
    ``orders[i]`` (``orders`` empty: BDF1 for two steps, then BDF2) or less while the
    history is shorter; a step whose Newton iteration fails is preceded by BDF1 half steps
    (at most three); the history restarts after the steps flagged in ``restart``; the drive
    turns at ``turn_time`` (NaN: never). The state of step ``i`` goes to row ``i`` of
    ``buf`` = (t, D, Z, F, q, h, w). Returns the number of steps done: ``times.size - 1``,
    or less when a step could not be solved."""
    hT, hD, hF, hZ, hQ, hW, hH, hE = hist
    spring = P[1]
    deformable = P[2]
    keep = ist[I_MAXORDER] + 2
    for i in range(1, times.size):
        target = times[i]
        npt = ist[I_NPT]
        if orders.size == 0:
            k = 1 if npt < 3 else 2
        else:
            k = min(orders[i], npt)
        done = False
        for _ in range(4):  # at most 3 sub-steps added
            npt = ist[I_NPT]
            dt = target - hT[npt - 1]
            ok, xn, q, h, w, D, F, Z = _solve_step(
                P, drv, tk, zk, hT, hD, hQ, hW, hH, npt, x, dt, min(k, npt), lu, pv, ctl, ist,
                cnt,
            )  # fmt: skip
            if not ok:
                # order 1 as min(k, 1), an int64: a literal 1 would compile _solve_step again
                okh, xh, qh, hh, wh, Dh, Fh, Zh = _solve_step(
                    P, drv, tk, zk, hT, hD, hQ, hW, hH, npt, x, 0.5 * dt, min(k, 1), lu, pv, ctl,
                    ist, cnt,
                )  # fmt: skip
                if not okh:
                    return i - 1
                ist[I_NPT] = _push(hT, hD, hF, hZ, hQ, hW, hH, hE, npt, keep,
                                   hT[npt - 1] + 0.5 * dt, qh, hh, wh, Dh, Fh, Zh, deformable,
                                   spring)  # fmt: skip
                for j in range(x.size):
                    x[j] = xh[j]
                continue
            done = True
            break
        if not done:
            return i - 1
        tn = hT[ist[I_NPT] - 1] + dt
        ist[I_NPT] = _accept(hist, buf, i, ist[I_NPT], keep, x, xn, tn, q, h, w, D, F, Z,
                             deformable, spring, cnt)  # fmt: skip
        if target == turn_time:
            drv[6] = _base_position(target, drv, tk, zk)
            drv[5] = target
        if restart[i]:
            ist[I_NPT] = _restart(hT, hD, hF, hZ, hQ, hW, hH, hE, ist[I_NPT])
    return times.size - 1
