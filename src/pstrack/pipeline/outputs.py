"""Which files a step wrote into a folder, and whether they are still as it left them.

A step's *seal* is ``{relative path: sha256 of the file}`` for every file it created or
changed under the folder (found by comparing a :func:`snapshot` of sizes and modification
times taken before the step with one taken after). A resumed run keeps a finished step only
while :func:`first_changed` finds none of its sealed files missing or different.
"""

from __future__ import annotations

import os
from pathlib import Path

from pstrack.fingerprint import file_digest

Snapshot = dict[str, tuple[int, int]]


def snapshot(root: str | Path, ignore: frozenset[str] = frozenset()) -> Snapshot:
    """``{path relative to root: (size in bytes, modification time in ns)}`` of every file
    under ``root``, leaving out the top-level entries named in ``ignore`` and lock files."""
    root = Path(root)
    found: Snapshot = {}
    if not root.is_dir():
        return found
    for top, dirs, files in os.walk(root):
        rel_top = Path(top).relative_to(root)
        if rel_top == Path("."):
            dirs[:] = [d for d in dirs if d not in ignore]
            files = [f for f in files if f not in ignore]
        for name in files:
            if name.endswith(".lock"):
                continue
            path = Path(top) / name
            try:
                st = path.stat()
            except FileNotFoundError:
                continue
            found[str((rel_top / name).as_posix())] = (st.st_size, st.st_mtime_ns)
    return found


def written(before: Snapshot, after: Snapshot) -> tuple[list[str], list[str]]:
    """The files created or changed between two snapshots, and those removed."""
    changed = sorted(k for k, v in after.items() if before.get(k) != v)
    removed = sorted(k for k in before if k not in after)
    return changed, removed


def seal(root: str | Path, names: list[str]) -> dict[str, str]:
    """``{name: sha256}`` of the files ``names`` (relative to ``root``)."""
    return {n: file_digest(Path(root) / n) for n in names}


def first_changed(root: str | Path, sealed: dict[str, str]) -> str | None:
    """The first sealed file that is missing or whose content differs from its seal
    (relative path), or ``None`` when all are as sealed."""
    for name in sorted(sealed):
        if file_digest(Path(root) / name) != sealed[name]:
            return name
    return None
