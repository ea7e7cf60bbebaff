"""Smoothing each track's boxes over time: a Gaussian-weighted local linear fit over nearby frames.

A detector's box for a person jitters from frame to frame by a few pixels while the person
moves smoothly; HOTA's localisation term counts that jitter at every IoU level from 0.05 to
0.95. :func:`smooth_track_boxes` replaces each box coordinate of a track at frame ``f`` by
the value at ``f`` of the weighted least-squares line through the track's coordinates at
frames within three standard deviations of ``f``, weighted by a Gaussian of the frame
distance (local linear kernel regression). Where a frame's neighbours lie on both sides
alike this is their weighted mean; at a track's first and last frames, and beside a gap, the
line keeps a box moving at constant speed where it is, where a weighted mean would pull it
towards the track's inside by about 0.8 standard deviations times the speed. An offline step
over finished tracks (it reads the boxes after each frame), the idea of StrongSORT's
Gaussian-smoothed interpolation without its regression of missing frames. No frame is added
or removed, IDs and scores are kept.

Boxes are xyxy pixels, frames 1-based; the width is given in seconds so that one setting
means the same at 7 and at 30 frames per second.
"""

from __future__ import annotations

import numpy as np

from pstrack.motion.tracks import rows_by_track

# the standard deviation of the smoothing used by the pipeline, ``pstrack track`` and
# ``bench/pets.py`` unless told otherwise (seconds; 0: none). Chosen on PETS09-S2L1's
# validation frames 318-397 by the three seeds of the recipe, both label modes, among 0, 0.1,
# 0.2, 0.4 and 0.8 s, by a rule written down before it ran: each value chose the association
# on one half of those frames and was scored on the other (12 held-out scores), and 0.4 s won
# by +1.7 HOTA over no smoothing, ahead in 10 of 12 (docs/results.md, tenth session). On
# TUD-Campus (25 fps), trained and scored on itself, it added 2.2 (box) and 0.4 (points).
DEFAULT_SMOOTH_SECONDS = 0.4


def check_smooth_seconds(seconds) -> float:
    """``seconds`` as a float >= 0 (0: no smoothing); anything else raises ``ValueError``."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not float(seconds) >= 0.0:
        raise ValueError(f"the smoothing width must be a number of seconds >= 0 (0: none), got {seconds!r}")
    return float(seconds)


def smooth_track_boxes(frame: np.ndarray, ids: np.ndarray, xyxy: np.ndarray,
                       sigma_frames: float) -> np.ndarray:
    """Each track's boxes smoothed over time by a Gaussian-weighted local linear fit (module doc).

    Args:
        frame, ids: ``(N,)`` one row per track box (frame 1-based, any order).
        xyxy: ``(N, 4)`` boxes, pixels.
        sigma_frames: standard deviation of the Gaussian, frames (0: the boxes unchanged);
            boxes more than three of them apart are not averaged.

    Returns the ``(N, 4)`` float32 smoothed boxes, row for row. Raises ``ValueError`` for a
    negative width or two boxes of one ID in one frame."""
    sigma = float(sigma_frames)
    if not sigma >= 0.0:
        raise ValueError(f"the smoothing width must be >= 0 frames, got {sigma_frames!r}")
    frame = np.asarray(frame, np.int64)
    ids = np.asarray(ids, np.int64)
    boxes = np.asarray(xyxy, np.float64).reshape(-1, 4)
    out = boxes.copy()
    if sigma == 0.0:
        return out.astype(np.float32)
    for tid, rows in rows_by_track(ids, frame).items():
        f = frame[rows]
        if len(np.unique(f)) != len(f):
            raise ValueError(f"track {tid} has two boxes in one frame")
        d = (f[None, :] - f[:, None]).astype(np.float64)       # d[i, j]: frame j minus frame i
        w = np.exp(-0.5 * (d / sigma) ** 2) * (np.abs(d) <= 3.0 * sigma)
        y = boxes[rows]
        s0, s1, s2 = w.sum(1), (w * d).sum(1), (w * d * d).sum(1)
        sy, sdy = w @ y, (w * d) @ y
        det = s0 * s2 - s1 * s1
        line = det > 1e-9 * np.maximum(s0 * s2, 1e-300)          # else one frame (or all at one)
        mean = sy / s0[:, None]
        fit = (s2[:, None] * sy - s1[:, None] * sdy) / np.where(line, det, 1.0)[:, None]
        out[rows] = np.where(line[:, None], fit, mean)
    return out.astype(np.float32)
