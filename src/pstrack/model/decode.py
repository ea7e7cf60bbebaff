"""Dense head outputs -> per-image detections (boxes, scores, embeddings), batched.

Peaks are cells whose heat-map score equals the maximum of its 3x3 neighbourhood (max-pool
NMS); the ``k`` best peaks of each image are kept, then those scoring at least ``threshold``.
A peak at cell ``(row, col)`` has its reference point at the cell centre
``((col + 0.5) * stride, (row + 0.5) * stride)`` pixels, and its box is that point minus /
plus the predicted side distances.

:func:`merge_mirrored` fuses the outputs of an image and of its mirror image (the flip test
of CenterNet-style detectors) before decoding. :func:`suppress_overlaps` is a greedy box
NMS on decoded detections: two peaks on one object (cells at least 2 apart) both decode.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def gather_cells(maps: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Values of ``maps`` ``(B, C, H, W)`` at flat cell indices ``index`` ``(B, K)``
    (``row * W + col``) -> ``(B, K, C)``."""
    b, c = maps.shape[:2]
    flat = maps.reshape(b, c, -1)
    return flat.gather(2, index.unsqueeze(1).expand(b, c, index.shape[1])).transpose(1, 2)


def cell_centres(index: torch.Tensor, width: int, stride: float) -> torch.Tensor:
    """Pixel ``(x, y)`` of the centres of flat cell indices ``(B, K)`` on a map ``width``
    cells wide -> ``(B, K, 2)`` float32."""
    col = (index % width).float()
    row = torch.div(index, width, rounding_mode="floor").float()
    return torch.stack([(col + 0.5) * stride, (row + 0.5) * stride], dim=-1)


def ltrb_to_xyxy(centres: torch.Tensor, ltrb: torch.Tensor) -> torch.Tensor:
    """Boxes from reference points ``(..., 2)`` and side distances ``(..., 4)`` (pixels) ->
    ``(..., 4)`` xyxy pixels."""
    return torch.cat([centres - ltrb[..., :2], centres + ltrb[..., 2:]], dim=-1)


def merge_mirrored(out: dict[str, torch.Tensor], mirrored: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Dense outputs of a batch fused with those of the same batch mirrored left-right
    (``images.flip(-1)``), cell by cell: the mean of the two heat-map probabilities (returned
    as logits), the mean of the side distances with the mirror's left and right swapped
    (pixels), and the sum of the embeddings (:func:`decode_detections` L2-normalises them).
    Both dicts hold ``'heatmap'`` ``(B, 1, h, w)`` logits, ``'ltrb'`` ``(B, 4, h, w)`` and
    ``'embedding'`` ``(B, D, h, w)`` (or None in both); the result is float32."""
    back = {k: None if v is None else v.float().flip(-1) for k, v in mirrored.items()}
    prob = (torch.sigmoid(out["heatmap"].float()) + torch.sigmoid(back["heatmap"])) / 2
    emb = out.get("embedding")
    return {"heatmap": torch.logit(prob.clamp(1e-6, 1 - 1e-6)),
            "ltrb": (out["ltrb"].float() + back["ltrb"][:, [2, 1, 0, 3]]) / 2,
            "embedding": None if emb is None else emb.float() + back["embedding"]}


# IoU above which a greedy box NMS drops the lower-scoring of two decoded detections
# (0: no NMS, every 3x3 peak is a detection)
DEFAULT_NMS_IOU = 0.0


def check_nms_iou(iou) -> float:
    """``iou`` as a float in [0, 1) (0: no NMS); anything else raises ``ValueError``."""
    if isinstance(iou, bool) or not isinstance(iou, (int, float)) or not 0.0 <= float(iou) < 1.0:
        raise ValueError(f"the NMS IoU must be a number in [0, 1) (0: none), got {iou!r}")
    return float(iou)


def suppress_overlaps(boxes: torch.Tensor, scores: torch.Tensor, iou: float) -> torch.Tensor:
    """Indices (best score first) of the detections a greedy NMS keeps: a detection is
    dropped when its box overlaps a better-scoring kept one with IoU > ``iou`` (in (0, 1)).
    ``boxes`` ``(N, 4)`` xyxy in any pixels (the IoU does not change under a uniform scale
    and shift, so input and frame pixels give the same answer), ``scores`` ``(N,)``."""
    from torchvision.ops import nms

    return nms(boxes.float(), scores.float(), check_nms_iou(iou))


@torch.no_grad()
def decode_detections(heatmap_logits: torch.Tensor, ltrb: torch.Tensor, embedding: torch.Tensor,
                      stride: float, image_size: tuple[int, int], k: int = 100,
                      threshold: float = 0.05) -> list[dict[str, torch.Tensor]]:
    """Decode a batch of dense outputs.

    Args:
        heatmap_logits: ``(B, 1, h, w)`` logits.
        ltrb: ``(B, 4, h, w)`` side distances in input pixels.
        embedding: ``(B, D, h, w)`` raw embeddings, or None (then ``'embeddings'`` is None).
        stride: input pixels per cell.
        image_size: ``(H, W)`` of the input tensor; boxes are clipped to it.
        k: at most this many detections per image; ``threshold``: minimum score.

    Returns:
        per image ``{'boxes': (N, 4) xyxy input pixels, 'scores': (N,) in [0, 1] sorted
        descending, 'embeddings': (N, D) L2-normalised or None}`` (float32).
    """
    heat = torch.sigmoid(heatmap_logits.float())
    b, _, h, w = heat.shape
    peak = F.max_pool2d(heat, 3, stride=1, padding=1) == heat
    heat = (heat * peak).reshape(b, -1)
    scores, index = heat.topk(min(k, h * w), dim=1)                      # (B, K)
    boxes = ltrb_to_xyxy(cell_centres(index, w, stride), gather_cells(ltrb.float(), index))
    hh, ww = image_size
    boxes[..., 0::2] = boxes[..., 0::2].clamp(0, ww)
    boxes[..., 1::2] = boxes[..., 1::2].clamp(0, hh)
    emb = None if embedding is None else F.normalize(gather_cells(embedding.float(), index), dim=-1)
    keep = scores >= threshold
    return [{"boxes": boxes[i][keep[i]], "scores": scores[i][keep[i]],
             "embeddings": None if emb is None else emb[i][keep[i]]} for i in range(b)]
