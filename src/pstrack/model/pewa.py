"""Point-Excited Wavelet Attention (PEWA), paper section 3.3 — a training-only branch.

For one feature level ``X`` (``(B, C, H, W)``, stride ``s`` pixels per cell)::

    G        = Gaussian heat-map of the frame's points at X's resolution (sigma in cells)
    G_down   = 2x2 average of G  -> the wavelet domain (ceil(H/2), ceil(W/2))
    M_exc    = sigmoid(phi(G_down)),  phi = Conv3x3(1->16) -> ReLU -> Conv1x1(16->K)
    LL, HF   = DWT(X)                 (Haar, :mod:`pstrack.model.wavelets`)
    X_hat    = IDWT(LL, HF * M_exc) + X

``K = C`` (``mask='channel'``: one mask per feature channel, shared by the LH, HL and HH
bands — the paper's ``M_exc in R^{C x H/2 x W/2}``) or ``K = 3`` (``mask='subband'``: one
mask per sub-band shared by all channels — the authors' public code).

Frame ``i``'s points only build frame ``i``'s heat-map. The detector calls this only in
train mode with points given; at inference it is not called at all.

The last two lines (with the sigmoid) run as one autograd function with its backward pass
written out, in float32 (:func:`pstrack.model.excite.excite`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pstrack.errors import PstrackError
from pstrack.model.backbone import STRIDES
from pstrack.model.excite import excite
from pstrack.model.heatmap import gaussian_heatmap, pad_points
from pstrack.model.wavelets import pad_even

PEWA_MASKS = ("channel", "subband")


class PEWA(nn.Module):
    """PEWA for one feature level.

    Args:
        channels: C of the level's feature map.
        sigma: heat-map Gaussian sigma in cells of this level (the authors use 3 at every level).
        mask: ``'channel'`` (C masks, the paper) or ``'subband'`` (3 masks, the authors' code).
        hidden: width of the modulator's hidden layer (16 in the authors' code).
    """

    def __init__(self, channels: int, sigma: float = 3.0, mask: str = "channel",
                 hidden: int = 16):
        super().__init__()
        if mask not in PEWA_MASKS:
            raise PstrackError(f"pewa_mask must be one of {PEWA_MASKS}, got {mask!r}")
        if sigma <= 0:
            raise PstrackError(f"pewa_sigma must be > 0 (feature cells), got {sigma}")
        self.channels = channels
        self.sigma = float(sigma)
        self.mask = mask
        k = channels if mask == "channel" else 3
        self.phi = nn.Sequential(
            nn.Conv2d(1, hidden, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, k, 1),
        )

    def heatmap(self, points: torch.Tensor, valid: torch.Tensor, size: tuple[int, int],
                stride: float) -> torch.Tensor:
        """Wavelet-domain heat-map ``(B, 1, ceil(H/2), ceil(W/2))`` of the points.

        Args:
            points: ``(B, N, 2)`` input-image pixels; ``valid``: ``(B, N)`` bool.
            size: ``(H, W)`` of the level in cells; ``stride``: pixels per cell.
        """
        g = gaussian_heatmap(points, valid, size, stride, self.sigma)
        return F.avg_pool2d(pad_even(g), 2)

    def excitation(self, heat: torch.Tensor) -> torch.Tensor:
        """``M_exc = sigmoid(phi(heat))``: ``(B, K, h, w)`` from a ``(B, 1, h, w)`` heat-map."""
        return torch.sigmoid(self.phi(heat.to(self.phi[0].weight.dtype)))

    def forward(self, x: torch.Tensor, points: torch.Tensor, valid: torch.Tensor,
                stride: float) -> torch.Tensor:
        """Modulate ``x`` (``(B, C, H, W)``, ``stride`` input pixels per cell) with the points
        ``(B, N, 2)`` (input pixels, ``valid`` ``(B, N)``); returns ``(B, C, H, W)``."""
        if x.shape[1] != self.channels:
            raise PstrackError(f"PEWA built for {self.channels} channels got {x.shape[1]}")
        size = (x.shape[-2], x.shape[-1])
        heat = self.heatmap(points, valid, size, stride)
        logits = self.phi(heat.to(self.phi[0].weight.dtype))                # (B, K, h, w)
        with torch.autocast(x.device.type, enabled=False):
            out = excite(pad_even(x), logits, self.mask == "channel")
        return out[..., : size[0], : size[1]] if out.shape[-2:] != x.shape[-2:] else out


def draw_pewa(p: float) -> bool:
    """Whether PEWA runs in this training step: always for ``p >= 1``, never for ``p <= 0``,
    else with probability ``p`` (one draw of torch's RNG)."""
    return p >= 1.0 or (p > 0.0 and bool(torch.rand(()) < p))


def modulate_levels(pewa: nn.ModuleDict, feats: dict[str, torch.Tensor],
                    points: list[torch.Tensor]) -> dict[str, torch.Tensor]:
    """Backbone features with each level in ``pewa`` modulated by its :class:`PEWA`.

    ``feats`` maps level names (``layer2`` ...) to ``(B, C, H, W)`` maps; ``points`` holds
    per image an ``(N_i, 2)`` tensor of input pixels (frame i's points modulate frame i).
    Levels without a PEWA module pass through unchanged."""
    device = next(iter(feats.values())).device
    pts, valid = pad_points(points, device=device)
    out = dict(feats)
    for level, module in pewa.items():
        out[level] = module(out[level], pts, valid, STRIDES[level])
    return out


def build_pewa(channels: dict[str, int], levels, sigma: float, mask: str, hidden: int) -> nn.ModuleDict | None:
    """One :class:`PEWA` per modulated backbone level (``channels``: level -> C), or
    ``None`` when no level is modulated."""
    if not levels:
        return None
    return nn.ModuleDict({lv: PEWA(channels[lv], sigma, mask, hidden) for lv in levels})
