"""Render tracks to a video: boxes, ids and short trails over the frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pstrack.viz.draw import draw_boxes, id_color
from pstrack.viz.video import FrameWriter


def draw_tracks(rgb: np.ndarray, xyxy: np.ndarray, ids: np.ndarray,
                trails: dict[int, list[tuple[int, int]]] | None = None) -> np.ndarray:
    """Draw xyxy boxes (pixels) with their ids, and trails of past box bottoms, on a copy."""
    img = draw_boxes(rgb, np.asarray(xyxy), ids=np.asarray(ids))
    for tid in np.asarray(ids):
        if trails is not None and int(tid) in trails:
            pts = np.array(trails[int(tid)], np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, id_color(int(tid)), 1, cv2.LINE_AA)
    return img


def render_tracks(seq, result, path: str | Path, frames: tuple[int, int] | None = None,
                  trail_length: int = 15, fps: float | None = None) -> Path:
    """Write an H.264 mp4 (see :mod:`pstrack.viz.video`) of ``result`` (a
    :class:`~pstrack.track.sequence.TrackResult`, boxes xyxy pixels) over the frames of
    ``seq`` (optionally only ``first..last``), at ``fps`` (default: the sequence's)."""
    path = Path(path)
    numbers = [k for k in seq.frame_numbers if frames is None or frames[0] <= k <= frames[1]]
    trails: dict[int, list[tuple[int, int]]] = {}
    order = np.argsort(result.frame, kind="stable")
    frame_sorted = result.frame[order]
    with FrameWriter(path, "mp4", fps=fps or seq.fps) as writer:
        for k in numbers:
            lo, hi = np.searchsorted(frame_sorted, [k, k + 1])
            idx = order[lo:hi]
            boxes, ids = result.xyxy[idx], result.ids[idx]
            for box, tid in zip(boxes, ids):
                trail = trails.setdefault(int(tid), [])
                trail.append((int((box[0] + box[2]) / 2), int(box[3])))
                del trail[:-trail_length]
            writer.write(k, draw_tracks(seq.frame(k), boxes, ids, trails))
    return path
