"""Settings of the query-based arm (MOTIP-style tracker trained with PS-Track).

One flat dataclass, :class:`MotipConfig`, holds the model sizes, the losses, the clip-level
training settings the model needs to know (clip length, frames with gradients, trajectory
augmentation) and the inference thresholds of the paper's appendix A. The defaults are the
paper's size (ResNet-50, 6 + 6 transformer layers, 300 queries; MOTIP's ID decoder);
``configs/motip_tiny.yaml`` shrinks everything for CPU tests.

A YAML file may hold the fields at its top level or under a ``model:`` key (the layout of a
``pstrack train`` config, where the top level holds the training schedule):
:func:`load_motip_config` reads either.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pstrack.config import dataclass_from_mapping, load_yaml_mapping
from pstrack.errors import PstrackError
from pstrack.model.detector import normalise_shared_config

BACKBONE_LEVELS = ("layer2", "layer3", "layer4")   # C3, C4, C5: the last three stages
MSDA_IMPLS = ("auto", "torch", "compiled")
ASSIGNMENTS = ("object-max", "hungarian")


@dataclass
class MotipConfig:
    """Every setting of the MOTIP arm. Units: pixels where a value is a size of the input
    image, frames for times, probabilities in [0, 1].

    Detector (Deformable DETR): ``backbone`` (torchvision ResNet name), ``pretrained``
    (``None``, ``'torchvision'`` or a state-dict path, see
    :func:`pstrack.model.backbone.load_pretrained`), ``frozen_bn`` (``None``: frozen
    exactly when pretrained), ``d_model``, ``nheads``, ``enc_layers``, ``dec_layers``,
    ``dim_feedforward``, ``dropout``, ``n_points`` (sampling points per head and level),
    ``num_feature_levels`` (>= 3: C3..C5 plus stride-2 convolutions on top),
    ``num_queries``, ``aux_loss`` (losses on every decoder layer), ``msda_impl``
    (``'auto'``: a compiled ``MultiScaleDeformableAttention`` kernel on CUDA when one is
    installed, else pure PyTorch; ``'torch'``; ``'compiled'``: the kernel or an error).

    PEWA (training only): ``use_pewa``, ``pewa_levels`` (backbone stages it modulates),
    ``pewa_sigma`` (feature cells), ``pewa_mask``, ``pewa_p``, ``pewa_hidden``.

    Losses: ``L_total = lambda_reg L_reg + lambda_cls L_cls + lambda_id L_id`` with
    ``L_reg = box_loss(...) + lambda_giou * GIoU loss`` (``box_loss`` in
    ``ugl|l1|giou``; the GIoU term weights each box by its S_joint; ``lambda_giou = 0``
    keeps L_reg the paper's single term),
    ``ugl_eps``, focal ``focal_alpha`` / ``focal_gamma`` for L_cls. Hungarian costs:
    ``match_cost_class``, ``match_cost_bbox`` (L1 on normalised cxcywh),
    ``match_cost_giou``, ``match_cost_point`` (L1 between the predicted centre and the
    point, normalised; used for objects whose pseudo box failed).

    Identity (MOTIP): ``num_id_vocabulary`` (K identity words; word K is "newborn"),
    ``id_dim``, ``id_layers``, ``id_head_dim``, ``id_ffn_ratio``, ``rel_pe_length``
    (frames of relative temporal encoding, >= clip_length and > the inference history),
    ``id_groups`` (random ID labellings of each clip per step), ``traj_occlusion_p``,
    ``traj_switch_p`` (trajectory augmentation), ``id_aux_loss`` (ID loss on every
    ID-decoder layer).

    Clips: ``clip_length`` (T frames per training clip), ``clip_max_interval`` (frames
    between sampled clip frames drawn from 1..this), ``grad_frames`` (frames of a clip
    run with gradients through the detector and given detection losses; 0 = all).

    Inference (appendix A): ``det_thresh``, ``newborn_thresh``, ``id_thresh``,
    ``miss_tolerance`` (frames a track may go unseen), ``assignment``
    (``'object-max'`` or ``'hungarian'``).
    """

    # detector
    backbone: str = "resnet50"
    pretrained: str | None = None
    frozen_bn: bool | None = None
    d_model: int = 256
    nheads: int = 8
    enc_layers: int = 6
    dec_layers: int = 6
    dim_feedforward: int = 1024
    dropout: float = 0.1
    n_points: int = 4
    num_feature_levels: int = 4
    num_queries: int = 300
    aux_loss: bool = True
    msda_impl: str = "auto"
    # PEWA
    use_pewa: bool = True
    pewa_levels: tuple[str, ...] = BACKBONE_LEVELS
    pewa_sigma: float = 3.0
    pewa_mask: str = "channel"
    pewa_p: float = 1.0
    pewa_hidden: int = 16
    # losses and matching
    box_loss: str = "ugl"
    ugl_eps: float = 0.1
    lambda_reg: float = 5.0
    lambda_cls: float = 2.0
    lambda_id: float = 1.0
    lambda_giou: float = 0.0
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    match_cost_class: float = 2.0
    match_cost_bbox: float = 5.0
    match_cost_giou: float = 2.0
    match_cost_point: float = 5.0
    # identity
    num_id_vocabulary: int = 50
    id_dim: int = 256
    id_layers: int = 6
    id_head_dim: int = 32
    id_ffn_ratio: int = 2
    rel_pe_length: int = 30
    id_groups: int = 6
    traj_occlusion_p: float = 0.5
    traj_switch_p: float = 0.5
    id_aux_loss: bool = True
    # clips
    clip_length: int = 30
    clip_max_interval: int = 4
    grad_frames: int = 4
    # inference
    det_thresh: float = 0.3
    newborn_thresh: float = 0.6
    id_thresh: float = 0.2
    miss_tolerance: int = 30
    assignment: str = "object-max"

    def __post_init__(self):
        p = normalise_shared_config(self, BACKBONE_LEVELS)
        if self.msda_impl not in MSDA_IMPLS:
            p.append(f"msda_impl {self.msda_impl!r} not in {MSDA_IMPLS}")
        if self.assignment not in ASSIGNMENTS:
            p.append(f"assignment {self.assignment!r} not in {ASSIGNMENTS}")
        for name in ("d_model", "nheads", "dec_layers", "dim_feedforward", "n_points",
                     "num_queries", "num_id_vocabulary", "id_dim", "id_layers", "id_head_dim",
                     "id_ffn_ratio", "rel_pe_length", "id_groups", "clip_length",
                     "clip_max_interval", "miss_tolerance", "pewa_hidden"):
            if getattr(self, name) < 1:
                p.append(f"{name} must be >= 1")
        for name in ("enc_layers", "grad_frames"):
            if getattr(self, name) < 0:
                p.append(f"{name} must be >= 0")
        if self.num_feature_levels < len(BACKBONE_LEVELS):
            p.append(f"num_feature_levels must be >= {len(BACKBONE_LEVELS)}")
        if self.d_model % self.nheads:
            p.append(f"d_model {self.d_model} must be divisible by nheads {self.nheads}")
        if self.d_model % 2:
            p.append("d_model must be even (sine position encoding)")
        if (self.d_model + self.id_dim) % self.id_head_dim:
            p.append(f"d_model + id_dim ({self.d_model + self.id_dim}) must be divisible by "
                     f"id_head_dim {self.id_head_dim}")
        if self.rel_pe_length < self.clip_length:
            p.append(f"rel_pe_length {self.rel_pe_length} must be >= clip_length {self.clip_length}")
        for name in ("dropout", "pewa_p", "traj_occlusion_p", "traj_switch_p", "det_thresh",
                     "newborn_thresh", "id_thresh", "focal_alpha"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                p.append(f"{name} must be in [0, 1]")
        for name in ("ugl_eps", "pewa_sigma"):
            if getattr(self, name) <= 0:
                p.append(f"{name} must be > 0")
        for name in ("lambda_reg", "lambda_cls", "lambda_id", "lambda_giou", "focal_gamma",
                     "match_cost_class", "match_cost_bbox", "match_cost_giou", "match_cost_point"):
            if getattr(self, name) < 0:
                p.append(f"{name} must be >= 0")
        if p:
            raise PstrackError("bad MOTIP config: " + "; ".join(p))

    @property
    def history_length(self) -> int:
        """Frames of trajectory history the tracker keeps: ``miss_tolerance``, capped so that
        every time gap stays inside the relative temporal encoding."""
        return min(self.miss_tolerance, self.rel_pe_length - 1)


def motip_config_from_dict(values: dict[str, Any], source: str | Path | None = None) -> MotipConfig:
    """:class:`MotipConfig` from a mapping of field values; unknown keys raise
    :class:`PstrackError` naming ``source``."""
    return dataclass_from_mapping(MotipConfig, values, source, "MOTIP settings")


def load_motip_config(yaml_path: str | Path, overrides: dict[str, Any] | None = None) -> MotipConfig:
    """Read a MOTIP config YAML: fields at the top level, or under ``model:`` (a training
    config holding the schedule at the top level). ``overrides`` (``None`` values ignored)
    replace fields."""
    path = Path(yaml_path)
    loaded = load_yaml_mapping(path)
    values = loaded.get("model") if isinstance(loaded.get("model"), dict) else loaded
    values = dict(values)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return motip_config_from_dict(values, path)
