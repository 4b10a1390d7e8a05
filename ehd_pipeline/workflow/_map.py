"""Force maps fitted curve by curve: parameter maps with errors and a status per grid point.

A run whose curves carry a grid position (force maps, QI maps, force volumes:
metadata ``grid_index_x``/``grid_index_y``) is a *map* (``analysis.map``:
``auto``, the default, takes every such run of more than one curve as a map;
``true``/``false`` force it; ``ehd fit --map`` sets it). Each curve then goes
through the run's preprocessing and contact methods and, for each model of
``analysis.models``, its own fit (the same code as a one-curve run:
:func:`ehd_pipeline.workflow._afm.analyse`), in parallel over processes
(``analysis.map_processes``, default: the CPUs available, at most 8).

Never stops the map: a curve that cannot be preprocessed or fitted, or whose
fit exceeds ``analysis.map_time_limit`` [s] (default 30; then status
``time_limit``; each fit is also capped at ``analysis.max_nfev`` = 300 evaluations
unless given), gets NaN and its status; the others go on. Progress lines
``map i/n`` go to the log (``ehd run`` and the workflow show them as a bar).

Records written: ``map-<model>`` with arrays (each n_y x n_x, NaN where no
curve or no value) ``<param>`` and ``<param>_stderr`` in the parameter's unit,
``contact`` and ``contact_stderr`` [m] (the contact stage's estimate),
``status`` (integer codes, table in ``settings["status_codes"]``), ``x``,
``y`` [m] (the grid's cell centres: ``position_x/y`` when recorded, else the
index times the grid size over the shape) and ``index`` (the measurement of
each grid point, -1 for none); statistics: ``grid_shape_x/y``,
``grid_size_x/y`` [m], ``n_curves`` and the count of each status.

Before a force model (``drainage``/``drag``/``dlvo`` ...) is fitted to a curve, its
points are screened (:func:`screen`); a curve the model cannot describe ends at once
with a named status instead of a fit that wanders to its evaluation cap:

``compliant_sample``
    The constant-compliance contact is flagged ``not_hard_wall`` (contact slope below
    the method's ``hard_wall_ratio`` x k): the sample deforms, so the points at positive
    separation next to that contact are indentation; or the contact is the onset of the
    force on such a sample (``consensus``/``onset_fit``) and the retract is fitted: a
    compliant sample follows the probe on the retract while it adheres, beyond the
    approach's onset. A rigid-wall model describes neither. Fit such maps with
    ``contact_methods: [onset_fit]`` (or ``consensus``) and ``segment: approach``, or
    with the ``ehd`` model.
``too_few_points``
    Fewer than ``analysis.map_min_points`` (default 40) points out of contact in the
    fit range and segments.
``no_signal``
    No force beyond the baseline is detected: a linear least-squares fit of the
    fitted points farther than 3 contact uncertainties from the contact (nearer ones
    are not known to be out of contact) with a straight baseline per segment plus the
    shapes of the model's terms (drainage 6 pi mu R^2 (-dD/dt) / D with the measured sphere velocity, van
    der Waals -R / (6 D^2), double layer exp(-D / lambda_D)) improves the chi-square
    (scaled by the reduced chi-square when > 1) by less than the 3-sigma quantile of
    chi-square with one degree per shape, and no shape alone reaches 3 sigma (two-sided,
    Bonferroni over the shapes): none of the model's terms is identifiable from this
    curve (at its ramp speed and noise).
``drainage_mismatch``
    A force is detected, but in that joint fit the drainage shape's amplitude (in units
    of the rigid no-slip Reynolds force, > 0 for any slip length) is negative by more
    than that 3-sigma limit: the model's hydrodynamic term contradicts the curve (what
    is detected is a baseline curvature or an unmodelled force).

Memory and streaming: ``curves`` may be any iterable (a list, or
:func:`ehd_pipeline.io.iter_curves`, which reads a map file one curve at a time).
The parent takes curves from it in chunks of ``analysis.map_chunk`` (default 8)
and keeps at most two chunks per worker in flight (``ProcessPoolExecutor``, fork);
of every curve it keeps only its grid position and the numbers of its results, so
what is resident is a few chunks of curves plus the result arrays, whatever the
map's size (``max_curves_held`` in the record's statistics: the most curves the
parent held at once).
"""

