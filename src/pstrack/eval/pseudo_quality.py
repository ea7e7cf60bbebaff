"""The quality of pseudo boxes against ground truth (mean IoU, shares, Spearman of score and IoU).

Scoring only: nothing here is used to make pseudo boxes.
"""

from __future__ import annotations

import numpy as np

from pstrack.boxes import iou_pairs
from pstrack.labels.matching import match_by_frame_id


def spearman(a, b) -> float:
    """Spearman rank correlation of two equal-length arrays (NaN if undefined)."""
    from scipy.stats import spearmanr

    a = np.asarray(a, float)
    b = np.asarray(b, float)
    if len(a) < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return float("nan")
    return float(spearmanr(a, b)[0])


def pseudo_quality(pseudo, gt) -> dict:
    """Quality of a :class:`~pstrack.labels.pseudo_boxes.PseudoTable` against a gt
    :class:`~pstrack.data.motio.MotTable` (both xywh pixels), matched by frame and id.

    Returns a dict: ``n_gt`` (gt boxes), ``n_matched``, ``n_failed`` (matched rows with
    score 0), ``mean_iou`` (over every gt box; a gt box without a pseudo box counts 0),
    ``frac_iou50`` / ``frac_iou70`` (fraction of gt boxes with IoU >= 0.5 / 0.7),
    ``spearman`` (rank correlation of ``score`` with the true IoU over matched rows),
    and the per-row arrays ``iou`` and ``score`` of the matched rows (for pooling).
    """
    ia, ib = match_by_frame_id(pseudo.frame, pseudo.id, gt.frame, gt.id)
    iou = iou_pairs(pseudo.xyxy[ia], gt.xyxy[ib]) if len(ia) else np.zeros(0, np.float32)
    score = pseudo.score[ia]
    n_gt = len(gt)
    full = np.zeros(n_gt, np.float32)
    full[ib] = iou
    return {
        "n_gt": int(n_gt),
        "n_matched": int(len(ia)),
        "n_failed": int(np.count_nonzero(score <= 0)),
        "mean_iou": float(full.mean()) if n_gt else float("nan"),
        "frac_iou50": float(np.mean(full >= 0.5)) if n_gt else float("nan"),
        "frac_iou70": float(np.mean(full >= 0.7)) if n_gt else float("nan"),
        "spearman": spearman(score, iou),
        "iou": iou,
        "score": score,
    }


def summarise(per_sequence: dict[str, dict]) -> dict:
    """Pool per-sequence :func:`pseudo_quality` results into overall figures (every gt
    box counts once; Spearman over all matched rows)."""
    n_gt = sum(r["n_gt"] for r in per_sequence.values())
    if n_gt == 0:
        return {"n_gt": 0, "n_matched": 0, "n_failed": 0, "mean_iou": float("nan"),
                "frac_iou50": float("nan"), "frac_iou70": float("nan"), "spearman": float("nan")}
    w = {k: r["n_gt"] / n_gt for k, r in per_sequence.items()}
    iou = np.concatenate([r["iou"] for r in per_sequence.values()])
    score = np.concatenate([r["score"] for r in per_sequence.values()])
    return {
        "n_gt": n_gt,
        "n_matched": sum(r["n_matched"] for r in per_sequence.values()),
        "n_failed": sum(r["n_failed"] for r in per_sequence.values()),
        "mean_iou": float(sum(w[k] * r["mean_iou"] for k, r in per_sequence.items())),
        "frac_iou50": float(sum(w[k] * r["frac_iou50"] for k, r in per_sequence.items())),
        "frac_iou70": float(sum(w[k] * r["frac_iou70"] for k, r in per_sequence.items())),
        "spearman": spearman(score, iou),
    }
