"""``ehd info FILE... [--json]``: what each file holds, and which metadata are missing.

For every file: its format, and for every measurement in it the number of
points (per segment for force curves), the metadata it has and the required
metadata it lacks. Missing metadata do not make ``info`` fail: when a loader
refuses a file for lack of metadata (:class:`MissingMetadataError`), the
file is read once more with placeholder values for exactly those keys, only
to count its curves and points; the placeholders are not reported (the keys
are listed under ``missing`` and their values are ``null``), and neither is
any metadata the loader derived from them (found by loading twice with
different placeholders: e.g. a setpoint in N computed from volts x k).

``--json`` prints one JSON object per file, one per line::

    {"path": ..., "format": ..., "label": ..., "curves": [
        {"index": 0, "kind": "force_curve", "n_points": 4000,
         "segments": {"0": 2000, "1": 2000}, "columns": [...],
         "spring_constant": 0.0434937, "sensitivity": ..., "metadata": {...},
         "missing": [], "warnings": []}, ...]}

``warnings`` (and ``warning:`` lines in the text output) are the curve's
load-time plausibility warnings (see :mod:`ehd_pipeline.io._plausibility`);
they do not change the exit status.

A dynamic response has ``"kind": "dynamic_response"``, ``frequency`` [Hz],
``amplitude`` [m] and ``has_errors``.
Film profiles have ``"kind": "film_profiles"``, ``n_t``, ``n_r`` and
``series`` instead of segments. A file that cannot be read at all (not found, an
unknown format such as a ``PROVENANCE.md`` caught by a folder glob, a corrupt file)
gives ``{"path": ..., "error": "..."}`` (and the message on stderr) and is skipped:
the other files are still described, and when several files were named a last
stderr line lists the skipped ones. The exit status is then 2, otherwise 0.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

from ..errors import EhdError, MissingMetadataError, PlausibilityWarning
from ..io import find_format, load
from ._options import (
    METADATA_FLAGS,
    add_metadata_arguments,
    cli_hint,
    metadata_overrides,
    required_missing,
)

HELP = "describe instrument or results files: format, curves, points, metadata, missing keys"

#: Placeholder values used only to read the structure of a file lacking metadata.
_PLACEHOLDER = {"float": 1.0, "int": 0, "str": "unknown"}


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="instrument or results files")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object per file (one per line)"
    )
    add_metadata_arguments(parser)


def _placeholders(keys, scale: float = 1.0) -> dict:
    from ..data import METADATA

    out = {}
    for k in keys:
        if k in METADATA:
            value = _PLACEHOLDER[METADATA[k].dtype.__name__]
            out[k] = value * scale if isinstance(value, float) else value
    return out


def _placeholder_dependent(first, second) -> frozenset:
    """Metadata keys whose values differ between two placeholder loads (derived from them)."""
    dependent = set()
    for a, b in zip(first, second):
        for key in set(a.metadata) | set(b.metadata):
            if key != "extra" and a.metadata.get(key) != b.metadata.get(key):
                dependent.add(key)
    return frozenset(dependent)


def _describe_measurement(i, m, unset, hidden=frozenset()) -> dict:
    from ..data import ForceCurve
    from ..io._plausibility import findings_of

    meta = {
        k: v for k, v in m.metadata.items() if k != "extra" and k not in unset and k not in hidden
    }
    missing = sorted(set(unset) | set(required_missing(m)))
    entry = {"index": meta.get("index", i)}
    if isinstance(m, ForceCurve):
        entry.update(
            kind="force_curve",
            n_points=len(m),
            segments={str(c): n for c, n in sorted(m.segment_counts.items())},
            columns=list(m.columns),
        )
    elif hasattr(m, "storage"):  # DynamicResponse
        entry.update(
            kind="dynamic_response",
            n_points=int(m.distance.size),
            frequency=m.frequency,
            amplitude=m.amplitude,
            has_errors=m.storage_err is not None,
        )
    else:
        entry.update(
            kind="film_profiles",
            n_points=int(m.h.size),
            n_t=int(m.t.size),
            n_r=int(m.r.size),
            series=list(m.series),
            has_h_err=m.h_err is not None,
        )
    for key in METADATA_FLAGS:
        entry[key] = meta.get(key)
    entry["metadata"] = meta
    entry["n_extra"] = len(m.metadata.get("extra", {}))
    entry["missing"] = missing
    # with placeholder calibration the plausibility checks say nothing about the file
    entry["warnings"] = [] if unset else findings_of(m.metadata)
    return entry


def describe(path, overrides=None) -> dict:
    """A JSON-serialisable description of one file (see the module docstring).

    Raises
    ------
    EhdError
        The file cannot be read at all (not found, unknown format, corrupt).
    """
    from ..io.results import is_results_file, read_results

    overrides = dict(overrides or {})
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5") and is_results_file(path):
        res = read_results(path)
        items = [m.with_metadata(**overrides) if overrides else m for m in res.measurements]
        out = {"path": str(path), "format": res.schema, "label": "ehd_pipeline results file"}
        out["curves"] = [_describe_measurement(i, m, ()) for i, m in enumerate(items)]
        out["analyses"] = list(res.analyses)
        return out
    fmt = find_format(path)
    unset: tuple[str, ...] = ()
    hidden: frozenset = frozenset()
    try:
        with warnings.catch_warnings():
            # the plausibility warnings are shown per curve ("warnings"), not on stderr
            warnings.simplefilter("ignore", PlausibilityWarning)
            items = load(path, **overrides)
    except MissingMetadataError as exc:
        unset = tuple(exc.keys)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", PlausibilityWarning)
                items = load(path, **overrides, **_placeholders(unset))
                # metadata the loader derived from the placeholders (e.g. a setpoint in N
                # from volts x k) would be shown wrong: load again with other placeholders
                # and hide whatever changed
                again = load(path, **overrides, **_placeholders(unset, scale=2.0))
            hidden = _placeholder_dependent(items, again)
        except EhdError:
            items = []
    out = {
        "path": str(path),
        "format": fmt.name,
        "label": fmt.label,
        "curves": [_describe_measurement(i, m, unset, hidden) for i, m in enumerate(items)],
    }
    if unset and not items:
        out["missing"] = sorted(unset)
    return out


def _fmt_value(key, value) -> str:
    from ..data import METADATA

    unit = METADATA[key].unit if key in METADATA else ""
    if isinstance(value, float):
        return f"{value:.6g} {unit}".rstrip()
    return f"{value} {unit}".rstrip()


def _print_text(d) -> None:
    from ..data import SEGMENT_CODES

    curves = d["curves"]
    print(f"{d['path']}: {d['format']} ({d['label']}), {len(curves)} measurement(s)")
    if "analyses" in d:
        print(f"  analyses: {', '.join(d['analyses']) or 'none'}")
    for c in curves:
        if c["kind"] == "force_curve":
            segs = ", ".join(
                f"{SEGMENT_CODES.get(int(s), 'segment ' + s)} {n}" for s, n in c["segments"].items()
            )
            print(
                f"  curve {c['index']}: {c['n_points']} points ({segs}); "
                f"columns {', '.join(c['columns'])}"
            )
        elif c["kind"] == "dynamic_response":
            print(
                f"  dynamic response {c['index']}: G', G'' at {c['n_points']} distances, "
                f"{c['frequency']:g} Hz" + ("" if c["has_errors"] else ", no errors")
            )
        else:
            print(
                f"  profiles {c['index']}: {c['n_t']} times x {c['n_r']} positions; "
                f"series {', '.join(c['series']) or 'none'}"
            )
        meta = ", ".join(
            f"{k} {_fmt_value(k, v)}"
            for k, v in c["metadata"].items()
            if k not in ("path", "sha256")
        )
        if meta:
            print(f"    {meta}")
        if c["missing"]:
            print(f"    missing: {', '.join(c['missing'])} ({cli_hint(c['missing'])})")
        for text in c.get("warnings", ()):
            print(f"    warning: {text}")
    if d.get("missing"):
        print(f"  missing: {', '.join(d['missing'])} ({cli_hint(d['missing'])})")


def run(args) -> int:
    overrides = metadata_overrides(args)
    skipped = []
    for path in args.files:
        try:
            d = describe(path, overrides)
        except EhdError as exc:
            if getattr(args, "debug", False):
                raise
            print(f"ehd info: error: {exc}", file=sys.stderr)
            if args.json:
                print(json.dumps({"path": str(path), "error": str(exc)}), flush=True)
            skipped.append(str(path))
            continue
        if args.json:
            print(json.dumps(d), flush=True)
        else:
            _print_text(d)
    if skipped and len(args.files) > 1:
        print(
            f"ehd info: {len(skipped)} of {len(args.files)} files could not be read and were "
            f"skipped (reasons above; exit status 2): {', '.join(skipped)}",
            file=sys.stderr,
        )
    return 2 if skipped else 0
