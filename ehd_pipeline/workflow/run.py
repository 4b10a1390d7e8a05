"""One run of an experiment, from its files to a results file.

:func:`run_analysis` is what ``ehd run EXPERIMENT_DIR RUN -o OUT.h5`` and the
Snakefile's ``analyse`` rule call: load the run's files (with the metadata
overrides of ``experiment.yaml``) -> preprocess -> contact point -> fit ->
write one HDF5 results file (schema ``ehd-results/1``, written atomically).

Provenance in the file
----------------------
The root ``configuration`` attribute (canonical JSON, with its SHA-256 in
``configuration_sha256``) holds: the workflow version, the experiment
identifier and its full ``experiment.yaml`` content, the run name and its
resolved analysis block, and every input file (path relative to the
experiment folder, SHA-256, size). Absolute paths are left out, so the same
data and settings give the same configuration hash on any machine. Each raw
measurement keeps its source ``path``, ``sha256``, ``format`` and ``index``;
the package version is a root attribute.

What "unavailable" means
------------------------
An analysis the installed package cannot do (a missing model, a part of
:mod:`ehd_pipeline.analysis` or :mod:`ehd_pipeline.solver` that is absent)
is written as an analysis record with ``status = "unavailable"`` and a
message saying what is missing; nothing is estimated in its place. A fit
that runs but fails (no convergence, parameters at bounds) keeps the fitter's
status. Only unreadable inputs and invalid configuration raise: the run then
fails with the error naming the file and the fix.

Map runs are streamed
---------------------
An AFM run that is a map (:func:`ehd_pipeline.workflow._map.is_map`, decided on
its first two curves) is read twice with :func:`ehd_pipeline.io.iter_curves`,
never held at once: the first pass feeds the per-curve fits in chunks, the
second writes each raw curve into the results file as it is read (a file whose
SHA-256 changed between the passes is an error; nothing is written then).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..data import DynamicResponse, FilmProfiles, ForceCurve, file_sha256
from ..errors import ConfigError, FormatError, MissingMetadataError
from ..io import find_format, iter_curves, load
from ..io.results import AnalysisRecord, read_results, write_results
from .experiment import Experiment, load_experiment

__all__ = ["WORKFLOW_VERSION", "RunOutcome", "load_run", "run_configuration", "run_analysis"]

#: Version of the workflow's configuration layout (stored in every results file).
WORKFLOW_VERSION = 1


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_analysis` wrote.

    Attributes
    ----------
    path : Path
        The results file.
    n_measurements : int
    statuses : dict
        Analysis name -> status.
    configuration_sha256 : str
    seconds : float
        Wall time of the run [s].
    """

    path: Path
    n_measurements: int
    statuses: dict
    configuration_sha256: str
    seconds: float


def _as_experiment(experiment) -> Experiment:
    return experiment if isinstance(experiment, Experiment) else load_experiment(experiment)


def _overrides(exp: Experiment) -> dict:
    meta = exp.metadata_overrides
    if exp.instrument == "afm":
        meta.setdefault("probe_radius", exp.config["probe"]["radius"])
    else:
        meta.setdefault("radius_of_curvature", exp.config["probe"]["radius"])
        fluid = exp.config.get("fluid") or {}
        if "viscosity" in fluid:
            meta.setdefault("viscosity", fluid["viscosity"])
        if "temperature" in fluid:
            meta.setdefault("temperature", fluid["temperature"])
    return meta


