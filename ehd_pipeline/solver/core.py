r"""``solve(scene) -> SolveResult``: the reference EHD solver.

Conventions (SI units)
----------------------
- ``D(t)`` distance between the sphere apex and the *undeformed* wall;
  gap :math:`h(r,t) = D + r^2/2R + w(r,t)`, ``w > 0`` when the wall is pushed
  away from the sphere.
- Force ``F`` on the sphere, positive = repulsive:
  :math:`F = 2\pi\int_0^\infty (p + \Pi(h))\,r\,dr`.
- Reynolds: :math:`\partial_t h = \frac{1}{12\mu r}\partial_r(r\,m(h)h^3\partial_r p)`,
  ``p -> 0`` far away (matched to the rigid far field, see :mod:`.grid`).
- Spring: ``D = Z(t) + F/k`` with ``Z`` the drive; without a spring ``D = Z``.
- The wall deforms under the total normal stress ``p + Pi`` (elastic:
  :math:`w = \frac{1-\nu^2}{E} G(p+\Pi)`; Kelvin-Voigt:
  :math:`w + \tau\dot w = \frac{1-\nu^2}{E}G(p+\Pi)`), the flow follows
  :math:`\partial_r p` only.
- Start: at rest, ``p = 0``, ``w = 0``, ``D = Z(0)``; with surface forces
  the rest state is the static equilibrium ``p = 0``, ``w = cG Pi``,
  ``D = Z(0) + F/k``.

The elastic influence matrix ``G`` depends only on the grid (and, for a
layer, on thickness and Poisson ratio), which depends only on R, the gaps
the drive spans and ``numerics``: a fit over E, tau, velocity or viscosity
reuses one matrix (kept in a small cache, :func:`influence_cache_info`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import OrderedDict
from types import MappingProxyType

import numpy as np

from ..errors import SceneError, SolverError
from .grid import expected_gaps, make_grid
from .result import Counters, SolveResult
from .scene import MAX_GRID_POINTS, load_scene
from .stepping import Event, Integrator
from .system import StepCoefficients, System

__all__ = ["solve", "influence_matrix", "influence_cache_info", "clear_influence_cache", "grid_for"]


class _Drive:
    """Z(t) and dZ/dt for a scene's drive (velocity drive with optional turn or constant
    acceleration, or table)."""

    def __init__(self, drive):
        self.d = drive
        self.t_turn = None
        self.z_turn = None
        if drive.kind == "table":
            self.tk = np.asarray(drive.table_time)
            self.zk = np.asarray(drive.table_position)
            self.slopes = np.diff(self.zk) / np.diff(self.tk)

    def turn(self, t):
        self.z_turn = self._base_position(t)
        self.t_turn = t

    def position(self, t):
        osc = self.d.oscillation
        z = self._base_position(t)
        if osc is not None:
            z += osc.amplitude * math.sin(2.0 * math.pi * osc.frequency * t)
        return z

    def velocity(self, t):
        osc = self.d.oscillation
        v = self._base_velocity(t)
        if osc is not None:
            w = 2.0 * math.pi * osc.frequency
            v += osc.amplitude * w * math.cos(w * t)
        return v

    def _base_position(self, t):
        d = self.d
        if d.kind == "table":
            return float(np.interp(t, self.tk, self.zk))
        if self.t_turn is not None and t > self.t_turn:
            return self.z_turn + d.retract_velocity * (t - self.t_turn)
        if d.acceleration is not None:
            return d.start_separation - (d.velocity + 0.5 * d.acceleration * t) * t
        return d.start_separation - d.velocity * t

    def _base_velocity(self, t):
        d = self.d
        if d.kind == "table":
            i = int(np.searchsorted(self.tk, t, side="left")) - 1
            i = min(max(i, 0), self.slopes.size - 1)
            return float(self.slopes[i])
        if self.t_turn is not None and t > self.t_turn:
            return d.retract_velocity
        if d.acceleration is not None:
            return -(d.velocity + d.acceleration * t)
        return -d.velocity

    def loop_arrays(self):
        """``(drv, tk, zk)`` of the compiled loop's drive (:func:`._loop_nb._position`)."""
        d = self.d
        nan = math.nan
        osc = d.oscillation
        amp, freq = (0.0, 0.0) if osc is None else (float(osc.amplitude), float(osc.frequency))
        if d.kind == "table":
            drv = np.array([1.0, 0.0, 0.0, nan, 0.0, nan, 0.0, amp, freq])
            return drv, np.asarray(self.tk, float), np.asarray(self.zk, float)
        drv = np.array(
            [
                0.0,
                float(d.start_separation),
                float(d.velocity),
                nan if d.acceleration is None else float(d.acceleration),
                0.0 if d.retract_velocity is None else float(d.retract_velocity),
                nan if self.t_turn is None else float(self.t_turn),
                0.0 if self.z_turn is None else float(self.z_turn),
                amp,
                freq,
            ]
        )
        return drv, np.zeros(1), np.zeros(1)

    @property
    def speed_scale(self):
        d = self.d
        if d.kind == "table":
            v = float(np.max(np.abs(self.slopes)))
            if v == 0 and d.oscillation is None:
                v = d.start_separation / float(self.tk[-1])
        else:
            v = abs(d.velocity)
        if d.oscillation is not None:
            v = max(v, 2.0 * math.pi * d.oscillation.frequency * d.oscillation.amplitude)
        return v


