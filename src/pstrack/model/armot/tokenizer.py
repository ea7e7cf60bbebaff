"""AR-MOT's Object Tokenizer, image tokens and Region-Aware Alignment.

- :class:`ObjectTokenizer`: a detector query (width ``d_model``, the Deformable DETR's last
  decoder output) through the object adapter (MLP ``d_model -> lm_dim -> lm_dim``) plus a
  sine embedding of its normalised box ``(cx, cy, w, h)`` -> one object token of width
  ``lm_dim``.
- :class:`ImageTokenizer`: the C5 level of the encoder memory, average-pooled to at most
  ``grid x grid`` cells, through a 2-layer MLP projector, plus a 2-D sine position of each
  cell -> ``(B, G, lm_dim)`` image tokens (row-major cells) and each cell's normalised box.
- :class:`RegionAwareAlignment`: one residual cross-attention block where each object token
  attends only to the image tokens whose cells overlap its box (the cell holding the box
  centre always stays open), followed by an FFN, plus a RoIAlign feature of the box on the
  C5 map projected to ``lm_dim`` and added. Switched by ``ArmotConfig.raa``.

Boxes here are normalised cxcywh in [0, 1] of the input image (the detector's output).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import box_convert, roi_align


def sine_embedding(values: torch.Tensor, frequencies: int) -> torch.Tensor:
    """``(..., C)`` values in [0, 1] -> ``(..., C * 2 * frequencies)``: sines and cosines of
    ``pi * 2^e * value`` for ``frequencies`` exponents ``e`` evenly spaced in
    ``[0, min(frequencies - 1, 9)]``."""
    freqs = math.pi * torch.pow(2.0, torch.linspace(0, min(frequencies - 1, 9), frequencies,
                                                    device=values.device))
    ang = values.float()[..., None] * freqs                              # (..., C, f)
    return torch.cat([ang.sin(), ang.cos()], -1).flatten(-2).to(values.dtype)


class MLP2(nn.Module):
    """``Linear(a, b) -> GELU -> Linear(b, c)``."""

    def __init__(self, a: int, b: int, c: int):
        super().__init__()
        self.lin1, self.lin2 = nn.Linear(a, b), nn.Linear(b, c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.lin2(F.gelu(self.lin1(x)))


class ObjectTokenizer(nn.Module):
    """Object tokens ``(..., lm_dim)`` of queries ``(..., d_model)`` and their normalised
    cxcywh boxes ``(..., 4)``: ``adapter(query) + box_embed(sine(box))``."""

    def __init__(self, d_model: int, lm_dim: int, box_frequencies: int):
        super().__init__()
        self.frequencies = box_frequencies
        self.adapter = MLP2(d_model, lm_dim, lm_dim)
        self.box_embed = MLP2(4 * 2 * box_frequencies, lm_dim, lm_dim)
        self.norm = nn.LayerNorm(lm_dim)

    def forward(self, queries: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        box = sine_embedding(boxes.clamp(0, 1).to(queries.dtype), self.frequencies)
        return self.norm(self.adapter(queries) + self.box_embed(box))


def pooled_grid(h: int, w: int, grid: int) -> tuple[int, int]:
    """Image-token grid ``(gh, gw)`` of an ``h x w`` map: at most ``grid`` per side."""
    return min(h, grid), min(w, grid)


def cell_boxes(gh: int, gw: int, device) -> torch.Tensor:
    """``(gh * gw, 4)`` normalised xyxy boxes of a grid's cells, row-major."""
    ys = torch.arange(gh, device=device, dtype=torch.float32)
    xs = torch.arange(gw, device=device, dtype=torch.float32)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx / gw, gy / gh, (gx + 1) / gw, (gy + 1) / gh], -1).reshape(-1, 4)


