"""The dense part after the backbone: a neck that merges C2..C5 into one stride-4 map, and the
three heads on it (centre heat-map, box sides, identity embedding).

The neck normalises with GroupNorm, per image, in train and eval mode alike. PEWA changes the
scale of the features it modulates during training only (``IDWT(...) + X`` roughly doubles
them), and a per-image normalisation keeps the neck's statistics the same whether PEWA ran
or not, where BatchNorm's running statistics would carry the training-time scale into
inference. It also works with the small batches a CPU allows.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

MAX_LOG_SIDE = 10.0    # clamp of the box head's log output (exp(10) * 4 px, never reached)
HEATMAP_PRIOR = 0.1    # initial heat-map probability (CenterNet's bias init)
INITIAL_SIDE = 4.0     # initial side distance, in cells (16 px at stride 4)


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with 32 groups where ``channels`` allows it (else 8, 4, 2 or 1)."""
    groups = next(g for g in (32, 16, 8, 4, 2, 1) if channels % g == 0)
    return nn.GroupNorm(groups, channels)


class StrideFourNeck(nn.Module):
    """FPN-style top-down merge to stride 4: ``P5 = L5(C5)``, then
    ``P_k = L_k(C_k) + up2(P_{k+1})`` down to ``P2``, then a 3x3 conv.

    Args:
        in_channels: channels of ``layer1``..``layer4`` (C2..C5).
        channels: output channels.
    """

    def __init__(self, in_channels: dict[str, int], channels: int):
        super().__init__()
        self.levels = list(in_channels)          # layer1 .. layer4, fine to coarse
        self.lateral = nn.ModuleDict({
            name: nn.Sequential(nn.Conv2d(c, channels, 1, bias=False), group_norm(channels))
            for name, c in in_channels.items()})
        self.smooth = nn.Sequential(nn.Conv2d(channels, channels, 3, padding=1, bias=False),
                                    group_norm(channels), nn.ReLU(inplace=True))

    def forward(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        """``feats``: C2..C5 by level name -> ``(B, channels, H/4, W/4)``."""
        p = None
        for name in reversed(self.levels):
            lat = self.lateral[name](feats[name])
            if p is not None:
                p = lat + F.interpolate(p, size=lat.shape[-2:], mode="nearest")
            else:
                p = lat
        return self.smooth(p)


def _branch(channels: int, out: int, bias: float | None = None) -> nn.Sequential:
    """Conv3x3 -> ReLU -> Conv1x1(out), the last bias set to ``bias`` if given."""
    seq = nn.Sequential(nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU(inplace=True),
                        nn.Conv2d(channels, out, 1))
    if bias is not None:
        nn.init.constant_(seq[-1].bias, bias)
    return seq


class DenseHeads(nn.Module):
    """Centre heat-map, box and embedding heads on the stride-4 map.

    Outputs of ``forward(x)`` for ``x`` ``(B, C, h, w)``:

    - ``'heatmap'``: ``(B, 1, h, w)`` logits of "an object's point is in this cell".
    - ``'ltrb'``: ``(B, 4, h, w)`` float32 distances in **input pixels** from the cell's centre
      to the box's left, top, right and bottom sides, ``stride * exp(raw)`` (always > 0).
    - ``'embedding'``: ``(B, embed_dim, h, w)`` raw (not normalised) identity embeddings.

    Args:
        channels: input channels; ``embed_dim``: embedding size; ``stride``: input pixels
            per cell of ``x``.
    """

    def __init__(self, channels: int, embed_dim: int, stride: int = 4):
        super().__init__()
        self.stride = stride
        self.heatmap = _branch(channels, 1, bias=-math.log((1 - HEATMAP_PRIOR) / HEATMAP_PRIOR))
        self.box = _branch(channels, 4, bias=math.log(INITIAL_SIDE))
        self.embedding = _branch(channels, embed_dim)

    def forward(self, x: torch.Tensor, embedding: bool = True) -> dict[str, torch.Tensor | None]:
        """The three outputs (class doc); with ``embedding`` False the embedding branch is
        not run and ``'embedding'`` is None (an associator without appearance needs none)."""
        raw = self.box(x).float().clamp(max=MAX_LOG_SIDE)
        return {"heatmap": self.heatmap(x), "ltrb": self.stride * torch.exp(raw),
                "embedding": self.embedding(x) if embedding else None}
