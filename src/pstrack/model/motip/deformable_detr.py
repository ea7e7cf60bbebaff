"""Deformable DETR (Zhu et al., ICLR 2021) with iterative box refinement, the detector of the
MOTIP arm (paper appendix A).

``images (B, 3, H, W)`` RGB in [0, 1] -> ResNet (C3, C4, C5 = ``layer2..layer4``, strides
8 / 16 / 32) -> (PEWA on those levels, training only, points as heat-maps) -> per level a
1x1 convolution + GroupNorm to ``d_model``, and ``num_feature_levels - 3`` extra levels by
stride-2 3x3 convolutions on top of C5 -> encoder (deformable self-attention over all
levels; sine position encoding plus a learned level embedding) -> decoder (``num_queries``
learned queries: self-attention, deformable cross-attention, FFN; each layer refines the
boxes of the one before) -> per layer a class logit (1 class, sigmoid) and a box.

Boxes are **normalised cxcywh** of the input tensor (``(cx / W, cy / H, w / W, h / H)``).
All images of a batch have the same size (the letterbox of :mod:`pstrack.model.transform`
gives every frame the network's input size), so no padding mask is needed.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from pstrack.model.backbone import build_backbone
from pstrack.model.detector import IMAGENET_MEAN, IMAGENET_STD
from pstrack.model.motip.config import BACKBONE_LEVELS, MotipConfig
from pstrack.model.motip.deformable_attention import MSDeformAttn
from pstrack.model.pewa import build_pewa, draw_pewa, modulate_levels


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """``logit(x)`` with ``x`` clamped into ``[eps, 1 - eps]``."""
    x = x.clamp(0.0, 1.0)
    return torch.log(x.clamp(min=eps) / (1.0 - x).clamp(min=eps))


def sine_position_encoding(batch: int, height: int, width: int, channels: int,
                           device: torch.device, temperature: float = 10000.0) -> torch.Tensor:
    """DETR's 2-D sine encoding of a ``height x width`` map: ``(B, channels, H, W)``; the
    first half of the channels encodes y, the second x, each from normalised cell centres
    (in ``(0, 2 pi)``) at geometric frequencies, sines and cosines interleaved."""
    half = channels // 2
    y = (torch.arange(height, dtype=torch.float32, device=device) + 0.5) / height * 2 * math.pi
    x = (torch.arange(width, dtype=torch.float32, device=device) + 0.5) / width * 2 * math.pi
    freq = temperature ** (2 * (torch.arange(half, device=device) // 2) / half)
    py = y[:, None] / freq                                    # (H, half)
    px = x[:, None] / freq                                    # (W, half)
    py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=-1).flatten(1)
    px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=-1).flatten(1)
    pos = torch.cat([py[:, None, :].expand(height, width, half),
                     px[None, :, :].expand(height, width, half)], dim=-1)
    return pos.permute(2, 0, 1).unsqueeze(0).expand(batch, -1, -1, -1)


class MLP(nn.Module):
    """``num_layers`` linear layers with ReLU between them."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, num_layers: int):
        super().__init__()
        dims = [in_dim] + [hidden] * (num_layers - 1)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:] + [out_dim]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


class FFN(nn.Module):
    """Post-norm residual feed-forward block: ``norm(x + W2 drop(relu(W1 x)))``."""

    def __init__(self, d_model: int, hidden: int, dropout: float):
        super().__init__()
        self.lin1, self.lin2 = nn.Linear(d_model, hidden), nn.Linear(hidden, d_model)
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.drop2(self.lin2(self.drop1(F.relu(self.lin1(x))))))


class EncoderLayer(nn.Module):
    """Deformable self-attention over all levels, then an FFN (post-norm)."""

    def __init__(self, d_model, d_ffn, dropout, n_levels, n_heads, n_points, impl):
        super().__init__()
        self.attn = MSDeformAttn(d_model, n_levels, n_heads, n_points, impl)
        self.drop = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(d_model)
        self.ffn = FFN(d_model, d_ffn, dropout)

    def forward(self, src, pos, reference_points, spatial_shapes):
        out = self.attn(src + pos, reference_points, src, spatial_shapes)
        return self.ffn(self.norm(src + self.drop(out)))


