"""Track-level OSPA, OSPA^(2) (Beard, Vo & Vo 2017; Rezatofighi et al. 2020), as on JRDB.

OSPA^(2) is a distance between two *sets of tracks* over a window of frames (here: the
whole evaluated window of a sequence, as the JRDB benchmark does).

Base distance between two tracks ``x`` and ``y`` with frame sets ``Dx`` and ``Dy``: the
time average, over the frames where at least one of them exists, of the OSPA distance
between the (at most one-element) sets ``{x_t}`` and ``{y_t}``::

    d(x, y) = 1/|Dx u Dy| * sum_{t in Dx u Dy} e_t
    e_t = min(c, 1 - IoU(x_t, y_t))   if both tracks have a box at t
        = c                            if only one of them has a box at t

(for one-element sets the OSPA order does not matter, so ``e_t`` needs no ``p``).
``d(x, y)`` lies in ``[0, c]``.

Outer distance between the track sets ``X`` (``m`` tracks) and ``Y`` (``n`` tracks),
``m <= n`` after swapping::

    OSPA^(2)(X, Y) = ( 1/n * ( min_pi sum_i d(x_i, y_pi(i))^p + c^p * (n - m) ) )^(1/p)

with ``pi`` ranging over injections of ``X`` into ``Y`` (solved with
:func:`scipy.optimize.linear_sum_assignment` on ``d^p``). It splits into a localisation
part ``( 1/n * min sum d^p )^(1/p)`` and a cardinality part ``( c^p (n - m) / n )^(1/p)``;
``OSPA^p = loc^p + card^p`` (for ``p = 1`` the two add up). Two empty sets are at
distance 0; an empty set and a non-empty one are at distance ``c``.

Parameters: ``c`` (cutoff, > 0) is the largest penalty for one track and the cost of an
unmatched track or a missing frame; ``p`` (order, >= 1) weighs large errors more as it
grows. The JRDB benchmark uses ``c = 1, p = 1`` with ``1 - IoU`` as the box distance, so
that OSPA lies in ``[0, 1]`` (lower is better); those are the defaults here.

Several sequences combine as the plain mean of the per-sequence values (JRDB's way).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np
from scipy.optimize import linear_sum_assignment

from pstrack.boxes import iou_matrix

DEFAULT_CUTOFF = 1.0
DEFAULT_ORDER = 1.0


def _check_params(c: float, p: float) -> None:
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f"OSPA cutoff c must be a positive number, got {c}")
    if not (np.isfinite(p) and p >= 1):
        raise ValueError(f"OSPA order p must be >= 1, got {p}")


def ospa2_from_similarity(gt_ids: Seq[np.ndarray], pred_ids: Seq[np.ndarray],
                          similarity: Seq[np.ndarray], num_gt_ids: int, num_pred_ids: int,
                          c: float = DEFAULT_CUTOFF, p: float = DEFAULT_ORDER) -> dict[str, float]:
    """OSPA^(2) from per-frame id lists and IoU matrices (TrackEval's data layout).

    Args:
        gt_ids, pred_ids: one int array per frame, track indices in ``0..num-1``, each
            index at most once per frame.
        similarity: one ``(len(gt_ids[t]), len(pred_ids[t]))`` IoU matrix per frame.
        num_gt_ids, num_pred_ids: how many tracks each set has.
        c, p: cutoff and order (see the module docstring).

    Returns:
        ``{"OSPA": ..., "OSPA_LOC": ..., "OSPA_CARD": ...}``, each in ``[0, c]``.
    """
    _check_params(c, p)
    m, n = int(num_gt_ids), int(num_pred_ids)
    if m == 0 and n == 0:
        return {"OSPA": 0.0, "OSPA_LOC": 0.0, "OSPA_CARD": 0.0}
    if m == 0 or n == 0:
        return {"OSPA": float(c), "OSPA_LOC": 0.0, "OSPA_CARD": float(c)}
    both_cost = np.zeros((m, n))       # sum of min(c, 1 - IoU) over frames with both boxes
    both = np.zeros((m, n))            # number of frames with both boxes
    gt_len = np.zeros(m)
    pred_len = np.zeros(n)
    for g, r, sim in zip(gt_ids, pred_ids, similarity):
        g = np.asarray(g, dtype=np.int64)
        r = np.asarray(r, dtype=np.int64)
        gt_len[g] += 1
        pred_len[r] += 1
        if len(g) and len(r):
            idx = np.ix_(g, r)
            both_cost[idx] += np.minimum(c, 1.0 - np.asarray(sim, dtype=np.float64))
            both[idx] += 1
    union = gt_len[:, None] + pred_len[None, :] - both
    only_one = union - both
    dist = (both_cost + c * only_one) / np.maximum(union, 1)   # every track has >= 1 frame
    cost = dist ** p
    rows, cols = linear_sum_assignment(cost)
    big = max(m, n)
    loc_p = cost[rows, cols].sum() / big
    card_p = c ** p * abs(m - n) / big
    return {"OSPA": float((loc_p + card_p) ** (1.0 / p)),
            "OSPA_LOC": float(loc_p ** (1.0 / p)),
            "OSPA_CARD": float(card_p ** (1.0 / p))}


def rows_per_frame(frame: np.ndarray, frames: np.ndarray) -> list[np.ndarray]:
    """Indices of the rows of each frame in ``frames`` (``frame``: one number per row)."""
    order = np.argsort(frame, kind="stable")
    f = frame[order]
    lo = np.searchsorted(f, frames, side="left")
    hi = np.searchsorted(f, frames, side="right")
    return [order[a:b] for a, b in zip(lo, hi)]


def track_ospa(gt_frame, gt_id, gt_xyxy, pred_frame, pred_id, pred_xyxy,
               c: float = DEFAULT_CUTOFF, p: float = DEFAULT_ORDER) -> dict[str, float]:
    """OSPA^(2) between two sets of tracks given as rows ``(frame, id, box)``.

    Args:
        gt_frame, gt_id: ``(N,)`` ints; ``gt_xyxy``: ``(N, 4)`` boxes, xyxy pixels.
        pred_frame, pred_id, pred_xyxy: the same for the other set.
        c, p: cutoff and order (see the module docstring; JRDB: ``c = 1, p = 1``).

    An id must appear at most once per frame in each set (else ``ValueError``).
    Returns ``{"OSPA", "OSPA_LOC", "OSPA_CARD"}`` in ``[0, c]``.
    """
    gt_frame = np.asarray(gt_frame, dtype=np.int64).reshape(-1)
    pred_frame = np.asarray(pred_frame, dtype=np.int64).reshape(-1)
    _, g_idx = np.unique(np.asarray(gt_id, dtype=np.int64).reshape(-1), return_inverse=True)
    _, p_idx = np.unique(np.asarray(pred_id, dtype=np.int64).reshape(-1), return_inverse=True)
    g_box = np.asarray(gt_xyxy, dtype=np.float32).reshape(-1, 4)
    p_box = np.asarray(pred_xyxy, dtype=np.float32).reshape(-1, 4)
    for name, f, i in (("first", gt_frame, g_idx), ("second", pred_frame, p_idx)):
        pairs = np.stack([f, i], axis=1)
        if len(np.unique(pairs, axis=0)) != len(pairs):
            raise ValueError(f"the {name} track set has an id twice in one frame")
    frames = np.union1d(gt_frame, pred_frame)
    g_rows = rows_per_frame(gt_frame, frames)
    p_rows = rows_per_frame(pred_frame, frames)
    sims = [iou_matrix(g_box[a], p_box[b]) for a, b in zip(g_rows, p_rows)]
    return ospa2_from_similarity([g_idx[a] for a in g_rows], [p_idx[b] for b in p_rows], sims,
                                 int(g_idx.max(initial=-1)) + 1, int(p_idx.max(initial=-1)) + 1, c, p)