from __future__ import annotations

import math
import os
import signal
from collections import Counter
from collections.abc import Mapping

import numpy as np

from ..errors import ConfigError
from ..io.results import AnalysisRecord

STATUS_CODES = (
    "ok",
    "at_physical_bound",
    "failed",
    "preprocessing_failed",
    "time_limit",
    "no_convergence",
    "singular_covariance",
    "at_bounds",
    "stopped_at_cap",
    "not_fitted",
    "compliant_sample",
    "too_few_points",
    "no_signal",
    "drainage_mismatch",
    "no_indentation",
)

#: Curves of a map whose fitted curve (data and model) is kept for the report's examples.
N_EXAMPLES = 3

#: Default of ``analysis.map_min_points``: points out of contact a map curve's fit needs.
MIN_POINTS = 40
#: Default of ``analysis.map_chunk``: curves per task sent to a worker.
CHUNK = 8

_STATE = {}


def is_map(curves, cfg) -> bool:
    """Whether a run (a list of curves) is fitted as a map (see the module docstring)."""
    flag = cfg.get("map", "auto")
    if flag is True or flag is False:
        return flag
    return len(curves) > 1 and all(
        "grid_index_x" in c.metadata and "grid_index_y" in c.metadata for c in curves
    )


def _screen_record(model, status, message, settings) -> AnalysisRecord:
    return AnalysisRecord(
        f"fit-{model}",
        status=status,
        message=message,
        settings={"model": model, "screen": settings},
        measurements=(0,),
    )


