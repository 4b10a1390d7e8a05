r"""Small-amplitude oscillatory drive: the complex response ``G = G' + i G''`` against distance.

A sphere held at a mean distance ``D`` from the wall oscillates,
``D(t) = D + Re(delta e^{i omega t})`` with ``|delta| << D`` (dynamic SFA,
force-feedback AFM). The force it feels oscillates too,
``F(t) = F_static + Re(F_hat e^{i omega t})``, and the response function is

.. math:: G(\omega, D) = -\hat F/\delta = G' + i\,G''   \quad [\mathrm{N/m}],

``G'`` the in-phase (elastic, storage) stiffness and ``G''`` the out-of-phase
(dissipative, loss) part. Sign: ``G' > 0`` is a force that pushes back when the
gap closes, ``G'' > 0`` one that resists the motion (``F = -G'' \dot D/\omega``).

Frequency-domain route (:func:`frequency_response`)
---------------------------------------------------
Linearisation about the quasi-static state at ``D``: the base state is at rest
(no mean drainage flow: the mean approach is assumed much slower than
``omega |delta|``); without surface forces it is the undeformed parabolic gap
``h0 = D + r^2/2R``, with surface forces the static equilibrium
``w_s = c G Pi(h0)`` (Newton). To first order in ``delta`` the amplitudes
(hats) obey, on the solver's finite-volume grid (:mod:`.lubrication`, the same
Reynolds operator and slip mobility and the same elastic influence matrices as
the time-domain solver):

.. math::
   i\omega V_i \hat h_i = (L(h_0)\hat p)_i / 12\mu,\qquad
   \hat h = \delta + \hat w,\qquad
   \hat w = c(\omega)\,G(\hat p + \Pi'(h_0)\hat h),

with ``c(omega) = (1 - nu^2)/(E (1 + i omega tau))`` (Kelvin-Voigt as the
complex modulus ``E (1 + i omega tau)``; ``tau = 0`` elastic), and the force
``F_hat = 2 pi int (p_hat + Pi' h_hat) r dr`` (hat-function quadrature plus the
slip-aware rigid far-field tail ``2 pi R lambda(h_N) p_N``, as in :mod:`.system`). One complex
dense linear system per distance. All distances share one grid (fine on the
scale ``sqrt(2 R D_min)``, outer radius ``30 sqrt(2 R max(D_max, D_c))``: the elastic
truncation error of the first-order G' falls as (sqrt(2 R D)/r_max)^3, 4e-4 at 12), so
the influence matrix is built once.

Closed forms it is tested against (``tests/solver/test_oscillation.py``)
---------------------------------------------------------------------
- rigid wall: ``G'' = 6 pi mu R^2 omega / D``, ``G' = 0`` (Reynolds; with slip
  ``G''`` carries Vinogradova's factor ``f*(D/6b)``, both walls, or the
  one-wall form, and ``G'`` stays 0);
- elastic half-space, far from the wall (``D >> D_c``): the first-order
  correction, derived here with the reciprocal theorem (the rigid pressure
  per unit approach rate, ``-3 mu R/h^2``, weighted by the wall velocity
  ``i omega w_hat`` of the rigid pressure's deformation) and the Hankel
  transform of ``(1 + x^2)^{-2}`` (``pi k K_1(k)``; ``int_0^inf k^2 K_1^2 dk =
  3 pi^2/32``):

  .. math:: G' = \frac{27\sqrt{2}\,\pi^3}{16}\,
            \frac{\mu^2\omega^2 R^{7/2}}{E^* D^{5/2}}
            = \frac{9\pi^2}{512}\,G''_{rigid}\left(\frac{D_c}{D}\right)^{3/2},
     \qquad D_c = 8R\left(\frac{\mu\omega}{E^*}\right)^{2/3},
     \quad E^* = \frac{E}{1-\nu^2}.

  ``D_c`` is the crossover distance of Leroy & Charlaix (J. Fluid Mech. 674,
  389, 2011; Leroy et al., Phys. Rev. Lett. 108, 264501, 2012) with
  ``E* = E/(1 - nu^2)``; the prefactor ``9 pi^2/512 = 0.1735`` is the one this
  module's derivation gives (and the numerics confirm, see the tests);
- thin compressible bonded layer (Winkler limit, ``w = H p / M``,
  ``M = E(1-nu)/((1+nu)(1-2nu))``): ``G' = 6 pi mu^2 omega^2 R^3 H / (M D^3)``;
- thin incompressible bonded layer (``nu = 1/2``, frictionless top,
  ``w = -(H^3/3 G_s) lap p``, ``G_s = E/3``):
  ``G' = (36 pi/5) mu^2 omega^2 R^2 H^3 / (E D^4)``.

Time-domain route (:func:`time_domain_response`)
------------------------------------------------
The full nonlinear solver (:func:`ehd_pipeline.solver.solve`) with the
oscillation as part of the drive, held at the mean distance for a few
periods; the fundamental of the force over the last whole periods gives
``G``. Slow; it checks the linearisation and shows where it stops holding
(amplitudes comparable to ``D``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import SolverError
from .grid import make_grid
from .lubrication import Reynolds, tridiag_dense
from .system import disjoining_slope

#: Smallest amplitude/distance the time-domain route resolves (see time_domain_response).
MIN_RELATIVE_AMPLITUDE = 2e-5

__all__ = [
    "OscillatoryResponse",
    "frequency_response",
    "time_domain_response",
    "crossover_distance",
    "rigid_loss",
]


@dataclass(frozen=True, kw_only=True)
class OscillatoryResponse:
    """The response ``G = G' + i G''`` at a set of mean distances (SI units).

    Attributes
    ----------
    distance : ndarray
        Mean separation D [m] (apex to undeformed wall).
    frequency : float
        Drive frequency f [Hz] (``omega = 2 pi f``).
    amplitude : float
        Drive amplitude [m] (the frequency-domain route is linear: its G does
        not depend on it).
    storage, loss : ndarray
        ``G'`` and ``G''`` [N/m]; NaN where a distance could not be solved
        (see ``status``).
    deformation : ndarray (complex)
        Central wall deformation amplitude per unit separation amplitude,
        ``w_hat(0)/delta`` [-]; None for a rigid wall.
    status : tuple of str
        Per distance: ``"ok"`` or why not (``"no_static_equilibrium"``,
        ``"solver_failed: ..."``).
    method : str
        ``"frequency_domain"`` or ``"time_domain"``.
    counters : dict
        Cost counters (``linear_solves``, ``kernel_builds``; time domain:
        ``solver_steps``).
    wall_time : float
        Seconds.
    warnings : tuple of str
        Numerical caveats (an under-resolved thin incompressible layer: G'
        comes directly from the deformation, so it is affected first).
    """

    distance: np.ndarray
    frequency: float
    amplitude: float
    storage: np.ndarray
    loss: np.ndarray
    deformation: np.ndarray | None
    status: tuple
    method: str
    counters: dict = field(default_factory=dict)
    wall_time: float = 0.0
    warnings: tuple = ()

    @property
    def G(self) -> np.ndarray:
        """Complex response ``G' + i G''`` [N/m]."""
        return self.storage + 1j * self.loss

    @property
    def success(self) -> bool:
        return all(s == "ok" for s in self.status)


