"""Settings of the autoregressive arm (AR-MOT-style tracker trained with PS-Track).

:class:`ArmotConfig` extends :class:`~pstrack.model.motip.MotipConfig`: the detector
(Deformable DETR), PEWA, the detection losses, the clip settings and the inference
thresholds are the MOTIP arm's fields with the same meaning; the fields added here are the
object tokenizer, image tokens, Region-Aware Alignment, Temporal Memory Fusion and the
language model. Of the MOTIP identity fields, ``num_id_vocabulary`` (K slot tokens),
``id_groups`` (random slot labellings per clip and step), ``traj_occlusion_p`` (drop an
object from the history over a random span) and ``traj_switch_p`` (swap history slots)
are used; ``id_dim``, ``id_layers``, ``id_head_dim``, ``id_ffn_ratio``, ``id_aux_loss`` and
``assignment`` belong to MOTIP's ID decoder and are ignored.

Every default marked [D] in ``paper/AR-MOT-NOTES.md`` is a field here (see the class doc).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pstrack.config import dataclass_from_mapping, load_yaml_mapping
from pstrack.errors import PstrackError
from pstrack.model.motip.config import MotipConfig

OBJECT_ORDERS = ("score", "random")


@dataclass
class ArmotConfig(MotipConfig):
    """Every setting of the AR-MOT arm (the inherited fields: :class:`MotipConfig`).

    Tokens (all of width ``lm_dim``): ``image_grid`` (the C5 map of the encoder memory is
    average-pooled to at most ``image_grid x image_grid`` image tokens, then a 2-layer MLP
    projector; notes: 16), ``box_frequencies`` (sine frequencies per box coordinate of the
    box embedding). The object adapter is an MLP ``d_model -> lm_dim -> lm_dim``.

    Region-Aware Alignment: ``raa`` on/off (one residual cross-attention block from each
    object token to the image tokens whose cells overlap its box, plus a RoIAlign feature of
    its box added; notes' default), ``raa_roi_size`` (RoIAlign output cells per side).

    Temporal Memory Fusion: ``memory_frames`` (T: frames whose (object token, ID) pairs are
    context; notes: 8), ``fuse_decay`` (EMA decay of the fused token of a track unseen for
    more than T frames, kept until ``miss_tolerance``; notes: 0.9).

    Language model: ``lm_path`` (``None``: a causal decoder-only transformer trained from
    scratch, ``lm_layers`` x ``lm_dim`` with ``lm_heads`` heads, RoPE (base ``rope_base``),
    FFN ``lm_ffn_ratio`` x width, ``lm_dropout``; a folder: a local Hugging Face causal LM,
    read with ``local_files_only``, its hidden size bridged by linear layers when it is not
    ``lm_dim``), ``lora_r`` (> 0: LoRA adapters of rank r through ``peft`` on
    ``lora_targets``, base weights frozen; 0: the whole LM is trained), ``lora_alpha``,
    ``lora_dropout``. ``id_channels`` (> 0: the slot / ID embeddings on their own last
    channels of the LM's input and the ID head reading those of its output, a concatenation
    as in the MOTIP arm's ID decoder; 0: summed over the full width, the notes' reading).

    Training: ``freeze_detector`` (the notes freeze a pretrained D-DETR; here the detector
    is trained with PS-Track's losses unless this is set), ``object_order`` (order of a
    frame's objects in the sequence: ``'score'``, the detector's score, best first, as at
    inference; or ``'random'``).
    """

    # tokens
    image_grid: int = 16
    box_frequencies: int = 16
    # Region-Aware Alignment
    raa: bool = True
    raa_roi_size: int = 2
    # Temporal Memory Fusion
    memory_frames: int = 8
    fuse_decay: float = 0.9
    # language model
    lm_path: str | None = None
    lm_dim: int = 512
    lm_layers: int = 6
    lm_heads: int = 8
    lm_ffn_ratio: int = 4
    lm_dropout: float = 0.0
    rope_base: float = 10000.0
    lora_r: int = 0
    lora_alpha: float = 16.0
    lora_dropout: float = 0.05
    lora_targets: tuple[str, ...] = ("q_proj", "v_proj")
    # id_channels > 0: the LM inputs are a concatenation, as the MOTIP arm's ID decoder's: the
    # token features (plus type and gap embeddings) on the first lm_dim - id_channels
    # channels, the slot / ID embedding alone on the last id_channels, and the ID head reads
    # those last channels of the LM's output; 0: all of them summed over the full width
    id_channels: int = 0
    # training
    freeze_detector: bool = False
    object_order: str = "score"

    def __post_init__(self):
        self.lora_targets = tuple(str(v) for v in self.lora_targets)
        super().__post_init__()
        p = []
        for name in ("image_grid", "box_frequencies", "raa_roi_size", "memory_frames", "lm_dim",
                     "lm_layers", "lm_heads", "lm_ffn_ratio"):
            if getattr(self, name) < 1:
                p.append(f"{name} must be >= 1")
        if not 0 <= self.id_channels < self.lm_dim:
            p.append(f"id_channels must be in [0, lm_dim {self.lm_dim})")
        if self.lm_dim % self.lm_heads or (self.lm_dim // max(self.lm_heads, 1)) % 2:
            p.append(f"lm_dim {self.lm_dim} must split into {self.lm_heads} heads of even width (RoPE)")
        if self.d_model % 4:
            p.append(f"d_model {self.d_model} must be a multiple of 4 (the image tokens' 2-D sine position)")
        if not 0.0 < self.fuse_decay < 1.0:
            p.append("fuse_decay must be in (0, 1)")
        if not 0.0 <= self.lm_dropout < 1.0 or not 0.0 <= self.lora_dropout < 1.0:
            p.append("lm_dropout and lora_dropout must be in [0, 1)")
        if self.lora_r < 0:
            p.append("lora_r must be >= 0")
        if self.lora_r and self.lm_path is None:
            p.append("lora_r needs lm_path (LoRA adapts a Hugging Face LM; the scratch LM trains fully)")
        if self.object_order not in OBJECT_ORDERS:
            p.append(f"object_order {self.object_order!r} not in {OBJECT_ORDERS}")
        if self.memory_frames > self.miss_tolerance:
            p.append(f"memory_frames {self.memory_frames} must be <= miss_tolerance {self.miss_tolerance}")
        if p:
            raise PstrackError("bad AR-MOT config: " + "; ".join(p))

    @property
    def new_token(self) -> int:
        """Index of ``<new>`` in the ID vocabulary (= K; slots are 0..K-1)."""
        return self.num_id_vocabulary


def armot_config_from_dict(values: dict[str, Any], source: str | Path | None = None) -> ArmotConfig:
    """:class:`ArmotConfig` from a mapping of field values; unknown keys raise
    :class:`PstrackError` naming ``source``."""
    return dataclass_from_mapping(ArmotConfig, values, source, "AR-MOT settings")


def load_armot_config(yaml_path: str | Path, overrides: dict[str, Any] | None = None) -> ArmotConfig:
    """Read an AR-MOT config YAML: fields at the top level, or under ``model:`` (a training
    config). ``overrides`` (``None`` values ignored) replace fields."""
    path = Path(yaml_path)
    loaded = load_yaml_mapping(path)
    values = dict(loaded.get("model") if isinstance(loaded.get("model"), dict) else loaded)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return armot_config_from_dict(values, path)
