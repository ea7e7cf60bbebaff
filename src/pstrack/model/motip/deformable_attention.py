"""Multi-scale deformable attention (Zhu et al., Deformable DETR, ICLR 2021).

Each query looks at ``n_points`` sampled locations per head and per feature level around
its reference point and sums their values with learned weights (softmax over levels and
points together). Locations are **normalised** image coordinates ``(x, y)`` in [0, 1],
``0`` the left / top edge of the map and ``1`` the right / bottom edge, so a level of
``W`` cells has cell ``i``'s centre at ``(i + 0.5) / W``. Bilinear sampling treats
everything outside the map as zero (``grid_sample`` with ``align_corners=False`` and zero
padding).

Two implementations of the core:

- :func:`ms_deform_attn_torch`: pure PyTorch (one ``grid_sample`` per level), CPU and CUDA,
  any float dtype, autograd as usual.
- A compiled kernel: the ``MultiScaleDeformableAttention`` extension that Deformable DETR's
  users build (``ms_deform_attn_forward`` / ``ms_deform_attn_backward``); used on CUDA when
  importable (``impl='auto'``) or on request (``impl='compiled'``). It runs in float32.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from pstrack.errors import PstrackError

_KERNEL = None
_KERNEL_TRIED = False


def compiled_kernel():
    """The ``MultiScaleDeformableAttention`` extension module if it is installed, else ``None``."""
    global _KERNEL, _KERNEL_TRIED
    if not _KERNEL_TRIED:
        _KERNEL_TRIED = True
        try:
            import MultiScaleDeformableAttention as kernel
        except ImportError:
            kernel = None
        _KERNEL = kernel
    return _KERNEL


def ms_deform_attn_torch(value: torch.Tensor, spatial_shapes: Sequence[tuple[int, int]],
                         sampling_locations: torch.Tensor,
                         attention_weights: torch.Tensor) -> torch.Tensor:
    """Core of multi-scale deformable attention in pure PyTorch.

    Args:
        value: ``(B, S, H, C)`` per-head values of all levels, flattened level after level
            (row-major within a level), ``S = sum(h_l * w_l)``.
        spatial_shapes: per level ``(h_l, w_l)`` in cells.
        sampling_locations: ``(B, Q, H, L, P, 2)`` normalised ``(x, y)`` (module doc).
        attention_weights: ``(B, Q, H, L, P)``, the weights of the samples.

    Returns:
        ``(B, Q, H * C)``: per query the heads' weighted sums, concatenated.
    """
    b, s, heads, c = value.shape
    _, q, _, levels, points, _ = sampling_locations.shape
    sizes = [int(h) * int(w) for h, w in spatial_shapes]
    if sum(sizes) != s:
        raise PstrackError(f"value has {s} positions but the spatial shapes hold {sum(sizes)}")
    grids = 2.0 * sampling_locations - 1.0                     # grid_sample's [-1, 1]
    sampled = []
    for lvl, (v, (h, w)) in enumerate(zip(value.split(sizes, dim=1), spatial_shapes)):
        # (B, h*w, H, C) -> (B*H, C, h, w)
        v = v.permute(0, 2, 3, 1).reshape(b * heads, c, int(h), int(w))
        # (B, Q, H, P, 2) -> (B*H, Q, P, 2)
        g = grids[:, :, :, lvl].transpose(1, 2).reshape(b * heads, q, points, 2).to(v.dtype)
        sampled.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros",
                                     align_corners=False))         # (B*H, C, Q, P)
    stacked = torch.stack(sampled, dim=-2).flatten(-2)             # (B*H, C, Q, L*P)
    weights = attention_weights.transpose(1, 2).reshape(b * heads, 1, q, levels * points)
    out = (stacked * weights.to(stacked.dtype)).sum(-1)            # (B*H, C, Q)
    return out.view(b, heads * c, q).transpose(1, 2).contiguous()


class _CompiledMSDA(torch.autograd.Function):
    """Autograd wrapper of the compiled kernel (float32 inputs)."""

    @staticmethod
    def forward(ctx, value, shapes, level_start, locations, weights, im2col_step):
        kernel = compiled_kernel()
        ctx.im2col_step = im2col_step
        out = kernel.ms_deform_attn_forward(value, shapes, level_start, locations, weights,
                                            im2col_step)
        ctx.save_for_backward(value, shapes, level_start, locations, weights)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        value, shapes, level_start, locations, weights = ctx.saved_tensors
        g_value, g_loc, g_w = compiled_kernel().ms_deform_attn_backward(
            value, shapes, level_start, locations, weights, grad_out.contiguous(), ctx.im2col_step)
        return g_value, None, None, g_loc, g_w, None


def ms_deform_attn(value: torch.Tensor, spatial_shapes: Sequence[tuple[int, int]],
                   sampling_locations: torch.Tensor, attention_weights: torch.Tensor,
                   impl: str = "auto", im2col_step: int = 64) -> torch.Tensor:
    """Multi-scale deformable attention core with a choice of implementation.

    Arguments as :func:`ms_deform_attn_torch`. ``impl``: ``'torch'``; ``'compiled'`` (the
    kernel, an error when it is not installed or the tensors are not on CUDA); ``'auto'``
    (the kernel for CUDA tensors when installed, else PyTorch). Returns ``(B, Q, H * C)``
    in ``value``'s dtype.
    """
    use_kernel = False
    if impl == "compiled":
        if compiled_kernel() is None:
            raise PstrackError("msda_impl 'compiled' asked for, but the MultiScaleDeformableAttention "
                               "extension is not installed (use 'auto' or 'torch')")
        if not value.is_cuda:
            raise PstrackError("the compiled deformable-attention kernel needs CUDA tensors")
        use_kernel = True
    elif impl == "auto":
        use_kernel = value.is_cuda and compiled_kernel() is not None
    elif impl != "torch":
        raise PstrackError(f"unknown deformable-attention implementation {impl!r}")
    if not use_kernel:
        return ms_deform_attn_torch(value, spatial_shapes, sampling_locations, attention_weights)
    shapes = torch.as_tensor([[int(h), int(w)] for h, w in spatial_shapes], dtype=torch.long,
                             device=value.device)
    start = torch.cat([shapes.new_zeros(1), (shapes[:, 0] * shapes[:, 1]).cumsum(0)[:-1]])
    out = _CompiledMSDA.apply(value.float().contiguous(), shapes, start,
                              sampling_locations.float().contiguous(),
                              attention_weights.float().contiguous(), im2col_step)
    return out.to(value.dtype)


class MSDeformAttn(nn.Module):
    """Multi-scale deformable attention layer.

    Args:
        d_model: channels of queries and values.
        n_levels, n_heads, n_points: feature levels, heads, sampling points per head and level.
        impl: core implementation (:func:`ms_deform_attn`).

    ``forward(query (B, Q, d), reference_points, value (B, S, d), spatial_shapes,
    value_padding_mask=None) -> (B, Q, d)``. ``reference_points`` are normalised, per level:
    ``(B, Q, L, 2)`` points ``(x, y)`` (offsets are in cells of each level) or
    ``(B, Q, L, 4)`` boxes ``(cx, cy, w, h)`` (offsets scale with half the box size).
    ``value_padding_mask`` ``(B, S)`` True marks positions whose value is zeroed.
    """

    def __init__(self, d_model: int = 256, n_levels: int = 4, n_heads: int = 8,
                 n_points: int = 4, impl: str = "auto"):
        super().__init__()
        if d_model % n_heads:
            raise PstrackError(f"d_model {d_model} must be divisible by n_heads {n_heads}")
        self.d_model, self.n_levels, self.n_heads, self.n_points = d_model, n_levels, n_heads, n_points
        self.impl = impl
        self.sampling_offsets = nn.Linear(d_model, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(d_model, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(d_model, d_model)
        self.output_proj = nn.Linear(d_model, d_model)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Offsets start on a ring of directions, one per head, ``k`` cells out for point
        ``k``; attention weights start uniform; projections Xavier-uniform."""
        nn.init.zeros_(self.sampling_offsets.weight)
        angle = torch.arange(self.n_heads, dtype=torch.float32) * (2.0 * math.pi / self.n_heads)
        ring = torch.stack([angle.cos(), angle.sin()], dim=-1)
        ring = ring / ring.abs().max(dim=-1, keepdim=True).values          # onto the unit square
        ring = ring[:, None, None, :].repeat(1, self.n_levels, self.n_points, 1)
        ring = ring * torch.arange(1, self.n_points + 1, dtype=torch.float32)[None, None, :, None]
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(ring.reshape(-1))
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        for lin in (self.value_proj, self.output_proj):
            nn.init.xavier_uniform_(lin.weight)
            nn.init.zeros_(lin.bias)

    def sampling(self, query: torch.Tensor, reference_points: torch.Tensor,
                 spatial_shapes: Sequence[tuple[int, int]]) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampling locations ``(B, Q, H, L, P, 2)`` (normalised) and attention weights
        ``(B, Q, H, L, P)`` of the queries."""
        b, q, _ = query.shape
        h, lv, p = self.n_heads, self.n_levels, self.n_points
        offsets = self.sampling_offsets(query).view(b, q, h, lv, p, 2)
        weights = self.attention_weights(query).view(b, q, h, lv * p).softmax(-1).view(b, q, h, lv, p)
        ref = reference_points[:, :, None, :, None, :]
        if reference_points.shape[-1] == 2:
            wh = torch.as_tensor([[w, hh] for hh, w in spatial_shapes], dtype=offsets.dtype,
                                 device=offsets.device)                    # (L, 2) as (x, y)
            loc = ref[..., :2] + offsets / wh[None, None, None, :, None, :]
        elif reference_points.shape[-1] == 4:
            loc = ref[..., :2] + offsets / p * ref[..., 2:] * 0.5
        else:
            raise PstrackError(f"reference points must end in 2 or 4 values, got "
                               f"{reference_points.shape[-1]}")
        return loc, weights

    def forward(self, query: torch.Tensor, reference_points: torch.Tensor, value: torch.Tensor,
                spatial_shapes: Sequence[tuple[int, int]],
                value_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        b, s, _ = value.shape
        v = self.value_proj(value)
        if value_padding_mask is not None:
            v = v.masked_fill(value_padding_mask[..., None], 0.0)
        v = v.view(b, s, self.n_heads, self.d_model // self.n_heads)
        loc, weights = self.sampling(query, reference_points, spatial_shapes)
        out = ms_deform_attn(v, spatial_shapes, loc, weights, self.impl)
        return self.output_proj(out)
