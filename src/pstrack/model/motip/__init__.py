"""The query-based arm: a MOTIP-style tracker (Deformable DETR + ID decoder) trained with
PS-Track (pseudo boxes from TFP, UGL as the box loss, PEWA on the backbone in training).

Parts: :mod:`.config` (settings), :mod:`.deformable_attention` (multi-scale deformable
attention), :mod:`.deformable_detr` (the detector), :mod:`.id_decoder` (trajectory adapter
and ID decoder), :mod:`.matcher` (Hungarian matching), :mod:`.criterion` (losses and ID
training tokens), :mod:`.motip` (the whole model). Tracking: :mod:`pstrack.track.motip_tracker`.
"""

from pstrack.model.motip.config import (
                                                      MotipConfig,
                                                      load_motip_config,
                                                      motip_config_from_dict,
)
from pstrack.model.motip.deformable_attention import (
                                                      MSDeformAttn,
                                                      compiled_kernel,
                                                      ms_deform_attn,
                                                      ms_deform_attn_torch,
)
from pstrack.model.motip.id_decoder import IDDecoder, TrajectoryAdapter
from pstrack.model.motip.motip import MOTIP, build_motip, load_motip, motip_param_groups

__all__ = ["MOTIP", "IDDecoder", "MSDeformAttn", "MotipConfig", "TrajectoryAdapter",
           "build_motip", "compiled_kernel", "load_motip", "load_motip_config",
           "motip_config_from_dict", "motip_param_groups", "ms_deform_attn",
           "ms_deform_attn_torch"]
