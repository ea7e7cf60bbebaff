"""One-to-one matching of decoder queries to a frame's labelled objects (Hungarian,
:func:`scipy.optimize.linear_sum_assignment`).

Cost of query ``q`` for object ``j``::

    c_class * focal_cost(p_q)
      + c_bbox * |b_q - B_j|_1 + c_giou * (-GIoU(b_q, B_j))     if object j has a box
      + c_point * |centre(b_q) - P_j|_1                         if its pseudo box failed

``p_q`` the query's object probability, ``b_q`` its box and ``B_j`` the (pseudo / gt) box,
both normalised cxcywh for the L1 term; ``P_j`` the annotated point, normalised. An object
"has a box" when its ``box_scores`` entry is > 0 (design.md: a failed pseudo box has score
0 and keeps only its point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torchvision.ops import box_convert, generalized_box_iou


@dataclass
class MatchCosts:
    """Weights of the matching cost terms (module doc) and the focal-cost shape."""

    cls: float = 2.0
    bbox: float = 5.0
    giou: float = 2.0
    point: float = 5.0
    alpha: float = 0.25
    gamma: float = 2.0


def normalise_targets(target: dict, image_size: tuple[int, int], device) -> dict[str, torch.Tensor]:
    """Normalised copies of a frame's targets: ``points`` ``(N, 2)``, ``boxes`` ``(N, 4)``
    cxcywh and ``has_box`` ``(N,)`` bool, from pixels (points, xyxy boxes) of an input of
    ``image_size = (H, W)``. Missing ``boxes`` / ``box_scores`` mean no box for any object."""
    h, w = image_size
    pts = torch.as_tensor(target["points"], dtype=torch.float32, device=device).reshape(-1, 2)
    n = pts.shape[0]
    boxes = torch.as_tensor(target.get("boxes", torch.zeros(n, 4)), dtype=torch.float32,
                            device=device).reshape(-1, 4)
    default = torch.ones(n) if "boxes" in target else torch.zeros(n)
    scores = torch.as_tensor(target.get("box_scores", default), dtype=torch.float32,
                             device=device).reshape(-1)
    scale = torch.tensor([w, h, w, h], dtype=torch.float32, device=device)
    return {"points": pts / scale[:2], "boxes": box_convert(boxes, "xyxy", "cxcywh") / scale,
            "has_box": scores > 0}


def focal_cost(logits: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Deformable DETR's classification cost ``(Q,)`` of object logits ``(Q,)``: the focal
    loss of calling the query positive minus that of calling it negative."""
    p = logits.float().sigmoid()
    pos = alpha * (1 - p) ** gamma * -(p + 1e-8).log()
    neg = (1 - alpha) * p ** gamma * -(1 - p + 1e-8).log()
    return pos - neg


@torch.no_grad()
def match_cost(logits: torch.Tensor, boxes: torch.Tensor, target: dict[str, torch.Tensor],
               costs: MatchCosts) -> torch.Tensor:
    """``(Q, N)`` cost matrix (module doc) of one frame.

    Args:
        logits: ``(Q,)`` object logits; ``boxes``: ``(Q, 4)`` normalised cxcywh.
        target: :func:`normalise_targets` output.
    """
    boxes = boxes.float()
    c = costs.cls * focal_cost(logits, costs.alpha, costs.gamma)[:, None]
    tb, has_box = target["boxes"], target["has_box"]
    box_term = costs.bbox * torch.cdist(boxes, tb, p=1)
    pb, tbx = box_convert(boxes, "cxcywh", "xyxy"), box_convert(tb, "cxcywh", "xyxy")
    # GIoU needs well-formed target boxes; failed ones are masked out below anyway
    tbx = torch.where(has_box[:, None], tbx, torch.tensor([0.0, 0.0, 1.0, 1.0], device=tb.device))
    box_term = box_term - costs.giou * generalized_box_iou(pb, tbx)
    point_term = costs.point * torch.cdist(boxes[:, :2], target["points"], p=1)
    return c + torch.where(has_box[None, :], box_term, point_term)


@torch.no_grad()
def hungarian_match(logits: torch.Tensor, boxes: torch.Tensor, target: dict[str, torch.Tensor],
                    costs: MatchCosts) -> tuple[torch.Tensor, torch.Tensor]:
    """Matched ``(query indices, object indices)`` (long tensors of equal length, on the
    inputs' device) of one frame; every object is matched when ``Q >= N``."""
    dev = boxes.device
    n = target["points"].shape[0]
    if n == 0:
        empty = torch.zeros(0, dtype=torch.long, device=dev)
        return empty, empty
    cost = match_cost(logits.reshape(-1), boxes, target, costs)
    cost = torch.nan_to_num(cost, nan=1e6, posinf=1e6, neginf=-1e6).cpu().numpy()
    rows, cols = linear_sum_assignment(cost)
    return (torch.as_tensor(rows.astype(np.int64), device=dev),
            torch.as_tensor(cols.astype(np.int64), device=dev))
