"""The MOTIP arm as one module: Deformable DETR + trajectory adapter + ID decoder, trained
with PS-Track's losses on clips.

Contract (as the dense detector's, with clips):

- ``model.train(); losses = model(clip_images, clip_targets)`` ->
  ``{'loss', 'loss_cls', 'loss_reg', 'loss_id'}`` float32 scalars,
  ``loss = lambda_reg * loss_reg + lambda_cls * loss_cls + lambda_id * loss_id``.
  ``clip_images``: float ``(B, T, 3, H, W)`` RGB in [0, 1] (H, W multiples of 32);
  ``clip_targets[b][t]``: the dense detector's per-frame dict, pixels of the input tensor:
  ``'points'`` ``(N, 2)``, ``'ids'`` ``(N,)`` long (the same value for the same object in
  every frame of a clip; -1: no identity), ``'boxes'`` ``(N, 4)`` xyxy, ``'box_scores'``
  ``(N,)`` S_joint (<= 0: failed pseudo box, point only). ``boxes`` / ``box_scores`` /
  ``ids`` may be left out.
- ``model.eval(); dets = model(images)`` (``(B, 3, H, W)``) -> per image ``{'boxes'
  (N, 4) xyxy pixels, 'scores' (N,), 'embeddings' (N, d_model)}`` (score >= 0.05, best
  first): usable by the BYTE tracker like the dense detector's output. The ID decoder's
  inference is :class:`pstrack.track.motip_tracker.MotipTracker`.

Per training step and clip, ``grad_frames`` random frames (0: all) run the detector with
gradients and give detection losses (final decoder layer plus, with ``aux_loss``, every
other layer); the other frames run without gradients and only provide identity tokens.
PEWA runs in training on all frames (points as heat-maps) and never at inference.
"""

from __future__ import annotations

from pathlib import Path

import torch

from pstrack.errors import PstrackError
from pstrack.model.backbone import load_model_weights
from pstrack.model.detector import check_images
from pstrack.model.motip.config import MotipConfig, motip_config_from_dict
from pstrack.model.motip.criterion import (
    build_id_tokens,
    clip_objects,
    detection_losses,
    frame_targets,
    id_cross_entropy,
    match_costs,
    match_layer,
    pad_problems,
)
from pstrack.model.motip.deformable_detr import DeformableDETR
from pstrack.model.motip.id_decoder import IDDecoder

EVAL_SCORE_FLOOR = 0.05          # eval-mode forward keeps detections at least this confident
NO_GRAD_CHUNK = 8                # frames per detector call for the frames without gradients


def split_clip_batch(clip_images: torch.Tensor, clip_targets: list[list[dict]], grad_frames: int):
    """A batch of clips for the query-based arms' training step.

    ``clip_images`` ``(B, T, 3, H, W)`` in [0, 1] and ``clip_targets`` ``[B][T]`` frame dicts
    (input pixels) are checked and flattened; per clip ``grad_frames`` random frames (all when
    0 or >= T) get gradients. Returns ``(frames (B*T, 3, H, W), targets (B*T dicts), points
    (B*T tensors (N, 2), pixels), image_size (H, W), grad_idx, free_idx)``, the last two the
    flat indices of the frames with and without gradients."""
    check_images(clip_images, 5)
    b, t = clip_images.shape[:2]
    if len(clip_targets) != b or any(len(c) != t for c in clip_targets):
        raise PstrackError(f"clip targets must be {b} lists of {t} frame dicts")
    for c, clip in enumerate(clip_targets):
        for k, target in enumerate(clip):
            if "points" not in target:
                raise PstrackError(f"clip {c} frame {k}: target has no 'points'")
    dev = clip_images.device
    image_size = (int(clip_images.shape[-2]), int(clip_images.shape[-1]))
    frames = clip_images.flatten(0, 1)
    targets = [target for clip in clip_targets for target in clip]
    points = [torch.as_tensor(x["points"], dtype=torch.float32, device=dev).reshape(-1, 2)
              for x in targets]
    grad_mask = torch.zeros(b, t, dtype=torch.bool)
    for c in range(b):
        grad_mask[c, torch.randperm(t)[:grad_frames] if 0 < grad_frames < t else slice(None)] = True
    grad_idx = torch.nonzero(grad_mask.flatten()).flatten()
    free_idx = torch.nonzero(~grad_mask.flatten()).flatten()
    return frames, targets, points, image_size, grad_idx, free_idx