# -- influence matrices (cached) -------------------------------------------

_CACHE: "OrderedDict[tuple, np.ndarray]" = OrderedDict()
_CACHE_SIZE = 16
_CACHE_STATS = {"hits": 0, "misses": 0}


def _build_influence(wall, r):
    from . import kernels

    if wall.model == "half_space":
        return kernels.half_space_influence(r)
    if wall.model == "layer":
        return kernels.layer_influence(r, wall.thickness, wall.poisson_ratio)
    raise SolverError(f"no influence matrix for wall model {wall.model!r}")  # pragma: no cover


def influence_matrix(wall, grid):
    """The (read-only) influence matrix G of a wall on a grid, from the cache.

    ``w = (1 - nu^2)/E * G @ q``. None for a rigid wall.
    """
    if not wall.deformable:
        return None
    key = (
        grid.key,
        wall.model,
        wall.thickness,
        wall.poisson_ratio if wall.model == "layer" else None,
    )
    G = _CACHE.get(key)
    if G is not None:
        _CACHE.move_to_end(key)
        _CACHE_STATS["hits"] += 1
        return G
    _CACHE_STATS["misses"] += 1
    G = np.array(_build_influence(wall, grid.r), dtype=float)
    if G.shape != (grid.n, grid.n) or not np.all(np.isfinite(G)):
        raise SolverError(
            f"the {wall.model} influence matrix has shape {G.shape} or "
            f"non-finite entries (expected {(grid.n, grid.n)})"
        )
    G.setflags(write=False)
    _CACHE[key] = G
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return G


def influence_cache_info() -> dict:
    """{"hits", "misses", "size"} of the influence-matrix cache."""
    return {**_CACHE_STATS, "size": len(_CACHE)}


def clear_influence_cache():
    """Empty the influence-matrix cache (and reset its counters)."""
    _CACHE.clear()
    _CACHE_STATS.update(hits=0, misses=0)


def grid_for(scene):
    """The grid :func:`solve` uses for a scene."""
    scene = load_scene(scene)
    fine, start = expected_gaps(scene)
    return make_grid(
        scene.probe.radius, fine, start, scene.numerics.grid_points, scene.numerics.r_max
    )


# -- solve --------------------------------------------------------------------


def _events(scene, F_scale):
    dr = scene.drive
    evs = []
    t_end = None
    if dr.turn is not None:
        for k, v in dr.turn.named().items():
            evs.append(
                Event(f"turn.{k}", k, v, "turn", abs(v) if k != "force" else max(abs(v), F_scale))
            )
    if dr.stop is not None:
        for k, v in dr.stop.named().items():
            if k == "time":
                t_end = v
                continue
            kind = "post_turn" if dr.turn is not None else "stop"
            evs.append(
                Event(f"stop.{k}", k, v, kind, abs(v) if k != "force" else max(abs(v), F_scale))
            )
    evs.append(
        Event(
            "contact",
            "minimum_gap",
            scene.numerics.contact_gap,
            "contact",
            scene.numerics.contact_gap,
        )
    )
    return evs, t_end


