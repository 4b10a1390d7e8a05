"""AFM runs: preprocessing, contact points and fits, as analysis records.

This module only *calls* :mod:`ehd_pipeline.analysis` (stages, contact
methods, models, the multi-velocity decoupling, the EHD fit) and stores what
they return under the array and parameter names the report reads
(:mod:`ehd_pipeline.report`). Whatever the installed analysis package lacks
is recorded with ``status = "unavailable"`` and a message; nothing is
estimated in its place.

Records written (see the README section "Experiment folders"):

``preprocess-<i>`` (one per curve)
    arrays ``height``, ``tip_position``, ``force`` (corrected, N),
    ``separation`` (m), ``approach`` / ``retract`` (masks); parameters
    ``contact_<method>`` (tip position at contact [m] with its uncertainty,
    one per contact method; ``contact_ehd``, the EHD-corrected contact, is
    computed after the EHD fit of the curve with its fitted modulus when
    ``ehd`` is among ``contact_methods``), ``drag_coefficient`` (from the
    baseline offsets) when found; ``settings["contact_errors"]`` names methods
    that failed or were not computed, and why.
``fit-<model>`` (one per model of ``analysis.models``)
    parameters with standard errors and units, ``correlations``,
    statistics (``chisqr``, ``redchi``, ``ndata``, ``nfev``), arrays
    ``separation``, ``force``, ``model_force``, ``residual`` (data - model),
    ``curve_index`` (which curve a point came from), ``speed`` (approach
    speed per point), ``component_<kind>`` (hydrodynamic, drag,
    conservative, baseline) and the conservative force F_s(D) on a grid
    (``fs_separation``, ``fs_force``, ``fs_lower``, ``fs_upper``: the
    one-standard-error band of the global fit), ``segment`` (0 approach, 1
    retract) and the model-free cross-check (``check_*``).
``fit-ehd-global`` (model ``ehd``, runs with curves at two or more speeds)
    the global fit (:func:`~ehd_pipeline.analysis.ehd_fit.fit_force_curves_global`):
    shared modulus and one zero offset for the run, separations in one frame (tip
    position minus the first curve's apparent contact) and a constant force offset per
    curve (``baseline_offset__<i>``: the far-field baseline still holds drainage force) and a
    residual tilt per curve (``baseline_slope__<i>``: the random error of the far-field
    tilt, linear in separation and common to all points of a curve);
    the arrays of the per-curve
    record concatenated with ``curve_index`` (measurement index) and ``velocity``,
    and the best-fit runs ``model_separation_<i>``, ``model_central_deformation_<i>``
    per measurement index. The EHD-corrected contacts then use its modulus.
``fit-ehd-<i>`` (model ``ehd``, one per curve, with a free ``baseline_offset`` and
``baseline_slope`` too)
    what :meth:`~ehd_pipeline.analysis.ehd_fit.EhdFitResult.to_record`
    stores: ``separation``, ``force``, ``model_force``, ``rigid_force``,
    ``residual`` (weighted), ``model_central_deformation``, ...
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ConfigError, EhdError
from ..io.results import AnalysisRecord, NamedArray, residual_arrays

#: The default model of AFM runs: every term the default preprocessing leaves in the force
#: (the baseline stage keeps the cantilever drag offset, so the model has a drag term).
DEFAULT_MODEL = "drainage+drag+dlvo"
#: The default double-layer form of the force fits: weak overlap (linear superposition),
#: parametrised by the one combination of the potentials it depends on
#: (surface_potential_product); every boundary condition tends to it at D > a Debye length.
DEFAULT_EDL_MODEL = "linear_superposition"

_POTENTIALS = ("surface_potential_1", "surface_potential_2")
_CHARGES = ("surface_charge_1", "surface_charge_2")


#: The default model of SFA runs: the EHD solver (film profiles).
DEFAULT_SFA_MODEL = "ehd"


def models_of(cfg, instrument: str = "afm") -> list[str]:
    """The models of a run's analysis block (default: :data:`DEFAULT_MODEL` /
    :data:`DEFAULT_SFA_MODEL`)."""
    return list(
        cfg.get("models") or ([DEFAULT_MODEL] if instrument == "afm" else [DEFAULT_SFA_MODEL])
    )


def is_solver_model(model: str) -> bool:
    """True when ``model`` is a standalone solver model of the registry (:func:`solver_model`)."""
    return solver_model(model) is not None


#: The former name of :func:`is_solver_model` (the EHD solver is the registry's one
#: solver model), kept for callers.
is_ehd = is_solver_model


def solver_model(model: str):
    """The registered standalone component (:class:`~ehd_pipeline.analysis.models.
    ModelComponent` with ``standalone``, e.g. the EHD solver) that ``model`` names, or None
    for a sum of force components (or a model the registry does not hold, such as
    ``dynamic``)."""
    from ..analysis import models as md

    return md.standalone_model(model)


def _named(cfg):
    return set(cfg.get("free") or ()) | set(cfg.get("fixed") or {}) | set(cfg.get("initial") or {})


def edl_options(cfg, fluid) -> dict:
    """Options of the ``dlvo``/``edl`` component of a force fit from the analysis block.

    The form is ``analysis.edl_model`` (``--edl``), default :data:`DEFAULT_EDL_MODEL`.
    Parametrisation: the potential product for the weak-overlap form unless the
    block names a single potential (then both potentials); the charges for
    ``constant_charge`` when it names one. The Debye length follows from the
    electrolyte concentration unless ``debye_length`` is free.
    """
    named = _named(cfg)
    model = cfg.get("edl_model") or DEFAULT_EDL_MODEL
    o = {"model": model}
    if model == "linear_superposition" and not named & set(_POTENTIALS):
        o["charge"] = "product"
    elif model == "constant_charge" and named & set(_CHARGES):
        o["charge"] = "charge"
    if "debye_length" not in (cfg.get("free") or ()) and "electrolyte_concentration" in fluid:
        o["debye"] = "ionic_strength"
    return o


def model_options(md, model_name, cfg, fluid) -> dict:
    """Component options of a force model from the analysis block."""
    options = {}
    for c in model_name.split("+"):
        if c in ("dlvo", "edl"):
            options[c] = edl_options(cfg, fluid)
        elif c == "drainage" and cfg.get("slip"):
            options[c] = {"walls": cfg["slip"]}
    return options


def allowed_parameters(model: str) -> tuple[str, ...]:
    """Canonical parameter names a fit of ``model`` knows (every option variant).

    Raises
    ------
    ConfigError
        Unknown or overlapping components.
    """
    from ..analysis import models as md

    comp = md.standalone_model(model)  # a standalone one combined: ConfigError naming it
    if comp is not None:
        return comp.all_parameters()
    if model == "dynamic":
        from ..analysis.dynamic_fit import DYNAMIC_PARAMETERS

        return DYNAMIC_PARAMETERS

    parts = model.split("+")
    md.ForceModel(parts)  # unknown or overlapping components: ConfigError naming them
    names = []
    edl = [c for c in parts if c in ("dlvo", "edl")]
    variants = [{}]
    if edl:
        variants += [
            {c: o for c in edl}
            for o in (
                {"debye": "ionic_strength"},
                {"model": "constant_charge", "charge": "charge"},
                {"model": "linear_superposition", "charge": "product"},
            )
        ]
    for options in variants:
        for n in md.ForceModel(parts + ["baseline", "tilt"], options).param_names:
            if n not in names:
                names.append(n)
    return tuple(names)


def _needs_viscosity(model: str) -> bool:
    """True when a fit of ``model`` needs the liquid's viscosity (a solver model, the
    dynamic model, or a hydrodynamic force component)."""
    from ..analysis import models as md

    if solver_model(model) is not None or model == "dynamic":
        return True
    return any(md.MODELS[c].kind == "hydrodynamic" for c in model.split("+") if c in md.MODELS)


def _keeps_drag(pipeline) -> bool:
    from ..analysis import stages as st

    for spec in st.validate_pipeline(pipeline):
        if spec.name == "baseline":
            return spec.options["drag"] == "keep"
    return False


def _has_drag(md, model: str) -> bool:
    return any(md.MODELS[c].kind == "drag" for c in model.split("+") if c in md.MODELS)


def validate_run(exp, run) -> None:
    """Check a run's analysis settings before any file is read.

    Models (components known, ``ehd`` alone and on a deformable wall), the
    double-layer form, every parameter NAME (known to the run's models,
    misspelt ones listed with the allowed names) and VALUE (finite, in its
    physical domain) of ``analysis.free``/``fixed``/``initial`` and of the
    probe and fluid blocks, conflicts between ``probe.radius``/
    ``fluid.viscosity`` and a fixed value of the same parameter, the
    preprocessing pipeline, and that a force model has a drag term when the
    preprocessing keeps the drag in the force.

    Raises
    ------
    ConfigError
        Naming the experiment file (or the ``ehd fit`` options), the key and the fix.
    """
    from ..analysis import contact as ct
    from ..analysis import models as md

    from . import _indentation

    where = exp.sidecar
    cfg = run.analysis
    models = models_of(cfg, exp.instrument)
    if exp.instrument == "sfa" and not cfg.get("models"):
        if (exp.config.get("fluid") or {}).get("viscosity") is None:
            raise ConfigError(
                f"{where}: the SFA model {models[0]} needs the liquid's viscosity: give "
                "fluid.viscosity (--viscosity MU [Pa s])"
            )
    if cfg.get("indentation") and not any(_indentation.is_indentation(m) for m in models):
        if cfg.get("models"):
            raise ConfigError(
                f"{where}: analysis.indentation sets an indentation fit, but analysis.models "
                f"({', '.join(models)}) names no indentation model (e.g. hertz)"
            )
    allowed = []
    for m in models:
        try:
            names = allowed_parameters(m)
        except ConfigError as exc:
            raise ConfigError(f"{where}: analysis.models: {exc}") from None
        allowed.extend(n for n in names if n not in allowed)
        if cfg.get("models") and _needs_viscosity(m):
            if (exp.config.get("fluid") or {}).get("viscosity") is None:
                raise ConfigError(
                    f"{where}: the model {m} needs the liquid's viscosity: give "
                    "fluid.viscosity (--viscosity MU [Pa s])"
                )
        comp = solver_model(m)
        if _indentation.is_indentation(m):
            if exp.instrument != "afm":
                raise ConfigError(
                    f"{where}: analysis.models: the indentation model {m} is for AFM runs"
                )
            _indentation.validate(exp, cfg, m)
        elif comp is not None:
            wall_settings(exp, comp)  # a wall it cannot fit: ConfigError
        elif m == "dynamic":
            if exp.instrument != "sfa":
                raise ConfigError(
                    f"{where}: analysis.models: the 'dynamic' model (G', G'' "
                    "against distance) is for SFA runs (instrument: sfa)"
                )
        elif exp.instrument != "afm":
            raise ConfigError(
                f"{where}: analysis.models: SFA runs support the models 'ehd' "
                f"(film profiles) and 'dynamic' (G', G''), got {m!r}"
            )
    for n in cfg.get("free") or ():
        if n.split("__")[0] not in allowed:
            raise ConfigError(
                f"{where}: analysis.free: unknown parameter {n!r} for model(s) "
                f"{', '.join(models)}; allowed: {', '.join(allowed)}"
            )
    for key in ("fixed", "initial"):
        for n, v in (cfg.get(key) or {}).items():
            if n.split("__")[0] not in allowed:
                raise ConfigError(
                    f"{where}: analysis.{key}: unknown parameter {n!r} for "
                    f"model(s) {', '.join(models)}; allowed: {', '.join(allowed)}"
                )
            md.check_parameter(n, v, f"{where}: analysis.{key}")
    both = set(cfg.get("free") or ()) & set(cfg.get("fixed") or {})
    if both:
        raise ConfigError(
            f"{where}: parameter(s) {', '.join(sorted(both))} are both in "
            "analysis.free and analysis.fixed; keep one"
        )
    probe, fluid = exp.config.get("probe") or {}, exp.config.get("fluid") or {}
    given = {
        "radius": ("probe.radius (--radius)", probe.get("radius")),
        "viscosity": ("fluid.viscosity (--viscosity)", fluid.get("viscosity")),
        "temperature": ("fluid.temperature (--temperature)", fluid.get("temperature")),
        "ionic_strength": (
            "fluid.electrolyte_concentration (--electrolyte-concentration)",
            fluid.get("electrolyte_concentration"),
        ),
    }
    for n, (label, value) in given.items():
        if value is None:
            continue
        md.check_parameter(n, value, f"{where}: {label.split(' ')[0]}")
        fixed = (cfg.get("fixed") or {}).get(n)
        if fixed is not None and float(fixed) != float(value):
            raise ConfigError(
                f"{where}: {n} is given twice with different values: {label} = "
                f"{value!r} and analysis.fixed {n} = {fixed!r} (--fix); give it "
                "once"
            )
    if "edl_model" in cfg and not any(c in ("dlvo", "edl") for m in models for c in m.split("+")):
        raise ConfigError(
            f"{where}: analysis.edl_model (--edl) needs a model with a double "
            f"layer (dlvo or edl), got {', '.join(models)}"
        )
    force_models = [m for m in models if solver_model(m) is None and m != "dynamic"]
    for m in force_models:
        try:
            md.ForceModel(m.split("+"), model_options(md, m, cfg, fluid))
        except ConfigError as exc:
            raise ConfigError(f"{where}: analysis: {exc}") from None
    if exp.instrument == "afm":
        methods = contact_methods(cfg, ct)
        pipeline = _pipeline(cfg, methods)
        try:
            keeps = _keeps_drag(pipeline)
        except ConfigError as exc:
            raise ConfigError(f"{where}: analysis.preprocessing: {exc}") from None
        lacking = [
            m for m in force_models if not _has_drag(md, m) and not _indentation.is_indentation(m)
        ]
        if keeps and lacking:
            raise ConfigError(
                f"{where}: the preprocessing keeps the cantilever drag in the "
                f"force (baseline stage, drag: keep) but model(s) "
                f"{', '.join(lacking)} have no drag term: add 'drag' to the model "
                f"(e.g. {lacking[0].replace('drainage', 'drainage+drag', 1)}) or "
                "set the baseline option drag: subtract"
            )


def unavailable(name: str, message: str, settings=None, measurements=()) -> AnalysisRecord:
    """An analysis the installed package cannot do, said so (nothing estimated)."""
    return AnalysisRecord(
        name,
        status="unavailable",
        message=message,
        settings=dict(settings or {}),
        measurements=tuple(measurements),
    )


#: The contact method that sets the separation frame of a run fitted by solver models
#: only (the EHD fit), unless the run names one: the fit finds the undeformed wall itself
#: (its zero offset), it needs a frame in which the deformed approach keeps separation > 0
#: down to the closest point; the compliance line is there, the onset of the force on a
#: soft wall (the consensus default) lies microns out and would leave the fit only the far
#: field (E at its bound on the issue's 200 kPa half-space).
SOLVER_FRAME_METHOD = "constant_compliance"


def contact_methods(cfg, ct) -> list[str]:
    """The contact methods of the preprocessing, the first of which sets the separation
    (``analysis.contact_methods`` without ``ehd``, which needs the fitted modulus and is
    computed after the EHD fits, :func:`_ehd_contacts`); default the package's
    (``consensus``), or :data:`SOLVER_FRAME_METHOD` when every model of the run is a solver
    model."""
    given = [m for m in cfg.get("contact_methods") or () if m != "ehd"]
    if given:
        return given
    models = models_of(cfg)
    solver_only = bool(models) and all(solver_model(m) is not None for m in models)
    return [SOLVER_FRAME_METHOD if solver_only else ct.DEFAULT_METHOD]


def _pipeline(cfg, methods, contact_options=None):
    if cfg.get("preprocessing"):
        return list(cfg["preprocessing"])
    # the force-model fits (decouple.fit_global) get one baseline tilt for approach and
    # retract: per-segment tilts absorb the antisymmetric far-field drainage tail (at
    # 30 um/s 0.018 pN/nm) and their independent noise, a few pN at the wall of opposite
    # sign on approach and retract, which the fit took for drag (-21 sigma) and DLVO
    # the drag offset stays in the force (and is fitted per curve) when every force
    # model has a drag term; otherwise it is subtracted, so the force holds exactly the
    # terms the models describe (EHD fits absorb the approach's constant drag offset in
    # their baseline_offset)
    from ..analysis import models as md

    force = [m for m in models_of(cfg) if solver_model(m) is None]
    # EHD fits too: with a tilt per segment the approach's tilt took up the far-field
    # drainage tail (110 pN at 1.5 um, 100 um/s, R 10 um in water) and biased E by +60 %
    # on a bonded layer (tests/analysis/test_fit_validation_ehd.py)
    opts = {"tilt": "common"}
    if any(not _has_drag(md, m) for m in force):
        opts["drag"] = "subtract"
    base = {"stage": "baseline", "options": opts} if opts else "baseline"
    # the contact that sets the separation gets the experiment's radius and viscosity too
    # (drainage_fit with water's viscosity put a glycerol run's zero 20 nm off)
    return [
        "force",
        "split",
        base,
        "velocity",
        {"stage": "contact", "options": {"method": methods[0], **dict(contact_options or {})}},
        "separation",
    ]


def _method_options(ct, method, exp):
    names = {o.name for o in ct.get_contact_method(method).options}
    opts = {}
    if "radius" in names:
        opts["radius"] = exp.config["probe"]["radius"]
    if "viscosity" in names:
        mu = (exp.config.get("fluid") or {}).get("viscosity")
        if mu is None:
            raise ConfigError(
                f"{exp.sidecar}: the contact method {method!r} needs the liquid's viscosity: "
                "give fluid.viscosity (--viscosity MU [Pa s]) or another contact method"
            )
        opts["viscosity"] = mu
    return opts


def _preprocess(exp, run, curves, log):
    from ..analysis import contact as ct
    from ..analysis import stages as st

    cfg = run.analysis
    methods = contact_methods(cfg, ct)
    pipeline = _pipeline(cfg, methods, _method_options(ct, methods[0], exp))
    st.validate_pipeline(pipeline)  # a bad stage list is a configuration error: raise
    records, prepared = [], []
    for i, curve in enumerate(curves):
        name = f"preprocess-{i}"
        log(f"preprocessing curve {i + 1}/{len(curves)} ({curve.metadata.get('path')})")
        try:
            prep = st.run_pipeline(curve, pipeline)
        except EhdError as exc:
            records.append(
                AnalysisRecord(
                    name,
                    status="failed",
                    message=str(exc),
                    settings={"pipeline": pipeline},
                    measurements=(i,),
                )
            )
            prepared.append(None)
            continue
        params, errors = {}, {}
        segment = prep.contact.segment if prep.contact is not None else "approach"
        for m in methods:
            try:
                est = ct.find_contact(
                    st.contact_input(prep, segment), m, _method_options(ct, m, exp)
                )
                params[f"contact_{m}"] = (est.position, est.uncertainty, "m")
            except EhdError as exc:
                errors[m] = str(exc)
        base = prep.baseline
        if base is not None and getattr(base, "drag_coefficient", None) is not None:
            params["drag_coefficient"] = (base.drag_coefficient, None, "N s/m")
        arrays = {"height": (prep.height, "m")}
        try:
            arrays["time"] = (prep.time, "s")
        except EhdError:  # no time base: nothing time-resolved is stored
            pass
        for key, unit in (
            ("force", "N"),
            ("tip_position", "m"),
            ("separation", "m"),
            ("velocity", "m/s"),
        ):
            try:
                value = getattr(prep, key)
            except EhdError:
                value = None
            if value is not None:
                arrays[key] = (value, unit)
        for key in ("approach", "retract"):
            if getattr(prep, key) is not None:
                arrays[key] = (getattr(prep, key), "")
        used = prep.contact.method if prep.contact is not None else None
        records.append(
            AnalysisRecord(
                name,
                parameters=params,
                arrays=arrays,
                settings={
                    "pipeline": pipeline,
                    "contact_methods": methods,
                    "contact_method_used": used,
                    "contact_errors": errors,
                    "pipeline_hash": prep.pipeline_hash,
                },
                stages=[{"stage": s.name, "options": dict(s.options)} for s in prep.stages],
                status="success",
                message="; ".join(f"contact method {k} failed: {v}" for k, v in errors.items()),
                measurements=(i,),
            )
        )
        prepared.append(prep)
    return records, prepared


def _fixed_values(param_names, exp, cfg):
    """Values held fixed: the experiment's probe and fluid, then ``analysis.fixed``."""
    fluid = exp.config.get("fluid") or {}
    fixed = {"radius": exp.config["probe"]["radius"]}
    if "viscosity" in fluid:
        fixed["viscosity"] = fluid["viscosity"]
    for key, name in (
        ("temperature", "temperature"),
        ("relative_permittivity", "relative_permittivity"),
        ("electrolyte_concentration", "ionic_strength"),
    ):
        if key in fluid:
            fixed[name] = fluid[key]
    fixed.update(cfg.get("fixed", {}))
    free = set(cfg.get("free", []))
    return {k: v for k, v in fixed.items() if k in param_names and k not in free}


