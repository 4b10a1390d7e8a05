r"""Implicit adaptive time integration: variable-step, variable-order BDF (1-4) with events.

The EHD system is a stiff index-1 DAE (the pressure is algebraic, the wall
deformation and, with a spring, the separation are differential; an elastic
wall relaxes on a time far shorter than the approach). Each step solves the
implicit equations of :mod:`.system` with a simplified Newton method whose
dense Jacobian and LU factors are reused across iterations and steps while
the iteration converges (rate < 0.5); they are recomputed when it does not or
when the step size has changed by more than 30 % since the factorisation.

Formulas (:func:`bdf_weights`): BDF of order ``k`` takes
:math:`\dot y_{n+1}` as the derivative at :math:`t_{n+1}` of the polynomial
through :math:`(t_{n+1-j}, y_{n+1-j})`, ``j = 0..k`` (variable steps);
``ydot = (alpha0 y_{n+1} - sum_j c_j y_{n+1-j}) / dt``. The local error of
order ``j`` is estimated by the difference between the solution and the
polynomial through the last ``j + 1`` points (Milne device), scaled by the
error constant for the actual steps,
:math:`E_j = |y - P_j(t_{n+1})| / (S_j (t_{n+1} - t_{n-j}))`,
:math:`S_j = \sum_{i<j} 1/(t_{n+1} - t_{n-i})`; it is measured on the gap ``h`` at
every node relative to ``rtol * h`` and on the force relative to
``rtol * (|F| + F_scale)``. The order starts at 1 (at the start, and after a
turn or a table knot, where the drive velocity jumps, with a small step) and
moves by one to the neighbour order ``k - 1`` or ``k + 1`` whose estimate allows the
larger next step (``k + 1`` only after ``k + 1`` steps at order ``k``), up to
:data:`MAX_ORDER`. Besides the error control, a step changes the central
and the minimum gap by at most :data:`GAP_CHANGE` (relative).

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
1-3 x ``rtol`` at rtol = 1e-4 and about 1e-4 at looser rtol, where the gap-change
limit sets the steps (reports/solver_accuracy.md).

Compiled loop: where the system has compiled kernels (no slip, no surface forces; see
:mod:`.system`), :meth:`Integrator.run` and :meth:`Integrator.replay` run the same algorithm
compiled (:mod:`._loop_nb`, numba): the same steps, counters and states to the last bit
(``tests/solver/test_loop_nb.py``). The code here is the reference and runs every other
scene, and all scenes with ``EHD_NO_COMPILED_LOOP=1`` (:data:`USE_COMPILED_LOOP`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.linalg import get_lapack_funcs

# LAPACK LU (getrf) and solve (getrs) for float64, called directly: no input checks,
# no array-API wrapping (scipy.linalg.lu_solve costs ~100 us per call at N = 120)
_GETRF, _GETRS = get_lapack_funcs(("getrf", "getrs"), (np.empty((2, 2)),))

from .system import StepCoefficients

__all__ = ["Event", "Integrator", "StepEquations", "bdf_coefficients", "bdf_weights"]

#: Highest BDF order (BDF4 is A(73 deg)-stable; BDF5, A(51 deg), took no fewer steps on the
#: colloid-probe and SFA cases).
MAX_ORDER = 4
#: Largest relative change of the central or minimum gap in one step. The final phase of an
#: approach (gap and force changing fastest) is limited by it at loose rtol: the time error
#: of the force at the stop was -6e-4 (0.25), -2.5e-4 (0.15), -8e-5 (0.1) on the
#: colloid-probe case at N = 61 for any rtol from 1e-2 to 1e-4 (BDF4).
GAP_CHANGE = 0.1
#: Run :meth:`Integrator.run` in the compiled loop (:mod:`._loop_nb`) where it covers the
#: scene (``EHD_NO_COMPILED_LOOP=1``, or False here, keeps the Python loop; the tests
#: compare both).
USE_COMPILED_LOOP = os.environ.get("EHD_NO_COMPILED_LOOP", "").strip() in ("", "0")
#: accepted states the compiled loop records before it returns them to ``on_step``
_RECORD_BATCH = 256


def bdf_coefficients(dts, order):
    """``alpha0`` and history weights (for y_n, y_{n-1}) of BDF1/BDF2.

    ``dts`` = (current step, previous step). ``ydot = (alpha0 y_{n+1} - c1 y_n - c2 y_{n-1})/dt``.
    (Any order: :func:`bdf_weights`.)
    """
    if order == 1:
        return 1.0, 1.0, 0.0
    w = dts[0] / dts[1]
    return (1 + 2 * w) / (1 + w), 1 + w, -w * w / (1 + w)


def bdf_weights(ts):
    """Variable-step BDF of order ``k = len(ts) - 1`` through the times
    ``ts = (t_{n+1}, t_n, ..., t_{n+1-k})``: ``(alpha0, c)`` with
    ``ydot_{n+1} = (alpha0 y_{n+1} - sum_j c_j y_{n+1-j}) / dt``, ``dt = t_{n+1} - t_n``,
    the derivative at ``t_{n+1}`` of the polynomial through the ``k + 1`` points."""
    t0 = ts[0]
    dt = t0 - ts[1]
    alpha0 = dt * sum(1.0 / (t0 - tm) for tm in ts[1:])
    c = []
    for j in range(1, len(ts)):
        num = 1.0
        den = 1.0
        for m in range(1, len(ts)):
            if m != j:
                num *= t0 - ts[m]
                den *= ts[j] - ts[m]
        den *= ts[j] - t0
        c.append(-dt * num / den)
    return alpha0, c


def _lagrange(ts, t):
    """Weights of the polynomial through values at times ``ts`` evaluated at ``t``."""
    m = len(ts)
    out = []
    for i in range(m):
        li = 1.0
        for j in range(m):
            if j != i:
                li *= (t - ts[j]) / (ts[i] - ts[j])
        out.append(li)
    return out


def _combine(weights, arrays):
    """sum_i weights_i arrays_i (arrays: numpy arrays or floats)."""
    out = weights[0] * arrays[0]
    for wi, ai in zip(weights[1:], arrays[1:]):
        out = out + wi * ai
    return out


def _record_state(buf, i, deformable):
    """The state in row ``i`` of the compiled loop's record buffers (copied)."""
    from .system import State

    bT, bD, bZ, bF, bQ, bH, bW = buf
    q = bQ[i].copy()
    w = bW[i].copy() if deformable else None
    return State(
        float(bT[i]), q, q, bH[i].copy(), w, float(bD[i]), float(bZ[i]), float(bF[i]), None
    )


