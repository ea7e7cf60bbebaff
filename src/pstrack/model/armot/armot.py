"""The AR-MOT arm as one module: the MOTIP arm's Deformable DETR as the object tokenizer's
detector, image tokens, Region-Aware Alignment, Temporal Memory Fusion and a causal LM that
emits one ID token per object, trained with PS-Track's losses on clips.

Contract (as :class:`~pstrack.model.motip.MOTIP`'s):

- ``model.train(); losses = model(clip_images, clip_targets)`` -> ``{'loss', 'loss_cls',
  'loss_reg', 'loss_id'}`` float32 scalars, ``loss = lambda_reg * loss_reg + lambda_cls *
  loss_cls + lambda_id * loss_id``; clips and targets exactly as for MOTIP (pixels of the
  input tensor; ``ids`` the identity tags, from the point tracks in points mode).
- ``model.eval(); dets = model(images)`` -> per image ``{'boxes' (N, 4) xyxy pixels,
  'scores' (N,), 'embeddings' (N, lm_dim) object tokens, 'image_tokens' (G, lm_dim)}``
  (best first). The LM's inference is :class:`pstrack.track.armot_tracker.ArmotTracker`.

Training step per clip: ``grad_frames`` random frames run the detector with gradients and
get the detection losses (focal L_cls; L_reg = UGL on pseudo boxes weighted by S_joint in
points mode, L1 + GIoU on gt boxes in box mode); PEWA modulates the backbone in training
only. Every frame's queries are Hungarian-matched to the labelled objects; the matched
queries (with their detached predicted boxes) become object tokens, the frames' C5 encoder
memory becomes image tokens, and :func:`~pstrack.model.armot.memory.clip_problems` builds
the teacher-forced problems of frames 1..T-1; L_id is the next-token cross-entropy at the
object positions (AR-MOT's ``sum_j log p(ID_j | prefix)``, averaged over objects).
``freeze_detector`` trains only the tokenizer, alignment and LM (no detection losses).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from pstrack.errors import PstrackError
from pstrack.model.armot.config import ArmotConfig, armot_config_from_dict
from pstrack.model.armot.lm import build_lm
from pstrack.model.armot.memory import clip_problems
from pstrack.model.armot.sequence import (
    KIND_FUSED,
    KIND_ID,
    KIND_MEMORY,
    NUM_KINDS,
    Batch,
    FrameProblem,
    assemble,
    attention_mask,
)
from pstrack.model.armot.tokenizer import (
    ImageTokenizer,
    ObjectTokenizer,
    RegionAwareAlignment,
)
from pstrack.model.backbone import load_model_weights
from pstrack.model.detector import check_images
from pstrack.model.motip.config import BACKBONE_LEVELS
from pstrack.model.motip.criterion import (
    clip_objects,
    detection_losses,
    frame_targets,
    match_costs,
    match_layer,
)
from pstrack.model.motip.deformable_detr import DeformableDETR
from pstrack.model.motip.motip import motip_param_groups, split_clip_batch

EVAL_SCORE_FLOOR = 0.05
# the AR-MOT modules around the Deformable DETR (first name part of their parameters): every
# other tensor is the detector's, named as in the MOTIP arm, so one arm's detector loads in
# the other's
TRACKING_PARTS = ("object_tokenizer", "image_tokenizer", "raa", "lm", "id_embed", "gap_embed",
                  "type_embed", "id_head")
NO_GRAD_CHUNK = 8
C5_LEVEL = len(BACKBONE_LEVELS) - 1          # index of C5 among the encoder's levels


class ARMOT(DeformableDETR):
    """Deformable DETR + AR-MOT's tokenizers and LM (module doc). Parameter names: the
    detector's, plus ``object_tokenizer.*``, ``image_tokenizer.*``, ``raa.*``, ``lm.*``,
    ``id_embed``, ``gap_embed``, ``type_embed``, ``id_head``."""

    def __init__(self, cfg: ArmotConfig | None = None):
        cfg = ArmotConfig() if cfg is None else cfg
        super().__init__(cfg)
        if cfg.freeze_detector:
            for p in self.parameters():
                p.requires_grad_(False)
        d, k = cfg.lm_dim, cfg.num_id_vocabulary
        self.object_tokenizer = ObjectTokenizer(cfg.d_model, d, cfg.box_frequencies)
        self.image_tokenizer = ImageTokenizer(cfg.d_model, d, cfg.image_grid)
        self.raa = RegionAwareAlignment(cfg.d_model, d, cfg.lm_heads, cfg.raa_roi_size) if cfg.raa else None
        self.lm = build_lm(cfg)
        self.id_embed = nn.Embedding(k + 1, d)                  # K slots + <new>
        self.gap_embed = nn.Embedding(cfg.miss_tolerance + 1, d)
        self.type_embed = nn.Embedding(NUM_KINDS, d)
        c = cfg.id_channels
        self.id_head = nn.Linear(c or d, k + 1)
        if c:   # content on the first d - c channels, the slot on the last c (a concatenation)
            self.register_buffer("content_mask", (torch.arange(d) < d - c).float(), persistent=False)
        # embeddings at unit scale (torch's default N(0, 1)), as the layer-normed object and
        # image tokens they are added to: a slot must not drown in the token it tags
        self.costs = match_costs(cfg)

    @property
    def new_token(self) -> int:
        """Index of ``<new>`` (= K)."""
        return self.cfg.num_id_vocabulary

    def forward(self, images: torch.Tensor, targets: list[list[dict]] | None = None):
        """Train mode: clip losses (``targets`` required). Eval mode: detections."""
        if self.training:
            if targets is None:
                raise PstrackError("AR-MOT in train mode needs clip targets (call model.eval() "
                                   "for detections)")
            return self.clip_losses(images, targets)
        return self.detect(images)

    # ------------------------------------------------------------------ tokens
    def frame_outputs(self, images: torch.Tensor, points: list[torch.Tensor] | None = None) -> dict:
        """The detector's raw outputs (:meth:`decode`) plus ``fmap``: the C5 level of the
        encoder memory, ``(B, d_model, h, w)``."""
        memory, shapes = self.encode(self.features(images, points))
        out = self.decode(memory, shapes)
        offset = sum(h * w for h, w in shapes[:C5_LEVEL])
        h, w = shapes[C5_LEVEL]
        out["fmap"] = memory[:, offset:offset + h * w].transpose(1, 2).reshape(memory.shape[0], -1, h, w)
        return out

    def tokens(self, queries: torch.Tensor, boxes: torch.Tensor, fmap: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(object tokens (B, N, lm_dim), image tokens (B, G, lm_dim))`` of ``(B, N,
        d_model)`` queries with their normalised cxcywh boxes on ``(B, d_model, h, w)`` maps."""
        image, cells = self.image_tokenizer(fmap)
        obj = self.object_tokenizer(queries, boxes)
        if self.raa is not None:
            obj = self.raa(obj, boxes, image, cells, fmap)
        return obj, image

    def embed(self, batch: Batch) -> torch.Tensor:
        """LM inputs ``(B, L, lm_dim)`` of a batch: features + slot / gap / type embeddings."""
        k = batch.kinds
        has_id = (k == KIND_MEMORY) | (k == KIND_FUSED) | (k == KIND_ID)
        is_mem = (k == KIND_MEMORY) | (k == KIND_FUSED)
        x = batch.features + self.type_embed(k).to(batch.features.dtype)
        gaps = batch.gaps.clamp(0, self.cfg.miss_tolerance)
        x = x + self.gap_embed(gaps).to(x.dtype) * is_mem[..., None]
        slot = self.id_embed(batch.slots).to(x.dtype) * has_id[..., None]
        if self.cfg.id_channels:
            keep = self.content_mask.to(x.dtype)
            return x * keep + slot * (1.0 - keep)
        return x + slot

    def id_logits(self, problems: list[FrameProblem]) -> tuple[torch.Tensor, torch.Tensor]:
        """``(logits (B, Nmax, K + 1), targets (B, Nmax))`` at the object positions of the
        problems (-1 targets: padding or unsupervised)."""
        dev = self.id_head.weight.device
        dtype = problems[0].objects.dtype if problems else torch.float32
        batch = assemble(problems, self.cfg.lm_dim, dev, dtype)
        hidden = self.lm(self.embed(batch), attention_mask(batch.times, batch.ranks, batch.valid), batch.ranks)
        pos = batch.object_pos.clamp(min=0)
        picked = torch.gather(hidden, 1, pos[..., None].expand(-1, -1, hidden.shape[-1]))
        if self.cfg.id_channels:
            picked = picked[..., -self.cfg.id_channels:]
        return self.id_head(picked), batch.targets

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def detect(self, images: torch.Tensor, score_threshold: float = EVAL_SCORE_FLOOR
               ) -> list[dict[str, torch.Tensor]]:
        """Detections of ``(B, 3, H, W)`` images in [0, 1] (module doc): boxes xyxy pixels of
        the input, scores >= ``score_threshold`` best first, object tokens, image tokens."""
        check_images(images, 4)
        out = self.frame_outputs(images)
        h, w = images.shape[-2:]
        scale = torch.tensor([w, h, w, h], dtype=torch.float32, device=images.device)
        result = []
        for i in range(images.shape[0]):
            score = out["pred_logits"][i, :, 0].float().sigmoid()
            keep = torch.nonzero(score >= score_threshold).flatten()
            keep = keep[score[keep].argsort(descending=True)]
            box = out["pred_boxes"][i, keep]
            obj, image = self.tokens(out["embeddings"][i:i + 1, keep], box[None], out["fmap"][i:i + 1])
            cx, cy, bw, bh = box.float().unbind(-1)
            xyxy = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], -1) * scale
            result.append({"boxes": xyxy, "scores": score[keep], "embeddings": obj[0],
                           "image_tokens": image[0]})
        return result

    # ------------------------------------------------------------------ training
    def _run_frames(self, frames: torch.Tensor, points: list[torch.Tensor], grad_idx: torch.Tensor,
                    free_idx: torch.Tensor) -> tuple[dict, dict]:
        """Detector outputs of every frame (``grad_idx`` with gradients unless the detector is
        frozen, the rest without), as ``(grad outputs, all frames' embeddings / logits /
        boxes / fmap in frame order)``."""
        dev = frames.device
        frozen = self.cfg.freeze_detector
        with torch.set_grad_enabled(torch.is_grad_enabled() and not frozen):
            out = self.frame_outputs(frames[grad_idx.to(dev)], [points[i] for i in grad_idx.tolist()])
        parts = {k: [out[k] if k in ("embeddings", "fmap") and not frozen else out[k].detach()]
                 for k in ("embeddings", "pred_logits", "pred_boxes", "fmap")}
        with torch.no_grad():
            for s in range(0, len(free_idx), NO_GRAD_CHUNK):
                chunk = free_idx[s:s + NO_GRAD_CHUNK]
                o = self.frame_outputs(frames[chunk.to(dev)], [points[i] for i in chunk.tolist()])
                for k, v in parts.items():
                    v.append(o[k])
        order = torch.cat([grad_idx, free_idx])
        inverse = torch.empty_like(order)
        inverse[order] = torch.arange(len(order))
        inverse = inverse.to(dev)
        return out, {k: torch.cat(v)[inverse] for k, v in parts.items()}

    def clip_losses(self, clip_images: torch.Tensor, clip_targets: list[list[dict]]
                    ) -> dict[str, torch.Tensor]:
        """``{'loss', 'loss_cls', 'loss_reg', 'loss_id'}`` of a batch of clips (module doc)."""
        cfg = self.cfg
        dev = clip_images.device
        b, t = clip_images.shape[:2]
        frames, targets, points, image_size, grad_idx, free_idx = split_clip_batch(
            clip_images, clip_targets, cfg.grad_frames)
        out, every = self._run_frames(frames, points, grad_idx, free_idx)
        norm = frame_targets(targets, image_size, dev)
        matches = match_layer(every["pred_logits"], every["pred_boxes"], norm, self.costs)

        zero = sum(p.sum() * 0.0 for p in self.id_head.parameters()).float()
        if cfg.freeze_detector:
            loss_cls = loss_reg = zero
        else:
            g_list = grad_idx.tolist()
            g_targets, g_norm = [targets[i] for i in g_list], [norm[i] for i in g_list]
            layers = [(out["pred_logits"], out["pred_boxes"], [matches[i] for i in g_list])]
            if cfg.aux_loss:
                for aux in out["aux"]:
                    layers.append((aux["pred_logits"], aux["pred_boxes"],
                                   match_layer(aux["pred_logits"].detach(), aux["pred_boxes"].detach(),
                                               g_norm, self.costs)))
            loss_cls = loss_reg = None
            for logits, boxes, m in layers:
                lc, lr = detection_losses(logits, boxes, g_targets, g_norm, m, image_size, cfg)
                loss_cls = lc if loss_cls is None else loss_cls + lc
                loss_reg = lr if loss_reg is None else loss_reg + lr

        problems = []
        for c in range(b):
            index, _ids = clip_objects(clip_targets[c], matches[c * t:(c + 1) * t], cfg.num_id_vocabulary)
            if not index.shape[1]:
                continue
            sl = slice(c * t, (c + 1) * t)
            q = index.clamp(min=0).to(dev)
            rows = torch.arange(t, device=dev)[:, None].expand_as(q)
            queries = every["embeddings"][sl][rows, q]                      # (T, N, d)
            boxes = every["pred_boxes"][sl][rows, q].detach()
            scores = every["pred_logits"][sl][rows, q, 0].detach().float().sigmoid()
            obj, image = self.tokens(queries, boxes, every["fmap"][sl])
            problems += clip_problems(obj, index >= 0, scores, image, cfg.num_id_vocabulary,
                                      cfg.memory_frames, cfg.miss_tolerance, cfg.fuse_decay,
                                      cfg.id_groups, cfg.traj_occlusion_p, cfg.traj_switch_p,
                                      cfg.object_order)
        if problems:
            logits, tgt = self.id_logits(problems)
            keep = tgt >= 0
            loss_id = nn.functional.cross_entropy(logits[keep].float(), tgt[keep]) if bool(keep.any()) else zero
        else:
            loss_id = zero + sum(p.sum() * 0.0 for p in self.lm.parameters() if p.requires_grad).float()
        loss_id = loss_id + every["embeddings"].float().sum() * 0.0
        loss = cfg.lambda_reg * loss_reg + cfg.lambda_cls * loss_cls + cfg.lambda_id * loss_id
        return {"loss": loss, "loss_cls": loss_cls, "loss_reg": loss_reg, "loss_id": loss_id}


