"""Training targets of one frame (:class:`FrameLabels`), grouped by frame, and identity classes.

Both label modes build these: :mod:`pstrack.labels.point_targets` (points and pseudo boxes,
no ground truth) and :mod:`pstrack.labels.box_targets` (the box-supervised baseline).
All coordinates are frame pixels; boxes are ``xyxy``; points ``(x, y)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class FrameLabels:
    """Labels of one frame, frame pixels.

    Attributes:
        points: ``(N, 2)`` float32, the object points (x, y).
        ids: ``(N,)`` int64, track ids (the dataset maps them to identity classes).
        boxes: ``(N, 4)`` float32 xyxy; meaningless where ``box_scores <= 0``.
        box_scores: ``(N,)`` float32, S_joint in [0, 1] (1 for gt boxes; 0: no box target).
    """

    points: np.ndarray
    ids: np.ndarray
    boxes: np.ndarray
    box_scores: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, mask) -> "FrameLabels":
        return FrameLabels(self.points[mask], self.ids[mask], self.boxes[mask], self.box_scores[mask])

    def tensors(self) -> dict[str, torch.Tensor]:
        """The detector's target tensors: ``points`` ``(N, 2)``, ``ids`` ``(N,)`` long,
        ``boxes`` ``(N, 4)`` xyxy and ``box_scores`` ``(N,)``, in the labels' pixels."""
        return {"points": torch.from_numpy(self.points.astype(np.float32)).reshape(-1, 2),
                "ids": torch.from_numpy(self.ids.astype(np.int64)),
                "boxes": torch.from_numpy(self.boxes.astype(np.float32)).reshape(-1, 4),
                "box_scores": torch.from_numpy(self.box_scores.astype(np.float32))}

    def scaled(self, scale: float) -> "FrameLabels":
        """The same labels with every coordinate times ``scale``."""
        s = np.float32(scale)
        return FrameLabels(self.points * s, self.ids, self.boxes * s, self.box_scores)



def group_by_frame(frames: np.ndarray, labels: FrameLabels) -> dict[int, FrameLabels]:
    """Split ``labels`` (one row per object, ``frames`` its frame) into frame -> :class:`FrameLabels`."""
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    labels = labels.select(order)
    out: dict[int, FrameLabels] = {}
    uniq, start = np.unique(frames, return_index=True)
    bounds = list(start[1:]) + [len(frames)]
    for k, a, b in zip(uniq, start, bounds):
        out[int(k)] = labels.select(slice(a, b))
    return out



def identity_classes(labels: dict[str, dict[int, FrameLabels]]) -> dict[tuple[str, int], int]:
    """Contiguous identity classes ``0..K-1`` over the (sequence name, track id) pairs of a
    training set (sorted by name, then id). Negative track ids get no class."""
    pairs = sorted({(name, int(i)) for name, frames in labels.items()
                    for lab in frames.values() for i in lab.ids if i >= 0})
    return {p: c for c, p in enumerate(pairs)}
