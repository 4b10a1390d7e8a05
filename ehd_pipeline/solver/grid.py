r"""The radial grid: non-uniform nodes, fine near the axis, stretched outward.

Nodes follow :math:`r = c\,\sinh(s)` on a uniform grid in ``s``: spacing
``c ds`` near the axis (uniform inner region up to ``r ~ c``) and relative
spacing ``ds`` outside (geometric stretching), which suits the self-similar
lubrication pressure :math:`p \propto (1 + r^2/2RD)^{-2}` over the whole
approach. The inner scale is tied to the smallest gap the run is expected to
reach, :math:`c = \sqrt{2 R D_{min}}/4` (nearly log-uniform nodes: measured
rigid force error 2e-4 at N = 25, 1.4e-5 at N = 100, second order), the outer radius to the start,
:math:`r_{max} = 12\sqrt{2 R D_{start}}` by default.

Truncation: the Reynolds operator (:mod:`.lubrication`) matches the outer
node to the rigid far-field solution (no slip :math:`p = 3\mu R\,(-\dot h)/h^2`,
with slip :math:`p = 6\mu R(-\dot h)\int_h^\infty ds/K(s)`) through a Robin
condition, which is exact for the parabolic gap of a rigid wall at any slip
length, and the force adds the analytic tail beyond ``r_max`` (no slip
:math:`2\pi R\,h(r_{max})\,p(r_{max})`); so a moderate domain suffices. Measured on the colloid-probe case (R = 5 um, k = 1 N/m,
1 mm/s, 400 -> 20 nm): doubling ``r_max`` from the default changes the final
force by 8e-7 (E = 1 MPa) and 7e-5 (E = 0.1 MPa, a dimple with
w0/h0 = 10), halving it by 8e-6 and 9e-5: below the default tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "make_grid", "expected_gaps"]


@dataclass(frozen=True, eq=False)
class Grid:
    r"""Radial nodes and finite-volume geometry (all read-only arrays, m and m^2).

    Attributes
    ----------
    r : ndarray (N,)
        Nodes [m], ``r[0] = 0``, ``r[-1] = r_max``.
    faces : ndarray (N+1,)
        Control-volume faces [m]: 0, midpoints, r_max.
    volumes : ndarray (N,)
        :math:`\int r\,dr` over each control volume [m^2] (fluid volume of a
        node = ``2 pi volumes[i] h[i]``).
    weights : ndarray (N,)
        :math:`\int \phi_i\,r\,dr` of the piecewise-linear hat functions [m^2]
        (force = ``2 pi weights @ p`` for piecewise-linear p vanishing beyond r_max).
    key : tuple
        Hashable identity (for caches of influence matrices).
    smooth_weights : ndarray (N,)
        Quadrature weights of :math:`\int f\,r\,dr` for a smooth function
        sampled at the nodes: the trapezoidal rule in the mapping variable ``s``
        (:math:`r = c\sinh s`), far more accurate than the hat weights for the
        peaked disjoining pressure (error 1.6e-4 instead of 8e-3 at N = 50).
        The hydrodynamic pressure keeps the hat weights: its finite-volume
        solution is consistent with them (their errors cancel to 1e-5).
    """

    r: np.ndarray
    faces: np.ndarray
    volumes: np.ndarray
    weights: np.ndarray
    key: tuple
    smooth_weights: np.ndarray = None

    @property
    def n(self) -> int:
        return self.r.size

    @property
    def r_max(self) -> float:
        return float(self.r[-1])


def _ro(a):
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


def grid_from_nodes(r) -> Grid:
    """A :class:`Grid` on given nodes (r[0] = 0, strictly increasing) [m]."""
    r = np.array(r, dtype=float)
    if r.ndim != 1 or r.size < 3 or r[0] != 0.0 or np.any(np.diff(r) <= 0):
        raise ValueError("grid nodes must be 1-D, start at 0 and increase strictly")
    faces = np.concatenate([[0.0], 0.5 * (r[1:] + r[:-1]), [r[-1]]])
    volumes = 0.5 * (faces[1:] ** 2 - faces[:-1] ** 2)
    # hat-function weights: int phi_i r dr, exact for linear p
    a, b = r[:-1], r[1:]
    d = b - a
    left = d * (2 * a + b) / 6.0  # contribution of panel [a, b] to node a
    right = d * (a + 2 * b) / 6.0  # ... to node b
    weights = np.zeros_like(r)
    weights[:-1] += left
    weights[1:] += right
    key = ("nodes", r.size, hash(r.tobytes()))
    return Grid(_ro(r), _ro(faces), _ro(volumes), _ro(weights), key, _ro(weights))


def make_grid(radius, fine_gap, start_gap, n, r_max=None) -> Grid:
    """The default sinh-stretched grid.

    Parameters
    ----------
    radius : float
        Sphere radius R [m].
    fine_gap : float
        Smallest gap expected [m]; sets the inner scale ``c = sqrt(2 R fine_gap)``.
    start_gap : float
        Largest gap [m]; sets ``r_max = 12 sqrt(2 R start_gap)`` unless given.
    n : int
        Number of nodes.
    r_max : float, optional
        Outer radius [m].
    """
    radius, fine_gap, start_gap = float(radius), float(fine_gap), float(start_gap)
    c = 0.25 * math.sqrt(2.0 * radius * fine_gap)
    if r_max is None:
        r_max = 12.0 * math.sqrt(2.0 * radius * max(start_gap, fine_gap))
    r_max = float(r_max)
    c = min(c, r_max / 4.0)
    smax = math.asinh(r_max / c)
    s = np.linspace(0.0, smax, int(n))
    r = c * np.sinh(s)
    r[0] = 0.0
    r[-1] = r_max
    g = grid_from_nodes(r)
    key = ("sinh", int(n), round(c, 18), round(r_max, 18))
    ds = smax / (int(n) - 1)
    smooth = ds * c * c * np.sinh(s) * np.cosh(s)
    smooth[-1] *= 0.5
    return Grid(g.r, g.faces, g.volumes, g.weights, key, _ro(smooth))


def expected_gaps(scene):
    """(fine_gap, start_gap) [m]: the smallest and the largest gap a scene is expected
    to span (they set the grid's inner scale and outer radius)."""
    dr = scene.drive
    if dr.kind == "table":
        start = max(dr.table_position)
        low = min(dr.table_position)
    else:
        start = dr.start_separation
        low = None
    cands = []
    highs = [start]
    for cond in (dr.turn, dr.stop):
        if cond is None:
            continue
        for k in ("central_gap", "minimum_gap", "separation"):
            v = getattr(cond, k)
            if v is not None:
                (cands if v < start else highs).append(v)
    if low is not None and low > 0:  # with a spring the base may go below 0
        cands.append(low)
    acc = getattr(dr, "acceleration", None)
    if (
        dr.kind == "velocity"
        and acc is not None
        and dr.stop is not None
        and dr.stop.time is not None
    ):
        T = dr.stop.time  # Z(t) = Z0 - v t - a t^2/2 up to the time stop
        ends = [T] + ([-dr.velocity / acc] if 0 < -dr.velocity / acc < T else [])
        for te in ends:
            z = start - (dr.velocity + 0.5 * acc * te) * te
            if z > start:
                highs.append(z)
    if dr.kind == "velocity" and dr.velocity < 0:  # retraction from the start
        fine = start
        if dr.stop is not None and dr.stop.time is not None:
            highs.append(start + abs(dr.velocity) * dr.stop.time)
    else:
        fine = min(cands) if cands else 0.05 * start
    osc = getattr(dr, "oscillation", None)
    if osc is not None:  # the oscillation reaches A below and above the base
        fine = max(min(fine, start) - osc.amplitude, 0.5 * min(fine, start))
        highs.append(max(highs) + osc.amplitude)
    high = max(highs)
    fine = max(min(fine, high), 1e-3 * high)
    return fine, high