_BLAS = {}


def _one_blas_thread():
    """A context limiting BLAS to one thread (small dense LUs are 5-15x faster so
    on a shared machine than with OpenBLAS's threads); a no-op without threadpoolctl."""
    import contextlib

    try:
        if "ctl" not in _BLAS:
            from threadpoolctl import ThreadpoolController

            _BLAS["ctl"] = ThreadpoolController()
        return _BLAS["ctl"].limit(limits=1, user_api="blas")
    except Exception:  # pragma: no cover - threadpoolctl missing or unusable
        return contextlib.nullcontext()


def solve(scene, *, save_profiles=None, error_estimate=None) -> SolveResult:
    """Run a scene.

    Parameters
    ----------
    scene : Scene, mapping or path
        The scene (validated here if it is a mapping or a YAML path).
    save_profiles : bool, optional
        Override ``numerics.save_profiles`` (False in fit loops saves memory).
    error_estimate : bool, optional
        Override ``numerics.error_estimate`` (False inside a fit loop saves the
        replays, about 1-2 x the cost of the run; estimate the best fit only).

    Returns
    -------
    SolveResult
        Never raises for a physical outcome (contact, instability, ...): the
        status and message say what happened. Raises SceneError for an
        invalid scene. With ``numerics.target_error`` the solver chooses
        ``grid_points`` and ``rtol`` from its error estimate (up to 4 runs;
        the result is the last run's, its message says what was chosen).
    """
    t_start = time.perf_counter()
    scene = load_scene(scene)
    estimate = scene.numerics.error_estimate if error_estimate is None else bool(error_estimate)
    with _one_blas_thread():
        if scene.numerics.target_error is not None:
            return _solve_to_target(scene, save_profiles, t_start)
        return _solve(scene, save_profiles, t_start, estimate)


#: Time error per unit rtol is roughly proportional to rtol^TIME_ORDER (measured on the
#: colloid-probe and SFA cases, reports/solver_accuracy.md).
_TIME_ORDER = 0.7


def _solve_to_target(scene, save_profiles, t_start):
    """Meet ``numerics.target_error`` (relative force error, |grid| + |time| parts of the
    estimate, so no reliance on their cancellation) by choosing N and rtol: a first
    guess, then each part that exceeds half the target is scaled down to 0.4 x target
    (grid error ~ 1/N^2, time error ~ rtol^0.7); at most 4 runs."""
    target = scene.numerics.target_error
    # first guess (grid error ~2e-4 at N = 120 on the validation cases, time error
    # ~3-8 rtol); numerics.grid_points and rtol are ignored
    n = int(min(max(math.ceil(120 * math.sqrt(2e-4 / (0.4 * target))), 25), _MAX_N))
    n = n + (n - 1) % 2
    rtol = min(max(target / 10.0, 1e-8), 1e-2)
    history = []
    res = None
    for _ in range(4):
        sc = scene.replace(**{"numerics.grid_points": int(n), "numerics.rtol": float(rtol)})
        res = _solve(sc, save_profiles, time.perf_counter(), True, target)
        est = res.error_estimate
        if not res.success or est is None or est.final_force == 0:
            break
        eg = abs(est.force_grid / est.final_force)
        et = abs(est.force_time / est.final_force)
        history.append(f"N = {n}, rtol = {rtol:.3g}: grid {eg:.2g}, time {et:.2g}")
        if eg + et <= target:
            break
        if eg > 0.5 * target:
            n = math.ceil(n * math.sqrt(eg / (0.4 * target)))
            n = min(n + (n - 1) % 2, _MAX_N)  # N - 1 even: the coarse grid is nested
        if et > 0.5 * target:
            rtol = max(rtol * (0.4 * target / et) ** (1.0 / _TIME_ORDER), 1e-8)
    est = res.error_estimate
    met = (
        res.success
        and est is not None
        and est.final_force != 0
        and abs(est.force_grid / est.final_force) + abs(est.force_time / est.final_force) <= target
    )
    note = (
        f"numerics.target_error = {target:g} {'met' if met else 'NOT met'} after "
        f"{len(history)} run(s) ({'; '.join(history)})"
    )
    if not met and res.success:
        note = "warning: " + note
    return dataclasses.replace(
        res, message=f"{res.message}; {note}", wall_time=time.perf_counter() - t_start
    )


