"""Independent truth for fit validation: physics computed here, not by the models being fitted.

Nothing in this module calls :mod:`ehd_pipeline.physics` or
:mod:`ehd_pipeline.analysis` (the EHD truth excepted, see below); the
formulas are written from the literature and solved numerically:

* **Double layer**: the non-linear Poisson-Boltzmann equation for a 1:1
  electrolyte between two plates at constant potential, phi'' = sinh(phi) on
  x = z / lambda_D in [0, h / lambda_D], solved with :func:`scipy.integrate.solve_bvp`;
  the disjoining pressure from its first integral,
  Pi = n0 kT [2 (cosh phi - 1) - phi'^2] (constant across the gap: checked),
  and the sphere-plane force by Derjaguin, F = 2 pi R int_D^inf Pi(h) dh. In
  the weak-overlap regime (D >~ 2 lambda_D) it tends to
  2 pi R 64 n0 kT gamma1 gamma2 lambda_D exp(-D/lambda_D), gamma = tanh(e psi / 4kT).
* **Drainage with slip**: the Reynolds equation in a parabolic sphere-plane gap
  h = D + r^2 / 2R with Navier slip (flux h^3 (1 + 6b/h) / 12 mu for two slipping
  walls, h^3 (h + 4b) / (12 mu (h + b)) for one), integrated numerically:
  F = -12 pi mu R^2 dD/dt int_0^inf s ds / ((D+s)^2 (D+s+6b)) (two walls), by
  :func:`scipy.integrate.quad` -- not Vinogradova's closed form.
* **Van der Waals** F = -A R / 6D^2, **cantilever drag** F = -c dh/dt on the body.
* **The cantilever**: the base moves at constant speed; the sphere obeys the
  quasi-static force balance k (z_tip - h) = F(D, dD/dt) with D = z_tip - z_wall,
  an ODE for D(t) solved with :func:`scipy.integrate.solve_ivp` (Radau, rtol 1e-9);
  the hard wall: below ``contact_gap`` the sphere is in contact (D = 0, tip at the
  wall), until on the retract the spring pulls harder than the surface force at
  ``contact_gap`` holds it (adhesion).
* **The instrument**: white force noise, a baseline offset and tilt (in height),
  an unknown height offset, written as afmformats ``.tab`` files by afmformats
  itself (:func:`write_tab`).

EHD truth (:func:`ehd_truth_curve`) is the project's own solver, but on a grid and
with tolerances far finer than the fit uses (a converged reference).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import integrate, interpolate

# CODATA 2018 (exact SI values where defined)
KB = 1.380649e-23
E_CHARGE = 1.602176634e-19
EPS0 = 8.8541878128e-12
N_AVOGADRO = 6.02214076e23


# ----------------------------------------------------------------------------- double layer
def debye_length(concentration, temperature, eps_r):
    """Debye length [m] of a 1:1 electrolyte of ``concentration`` [mol/m^3]."""
    n0 = concentration * N_AVOGADRO
    return float(np.sqrt(eps_r * EPS0 * KB * temperature / (2.0 * n0 * E_CHARGE**2)))


def _pb_guess(x, y1, y2, d):
    """Superposition of the two isolated Gouy-Chapman profiles (the solver's start)."""
    g1, g2 = np.tanh(y1 / 4.0), np.tanh(y2 / 4.0)
    phi = 4.0 * np.arctanh(g1 * np.exp(-x)) + 4.0 * np.arctanh(g2 * np.exp(-(d - x)))
    dphi = -4.0 * g1 * np.exp(-x) / (1.0 - (g1 * np.exp(-x)) ** 2) + 4.0 * g2 * np.exp(-(d - x)) / (
        1.0 - (g2 * np.exp(-(d - x))) ** 2
    )
    return np.vstack([phi, dphi])


@dataclass(frozen=True)
class PBSolution:
    """Dimensionless pressure Pi / (n0 kT) between two plates, with its spread across the gap."""

    pressure: float
    spread: float
    nodes: int


def pb_plate_pressure(d, y1, y2, tol=1e-8) -> PBSolution:
    """Pi / (n0 kT) between plates at dimensionless distance d = h / lambda_D with reduced
    potentials y = e psi / kT (constant potential), from the non-linear PB equation.

    The first integral 2 (cosh phi - 1) - phi'^2 is evaluated where |phi'| is smallest
    (no cancellation there; at the midplane for equal potentials); ``spread`` is its
    range over the gap (zero for an exact solution).
    """
    x = np.linspace(0.0, d, 201)

    def fun(x, y):
        return np.vstack([y[1], np.sinh(y[0])])

    def bc(ya, yb):
        return np.array([ya[0] - y1, yb[0] - y2])

    sol = integrate.solve_bvp(fun, bc, x, _pb_guess(x, y1, y2, d), tol=tol, max_nodes=200000)
    if not sol.success:
        raise RuntimeError(f"Poisson-Boltzmann solve failed at d = {d}: {sol.message}")
    xs = np.linspace(0.0, d, 2001)
    phi, dphi = sol.sol(xs)
    pi = 2.0 * (np.cosh(phi) - 1.0) - dphi**2
    k = int(np.argmin(np.abs(dphi)))
    return PBSolution(float(pi[k]), float(np.ptp(pi)), int(sol.x.size))


#: Table of the PB energy per area: h / lambda_D from D_TABLE[0] to D_TABLE[-1]; beyond it
#: the exact asymptote W ~ exp(-h / lambda_D) continues it.
D_TABLE = np.concatenate([np.linspace(0.04, 2.0, 25), np.linspace(2.25, 15.0, 52)])


@functools.lru_cache(maxsize=16)
def _pb_energy_spline(y1, y2):
    """Spline of ln(W / (n0 kT lambda_D)) against h / lambda_D, W = int_h^inf Pi."""
    ds = D_TABLE
    pis = np.array([pb_plate_pressure(d, y1, y2).pressure for d in ds])
    if np.any(pis <= 0):
        raise ValueError("the truth table assumes a repulsive double layer (like potentials)")
    lnpi = interpolate.CubicSpline(ds, np.log(pis))
    tail = pis[-1]  # int_dmax^inf Pi(dmax) exp(-(t - dmax)) dt
    w = (
        np.array(
            [
                integrate.quad(
                    lambda t: np.exp(lnpi(t)), d, ds[-1], epsabs=0, epsrel=1e-11, limit=200
                )[0]
                for d in ds
            ]
        )
        + tail
    )
    return interpolate.CubicSpline(ds, np.log(w))


def _n0kt(debye, temperature, eps_r):
    return KB * temperature * (eps_r * EPS0 * KB * temperature / (2.0 * debye**2 * E_CHARGE**2))


def edl_force_pb(D, radius, psi1, psi2, debye, temperature=298.15, eps_r=78.4):
    """Sphere-plane double-layer force [N] from the numerical PB solution (Derjaguin)."""
    y1 = round(E_CHARGE * psi1 / (KB * temperature), 12)
    y2 = round(E_CHARGE * psi2 / (KB * temperature), 12)
    spl = _pb_energy_spline(y1, y2)
    d = np.asarray(D, float) / debye
    inside = np.clip(d, D_TABLE[0], D_TABLE[-1])
    w = np.exp(spl(inside) - (d - inside))  # beyond the table: exponential decay
    return 2.0 * np.pi * radius * _n0kt(debye, temperature, eps_r) * debye * w


def edl_force_weak_overlap(D, radius, psi1, psi2, debye, temperature=298.15, eps_r=78.4):
    """The weak-overlap closed form (for the self-checks only)."""
    n0kt = _n0kt(debye, temperature, eps_r)
    g1 = np.tanh(E_CHARGE * psi1 / (4 * KB * temperature))
    g2 = np.tanh(E_CHARGE * psi2 / (4 * KB * temperature))
    return 2 * np.pi * radius * 64 * n0kt * g1 * g2 * debye * np.exp(-np.asarray(D) / debye)


def potential_product(psi1, psi2, temperature=298.15):
    """(4kT/e)^2 tanh(e psi1/4kT) tanh(e psi2/4kT) [V^2]: the weak-overlap combination."""
    kt4 = 4 * KB * temperature / E_CHARGE
    return float(kt4**2 * np.tanh(psi1 / kt4) * np.tanh(psi2 / kt4))


# ----------------------------------------------------------------------------- drainage
def _reynolds_integral(D, b, walls):
    """D x int_0^inf of the slip-Reynolds force integrand in s = r^2 / 2R (see module doc),
    computed in u = s / D (dimensionless: the integral is 1/2 without slip)."""
    beta = b / D
    if walls == "both":

        def f(u):
            return u / ((1.0 + u) ** 2 * (1.0 + u + 6.0 * beta))
    else:

        def f(u):
            return u * (1.0 + u + beta) / ((1.0 + u) ** 3 * (1.0 + u + 4.0 * beta))

    a = integrate.quad(f, 0.0, 1.0, epsabs=0, epsrel=1e-12, limit=200)[0]
    c = integrate.quad(f, 1.0, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]
    return a + c


def reynolds_slip_factor(D, b, walls="both"):
    """f* = F / F_Taylor from the numerical integral (1 for b = 0)."""
    D = np.atleast_1d(np.asarray(D, float))
    if b == 0:
        return np.ones_like(D)
    return np.array([2.0 * _reynolds_integral(d, b, walls) for d in D])


@functools.lru_cache(maxsize=16)
def _slip_table(b, walls):
    lnd = np.linspace(np.log(1e-11), np.log(1e-4), 281)
    return interpolate.CubicSpline(lnd, np.log(reynolds_slip_factor(np.exp(lnd), b, walls)))


def drainage_force(D, dDdt, radius, viscosity, slip_length=0.0, walls="both"):
    """Reynolds drainage force [N] (positive on approach, dD/dt < 0)."""
    D = np.asarray(D, float)
    fstar = (
        1.0
        if slip_length == 0
        else np.exp(_slip_table(float(slip_length), walls)(np.log(np.clip(D, 1e-11, 1e-4))))
    )
    return -6.0 * np.pi * viscosity * radius**2 * np.asarray(dDdt) * fstar / D


# ----------------------------------------------------------------------------- the curve
@dataclass(frozen=True)
class Truth:
    """Parameters of an independent AFM colloid-probe curve set (SI units)."""

    radius: float = 5e-6
    viscosity: float = 8.9e-4
    spring_constant: float = 0.12
    slip_length: float = 5e-9
    walls: str = "both"
    hamaker_constant: float = 8e-21
    surface_potential_1: float = -0.04
    surface_potential_2: float = -0.04
    concentration: float = 10.0  # mol/m^3 (Debye length 3.04 nm)
    temperature: float = 298.15
    relative_permittivity: float = 78.4
    drag_coefficient: float = 1.5e-6  # N s/m on the cantilever body
    noise: float = 15e-12  # N, white
    baseline_offset: float = 0.3e-9  # N
    baseline_tilt: float = 2e-5  # N per m of base height
    height_offset: float = 12.345e-6  # m, unknown zero of the height column
    start_gap: float = 1.0e-6  # m, base height above the wall at the start
    indent: float = 300e-9  # m, base travel beyond the wall
    points_per_segment: int = 1000
    contact_gap: float = 0.4e-9  # m, below this the sphere is in contact
    double_layer: bool = True
    vdw: bool = True

    @property
    def debye_length(self) -> float:
        return debye_length(self.concentration, self.temperature, self.relative_permittivity)

    @property
    def surface_potential_product(self) -> float:
        return potential_product(
            self.surface_potential_1, self.surface_potential_2, self.temperature
        )


def surface_force(truth: Truth, D):
    D = np.asarray(D, float)
    f = np.zeros_like(D)
    if truth.double_layer:
        f = f + edl_force_pb(
            D,
            truth.radius,
            truth.surface_potential_1,
            truth.surface_potential_2,
            truth.debye_length,
            truth.temperature,
            truth.relative_permittivity,
        )
    if truth.vdw:
        f = f - truth.hamaker_constant * truth.radius / (6.0 * D**2)
    return f


@dataclass(frozen=True)
class Curve:
    """One noise-free approach + retract (time order) and its parameters."""

    truth: Truth
    speed: float
    time: np.ndarray
    height: np.ndarray  # base height above the wall [m] (true zero)
    gap: np.ndarray  # sphere-wall gap D [m] (0 in contact)
    force: np.ndarray  # total force on the lever [N], drag included
    segment: np.ndarray  # 0 approach, 1 retract
    extra: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=16)
