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

Memory: the loader returns the file's curves at once (the formats read here
have no per-curve access), so a map is held in memory while it is fitted;
the workers share it copy-on-write (fork) and return only numbers.
"""

from __future__ import annotations

import math
import os
import signal
from collections import Counter

import numpy as np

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
)

_STATE = {}


def is_map(curves, cfg) -> bool:
    """Whether a run is fitted as a map (see the module docstring)."""
    flag = cfg.get("map", "auto")
    if flag is True or flag is False:
        return flag
    return len(curves) > 1 and all(
        "grid_index_x" in c.metadata and "grid_index_y" in c.metadata for c in curves
    )


class _TimeLimit(Exception):
    pass


def _alarm(signum, frame):
    raise _TimeLimit()


def _one(i):
    """Analyse curve i of the map (in a worker): numbers only."""
    from . import _afm

    exp, run, curves, limit = (_STATE[k] for k in ("exp", "run", "curves", "limit"))
    out = {"i": i, "fits": {}, "contact": (math.nan, math.nan), "status": {}, "message": ""}
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        records = _afm.analyse_curves(exp, run, [curves[i]], lambda line: None)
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
            out["fits"][model] = {
                n: (
                    p.value,
                    math.nan if p.stderr is None else p.stderr,
                    p.unit,
                    getattr(p, "role", None),
                )
                for n, p in rec.parameters.items()
            }
            out["status"][model] = rec.status
            if rec.message and rec.status not in ("success", "ok"):
                out["message"] = rec.message
    return out


def _grid(curves):
    gx = np.array([int(c.metadata.get("grid_index_x", i)) for i, c in enumerate(curves)])
    gy = np.array([int(c.metadata.get("grid_index_y", 0)) for c in curves])
    m0 = curves[0].metadata
    nx = int(m0.get("grid_shape_x", gx.max() + 1))
    ny = int(m0.get("grid_shape_y", gy.max() + 1))
    nx, ny = max(nx, gx.max() + 1), max(ny, gy.max() + 1)
    sx, sy = m0.get("grid_size_x"), m0.get("grid_size_y")
    x = np.full((ny, nx), np.nan)
    y = np.full((ny, nx), np.nan)
    for i, c in enumerate(curves):
        px, py = c.metadata.get("position_x"), c.metadata.get("position_y")
        x[gy[i], gx[i]] = px if px is not None else ((gx[i] + 0.5) * sx / nx if sx else gx[i])
        y[gy[i], gx[i]] = py if py is not None else ((gy[i] + 0.5) * sy / ny if sy else gy[i])
    return gx, gy, nx, ny, sx, sy, x, y


def analyse_map(exp, run, curves, models, log) -> list[AnalysisRecord]:
    """The ``map-<model>`` records of a map run (see the module docstring)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    cfg = run.analysis
    limit = float(cfg.get("map_time_limit", 30.0))
    if "max_nfev" not in cfg:  # a map fits many curves: cap each fit's evaluations
        import dataclasses
        from types import MappingProxyType

        run = dataclasses.replace(run, analysis=MappingProxyType({**cfg, "max_nfev": 300}))
    n = len(curves)
    nproc = int(cfg.get("map_processes") or min(8, len(os.sched_getaffinity(0)) or 1))
    _STATE.update(exp=exp, run=run, curves=curves, limit=limit)
    results = []
    try:
        if nproc > 1 and n > 1:
            ctx = mp.get_context("fork")
            with cf.ProcessPoolExecutor(max_workers=nproc, mp_context=ctx) as pool:
                for k, res in enumerate(pool.map(_one, range(n), chunksize=4), 1):
                    results.append(res)
                    if k == n or k % max(1, n // 50) == 0:
                        log(f"map {k}/{n} curves")
        else:
            for k in range(n):
                results.append(_one(k))
                log(f"map {k + 1}/{n} curves")
    finally:
        _STATE.clear()
    gx, gy, nx, ny, sx, sy, x, y = _grid(curves)
    index = np.full((ny, nx), -1, dtype=float)
    for i in range(n):
        index[gy[i], gx[i]] = i
    records = []
    for model in models:
        arrays = {"x": (x, "m"), "y": (y, "m"), "index": (index, "")}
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
            elif "preprocess_failed" in res and model not in res["fits"]:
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
                    "status_codes": list(STATUS_CODES),
                    "free": free,
                    "time_limit": limit,
                    "processes": nproc,
                },
                status="success" if ok else "failed",
                message=message,
                measurements=tuple(range(n)),
            )
        )
        log(f"map {model}: {message}")
    return records