class MOTIP(DeformableDETR):
    """Deformable DETR with MOTIP's ID decoder (module doc for the contract). Parameter
    names: the detector's (``backbone.*``, ``pewa.*``, ``encoder.*`` ...) plus ``id_decoder.*``."""

    def __init__(self, cfg: MotipConfig | None = None):
        cfg = MotipConfig() if cfg is None else cfg
        super().__init__(cfg)
        self.id_decoder = IDDecoder(cfg.d_model, cfg.id_dim, cfg.id_layers, cfg.id_head_dim,
                                    cfg.id_ffn_ratio, cfg.num_id_vocabulary, cfg.rel_pe_length)
        self.costs = match_costs(cfg)

    # ------------------------------------------------------------------ entry point
    def forward(self, images: torch.Tensor, targets: list[list[dict]] | None = None):
        """Train mode: clip losses (``targets`` required). Eval mode: detections."""
        if self.training:
            if targets is None:
                raise PstrackError("MOTIP in train mode needs clip targets (call model.eval() "
                                   "for detections)")
            return self.clip_losses(images, targets)
        return self.detect(images)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def detect(self, images: torch.Tensor, score_threshold: float = EVAL_SCORE_FLOOR
               ) -> list[dict[str, torch.Tensor]]:
        """Detections of ``(B, 3, H, W)`` images in [0, 1]: per image ``boxes`` ``(N, 4)``
        xyxy pixels of the input, ``scores`` ``(N,)`` (sigmoid of the class logit, >=
        ``score_threshold``, best first), ``embeddings`` ``(N, d_model)`` (decoder outputs)."""
        check_images(images, 4)
        out = self.raw_outputs(images)
        h, w = images.shape[-2:]
        scale = torch.tensor([w, h, w, h], dtype=torch.float32, device=images.device)
        result = []
        for logit, box, emb in zip(out["pred_logits"], out["pred_boxes"], out["embeddings"]):
            score = logit[:, 0].float().sigmoid()
            keep = torch.nonzero(score >= score_threshold).flatten()
            keep = keep[score[keep].argsort(descending=True)]
            cx, cy, bw, bh = box[keep].float().unbind(-1)
            xyxy = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], -1) * scale
            result.append({"boxes": xyxy, "scores": score[keep], "embeddings": emb[keep]})
        return result

    @torch.no_grad()
    def matched_embeddings(self, images: torch.Tensor, targets: list[dict]
                           ) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        """Decoder embeddings of the queries matched to a clip's labelled objects (no PEWA,
        no gradients; for diagnostics and teacher-forced identity checks).

        Args:
            images: ``(T, 3, H, W)`` frames in [0, 1]; ``targets``: their ``T`` frame dicts.

        Returns:
            ``(embeddings (T, N, d), present (T, N) bool, ids)``: object ``n`` (id
            ``ids[n]``) in frame ``t``; zeros where absent.
        """
        check_images(images, 4)
        out = self.raw_outputs(images)
        norm = frame_targets(targets, (int(images.shape[-2]), int(images.shape[-1])), images.device)
        matches = match_layer(out["pred_logits"], out["pred_boxes"], norm, self.costs)
        index, ids = clip_objects(targets, matches, max_objects=10 ** 9)
        present = index >= 0
        emb = out["embeddings"].new_zeros(*index.shape, out["embeddings"].shape[-1])
        tt, nn_ = (x.to(images.device) for x in torch.nonzero(present, as_tuple=True))
        emb[tt, nn_] = out["embeddings"][tt, index.to(images.device)[tt, nn_]]
        return emb, present.to(images.device), ids

    # ------------------------------------------------------------------ training
    def clip_losses(self, clip_images: torch.Tensor, clip_targets: list[list[dict]]
                    ) -> dict[str, torch.Tensor]:
        """``{'loss', 'loss_cls', 'loss_reg', 'loss_id'}`` of a batch of clips (module doc)."""
        cfg = self.cfg
        dev = clip_images.device
        b, t = clip_images.shape[:2]
        frames, targets, points, image_size, grad_idx, free_idx = split_clip_batch(
            clip_images, clip_targets, cfg.grad_frames)

        out = self.raw_outputs(frames[grad_idx.to(dev)], [points[i] for i in grad_idx.tolist()])
        emb_parts = [out["embeddings"]]
        logit_parts, box_parts = [out["pred_logits"].detach()], [out["pred_boxes"].detach()]
        with torch.no_grad():
            for s in range(0, len(free_idx), NO_GRAD_CHUNK):
                chunk = free_idx[s:s + NO_GRAD_CHUNK]
                o = self.raw_outputs(frames[chunk.to(dev)], [points[i] for i in chunk.tolist()])
                emb_parts.append(o["embeddings"])
                logit_parts.append(o["pred_logits"])
                box_parts.append(o["pred_boxes"])
        order = torch.cat([grad_idx, free_idx])
        inverse = torch.empty_like(order)
        inverse[order] = torch.arange(len(order))
        inverse = inverse.to(dev)
        embeddings = torch.cat(emb_parts)[inverse]                       # (B*T, Q, d)
        all_logits, all_boxes = torch.cat(logit_parts)[inverse], torch.cat(box_parts)[inverse]

        norm = frame_targets(targets, image_size, dev)
        matches = match_layer(all_logits, all_boxes, norm, self.costs)

        # detection losses on the frames with gradients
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

        # identity loss over the clips
        problems = []
        emb = embeddings.view(b, t, *embeddings.shape[1:])
        for c in range(b):
            index, _ids = clip_objects(clip_targets[c], matches[c * t:(c + 1) * t],
                                       cfg.num_id_vocabulary)
            if index.shape[1]:
                problems.extend(build_id_tokens(emb[c], index, cfg.num_id_vocabulary,
                                                cfg.id_groups, cfg.traj_occlusion_p,
                                                cfg.traj_switch_p))
        if problems:
            tok = pad_problems(problems, cfg.d_model, dev, embeddings.dtype)
            logits = self.id_decoder(tok.traj_feat, tok.traj_labels, tok.traj_times, tok.traj_valid,
                                     tok.cur_feat, tok.cur_times, tok.cur_valid)
            loss_id = id_cross_entropy(logits, tok.targets, cfg.id_aux_loss)
        else:
            loss_id = sum(p.sum() * 0.0 for p in self.id_decoder.parameters()).float()
        loss_id = loss_id + embeddings.float().sum() * 0.0
        loss = cfg.lambda_reg * loss_reg + cfg.lambda_cls * loss_cls + cfg.lambda_id * loss_id
        return {"loss": loss, "loss_cls": loss_cls, "loss_reg": loss_reg, "loss_id": loss_id}




