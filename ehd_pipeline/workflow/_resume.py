"""Resuming a killed workflow with a plain ``snakemake -j 2`` (private).

A Snakemake process killed outright (SIGKILL, out-of-memory killer, power
loss) cannot release its lock (``.snakemake/locks/``): the next invocation
would refuse ("Directory cannot be locked") until ``--unlock``.
:func:`clear_stale_lock`, called by the Snakefile while it is parsed (before
Snakemake takes its lock), records the running Snakemake's host and process
id in ``.snakemake/ehd-workflow.pid`` and removes the locks when the process
recorded there is gone. A live process (another run) is never touched, nor
a record written on another host. The jobs the killed run left incomplete
are redone because the workflow's default profile
(``profiles/default/config.yaml``) sets ``rerun-incomplete``.
"""

from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path

__all__ = ["clear_stale_lock"]

RECORD = "ehd-workflow.pid"


def _is_snakemake(pid: int) -> bool:
    """True when ``pid`` is alive and (where /proc tells) a Snakemake process."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    cmdline = Path(f"/proc/{pid}/cmdline")
    try:
        return b"snakemake" in cmdline.read_bytes()
    except OSError:
        return True  # cannot tell: assume it is


def clear_stale_lock(state_dir=".snakemake") -> str | None:
    """Remove the lock of a killed Snakemake run; record this run. Returns what was done.

    Parameters
    ----------
    state_dir : path-like
        Snakemake's state folder in the working directory.

    Returns
    -------
    str or None
        A message when a stale lock was removed, else None.
    """
    state = Path(state_dir)
    record = state / RECORD
    host, me = socket.gethostname(), os.getpid()
    message = None
    try:
        old_host, old_pid = record.read_text().split()
        old_pid = int(old_pid)
    except (OSError, ValueError):
        old_host, old_pid = None, None
    if old_pid is not None and old_pid != me:
        if old_host != host or _is_snakemake(old_pid):
            return None  # another run (here or elsewhere): Snakemake reports its lock
        locks = state / "locks"
        if locks.is_dir() and any(locks.iterdir()):
            shutil.rmtree(locks, ignore_errors=True)
            message = (
                f"the previous run (process {old_pid}) was killed; removed its stale lock {locks}"
            )
    state.mkdir(parents=True, exist_ok=True)
    tmp = record.with_name(f"{RECORD}.{me}")
    tmp.write_text(f"{host} {me}\n")
    os.replace(tmp, record)
    return message
