"""Choices made on validation frames: detector recall, BYTE's thresholds, the checkpoint.

Every choice a run makes (BYTE's score thresholds, the detector's checkpoint) is made on a
**validation range** of frames carved from the training range (see
:mod:`pstrack.data.splits`); the scored frames are opened only for the final score.

The detector runs once over the validation frames (:func:`detect_frames_of`); the sweep
then re-links those cached detections for each threshold pair (BYTE runs at thousands of
frames per second), so a sweep costs one detector pass.

Boxes are xyxy pixels of the original frames; frames are 1-based, ranges inclusive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pstrack.boxes import iou_matrix, xyxy_to_xywh
from pstrack.data.motio import MotTable

# (high_score_threshold, new_track_threshold) pairs of the default sweep: new-track >= high
DEFAULT_HIGH = (0.2, 0.3, 0.4, 0.5)
DEFAULT_NEW_OFFSET = (0.0, 0.1, 0.2)


@dataclass
class Validation:
    """What a validation pass found.

    Attributes:
        frames: ``(first, last)`` the validation frames (1-based, inclusive).
        association: the chosen BYTE parameters (``high_score_threshold``,
            ``new_track_threshold``).
        hota: HOTA (0-1) at the chosen parameters; ``summary``: all figures there.
        recall: detector recall at IoU 0.5 for detections scoring ``>= threshold``,
            keyed by the threshold as text (``'0.30'`` ...).
        sweep: one row per tried pair: ``{'high_score_threshold', 'new_track_threshold', 'HOTA'}``.
    """

    frames: tuple[int, int]
    association: dict
    hota: float
    summary: dict
    recall: dict
    sweep: list

    def to_dict(self) -> dict:
        return {"frames": list(self.frames), "association": self.association, "HOTA": self.hota,
                "summary": self.summary, "recall": self.recall, "sweep": self.sweep}


def detect_frames_of(model, seq, input_size, frames: tuple[int, int], device: str = "cpu",
                     batch_size: int = 8, step: int = 1) -> dict[int, dict]:
    """Detections on frames ``first..last`` of ``seq`` (every ``step``-th of them; only
    those frames are read):
    frame -> ``{'boxes' (N, 4) xyxy frame pixels, 'scores' (N,), 'embeddings'}``. ``model``
    is a trained dense model or a :class:`~pstrack.model.inference.DenseInference` of one."""
    from pstrack.model.inference import DenseInference

    detector = model if hasattr(model, "detect_frames") else DenseInference(
        model, tuple(input_size), device, batch_size=batch_size)
    numbers = [k for k in seq.frame_numbers if frames[0] <= k <= frames[1]][::max(1, int(step))]
    out = {}
    for start in range(0, len(numbers), batch_size):
        chunk = numbers[start:start + batch_size]
        for k, d in zip(chunk, detector.detect_frames([seq.frame(k) for k in chunk])):
            out[k] = d
    return out


def detection_recall(dets: dict[int, dict], gt: MotTable, threshold: float, iou: float = 0.5) -> float:
    """Fraction of gt boxes (rows of ``gt`` on the frames of ``dets``) matched one-to-one
    (Hungarian on IoU) by a detection scoring ``>= threshold`` with IoU ``>= iou``."""
    from scipy.optimize import linear_sum_assignment

    found = total = 0
    for k, d in dets.items():
        g = gt.xyxy[gt.frame == k]
        total += len(g)
        keep = d["scores"] >= threshold
        if not len(g) or not keep.any():
            continue
        m = iou_matrix(g, d["boxes"][keep])
        r, c = linear_sum_assignment(-m)
        found += int((m[r, c] >= iou).sum())
    return found / max(total, 1)


def link(dets: dict[int, dict], fps: float, params: dict) -> MotTable:
    """BYTE over cached detections (frame order) -> tracker rows (xywh pixels)."""
    from pstrack.track.base import Detections
    from pstrack.track.dataset import make_association

    tracker = make_association("byte", fps, **params)
    tracker.reset()
    rows = []
    for k in sorted(dets):
        d = dets[k]
        t = tracker.update(Detections(d["boxes"], d["scores"], None))
        for i, b, s in zip(t.ids, t.xyxy, t.scores):
            rows.append((k, int(i), *b, float(s)))
    if not rows:
        return MotTable.empty()
    a = np.asarray(rows, np.float64)
    n = len(a)
    return MotTable(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64),
                    xyxy_to_xywh(a[:, 2:6].astype(np.float32)), a[:, 6].astype(np.float32),
                    np.zeros((n, 0)), np.arange(1, n + 1))


def threshold_grid(high=DEFAULT_HIGH, offsets=DEFAULT_NEW_OFFSET) -> list[dict]:
    """BYTE threshold pairs to try: each ``high`` with ``new = min(high + offset, 0.95)``."""
    pairs = sorted({(float(h), round(min(float(h) + float(o), 0.95), 4)) for h in high for o in offsets})
    return [{"high_score_threshold": h, "new_track_threshold": n} for h, n in pairs]


def validate(model, seq_gts: list[tuple], input_size, frames: tuple[int, int], device: str = "cpu",
             grid: list[dict] | None = None, recall_thresholds=(0.3, 0.4, 0.5),
             base_params: dict | None = None) -> Validation:
    """Run the detector on the validation ``frames`` of each ``(sequence, gt table)`` in
    ``seq_gts``, sweep BYTE's thresholds over ``grid`` (default :func:`threshold_grid`)
    and return the pair of best combined HOTA (ties: the first in grid order) with the
    detector's recall. Reads frames ``first..last`` only."""
    from pstrack.eval.metrics import combine_scores, score_sequence, summarise

    grid = grid or threshold_grid()
    cached = [(seq, gt, detect_frames_of(model, seq, input_size, frames, device)) for seq, gt in seq_gts]
    rows, best = [], None
    for params in grid:
        p = {**(base_params or {}), **params}
        raws = [score_sequence(gt, link(d, seq.fps, p), frames=frames) for seq, gt, d in cached]
        s = summarise(combine_scores(raws))
        rows.append({**params, "HOTA": s["HOTA"]})
        if best is None or s["HOTA"] > best[1]["HOTA"] + 1e-12:
            best = (params, s)
    recall = {}
    for thr in recall_thresholds:
        found = [detection_recall(d, gt, thr) * max(1, int(np.isin(gt.frame, list(d)).sum()))
                 for _, gt, d in cached]
        total = sum(max(1, int(np.isin(gt.frame, list(d)).sum())) for _, gt, d in cached)
        recall[f"{thr:.2f}"] = float(sum(found) / total)
    return Validation(tuple(frames), dict(best[0]), float(best[1]["HOTA"]), best[1], recall, rows)
