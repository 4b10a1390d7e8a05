"""``ehd run EXPERIMENT_DIR RUN -o OUT.h5``: analyse one run of an experiment folder.

Loads the run's files with the metadata overrides of ``experiment.yaml``,
preprocesses, finds the contact point by each configured method, fits the
configured models and writes one HDF5 results file (atomically) with the
provenance (files, SHA-256, package version, configuration hash). One line
per step goes to standard output; an unreadable file or an invalid
``experiment.yaml`` ends with a one-line error naming the file and the fix
(exit status 2). ``--list`` prints the runs instead. On a terminal the steps
over several curves (preprocessing, EHD fits) show as a progress bar.
"""

from __future__ import annotations

import re
import shutil
import sys

_COUNT = re.compile(r"\b(\d+)/(\d+)\b")


class _Progress:
    """A one-line progress bar on a terminal for steps logged as 'i/n' (curves, fits)."""

    width = 24

    def __init__(self):
        self.open = False

    def show(self, line: str):
        m = _COUNT.search(line)
        if m is None:
            self.close()
            print(line, flush=True)
            return
        i, n = int(m.group(1)), max(int(m.group(2)), 1)
        done = int(self.width * (i - 1) / n)
        text = f"[{'#' * done}{'.' * (self.width - done)}] {line}"
        cols = shutil.get_terminal_size((100, 20)).columns
        sys.stdout.write("\r" + text[: cols - 1].ljust(cols - 1))
        sys.stdout.flush()
        self.open = True

    def close(self):
        if self.open:
            sys.stdout.write("\n")
            self.open = False


HELP = "analyse one run of an experiment folder (experiment.yaml) into an HDF5 results file"


def add_arguments(parser) -> None:
    parser.add_argument(
        "experiment",
        metavar="EXPERIMENT_DIR",
        help="folder holding experiment.yaml and the raw files",
    )
    parser.add_argument(
        "run", metavar="RUN", nargs="?", help="a run name under 'runs' in experiment.yaml"
    )
    parser.add_argument("-o", "--output", metavar="OUT.h5", help="the results file to write")
    parser.add_argument(
        "--root",
        metavar="ROOT",
        help="folder the experiment is named relative to (default: its parent)",
    )
    parser.add_argument("--force", action="store_true", help="replace OUT.h5 if it exists")
    parser.add_argument("--list", action="store_true", help="list the runs and their files")


def run(args) -> int:
    from ..workflow import load_experiment, run_analysis

    exp = load_experiment(args.experiment, root=args.root)
    if args.list or args.run is None:
        for name, r in exp.runs.items():
            files = ", ".join(p.relative_to(exp.folder).as_posix() for p in r.files)
            print(f"{name}: {files}")
        return 0
    if not args.output:
        print("ehd run: error: -o/--output OUT.h5 is required to analyse a run", file=sys.stderr)
        return 2
    exp.run(args.run)  # a wrong run name fails before anything is read

    bar = _Progress() if sys.stdout.isatty() else None

    def log(line):
        if bar is not None:
            bar.show(line)
        else:
            print(f"[{exp.ident}/{args.run}] {line}", flush=True)

    out = run_analysis(exp, args.run, args.output, overwrite=args.force, log=log)
    if bar is not None:
        bar.close()
    log(
        f"done in {out.seconds:.1f} s: {out.path} (configuration sha256 "
        f"{out.configuration_sha256[:12]})"
    )
    return 0
