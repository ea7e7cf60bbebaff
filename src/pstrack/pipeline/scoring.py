"""Where the pipeline reads ground truth, and only where the sequences have it: the
synthesised points, the pseudo boxes' quality, the tracks' scores and the detector's
recall. A sequence without gt is never scored: each function leaves it out, and says so in
one line (``log``) when none of the sequences it was given has gt.

Every gt read goes through :func:`gt_boxes`, which calls
:func:`pstrack.data.groundtruth.read_gt` through its module (the protocol tests' spy sees it).
"""

from __future__ import annotations

import numpy as np

from pstrack.data import groundtruth
from pstrack.data.motio import MotTable
from pstrack.eval.metrics import combine_scores, score_sequence, summarise
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.eval.pseudo_quality import summarise as summarise_pseudo
from pstrack.eval.validation import dense_detector, detect_frames_of, detection_recall
from pstrack.labels.pseudo_boxes import read_pseudo


def with_gt(seqs) -> list:
    """The sequences of ``seqs`` that have a gt file."""
    return [s for s in seqs if s.gt_path is not None]


def gt_boxes(seq, frames: tuple[int, int] | None = None) -> MotTable:
    """The gt boxes of ``seq`` (xywh pixels), on ``frames`` (1-based, inclusive) when given."""
    gt = groundtruth.read_gt(seq)
    if frames is not None:
        gt = gt.select((gt.frame >= frames[0]) & (gt.frame <= frames[1]))
    return gt


def pseudo_scores(seqs, files: dict, frames, log, step: str) -> dict | None:
    """Pooled quality (:func:`~pstrack.eval.pseudo_quality.summarise`) of the pseudo-box
    files ``files`` (sequence name -> path) against gt on ``frames``, over the sequences
    of ``seqs`` that have both; ``None`` (said in one line) when none has gt."""
    scored = [s for s in with_gt(seqs) if s.name in files]
    if not scored:
        log(f"[{step}] no gt in the training sequences: the pseudo boxes are not scored")
        return None
    return summarise_pseudo({s.name: pseudo_quality(read_pseudo(files[s.name]), gt_boxes(s, frames))
                             for s in scored})


def track_scores(seqs, tracks: dict, frames, log, step: str) -> tuple[dict | None, dict]:
    """``(combined, per sequence)`` TrackEval figures (:func:`~pstrack.eval.metrics.summarise`)
    of ``tracks`` (sequence name -> :class:`MotTable`) against gt on ``frames``, over the
    sequences that have gt; ``(None, {})`` when none has (said in one line)."""
    scored = with_gt(seqs)
    missing = [s.name for s in seqs if s.gt_path is None]
    if not scored:
        log(f"[{step}] no gt in {', '.join(missing)}: the tracks are not scored")
        return None, {}
    if missing:
        log(f"[{step}] no gt in {', '.join(missing)}: scored on {', '.join(s.name for s in scored)} only")
    raws = {s.name: score_sequence(gt_boxes(s), tracks[s.name], frames=frames) for s in scored}
    return summarise(combine_scores(list(raws.values()))), {n: summarise(r) for n, r in raws.items()}


def recall_on(seqs, detections: dict, threshold: float) -> float | None:
    """Detector recall (IoU 0.5, score >= ``threshold``) of ``detections`` (sequence name ->
    frame -> detections) against gt, pooled over the sequences that have gt (``None``:
    none has)."""
    found = total = 0
    for seq in with_gt(seqs):
        gt = gt_boxes(seq)
        dets = detections[seq.name]
        n = int(np.isin(gt.frame, list(dets)).sum())
        found += detection_recall(dets, gt, threshold) * n
        total += n
    return found / max(total, 1) if with_gt(seqs) else None


def fit_recall(model, input_size, seqs, fit, threshold: float, device, step: int = 4, **detect) -> float | None:
    """:func:`recall_on` of ``model`` on every ``step``-th frame of ``fit`` (1-based,
    inclusive; ``None``: all) of the sequences of ``seqs`` that have gt (a diagnostic of the
    generalisation gap, read after training; ``None``: none has gt). ``detect``: the
    :func:`~pstrack.eval.validation.detect_frames_of` options (flip test, bf16, NMS)."""
    scored = with_gt(seqs)
    detector = dense_detector(model, input_size, device, **detect) if scored else None
    dets = {s.name: detect_frames_of(detector, s, input_size, fit or (1, s.length), device, step=step)
            for s in scored}
    return recall_on(scored, dets, threshold)
