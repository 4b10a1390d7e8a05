r"""Closed-form references the EHD solver is validated against (SI units).

Geometry and signs as in the solver: a sphere of radius ``R`` at closest
distance ``D`` from a wall, film thickness :math:`h = D + r^2/(2R) + w`,
``w > 0`` into the wall, approach speed :math:`V = -dD/dt > 0`, forces and
pressures positive when repulsive.  Elastic constants: Young's modulus ``E``,
Poisson ratio :math:`\nu`, :math:`E^* = E/(1-\nu^2)`,
:math:`\theta = (1-\nu^2)/(\pi E)`, shear modulus :math:`G = E/(2(1+\nu))`.

Contents
--------
- Rigid lubrication: Taylor force and Vinogradova slip factors (re-exported
  from :mod:`.hydrodynamics`), the rigid Reynolds pressure
  :math:`p_0 = 3\mu R V/h_0^2` (Chan & Horn 1985).
- Small deformation of a half-space (first order in
  :math:`\varepsilon = 4\theta\mu V R^{3/2}/D^{5/2}`):
  :math:`F/F_0 = 1 - \varepsilon[6.9853 + 3.0832\,D\dot V/V^2]` and the
  central deformation under the rigid pressure :math:`w_0/D = 5.234\,\varepsilon`
  (perturbation expansion of the soft-lubrication problem, cf. Davis,
  Serayssol & Hinch 1986, J. Fluid Mech. 163, 479; the constants are
  re-derived numerically in ``tests/physics/test_reference.py``;
  :math:`5.234 = 3\sqrt2\pi^2/8` exactly).
- Thin bonded layers: compressible (Winkler) and incompressible limits and
  their first-order force corrections (Skotheim & Mahadevan 2005, Phys.
  Fluids 17, 092101; Wang & Frechette; the force ratios follow from the same
  perturbation expansion).
- Contact mechanics (Johnson, *Contact Mechanics*, 1985, §3.4):
  uniform pressure on a disk (exact, with complete elliptic integrals), Hertz
  pressure and displacement, and the half-space response to a Gaussian
  pressure (closed form via the Hankel transform).
- A numerical Hankel-space reference for the bonded layer
  (:func:`layer_displacement_hankel`), for any thickness.
"""

from __future__ import annotations

import numpy as np
from scipy import integrate, special

from ..errors import ParameterError
from .hydrodynamics import slip_factor, taylor_force

__all__ = [
    "taylor_force",
    "slip_factor",
    "SMALL_DEFORMATION_FORCE_COEFFICIENT",
    "SMALL_DEFORMATION_ACCELERATION_COEFFICIENT",
    "CENTRAL_DEFORMATION_COEFFICIENT",
    "rigid_reynolds_pressure",
    "deformation_parameter",
    "small_deformation_force_ratio",
    "small_deformation_central_deformation",
    "winkler_compliance",
    "winkler_displacement",
    "winkler_force_ratio",
    "shear_modulus",
    "incompressible_layer_displacement",
    "incompressible_layer_force_ratio",
    "uniform_disk_displacement",
    "hertz_pressure",
    "hertz_displacement",
    "gaussian_pressure_displacement",
    "layer_displacement_hankel",
]

#: 6.9853: first-order force coefficient at constant approach speed.
SMALL_DEFORMATION_FORCE_COEFFICIENT = 6.9853
#: 3.0832: coefficient of the acceleration term :math:`D\dot V/V^2`.
SMALL_DEFORMATION_ACCELERATION_COEFFICIENT = 3.0832
#: :math:`3\sqrt2\pi^2/8 = 5.23415`: central deformation :math:`w_0/(D\varepsilon)`
#: under the rigid Reynolds pressure (exact: :math:`w_0 = 2\pi\theta\int_0^\infty p_0\,dr`).
CENTRAL_DEFORMATION_COEFFICIENT = 3.0 * np.sqrt(2.0) * np.pi**2 / 8.0


def _scalar_out(x):
    x = np.asarray(x, dtype=float)
    return x[()] if x.ndim == 0 else x


