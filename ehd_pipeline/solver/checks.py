r"""A-posteriori checks of a :class:`~ehd_pipeline.solver.result.SolveResult`.

:func:`conservation` recomputes, from the saved states alone (no solver
internals beyond the documented discretisation), what must hold at every
saved step:

- **finite and positive**: no NaN or infinity in any series or profile, the
  gap ``h > 0`` everywhere;
- **volume balance**: the discrete rate of the fluid volume
  :math:`\sum_i V_i h_i` (computed as :math:`\sum_i V_i (D + w_i)`, the part
  that changes; the BDF formula of the order the integrator used at that step,
  :attr:`SolveResult.step_orders <ehd_pipeline.solver.result.SolveResult>`, through
  the saved times; :mod:`.stepping`) equals the flow through ``r_max``
  (:meth:`.lubrication.Reynolds.fluxes` divided by ``12 mu``); the residual is
  relative to the largest outflow of the run. The finite-volume operator
  conserves exactly, so the residual measures how well the saved states satisfy
  the implicit equations (the Newton tolerance, ~0.1 rtol or better). The
  saved times carry round-off ``eps |t|``, which for the tiny steps of a
  jump-in (``dt ~ 1e-14 s`` at ``t ~ 0.1 s``) is a sizeable part of ``dt``:
  the part of the residual explained by the round-off of ``t`` and of the
  volume differences (``8 eps (|rate| |t|/dt + sum |c_k| U_k/dt)``,
  ``U = sum_i V_i (|D| + |w_i|)``) is not
  counted (:attr:`Conservation.volume_balance_raw` keeps the raw value);
- **spring**: ``F = k (D - Z)`` (only with a spring), relative to ``max |F|``,
  beyond the round-off ``16 eps k (|D| + |Z|)`` of the difference ``D - Z``;
- **force quadrature**: the saved ``F`` equals
  :math:`2\pi[\sum_j W_j p_j + \sum_j S_j \Pi_j + R h_N p_N + R W_\Pi(h_N)]`
  re-integrated from the saved ``p`` (and ``Pi``; hat weights ``W``, the
  smooth-function weights ``S`` of the grid for ``Pi``, the analytic tails),
  relative to ``max |F|``.

It needs the profiles (``numerics.save_profiles: true``, the default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .core import grid_for
from .lubrication import Reynolds
from .stepping import bdf_coefficients, bdf_weights

__all__ = ["Conservation", "conservation"]

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class Conservation:
    """Residuals of :func:`conservation` (dimensionless, relative; None = not applicable).

    Attributes
    ----------
    finite : bool
        All series and profiles finite.
    positive_gap : bool
        h > 0 at every node and saved time.
    volume_balance : float
        max over steps of |d/dt sum V h - outflow| / max |outflow|, beyond round-off.
    volume_balance_median : float
    volume_balance_raw : float
        The same including the round-off of the saved times.
    spring : float or None
        max |F - k (D - Z)| / max |F| (None without a spring).
    force_quadrature : float
        max |F - F(p)| / max |F|.
    steps : int
        Saved steps checked.
    """

    finite: bool
    positive_gap: bool
    volume_balance: float
    volume_balance_median: float
    volume_balance_raw: float
    spring: float | None
    force_quadrature: float
    steps: int

    def holds(self, volume_tol, spring_tol=1e-9, force_tol=1e-9) -> bool:
        """True when every applicable check is within its tolerance."""
        ok = self.finite and self.positive_gap and self.volume_balance <= volume_tol
        ok = ok and self.force_quadrature <= force_tol
        if self.spring is not None:
            ok = ok and self.spring <= spring_tol
        return bool(ok)


def _restarts(res, t):
    """Indices of saved states after which the integrator restarted with BDF1."""
    idx = {0}
    knots = []
    for kind, te in res.events:
        if kind == "turn":
            knots.append(te)
    dr = res.scene.drive
    if dr.kind == "table":
        knots.extend(dr.table_time[1:-1])
    for tk in knots:
        hit = np.flatnonzero(np.abs(t - tk) <= 1e-12 * max(abs(tk), 1e-300))
        if hit.size:
            idx.add(int(hit[0]))
    return sorted(idx)


def conservation(res) -> Conservation:
    """Check a result's conservation properties (see the module docstring).

    Raises
    ------
    ParameterError
        When the result holds no profiles (``save_profiles`` was false).
    """
    if "h" not in res.profiles or "p" not in res.profiles:
        raise ParameterError(
            "conservation checks need the saved profiles: run with numerics.save_profiles: true"
        )
    scene = res.scene
    g = grid_for(scene)
    if g.n != res.r.size or not np.allclose(g.r, res.r, rtol=1e-14, atol=0):
        raise ParameterError("the result's grid does not match grid_for(scene)")
    R = scene.probe.radius
    mu = scene.fluid.viscosity
    t = np.asarray(res.t)
    h = np.asarray(res.h)
    p = np.asarray(res.p)
    arrays = [np.asarray(a) for a in (*res.series.values(), *res.profiles.values())]
    finite = all(bool(np.all(np.isfinite(a))) for a in arrays)
    positive = bool(np.all(h > 0))
    F = np.asarray(res.F)
    Fmax = float(np.max(np.abs(F))) or 1.0
    # force re-integrated from the saved stress
    # hat weights for p, the smooth-function rule for Pi (grid.smooth_weights), tails
    rey = Reynolds(g, R, scene.fluid.slip_length, scene.fluid.slip)
    F_re = p @ g.weights + R * rey.tail_length(h[:, -1]) * p[:, -1]
    if scene.surface_forces is not None:
        Pi = np.asarray(res.Pi)
        smooth = getattr(g, "smooth_weights", None)
        F_re = F_re + Pi @ (g.weights if smooth is None else smooth)
        W = scene.surface_forces.energy_function()
        F_re = F_re + R * np.asarray(W(h[:, -1]), float)
    F_re = 2 * math.pi * F_re
    force_q = float(np.max(np.abs(F_re - F))) / Fmax
    spring = None
    if scene.spring is not None:
        k = scene.spring.stiffness
        D, Z = np.asarray(res.D), np.asarray(res.Z)
        excess = np.abs(F - k * (D - Z)) - 16 * _EPS * k * (np.abs(D) + np.abs(Z))
        spring = float(np.max(np.maximum(excess, 0.0))) / Fmax
    # volume balance with the integrator's BDF formula at each step
    # volume relative to the parabola, from D and w (h - r^2/2R would lose digits)
    D = np.asarray(res.D)
    w = np.asarray(res.w) if "w" in res.profiles else np.zeros_like(h)
    u = (D[:, None] + w) @ g.volumes
    u_abs = (np.abs(D)[:, None] + np.abs(w)) @ g.volumes
    outflow = np.array([rey.fluxes(h[n], p[n])[1] for n in range(t.size)]) / (12 * mu)
    orders = getattr(res, "step_orders", None)
    restarts = _restarts(res, t)
    err, raw = [], []
    for n in range(1, t.size):
        dt = t[n] - t[n - 1]
        if dt <= 0:
            continue
        if orders is not None:
            k = int(orders[n])
            a0, c = bdf_weights([t[n - j] for j in range(k + 1)])
        else:  # a result without orders: BDF1 twice after each restart, then BDF2
            m = n - max(i for i in restarts if i < n)
            k = 1 if m <= 2 else 2
            a0, c1, c2 = bdf_coefficients((dt, t[n - 1] - t[n - 2]), k)
            c = [c1, c2][:k]
        terms = a0 * u_abs[n] + sum(abs(c[j - 1]) * u_abs[n - j] for j in range(1, k + 1))
        rate = (a0 * u[n] - sum(c[j - 1] * u[n - j] for j in range(1, k + 1))) / dt
        roundoff = 8 * _EPS * (abs(rate) * abs(t[n]) / dt + terms / dt)
        raw.append(abs(rate - outflow[n]))
        err.append(max(raw[-1] - roundoff, 0.0))
    scale = float(np.max(np.abs(outflow))) if outflow.size else 0.0
    scale = scale if scale > 0 else 1.0
    err = np.asarray(err) / scale
    raw = np.asarray(raw) / scale
    vb = float(err.max()) if err.size else 0.0
    vbm = float(np.median(err)) if err.size else 0.0
    vbr = float(raw.max()) if raw.size else 0.0
    return Conservation(finite, positive, vb, vbm, vbr, spring, force_q, int(t.size))
