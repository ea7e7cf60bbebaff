"""Render tracks to a video: boxes, ids and short trails over the frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def id_color(track_id: int) -> tuple[int, int, int]:
    """A stable, well-spread RGB colour for a track id (golden-ratio hue steps)."""
    hue = int((track_id * 0.618033988749895 % 1.0) * 179)
    hsv = np.uint8([[[hue, 220, 255]]])
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(r), int(g), int(b)


def draw_tracks(rgb: np.ndarray, xyxy: np.ndarray, ids: np.ndarray,
                trails: dict[int, list[tuple[int, int]]] | None = None) -> np.ndarray:
    """Draw xyxy boxes (pixels) with their ids, and trails of past box bottoms, on a copy."""
    img = np.ascontiguousarray(rgb.copy())
    for box, tid in zip(np.asarray(xyxy), np.asarray(ids)):
        color = id_color(int(tid))
        x1, y1, x2, y2 = (int(round(v)) for v in box)
        cv2.rectangle(img, (x1, y1), (x2, y2), color, 2)
        cv2.putText(img, str(int(tid)), (x1, max(y1 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1,
                    cv2.LINE_AA)
        if trails is not None and int(tid) in trails:
            pts = np.array(trails[int(tid)], np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, color, 1, cv2.LINE_AA)
    return img


def render_tracks(seq, result, path: str | Path, frames: tuple[int, int] | None = None,
                  trail_length: int = 15, fps: float | None = None) -> Path:
    """Write an mp4 of ``result`` (a :class:`~pstrack.track.tracker.TrackResult`) over the
    frames of ``seq`` (optionally only ``first..last``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    numbers = [k for k in seq.frame_numbers if frames is None or frames[0] <= k <= frames[1]]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps or seq.fps,
                             (seq.width, seq.height))
    trails: dict[int, list[tuple[int, int]]] = {}
    order = np.argsort(result.frame, kind="stable")
    frame_sorted = result.frame[order]
    try:
        for k in numbers:
            lo, hi = np.searchsorted(frame_sorted, [k, k + 1])
            idx = order[lo:hi]
            boxes, ids = result.xyxy[idx], result.ids[idx]
            for box, tid in zip(boxes, ids):
                trail = trails.setdefault(int(tid), [])
                trail.append((int((box[0] + box[2]) / 2), int(box[3])))
                del trail[:-trail_length]
            img = draw_tracks(seq.frame(k), boxes, ids, trails)
            writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return path
