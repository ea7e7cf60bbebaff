"""The image transform of every model: the letterbox (frame pixels <-> network input pixels).

A frame of ``w x h`` pixels becomes a network input of ``input_size = (H, W)`` pixels
(multiples of 32) by one uniform scale ``s = min(H / h, W / w)`` (the frame resized to
``round(w s) x round(h s)`` with area interpolation) and a centred, integer padding
``pad = (pad_x, pad_y)`` filled with grey :data:`PAD_VALUE`. A frame pixel coordinate ``u``
maps to ``u * s + pad``. :class:`Letterbox` holds the two directions for a batch of frames;
the models' ``detect_frames`` use it, so callers pass frames in pixels and get boxes in frame
pixels; the training samples use the same steps (:func:`letterbox_params`,
:func:`resize_frame`), so that training and tracking see the same pixels.

Boxes are ``xyxy``, points ``(x, y)``, all pixels; continuous coordinates put pixel ``i`` on
``[i, i + 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from pstrack.errors import PstrackError

DEFAULT_INPUT_SIZE = (288, 384)   # H x W: 4:3, multiples of 32, cheap enough for CPU training



PAD_VALUE = 114                   # grey of the letterbox padding (uint8)



def check_input_size(input_size) -> tuple[int, int]:
    """``(H, W)`` as ints; both must be positive multiples of 32 (the detector's stride)."""
    try:
        h, w = (int(v) for v in input_size)
    except (TypeError, ValueError):
        raise PstrackError(f"input_size must be two integers (H, W), got {input_size!r}") from None
    if h <= 0 or w <= 0 or h % 32 or w % 32:
        raise PstrackError(f"input_size (H, W) must be positive multiples of 32, got {h}x{w}")
    return h, w



def letterbox_params(width: int, height: int, input_size) -> tuple[float, tuple[int, int], tuple[int, int]]:
    """Letterbox of a ``width x height`` frame into ``input_size = (H, W)``.

    Returns ``(scale, pad, size)``: frame pixels times ``scale`` plus ``pad = (pad_x, pad_y)``
    are input pixels; ``size = (w', h')`` is the resized frame's size in input pixels.
    """
    H, W = check_input_size(input_size)
    scale = min(H / height, W / width)
    nw, nh = min(W, max(1, round(width * scale))), min(H, max(1, round(height * scale)))
    return scale, ((W - nw) // 2, (H - nh) // 2), (nw, nh)



def resize_frame(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an RGB uint8 frame to ``size = (w', h')`` pixels (area interpolation when
    shrinking, bilinear when enlarging)."""
    h, w = rgb.shape[:2]
    if (w, h) == tuple(size):
        return np.ascontiguousarray(rgb)
    interp = cv2.INTER_AREA if size[0] < w else cv2.INTER_LINEAR
    return cv2.resize(rgb, tuple(int(v) for v in size), interpolation=interp)



def place_on_canvas(img: np.ndarray, input_size, pad: tuple[int, int]) -> np.ndarray:
    """Put a resized uint8 frame on a grey ``(H, W, 3)`` canvas at offset ``pad``."""
    H, W = input_size
    canvas = np.full((H, W, 3), PAD_VALUE, np.uint8)
    h, w = img.shape[:2]
    canvas[pad[1]:pad[1] + h, pad[0]:pad[0] + w] = img
    return canvas



def to_tensor(canvas: np.ndarray) -> torch.Tensor:
    """uint8 ``(H, W, 3)`` RGB -> float ``(3, H, W)`` in [0, 1] (``x / 255``, as the trainer does)."""
    chw = np.ascontiguousarray(canvas.transpose(2, 0, 1)).astype(np.float32)
    return torch.from_numpy(chw / np.float32(255.0))



def prepare_image(rgb: np.ndarray, input_size=DEFAULT_INPUT_SIZE) -> tuple[torch.Tensor, float, tuple[int, int]]:
    """A frame (RGB uint8 ``(h, w, 3)``) as the network input.

    Returns ``(tensor, scale, pad)``: ``tensor`` float ``(3, H, W)`` RGB in [0, 1];
    input pixel = frame pixel * ``scale`` + ``pad`` (``pad = (pad_x, pad_y)``, pixels).
    Undo it on predicted boxes with :func:`boxes_to_frame`.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise PstrackError(f"prepare_image wants an RGB uint8 (h, w, 3) frame, got {rgb.dtype} {rgb.shape}")
    input_size = check_input_size(input_size)
    scale, pad, size = letterbox_params(rgb.shape[1], rgb.shape[0], input_size)
    canvas = place_on_canvas(resize_frame(rgb, size), input_size, pad)
    return to_tensor(canvas), scale, pad



def boxes_to_frame(xyxy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """xyxy boxes in input pixels -> xyxy boxes in frame pixels (inverse of the letterbox)."""
    b = np.asarray(xyxy, dtype=np.float32).reshape(-1, 4)
    off = np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)
    return (b - off) / np.float32(scale)



def boxes_to_input(xyxy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """xyxy boxes in frame pixels -> xyxy boxes in input pixels (the letterbox)."""
    b = np.asarray(xyxy, dtype=np.float32).reshape(-1, 4)
    off = np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)
    return b * np.float32(scale) + off



def points_to_input(xy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """``(N, 2)`` points in frame pixels -> input pixels (the letterbox)."""
    p = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    return p * np.float32(scale) + np.array(pad, np.float32)



@dataclass(frozen=True)
class FrameMeta:
    """Where one frame lies on the network input: ``input = frame * scale + pad`` (pixels),
    and the frame's ``(width, height)`` in pixels."""

    scale: float
    pad: tuple[int, int]
    size: tuple[int, int]


class Letterbox:
    """The letterbox of :func:`prepare_image` for batches: frames (RGB uint8, pixels) to a
    network batch, and boxes on the network input back to frame pixels."""

    def __init__(self, input_size=DEFAULT_INPUT_SIZE):
        self.input_size = check_input_size(input_size)

    def images(self, frames: list[np.ndarray]) -> tuple[torch.Tensor, list[FrameMeta]]:
        """RGB uint8 ``(h, w, 3)`` frames -> float ``(B, 3, H, W)`` in [0, 1] and one
        :class:`FrameMeta` per frame."""
        tensors, metas = [], []
        for rgb in frames:
            t, scale, pad = prepare_image(rgb, self.input_size)
            tensors.append(t)
            metas.append(FrameMeta(scale, pad, (rgb.shape[1], rgb.shape[0])))
        return torch.stack(tensors), metas

    @staticmethod
    def boxes_to_frame(xyxy, meta: FrameMeta) -> np.ndarray:
        """xyxy boxes in input pixels -> xyxy float32 boxes in frame pixels, clipped to the frame."""
        boxes = boxes_to_frame(xyxy, meta.scale, meta.pad)
        w, h = meta.size
        boxes[:, 0::2] = np.clip(boxes[:, 0::2], 0, w)
        boxes[:, 1::2] = np.clip(boxes[:, 1::2], 0, h)
        return boxes.astype(np.float32)
