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
    """The training autocast dtype for ``amp`` on ``device`` (``None``: float32).

    ``off``: float32. ``fp16``: CUDA only. ``bf16``: bf16 autocast; on a CPU without bf16
    units it is emulated there (several times slower than float32) and said so once.
    ``auto``: on CUDA bf16 where the GPU supports it, else fp16 (with a gradient scaler); on a
    CPU bf16 only where it has bf16 units (:func:`cpu_has_bf16_units`), float32 elsewhere:
    the rule inference follows too (:func:`inference_bf16`)."""
    if amp not in TRAINING_PRECISIONS:
        raise PstrackError(f"amp must be one of {', '.join(TRAINING_PRECISIONS)}, got {amp!r}")
    if amp == "off":
        return None
    on_cuda = str(device).startswith("cuda")
    if amp == "fp16":
        if not on_cuda:
            raise PstrackError("amp 'fp16' needs a CUDA device (use bf16 on CPU)")
        return torch.float16
    if on_cuda:
        if amp == "bf16":
            return torch.bfloat16
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if amp == "bf16":
        if not cpu_has_bf16_units():
            _warn_emulated_bf16()
        return torch.bfloat16
    return torch.bfloat16 if cpu_has_bf16_units() else None


TRAINING_PRECISIONS = ("auto", "bf16", "fp16", "off")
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
    warn("bf16 on a CPU without bf16 units: bf16 is emulated there and several times slower "
         "than float32 (auto would choose float32)")
