r"""Surface forces: van der Waals and electric double layer (DLVO), SI units.

One module shared by the EHD solver (disjoining pressure :math:`\Pi(h)` between
two locally flat surfaces a distance ``h`` apart) and by the DLVO fitting stage
(sphere-plane force :math:`F(D)`).

Conventions
-----------
- Distances ``h`` (local film thickness) and ``D`` (closest sphere-plane
  separation) in m, pressures in Pa, energies per area in J/m^2, forces in N.
- **Positive = repulsive** for pressures, energies and forces.
- Derjaguin approximation (valid for ``D << R`` and ranges ``<< R``): the
  sphere-plane force is :math:`F(D) = 2 \pi R W(D)`, with
  :math:`W(D) = \int_D^\infty \Pi(h)\, dh` the interaction energy per unit area
  of two flat plates (Israelachvili, *Intermolecular and Surface Forces*,
  3rd ed. 2011, ch. 11).
- All functions are pure and vectorised over ``h``/``D`` (numpy broadcasting).

Van der Waals (non-retarded, Hamaker constant ``A``; ``A > 0`` attracts):
:math:`\Pi = -A/(6\pi h^3)`, :math:`W = -A/(12\pi D^2)`, :math:`F = -A R/(6 D^2)`.

Electric double layer (symmetric 1:1 electrolyte, Debye length
:math:`\kappa^{-1}`, surface potentials :math:`\psi_1, \psi_2` of the isolated
surfaces, permittivity :math:`\varepsilon = \varepsilon_r \varepsilon_0`,
:math:`x = \kappa D`):

- ``"constant_potential"`` -- linearised Poisson-Boltzmann, both surfaces held
  at constant potential (Hogg, Healy & Fuerstenau 1966, Trans. Faraday Soc. 62,
  1638; Gregory 1975, J. Colloid Interface Sci. 51, 44):

  .. math:: W_\psi = \frac{\varepsilon\kappa}{2}\left[(\psi_1^2+\psi_2^2)(1-\coth x)
            + 2\psi_1\psi_2\,\mathrm{csch}\,x\right],\quad
            \Pi_\psi = \frac{\varepsilon\kappa^2}{2}\,
            \frac{2\psi_1\psi_2\cosh x-(\psi_1^2+\psi_2^2)}{\sinh^2 x}.

- ``"constant_charge"`` -- linearised Poisson-Boltzmann, constant surface
  charge densities :math:`\sigma_i = \varepsilon\kappa\psi_i` (Usui 1973,
  J. Colloid Interface Sci. 44, 107; Gregory 1975):

  .. math:: W_\sigma = \frac{\varepsilon\kappa}{2}\left[(\psi_1^2+\psi_2^2)(\coth x-1)
            + 2\psi_1\psi_2\,\mathrm{csch}\,x\right],\quad
            \Pi_\sigma = \frac{\varepsilon\kappa^2}{2}\,
            \frac{2\psi_1\psi_2\cosh x+(\psi_1^2+\psi_2^2)}{\sinh^2 x}.

- ``"linear_superposition"`` -- weak-overlap approximation of the full
  (non-linear) Poisson-Boltzmann equation for a 1:1 electrolyte, valid for
  :math:`\kappa D \gtrsim 1` at any potential (Israelachvili 2011, eq. 14.36;
  Bell, Levine & McCartney 1970):

  .. math:: \Pi_{LSA} = 64 k T n_\infty \gamma_1\gamma_2 e^{-x}
            = 32\,\varepsilon\kappa^2 (kT/e)^2 \gamma_1\gamma_2 e^{-x},\quad
            \gamma_i = \tanh\frac{e\psi_i}{4kT},\quad W_{LSA} = \Pi_{LSA}/\kappa,

  using :math:`n_\infty = \varepsilon\kappa^2 kT/(2e^2)` for a 1:1 electrolyte.

Validity: the linearised forms need :math:`|e\psi/kT| \lesssim 1`
(:math:`|\psi| \lesssim 25` mV), but are exact for all separations within
that theory; constant potential and constant charge bracket the real
(charge-regulating) interaction; at large separation all three coincide with
:math:`2\varepsilon\kappa^2\psi_1\psi_2 e^{-\kappa D}` (small potentials).
Expressions are evaluated in terms of :math:`e^{-x}` (no overflow for large
:math:`\kappa D`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .constants import (
    AVOGADRO,
    BOLTZMANN,
    ELEMENTARY_CHARGE,
    EPSILON_0,
    ROOM_TEMPERATURE,
    WATER_RELATIVE_PERMITTIVITY,
)

__all__ = [
    "EDL_MODELS",
    "ABSOLUTE_PERMITTIVITY_LIMIT",
    "debye_length",
    "vdw_pressure",
    "vdw_energy_per_area",
    "vdw_force_sphere_plane",
    "edl_pressure",
    "edl_energy_per_area",
    "edl_force_sphere_plane",
    "charge_from_potential",
    "potential_from_charge",
    "disjoining_pressure",
    "interaction_energy_per_area",
    "surface_force_sphere_plane",
]

#: The electric-double-layer models understood by the functions of this module.
EDL_MODELS = ("constant_potential", "constant_charge", "linear_superposition")


#: Below this value a ``permittivity`` argument is read as absolute [F/m], not relative.
ABSOLUTE_PERMITTIVITY_LIMIT = 1e-3


def _permittivity(permittivity) -> float:
    """Absolute permittivity [F/m] from the ``permittivity`` argument.

    ``None``: water (78.5).  A value >= 1 is a relative permittivity
    (dimensionless); a value below 1e-3 is taken as an absolute permittivity
    in F/m (every real medium has eps_r >= 1 and eps < 1e-6 F/m, so the two
    readings cannot be confused); anything else is impossible and rejected.
    """
    if permittivity is None:
        return WATER_RELATIVE_PERMITTIVITY * EPSILON_0
    eps = float(permittivity)
    if eps >= 1.0 and np.isfinite(eps):
        return eps * EPSILON_0
    if 0.0 < eps < ABSOLUTE_PERMITTIVITY_LIMIT:
        return eps
    raise ParameterError(
        f"permittivity must be a relative permittivity >= 1 (water: 78.5) or an absolute one "
        f"in F/m (< 1e-3), got {permittivity!r}"
    )


def _positive(name, value):
    v = float(value)
    if not (v > 0 and np.isfinite(v)):
        raise ParameterError(f"{name} must be a finite positive number (SI), got {value!r}")
    return v


def debye_length(
    ionic_strength, temperature=ROOM_TEMPERATURE, relative_permittivity=WATER_RELATIVE_PERMITTIVITY
):
    r"""Debye screening length [m].

    .. math:: \kappa^{-1} = \sqrt{\frac{\varepsilon_r\varepsilon_0 k T}{2 N_A e^2 I}}

    Parameters
    ----------
    ionic_strength : float or array_like
        Ionic strength ``I`` in **mol/m^3** (SI; 1 mM = 1 mol/m^3,
        0.1 M = 100 mol/m^3), :math:`I = \frac12\sum_i c_i z_i^2`.
    temperature : float
        Temperature [K].
    relative_permittivity : float
        Relative permittivity of the solvent [-].

    Returns
    -------
    float or ndarray
        Debye length [m]; in water at 25 degC about ``0.304 nm / sqrt(I [M])``
        (Israelachvili 2011, eq. 14.37), e.g. 0.961 nm at 0.1 M NaCl.
    """
    i = np.asarray(ionic_strength, dtype=float)
    if np.any(~(i > 0)):
        raise ParameterError("ionic_strength must be > 0 mol/m^3 (1 mM = 1 mol/m^3)")
    t = _positive("temperature", temperature)
    eps = _positive("relative_permittivity", relative_permittivity) * EPSILON_0
    out = np.sqrt(eps * BOLTZMANN * t / (2.0 * AVOGADRO * ELEMENTARY_CHARGE**2 * i))
    return out[()] if out.ndim == 0 else out


# ----------------------------------------------------------------------------- van der Waals
def vdw_pressure(h, hamaker):
    r"""Non-retarded van der Waals disjoining pressure :math:`-A/(6\pi h^3)` [Pa].

    Parameters
    ----------
    h : float or array_like
        Film thickness [m], > 0.
    hamaker : float
        Hamaker constant ``A`` [J]; ``A > 0`` (e.g. mica/water/mica, 2e-20 J)
        is attractive and gives a negative pressure.
    """
    h = np.asarray(h, dtype=float)
    out = -float(hamaker) / (6.0 * np.pi * h**3)
    return out[()] if out.ndim == 0 else out


def vdw_energy_per_area(h, hamaker):
    r"""Van der Waals energy per area of two flat plates, :math:`-A/(12\pi h^2)` [J/m^2]."""
    h = np.asarray(h, dtype=float)
    out = -float(hamaker) / (12.0 * np.pi * h**2)
    return out[()] if out.ndim == 0 else out


def vdw_force_sphere_plane(D, radius, hamaker):
    r"""Van der Waals sphere-plane force :math:`-A R/(6 D^2)` [N] (Derjaguin, ``D << R``)."""
    D = np.asarray(D, dtype=float)
    out = -float(hamaker) * float(radius) / (6.0 * D**2)
    return out[()] if out.ndim == 0 else out


# ----------------------------------------------------------------------------- double layer
def charge_from_potential(potential, debye_length, permittivity=None):
    r"""Surface charge density :math:`\sigma = \varepsilon_r\varepsilon_0\kappa\psi` [C/m^2].

    The linearised (Debye-Hueckel) relation, consistent with the linearised
    constant-charge model (the Grahame equation
    :math:`\sigma = \sqrt{8 \varepsilon n kT}\sinh(e\psi/2kT)` reduces to it for
    :math:`|e\psi| \ll 2kT`).
    """
    eps = _permittivity(permittivity)
    return eps * np.asarray(potential, dtype=float) / _positive("debye_length", debye_length)


def potential_from_charge(charge, debye_length, permittivity=None):
    r"""Isolated-surface potential :math:`\psi = \sigma/(\varepsilon_r\varepsilon_0\kappa)` [V]
    (inverse of :func:`charge_from_potential`)."""
    eps = _permittivity(permittivity)
    return np.asarray(charge, dtype=float) * _positive("debye_length", debye_length) / eps


def _edl_args(debye_length, potential_1, potential_2, model, permittivity, charge_1, charge_2):
    if model not in EDL_MODELS:
        raise ParameterError(f"model must be one of {', '.join(EDL_MODELS)}; got {model!r}")
    lam = _positive("debye_length", debye_length)
    if charge_1 is not None or charge_2 is not None:
        if model != "constant_charge":
            raise ParameterError(
                "charge_1/charge_2 are accepted only with model='constant_charge'; "
                "give potential_1/potential_2 for the other models"
            )
        if potential_1 is not None or potential_2 is not None:
            raise ParameterError("give either potentials or charges, not both")
        if charge_1 is None or charge_2 is None:
            raise ParameterError("constant_charge needs both charge_1 and charge_2 [C/m^2]")
        potential_1 = potential_from_charge(charge_1, lam, permittivity)
        potential_2 = potential_from_charge(charge_2, lam, permittivity)
    if potential_1 is None or potential_2 is None:
        raise ParameterError("double-layer force needs potential_1 and potential_2 [V]")
    return lam, float(potential_1), float(potential_2), _permittivity(permittivity)


def _edl(D, lam, p1, p2, model, eps, temperature, what):
    """Shared evaluation; ``what`` is 'pressure' or 'energy'."""
    D = np.asarray(D, dtype=float)
    kappa = 1.0 / lam
    x = D * kappa
    if model == "linear_superposition":
        kt_e = BOLTZMANN * _positive("temperature", temperature) / ELEMENTARY_CHARGE
        g1 = np.tanh(p1 / (4.0 * kt_e))
        g2 = np.tanh(p2 / (4.0 * kt_e))
        pres = 32.0 * eps * kappa**2 * kt_e**2 * g1 * g2 * np.exp(-x)
        out = pres if what == "pressure" else pres / kappa
        return out[()] if out.ndim == 0 else out
    e = np.exp(-x)
    one_m_e2 = -np.expm1(-2.0 * x)  # 1 - exp(-2x), accurate for small x
    s2 = p1**2 + p2**2
    sign = -1.0 if model == "constant_potential" else 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        if what == "pressure":
            # cosh x / sinh^2 x = 2 e (1 + e^2)/(1 - e^2)^2 ; 1/sinh^2 x = 4 e^2/(1 - e^2)^2
            out = (
                0.5
                * eps
                * kappa**2
                * (2.0 * p1 * p2 * 2.0 * e * (1.0 + e * e) + sign * s2 * 4.0 * e * e)
                / one_m_e2**2
            )
        else:
            # coth x - 1 = 2 e^2/(1 - e^2) ; csch x = 2 e/(1 - e^2)
            out = 0.5 * eps * kappa * (sign * s2 * 2.0 * e * e + 2.0 * p1 * p2 * 2.0 * e) / one_m_e2
    return out[()] if out.ndim == 0 else out


def edl_pressure(
    h,
    debye_length,
    potential_1=None,
    potential_2=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
    *,
    charge_1=None,
    charge_2=None,
):
    r"""Electric-double-layer disjoining pressure between two flat plates [Pa].

    Parameters
    ----------
    h : float or array_like
        Plate separation [m], > 0.
    debye_length : float
        Debye length [m] (see :func:`debye_length`).
    potential_1, potential_2 : float
        Surface potentials of the isolated surfaces [V] (Stern/diffuse-layer
        potentials).
    model : {"constant_potential", "constant_charge", "linear_superposition"}
        See the module docstring for the formulas and their validity.
    permittivity : float, optional
        Permittivity of the medium: relative (dimensionless, >= 1) or, if
        below 1e-3, absolute [F/m]; default water (78.5).
    temperature : float
        Temperature [K]; used by ``"linear_superposition"`` (:math:`kT/e`).
    charge_1, charge_2 : float, optional
        Surface charge densities [C/m^2], instead of potentials, for
        ``model="constant_charge"`` (converted with the linear relation
        :math:`\psi = \sigma/(\varepsilon\kappa)`, consistent with the
        linearised model).

    Returns
    -------
    float or ndarray
        Pressure [Pa], positive = repulsive.
    """
    lam, p1, p2, eps = _edl_args(
        debye_length, potential_1, potential_2, model, permittivity, charge_1, charge_2
    )
    return _edl(h, lam, p1, p2, model, eps, temperature, "pressure")


def edl_energy_per_area(
    h,
    debye_length,
    potential_1=None,
    potential_2=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
    *,
    charge_1=None,
    charge_2=None,
):
    r"""Double-layer interaction energy per area of two flat plates,
    :math:`W(h) = \int_h^\infty \Pi\,dh'` [J/m^2]; arguments as :func:`edl_pressure`."""
    lam, p1, p2, eps = _edl_args(
        debye_length, potential_1, potential_2, model, permittivity, charge_1, charge_2
    )
    return _edl(h, lam, p1, p2, model, eps, temperature, "energy")


def edl_force_sphere_plane(
    D,
    radius,
    debye_length,
    potential_1=None,
    potential_2=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
    *,
    charge_1=None,
    charge_2=None,
):
    r"""Double-layer sphere-plane force :math:`F = 2\pi R\, W(D)` [N] (Derjaguin).

    Parameters as :func:`edl_pressure`; ``radius`` is the sphere radius ``R``
    [m] (for two spheres use the effective radius :math:`R_1R_2/(R_1+R_2)`).
    Valid for ``D, debye_length << R``.
    """
    return (
        2.0
        * np.pi
        * float(radius)
        * edl_energy_per_area(
            D,
            debye_length,
            potential_1,
            potential_2,
            model,
            permittivity,
            temperature,
            charge_1=charge_1,
            charge_2=charge_2,
        )
    )


# ----------------------------------------------------------------------------- totals
def _edl_from_pair(h, debye_length, potentials, charges, model, permittivity, temperature, what):
    if potentials is None and charges is None:
        raise ParameterError(
            "surface forces with debye_length need 'potentials' [V, V] (or 'charges' "
            "[C/m^2, C/m^2] for model='constant_charge')"
        )
    if potentials is not None and charges is not None:
        raise ParameterError("give either 'potentials' or 'charges', not both")
    pair = potentials if potentials is not None else charges
    try:
        a, b = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise ParameterError(
            f"'potentials'/'charges' must be a pair of two numbers, got {pair!r}"
        ) from None
    kw = (
        dict(potential_1=a, potential_2=b)
        if potentials is not None
        else dict(charge_1=a, charge_2=b)
    )
    fn = edl_pressure if what == "pressure" else edl_energy_per_area
    return fn(
        h, debye_length, model=model, permittivity=permittivity, temperature=temperature, **kw
    )


def disjoining_pressure(
    h,
    *,
    hamaker=None,
    debye_length=None,
    potentials=None,
    charges=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
):
    r"""Total disjoining pressure :math:`\Pi(h)` = van der Waals + double layer [Pa].

    Only the named contributions are computed: ``hamaker=None`` means no van
    der Waals term, ``debye_length=None`` no double layer.  ``potentials`` is a
    pair ``(psi_1, psi_2)`` [V]; ``charges`` a pair ``(sigma_1, sigma_2)``
    [C/m^2] (``model="constant_charge"`` only).  Positive = repulsive.
    Returns zeros (shape of ``h``) when nothing is named.
    """
    return _total(
        h, "pressure", hamaker, debye_length, potentials, charges, model, permittivity, temperature
    )


def interaction_energy_per_area(
    h,
    *,
    hamaker=None,
    debye_length=None,
    potentials=None,
    charges=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
):
    r"""Total flat-plate interaction energy per area :math:`W(h)=\int_h^\infty\Pi` [J/m^2];
    arguments as :func:`disjoining_pressure`."""
    return _total(
        h, "energy", hamaker, debye_length, potentials, charges, model, permittivity, temperature
    )


def _total(h, kind, hamaker, debye_length, potentials, charges, model, permittivity, temperature):
    """Sum of the named contributions (``kind`` "pressure" [Pa] or "energy" [J/m^2])."""
    h = np.asarray(h, dtype=float)
    out = np.zeros_like(h)
    if hamaker is not None:
        vdw = vdw_pressure if kind == "pressure" else vdw_energy_per_area
        out = out + vdw(h, hamaker)
    if debye_length is not None:
        out = out + _edl_from_pair(
            h, debye_length, potentials, charges, model, permittivity, temperature, kind
        )
    elif potentials is not None or charges is not None:
        raise ParameterError("potentials/charges given without debye_length [m]")
    return out[()] if out.ndim == 0 else out


def surface_force_sphere_plane(
    D,
    radius,
    *,
    hamaker=None,
    debye_length=None,
    potentials=None,
    charges=None,
    model="constant_potential",
    permittivity=None,
    temperature=ROOM_TEMPERATURE,
):
    r"""Total DLVO sphere-plane force :math:`2\pi R\,W(D)` [N] (Derjaguin); arguments as
    :func:`disjoining_pressure` plus the sphere radius [m]."""
    return (
        2.0
        * np.pi
        * float(radius)
        * interaction_energy_per_area(
            D,
            hamaker=hamaker,
            debye_length=debye_length,
            potentials=potentials,
            charges=charges,
            model=model,
            permittivity=permittivity,
            temperature=temperature,
        )
    )
