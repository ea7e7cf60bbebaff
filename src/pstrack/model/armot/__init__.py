"""The autoregressive arm: an AR-MOT-style tracker (Jia et al., arXiv 2601.01925, as far as
it is public; unknowns filled with the defaults of ``paper/AR-MOT-NOTES.md``) trained with
PS-Track (pseudo boxes from TFP, UGL as the box loss, PEWA on the backbone in training,
identity tags from the point tracks).

Parts: :mod:`.config` (settings), :mod:`.tokenizer` (object tokenizer, image tokens,
Region-Aware Alignment), :mod:`.sequence` (token layout and attention mask),
:mod:`.memory` (Temporal Memory Fusion and a clip's training problems), :mod:`.lm` (the
swappable causal LM), :mod:`.armot` (the whole model), :mod:`.inference` (frames in pixels
-> detections with object and image tokens). Tracking: :mod:`pstrack.track.armot_tracker`.
"""

from pstrack.model.armot.armot import (
           ARMOT,
           armot_param_groups,
           build_armot,
           load_armot,
           load_detector_weights,
)
from pstrack.model.armot.config import (
           ArmotConfig,
           armot_config_from_dict,
           load_armot_config,
)

__all__ = [
           "ARMOT",
           "ArmotConfig",
           "armot_config_from_dict",
           "armot_param_groups",
           "build_armot",
           "load_armot",
           "load_armot_config",
           "load_detector_weights",
]
