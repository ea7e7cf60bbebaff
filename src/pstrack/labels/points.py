"""Point labels: one click per object per frame, ``frame,id,x,y[,conf]`` in pixels.

A points folder holds one file per sequence, ``<dir>/<sequence name>.txt``. Columns:
1-based frame, track id, x, y (pixels, image coordinates, ``0 <= x <= width``), and an
optional confidence in [0, 1] (1 for a real click; lower for a point propagated between
keyframes). No extent of any kind is stored.

Points are synthesised from gt boxes with the paper's protocol (appendix B): the box
centre plus optional Gaussian noise per axis, clipped into the image.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.data.motio import MotTable, read_rows
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text, check_name
from pstrack.motion.tracks import rows_by_track

# The paper's annotation-time figures (seconds per label).
SECONDS_PER_POINT = (0.7, 0.9)
SECONDS_PER_BOX = (7.0, 10.0)


@dataclass
class PointTable:
    """Point labels of one sequence.

    Attributes:
        frame: ``(N,)`` int, 1-based frames.
        id: ``(N,)`` int, track ids.
        xy: ``(N, 2)`` float32, pixel coordinates.
        conf: ``(N,)`` float32 in [0, 1] (1 for clicks).
        line: ``(N,)`` int, 1-based line in ``path`` (0 for points made in memory).
        path: the file read, if any.
    """

    frame: np.ndarray
    id: np.ndarray
    xy: np.ndarray
    conf: np.ndarray
    line: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask) -> "PointTable":
        """Rows where ``mask`` holds (boolean or index array)."""
        return PointTable(self.frame[mask], self.id[mask], self.xy[mask], self.conf[mask],
                          self.line[mask], self.path)

    def in_frame(self, k: int) -> "PointTable":
        """The points of frame ``k``."""
        return self.select(self.frame == k)

    def sorted(self) -> "PointTable":
        """Rows ordered by frame, then id."""
        return self.select(np.lexsort((self.id, self.frame)))

    def tracks(self) -> dict[int, np.ndarray]:
        """Track id -> row indices ordered by frame; a repeated (frame, id) is a
        :class:`~pstrack.errors.PstrackError` naming the file and line."""
        out = rows_by_track(self.id, self.frame)
        for tid, rows in out.items():
            dup = np.flatnonzero(np.diff(self.frame[rows]) == 0)
            if len(dup):
                r = rows[dup[0] + 1]
                raise PstrackError(f"duplicate point: frame {int(self.frame[r])} id {int(tid)} has two points",
                                   self.path, int(self.line[r]) or None)
        return out

    @staticmethod
    def make(frame, ids, xy, conf=None) -> "PointTable":
        frame = np.asarray(frame, dtype=np.int64)
        n = len(frame)
        conf = np.ones(n, np.float32) if conf is None else np.asarray(conf, np.float32)
        return PointTable(frame, np.asarray(ids, np.int64), np.asarray(xy, np.float32).reshape(n, 2),
                          conf, np.zeros(n, np.int64))


def read_points(path: str | Path, width: int | None = None, height: int | None = None) -> PointTable:
    """Read a points file. With ``width``/``height`` every point must lie in the image
    (``0 <= x <= width``, ``0 <= y <= height``); a bad line raises :class:`PstrackError`
    naming file and line. Frames must be integers >= 1; conf must be in [0, 1]."""
    rows, lines = read_rows(path, 4, "points")
    path = Path(path)
    frame = rows[:, 0]
    bad = np.flatnonzero((frame < 1) | (frame != np.round(frame)))
    if len(bad):
        raise PstrackError("malformed points line: frame must be an integer >= 1", path, int(lines[bad[0]]))
    xy = rows[:, 2:4]
    if width is not None and height is not None:
        out = np.flatnonzero((xy[:, 0] < 0) | (xy[:, 0] > width) | (xy[:, 1] < 0) | (xy[:, 1] > height))
        if len(out):
            i = out[0]
            raise PstrackError(f"point ({xy[i, 0]:g}, {xy[i, 1]:g}) lies outside the "
                               f"{width}x{height} image", path, int(lines[i]))
    conf = rows[:, 4] if rows.shape[1] > 4 else np.ones(len(rows))
    conf = np.where(np.isnan(conf), 1.0, conf)
    bad = np.flatnonzero((conf < 0) | (conf > 1))
    if len(bad):
        raise PstrackError("malformed points line: confidence (column 5) must be in [0, 1]",
                           path, int(lines[bad[0]]))
    key = rows[:, 0] * 1e9 + rows[:, 1]
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        dup = np.flatnonzero(key == uniq[counts > 1][0])[1]
        raise PstrackError("duplicate point: this frame and id already have a point", path, int(lines[dup]))
    return PointTable(frame.astype(np.int64), rows[:, 1].astype(np.int64), xy.astype(np.float32),
                      conf.astype(np.float32), lines, path)


def format_points(points: PointTable) -> str:
    """Text of a points file (rows sorted by frame, then id); conf written when < 1."""
    p = points.sorted()
    with_conf = bool(np.any(p.conf < 1))
    out = []
    for f, i, (x, y), c in zip(p.frame, p.id, p.xy, p.conf):
        out.append(f"{f},{i},{x:.2f},{y:.2f}" + (f",{c:.4f}\n" if with_conf else "\n"))
    return "".join(out)


def write_points(path: str | Path, points: PointTable) -> Path:
    """Write a points file atomically."""
    return atomic_write_text(path, format_points(points))


def write_point_files(out: str | Path, tables: dict[str, PointTable], overwrite: bool = False) -> None:
    """Write ``<out>/<sequence>.txt`` for every ``{sequence name: points}`` of ``tables``.

    A file already there that holds other points (hand clicks, an earlier import or run) is
    refused with a :class:`~pstrack.errors.PstrackError` before anything is written, unless
    ``overwrite``; one holding the same points is written again unchanged, so a rerun of the
    same command succeeds."""
    texts = {name: format_points(pts) for name, pts in tables.items()}
    if not overwrite:
        for name, text in sorted(texts.items()):
            path = points_path(out, name)
            if path.exists() and path.read_text() != text:
                raise PstrackError(f"already holds other points for sequence '{name}' (clicks, an earlier "
                                   "import or run); pass --overwrite to replace them, or choose another --out",
                                   path)
    for name, text in sorted(texts.items()):
        atomic_write_text(points_path(out, name), text)


def synthesize_points(gt: MotTable, width: int, height: int, noise_sigma: float = 0.0,
                      rng: np.random.Generator | None = None) -> PointTable:
    """Points from gt boxes (the paper's protocol, appendix B).

    Each gt row with conf != 0 whose box overlaps the frame gives the centre of its box
    (xywh pixels) plus ``N(0, noise_sigma^2)`` pixels per axis, clipped into
    ``[0, width-1] x [0, height-1]`` (a box wholly off the frame is no one a person could
    click: it gives no point). Keeps the row's frame and track id.
    """
    b = gt.xywh.astype(np.float64)
    inside = (b[:, 0] <= width) & (b[:, 1] <= height) & (b[:, 0] + b[:, 2] >= 0) & (b[:, 1] + b[:, 3] >= 0)
    keep = gt.select((gt.score != 0) & inside)
    centre = keep.xywh[:, :2].astype(np.float64) + keep.xywh[:, 2:4] / 2.0
    if noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        centre = centre + rng.normal(0.0, noise_sigma, size=centre.shape)
    centre[:, 0] = np.clip(centre[:, 0], 0, width - 1)
    centre[:, 1] = np.clip(centre[:, 1], 0, height - 1)
    return PointTable.make(keep.frame, keep.id, centre).sorted()


def points_path(points_dir: str | Path, sequence_name: str) -> Path:
    """Where the points of ``sequence_name`` live in a points folder."""
    return Path(points_dir) / f"{check_name(sequence_name, 'sequence name')}.txt"


def load_sequence_points(points_dir: str | Path, seq) -> PointTable:
    """Points of a :class:`~pstrack.data.sequence.Sequence` from a points folder, checked
    against its image size and frames (a point on a frame without image is an error)."""
    path = points_path(points_dir, seq.name)
    if not path.is_file():
        raise PstrackError(f"no points file for sequence '{seq.name}'", path)
    pts = read_points(path, seq.width, seq.height)
    seq.check_labelled_frames(pts.frame, pts.line, path, "points")
    return pts


def annotation_cost(n_points: int, n_boxes: int) -> dict[str, float]:
    """Annotation time in hours by the paper's seconds per label (ranges low-high)."""
    return {
        "points": n_points,
        "boxes": n_boxes,
        "point_hours_low": n_points * SECONDS_PER_POINT[0] / 3600,
        "point_hours_high": n_points * SECONDS_PER_POINT[1] / 3600,
        "box_hours_low": n_boxes * SECONDS_PER_BOX[0] / 3600,
        "box_hours_high": n_boxes * SECONDS_PER_BOX[1] / 3600,
    }