def _elastic(youngs_modulus, poisson_ratio):
    E = float(youngs_modulus)
    nu = float(poisson_ratio)
    if not E > 0:
        raise ParameterError(f"youngs_modulus must be > 0 Pa, got {youngs_modulus!r}")
    if not -1.0 < nu <= 0.5 + 1e-12:
        raise ParameterError(f"poisson_ratio must satisfy -1 < nu <= 0.5, got {poisson_ratio!r}")
    return E, min(nu, 0.5)


def rigid_reynolds_pressure(r, D, radius, viscosity, velocity):
    r"""Rigid-wall Reynolds pressure :math:`p_0(r) = 3\mu R V/(D + r^2/2R)^2` [Pa].

    Parabolic gap, no slip, quasi-steady, ``D << R`` (Chan & Horn 1985).  Its
    integral :math:`2\pi\int p_0 r\,dr` is the Taylor force.
    """
    r = np.asarray(r, dtype=float)
    R = float(radius)
    return _scalar_out(
        3.0 * viscosity * R * np.asarray(velocity, float) / (D + r * r / (2 * R)) ** 2
    )


def deformation_parameter(D, radius, viscosity, velocity, youngs_modulus, poisson_ratio):
    r"""Small-deformation parameter :math:`\varepsilon = 4\theta\mu V R^{3/2}/D^{5/2}` [-],
    :math:`\theta = (1-\nu^2)/(\pi E)`; the expansions below hold for :math:`\varepsilon \ll 1`."""
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    theta = (1.0 - nu * nu) / (np.pi * E)
    D = np.asarray(D, dtype=float)
    return _scalar_out(
        4.0 * theta * viscosity * np.asarray(velocity, float) * float(radius) ** 1.5 / D**2.5
    )


def small_deformation_force_ratio(
    D, radius, viscosity, velocity, youngs_modulus, poisson_ratio, acceleration=0.0
):
    r"""First-order force ratio :math:`F/F_0 = 1 - \varepsilon[6.9853 + 3.0832\,D\dot V/V^2]`.

    Elastic half-space, no slip, :math:`\varepsilon \ll 1`.  ``acceleration``
    is :math:`\dot V = dV/dt` [m/s^2] of the approach speed (0 at constant
    speed).  :math:`F_0` is the Taylor force at the same ``D`` and ``V``.
    """
    eps = deformation_parameter(D, radius, viscosity, velocity, youngs_modulus, poisson_ratio)
    V = np.asarray(velocity, dtype=float)
    D = np.asarray(D, dtype=float)
    corr = (
        SMALL_DEFORMATION_FORCE_COEFFICIENT
        + SMALL_DEFORMATION_ACCELERATION_COEFFICIENT * D * acceleration / V**2
    )
    return _scalar_out(1.0 - eps * corr)


def small_deformation_central_deformation(
    D, radius, viscosity, velocity, youngs_modulus, poisson_ratio
):
    r"""Central deformation of a half-space under the rigid pressure,
    :math:`w_0 = 5.234\,\varepsilon D` [m] (exactly :math:`3\sqrt2\pi^2/8`)."""
    eps = deformation_parameter(D, radius, viscosity, velocity, youngs_modulus, poisson_ratio)
    return _scalar_out(CENTRAL_DEFORMATION_COEFFICIENT * eps * np.asarray(D, float))


# ----------------------------------------------------------------------------- thin layers
def winkler_compliance(thickness, youngs_modulus, poisson_ratio):
    r"""Winkler (thin compressible layer) compliance
    :math:`\Lambda = H(1+\nu)(1-2\nu)/(E(1-\nu))` [m/Pa]: ``w = Lambda p``.

    Thin layer bonded to a rigid substrate, :math:`H \ll` the pressure's
    length scale, :math:`\nu` not close to 1/2 (the next correction is
    :math:`O(H^2\nabla^2)`, and dominates when :math:`1-2\nu \lesssim (H/a)^2`).
    """
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    return float(thickness) * (1 + nu) * (1 - 2 * nu) / (E * (1 - nu))


