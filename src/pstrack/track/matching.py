"""Assignment and costs for association: thresholded linear assignment, score fusion,
cosine distance. Box IoU itself is :func:`pstrack.boxes.iou_matrix`.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from pstrack.boxes import iou_pairs

_EMPTY = np.zeros(0, dtype=np.int64)


def linear_assignment(cost: np.ndarray, max_cost: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one matching of rows to columns where a pair may match only if
    its cost is below ``max_cost``.

    Same optimum as ``lap.lapjv(cost, extend_cost=True, cost_limit=max_cost)`` (the
    ByteTrack assignment): leaving a row and a column unmatched costs ``max_cost``, so the
    matching maximises ``sum(max_cost - cost)`` over the pairs taken. That is a rectangular
    assignment on ``min(cost - max_cost, 0)``, where a pair at or above the limit gains
    nothing and is dropped afterwards; scipy solves it faster than lap on small matrices.

    Args:
        cost: ``(R, C)`` costs (any real numbers).
        max_cost: pairs with ``cost >= max_cost`` never match.

    Returns:
        ``rows, cols`` (``(K,)`` int64, matched pairs, rows ascending), then the unmatched
        rows and unmatched columns (``int64``, ascending).
    """
    cost = np.asarray(cost, dtype=np.float64)
    n_rows, n_cols = cost.shape
    gain = cost - max_cost
    ok = gain < 0
    if not ok.any():
        return _EMPTY, _EMPTY, np.arange(n_rows), np.arange(n_cols)
    np.minimum(gain, 0.0, out=gain)
    rows, cols = linear_sum_assignment(gain)
    keep = ok[rows, cols]
    rows, cols = rows[keep].astype(np.int64), cols[keep].astype(np.int64)
    free_rows = np.ones(n_rows, bool); free_rows[rows] = False
    free_cols = np.ones(n_cols, bool); free_cols[cols] = False
    return rows, cols, np.flatnonzero(free_rows), np.flatnonzero(free_cols)


def fuse_score(iou: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Score-fused cost ``1 - IoU * score`` (ByteTrack's ``fuse_score``): ``(R, C)`` IoU of
    tracks x detections and ``(C,)`` detection scores -> ``(R, C)`` cost in [0, 1]."""
    return 1.0 - iou * np.asarray(scores, dtype=np.float32)[None, :]


def normalise_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm (a zero row stays zero): ``(N, D)`` -> ``(N, D)``."""
    x = np.asarray(x, dtype=np.float32)
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(norm, 1e-12)


def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``1 - cos`` between unit rows of ``a (N, D)`` and ``b (M, D)``, clipped to [0, 1]
    (opposite and orthogonal directions count the same) -> ``(N, M)``."""
    if len(a) == 0 or len(b) == 0:
        return np.ones((len(a), len(b)), dtype=np.float32)
    return np.clip(1.0 - a @ b.T, 0.0, 1.0)


def pairs_above_iou(a: np.ndarray, b: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` with ``IoU(a[i], b[j]) > threshold`` for xyxy boxes ``a (N, 4)``
    and ``b (M, 4)`` (pixels); ``threshold`` in ``[0, 1)``, higher values give none.

    For a high threshold few pairs qualify, so a necessary condition on the centres screens
    them first: ``IoU > t`` needs the overlap width above ``t * max(w_a, w_b)``, hence
    ``|cx_a - cx_b| < (1 - t) * max(w_a, w_b)`` (and the same on y); the IoU is computed
    only for the pairs left.
    """
    if threshold >= 1.0 or len(a) == 0 or len(b) == 0:
        return _EMPTY, _EMPTY
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    slack = 2.0 * (1.0 - max(threshold, 0.0))          # compare doubled centres x1 + x2
    near = np.ones((len(a), len(b)), dtype=bool)
    for k in (0, 1):
        ext = np.maximum((a[:, k + 2] - a[:, k])[:, None], (b[:, k + 2] - b[:, k])[None, :])
        gap = np.abs((a[:, k] + a[:, k + 2])[:, None] - (b[:, k] + b[:, k + 2])[None, :])
        near &= gap <= slack * ext
    i, j = np.nonzero(near)
    if len(i) == 0:
        return _EMPTY, _EMPTY
    keep = iou_pairs(a[i], b[j]) > threshold
    return i[keep].astype(np.int64), j[keep].astype(np.int64)
