r"""Contact mechanics of a rigid indenter pressed into an elastic sample (SI units).

Closed forms of the force on an axisymmetric (or pyramidal) rigid indenter pushed a depth
:math:`\delta` [m] into an isotropic, linear-elastic sample of Young's modulus :math:`E`
[Pa] and Poisson ratio :math:`\nu`, with :math:`E^* = E / (1 - \nu^2)` (the indenter is
rigid: its own compliance is neglected). Forces [N] are positive (repulsive); a depth
``<= 0`` (no contact) gives 0. Every function takes arrays and broadcasts.

Geometries
----------
``paraboloid`` (Hertz)
    :math:`F = \tfrac43 E^* \sqrt{R}\,\delta^{3/2}`, a paraboloid of apex radius ``R``
    (a sphere for :math:`\delta \ll R`; Hertz 1882; Johnson, *Contact Mechanics*, 1985).
``sphere`` (Sneddon, exact)
    With the contact radius :math:`a < R`:
    :math:`\delta = \tfrac a2 \ln\tfrac{R+a}{R-a}`,
    :math:`F = \tfrac{E^*}{2}\left[(a^2+R^2)\ln\tfrac{R+a}{R-a} - 2aR\right]`
    (Sneddon 1965, Int. J. Eng. Sci. 3, 47). In :math:`x = a/R`:
    :math:`\delta/R = x\,\mathrm{artanh}\,x`,
    :math:`F/(E^*R^2) = (1+x^2)\,\mathrm{artanh}\,x - x`; tends to Hertz for
    :math:`\delta \ll R` (:math:`F_{sphere}/F_{Hertz} = 1 - \delta/(10 R) + O(\delta^2)`,
    smaller: the sphere is blunter than its paraboloid).
``cone`` (Sneddon)
    :math:`F = \tfrac{2}{\pi} E^* \tan\theta\,\delta^2`, ``half_angle`` :math:`\theta` the
    half opening angle [rad].
``pyramid`` (four-sided, Bilodeau 1992, J. Appl. Mech. 59, 519)
    :math:`F = 0.7453\,E^* \tan\alpha\,\delta^2`, ``half_angle`` :math:`\alpha` the angle
    between the axis and a face [rad]. The cone of equal cross-section area
    (:math:`\pi \tan^2\theta = 4 \tan^2\alpha`) gives
    :math:`4/\pi^{3/2} = 0.7183` in place of 0.7453: Bilodeau's pyramid is 3.8 % stiffer.
``flat_punch`` (Boussinesq; Sneddon 1965)
    :math:`F = 2 E^* a\,\delta`, a flat cylinder of radius ``radius`` = :math:`a`.

Finite sample thickness (bottom effect)
---------------------------------------
A sample of thickness ``h`` on a rigid support is stiffer than a half-space; the force is
the half-space force times a polynomial in a thickness ratio :math:`\chi`
(:func:`bottom_effect_factor`):

* paraboloid and sphere, Dimitriadis et al. 2002 (Biophys. J. 82, 2798),
  :math:`\chi = \sqrt{R\delta}/h`, for a sample **bonded** to the support
  (:math:`1 + 1.133\chi + 1.283\chi^2 + 0.769\chi^3 + 0.0975\chi^4`) or **not bonded**
  (free to slide: :math:`1 + 0.884\chi + 0.781\chi^2 + 0.386\chi^3 + 0.0048\chi^4`), both
  for an incompressible sample (:math:`\nu = 0.5`); for other :math:`\nu` the paper's
  general coefficients :math:`\alpha_0(\nu)`, :math:`\beta_0(\nu)` give the first three
  orders (:func:`dimitriadis_coefficients`), which reproduce the printed ones at
  :math:`\nu = 0.5`; the fourth order is taken from the printed polynomials (it is < 1 %
  of the force for :math:`\chi < 0.55`).
* cone, Garcia & Garcia 2018 (Biophys. J. 114, 2923), bonded, :math:`\nu = 0.5`,
  :math:`\chi = \delta \tan\theta / h`:
  :math:`1 + 0.721\chi + 0.650\chi^2 + 0.491\chi^3 + 0.225\chi^4`.
* flat punch, Garcia & Garcia 2018, bonded, :math:`\nu = 0.5`, :math:`\chi = a/h`:
  :math:`1 + 1.133\chi + 1.283\chi^2 + 0.598\chi^3 - 0.291\chi^4`.

The expansions hold for :math:`\chi \lesssim 1`; :func:`bottom_effect_factor` reports
nothing else, its callers (the indentation fit) flag points beyond
:data:`BOTTOM_EFFECT_MAX_CHI`. The limit :math:`h \to \infty` gives the factor 1.

Adhesion (retract)
------------------
``jkr`` (Johnson, Kendall & Roberts 1971): a sphere (paraboloid) of radius ``R`` and the
work of adhesion :math:`W` [J/m^2]. With :math:`a_c^3 = \pi W R^2 / (8 E^*)` (the contact
radius at which a displacement-controlled probe jumps off) and :math:`s = a / a_c \ge 1`,
the stable branch is the universal curve

.. math:: \delta / (a_c^2/R) = s^2 - 4\sqrt{s}, \qquad F / (\pi W R) = s^3/6 - s^{3/2},

(the usual :math:`\delta = a^2/R - \sqrt{2\pi W a / E^*}`,
:math:`F = \tfrac43 E^* a^3/R - \sqrt{8\pi W E^* a^3}`). Along it the force passes
through its minimum, the load-controlled pull-off force :math:`-\tfrac32 \pi W R` (at
:math:`s = 3^{2/3}`), and a displacement-controlled probe jumps off at :math:`s = 1`,
:math:`\delta = -3 a_c^2/R`, with :math:`-\tfrac56 \pi W R`; beyond it (more negative
depth) the probe is off: 0. :math:`W \to 0` gives Hertz.
``dmt`` (Derjaguin, Muller & Toporov 1975): Hertz minus the constant adhesion
:math:`2\pi W R` while in contact (:math:`\delta \ge 0`), 0 outside; pull-off
:math:`-2\pi W R`.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = [
    "GEOMETRIES",
    "BOTTOM_EFFECT_MAX_CHI",
    "PYRAMID_FACTOR",
    "reduced_modulus",
    "hertz_paraboloid_force",
    "sneddon_sphere_force",
    "sneddon_sphere_contact_radius",
    "cone_force",
    "pyramid_force",
    "flat_punch_force",
    "indentation_force",
    "dimitriadis_coefficients",
    "bottom_effect_factor",
    "bottom_effect_ratio",
    "jkr_force",
    "jkr_contact_radius",
    "jkr_jump_off",
    "jkr_pull_off_force",
    "dmt_force",
    "dmt_pull_off_force",
    "contact_radius",
]

#: The indenter geometries, each with the name of its shape parameter [m or rad].
GEOMETRIES = {
    "paraboloid": "radius",
    "sphere": "radius",
    "cone": "half_angle",
    "pyramid": "half_angle",
    "flat_punch": "radius",
}

#: Bilodeau's factor of the four-sided pyramid, F = PYRAMID_FACTOR E* tan(alpha) delta^2.
PYRAMID_FACTOR = 0.7453

#: Largest thickness ratio chi at which the bottom-effect expansions are trusted.
BOTTOM_EFFECT_MAX_CHI = 1.0


def _check_positive(name, value):
    v = np.asarray(value, float)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _check_poisson(nu):
    if isinstance(nu, (float, int)) and not isinstance(nu, bool):  # the common scalar
        if -1.0 < nu <= 0.5:  # False for NaN
            return float(nu)
        raise ParameterError(f"poisson_ratio must be in (-1, 0.5], got {nu!r}")
    v = np.asarray(nu, float)
    if not np.all(np.isfinite(v)) or np.any(v <= -1) or np.any(v > 0.5):
        raise ParameterError(f"poisson_ratio must be in (-1, 0.5], got {nu!r}")
    return v


def _check_angle(name, value):
    v = np.asarray(value, float)
    if not np.all(np.isfinite(v)) or np.any(v <= 0) or np.any(v >= np.pi / 2):
        raise ParameterError(f"{name} must be in (0, pi/2) rad, got {value!r}")
    return v


_SHAPE_CHECKS = {"radius": _check_positive, "half_angle": _check_angle}


def _check_shape(geometry, value):
    name = GEOMETRIES[geometry]
    return _SHAPE_CHECKS[name](name, value)


def reduced_modulus(youngs_modulus, poisson_ratio):
    """E* = E / (1 - nu^2) [Pa] of the sample against a rigid indenter."""
    nu = _check_poisson(poisson_ratio)
    return np.asarray(youngs_modulus, float) / (1.0 - nu**2)


def _depth(indentation):
    d = np.asarray(indentation, float)
    return np.where(d > 0, d, 0.0)


def hertz_paraboloid_force(indentation, youngs_modulus, poisson_ratio, radius):
    """Hertz force [N] of a paraboloid of apex ``radius`` [m] at depth ``indentation`` [m]."""
    d = _depth(indentation)
    radius = _check_positive("radius", radius)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    return 4.0 / 3.0 * es * np.sqrt(radius) * (d * np.sqrt(d))  # d**1.5, 4x cheaper


#: Coefficients of u^2 .. u^6 in the series of y^2 (y tanh y = u) divided by u.
_SNEDDON_ROOT_SERIES = (1.0 / 3.0, 4.0 / 45.0, 16.0 / 945.0, 16.0 / 14175.0, -64.0 / 93555.0)


def _sneddon_sphere_artanh(u):
    """(y, x): y = artanh(x) >= 0 with y tanh(y) = u (u = delta / R >= 0, x = a / R), by
    Newton.

    The start is the series of the root, y^2 = u + u^2/3 + 4u^3/45 + 16u^4/945 +
    16u^5/14175 - 64u^6/93555 + O(u^7) (relative error 2e-10 at u = 0.1, 1e-4 at u = 1;
    taken at min(u, 1.2)), or, deep, the lower bound u when larger. Newton converges
    quadratically with the constant f''/(2 f') <= 1/(2y): once every step is below
    1e-8 y, the stepped y is the root to 1e-16 and x = tanh(y) is updated to first order
    (x - (1 - x^2) step, exact to round-off) instead of evaluated again: one step for
    u <= 0.1, two up to u = 1 (at most 60). Only the points in contact (u > 0) are
    iterated: y = x = 0 elsewhere.
    """
    u = np.asarray(u, float)
    y = np.zeros(u.shape)
    x = np.zeros(u.shape)
    inside = u > 0
    if not np.any(inside):
        return y, x
    ui = u[inside]
    v = np.minimum(ui, 1.2)
    c = _SNEDDON_ROOT_SERIES
    yi = v * c[4]  # Horner, in place: y0^2 = v (1 + v (c0 + v (c1 + ...)))
    for ck in (c[3], c[2], c[1], c[0], 1.0):
        yi += ck
        yi *= v
    np.sqrt(yi, out=yi)
    np.maximum(yi, ui, out=yi)
    t, dt, step = np.empty_like(yi), np.empty_like(yi), np.empty_like(yi)
    for _ in range(60):
        # step = (y t - u) / (t + y (1 - t^2)), t = tanh(y) (the derivative is > 0 for y > 0)
        np.tanh(yi, out=t)
        np.multiply(t, t, out=dt)
        np.subtract(1.0, dt, out=dt)
        np.multiply(yi, dt, out=step)
        step += t
        np.divide(yi * t - ui, step, out=step)
        yi -= step
        if np.all(np.abs(step) <= 1e-8 * yi):
            break
    y[inside] = yi
    dt *= step
    t -= dt
    x[inside] = t
    return y, x


def sneddon_sphere_contact_radius(indentation, radius):
    """Contact radius a [m] of a rigid sphere at depth ``indentation`` [m] (Sneddon, exact).

    Solves delta / R = x artanh(x) for x = a / R in the variable y = artanh(x)
    (y tanh y = delta / R, increasing in y: Newton from the small-depth series of the root,
    see :func:`_sneddon_sphere_artanh`).
    """
    radius = _check_positive("radius", radius)
    return _sneddon_sphere_artanh(_depth(indentation) / radius)[1] * radius


def sneddon_sphere_force(indentation, youngs_modulus, poisson_ratio, radius):
    """Sneddon's exact force [N] of a rigid sphere of ``radius`` [m] (see the module)."""
    radius = _check_positive("radius", radius)
    y, x = _sneddon_sphere_artanh(_depth(indentation) / radius)
    # (1 + x^2) artanh(x) - x = sum_k 4k/(4k^2 - 1) x^(2k+1)
    # = (4/3) x^3 + (8/15) x^5 + (12/35) x^7 + ...: the series below x = 1e-2
    # (the closed form cancels to round-off there)
    x2 = x * x
    closed = (1.0 + x2) * y - x
    series = x2 * x * (4.0 / 3.0 + x2 * (8.0 / 15.0 + x2 * (12.0 / 35.0)))
    g = np.where(x < 1e-2, series, closed)
    return reduced_modulus(youngs_modulus, poisson_ratio) * radius**2 * g


def cone_force(indentation, youngs_modulus, poisson_ratio, half_angle):
    """Sneddon's force [N] of a cone of half opening angle ``half_angle`` [rad]."""
    d = _depth(indentation)
    half_angle = _check_angle("half_angle", half_angle)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    return 2.0 / np.pi * es * np.tan(half_angle) * d**2


def pyramid_force(indentation, youngs_modulus, poisson_ratio, half_angle):
    """Bilodeau's force [N] of a four-sided pyramid, ``half_angle`` [rad] axis to face."""
    d = _depth(indentation)
    half_angle = _check_angle("half_angle", half_angle)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    return PYRAMID_FACTOR * es * np.tan(half_angle) * d**2


def flat_punch_force(indentation, youngs_modulus, poisson_ratio, radius):
    """Boussinesq's force [N] of a flat cylindrical punch of ``radius`` [m]."""
    d = _depth(indentation)
    radius = _check_positive("radius", radius)
    return 2.0 * reduced_modulus(youngs_modulus, poisson_ratio) * radius * d


_FORCES = {
    "paraboloid": hertz_paraboloid_force,
    "sphere": sneddon_sphere_force,
    "cone": cone_force,
    "pyramid": pyramid_force,
    "flat_punch": flat_punch_force,
}


def _geometry(geometry):
    if geometry not in GEOMETRIES:
        raise ParameterError(
            f"unknown indenter geometry {geometry!r}; known: {', '.join(GEOMETRIES)}"
        )
    return geometry


def indentation_force(geometry, indentation, youngs_modulus, poisson_ratio, shape):
    """Force [N] of the ``geometry`` (see :data:`GEOMETRIES`) with its ``shape`` parameter
    (radius [m] or half angle [rad]) on a half-space."""
    return _FORCES[_geometry(geometry)](indentation, youngs_modulus, poisson_ratio, shape)


def contact_radius(geometry, indentation, shape):
    """Contact radius a [m] at depth ``indentation`` [m] on a half-space (no adhesion):
    sqrt(R delta) (paraboloid), Sneddon's (sphere), 2 delta tan(theta) / pi (cone),
    the equal-area cone's (pyramid), the punch radius (flat punch)."""
    d = _depth(indentation)
    g = _geometry(geometry)
    shape = _check_shape(g, shape)
    if g == "paraboloid":
        return np.sqrt(shape * d)
    if g == "sphere":
        return sneddon_sphere_contact_radius(d, shape)
    if g == "cone":
        return 2.0 / np.pi * np.tan(shape) * d
    if g == "pyramid":
        return 2.0 / np.pi * (2.0 * np.tan(shape) / np.sqrt(np.pi)) * d
    return np.where(d > 0, float(shape), 0.0)


def dimitriadis_coefficients(poisson_ratio, bonded: bool = True) -> tuple[float, ...]:
    """The coefficients (c1, c2, c3, c4) of Dimitriadis et al.'s bottom-effect polynomial
    1 + c1 chi + c2 chi^2 + c3 chi^3 + c4 chi^4 (paraboloid, chi = sqrt(R delta) / h).

    c1..c3 from the general alpha_0(nu), beta_0(nu) of the paper:
    bonded alpha_0 = -(1.2876 - 1.4678 nu + 1.3442 nu^2) / (1 - nu),
    beta_0 = (0.6387 - 1.0277 nu + 1.5164 nu^2) / (1 - nu); not bonded
    alpha_0 = -0.347 (3 - 2 nu) / (1 - nu), beta_0 = 0.056 (5 - 2 nu) / (1 - nu);
    c1 = -2 alpha_0 / pi, c2 = 4 alpha_0^2 / pi^2,
    c3 = -(8 / pi^3) (alpha_0^3 + 4 pi^2 beta_0 / 15). c4: the paper's printed value for
    nu = 0.5 (0.0975 bonded, 0.0048 not bonded), used for every nu (< 1 % of the force
    below chi = 0.55).
    """
    nu = float(_check_poisson(poisson_ratio))
    if nu >= 0.5 - 1e-12:
        nu = 0.5
    if bonded:
        a0 = -(1.2876 - 1.4678 * nu + 1.3442 * nu**2) / (1.0 - nu)
        b0 = (0.6387 - 1.0277 * nu + 1.5164 * nu**2) / (1.0 - nu)
        c4 = 0.0975
    else:
        a0 = -0.347 * (3.0 - 2.0 * nu) / (1.0 - nu)
        b0 = 0.056 * (5.0 - 2.0 * nu) / (1.0 - nu)
        c4 = 0.0048
    pi = np.pi
    c1 = -2.0 * a0 / pi
    c2 = 4.0 * a0**2 / pi**2
    c3 = -8.0 / pi**3 * (a0**3 + 4.0 * pi**2 * b0 / 15.0)
    return (float(c1), float(c2), float(c3), float(c4))


#: Garcia & Garcia 2018 (bonded, nu = 0.5): the cone's and the flat punch's coefficients.
_GARCIA = {"cone": (0.721, 0.650, 0.491, 0.225), "flat_punch": (1.133, 1.283, 0.598, -0.291)}


def bottom_effect_ratio(geometry, indentation, thickness, shape):
    """The thickness ratio chi of the bottom-effect expansion (see the module docstring)."""
    d = _depth(indentation)
    h = _check_positive("sample_thickness", thickness)
    g = _geometry(geometry)
    shape = _check_shape(g, shape)
    if g in ("paraboloid", "sphere"):
        return np.sqrt(shape * d) / h
    if g == "cone":
        return d * np.tan(shape) / h
    if g == "pyramid":  # the cone of equal area
        return d * (2.0 * np.tan(shape) / np.sqrt(np.pi)) / h
    return np.where(d > 0, float(shape) / h, 0.0)


def bottom_effect_factor(
    geometry, indentation, thickness, poisson_ratio, shape, bonded: bool = True
):
    """The factor [1] by which a sample of ``thickness`` [m] on a rigid support is stiffer
    than a half-space at depth ``indentation`` [m] (see the module docstring).

    Raises
    ------
    ParameterError
        A combination the literature does not give: cone, pyramid (taken as its cone of
        equal area) or flat punch not bonded, or with nu != 0.5.
    """
    g = _geometry(geometry)
    chi = bottom_effect_ratio(g, indentation, thickness, shape)
    if g in ("paraboloid", "sphere"):
        c = dimitriadis_coefficients(poisson_ratio, bonded)
    else:
        nu = float(_check_poisson(poisson_ratio))
        if not bonded or abs(nu - 0.5) > 1e-9:
            raise ParameterError(
                f"the bottom-effect correction of a {g} (Garcia & Garcia 2018) is known for "
                f"a bonded, incompressible sample only (got bonded={bonded}, poisson_ratio="
                f"{nu:g}); set sample_bonded: true and poisson_ratio: 0.5, or give no "
                "sample_thickness"
            )
        c = _GARCIA["flat_punch" if g == "flat_punch" else "cone"]
    return 1.0 + chi * (c[0] + chi * (c[1] + chi * (c[2] + chi * c[3])))


# ----------------------------------------------------------------------------- adhesion
def jkr_jump_off(youngs_modulus, poisson_ratio, radius, work_of_adhesion):
    """(depth [m], force [N]) where a displacement-controlled probe leaves a JKR contact:
    (-3 a_c^2 / R, -(5/6) pi W R), a_c^3 = pi W R^2 / (8 E*)."""
    radius = _check_positive("radius", radius)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    ac = np.cbrt(np.pi * work_of_adhesion * radius**2 / (8.0 * es))
    return -3.0 * ac**2 / radius, -5.0 / 6.0 * np.pi * work_of_adhesion * radius


def jkr_pull_off_force(radius, work_of_adhesion):
    """Load-controlled JKR pull-off force [N]: -(3/2) pi W R."""
    radius = _check_positive("radius", radius)
    return -1.5 * np.pi * np.asarray(work_of_adhesion, float) * radius


def dmt_pull_off_force(radius, work_of_adhesion):
    """DMT pull-off force [N]: -2 pi W R."""
    radius = _check_positive("radius", radius)
    return -2.0 * np.pi * np.asarray(work_of_adhesion, float) * radius


def _jkr_s(dt):
    """s >= 1 with s^2 - 4 sqrt(s) = dt (dt >= -3): Newton in q = sqrt(s) on
    g(q) = q^4 - 4 q - dt (increasing and convex for q >= 1), started above the root at
    q0 = max(2, (2 dt)^(1/4)) (there q0^3 >= 8, so g(q0) >= q0^4 / 2 - dt >= 0), from
    where it converges monotonically."""
    q = np.maximum(2.0, np.sqrt(np.sqrt(2.0 * np.maximum(dt, 0.0))))
    for _ in range(80):
        g = q**4 - 4.0 * q - dt
        dg = 4.0 * q**3 - 4.0
        qn = np.maximum(q - g / np.maximum(dg, 1e-300), 1.0)
        done = np.all(np.abs(qn - q) <= 1e-14 * qn)
        q = qn
        if done:
            break
    return q * q


def jkr_contact_radius(indentation, youngs_modulus, poisson_ratio, radius, work_of_adhesion):
    """JKR contact radius a [m] on the stable branch at depth ``indentation`` [m] (NaN
    beyond the jump-off, where there is no contact)."""
    radius = _check_positive("radius", radius)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    w = float(work_of_adhesion)
    d = np.asarray(indentation, float)
    if w <= 0:
        return np.sqrt(radius * np.maximum(d, 0.0))
    ac = np.cbrt(np.pi * w * radius**2 / (8.0 * es))
    dt = d / (ac**2 / radius)
    s = _jkr_s(np.maximum(dt, -3.0))
    return np.where(dt >= -3.0, s * ac, np.nan)


def jkr_force(indentation, youngs_modulus, poisson_ratio, radius, work_of_adhesion):
    """JKR force [N] of a sphere of ``radius`` [m] at depth ``indentation`` [m] (negative on
    the tensile part), stable (displacement-controlled) branch; 0 beyond the jump-off."""
    w = float(work_of_adhesion)
    if w < 0 or not np.isfinite(w):
        raise ParameterError(f"work_of_adhesion must be finite and >= 0, got {w!r}")
    radius = _check_positive("radius", radius)
    if w == 0:
        return hertz_paraboloid_force(indentation, youngs_modulus, poisson_ratio, radius)
    es = reduced_modulus(youngs_modulus, poisson_ratio)
    ac = np.cbrt(np.pi * w * radius**2 / (8.0 * es))
    dt = np.asarray(indentation, float) / (ac**2 / radius)
    s = _jkr_s(np.maximum(dt, -3.0))
    f = np.pi * w * radius * (s**3 / 6.0 - s**1.5)
    return np.where(dt >= -3.0, f, 0.0)


def dmt_force(indentation, youngs_modulus, poisson_ratio, radius, work_of_adhesion):
    """DMT force [N]: Hertz - 2 pi W R in contact (depth >= 0), 0 outside."""
    d = np.asarray(indentation, float)
    f = hertz_paraboloid_force(d, youngs_modulus, poisson_ratio, radius)
    return np.where(d >= 0, f + dmt_pull_off_force(radius, work_of_adhesion), 0.0)
