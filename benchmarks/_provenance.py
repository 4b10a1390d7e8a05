"""The header every benchmark report starts with: what was measured, by which command, where.

Every script in ``benchmarks/`` writes its report through :func:`save_report`
(or :func:`write_report`, the same with the title given apart),
so that each file in ``reports/`` records

* the commit it measured (``git describe``, with ``+dirty`` when the work tree
  had uncommitted changes to tracked files),
* the command that regenerates it (run from the repository root), and
* the machine: CPU model and count, load average at the start, OS, Python,
  numpy and scipy versions, and the UTC date.

Only the standard library is used here (the versions of numpy/scipy are read
from the installed distributions, nothing is imported).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

try:  # taken when the benchmark imports this module, i.e. at its start
    _LOAD_AT_START = os.getloadavg()
except OSError:  # not available on this platform
    _LOAD_AT_START = None


def commit() -> str:
    """``git describe --always --dirty=+dirty`` of the repository, or "unknown" outside git."""
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "describe", "--always", "--dirty=+dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def command(argv: list[str] | None = None) -> str:
    """The command line that ran this benchmark, relative to the repository root."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve() if argv else None
    if script is not None and script.is_file():
        try:
            argv[0] = script.relative_to(ROOT).as_posix()
        except ValueError:
            argv[0] = str(script)
    return shlex.join(["python", *argv])


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine() -> str:
    """One line naming the machine and the software versions."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count()
    load = (
        "load average {:.2f} {:.2f} {:.2f}".format(*_LOAD_AT_START)
        if _LOAD_AT_START
        else "load average unknown"
    )
    return (
        f"{_cpu_model()}, {cores} core(s) available ({load} at start); "
        f"{platform.system()} {platform.release()}; Python {platform.python_version()}, "
        f"numpy {_version('numpy')}, scipy {_version('scipy')}"
    )


def header_lines(argv: list[str] | None = None) -> list[str]:
    """The provenance lines of a Markdown report: commit, command, machine, date."""
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return [
        f"- Commit: `{commit()}`",
        f"- Command: `{command(argv)}` (from the repository root; "
        "`python benchmarks/run.py` regenerates every report)",
        f"- Machine: {machine()}",
        f"- Date: {now}",
        "",
    ]


def save_report(path: Path, lines: list[str], argv: list[str] | None = None) -> Path:
    """Write a Markdown report with the provenance lines under its title; return the path.

    Parameters
    ----------
    path : Path
        The report file (UTF-8, LF line ends, one final newline).
    lines : list of str
        The report; ``lines[0]`` is its ``# title`` line. The lines of
        :func:`header_lines` are inserted after it.
    argv : list of str, optional
        The command line to record (default: ``sys.argv`` of this process).

    Raises
    ------
    ValueError
        ``lines`` does not start with a ``# title`` line.
    """
    if not lines or not lines[0].startswith("# "):
        raise ValueError("a report starts with its '# title' line")
    text = "\n".join([lines[0].rstrip("\n"), "", *header_lines(argv), *lines[1:]])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip("\n") + "\n", encoding="utf-8")
    return path


def write_report(path: Path, title: str, lines: list[str], argv: list[str] | None = None) -> Path:
    """:func:`save_report` for a report given as its title and its body ``lines``."""
    return save_report(path, [f"# {title}", "", *lines], argv)
