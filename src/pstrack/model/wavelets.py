"""Single-level 2-D Haar wavelet transform of feature maps, with an exact inverse.

The forward transform is one grouped stride-2 convolution with four fixed 2x2 kernels per
channel; the inverse is the matching transposed convolution. The four kernels form an
orthonormal basis of the 2x2 block, so the transposed convolution inverts the forward one
exactly (up to float rounding).

Conventions (identical to PyWavelets' ``pywt.dwt2(x, 'haar')``, signs included): for a 2x2
block ``[[a, b], [c, d]]`` (rows top to bottom)

- ``LL = (a + b + c + d) / 2``  (pywt's ``cA``)
- ``LH = (a + b - c - d) / 2``  (pywt's ``cH``, horizontal edges)
- ``HL = (a - b + c - d) / 2``  (pywt's ``cV``, vertical edges)
- ``HH = (a - b - c + d) / 2``  (pywt's ``cD``)

Odd heights or widths are padded by repeating the last row / column (for one sample this
equals pywt's default ``'symmetric'`` mode); :func:`idwt2` crops back to the size it is told.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

_HAAR = torch.tensor([
    [[1.0, 1.0], [1.0, 1.0]],     # LL
    [[1.0, 1.0], [-1.0, -1.0]],   # LH
    [[1.0, -1.0], [1.0, -1.0]],   # HL
    [[1.0, -1.0], [-1.0, 1.0]],   # HH
]) / 2.0


def _kernel(channels: int, like: torch.Tensor) -> torch.Tensor:
    """The ``(4*C, 1, 2, 2)`` grouped-convolution weight, in ``like``'s dtype and device."""
    return _HAAR.to(device=like.device, dtype=like.dtype).unsqueeze(1).repeat(channels, 1, 1, 1)


def pad_even(x: torch.Tensor) -> torch.Tensor:
    """Pad ``(B, C, H, W)`` on the bottom / right by one replicated row / column where H / W
    is odd, so that both become even."""
    ph, pw = x.shape[-2] % 2, x.shape[-1] % 2
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return x


def dwt2(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Haar DWT of a feature map.

    Args:
        x: ``(B, C, H, W)`` float tensor (any H, W >= 1; odd sizes are padded, see module doc).

    Returns:
        ``(ll, high)``: ``ll`` is ``(B, C, ceil(H/2), ceil(W/2))``; ``high`` is
        ``(B, C, 3, ceil(H/2), ceil(W/2))`` holding the LH, HL, HH sub-bands in that order.
    """
    if x.dim() != 4:
        raise ValueError(f"dwt2 expects a (B, C, H, W) tensor, got shape {tuple(x.shape)}")
    b, c = x.shape[:2]
    x = pad_even(x)
    y = F.conv2d(x, _kernel(c, x), stride=2, groups=c)           # (B, 4C, H/2, W/2)
    y = y.view(b, c, 4, y.shape[-2], y.shape[-1])
    return y[:, :, 0], y[:, :, 1:]


def idwt2(ll: torch.Tensor, high: torch.Tensor,
          size: tuple[int, int] | None = None) -> torch.Tensor:
    """Inverse of :func:`dwt2`.

    Args:
        ll: ``(B, C, h, w)`` low-frequency band.
        high: ``(B, C, 3, h, w)`` LH, HL, HH bands.
        size: ``(H, W)`` of the original map, to crop the padding :func:`dwt2` added for odd
            sizes; ``None`` returns the full ``(2h, 2w)``.

    Returns:
        ``(B, C, H, W)`` feature map.
    """
    if high.dim() != 5 or high.shape[2] != 3 or high.shape[:2] != ll.shape[:2] \
            or high.shape[-2:] != ll.shape[-2:]:
        raise ValueError(f"idwt2: bands of shapes {tuple(ll.shape)} and {tuple(high.shape)} "
                         "do not fit (expected (B, C, h, w) and (B, C, 3, h, w))")
    b, c, h, w = ll.shape
    if high.dtype != ll.dtype:
        high = high.to(ll.dtype)
    y = torch.cat([ll.unsqueeze(2), high], dim=2).reshape(b, 4 * c, h, w)
    x = F.conv_transpose2d(y, _kernel(c, y), stride=2, groups=c)
    if size is not None:
        x = x[..., : size[0], : size[1]]
    return x
