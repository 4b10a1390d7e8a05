"""Atomic file output, shared by every writer of the package.

A writer fills a temporary file in the target's own folder; only when it is
complete (and flushed to disk) is it moved into place with :func:`os.replace`,
so an interrupted run never leaves a half-written file where a good one was,
and a reader never sees a partial file. On any exception (including
KeyboardInterrupt) the temporary file is removed and the old file is left
untouched. A write killed outright (SIGKILL) cannot clean up: its temporary
file (named after the host and the writer's process id) is removed by the
next write of the same file (:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import glob
import os
import socket
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ResultsFileError

__all__ = ["atomic_path", "remove_stale_temporaries"]

_HOST = socket.gethostname().replace("/", "_") or "host"
#: Age [s] after which a temporary file whose writer cannot be checked is stale.
STALE_AFTER_S = 24 * 3600.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporary files of killed writes of ``path``; return them.

    A write killed by SIGKILL (or a power loss) leaves its hidden
    ``.<name>.<host>.<pid>.<hex>.tmp`` behind. One is stale when its writer
    ran on this host and is no longer alive, or when it is older than
    :data:`STALE_AFTER_S` (written on another host, or in the format of
    earlier versions, ``.<name>.<hex>.tmp``).
    """
    path = Path(path)
    removed = []
    now = time.time()
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        middle = tmp.name[len(path.name) + 2 : -len(".tmp")]
        host, _, rest = middle.rpartition(".")[0].rpartition(".")
        pid = rest if host else ""
        try:
            if host == _HOST and pid.isdigit():
                stale = not _alive(int(pid)) and int(pid) != os.getpid()
            else:
                stale = now - tmp.stat().st_mtime > STALE_AFTER_S
            if stale:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            continue
    return removed


@contextmanager
def atomic_path(
    path,
    *,
    overwrite: bool = False,
    hint: str = "pass overwrite=True (command line: --force) to replace it",
) -> Iterator[Path]:
    """Context manager yielding a temporary path that becomes ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The final output file. Its parent folder is created if needed.
    overwrite : bool
        Replace an existing ``path``; without it an existing file is an error
        (checked before and again after writing, in case it appeared meanwhile).
    hint : str
        How the user overwrites, appended to the error message.

    Raises
    ------
    ResultsFileError
        ``path`` exists and ``overwrite`` is false, or is not a regular file.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise ResultsFileError(f"the output file exists already; {hint}", path)
    if path.exists() and not path.is_file():
        raise ResultsFileError("the output path exists and is not a regular file", path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.{_HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # make the bytes durable before the rename
            os.fsync(fh.fileno())
        if path.exists() and not overwrite:
            raise ResultsFileError(f"the output file appeared while writing; {hint}", path)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
