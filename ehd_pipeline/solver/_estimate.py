r"""A-posteriori error estimate of a solve: grid part and time part.

After a successful run the solver integrates the same scene twice more on a
*coarse grid* (every other node of the sinh grid: the mapping variable's
spacing ``ds`` doubled, so the coarse nodes are a subset of the fine ones
when ``N - 1`` is even; at least 25 nodes, see :func:`coarse_points`) and *with the accepted step sequence of the
run replayed* (no error control, the same BDF1 restarts at the start, the turn
and the table knots):

- replay A: coarse grid, the run's own steps;
- replay B: coarse grid, every step of the run split in two (``dt`` halved).

The scheme is second order in ``ds`` and in ``dt`` (BDF2), so with
:math:`\rho = (N-1)/(N_c-1) \approx 2` (Richardson):

.. math:: e_{grid} = \frac{Q_A - Q_N}{\rho^2 - 1}\ \text{(sign: computed - exact)},\qquad
          e_{time} = \frac{4}{3}(Q_A - Q_B),

for ``Q`` the force and the central deformation at the end of the run. The
time error is measured on the coarse grid (it depends little on the grid
once the grid resolves the pressure). Halving rather than doubling the
steps: at loose tolerances the run's steps are outside the asymptotic range
(measured on the SFA case at rtol = 1e-3: errors -3.0e-3, -1.8e-3, -0.6e-3 for
2 dt, dt, dt/2, ratios 1.6 and 3.0), and the halved pair is closer to it. Since the replays run at the same
times, the grid part also contains the shift of the stop condition (a stop
at a central gap is met by the coarse run at a slightly different time):
each replay's final value is moved along its last step to where its own
stop quantity equals the target (linear in the last step), so ``Q`` is
compared at the same *condition*, as the true error is defined.

A rigid wall with a prescribed drive has no time error (its pressure is
quasi-static and ``D(t)`` exact), so replay B is skipped there. Estimates are
not made for unsuccessful runs (contact, instability, ...).
"""

from __future__ import annotations

import itertools
import math

from .result import ErrorEstimate

__all__ = ["coarse_points", "estimate_error", "richardson_factor"]


def coarse_points(n):
    """The coarse grid size for ``n`` nodes: ``(n - 1) // 2 + 1`` (nested), but at least
    ``min(n - 4, 25)``: below ~25 nodes the error is not yet second order (measured on a
    rigid wall: order 1.35 between N = 17 and 25, 1.9 from N = 41 up), so a coarser
    grid's difference would mislead."""
    n = int(n)
    return max((n - 1) // 2 + 1, min(n - 4, 25))


def _halved(times, restarts, orders=None):
    """The times with every step split in two (restart indices mapped along; each half
    step keeps the order of its step)."""
    out = [times[0]]
    for t0, t1 in itertools.pairwise(times):
        out.extend((t0 + 0.5 * (t1 - t0), t1))
    ords = None
    if orders is not None:
        ords = [orders[0]]
        for k in orders[1:]:
            ords.extend((k, k))
    return out, {2 * i for i in restarts}, ords


def richardson_factor(orders):
    """``e / (Q_A - Q_B)`` for a global time error ``e`` when every step is halved: a step
    of order ``k`` contributes a global error that halving divides by ``2^k``; with the
    local errors equidistributed (the step control) the factor is
    ``1 / mean(1 - 2^-k)`` (4/3 for BDF2 throughout)."""
    ks = [k for k in orders[1:] if k > 0] or [2]
    return len(ks) / sum(1.0 - 2.0 ** (-k) for k in ks)


def _at_condition(states, key, target):
    """(F, w0) at the end of a replay moved along its last step to where the stop
    quantity ``key`` equals ``target`` (None: no correction)."""
    a, b = states[-2], states[-1]
    F, w0 = float(b.F), (float(b.w[0]) if b.w is not None else None)
    if key is None or len(states) < 2:
        return F, w0

    def g(st):
        return {
            "central_gap": float(st.h[0]),
            "minimum_gap": float(st.h.min()),
            "separation": float(st.D),
            "force": float(st.F),
        }[key]

    ga, gb = g(a), g(b)
    if ga == gb:
        return F, w0
    s = (target - gb) / (gb - ga)  # fraction of the last step beyond b
    F = F + s * (F - float(a.F))
    if w0 is not None:
        w0 = w0 + s * (w0 - float(a.w[0]))
    return F, w0


def estimate_error(
    make_replay,
    times,
    restarts,
    turn_time,
    final,
    stop_key,
    stop_target,
    n,
    n_coarse,
    time_part,
    orders=None,
):
    """Estimate the grid and time errors of a run's final force and central deformation.

    Parameters
    ----------
    make_replay : callable(n_coarse) -> (integrator, x0, st0)
        Builds the coarse-grid system (fresh drive), its start state and an
        integrator with a ``replay`` method.
    times, restarts, turn_time
        The run's accepted times [s], the indices after which the BDF history
        restarted, and the turn time [s] (or None).
    final : (F, w0)
        The run's final force [N] and central deformation [m] (w0 None: rigid).
    stop_key, stop_target
        The stop quantity reached (None for a time stop or the end of a table).
    n, n_coarse : int
        Grid sizes of the run and of the coarse replays.
    time_part : bool
        False when the scene has no time error (rigid wall, prescribed drive).
    orders : sequence of int, optional
        The BDF order of each of the run's steps (``orders[0]`` for the start); the
        replays use the same orders. Default: BDF2 (BDF1 after each restart).

    Returns
    -------
    ErrorEstimate or None (a replay's Newton iteration failed: no estimate).
    """
    integ, x0, st0 = make_replay(n_coarse)
    states = integ.replay(x0, st0, times, restarts, turn_time, orders)
    if states is None:
        return None
    FA, wA = _at_condition(states, stop_key, stop_target)
    F, w0 = final
    rho2 = ((n - 1) / (n_coarse - 1)) ** 2
    eF_grid = (FA - F) / (rho2 - 1.0)
    ew_grid = (wA - w0) / (rho2 - 1.0) if w0 is not None else None
    eF_time, ew_time = 0.0, (0.0 if w0 is not None else None)
    if time_part and len(times) > 2:
        tB, rB, oB = _halved(times, restarts, orders)
        integ, x0, st0 = make_replay(n_coarse)
        statesB = integ.replay(x0, st0, tB, rB, turn_time, oB)
        if statesB is None:
            return None
        FB, wB = _at_condition(statesB, stop_key, stop_target)
        fac = richardson_factor(orders) if orders is not None else 4.0 / 3.0
        eF_time = (FA - FB) * fac
        if w0 is not None:
            ew_time = (wA - wB) * fac
    if not all(math.isfinite(v) for v in (eF_grid, eF_time)):
        return None
    return ErrorEstimate(
        force=eF_grid + eF_time,
        force_grid=eF_grid,
        force_time=eF_time,
        central_deformation=None if w0 is None else ew_grid + ew_time,
        central_deformation_grid=ew_grid,
        central_deformation_time=ew_time,
        final_force=F,
        final_central_deformation=w0,
        coarse_grid_points=int(n_coarse),
        replayed_steps=(len(times) - 1) * (3 if time_part and len(times) > 2 else 1),
    )