def screen(exp, run, model, prep) -> AnalysisRecord | None:
    """Why a force model is not fitted to one map curve, as a ``fit-<model>`` record
    with a named status (see the module docstring), or None to fit it.

    ``prep`` is the curve's :class:`~ehd_pipeline.analysis.stages.PreparedCurve`
    (None when it failed: the fit records that). EHD and dynamic models are not
    screened.
    """
    from . import _afm

    if prep is None or _afm.is_solver_model(model) or model == "dynamic":
        return None
    from ..analysis import models as md

    cfg = run.analysis
    parts = set(model.split("+"))
    est = prep.contact
    why = _compliant(est, _afm._segments(cfg))
    if why:
        return _screen_record(
            model,
            "compliant_sample",
            f"{why}, which the rigid-wall model {model} does not describe; fit it with an "
            "indentation model (analysis.models: [hertz], --model hertz; or leave the "
            "models unnamed: a compliant sample then gets hertz), or the ehd model",
            {"contact_method": est.method, "contact_flags": list(est.flags)},
        )
    fr = cfg.get("fit_range") or {}
    lo = max(float(fr.get("min") or 0.0), 0.0)
    hi = float(fr["max"]) if fr.get("max") is not None else np.inf
    # points within 3 contact uncertainties of the contact are not known to be out of
    # contact (a cut-off compliance point there looks like a steep surface force)
    near = 3.0 * float(est.uncertainty) if est is not None else 0.0
    rows = []
    for seg in _afm._segments(cfg):
        m = prep.mask(seg) & (prep.separation > max(lo, near)) & (prep.separation <= hi)
        if est is not None and seg != est.segment:
            m &= _beyond_own_contact(prep, seg)
        if prep.velocity is not None:
            m &= np.isfinite(prep.velocity)
        if np.count_nonzero(m) >= 3:
            rows.append((seg, m))
    n_points = sum(int(np.count_nonzero(m)) for _, m in rows)
    need = int(cfg.get("map_min_points") or MIN_POINTS)
    if n_points < need:
        return _screen_record(
            model,
            "too_few_points",
            f"{n_points} points out of contact in the fit range (need {need}, "
            "analysis.map_min_points)",
            {"n_points": n_points},
        )
    kinds = {md.MODELS[c].kind for c in parts if c in md.MODELS}
    radius = float(exp.config["probe"]["radius"])
    shapes = {}
    if "hydrodynamic" in kinds and prep.velocity is not None:
        mu = float(exp.config["fluid"]["viscosity"])
        shapes["drainage"] = lambda d, v: 6 * np.pi * mu * radius**2 * (-v) / d
    if "conservative" in kinds:
        if parts & {"dlvo", "vdw"}:
            shapes["van der Waals"] = lambda d, v: -radius / (6 * d**2)
        if parts & {"dlvo", "edl"}:
            lam = _debye(exp, cfg)
            shapes["double layer"] = lambda d, v: np.exp(-d / lam)
    if not shapes:
        return None
    found = _detect(prep, rows, shapes)
    if found["detected"]:
        a, da = found["amplitude"].get("drainage", (0.0, np.inf))
        if a + found["z_limit"] * da < 0:
            return _screen_record(
                model,
                "drainage_mismatch",
                f"the force out of contact has the drainage shape with amplitude {a:.3g} "
                f"+/- {da:.2g} of the rigid no-slip Reynolds force 6 pi mu R^2 (-dD/dt) / D "
                f"(in the joint fit with the surface-force shapes): below zero by more than "
                f"{found['z_limit']:.3g} sigma, while a drainage force has an amplitude > 0 "
                "for every slip length; the hydrodynamic term of "
                f"{model} contradicts this curve (a baseline curvature or an unmodelled "
                "force, not drainage)",
                {k: v for k, v in found.items() if k != "detected"},
            )
        return None
    z = ", ".join(f"{k} {v:.2g}" for k, v in found["z"].items())
    return _screen_record(
        model,
        "no_signal",
        f"no force beyond the baseline on the {n_points} points out of contact (beyond 3 "
        f"contact uncertainties, {near * 1e9:.3g} nm): the "
        f"model's shapes improve chi-square by {found['gain']:.3g} < {found['limit']:.3g} "
        f"and each alone by z < {found['z_limit']:.3g} (3 sigma over {len(shapes)} "
        f"shape(s); z: {z}): the terms of {model} are not identifiable from this curve "
        "at its speed and noise",
        {k: v for k, v in found.items() if k != "detected"},
    )


def _compliant(est, segments) -> str:
    """Why the fitted points of a compliant sample are not out of contact ('' if they are)."""
    if est is None:
        return ""
    if "not_hard_wall" in est.flags:
        ratio = est.compliance_ratio
        said = f" (contact slope {ratio:.3g} x k)" if ratio is not None else ""
        return (
            f"the {est.method} contact is not on a hard wall{said}: the sample deforms, so "
            "the points at positive separation next to it are indentation"
        )
    excluded = est.excluded  # named attributes of the consensus estimate (analysis.contact)
    if (
        "retract" in segments
        and "constant_compliance" in excluded
        and est.chosen in ("onset_fit", "baseline_deviation")
    ):
        return (
            f"the sample is compliant ({est.method}: {excluded['constant_compliance']}): "
            "on the retract it follows the probe while it adheres, so retract points "
            "beyond the approach's onset are not out of contact"
        )
    return ""


def _beyond_own_contact(prep, seg) -> np.ndarray:
    """Points of ``seg`` beyond its own hard-wall contact (3 of its uncertainties; all points
    when the segment has no compliance line): on a hard wall the retract's compliance line
    can lie nm beyond the approach's contact (measured-height hysteresis), and its points in
    contact there would look like a strong surface force."""
    from ..analysis import contact as ct
    from ..analysis import stages as st
    from ..errors import EhdError

    try:
        own = ct.find_contact(st.contact_input(prep, seg), "constant_compliance")
    except (EhdError, ValueError):
        return np.ones(prep.separation.shape, bool)
    if "not_hard_wall" in own.flags:
        return np.ones(prep.separation.shape, bool)
    return prep.tip_position > own.position + 3.0 * own.uncertainty


