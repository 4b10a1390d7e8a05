"""Indentation fits of a run: the Young's modulus of a compliant sample, curve by curve.

A run's model is an indentation model when ``analysis.models`` names one (``hertz``,
``sneddon_sphere``, ``cone``, ``pyramid``, ``flat_punch``, ``jkr``, ``dmt``, optionally
``+tilt``; :mod:`ehd_pipeline.analysis.indentation`), or by default: when the run names no
model, every curve whose contact is on a compliant sample (the constant-compliance line
is not a hard wall: :attr:`~ehd_pipeline.analysis.contact.ContactEstimate.compliant`) is
fitted with :data:`~ehd_pipeline.analysis.indentation.DEFAULT_INDENTATION_MODEL` (the
Hertz paraboloid) instead of the rigid-wall force model, and its record says so
(``settings["model_choice"]``: ``by`` = ``default``, the ``reason``).

Each curve is fitted on its own (one record ``fit-<model>`` for a run of one curve,
``fit-<model>-<i>`` per curve otherwise). Values (SI units): ``probe.radius`` [m], and
``analysis.fixed``: ``poisson_ratio`` (default 0.5), ``half_angle`` [rad] (cone,
pyramid), ``sample_thickness`` [m] (with ``analysis.indentation.sample`` ``bonded`` /
``not_bonded``); ``analysis.initial`` may start ``youngs_modulus`` / ``work_of_adhesion``.
The block ``analysis.indentation`` holds the fit's settings (``sample``, ``segment``,
``max_indentation`` [m], ``max_force`` [N], ``contact``: ``fit`` | ``fixed``,
``weighting``); ``analysis.fit_range`` limits the separations fitted (preprocessing
frame, negative in contact).
"""

from __future__ import annotations

from ..errors import ConfigError, EhdError
from ..io.results import AnalysisRecord

#: Keys of ``analysis.indentation`` and the :class:`IndentationSettings` field each sets.
SETTING_KEYS = ("sample", "segment", "max_indentation", "max_force", "contact", "weighting")


def is_indentation(model: str) -> bool:
    """True when ``model`` names an indentation component."""
    from ..analysis import indentation as ind

    return ind.is_indentation_model(model)


def settings_of(cfg, model: str, where: str):
    """The :class:`~ehd_pipeline.analysis.indentation.IndentationSettings` of a run."""
    from ..analysis import indentation as ind

    block = dict(cfg.get("indentation") or {})
    fr = cfg.get("fit_range") or {}
    seg = cfg.get("segment")
    kw = {k: block[k] for k in SETTING_KEYS if k in block}
    if "segment" not in kw and seg in ("approach", "retract"):
        kw["segment"] = seg
    try:
        return ind.IndentationSettings(
            model=model,
            fit_range=(fr.get("min"), fr.get("max")),
            max_nfev=cfg.get("max_nfev"),
            **kw,
        )
    except ConfigError as exc:
        raise ConfigError(f"{where}: analysis.indentation: {exc}") from None


def values_of(exp, cfg) -> dict:
    """Parameter values of an indentation fit [SI]: the probe radius, then
    ``analysis.fixed`` and ``analysis.initial``."""
    values = {}
    radius = (exp.config.get("probe") or {}).get("radius")
    if radius is not None:
        values["radius"] = float(radius)
    values.update({k: float(v) for k, v in (cfg.get("initial") or {}).items()})
    values.update({k: float(v) for k, v in (cfg.get("fixed") or {}).items()})
    return values


def validate(exp, cfg, model: str) -> None:
    """The run's indentation settings and the values the model needs, before any file is
    read (ConfigError naming the experiment file, the key and the fix)."""
    from ..analysis import indentation as ind

    where = str(exp.sidecar)
    st = settings_of(cfg, model, where)
    comp, _ = ind.split_model(st.model)
    ind._values_for(comp, st.sample, values_of(exp, cfg), where)


def compliant_curves(prepared) -> dict[int, str]:
    """Curve index -> why its contact is on a compliant sample, for the curves that are."""
    out = {}
    for i, p in enumerate(prepared):
        est = getattr(p, "contact", None) if p is not None else None
        why = est.compliant if est is not None else ""
        if why:
            out[i] = why
    return out


def fit_curves(exp, run, model, prepared, log, *, indices=None, choice=None) -> list:
    """One ``fit-<model>[-<i>]`` record per curve of ``indices`` (default: all).

    ``choice``: curve index -> the reason the model was chosen by default (recorded as
    ``settings["model_choice"]``).
    """
    from ..analysis import indentation as ind

    cfg = run.analysis
    where = str(exp.sidecar)
    st = settings_of(cfg, model, where)
    values = values_of(exp, cfg)
    free = [n for n in cfg.get("free") or () if n not in ("youngs_modulus", "zero_offset")]
    indices = range(len(prepared)) if indices is None else indices
    single = len(prepared) == 1
    records = []
    for i in indices:
        name = f"fit-{model}" if single else f"fit-{model}-{i}"
        prep = prepared[i]
        extra = {}
        if choice and i in choice:
            extra["model_choice"] = {
                "by": "default",
                "reason": f"{choice[i]}: the sample is indented, so the default is the "
                f"indentation model {model} (name analysis.models / --model to choose)",
            }
        else:
            extra["model_choice"] = {"by": "analysis.models", "reason": "named by the run"}
        failure = "the curve could not be preprocessed" if prep is None else ""
        if prep is not None:
            try:
                fit = ind.fit_indentation(prep, st, values=values, free=free, where=where)
            except ConfigError:
                raise
            except EhdError as exc:
                failure = str(exc)
        if failure:
            records.append(
                AnalysisRecord(
                    name,
                    status="failed",
                    settings={"model": model, **extra},
                    measurements=(i,),
                    message=failure,
                )
            )
            continue
        rec = fit.to_record(
            name,
            measurements=(i,),
            extra_settings=extra,
            stages=[{"stage": s.name, "options": dict(s.options)} for s in prep.stages],
        )
        e = fit.report.value("youngs_modulus")
        log(
            f"{model} fit of curve {i + 1}/{len(prepared)}: E = {e:.4g} Pa, "
            f"{fit.report.nfev} evaluations: {rec.status}"
        )
        records.append(rec)
    return records