def crossover_distance(radius, viscosity, frequency, youngs_modulus, poisson_ratio=0.5):
    r"""``D_c = 8 R (mu omega / E*)^{2/3}`` [m], ``E* = E/(1 - nu^2)`` (Leroy & Charlaix 2011)."""
    Es = youngs_modulus / (1.0 - poisson_ratio**2)
    return 8.0 * radius * (viscosity * 2.0 * math.pi * frequency / Es) ** (2.0 / 3.0)


def rigid_loss(distance, radius, viscosity, frequency):
    """``G'' = 6 pi mu R^2 omega / D`` [N/m]: the rigid-wall, no-slip response."""
    return (
        6.0
        * math.pi
        * viscosity
        * radius**2
        * 2.0
        * math.pi
        * frequency
        / np.asarray(distance, dtype=float)
    )


def _check_distances(distances):
    D = np.atleast_1d(np.asarray(distances, dtype=float))
    if D.ndim != 1 or D.size == 0 or not np.all(np.isfinite(D)) or np.any(D <= 0):
        raise SolverError(
            "oscillation distances must be a non-empty 1-D array of finite "
            f"values > 0 m, got {distances!r}"
        )
    return D


def _check_positive(name, v):
    v = float(v)
    if not math.isfinite(v) or v <= 0:
        raise SolverError(f"oscillation {name} must be a finite number > 0, got {v!r}")
    return v


