r"""Implicit adaptive time integration: variable-step BDF2 with events.

The EHD system is a stiff index-1 DAE (the pressure is algebraic, the wall
deformation and, with a spring, the separation are differential; an elastic
wall relaxes on a time far shorter than the approach). Each step solves the
implicit equations of :mod:`.system` with a simplified Newton method whose
dense Jacobian and LU factors are reused across iterations and steps while
the iteration converges (rate < 0.5); they are recomputed when it does not or
when the step size has changed by more than 30 % since the factorisation.

Formulas (step :math:`\Delta = t_{n+1}-t_n`, :math:`\omega = \Delta/\Delta_{n-1}`):
BDF1 :math:`\dot y = (y_{n+1}-y_n)/\Delta`; variable-step BDF2
:math:`\dot y = [\frac{1+2\omega}{1+\omega}y_{n+1} - (1+\omega)y_n +
\frac{\omega^2}{1+\omega}y_{n-1}]/\Delta`. The local error is estimated by
the difference between the solution and the polynomial extrapolation of
the previous points (Milne device), scaled to the BDF error constant for the
actual step ratios; it is measured on the gap ``h`` at every node relative to
``rtol * h`` and on the force relative to ``rtol * (|F| + F_scale)``. The
first step after the start (and after a turn or a table knot, where the drive
velocity jumps) is BDF1 with a small step; BDF2 follows.

Stop/turn conditions are located exactly: when a condition changes sign
over a step, the step is recomputed from the same history with the step size
found by the Illinois (regula falsi) method until the condition holds to
``1e-3 rtol``. A gap below ``numerics.contact_gap`` ends the run with status
"contact" (located exactly, like a stop condition); a step size that
collapses below ``1e-13 T*`` with status "instability" when attractive
surface forces pull the gap shut (a van der Waals jump-in faster than the
solver can follow) and "failure" otherwise; never a negative gap or NaN (an
iterate with a gap <= 0 or a non-finite value is rejected and the step
shortened). Global errors measured on the colloid-probe and SFA cases are
3-8 x ``rtol`` (local error control).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.linalg import get_lapack_funcs

# LAPACK LU (getrf) and solve (getrs) for float64, called directly: no input checks,
# no array-API wrapping (scipy.linalg.lu_solve costs ~100 us per call at N = 120)
_GETRF, _GETRS = get_lapack_funcs(("getrf", "getrs"), (np.empty((2, 2)),))

from .system import StepCoefficients

__all__ = ["Event", "Integrator", "StepEquations", "bdf_coefficients"]


def bdf_coefficients(dts, order):
    """``alpha0`` and history weights (for y_n, y_{n-1}) of BDF1/BDF2.

    ``dts`` = (current step, previous step). ``ydot = (alpha0 y_{n+1} - c1 y_n - c2 y_{n-1})/dt``.
    """
    if order == 1:
        return 1.0, 1.0, 0.0
    w = dts[0] / dts[1]
    return (1 + 2 * w) / (1 + w), 1 + w, -w * w / (1 + w)


def _extrapolate(ts, ys, t):
    """Polynomial extrapolation of values ys at times ts to t (Lagrange)."""
    m = len(ts)
    out = 0.0
    for i in range(m):
        li = 1.0
        for j in range(m):
            if j != i:
                li *= (t - ts[j]) / (ts[i] - ts[j])
        out = out + li * ys[i]
    return out


class Event:
    """A stop or turn condition ``g(state) = value(state) - target`` crossing zero."""

    def __init__(self, name, key, target, kind, scale):
        self.name, self.key, self.target, self.kind = name, key, float(target), kind
        self.scale = float(scale)
        self.ref = None  # sign of g when armed

    def value(self, st):
        k = self.key
        if k == "central_gap":
            v = st.h[0]
        elif k == "minimum_gap":
            v = st.h.min()
        elif k == "separation":
            v = st.D
        elif k == "force":
            v = st.F
        elif k == "time":
            v = st.t
        else:  # pragma: no cover
            raise KeyError(k)
        return float(v) - self.target

    def arm(self, st):
        g = self.value(st)
        self.ref = None if g == 0.0 else math.copysign(1.0, g)

    def reached(self, g):
        if self.ref is None:
            return False
        return g == 0.0 or math.copysign(1.0, g) != self.ref


class _Point:
    __slots__ = ("t", "w", "D", "q", "F", "st")

    def __init__(self, st):
        self.t, self.w, self.D, self.q, self.F, self.st = st.t, st.w, st.D, st.q, st.F, st


@runtime_checkable
class StepEquations(Protocol):
    """What the integrator needs from the discretised equations (:class:`.system.System`
    implements it; a test double or another discretisation may too).

    Attributes: sizes ``n`` (nodes) and ``nx`` (unknowns: n, + 1 with a spring),
    flags ``deformable`` and ``spring``, the unknowns' scales ``Ps`` [Pa] and ``Hs``
    [m], the surface-force pressure ``Pi_fn`` (None without surface forces) and the
    ``drive`` (``turn(t)`` after a turn condition). Methods: the scaled residual and
    state of one implicit step, its Jacobian, the conservation projection, the
    Kelvin-Voigt coefficients and the disjoining pressure with its slope.
    """

    n: int
    nx: int
    deformable: bool
    spring: bool
    Ps: float
    Hs: float
    Pi_fn: Callable | None
    drive: Any

    def residual(self, x: np.ndarray, co: StepCoefficients) -> tuple: ...

    def jacobian(self, st: Any, co: StepCoefficients) -> np.ndarray: ...

    def conserve(self, x: np.ndarray, st: Any, co: StepCoefficients) -> tuple: ...

    def kv_coefficients(self, alpha0: float, dt: float) -> tuple: ...

    def Pi_and_slope(self, h: np.ndarray) -> tuple: ...


class Integrator:
    """Integrate a :class:`StepEquations` system (:class:`~.system.System`) from rest.

    Parameters
    ----------
    system : StepEquations
    rtol : float
    max_steps : int
    F_scale : float
        Force scale [N] for the absolute part of the force error weight.
    on_step : callable(state, kind)
        Called with each accepted state (kind "step", "turn", "stop", ...).
    """

    def __init__(self, system: StepEquations, rtol, max_steps, F_scale, on_step):
        self.sys = system
        self.rtol = float(rtol)
        self.max_steps = int(max_steps)
        self.F_scale = float(F_scale)
        self.on_step = on_step
        self.steps = 0
        self.rejected = 0
        self.lu_decompositions = 0
        self.newton_iterations = 0
        self._lu = None
        self._lu_dt = None
        self._eta = 1.0  # convergence-rate factor theta/(1-theta), kept across steps
        self.newton_tol = 0.01
        self.max_dt = None  # optional cap on the step [s] (oscillating drives)
        # the accepted step sequence (for replays: the error estimate)
        self.times = []
        self.restarts = set()  # indices of self.times after which BDF restarted
        self.turn_time = None
        # floored: below ~1e-9 the scaled residual is at the round-off of the operator;
        # 0.1 rtol (was 1e-2 rtol): the same errors on the colloid-probe and SFA cases
        # (changes <= 3 % of the error at N = 121, rtol 1e-3 ... 1e-6), 15 % fewer iterations
        self.residual_tol = max(1e-1 * self.rtol, 1e-9)

    # -- Newton --------------------------------------------------------
    def _weights(self, x, h0):
        s = self.sys
        n = s.n
        wq = self.rtol * (np.abs(x[:n]).max() + 1e-6)
        w = np.full(s.nx, wq)
        if s.spring:
            w[n] = self.rtol * h0 / s.Hs
        return w

    def _newton(self, x0, co, h0):
        """Solve one step; returns (x, state) or (None, None).

        Converged when the estimated remaining change of the unknowns is below
        ``newton_tol`` (in units of the error weights; the rate factor
        theta/(1 - theta) is carried over from the previous iterations, so one
        iteration can suffice) and the scaled residual (the error of dh/dt
        relative to the velocity scale) is below ``residual_tol``
        (``0.1 rtol``); the converged step is then projected
        onto the exact volume and spring balances (:meth:`.System.conserve`),
        so both hold to round-off at every accepted step.
        """
        s = self.sys
        res0, st0 = s.residual(x0, co)
        if res0 is None:
            return None, None
        inv_wts = 1.0 / self._weights(x0, h0)
        for attempt in range(2):
            fresh = False
            x, res, st = x0, res0, st0
            if self._lu is None or attempt == 1 or abs(co.dt / self._lu_dt - 1) > 0.3:
                J = s.jacobian(st, co)
                lu, piv, info = _GETRF(J, overwrite_a=True)
                if info != 0:
                    self._lu = None
                    return None, None
                self._lu = (lu, piv)
                self.lu_decompositions += 1
                self._lu_dt = co.dt
                fresh = True
            prev = None
            dx_ok = False
            nrm = np.inf
            if fresh:
                self._eta = max(self._eta, 1e-16) ** 0.8
            for it in range(12):
                if dx_ok and (
                    np.abs(res).max() <= self.residual_tol or nrm < 1e-6 * self.newton_tol
                ):
                    return s.conserve(x, st, co)
                dx, info = _GETRS(self._lu[0], self._lu[1], res)
                dx = -dx
                self.newton_iterations += 1
                v = dx * inv_wts
                nrm = math.sqrt(float(v @ v) / v.size)
                if not math.isfinite(nrm):
                    break
                xn = x + dx
                rn, sn = s.residual(xn, co)
                if rn is None:
                    break
                x, res, st = xn, rn, sn
                if prev is not None:
                    rate = nrm / prev if prev > 0 else 0.0
                    if rate >= (0.9 if fresh else 0.3):
                        break
                    self._eta = rate / (1 - rate)
                    dx_ok = nrm * self._eta < self.newton_tol
                else:  # first iteration: the rate factor of the previous steps
                    dx_ok = nrm * self._eta < self.newton_tol
                prev = nrm
            if fresh:
                return None, None
        return None, None

    # -- main loop -----------------------------------------------------
    def run(self, x0, st0, dt0, events, breakpoints, t_end, contact_gap, min_dt, bound=None):
        """Integrate; returns (status, message, final_state, event).

        ``bound(state)``, when given, is called after each accepted step: a
        message ends the run with status "unreachable".
        """
        s = self.sys
        pts = [_Point(st0)]
        x = x0
        dt = dt0
        for ev in events:
            if ev.kind != "post_turn":
                ev.arm(st0)
        turned = False
        self.times = [st0.t]
        self.on_step(st0, "start")
        while True:
            if self.steps >= self.max_steps:
                return (
                    "max_steps",
                    f"the run stopped after numerics.max_steps = "
                    f"{self.max_steps} steps at t = {pts[-1].t:.6g} s",
                    pts[-1].st,
                    None,
                )
            t = pts[-1].t
            # breakpoints (table knots, time stop) are hit exactly
            nb = [b for b in breakpoints if b > t * (1 + 1e-12) + 1e-300]
            if t_end is not None:
                nb.append(t_end)
            landing = None
            if nb:
                tb = min(nb)
                if t + dt >= tb - 1e-9 * dt or t + 1.1 * dt > tb:
                    dt = tb - t
                    landing = tb
            x_new, st, order, err, co = self._attempt(pts, x, dt)
            if st is None or err > 1.0:
                self.rejected += 1
                if st is None:
                    dt *= 0.25
                else:
                    dt *= max(0.2, 0.9 * err ** (-1.0 / (order + 1)))
                if dt < min_dt:
                    return self._collapse(pts[-1].st, dt)
                continue
            # events
            hit = None
            for ev in events:
                if ev.kind == "post_turn" and not turned:
                    continue
                if ev.ref is None:
                    continue
                g = ev.value(st)
                if ev.reached(g):
                    g0 = ev.value(pts[-1].st)
                    tev = pts[-1].t + dt * (g0 / (g0 - g) if g0 != g else 1.0)
                    if hit is None or tev < hit[0]:
                        hit = (tev, ev)
            if hit is not None:
                ev = hit[1]
                x_new, st = self._locate(ev, pts, x, dt, x_new, st)
                if st is None:
                    return (
                        "failure",
                        f"could not locate the condition {ev.name} after t = {pts[-1].t:.6g} s",
                        pts[-1].st,
                        None,
                    )
            self.steps += 1
            pts.append(_Point(st))
            pts = pts[-3:]
            x = x_new
            self.times.append(st.t)
            if hit is not None:
                ev = hit[1]
                if ev.kind == "contact":
                    self.on_step(st, "contact")
                    return ("contact", None, st, ev)
                if ev.kind == "turn":
                    self.on_step(st, "turn")
                    s.drive.turn(st.t)
                    self.turn_time = st.t
                    self.restarts.add(len(self.times) - 1)
                    turned = True
                    for e in events:
                        if e.kind == "turn":
                            e.ref = None
                        elif e.kind == "post_turn":
                            e.arm(st)
                    pts = pts[-1:]
                    dt = max(dt * 1e-3, min_dt * 10)
                    continue
                self.on_step(st, "stop")
                return ("stop_condition", None, st, ev)
            self.on_step(st, "step")
            if bound is not None:
                why = bound(st)
                if why:
                    return ("unreachable", why, st, None)
            for e in events:  # arm conditions that started exactly at zero
                if e.ref is None and (
                    e.kind in ("stop", "contact") or (e.kind == "post_turn" and turned)
                ):
                    e.arm(st)
            if t_end is not None and st.t >= t_end * (1 - 1e-12):
                return ("finished", None, st, None)
            if landing is not None and landing != t_end:
                pts = pts[-1:]  # drive velocity may jump at a knot: restart BDF1
                self.restarts.add(len(self.times) - 1)
                dt = max(dt * 1e-3, min_dt * 10)
                continue
            # next step size: error control and a limit on the change of the gap
            fac = 4.0 if err == 0 else min(4.0, max(0.2, 0.9 * err ** (-1.0 / (order + 1))))
            if 1.0 <= fac < 1.2:
                fac = 1.0
            dt_new = dt * fac
            p_old = pts[-2].st
            for a, b in ((p_old.h[0], st.h[0]), (p_old.h.min(), st.h.min())):
                change = abs(b - a)
                if change > 0:
                    dt_new = min(dt_new, dt * 0.25 * min(a, b) / change)
            dt = max(dt_new, min_dt * 10)
            if self.max_dt is not None:
                dt = min(dt, self.max_dt)

    def replay(self, x0, st0, times, restarts=(), turn_time=None):
        """Integrate through the given times (no error control, no events).

        The BDF history restarts after the indices in ``restarts`` (as the run
        did), the drive turns at ``turn_time``. A step whose Newton iteration
        fails is split in two (at most twice). Returns the list of states at
        ``times`` or None when a step cannot be solved.
        """
        s = self.sys
        pts = [_Point(st0)]
        x = x0
        out = [st0]
        for i in range(1, len(times)):
            target = times[i]
            for _ in range(4):  # at most 3 sub-steps added
                dt = target - pts[-1].t
                xn, st, _, _ = self._solve_step(pts, x, dt)
                if st is None:
                    xh, sth, _, _ = self._solve_step(pts, x, 0.5 * dt)
                    if sth is None:
                        return None
                    pts.append(_Point(sth))
                    pts = pts[-3:]
                    x = xh
                    continue
                break
            else:
                return None
            self.steps += 1
            pts.append(_Point(st))
            pts = pts[-3:]
            x = xn
            out.append(st)
            if turn_time is not None and target == turn_time:
                s.drive.turn(target)
            if i in restarts:
                pts = pts[-1:]
        return out

    def _collapse(self, st, dt):
        s = self.sys
        hmin = float(st.h.min())
        attractive = False
        if s.Pi_fn is not None:
            _, dPi = s.Pi_and_slope(st.h)
            attractive = bool(dPi[np.argmin(st.h)] > 0)
        if attractive:
            what = (
                "a jump-in"
                if s.spring
                else "the wall is pulled in (the sphere follows the prescribed drive)"
            )
            return (
                "instability",
                f"the gap runs away at t = {st.t:.6g} s (minimum gap "
                f"{hmin:.4g} m): attractive surface forces pull the surfaces together "
                f"faster than the solver can follow (step size {dt:.3g} s); {what}",
                st,
                None,
            )
        return (
            "failure",
            f"the step size collapsed to {dt:.3g} s at t = {st.t:.6g} s "
            f"(minimum gap {hmin:.4g} m): the Newton iteration does not converge",
            st,
            None,
        )

    def _coefficients(self, pts, dt):
        s = self.sys
        npt = len(pts)
        order = 1 if npt < 3 else 2
        if order == 1:
            a0, c1, c2 = 1.0, 1.0, 0.0
        else:
            a0, c1, c2 = bdf_coefficients((dt, pts[-1].t - pts[-2].t), 2)
        hist_w = None
        if s.deformable:
            hist_w = c1 * pts[-1].w + (c2 * pts[-2].w if c2 else 0.0)
        hist_D = c1 * pts[-1].D + (c2 * pts[-2].D if c2 else 0.0)
        a, bw = s.kv_coefficients(a0, dt)
        co = StepCoefficients(pts[-1].t + dt, dt, a0, hist_w, hist_D, a, bw)
        return co, order

    def _solve_step(self, pts, x, dt):
        s = self.sys
        co, order = self._coefficients(pts, dt)
        ts = [p.t for p in pts]
        tn = co.t
        # predictor for the Newton start
        if len(pts) >= 2:
            q = _extrapolate(ts, [p.q for p in pts], tn)
            x0 = np.concatenate(
                [q / s.Ps, [_extrapolate(ts, [p.D for p in pts], tn) / s.Hs] if s.spring else []]
            )
        else:
            x0 = x.copy()
        xn, st = self._newton(x0, co, pts[-1].st.h[0])
        return xn, st, order, co

    def _attempt(self, pts, x, dt):
        xn, st, order, co = self._solve_step(pts, x, dt)
        if st is None:
            return None, None, order, np.inf, co
        err = self._error(pts, st, dt, order)
        return xn, st, order, err, co

    def _error(self, pts, st, dt, order):
        s = self.sys
        npt = len(pts)
        if npt < 2 or not (s.deformable or s.spring):
            return 0.0
        ts = [p.t for p in pts]
        tn = st.t
        if npt == 2:
            dtp = ts[-1] - ts[-2]
            fac = dt / (dt + dtp)
            use = pts[-2:]
        else:
            d1, d2 = ts[-1] - ts[-2], ts[-2] - ts[-3]
            fac = dt * (dt + d1) / ((2 * dt + d1) * (dt + d1 + d2))
            use = pts[-3:]
        tu = [p.t for p in use]
        eh = 0.0
        if s.deformable:
            eh = st.w - _extrapolate(tu, [p.w for p in use], tn)
        if s.spring:
            eh = eh + (st.D - _extrapolate(tu, [p.D for p in use], tn))
        eh = fac * np.abs(eh)
        e1 = float(np.max(eh / (self.rtol * st.h)))
        eF = fac * abs(st.F - _extrapolate(tu, [p.F for p in use], tn))
        e2 = eF / (self.rtol * (abs(st.F) + self.F_scale))
        return max(e1, e2)

    def _locate(self, ev, pts, x, dt, xb, stb):
        a, ga = 0.0, ev.value(pts[-1].st)
        b = dt
        gb = ev.value(stb)
        tol = 1e-3 * self.rtol * ev.scale
        side = 0
        best = (xb, stb)
        for _ in range(40):
            if abs(gb) <= tol and ev.reached(gb) or (b - a) <= 1e-13 * max(b, 1e-300):
                return best
            if ga == gb:
                c = 0.5 * (a + b)
            else:
                c = b - gb * (b - a) / (gb - ga)
            if not (a < c < b):
                c = 0.5 * (a + b)
            xc, stc, _, _ = self._solve_step(pts, x, c)
            if stc is None:
                return None, None
            gc = ev.value(stc)
            if ev.reached(gc):
                b, gb, best = c, gc, (xc, stc)
                if side == -1:
                    ga *= 0.5
                side = -1
            else:
                a, ga = c, gc
                if side == 1:
                    gb *= 0.5
                side = 1
            if abs(gc) <= tol and ev.reached(gc):
                return xc, stc
        return best
