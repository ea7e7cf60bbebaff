"""Drawing on RGB uint8 frames. Boxes are xyxy pixels, points (x, y) pixels; colours RGB."""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

RED = (230, 40, 40)
GREEN = (40, 210, 60)
YELLOW = (255, 220, 0)


def id_color(track_id: int) -> tuple[int, int, int]:
    """A fixed, well-spread RGB colour for a track id (golden-ratio hue steps)."""
    hue = (int(track_id) * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def draw_boxes(image: np.ndarray, boxes: np.ndarray, color=None, ids=None, labels=None,
               thickness: int = 2, dashed: bool = False) -> np.ndarray:
    """Draw xyxy pixel boxes on a copy of an RGB uint8 image.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        boxes: ``(N, 4)`` xyxy pixels.
        color: one RGB colour for all boxes, or ``None`` for a colour per id.
        ids: ``(N,)`` track ids (drawn as text, and colouring when ``color`` is None).
        labels: ``(N,)`` strings drawn after the id (e.g. scores), or ``None``.
        thickness: line width (pixels).
        dashed: draw dashed lines.

    Returns the new image.
    """
    out = np.ascontiguousarray(image.copy())
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    for n, b in enumerate(boxes):
        if not np.all(np.isfinite(b)):
            continue
        c = color if color is not None else id_color(ids[n] if ids is not None else n)
        c = tuple(int(v) for v in c)
        x0, y0, x1, y1 = (int(round(v)) for v in b)
        if dashed:
            _dashed_rect(out, (x0, y0), (x1, y1), c, thickness)
        else:
            cv2.rectangle(out, (x0, y0), (x1, y1), c, thickness)
        text = ""
        if ids is not None:
            text = str(int(ids[n]))
        if labels is not None:
            text = f"{text} {labels[n]}".strip()
        if text:
            cv2.putText(out, text, (x0, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, c, 1, cv2.LINE_AA)
    return out


def draw_points(image: np.ndarray, xy: np.ndarray, color=YELLOW, radius: int = 3) -> np.ndarray:
    """Draw filled dots at ``(N, 2)`` pixel points on a copy of an RGB uint8 image."""
    out = np.ascontiguousarray(image.copy())
    for x, y in np.asarray(xy, dtype=np.float64).reshape(-1, 2):
        cv2.circle(out, (int(round(x)), int(round(y))), radius, tuple(int(v) for v in color), -1, cv2.LINE_AA)
    return out


def _dashed_rect(img, p0, p1, color, thickness, dash: int = 6):
    (x0, y0), (x1, y1) = p0, p1
    for a, b in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        length = int(np.hypot(b[0] - a[0], b[1] - a[1]))
        for s in range(0, max(length, 1), 2 * dash):
            t0, t1 = s / max(length, 1), min(s + dash, length) / max(length, 1)
            q0 = (int(a[0] + (b[0] - a[0]) * t0), int(a[1] + (b[1] - a[1]) * t0))
            q1 = (int(a[0] + (b[0] - a[0]) * t1), int(a[1] + (b[1] - a[1]) * t1))
            cv2.line(img, q0, q1, color, thickness)
