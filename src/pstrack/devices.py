"""Which torch device a command runs on."""

from __future__ import annotations

import torch

from pstrack.errors import PstrackError


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when a GPU is available, else ``cpu``; ``cuda`` without a GPU
    is an error; other values (``cpu``, ``cuda:1``) pass through."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise PstrackError(f"--device {device} asked for, but no CUDA device is available")
    return device


def amp_dtype(amp: str, device: str) -> torch.dtype | None:
    """The autocast dtype for ``amp`` on ``device`` (``None``: fp32)."""
    if amp == "off":
        return None
    if amp == "fp16":
        if not device.startswith("cuda"):
            raise PstrackError("amp 'fp16' needs a CUDA device (use bf16 on CPU)")
        return torch.float16
    if amp == "bf16" or not device.startswith("cuda"):
        return torch.bfloat16
    return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
