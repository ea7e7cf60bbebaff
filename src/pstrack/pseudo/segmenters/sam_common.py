"""What SAM v1 and SAM2 share: prompt batching and the choice among multimask outputs."""

from __future__ import annotations

import numpy as np
import torch

from pstrack.boxes import iou_matrix
from pstrack.pseudo.segmenters.base import Prompt, SegResult


def batch_points(prompts: list[Prompt]) -> tuple[np.ndarray, np.ndarray]:
    """Point prompts of several objects as one batch.

    Returns ``coords (B, 1 + K, 2)`` float32 pixels and ``labels (B, 1 + K)`` int32: the
    positive point first (label 1), then the negatives (label 0), padded to the largest
    ``K`` with label -1 (SAM's "not a point").
    """
    k = max((len(p.negatives) for p in prompts), default=0)
    coords = np.zeros((len(prompts), 1 + k, 2), np.float32)
    labels = np.full((len(prompts), 1 + k), -1, np.int32)
    for b, p in enumerate(prompts):
        coords[b, 0] = p.point
        labels[b, 0] = 1
        n = len(p.negatives)
        coords[b, 1:1 + n] = p.negatives
        labels[b, 1:1 + n] = 0
    return coords, labels


def masks_to_boxes(masks: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """``(..., H, W)`` bool masks -> xyxy pixel boxes ``(..., 4)`` (right/bottom
    exclusive) and ``(...)`` bool non-empty flags."""
    h, w = masks.shape[-2:]
    rows = masks.any(dim=-1)
    cols = masks.any(dim=-2)
    ar_h = torch.arange(h, device=masks.device)
    ar_w = torch.arange(w, device=masks.device)
    big = h + w
    y0 = torch.where(rows, ar_h, big).min(dim=-1).values
    y1 = torch.where(rows, ar_h, -1).max(dim=-1).values + 1
    x0 = torch.where(cols, ar_w, big).min(dim=-1).values
    x1 = torch.where(cols, ar_w, -1).max(dim=-1).values + 1
    boxes = torch.stack([x0, y0, x1, y1], dim=-1).float().cpu().numpy()
    return boxes, rows.any(dim=-1).cpu().numpy()


def choose_masks(masks: torch.Tensor, scores: torch.Tensor, prompts: list[Prompt],
                 prior_weight: float = 1.0) -> list[SegResult]:
    """Pick one of each object's candidate masks.

    Args:
        masks: ``(B, C, H, W)`` bool candidate masks (C = 1 or 3).
        scores: ``(B, C)`` the model's predicted IoU of each candidate.
        prompts: the ``B`` prompts (their prior boxes steer the choice).
        prior_weight: weight of ``IoU(mask box, prior box)`` added to the predicted
            score when the prompt has a prior.

    Returns one :class:`SegResult` per object: the candidate with the highest
    ``score + prior_weight * IoU(box, prior)`` (empty candidates never win); its box,
    its predicted score clipped into [0, 1] as ``S_seg`` and its mask.
    """
    boxes, nonempty = masks_to_boxes(masks)
    sc = scores.detach().float().cpu().numpy()
    out = []
    for b, p in enumerate(prompts):
        value = sc[b].astype(np.float64).copy()
        if p.box is not None:
            value = value + prior_weight * iou_matrix(boxes[b], p.box[None])[:, 0]
        value[~nonempty[b]] = -np.inf
        c = int(np.argmax(value))
        if not np.isfinite(value[c]):
            out.append(SegResult(None, 0.0))
            continue
        out.append(SegResult(boxes[b, c].astype(np.float32), float(np.clip(sc[b, c], 0.0, 1.0)),
                             masks[b, c].cpu().numpy(), (0, 0)))
    return out