def _tables(truth: Truth):
    """Dense tables in ln D for the ODE's right-hand side (linear interpolation on 8000
    nodes: relative error < 1e-6): F_s D^2 [N m^2] and ln f*."""
    lnd = np.linspace(np.log(0.1e-9), np.log(5e-5), 8000)
    d = np.exp(lnd)
    g = surface_force(truth, d) * d**2
    lnf = (
        np.zeros_like(d)
        if truth.slip_length == 0
        else _slip_table(float(truth.slip_length), truth.walls)(lnd)
    )
    return lnd, g, lnf


def _integrate_free(truth, t0, t1, D0, hfun, hdot, t_eval, direction):
    k = truth.spring_constant
    c = truth.drag_coefficient
    lnd, g, lnf = _tables(truth)
    a0 = 6.0 * np.pi * truth.viscosity * truth.radius**2
    interp, log, exp = np.interp, math.log, math.exp

    def rhs(t, y):
        D = y[0]
        x = log(D)
        fs = interp(x, lnd, g) / (D * D)
        mob = a0 * exp(interp(x, lnd, lnf)) / D
        return [(fs - c * hdot - k * (D - hfun(t))) / mob]

    def touch(t, y):
        return y[0] - truth.contact_gap

    touch.terminal = True
    touch.direction = -1
    sol = integrate.solve_ivp(
        rhs,
        (t0, t1),
        [D0],
        method="LSODA",
        t_eval=t_eval,
        events=touch if direction < 0 else None,
        rtol=1e-9,
        atol=1e-16,
    )
    if sol.status < 0:
        raise RuntimeError(f"truth ODE failed: {sol.message}")
    t_hit = float(sol.t_events[0][0]) if direction < 0 and sol.t_events[0].size else None
    return sol.t, sol.y[0], t_hit


