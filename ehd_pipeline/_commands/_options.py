"""Options and helpers shared by several subcommands (metadata overrides, reading inputs)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from ..errors import MissingMetadataError
from ..io import load

#: Metadata keys that have a command-line option: key -> (flag, metavar, unit).
METADATA_FLAGS = {
    "spring_constant": ("--spring-constant", "K", "N/m"),
    "sensitivity": ("--sensitivity", "S", "m/V"),
}


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _key_value(text: str) -> tuple[str, Any]:
    from ..data import METADATA

    key, sep, value = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key or not value.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    if key not in METADATA:
        raise argparse.ArgumentTypeError(
            f"unknown metadata key {key!r}; known keys: {', '.join(METADATA)}"
        )
    q = METADATA[key]
    if q.dtype is float:
        number = _positive_float(value) if key in METADATA_FLAGS else _finite_float(value)
        return key, number
    if q.dtype is int:
        try:
            return key, int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{key} must be an integer, got {value!r}") from None
    return key, value.strip()


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def add_metadata_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--spring-constant K`` [N/m], ``--sensitivity S`` [m/V] and ``--meta KEY=VALUE``."""
    parser.add_argument(
        "--spring-constant",
        type=_positive_float,
        metavar="K",
        help="cantilever spring constant [N/m]; replaces or supplies the file's",
    )
    parser.add_argument(
        "--sensitivity",
        type=_positive_float,
        metavar="S",
        help="deflection sensitivity [m/V] (e.g. 2.739e-8 for 27.39 nm/V); "
        "replaces or supplies the file's",
    )
    parser.add_argument(
        "--meta",
        type=_key_value,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other metadata key of ehd_pipeline.data.METADATA, in SI "
        "units (e.g. --meta rate=2000 for 2 kHz); repeatable",
    )


def metadata_overrides(args) -> dict:
    """The metadata overrides given on the command line, in SI units."""
    out = dict(getattr(args, "meta", None) or [])
    for key in METADATA_FLAGS:
        value = getattr(args, key, None)
        if value is not None:
            out[key] = value
    return out


def cli_hint(keys) -> str:
    """How to supply missing metadata keys on the command line."""
    from ..data import METADATA

    flags = [
        f"{METADATA_FLAGS[k][0]} {METADATA_FLAGS[k][1]} [{METADATA_FLAGS[k][2]}]"
        for k in keys
        if k in METADATA_FLAGS
    ]
    for k in keys:
        if k not in METADATA_FLAGS:
            unit = METADATA[k].unit if k in METADATA else ""
            flags.append(f"--meta {k}=VALUE" + (f" [{unit}]" if unit else ""))
    return "give " + " and ".join(flags) + " on the command line" if flags else ""


def read_measurements(path, overrides: dict) -> list:
    """All measurements of an instrument file or of an ehd results file.

    Missing metadata raise :class:`MissingMetadataError` whose message names
    the command-line options that supply it.
    """
    from ..io.results import is_results_file, read_results

    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5") and is_results_file(path):
        items = list(read_results(path).measurements)
        if overrides:
            items = [m.with_metadata(**overrides) for m in items]
        return items
    try:
        return list(load(path, **overrides))
    except MissingMetadataError as exc:
        raise MissingMetadataError(exc.keys, exc.path or path, hint=cli_hint(exc.keys)) from None


def required_missing(measurement) -> tuple[str, ...]:
    """The metadata a measurement still needs before it can be analysed."""
    from ..data import ForceCurve

    if isinstance(measurement, ForceCurve):
        return measurement.missing_metadata()
    return ()


def refuse_existing(paths, force: bool) -> None:
    """Raise before any work when an output exists and ``--force`` was not given.

    Raises
    ------
    ResultsFileError
        Names the first existing output and the ``--force`` flag.
    """
    from ..errors import ResultsFileError

    for p in paths:
        if p and Path(p).exists() and not force:
            raise ResultsFileError("the output file exists already; give --force to replace it", p)