def load_run(
    experiment, run: str, log: Callable[[str], None] | None = None, *, traces: dict | None = None
):
    """The measurements of one run, with provenance metadata, and the input list.

    ``traces``: a dict that receives, for each measurement read from a FECO stack,
    its :class:`~ehd_pipeline.feco.FecoResult` (by measurement index), so that the
    analysis reuses the tracing instead of tracing again.

    Returns
    -------
    measurements : list of ForceCurve or FilmProfiles
    inputs : list of dict
        Per file: ``path`` (relative to the experiment folder), ``sha256``,
        ``bytes``, ``format``, ``n_measurements``.

    Raises
    ------
    FormatError, MissingMetadataError
        A file cannot be read (the message names it).
    ConfigError
        The files hold a kind of measurement other than ``instrument`` says.
    """
    exp = _as_experiment(experiment)
    r = exp.run(run)
    overrides = _overrides(exp)
    want = ForceCurve if exp.instrument == "afm" else (FilmProfiles, DynamicResponse)
    measurements, inputs = [], []
    for path in r.files:
        rel = path.relative_to(exp.folder).as_posix()
        if log:
            log(f"loading {rel}")
        traced = None
        try:
            fmt = find_format(path).name
            if fmt == "feco-stack" and traces is not None:
                from ..feco import trace_stack

                traced = trace_stack(path)
                items = traced.film_profiles(**overrides)
            else:
                items = list(load(path, **overrides))
        except MissingMetadataError as exc:
            raise _with_hint(exc, path, exp) from None
        if not items:
            raise FormatError("the file holds no measurement", path)
        sha = file_sha256(path)
        for i, m in enumerate(items):
            if not isinstance(m, want):
                raise ConfigError(
                    f"{path}: holds {type(m).__name__} data but {exp.sidecar} says "
                    f"instrument: {exp.instrument} (set 'instrument' to "
                    f"{'afm' if isinstance(m, ForceCurve) else 'sfa'} or move the file)"
                )
            if isinstance(m, ForceCurve) and m.missing_metadata():
                raise MissingMetadataError(
                    m.missing_metadata(), path, hint=f"add them under 'metadata' in {exp.sidecar}"
                )
            fill = {"path": rel, "sha256": sha, "format": fmt, "index": i}
            if traced is not None:
                traces[len(measurements)] = traced
            measurements.append(m.with_metadata(**fill))
        inputs.append(_input_entry(path, rel, sha, fmt, len(items)))
    return measurements, inputs


def _input_entry(path, rel, sha, fmt, n) -> dict:
    """A run's record of one input file (stored in the results' configuration)."""
    entry = {
        "path": rel,
        "sha256": sha,
        "bytes": path.stat().st_size,
        "format": fmt,
        "n_measurements": n,
    }
    if path.is_symlink() or path.resolve() != path:
        entry["target"] = str(path.resolve())  # where a symlinked file's data live
    return entry


def _with_hint(exc: MissingMetadataError, path, exp) -> MissingMetadataError:
    return MissingMetadataError(
        exc.keys,
        path,
        hint=f"add them under 'metadata' in {exp.sidecar} (SI units, e.g. spring_constant: 0.1)",
    )


def iter_run(exp: Experiment, run: str, inputs: list, *, expect=None, log=None):
    """The force curves of an AFM run one at a time, with provenance, as :func:`load_run`.

    ``inputs`` receives each file's entry (as :func:`load_run`'s) once its last
    curve was yielded; with ``expect`` (the entries of an earlier pass) a file
    whose SHA-256 differs from it is a :class:`FormatError`.
    """
    r = exp.run(run)
    overrides = _overrides(exp)
    for k, path in enumerate(r.files):
        rel = path.relative_to(exp.folder).as_posix()
        if log:
            log(f"reading {rel} (streamed)")
        fmt = find_format(path).name
        sha = file_sha256(path)
        if expect is not None and (k >= len(expect) or expect[k]["sha256"] != sha):
            raise FormatError(
                "the file changed while the run was analysed (its SHA-256 differs "
                "between the analysis and the writing of the results); run again",
                path,
            )
        n = 0
        try:
            for m in iter_curves(path, **overrides):
                if not isinstance(m, ForceCurve):
                    raise ConfigError(
                        f"{path}: holds {type(m).__name__} data but {exp.sidecar} says "
                        "instrument: afm (set 'instrument' to sfa or move the file)"
                    )
                if m.missing_metadata():
                    raise MissingMetadataError(m.missing_metadata(), path)
                yield m.with_metadata(path=rel, sha256=sha, format=fmt, index=n)
                n += 1
        except MissingMetadataError as exc:
            raise _with_hint(exc, path, exp) from None
        if not n:
            raise FormatError("the file holds no measurement", path)
        inputs.append(_input_entry(path, rel, sha, fmt, n))


