"""Drawn boxes: a box a person drew on some frames of an object, beside its clicks.

A points folder may hold a ``drawn/`` folder with one file per sequence,
``<points>/drawn/<sequence name>.txt``, one box per line: ``frame,id,x,y,w,h`` (1-based frame,
the track id of the object's clicks, top-left x, y, width and height in pixels). A drawn
box is the labeller's own box (a keyframe of a CVAT box track, a box drawn in ``pstrack
annotate``); it is never read from a gt file. TFP takes it as a measurement of the object's
centre and size (:mod:`pstrack.pseudo.drawn_boxes`): on its frame the pseudo box is the
drawn box. One box per object per frame; the box's centre must lie inside the image.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.boxes import xywh_to_xyxy
from pstrack.data.motio import read_rows
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text, check_name

DRAWN_FOLDER = "drawn"


@dataclass
class DrawnBoxes:
    """Drawn boxes of one sequence.

    Attributes:
        frame: ``(N,)`` int, 1-based frames; id: ``(N,)`` int, track ids.
        xywh: ``(N, 4)`` float64 top-left x, y, width, height (pixels).
        line: ``(N,)`` int, 1-based line in ``path`` (0 for boxes made in memory).
        path: the file read, if any.
    """

    frame: np.ndarray
    id: np.ndarray
    xywh: np.ndarray
    line: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def xyxy(self) -> np.ndarray:
        """``(N, 4)`` x1, y1, x2, y2 pixels."""
        return xywh_to_xyxy(self.xywh)

    @property
    def centres(self) -> np.ndarray:
        """``(N, 2)`` box centres (pixels)."""
        return self.xywh[:, :2] + self.xywh[:, 2:] / 2

    @staticmethod
    def make(frame, ids, xywh) -> "DrawnBoxes":
        frame = np.asarray(frame, np.int64).reshape(-1)
        n = len(frame)
        return DrawnBoxes(frame, np.asarray(ids, np.int64).reshape(n),
                          np.asarray(xywh, np.float64).reshape(n, 4), np.zeros(n, np.int64))


def read_drawn_boxes(path: str | Path, width: int | None = None, height: int | None = None) -> DrawnBoxes:
    """Read a drawn-boxes file (see the module docstring). A frame that is not an integer
    >= 1, a width or height that is not positive, a centre outside the ``width`` x
    ``height`` image (when given) or a second box of one object on one frame raises
    :class:`PstrackError` naming the file and line."""
    rows, lines = read_rows(path, 6, "drawn boxes")
    path = Path(path)
    frame = rows[:, 0]
    bad = np.flatnonzero((frame < 1) | (frame != np.round(frame)) | (rows[:, 1] != np.round(rows[:, 1])))
    if len(bad):
        raise PstrackError("malformed drawn boxes line: frame must be an integer >= 1 and id an integer",
                           path, int(lines[bad[0]]))
    xywh = rows[:, 2:6]
    bad = np.flatnonzero((xywh[:, 2] <= 0) | (xywh[:, 3] <= 0))
    if len(bad):
        raise PstrackError("malformed drawn boxes line: width and height (columns 5, 6) must be > 0 pixels",
                           path, int(lines[bad[0]]))
    if width is not None and height is not None:
        c = xywh[:, :2] + xywh[:, 2:] / 2
        out = np.flatnonzero((c[:, 0] < 0) | (c[:, 0] > width) | (c[:, 1] < 0) | (c[:, 1] > height))
        if len(out):
            i = out[0]
            raise PstrackError(f"drawn box centred at ({c[i, 0]:g}, {c[i, 1]:g}) lies outside the "
                               f"{width}x{height} image", path, int(lines[i]))
    key = rows[:, 0] * 1e9 + rows[:, 1]
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        dup = np.flatnonzero(key == uniq[counts > 1][0])[1]
        raise PstrackError("duplicate drawn box: this frame and id already have a box", path, int(lines[dup]))
    return DrawnBoxes(frame.astype(np.int64), rows[:, 1].astype(np.int64), xywh.astype(np.float64), lines, path)


def format_drawn_boxes(boxes: DrawnBoxes) -> str:
    """Text of a drawn-boxes file, rows sorted by frame, then id."""
    order = np.lexsort((boxes.id, boxes.frame))
    return "".join(f"{boxes.frame[r]},{boxes.id[r]},{x:.2f},{y:.2f},{w:.2f},{h:.2f}\n"
                   for r, (x, y, w, h) in zip(order, boxes.xywh[order]))


def write_drawn_boxes(path: str | Path, boxes: DrawnBoxes) -> Path:
    """Write a drawn-boxes file atomically."""
    return atomic_write_text(path, format_drawn_boxes(boxes))


def drawn_boxes_path(points_dir: str | Path, sequence_name: str) -> Path:
    """Where the drawn boxes of ``sequence_name`` live beside a points folder's clicks."""
    return Path(points_dir) / DRAWN_FOLDER / f"{check_name(sequence_name, 'sequence name')}.txt"


def load_sequence_drawn_boxes(points_dir: str | Path, seq) -> DrawnBoxes | None:
    """The drawn boxes of a :class:`~pstrack.data.sequence.Sequence` in a points folder
    (``None`` when it has none), checked against its image size and frames."""
    path = drawn_boxes_path(points_dir, seq.name)
    if not path.is_file():
        return None
    boxes = read_drawn_boxes(path, seq.width, seq.height)
    seq.check_labelled_frames(boxes.frame, boxes.line, path, "drawn boxes")
    return boxes
