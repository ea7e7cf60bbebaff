"""SAM3's image model, prompted with points and boxes, as a promptable segmenter.

SAM3 (``pip install sam3``) answers point and box prompts with its "SAM 1 task" head: the
tracker's SAM-style prompt encoder and mask decoder on the SAM3 vision backbone's SAM2 neck,
behind ``sam3.model.sam1_task_predictor.SAM3InteractiveImagePredictor`` (the predictor
``build_sam3_image_model(enable_inst_interactivity=True)`` uses for ``predict_inst``). It
has SAM2's interface: one embedding per frame (``set_image``), then one batched call with
every object's points, a prior box as two corner points (labels 2 and 3), ``-1`` padding
(:class:`~pstrack.pseudo.segmenters.sam2.Sam2Segmenter` does the batching and the choice
among the multimask outputs).

pstrack builds only that part: ``sam3.model_builder.build_tracker(with_backbone=True)``
(the vision backbone with its SAM2 neck, the SAM heads; no text encoder, so the BPE
vocabulary the PyPI wheel does not ship is not needed) and loads the official ``sam3.pt``
layout into it: ``detector.backbone.vision_backbone.*`` -> ``backbone.vision_backbone.*``
and ``tracker.*`` -> the tracker (:func:`sam3_state_dict`). sam3 0.1.4's builder
precomputes position encodings on ``cuda``, so the released model is built on a CUDA machine
only (a small model built from the same classes runs on the CPU). Small holes are not filled
(``max_hole_area=0``, as SAM2's predictor does by default; SAM3 would need scikit-image).
"""

from __future__ import annotations

from pathlib import Path

import torch

from pstrack.errors import PstrackError
from pstrack.pseudo.segmenters.sam2 import Sam2Segmenter

_BACKBONE = "detector.backbone.vision_backbone."


def sam3_state_dict(checkpoint: dict) -> dict:
    """The weights of a ``sam3.pt`` checkpoint (``{"model": {...}}`` or the bare dict) for a
    tracker built with its backbone: the detector's vision backbone and the tracker."""
    state = checkpoint.get("model", checkpoint) if isinstance(checkpoint, dict) else None
    if not isinstance(state, dict):
        raise TypeError("not a SAM3 checkpoint (no state dict)")
    out = {}
    for key, value in state.items():
        if key.startswith(_BACKBONE):
            out["backbone.vision_backbone." + key[len(_BACKBONE):]] = value
        elif key.startswith("tracker."):
            out[key[len("tracker."):]] = value
    return out


def feature_sizes(model) -> list[tuple[int, int]]:
    """The three feature-map sizes the predictor needs for ``model`` (its image size over
    the backbone stride, times 4, 2 and 1; 288/144/72 for the released 1008-pixel model)."""
    g = int(model.image_size) // int(model.backbone_stride)
    return [(4 * g, 4 * g), (2 * g, 2 * g), (g, g)]


class Sam3Segmenter(Sam2Segmenter):
    """SAM3 through ``SAM3InteractiveImagePredictor``.

    Args:
        model: a ``sam3.model.sam3_tracking_predictor.Sam3TrackerPredictor`` with its
            backbone (from :meth:`from_checkpoint`, or a small one for tests).
        device, multimask, prior_weight: as for :class:`Sam2Segmenter`.
    """

    name = "sam3"

    def __init__(self, model, device: str = "cpu", multimask: bool = True, prior_weight: float = 1.0):
        from sam3.model.sam1_task_predictor import SAM3InteractiveImagePredictor

        if getattr(model, "backbone", None) is None:
            raise PstrackError("the SAM3 tracker has no image backbone (build it with_backbone=True)")
        self.device = torch.device(device)
        model = model.to(self.device).eval()
        self.predictor = SAM3InteractiveImagePredictor(model, max_hole_area=0.0)
        self.predictor._bb_feat_sizes = feature_sizes(model)
        self.multimask = bool(multimask)
        self.prior_weight = float(prior_weight)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, device: str = "cpu", **kwargs) -> Sam3Segmenter:
        """SAM3's point/box-prompt model from the official ``sam3.pt``."""
        from sam3.model_builder import build_tracker

        if not torch.cuda.is_available():
            raise PstrackError("SAM3's model builder (sam3 0.1.4) needs a CUDA GPU: it precomputes its "
                               "position encodings on 'cuda'; use --segmenter sam2 or grabcut on a CPU",
                               checkpoint)
        model = build_tracker(apply_temporal_disambiguation=False, with_backbone=True)
        try:
            state = sam3_state_dict(torch.load(checkpoint, map_location="cpu", weights_only=True))
        except (TypeError, RuntimeError, OSError) as exc:
            raise PstrackError(f"cannot read the SAM3 checkpoint: {exc}".splitlines()[0], checkpoint) from None
        missing, _ = model.load_state_dict(state, strict=False)
        if missing:
            raise PstrackError(f"SAM3 checkpoint lacks {len(missing)} weights of the point/box model "
                               f"(first: {missing[0]}); is it sam3.pt?", checkpoint)
        return cls(model, device=device, **kwargs)