def build_motip(cfg: MotipConfig | dict | None = None) -> MOTIP:
    """A fresh :class:`MOTIP` from a :class:`MotipConfig` (or a dict of its fields)."""
    if isinstance(cfg, dict):
        cfg = motip_config_from_dict(cfg)
    return MOTIP(cfg)


def load_motip(cfg: MotipConfig, state_dict_path: str | Path | None = None) -> MOTIP:
    """Build a :class:`MOTIP` and, if given, load a full-model state dict (plain, or a
    checkpoint with it under ``'model'``); PEWA tensors may be present or absent."""
    model = MOTIP(cfg)
    if state_dict_path is not None:
        load_model_weights(model, state_dict_path, "MOTIP")
    return model


def motip_param_groups(model: MOTIP, lr: float, backbone_lr_mult: float = 0.1,
                       weight_decay: float = 5e-4, linear_proj_mult: float = 0.1) -> list[dict]:
    """AdamW groups in Deformable DETR's way: backbone at ``lr * backbone_lr_mult``, the
    deformable-attention sampling offsets and the reference-point head at
    ``lr * linear_proj_mult``, the rest at ``lr``; one-dimensional tensors (biases, norms)
    without weight decay."""
    groups: dict[tuple[float, bool], list] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        if name.startswith("backbone."):
            mult = backbone_lr_mult
        elif "sampling_offsets" in name or name.startswith("reference_points."):
            mult = linear_proj_mult
        else:
            mult = 1.0
        groups.setdefault((mult, p.ndim > 1), []).append(p)
    return [{"params": ps, "lr": lr * mult, "weight_decay": weight_decay if decay else 0.0}
            for (mult, decay), ps in sorted(groups.items())]
