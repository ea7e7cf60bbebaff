"""Which torch device a command runs on."""

from __future__ import annotations

import functools

import torch

from pstrack.errors import PstrackError, warn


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


INFERENCE_PRECISIONS = ("auto", "bf16", "fp32")


def cpu_has_bf16_units() -> bool:
    """Whether this CPU does bf16 arithmetic in hardware (AVX512-BF16 or AMX, as torch
    reports them); without them bf16 is emulated and slower than float32."""
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in checks)


def inference_bf16(precision: str, device: str) -> bool:
    """Whether a dense detector tracks in bf16 for ``precision`` on ``device``: ``fp32`` no;
    ``bf16`` yes (CPU only: an error on CUDA); ``auto`` on a CPU with bf16 units
    (:func:`cpu_has_bf16_units`), float32 elsewhere. On the validation frames of the PETS
    benchmark's six detectors bf16 moved HOTA by 0.02-0.09 and found 99.8-100 % of
    float32's detections (docs/results.md)."""
    if precision not in INFERENCE_PRECISIONS:
        raise PstrackError(f"precision must be one of {', '.join(INFERENCE_PRECISIONS)}, got {precision!r}")
    if precision == "fp32":
        return False
    on_cpu = str(device) == "cpu"
    if precision == "bf16":
        if not on_cpu:
            raise PstrackError(f"precision bf16 is the CPU's bf16 path; on {device} use auto or fp32")
        if not cpu_has_bf16_units():
            _warn_emulated_bf16()
        return True
    return on_cpu and cpu_has_bf16_units()


@functools.cache
def _warn_emulated_bf16() -> None:
    """Say once per process that forced bf16 is emulated on this CPU."""
    warn("precision bf16 on a CPU without bf16 units: bf16 is emulated there and slower than "
         "float32 (auto would choose float32)")
