"""Gaussian heat-maps of a batch of point sets, built without per-point Python loops.

Coordinates: points come in pixels of the input image. A feature map of stride ``s`` has
cell ``(j, i)`` covering pixels ``[i*s, (i+1)*s) x [j*s, (j+1)*s)``, so a point ``(x, y)``
lies at continuous cell coordinate ``(x/s - 0.5, y/s - 0.5)`` (cell centres at integers)
and in cell ``(floor(y/s), floor(x/s))``. Sigmas are in feature cells.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.nn.utils.rnn import pad_sequence


def pad_points(points: Sequence[torch.Tensor], device: torch.device | str | None = None,
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack per-image point sets of different lengths.

    Args:
        points: per image a ``(N_i, 2)`` tensor of ``(x, y)`` (pixels); ``N_i`` may be 0.
        device: where to put the result (default: that of the first tensor).

    Returns:
        ``(pts, valid)``: ``pts`` ``(B, Nmax, 2)`` float32 (padding rows are 0) and ``valid``
        ``(B, Nmax)`` bool marking real points.
    """
    padded, valid = pad_rows(points, width=2, device=device)
    return padded, valid


def pad_rows(rows: Sequence[torch.Tensor], width: int | None = None,
             device: torch.device | str | None = None, padding_value: float = 0.0,
             dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad per-image tensors ``(N_i, *F)`` (or ``(N_i,)``) to ``(B, Nmax, *F)`` plus a
    ``(B, Nmax)`` validity mask. ``width`` reshapes each to ``(N_i, width)`` first."""
    if device is None:
        device = rows[0].device if len(rows) else "cpu"
    seq = [torch.as_tensor(r).to(device=device, dtype=dtype) for r in rows]
    if width is not None:
        seq = [r.reshape(-1, width) for r in seq]
    if not seq:
        shape = (0, 0) if width is None else (0, 0, width)
        return torch.zeros(shape, dtype=dtype, device=device), \
            torch.zeros(0, 0, dtype=torch.bool, device=device)
    padded = pad_sequence(seq, batch_first=True, padding_value=padding_value)
    lengths = torch.tensor([r.shape[0] for r in seq], device=device)
    valid = torch.arange(padded.shape[1], device=device)[None, :] < lengths[:, None]
    return padded, valid


def point_cells(points: torch.Tensor, stride: float, size: tuple[int, int]) -> torch.Tensor:
    """Integer cell ``(col, row)`` of each point on a map of ``size = (H, W)`` cells and
    ``stride`` pixels per cell; points outside the map are clamped onto its border.

    Args:
        points: ``(..., 2)`` pixels ``(x, y)``.

    Returns:
        ``(..., 2)`` long tensor ``(col, row)``.
    """
    h, w = size
    cell = torch.floor(points / stride).long()
    col = cell[..., 0].clamp(0, w - 1)
    row = cell[..., 1].clamp(0, h - 1)
    return torch.stack([col, row], dim=-1)


def gaussian_heatmap(points: torch.Tensor, valid: torch.Tensor, size: tuple[int, int],
                     stride: float, sigma: float | torch.Tensor,
                     snap: bool = False) -> torch.Tensor:
    """Max over points of ``exp(-dx^2 / (2 sx^2) - dy^2 / (2 sy^2))`` on a ``size`` map.

    Args:
        points: ``(B, N, 2)`` pixels ``(x, y)`` of the input image.
        valid: ``(B, N)`` bool, False for padding.
        size: ``(H, W)`` of the map in cells.
        stride: input pixels per cell.
        sigma: in cells; a float, or a tensor broadcastable to ``(B, N, 2)`` giving
            per-point ``(sigma_x, sigma_y)`` (elliptical Gaussians).
        snap: centre each Gaussian on the centre of the point's cell (so the peak is exactly
            1 there, as the centre heat-map target needs) instead of the exact point.

    Returns:
        ``(B, 1, H, W)`` float32 heat-map in [0, 1]; zeros where a frame has no points.
    """
    h, w = size
    b, n = points.shape[:2]
    dev = points.device
    if n == 0:
        return torch.zeros(b, 1, h, w, dtype=torch.float32, device=dev)
    pts = points.float()
    if snap:
        centre = point_cells(pts, stride, size).float()
    else:
        centre = pts / stride - 0.5
    sig = torch.as_tensor(sigma, dtype=torch.float32, device=dev)
    sig = torch.broadcast_to(sig, (b, n, 2)).clamp_min(1e-6)
    xs = torch.arange(w, dtype=torch.float32, device=dev)
    ys = torch.arange(h, dtype=torch.float32, device=dev)
    # separable: (B, N, W) and (B, N, H) factors, outer product -> (B, N, H, W)
    gx = torch.exp(-((xs - centre[..., :1]) ** 2) / (2 * sig[..., :1] ** 2))
    gy = torch.exp(-((ys - centre[..., 1:]) ** 2) / (2 * sig[..., 1:] ** 2))
    g = gy.unsqueeze(-1) * gx.unsqueeze(-2)
    g = g * valid.to(g.dtype)[..., None, None]
    return g.amax(dim=1, keepdim=True)