def _debye(exp, cfg) -> float:
    """Debye length [m] for the screen: given, else from the electrolyte, else 10 nm."""
    for key in ("fixed", "initial"):
        v = (cfg.get(key) or {}).get("debye_length")
        if v:
            return float(v)
    fluid = exp.config.get("fluid") or {}
    if fluid.get("electrolyte_concentration"):
        from ..physics.surface_forces import debye_length

        return float(debye_length(float(fluid["electrolyte_concentration"])))
    return 1e-8


def _detect(prep, rows, shapes) -> dict:
    """Linear detection of the model's shapes over a straight baseline per segment."""
    from scipy.stats import chi2, norm

    cols, force, sigma = [], [], []
    nb = 2 * len(rows)
    total = sum(int(np.count_nonzero(m)) for _, m in rows)
    base = np.zeros((total, nb))
    at = 0
    for j, (seg, m) in enumerate(rows):
        k = int(np.count_nonzero(m))
        d = prep.separation[m]
        base[at : at + k, 2 * j] = 1.0
        base[at : at + k, 2 * j + 1] = (d - d.mean()) / max(np.ptp(d), 1e-12)
        force.append(prep.force[m])
        sigma.append(np.full(k, max(prep.baseline.scatter(seg), 1e-30)))
        at += k
    d = np.concatenate([prep.separation[m] for _, m in rows])
    v = np.concatenate(
        [
            prep.velocity[m] if prep.velocity is not None else np.zeros(np.count_nonzero(m))
            for _, m in rows
        ]
    )
    for f in shapes.values():
        cols.append(f(d, v))
    w = 1.0 / np.concatenate(sigma)
    y = np.concatenate(force) * w
    # every column scaled to unit norm: the baseline columns (~1/sigma) and the shapes
    # differ by many decades, which would make the SVD cut-offs drop the shapes
    shape = np.column_stack(cols) * w[:, None]
    scale = np.maximum(np.linalg.norm(shape, axis=0), 1e-300)
    shape /= scale
    xb = base * w[:, None]
    xb /= np.maximum(np.linalg.norm(xb, axis=0), 1e-300)

    def chisq(x):
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        r = y - x @ coef
        return float(r @ r)

    full = np.hstack([xb, shape])
    c_full = chisq(full)
    redchi = max(1.0, c_full / max(y.size - full.shape[1], 1))
    c_base = chisq(xb)
    gain = (c_base - c_full) / redchi
    p3 = 2 * norm.sf(3.0)  # two-sided 3 sigma
    limit = float(chi2.isf(p3, len(shapes)))
    z = {}
    for k, name in enumerate(shapes):
        z[name] = float(np.sqrt(max(c_base - chisq(np.hstack([xb, shape[:, [k]]])), 0) / redchi))
    z_limit = float(norm.isf(p3 / 2 / len(shapes)))  # 3 sigma over the k shapes tried
    amplitude = {}  # each shape's coefficient in the joint fit (the drainage's in units of
    # the rigid no-slip Reynolds force) with its standard error
    coef, *_ = np.linalg.lstsq(full, y, rcond=None)
    try:
        cov = np.linalg.inv(full.T @ full) * redchi
    except np.linalg.LinAlgError:  # degenerate shapes: no amplitude is determined
        cov = np.full((full.shape[1],) * 2, np.inf)
    for k, name in enumerate(shapes):
        j = xb.shape[1] + k
        amplitude[name] = (
            float(coef[j] / scale[k]),
            float(np.sqrt(max(cov[j, j], 0.0)) / scale[k]),
        )
    return {
        "amplitude": amplitude,
        "detected": bool(gain >= limit or max(z.values()) >= z_limit),
        "gain": float(gain),
        "limit": limit,
        "z": z,
        "z_limit": z_limit,
        "redchi": float(redchi),
    }


class _TimeLimit(Exception):
    pass


def _alarm(signum, frame):
    raise _TimeLimit()