#: Largest odd grid the target_error search uses (the scene's maximum, minus one if even).
_MAX_N = MAX_GRID_POINTS - 1 + MAX_GRID_POINTS % 2


def _resolution_warning(scene, grid, fine_gap):
    """Say so when a thin, nearly incompressible layer is under-resolved by the grid.

    Such a layer responds to the pressure on the scale of its thickness H
    (w ~ -(H^3/3G) lap p): where the node spacing in the loaded region
    (r < 3 sqrt(2 R h_min)) is many times H, w0 comes out too large (measured
    on an SFA scene, H = 100 nm: +25 % at a spacing of 48 H, about 1 % at 17 H;
    reports/stability.md); above 20 H the result says so. The force is barely
    affected while w << h. Returns the warning text or "".
    """
    wall = scene.wall
    if wall.model != "layer" or wall.poisson_ratio is None or wall.poisson_ratio < 0.45:
        return ""
    loaded = 3.0 * math.sqrt(2.0 * scene.probe.radius * fine_gap)
    r = np.asarray(grid.r)
    inside = r <= loaded
    if inside.sum() < 2:
        return ""
    spacing = float(np.max(np.diff(r[: int(inside.sum()) + 1])))
    if spacing <= 20.0 * wall.thickness:
        return ""
    return (
        f"the grid spacing in the loaded region ({spacing:.3g} m) is "
        f"{spacing / wall.thickness:.0f} x the layer thickness {wall.thickness:.3g} m: the "
        f"response of this nearly incompressible layer (nu = {wall.poisson_ratio:g}) is "
        "under-resolved and w0 may be too large; raise numerics.grid_points (the force "
        "is less affected while w << h)"
    )


