"""One run at a time per output folder: an operating-system lock on ``<folder>/.ehagym.lock``.

:func:`folder_lock` holds the lock of a folder while a run writes into it. The lock is the
operating system's (``fcntl.flock`` on POSIX, ``msvcrt.locking`` on Windows, through
:mod:`filelock`): it belongs to the holding process and is released when that process ends, however
it ends, so a killed run never leaves its folder locked. A second run on a busy folder is refused
at once with :class:`FolderBusyError`, which names the holder: the holder writes its pid, command
and start time into ``<folder>/.ehagym.lock.holder`` and removes it when it lets go. Within one
process the lock is re-entrant (``ehagym evaluate`` holds its ``--out`` folder around
:func:`~ehagym.evaluation.runner.evaluate`, which holds it too). The lock file itself stays in the
folder; it is not a result.

>>> import tempfile
>>> from pathlib import Path
>>> folder = Path(tempfile.mkdtemp())
>>> with folder_lock(folder, "ehagym evaluate"):
...     (folder / LOCK_HOLDER).is_file()
True
>>> (folder / LOCK_HOLDER).exists()
False
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import filelock

__all__ = ["LOCK_FILE", "LOCK_HOLDER", "FolderBusyError", "folder_lock", "locks_folder"]

#: The lock file inside a locked folder.
LOCK_FILE = ".ehagym.lock"
#: Who holds the lock (JSON: pid, host, command, since), written by the holder.
LOCK_HOLDER = ".ehagym.lock.holder"

F = TypeVar("F", bound=Callable[..., Any])


class FolderBusyError(RuntimeError):
    """Another run holds the folder's lock (the message names it)."""


def _holder(folder: Path) -> str:
    try:
        d = json.loads((folder / LOCK_HOLDER).read_text(encoding="utf-8"))
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(d["since"])))
        return f"pid {d['pid']} on {d['host']} ({d['what']}: {d['command']}), since {since}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (it has not written its name yet)"


@contextlib.contextmanager
def folder_lock(path: str | os.PathLike[str], what: str) -> Iterator[Path]:
    """Hold the lock of the folder ``path`` (created if needed) for the ``with`` block.

    Parameters
    ----------
    path : path
        The output folder.
    what : str
        What holds it (``"ehagym evaluate"``), for the error a second run gets.

    Yields
    ------
    Path
        The folder.

    Raises
    ------
    ValueError
        If ``path`` is a file.
    FolderBusyError
        If another process holds the folder's lock.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"output folder {str(folder)!r} is a file; give a folder")
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(folder / LOCK_FILE, timeout=0, is_singleton=True, thread_local=False)
    try:
        lock.acquire()
    except filelock.Timeout:
        raise FolderBusyError(f"output folder {str(folder)!r} is in use by {_holder(folder)}; one run at a "
                              "time per folder: wait for it to end or choose another folder") from None
    outer = lock.lock_counter == 1
    try:
        if outer:
            (folder / LOCK_HOLDER).write_text(json.dumps({
                "pid": os.getpid(), "host": socket.gethostname(), "what": what,
                "command": " ".join(sys.argv), "since": time.time()}), encoding="utf-8")
        yield folder
    finally:
        if outer:
            (folder / LOCK_HOLDER).unlink(missing_ok=True)
            if created and {p.name for p in folder.iterdir()} <= {LOCK_FILE}:
                # a run that wrote nothing leaves no folder behind (removed while still locked)
                (folder / LOCK_FILE).unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    folder.rmdir()
        lock.release()


def locks_folder(arg: str, what: str) -> Callable[[F], F]:
    """Decorate a function so that it holds :func:`folder_lock` on its argument ``arg`` when it is given.

    A call with ``arg`` ``None`` (or not passed) takes no lock.
    """

    def decorate(fn: F) -> F:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def locked(*args: Any, **kwargs: Any) -> Any:
            folder = sig.bind_partial(*args, **kwargs).arguments.get(arg)
            if folder is None:
                return fn(*args, **kwargs)
            with folder_lock(folder, what):
                return fn(*args, **kwargs)

        return locked  # type: ignore[return-value]

    return decorate