def _plain(value):
    """``value`` with read-only mappings made dicts (a curve crosses to a worker by pickle)."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def _pack(curve):
    return dict(curve.columns), _plain(curve.metadata)


def _chunk(items):
    """Analyse ``[(i, (columns, metadata)), ...]`` (in a worker): numbers only."""
    from ..data import ForceCurve

    return [_one(i, ForceCurve(cols, meta)) for i, (cols, meta) in items]


def _one(i, curve):
    """Analyse curve i of the map: numbers only."""
    from . import _afm

    exp, run, limit = (_STATE[k] for k in ("exp", "run", "limit"))
    out = {"i": i, "fits": {}, "contact": (math.nan, math.nan), "status": {}, "message": ""}
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        records = _afm.analyse_curves(
            exp, run, [curve], lambda line: None, screen=lambda m, p: screen(exp, run, m, p[0])
        )
    except _TimeLimit:
        out["message"] = f"exceeded the time limit of {limit:g} s"
        out["timeout"] = True
        return out
    except Exception as exc:  # noqa: BLE001 - one bad curve must not stop the map
        out["message"] = f"{type(exc).__name__}: {exc}"
        out["error"] = True
        return out
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    for rec in records:
        if rec.name.startswith("preprocess-"):
            if rec.status != "success":
                out["preprocess_failed"] = rec.message
                continue
            used = rec.settings.get("contact_method_used")
            est = rec.parameters.get(f"contact_{used}") if used else None
            if est is not None:
                out["contact"] = (est.value, math.nan if est.stderr is None else est.stderr)
        elif rec.name.startswith("fit-"):
            model = rec.name[4:]
            out["fits"][model] = {  # the fitted and derived values (held ones are settings)
                n: (
                    p.value,
                    math.nan if p.stderr is None else p.stderr,
                    p.unit,
                    getattr(p, "role", None),
                )
                for n, p in rec.parameters.items()
                if getattr(p, "role", None) != "fixed"
            }
            out["status"][model] = rec.status
            mc = rec.settings.get("model_choice")
            if isinstance(mc, Mapping) and mc.get("by") == "default":
                out.setdefault("choice", {})[model] = str(mc.get("reason", ""))
            if i in _STATE.get("examples", ()) and "model_force" in rec.arrays:
                out.setdefault("examples", {})[model] = {
                    k: np.asarray(rec.arrays[k].values, float)
                    for k in ("separation", "force", "model_force")
                    if k in rec.arrays
                }
            if rec.message and rec.status not in ("success", "ok"):
                out["message"] = out.get("preprocess_failed") or rec.message
    return out


_GRID_KEYS = ("grid_index_x", "grid_index_y", "position_x", "position_y")
_SHAPE_KEYS = ("grid_shape_x", "grid_shape_y", "grid_size_x", "grid_size_y")


def _grid(places, first):
    """Grid geometry from each curve's ``places`` entry (its grid keys) and the first
    curve's metadata ``first`` (shape and size)."""
    gx = np.array([int(m.get("grid_index_x", i)) for i, m in enumerate(places)])
    gy = np.array([int(m.get("grid_index_y", 0)) for m in places])
    nx = int(first.get("grid_shape_x", gx.max() + 1))
    ny = int(first.get("grid_shape_y", gy.max() + 1))
    nx, ny = max(nx, gx.max() + 1), max(ny, gy.max() + 1)
    sx, sy = first.get("grid_size_x"), first.get("grid_size_y")
    x = np.full((ny, nx), np.nan)
    y = np.full((ny, nx), np.nan)
    for i, m in enumerate(places):
        px, py = m.get("position_x"), m.get("position_y")
        x[gy[i], gx[i]] = px if px is not None else ((gx[i] + 0.5) * sx / nx if sx else gx[i])
        y[gy[i], gx[i]] = py if py is not None else ((gy[i] + 0.5) * sy / ny if sy else gy[i])
    return gx, gy, nx, ny, sx, sy, x, y


def _clock(seconds: float) -> str:
    """``seconds`` as ``1 h 02 min``, ``3 min 05 s`` or ``12 s``."""
    s = int(round(max(seconds, 0.0)))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


