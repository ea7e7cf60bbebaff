"""Matching rows of two label tables by (frame, track id)."""

from __future__ import annotations

import numpy as np


def match_by_frame_id(frame_a, id_a, frame_b, id_b) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(ia, ib)`` of rows of two tables with the same (frame, id)."""
    key_a = np.asarray(frame_a, np.int64) * (1 << 32) + np.asarray(id_a, np.int64)
    key_b = np.asarray(frame_b, np.int64) * (1 << 32) + np.asarray(id_b, np.int64)
    _, ia, ib = np.intersect1d(key_a, key_b, assume_unique=False, return_indices=True)
    return ia, ib
