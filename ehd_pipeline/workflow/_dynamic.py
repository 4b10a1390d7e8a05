"""Dynamic SFA runs: fits of G', G'' against distance (oscillatory drive), as records.

A run of an ``instrument: sfa`` experiment whose files hold a dynamic
response (:class:`~ehd_pipeline.data.DynamicResponse`, e.g. the
``dynamic-csv`` format) is analysed with ``analysis.models: [dynamic]``
(the default for such files).

Records written:

``dynamic-<i>`` (one per response)
    arrays ``distance`` [m], ``storage``, ``loss`` [N/m] (and their errors).
``fit-dynamic`` (:func:`ehd_pipeline.analysis.dynamic_fit.fit_dynamic_response`)
    parameters (``youngs_modulus``, ``slip_length``, ...) with errors;
    arrays of the data, the model, the rigid-wall G'' and the residual;
    statistics ``crossover_distance``.

Settings from ``experiment.yaml``: ``wall.model`` (half_space or layer),
``wall.poisson_ratio``, ``wall.thickness`` (a layer), ``wall.youngs_modulus``
(start), ``analysis.free`` / ``fixed`` / ``initial`` (names checked by the fit),
``analysis.slip`` (both or one), ``analysis.grid_points``.
"""

from __future__ import annotations

from ..errors import ConfigError
from ..io.results import AnalysisRecord
from ._afm import wall_values


def _data_record(i, resp) -> AnalysisRecord:
    arrays = {
        "distance": (resp.distance, "m"),
        "storage": (resp.storage, "N/m"),
        "loss": (resp.loss, "N/m"),
    }
    if resp.storage_err is not None:
        arrays["storage_err"] = (resp.storage_err, "N/m")
        arrays["loss_err"] = (resp.loss_err, "N/m")
    return AnalysisRecord(
        f"dynamic-{i}",
        arrays=arrays,
        status="success",
        message=f"measured G', G'' at {resp.frequency:g} Hz (no fit)",
        statistics={"frequency": resp.frequency},
        measurements=(i,),
    )


def analyse(exp, run, responses, log) -> list[AnalysisRecord]:
    """All analysis records of one dynamic run (see the module docstring)."""
    from ..analysis import dynamic_fit as dfit

    cfg = run.analysis
    models = list(cfg.get("models") or ["dynamic"])
    if models != ["dynamic"]:
        raise ConfigError(
            f"{exp.sidecar}: analysis.models: a dynamic response (G', G'') is "
            f"fitted with the model 'dynamic' only, got {models}"
        )
    wall = dict(exp.config.get("wall", {}))
    wall_model = wall.get("model", "half_space")
    if wall_model not in dfit.WALLS:
        raise ConfigError(
            f"{exp.sidecar}: the 'dynamic' model needs wall.model half_space "
            f"or layer, got {wall_model!r}"
        )
    values = wall_values(wall, wall_model, cfg)
    free = tuple(cfg.get("free") or ("youngs_modulus", "slip_length"))
    fixed = set(cfg.get("fixed", {}))
    both = fixed & set(free)
    if both:
        raise ConfigError(f"{exp.sidecar}: {', '.join(sorted(both))} is both free and fixed")
    records = [_data_record(i, r) for i, r in enumerate(responses)]
    for i, resp in enumerate(responses):
        log(
            f"dynamic fit ({wall_model}) of {resp.distance.size} distances at "
            f"{resp.frequency:g} Hz, free: {', '.join(free)}"
        )
        fit = dfit.fit_dynamic_response(
            resp,
            wall=wall_model,
            poisson_ratio=wall.get("poisson_ratio", 0.5),
            slip=cfg.get("slip", "both"),
            free=free,
            values=values,
            **({"grid_points": int(cfg["grid_points"])} if cfg.get("grid_points") else {}),
        )
        records.append(
            dfit.to_record(fit, "fit-dynamic" + (f"-{i}" if i else ""), measurements=(i,))
        )
    return records
