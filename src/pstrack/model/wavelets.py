"""Single-level 2-D Haar wavelet transform of feature maps, with an exact inverse.

Conventions (identical to PyWavelets' ``pywt.dwt2(x, 'haar')``, signs included): for a 2x2
block ``[[a, b], [c, d]]`` (rows top to bottom)

- ``LL = (a + b + c + d) / 2``  (pywt's ``cA``)
- ``LH = (a + b - c - d) / 2``  (pywt's ``cH``, horizontal edges)
- ``HL = (a - b + c - d) / 2``  (pywt's ``cV``, vertical edges)
- ``HH = (a - b - c + d) / 2``  (pywt's ``cD``)

The four kernels form an orthonormal basis of the 2x2 block, so the inverse is the
transpose: the synthesis puts the same sums back. Both directions are a few additions on
the four strided views of the blocks (:func:`analysis`, :func:`synthesis`), and each is a
:class:`torch.autograd.Function` whose backward pass is the other direction applied to the
incoming gradient (the adjoint of an orthonormal transform is its inverse): autograd keeps
no graph of the additions and stores no input (gradcheck in double precision is tested).

Odd heights or widths are padded by repeating the last row / column (for one sample this
equals pywt's default ``'symmetric'`` mode); :func:`idwt2` crops back to the size it is told.
Under autocast, :func:`dwt2` and :func:`idwt2` compute in the autocast dtype, as the
convolutions they are equal to would.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def pad_even(x: torch.Tensor) -> torch.Tensor:
    """Pad ``(B, C, H, W)`` on the bottom / right by one replicated row / column where H / W
    is odd, so that both become even."""
    ph, pw = x.shape[-2] % 2, x.shape[-1] % 2
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return x


def blocks(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The four strided views ``a, b, c, d`` (top-left, top-right, bottom-left,
    bottom-right) of the 2x2 blocks of an even-sized ``(B, C, H, W)`` map, each
    ``(B, C, H/2, W/2)``."""
    return x[..., 0::2, 0::2], x[..., 0::2, 1::2], x[..., 1::2, 0::2], x[..., 1::2, 1::2]


def unblocks(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`blocks`: interleave four ``(B, C, h, w)`` maps into ``(B, C, 2h, 2w)``."""
    top = torch.stack((a, b), dim=-1)                    # (B, C, h, w, 2)
    bottom = torch.stack((c, d), dim=-1)
    x = torch.stack((top, bottom), dim=-3)               # (B, C, h, 2, w, 2)
    return x.reshape(*a.shape[:-2], 2 * a.shape[-2], 2 * a.shape[-1])


def analysis(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Haar analysis of an even-sized ``(B, C, H, W)`` map (no checks, no autograd
    function): ``(ll (B, C, H/2, W/2), high (B, C, 3, H/2, W/2))``."""
    a, b, c, d = blocks(x)
    s1, s2, d1, d2 = a + b, c + d, a - b, c - d
    ll = (s1 + s2) * 0.5
    high = torch.stack(((s1 - s2) * 0.5, (d1 + d2) * 0.5, (d1 - d2) * 0.5), dim=2)
    return ll, high


def synthesis(ll: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Haar synthesis (inverse of :func:`analysis`): ``(B, C, h, w)`` and
    ``(B, C, 3, h, w)`` bands -> ``(B, C, 2h, 2w)``."""
    lh, hl, hh = high.unbind(2)
    p, q, r, s = ll + lh, ll - lh, hl + hh, hl - hh
    return unblocks((p + r) * 0.5, (p - r) * 0.5, (q + s) * 0.5, (q - s) * 0.5)


class HaarDWT(torch.autograd.Function):
    """Haar analysis of an even-sized map; backward = synthesis of the incoming gradients."""

    @staticmethod
    def forward(ctx, x):
        return analysis(x)

    @staticmethod
    def backward(ctx, g_ll, g_high):
        return synthesis(g_ll, g_high)


class HaarIDWT(torch.autograd.Function):
    """Haar synthesis; backward = analysis of the incoming gradient."""

    @staticmethod
    def forward(ctx, ll, high):
        return synthesis(ll, high)

    @staticmethod
    def backward(ctx, g):
        return analysis(g)


def _autocast_dtype(t: torch.Tensor) -> torch.Tensor:
    """``t`` in the autocast dtype of its device when autocast is on there (as a convolution
    would compute), else unchanged."""
    dev = t.device.type
    if t.is_floating_point() and torch.is_autocast_enabled(dev):
        return t.to(torch.get_autocast_dtype(dev))
    return t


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
    return HaarDWT.apply(pad_even(_autocast_dtype(x)))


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
    ll = _autocast_dtype(ll)
    high = high.to(ll.dtype)
    x = HaarIDWT.apply(ll, high)
    if size is not None:
        x = x[..., : size[0], : size[1]]
    return x
