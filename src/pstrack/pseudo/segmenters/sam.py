"""segment-anything (SAM v1) as a promptable segmenter.

The image embedding is computed once per frame (``SamPredictor.set_image``); every
object's prompt of that frame then goes into batched ``predict_torch`` calls: one for
the objects with a prior box and one for those without (SAM v1 takes a box for all
objects of a call or for none). Points (positive label 1, negatives label 0, padding
-1) and boxes (xyxy) are given in frame pixels and mapped by SAM's own
``ResizeLongestSide`` transform. The multimask output (3 candidates) is chosen by
SAM's predicted IoU plus ``prior_weight`` times the candidate box's IoU with the prior
(:func:`~pstrack.pseudo.segmenters.sam_common.choose_masks`); ``S_seg`` is SAM's
predicted IoU of the chosen mask.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult
from pstrack.pseudo.segmenters.sam_common import batch_points, choose_masks


class SamSegmenter(Segmenter):
    """SAM v1 through ``segment_anything.SamPredictor``.

    Args:
        model: a ``segment_anything.modeling.Sam`` (already built, e.g. by
            ``sam_model_registry``, or a small one for tests).
        device: torch device name.
        multimask: ask for SAM's 3 candidate masks (else 1).
        prior_weight: see :func:`~pstrack.pseudo.segmenters.sam_common.choose_masks`.
    """

    name = "sam"

    def __init__(self, model, device: str = "cpu", multimask: bool = True, prior_weight: float = 1.0):
        from segment_anything import SamPredictor

        self.device = torch.device(device)
        model = model.to(self.device).eval()
        self.predictor = SamPredictor(model)
        self.multimask = bool(multimask)
        self.prior_weight = float(prior_weight)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, device: str = "cpu", model_type: str | None = None,
                        **kwargs) -> "SamSegmenter":
        """Build SAM from a checkpoint file; ``model_type`` (``vit_h``/``vit_l``/``vit_b``)
        is read from the file name when not given (default ``vit_h``)."""
        from segment_anything import sam_model_registry

        name = Path(checkpoint).name.lower()
        if model_type is None:
            model_type = next((t for t in ("vit_b", "vit_l", "vit_h") if t in name), "vit_h")
        model = sam_model_registry[model_type](checkpoint=None)
        state = torch.load(str(checkpoint), map_location="cpu")
        model.load_state_dict(state)
        return cls(model, device=device, **kwargs)

    @torch.no_grad()
    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        """One embedding for ``image`` (RGB uint8), then batched prompts (pixels)."""
        if not prompts:
            return []
        self.predictor.set_image(image, image_format="RGB")
        size = image.shape[:2]
        tf = self.predictor.transform
        results: list[SegResult | None] = [None] * len(prompts)
        for with_box in (True, False):
            idx = [i for i, p in enumerate(prompts) if (p.box is not None) == with_box]
            if not idx:
                continue
            group = [prompts[i] for i in idx]
            coords, labels = batch_points(group)
            coords_t = tf.apply_coords_torch(torch.as_tensor(coords, device=self.device), size)
            labels_t = torch.as_tensor(labels, device=self.device)
            boxes_t = None
            if with_box:
                boxes = np.stack([p.box for p in group]).astype(np.float32)
                boxes_t = tf.apply_boxes_torch(torch.as_tensor(boxes, device=self.device), size)
            masks, scores, _ = self.predictor.predict_torch(coords_t, labels_t, boxes_t,
                                                            multimask_output=self.multimask)
            for i, res in zip(idx, choose_masks(masks, scores, group, self.prior_weight)):
                results[i] = res
        return results