@functools.lru_cache(maxsize=32)
def clean_curve(truth: Truth, speed: float) -> Curve:
    """Noise-free approach and retract at base ``speed`` [m/s] (both segments)."""
    n = truth.points_per_segment
    h_top, h_bot = truth.start_gap, -truth.indent
    t_turn = (h_top - h_bot) / speed
    ta = np.linspace(0.0, t_turn, n, endpoint=False)
    tr = t_turn + np.linspace(0.0, t_turn, n + 1)[1:]
    k = truth.spring_constant

    def h_app(t):
        return h_top - speed * t

    def h_ret(t):
        return h_bot + speed * (t - t_turn)

    # approach: free until the contact gap, then on the wall
    D0 = h_top + (surface_force(truth, h_top) + truth.drag_coefficient * speed) / k
    t_f, D_f, t_hit = _integrate_free(truth, 0.0, t_turn, D0, h_app, -speed, ta, -1)
    gap_a = np.zeros(n)
    gap_a[: t_f.size] = D_f
    # retract: on the wall until the spring pulls harder than pull_off, then free
    h_r = h_ret(tr)
    # on the wall while the force balance at the contact gap would push the sphere into it
    dc = truth.contact_gap
    push = surface_force(truth, dc) - truth.drag_coefficient * speed + k * (h_r - dc)
    free_r = np.flatnonzero(push > 0)
    gap_r = np.zeros(n)
    if free_r.size:
        j = int(free_r[0])
        # the release: push = 0 (just after it, so the sphere leaves the wall)
        h_release = dc + (truth.drag_coefficient * speed - surface_force(truth, dc)) / k
        t_release = t_turn + (h_release - h_bot) / speed + 1e-9 * t_turn
        t_release = min(max(t_release, t_turn), tr[j] - 1e-12 * t_turn)
        t_f, D_f, _ = _integrate_free(
            truth, t_release, tr[-1], truth.contact_gap * 1.02, h_ret, speed, tr[j:], +1
        )
        gap_r[j : j + t_f.size] = D_f
    time = np.concatenate([ta, tr])
    height = np.concatenate([h_app(ta), h_r])
    gap = np.concatenate([gap_a, gap_r])
    force = k * (gap - height)  # tip = wall + gap; deflection = tip - base
    seg = np.concatenate([np.zeros(n, int), np.ones(n, int)])
    return Curve(truth, speed, time, height, gap, force, seg, {"t_contact": t_hit})


