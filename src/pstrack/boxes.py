"""Box conversions and IoU. Inside pstrack boxes are float arrays ``(N, 4)``.

Formats (all in pixels unless a function says otherwise):
- ``xyxy``: left, top, right, bottom.
- ``xywh``: left, top, width, height (MOTChallenge files).
- ``cxcywh``: centre x, centre y, width, height.
"""

from __future__ import annotations

import numpy as np


def xywh_to_xyxy(boxes: np.ndarray) -> np.ndarray:
    """Top-left xywh (pixels) -> xyxy (pixels); shape ``(..., 4)`` preserved."""
    b = np.asarray(boxes, dtype=np.float32)
    return np.concatenate([b[..., :2], b[..., :2] + b[..., 2:4]], axis=-1)


def xyxy_to_xywh(boxes: np.ndarray) -> np.ndarray:
    """xyxy (pixels) -> top-left xywh (pixels); shape ``(..., 4)`` preserved."""
    b = np.asarray(boxes, dtype=np.float32)
    return np.concatenate([b[..., :2], b[..., 2:4] - b[..., :2]], axis=-1)


def xyxy_to_cxcywh(boxes: np.ndarray) -> np.ndarray:
    """xyxy (pixels) -> centre x, centre y, width, height (pixels)."""
    b = np.asarray(boxes, dtype=np.float32)
    return np.concatenate([(b[..., :2] + b[..., 2:4]) / 2, b[..., 2:4] - b[..., :2]], axis=-1)


def cxcywh_to_xyxy(boxes: np.ndarray) -> np.ndarray:
    """Centre x, centre y, width, height (pixels) -> xyxy (pixels)."""
    b = np.asarray(boxes, dtype=np.float32)
    half = b[..., 2:4] / 2
    return np.concatenate([b[..., :2] - half, b[..., :2] + half], axis=-1)


def box_area(boxes: np.ndarray) -> np.ndarray:
    """Area of xyxy boxes (pixels^2); degenerate boxes give 0."""
    b = np.asarray(boxes, dtype=np.float32)
    return np.maximum(b[..., 2] - b[..., 0], 0) * np.maximum(b[..., 3] - b[..., 1], 0)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of xyxy boxes: ``(N, 4)`` x ``(M, 4)`` -> ``(N, M)`` in [0, 1]."""
    a = np.asarray(a, dtype=np.float32).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float32).reshape(-1, 4)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)), dtype=np.float32)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.maximum(rb - lt, 0)                       # np.maximum: faster than np.clip here
    inter = wh[..., 0] * wh[..., 1]
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0).astype(np.float32)


def iou_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise IoU of matched xyxy boxes: ``(N, 4)`` and ``(N, 4)`` -> ``(N,)``."""
    a = np.asarray(a, dtype=np.float32).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float32).reshape(-1, 4)
    lt = np.maximum(a[:, :2], b[:, :2])
    rb = np.minimum(a[:, 2:], b[:, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[:, 0] * wh[:, 1]
    union = box_area(a) + box_area(b) - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0).astype(np.float32)


def clip_xyxy(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Clip xyxy boxes (pixels) into an image of ``width`` x ``height``."""
    b = np.array(boxes, dtype=np.float32, copy=True)
    b[..., 0::2] = np.clip(b[..., 0::2], 0, width)
    b[..., 1::2] = np.clip(b[..., 1::2], 0, height)
    return b
