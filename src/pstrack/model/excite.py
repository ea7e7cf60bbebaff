"""PEWA's modulation ``X_hat = IDWT(LL, HF * sigmoid(Z)) + X`` as one autograd function.

:func:`excite` computes, for an even-sized ``(B, C, H, W)`` map ``X`` and mask logits ``Z``
(``(B, C, H/2, W/2)``: one mask per channel, shared by its LH, HL and HH bands; or
``(B, 3, H/2, W/2)``: one mask per band, shared by the channels), the PEWA output with the
Haar transform of :mod:`pstrack.model.wavelets`, and writes its backward pass out:

- The Haar transform ``D`` is orthonormal (``D^T = D^-1``), so ``X -> X + D^T P D X``
  (``P`` scales the high bands by ``M``) is self-adjoint: the gradient of ``X`` is the same
  map applied to the incoming gradient.
- For the per-channel mask no sub-band is needed: on a 2x2 block, ``LL / 2`` put back is the
  block's mean ``mu`` and the three high bands put back are ``X - mu``, so
  ``IDWT(LL, HF * m) = mu + m (X - mu)`` exactly, and the mask's gradient is the block sum of
  ``g (X - mu)``.
- The sigmoid is inside; only ``X`` and ``Z`` are stored (no autograd graph of the transform).

Everything is computed in float32 (float64 for float64 inputs) whatever the input dtype
(bf16 under autocast), and cast back to ``X``'s dtype, as the convolution form did. Two implementations of the same
arithmetic: an eager one (strided views of the blocks), and, for large maps, the same
formula through ``torch.compile`` (inductor fuses it into one loop per direction; gcc on a
CPU). ``PSTRACK_PEWA_COMPILE`` chooses: ``auto`` (default: compile for maps of at least
:data:`COMPILE_MIN_ELEMENTS` elements, where the compilation pays for itself), ``1`` (always)
or ``0`` (never). When compilation is unavailable or fails, the eager path runs (one warning).
"""

from __future__ import annotations

import os

import torch

from pstrack.errors import PstrackError, warn
from pstrack.model.wavelets import analysis, blocks, synthesis, unblocks

COMPILE_MIN_ELEMENTS = 2 ** 19   # a 288x384 batch of 4 has 0.88 M at C3; the tests' maps far fewer
COMPILE_ENV = "PSTRACK_PEWA_COMPILE"


# ---------------------------------------------------------------- eager arithmetic
def _quarter(t: torch.Tensor, i: int, j: int) -> torch.Tensor:
    """Pixel ``(i, j)`` of every 2x2 block of ``t`` (a strided view)."""
    return t[..., i::2, j::2]


def _block_mean(x: torch.Tensor) -> torch.Tensor:
    a, b, c, d = blocks(x)
    return (a + b + c + d) * 0.25


def _map_eager(x: torch.Tensor, m: torch.Tensor, per_channel: bool) -> torch.Tensor:
    """``X + IDWT(LL, HF * m)`` of float32 ``x`` with the float32 mask ``m``."""
    if not per_channel:
        ll, high = analysis(x)
        return x + synthesis(ll, high * m.unsqueeze(1))
    q = (1.0 - m) * _block_mean(x)       # X + mu + m (X - mu) = (1 + m) X + (1 - m) mu
    p = 1.0 + m
    y = torch.empty_like(x)
    for i in (0, 1):
        for j in (0, 1):
            torch.addcmul(q, p, _quarter(x, i, j), out=_quarter(y, i, j))
    return y


def _mask_grad_eager(x: torch.Tensor, g: torch.Tensor, per_channel: bool) -> torch.Tensor:
    """Gradient of ``<g, X + IDWT(LL, HF * m)>`` with respect to ``m`` (float32)."""
    if not per_channel:
        return (analysis(g)[1] * analysis(x)[1]).sum(dim=1)
    a, b, c, d = blocks(g * x)          # block sum of g (X - mu) = sum(g X) - mu sum(g)
    ga, gb, gc, gd = blocks(g)
    return (a + b + c + d) - _block_mean(x) * (ga + gb + gc + gd)


def _wide(t: torch.Tensor) -> torch.Tensor:
    """``t`` in float32, or float64 if it is (bf16 / fp16 are computed in float32)."""
    return t.to(torch.promote_types(t.dtype, torch.float32))


def _forward_eager(x, z, per_channel):
    return _map_eager(_wide(x), torch.sigmoid(_wide(z)), per_channel).to(x.dtype)


def _backward_eager(x, z, g, per_channel):
    m = torch.sigmoid(_wide(z))
    gf, xf = _wide(g), _wide(x)
    gx = _map_eager(gf, m, per_channel)
    gz = _mask_grad_eager(xf, gf, per_channel) * m * (1.0 - m)
    return gx.to(x.dtype), gz.to(z.dtype)


