r"""Hydrodynamic drainage forces: Taylor (Reynolds) force, slip factors, cantilever drag.

Conventions (SI units)
----------------------
- ``D`` is the closest sphere-plane separation [m]; ``velocity`` is the
  **approach speed** :math:`V = -\,dD/dt` [m/s] (positive while the surfaces
  approach, negative on retraction).
- Forces are **positive when repulsive**: approach (``V > 0``) gives a positive
  drainage force, retraction a negative (attractive) one.

Taylor force
------------
Reynolds lubrication between a rigid sphere of radius ``R`` and a rigid plane,
``D << R``, no slip (Taylor; Chan & Horn 1985, J. Chem. Phys. 83, 5311):

.. math:: F_0 = \frac{6\pi\mu R^2 V}{D}.

Slip
----
With a Navier slip length ``b`` the force is :math:`F = f^* F_0`
(Vinogradova 1995, Langmuir 11, 2213), for equal slip on both surfaces

.. math:: f^*_{both} = \frac{D}{3b}\left[\left(1+\frac{D}{6b}\right)\ln\left(1+\frac{6b}{D}\right)-1\right]

and for one slipping surface (the other no-slip)

.. math:: f^*_{one} = \frac14\left\{1+\frac{3D}{2b}\left[\left(1+\frac{D}{4b}\right)
          \ln\left(1+\frac{4b}{D}\right)-1\right]\right\}.

These follow from the Reynolds equation with the flux mobilities
``m = 1 + 6b/h`` (both) and ``m = (h + 4b)/(h + b)`` (one), which is how the
EHD solver implements slip.  Limits: :math:`f^* = 1 - 2b/D + O(b^2)` (both)
and :math:`1 - b/D + O(b^2)` (one) for ``b << D``;
:math:`f^*_{both} \to (D/3b)[\ln(6b/D) - 1]` and :math:`f^*_{one} \to 1/4` for
``b >> D``.  Evaluated with a power series for small ``b/D`` and ``log1p``
otherwise, so there is no cancellation at ``b/D = 1e-8`` or ``1e8``.

Cantilever drag
---------------
The viscous drag on the cantilever beam adds to the force on the probe.  Two
forms: a constant drag coefficient, ``F = c V`` (far from the wall), and the
distance-dependent "equivalent sphere" model of Zhu, Attard & Neto
(Langmuir 27 (2011) 6701; see also Vinogradova et al. 2001, Rev. Sci. Instrum.
72, 2330, for the distance dependence of the beam drag), in which the beam is
a sphere of effective radius ``L_eff`` at an effective height ``H_eff`` above
the probe apex:

.. math:: F_c = \frac{6\pi\mu L_{eff}^2 V}{D + H_{eff}}.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = [
    "SLIP_WALLS",
    "taylor_force",
    "slip_factor",
    "slip_mobility",
    "cantilever_drag_force",
    "cantilever_drag_force_near_wall",
]

#: Accepted values of the ``walls`` argument of :func:`slip_factor`.
SLIP_WALLS = ("both", "one")

# series sum_{n>=1} (-1)^(n+1) x^(n-1) / (n (n+1)) = [(1 + 1/x) ln(1 + x) - 1]/x
_NSERIES = 16
_SERIES_COEF = np.array([(-1.0) ** (n + 1) / (n * (n + 1)) for n in range(1, _NSERIES + 1)])
_SERIES_X = 0.05  # below: series (truncation < 0.05^16/272 ~ 1e-23), above: log1p form


def _g(x):
    r""":math:`g(x) = [(1 + 1/x)\ln(1+x) - 1]/x`, stable for ``0 <= x <= inf``.

    ``g(0) = 1/2``; ``g(x) ~ (ln x - 1)/x`` as ``x -> inf``.
    """
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    small = x < _SERIES_X
    xs = x[small]
    # Horner evaluation of the series
    acc = np.zeros_like(xs)
    for c in _SERIES_COEF[::-1]:
        acc = acc * xs + c
    out[small] = acc
    xl = x[~small]
    finite = np.isfinite(xl)
    res = np.zeros_like(xl)
    xf = xl[finite]
    res[finite] = ((1.0 + 1.0 / xf) * np.log1p(xf) - 1.0) / xf
    out[~small] = res  # g(inf) = 0
    return out


def _check_nonneg(name, a):
    a = np.asarray(a, dtype=float)
    if np.any(np.isnan(a)) or np.any(a < 0):
        raise ParameterError(f"{name} must be >= 0 (SI units), got {a!r}")
    return a


def _check_pos(name, a):
    a = np.asarray(a, dtype=float)
    if np.any(~(a > 0)):
        raise ParameterError(f"{name} must be > 0 (SI units), got {a!r}")
    return a


def taylor_force(D, radius, viscosity, velocity):
    r"""Taylor (Reynolds) drainage force :math:`6\pi\mu R^2 V/D` [N], rigid, no slip.

    Parameters
    ----------
    D : float or array_like
        Sphere-plane separation [m], > 0, ``D << R``.
    radius : float
        Sphere radius ``R`` [m] (effective radius for two spheres).
    viscosity : float
        Dynamic viscosity :math:`\mu` [Pa s].
    velocity : float or array_like
        Approach speed :math:`V = -dD/dt` [m/s] (positive on approach).

    Returns
    -------
    float or ndarray
        Force [N], positive = repulsive (approach).
    """
    D = _check_pos("D (separation)", D)
    out = 6.0 * np.pi * float(viscosity) * float(radius) ** 2 * np.asarray(velocity, float) / D
    return out[()] if out.ndim == 0 else out


def slip_factor(D, slip_length, walls="both"):
    r"""Vinogradova's slip correction :math:`f^* = F/F_0` (dimensionless, in (0, 1]).

    Parameters
    ----------
    D : float or array_like
        Separation [m], > 0.
    slip_length : float or array_like
        Navier slip length ``b`` [m], >= 0 (``b = 0`` gives exactly 1;
        ``b = inf`` gives 0 for both walls and 1/4 for one wall).
    walls : {"both", "one"}
        Equal slip on both surfaces, or on one surface only.

    Returns
    -------
    float or ndarray
        The factor (see the module docstring for the formulas and source).
    """
    if walls not in SLIP_WALLS:
        raise ParameterError(f"walls must be 'both' or 'one', got {walls!r}")
    D = _check_pos("D (separation)", D)
    b = _check_nonneg("slip_length", slip_length)
    D, b = np.broadcast_arrays(D, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        if walls == "both":
            x = 6.0 * b / D
            out = 2.0 * _g(x)  # f = (2/x)[(1+1/x)ln(1+x) - 1]
        else:
            x = 4.0 * b / D
            out = 0.25 * (1.0 + 6.0 * _g(x))  # f = 1/4 {1 + (6/x)[...]}
    return out[()] if out.ndim == 0 else out


def slip_mobility(h, slip_length, walls="both"):
    r"""Flux mobility ``m(h)`` of the slip Reynolds equation (dimensionless).

    The volume flux per unit width of a film of thickness ``h`` under a
    pressure gradient is :math:`q = -m(h)\,h^3 p'/(12\mu)` with
    ``m = 1 + 6b/h`` (equal slip length ``b`` on both walls) or
    ``m = (h + 4b)/(h + b)`` (one slipping wall); ``m = 1`` for ``b = 0``
    (Vinogradova 1995).
    """
    if walls not in SLIP_WALLS:
        raise ParameterError(f"walls must be 'both' or 'one', got {walls!r}")
    h = _check_pos("h (film thickness)", h)
    b = _check_nonneg("slip_length", slip_length)
    out = 1.0 + 6.0 * b / h if walls == "both" else (h + 4.0 * b) / (h + b)
    out = np.asarray(out, dtype=float)
    return out[()] if out.ndim == 0 else out


def cantilever_drag_force(velocity, coefficient):
    r"""Constant-coefficient cantilever drag ``F = c V`` [N].

    Parameters
    ----------
    velocity : float or array_like
        Approach speed of the cantilever [m/s] (positive toward the wall).
    coefficient : float
        Drag coefficient ``c`` [N s/m], >= 0, e.g. from a fit of the force far
        from the wall at several speeds.

    Returns
    -------
    float or ndarray
        Force [N], positive = repulsive (opposing the approach).
    """
    c = float(coefficient)
    if not c >= 0:
        raise ParameterError(f"cantilever drag coefficient must be >= 0 N s/m, got {coefficient!r}")
    out = c * np.asarray(velocity, dtype=float)
    return out[()] if out.ndim == 0 else out


def cantilever_drag_force_near_wall(D, velocity, viscosity, effective_length, effective_height):
    r"""Distance-dependent cantilever drag :math:`6\pi\mu L_{eff}^2 V/(D + H_{eff})` [N].

    The "equivalent sphere" model of Zhu, Attard & Neto (Langmuir 27 (2011)
    6701): the beam drags like a sphere of radius ``effective_length`` whose
    apex is ``D + effective_height`` from the wall.  Far from the wall it
    tends to 0 like 1/D; fit ``L_eff`` and ``H_eff`` from the force measured
    with the probe far from the wall at several speeds.

    Parameters
    ----------
    D : float or array_like
        Probe-wall separation [m], >= 0.
    velocity : float or array_like
        Approach speed [m/s] (positive toward the wall).
    viscosity : float
        Dynamic viscosity [Pa s].
    effective_length, effective_height : float
        ``L_eff`` [m] and ``H_eff`` [m] (> 0), of the order of the beam length
        and of the tip height plus probe diameter.

    Returns
    -------
    float or ndarray
        Force [N], positive = repulsive.
    """
    D = _check_nonneg("D (separation)", D)
    L = float(_check_pos("effective_length", effective_length))
    H = float(_check_pos("effective_height", effective_height))
    out = 6.0 * np.pi * float(viscosity) * L**2 * np.asarray(velocity, float) / (D + H)
    return out[()] if out.ndim == 0 else out
