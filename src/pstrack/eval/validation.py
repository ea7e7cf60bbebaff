"""Choices made on validation frames: detector recall, the association's thresholds, the checkpoint.

Every choice a run makes (BYTE's score thresholds, or SORT's / OC-SORT's score cut and least
IoU with ``associator``; the detector's checkpoint) is made on a
**validation range** of frames carved from the training range (see
:mod:`pstrack.data.splits`); the scored frames are opened only for the final score.

The detector runs once over the validation frames (:func:`detect_frames_of`); the sweep
then re-links those cached detections for each threshold pair (BYTE runs at thousands of
frames per second), so a sweep costs one detector pass.

Boxes are xyxy pixels of the original frames; frames are 1-based, ranges inclusive.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.boxes import iou_matrix, xyxy_to_xywh
from pstrack.data.motio import MotTable
from pstrack.errors import PstrackError

# (high_score_threshold, new_track_threshold) pairs of the default sweep: new-track >= high
DEFAULT_HIGH = (0.2, 0.3, 0.4, 0.5)
DEFAULT_NEW_OFFSET = (0.0, 0.1, 0.2)
# SORT / OC-SORT: detection score cut (score in [0, 1]) x least IoU of a match (0-1); SORT
# also a new-track threshold of cut + offset
DEFAULT_SCORE = (0.2, 0.3, 0.4, 0.5)
DEFAULT_MIN_IOU = (0.1, 0.3)
DEFAULT_SORT_NEW_OFFSET = (0.0, 0.1)
# BYTE's IoU gate, for a sweep that frees it as SORT's and OC-SORT's least IoU are
# (``iou_gate=True``): first-pass ``match_max_cost``, a match needs ``IoU * score > 1 - cost``
# (0.8 is ByteTrack's: IoU * score > 0.2)
DEFAULT_BYTE_MATCH_MAX_COST = (0.8, 0.9, 0.95)


@dataclass
class Validation:
    """What a validation pass found.

    Attributes:
        frames: ``(first, last)`` the validation frames (1-based, inclusive).
        association: the chosen parameters of the association method (BYTE:
            ``high_score_threshold``, ``new_track_threshold``; see :func:`association_grid`).
        hota: HOTA (0-1) at the chosen parameters; ``summary``: all figures there.
        recall: detector recall at IoU 0.5 for detections scoring ``>= threshold``,
            keyed by the threshold as text (``'0.30'`` ...).
        sweep: one row per tried setting: its parameters and ``'HOTA'``.
        associator: the association method swept (``byte``, ``sort``, ``ocsort``).
    """

    frames: tuple[int, int]
    association: dict
    hota: float
    summary: dict
    recall: dict
    sweep: list
    associator: str = "byte"

    def to_dict(self) -> dict:
        return {"frames": list(self.frames), "association": self.association, "HOTA": self.hota,
                "summary": self.summary, "recall": self.recall, "sweep": self.sweep,
                "associator": self.associator}


def dense_detector(model, input_size, device: str = "cpu", batch_size: int = 8, flip_test: bool = False,
                   bf16: bool = False, nms_iou: float = 0.0):
    """``model`` ready to detect: itself when it is one already (has ``detect_frames``), else
    a :class:`~pstrack.model.inference.DenseInference` of it with these options (its CPU
    trace costs seconds: make one per model and reuse it over the sequences)."""
    from pstrack.model.inference import DenseInference

    if hasattr(model, "detect_frames"):
        return model
    return DenseInference(model, tuple(input_size), device, batch_size=batch_size, bf16=bf16,
                          flip_test=flip_test, nms_iou=nms_iou)


def detect_frames_of(model, seq, input_size, frames: tuple[int, int], device: str = "cpu",
                     batch_size: int = 8, step: int = 1, flip_test: bool = False,
                     bf16: bool = False, nms_iou: float = 0.0) -> dict[int, dict]:
    """Detections on frames ``first..last`` of ``seq`` (every ``step``-th of them; only
    those frames are read):
    frame -> ``{'boxes' (N, 4) xyxy frame pixels, 'scores' (N,), 'embeddings'}``. ``model``
    is a trained dense model (``flip_test``: detected with the flip test; ``bf16``: the
    CPU's bf16 path; ``nms_iou``: box NMS after decoding, 0: none;
    :class:`~pstrack.model.inference.DenseInference`) or a
    ``DenseInference`` of one."""
    detector = dense_detector(model, input_size, device, batch_size, flip_test, bf16, nms_iou)
    numbers = [k for k in seq.frame_numbers if frames[0] <= k <= frames[1]][::max(1, int(step))]
    out = {}
    for start in range(0, len(numbers), batch_size):
        chunk = numbers[start:start + batch_size]
        for k, d in zip(chunk, detector.detect_frames([seq.frame(k) for k in chunk])):
            out[k] = d
    return out


def found_gt_boxes(gt_xyxy: np.ndarray, det: dict, threshold: float, iou: float = 0.5) -> np.ndarray:
    """Per gt box of one frame (``(N, 4)`` xyxy pixels), whether a detection of ``det``
    (``boxes`` xyxy pixels, ``scores``) scoring ``>= threshold`` matches it one-to-one
    (Hungarian on IoU) with IoU ``>= iou``: ``(N,)`` bool."""
    from scipy.optimize import linear_sum_assignment

    found = np.zeros(len(gt_xyxy), bool)
    keep = det["scores"] >= threshold
    if not len(gt_xyxy) or not keep.any():
        return found
    m = iou_matrix(gt_xyxy, det["boxes"][keep])
    r, c = linear_sum_assignment(-m)
    found[r[m[r, c] >= iou]] = True
    return found


def detection_recall(dets: dict[int, dict], gt: MotTable, threshold: float, iou: float = 0.5) -> float:
    """Fraction of gt boxes (rows of ``gt`` on the frames of ``dets``) matched one-to-one
    (Hungarian on IoU) by a detection scoring ``>= threshold`` with IoU ``>= iou``."""
    found = total = 0
    for k, d in dets.items():
        g = gt.xyxy[gt.frame == k]
        total += len(g)
        found += int(found_gt_boxes(g, d, threshold, iou).sum())
    return found / max(total, 1)


def link(dets: dict[int, dict], fps: float, params: dict, associator: str = "byte",
         fill_gaps: int = 0, smooth_seconds: float = 0.0) -> MotTable:
    """An association method (``byte``, ``sort``, ``ocsort``;
    :func:`~pstrack.track.dataset.make_association`) over cached detections (frame order)
    -> tracker rows (xywh pixels); ``fill_gaps``: then fill gaps of at most that many
    frames inside each track (:func:`~pstrack.track.interpolate.fill_track_gaps`);
    ``smooth_seconds``: then smooth each track's boxes over time, a Gaussian of that
    standard deviation in seconds (:func:`~pstrack.track.smoothing.smooth_track_boxes`; 0: none)."""
    from pstrack.track.base import Detections
    from pstrack.track.dataset import make_association
    from pstrack.track.interpolate import fill_track_gaps
    from pstrack.track.smoothing import smooth_track_boxes

    tracker = make_association(associator, fps, **params)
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
    frame, ids, xyxy, scores = (a[:, 0].astype(np.int64), a[:, 1].astype(np.int64),
                                a[:, 2:6].astype(np.float32), a[:, 6].astype(np.float32))
    if fill_gaps:
        frame, ids, xyxy, scores = fill_track_gaps(frame, ids, xyxy, scores, fill_gaps)
    if smooth_seconds:
        xyxy = smooth_track_boxes(frame, ids, xyxy, smooth_seconds * fps)
    n = len(frame)
    return MotTable(frame, ids, xyxy_to_xywh(xyxy), scores, np.zeros((n, 0)), np.arange(1, n + 1))


def threshold_grid(high=DEFAULT_HIGH, offsets=DEFAULT_NEW_OFFSET) -> list[dict]:
    """BYTE threshold pairs to try: each ``high`` with ``new = min(high + offset, 0.95)``."""
    pairs = sorted({(float(h), round(min(float(h) + float(o), 0.95), 4)) for h in high for o in offsets})
    return [{"high_score_threshold": h, "new_track_threshold": n} for h, n in pairs]


def association_grid(associator: str = "byte", iou_gate: bool = False) -> list[dict]:
    """The default validation sweep of an association method: BYTE's
    :func:`threshold_grid` (the pipeline's; with ``iou_gate`` also ``match_max_cost`` in
    :data:`DEFAULT_BYTE_MATCH_MAX_COST`, 36 settings); SORT: ``score_threshold`` in :data:`DEFAULT_SCORE` x
    ``new_track_threshold`` = score + :data:`DEFAULT_SORT_NEW_OFFSET` x ``min_iou`` in
    :data:`DEFAULT_MIN_IOU` (16 settings); OC-SORT: ``score_threshold`` x ``min_iou`` (8)."""
    if associator == "byte":
        grid = threshold_grid()
        if iou_gate:
            grid = [{**g, "match_max_cost": c} for g in grid for c in DEFAULT_BYTE_MATCH_MAX_COST]
        return grid
    if associator == "sort":
        return [{"score_threshold": s, "new_track_threshold": round(min(s + o, 0.95), 4), "min_iou": m}
                for s in DEFAULT_SCORE for o in DEFAULT_SORT_NEW_OFFSET for m in DEFAULT_MIN_IOU]
    if associator == "ocsort":
        return [{"score_threshold": s, "min_iou": m} for s in DEFAULT_SCORE for m in DEFAULT_MIN_IOU]
    from pstrack.track.dataset import association_parameters

    association_parameters(associator)          # unknown name: its error
    raise PstrackError(f"no default validation grid for {associator!r}: pass grid=")


def _first_best(values: list[float]) -> int:
    """Index of the largest value (ties, within 1e-12: the first)."""
    best = 0
    for i, v in enumerate(values):
        if v > values[best] + 1e-12:
            best = i
    return best


def sweep(cached: list[tuple], frames: tuple[int, int], grid: list[dict], associator: str = "byte",
          base_params: dict | None = None, fill_gaps: int = 0,
          smooth_seconds: float = 0.0) -> tuple[dict, dict, list]:
    """Link cached detections ``[(sequence, reference table, frame -> detections)]`` with
    each setting of ``grid`` (over ``base_params``; tracks gap-filled and smoothed as in
    :func:`link`)
    and score them on ``frames``: returns
    the setting of best combined HOTA (ties: the first in grid order), its summary and one
    row per setting (its parameters and ``'HOTA'``)."""
    from pstrack.eval.metrics import combine_scores, score_sequence, summarise

    rows, summaries = [], []
    for params in grid:
        p = {**(base_params or {}), **params}
        raws = [score_sequence(gt, link(d, seq.fps, p, associator, fill_gaps, smooth_seconds),
                               frames=frames)
                for seq, gt, d in cached]
        summaries.append(summarise(combine_scores(raws)))
        rows.append({**params, "HOTA": summaries[-1]["HOTA"]})
    best = _first_best([r["HOTA"] for r in rows])
    return dict(grid[best]), summaries[best], rows


# how a sweep's rows become a choice: the best HOTA (``argmax``), or the best mean HOTA of a
# setting and its neighbours one grid step along the score-cut axis (``smoothed``)
CHOICE_RULES = ("argmax", "smoothed")
# each method's score cut: the axis ``smoothed`` averages along (grid step 0.1)
SCORE_AXIS = {"byte": "high_score_threshold", "sort": "score_threshold", "ocsort": "score_threshold"}
SCORE_STEP = 0.1


def smoothed_hota(rows: list[dict], associator: str, step: float = SCORE_STEP) -> list[float]:
    """Per row of a :func:`sweep` of ``associator`` (parameters and ``'HOTA'``, 0-1), the mean
    HOTA of that row and its neighbours on the score axis (:data:`SCORE_AXIS`): the rows whose
    other settings are the same (a new-track threshold counted as its offset from the cut)
    and whose cut differs by at most ``step``. A choice by these values prefers a setting
    whose neighbours also link well, not a lone peak of a few validation frames."""
    axis = SCORE_AXIS[associator]

    def rest(row):
        out = {k: v for k, v in row.items() if k not in (axis, "HOTA")}
        if "new_track_threshold" in out:
            out["new_track_threshold"] = round(out["new_track_threshold"] - row[axis], 4)
        return tuple(sorted(out.items()))

    keys = [rest(r) for r in rows]
    return [float(np.mean([r2["HOTA"] for r2, k2 in zip(rows, keys)
                           if k2 == k and abs(r2[axis] - r[axis]) <= step + 1e-9]))
            for r, k in zip(rows, keys)]


def choose_in_sweep(rows: list[dict], associator: str, rule: str = "argmax") -> tuple[dict, float, float]:
    """The setting a choice ``rule`` (:data:`CHOICE_RULES`) takes from a sweep's rows (ties:
    the first in grid order): ``(its parameters, its HOTA, the value the rule ranked it by)``
    (HOTA 0-1; the two values are the same for ``argmax``)."""
    if rule not in CHOICE_RULES:
        raise PstrackError(f"association choice must be one of {', '.join(CHOICE_RULES)}, not {rule!r}")
    ranked = [r["HOTA"] for r in rows] if rule == "argmax" else smoothed_hota(rows, associator)
    best = _first_best(ranked)
    params = {k: v for k, v in rows[best].items() if k != "HOTA"}
    return params, float(rows[best]["HOTA"]), float(ranked[best])


def validation_labels(seqs, frames: tuple[int, int], pseudo_dir: str | Path | None = None) -> list[tuple]:
    """``(sequence, table)`` of the labels a run may judge its choices by on ``frames``
    (1-based, inclusive): the pseudo boxes of ``pseudo_dir`` with score > 0 (a point user's
    own labels; no gt is read; sequences without a file there are left out), or, with
    ``pseudo_dir`` None, the gt boxes (a box-supervised run's). Boxes xywh pixels."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot

    a, b = frames
    out = []
    for seq in seqs:
        if pseudo_dir is None:
            ref = read_gt(seq)
        else:
            path = Path(pseudo_dir) / f"{seq.name}.txt"
            if not path.is_file():
                continue
            ref = read_mot(path, what="pseudo-box")
            ref = ref.select(ref.score > 0)
        out.append((seq, ref.select((ref.frame >= a) & (ref.frame <= b))))
    return out


def choose_associator(cached: list[tuple], frames: tuple[int, int], associators,
                      fill_gaps: int = 0, rule: str = "argmax", smooth_seconds: float = 0.0) -> tuple[str, dict]:
    """Sweep each association method of ``associators`` over its :func:`association_grid`
    on the cached detections (as :func:`sweep`, with ``fill_gaps`` and ``smooth_seconds``) and choose by ``rule``
    (:func:`choose_in_sweep`); returns the method ranked best (the first listed on ties) and,
    per method, ``{'association': its chosen parameters, 'HOTA', 'ranked_by'}`` (HOTA 0-1;
    ``ranked_by``: the value the rule ranked it by)."""
    candidates = {}
    for name in associators:
        _, _, rows = sweep(cached, frames, association_grid(name), name, fill_gaps=fill_gaps,
                           smooth_seconds=smooth_seconds)
        params, hota, ranked = choose_in_sweep(rows, name, rule)
        candidates[name] = {"association": params, "HOTA": hota, "ranked_by": ranked}
    return max(candidates, key=lambda n: candidates[n]["ranked_by"]), candidates


def validate(model, seq_gts: list[tuple], input_size, frames: tuple[int, int], device: str = "cpu",
             grid: list[dict] | None = None, recall_thresholds=(0.3, 0.4, 0.5),
             base_params: dict | None = None, associator: str = "byte") -> Validation:
    """Run the detector on the validation ``frames`` of each ``(sequence, gt table)`` in
    ``seq_gts``, sweep the thresholds of ``associator`` (``byte``, ``sort``, ``ocsort``)
    over ``grid`` (default :func:`association_grid`) and return the setting of best
    combined HOTA (ties: the first in grid order) with the detector's recall. Reads frames
    ``first..last`` only."""
    grid = grid or association_grid(associator)
    detector = dense_detector(model, input_size, device)
    cached = [(seq, gt, detect_frames_of(detector, seq, input_size, frames, device)) for seq, gt in seq_gts]
    chosen, summary, rows = sweep(cached, frames, grid, associator, base_params)
    recall = {}
    for thr in recall_thresholds:
        found = [detection_recall(d, gt, thr) * max(1, int(np.isin(gt.frame, list(d)).sum()))
                 for _, gt, d in cached]
        total = sum(max(1, int(np.isin(gt.frame, list(d)).sum())) for _, gt, d in cached)
        recall[f"{thr:.2f}"] = float(sum(found) / total)
    return Validation(tuple(frames), chosen, float(summary["HOTA"]), summary, recall, rows, associator)
