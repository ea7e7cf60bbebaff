"""Clicks imported from a labelling tool, before they become a points file.

Every importer (CVAT, Label Studio, CSV) returns :class:`ClickSet` objects: the clicks of
one video/sequence in pixels and 1-based MOT frames, each row remembering where in the
source file it came from (a line, or an element path for JSON). :func:`to_points` checks a
set against the sequence it labels (frame size, frames that exist, points inside the
frame, one click per object per frame) and gives the :class:`PointTable` that
``pstrack pseudo`` / ``pstrack propagate`` read.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pstrack.data.motio import MAX_EXACT_INT
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text
from pstrack.labels.drawn_boxes import DrawnBoxes
from pstrack.labels.points import PointTable

# Confidence of a click the annotator marked occluded (multiplies the row's confidence).
OCCLUDED_CONF = 0.5
# Name of the file, in a points folder, that maps each sequence's track ids to classes.
CLASSES_FILE = "classes.json"
DEFAULT_CLASS = "object"


@dataclass
class ClickSet:
    """Clicks of one sequence from one source file.

    Attributes:
        source: the file read.
        sequence: the sequence name the file names (task name, image path), or ``None``.
        frame: ``(N,)`` int, 1-based MOT frames.
        id: ``(N,)`` int, track ids.
        xy: ``(N, 2)`` float64, pixels.
        conf: ``(N,)`` float64 in [0, 1].
        line: ``(N,)`` int, 1-based line of the row in ``source`` (0 where unknown).
        where: ``N`` strings naming the row's element (e.g. ``task 3 result 'a1'``), or ''.
        labels: track id -> class name.
        size: frame size ``(width, height)`` the file declares, or ``None``.
        size_line / size_where: where the size is declared.
        source_frame: ``(N,)`` int, the frame number as written in the file (for messages).
        boxes: drawn boxes, row dicts with keys frame, id, x, y, w, h (top-left, pixels),
            line, where, source_frame (:func:`to_drawn_boxes`).
    """

    source: Path
    sequence: str | None
    frame: np.ndarray
    id: np.ndarray
    xy: np.ndarray
    conf: np.ndarray
    line: np.ndarray
    where: list[str]
    labels: dict[int, str] = field(default_factory=dict)
    size: tuple[int, int] | None = None
    size_line: int | None = None
    size_where: str = ""
    source_frame: np.ndarray | None = None
    boxes: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.frame)

    def error(self, i: int, message: str) -> PstrackError:
        """A :class:`PstrackError` at row ``i`` (file, line and element)."""
        where = self.where[i] if self.where else ""
        line = int(self.line[i]) or None
        return PstrackError(f"{where}: {message}" if where else message, self.source, line)

    @staticmethod
    def build(source: Path, sequence: str | None, rows: list[dict], labels: dict[int, str],
              size=None, size_line=None, size_where: str = "") -> ClickSet:
        """From row dicts with keys frame, id, x, y, conf, line, where, source_frame. A frame
        or id that is not an integer in the tables' range (ids ``0 .. 2**53``, frames
        ``1 .. 2**53``), or a coordinate or confidence that is not a finite number, is a
        :class:`PstrackError` naming the row."""
        for r in rows:
            _check_row(r, Path(source))
        n = len(rows)
        def get(k, dt):
            return np.array([r[k] for r in rows], dt).reshape(n)

        return ClickSet(Path(source), sequence, get("frame", np.int64), get("id", np.int64),
                        np.array([(r["x"], r["y"]) for r in rows], np.float64).reshape(n, 2),
                        get("conf", np.float64), get("line", np.int64), [r.get("where", "") for r in rows],
                        labels, size, size_line, size_where,
                        np.array([r.get("source_frame", r["frame"]) for r in rows], np.int64).reshape(n))


def _check_row(r: dict, source: Path) -> None:
    where = f"{r.get('where')}: " if r.get("where") else ""
    line = int(r.get("line") or 0) or None
    for key, low in (("frame", 1), ("id", 0)):
        v = r[key]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not low <= v <= MAX_EXACT_INT:
            raise PstrackError(f"{where}{key} {v!r} is not an integer in {low}..{MAX_EXACT_INT}", source, line)
    for key in ("x", "y", "conf"):
        v = r[key]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not math.isfinite(v):
            raise PstrackError(f"{where}{key} {v!r} is not a finite number", source, line)
    if not 0 <= r["conf"] <= 1:
        raise PstrackError(f"{where}conf {r['conf']:g} is not in [0, 1]", source, line)


def to_points(clicks: ClickSet, seq) -> PointTable:
    """Check ``clicks`` against ``seq`` (a :class:`~pstrack.data.sequence.Sequence`) and
    return its points (pixels, 1-based frames). Raises :class:`PstrackError` naming the
    file and line/element for a frame size that differs from the sequence's, a frame the
    sequence has no image for, a point outside the frame or a second click of one object
    on one frame."""
    if clicks.size is not None and tuple(clicks.size) != (seq.width, seq.height):
        where = f"{clicks.size_where}: " if clicks.size_where else ""
        raise PstrackError(f"{where}frame size {clicks.size[0]}x{clicks.size[1]} differs from sequence "
                           f"'{seq.name}' ({seq.width}x{seq.height}); export the task at its original size",
                           clicks.source, clicks.size_line)
    if not len(clicks):
        raise PstrackError(f"no clicks for sequence '{seq.name}'", clicks.source)
    for i in range(len(clicks)):
        k = int(clicks.frame[i])
        if not seq.has_frame(k):
            shown = int(clicks.source_frame[i]) if clicks.source_frame is not None else k
            frames = seq.frame_numbers
            raise clicks.error(i, f"unknown frame {shown} (MOT frame {k}): sequence '{seq.name}' has "
                                  f"images for frames {frames[0]}-{frames[-1]}")
        x, y = clicks.xy[i]
        if not (0 <= x <= seq.width and 0 <= y <= seq.height):
            raise clicks.error(i, f"point ({x:g}, {y:g}) lies outside the {seq.width}x{seq.height} frame")
    key = clicks.frame * (1 << 32) + clicks.id
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        i = int(np.setdiff1d(np.arange(len(key)), first)[0])
        raise clicks.error(i, f"track {int(clicks.id[i])} has a second click on frame {int(clicks.frame[i])}")
    return PointTable.make(clicks.frame, clicks.id, clicks.xy, clicks.conf).sorted()


def to_drawn_boxes(clicks: ClickSet, seq):
    """The drawn boxes of ``clicks`` (a :class:`~pstrack.labels.drawn_boxes.DrawnBoxes`, pixels,
    1-based frames), checked against ``seq`` like its clicks, or ``None`` when it has none."""
    if not clicks.boxes:
        return None
    for b in clicks.boxes:
        where = f"{b['where']}: " if b.get("where") else ""
        line = int(b.get("line") or 0) or None
        if not seq.has_frame(int(b["frame"])):
            raise PstrackError(f"{where}unknown frame {b['source_frame']} (MOT frame {b['frame']}): sequence "
                               f"'{seq.name}' has no image there", clicks.source, line)
        cx, cy = b["x"] + b["w"] / 2, b["y"] + b["h"] / 2
        if not (0 <= cx <= seq.width and 0 <= cy <= seq.height):
            raise PstrackError(f"{where}box centred at ({cx:g}, {cy:g}) lies outside the "
                               f"{seq.width}x{seq.height} frame", clicks.source, line)
    return DrawnBoxes.make([b["frame"] for b in clicks.boxes], [b["id"] for b in clicks.boxes],
                           [[b["x"], b["y"], b["w"], b["h"]] for b in clicks.boxes])


def write_classes(points_dir: str | Path, classes: dict[str, dict[int, str]], replace: bool = False) -> Path:
    """Write ``<points_dir>/classes.json``: sequence -> {track id: class}, merged into
    what the file already holds: a track given another class than the file's is an error
    unless ``replace`` (then each sequence given replaces its table)."""
    path = Path(points_dir) / CLASSES_FILE
    merged = read_classes(path) if path.is_file() else {}
    for seq, table in classes.items():
        old = {} if replace else merged.get(seq, {})
        for k, v in table.items():
            if int(k) in old and old[int(k)] != str(v):
                raise PstrackError(f"sequence '{seq}' track {int(k)} is '{old[int(k)]}' here, '{v}' in the "
                                   "import; pass --overwrite to replace", path)
        merged[seq] = {**old, **{int(k): str(v) for k, v in table.items()}}
    text = json.dumps({s: {str(k): v for k, v in sorted(t.items())} for s, t in sorted(merged.items())}, indent=1)
    return atomic_write_text(path, text + "\n")


def read_classes(path: str | Path) -> dict[str, dict[int, str]]:
    """Read a ``classes.json`` (see :func:`write_classes`)."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
        if not all(isinstance(s, str) and isinstance(t, dict) and all(isinstance(v, str) for v in t.values())
                   for s, t in raw.items()):
            raise TypeError
        return {s: {int(k): v for k, v in t.items()} for s, t in raw.items()}
    except FileNotFoundError:
        raise PstrackError("classes file not found", path) from None
    except json.JSONDecodeError as exc:
        raise PstrackError(f"malformed classes file: {exc.msg}", path, exc.lineno) from None
    except (AttributeError, TypeError, ValueError):
        raise PstrackError("malformed classes file: expected {sequence: {track id: class}}", path) from None