def measured(curve: Curve, seed: int):
    """The instrument's view: (force [N], height column [m]) with noise, baseline and offsets."""
    t = curve.truth
    rng = np.random.default_rng(seed)
    f = (
        curve.force
        + t.baseline_offset
        + t.baseline_tilt * (curve.height - t.start_gap)
        + rng.normal(0.0, t.noise, curve.force.size)
    )
    return f, curve.height + t.height_offset


def write_tab(curve: Curve, path, seed: int) -> Path:
    """Write ``curve`` (noise draw ``seed``) as an afmformats .tab file, by afmformats."""
    import afmformats

    t = curve.truth
    force, height = measured(curve, seed)
    n = curve.time.size
    rate = (n / 2) / (curve.time[n // 2] - curve.time[0]) if n > 2 else 1.0
    data = {
        "force": force,
        "height (measured)": height,
        "height (piezo)": height,
        "segment": curve.segment.astype(bool),
        "time": curve.time,
    }
    meta = {
        "spring constant": t.spring_constant,
        "sensitivity": 50e-9,
        "rate approach": rate,
        "rate retract": rate,
        "speed approach": curve.speed,
        "speed retract": curve.speed,
        "point count": n,
        "imaging mode": "force-distance",
        "feedback mode": "contact",
        "enum": 0,
        "duration": float(np.ptp(curve.time)),
        "z range": float(np.ptp(height)),
        "software": "ehd_pipeline tests/_truth.py",
        "instrument": "independent truth generator",
        "path": str(path),
    }
    fd = afmformats.AFMForceDistance(data=data, metadata=meta, diskcache=False)
    path = Path(path)
    fd.export_data(path, fmt="tab")
    return path


def with_(truth: Truth, **changes) -> Truth:
    return replace(truth, **changes)


# ----------------------------------------------------------------------------- EHD truth
@dataclass(frozen=True)
class EhdTruth:
    """A soft wall probed by a colloid on a cantilever (SI units; the issue's test case)."""

    youngs_modulus: float = 200e3
    poisson_ratio: float = 0.5
    layer_thickness: float | None = None  # None: half-space; else bonded layer
    radius: float = 10e-6
    spring_constant: float = 0.5
    viscosity: float = 8.9e-4
    noise: float = 10e-12
    baseline_offset: float = -50e-12
    baseline_tilt: float = 1e-5  # N per m of base height
    height_offset: float = 7.5e-6
    start_gap: float = 2.0e-6
    turn_gap: float = 10e-9  # the drive reverses at this central gap
    points_per_segment: int = 2000
    #: converged reference: finer than the fit (48 nodes, rtol 1e-4); on clean data the fit's
    #: model at the true parameters differs from it by < 0.03 noise units rms
    grid_points: int = 120
    rtol: float = 1e-6


@functools.lru_cache(maxsize=8)
def ehd_truth_curve(truth: EhdTruth, speed: float) -> Curve:
    """Approach and retract from the project's EHD solver on a fine grid (the reference)."""
    from ehd_pipeline import solve
    from ehd_pipeline.solver import Scene

    wall = {
        "model": "half_space" if truth.layer_thickness is None else "layer",
        "youngs_modulus": truth.youngs_modulus,
        "poisson_ratio": truth.poisson_ratio,
    }
    if truth.layer_thickness is not None:
        wall["thickness"] = truth.layer_thickness
    scene = {
        "probe": {"radius": truth.radius},
        "fluid": {"viscosity": truth.viscosity},
        "wall": wall,
        "spring": {"stiffness": truth.spring_constant},
        "drive": {
            "start_separation": truth.start_gap,
            "velocity": speed,
            "turn": {"central_gap": truth.turn_gap},
            "stop": {"separation": truth.start_gap},
        },
        "numerics": {"grid_points": truth.grid_points, "rtol": truth.rtol, "save_profiles": False},
    }
    res = solve(Scene.from_dict(scene))
    if not res.success:
        raise RuntimeError(f"EHD truth solve failed at {speed} m/s: {res.status}: {res.message}")
    t_turn = float(res.t[int(np.argmin(res.Z))])
    n = truth.points_per_segment
    t = np.concatenate(
        [
            np.linspace(res.t[0], t_turn, n, endpoint=False),
            np.linspace(t_turn, res.t[-1], n + 1)[1:],
        ]
    )
    Z = np.interp(t, res.t, res.Z)  # base position relative to the undeformed wall
    # monotone cubic in time (linear interpolation between the solver's steps biased a fit
    # of E by ~0.05 %, 0.7 of its error with the whole approach fitted)
    from scipy.interpolate import PchipInterpolator

    tu, iu = np.unique(np.asarray(res.t), return_index=True)
    F = PchipInterpolator(tu, np.asarray(res.F)[iu])(t)
    D = Z + F / truth.spring_constant  # apex relative to the undeformed wall
    seg = (t > t_turn).astype(int)
    return Curve(
        Truth(
            spring_constant=truth.spring_constant,
            noise=truth.noise,
            baseline_offset=truth.baseline_offset,
            baseline_tilt=truth.baseline_tilt,
            height_offset=truth.height_offset,
            start_gap=truth.start_gap,
        ),
        speed,
        t,
        Z,
        D,
        F,
        seg,
        {
            "solver_steps": int(res.t.size),
            "min_gap": float(np.min(D)),
            "central_deformation": float(np.max(res.w0)) if res.w0 is not None else None,
        },
    )