def winkler_displacement(pressure, thickness, youngs_modulus, poisson_ratio):
    r"""Winkler displacement :math:`w = \Lambda p` [m] (see :func:`winkler_compliance`)."""
    return _scalar_out(
        winkler_compliance(thickness, youngs_modulus, poisson_ratio) * np.asarray(pressure, float)
    )


def winkler_force_ratio(D, radius, viscosity, velocity, thickness, youngs_modulus, poisson_ratio):
    r"""First-order force ratio on a Winkler layer at constant speed,
    :math:`F/F_0 = 1 - \tfrac{12}{5}\mu R\Lambda V/D^3` (small correction)."""
    lam = winkler_compliance(thickness, youngs_modulus, poisson_ratio)
    D = np.asarray(D, dtype=float)
    return _scalar_out(
        1.0 - 12.0 / 5.0 * viscosity * float(radius) * lam * np.asarray(velocity, float) / D**3
    )


def shear_modulus(youngs_modulus, poisson_ratio):
    r"""Shear modulus :math:`G = E/(2(1+\nu))` [Pa]."""
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    return E / (2.0 * (1.0 + nu))


def incompressible_layer_displacement(laplacian_pressure, thickness, shear_mod):
    r"""Thin incompressible bonded layer: :math:`w = -(H^3/(3G))\nabla^2 p` [m].

    ``laplacian_pressure`` is :math:`\nabla^2 p = p'' + p'/r` [Pa/m^2];
    valid for :math:`\nu = 1/2` and :math:`H \ll` the pressure's length scale
    (relative correction :math:`O((H/a)^2)`).
    """
    return _scalar_out(
        -(float(thickness) ** 3) / (3.0 * float(shear_mod)) * np.asarray(laplacian_pressure, float)
    )


def incompressible_layer_force_ratio(D, viscosity, velocity, thickness, shear_mod):
    r"""First-order force ratio on a thin incompressible layer at constant speed,
    :math:`F/F_0 = 1 - \tfrac{32}{35}\mu H^3 V/(G D^4)`."""
    D = np.asarray(D, dtype=float)
    return _scalar_out(
        1.0
        - 32.0
        / 35.0
        * viscosity
        * float(thickness) ** 3
        * np.asarray(velocity, float)
        / (float(shear_mod) * D**4)
    )


# ----------------------------------------------------------------------------- contact mechanics
def uniform_disk_displacement(r, disk_radius, pressure, youngs_modulus, poisson_ratio):
    r"""Half-space displacement under a uniform pressure ``p`` on a disk of radius ``a`` [m].

    Johnson (1985) §3.4(a), with complete elliptic integrals of
    parameter ``m``:

    - inside, :math:`r \le a`: :math:`w = \frac{4(1-\nu^2)pa}{\pi E}\,\mathbf E(r^2/a^2)`;
    - outside: :math:`w = \frac{4(1-\nu^2)pr}{\pi E}\left[\mathbf E(a^2/r^2)
      - (1 - a^2/r^2)\mathbf K(a^2/r^2)\right]`.

    Centre :math:`2(1-\nu^2)pa/E`, edge :math:`4(1-\nu^2)pa/(\pi E)`.
    """
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    r = np.asarray(r, dtype=float)
    a = float(disk_radius)
    c = 4.0 * (1.0 - nu * nu) * pressure / (np.pi * E)
    inside = r <= a
    out = np.empty_like(r)
    out[inside] = c * a * special.ellipe((r[inside] / a) ** 2)
    ro = r[~inside]
    m = (a / ro) ** 2
    out[~inside] = c * ro * (special.ellipe(m) - (1.0 - m) * special.ellipk(m))
    return _scalar_out(out)


def hertz_pressure(r, contact_radius, peak_pressure):
    r"""Hertz pressure :math:`p_0\sqrt{1 - r^2/a^2}` for ``r < a``, 0 outside [Pa]."""
    r = np.asarray(r, dtype=float)
    a = float(contact_radius)
    return _scalar_out(peak_pressure * np.sqrt(np.clip(1.0 - (r / a) ** 2, 0.0, None)))