def _split_model(md, model_name):
    parts = model_name.split("+")
    unknown = [c for c in parts if c not in md.MODELS]
    if unknown:
        return None, f"unknown model component(s) {unknown}; registered: {', '.join(md.MODELS)}"
    by_kind = {}
    for c in parts:
        kind = md.MODELS[c].kind
        if kind == "baseline" or c == "tilt":
            continue
        if kind in by_kind:
            return None, f"model {model_name!r} has two {kind} components"
        by_kind[kind] = c
    if "hydrodynamic" not in by_kind and "conservative" not in by_kind:
        return None, f"model {model_name!r} has neither a hydrodynamic nor a conservative part"
    return by_kind, ""


def _approach_speed(prep) -> float:
    """Median |dh/dt| of the approach [m/s] (the base speed)."""
    return float(np.median(np.abs(prep.piezo_velocity[prep.approach])))


def _segments(cfg):
    seg = cfg.get("segment", "both")
    return ("approach", "retract") if seg == "both" else (seg,)


def _force_fit(exp, run, model_name, prepared, log):
    """The multi-velocity global fit (:func:`ehd_pipeline.analysis.decouple.fit_global`)."""
    from ..analysis import decouple as dc
    from ..analysis import models as md

    cfg = run.analysis
    name = f"fit-{model_name}"
    fr = cfg.get("fit_range", {})
    fit_range = (fr.get("min"), fr.get("max"))
    used = tuple(i for i, p in enumerate(prepared) if p is not None)
    settings = {
        "model": model_name,
        "fit_range": list(fit_range),
        "segments": list(_segments(cfg)),
        "free": list(cfg.get("free", [])),
        "fixed": dict(cfg.get("fixed", {})),
        "initial": dict(cfg.get("initial", {})),
        "method": "ehd_pipeline.analysis.decouple.fit_global",
    }
    by_kind, why = _split_model(md, model_name)
    if by_kind is None:
        raise ConfigError(f"{exp.sidecar}: analysis.models: {why}")
    curves = [p for p in prepared if p is not None]
    if not curves:
        return AnalysisRecord(
            name,
            status="failed",
            settings=settings,
            message="no curve could be preprocessed",
            measurements=used,
        )
    if len(curves) > 1:
        # one separation frame for the run (the fit shares one zero_offset): tip position
        # minus the contact of the slowest curve; the constant-compliance contact of a
        # fast curve is taken on a draining film (30 um/s: 5 nm off), which a shared
        # zero offset cannot absorb
        slowest = min(range(len(curves)), key=lambda j: _approach_speed(curves[j]))
        ref = float(curves[slowest].contact.position)
        curves = [dataclasses.replace(p, separation=p.tip_position - ref) for p in curves]
        settings["separation_reference"] = ref
        settings["separation_reference_curve"] = used[slowest]
    options = {
        c: o
        for c, o in model_options(md, model_name, cfg, exp.config.get("fluid") or {}).items()
        if c in by_kind.values()
    }
    settings["options"] = options
    comps = [by_kind[k] for k in ("hydrodynamic", "drag", "conservative") if k in by_kind]
    probe_model = md.ForceModel(comps + ["baseline", "tilt"], options)
    fixed = _fixed_values(probe_model.param_names, exp, cfg)
    free = [n for n in cfg.get("free", []) if n in probe_model.param_names]
    per_curve = ("drag_coefficient", "baseline_offset", "baseline_slope")
    if cfg.get("free"):
        # the configuration's 'free' list is the authority: every other shared parameter
        # is held at its initial value or registered default
        for n in probe_model.param_names:
            if n in free or n in fixed or n in per_curve:
                continue
            default = cfg.get("initial", {}).get(n, md.PARAMETERS[n].default)
            if default is not None:
                fixed[n] = default
    values = {
        k: v
        for k, v in cfg.get("initial", {}).items()
        if k in probe_model.param_names and k not in fixed
    }
    settings["fixed_used"] = fixed
    log(f"global fit {model_name} over {len(curves)} curve(s), segments {'+'.join(_segments(cfg))}")
    result = dc.fit_global(
        curves,
        hydrodynamic=by_kind.get("hydrodynamic"),
        drag=by_kind.get("drag"),
        conservative=by_kind.get("conservative"),
        options=options,
        fixed=fixed,
        free=free,
        values=values,
        segments=_segments(cfg),
        fit_range=fit_range,
        max_nfev=cfg.get("max_nfev"),
    )
    report = result.report
    log(
        f"global fit {model_name}: {report.ndata} points fitted, {report.nvarys} free "
        f"parameters, {report.nfev} evaluations: {report.status}"
    )
    order = list(used)  # position in `curves` -> measurement index
    cat = {
        k: []
        for k in (
            "separation",
            "velocity",
            "force",
            "model_force",
            "residual",
            "component_hydrodynamic",
            "component_drag",
            "component_conservative",
            "component_baseline",
            "curve_index",
            "segment",
            "sigma",
        )
    }
    for cc in result.curves:
        n = cc.force.size
        cat["separation"].append(cc.separation)
        cat["velocity"].append(cc.velocity)
        cat["force"].append(cc.force)
        cat["model_force"].append(cc.total)
        cat["residual"].append(cc.residual)
        cat["component_hydrodynamic"].append(cc.hydrodynamic)
        cat["component_drag"].append(cc.drag)
        cat["component_conservative"].append(cc.conservative)
        cat["component_baseline"].append(cc.baseline)
        cat["curve_index"].append(np.full(n, order[cc.curve]))
        cat["segment"].append(np.full(n, 0 if cc.segment == "approach" else 1))
        cat["sigma"].append(np.full(n, cc.sigma))
    units = {"separation": "m", "velocity": "m/s", "curve_index": "", "segment": ""}
    arrays = {
        k: (np.concatenate(v), units.get(k, "N")) for k, v in cat.items() if v and k != "residual"
    }
    if cat["force"]:  # data - model over sigma: the results file's one convention
        arrays.update(
            _fit_residual(report, arrays["force"][0], arrays["model_force"][0], arrays["sigma"][0])
        )
        settings["fitted_separation"] = [
            float(np.min(arrays["separation"][0])),
            float(np.max(arrays["separation"][0])),
        ]
    cons = result.conservative
    if by_kind.get("conservative") and cons is not None and np.size(cons.force):
        arrays["fs_separation"] = (cons.separation, "m")
        arrays["fs_force"] = (cons.force, "N")
        if np.all(np.isfinite(cons.stderr)):
            arrays["fs_lower"] = (cons.force - cons.stderr, "N")
            arrays["fs_upper"] = (cons.force + cons.stderr, "N")
    stats = {
        "chisqr": report.chisqr,
        "redchi": report.redchi,
        "ndata": report.ndata,
        "nvarys": report.nvarys,
        "nfev": report.nfev,
    }
    cc = result.cross_check
    if cc is not None:
        arrays["check_separation"] = (cc.separation, "m")
        arrays["check_force_model_free"] = (cc.force_model_free, "N")
        arrays["check_stderr_model_free"] = (cc.stderr_model_free, "N")
        arrays["check_force_fit"] = (cc.force_fit, "N")
        stats.update({"check_chi2": cc.chi2, "check_ndof": cc.ndof, "check_p_value": cc.p_value})
        settings["cross_check"] = cc.to_dict()
    # per-curve parameters are named name__<position in the fitted list>: rename them to
    # the measurement index of the results file
    params = {}
    for n, p in report.params.items():
        base, sep, idx = n.partition(dc.SEP)
        key = f"{base}{sep}{order[int(idx)]}" if sep else n
        params[key] = md.parameter_record(p, report)
    corr_names = []
    for n in report.free:
        base, sep, idx = n.partition(dc.SEP)
        corr_names.append(f"{base}{sep}{order[int(idx)]}" if sep else n)
    corr = np.asarray(report.correlations, float)
    has_corr = corr.size > 0 and corr.shape == (len(corr_names),) * 2
    settings["vary"] = {n: bool(p.vary) for n, p in report.params.items()}
    settings["notes"] = list(result.notes)
    message = report.message + ("" if not result.notes else " (" + "; ".join(result.notes) + ")")
    status = "success" if report.status == "ok" else report.status
    return AnalysisRecord(
        name,
        parameters=params,
        arrays=arrays,
        correlations=corr if has_corr else None,
        correlated=tuple(corr_names) if has_corr else None,
        settings=settings,
        stages=list(
            curves[0].stages
            and [{"stage": s.name, "options": dict(s.options)} for s in curves[0].stages]
        ),
        statistics=stats,
        status=status,
        message=message,
        measurements=used,
    )


