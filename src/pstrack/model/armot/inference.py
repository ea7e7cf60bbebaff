"""An AR-MOT model's detector ready for tracking: frames in pixels, detections in frame
pixels, as :class:`~pstrack.model.inference.MotipInference`, with each detection's object
token as its embedding and the frame's image tokens under ``'frame_tokens'``."""

from __future__ import annotations

import numpy as np
import torch

from pstrack.model.transform import Letterbox


class ArmotInference:
    """``detect_frames(RGB uint8 frames) -> [{'boxes' (N, 4) float32 xyxy frame pixels,
    'scores' (N,), 'embeddings' (N, lm_dim) object tokens, 'frame_tokens' (G, lm_dim)}]``
    for every query (score floor 0, best first; the tracker thresholds). ``autocast``: the
    dtype of ``torch.autocast`` on the model's device (``None``: float32)."""

    def __init__(self, model, input_size, device: str = "cpu", autocast: torch.dtype | None = None):
        self.model = model.to(device).eval()
        self.letterbox = Letterbox(input_size)
        self.device = torch.device(device)
        self.autocast = autocast

    @torch.no_grad()
    def detect_frames(self, frames: list[np.ndarray]) -> list[dict]:
        """Detections of RGB uint8 frames, boxes in frame pixels (class doc)."""
        batch, metas = self.letterbox.images(frames)
        with torch.autocast(self.device.type, dtype=self.autocast or torch.float32,
                            enabled=self.autocast is not None):
            outputs = self.model.detect(batch.to(self.device), score_threshold=0.0)
        return [{"boxes": Letterbox.boxes_to_frame(out["boxes"].float().cpu().numpy(), meta),
                 "scores": out["scores"].float().cpu().numpy().astype(np.float32),
                 "embeddings": out["embeddings"].float().cpu().numpy(),
                 "frame_tokens": out["image_tokens"].float().cpu().numpy()}
                for out, meta in zip(outputs, metas)]