def _scene_and_oscillation(scene, frequency, amplitude):
    from .scene import load_scene

    scene = load_scene(scene)
    osc = getattr(scene.drive, "oscillation", None)
    f = frequency if frequency is not None else (osc.frequency if osc is not None else None)
    a = amplitude if amplitude is not None else (osc.amplitude if osc is not None else None)
    if f is None:
        raise SolverError(
            "no oscillation frequency: give frequency= [Hz] or "
            "drive.oscillation.frequency in the scene"
        )
    f = _check_positive("frequency [Hz]", f)
    a = 0.0 if a is None else float(a)
    return scene, f, a


def _influence(scene, grid):
    from .core import influence_matrix

    return influence_matrix(scene.wall, grid)


def frequency_response(
    scene, distances, *, frequency=None, amplitude=None, grid_points=None, distance_span=None
) -> OscillatoryResponse:
    """``G'`` and ``G''`` at each mean distance by linearisation (one complex solve each).

    Parameters
    ----------
    scene : Scene, mapping or path
        Probe, fluid (viscosity, slip), wall (rigid, half-space, layer,
        Kelvin-Voigt) and optional surface forces are used; the drive only
        for its ``oscillation`` (frequency, amplitude) when not given here.
    distances : array_like
        Mean separations D [m], > 0.
    frequency : float, optional
        f [Hz]; default ``scene.drive.oscillation.frequency``.
    amplitude : float, optional
        Recorded only (the linear response is per unit amplitude) [m].
    grid_points : int, optional
        Radial nodes (default: ``max(200, scene.numerics.grid_points)``).
    distance_span : (float, float), optional
        (smallest, largest) distance [m] the grid is built for, instead of the
        distances' range and ``D_c``: a fit keeps one grid (and one influence
        matrix) while the modulus changes.

    Returns
    -------
    OscillatoryResponse
    """
    t0 = time.perf_counter()
    scene, f, a = _scene_and_oscillation(scene, frequency, amplitude)
    D = _check_distances(distances)
    omega = 2.0 * math.pi * f
    R = scene.probe.radius
    mu = scene.fluid.viscosity
    wall = scene.wall
    n = int(grid_points or max(200, scene.numerics.grid_points))
    if n < 16:
        raise SolverError(f"grid_points must be >= 16, got {n}")
    # one grid for all distances: fine at the smallest, wide enough for the largest and
    # for the pressure spread of a soft wall (lateral scale sqrt(2 R D_c))
    if distance_span is not None:
        fine, outer = (float(x) for x in distance_span)
        if not (0 < fine <= outer and math.isfinite(outer)):
            raise SolverError(
                f"distance_span must be (smallest, largest) > 0 m, got {distance_span!r}"
            )
    else:
        fine, outer = float(D.min()), float(D.max())
        if wall.deformable:
            outer = max(
                outer, crossover_distance(R, mu, f, wall.youngs_modulus, wall.poisson_ratio)
            )
    r_max = 30.0 * math.sqrt(2.0 * R * outer)
    grid = make_grid(R, fine, outer, n, r_max)
    from .core import _resolution_warning

    note = _resolution_warning(scene, grid, fine)
    rey = Reynolds(grid, R, scene.fluid.slip_length, scene.fluid.slip)
    Gm = _influence(scene, grid)
    builds = 0 if Gm is None else 1
    if Gm is not None:
        tau = wall.retardation_time if wall.viscoelastic else 0.0
        cG = (wall.compliance / (1.0 + 1j * omega * tau)) * np.asarray(Gm)
        cG_static = wall.compliance * np.asarray(Gm)
    sf = scene.surface_forces
    Pi_fn = sf.pressure_function() if sf is not None else None
    r2R = grid.r**2 / (2.0 * R)
    V = np.asarray(grid.volumes)
    W = np.asarray(grid.weights)
    dW = np.asarray(grid.smooth_weights) - W
    storage = np.full(D.size, np.nan)
    loss = np.full(D.size, np.nan)
    defo = np.full(D.size, np.nan + 0j) if Gm is not None else None
    status = []
    solves = 0
    eye = np.eye(n)
    from scipy.linalg import lu_factor, lu_solve, solve_banded

    for j, Dj in enumerate(D):
        h0 = Dj + r2R
        dPi = None
        if Pi_fn is not None:
            if Gm is not None:
                h0 = _static_equilibrium(Dj, r2R, cG_static, Pi_fn)
                if h0 is None:
                    status.append("no_static_equilibrium")
                    continue
            dPi = disjoining_slope(Pi_fn, h0, 1e-6)
        # scaled unknowns: p = P s, P = 3 mu R omega / D^2 (rigid pressure scale); rows
        # scaled by 1/(omega V_i D)
        P = 3.0 * mu * R * omega / Dj**2
        lo, di, up = rey.jacobians(h0, np.zeros(n))[0]
        rows = 1.0 / (omega * V * Dj)
        if Gm is None and dPi is None:
            # rigid, no surface forces: h_hat = delta = 1, a tridiagonal system
            ab = np.zeros((3, n), dtype=complex)
            ab[0, 1:] = up * rows[:-1] * P / (12.0 * mu)
            ab[1] = di * rows * P / (12.0 * mu)
            ab[2, :-1] = lo * rows[1:] * P / (12.0 * mu)
            ok, s = _solve(lambda: solve_banded((1, 1), ab, 1j * omega * V * rows))
            hh0 = None
        else:
            A = tridiag_dense(lo, di, up) * (P / (12.0 * mu))
            if dPi is None:
                hh0 = np.ones(n)  # h_hat = 1 + cG p_hat
                Bp = cG
            else:
                # (I - cG diag(Pi')) h_hat = 1 + cG p_hat  (rigid: cG = 0)
                if Gm is None:
                    hh0 = np.ones(n)
                    Bp = None
                else:
                    Kmat = eye - cG * dPi[None, :]
                    lu = lu_factor(Kmat)
                    hh0 = lu_solve(lu, np.ones(n, dtype=complex))
                    Bp = lu_solve(lu, cG)
            if Bp is not None:
                A = A - (1j * omega * P) * (V[:, None] * Bp)
            ok, s = _solve(lambda: np.linalg.solve(A * rows[:, None], 1j * omega * V * hh0 * rows))
        if not ok:
            status.append(f"solver_failed: {s}")
            continue
        solves += 1
        p_hat = s * P
        h_hat = np.ones(n) if hh0 is None else (hh0 + (Bp @ p_hat if Bp is not None else 0.0))
        F = W @ p_hat + R * rey.tail_length(h0[-1]) * p_hat[-1]
        if dPi is not None:
            q_s = dPi * h_hat
            F += W @ q_s + dW @ q_s - R * float(Pi_fn(np.array([h0[-1]]))[0]) * h_hat[-1]
        Gj = -2.0 * math.pi * F  # delta = 1
        storage[j] = Gj.real
        loss[j] = Gj.imag
        if defo is not None:
            defo[j] = h_hat[0] - 1.0
        status.append("ok")
    return OscillatoryResponse(
        distance=D,
        frequency=f,
        amplitude=a,
        storage=storage,
        loss=loss,
        deformation=defo,
        status=tuple(status),
        method="frequency_domain",
        counters={"linear_solves": solves, "kernel_builds": builds, "grid_points": n},
        wall_time=time.perf_counter() - t0,
        warnings=(note.replace("numerics.grid_points", "grid_points"),) if note else (),
    )