def _streamed_map(exp, run, log):
    """The analyses and inputs of a map run read as a stream, or None (not a map)."""
    import itertools

    from . import _afm, _map

    if exp.instrument != "afm":
        return None
    cfg = exp.run(run).analysis
    if cfg.get("map", "auto") is False:
        return None
    inputs: list = []
    stream = iter_run(exp, run, inputs, log=log)
    head = list(itertools.islice(stream, 2))
    if not _map.is_map(head, cfg):
        stream.close()
        return None
    # the progress total (with an ETA): the grid's size when the run is one map file
    # (an extracted map holds fewer curves: the last line then says how many there were)
    md0 = head[0].metadata
    n_hint = None
    if len(exp.run(run).files) == 1 and "grid_shape_x" in md0 and "grid_shape_y" in md0:
        n_hint = int(md0["grid_shape_x"]) * int(md0["grid_shape_y"])
    records = _map.analyse_map(
        exp,
        exp.run(run),
        itertools.chain(head, stream),
        _afm.models_of(cfg),
        log,
        n_curves=n_hint,
    )
    return records, inputs


def run_configuration(experiment, run: str, inputs) -> dict:
    """The configuration stored (and hashed) with a run's results."""
    exp = _as_experiment(experiment)
    r = exp.run(run)
    return {
        "workflow_version": WORKFLOW_VERSION,
        "experiment": exp.ident,
        "experiment_yaml": dict(exp.config),
        "run": run,
        "analysis": dict(r.analysis),
        "inputs": list(inputs),
    }


def _analyse(exp: Experiment, run: str, measurements, log, traces=None) -> list[AnalysisRecord]:
    if exp.instrument == "afm":
        from . import _afm

        return _afm.analyse(exp, exp.run(run), measurements, log)
    dynamic = [isinstance(m, DynamicResponse) for m in measurements]
    if any(dynamic):
        if not all(dynamic):
            raise ConfigError(
                f"{exp.sidecar}: run {run!r} mixes film profiles and dynamic "
                "responses; put them in separate runs"
            )
        from . import _dynamic

        return _dynamic.analyse(exp, exp.run(run), measurements, log)
    from . import _sfa

    return _sfa.analyse(exp, exp.run(run), measurements, log, traces=traces)


def run_analysis(
    experiment,
    run: str,
    output,
    *,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
) -> RunOutcome:
    """Analyse one run and write its results file.

    Parameters
    ----------
    experiment : Experiment or str or Path
        The experiment (or its folder).
    run : str
        A run name of ``experiment.yaml``'s ``runs``.
    output : str or Path
        The ``.h5`` results file to write (atomically).
    overwrite : bool
        Replace an existing output.
    log : callable(str), optional
        Receives one line per step (loading, preprocessing, fitting, writing).

    Returns
    -------
    RunOutcome

    Raises
    ------
    ConfigError, FormatError, MissingMetadataError, ResultsFileError
        Invalid configuration, an unreadable input, or an existing output
        without ``overwrite``; nothing is written then.
    """
    t0 = time.perf_counter()
    exp = _as_experiment(experiment)
    log = log or (lambda line: None)
    output = Path(output)
    if output.exists() and not overwrite:
        from ..errors import ResultsFileError

        raise ResultsFileError(
            "the output file exists already; pass overwrite=True "
            "(command line: --force) to replace it",
            output,
        )
    from ._afm import validate_run

    validate_run(exp, exp.run(run))  # every setting checked before a file is read
    streamed = _streamed_map(exp, run, log)
    if streamed is not None:  # a map: read again while writing, never held at once
        analyses, inputs = streamed
        n_measurements = sum(e["n_measurements"] for e in inputs)
        log(f"{n_measurements} curves of a map from {len(inputs)} file(s)")
        measurements = iter_run(exp, run, [], expect=inputs)
    else:
        traces: dict = {}
        measurements, inputs = load_run(exp, run, log, traces=traces)
        n_measurements = len(measurements)
        log(f"{n_measurements} measurement(s) from {len(inputs)} file(s)")
        analyses = _analyse(exp, run, measurements, log, traces)
        traces.clear()  # the traced stacks are not kept beyond the run
    configuration = run_configuration(exp, run, inputs)
    log(f"writing {output}")
    write_results(
        output,
        measurements=measurements,
        analyses=analyses,
        configuration=configuration,
        overwrite=overwrite,
    )
    res = read_results(output)
    statuses = {name: rec.status for name, rec in res.analyses.items()}
    for name, rec in res.analyses.items():
        log(f"analysis {name}: {rec.status}" + (f" ({rec.message})" if rec.message else ""))
    return RunOutcome(
        path=output,
        n_measurements=n_measurements,
        statuses=statuses,
        configuration_sha256=res.configuration_sha256,
        seconds=time.perf_counter() - t0,
    )
