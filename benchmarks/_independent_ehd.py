"""An independent axisymmetric EHD solver, written as a cross-check of ``ehd_pipeline.solver``.

It solves the same physical model with different numerics and shares no code with
the package (nothing of ``ehd_pipeline`` is imported):

* lubrication (Reynolds) equation for a Newtonian fluid with no slip,
  ``dh/dt = (1/(12 mu r)) d/dr(r h^3 dp/dr)``, discretised by a **P1 Galerkin finite
  element** method in ``r`` (consistent ``r``-weighted mass matrix, element
  conductances ``int r h^3 dr`` by 4-point Gauss-Legendre with the exact parabola);
* gap ``h = D + r^2/(2R) + w``, ``w > 0`` pushes the wall away;
* Boussinesq deformation of an elastic half-space,
  ``w(r) = 4 (1-nu^2)/(pi E) int p(s) s/(r+s) K(2 sqrt(r s)/(r+s)) ds``, as a dense
  matrix acting on the piecewise-linear pressure: elements away from the field
  point by 16-point Gauss-Legendre, the two elements touching it (log singularity
  at an end) by tanh-sinh quadrature with the distance to the end computed
  without cancellation (``K`` through ``scipy.special.ellipkm1`` of the
  complementary parameter ``((r-s)/(r+s))^2``);
* a spring ``D = Z + F/k`` with ``Z = Z0 - v t``, ``F = 2 pi int p r dr`` (``k = inf``:
  prescribed ``D = Z``);
* the state is the nodal pressure; differentiating ``h`` in time gives the linear
  ODE system ``A dp/dt = v q - K(h) p`` with a constant matrix ``A`` (factored once),
  integrated by ``scipy.integrate.solve_ivp`` (BDF or Radau, analytic dense Jacobian) from
  rest (``p = 0``) to the event ``h(0, t) = h_stop`` (root of the dense output).

The outer boundary is ``p(r_max) = 0``; for a rigid sphere this truncation lowers the
force by about ``2 D / h(r_max)`` relative, so ``r_max`` is chosen large (hundreds of
contact radii) and checked by doubling. The grid is ``r = c sinh(beta xi)`` on a
uniform ``xi`` (nested when the element count doubles, for Richardson extrapolation).

All quantities are SI (m, Pa, Pa s, N, s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, special
from scipy.integrate import solve_ivp

__all__ = [
    "Case",
    "Result",
    "sinh_grid",
    "influence_matrix",
    "solve",
    "COLLOID",
    "SFA",
]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)
_GL_U = 0.5 * (_GL_NODES + 1.0)  # on [0, 1]
_GL_W = 0.5 * _GL_WEIGHTS
_G4_NODES, _G4_WEIGHTS = np.polynomial.legendre.leggauss(4)
_G4_U = 0.5 * (_G4_NODES + 1.0)
_G4_W = 0.5 * _G4_WEIGHTS


def _tanh_sinh(step: float = 1.0 / 16.0, t_max: float = 4.0):
    """Tanh-sinh rule on [0, 1]: distances to the left and right ends and the weights.

    The two distances are returned separately (each accurate near its end) so that a
    log singularity at either end can be evaluated without cancellation.
    """
    t = np.arange(-t_max, t_max + 0.5 * step, step)
    s = 0.5 * math.pi * np.sinh(t)
    left = special.expit(2.0 * s)  # u
    right = special.expit(-2.0 * s)  # 1 - u
    weight = step * 0.5 * math.pi * np.cosh(t) / np.cosh(s) ** 2 * 0.5
    keep = (left > 0.0) & (right > 0.0) & (weight > 0.0)
    return left[keep], right[keep], weight[keep]


_TS_LEFT, _TS_RIGHT, _TS_W = _tanh_sinh()


def _kernel(r, s, diff):
    """``s/(r+s) K(k)`` with ``k = 2 sqrt(r s)/(r+s)``, given ``diff = r - s`` accurately.

    ``K`` is evaluated from the complementary parameter ``m1 = 1 - k^2 = (diff/(r+s))^2``
    (``scipy.special.ellipkm1``), precise also where ``s`` is close to ``r``.
    """
    tot = r + s
    m1 = (diff / tot) ** 2
    return s / tot * special.ellipkm1(m1)


def sinh_grid(
    n_elements: int, r_max: float, r_core: float, extend_to: float | None = None
) -> np.ndarray:
    """Nodes ``r = r_core sinh(beta xi)`` on a uniform ``xi`` in [0, 1], ``r(1) = r_max``.

    Parameters
    ----------
    n_elements : int
        Number of elements (``n_elements + 1`` nodes, the first at ``r = 0``).
    r_max : float
        Outer radius [m] (``p = 0`` there).
    r_core : float
        Length [m] below which the spacing is nearly uniform (``beta r_core/n``); beyond
        it the spacing grows geometrically.
    extend_to : float, optional
        Continue the same mapping and ``xi`` step beyond ``r_max`` up to this radius [m]
        (the last node moved onto it): the nodes up to ``r_max`` are unchanged, so a
        larger domain is compared on the same inner grid.
    """
    beta = math.asinh(r_max / r_core)
    xi = np.linspace(0.0, 1.0, n_elements + 1)
    r = r_core * np.sinh(beta * xi)
    r[-1] = r_max
    if extend_to is not None and extend_to > r_max:
        xi_end = math.asinh(extend_to / r_core) / beta
        extra = max(1, round((xi_end - 1.0) * n_elements))
        outer = r_core * np.sinh(beta * (1.0 + np.arange(1, extra + 1) / n_elements))
        outer[-1] = extend_to
        r = np.concatenate([r, outer])
    return r


def influence_matrix(
    r: np.ndarray, youngs_modulus: float, poisson_ratio: float, at: np.ndarray | None = None
) -> np.ndarray:
    """Deformation of the half-space at the nodes for piecewise-linear nodal pressure.

    Parameters
    ----------
    r : ndarray, shape (n+1,)
        Increasing nodes [m], ``r[0] = 0``; the pressure is the P1 interpolant of its
        nodal values on ``[0, r[-1]]`` and zero beyond (the last basis function is a
        half hat, so ``p = 1`` at every node is a uniform disc of radius ``r[-1]``).
    youngs_modulus, poisson_ratio : float
        ``E`` [Pa] and ``nu`` [-] of the half-space.
    at : ndarray, optional
        Field points [m] (default: the nodes ``r``); each must be a node or lie
        beyond ``r[-1]`` (inside an element the log singularity is not handled).

    Returns
    -------
    ndarray, shape (len(at), n+1)
        ``C`` with ``w(at_i) = sum_j C[i, j] p_j`` [m/Pa].

    Raises
    ------
    ValueError
        A field point lies strictly inside an element.
    """
    r = np.asarray(r, dtype=float)
    n1 = r.size
    at = r if at is None else np.asarray(at, dtype=float)
    node = np.searchsorted(r, at)
    for x, j in zip(at, node):
        if x < r[-1] and r[j] != x:
            raise ValueError(f"field point {x!r} m is inside an element; use a node")
    a, b = r[:-1], r[1:]
    length = b - a
    pref = 4.0 * (1.0 - poisson_ratio**2) / (math.pi * youngs_modulus)
    c = np.zeros((at.size, n1))
    # regular quadrature points of every element, shape (elements, 16)
    s_gl = a[:, None] + length[:, None] * _GL_U[None, :]
    phi1_gl = np.broadcast_to(_GL_U, s_gl.shape)  # (s - a)/L
    w_gl = length[:, None] * _GL_W[None, :]
    for i, (ri, j) in enumerate(zip(at, node)):
        if ri == 0.0:  # s/(0+s) K(0) = pi/2 everywhere
            val = np.full(s_gl.shape, 0.5 * math.pi)
        else:
            val = _kernel(ri, s_gl, ri - s_gl)
        i1 = (w_gl * val * phi1_gl).sum(axis=1)
        i0 = (w_gl * val).sum(axis=1) - i1
        for e in (j - 1, j):  # elements with r_i at an end: tanh-sinh, exact distances
            if e < 0 or e >= n1 - 1 or j >= n1:
                continue
            le = length[e]
            s = a[e] + le * _TS_LEFT
            if ri == 0.0:
                val = np.full(s.shape, 0.5 * math.pi)
            elif e == j:  # r_i = left end a[e]: r - s = -L u
                val = _kernel(ri, s, -le * _TS_LEFT)
            else:  # r_i = right end b[e]: r - s = L (1 - u)
                val = _kernel(ri, s, le * _TS_RIGHT)
            wv = le * _TS_W * val
            i1[e] = (wv * _TS_LEFT).sum()
            i0[e] = (wv * _TS_RIGHT).sum()
        c[i, :-1] += i0
        c[i, 1:] += i1
    return pref * c


@dataclass(frozen=True)
class Case:
    """One benchmark approach (SI units).

    Attributes
    ----------
    name : str
    radius : float
        Sphere radius ``R`` [m].
    viscosity : float
        ``mu`` [Pa s].
    youngs_modulus, poisson_ratio : float
        Half-space ``E`` [Pa] (finite; the rigid limit is approached by a large ``E``)
        and ``nu`` [-].
    stiffness : float
        Spring ``k`` [N/m] (``inf``: prescribed ``D = Z``).
    velocity : float
        Approach speed ``v`` [m/s] of the spring base, ``Z = Z0 - v t``.
    start_separation : float
        ``Z0 = D(0)`` [m]; at rest at ``t = 0``.
    stop_gap : float
        Central gap ``h(0)`` [m] at which the run stops.
    """

    name: str
    radius: float
    viscosity: float
    youngs_modulus: float
    poisson_ratio: float
    stiffness: float
    velocity: float
    start_separation: float
    stop_gap: float

    @property
    def contact_length(self) -> float:
        """``sqrt(2 R h_stop)`` [m]: the radial scale of the gap at the stop."""
        return math.sqrt(2.0 * self.radius * self.stop_gap)


COLLOID = Case("colloid probe", 5e-6, 0.89e-3, 1e6, 0.5, 1.0, 1e-3, 400e-9, 20e-9)
SFA = Case("SFA", 2e-2, 0.89e-3, 5e6, 0.5, 100.0, 1e-7, 1e-6, 20e-9)


@dataclass(frozen=True)
class Result:
    """The state at the stop.

    Attributes
    ----------
    force : float
        ``F`` [N] at ``h(0) = h_stop``.
    w0 : float
        Central deformation ``w(0)`` [m] there.
    separation : float
        ``D`` [m] there.
    time : float
        Stop time [s].
    n_elements : int
    r_max : float
        Outer radius [m].
    rtol : float
    steps, rhs_evaluations, jacobians : int
        Cost counters of ``solve_ivp``.
    """

    force: float
    w0: float
    separation: float
    time: float
    n_elements: int
    r_max: float
    rtol: float
    steps: int
    rhs_evaluations: int
    jacobians: int


def _mass(r):
    """Consistent ``int phi_i phi_j r dr`` (tridiagonal, as diagonal and off-diagonal)."""
    a, b = r[:-1], r[1:]
    length = b - a
    diag = np.zeros(r.size)
    diag[:-1] += length * (3 * a + b) / 12.0
    diag[1:] += length * (a + 3 * b) / 12.0
    off = length * (a + b) / 12.0
    return diag, off


def solve(
    case: Case,
    n_elements: int,
    r_max: float,
    *,
    r_core: float | None = None,
    rtol: float = 1e-10,
    matrix: np.ndarray | None = None,
    method: str = "BDF",
    grid: np.ndarray | None = None,
) -> Result:
    """Approach from rest to ``h(0) = h_stop``; return the force and central deformation.

    Parameters
    ----------
    case : Case
    n_elements : int
        Elements of the ``sinh`` grid on ``[0, r_max]``.
    r_max : float
        Outer radius [m] (``p = 0`` there).
    r_core : float, optional
        Core length of :func:`sinh_grid` [m]; default ``case.contact_length``.
    rtol : float
        Relative tolerance of the integrator (``atol = 1e-3 rtol`` times the Taylor
        pressure scale ``3 mu R v / h_stop^2``).
    matrix : ndarray, optional
        The :func:`influence_matrix` of this grid and wall (to reuse across runs).
    method : str
        Implicit ``solve_ivp`` method: "BDF" (default; variable order 1-5) or "Radau"
        (order 5), both with the analytic Jacobian.
    grid : ndarray, optional
        Explicit nodes [m] (``grid[0] = 0``, ``grid[-1]`` the outer radius) instead of
        ``sinh_grid(n_elements, r_max, r_core)``; ``n_elements`` and ``r_max`` are then
        taken from it.

    Returns
    -------
    Result

    Raises
    ------
    RuntimeError
        The integration failed or ended before the stop gap was reached.

    Notes
    -----
    With a spring, ``A = G C + (2 pi/k) q q^T`` tends to a rank-one matrix as
    ``E -> inf``; the rigid limit is approached with ``E`` up to about 1e12 Pa here
    (1e13 Pa with k = 1 N/m fails on 400 elements for lack of conditioning).
    """
    r_core = case.contact_length if r_core is None else r_core
    if grid is None:
        r = sinh_grid(n_elements, r_max, r_core)
    else:
        r = np.asarray(grid, dtype=float)
        n_elements, r_max = r.size - 1, float(r[-1])
    n = n_elements  # unknowns p_0 .. p_{n-1}; p_n = 0
    if math.isinf(case.youngs_modulus):
        raise ValueError(
            "the pressure formulation needs a compliant wall: use a large finite E "
            "for the rigid limit"
        )
    if matrix is not None:
        cmat = matrix
    else:
        cmat = influence_matrix(r, case.youngs_modulus, case.poisson_ratio)
    cn = cmat[:, :n]
    diag, off = _mass(r)
    q = diag.copy()
    q[:-1] += off
    q[1:] += off  # q_j = int phi_j r dr
    qn = q[:n]
    # G_red @ C_n  (rows 0..n-1 of the tridiagonal mass times the dense C)
    gc = diag[:n, None] * cn[:n] + off[:n, None] * cn[1 : n + 1]
    gc[1:] += off[: n - 1, None] * cn[: n - 1]
    inv_k = 0.0 if math.isinf(case.stiffness) else 1.0 / case.stiffness
    amat = gc + 2.0 * math.pi * inv_k * np.outer(qn, qn)
    lu = linalg.lu_factor(amat)

    # scales: Taylor pressure at the stop and the drive time
    p_scale = 3.0 * case.viscosity * case.radius * case.velocity / case.stop_gap**2
    t_scale = (case.start_separation - case.stop_gap) / case.velocity
    a_el, b_el = r[:-1], r[1:]
    len_el = b_el - a_el
    rg = a_el[:, None] + len_el[:, None] * _G4_U[None, :]  # (n, 4) Gauss points
    psi1 = _G4_U[None, :]
    psi0 = 1.0 - psi1
    wg = (len_el[:, None] * _G4_W[None, :]) * rg / (12.0 * case.viscosity * len_el[:, None] ** 2)
    parab = rg**2 / (2.0 * case.radius)
    two_pi = 2.0 * math.pi

    def state(tau, y):
        p = y * p_scale
        w = cn @ p
        force = two_pi * (qn @ p)
        d = case.start_separation - case.velocity * tau * t_scale + force * inv_k
        return p, w, force, d

    def gap_at_gauss(w, d):
        return d + parab + w[:-1, None] * psi0 + w[1:, None] * psi1

    def rhs(tau, y):
        p, w, _, d = state(tau, y)
        hg = gap_at_gauss(w, d)
        cond = (wg * hg**3).sum(axis=1)  # element conductances [m^3/(Pa s)]
        pe = np.append(p, 0.0)
        flux = cond * (pe[:-1] - pe[1:])
        kp = flux.copy()
        kp[1:] -= flux[:-1]
        pdot = linalg.lu_solve(lu, case.velocity * qn - kp)
        return pdot * (t_scale / p_scale)

    def jac(tau, y):
        p, w, _, d = state(tau, y)
        hg = gap_at_gauss(w, d)
        cond = (wg * hg**3).sum(axis=1)
        h2 = 3.0 * wg * hg**2
        dc_d = h2.sum(axis=1)
        dc_w0 = (h2 * psi0).sum(axis=1)
        dc_w1 = (h2 * psi1).sum(axis=1)
        pe = np.append(p, 0.0)
        delta = pe[:-1] - pe[1:]
        dc = dc_w0[:, None] * cn[:-1] + dc_w1[:, None] * cn[1:]
        if inv_k:
            dc += np.outer(dc_d, two_pi * inv_k * qn)
        e = delta[:, None] * dc
        b = e.copy()
        b[1:] -= e[:-1]
        # stiffness matrix K (tridiagonal)
        idx = np.arange(n)
        b[idx, idx] += cond
        b[idx[1:], idx[1:]] += cond[:-1]
        b[idx[:-1], idx[1:]] -= cond[:-1]
        b[idx[1:], idx[:-1]] -= cond[:-1]
        return -linalg.lu_solve(lu, b) * t_scale

    def stop(tau, y):
        p = y * p_scale
        force = two_pi * (qn @ p)
        d = case.start_separation - case.velocity * tau * t_scale + force * inv_k
        return (d + cn[0] @ p - case.stop_gap) / case.stop_gap

    stop.terminal = True
    stop.direction = -1

    sol = solve_ivp(
        rhs,
        (0.0, 10.0),
        np.zeros(n),
        method=method,
        rtol=rtol,
        atol=rtol * 1e-3,
        jac=jac,
        events=stop,
    )
    if sol.status != 1 or not sol.t_events[0].size:
        raise RuntimeError(f"{case.name}: no stop reached ({sol.message})")
    tau_stop = sol.t_events[0][0]
    y_stop = sol.y_events[0][0]
    p, w, force, d = state(tau_stop, y_stop)
    return Result(
        force=float(force),
        w0=float(w[0]),
        separation=float(d),
        time=float(tau_stop * t_scale),
        n_elements=n_elements,
        r_max=float(r_max),
        rtol=rtol,
        steps=int(sol.t.size - 1),
        rhs_evaluations=int(sol.nfev),
        jacobians=int(sol.njev),
    )
