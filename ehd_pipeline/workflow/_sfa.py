"""SFA runs: EHD fits of film profiles h(r, t) and the rigid prediction, as records.

Only calls :mod:`ehd_pipeline.solver` and :mod:`ehd_pipeline.analysis`; what
they lack is recorded as ``status = "unavailable"`` with a message.

Records written:

``profiles-<i>`` (one per profile set)
    arrays ``t``, ``r``, ``h`` (measured, m) and ``central_gap`` (h at the
    smallest |r|, m) so that the report needs no raw access.
``feco-<i>`` (profiles read from a FECO image stack only)
    the reference and one other frame as images with their traced fringe
    columns, the calibrated wavelength of every column, the orders; statistics
    (mica thickness, resolved fraction, flagged frames, calibration residual).
``fit-ehd`` (:func:`ehd_pipeline.analysis.ehd_fit.fit_film_profiles`)
    parameters (``youngs_modulus``, ``layer_thickness``, ``zero_offset``, ...)
    with standard errors; arrays ``t``, ``r``, ``h`` (fitted times),
    ``model_h`` and ``rigid_h`` (n_t x n_r: the fit and the rigid-wall
    prediction with the measured drive), ``model_h0``, ``model_w0``
    (central deformation), ``model_r_hmin``, dimple flags; statistics.
"""

from __future__ import annotations

from ..errors import ConfigError
from ..io.results import AnalysisRecord
from ._afm import models_of, solver_model, solver_settings, unavailable


def _profile_record(i, fp) -> AnalysisRecord:
    arrays = {
        "t": (fp.t, "s"),
        "r": (fp.r, "m"),
        "h": (fp.h, "m"),
        "central_gap": (fp.central_thickness, "m"),
    }
    if fp.h_err is not None:
        arrays["h_err"] = (fp.h_err, "m")
    for k, v in fp.series.items():
        arrays[f"series_{k}"] = (v, fp.SERIES_UNITS[k])
    return AnalysisRecord(
        f"profiles-{i}",
        arrays=arrays,
        status="success",
        message="measured profiles (no fit)",
        measurements=(i,),
    )


def _fit(exp, run, model_name, ef, settings, i, fp, log) -> AnalysisRecord:
    """The fit of film profiles by the standalone model's fitter module ``ef``
    (``fit_film_profiles``) with the run's ``settings``."""
    times = run.analysis.get("times")
    time_range = (min(times), max(times)) if times else None
    log(
        f"{model_name} fit ({settings.wall}) of {fp.t.size} profiles x {fp.r.size} positions, "
        f"free: {', '.join(settings.free)}"
    )
    res = ef.fit_film_profiles(
        fp, radius=exp.config["probe"]["radius"], time_range=time_range, settings=settings
    )
    log(
        f"{model_name} fit: {res.fit.ndata} points h(r, t) fitted, {res.nfev} evaluations: "
        f"{res.status}"
    )
    return res.to_record(f"fit-{model_name}" + (f"-{i}" if i else ""), measurements=(i,))


def _feco_record(i, fp, traced) -> AnalysisRecord | None:
    """The fringe tracing behind profiles read from a FECO stack (None otherwise).

    Two frames go to the report: the reference (contact) frame and the last
    other one, as images with their traced fringe columns, plus the stack's
    orders, mica thickness, calibration residual and flags.
    """
    if fp.metadata.get("format") != "feco-stack" or traced is None:
        return None
    import numpy as np

    # the FecoResult the run's loading traced (ehd_pipeline.feco.trace_stack), not a cache
    stack, res = traced.stack, traced
    n_t = stack.frames.shape[0]
    external = res.trace.reference_frame is None  # the reference is another file
    # an external reference's frame is not in this stack: show the first and the last frame
    ref = 0 if external else int(res.trace.reference_frame)
    other = (n_t - 1) if external else (ref - 1 if ref > 0 else (1 if n_t > 1 else 0))
    ref_file = (res.info.get("reference") or {}).get("file") if external else None
    summary = res.summary()
    n_px = stack.frames.shape[2]
    arrays = {
        "x": (res.profiles.r, "m"),
        "column_wavelength": (res.calibration(np.arange(n_px, dtype=float)), "m"),
        "orders": (res.orders.astype(float), ""),
        "frames": (np.array([ref, other], dtype=float), ""),
        "frame_times": (res.profiles.t[[ref, other]], "s"),
        "image_reference": (stack.frame(ref).astype(np.float32), "counts"),
        "image_frame": (stack.frame(other).astype(np.float32), "counts"),
        "position_reference": (res.trace.position[ref], "px"),
        "position_frame": (res.trace.position[other], "px"),
        "frame_flagged": (np.array([bool(f) for f in res.trace.frame_flags], float), ""),
    }
    stats = {
        "mica_thickness": summary["mica_thickness_m"],
        "resolved_fraction": summary["resolved_fraction"],
        "flagged_frames": float(len(summary["flagged_frames"])),
        "median_h_err": summary["median_h_err_m"] or float("nan"),
        "calibration_residual_rms": summary.get("calibration_residual_rms_m") or float("nan"),
    }
    warnings = summary.get("warnings") or []
    msg = (
        "; ".join(warnings)
        if warnings
        else (
            f"{len(res.orders)} fringe orders traced in {res.profiles.t.size} frames, "
            f"{100 * summary['resolved_fraction']:.1f} % of points resolved"
        )
    )
    return AnalysisRecord(
        f"feco-{i}",
        arrays=arrays,
        statistics=stats,
        status="warning" if warnings else "success",
        message=msg,
        settings={
            "orders": summary["orders"],
            "reference_frame": None if external else ref,
            "reference_file": ref_file,
            "flagged_frames": {str(k): v for k, v in summary["flagged_frames"].items()},
        },
        measurements=(i,),
    )


def analyse(exp, run, profiles, log, traces=None) -> list[AnalysisRecord]:
    """All analysis records of one SFA run (see the module docstring).

    ``traces``: the :class:`~ehd_pipeline.feco.FecoResult` of each measurement read
    from a FECO stack, by index (from :func:`~ehd_pipeline.workflow.run.load_run`).
    """
    records = [_profile_record(i, fp) for i, fp in enumerate(profiles)]
    for i, fp in enumerate(profiles):
        rec = _feco_record(i, fp, (traces or {}).get(i))
        if rec is not None:
            log(f"FECO tracing of {fp.metadata['path']}: {rec.message}")
            records.append(rec)
    for m in models_of(run.analysis, "sfa"):
        comp = solver_model(m)
        if comp is None:
            raise ConfigError(
                f"{exp.sidecar}: analysis.models: SFA runs support the solver model(s) "
                f"{', '.join(sfa_models())} only, got {m!r}"
            )
        try:
            ef = comp.fitting_module()
        except ImportError as exc:
            records.append(
                unavailable(
                    f"fit-{m}",
                    f"the fit of SFA film profiles by the {m!r} model is not available ({exc}); "
                    "no modulus was estimated",
                    {"model": m},
                    tuple(range(len(profiles))),
                )
            )
            continue
        settings = solver_settings(exp, run.analysis, comp)
        for i, fp in enumerate(profiles):
            records.append(_fit(exp, run, m, ef, settings, i, fp, log))
    return records


def sfa_models() -> list[str]:
    """The registered standalone models (they fit film profiles)."""
    from ..analysis import models as md

    return [n for n, c in md.MODELS.items() if c.standalone]
