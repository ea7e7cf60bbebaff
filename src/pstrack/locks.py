"""One process at a time per output folder.

:func:`folder_lock` holds an exclusive ``flock`` on ``<folder>/.pstrack.lock`` while a
command writes the folder. The operating system drops the lock when its process ends,
however it ends (a ``kill -9`` included), so a killed run never leaves it stuck: the file
may stay, the lock does not.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from pstrack.errors import PstrackError

LOCK_NAME = ".pstrack.lock"


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str = "output folder"):
    """Hold the lock of ``folder`` (created if needed) for the ``with`` block; another
    process holding it raises :class:`PstrackError` naming the folder at once (no wait).
    Re-entrant within one process (a nested lock on the same folder is a no-op)."""
    folder = Path(folder)
    key = str(folder.resolve())
    if key in _HELD:
        yield folder
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise PstrackError(f"cannot use this {what}: {exc.strerror}", folder) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise PstrackError(f"another pstrack process is writing this {what}; wait for it to "
                               "finish (or stop it), or choose another folder", folder) from None
        _HELD.add(key)
        try:
            yield folder
        finally:
            _HELD.discard(key)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


_HELD: set[str] = set()


def same_or_inside(a: str | Path, b: str | Path) -> bool:
    """Whether folder ``a`` is folder ``b`` (after resolving links and ``..``)."""
    return Path(a).resolve() == Path(b).resolve()


def refuse_input_as_output(out: str | Path, inputs: dict[str, str | Path | None], flag: str = "--out") -> None:
    """Raise :class:`PstrackError` when the output folder ``out`` is one of the input
    folders (``{name: path}``; ``None`` entries are skipped)."""
    for name, path in inputs.items():
        if path is not None and str(path) and same_or_inside(out, path):
            raise PstrackError(f"the output folder is the {name} folder; outputs would mix with "
                               f"the inputs: choose another {flag}", out)
