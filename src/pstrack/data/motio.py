"""MOTChallenge text files: read with line-numbered errors, write atomically.

A MOT row is ``frame,id,x,y,w,h,score,...`` with top-left xywh in pixels and 1-based
frames. gt files carry ``conf`` in column 7 (0 = not evaluated), then class/visibility
(MOT17) or world coordinates (MOT15).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.boxes import xywh_to_xyxy
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text


# frames and ids are read as float64 then held as int64: beyond 2^53 two ids could merge
MAX_EXACT_INT = 2 ** 53


def read_rows(path: str | Path, min_cols: int, what: str = "MOT") -> tuple[np.ndarray, np.ndarray]:
    """Read a comma-separated numeric file.

    Returns ``(rows, line_numbers)``: ``rows`` is float64 ``(N, C)`` with C the widest
    row (short rows are padded with NaN past ``min_cols``), ``line_numbers`` the 1-based
    line of each row. Blank lines are skipped. A row with fewer than ``min_cols`` values
    a value that is not a number or a NaN / infinite value written in any column raises
    :class:`PstrackError` naming file and line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PstrackError(f"{what} file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PstrackError(f"cannot read {what} file: {exc}", path) from None
    rows: list[list[float]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = [p.strip() for p in line.replace(" ", "").split(",")] if "," in line else line.split()
        if parts and parts[-1] == "":
            parts = parts[:-1]
        if len(parts) < min_cols:
            raise PstrackError(
                f"malformed {what} line: expected at least {min_cols} comma-separated values, "
                f"got {len(parts)}: {raw.strip()!r}", path, lineno)
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise PstrackError(f"malformed {what} line: not a number in {raw.strip()!r}",
                               path, lineno) from None
        if not np.all(np.isfinite(values)):        # a written nan / inf, in any column
            col = int(np.flatnonzero(~np.isfinite(values))[0])
            raise PstrackError(f"malformed {what} line: non-finite value {parts[col]!r} in column {col + 1} "
                               f"of {raw.strip()!r}", path, lineno)
        for col, name in ((0, "frame"), (1, "id")):
            v = values[col]
            if col == 1 and v != int(v):
                raise PstrackError(f"malformed {what} line: {name} must be an integer, got {parts[col]}",
                                   path, lineno)
            if abs(v) > MAX_EXACT_INT:
                raise PstrackError(f"malformed {what} line: {name} {parts[col]} is too large (at most "
                                   f"{MAX_EXACT_INT}, the largest integer the tables hold exactly)",
                                   path, lineno)
        rows.append(values)
        lines.append(lineno)
    width = max((len(r) for r in rows), default=min_cols)
    out = np.full((len(rows), width), np.nan, dtype=np.float64)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out, np.asarray(lines, dtype=np.int64)


@dataclass
class MotTable:
    """Rows of a MOT file as arrays.

    Attributes:
        frame: ``(N,)`` int, 1-based frame numbers.
        id: ``(N,)`` int, track ids.
        xywh: ``(N, 4)`` float32, top-left x, y, width, height in pixels.
        score: ``(N,)`` float32, column 7 (gt: conf flag/weight; tracker: score).
        extra: ``(N, K)`` float64, columns 8 and up (NaN where absent).
        line: ``(N,)`` int, 1-based line number in ``path`` (for error messages).
        path: the file read, if any.
    """

    frame: np.ndarray
    id: np.ndarray
    xywh: np.ndarray
    score: np.ndarray
    extra: np.ndarray
    line: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask: np.ndarray) -> "MotTable":
        """Rows where ``mask`` is true (a boolean or index array)."""
        return MotTable(self.frame[mask], self.id[mask], self.xywh[mask], self.score[mask],
                        self.extra[mask], self.line[mask], self.path)

    @property
    def xyxy(self) -> np.ndarray:
        """``(N, 4)`` float32 boxes as xyxy pixels."""
        return xywh_to_xyxy(self.xywh)

    def frames(self) -> np.ndarray:
        """Sorted unique frame numbers present."""
        return np.unique(self.frame)

    @staticmethod
    def empty() -> "MotTable":
        return MotTable(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4), np.float32),
                        np.zeros(0, np.float32), np.zeros((0, 0)), np.zeros(0, np.int64))


def read_mot(path: str | Path, what: str = "MOT") -> MotTable:
    """Read a MOT file (gt, detections or tracker output; at least 6 columns).

    A missing 7th column reads as score 1. Frames must be >= 1 and widths/heights >= 0,
    otherwise :class:`PstrackError` names the line.
    """
    rows, lines = read_rows(path, 6, what)
    path = Path(path)
    frame = rows[:, 0]
    bad = np.flatnonzero((frame < 1) | (frame != np.round(frame)))
    if len(bad):
        raise PstrackError(f"malformed {what} line: frame must be an integer >= 1", path, int(lines[bad[0]]))
    bad = np.flatnonzero((rows[:, 4] < 0) | (rows[:, 5] < 0))
    if len(bad):
        raise PstrackError(f"malformed {what} line: negative box width or height", path, int(lines[bad[0]]))
    score = rows[:, 6] if rows.shape[1] > 6 else np.ones(len(rows))
    score = np.where(np.isnan(score), 1.0, score)
    return MotTable(
        frame=frame.astype(np.int64),
        id=rows[:, 1].astype(np.int64),
        xywh=rows[:, 2:6].astype(np.float32),
        score=score.astype(np.float32),
        extra=rows[:, 7:],
        line=lines,
        path=path,
    )


def format_mot(frame, ids, xywh, score, tail: str = "-1,-1,-1") -> str:
    """Text of a tracker-output MOT file: ``frame,id,x,y,w,h,score,-1,-1,-1`` per row,
    sorted by frame then id. Boxes are top-left xywh pixels."""
    frame = np.asarray(frame, dtype=np.int64)
    ids = np.asarray(ids, dtype=np.int64)
    xywh = np.asarray(xywh, dtype=np.float64).reshape(-1, 4)
    score = np.asarray(score, dtype=np.float64)
    order = np.lexsort((ids, frame))
    out = []
    for i in order:
        x, y, w, h = xywh[i]
        out.append(f"{frame[i]},{ids[i]},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{score[i]:.4f},{tail}\n")
    return "".join(out)


def write_mot(path: str | Path, frame, ids, xywh, score) -> Path:
    """Write a tracker-output MOT file atomically (see :func:`format_mot`)."""
    return atomic_write_text(path, format_mot(frame, ids, xywh, score))
