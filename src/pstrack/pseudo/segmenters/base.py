"""The one segmenter interface TFP talks to.

One call per frame: the image once, plus one :class:`Prompt` per object; back comes one
:class:`SegResult` per object. All coordinates are pixels of the full frame: points are
``(x, y)``, boxes are xyxy.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

DEFAULT_HEIGHT = 0.45          # a person's height without any size cue, share of the image height


@dataclass
class Prompt:
    """What one object of a frame is prompted with.

    Attributes:
        point: ``(2,)`` float, the positive point ``p+`` (x, y pixels).
        negatives: ``(K, 2)`` float, negative points (x, y pixels); ``K`` may be 0.
        box: ``(4,)`` float xyxy pixels, the prior box ``B_{t|t-1}``, or ``None``.
    """

    point: np.ndarray
    negatives: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    box: np.ndarray | None = None

    def __post_init__(self):
        self.point = np.asarray(self.point, dtype=np.float32).reshape(2)
        self.negatives = np.asarray(self.negatives, dtype=np.float32).reshape(-1, 2)
        if self.box is not None:
            self.box = np.asarray(self.box, dtype=np.float32).reshape(4)


@dataclass
class SegResult:
    """A segmenter's answer for one object.

    Attributes:
        box: ``(4,)`` float32 xyxy pixels, the tight box of the mask, or ``None`` when
            the segmenter found nothing usable (empty mask).
        score: the segmenter's own confidence ``S_seg`` in [0, 1].
        mask: boolean mask, or ``None``; it covers ``mask_origin`` (x, y of its top-left
            pixel in the frame) and its own shape, so a crop-based segmenter need not
            allocate a full-frame mask.
        mask_origin: ``(x0, y0)`` pixels of ``mask[0, 0]`` in the frame.
    """

    box: np.ndarray | None
    score: float
    mask: np.ndarray | None = None
    mask_origin: tuple[int, int] = (0, 0)


class Segmenter(ABC):
    """A promptable segmenter: ``segment(image, prompts) -> results``, one per prompt."""

    name: str = "segmenter"

    @abstractmethod
    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        """Segment every prompted object of one frame.

        Args:
            image: RGB uint8 ``(H, W, 3)``.
            prompts: one :class:`Prompt` per object (pixel coordinates).

        Returns:
            one :class:`SegResult` per prompt, in order.
        """

    def expected_height(self, point, image_height: int) -> float:
        """The height (pixels) this segmenter takes a person at ``point`` (x, y pixels) to have
        when the prompt has no box: the scale TFP sets its negatives' distance and the least
        mask size by before any mask is seen. By default ``DEFAULT_HEIGHT`` of the image
        height (a backend that learns the sequence's sizes gives its own)."""
        return DEFAULT_HEIGHT * float(image_height)


def mask_box(mask: np.ndarray, origin: tuple[int, int] = (0, 0)) -> np.ndarray | None:
    """Tight xyxy box (pixels, right/bottom exclusive) of a boolean mask placed at
    ``origin`` in the frame, or ``None`` for an empty mask."""
    ys = np.flatnonzero(mask.any(axis=1))
    if len(ys) == 0:
        return None
    xs = np.flatnonzero(mask.any(axis=0))
    x0, y0 = origin
    return np.array([x0 + xs[0], y0 + ys[0], x0 + xs[-1] + 1, y0 + ys[-1] + 1], dtype=np.float32)


def component_at(mask: np.ndarray, xy: tuple[float, float]) -> np.ndarray:
    """The 8-connected component of boolean ``mask`` that holds pixel ``xy`` (mask
    coordinates, x then y); if that pixel is off the mask, the component nearest to it.
    An empty mask comes back empty."""
    import cv2

    m = mask.astype(np.uint8)
    n, labels = cv2.connectedComponents(m, connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, dtype=bool)
    h, w = mask.shape
    x = int(np.clip(round(float(xy[0])), 0, w - 1))
    y = int(np.clip(round(float(xy[1])), 0, h - 1))
    lab = labels[y, x]
    if lab == 0:
        ys, xs = np.nonzero(labels)
        i = int(np.argmin((xs - x) ** 2 + (ys - y) ** 2))
        lab = labels[ys[i], xs[i]]
    return labels == lab
