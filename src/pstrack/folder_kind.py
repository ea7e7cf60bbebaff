"""What an output folder holds, so that one command never writes into another's outputs.

Every command that writes a folder of per-sequence files refuses a folder of another kind
(``points``, ``pseudo``, ``run``, ``tracks``) and marks its own in :data:`MARK` where what it
holds does not say it (:func:`check_folder_kind`): ``pstrack track --out PSEUDO_FOLDER`` would replace pseudo
boxes by tracks that ``pstrack train`` then learns from. Folders written before the mark
existed are known by what they hold (a run's ``model.pt``, a pseudo folder's
``fingerprints/``, a points folder's ``annotate/`` or ``classes.json``, an export's list).
:func:`check_report_file` keeps a command's one JSON report (``eval --out FILE``) out of
such folders and off a file it did not write.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text

MARK = ".pstrack-folder.json"
EXPORT_LIST = ".pstrack-export.json"
NAMES = {"points": "points folder", "pseudo": "pseudo-box folder", "run": "training run folder",
         "tracks": "tracks folder", "export": "export folder"}


def folder_kind(folder: str | Path) -> str | None:
    """The kind of outputs ``folder`` holds (a key of :data:`NAMES`), or ``None`` (absent,
    empty, or none pstrack knows)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    mark = folder / MARK
    if mark.is_file():
        try:
            kind = json.loads(mark.read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            kind = None
        if kind not in NAMES:
            raise PstrackError("unreadable folder mark: move the folder away or remove the mark", mark)
        return kind
    if (folder / "model.pt").is_file() or (folder / "checkpoint.pt").is_file():
        return "run"
    if (folder / "fingerprints").is_dir():
        return "pseudo"
    if (folder / "annotate").is_dir() or (folder / "classes.json").is_file():
        return "points"
    if (folder / EXPORT_LIST).is_file():
        return "export"
    return None


def check_folder_kind(folder: str | Path, kind: str, flag: str = "--out") -> None:
    """Raise :class:`PstrackError` when ``folder`` holds outputs of another kind than ``kind``."""
    found = folder_kind(folder)
    if found is not None and found != kind:
        article = "an" if NAMES[kind][0] in "aeiou" else "a"
        raise PstrackError(f"this is a {NAMES[found]}, not {article} {NAMES[kind]}: writing here would mix the "
                           f"two; choose another {flag}", folder)


def mark_folder(folder: str | Path, kind: str) -> None:
    """Mark ``folder`` (which must exist) as holding outputs of ``kind``."""
    folder = Path(folder)
    check_folder_kind(folder, kind)
    if folder.is_dir() and not (folder / MARK).is_file():
        atomic_write_text(folder / MARK, json.dumps({"kind": kind, "written_by": "pstrack"}) + "\n")


def _is_json(path: Path) -> None:
    json.loads(path.read_text())


def check_report_file(out: str | Path, inputs: dict[str, str | Path | None], flag: str = "--out",
                      what: str = "JSON report", is_one=_is_json) -> None:
    """A report file ``out`` (one file a command writes: a JSON report, a size template)
    must not lie inside an input folder (``{name: path}``) or a points, pseudo-box or tracks
    folder, nor replace a file that is not such a report (``is_one(path)`` raises on one
    that is not)."""
    out = Path(out)
    where = out.resolve().parent
    for name, path in inputs.items():
        if path is None or not str(path):
            continue
        p = Path(path).resolve()
        if where == p or p in where.parents:
            raise PstrackError(f"the report would be written inside the {name} folder {path}: choose "
                               f"another {flag}", out)
    kind = folder_kind(where)
    if kind in ("points", "pseudo", "tracks"):           # folders of <sequence>.txt that commands read
        raise PstrackError(f"the report would be written inside a {NAMES[kind]} ({where}): choose "
                           f"another {flag}", out)
    if out.is_dir():
        raise PstrackError(f"{flag} is a folder; give a file name for the {what}", out)
    if out.exists():
        try:
            is_one(out)
        except Exception:       # noqa: BLE001 -- whatever fails to read it, it is not one
            raise PstrackError(f"{flag} exists and is not a {what}: it would be overwritten; "
                               "choose another file", out) from None


@contextlib.contextmanager
def report_lock(out: str | Path):
    """For the ``with`` block a command writes its one report file ``out``: when the folder
    it goes into holds another pstrack command's outputs (a training run, an export), hold
    that folder's lock (:func:`pstrack.locks.folder_lock`), so the report is never written
    while that command writes there. Any other folder gets no lock file."""
    from pstrack.locks import folder_lock

    where = Path(out).resolve().parent
    if folder_kind(where) is None:
        yield where
        return
    with folder_lock(where):
        yield where


@contextlib.contextmanager
def writing_folder(folder: str | Path, kind: str, lock: bool = True, inputs: dict | None = None,
                   mark: bool = True):
    """For the ``with`` block a command writes ``folder``: refuse one of its ``inputs``
    (``{name: path}``, :func:`pstrack.locks.refuse_input_as_output`) and a folder of another
    kind, hold its lock (:func:`pstrack.locks.folder_lock`; ``lock=False`` where the library
    takes it itself), and mark it with ``kind`` once the block has succeeded (``mark=False``
    for the kinds known by what they hold: pseudo-box folders, training runs)."""
    from pstrack.locks import folder_lock, refuse_input_as_output

    folder = Path(folder)
    refuse_input_as_output(folder, inputs or {})
    check_folder_kind(folder, kind)
    if lock:
        with folder_lock(folder, NAMES[kind]):
            yield folder
    else:
        yield folder
    if mark and folder.is_dir():
        mark_folder(folder, kind)
