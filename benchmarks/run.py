"""Regenerate the reports in ``reports/``: every benchmark of this folder, or some of them.

Run from anywhere::

    python benchmarks/run.py                     # every benchmark, one after the other
    python benchmarks/run.py --only startup      # one (repeatable: --only a --only b)
    python benchmarks/run.py --only startup -- --repeat 3   # arguments after -- go to it
    python benchmarks/run.py --list              # the benchmarks and what each writes

A benchmark is every ``benchmarks/<name>.py`` except this runner and the
private ``_*.py`` helpers; each writes its report(s) in ``reports/`` through
``_provenance.save_report``, which records the commit, the command and the
machine under the report's title. Each runs as its own process with the
repository on ``PYTHONPATH``, so the working tree's code is what is measured,
installed or not. Several take minutes (``solver_accuracy`` and ``stability``
tens of minutes on 2 cores); the machine should be otherwise idle for speed
figures. The exit status is 1 when any benchmark failed (the others still run).
"""

from __future__ import annotations

import argparse
import ast
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def benchmarks() -> dict[str, Path]:
    """name -> script, sorted by name."""
    return {
        p.stem: p
        for p in sorted(HERE.glob("*.py"))
        if not p.name.startswith("_") and p.name != Path(__file__).name
    }


def summary(script: Path) -> str:
    """The first line of a script's docstring (read without importing it)."""
    doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def command(script: Path, extra: list[str]) -> list[str]:
    return [sys.executable, str(script.relative_to(ROOT)), *extra]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    known = benchmarks()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        choices=sorted(known),
        help="run only this benchmark (repeatable); default: all",
    )
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = ap.parse_args(argv)
    if args.list:
        for name, script in known.items():
            print(f"{name:18s} {summary(script)}")
        return 0
    names = args.only or list(known)
    if extra and len(names) != 1:
        ap.error("arguments after -- need exactly one --only NAME")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    failed = []
    for name in names:
        cmd = command(known[name], extra)
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        if args.dry_run:
            continue
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, cwd=ROOT, env=env).returncode
        print(
            f"== {name}: {'ok' if rc == 0 else f'FAILED (exit status {rc})'} after "
            f"{time.perf_counter() - t0:.1f} s",
            flush=True,
        )
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
