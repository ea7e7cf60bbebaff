"""Rows of a table of tracked objects grouped by track."""

from __future__ import annotations

import numpy as np


def rows_by_track(track_ids, frames) -> dict[int, np.ndarray]:
    """Track id -> indices of its rows, ordered by frame (``track_ids`` and ``frames`` are
    ``(N,)`` integer arrays)."""
    track_ids = np.asarray(track_ids)
    frames = np.asarray(frames)
    order = np.lexsort((frames, track_ids))
    out: dict[int, np.ndarray] = {}
    for tid, start, n in zip(*np.unique(track_ids[order], return_index=True, return_counts=True)):
        out[int(tid)] = order[start:start + n]
    return out
