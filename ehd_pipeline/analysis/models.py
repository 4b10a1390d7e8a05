"""Registry of force models for lmfit fits, with canonical parameter names.

Parameters (:data:`PARAMETERS`) have one canonical name, an SI unit, a
default (the value used when the parameter is fixed and not given; ``None``
means it must be given, e.g. the radius), bounds, and whether it is free by
default. Models (:data:`MODELS`) are *components* that add up to the force on
the probe [N] (positive = repulsive); :class:`ForceModel` combines them
(``"drainage+dlvo"``), names all missing parameters at once, never modifies
its inputs, and fits with lmfit.

Inputs (arrays of equal length, SI units):

``separation``
    D [m] of the data (tip position - contact); every component sees the
    corrected separation ``D - zero_offset`` (``zero_offset`` [m] shifts the
    zero of separation; it is a parameter of the combination).
``velocity``
    The *measured* sphere velocity dD/dt [m/s] (negative on approach), from
    the ``velocity`` stage -- not the nominal piezo speed.
``piezo_velocity``
    Base (cantilever body) velocity dh/dt [m/s].

Components (kind in brackets):

``drainage`` [hydrodynamic]
    Reynolds/Taylor drainage with Vinogradova's slip factor,
    F = 6 pi mu R^2 (-dD/dt) f*(D, b) / D (``walls``: "both" or "one" slipping).
``drag`` [drag]
    Cantilever-body drag with a constant coefficient, F = c (-dh/dt).
``drag_near_wall`` [drag]
    Distance-dependent beam drag (Zhu, Attard & Neto 2011),
    F = 6 pi mu L^2 (-dh/dt) / (D + H).
``vdw`` [conservative]
    Non-retarded van der Waals sphere-plane, F = -A R / (6 D^2).
``edl`` [conservative]
    Electric double layer (``model``: constant_potential, constant_charge,
    linear_superposition; ``debye``: "free" or from ``ionic_strength`` and
    ``temperature``; ``charge``: potentials or, for constant charge, surface
    charges).
``dlvo`` [conservative]
    ``vdw`` + ``edl`` (same options as ``edl``).
``baseline`` [baseline]
    A constant force offset ``baseline_offset`` [N].
``tilt`` [baseline]
    A residual linear baseline ``baseline_slope`` [N/m] x (data separation).

``hertz``, ``sneddon_sphere``, ``cone``, ``pyramid``, ``flat_punch``, ``jkr``, ``dmt`` [indentation]
    Contact mechanics after contact (:mod:`ehd_pipeline.analysis._indentation_models`,
    formulas in :mod:`ehd_pipeline.physics.contact_mechanics`): the force of a rigid
    indenter at depth ``zero_offset - D``; they see the *signed* corrected separation
    (negative in contact) and combine with ``baseline`` and ``tilt`` only.

``ehd`` [hydrodynamic, standalone]
    The EHD solver (drainage on a deformable wall, ``wall``: half_space or layer):
    fitted on its own, not summed with other components. Its settings are one
    dataclass (:class:`~ehd_pipeline.analysis._ehd_settings.EhdSettings`, the
    component's ``settings``) and its fits live in the module named by the
    component's ``fitter`` (:mod:`ehd_pipeline.analysis.ehd_fit`, imported only when
    used: the registry stays free of the solver).

Formulas are imported from :mod:`ehd_pipeline.physics` (never re-implemented
here). Further models plug in by :func:`register_model`.

Residual: every fit of the package minimises and reports
``(data - model) / sigma`` (:data:`RESIDUAL_DEFINITION`, the results file's convention).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import lmfit
import numpy as np

from ..errors import ConfigError, FitError
from ..physics import hydrodynamics as hyd
from ..physics import surface_forces as sf
from ..physics.constants import (
    BOLTZMANN,
    ELEMENTARY_CHARGE,
    ROOM_TEMPERATURE,
    WATER_RELATIVE_PERMITTIVITY,
)
from ._options import Option, resolve_options

__all__ = [
    "ParameterSpec",
    "PARAMETERS",
    "ModelComponent",
    "MODELS",
    "INPUTS",
    "register_model",
    "ForceModel",
    "ParameterEstimate",
    "FitReport",
    "summarize_fit",
    "parameter_record",
    "check_parameter",
    "minimize",
    "MinimizerRun",
    "default_max_nfev",
    "fit_residual",
    "SUCCESS_STATUSES",
    "RESIDUAL_DEFINITION",
    "standalone_model",
    "model_parameter_names",
]

#: Inputs a component may use -> unit.
INPUTS = MappingProxyType({"separation": "m", "velocity": "m/s", "piezo_velocity": "m/s"})

#: Smallest corrected separation used in an evaluation [m]; closer points are
#: evaluated at this value (so a trial zero offset cannot produce NaN) and
#: give a huge residual that pushes the fit back.
MIN_SEPARATION = 1e-12


@dataclass(frozen=True)
class ParameterSpec:
    """A canonical fit parameter.

    Attributes
    ----------
    name, unit, doc : str
    default : float or None
        Value when fixed and not given (``None``: must be given).
    minimum, maximum : float
        Bounds used when it is free.
    vary : bool
        Free by default.
    scale : float
        Typical magnitude [unit]: the minimiser works with value / scale, so
        that SI values of 1e-20 J or 1e-9 m do not meet its absolute
        tolerances and finite-difference steps.
    physical_minimum, physical_maximum : float
        The physical domain of the quantity [unit] (e.g. a viscosity is > 0, a
        slip length >= 0): every value given for it (fixed, start value,
        option, config) is checked against it (:func:`check_parameter`), and a
        free parameter that ends on a fit bound equal to a physical limit is
        reported ``at_physical_bound``, not as a failed fit.
    exclusive : bool
        The physical limits themselves are excluded (radius > 0, not >= 0).
    """

    name: str
    unit: str
    default: float | None
    minimum: float = -np.inf
    maximum: float = np.inf
    vary: bool = True
    doc: str = ""
    scale: float = 1.0
    physical_minimum: float = -np.inf
    physical_maximum: float = np.inf
    exclusive: bool = False

    def check(self, value, where: str = "") -> float:
        """``value`` as a float, or :class:`ConfigError` naming ``where``, the
        parameter and its physical domain (NaN, inf, non-numbers and values
        outside the domain are refused)."""
        label = f"{where}: " if where else ""
        if isinstance(value, bool):
            raise ConfigError(
                f"{label}parameter {self.name} must be a number [{self.unit}], got {value!r}"
            )
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{label}parameter {self.name} must be a number [{self.unit}], got {value!r}"
            ) from None
        if not np.isfinite(v):
            raise ConfigError(f"{label}parameter {self.name} must be finite, got {value!r}")
        lo, hi = self.physical_minimum, self.physical_maximum
        bad = (v <= lo or v >= hi) if self.exclusive else (v < lo or v > hi)
        if bad:
            raise ConfigError(
                f"{label}parameter {self.name} = {v!r} {self.unit} is outside "
                f"its physical domain ({self.domain()}); give a value in it"
            )
        return v

    def domain(self) -> str:
        lo, hi = self.physical_minimum, self.physical_maximum
        lt = "<" if self.exclusive else "<="
        parts = []
        if np.isfinite(lo):
            parts.append(f"{lo:g} {lt} ")
        parts.append(self.name)
        if np.isfinite(hi):
            parts.append(f" {lt} {hi:g}")
        if len(parts) == 1:
            return "any finite value"
        return "".join(parts) + (f" {self.unit}" if self.unit else "")


def _p(
    name,
    unit,
    default,
    minimum=-np.inf,
    maximum=np.inf,
    vary=True,
    doc="",
    scale=1.0,
    physical=(-np.inf, np.inf),
    exclusive=False,
):
    return ParameterSpec(
        name, unit, default, minimum, maximum, vary, doc, scale, physical[0], physical[1], exclusive
    )


_POS = (0.0, np.inf)
#: (4 kT/e)^2 [V^2] at the highest temperature the fits allow (400 K): the largest
#: |surface_potential_product| (tanh -> 1).
_GAMMA_V2_MAX = (4.0 * BOLTZMANN * 400.0 / ELEMENTARY_CHARGE) ** 2

#: The canonical parameters (names used in outputs, configs and the CLI).
PARAMETERS = MappingProxyType(
    {
        p.name: p
        for p in (
            _p("radius", "m", None, 0.0, np.inf, False, "sphere (probe) radius", 1e-6, _POS, True),
            _p(
                "viscosity",
                "Pa s",
                8.9e-4,
                0.0,
                np.inf,
                False,
                "liquid viscosity (default water, 25 C)",
                1e-3,
                _POS,
                True,
            ),
            _p("slip_length", "m", 0.0, 0.0, 1e-6, True, "Navier slip length", 1e-9, _POS),
            _p("zero_offset", "m", 0.0, -1e-6, 1e-6, True, "shift of the zero of separation", 1e-9),
            _p(
                "drag_coefficient",
                "N s/m",
                0.0,
                0.0,
                1e-3,
                True,
                "cantilever drag coefficient",
                1e-6,
                _POS,
            ),
            _p(
                "cantilever_effective_length",
                "m",
                1e-4,
                1e-7,
                1e-2,
                True,
                "effective radius of the beam (distance-dependent drag)",
                1e-6,
                _POS,
                True,
            ),
            _p(
                "cantilever_effective_height",
                "m",
                1e-5,
                1e-8,
                1e-2,
                True,
                "effective height of the beam above the probe apex",
                1e-6,
                _POS,
                True,
            ),
            _p(
                "hamaker_constant",
                "J",
                1e-20,
                -1e-18,
                1e-18,
                True,
                "Hamaker constant (> 0 attracts)",
                1e-20,
            ),
            _p(
                "debye_length",
                "m",
                1e-8,
                1e-10,
                1e-6,
                True,
                "Debye screening length",
                1e-9,
                _POS,
                True,
            ),
            _p(
                "ionic_strength",
                "mol/m^3",
                1.0,
                1e-5,
                1e4,
                True,
                "ionic strength (1 mM = 1 mol/m^3)",
                physical=_POS,
                exclusive=True,
            ),
            _p(
                "temperature",
                "K",
                ROOM_TEMPERATURE,
                200.0,
                400.0,
                False,
                "temperature",
                physical=_POS,
                exclusive=True,
            ),
            _p(
                "relative_permittivity",
                "",
                WATER_RELATIVE_PERMITTIVITY,
                1.0,
                200.0,
                False,
                "relative permittivity of the liquid",
                physical=(1.0, np.inf),
            ),
            _p("surface_potential_1", "V", -0.05, -0.5, 0.5, True, "potential of the probe", 1e-2),
            _p("surface_potential_2", "V", -0.05, -0.5, 0.5, True, "potential of the sample", 1e-2),
            _p(
                "surface_potential_product",
                "V^2",
                2.5e-3,
                -0.999 * _GAMMA_V2_MAX,
                0.999 * _GAMMA_V2_MAX,
                True,
                "weak-overlap double layer: (4kT/e)^2 tanh(e psi_1/4kT) tanh(e psi_2/4kT), = psi_1 "
                "psi_2 for |psi| << 4kT/e (103 mV at 25 C)",
                1e-3,
                (-_GAMMA_V2_MAX, _GAMMA_V2_MAX),
                True,
            ),
            _p(
                "surface_charge_1",
                "C/m^2",
                -0.005,
                -1.0,
                1.0,
                True,
                "surface charge of the probe",
                1e-3,
            ),
            _p(
                "surface_charge_2",
                "C/m^2",
                -0.005,
                -1.0,
                1.0,
                True,
                "surface charge of the sample",
                1e-3,
            ),
            _p("baseline_offset", "N", 0.0, -np.inf, np.inf, True, "constant force offset", 1e-12),
            _p(
                "baseline_slope",
                "N/m",
                0.0,
                -np.inf,
                np.inf,
                True,
                "residual baseline tilt, force per metre of separation",
                1e-6,
            ),
            # EHD wall parameters (ehd_fit.py fits them, in log10 space)
            _p(
                "youngs_modulus",
                "Pa",
                None,
                1e2,
                1e12,
                True,
                "Young's modulus of the wall",
                1e6,
                _POS,
                True,
            ),
            _p(
                "layer_thickness",
                "m",
                None,
                1e-9,
                1e-2,
                False,
                "soft layer thickness",
                1e-6,
                _POS,
                True,
            ),
            _p(
                "retardation_time",
                "s",
                0.0,
                0.0,
                1e4,
                False,
                "Kelvin-Voigt retardation time",
                1e-3,
                _POS,
            ),
            # indentation (contact mechanics after contact, analysis/indentation.py)
            _p(
                "poisson_ratio",
                "",
                0.5,
                -1.0,
                0.5,
                False,
                "Poisson ratio of the indented sample (given, not fitted)",
                1.0,
                (-1.0, 0.5),
            ),
            _p(
                "half_angle",
                "rad",
                None,
                1e-3,
                1.5,
                False,
                "indenter half angle: a cone's half opening angle, a pyramid's axis-to-face angle",
                1.0,
                (0.0, np.pi / 2),
                True,
            ),
            _p(
                "sample_thickness",
                "m",
                None,
                1e-9,
                1e-1,
                False,
                "thickness of the indented sample on its rigid support (bottom effect)",
                1e-6,
                _POS,
                True,
            ),
            _p(
                "work_of_adhesion",
                "J/m^2",
                0.0,
                0.0,
                10.0,
                True,
                "work of adhesion (JKR, DMT), 2 x the surface energy of like surfaces",
                1e-3,
                _POS,
            ),
        )
    }
)


def check_parameter(name: str, value, where: str = "", allowed=None) -> float:
    """Validate one fit parameter NAME and VALUE, whatever it came from.

    Parameters
    ----------
    name : str
        A canonical name (a per-curve ``name__i`` is checked as ``name``).
    value : object
        The value [SI unit of the parameter].
    where : str
        Where it came from, for the message (e.g. ``"--fix"``,
        ``"experiment.yaml analysis.fixed"``).
    allowed : sequence of str, optional
        The names the fit knows (default: every canonical name); a name not
        in it is refused, listing them.

    Returns
    -------
    float

    Raises
    ------
    ConfigError
        Unknown name (listing the allowed ones), a non-number, NaN/inf, or a
        value outside the parameter's physical domain.
    """
    base = str(name).split("__")[0]
    names = tuple(PARAMETERS) if allowed is None else tuple(allowed)
    if base not in PARAMETERS or (allowed is not None and base not in names and name not in names):
        label = f"{where}: " if where else ""
        raise ConfigError(f"{label}unknown parameter {name!r}; allowed: {', '.join(names)}")
    return PARAMETERS[base].check(value, where)


KINDS = ("hydrodynamic", "drag", "conservative", "baseline", "indentation")


@dataclass(frozen=True)
class ModelComponent:
    """A registered force component.

    Attributes
    ----------
    name : str
    kind : {"hydrodynamic", "drag", "conservative", "baseline"}
    function : callable(inputs: dict, params: dict, **options) -> ndarray, or None
        ``inputs["separation"]`` is the corrected separation. Returns force [N].
        None for a standalone model (it is evaluated by its fitter).
    parameters : callable(**options) -> tuple of str
        Canonical parameter names it uses (may depend on its options).
    inputs : tuple of str
    options : tuple of Option
    doc : str
    standalone : bool
        Fitted on its own by ``fitter`` (e.g. the EHD solver), never summed with
        other components in a :class:`ForceModel`.
    fitter : str
        Module that fits a standalone model (imported by :meth:`fitting_module` only
        when a fit runs).
    settings : type or None
        The dataclass of a standalone model's fit settings (built by keyword).
    """

    name: str
    kind: str
    function: Callable[..., np.ndarray] | None
    parameters: Callable[..., tuple[str, ...]]
    inputs: tuple[str, ...]
    options: tuple[Option, ...] = ()
    doc: str = ""
    standalone: bool = False
    fitter: str = ""
    settings: Any = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"model {self.name!r}: kind must be one of {KINDS}")
        bad = [i for i in self.inputs if i not in INPUTS]
        if bad:
            raise ValueError(f"model {self.name!r}: unknown inputs {bad}")
        if self.standalone != bool(self.fitter) or (self.function is None) != self.standalone:
            raise ValueError(
                f"model {self.name!r}: a standalone model has a fitter and no force "
                "function; a summed component has a function and no fitter"
            )

    def fitting_module(self):
        """The module that fits this standalone model (imported now)."""
        import importlib

        return importlib.import_module(self.fitter)

    def all_parameters(self) -> tuple[str, ...]:
        """Every canonical parameter the model can have over its option choices."""
        variants = [{}]
        for o in self.options:
            choices = o.choices if o.choices else ((False, True) if o.kind == "bool" else ())
            if choices:
                variants = [dict(v, **{o.name: c}) for v in variants for c in choices]
        names: list[str] = []
        for v in variants:
            opts = resolve_options(self.options, v, f"model {self.name!r}")
            names.extend(n for n in self.parameters(**opts) if n not in names)
        return tuple(names)


#: Registered components, by name.
MODELS: dict[str, ModelComponent] = {}

#: Components that must not be combined (they contain each other).
_CONFLICTS = {
    frozenset(("dlvo", "vdw")),
    frozenset(("dlvo", "edl")),
    frozenset(("drag", "drag_near_wall")),
}


def register_model(component: ModelComponent) -> ModelComponent:
    """Add a component to :data:`MODELS`; its parameters must be canonical."""
    if component.name in MODELS:
        raise ValueError(f"model {component.name!r} registered twice")
    defaults = resolve_options(component.options, {}, f"model {component.name!r}")
    unknown = [p for p in component.parameters(**defaults) if p not in PARAMETERS]
    if unknown:
        raise ValueError(f"model {component.name!r}: non-canonical parameters {unknown}")
    MODELS[component.name] = component
    return component


def standalone_model(model: str) -> ModelComponent | None:
    """The registered standalone component if ``model`` (a model string such as
    ``"ehd"`` or ``"drainage+dlvo"``) is one, else None.

    Raises
    ------
    ConfigError
        A standalone component combined with others (``"ehd+vdw"``).
    """
    parts = [c.strip() for c in str(model).split("+")]
    alone = [c for c in parts if c in MODELS and MODELS[c].standalone]
    if not alone:
        return None
    if len(parts) > 1:
        _parse_components(parts)  # names the standalone component
    return MODELS[alone[0]]


def model_parameter_names(model: str) -> tuple[str, ...] | None:
    """Every canonical parameter a standalone ``model`` can have (None for a sum of
    components, whose names depend on the options: :class:`ForceModel`)."""
    comp = standalone_model(model)
    return None if comp is None else comp.all_parameters()


def _approach_speed(inputs, name):
    return -np.asarray(inputs[name], float)


# ----------------------------------------------------------------------------- components
def _drainage(inputs, p, walls):
    D = inputs["separation"]
    f0 = hyd.taylor_force(D, p["radius"], p["viscosity"], _approach_speed(inputs, "velocity"))
    b = p["slip_length"]
    return f0 if b == 0 else f0 * hyd.slip_factor(D, b, walls)


register_model(
    ModelComponent(
        "drainage",
        "hydrodynamic",
        _drainage,
        lambda walls: ("radius", "viscosity", "slip_length"),
        ("separation", "velocity"),
        (Option("walls", "both", "", "slipping walls", kind="str", choices=hyd.SLIP_WALLS),),
        "Reynolds/Taylor drainage with Vinogradova's slip factor, measured sphere velocity",
    )
)

register_model(
    ModelComponent(
        "drag",
        "drag",
        lambda inputs, p: hyd.cantilever_drag_force(
            _approach_speed(inputs, "piezo_velocity"), p["drag_coefficient"]
        ),
        lambda: ("drag_coefficient",),
        ("piezo_velocity",),
        (),
        "cantilever-body drag, constant coefficient",
    )
)

register_model(
    ModelComponent(
        "drag_near_wall",
        "drag",
        lambda inputs, p: hyd.cantilever_drag_force_near_wall(
            inputs["separation"],
            _approach_speed(inputs, "piezo_velocity"),
            p["viscosity"],
            p["cantilever_effective_length"],
            p["cantilever_effective_height"],
        ),
        lambda: ("viscosity", "cantilever_effective_length", "cantilever_effective_height"),
        ("separation", "piezo_velocity"),
        (),
        "distance-dependent cantilever drag (Zhu, Attard & Neto 2011)",
    )
)

register_model(
    ModelComponent(
        "vdw",
        "conservative",
        lambda inputs, p: sf.vdw_force_sphere_plane(
            inputs["separation"], p["radius"], p["hamaker_constant"]
        ),
        lambda: ("radius", "hamaker_constant"),
        ("separation",),
        (),
        "non-retarded van der Waals, sphere-plane",
    )
)

_EDL_OPTIONS = (
    Option(
        "model",
        "constant_potential",
        "",
        "double-layer boundary condition",
        kind="str",
        choices=sf.EDL_MODELS,
    ),
    Option(
        "debye",
        "free",
        "",
        "Debye length free, or from ionic strength and temperature",
        kind="str",
        choices=("free", "ionic_strength"),
    ),
    Option(
        "charge",
        "potential",
        "",
        "parametrise by the two surface potentials, (constant_charge "
        "only) the two surface charges, or (linear_superposition only) their one "
        "identifiable combination surface_potential_product",
        kind="str",
        choices=("potential", "charge", "product"),
    ),
)


def _edl_parameters(model, debye, charge):
    if charge == "charge" and model != "constant_charge":
        raise ConfigError(
            f"model 'edl': option charge='charge' needs model='constant_charge', "
            f"got model={model!r}"
        )
    if charge == "product" and model != "linear_superposition":
        raise ConfigError(
            f"model 'edl': option charge='product' needs "
            f"model='linear_superposition' (the weak-overlap force depends on "
            f"the potentials through their product only), got model={model!r}"
        )
    names = ["radius", "relative_permittivity"]
    names += ["debye_length"] if debye == "free" else ["ionic_strength", "temperature"]
    if model == "linear_superposition" and "temperature" not in names:
        names.append("temperature")
    names += {
        "charge": ["surface_charge_1", "surface_charge_2"],
        "product": ["surface_potential_product"],
    }.get(charge, ["surface_potential_1", "surface_potential_2"])
    return tuple(names)


def _product_potentials(product, temperature):
    """Two potentials [V] (equal magnitude) whose weak-overlap factor
    (4kT/e)^2 tanh(e psi_1/4kT) tanh(e psi_2/4kT) is ``product`` [V^2]."""
    kt4 = 4.0 * BOLTZMANN * temperature / ELEMENTARY_CHARGE
    g = min(np.sqrt(abs(product)) / kt4, 1.0 - 1e-12)
    psi = kt4 * np.arctanh(g)
    return psi, (psi if product >= 0 else -psi)


def _edl(inputs, p, model, debye, charge):
    eps_r = p["relative_permittivity"]
    temperature = p.get("temperature", ROOM_TEMPERATURE)
    lam = (
        p["debye_length"]
        if debye == "free"
        else sf.debye_length(p["ionic_strength"], temperature, eps_r)
    )
    if charge == "charge":
        kw = {"charge_1": p["surface_charge_1"], "charge_2": p["surface_charge_2"]}
    elif charge == "product":
        psi1, psi2 = _product_potentials(p["surface_potential_product"], temperature)
        kw = {"potential_1": psi1, "potential_2": psi2}
    else:
        kw = {"potential_1": p["surface_potential_1"], "potential_2": p["surface_potential_2"]}
    return sf.edl_force_sphere_plane(
        inputs["separation"],
        p["radius"],
        lam,
        model=model,
        permittivity=eps_r,
        temperature=temperature,
        **kw,
    )


register_model(
    ModelComponent(
        "edl",
        "conservative",
        _edl,
        _edl_parameters,
        ("separation",),
        _EDL_OPTIONS,
        "electric double layer, sphere-plane (Derjaguin)",
    )
)


def _dlvo_parameters(model, debye, charge):
    names = list(_edl_parameters(model, debye, charge))
    names.insert(1, "hamaker_constant")
    return tuple(names)


register_model(
    ModelComponent(
        "dlvo",
        "conservative",
        lambda inputs, p, **o: MODELS["vdw"].function(inputs, p) + _edl(inputs, p, **o),
        _dlvo_parameters,
        ("separation",),
        _EDL_OPTIONS,
        "van der Waals + double layer",
    )
)

register_model(
    ModelComponent(
        "baseline",
        "baseline",
        lambda inputs, p: np.full(np.shape(inputs["separation"]), float(p["baseline_offset"])),
        lambda: ("baseline_offset",),
        ("separation",),
        (),
        "constant force offset",
    )
)

register_model(
    ModelComponent(
        "tilt",
        "baseline",
        lambda inputs, p: float(p["baseline_slope"]) * (inputs["separation"] + p["zero_offset"]),
        lambda: ("baseline_slope",),
        ("separation",),
        (),
        "residual linear baseline, baseline_slope x separation of the data",
    )
)


# ----------------------------------------------------------------------------- fit reports
#: What the residual of every fit is (stored with each :class:`FitReport`): the one
#: convention of the package, that of the results file
#: (:data:`ehd_pipeline.io.results.RESIDUAL_DEFINITION`).
RESIDUAL_DEFINITION = "(data - model) / sigma"
#: The sign conventions of the data every force fit sees.
SIGN_CONVENTION = (
    "force positive = repulsive; separation positive out of contact (D = tip "
    "position - contact); velocity dD/dt negative on approach"
)

#: Statuses of a fit whose parameters and standard errors can be used.
SUCCESS_STATUSES = ("ok", "at_physical_bound")


@dataclass(frozen=True, kw_only=True)
class ParameterEstimate:
    """A fitted (or fixed) parameter, in SI units.

    Attributes
    ----------
    name, unit : str
    value : float
    stderr : float or None
        One standard error (None when fixed, resting on a physical bound, or
        when the covariance is unavailable).
    vary : bool
        Free in the fit (a parameter that ended on its physical bound stays
        ``vary=True`` with ``at_bound="physical_minimum"``/``"physical_maximum"``).
    at_bound : str or None
        "minimum" or "maximum" when a free parameter ended on a fit bound,
        "physical_minimum"/"physical_maximum" when that bound is the physical
        limit of the quantity (e.g. slip length 0).
    expr : str or None
        Constraint expression for a tied parameter.
    minimum, maximum : float
        Bounds of the fit [unit] (-inf/inf: none; fixed parameters: their value's
        bounds are not used and are reported as -inf/inf).
    initial : float
        Start value [unit] (the fixed value for a fixed parameter).
    """

    name: str
    unit: str
    value: float
    stderr: float | None
    vary: bool
    at_bound: str | None = None
    expr: str | None = None
    minimum: float = -np.inf
    maximum: float = np.inf
    initial: float = np.nan

    def to_dict(self) -> dict:
        return {
            "value": self.value,
            "stderr": self.stderr,
            "unit": self.unit,
            "vary": self.vary,
            "at_bound": self.at_bound,
            "minimum": self.minimum,
            "maximum": self.maximum,
            "initial": self.initial,
        }


@dataclass(frozen=True, eq=False, kw_only=True)
class FitReport:
    """Outcome of a least-squares fit, honest about failure (built by keyword).

    Attributes
    ----------
    params : mapping of str to ParameterEstimate
    correlations : ndarray
        Correlation matrix of the free parameters (NaN when unavailable).
    free : tuple of str
        Names of the free parameters (order of ``correlations``, ``covariance``).
    covariance : ndarray or None
    chisqr, redchi : float
        Weighted chi-square and reduced chi-square.
    ndata, nvarys, nfev : int
        ``ndata``: the points actually fitted.
    residual : ndarray
        Weighted residual, see ``residual_definition``.
    status : str
        "ok", "at_physical_bound" (a free parameter rests on its physical limit,
        e.g. slip length 0: the others are fitted with it held there; usable),
        "no_convergence", "stopped_at_cap" (evaluation or wall-time cap), "at_bounds",
        "singular_covariance" or "failed" (and, for EHD fits, the findings of
        :mod:`ehd_pipeline.analysis.ehd_fit`).
    success : bool
        ``status`` in :data:`SUCCESS_STATUSES`.
    message : str
    residual_definition : str
        How ``residual`` is made (default :data:`RESIDUAL_DEFINITION`).
    sigma : float or ndarray or None
        The sigma of the residual [unit of the data] (per point or one value;
        None when unknown).
    sign_convention : str
        Sign conventions of the fitted data (default :data:`SIGN_CONVENTION`).
    uncertainty_terms : mapping of str to mapping of str to float
        Extra uncertainty contributions per parameter besides the statistical
        standard error, e.g. ``{"discretisation": {"youngs_modulus": 1.2e3}}``
        (EHD fits: the solver's discretisation error), shown separately.
    """

    params: Mapping[str, ParameterEstimate]
    correlations: np.ndarray
    free: tuple[str, ...]
    covariance: np.ndarray | None
    chisqr: float
    redchi: float
    ndata: int
    nvarys: int
    nfev: int
    residual: np.ndarray
    status: str
    success: bool
    message: str
    lmfit_result: Any = field(default=None, repr=False)
    residual_definition: str = RESIDUAL_DEFINITION
    sigma: Any = None
    sign_convention: str = SIGN_CONVENTION
    uncertainty_terms: Mapping[str, Mapping[str, float]] = field(
        default_factory=lambda: MappingProxyType({})
    )

    def value(self, name: str) -> float:
        return self.params[name].value

    def stderr(self, name: str) -> float | None:
        return self.params[name].stderr

    def correlation(self, a: str, b: str) -> float:
        return float(self.correlations[self.free.index(a), self.free.index(b)])

    def total_uncertainty(self, name: str) -> float | None:
        """The standard error and every extra uncertainty term of ``name`` in quadrature."""
        se = self.params[name].stderr
        if se is None:
            return None
        extra = [t.get(name, 0.0) for t in self.uncertainty_terms.values()]
        return float(np.sqrt(se**2 + sum(e**2 for e in extra)))


def parameter_record(est, fit=None):
    """A results-file :class:`~ehd_pipeline.io.results.Parameter` from a fit's
    :class:`~ehd_pipeline.analysis.models.ParameterEstimate`: value, statistical error,
    unit, vary, bounds (free parameters only), start value and, from ``fit`` (the
    :class:`~ehd_pipeline.analysis.models.FitReport`), its further uncertainty terms."""
    from ..io.results import Parameter

    terms = dict(getattr(fit, "uncertainty_terms", None) or {})
    return Parameter(
        est.value,
        est.stderr,
        est.unit,
        vary=bool(est.vary),
        min=est.minimum if est.vary else None,
        max=est.maximum if est.vary else None,
        init=est.initial if np.isfinite(est.initial) else (None if est.vary else est.value),
        uncertainty_terms={t: float(v[est.name]) for t, v in terms.items() if est.name in v},
    )


#: |correlation| above which the covariance is called (nearly) singular.
SINGULAR_CORRELATION = 0.9999


#: Statuses of a fit, most severe first: the status is the first of its findings here.
STATUS_PRIORITY = (
    "failed",
    "stopped_at_cap",
    "no_convergence",
    "solver_failed",
    "singular_covariance",
    "unidentifiable",
    "at_bounds",
    "poor_fit",
    "poorly_determined",
    "at_physical_bound",
)


def summarize_fit(
    result,
    units: Mapping[str, str],
    scales: Mapping[str, float] | None = None,
    extra_message: str = "",
    *,
    initial: Mapping[str, float] | None = None,
    held: Mapping[str, str] | None = None,
    cap: str | None = None,
    cap_limit: float | None = None,
    cap_hint: str | None = None,
    sigma=None,
    nfev: int | None = None,
    residual_definition: str = RESIDUAL_DEFINITION,
    sign_convention: str = SIGN_CONVENTION,
    transforms: Mapping[str, tuple[str, float]] | None = None,
    names: Sequence[str] | None = None,
    bounds: Mapping[str, tuple] | None = None,
    findings: Sequence[tuple[str, str]] = (),
    positive: Sequence[str] = (),
) -> FitReport:
    """A :class:`FitReport` from an lmfit ``MinimizerResult``, with an honest status: the
    one summariser of every fit of the package (force models, EHD, dynamic).

    ``scales`` maps each lmfit parameter name to the factor that turns its
    (scaled) value into SI; the report is in SI units. ``initial``: start
    values (lmfit units) by name; ``held``: parameters :func:`minimize` held on
    their physical limit (name -> "minimum"/"maximum"); ``cap``: the cap that stopped the minimiser
    ("evaluations" or "wall_time"), ``cap_limit`` its value (evaluations or [s];
    :attr:`MinimizerRun.max_nfev` / ``max_time``) and ``cap_hint`` how to raise it
    (default: the ``max_nfev`` / ``max_time`` keyword of the fit); ``sigma``: the sigma
    of the residual [SI].

    Reparametrised fits: ``transforms`` maps a reported (canonical) name to
    ``(internal, derivative)``: the free lmfit variable it is computed from (the
    canonical one is an lmfit expression of it, in SI) and d(SI value)/d(internal)
    at the optimum (e.g. E ln 10 for ``log10_youngs_modulus``); the canonical name
    replaces the internal one in ``free``, the covariance and the bounds messages.
    ``names``: the lmfit names reported (default all); ``bounds``: SI bounds of
    reported names (default the lmfit bounds x scale). ``findings``: further
    (status, message) pairs of the caller (e.g. ``unidentifiable``); ``positive``:
    free parameters called ``poorly_determined`` when their standard error exceeds
    their value. The status is the first of all findings in :data:`STATUS_PRIORITY`.
    """
    params = result.params
    transforms = dict(transforms or {})
    canon = {internal: name for name, (internal, _) in transforms.items()}
    deriv = {internal: float(d) for _, (internal, d) in transforms.items()}
    scales = {n: float((scales or {}).get(n, 1.0)) for n in params}
    initial = dict(initial or {})
    held = dict(held or {})
    bounds = dict(bounds or {})
    free_int = tuple(n for n in result.var_names if n not in held)
    free = tuple(canon.get(n, n) for n in free_int)
    covar = getattr(result, "covar", None)
    n = len(free)
    messages, statuses = [], []
    corr = np.full((n, n), np.nan)
    if covar is not None:
        sv = np.array([deriv.get(f, scales[f]) for f in free_int])
        covar = np.array(covar, float) * np.outer(sv, sv)
        d = np.sqrt(np.abs(np.diag(covar)))
        if np.all(np.isfinite(covar)) and np.all(d > 0):
            corr = covar / np.outer(d, d)
    if cap is not None:
        statuses.append("stopped_at_cap")
        key = "max_nfev" if cap == "evaluations" else "max_time"
        what = "residual evaluations" if key == "max_nfev" else "wall time"
        if cap_limit is None:
            what += f" ({key})"
        else:
            limit = f"{int(cap_limit)}" if key == "max_nfev" else f"{cap_limit:g} s"
            what += f" ({key} = {limit})"
        messages.append(
            f"the cap on {what} was reached after {result.nfev if nfev is None else nfev} "
            f"evaluations, before convergence ({result.message}): the values are the last "
            f"ones tried, not an optimum; {cap_hint or f'raise the fit keyword {key}'} if "
            "the fit needs more (a model that cannot describe the data may never converge)"
        )
    elif not result.success:
        statuses.append("no_convergence")
        messages.append(f"the minimiser did not converge: {result.message}")
    at_bounds = {}
    for name in free_int:
        p = params[name]
        span = p.max - p.min if np.isfinite(p.max - p.min) else max(abs(p.value), 1e-300)
        tol = 1e-6 * span
        if np.isfinite(p.min) and p.value - p.min <= tol:
            at_bounds[canon.get(name, name)] = "minimum"
        elif np.isfinite(p.max) and p.max - p.value <= tol:
            at_bounds[canon.get(name, name)] = "maximum"
    singular = covar is None or not np.all(np.isfinite(corr))
    worst = None
    if not singular and n > 1:
        off = np.abs(corr - np.eye(n))
        i, j = np.unravel_index(int(np.argmax(off)), off.shape)
        if off[i, j] > SINGULAR_CORRELATION:
            singular = True
            worst = (free[i], free[j], corr[i, j])
    if singular and n > 0:
        statuses.append("singular_covariance")
        if worst is not None:
            messages.append(
                f"the covariance is (nearly) singular: {worst[0]} and {worst[1]} "
                f"are correlated at {worst[2]:+.6f}; they cannot be determined "
                f"separately (fix one or add data that separates them)"
            )
        else:
            messages.append(
                "the covariance matrix is singular (some parameter is not "
                "identifiable from these data); no standard errors"
            )

    def bound_of(k, side):
        if k in bounds:
            return bounds[k][0 if side == "minimum" else 1]
        p = params[k]
        return (p.min if side == "minimum" else p.max) * scales[k]

    if at_bounds:
        statuses.append("at_bounds")
        messages.append(
            "parameter(s) at a bound: "
            + ", ".join(
                f"{k} ({v} {bound_of(k, v):g} {units.get(k, '')})" for k, v in at_bounds.items()
            )
            + "; their standard errors are not reliable"
        )
    held_side = {name: f"physical_{side}" for name, side in held.items()}
    if held:
        statuses.append("at_physical_bound")
        messages.append(
            "parameter(s) resting on a physical limit: "
            + ", ".join(f"{k} = {params[k].value * scales[k]:g} {units.get(k, '')}" for k in held)
            + " (the data prefer a value at or beyond it); the other parameters were fitted "
            "with it held there, so their standard errors are conditional on it; none for it"
        )
    estimates = {}
    reported = tuple(names) if names is not None else tuple(params)
    for name in reported:
        p = params[name]
        internal = transforms[name][0] if name in transforms else name
        q = params[internal]
        sc = 1.0 if name in transforms else scales[name]
        vary = bool(q.vary) or name in held
        stderr = q.stderr if (q.vary or p.expr) and not singular and name not in held else None
        if name in transforms and stderr is not None:
            stderr = stderr * deriv[internal]
        elif stderr is not None:
            stderr = stderr * sc
        if stderr is not None and not np.isfinite(stderr):
            stderr = None
        if name in bounds and vary:
            lo, hi = bounds[name]
        else:
            lo = q.min * sc if vary and name not in transforms else -np.inf
            hi = q.max * sc if vary and name not in transforms else np.inf
        init = initial.get(name, p.init_value if p.init_value is not None else p.value)
        estimates[name] = ParameterEstimate(
            name=name,
            unit=units.get(name, ""),
            value=float(p.value) * sc,
            stderr=None if stderr is None else float(stderr),
            vary=vary,
            at_bound=held_side.get(name, at_bounds.get(name)),
            expr=None if name in transforms else p.expr,
            minimum=float(lo),
            maximum=float(hi),
            initial=float(init) * sc,
        )
    if not singular:
        poor = [
            k
            for k in free
            if k in estimates
            and k not in at_bounds
            and (
                estimates[k].stderr is None
                or (k in positive and estimates[k].stderr > abs(estimates[k].value))
            )
        ]
        if poor:
            statuses.append("poorly_determined")
            messages.append(
                "poorly determined (relative standard error > 100 % or none): " + ", ".join(poor)
            )
    for st, msg in findings:
        statuses.append(st)
        messages.append(msg)
    if extra_message:
        messages.append(extra_message)
    status = next((s for s in STATUS_PRIORITY if s in statuses), "ok")
    message = "; ".join(messages) if messages else "fit converged; covariance well defined"
    resid = np.asarray(
        getattr(result, "residual", None) if getattr(result, "residual", None) is not None else [],
        float,
    )
    ndata = int(getattr(result, "ndata", resid.size))
    chisqr = float(getattr(result, "chisqr", np.sum(resid**2) if resid.size else np.nan))
    redchi = float(getattr(result, "redchi", chisqr / max(ndata - n, 1)))
    return FitReport(
        params=MappingProxyType(estimates),
        correlations=corr,
        free=free,
        covariance=covar,
        chisqr=chisqr,
        redchi=redchi,
        ndata=ndata,
        nvarys=int(n),
        nfev=int(result.nfev if nfev is None else nfev),
        residual=resid,
        status=status,
        success=status in SUCCESS_STATUSES,
        message=message,
        lmfit_result=result,
        residual_definition=residual_definition,
        sigma=sigma,
        sign_convention=sign_convention,
    )


def failed_report(
    params: lmfit.Parameters,
    units,
    scales,
    message,
    ndata,
    *,
    sigma=None,
    residual_definition: str = RESIDUAL_DEFINITION,
    sign_convention: str = SIGN_CONVENTION,
    names: Sequence[str] | None = None,
    free: Sequence[str] | None = None,
) -> FitReport:
    """A :class:`FitReport` with status "failed" (the minimiser raised); ``names``: the
    lmfit names reported (default all), ``free``: the free ones (default the varying
    lmfit parameters; a reparametrised fit names its canonical parameters)."""
    scales = scales or {}
    estimates = {}
    free = tuple(n for n, p in params.items() if p.vary) if free is None else tuple(free)
    for n in params if names is None else names:
        p = params[n]
        sc = scales.get(n, 1.0)
        vary = bool(p.vary) or n in free
        estimates[n] = ParameterEstimate(
            name=n,
            unit=units.get(n, ""),
            value=float(p.value) * sc,
            stderr=None,
            vary=vary,
            expr=p.expr if names is None else None,
            minimum=float(p.min * sc) if p.vary else -np.inf,
            maximum=float(p.max * sc) if p.vary else np.inf,
            initial=float(p.value) * sc,
        )
    k = len(free)
    return FitReport(
        params=MappingProxyType(estimates),
        correlations=np.full((k, k), np.nan),
        free=free,
        covariance=None,
        chisqr=np.nan,
        redchi=np.nan,
        ndata=ndata,
        nvarys=k,
        nfev=0,
        residual=np.array([]),
        status="failed",
        success=False,
        message=message,
        residual_definition=residual_definition,
        sigma=sigma,
        sign_convention=sign_convention,
    )


# ----------------------------------------------------------------------------- the minimiser
@dataclass(frozen=True, kw_only=True)
class MinimizerRun:
    """What :func:`minimize` did.

    Attributes
    ----------
    result : lmfit.MinimizerResult or None
        None when the minimiser raised (``error`` says why).
    error : str or None
    cap : str or None
        "evaluations" or "wall_time" when a cap stopped it.
    held : mapping of str to str
        Free parameters that ended on a physical limit and were held there
        for a second pass (name -> "minimum" or "maximum").
    initial : mapping of str to float
        Start values (lmfit units) of every parameter.
    nfev : int
        Residual evaluations of all passes.
    seconds : float
        Wall time of all passes [s].
    max_nfev : int
        The cap on evaluations applied (given, or :func:`default_max_nfev`).
    max_time : float or None
        The cap on wall time applied [s] (None: none).
    """

    result: Any
    error: str | None
    cap: str | None
    held: Mapping[str, str]
    initial: Mapping[str, float]
    nfev: int
    seconds: float
    max_nfev: int
    max_time: float | None = None

    @property
    def cap_limit(self) -> float | None:
        """The value of the cap that stopped the run (``cap``), else None."""
        if self.cap == "evaluations":
            return self.max_nfev
        return self.max_time if self.cap == "wall_time" else None


def physical_limits(
    params: lmfit.Parameters, scales: Mapping[str, float] | None = None
) -> dict[str, tuple]:
    """The physical limits of canonical (or ``name__i``) lmfit parameters, in their units."""
    out = {}
    for n in params:
        spec = PARAMETERS.get(n.split("__")[0])
        if spec is None:
            continue
        sc = float((scales or {}).get(n, 1.0))
        out[n] = (spec.physical_minimum / sc, spec.physical_maximum / sc)
    return out


def default_max_nfev(nvarys: int) -> int:
    """Default cap on the residual evaluations of a fit (:func:`minimize` with
    ``max_nfev=None``).

    ``max(2000, 100 (nvarys + 1))``: converging force fits of this package take 10-150
    (28 free parameters over four curves: 117, ``reports/decouple_speed.md``);
    lmfit's own default, 2000 (nvarys + 1), lets a fit of a model that does not
    describe the data run for many minutes before it says so.
    """
    return max(2000, 100 * (int(nvarys) + 1))


def minimize(
    residual,
    params: lmfit.Parameters,
    *,
    method: str = "leastsq",
    max_nfev: int | None = None,
    max_time: float | None = None,
    physical: Mapping[str, tuple] | None = None,
    raises=(),
    **kws,
) -> MinimizerRun:
    """The one lmfit minimisation of the package (force models and EHD fits).

    Parameters
    ----------
    residual : callable(lmfit.Parameters) -> ndarray
    params : lmfit.Parameters
        Not modified.
    method : str
        lmfit method ("leastsq" or "least_squares").
    max_nfev : int, optional
        Cap on residual evaluations (all passes together); default
        :func:`default_max_nfev` of the free parameters (the EHD and dynamic fits
        pass their own).
    max_time : float, optional
        Cap on wall time [s] (checked after each evaluation).
    physical : mapping of str to (float, float), optional
        Physical limits of parameters (lmfit units). A free parameter that ends
        within 1e-6 of its fit span on a fit bound equal to such a limit
        (slip length 0) is held there and the fit repeated from the optimum: the
        other parameters then get a covariance conditional on it (a parameter on
        a bound has no Gaussian error), and the status says ``at_physical_bound``.
    raises : tuple of exception types
        Exceptions of the residual taken as a failed fit (``error``) instead
        of propagating (ValueError, FloatingPointError, LinAlgError always are).
    **kws
        Passed to :func:`lmfit.minimize` (e.g. ``diff_step``, ``ftol``).
    """
    import time

    t0 = time.perf_counter()
    initial = {n: float(p.value) for n, p in params.items()}
    if max_nfev is None:
        max_nfev = default_max_nfev(sum(bool(p.vary) for p in params.values()))
    max_nfev = int(max_nfev)
    state = {"n": 0, "cap": None}

    def stop(pars, it, resid, *args, **kw):
        if state["cap"] is not None:  # lmfit's re-evaluation after the abort
            return True
        state["n"] += 1
        if state["n"] >= max_nfev:
            state["cap"] = "evaluations"
            return True
        if max_time is not None and time.perf_counter() - t0 > max_time:
            state["cap"] = "wall_time"
            return True
        return False

    catch = (ValueError, FloatingPointError, np.linalg.LinAlgError) + tuple(raises)
    big = 10**9

    def one(pars):
        try:
            with np.errstate(all="ignore"):
                return lmfit.minimize(
                    residual, pars, method=method, iter_cb=stop, max_nfev=big, **kws
                ), None
        except catch as exc:
            return None, f"fit failed: {exc}"

    res, err = one(params.copy())
    held = []
    if res is not None and state["cap"] is None and physical:
        for n in res.var_names:
            p = res.params[n]
            lim = physical.get(n)
            if lim is None:
                continue
            span = p.max - p.min if np.isfinite(p.max - p.min) else max(abs(p.value), 1.0)
            tol = 1e-6 * span
            for side, bound, limit in (("minimum", p.min, lim[0]), ("maximum", p.max, lim[1])):
                if np.isfinite(bound) and abs(bound - limit) <= tol and abs(p.value - bound) <= tol:
                    held.append((n, side, bound))
        if held:
            pars = res.params.copy()
            for n, side, bound in held:
                pars[n].set(value=bound, vary=False)
            res2, err2 = one(pars)
            if res2 is not None:
                res = res2
            else:
                held = []
    return MinimizerRun(
        result=res,
        error=err,
        cap=state["cap"],
        held=MappingProxyType({n: side for n, side, _ in held}),
        initial=MappingProxyType(initial),
        nfev=state["n"],
        seconds=time.perf_counter() - t0,
        max_nfev=max_nfev,
        max_time=max_time,
    )


#: How to raise each cap of a force fit (:func:`fit_residual`), named in its message.
FORCE_CAP_HINTS = MappingProxyType(
    {
        "evaluations": "raise max_nfev (the keyword of ForceModel.fit and decouple.fit_global; "
        "'analysis: max_nfev:' in the experiment file or the 'ehd fit --config' file)",
        "wall_time": "raise max_time [s] (the keyword of ForceModel.fit and decouple.fit_global)",
    }
)


def fit_residual(
    residual,
    params: lmfit.Parameters,
    units: Mapping[str, str],
    scales: Mapping[str, float],
    *,
    ndata: int,
    sigma=None,
    max_nfev: int | None = None,
    max_time: float | None = None,
    residual_definition: str = RESIDUAL_DEFINITION,
    failure_prefix: str = "",
) -> FitReport:
    """The one force fit: :func:`minimize` of ``residual`` (lmfit "leastsq", NaN raises,
    the parameters' physical limits from :func:`physical_limits`) summarised by
    :func:`summarize_fit` (:func:`failed_report` when the residual raised).

    Shared by :meth:`ForceModel.fit` and :func:`~.decouple.fit_global`. ``max_nfev``
    defaults to :func:`default_max_nfev` of the free parameters; a fit stopped by either
    cap has status ``stopped_at_cap`` and a message naming the cap and how to raise it.
    ``ndata``: the points fitted (for the failed report); ``sigma`` [N]: the sigma of the
    residual; ``failure_prefix``: put before the failure message (e.g. "global ").
    """
    run = minimize(
        residual,
        params,
        method="leastsq",
        nan_policy="raise",
        max_nfev=max_nfev,
        max_time=max_time,
        physical=physical_limits(params, scales),
    )
    if run.result is None:
        return failed_report(
            params,
            units,
            scales,
            f"{failure_prefix}{run.error}",
            ndata,
            sigma=sigma,
            residual_definition=residual_definition,
        )
    return summarize_fit(
        run.result,
        units,
        scales,
        initial=run.initial,
        held=run.held,
        cap=run.cap,
        cap_limit=run.cap_limit,
        cap_hint=FORCE_CAP_HINTS.get(run.cap),
        sigma=sigma,
        nfev=run.nfev,
        residual_definition=residual_definition,
    )


def scale_of(name: str) -> float:
    """The scale of a canonical (or per-curve ``name__i``) parameter."""
    return PARAMETERS[name.split("__")[0]].scale


# ----------------------------------------------------------------------------- force model
def _parse_components(components) -> tuple[str, ...]:
    if isinstance(components, str):
        components = tuple(c.strip() for c in components.split("+") if c.strip())
    components = tuple(components)
    if not components:
        raise ConfigError("a force model needs at least one component; known: " + ", ".join(MODELS))
    unknown = [c for c in components if c not in MODELS]
    if unknown:
        raise ConfigError(
            f"unknown model component(s) {', '.join(map(repr, unknown))}; "
            f"known: {', '.join(MODELS)}"
        )
    alone = [c for c in components if MODELS[c].standalone]
    if alone:
        raise ConfigError(
            f"model {alone[0]!r} is a model of its own ({MODELS[alone[0]].doc}); it does "
            "not combine with other components and is fitted by "
            f"{MODELS[alone[0]].fitter}"
        )
    if len(set(components)) != len(components):
        raise ConfigError(f"a model component is listed twice in {'+'.join(components)}")
    indenters = [c for c in components if MODELS[c].kind == "indentation"]
    if len(indenters) > 1:
        raise ConfigError(
            f"model components {' and '.join(indenters)} are two indentation models; use one"
        )
    if indenters and any(MODELS[c].kind not in ("indentation", "baseline") for c in components):
        raise ConfigError(
            f"the indentation model {indenters[0]} describes the curve after contact; it "
            "combines with baseline and tilt only (fit drainage and surface forces out of "
            "contact with their own model)"
        )
    for pair in _CONFLICTS:
        if pair <= set(components):
            raise ConfigError(
                f"model components {' and '.join(sorted(pair))} overlap; use only one of them"
            )
    return components


class ForceModel:
    """A sum of registered components with shared canonical parameters.

    Parameters
    ----------
    components : str or sequence of str
        E.g. ``"drainage+drag+dlvo+baseline"`` or ``("drainage", "dlvo")``.
    options : mapping of str to mapping, optional
        Options per component, e.g. ``{"dlvo": {"model": "constant_charge"}}``.
    """

    def __init__(self, components, options: Mapping[str, Mapping] | None = None):
        self.components = _parse_components(components)
        options = dict(options or {})
        stray = [k for k in options if k not in self.components]
        if stray:
            raise ConfigError(
                f"options given for component(s) {stray} not in the model "
                f"{'+'.join(self.components)}"
            )
        self.options = {
            c: resolve_options(MODELS[c].options, options.get(c), f"model {c!r}")
            for c in self.components
        }
        names: list[str] = []
        for c in self.components:
            for p in MODELS[c].parameters(**self.options[c]):
                if p not in names:
                    names.append(p)
        self.inputs = tuple(dict.fromkeys(i for c in self.components for i in MODELS[c].inputs))
        if "separation" in self.inputs:
            names.append("zero_offset")
        self.param_names = tuple(names)

    @property
    def name(self) -> str:
        return "+".join(self.components)

    def __repr__(self) -> str:
        return f"ForceModel({self.name!r})"

    def units(self) -> dict[str, str]:
        return {n: PARAMETERS[n].unit for n in self.param_names}

    # -- evaluation ---------------------------------------------------------
    def _check(self, inputs: Mapping[str, Any], params: Mapping[str, float]):
        missing_p = [n for n in self.param_names if n not in params or params[n] is None]
        missing_i = [n for n in self.inputs if n not in inputs or inputs[n] is None]
        if missing_p or missing_i:
            parts = []
            if missing_p:
                parts.append(
                    "parameter(s) " + ", ".join(f"{n} [{PARAMETERS[n].unit}]" for n in missing_p)
                )
            if missing_i:
                parts.append("input(s) " + ", ".join(f"{n} [{INPUTS[n]}]" for n in missing_i))
            raise FitError(f"model {self.name!r} is missing {' and '.join(parts)}")
        arrays = {k: np.array(inputs[k], dtype=float, copy=True) for k in self.inputs}
        shapes = {a.shape for a in arrays.values()}
        if len(shapes) > 1:
            raise FitError(
                f"model {self.name!r}: inputs have different shapes "
                f"{ {k: a.shape for k, a in arrays.items()} }"
            )
        return arrays

    def evaluate(
        self, inputs: Mapping[str, Any], params: Mapping[str, float], by_component: bool = False
    ):
        """Force [N] (or a dict component -> force, plus ``"total"``).

        Parameters
        ----------
        inputs : mapping
            Arrays named as in :data:`INPUTS` (copied, never modified).
        params : mapping
            Values of every parameter in :attr:`param_names` (all missing ones
            are named at once in the :class:`FitError`).
        """
        arrays = self._check(inputs, params)
        p = {n: float(params[n]) for n in self.param_names}
        signed = arrays
        if "separation" in arrays:
            # an indentation component sees the signed separation (negative in contact:
            # the indentation is its negative); every other one a positive separation
            raw = arrays["separation"] - p["zero_offset"]
            signed = {**arrays, "separation": raw}
            arrays["separation"] = np.maximum(raw, MIN_SEPARATION)
        out = {}
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for c in self.components:
                comp = MODELS[c]
                given = signed if comp.kind in ("indentation", "baseline") else arrays
                out[c] = np.asarray(comp.function(given, p, **self.options[c]), float)
        total = np.sum(list(out.values()), axis=0)
        if by_component:
            out["total"] = total
            return out
        return total

    def defaults(self, **given) -> dict[str, float | None]:
        """Default values of every parameter, updated with ``given``."""
        unknown = [k for k in given if k not in self.param_names]
        if unknown:
            raise FitError(
                f"model {self.name!r} has no parameter(s) {unknown}; its "
                f"parameters: {', '.join(self.param_names)}"
            )
        vals = {n: PARAMETERS[n].default for n in self.param_names}
        vals.update(given)
        return vals

    # -- lmfit --------------------------------------------------------------
    def make_params(
        self,
        values: Mapping[str, float] | None = None,
        *,
        fixed: Mapping[str, float] | None = None,
        free: Sequence[str] = (),
        bounds: Mapping[str, tuple] | None = None,
        ties: Mapping[str, str] | None = None,
    ) -> lmfit.Parameters:
        """lmfit Parameters **in scaled units** (value / :attr:`ParameterSpec.scale`).

        Defaults, then start ``values``, ``fixed`` values (SI), extra ``free``
        names, ``bounds`` overrides (SI) and ``ties`` (name -> lmfit expression
        in the scaled units, e.g. ``{"surface_potential_2": "surface_potential_1"}``).
        """
        values = dict(values or {})
        fixed = dict(fixed or {})
        bounds = dict(bounds or {})
        ties = dict(ties or {})
        for what, names in (
            ("values", values),
            ("fixed", fixed),
            ("free", free),
            ("bounds", bounds),
            ("ties", ties),
        ):
            bad = [n for n in names if n not in self.param_names]
            if bad:
                raise FitError(
                    f"model {self.name!r}: {what} name(s) {bad} are not parameters "
                    f"of the model ({', '.join(self.param_names)})"
                )
        both = set(fixed) & (set(free) | set(ties))
        if both:
            raise FitError(f"parameter(s) {sorted(both)} are both fixed and free/tied")
        start = self.defaults()
        start.update(values)
        start.update(fixed)
        missing = [n for n in self.param_names if start[n] is None and n not in ties]
        if missing:
            raise FitError(
                f"model {self.name!r}: give value(s) for "
                + ", ".join(f"{n} [{PARAMETERS[n].unit}]" for n in missing)
                + " (no default)"
            )
        params = lmfit.Parameters()
        for n in self.param_names:
            spec = PARAMETERS[n]
            sc = spec.scale
            vary = (n in free or spec.vary) and n not in fixed and n not in ties
            lo, hi = bounds.get(n, (spec.minimum, spec.maximum))
            lo = -np.inf if lo is None else float(lo) / sc
            hi = np.inf if hi is None else float(hi) / sc
            if not lo < hi:
                raise FitError(
                    f"parameter {n}: the lower bound must be below the upper bound "
                    f"(got {lo * sc:g}, {hi * sc:g} {spec.unit})"
                )
            v = (start[n] if start[n] is not None else 0.0) / sc
            if vary:
                v = _inside(float(v), lo, hi)
            params.add(
                n,
                value=float(v),
                vary=vary,
                min=lo if vary else -np.inf,
                max=hi if vary else np.inf,
            )
        for n, expr in ties.items():
            params[n].set(expr=expr)
        return params

    def scales(self) -> dict[str, float]:
        return {n: PARAMETERS[n].scale for n in self.param_names}

    def fit(
        self,
        data,
        inputs: Mapping[str, Any],
        *,
        values=None,
        fixed=None,
        free=(),
        bounds=None,
        ties=None,
        sigma=None,
        max_nfev: int | None = None,
        max_time: float | None = None,
    ) -> FitReport:
        """Weighted least-squares fit of ``data`` [N] (residual (data - model)/sigma).

        ``max_nfev`` / ``max_time`` [s] cap the residual evaluations and the wall
        time (status ``stopped_at_cap``, the message names the cap); ``max_nfev``
        defaults to :func:`default_max_nfev` of the free parameters. Returns a
        :class:`FitReport` in SI units; a failure is a status, not an exception.
        """
        y = np.asarray(data, float)
        arrays = {k: np.asarray(inputs[k], float) for k in self.inputs if k in inputs}
        params = self.make_params(values, fixed=fixed, free=free, bounds=bounds, ties=ties)
        scales = self.scales()
        self._check(arrays, {k: p.value for k, p in params.items()})
        s = np.broadcast_to(np.asarray(1.0 if sigma is None else sigma, float), y.shape)
        if np.any(~(s > 0)):
            raise FitError("sigma must be > 0 everywhere")

        def residual(pars):
            v = {n: val * scales[n] for n, val in pars.valuesdict().items()}
            return (y - self.evaluate(arrays, v)) / s

        return fit_residual(
            residual,
            params,
            self.units(),
            scales,
            ndata=y.size,
            sigma=None if sigma is None else np.array(s),
            max_nfev=max_nfev,
            max_time=max_time,
        )


def _inside(v, lo, hi):
    """Move a start value off (or into) its bounds: leastsq's bound transform is flat there."""
    if np.isfinite(lo) and np.isfinite(hi):
        width = hi - lo
        return float(min(max(v, lo + 1e-3 * width), hi - 1e-3 * width))
    if np.isfinite(lo) and v <= lo:
        return lo + max(abs(lo) * 1e-3, 1e-12)
    if np.isfinite(hi) and v >= hi:
        return hi - max(abs(hi) * 1e-3, 1e-12)
    return v


# the indentation models (contact mechanics; registered from their own module)
from . import _indentation_models  # noqa: E402,F401

# the EHD solver model (settings dataclass and registration; no solver import)
from . import _ehd_settings  # noqa: E402,F401