def hertz_displacement(r, contact_radius, peak_pressure, youngs_modulus, poisson_ratio):
    r"""Half-space displacement under the Hertz pressure [m] (Johnson 1985, §3.4(b)).

    Inside (:math:`r \le a`): :math:`w = \pi p_0 (2a^2 - r^2)/(4aE^*)`;
    outside: :math:`w = \frac{p_0}{2aE^*}\left[(2a^2 - r^2)\arcsin(a/r)
    + a\sqrt{r^2 - a^2}\right]`.
    """
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    estar = E / (1.0 - nu * nu)
    r = np.asarray(r, dtype=float)
    a = float(contact_radius)
    out = np.empty_like(r)
    inside = r <= a
    out[inside] = np.pi * peak_pressure * (2 * a * a - r[inside] ** 2) / (4 * a * estar)
    ro = r[~inside]
    out[~inside] = (
        peak_pressure
        / (2 * a * estar)
        * ((2 * a * a - ro**2) * np.arcsin(a / ro) + a * np.sqrt(ro**2 - a * a))
    )
    return _scalar_out(out)


def gaussian_pressure_displacement(r, width, peak_pressure, youngs_modulus, poisson_ratio):
    r"""Half-space displacement under :math:`p = p_0 e^{-r^2/c^2}` [m].

    With the Hankel transform :math:`\hat p = p_0 (c^2/2) e^{-k^2c^2/4}` and
    :math:`w = \frac{2(1-\nu^2)}{E}\int_0^\infty \hat p(k)J_0(kr)\,dk`
    (Gradshteyn & Ryzhik 6.618.1):

    .. math:: w(r) = \frac{1-\nu^2}{E}\,\sqrt\pi\,c\,p_0\,
              e^{-r^2/2c^2} I_0\!\left(\frac{r^2}{2c^2}\right).
    """
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    r = np.asarray(r, dtype=float)
    c = float(width)
    return _scalar_out(
        (1 - nu * nu) / E * np.sqrt(np.pi) * c * peak_pressure * special.i0e(r * r / (2 * c * c))
    )


def layer_displacement_hankel(r, pressure_hankel, thickness, youngs_modulus, poisson_ratio, k_max):
    r"""Bonded-layer displacement by direct numerical inverse Hankel transform [m].

    .. math:: w(r) = \frac{2(1-\nu^2)}{E}\int_0^{k_{max}} \hat p(k)\,C(kH)\,J_0(kr)\,dk

    with the layer transfer function ``C`` (see
    :func:`ehd_pipeline.solver.kernels.layer_factor`, re-implemented here from
    its hyperbolic form so that this reference is independent of the kernel
    code).  ``pressure_hankel(k)`` returns :math:`\hat p(k) = \int p J_0(ky) y\,dy`
    [Pa m^2]; it must have decayed at ``k_max`` [1/m].  Adaptive quadrature:
    slow, for tests only.
    """
    E, nu = _elastic(youngs_modulus, poisson_ratio)
    H = float(thickness)
    kap = 3.0 - 4.0 * nu

    def C(q):
        if q > 20.0:  # cosh/sinh overflow-free: C = 1 + O(q^2 e^{-2q})
            return (
                1.0 - 2.0 * np.exp(-2.0 * q) * (2 * q * q + 2 * q + 5 - 12 * nu + 8 * nu * nu) / kap
            )
        return (kap * np.sinh(2 * q) - 2 * q) / (
            kap * np.cosh(2 * q) + 2 * q * q + 5 - 12 * nu + 8 * nu * nu
        )

    out = []
    for ri in np.atleast_1d(np.asarray(r, dtype=float)):
        val, _ = integrate.quad(
            lambda k: pressure_hankel(k) * C(k * H) * special.j0(k * ri),
            0.0,
            k_max,
            limit=1000,
            epsabs=0.0,
            epsrel=1e-11,
        )
        out.append(2.0 * (1 - nu * nu) / E * val)
    return _scalar_out(np.array(out) if np.ndim(r) else out[0])