def _solve(scene, save_profiles, t_start, estimate_errors=True, warn_level=None):
    num = scene.numerics
    save = num.save_profiles if save_profiles is None else bool(save_profiles)
    grid = grid_for(scene)
    G = influence_matrix(scene.wall, grid)
    drive = _Drive(scene.drive)
    fine, start = expected_gaps(scene)
    Vs = drive.speed_scale
    system = System(scene, grid, G, drive, (fine, Vs))
    R, mu = scene.probe.radius, scene.fluid.viscosity
    F_scale = 6 * math.pi * mu * R**2 * Vs / start
    events, t_stop = _events(scene, F_scale)
    breakpoints = []
    t_end = t_stop
    if scene.drive.kind == "table":
        breakpoints = [float(t) for t in scene.drive.table_time[1:-1]]
        t_tab = float(scene.drive.table_time[-1])
        t_end = t_tab if t_end is None else min(t_end, t_tab)

    rec = {k: [] for k in ("t", "D", "Z", "F", "h0", "w0", "hmin", "r_hmin", "p_min")}
    prof = {k: [] for k in ("h", "p", "w", "Pi")}
    marks = []

    def record_batch(t, D, Z, F, q, h, w, kinds, p=None, Pi=None):
        """Record accepted states: arrays with one row per state (``p`` the hydrodynamic
        pressure, default ``q``: no surface forces; ``w``, ``Pi`` None where the scene has
        none). The rows are copied: the compiled loop reuses its buffers."""
        p = q if p is None else p
        rec["t"].extend(t.tolist())
        rec["D"].extend(D.tolist())
        rec["Z"].extend(Z.tolist())
        rec["F"].extend(F.tolist())
        rec["h0"].extend(h[:, 0].tolist())
        i = np.argmin(h, axis=1)
        rec["hmin"].extend(h[np.arange(i.size), i].tolist())
        rec["r_hmin"].extend(np.asarray(grid.r)[i].tolist())
        rec["p_min"].extend(p.min(axis=1).tolist())
        if w is not None:
            rec["w0"].extend(w[:, 0].tolist())
        if save:
            prof["h"].extend(np.array(h))
            prof["p"].extend(np.array(p))
            if w is not None:
                prof["w"].extend(np.array(w))
            if Pi is not None:
                prof["Pi"].extend(np.array(Pi))
        marks.extend(
            (k, tk) for k, tk in zip(kinds, t.tolist()) if k in ("turn", "stop", "contact")
        )

    def on_step(st, kind):
        """Record one accepted state (the Python loop), as a batch of one."""

        def row(a):
            return None if a is None else np.asarray(a)[None]

        record_batch(
            np.array([st.t]), np.array([st.D]), np.array([st.Z]), np.array([st.F]),
            row(st.q), row(st.h), row(st.w), (kind,), p=row(st.p), Pi=row(st.Pi),
        )  # fmt: skip

    on_step.batch = record_batch
    n = grid.n
    x0 = np.zeros(system.nx)
    if system.spring:
        x0[n] = drive.position(0.0) / system.Hs
    co0 = StepCoefficients(0.0, 1.0, 1.0, np.zeros(n) if system.deformable else None, 0.0, 1.0, 0.0)
    st0 = system.state(x0, co0)
    if system.Pi_fn is not None:
        x0, st0 = _rest_state(system, x0, co0, st0)
    _check_stops(scene, events, st0)
    bound = None if t_end is not None else _reach_bound(scene, drive, st0)
    integ = Integrator(system, num.rtol, num.max_steps, F_scale, on_step)
    osc = scene.drive.oscillation
    if osc is not None:  # the error test does not see a prescribed oscillation: cap the step
        integ.max_dt = 1.0 / (osc.frequency * osc.steps_per_period)
    Ts = system.Ts
    try:
        status, message, st, ev = integ.run(
            x0, st0, 1e-4 * Ts, events, breakpoints, t_end, num.contact_gap, 1e-13 * Ts, bound=bound
        )
    except FloatingPointError as exc:  # pragma: no cover - guarded by the checks
        status, message, st, ev = "failure", f"floating-point error: {exc}", st0, None
    if status == "stop_condition":
        message = f"{ev.name} = {ev.target:.6g} {_unit(ev.key)} reached at t = {st.t:.6g} s"
    elif status == "contact":
        attractive = scene.surface_forces is not None and (
            np.asarray(scene.surface_forces.pressure_function()(st.h)).min() < 0
        )
        why = ""
        if attractive and system.spring:
            why = " (attractive surface forces: a jump-in)"
        elif attractive and system.deformable:
            why = (
                " (attractive surface forces pull the wall in; the sphere follows the "
                "prescribed drive)"
            )
        elif attractive:
            why = (
                " (the prescribed drive closed the gap: with prescribed motion and a rigid "
                "wall there is no jump-in; attractive surface forces only add to the force)"
            )
        message = (
            f"the minimum gap fell to numerics.contact_gap = "
            f"{num.contact_gap:.3g} m at r = {grid.r[int(np.argmin(st.h))]:.4g} m, "
            f"t = {st.t:.6g} s{why}"
        )
    elif status == "finished":
        if t_stop is not None and abs(st.t - t_stop) <= 1e-9 * t_stop:
            status = "stop_condition"
            message = f"stop.time = {t_stop:.6g} s reached"
        else:
            message = f"the drive table ended at t = {st.t:.6g} s"
    success = status in ("finished", "stop_condition")
    warning = _resolution_warning(scene, grid, fine)
    if warning:
        message = f"{message}; warning: {warning}"
    estimate = None
    if success and estimate_errors and rec["t"]:
        estimate = _estimate(
            scene,
            grid,
            integ,
            system,
            (fine, start, Vs),
            F_scale,
            ev if status == "stop_condition" else None,
            (float(st.F), float(st.w[0]) if st.w is not None else None),
        )
        if estimate is None:
            message = (
                f"{message}; warning: no error estimate (a replay on the coarse grid "
                "did not converge)"
            )
        else:
            message = f"{message}{_estimate_warning(estimate, warn_level)}"

    series = {}
    keep = ["t", "D", "F", "h0", "hmin", "r_hmin", "p_min"]
    if system.deformable:
        keep.insert(4, "w0")
    if system.spring:
        keep.insert(2, "Z")
    for k in keep:
        a = np.asarray(rec[k], dtype=float)
        a.setflags(write=False)
        series[k] = a
    profiles = {}
    if save:
        for k in ("h", "p", "w", "Pi"):
            if prof[k]:
                a = np.asarray(prof[k], dtype=float)
                a.setflags(write=False)
                profiles[k] = a
    counters = Counters(
        integ.steps,
        integ.rejected,
        system.rhs_evaluations,
        system.jacobian_evaluations,
        integ.lu_decompositions,
        integ.newton_iterations,
    )
    return SolveResult(
        success=success,
        status=status,
        message=message,
        counters=counters,
        wall_time=time.perf_counter() - t_start,
        scene=scene,
        r=grid.r,
        series=MappingProxyType(series),
        profiles=MappingProxyType(profiles),
        events=tuple(marks),
        error_estimate=estimate,
        step_orders=_read_only(np.asarray(integ.orders, dtype=int)),
    )


