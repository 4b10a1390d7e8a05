"""``ehd fit PATH... -o RESULTS.h5``: one run of files, fitted without an experiment folder.

The files (one or more, of the same experiment) are one run: several AFM
curves are fitted globally, as ``ehd run`` fits a run of an experiment
folder. The command only builds an experiment description in memory, from
``--config FIT.yaml`` (the keys of ``experiment.yaml``, validated by the same
schema; ``runs`` is ignored: the files come from the command line) updated by
the options, and calls :func:`ehd_pipeline.workflow.run_analysis`: the
preprocessing, contact points, fits and the results file (schema
``ehd-results/1``, analysis tree) are exactly those of ``ehd run``, so
``ehd report`` and ``ehd summary`` read the output.

Options (SI units) and the keys they set:

=============================  ==============================================
``--instrument afm|sfa``       ``instrument`` (default: the files' kind)
``--radius R`` [m]             ``probe.radius`` (required, here or in FIT.yaml)
``--viscosity MU`` [Pa s]      ``fluid.viscosity`` (required)
``--temperature T`` [K]        ``fluid.temperature``
``--electrolyte-concentration C`` [mol/m^3]  ``fluid.electrolyte_concentration``
``--spring-constant K``, ``--sensitivity S``, ``--meta KEY=VALUE``  ``metadata``
``--model M``                  ``analysis.models`` (default drainage+drag+dlvo for AFM, ehd for SFA)
``--edl FORM``                 ``analysis.edl_model`` (double-layer form; default linear_superposition)
``--wall W``                   ``wall.model`` (``ehd`` only: half_space or layer)
``--youngs-modulus``, ``--poisson-ratio``, ``--layer-thickness``   ``wall`` (start values)
``--fix NAME=VALUE``           ``analysis.fixed`` (repeatable; removes NAME from ``free``)
``--free NAME``                ``analysis.free`` (repeatable; replaces the list)
``--fit-range MIN:MAX`` [m]    ``analysis.fit_range`` (either side may be empty)
``--segment``, ``--contact-method``, ``--grid-points``  ``analysis.*``
=============================  ==============================================

``--json`` prints one JSON object (the step log goes to standard error):
``{"analysis", "model", "output", "parameters": {name: {"value", "stderr",
"unit", "fixed" (or "derived": a value computed from the fitted ones)}}, "chisqr", "redchi", "ndata", "success", "status",
"message", "fits": {record name: {...the same keys...}}}``; the top level is
the run's main fit (``fit-<model>``, or ``fit-ehd-global`` for EHD fits over
several speeds, or the only fit). Exit status 0 when that fit succeeded, 1
when it ended otherwise (the results file is written either way), 2 for a
usage, configuration or input error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from types import MappingProxyType

from ..errors import ConfigError, FormatError, MissingMetadataError
from ..workflow.experiment import Experiment, Run, validate_experiment
from ._options import (
    _finite_float,
    _positive_float,
    add_metadata_arguments,
    cli_hint,
    metadata_overrides,
    refuse_existing,
)

HELP = "fit one run of files (AFM curves fitted globally, or SFA profiles) into a results file"

#: Name of the one run the command analyses.
RUN_NAME = "fit"


def _name_value(text: str):
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name or not value.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, _finite_float(value)


def _fit_range(text: str):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected MIN:MAX (separations in m), got {text!r}")
    out = {}
    for key, part in (("min", lo), ("max", hi)):
        if part.strip():
            out[key] = _finite_float(part)
    if not out:
        raise argparse.ArgumentTypeError(f"expected MIN:MAX with at least one number, got {text!r}")
    if "max" in out and out["max"] <= 0:
        raise argparse.ArgumentTypeError(f"MAX must be > 0 m, got {text!r}")
    if "min" in out and "max" in out and out["min"] >= out["max"]:
        raise argparse.ArgumentTypeError(f"MIN must be < MAX, got {text!r}")
    return out


def _poisson(text: str) -> float:
    value = _finite_float(text)
    if not 0 <= value <= 0.5:
        raise argparse.ArgumentTypeError(f"must be in [0, 0.5], got {text!r}")
    return value


def _grid_points(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 16:
        raise argparse.ArgumentTypeError(f"must be >= 16, got {text!r}")
    return value


def add_arguments(parser) -> None:
    parser.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="instrument files of one experiment (fitted together as one run)",
    )
    parser.add_argument(
        "-o", "--output", required=True, metavar="RESULTS.h5", help="the HDF5 results file to write"
    )
    parser.add_argument(
        "--config",
        metavar="FIT.yaml",
        help="the keys of experiment.yaml (same schema; 'runs' is ignored); "
        "the options below override it",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the main fit as one JSON object (the log goes to stderr)",
    )
    parser.add_argument("--force", action="store_true", help="replace RESULTS.h5 if it exists")
    parser.add_argument(
        "--instrument", choices=("afm", "sfa"), help="default: the kind of the files' format"
    )
    parser.add_argument(
        "--radius",
        type=_positive_float,
        metavar="R",
        help="probe radius (SFA: radius of curvature) [m]",
    )
    parser.add_argument(
        "--viscosity", type=_positive_float, metavar="MU", help="liquid viscosity [Pa s]"
    )
    parser.add_argument("--temperature", type=_positive_float, metavar="T", help="[K]")
    parser.add_argument(
        "--electrolyte-concentration",
        type=_positive_float,
        metavar="C",
        help="ionic strength of a 1:1 electrolyte [mol/m^3] (1 mM = 1); the "
        "Debye length follows from it unless debye_length is free",
    )
    add_metadata_arguments(parser)
    parser.add_argument(
        "--model",
        metavar="MODEL",
        help="a sum of registered components (drainage, drag, dlvo, vdw, edl, "
        "...: e.g. drainage+drag+dlvo) or ehd; default: the config's, else "
        "drainage+drag+dlvo (AFM: the baseline stage keeps the cantilever "
        "drag in the force) / ehd (SFA)",
    )
    parser.add_argument(
        "--edl",
        choices=("linear_superposition", "constant_potential", "constant_charge"),
        help="double-layer form of dlvo/edl (default linear_superposition, "
        "fitted by the potential product surface_potential_product; the "
        "other forms by both potentials: fix one)",
    )
    parser.add_argument(
        "--wall",
        choices=("rigid", "half_space", "layer"),
        help="wall model of the ehd model (half_space or layer; default half_space)",
    )
    parser.add_argument(
        "--youngs-modulus",
        type=_positive_float,
        metavar="E",
        help="start value of the wall's Young's modulus [Pa]",
    )
    parser.add_argument(
        "--poisson-ratio",
        type=_poisson,
        metavar="NU",
        help="the wall's Poisson ratio (default 0.5)",
    )
    parser.add_argument(
        "--layer-thickness",
        type=_positive_float,
        metavar="H",
        help="start value of the layer thickness [m] (--wall layer)",
    )
    parser.add_argument(
        "--fix",
        type=_name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="hold a parameter (canonical name, SI units); repeatable",
    )
    parser.add_argument(
        "--free",
        action="append",
        default=[],
        metavar="NAME",
        help="fit this parameter (repeatable; given, it replaces the "
        "config's list: every other shared parameter is held)",
    )
    parser.add_argument(
        "--fit-range",
        type=_fit_range,
        metavar="MIN:MAX",
        help="separations fitted [m], e.g. 3e-9:3e-7 (either side may be empty)",
    )
    parser.add_argument(
        "--segment",
        choices=("approach", "retract", "both"),
        help="AFM segments fitted (default both; EHD fits use the approach)",
    )
    parser.add_argument(
        "--contact-method",
        action="append",
        default=[],
        metavar="METHOD",
        help="contact methods (repeatable; the first sets the zero): "
        "consensus (default: the compliance line on a hard wall, the onset fit on a "
        "compliant sample, uncertainty covering both), constant_compliance, onset_fit, "
        "baseline_deviation, drainage_fit, ehd, ...",
    )
    parser.add_argument(
        "--map",
        action="store_true",
        help="fit every curve of a force map / QI map / force volume on its "
        "own into parameter maps (default for files with a grid)",
    )
    parser.add_argument(
        "--map-processes",
        type=int,
        metavar="P",
        help="worker processes for --map (default: the CPUs available)",
    )
    parser.add_argument(
        "--grid-points",
        type=_grid_points,
        metavar="N",
        help="EHD fits: solver grid nodes (default 48)",
    )


# ----------------------------------------------------------------------------- the experiment
def _instrument_of(paths) -> str:
    from ..io import find_format

    kinds = {}
    for p in paths:
        kinds.setdefault(find_format(p).kind, p)
    if len(kinds) > 1:
        raise ConfigError(
            "the files are of different kinds ("
            + ", ".join(f"{k}: {p}" for k, p in kinds.items())
            + "); fit AFM and SFA files separately"
        )
    return next(iter(kinds))


def _read_config(path) -> dict:
    from .._yaml import read_yaml

    if not Path(path).is_file():
        raise ConfigError(f"{path}: cannot read the config (no such file); check --config")
    doc = read_yaml(Path(path), finite=True)
    doc = {} if doc is None else doc
    if not isinstance(doc, dict):
        raise ConfigError(
            f"{path}: expected a mapping of experiment.yaml keys, got {type(doc).__name__}"
        )
    return doc


def _check_names(names, models, instrument, flag):
    from ..workflow._afm import allowed_parameters

    allowed = []
    for m in models:
        allowed.extend(n for n in allowed_parameters(m) if n not in allowed)
    bad = [n for n in names if n.split("__")[0] not in allowed]
    if bad:
        raise ConfigError(
            f"{flag}: unknown parameter(s) {', '.join(bad)} for model(s) "
            f"{', '.join(models)}; allowed: {', '.join(allowed)}"
        )


def check_options(args) -> None:
    """The options alone, before any file is read: model and wall/double-layer/modulus
    options that go together, every --fix NAME=VALUE (known name, finite, in its physical
    domain) and --radius/--viscosity against --fix of the same parameter.

    Raises
    ------
    ConfigError
        Naming the option and the fix.
    """
    from ..analysis import models as md
    from ..workflow._afm import allowed_parameters, solver_model

    model = args.model.strip() if args.model else None
    if model:
        try:
            allowed_parameters(model)
        except ConfigError as exc:
            raise ConfigError(f"--model: {exc}") from None
        comp = solver_model(model)
        if comp is None:
            wall_only = [
                f
                for f, v in (
                    ("--wall", args.wall),
                    ("--youngs-modulus", args.youngs_modulus),
                    ("--layer-thickness", args.layer_thickness),
                    ("--grid-points", args.grid_points),
                )
                if v is not None
            ]
            if wall_only:
                raise ConfigError(
                    f"{', '.join(wall_only)} apply to --model "
                    f"{' or '.join(n for n, c in md.MODELS.items() if c.standalone)} only (a "
                    f"solver model of the registry), not to --model {model}"
                )
        if args.edl and not any(c in ("dlvo", "edl") for c in model.split("+")):
            raise ConfigError(
                f"--edl chooses the double-layer form of dlvo or edl; --model {model} has neither"
            )
    comp = solver_model(model) if model else None
    walls = next((o.choices for o in comp.options if o.name == "wall"), None) if comp else None
    if walls and args.wall is not None and args.wall not in walls:
        raise ConfigError(
            f"--wall {args.wall} cannot deform: --model {model} needs --wall {' or '.join(walls)}"
        )
    if args.layer_thickness is not None and args.wall not in (None, "layer"):
        raise ConfigError(f"--layer-thickness needs --wall layer, got --wall {args.wall}")
    if model:
        for flag, names in (("--fix", [n for n, _ in args.fix]), ("--free", args.free)):
            _check_names(names, [model], None, flag)
    for name, value in args.fix:
        md.check_parameter(name, value, "--fix")
    fixed = dict(args.fix)
    for name, flag, value in (
        ("radius", "--radius", args.radius),
        ("viscosity", "--viscosity", args.viscosity),
        ("temperature", "--temperature", args.temperature),
        ("ionic_strength", "--electrolyte-concentration", args.electrolyte_concentration),
    ):
        if value is not None and name in fixed and float(fixed[name]) != float(value):
            raise ConfigError(
                f"{name} given twice: {flag} {value!r} and --fix {name}="
                f"{fixed[name]!r}; give it once"
            )
    both = set(fixed) & set(args.free)
    if both:
        raise ConfigError(
            f"parameter(s) {', '.join(sorted(both))} given both in --fix and --free; give one"
        )


def build_document(args, paths) -> tuple[dict, str]:
    """The experiment description (``experiment.yaml`` keys) and its source label."""
    check_options(args)
    doc = _read_config(args.config) if args.config else {}
    source = f"{args.config}" if args.config else "ehd fit options"
    doc.pop("runs", None)
    doc = json.loads(json.dumps(doc))  # a deep copy of plain data

    def section(key):
        value = doc.setdefault(key, {})
        if not isinstance(value, dict):
            validate(doc)  # names the key and the rule
        return value

    def validate(d):
        validate_experiment(d, source)

    if args.instrument:
        doc["instrument"] = args.instrument
    elif "instrument" not in doc:
        doc["instrument"] = _instrument_of(paths)
    if args.radius is not None:
        section("probe")["radius"] = args.radius
    fluid_opts = {
        "viscosity": args.viscosity,
        "temperature": args.temperature,
        "electrolyte_concentration": args.electrolyte_concentration,
    }
    for key, value in fluid_opts.items():
        if value is not None:
            section("fluid")[key] = value
    meta = metadata_overrides(args)
    if meta:
        section("metadata").update(meta)
    wall_opts = {
        "model": args.wall,
        "youngs_modulus": args.youngs_modulus,
        "poisson_ratio": args.poisson_ratio,
        "thickness": args.layer_thickness,
    }
    for key, value in wall_opts.items():
        if value is not None:
            section("wall")[key] = value
    analysis = section("analysis")
    if args.model:
        analysis["models"] = [args.model.strip()]
    if args.edl:
        analysis["edl_model"] = args.edl
    if args.fit_range:
        analysis["fit_range"] = dict(args.fit_range)
    if args.segment:
        analysis["segment"] = args.segment
    if args.contact_method:
        analysis["contact_methods"] = list(dict.fromkeys(args.contact_method))
    if args.grid_points:
        analysis["grid_points"] = args.grid_points
    if args.map:
        analysis["map"] = True
    if args.map_processes:
        if args.map_processes < 1:
            raise ConfigError(f"--map-processes must be >= 1, got {args.map_processes}")
        analysis["map_processes"] = args.map_processes
    if args.free:
        analysis["free"] = list(dict.fromkeys(args.free))
        fixed = analysis.get("fixed")
        if isinstance(fixed, dict):
            for n in args.free:
                fixed.pop(n, None)
    if args.fix:
        fixed = analysis.setdefault("fixed", {})
        if isinstance(fixed, dict):
            fixed.update(dict(args.fix))
        if isinstance(analysis.get("free"), list):
            analysis["free"] = [n for n in analysis["free"] if n not in dict(args.fix)]
    if not analysis:
        doc.pop("analysis")
    # essentials first, naming the option (the schema would name only the key)
    also = " (or {} in " + str(args.config) + ")" if args.config else ""
    from ..workflow._afm import _needs_viscosity

    named = (doc.get("analysis") or {}).get("models")
    if not named:  # the default: the AFM force model unless the sample is indented
        named = ["ehd"] if doc["instrument"] == "sfa" else []
    missing = []
    for key, field_, what, option, needed in (
        ("probe", "radius", "probe radius", "--radius R [m]", True),
        (
            "fluid",
            "viscosity",
            "viscosity",
            "--viscosity MU [Pa s]",
            any(_needs_viscosity(m) for m in named),
        ),
    ):
        block = doc.get(key)
        if needed and (block is None or (isinstance(block, dict) and field_ not in block)):
            missing.append((what, option, f"{key}.{field_}"))
    if missing:  # all at once
        raise ConfigError(
            "no "
            + " and no ".join(w for w, _, _ in missing)
            + ": give "
            + " and ".join(o for _, o, _ in missing)
            + also.format(", ".join(k for _, _, k in missing))
        )
    names = [n for n, _ in args.fix] + list(args.free)
    doc["runs"] = {RUN_NAME: {"files": ["placeholder"]}}
    validate(doc)
    from ..workflow._afm import models_of

    models = models_of(doc.get("analysis", {}), doc["instrument"])
    if names:
        flag = "--fix/--free" if args.fix and args.free else ("--fix" if args.fix else "--free")
        _check_names(names, models, doc["instrument"], flag)
    return doc, source


def build_experiment(args):
    """An :class:`~ehd_pipeline.workflow.Experiment` in memory: the files are its one run."""
    paths = []
    for name in args.paths:
        p = Path(name)
        if not p.is_file():
            raise FormatError("no such file" if not p.exists() else "not a file", p)
        paths.append(p.resolve())
    paths = list(dict.fromkeys(paths))
    doc, source = build_document(args, paths)
    folder = Path(os.path.commonpath([str(p.parent) for p in paths]))
    rel = [p.relative_to(folder).as_posix() for p in paths]
    doc["runs"] = {RUN_NAME: {"files": rel}}
    analysis = MappingProxyType(dict(doc.get("analysis", {})))
    run = Run(
        name=RUN_NAME,
        files=tuple(paths),
        patterns=tuple(rel),
        analysis=analysis,
        description="ehd fit " + " ".join(rel),
    )
    return _FitExperiment(
        folder=folder,
        config=MappingProxyType({"fluid": {}, **doc}),
        runs=MappingProxyType({RUN_NAME: run}),
        ident=folder.name,
        source=source,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class _FitExperiment(Experiment):
    """An experiment made by ``ehd fit``: the workflow's messages name the config or the
    options instead of an ``experiment.yaml``."""

    source: str = "ehd fit options"

    @property
    def sidecar(self):
        return self.source


# ----------------------------------------------------------------------------- output
def _number(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def fit_summary(rec) -> dict:
    """The JSON summary of one fit record (parameters with value, stderr, unit, fixed)."""
    free = set(rec.correlated or ())
    vary = rec.settings.get("vary") if isinstance(rec.settings, dict) else None
    params = {}
    for name, p in rec.parameters.items():
        entry = {"value": _number(p.value), "stderr": _number(p.stderr), "unit": p.unit}
        if p.role == "derived" and p.vary is None:
            entry["derived"] = True
        elif vary and name in vary:
            entry["fixed"] = not vary[name]
        elif free:
            entry["fixed"] = name not in free
        params[name] = entry
    stats = dict(rec.statistics)
    out = {"analysis": rec.name, "model": rec.settings.get("model"), "parameters": params}
    for key in ("chisqr", "redchi", "ndata", "nfev"):
        if key in stats:
            out[key] = (
                _number(stats[key])
                if key in ("chisqr", "redchi")
                else int(stats[key])
                if math.isfinite(stats[key])
                else None
            )
    out.update(
        {
            "success": rec.success,
            "status": rec.status,
            "message": rec.message,
            "measurements": [int(i) for i in rec.measurements],
        }
    )
    return out


def main_fit(analyses, models):
    """The run's main fit (see the module docstring): ``(record, model)`` or ``(None, None)``."""
    fits = [n for n in analyses if n.startswith(("fit-", "map-"))]
    for m in models:
        for name in (f"fit-{m}", f"fit-{m}-global", f"map-{m}"):
            if name in analyses:
                return analyses[name], m
        own = [n for n in fits if n.startswith(f"fit-{m}-")]
        if len(own) == 1:
            return analyses[own[0]], m
    return (analyses[fits[0]], None) if fits else (None, None)