def _fit_residual(report, force, model, plain_sigma) -> dict:
    """``residual`` and ``sigma`` as the fit weighted them: the minimiser's own residual
    (data - model, the one convention) and the per-point sigma it divided by (with the
    effective-variance weights, sigma_F (1 - F'/k) and the velocity noise, not the plain
    baseline noise ``plain_sigma``), so that the squares of the stored residual sum to the
    stored chi-square."""
    resid = np.asarray(report.residual, float)
    diff = np.asarray(force, float) - np.asarray(model, float)
    if resid.shape != diff.shape:  # a failed fit has no residual: the plain noise
        return residual_arrays(
            force,
            model,
            plain_sigma,
            "N",
            data_name="force",
            model_name="model_force",
            sigma_source="baseline noise of the curve's segment",
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        w = diff / resid
    ok = np.isfinite(w) & (w > 0)
    w = np.where(ok, w, plain_sigma)
    src = str(getattr(report, "residual_definition", "") or "")
    src = (
        ("w = " + src.split(", w = ", 1)[1])
        if ", w = " in src
        else "baseline noise of the curve's segment"
    )
    out = residual_arrays(
        force, model, w, "N", data_name="force", model_name="model_force", sigma_source=src
    )
    return {"residual": NamedArray(resid, "", out["residual"].attributes), "sigma": out["sigma"]}


def analyse(exp, run, curves, log) -> list[AnalysisRecord]:
    """All analysis records of one AFM run (see the module docstring); a map run
    (:func:`ehd_pipeline.workflow._map.is_map`) is fitted curve by curve."""
    from . import _map

    if _map.is_map(curves, run.analysis):
        return _map.analyse_map(exp, run, curves, models_of(run.analysis), log)
    return analyse_curves(exp, run, curves, log)


def analyse_curves(exp, run, curves, log, screen=None) -> list[AnalysisRecord]:
    """The records of a run whose curves are fitted together (one global fit per model).

    ``screen(model, prepared)``: a record that replaces a force model's fit (a named
    reason not to fit it, see :func:`ehd_pipeline.workflow._map.screen`) or None.
    """
    cfg = run.analysis
    models = models_of(cfg)
    try:
        from ..analysis import contact as _ct, stages as _st  # noqa: F401
    except ImportError as exc:
        msg = f"preprocessing is not available in this installation ({exc})"
        return [unavailable("preprocess", msg, measurements=range(len(curves)))] + [
            unavailable(f"fit-{m}", "needs preprocessing, which is unavailable", {"model": m})
            for m in models
        ]
    records, prepared = _preprocess(exp, run, curves, log)
    from . import _indentation

    if not cfg.get("models") and exp.instrument == "afm":
        # no model named: a compliant sample gets the indentation model (the rigid-wall
        # default describes no indented point), every other curve the default force model
        chosen = _indentation.compliant_curves(prepared)
        if chosen:
            from ..analysis.indentation import DEFAULT_INDENTATION_MODEL

            log(
                f"{len(chosen)} of {len(prepared)} curve(s) on a compliant sample: "
                f"fitted with the indentation model {DEFAULT_INDENTATION_MODEL}"
            )
            records.extend(
                _indentation.fit_curves(
                    exp,
                    run,
                    DEFAULT_INDENTATION_MODEL,
                    prepared,
                    log,
                    indices=sorted(chosen),
                    choice=chosen,
                )
            )
            prepared = [None if i in chosen else p for i, p in enumerate(prepared)]
            if all(p is None for p in prepared):
                return records
    for m in models:
        if _indentation.is_indentation(m):
            records.extend(_indentation.fit_curves(exp, run, m, prepared, log))
            continue
        live = [i for i, p in enumerate(prepared) if p is not None]
        if live and _needs_viscosity(m) and any(prepared[i].velocity is None for i in live):
            records.append(
                AnalysisRecord(
                    f"fit-{m}",
                    status="failed",
                    settings={"model": m},
                    message=f"the model {m} needs the probe's velocity, and the file has no "
                    "time base: give the sampling rate (--meta rate=HZ, metadata: rate [Hz]); "
                    "not fitted",
                    measurements=tuple(live),
                )
            )
            continue
        if (
            live
            and _needs_viscosity(m)
            and (exp.config.get("fluid") or {}).get("viscosity") is None
        ):
            records.append(
                AnalysisRecord(
                    f"fit-{m}",
                    status="failed",
                    settings={"model": m},
                    message=f"the model {m} needs the liquid's viscosity: give "
                    "fluid.viscosity (--viscosity MU [Pa s]); not fitted",
                    measurements=tuple(i for i, p in enumerate(prepared) if p is not None),
                )
            )
            continue
        comp = solver_model(m)
        if comp is not None:
            fits = _solver_fits(exp, run, m, comp, prepared, log)
            records.extend(fits)
            if "ehd" in (cfg.get("contact_methods") or ()):  # the contact method 'ehd'
                records = _ehd_contacts(exp, records, fits, prepared, log)
            continue
        try:
            from ..analysis import models as _md  # noqa: F401
        except ImportError as exc:
            records.append(
                unavailable(f"fit-{m}", f"the fit models are not available ({exc})", {"model": m})
            )
            continue
        skip = screen(m, prepared) if screen is not None else None
        records.append(skip if skip is not None else _force_fit(exp, run, m, prepared, log))
    return records


def wall_values(wall, wall_model, cfg) -> dict:
    """Start or fixed values [SI] of the wall's parameters for a fit of a deformable wall.

    The experiment's ``wall`` block (nominal ``youngs_modulus``, a layer's
    ``thickness`` as ``layer_thickness``, ``retardation_time``), updated by the
    run's ``analysis.initial`` and then ``analysis.fixed``. Shared by the EHD fits
    (:func:`ehd_settings`) and the dynamic fits (:mod:`._dynamic`).
    """
    values = {}
    if "youngs_modulus" in wall:
        values["youngs_modulus"] = wall["youngs_modulus"]
    if wall_model == "layer" and "thickness" in wall:
        values["layer_thickness"] = wall["thickness"]
    if "retardation_time" in wall:
        values["retardation_time"] = wall["retardation_time"]
    values.update(cfg.get("initial", {}))
    values.update(cfg.get("fixed", {}))
    return values


def wall_settings(exp, comp) -> str:
    """The experiment's wall model for the standalone model ``comp`` (its ``wall`` option's
    choices), or :class:`ConfigError` naming the key."""
    wall_model = (exp.config.get("wall") or {}).get("model", "half_space")
    opt = next((o for o in comp.options if o.name == "wall"), None)
    if opt is not None and wall_model not in opt.choices:
        raise ConfigError(
            f"{exp.sidecar}: the {comp.name!r} model needs wall.model (--wall) "
            f"{' or '.join(opt.choices)}, got {wall_model!r}"
        )
    return wall_model


def solver_settings(exp, cfg, comp):
    """The fit settings (``comp.settings``, e.g.
    :class:`~ehd_pipeline.analysis._ehd_settings.EhdSettings`) of the standalone model
    ``comp`` for a run: the wall model, the start/fixed values of its parameters from the
    experiment's ``wall`` block updated by ``analysis.initial`` and ``analysis.fixed``
    (:func:`wall_values`), ``analysis.free`` (default: the settings' default), the
    experiment's viscosity and Poisson ratio and ``analysis.grid_points``. Shared by the
    AFM and the SFA runs.

    Raises
    ------
    ConfigError
        The wall model cannot deform.
    """
    wall_model = wall_settings(exp, comp)
    wall = dict(exp.config.get("wall", {}))
    names = comp.all_parameters()
    values = {k: v for k, v in wall_values(wall, wall_model, cfg).items() if k in names}
    kw = {
        "wall": wall_model,
        "poisson_ratio": wall.get("poisson_ratio", 0.5),
        "viscosity": exp.config["fluid"]["viscosity"],
        "values": values,
    }
    free = tuple(n for n in cfg.get("free") or () if n in names)
    if free:
        kw["free"] = free
    if cfg.get("grid_points"):
        kw["grid_points"] = int(cfg["grid_points"])
    return comp.settings(**kw)


def _solver_fits(exp, run, model_name, comp, prepared, log) -> list[AnalysisRecord]:
    """Fits of the standalone model ``comp`` (the registry's EHD solver model) to the
    approach of each curve, and the global fit over the speeds when the run has two or
    more (its ``fitter`` module: ``fit_force_curve``, ``fit_force_curves_global``,
    ``force_curve_data``)."""
    try:
        ef = comp.fitting_module()
    except ImportError as exc:
        return [
            unavailable(
                f"fit-{model_name}",
                f"the fit of the {model_name!r} model ({comp.fitter}) is not available "
                f"({exc}); no modulus was estimated",
                {"model": model_name},
                measurements=tuple(i for i, p in enumerate(prepared) if p is not None),
            )
        ]
    cfg = run.analysis
    fr = cfg.get("fit_range", {})
    # the whole approach unless analysis.fit_range limits it (the zero offset is fitted)
    fit_range = (fr.get("min", -np.inf), fr.get("max", np.inf))
    settings = solver_settings(exp, cfg, comp)
    records = []
    ok = [i for i, p in enumerate(prepared) if p is not None]
    speeds = set()
    for i in ok:
        try:
            speeds.add(round(ef.force_curve_data(prepared[i], fit_range).drive_velocity, 12))
        except EhdError:
            pass
    starts = {}
    if len(ok) >= 2 and len(speeds) >= 2:
        glob = _global_fit(exp, ef, model_name, prepared, ok, fit_range, settings, log)
        records.append(glob)
        starts = _starts_from_global(glob, prepared, settings)
    for i, prep in enumerate(prepared):
        name = f"fit-{model_name}-{i}"
        if prep is None:
            records.append(
                AnalysisRecord(
                    name,
                    status="failed",
                    measurements=(i,),
                    message="the curve could not be preprocessed",
                )
            )
            continue
        data = ef.force_curve_data(prep, fit_range)
        log(
            f"{model_name} fit ({settings.wall}) of curve {i + 1}/{len(prepared)}: "
            f"v = {data.drive_velocity:.3g} m/s"
        )
        res = ef.fit_force_curve(
            data.separation,
            data.force,
            radius=exp.config["probe"]["radius"],
            spring_constant=data.spring_constant,
            drive_velocity=data.drive_velocity,
            sigma=data.sigma,
            settings=settings.with_options(values=starts[i]) if i in starts else settings,
            free=settings.free + ("baseline_offset", "baseline_slope"),
        )
        log(
            f"{model_name} fit of curve {i + 1}: {res.fit.ndata} points fitted, {res.nfev} "
            f"evaluations: {res.status}"
        )
        rec = res.to_record(
            name,
            stages=[{"stage": s.name, "options": dict(s.options)} for s in prep.stages],
            measurements=(i,),
        )
        records.append(_with_fit_range(rec, fit_range, [data.separation]))
    return records


def _starts_from_global(glob, prepared, settings) -> dict:
    """Start values of each curve's own fit from a successful global fit (measurement
    index -> values [SI]): its modulus (and the other free shared parameters), its zero
    offset moved from the common frame (tip position - reference) to the curve's own
    (tip position - the curve's contact), and the curve's baseline offset and tilt. A
    start within a standard error of the curve's optimum saves most of its iterations."""
    if not glob.success:
        return {}
    p = glob.parameters
    ref = float(glob.settings["separation_reference"])
    shared = {
        n: p[n].value
        for n in settings.free
        if n in p and n != "zero_offset" and p[n].value is not None
    }
    out = {}
    for i in glob.measurements:
        shift = float(prepared[i].contact.position) - ref  # sep_global = sep_own + shift
        v = dict(settings.values)
        v.update(shared)
        if "zero_offset" in settings.free and "zero_offset" in p:
            v["zero_offset"] = p["zero_offset"].value - shift
        slope = p.get(f"baseline_slope__{i}")
        if slope is not None:
            v["baseline_slope"] = slope.value
        off = p.get(f"baseline_offset__{i}")
        if off is not None:
            v["baseline_offset"] = off.value + (slope.value * shift if slope is not None else 0.0)
        out[i] = v
    return out


def _with_fit_range(rec, fit_range, separations) -> AnalysisRecord:
    """``rec`` with the separation window that was applied before the fit
    (``settings["fit_range"]`` [m], None for an open end) and the range of the fitted
    points (``settings["fitted_separation"]`` [m])."""
    lo, hi = (float(x) if x is not None and np.isfinite(x) else None for x in fit_range)
    settings = dict(rec.settings)
    settings["fit_range"] = [lo, hi]
    sep = np.concatenate([np.ravel(s) for s in separations]) if separations else np.array([])
    if sep.size:
        settings["fitted_separation"] = [float(np.min(sep)), float(np.max(sep))]
    return dataclasses.replace(rec, settings=settings)


def _global_fit(exp, ef, model_name, prepared, used, fit_range, settings, log) -> AnalysisRecord:
    """The global fit over the run's curves at several speeds
    (``fit_force_curves_global`` of the model's fitter module): shared modulus (and
    layer thickness, retardation time) and one zero offset for the run. The separations
    are put in one frame, tip position minus the apparent contact of the first curve
    (the curves of a run share the spot and the undeformed wall; each curve's own
    apparent contact moves with the speed by the deformation)."""
    name = f"fit-{model_name}-global"
    ref = float(prepared[used[0]].contact.position)
    data = [ef.force_curve_data(prepared[i], fit_range, reference=ref) for i in used]
    log(
        f"global {model_name} fit ({settings.wall}) over {len(data)} curves at speeds "
        + ", ".join(f"{d.drive_velocity:.3g}" for d in data)
        + " m/s"
    )
    res = ef.fit_force_curves_global(
        data,
        radius=exp.config["probe"]["radius"],
        settings=settings,
        baseline_offset=True,
        baseline_slope=True,
    )
    log(
        f"global {model_name} fit: {res.fit.ndata} points fitted, {res.nfev} evaluations: {res.status}"
    )
    rec = res.to_record(
        name,
        stages=[{"stage": s.name, "options": dict(s.options)} for s in prepared[used[0]].stages],
        measurements=tuple(used),
    )

    def renamed(k):  # per-curve parameter: position in the fit -> measurement index
        base, sep, j = k.partition("__")
        return f"{base}__{used[int(j)]}" if sep else k

    params = {renamed(k): v for k, v in rec.parameters.items()}
    corr_names = None if rec.correlated is None else tuple(map(renamed, rec.correlated))
    rec = dataclasses.replace(rec, parameters=params, correlated=corr_names)
    # curve_index as measurement index of the results file; the common frame's reference
    ci = np.asarray(res.arrays["curve_index"][0]).astype(int)
    per_run = ("model_separation", "model_series_force", "model_central_deformation")
    arrays = {}
    for k, v in res.arrays.items():
        base, _, j = k.rpartition("_")
        if base in per_run and j.isdigit():
            k = f"{base}_{used[int(j)]}"  # position in the fit -> measurement index
        arrays[k] = v
    arrays["curve_index"] = (np.asarray(used)[ci].astype(float), "")
    settings = dict(rec.settings)
    settings["separation_reference"] = ref
    settings["separation_reference_curve"] = used[0]
    rec = dataclasses.replace(rec, arrays=arrays, settings=settings)
    return _with_fit_range(rec, fit_range, [d.separation for d in data])


def _ehd_contacts(exp, records, fits, prepared, log) -> list[AnalysisRecord]:
    """Add the EHD-corrected contact (contact method ``ehd``, with each curve's fitted
    modulus) to the ``preprocess-<i>`` records. The fits themselves used the separation
    of the first other contact method (one pass)."""
    from ..analysis import contact as ct
    from ..analysis import stages as st

    wall = dict(exp.config.get("wall", {}))
    by_curve = {
        rec.measurements[0]: rec
        for rec in fits
        if rec.measurements and not rec.name.endswith("-global")
    }
    glob = next((rec for rec in fits if rec.name.endswith("-global") and rec.success), None)
    if glob is not None:  # the global fit's modulus is the better one for every curve
        by_curve.update({i: glob for i in glob.measurements})
    out = []
    for rec in records:
        i = rec.measurements[0] if rec.name.startswith("preprocess-") and rec.measurements else None
        if i is None or prepared[i] is None:
            out.append(rec)
            continue
        settings = dict(rec.settings)
        errors = dict(settings.get("contact_errors", {}))
        params = dict(rec.parameters)
        fit = by_curve.get(i)
        E = fit.parameters.get("youngs_modulus") if fit is not None else None
        if fit is None or E is None or not fit.success:
            errors["ehd"] = (
                "not computed: needs a successful EHD fit of this curve (status "
                f"{fit.status if fit is not None else 'missing'})"
            )
        else:
            prep = prepared[i]
            opts = {
                "youngs_modulus": E.value,
                "youngs_modulus_stderr": E.stderr or 0.0,
                "viscosity": exp.config["fluid"]["viscosity"],
                "radius": exp.config["probe"]["radius"],
                "wall": wall.get("model", "half_space"),
                "poisson_ratio": wall.get("poisson_ratio", 0.5),
                "base_method": settings.get("contact_method_used") or "constant_compliance",
            }
            if opts["wall"] == "layer":
                lt = fit.parameters.get("layer_thickness")
                opts["layer_thickness"] = lt.value if lt is not None else wall.get("thickness")
            log(f"EHD-corrected contact of curve {i + 1}/{len(prepared)} (E = {E.value:.3g} Pa)")
            try:
                est = ct.find_contact(st.contact_input(prep, prep.contact.segment), "ehd", opts)
                params["contact_ehd"] = (est.position, est.uncertainty, "m")
            except EhdError as exc:
                errors["ehd"] = str(exc)
        settings["contact_errors"] = errors
        settings["contact_methods"] = list(settings.get("contact_methods", [])) + ["ehd"]
        message = "; ".join(f"contact method {k} failed: {v}" for k, v in errors.items())
        out.append(dataclasses.replace(rec, parameters=params, settings=settings, message=message))
    return out
