r"""The discrete EHD system: unknowns, residual and Jacobian of one implicit step.

Unknowns of a step (Newton variables): the total normal stress on the wall
:math:`q_i = p_i + \Pi(h_i)` at the ``N`` nodes (hydrodynamic pressure plus
disjoining pressure; :math:`q = p` without surface forces), and, with a
spring, the separation ``D``. The wall deformation is explicit in them:

.. math:: w = a\,c\,G q + b\,w_{hist},\qquad c = (1-\nu^2)/E,

where ``G`` is the elastic influence matrix of the wall model
(:mod:`.kernels`), ``a = 1, b = 0`` for an elastic wall, and for a
Kelvin-Voigt wall (:math:`\tau\dot w + w = cGq`) discretised with the BDF
formula :math:`\dot w = (\alpha_0 w - w_{hist})/\Delta t`:
:math:`a = 1/(1 + \tau\alpha_0/\Delta t)`, :math:`b = a\,\tau/\Delta t`. Then
:math:`h = D + r^2/2R + w` and :math:`p = q - \Pi(h)`.

Equations (residuals):

- Reynolds, one per node (finite volumes, :mod:`.lubrication`):
  :math:`V_i(\dot D + \dot w_i) - (L(h)p)_i/12\mu = 0`, with :math:`\dot D`
  the BDF formula of ``D`` (the drive ``Z(t)`` for a prescribed motion);
- spring (only with a spring): :math:`D - Z(t) - F/k = 0`,
  :math:`F = 2\pi\left[\sum_j W_j p_j + \sum_j W^s_j \Pi_j + R\,\lambda(h_N) p_N + R\,W_\Pi(h_N)\right]`
  (hat-function weights ``W`` for the pressure, smooth-function weights
  ``W^s`` for the disjoining pressure, plus the analytic tails beyond
  ``r_max`` of the rigid far-field pressure and of the disjoining pressure,
  :math:`W_\Pi` the interaction energy per area; :math:`\lambda = h_N` without slip,
  the slip-aware tail length of :meth:`.lubrication.Reynolds.far_field` with it).

The separation rate is the BDF formula of ``D`` also for a prescribed motion
(exact for the piecewise-linear drives, and the same formula the volume check
applies to the saved states).

Conservation: summed over the nodes the Reynolds rows are the discrete fluid
volume balance (the inner fluxes telescope); after Newton convergence each
step is projected onto that balance and onto the spring relation
(:meth:`System.conserve`), so both hold to round-off, not just to the Newton
tolerance.

The disjoining pressure deforms the wall (it is part of the normal stress
``q``) but drives no flow (the flux follows :math:`\partial_r p`).

Residual rows are scaled by :math:`V_i H_*/T_*` and :math:`H_*`, unknowns by
:math:`P_*` and :math:`H_*` (gap scale ``H*``, time scale ``T* = H*/V*``,
pressure scale :math:`P_* = 12\mu R V_*/H_*^2`), for conditioning.

Compiled kernels: for scenes without slip and without surface forces the residual, the
Jacobian, the Newton iterations and the projection run as numba kernels
(:mod:`._kernels_nb`, ``System.kernels``; the same operations, equal to round-off); this
numpy code is the reference and runs for every other scene, without numba, or with
``EHD_NO_NUMBA=1``.
"""

from __future__ import annotations

import math

import numpy as np

from .lubrication import Reynolds, tridiag_matvec

__all__ = ["System", "StepCoefficients", "State", "roundoff_floor"]

_EMPTY = np.empty(0)
_EPS = float(np.finfo(float).eps)  # 2.2e-16


def roundoff_floor(hist_D, dt, rate_scale):
    """Round-off level of the scaled Reynolds rows of a step: ``4 eps |hist_D| / dt`` times
    the rows' rate scale ``T*/H*`` (the BDF rate of the separation, ``(alpha0 D -
    hist_D)/dt``, takes the difference of two numbers of size ``|hist_D|/dt``; at a tight
    rtol with a tiny step near the start, where D is large and dt small, it dominates:
    measured on the colloid probe at N = 50, rtol 1e-8, the residual stalled at 0.15-1 x
    this level and the step size collapsed). Plain arithmetic: the compiled loop
    (:mod:`._loop_nb`) compiles this same function."""
    return 4.0 * _EPS * abs(hist_D) / dt * rate_scale


