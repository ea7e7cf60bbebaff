"""File helpers: atomic writes so that an interrupted job never leaves half a file, and the
check that a name read from data can name a file (:func:`check_name`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _default_mode() -> int:
    """The permissions an ordinary ``open(..., "w")`` would give a new file (0666 less the umask);
    ``mkstemp`` makes its files 0600, which would leave outputs unreadable to other users."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (atomic on POSIX)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_save(path: str | Path, write_fn) -> Path:
    """Call ``write_fn(tmp_path)`` to write a file, then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp", dir=path.parent)
    os.close(fd)
    try:
        write_fn(tmp)
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def check_name(name, what: str = "name", path: str | Path | None = None, line: int | None = None) -> str:
    """Return ``name`` if it can name a file inside a folder: one path component, so that
    ``folder / f"{name}.txt"`` stays inside ``folder``. Refused (:class:`PstrackError` naming
    ``path`` and ``line``, where the name was read): a non-string, an empty name, ``.`` or
    ``..``, a name holding ``/`` or ``\\``, an absolute path, a NUL or other control character,
    or a name with leading or trailing blanks."""
    from pstrack.errors import PstrackError

    shown = repr(name)
    if not isinstance(name, str):
        raise PstrackError(f"{what} {shown} is not a string", path, line)
    reason = None
    if not name:
        reason = "is empty"
    elif name in (".", ".."):
        reason = "is a relative path"
    elif "/" in name or "\\" in name or os.sep in name or (os.altsep and os.altsep in name):
        reason = "holds a path separator"
    elif any(ord(c) < 32 or ord(c) == 127 for c in name):
        reason = "holds a control character"
    elif name != name.strip():
        reason = "has leading or trailing blanks"
    elif len(name.encode("utf-8", "surrogateescape")) > 200:
        reason = "is longer than 200 bytes"
    if reason:
        raise PstrackError(f"{what} {shown} {reason}: it must be one file name (no folder, no '..'), "
                           "as it names the files written for it", path, line)
    return name