def _read_only(a):
    a.setflags(write=False)
    return a


#: Estimated relative errors above which a result's message carries a warning.
WARN_FORCE_ERROR = 1e-3
WARN_DEFORMATION_ERROR = 1e-2


def _estimate_warning(est, level=None):
    """'; warning: ...' when the estimated error exceeds the warning levels (relative force
    error ``level``, default WARN_FORCE_ERROR; w0: 10 x that), else ''."""
    lf = WARN_FORCE_ERROR if level is None else level
    lw = WARN_DEFORMATION_ERROR if level is None else 10.0 * level
    fr = est.force_relative
    wr = est.central_deformation_relative
    if fr <= lf and (wr is None or wr <= lw):
        return ""
    parts = []
    if est.final_force:
        parts.append(
            f"force {fr:.2g} (grid {abs(est.force_grid / est.final_force):.2g}, "
            f"time {abs(est.force_time / est.final_force):.2g})"
        )
    if wr is not None:
        parts.append(f"central deformation {wr:.2g}")
    fix = (
        "raise numerics.grid_points (grid part) or lower numerics.rtol (time part), or "
        "set numerics.target_error"
        if level is None
        else "see the runs below"
    )
    return (
        f"; warning: estimated relative error {', '.join(parts)} exceeds {lf:g} (force) / "
        f"{lw:g} (w0): {fix}"
    )


def _estimate(scene, grid, integ, system, scales, F_scale, ev, final):
    """The run's :class:`ErrorEstimate` from replays on a nested coarse grid (see
    :mod:`._estimate`), or None."""
    from ._estimate import coarse_points, estimate_error

    num = scene.numerics
    fine, start, Vs = scales

    def make_replay(nc):
        g = make_grid(scene.probe.radius, fine, start, nc, num.r_max)
        G = influence_matrix(scene.wall, g)
        drv = _Drive(scene.drive)
        sysc = System(scene, g, G, drv, (fine, Vs))
        x0 = np.zeros(sysc.nx)
        if sysc.spring:
            x0[g.n] = drv.position(0.0) / sysc.Hs
        co0 = StepCoefficients(
            0.0, 1.0, 1.0, np.zeros(g.n) if sysc.deformable else None, 0.0, 1.0, 0.0
        )
        st0 = sysc.state(x0, co0)
        if sysc.Pi_fn is not None:
            x0, st0 = _rest_state(sysc, x0, co0, st0)
        return Integrator(sysc, num.rtol, num.max_steps, F_scale, lambda *a: None), x0, st0

    key, target = (ev.key, ev.target) if ev is not None else (None, None)
    return estimate_error(
        make_replay,
        integ.times,
        integ.restarts,
        integ.turn_time,
        final,
        key,
        target,
        grid.n,
        coarse_points(grid.n),
        system.deformable or system.spring,
        integ.orders,
    )


_GEOMETRIC = ("central_gap", "minimum_gap", "separation")