def _print_table(summary, out) -> None:
    print(
        f"{summary['analysis']}: {summary['status']}"
        + (f" ({summary['message']})" if summary["message"] else ""),
        file=out,
    )
    for name, p in summary["parameters"].items():
        err = "" if p["stderr"] is None else f" +- {p['stderr']:.3g}"
        tag = " (fixed)" if p.get("fixed") else ""
        value = "nan" if p["value"] is None else f"{p['value']:.6g}"
        print(f"  {name:28s} {value}{err} {p['unit']}{tag}", file=out)
    if summary.get("chisqr") is not None:
        redchi = summary.get("redchi")
        redchi = "nan" if redchi is None else f"{redchi:.4g}"
        print(
            f"  chisqr {summary['chisqr']:.6g}, redchi {redchi}, ndata {summary.get('ndata')}",
            file=out,
        )


def run(args) -> int:
    from ..io.results import read_results
    from ..workflow import run_analysis

    refuse_existing([args.output], args.force)
    exp = build_experiment(args)
    stream = sys.stderr if args.json else sys.stdout

    def log(line):
        print(f"[ehd fit] {line}", file=stream, flush=True)

    try:
        outcome = run_analysis(exp, RUN_NAME, args.output, overwrite=args.force, log=log)
    except MissingMetadataError as exc:
        keys = exc.keys
        hint = cli_hint(keys)
        if args.config:
            hint += f" (or under 'metadata' in {args.config})"
        raise MissingMetadataError(keys, exc.path, hint=hint) from None
    res = read_results(outcome.path)
    from ..workflow._afm import models_of

    models = models_of(exp.config.get("analysis", {}), exp.instrument)
    rec, model = main_fit(res.analyses, models)
    if rec is None:
        raise ConfigError(
            f"{exp.sidecar}: the run produced no fit (analyses: {', '.join(res.analyses)})"
        )
    summary = fit_summary(rec)
    summary["model"] = model or summary["model"]
    summary["output"] = str(outcome.path)
    summary["fits"] = {n: fit_summary(r) for n, r in res.analyses.items() if n.startswith("fit-")}
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        _print_table(summary, sys.stdout)
        print(f"wrote {outcome.path} in {outcome.seconds:.1f} s", file=sys.stdout)
    return 0 if summary["success"] else 1