class ImageTokenizer(nn.Module):
    """Image tokens of a ``(B, d_model, h, w)`` feature map (module doc)."""

    def __init__(self, d_model: int, lm_dim: int, grid: int):
        super().__init__()
        self.grid = grid
        self.d_model = d_model
        self.projector = MLP2(d_model, lm_dim, lm_dim)
        self.pos = nn.Linear(d_model, lm_dim)
        self.norm = nn.LayerNorm(lm_dim)

    def forward(self, fmap: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(tokens (B, G, lm_dim), cells (G, 4) normalised xyxy)``."""
        gh, gw = pooled_grid(int(fmap.shape[-2]), int(fmap.shape[-1]), self.grid)
        pooled = F.adaptive_avg_pool2d(fmap, (gh, gw)).flatten(2).transpose(1, 2)   # (B, G, d)
        cells = cell_boxes(gh, gw, fmap.device)
        centre = torch.stack([(cells[:, 0] + cells[:, 2]) / 2, (cells[:, 1] + cells[:, 3]) / 2], -1)
        pos = sine_embedding(centre, self.d_model // 4).to(pooled.dtype)              # (G, d)
        return self.norm(self.projector(pooled) + self.pos(pos)), cells


def region_mask(boxes: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """``(..., G)`` bool: cell overlaps the normalised cxcywh box, or holds its centre."""
    xyxy = box_convert(boxes.float(), "cxcywh", "xyxy")
    overlap = ((xyxy[..., None, 0] < cells[:, 2]) & (xyxy[..., None, 2] > cells[:, 0])
               & (xyxy[..., None, 1] < cells[:, 3]) & (xyxy[..., None, 3] > cells[:, 1]))
    cx, cy = boxes[..., 0:1].float().clamp(0, 1 - 1e-6), boxes[..., 1:2].float().clamp(0, 1 - 1e-6)
    holds = (cx >= cells[:, 0]) & (cx < cells[:, 2]) & (cy >= cells[:, 1]) & (cy < cells[:, 3])
    return overlap | holds


class RegionAwareAlignment(nn.Module):
    """Region-aware alignment of object tokens to the image tokens (module doc)."""

    def __init__(self, d_model: int, lm_dim: int, heads: int, roi_size: int):
        super().__init__()
        self.heads, self.roi_size = heads, roi_size
        self.attn = nn.MultiheadAttention(lm_dim, heads, batch_first=True)
        self.norm1, self.norm2 = nn.LayerNorm(lm_dim), nn.LayerNorm(lm_dim)
        self.ffn = MLP2(lm_dim, 2 * lm_dim, lm_dim)
        self.roi = MLP2(d_model * roi_size * roi_size, lm_dim, lm_dim)

    def forward(self, tokens: torch.Tensor, boxes: torch.Tensor, image_tokens: torch.Tensor,
                cells: torch.Tensor, fmap: torch.Tensor) -> torch.Tensor:
        """Aligned ``(B, N, lm_dim)`` tokens of ``(B, N, lm_dim)`` object tokens with
        ``(B, N, 4)`` normalised cxcywh boxes, ``(B, G, lm_dim)`` image tokens on ``cells``
        and the ``(B, d_model, h, w)`` map they came from."""
        b, n = tokens.shape[:2]
        if n == 0:
            return tokens
        allowed = region_mask(boxes, cells)                                   # (B, N, G)
        blocked = (~allowed).repeat_interleave(self.heads, dim=0)
        out, _ = self.attn(tokens, image_tokens, image_tokens, attn_mask=blocked, need_weights=False)
        x = self.norm1(tokens + out)
        x = self.norm2(x + self.ffn(x))
        h, w = fmap.shape[-2:]
        scale = torch.tensor([w, h, w, h], dtype=torch.float32, device=fmap.device)
        xyxy = box_convert(boxes.float().reshape(-1, 4), "cxcywh", "xyxy") * scale
        index = torch.arange(b, device=fmap.device, dtype=torch.float32).repeat_interleave(n)[:, None]
        feat = roi_align(fmap.float(), torch.cat([index, xyxy], 1), self.roi_size, 1.0, 2, aligned=True)
        return x + self.roi(feat.flatten(1).to(x.dtype)).view(b, n, -1)