def build_armot(cfg: ArmotConfig | dict | None = None) -> ARMOT:
    """A fresh :class:`ARMOT` from an :class:`ArmotConfig` (or a dict of its fields)."""
    if isinstance(cfg, dict):
        cfg = armot_config_from_dict(cfg)
    return ARMOT(cfg)


def load_armot(cfg: ArmotConfig, state_dict_path: str | Path | None = None) -> ARMOT:
    """Build an :class:`ARMOT` and, if given, load a full-model state dict (plain, or a
    checkpoint with it under ``'model'``); PEWA tensors may be present or absent."""
    model = ARMOT(cfg)
    if state_dict_path is not None:
        load_model_weights(model, state_dict_path, "AR-MOT")
    return model


def detector_names(model: ARMOT) -> list[str]:
    """Names of the Deformable DETR's tensors in ``model`` (all but :data:`TRACKING_PARTS`'):
    a MOTIP model of the same detector settings holds them under the same names and shapes."""
    return [k for k in model.state_dict() if k.split(".")[0] not in TRACKING_PARTS]


def load_detector_weights(model: ARMOT, path: str | Path) -> int:
    """Copy the detector's tensors (:func:`detector_names`) from the state dict at ``path``
    (a MOTIP or AR-MOT model's, plain or under ``'model'``) into ``model``, leaving its
    tracking parts as they are; returns how many were copied. A missing tensor or one of
    another shape (another detector size) is a :class:`PstrackError` naming the file."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and isinstance(state.get("model"), dict):
        state = state["model"]
    own = model.state_dict()
    names = detector_names(model)
    bad = [k for k in names if k not in state or tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise PstrackError(f"no detector tensor of this AR-MOT model's shape for {len(bad)} names, "
                           f"e.g. {bad[0]} (a detector of other settings?)", path)
    model.load_state_dict({k: state[k] for k in names}, strict=False)
    return len(names)


def armot_param_groups(model: ARMOT, lr: float, backbone_lr_mult: float = 0.1,
                       weight_decay: float = 5e-4, linear_proj_mult: float = 0.1) -> list[dict]:
    """AdamW groups as the MOTIP arm's (:func:`~pstrack.model.motip.motip_param_groups`):
    backbone and deformable sampling offsets at reduced rates, no decay on 1-D tensors;
    frozen parameters (a frozen detector, a LoRA-adapted LM's base) are left out."""
    return motip_param_groups(model, lr, backbone_lr_mult, weight_decay, linear_proj_mult)
