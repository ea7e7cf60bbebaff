"""Detector losses: UGL (paper section 3.4), L1 / GIoU box losses, the centre heat-map focal
loss and the identity cross-entropy. All are computed in float32 whatever the autocast
dtype of their inputs.

Box normalisation (UGL and L1): the error of each box coordinate is divided by the target
box's size along that axis, ``e = (pred - target) / (w, h, w, h)`` for xyxy boxes (w, h of
the target, at least 1 pixel). An error of 0.1 then means "a tenth of the object's width /
height" for small and large objects alike, so ``sigma_i = 1 / (S_joint_i + eps)`` is a noise
level in units of the box's own size. Because the detector predicts boxes as distances to
the four sides from one reference point, an error in ``(l, t, r, b)`` equals (up to sign)
the error in ``(x1, y1, x2, y2)``: the loss can be taken on either.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torchvision.ops import generalized_box_iou_loss

BOX_LOSSES = ("ugl", "ugl-laplace", "l1", "giou")


def _zero(*like: torch.Tensor) -> torch.Tensor:
    """A float32 zero still connected to ``like``'s graphs (so backward works on empty input)."""
    return sum((t.float().sum() * 0.0 for t in like), torch.zeros((), device=like[0].device))


def normalised_box_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``(pred - target) / (w, h, w, h)`` of the target, for ``(N, 4)`` xyxy boxes in pixels;
    returns ``(N, 4)`` float32 (unitless; w and h are clamped to >= 1 pixel)."""
    pred, target = pred.float(), target.float()
    wh = (target[:, 2:] - target[:, :2]).clamp_min(1.0)
    return (pred - target) / wh.repeat(1, 2)


def ugl_loss(pred: torch.Tensor, target: torch.Tensor, s_joint: torch.Tensor,
             eps: float = 0.1) -> torch.Tensor:
    """Uncertainty-guided Gaussian NLL of predicted boxes given pseudo boxes.

    ``mean_i( ||e_i||^2 / (2 sigma_i^2) + 0.5 log sigma_i^2 )`` with
    ``sigma_i = 1 / (S_joint_i + eps)`` and ``e_i`` the normalised box error (module doc).

    Args:
        pred: ``(N, 4)`` predicted boxes, xyxy pixels.
        target: ``(N, 4)`` pseudo boxes, xyxy pixels.
        s_joint: ``(N,)`` joint quality scores in [0, 1] (negative values are clamped to 0).
        eps: stability constant (> 0).

    Returns:
        scalar float32 tensor (0 when N == 0).
    """
    if pred.shape[0] == 0:
        return _zero(pred)
    err2 = normalised_box_error(pred, target).pow(2).sum(dim=1)
    sigma = 1.0 / (s_joint.float().clamp_min(0.0) + eps)
    sigma2 = sigma * sigma
    return (err2 / (2.0 * sigma2) + 0.5 * torch.log(sigma2)).mean()


def ugl_laplace_loss(pred: torch.Tensor, target: torch.Tensor, s_joint: torch.Tensor,
                     eps: float = 0.1) -> torch.Tensor:
    """UGL with a Laplace likelihood: ``mean_i sum_k ( |e_ik| / b_i + log(2 b_i) )`` with
    ``b_i = 1 / (S_joint_i + eps)`` and ``e`` the normalised box error (module doc).

    The same uncertainty weighting as :func:`ugl_loss`, but the gradient of each coordinate
    is ``sign(e) / b`` (L1's, scaled by the box's reliability) instead of the Gaussian's
    ``e / sigma^2``, which vanishes for the small normalised errors of a nearly right box.
    Arguments and return as :func:`ugl_loss`."""
    if pred.shape[0] == 0:
        return _zero(pred)
    err = normalised_box_error(pred, target).abs()
    b = 1.0 / (s_joint.float().clamp_min(0.0) + eps)
    return (err / b[:, None] + torch.log(2.0 * b)[:, None]).sum(dim=1).mean()


def l1_box_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``mean_i sum_k |e_ik|`` of the normalised box error (module doc) of ``(N, 4)`` xyxy
    pixel boxes; scalar float32 (0 when N == 0)."""
    if pred.shape[0] == 0:
        return _zero(pred)
    return normalised_box_error(pred, target).abs().sum(dim=1).mean()


def giou_box_loss(pred: torch.Tensor, target: torch.Tensor,
                  weights: torch.Tensor | None = None) -> torch.Tensor:
    """``mean_i w_i (1 - GIoU(pred_i, target_i))`` for ``(N, 4)`` xyxy pixel boxes (scale-free
    by construction); ``weights`` ``(N,)`` (e.g. S_joint, clamped to [0, 1]; None: all 1) scale
    each box's term, so an unreliable pseudo box pulls less, as in UGL. Scalar float32 (0 when
    N == 0)."""
    if pred.shape[0] == 0:
        return _zero(pred)
    per_box = generalized_box_iou_loss(pred.float(), target.float(), reduction="none")
    if weights is not None:
        per_box = per_box * weights.float().clamp(0.0, 1.0)
    return per_box.mean()


def box_loss(kind: str, pred: torch.Tensor, target: torch.Tensor, s_joint: torch.Tensor,
             eps: float = 0.1) -> torch.Tensor:
    """Dispatch on ``kind`` in :data:`BOX_LOSSES`; only ``'ugl'`` and ``'ugl-laplace'`` use ``s_joint``."""
    if kind == "ugl":
        return ugl_loss(pred, target, s_joint, eps)
    if kind == "ugl-laplace":
        return ugl_laplace_loss(pred, target, s_joint, eps)
    if kind == "l1":
        return l1_box_loss(pred, target)
    if kind == "giou":
        return giou_box_loss(pred, target)
    raise ValueError(f"unknown box loss {kind!r} (known: {BOX_LOSSES})")


def focal_heatmap_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 2.0,
                       beta: float = 4.0) -> torch.Tensor:
    """CenterNet's penalty-reduced pixel-wise focal loss.

    With ``p = sigmoid(logits)`` and ``y`` the Gaussian target, per cell::

        y == 1 :  -(1 - p)^alpha * log(p)
        else   :  -(1 - y)^beta * p^alpha * log(1 - p)

    summed over all cells and divided by the number of positive cells (at least 1).

    Args:
        logits: ``(B, 1, H, W)`` raw heat-map outputs.
        target: ``(B, 1, H, W)`` targets in [0, 1], exactly 1 at object cells.

    Returns:
        scalar float32 tensor.
    """
    x, y = logits.float(), target.float()
    pos = y >= 1.0 - 1e-4
    p = torch.sigmoid(x)
    pos_term = -(1.0 - p).pow(alpha) * F.logsigmoid(x)
    neg_term = -(1.0 - y).pow(beta) * p.pow(alpha) * F.logsigmoid(-x)
    total = torch.where(pos, pos_term, neg_term).sum()
    return total / pos.sum().clamp_min(1).float()


def id_loss(logits: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
    """Identity cross-entropy of ``(N, num_ids)`` logits against ``(N,)`` long class indices;
    rows with id ``-1`` are ignored; scalar float32 (0 when no row has an id)."""
    keep = ids >= 0
    if not bool(keep.any()):
        return _zero(logits)
    return F.cross_entropy(logits[keep].float(), ids[keep])
