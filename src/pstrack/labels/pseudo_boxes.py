"""Pseudo-box files: ``frame,id,x,y,w,h,score,s_seg,iou_prior`` per row.

Top-left xywh in pixels, 1-based frames; ``score`` is ``S_joint``. The first 7 columns
read as a MOT file. A pseudo-box folder holds ``<dir>/<sequence name>.txt`` per
sequence plus ``config.yaml``. A row with ``score == 0`` is a *failed* pseudo box (no
usable mask and no prior; its box is the zero-size box at the point): the trainer keeps
its point as a heat-map target and skips its box regression.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.boxes import xywh_to_xyxy
from pstrack.data.motio import read_rows
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text, check_name

COLUMNS = ("frame", "id", "x", "y", "w", "h", "score", "s_seg", "iou_prior")


@dataclass
class PseudoTable:
    """Pseudo boxes of one sequence.

    Attributes:
        frame: ``(N,)`` int, 1-based frames.
        id: ``(N,)`` int, track ids.
        xywh: ``(N, 4)`` float32, top-left x, y, width, height (pixels).
        score: ``(N,)`` float32, ``S_joint`` in [0, 1] (0: failed, skip box regression).
        s_seg: ``(N,)`` float32, the segmenter's confidence ``S_seg``.
        iou_prior: ``(N,)`` float32, IoU of the frame's segmentation with the motion
            prior (the documented constant where there was no prior).
        line: ``(N,)`` int, 1-based line in ``path`` (0 for tables made in memory).
        path: the file read, if any.
    """

    frame: np.ndarray
    id: np.ndarray
    xywh: np.ndarray
    score: np.ndarray
    s_seg: np.ndarray
    iou_prior: np.ndarray
    line: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def xyxy(self) -> np.ndarray:
        """``(N, 4)`` float32 boxes as xyxy pixels."""
        return xywh_to_xyxy(self.xywh)

    @property
    def failed(self) -> np.ndarray:
        """``(N,)`` bool, rows the trainer must not regress a box on (score 0)."""
        return self.score <= 0

    def select(self, mask) -> "PseudoTable":
        """Rows where ``mask`` holds (boolean or index array)."""
        return PseudoTable(self.frame[mask], self.id[mask], self.xywh[mask], self.score[mask],
                           self.s_seg[mask], self.iou_prior[mask], self.line[mask], self.path)

    def sorted(self) -> "PseudoTable":
        """Rows ordered by frame, then id."""
        return self.select(np.lexsort((self.id, self.frame)))

    @staticmethod
    def make(frame, ids, xywh, score, s_seg, iou_prior) -> "PseudoTable":
        """A table from arrays (boxes top-left xywh pixels)."""
        frame = np.asarray(frame, np.int64).reshape(-1)
        n = len(frame)
        return PseudoTable(frame, np.asarray(ids, np.int64).reshape(n),
                           np.asarray(xywh, np.float32).reshape(n, 4),
                           np.asarray(score, np.float32).reshape(n),
                           np.asarray(s_seg, np.float32).reshape(n),
                           np.asarray(iou_prior, np.float32).reshape(n), np.zeros(n, np.int64))


def format_pseudo(table: PseudoTable) -> str:
    """Text of a pseudo-box file, rows sorted by frame then id."""
    t = table.sorted()
    out = []
    for f, i, (x, y, w, h), s, g, u in zip(t.frame, t.id, t.xywh, t.score, t.s_seg, t.iou_prior):
        out.append(f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.4f},{g:.4f},{u:.4f}\n")
    return "".join(out)


def write_pseudo(path: str | Path, table: PseudoTable) -> Path:
    """Write a pseudo-box file atomically."""
    return atomic_write_text(path, format_pseudo(table))


def read_pseudo(path: str | Path) -> PseudoTable:
    """Read a pseudo-box file (9 columns, see the module docstring).

    Raises :class:`PstrackError` naming file and line for a short or non-numeric row, a
    frame that is not an integer >= 1, a negative width/height, a score outside [0, 1]
    or a repeated (frame, id).
    """
    rows, lines = read_rows(path, len(COLUMNS), "pseudo-box")
    path = Path(path)

    def first_bad(cond, what):
        bad = np.flatnonzero(cond)
        if len(bad):
            raise PstrackError(f"malformed pseudo-box line: {what}", path, int(lines[bad[0]]))

    frame = rows[:, 0]
    first_bad((frame < 1) | (frame != np.round(frame)), "frame must be an integer >= 1")
    first_bad((rows[:, 4] < 0) | (rows[:, 5] < 0), "negative box width or height")
    first_bad((rows[:, 6] < 0) | (rows[:, 6] > 1), "score (column 7) must be in [0, 1]")
    key = rows[:, 0] * 1e9 + rows[:, 1]
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = np.setdiff1d(np.arange(len(key)), first)[0]
        raise PstrackError("duplicate pseudo box: this frame and id already have a row", path, int(lines[dup]))
    return PseudoTable(frame.astype(np.int64), rows[:, 1].astype(np.int64), rows[:, 2:6].astype(np.float32),
                       rows[:, 6].astype(np.float32), rows[:, 7].astype(np.float32),
                       rows[:, 8].astype(np.float32), lines, path)


def pseudo_path(pseudo_dir: str | Path, sequence_name: str) -> Path:
    """Where the pseudo boxes of ``sequence_name`` live in a pseudo-box folder."""
    return Path(pseudo_dir) / f"{check_name(sequence_name, 'sequence name')}.txt"