# ---------------------------------------------------------------- the same, for inductor
def _blocks_out(x: torch.Tensor, m: torch.Tensor, blk=None) -> torch.Tensor:
    """The per-channel map on blocks: ``(1 + m) X + (1 - m) mu`` per block pixel."""
    a, b, c, d = blocks(x) if blk is None else blk
    q = (1.0 - m) * ((a + b + c + d) * 0.25)
    p = 1.0 + m
    return unblocks(q + p * a, q + p * b, q + p * c, q + p * d)


def _forward_pure(x, z, per_channel):
    xf, m = _wide(x), torch.sigmoid(_wide(z))
    if not per_channel:
        ll, high = analysis(xf)
        return (xf + synthesis(ll, high * m.unsqueeze(1))).to(x.dtype)
    return _blocks_out(xf, m).to(x.dtype)


def _backward_pure(x, z, g, per_channel):
    m = torch.sigmoid(_wide(z))
    gf, xf = _wide(g), _wide(x)
    if not per_channel:
        gl, gh = analysis(gf)
        gx = gf + synthesis(gl, gh * m.unsqueeze(1))
        gm = (gh * analysis(xf)[1]).sum(dim=1)
    else:
        gb = blocks(gf)
        gx = _blocks_out(gf, m, gb)
        xb = blocks(xf)
        mu = (xb[0] + xb[1] + xb[2] + xb[3]) * 0.25
        gm = (gb[0] * (xb[0] - mu) + gb[1] * (xb[1] - mu) + gb[2] * (xb[2] - mu)
              + gb[3] * (xb[3] - mu))
    return gx.to(x.dtype), (gm * m * (1.0 - m)).to(z.dtype)


class _Compiled:
    """``torch.compile`` of the pure forms, made on first use; ``None`` once it failed."""

    fns: tuple | None | bool = False            # False: not tried yet

    @classmethod
    def get(cls):
        if cls.fns is False:
            try:
                cls.fns = (torch.compile(_forward_pure, dynamic=False),
                           torch.compile(_backward_pure, dynamic=False))
            except Exception as exc:  # noqa: BLE001  (no torch.compile on this platform)
                cls.disable(exc)
        return cls.fns

    @classmethod
    def disable(cls, exc: Exception) -> None:
        cls.fns = None
        warn(f"PEWA: torch.compile unavailable ({type(exc).__name__}: {str(exc)[:200]}); "
             "using the eager implementation")


def use_compiled(x: torch.Tensor) -> bool:
    """Whether :func:`excite` takes the compiled path for a map like ``x`` (module doc)."""
    mode = os.environ.get(COMPILE_ENV, "auto").strip().lower()
    if mode in ("0", "off", "false", "no"):
        return False
    if mode not in ("1", "on", "true", "yes", "auto"):
        raise PstrackError(f"{COMPILE_ENV} must be auto, 1 or 0, got {mode!r}")
    if mode == "auto" and x.numel() < COMPILE_MIN_ELEMENTS:
        return False
    return _Compiled.get() is not None


def _run(which: int, eager, *args):
    """Call the compiled function ``which`` (0 forward, 1 backward) or, where compilation is
    off or fails, ``eager``."""
    if use_compiled(args[0]):
        try:
            return _Compiled.fns[which](*args)
        except Exception as exc:  # noqa: BLE001  (a compiler error: eager from now on)
            _Compiled.disable(exc)
    return eager(*args)


class _Excite(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, z, per_channel):
        ctx.per_channel = per_channel
        ctx.save_for_backward(x, z)
        return _run(0, _forward_eager, x, z, per_channel)

    @staticmethod
    def backward(ctx, g):
        x, z = ctx.saved_tensors
        gx, gz = _run(1, _backward_eager, x, z, g.contiguous(), ctx.per_channel)
        return gx, gz, None


def excite(x: torch.Tensor, logits: torch.Tensor, per_channel: bool = True) -> torch.Tensor:
    """``X + IDWT(LL, HF * sigmoid(logits))`` (module doc).

    Args:
        x: ``(B, C, H, W)`` float map, H and W even.
        logits: ``(B, C, H/2, W/2)`` (``per_channel``) or ``(B, 3, H/2, W/2)`` mask logits.

    Returns:
        ``(B, C, H, W)`` in ``x``'s dtype; gradients flow to ``x`` and ``logits``.
    """
    if x.dim() != 4:
        raise PstrackError(f"PEWA excite: map must be (B, C, H, W), got {tuple(x.shape)}")
    b, c, hh, ww = x.shape
    k = c if per_channel else 3
    if hh % 2 or ww % 2 or tuple(logits.shape) != (b, k, hh // 2, ww // 2):
        raise PstrackError(f"PEWA excite: map {tuple(x.shape)} (even sizes) and mask logits "
                           f"{tuple(logits.shape)} (expected {(b, k, hh // 2, ww // 2)}) do not fit")
    return _Excite.apply(x.contiguous(), logits.contiguous(), per_channel)
