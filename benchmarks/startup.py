"""Start-up cost of the ``ehd`` tool and of ``import ehd_pipeline`` (writes reports/startup.md).

Each command runs as a fresh process ``--repeat`` times, round-robin (one of
each per repetition, so that a change of machine load hits all alike); the
report gives the median and minimum of the process CPU time (user + system:
robust on a shared machine, time spent waiting for a core is not counted) and
the median wall time, next to a bare ``python -c pass`` (the interpreter's own
start-up on this machine).
Targets: ``ehd --help`` and ``ehd COMMAND --help`` <= 0.5 s. The counter-style
check that the parser build imports none of numpy, scipy, h5py, lmfit,
matplotlib, pandas is ``tests/test_cli.py``.

Run: ``python benchmarks/startup.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _provenance import ROOT, save_report

REPORT = ROOT / "reports" / "startup.md"

#: label -> Python code run with ``python -c`` (the ``ehd`` entry point is ``ehd_pipeline.cli:main``)
COMMANDS = {
    "python -c pass": "pass",
    "import ehd_pipeline": "import ehd_pipeline",
    "ehd --help": "import sys; from ehd_pipeline.cli import main; sys.exit(main(['--help']))",
    "ehd fit --help": "import sys; from ehd_pipeline.cli import main; "
    "sys.exit(main(['fit', '--help']))",
    "ehd run --help": "import sys; from ehd_pipeline.cli import main; "
    "sys.exit(main(['run', '--help']))",
    "ehd info --help": "import sys; from ehd_pipeline.cli import main; "
    "sys.exit(main(['info', '--help']))",
}
TARGET = {label: 0.5 for label in COMMANDS if label.startswith("ehd ")}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def measure(repeat: int) -> dict[str, dict[str, list[float]]]:
    """label -> {"cpu": [s, ...], "wall": [s, ...]}."""
    times = {label: {"cpu": [], "wall": []} for label in COMMANDS}
    for i in range(repeat + 1):
        for label, code in COMMANDS.items():
            c0, t0 = _children_cpu(), time.perf_counter()
            subprocess.run(
                [sys.executable, "-c", code], cwd=ROOT, check=True, stdout=subprocess.DEVNULL
            )
            wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
            if i:  # the first round warms the file cache
                times[label]["cpu"].append(cpu)
                times[label]["wall"].append(wall)
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10, help="runs of each command (default 10)")
    args = ap.parse_args(argv)
    times = measure(args.repeat)
    lines = [
        "# Start-up cost of `ehd` and `import ehd_pipeline`",
        "",
        f"{args.repeat} fresh processes per command, round-robin after one warm-up round; "
        "CPU time = user + system of the process.",
        "",
        "| command | CPU median [s] | CPU min [s] | wall median [s] | target |",
        "|---|---:|---:|---:|---|",
    ]
    for label, t in times.items():
        target = f"<= {TARGET[label]:g} s" if label in TARGET else ""
        lines.append(
            f"| `{label}` | {statistics.median(t['cpu']):.3f} | {min(t['cpu']):.3f} | "
            f"{statistics.median(t['wall']):.3f} | {target} |"
        )
    path = save_report(REPORT, lines)
    print(Path(path).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