def _examples(n_hint) -> tuple[int, ...]:
    """Indices of the curves whose fits are kept as the report's examples: the quartiles
    of the map's order (the first ones when its size is not known)."""
    if not n_hint:
        return tuple(range(N_EXAMPLES))
    if n_hint <= N_EXAMPLES:
        return tuple(range(n_hint))
    return tuple(sorted({int(n_hint * q) for q in (0.25, 0.5, 0.75)}))


def _stream(curves, nproc, chunk, log, n_hint):
    """Per-curve results of ``curves`` (any iterable), consumed in chunks with at most
    ``2 * nproc`` chunks in flight; also each curve's grid keys, the first curve's
    metadata and the most curves held at once."""
    import concurrent.futures as cf
    import multiprocessing as mp

    import time

    results, places, first = [], [], {}
    held = [0, 0]  # now, most
    n_of = f"/{n_hint}" if n_hint else ""
    t0 = time.monotonic()

    def done(outs):
        for res in outs:
            results.append(res)
            k = len(results)
            if k == n_hint or k % max(1, (n_hint or 500) // 50) == 0:
                spent = time.monotonic() - t0
                eta = ""
                if n_hint and k < n_hint:
                    eta = f", ETA {_clock(spent / k * (n_hint - k))}"
                log(f"map {k}{n_of} curves ({_clock(spent)} elapsed{eta})")
        held[0] -= len(outs)

    def take():
        for i, c in enumerate(curves):
            m = c.metadata
            if i == 0:
                first.update({k: m[k] for k in _SHAPE_KEYS if k in m})
            places.append({k: m[k] for k in _GRID_KEYS if k in m})
            held[0] += 1
            held[1] = max(held[1], held[0])
            yield i, c

    if nproc <= 1:
        for i, c in take():
            out = _one(i, c)
            del c
            done([out])
    else:
        # imported once here, not once per worker after the fork
        from ..analysis import contact, decouple, models, stages  # noqa: F401

        ctx = mp.get_context("fork")
        with cf.ProcessPoolExecutor(max_workers=nproc, mp_context=ctx) as pool:
            pending, batch = set(), []
            for i, c in take():
                batch.append((i, _pack(c)))
                del c
                if len(batch) < chunk:
                    continue
                pending.add(pool.submit(_chunk, batch))
                batch = []
                while len(pending) >= 2 * nproc:
                    finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                    for f in finished:
                        done(f.result())
            if batch:
                pending.add(pool.submit(_chunk, batch))
                batch = []
            for f in cf.as_completed(pending):
                done(f.result())
    results.sort(key=lambda r: r["i"])
    if results and (not n_hint or len(results) != n_hint):
        log(f"map {len(results)}/{len(results)} curves")
    return results, places, first, held[1]


def analyse_map(exp, run, curves, models, log, *, n_curves=None) -> list[AnalysisRecord]:
    """The ``map-<model>`` records of a map run (see the module docstring).

    ``curves``: a list or any iterable of the map's curves (consumed once, in chunks);
    ``n_curves``: their number for the progress lines when ``curves`` has no length.
    """
    cfg = run.analysis
    limit = float(cfg.get("map_time_limit", 30.0))
    if "max_nfev" not in cfg:  # a map fits many curves: cap each fit's evaluations
        import dataclasses
        from types import MappingProxyType

        run = dataclasses.replace(run, analysis=MappingProxyType({**cfg, "max_nfev": 300}))
    nproc = int(cfg.get("map_processes") or min(8, len(os.sched_getaffinity(0)) or 1))
    chunk = max(1, int(cfg.get("map_chunk") or CHUNK))
    n_hint = (
        n_curves if n_curves is not None else (len(curves) if hasattr(curves, "__len__") else None)
    )
    _STATE.update(exp=exp, run=run, limit=limit, examples=_examples(n_hint))
    try:
        results, places, first, most_held = _stream(curves, nproc, chunk, log, n_hint)
    finally:
        _STATE.clear()
    n = len(results)
    if not n:
        raise ConfigError(f"{exp.sidecar}: the map run has no curve")
    gx, gy, nx, ny, sx, sy, x, y = _grid(places, first)
    index = np.full((ny, nx), -1, dtype=float)
    for i in range(n):
        index[gy[i], gx[i]] = i
    records = []
    seen = []
    for res in results:
        seen.extend(m for m in res["status"] if m not in seen)
    if not cfg.get("models"):
        # the default: each curve got the force model or, on a compliant sample, the
        # indentation model; a map record for each model some curve got
        models = [m for m in seen if m not in models] + [m for m in models if m in seen] or list(
            models
        )
    for model in models:
        arrays = {"x": (x, "m"), "y": (y, "m"), "index": (index, "")}
        examples = [
            (res["i"], res["examples"][model])
            for res in results
            if model in res.get("examples", {})
        ]
        for j, (i, ex) in enumerate(examples):
            for k, v in ex.items():
                arrays[f"example_{j}_{k}"] = (v, "m" if k == "separation" else "N")
        chosen = [res["choice"][model] for res in results if model in res.get("choice", {})]
        choice = (
            {"by": "default", "curves": len(chosen), "reason": f"e.g. curve: {chosen[0]}"}
            if chosen
            else {}
        )
        contact = np.full((ny, nx), np.nan)
        contact_err = np.full((ny, nx), np.nan)
        status = np.full((ny, nx), float(STATUS_CODES.index("not_fitted")))
        params, counts, messages = {}, Counter(), {}
        for res in results:
            i = res["i"]
            contact[gy[i], gx[i]], contact_err[gy[i], gx[i]] = res["contact"]
            if res.get("timeout"):
                st = "time_limit"
            elif res.get("error"):
                st = "failed"
            elif "preprocess_failed" in res and not res["fits"].get(model):
                st = "preprocessing_failed"
            else:
                st = res["status"].get(model, "failed")
                st = "ok" if st == "success" else st
            if st not in STATUS_CODES:
                st = "failed"
            counts[st] += 1
            if res["message"] and st not in ("ok", "at_physical_bound"):
                messages.setdefault(st, f"curve {i}: {res['message']}")
            status[gy[i], gx[i]] = STATUS_CODES.index(st)
            for name, (v, e, unit, role) in res["fits"].get(model, {}).items():
                if name not in params:
                    params[name] = (
                        np.full((ny, nx), np.nan),
                        np.full((ny, nx), np.nan),
                        unit,
                        role,
                    )
                params[name][0][gy[i], gx[i]] = v
                params[name][1][gy[i], gx[i]] = e
        arrays.update(
            {
                "contact": (contact, "m"),
                "contact_stderr": (contact_err, "m"),
                "status": (status, ""),
            }
        )
        free = []
        for name, (v, e, unit, role) in params.items():
            arrays[name] = (v, unit)
            arrays[f"{name}_stderr"] = (e, unit)
            if np.any(np.isfinite(e)):
                free.append(name)
        ok = counts["ok"] + counts["at_physical_bound"]
        stats = {
            "grid_shape_x": nx,
            "grid_shape_y": ny,
            "n_curves": n,
            "max_curves_held": most_held,
            **{f"count_{k}": int(v) for k, v in counts.items()},
        }
        if sx:
            stats["grid_size_x"] = float(sx)
        if sy:
            stats["grid_size_y"] = float(sy)
        message = f"{ok} of {n} curves fitted"
        if messages:
            message += "; " + "; ".join(f"{k}: {v}" for k, v in messages.items())
        records.append(
            AnalysisRecord(
                f"map-{model}",
                arrays=arrays,
                statistics=stats,
                settings={
                    "model": model,
                    **({"model_choice": choice} if choice else {}),
                    "examples": [int(i) for i, _ in examples],
                    "status_codes": list(STATUS_CODES),
                    "free": free,
                    "time_limit": limit,
                    "processes": nproc,
                    "chunk": chunk,
                },
                status="success" if ok else "failed",
                message=message,
                measurements=tuple(range(n)),
            )
        )
        log(f"map {model}: {message}")
    return records
