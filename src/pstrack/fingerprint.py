"""Content fingerprints of what a long step reads, so that a rerun notices a change.

A *record* is a plain dict ``{"settings": {...}, "inputs": {...}}``: ``settings`` the
config values that shape the output, ``inputs`` a short digest (sha256, hex) per input
(a points file's bytes, the list of a sequence's frames with their sizes in bytes, a run's
record). :func:`check_record` compares the record found in an output folder with the one a
rerun would write and, when they differ, raises one :class:`PstrackError` naming what
changed and how to start over (``--overwrite``, or a new folder).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text

_FILE_CACHE: dict[tuple, str] = {}


def digest(obj: Any) -> str:
    """sha256 (hex) of ``obj`` as canonical JSON (sorted keys; paths as strings)."""
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes; ``"missing"`` when there is no such file. Cached
    per (path, size, modification time) within the process."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return "missing"
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_CACHE:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _FILE_CACHE[key] = h.hexdigest()
    return _FILE_CACHE[key]


def frames_digest(seq) -> str:
    """Digest of a :class:`~pstrack.data.sequence.Sequence`'s frames: image size, frame
    numbers and, per frame, the file name and its size in bytes (a video: its size in bytes
    and frame count). Cheap: no pixel is read."""
    src = seq.source
    files = getattr(src, "files", None)
    if files is not None:
        listing = [[k, Path(f).name, _size(f)] for k, f in files.items()]
    else:
        listing = [str(getattr(src, "path", "")), _size(getattr(src, "path", "")), getattr(src, "count", None)]
    return digest({"size": [seq.width, seq.height], "frames": listing})


def _size(path) -> int:
    try:
        return Path(path).stat().st_size
    except OSError:
        return -1


def changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Words for what differs between two records: ``key: old -> new`` for settings,
    ``input NAME`` for inputs whose digest changed."""
    out = []
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key, "<unset>"), new.get(key, "<unset>")
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += changes(a, b, f"{prefix}{key}.")
        elif prefix.startswith("inputs."):
            out.append(f"the content of {prefix[len('inputs.'):]}{key}")
        else:
            out.append(f"{prefix.removeprefix('settings.')}{key}: {_short(a)} -> {_short(b)}")
    return out


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def read_record(path: str | Path) -> dict | None:
    """The record stored at ``path`` (``None`` when there is none); an unreadable record
    raises :class:`PstrackError` naming it."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise PstrackError(f"unreadable fingerprint record ({exc}); start over with --overwrite "
                           "or a new output folder", path) from None
    if not isinstance(rec, dict):
        raise PstrackError("unreadable fingerprint record; start over with --overwrite or a new "
                           "output folder", path)
    return rec


def write_record(path: str | Path, record: dict) -> Path:
    """Store ``record`` at ``path`` (atomically, JSON)."""
    return atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True, default=str) + "\n")


def check_record(found: dict | None, now: dict, where: str | Path, what: str,
                 restart: str = "rerun with --overwrite, or write to a new output folder") -> None:
    """Raise :class:`PstrackError` (naming ``where``) when ``found`` (the stored record,
    ``None`` = none) differs from ``now``: one line saying which settings or inputs
    changed since ``what`` was made, and how to start over."""
    if found is None or found == now:
        return
    diff = changes(found, now)
    said = "; ".join(diff[:4]) + (f"; and {len(diff) - 4} more" if len(diff) > 4 else "")
    raise PstrackError(f"{what} was made from other settings or inputs ({said or 'record differs'}); "
                       f"{restart}", where)