def _solve(fn):
    """(True, x) or (False, reason) for a linear solve."""
    try:
        x = fn()
    except (np.linalg.LinAlgError, ValueError) as exc:
        return False, str(exc)
    if not np.all(np.isfinite(x)):
        return False, "non-finite solution"
    return True, x


def _static_equilibrium(D, r2R, cG, Pi_fn, max_iter=60):
    """Gap of the static equilibrium ``w = cG Pi(D + r^2/2R + w)`` (Newton), None if none."""
    n = r2R.size
    w = np.zeros(n)
    for _ in range(max_iter):
        h = D + r2R + w
        if np.any(h <= 0) or not np.all(np.isfinite(h)):
            return None
        res = w - cG @ Pi_fn(h)
        J = np.eye(n) - cG * disjoining_slope(Pi_fn, h, 1e-6)[None, :]
        try:
            dw = np.linalg.solve(J, -res)
        except np.linalg.LinAlgError:
            return None
        w = w + dw
        if np.max(np.abs(dw)) <= 1e-12 * D:
            h = D + r2R + w
            return h if np.all(h > 0) else None
    return None


def time_domain_response(
    scene, distances, *, frequency=None, amplitude=None, periods=3, discard=1, steps_per_period=200
) -> OscillatoryResponse:
    """``G'`` and ``G''`` from the full time-domain solver (harmonic extraction).

    At each mean distance D the sphere is held at D (prescribed motion, no
    spring) with ``Z(t) = D + A sin(omega t)`` for ``periods`` periods, from
    rest; the first ``discard`` periods (start-up transient) are dropped and
    the fundamental of the force over the rest, ``F_hat = (2/T_w) int F
    e^{-i omega t} dt`` (trapezoid over the solver's steps), gives
    ``G = -F_hat/delta`` with ``delta = -i A``.

    Parameters as :func:`frequency_response`; ``amplitude`` A [m] is required
    here (> 0, < D, and >= ``MIN_RELATIVE_AMPLITUDE`` D = 2e-5 D: below it the
    nonlinear solver's Newton iteration stalls, status
    ``amplitude_below_resolution``); ``periods`` > ``discard`` >= 0 whole periods;
    ``steps_per_period`` caps the time step (see
    :class:`~ehd_pipeline.solver.scene.Oscillation`).
    """
    t0 = time.perf_counter()
    scene, f, a = _scene_and_oscillation(scene, frequency, amplitude)
    D = _check_distances(distances)
    a = _check_positive("amplitude [m]", a)
    if not (isinstance(periods, int) and isinstance(discard, int) and 0 <= discard < periods):
        raise SolverError(
            f"periods ({periods!r}) and discard ({discard!r}) must be integers "
            "with 0 <= discard < periods"
        )
    from .core import solve
    from .scene import Scene

    omega = 2.0 * math.pi * f
    T = 1.0 / f
    storage = np.full(D.size, np.nan)
    loss = np.full(D.size, np.nan)
    defo = np.full(D.size, np.nan + 0j) if scene.wall.deformable else None
    status = []
    steps = 0
    base = scene.to_dict()
    for j, Dj in enumerate(D):
        if a >= Dj:
            status.append("amplitude_exceeds_distance")
            continue
        if a < MIN_RELATIVE_AMPLITUDE * Dj:
            # measured: the Newton iteration stalls below ~2e-5 (the step's change of the
            # gap is at the round-off of the scaled residual)
            status.append(f"amplitude_below_resolution (A/D < {MIN_RELATIVE_AMPLITUDE:g})")
            continue
        d = dict(base)
        d.pop("spring", None)
        # a knot at the start of the analysed window lands a step exactly there
        times = [0.0, periods * T] if discard == 0 else [0.0, discard * T, periods * T]
        d["drive"] = {
            "table": {"time": times, "position": [float(Dj)] * len(times)},
            "oscillation": {"amplitude": a, "frequency": f, "steps_per_period": steps_per_period},
            "stop": {"time": periods * T},
        }
        num = dict(d.get("numerics") or {})
        num.setdefault("rtol", 1e-6)
        d["numerics"] = num
        res = solve(Scene.from_dict(d), error_estimate=False)  # the series only
        steps += int(getattr(res.counters, "steps", 0) or 0)
        if res.status not in ("finished", "stop_condition"):
            status.append(f"solver_{res.status}: {res.message}")
            continue
        t = np.asarray(res.t)
        sel = t >= discard * T - 1e-12 * T
        tw, Fw = t[sel], np.asarray(res.F)[sel]
        span = tw[-1] - tw[0]
        if span < 0.999 * (periods - discard) * T:
            status.append("incomplete_periods")
            continue
        e = np.exp(-1j * omega * tw)
        F_hat = 2.0 / span * np.trapezoid(Fw * e, tw)
        delta = -1j * a
        Gj = -F_hat / delta
        storage[j], loss[j] = Gj.real, Gj.imag
        if defo is not None and res.w0 is not None:
            w0 = np.asarray(res.w0)[sel]
            defo[j] = (2.0 / span * np.trapezoid(w0 * e, tw)) / delta
        status.append("ok")
    return OscillatoryResponse(
        distance=D,
        frequency=f,
        amplitude=a,
        storage=storage,
        loss=loss,
        deformation=defo,
        status=tuple(status),
        method="time_domain",
        counters={"solver_steps": steps},
        wall_time=time.perf_counter() - t0,
    )