def _record_buffers(m, n):
    """Record buffers of the compiled loop for ``m`` states of ``n`` nodes:
    (t, D, Z, F, q, h, w)."""
    return tuple(np.empty(m) for _ in range(4)) + tuple(np.zeros((m, n)) for _ in range(3))


def _extrapolate(ts, ys, t):
    """Polynomial extrapolation of values ys at times ts to t (Lagrange)."""
    return _combine(_lagrange(ts, t), ys)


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
    """An accepted state with what the step formulas use; ``e`` is the quantity whose local
    error is controlled: the deformation ``w`` plus, with a spring, the separation ``D``
    (a prescribed ``D`` has no error)."""

    __slots__ = ("t", "w", "D", "q", "F", "e", "st")

    def __init__(self, st, spring=True):
        self.t, self.w, self.D, self.q, self.F, self.st = st.t, st.w, st.D, st.q, st.F, st
        if st.w is None:
            self.e = st.D if spring else 0.0
        else:
            self.e = st.w + st.D if spring else st.w


@runtime_checkable
class StepEquations(Protocol):
    """What the integrator needs from the discretised equations (:class:`.system.System`
    implements it; a test double or another discretisation may too).

    Attributes: sizes ``n`` (nodes) and ``nx`` (unknowns: n, + 1 with a spring),
    flags ``deformable`` and ``spring``, the unknowns' scales ``Ps`` [Pa] and ``Hs``
    [m], the surface-force pressure ``Pi_fn`` (None without surface forces) and the
    ``drive`` (``turn(t)`` after a turn condition). Methods: the scaled residual and
    state of one implicit step, its Jacobian, the conservation projection, the
    Kelvin-Voigt coefficients and the disjoining pressure with its slope; optionally the
    compiled Newton iterations (``newton_nb``, returning None where not available), the
    compiled ``kernels`` module (None: numpy code) and the constants of the compiled loop
    (``loop_args``, None where it does not cover the system; the drive then needs
    ``loop_arrays()``).
    """

    n: int
    nx: int
    deformable: bool
    spring: bool
    Ps: float
    Hs: float
    Pi_fn: Callable | None
    drive: Any
    #: the compiled kernels (:mod:`._kernels_nb`) the system uses, or None (numpy code)
    kernels: Any
    #: cost counters of the residual and Jacobian (the compiled loop adds its own to them)
    rhs_evaluations: int
    jacobian_evaluations: int

    def residual(self, x: np.ndarray, co: StepCoefficients) -> tuple: ...

    def jacobian(self, st: Any, co: StepCoefficients) -> np.ndarray: ...

    def conserve(self, x: np.ndarray, st: Any, co: StepCoefficients) -> tuple: ...

    def kv_coefficients(self, alpha0: float, dt: float) -> tuple: ...

    def Pi_and_slope(self, h: np.ndarray) -> tuple: ...

    def newton_nb(self, x, res, co, lu, piv, inv_wts, eta, fresh, residual_tol, newton_tol):
        """Compiled Newton iterations of a step, or None (then :meth:`residual` is used)."""

    def residual_floor(self, co: StepCoefficients) -> float:
        """The round-off level of the scaled residual rows of a step (a Newton tolerance
        below it cannot be met)."""

    def loop_args(self) -> tuple | None:
        """The constants of the compiled loop (:func:`._loop_nb.run_loop`), or None (the
        Python loop runs)."""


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
        self.orders = []  # BDF order of each accepted step (0 for the start)
        self.max_order = MAX_ORDER
        # limit on the relative change of the central and minimum gap per step
        self.gap_change = GAP_CHANGE
        # floored: below ~1e-9 the scaled residual is at the round-off of the operator;
        # 0.1 rtol (was 1e-2 rtol): the same errors on the colloid-probe and SFA cases
        # (changes <= 3 % of the error at N = 121, rtol 1e-3 ... 1e-6), 15 % fewer iterations
        self.residual_tol = max(1e-1 * self.rtol, 1e-9)
        # compiled linear combinations (numba) when the system uses its compiled kernels
        self._nbk = getattr(system, "kernels", None)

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
        (``0.1 rtol``), or below the round-off of the residual rows where that is larger
        (:meth:`.System.residual_floor`: tiny steps at a tight rtol); the converged step is
        then projected onto the exact volume and spring balances
        (:meth:`.System.conserve`), so both hold to round-off at every accepted step.
        """
        s = self.sys
        res0, st0 = s.residual(x0, co)
        if res0 is None:
            return None, None
        inv_wts = 1.0 / self._weights(x0, h0)
        tol = max(self.residual_tol, s.residual_floor(co))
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
            nb = getattr(s, "newton_nb", None)
            out = None
            if nb is not None:
                out = nb(
                    x, res, co, *self._lu, inv_wts, self._eta, fresh, tol,
                    self.newton_tol,
                )  # fmt: skip
            if out is not None:  # the compiled iterations (same rules as below)
                conv, x, res, st_n, self._eta, iters = out
                self.newton_iterations += iters
                if conv:
                    return s.conserve(x, st_n, co)
                if fresh:
                    return None, None
                continue
            for it in range(12):
                if dx_ok and (np.abs(res).max() <= tol or nrm < 1e-6 * self.newton_tol):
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

        Where the compiled loop covers the system, the drive, the events and the bound
        (:meth:`_compiled_loop`), the same integration runs there (:mod:`._loop_nb`).
        """
        loop = self._compiled_loop(events, bound)
        if loop is not None:
            return self._run_compiled(loop, x0, st0, dt0, events, breakpoints, t_end, min_dt, bound)
        s = self.sys
        pts = [_Point(st0, self.sys.spring)]
        x = x0
        dt = dt0
        k = 1  # BDF order of the next step
        same = 0  # accepted steps since the order last changed
        for ev in events:
            if ev.kind != "post_turn":
                ev.arm(st0)
        turned = False
        self.times = [st0.t]
        self.orders = [0]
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
            k = min(k, len(pts))
            x_new, st, co = self._solve_step(pts, x, dt, k)
            # the estimate at order k and, in the same pass, at the neighbour orders (for
            # the choice of the next order, or of a lower one after a rejection)
            want = []
            if k > 2:
                want.append(k - 1)
            if same + 1 > k and k < self.max_order:
                want.append(k + 1)
            got = {}
            if st is not None:
                errs = self._errors(pts, st, [k] + want)
                err = errs[0]
                got = dict(zip(want, errs[1:]))
            else:
                err = np.inf
            if err is None:  # first step after a restart: no estimate yet
                err = 0.0
            if st is None or err > 1.0:
                self.rejected += 1
                if st is None:
                    dt *= 0.25
                else:
                    if k > 2:  # the lower order would have done better
                        e_low = got[k - 1]
                        if e_low < err:
                            k, same, err = k - 1, 0, e_low
                    dt *= max(0.2, 0.9 * err ** (-1.0 / (k + 1)))
                if dt < min_dt:
                    return self._collapse(pts[-1].st, dt)
                continue
            e_low, e_high = got.get(k - 1), got.get(k + 1)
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
                x_new, st = self._locate(ev, pts, x, dt, x_new, st, k)
                if st is None:
                    return (
                        "failure",
                        f"could not locate the condition {ev.name} after t = {pts[-1].t:.6g} s",
                        pts[-1].st,
                        None,
                    )
            self.steps += 1
            pts.append(_Point(st, s.spring))
            pts = pts[-(self.max_order + 2) :]
            x = x_new
            self.times.append(st.t)
            self.orders.append(k)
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
                    k, same = 1, 0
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
                k, same = 1, 0
                dt = max(dt * 1e-3, min_dt * 10)
                continue
            # next order and step size: the order (k - 1, k, k + 1) that allows the
            # largest step; k + 1 only after k + 1 steps at order k
            same += 1
            kn = k
            best = self._factor(err, k)
            if e_low is not None and self._factor(e_low, k - 1) > best:
                kn, best = k - 1, self._factor(e_low, k - 1)
            elif e_high is not None and self._factor(e_high, k + 1) > best:
                kn, best = k + 1, self._factor(e_high, k + 1)
            if kn != k:
                k, same = kn, 0
            fac = min(best, self._max_growth(k))
            if 1.0 <= fac < 1.2:
                fac = 1.0
            dt_new = dt * fac
            p_old = pts[-2].st
            for a, b in ((p_old.h[0], st.h[0]), (p_old.h.min(), st.h.min())):
                change = abs(b - a)
                if change > 0:
                    dt_new = min(dt_new, dt * self.gap_change * min(a, b) / change)
            dt = max(dt_new, min_dt * 10)
            if self.max_dt is not None:
                dt = min(dt, self.max_dt)

    def _compiled_loop(self, events, bound):
        """``(system constants, drive arrays)`` for :func:`._loop_nb.run_loop`, or None when
        the Python loop must run: :data:`USE_COMPILED_LOOP` off, numba or its LAPACK binding
        missing, a system the compiled kernels do not cover (slip, surface forces), a
        drive without ``loop_arrays``, a bound or event the loop does not know."""
        if not USE_COMPILED_LOOP:
            return None
        from . import _loop_nb

        if not _loop_nb.available():
            return None
        s = self.sys
        args = getattr(s, "loop_args", None)
        arrays = getattr(getattr(s, "drive", None), "loop_arrays", None)
        if args is None or arrays is None:
            return None
        if bound is not None and getattr(bound, "limits", None) is None:
            return None
        if any(ev.key not in _loop_nb.KEYS or ev.kind not in _loop_nb.KINDS for ev in events):
            return None
        P = args()
        drive = arrays()
        if P is None or drive is None:
            return None
        return P, drive

    def _loop_state(self, st0, min_dt, dt0, t_end):
        """The compiled loop's history (``st0`` as its one point), controls, integer state,
        counters (this integrator's and its system's so far) and LU arrays."""
        from . import _loop_nb as L

        s = self.sys
        n, nx = s.n, s.nx
        keep = self.max_order + 2
        hist = tuple(np.empty(keep) for _ in range(4)) + tuple(
            np.zeros((keep, n)) for _ in range(4)
        )
        hT, hD, hF, hZ, hQ, hW, hH, hE = hist
        hT[0], hD[0], hF[0], hZ[0] = st0.t, st0.D, st0.F, st0.Z
        hQ[0], hH[0] = st0.q, st0.h
        if s.deformable:
            hW[0] = st0.w
            hE[0] = _Point(st0, s.spring).e
        nan = math.nan
        ctl = np.full(len(L.CONTROLS), nan)
        ctl[L.C_RTOL] = self.rtol
        ctl[L.C_FSCALE] = self.F_scale
        ctl[L.C_RESTOL] = self.residual_tol
        ctl[L.C_NEWTOL] = self.newton_tol
        ctl[L.C_GAPCH] = self.gap_change
        ctl[L.C_MINDT] = min_dt
        ctl[L.C_MAXDT] = nan if self.max_dt is None else self.max_dt
        ctl[L.C_TEND] = nan if t_end is None else t_end
        ctl[L.C_DT] = dt0
        ctl[L.C_ETA] = self._eta
        ist = np.array([self.max_steps, self.max_order, 1, 0, 0, 1, 0, -1], dtype=np.int64)
        cnt = np.array(
            [
                self.steps,
                self.rejected,
                self.lu_decompositions,
                self.newton_iterations,
                s.rhs_evaluations,
                s.jacobian_evaluations,
            ],
            dtype=np.int64,
        )
        lu = np.empty((nx, nx), order="F")
        pv = np.empty(nx, dtype=np.int32)
        return hist, ctl, ist, cnt, lu, pv

    def _loop_counters(self, cnt, ctl, ist, lu, pv):
        """Take the compiled loop's counters, Newton rate factor and LU factors back."""
        from . import _loop_nb as L

        (self.steps, self.rejected, self.lu_decompositions, self.newton_iterations) = (
            int(v) for v in cnt[:4]
        )
        self.sys.rhs_evaluations, self.sys.jacobian_evaluations = int(cnt[4]), int(cnt[5])
        self._eta = float(ctl[L.C_ETA])
        self._lu = (lu, pv) if ist[L.I_LUVALID] else None
        self._lu_dt = float(ctl[L.C_LUDT])

    def _run_compiled(self, loop, x0, st0, dt0, events, breakpoints, t_end, min_dt, bound):
        """:meth:`run` by the compiled loop: the same steps, counters and states; the
        accepted states reach ``on_step`` in order, in batches."""
        from . import _loop_nb as L

        P, (drv, tk, zk) = loop
        s = self.sys
        for ev in events:
            if ev.kind != "post_turn":
                ev.arm(st0)
        self.times = [st0.t]
        self.orders = [0]
        self.on_step(st0, "start")
        hist, ctl, ist, cnt, lu, pv = self._loop_state(st0, min_dt, dt0, t_end)
        ev_arrays = (
            np.array([L.KEYS[ev.key] for ev in events], dtype=np.int64),
            np.array([ev.target for ev in events], dtype=float),
            np.array([L.KINDS[ev.kind] for ev in events], dtype=np.int64),
            np.array([ev.scale for ev in events], dtype=float),
        )
        eref = np.array([0.0 if ev.ref is None else ev.ref for ev in events], dtype=float)
        bnd = np.zeros(5)
        if bound is not None:
            bnd[0] = 1.0
            bnd[1:] = [float(v) for v in bound.limits]
        cap = int(min(_RECORD_BATCH, self.max_steps + 1))
        buf = _record_buffers(cap, s.n)
        bT, bD, bZ, bF, bQ, bH, bW = buf
        bord = np.empty(cap, dtype=np.int64)
        bkind = np.empty(cap, dtype=np.int64)
        brst = np.empty(cap, dtype=np.bool_)
        x = np.array(x0, dtype=float)
        bps = np.asarray(list(breakpoints), dtype=float)
        last = st0
        kinds = L.RECORD_KINDS
        batch = getattr(self.on_step, "batch", None)
        while True:
            code, nrec = L.run_loop(
                P, drv, tk, zk, hist, x, lu, pv, ctl, ist, cnt, ev_arrays, eref, bps, bnd, buf,
                bord, bkind, brst,
            )  # fmt: skip
            if nrec and batch is not None:  # on_step for the whole batch at once
                batch(bT[:nrec], bD[:nrec], bZ[:nrec], bF[:nrec], bQ[:nrec], bH[:nrec],
                      bW[:nrec] if s.deformable else None, [kinds[j] for j in bkind[:nrec]])  # fmt: skip
                first = len(self.times)
                self.times.extend(bT[:nrec].tolist())
                self.orders.extend(bord[:nrec].tolist())
                self.restarts.update((first + np.flatnonzero(brst[:nrec])).tolist())
                turns = np.flatnonzero(bkind[:nrec] == 1)
                if turns.size:
                    self.turn_time = float(bT[turns[-1]])
                last = _record_state(buf, nrec - 1, s.deformable)
            for i in range(nrec if batch is None else 0):
                st = _record_state(buf, i, s.deformable)
                self.times.append(st.t)
                self.orders.append(int(bord[i]))
                kind = kinds[bkind[i]]
                self.on_step(st, kind)
                if kind == "turn":
                    self.turn_time = st.t
                if brst[i]:
                    self.restarts.add(len(self.times) - 1)
                last = st
            if code != L.BUFFER_FULL:
                break
        self._loop_counters(cnt, ctl, ist, lu, pv)
        for ev, ref in zip(events, eref):
            ev.ref = None if ref == 0.0 else float(ref)
        if self.turn_time is not None:
            s.drive.turn(self.turn_time)
        ev = events[ist[L.I_EVENT]] if ist[L.I_EVENT] >= 0 else None
        if code == L.MAX_STEPS:
            return (
                "max_steps",
                f"the run stopped after numerics.max_steps = "
                f"{self.max_steps} steps at t = {last.t:.6g} s",
                last,
                None,
            )
        if code == L.COLLAPSE:
            return self._collapse(last, float(ctl[L.C_DT]))
        if code == L.LOCATE_FAILED:
            return (
                "failure",
                f"could not locate the condition {ev.name} after t = {last.t:.6g} s",
                last,
                None,
            )
        if code == L.CONTACT:
            return ("contact", None, last, ev)
        if code == L.STOP:
            return ("stop_condition", None, last, ev)
        if code == L.UNREACHABLE:
            return ("unreachable", bound(last), last, None)
        return ("finished", None, last, None)

    @staticmethod
    def _factor(err, k):
        """Step-size factor for an error estimate ``err`` (weighted norm) at order ``k``."""
        if err is None:
            return 0.0
        if err == 0:
            return 4.0
        return max(0.2, 0.9 * err ** (-1.0 / (k + 1)))

    @staticmethod
    def _max_growth(k):
        """Largest step-size growth per step at order ``k`` (variable-step BDF stays
        zero-stable under moderate step ratios: BDF2 up to ~2.4, BDF5 ~1.2 for ratios
        that persist; an occasional larger ratio is harmless)."""
        return (4.0, 2.0, 2.0, 1.6, 1.4)[k - 1]

    def replay(self, x0, st0, times, restarts=(), turn_time=None, orders=None):
        """Integrate through the given times (no error control, no events).

        The BDF history restarts after the indices in ``restarts`` (as the run
        did), the drive turns at ``turn_time``; step ``i`` (to ``times[i]``) uses
        the BDF order ``orders[i]`` or less while the history is shorter
        (default: BDF1 for two steps, then BDF2). A step whose Newton iteration fails is split in two (at most
        twice). Returns the list of states at ``times`` or None when a step
        cannot be solved. Runs in the compiled loop where it covers the system
        (:func:`._loop_nb.replay_loop`; the same states).
        """
        loop = self._compiled_loop((), None)
        if loop is not None:
            return self._replay_compiled(loop, x0, st0, times, restarts, turn_time, orders)
        s = self.sys
        pts = [_Point(st0, self.sys.spring)]
        x = x0
        out = [st0]
        keep = self.max_order + 2
        for i in range(1, len(times)):
            target = times[i]
            if orders is None:
                k = 1 if len(pts) < 3 else 2
            else:
                k = min(int(orders[i]), len(pts))
            for _ in range(4):  # at most 3 sub-steps added
                dt = target - pts[-1].t
                xn, st, _ = self._solve_step(pts, x, dt, min(k, len(pts)))
                if st is None:
                    xh, sth, _ = self._solve_step(pts, x, 0.5 * dt, 1)
                    if sth is None:
                        return None
                    pts.append(_Point(sth, s.spring))
                    pts = pts[-keep:]
                    x = xh
                    continue
                break
            else:
                return None
            self.steps += 1
            pts.append(_Point(st, s.spring))
            pts = pts[-keep:]
            x = xn
            out.append(st)
            if turn_time is not None and target == turn_time:
                s.drive.turn(target)
            if i in restarts:
                pts = pts[-1:]
        return out

    def _replay_compiled(self, loop, x0, st0, times, restarts, turn_time, orders):
        """:meth:`replay` by the compiled loop."""
        from . import _loop_nb as L

        P, (drv, tk, zk) = loop
        s = self.sys
        hist, ctl, ist, cnt, lu, pv = self._loop_state(st0, math.nan, 1e-4, None)
        times = np.asarray(times, dtype=float)
        m = times.size
        restart = np.zeros(m, dtype=np.bool_)
        for i in restarts:
            if 0 <= i < m:
                restart[i] = True
        ords = np.empty(0, dtype=np.int64) if orders is None else np.asarray(orders, np.int64)
        buf = _record_buffers(m, s.n)
        x = np.array(x0, dtype=float)
        done = L.replay_loop(
            P, drv, tk, zk, hist, x, lu, pv, ctl, ist, cnt, times, restart,
            math.nan if turn_time is None else float(turn_time), ords, buf,
        )  # fmt: skip
        self._loop_counters(cnt, ctl, ist, lu, pv)
        if done < m - 1:
            return None
        if turn_time is not None and turn_time in times[1:]:
            s.drive.turn(float(turn_time))
        return [st0] + [_record_state(buf, i, s.deformable) for i in range(1, m)]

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

    def _coefficients(self, pts, dt, k):
        """The step's BDF data at order ``k`` (``k <= len(pts)``)."""
        s = self.sys
        tn = pts[-1].t + dt
        if k == 1:
            a0, c = 1.0, (1.0,)
        else:
            a0, c = bdf_weights([tn] + [pts[-1 - j].t for j in range(k)])
        hist_w = None
        if s.deformable:
            ws = tuple(pts[-1 - j].w for j in range(k))
            if self._nbk is not None:
                hist_w = self._nbk.lincomb(*self._nbk.pad(c, ws))
            else:
                hist_w = _combine(c, ws)
        hist_D = float(sum(c[j] * pts[-1 - j].D for j in range(k)))
        a, bw = s.kv_coefficients(a0, dt)
        return StepCoefficients(tn, dt, a0, hist_w, hist_D, a, bw)

    def _solve_step(self, pts, x, dt, k):
        """One implicit step of order ``k``: (x, state, coefficients); state None on failure."""
        s = self.sys
        co = self._coefficients(pts, dt, k)
        tn = co.t
        # predictor for the Newton start: the polynomial through the last k + 1 points
        if len(pts) >= 2:
            use = pts[-(k + 1) :]
            wts = _lagrange([p.t for p in use], tn)
            if self._nbk is not None:
                q = self._nbk.lincomb(*self._nbk.pad(wts, [p.q for p in use]))
            else:
                q = _combine(wts, [p.q for p in use])
            if s.spring:
                x0 = np.empty(s.nx)
                x0[:-1] = q / s.Ps
                x0[-1] = _combine(wts, [p.D for p in use]) / s.Hs
            else:
                x0 = q / s.Ps
        else:
            x0 = x.copy()
        xn, st = self._newton(x0, co, pts[-1].st.h[0])
        return xn, st, co

    def _errors(self, pts, st, orders):
        """Weighted local-error estimates ``E_j`` for the orders ``j`` asked (a list like
        ``orders``; None where the history is too short; 1 = the tolerance).

        ``E_j`` is the local error of BDF-j from the difference between the solution and
        the polynomial through the last ``j + 1`` points (Milne device), scaled by the
        error constant for the actual steps: ``(y - P_j) / (S_j (t_{n+1} - t_{n-j}))``,
        ``S_j = sum_{i<j} 1/(t_{n+1} - t_{n-i})``; measured on the deformation (plus the
        separation with a spring) at every node relative to ``rtol h`` and on the force
        relative to ``rtol (|F| + F_scale)``. Without history (the first step) or without
        a differential unknown (rigid wall, prescribed drive) the estimate is 0.
        """
        s = self.sys
        npt = len(pts)
        if npt < 2 or not (s.deformable or s.spring):
            return [0.0 for _ in orders]
        tn = st.t
        if s.deformable:
            e_new = st.w + st.D if s.spring else st.w
        else:
            e_new = st.D
        inv_h = 1.0 / (self.rtol * st.h)
        inv_F = 1.0 / (self.rtol * (abs(st.F) + self.F_scale))
        ts = [p.t for p in pts]
        out = []
        for j in orders:
            if j < 1 or j + 1 > npt:
                out.append(None)
                continue
            use = pts[-(j + 1) :]
            wts = _lagrange(ts[-(j + 1) :], tn)
            S = sum(1.0 / (tn - ts[-1 - i]) for i in range(j))
            fac = 1.0 / (S * (tn - ts[-1 - j]))
            if self._nbk is not None and s.deformable:
                wp, ep = self._nbk.pad(wts, [p.e for p in use])
                e1 = fac * self._nbk.milne_max(e_new, wp, ep, inv_h)
            else:
                eh = e_new - _combine(wts, [p.e for p in use])
                eh *= inv_h
                e1 = fac * max(float(eh.max()), -float(eh.min()))
            e2 = fac * abs(st.F - _combine(wts, [p.F for p in use])) * inv_F
            out.append(max(e1, e2))
        return out

    def _locate(self, ev, pts, x, dt, xb, stb, k):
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
            xc, stc, _ = self._solve_step(pts, x, c, k)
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