def disjoining_slope(Pi_fn, h, eps=1e-5):
    """``dPi/dh`` [Pa/m] of a disjoining pressure ``Pi_fn(h)`` by a central difference
    with relative step ``eps`` (shared by the time stepping and the oscillatory response)."""
    return np.asarray((Pi_fn(h * (1 + eps)) - Pi_fn(h * (1 - eps))) / (2 * eps * h), float)


class StepCoefficients:
    """BDF data of one step: ``ydot = (alpha0 y - hist)/dt`` for w and D."""

    __slots__ = ("t", "dt", "alpha0", "hist_w", "hist_D", "a", "bw", "cache", "nb_args")

    def __init__(self, t, dt, alpha0, hist_w, hist_D, a, bw):
        self.t, self.dt, self.alpha0 = t, dt, alpha0
        self.hist_w, self.hist_D, self.a, self.bw = hist_w, hist_D, a, bw
        self.cache = None  # per-step constants of the residual (System.residual)
        self.nb_args = None  # the same for the compiled kernel


class State:
    """Fields at one time: q, p, h, w (or None), D, F and the drive Z."""

    __slots__ = ("t", "q", "p", "h", "w", "D", "Z", "F", "Pi")

    def __init__(self, t, q, p, h, w, D, Z, F, Pi):
        self.t, self.q, self.p, self.h, self.w = t, q, p, h, w
        self.D, self.Z, self.F, self.Pi = D, Z, F, Pi


