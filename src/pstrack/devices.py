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