class DecoderLayer(nn.Module):
    """Query self-attention, deformable cross-attention into the encoder memory, FFN."""

    def __init__(self, d_model, d_ffn, dropout, n_levels, n_heads, n_points, impl):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, n_heads, dropout=dropout, batch_first=True)
        self.drop1, self.norm1 = nn.Dropout(dropout), nn.LayerNorm(d_model)
        self.cross_attn = MSDeformAttn(d_model, n_levels, n_heads, n_points, impl)
        self.drop2, self.norm2 = nn.Dropout(dropout), nn.LayerNorm(d_model)
        self.ffn = FFN(d_model, d_ffn, dropout)

    def forward(self, tgt, query_pos, reference_points, memory, spatial_shapes):
        q = tgt + query_pos
        out = self.self_attn(q, q, tgt, need_weights=False)[0]
        tgt = self.norm1(tgt + self.drop1(out))
        out = self.cross_attn(tgt + query_pos, reference_points, memory, spatial_shapes)
        tgt = self.norm2(tgt + self.drop2(out))
        return self.ffn(tgt)


class DeformableDETR(nn.Module):
    """The detector (module doc). Sub-modules: ``backbone``, ``pewa`` (``nn.ModuleDict`` or
    ``None``), ``input_proj``, ``encoder``, ``decoder``, ``class_embed`` / ``bbox_embed``
    (one per decoder layer), ``query_embed``, ``reference_points``, ``level_embed``."""

    def __init__(self, cfg: MotipConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.backbone = build_backbone(cfg.backbone, cfg.pretrained, cfg.frozen_bn)
        chans = self.backbone.channels
        self.pewa = build_pewa(chans, cfg.pewa_levels if cfg.use_pewa else (), cfg.pewa_sigma,
                               cfg.pewa_mask, cfg.pewa_hidden)
        groups = max(1, math.gcd(32, d // 8))         # 32 groups at d = 256, 8+ channels each
        proj = [nn.Sequential(nn.Conv2d(chans[lv], d, 1), nn.GroupNorm(groups, d))
                for lv in BACKBONE_LEVELS]
        in_ch = chans[BACKBONE_LEVELS[-1]]
        for _ in range(cfg.num_feature_levels - len(BACKBONE_LEVELS)):
            proj.append(nn.Sequential(nn.Conv2d(in_ch, d, 3, stride=2, padding=1),
                                      nn.GroupNorm(groups, d)))
            in_ch = d
        self.input_proj = nn.ModuleList(proj)
        levels = cfg.num_feature_levels
        args = (d, cfg.dim_feedforward, cfg.dropout, levels, cfg.nheads, cfg.n_points, cfg.msda_impl)
        self.encoder = nn.ModuleList(EncoderLayer(*args) for _ in range(cfg.enc_layers))
        self.decoder = nn.ModuleList(DecoderLayer(*args) for _ in range(cfg.dec_layers))
        self.level_embed = nn.Parameter(torch.empty(levels, d))
        self.query_embed = nn.Embedding(cfg.num_queries, 2 * d)
        self.reference_points = nn.Linear(d, 2)
        class_embed = nn.Linear(d, 1)
        bbox_embed = MLP(d, d, 4, 3)
        self._init_parameters(class_embed, bbox_embed)
        self.class_embed = nn.ModuleList(copy.deepcopy(class_embed) for _ in range(cfg.dec_layers))
        self.bbox_embed = nn.ModuleList(copy.deepcopy(bbox_embed) for _ in range(cfg.dec_layers))
        with torch.no_grad():
            # small initial boxes: the first layer's size bias only, as Deformable DETR's box
            # refinement does; later layers add their delta to the box before them, so a -2
            # in every layer shrank the initial boxes to sigmoid(-2 * dec_layers) of the image
            self.bbox_embed[0].layers[-1].bias[2:] = -2.0
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.pewa_applied = False

    def _init_parameters(self, class_embed: nn.Linear, bbox_embed: MLP) -> None:
        for proj in self.input_proj:
            nn.init.xavier_uniform_(proj[0].weight, gain=1)
            nn.init.zeros_(proj[0].bias)
        for layers in (self.encoder, self.decoder):
            for p in layers.parameters():
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)
            for m in layers.modules():
                if isinstance(m, MSDeformAttn):
                    m.reset_parameters()
        nn.init.normal_(self.level_embed)
        nn.init.xavier_uniform_(self.reference_points.weight)
        nn.init.zeros_(self.reference_points.bias)
        prior = 0.01
        nn.init.constant_(class_embed.bias, -math.log((1 - prior) / prior))
        nn.init.zeros_(bbox_embed.layers[-1].weight)
        nn.init.zeros_(bbox_embed.layers[-1].bias)

    # ------------------------------------------------------------------ stages
    def features(self, images: torch.Tensor, points: list[torch.Tensor] | None = None
                 ) -> list[torch.Tensor]:
        """Per level ``(B, d_model, h_l, w_l)`` projected features of ``(B, 3, H, W)`` images
        in [0, 1]. PEWA modulates C3..C5 first when in train mode, ``use_pewa`` is on, the
        draw of ``pewa_p`` says so and ``points`` (per image ``(N_i, 2)`` input pixels) are given."""
        x = (images - self.mean) / self.std
        feats = self.backbone(x)
        self.pewa_applied = False
        if self.training and points is not None and self.pewa is not None and draw_pewa(self.cfg.pewa_p):
            feats = modulate_levels(self.pewa, feats, points)
            self.pewa_applied = True
        out = [proj(feats[lv]) for proj, lv in zip(self.input_proj, BACKBONE_LEVELS)]
        top = feats[BACKBONE_LEVELS[-1]]
        for proj in self.input_proj[len(BACKBONE_LEVELS):]:
            top = proj(top)
            out.append(top)
        return out

    def encode(self, levels: list[torch.Tensor]) -> tuple[torch.Tensor, list[tuple[int, int]]]:
        """Encoder memory ``(B, S, d)`` of the levels (flattened level after level) and the
        levels' ``(h_l, w_l)``."""
        b = levels[0].shape[0]
        shapes = [(int(f.shape[-2]), int(f.shape[-1])) for f in levels]
        src = torch.cat([f.flatten(2).transpose(1, 2) for f in levels], dim=1)
        pos = torch.cat([
            (sine_position_encoding(b, h, w, self.cfg.d_model, f.device).to(f.dtype).flatten(2)
             .transpose(1, 2) + self.level_embed[i].to(f.dtype))
            for i, (f, (h, w)) in enumerate(zip(levels, shapes))], dim=1)
        refs = []
        for h, w in shapes:
            ys = (torch.arange(h, device=src.device, dtype=torch.float32) + 0.5) / h
            xs = (torch.arange(w, device=src.device, dtype=torch.float32) + 0.5) / w
            gy, gx = torch.meshgrid(ys, xs, indexing="ij")
            refs.append(torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1))
        ref = torch.cat(refs, 0)[None, :, None, :].expand(b, -1, len(shapes), -1).to(src.dtype)
        for layer in self.encoder:
            src = layer(src, pos, ref, shapes)
        return src, shapes

    def decode(self, memory: torch.Tensor, shapes: list[tuple[int, int]]) -> dict:
        """Decoder outputs: ``pred_logits`` ``(B, Q, 1)``, ``pred_boxes`` ``(B, Q, 4)``
        (normalised cxcywh), ``embeddings`` ``(B, Q, d)`` (last layer's output) and ``aux``
        (the other layers' ``pred_logits`` / ``pred_boxes``, first layer first)."""
        b = memory.shape[0]
        levels = len(shapes)
        query_pos, tgt = self.query_embed.weight.to(memory.dtype).split(self.cfg.d_model, dim=1)
        query_pos = query_pos[None].expand(b, -1, -1)
        tgt = tgt[None].expand(b, -1, -1)
        ref = self.reference_points(query_pos).sigmoid()               # (B, Q, 2)
        outputs = []
        for i, layer in enumerate(self.decoder):
            ref_in = ref[:, :, None, :].expand(-1, -1, levels, -1)
            tgt = layer(tgt, query_pos, ref_in, memory, shapes)
            delta = self.bbox_embed[i](tgt)
            if ref.shape[-1] == 4:
                boxes = (delta + inverse_sigmoid(ref)).sigmoid()
            else:
                boxes = torch.cat([delta[..., :2] + inverse_sigmoid(ref), delta[..., 2:]], -1).sigmoid()
            outputs.append({"pred_logits": self.class_embed[i](tgt), "pred_boxes": boxes})
            ref = boxes.detach()
        last = outputs[-1]
        return {"pred_logits": last["pred_logits"], "pred_boxes": last["pred_boxes"],
                "embeddings": tgt, "aux": outputs[:-1]}

    def raw_outputs(self, images: torch.Tensor, points: list[torch.Tensor] | None = None) -> dict:
        """Raw outputs (:meth:`decode`) of ``(B, 3, H, W)`` images in [0, 1]; ``points`` feed
        PEWA in train mode (:meth:`features`)."""
        memory, shapes = self.encode(self.features(images, points))
        return self.decode(memory, shapes)

    def forward(self, images: torch.Tensor, points: list[torch.Tensor] | None = None) -> dict:
        """Same as :meth:`raw_outputs`."""
        return self.raw_outputs(images, points)