def _check_stops(scene, events, st0):
    """Refuse stop/turn conditions already reached or passed at the start.

    A condition armed at the start whose quantity already equals its value,
    or, for a constant-velocity approach (the gaps can only shrink), a gap or
    separation condition at or above the start value, would be silently
    ignored (the run would end at contact instead). Raises SceneError naming
    the key and the start value.
    """
    dr = scene.drive
    approach = (
        dr.kind == "velocity"
        and dr.velocity > 0
        and dr.acceleration is None
        and dr.oscillation is None
    )
    for ev in events:
        if ev.kind not in ("stop", "turn"):
            continue
        value = ev.value(st0) + ev.target
        where = "drive." + ev.name
        unit = _unit(ev.key)
        if ev.value(st0) == 0.0 or abs(ev.value(st0)) <= 1e-12 * ev.scale:
            raise SceneError(
                f"{where} = {ev.target:.6g} {unit} is already reached at the "
                f"start ({ev.key} = {value:.6g} {unit} at t = 0): name a value "
                "the run moves to"
            )
        if approach and ev.key in _GEOMETRIC and ev.target > value:
            raise SceneError(
                f"{where} = {ev.target:.6g} m is already passed at the start: the approach "
                f"starts at {ev.key} = {value:.6g} m and only moves to smaller gaps; name a "
                f"value below {value:.6g} m (or retract: drive.velocity < 0)"
            )


def _reach_bound(scene, drive, st0):
    """A bound on time and drive travel beyond which no stop condition can be reached.

    Scale ``L``: the largest of the start separation, the largest gap the
    drive spans, the geometric condition values and (with a spring)
    |force value|/k. The run ends with status "unreachable" once the
    separation D or the central gap has grown by more than ``10 L`` since the
    start (moving apart; on an approach into a soft wall D may legitimately go
    far below zero, and a spring's base travel further), or after
    ``100 L / |v|`` (``v`` the drive's speed scale). Returns a
    callable ``bound(state) -> message or None``.
    """
    dr = scene.drive
    _, high = expected_gaps(scene)
    L = max(dr.start_separation, high)
    k = scene.spring.stiffness if scene.spring is not None else None
    for cond in (dr.turn, dr.stop):
        if cond is None:
            continue
        for key, v in cond.named().items():
            if key in _GEOMETRIC:
                L = max(L, abs(v))
            elif key == "force" and k is not None:
                L = max(L, abs(v) / k)
    travel_max = 10.0 * L
    t_max = 100.0 * L / drive.speed_scale
    D0, h00 = st0.D, float(st0.h[0])
    names = ", ".join(
        f"{key} = {v:.6g} {_unit(key)}"
        for cond in (dr.turn, dr.stop)
        if cond is not None
        for key, v in cond.named().items()
    )

    def bound(st):
        travel = max(st.D - D0, float(st.h[0]) - h00)
        if travel > travel_max:
            why = (
                f"the surfaces moved {travel:.4g} m apart from the start (> 10 x "
                f"{L:.4g} m, the scale of the conditions)"
            )
        elif st.t > t_max:
            why = f"t = {st.t:.6g} s exceeds 100 x {L:.4g} m / {drive.speed_scale:.4g} m/s"
        else:
            return None
        return (
            f"the conditions ({names}) cannot be reached: {why}; the run ended at "
            f"t = {st.t:.6g} s, separation {st.D:.6g} m, central gap {st.h[0]:.6g} m"
        )

    # the same test in numbers, for the compiled loop (:mod:`._loop_nb`)
    bound.limits = (D0, h00, travel_max, t_max)
    return bound


def _rest_state(system, x0, co0, st0):
    """The state at rest with surface forces: p = 0, so q = Pi(h); the wall in
    static equilibrium (w = cG Pi) and the spring too (D = Z0 + F/k).

    Found by fixed-point iteration (the surface forces are weak at the start
    separation); if it does not converge in 100 iterations the start is not a
    state of rest (the surfaces attract too strongly already) and the plain
    state (q = 0) is used, the run then moves from there.
    """
    n = system.n
    x = x0.copy()
    st = st0
    for _ in range(100):
        xn = x.copy()
        xn[:n] = st.Pi / system.Ps
        if system.spring:
            xn[n] = (system.drive.position(0.0) + st.F / system.k) / system.Hs
        stn = system.state(xn, co0)
        if stn is None:
            return x0, st0
        if np.max(np.abs(xn - x)) <= 1e-12 * max(np.abs(xn).max(), 1e-300):
            return xn, stn
        x, st = xn, stn
    return x0, st0


def _unit(key):
    return {"time": "s", "force": "N"}.get(key, "m")
