"""``ehd convert FILE... -o OUT.h5``: raw data into one HDF5 results file (schema ehd-results/1).

Every measurement of every file goes, in order, under ``/raw/0``,
``/raw/1``, ... of the output (see :mod:`ehd_pipeline.io.results`). Each
keeps its provenance (source path, SHA-256, format, index in its file); the
configuration attribute records the command, the inputs with their SHA-256
and the metadata overrides (``--spring-constant`` [N/m], ``--sensitivity``
[m/V], ``--meta KEY=VALUE`` in SI units; they apply to every file). A force
curve that stores deflection must have a spring constant (from the file or
``--spring-constant``); one that stores force in N (AFM Workshop force exports,
afmformats files) converts without it, as the file holds no deflection to convert
(analyses that need the deflection ask for it then). An existing output is an
error unless ``--force`` is given; the output is written atomically.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import MissingMetadataError, ResultsFileError
from ..io import find_format
from ._options import (
    add_metadata_arguments,
    cli_hint,
    metadata_overrides,
    read_measurements,
    required_missing,
)

HELP = "convert instrument files into one HDF5 results file (raw curves with provenance)"


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="instrument (or results) files")
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT.h5", help="the HDF5 results file to write"
    )
    parser.add_argument("--force", action="store_true", help="replace OUT.h5 if it exists")
    add_metadata_arguments(parser)


def _format_name(path: Path) -> str:
    from ..io.results import is_results_file

    if path.suffix.lower() in (".h5", ".hdf5") and is_results_file(path):
        return "ehd-results"
    return find_format(path).name


def run(args) -> int:
    from ..data import ForceCurve, file_sha256
    from ..io.results import write_results

    overrides = metadata_overrides(args)
    if Path(args.output).exists() and not args.force:  # fail before reading the inputs
        raise ResultsFileError(
            "the output file exists already; give --force to replace it", args.output
        )
    measurements, inputs = [], []
    for name in args.files:
        path = Path(name)
        items = read_measurements(path, overrides)
        sha = file_sha256(path)
        fmt = _format_name(path)
        for i, m in enumerate(items):
            # storing a curve needs what converts its stored columns to SI: a force column
            # is in N already, only a deflection column needs the spring constant
            stores_force = isinstance(m, ForceCurve) and "force" in m.columns
            missing = () if stores_force else required_missing(m)
            if missing:
                raise MissingMetadataError(missing, path, hint=cli_hint(missing))
            fill = {"path": str(path), "sha256": sha, "format": fmt, "index": i}
            fill = {k: v for k, v in fill.items() if k not in m.metadata}
            measurements.append(m.with_metadata(**fill) if fill else m)
        inputs.append(
            {"path": str(path), "sha256": sha, "format": fmt, "n_measurements": len(items)}
        )
    configuration = {"command": "ehd convert", "inputs": inputs, "metadata_overrides": overrides}
    out = write_results(
        args.output, measurements=measurements, configuration=configuration, overwrite=args.force
    )
    print(f"wrote {out}: {len(measurements)} measurement(s) from {len(inputs)} file(s)")
    return 0