class System:
    """The discretised equations of a scene on a grid.

    Parameters
    ----------
    scene : Scene
    grid : Grid
    G : ndarray (N, N) or None
        Influence matrix (w = (1-nu^2)/E G q), None for a rigid wall.
    drive : Drive function object with ``position(t)`` and ``velocity(t)`` [m, m/s].
    scales : (H*, V*) gap [m] and velocity [m/s] scales.
    """

    def __init__(self, scene, grid, G, drive, scales):
        self.scene = scene
        self.grid = grid
        self.n = grid.n
        self.R = scene.probe.radius
        self.mu = scene.fluid.viscosity
        self.rey = Reynolds(grid, self.R, scene.fluid.slip_length, scene.fluid.slip)
        self.r2R = grid.r**2 / (2.0 * self.R)
        self.V = np.asarray(grid.volumes)
        self.Wq = np.asarray(grid.weights)
        self.dW = np.asarray(grid.smooth_weights) - self.Wq  # smooth minus hat weights
        self.deformable = scene.wall.deformable
        self.c = scene.wall.compliance
        self.tau = scene.wall.retardation_time if scene.wall.viscoelastic else 0.0
        self.cG = None if G is None else self.c * np.asarray(G)
        # d(sum_i V_i w_i)/dq (per unit a) and dh/dq_N, for the volume projection
        self.VcG = None if G is None else self.V @ self.cG
        self.cG_lastcol = None if G is None else np.ascontiguousarray(self.cG[:, -1])
        self.Vsum = float(self.V.sum())
        self.beta = float(grid.r[-1]) ** 2 / self.R  # outer flux -beta gamma(h_N) p_N
        self.spring = scene.spring is not None
        self.k = scene.spring.stiffness if self.spring else None
        sf = scene.surface_forces
        self.Pi_fn = sf.pressure_function() if sf is not None else None
        self.W_fn = sf.energy_function() if sf is not None else None
        self.drive = drive
        H, Vs = scales
        self.Hs = float(H)
        self.Vs = float(Vs)
        self.Ts = self.Hs / self.Vs
        self.Ps = 12.0 * self.mu * self.R * self.Vs / self.Hs**2
        self.nx = self.n + (1 if self.spring else 0)
        self.row_scale = np.concatenate(
            [1.0 / (self.V * self.Hs / self.Ts), [1.0 / self.Hs] if self.spring else []]
        )
        self.x_scale = np.concatenate([np.full(self.n, self.Ps), [self.Hs] if self.spring else []])
        self.rhs_evaluations = 0
        self.jacobian_evaluations = 0
        # fused residual: the Reynolds rows scaled are rate * T*/H* - L(h) p * cL
        self._rate_scale = self.Ts / self.Hs
        self._cL = self.row_scale[: self.n] / (12.0 * self.mu)
        self._T = self.rey.T
        self._face_shift = self.rey.face_shift
        self._face_shift2 = 2.0 * self.rey.face_shift
        self._T8 = self._T / 8.0  # (2 h_face)^3 / 8 = h_face^3
        # flat indices of the three diagonals of the q-q block of the Jacobian
        d = np.arange(self.n) * (self.nx + 1)
        self._jd, self._ju, self._jl = d, d[:-1] + 1, d[1:] - 1
        # compiled residual and Jacobian (numba, :mod:`._kernels_nb`) where they cover the
        # scene exactly: no slip, no surface forces; the numpy code below otherwise
        self.kernels = None
        if self.rey.b == 0.0 and self.Pi_fn is None:
            from . import _kernels_nb

            if _kernels_nb.available():
                self.kernels = _kernels_nb
                self._nb_cG = self.cG if self.cG is not None else np.empty((0, 0))
                self._nb_k = float(self.k) if self.spring else 1.0
                # the system's part of the compiled residual's arguments (the step's follow)
                self._nb_const = (
                    self.n,
                    self.spring,
                    self.deformable,
                    self.Ps,
                    self.Hs,
                    self._nb_cG,
                    self.r2R,
                    self._face_shift2,
                    self._T8,
                    self.beta,
                    self._cL,
                    self.Wq,
                    self.R,
                    self._rate_scale,
                    self._nb_k,
                )

    def loop_args(self):
        """The constants of the compiled integrator loop (:func:`._loop_nb.run_loop`), or
        None when its kernels do not cover the scene (slip, surface forces, no numba)."""
        if self.kernels is None:
            return None
        return self._nb_const + (
            float(self.tau),
            12.0 * self.mu,
            np.ascontiguousarray(self.row_scale[: self.n]),
            self._T,
            self._face_shift,
            self.V,
            self.Vsum,
            0.0 if self.VcG is None else float(self.VcG[-1]),
            _EMPTY if self.cG_lastcol is None else self.cG_lastcol,
        )

    # -- helpers -------------------------------------------------------
    def residual_floor(self, co):
        """Round-off level of the scaled Reynolds rows of a step (:func:`roundoff_floor`);
        the Newton tolerance of the step is the larger of this and ``0.1 rtol``."""
        return roundoff_floor(co.hist_D, co.dt, self._rate_scale)

    def kv_coefficients(self, alpha0, dt):
        """(a, b) of ``w = a cG q + b w_hist`` for this step."""
        if self.tau > 0.0:
            a = 1.0 / (1.0 + self.tau * alpha0 / dt)
            return a, a * self.tau / dt
        return 1.0, 0.0

    def Pi_and_slope(self, h):
        Pi = self.Pi_fn(h)
        return np.asarray(Pi, float), disjoining_slope(self.Pi_fn, h)

    def force(self, q, h, p, Pi=None):
        """F [N] from the total stress q (quadrature + analytic tails).

        ``2 pi [W_hat . p + W_smooth . Pi + R lambda(h_N) p_N + R W_Pi(h_N)]``: hat
        weights for the hydrodynamic pressure, the smooth-function rule for the
        disjoining pressure (see :class:`~.grid.Grid`).
        """
        R = self.R
        F = float(self.Wq @ q) + R * self.rey.far_field_scalar(h[-1])[2] * float(p[-1])
        if Pi is not None:
            F += self.dW @ Pi + R * float(self.W_fn(h[-1]))
        return 2.0 * math.pi * F

    # -- state from unknowns -------------------------------------------
    def state(self, x, co):
        """The fields for scaled unknowns ``x``; None if a gap is <= 0 or not finite."""
        n = self.n
        q = x[:n] * self.Ps
        Z = self.drive.position(co.t)
        D = x[n] * self.Hs if self.spring else Z
        if self.deformable:
            w = co.a * (self.cG @ q)
            if co.bw != 0.0:
                w = w + co.bw * co.hist_w
            h = D + self.r2R + w
        else:
            w = None
            h = D + self.r2R
        if not np.all(np.isfinite(h)) or h.min() <= 0.0:
            return None
        if self.Pi_fn is not None:
            Pi = np.asarray(self.Pi_fn(h), float)
            p = q - Pi
        else:
            Pi = None
            p = q
        F = self.force(q, h, p, Pi)
        return State(co.t, q, p, h, w, D, Z, F, Pi)

    def residual(self, x, co):
        """Scaled residual and the state, or (None, None) for an impossible iterate.

        State and residual in one pass (the fields of :meth:`state`, then the
        Reynolds rows ``(Ddot + wdot) T*/H* - L(h) p / (12 mu V_i) T*/H*`` and the
        spring row), with the far field evaluated on floats.
        """
        self.rhs_evaluations += 1
        n = self.n
        c = co.cache
        if c is None:  # per step: the drive position and the history part of the rates
            rs = self._rate_scale
            hw = None
            if self.deformable:
                hw = co.hist_w * (rs / co.dt)
                if co.bw != 0.0:
                    hw0 = co.bw * co.hist_w
                else:
                    hw0 = None
            else:
                hw0 = None
            c = co.cache = (self.drive.position(co.t), hw, hw0, co.alpha0 / co.dt * rs)
        Z, hw, hw0, wrate = c
        if self.kernels is not None:
            return self._residual_nb(x, co, Z, hw, hw0, wrate)
        q = x[:n] * self.Ps
        D = float(x[n]) * self.Hs if self.spring else Z
        if self.deformable:
            w = self.cG @ q
            if co.a != 1.0:
                w *= co.a
            if hw0 is not None:
                w += hw0
            h = self.r2R + D
            h += w
        else:
            w = None
            h = self.r2R + D
        if not (h.min() > 0.0):  # also NaN; an infinite gap makes the residual non-finite
            return None, None
        if self.Pi_fn is not None:
            Pi = np.asarray(self.Pi_fn(h), float)
            p = q - Pi
        else:
            Pi = None
            p = q
        rey = self.rey
        hN, pN = float(h[-1]), float(p[-1])
        gam, _, lam, _ = rey.far_field_scalar(hN)
        F = float(self.Wq @ q) + self.R * lam * pN
        if Pi is not None:
            F += float(self.dW @ Pi) + self.R * float(self.W_fn(hN))
        F *= 2.0 * math.pi
        # Reynolds operator L(h) p (flux differences); hf2 = twice the face gap
        hf2 = h[1:] + h[:-1]
        hf2 -= self._face_shift2
        if rey.b != 0.0:
            hf2 *= 0.5
            Kf = rey.mobility(hf2)[0]
            flux = p[1:] - p[:-1]
            flux *= Kf
            flux *= self._T
        else:
            flux = hf2 * hf2
            flux *= hf2
            flux *= p[1:] - p[:-1]
            flux *= self._T8
        L = np.empty(n)
        L[0] = flux[0]
        np.subtract(flux[1:], flux[:-1], out=L[1:-1])
        L[-1] = -self.beta * gam * pN - flux[-1]
        L *= self._cL
        Ddot = (co.alpha0 * D - co.hist_D) / co.dt
        res = np.empty(self.nx)
        rn = res[:n]
        if self.deformable:
            np.multiply(w, wrate, out=rn)
            rn -= hw
            rn += Ddot * self._rate_scale
        else:
            rn.fill(Ddot * self._rate_scale)
        rn -= L
        if self.spring:
            res[n] = (D - Z - F / self.k) / self.Hs
        if not math.isfinite(float(res.sum())):
            return None, None
        return res, State(co.t, q, p, h, w, D, Z, F, Pi)

    def _nb_args(self, co, Z, hw, hw0, wrate):
        """The arguments after ``x`` of :func:`._kernels_nb.residual_noslip` for a step."""
        return self._nb_const + (
            float(Z),
            float(co.a),
            _EMPTY if hw0 is None else hw0,
            float(wrate),
            _EMPTY if hw is None else hw,
            float(co.alpha0),
            float(co.hist_D),
            float(co.dt),
        )

    def _residual_nb(self, x, co, Z, hw, hw0, wrate):
        """:meth:`residual` by the compiled kernel (no slip, no surface forces)."""
        if co.nb_args is None:
            co.nb_args = self._nb_args(co, Z, hw, hw0, wrate)
        ok, res, q, h, w, D, F = self.kernels.residual_noslip(x, *co.nb_args)
        if not ok:
            return None, None
        return res, State(co.t, q, q, h, w if self.deformable else None, D, Z, F, None)

    def newton_nb(self, x, res, co, lu, piv, inv_wts, eta, fresh, residual_tol, newton_tol):
        """The simplified Newton iterations of one step by the compiled kernel
        (:func:`._kernels_nb.newton_noslip`), or None when the kernel does not cover the
        scene (then the integrator iterates with :meth:`residual`).

        Returns ``(converged, x, state, eta, iterations)``; ``state`` is None when no
        iterate was feasible.
        """
        if self.kernels is None:
            return None
        c = co.cache
        if co.nb_args is None:
            co.nb_args = self._nb_args(co, *c)
        out = self.kernels.newton_noslip(
            x, res, lu, piv, inv_wts, float(eta), fresh, residual_tol, newton_tol, co.nb_args
        )
        conv, x, res, q, h, w, D, F, eta, iters, nres, have = out
        self.rhs_evaluations += nres
        st = None
        if have:
            Z = c[0]
            st = State(co.t, q, q, h, w if self.deformable else None, D, Z, F, None)
        return conv, x, res, st, eta, iters

    def balances(self, st, co):
        r"""Unscaled global balances of a state: volume ``S`` and spring ``P``.

        :math:`S = \sum_i V_i(\dot D + \dot w_i) - \Phi_{out}/12\mu` is the sum of
        the unscaled Reynolds rows (the inner fluxes telescope away), i.e. the
        discrete fluid volume balance; :math:`P = D - Z - F/k` (None without a
        spring). Also returns the magnitude of the terms of ``S`` (its round-off scale).
        """
        Ddot = (co.alpha0 * st.D - co.hist_D) / co.dt
        vol = self.Vsum * Ddot
        mag = abs(vol)
        if self.deformable:
            dv = float(self.V @ (co.alpha0 * st.w - co.hist_w)) / co.dt
            vol += dv
            mag += abs(dv)
        hN = float(st.h[-1])
        gam = self.rey.far_field_scalar(hN)[0]
        out = -self.beta * gam * float(st.p[-1]) / (12.0 * self.mu)
        S = vol - out
        mag += abs(out)
        P = (st.D - st.Z - st.F / self.k) if self.spring else None
        return S, P, mag

    def conserve(self, x, st, co, max_iter=1):
        r"""Project a converged step onto the exact volume (and spring) balance.

        The Newton iteration stops at a tolerance, so the summed Reynolds
        residual (the discrete volume balance :meth:`balances`) and the spring
        residual are small but not zero. This correction moves the outer stress
        ``q_N`` (which sets the outflow through ``r_max``) and, with a spring,
        ``D`` so that both global balances hold: a linearised 1x1 (prescribed
        motion) or 2x2 (spring) solve with analytic derivatives and O(N)
        updates (no matrix product). The change is of the size of the Newton
        error (it leaves a local residual of that size at the outer node) and
        what remains of the balances is quadratic in it: round-off after one
        iteration (``max_iter``; measured: volume balance 1e-13 of the terms of
        the BDF rate, spring relation 1e-15 relative, instead of 0.1 rtol).

        Returns the corrected ``(x, state)`` (the inputs when a correction is
        impossible).
        """
        n = self.n
        mu12 = 12.0 * self.mu
        if self.kernels is not None and max_iter == 1:
            ok, xn, q, h, w, D, F = self.kernels.conserve_noslip(
                x,
                st.q,
                st.h,
                _EMPTY if st.w is None else st.w,
                float(st.D),
                float(st.Z),
                float(st.F),
                n,
                self.spring,
                self.deformable,
                float(co.a),
                float(co.alpha0),
                _EMPTY if co.hist_w is None else co.hist_w,
                float(co.hist_D),
                float(co.dt),
                self.Vsum,
                self.V,
                0.0 if self.VcG is None else float(self.VcG[-1]),
                _EMPTY if self.cG_lastcol is None else self.cG_lastcol,
                self.beta,
                mu12,
                self.R,
                self.Wq,
                self._nb_k,
                self.Ps,
                self.Hs,
            )
            if not ok:
                return x, st
            w = w if self.deformable else None
            return xn, State(st.t, q, q, h, w, D, st.Z, F, None)
        for _ in range(max_iter):
            S, P, _ = self.balances(st, co)
            hN, pN = float(st.h[-1]), float(st.p[-1])
            gam, dgam, lam, dlam = self.rey.far_field_scalar(hN)
            dPhi_dh = -self.beta * pN * dgam
            dPhi_dp = -self.beta * gam
            if self.deformable:
                dh_dq = co.a * self.cG_lastcol  # dh/dq_N
                dhN_q = float(dh_dq[-1])
                dvol_q = (co.alpha0 / co.dt) * co.a * float(self.VcG[-1])
            else:
                dh_dq, dhN_q, dvol_q = None, 0.0, 0.0
            if self.Pi_fn is not None:
                _, dPi = self.Pi_and_slope(st.h)
                dPiN = float(dPi[-1])
            else:
                dPi, dPiN = None, 0.0
            # derivatives w.r.t. q_N (..._q) and D (..._D)
            dpN_q = 1.0 - dPiN * dhN_q
            S_q = dvol_q - (dPhi_dh * dhN_q + dPhi_dp * dpN_q) / mu12
            if P is None:
                if S_q == 0.0 or not math.isfinite(S_q):
                    break
                dqN, dD = -S / S_q, 0.0
            else:
                R = self.R
                dpN_D = -dPiN
                S_D = (co.alpha0 / co.dt) * self.Vsum - (dPhi_dh + dPhi_dp * dpN_D) / mu12
                F_q = self.Wq[-1] + R * (pN * dlam * dhN_q + lam * dpN_q)
                F_D = R * (pN * dlam + lam * dpN_D)
                if dPi is not None:  # smooth-weight disjoining term and its tail
                    if dh_dq is not None:
                        F_q += float(self.dW @ (dPi * dh_dq))
                    F_D += float(self.dW @ dPi)
                    PiN = float(st.Pi[-1])
                    F_q -= R * PiN * dhN_q
                    F_D -= R * PiN
                c2pk = 2.0 * math.pi / self.k
                a11, a12 = S_q, S_D
                a21, a22 = -c2pk * F_q, 1.0 - c2pk * F_D
                det = a11 * a22 - a12 * a21
                if det == 0.0 or not math.isfinite(det):
                    break
                dqN = (-S * a22 + P * a12) / det
                dD = (-P * a11 + S * a21) / det
            stn = self.shifted_state(st, co, dqN, dD, dh_dq)
            if stn is None:
                break
            x = x.copy()
            x[n - 1] += dqN / self.Ps
            if self.spring:
                x[n] += dD / self.Hs
            st = stn
        return x, st

    def shifted_state(self, st, co, dqN, dD, dh_dq):
        """The state with ``q_N += dqN`` and ``D += dD`` in O(N) (None if a gap <= 0)."""
        q = st.q.copy()
        q[-1] += dqN
        D = st.D + dD
        h = st.h + dD if dD != 0.0 else st.h
        w = st.w
        if dh_dq is not None and dqN != 0.0:
            h = h + dh_dq * dqN
            w = w + dh_dq * dqN
        if not np.isfinite(h[-1]) or h.min() <= 0.0:
            return None
        if self.Pi_fn is not None:
            Pi = np.asarray(self.Pi_fn(h), float)
            p = q - Pi
        else:
            Pi = None
            p = q
        F = self.force(q, h, p, Pi)
        return State(st.t, q, p, h, w, D, st.Z, F, Pi)

    def jacobian(self, st, co):
        """Scaled dense Jacobian d(res)/d(x) at a state.

        Assembled in place in the scaled form (rows by ``row_scale``, columns by
        ``x_scale``): the elastic block ``(alpha0/dt V + M/12mu) a cG`` with the
        tridiagonal ``M`` applied as three row-scaled copies of ``cG`` (no N x N
        temporaries beyond two), the Reynolds tridiagonal added on the diagonals.
        """
        self.jacobian_evaluations += 1
        n, nx = self.n, self.nx
        if self.kernels is not None:
            return self.kernels.jacobian_noslip(
                st.h,
                st.p,
                n,
                self.spring,
                self.deformable,
                self._nb_cG,
                float(co.a),
                self.Ps,
                self.Hs,
                12.0 * self.mu,
                self.row_scale[:n],
                self._rate_scale,
                float(co.alpha0),
                float(co.dt),
                self._T,
                self._face_shift,
                self.beta,
                self.V,
                self.Wq,
                self.R,
                self._nb_k,
            )
        mu12 = 12.0 * self.mu
        Ps = self.Ps
        rs = self.row_scale[:n]
        Lp, Lh = self.rey.jacobians(st.h, st.p)
        if self.Pi_fn is not None:
            _, dPi = self.Pi_and_slope(st.h)
            lo, di, up = Lp
            # M = Lp diag(Pi') - Lh
            M = (lo * dPi[:-1] - Lh[0], di * dPi - Lh[1], up * dPi[1:] - Lh[2])
        else:
            dPi = None
            M = (-Lh[0], -Lh[1], -Lh[2])
        J = np.empty((nx, nx))
        Jqq = J[:n, :n]
        if self.deformable:
            cG = self.cG
            a = co.a
            f = (a * Ps / mu12) * rs  # row factors of M a cG
            diag = M[1] * f
            diag += (co.alpha0 / co.dt) * a * Ps * self._rate_scale  # V rs = T*/H*
            np.multiply(cG, diag[:, None], out=Jqq)
            Jqq[:-1] += (M[2] * f[:-1])[:, None] * cG[1:]
            Jqq[1:] += (M[0] * f[1:])[:, None] * cG[:-1]
        else:
            Jqq.fill(0.0)
        Jf = J.reshape(-1)
        c = Ps / mu12
        Jf[self._jd] -= Lp[1] * rs * c
        Jf[self._ju] -= Lp[2] * rs[:-1] * c
        Jf[self._jl] -= Lp[0] * rs[1:] * c
        if self.spring:
            ones = np.ones(n)
            J[:n, n] = (self.V * co.alpha0 / co.dt + tridiag_matvec(*M, ones) / mu12) * rs * self.Hs
            R = self.R
            hm, pm = st.h[-1], st.p[-1]
            Pim = 0.0 if st.Pi is None else st.Pi[-1]
            dPim = 0.0 if dPi is None else dPi[-1]
            _, _, lam, dlam = self.rey.far_field_scalar(hm)
            dF_dhm = 2 * math.pi * R * (pm * dlam - lam * dPim - Pim)
            # dF/dh_j of the smooth-weight disjoining term
            dF_dh = 2 * math.pi * self.dW * dPi if dPi is not None else None
            dFdq = 2 * math.pi * self.Wq.copy()
            dFdq[-1] += 2 * math.pi * R * lam
            dFdD = dF_dhm
            if dF_dh is not None:
                dFdD += dF_dh.sum()
            if self.deformable:
                dFdq += (dF_dhm * co.a) * self.cG[-1]
                if dF_dh is not None:
                    dFdq += co.a * (dF_dh @ self.cG)
            J[n, :n] = -dFdq / self.k * (Ps / self.Hs)
            J[n, n] = 1.0 - dFdD / self.k
        return J
