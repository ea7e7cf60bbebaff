"""sam2's image predictor as a promptable segmenter.

The image embedding is computed once per frame (``SAM2ImagePredictor.set_image``) and
every object's prompt of the frame goes into **one** batched call: SAM2 takes a box as
two extra points (labels 2 and 3, top-left and bottom-right corner), so objects without
a prior get two padding points (label -1) in their place. Points are frame pixels
(positive label 1, negatives 0, padding -1), normalised by sam2's own transform. The
multimask output is chosen as for SAM v1 (predicted IoU plus ``prior_weight`` times the
IoU with the prior); ``S_seg`` is the chosen mask's predicted IoU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pstrack.errors import PstrackError
from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult
from pstrack.pseudo.segmenters.sam_common import batch_points, choose_masks

# checkpoint file name part -> sam2 model config shipped with the package
_CONFIGS = (("hiera_tiny", "hiera_t"), ("hiera_small", "hiera_s"),
            ("hiera_base_plus", "hiera_b+"), ("hiera_large", "hiera_l"))


def box_points(prompts: list[Prompt]) -> tuple[np.ndarray, np.ndarray]:
    """The prior boxes of ``prompts`` as SAM2 corner points: ``coords (B, 2, 2)`` pixels
    and ``labels (B, 2)`` (2 = top-left, 3 = bottom-right; -1 where a prompt has no
    box)."""
    coords = np.zeros((len(prompts), 2, 2), np.float32)
    labels = np.full((len(prompts), 2), -1, np.int32)
    for b, p in enumerate(prompts):
        if p.box is not None:
            coords[b] = p.box.reshape(2, 2)
            labels[b] = (2, 3)
    return coords, labels


class Sam2Segmenter(Segmenter):
    """SAM2 through ``sam2.sam2_image_predictor.SAM2ImagePredictor``.

    Args:
        model: a ``sam2.modeling.sam2_base.SAM2Base`` (built by ``build_sam2`` or a
            small one for tests).
        device: torch device name.
        multimask: ask for 3 candidate masks (else 1).
        prior_weight: see :func:`~pstrack.pseudo.segmenters.sam_common.choose_masks`.
    """

    name = "sam2"

    def __init__(self, model, device: str = "cpu", multimask: bool = True, prior_weight: float = 1.0):
        from sam2.sam2_image_predictor import SAM2ImagePredictor

        self.device = torch.device(device)
        model = model.to(self.device).eval()
        self.predictor = SAM2ImagePredictor(model)
        s = int(model.image_size)
        # the predictor's feature sizes are written for 1024-pixel models; derive them
        self.predictor._bb_feat_sizes = [(s // 4, s // 4), (s // 8, s // 8), (s // 16, s // 16)]
        self.multimask = bool(multimask)
        self.prior_weight = float(prior_weight)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, device: str = "cpu", config: str | None = None,
                        **kwargs) -> "Sam2Segmenter":
        """Build SAM2 from a checkpoint; ``config`` is sam2's model config name (e.g.
        ``configs/sam2.1/sam2.1_hiera_t.yaml``), read from the file name when not given."""
        from sam2.build_sam import build_sam2

        name = Path(checkpoint).name.lower()
        if config is None:
            part = next((short for long_, short in _CONFIGS if long_ in name), None)
            if part is None:
                raise PstrackError("cannot tell the SAM2 model from the checkpoint name; "
                                   "set sam2_config in the config file", checkpoint)
            config = (f"configs/sam2.1/sam2.1_{part}.yaml" if "2.1" in name
                      else f"configs/sam2/sam2_{part}.yaml")
        model = build_sam2(config, str(checkpoint), device=device)
        return cls(model, device=device, **kwargs)

    @torch.no_grad()
    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        """One embedding for ``image`` (RGB uint8), then one batched call (pixels)."""
        if not prompts:
            return []
        self.predictor.set_image(image)
        coords, labels = batch_points(prompts)
        bc, bl = box_points(prompts)
        coords = np.concatenate([bc, coords], axis=1)
        labels = np.concatenate([bl, labels], axis=1)
        masks, scores, _ = self.predictor.predict(coords, labels, box=None,
                                                  multimask_output=self.multimask,
                                                  normalize_coords=True)
        masks = torch.as_tensor(np.asarray(masks)).reshape(len(prompts), -1, *image.shape[:2]) > 0
        scores = torch.as_tensor(np.asarray(scores)).reshape(len(prompts), -1)
        return choose_masks(masks, scores, prompts, self.prior_weight)
