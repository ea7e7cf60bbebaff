"""A static background image of a sequence, for the GrabCut backend's motion cue.

Pseudo-labelling is offline, so every frame it labels is available: the per-pixel
temporal median of frames sampled across **the labelled frames** (never the others, e.g.
the scored frames of a train / score split) removes the moving objects and leaves the
background (for a fixed camera). :func:`is_static` checks that the camera is
fixed enough for this to be meaningful.
"""

from __future__ import annotations

import numpy as np


def median_background(frames: list[np.ndarray]) -> np.ndarray:
    """Per-pixel median of RGB uint8 frames ``(H, W, 3)`` -> float32 ``(H, W, 3)``."""
    if not frames:
        raise ValueError("median_background needs at least one frame")
    return np.median(np.stack(frames), axis=0).astype(np.float32)


def moving_fraction(frame: np.ndarray, background: np.ndarray, threshold: float) -> float:
    """Fraction of pixels whose largest per-channel difference to ``background`` exceeds
    ``threshold`` (grey levels, 0-255)."""
    return float(np.mean(np.abs(frame.astype(np.float32) - background).max(axis=2) > threshold))


def sequence_background(seq, num_samples: int = 30, threshold: float = 30.0,
                        max_moving: float = 0.25, frames=None) -> np.ndarray | None:
    """The background image of a :class:`~pstrack.data.sequence.Sequence` (float32
    RGB ``(H, W, 3)``), or ``None`` when the camera does not look static: the median of
    ``num_samples`` frames spread over ``frames`` (1-based frame numbers, e.g. those that
    have points; ``None``: the whole sequence), rejected when on average more than
    ``max_moving`` of the pixels of those frames differ from it by over ``threshold``
    grey levels (a moving camera, or too few frames to remove the objects). Reads only
    frames among ``frames``."""
    numbers = seq.frame_numbers
    if frames is not None:
        wanted = {int(k) for k in frames}
        numbers = [k for k in numbers if k in wanted]
    if len(numbers) < 3:
        return None
    pick = np.unique(np.linspace(0, len(numbers) - 1, min(num_samples, len(numbers))).round().astype(int))
    frames = [seq.frame(numbers[i]) for i in pick]
    bg = median_background(frames)
    moving = np.mean([moving_fraction(f, bg, threshold) for f in frames])
    return bg if moving <= max_moving else None


def clicks_on_motion(frame, background: np.ndarray, points, threshold: float = 30.0, samples: int = 10,
                     radius: int = 3) -> float:
    """Share of the clicks that land on moving pixels of a background model.

    Args:
        frame: ``frame(k)`` -> RGB uint8 image of 1-based frame ``k``.
        background: float32 RGB ``(H, W, 3)`` (:func:`sequence_background`).
        points: a :class:`~pstrack.labels.points.PointTable`; only clicks (``conf == 1``) count.
        threshold: grey levels (0-255) that count as moving.
        samples: frames (spread over the clicked ones) looked at.
        radius: a click counts as on motion when most of the ``(2 r + 1)^2`` pixels around it
            (pixels) differ from the background by more than ``threshold``.

    A median background made of too few frames, or of frames where people stand still,
    still holds the people: their clicks then fall on "static" pixels, and the motion cue
    marks nothing of them (MOT17-mini's 4-8 frame sequences: 2-44 % of the clicks on
    motion; PETS09-S2L1 89 %, TUD-Campus 47 %). NaN without clicks.
    """
    clicks = points.select(points.conf >= 1.0)
    if len(clicks) == 0:
        return float("nan")
    frames = np.unique(clicks.frame)
    pick = frames[np.unique(np.linspace(0, len(frames) - 1, min(samples, len(frames))).round().astype(int))]
    hits = []
    for k in pick:
        moving = np.abs(frame(int(k)).astype(np.float32) - background).max(axis=2) > threshold
        h, w = moving.shape
        for x, y in clicks.xy[clicks.frame == k]:
            x0, y0 = int(max(0, round(x) - radius)), int(max(0, round(y) - radius))
            win = moving[y0:min(h, int(round(y)) + radius + 1), x0:min(w, int(round(x)) + radius + 1)]
            hits.append(bool(win.size) and win.mean() > 0.5)
    return float(np.mean(hits)) if hits else float("nan")
