"""Frame ranges: ``"FIRST-LAST"`` strings (1-based, inclusive) and the rows inside one."""

from __future__ import annotations

import numpy as np

from pstrack.errors import PstrackError


def parse_frame_range(text) -> tuple[int, int] | None:
    """``"1-397"`` (or ``[1, 397]``, or ``None``) -> ``(1, 397)``: first and last frame, 1-based, inclusive."""
    if text is None:
        return None
    try:
        if isinstance(text, str):
            a, b = text.replace(":", "-").split("-")
        else:
            a, b = text
        first, last = int(a), int(b)
    except (TypeError, ValueError):
        raise PstrackError(f"frame range must be 'FIRST-LAST' (e.g. 1-397), got {text!r}") from None
    if first < 1 or last < first:
        raise PstrackError(f"frame range must have 1 <= FIRST <= LAST, got {first}-{last}")
    return first, last



def in_range(frames: np.ndarray, frame_range) -> np.ndarray:
    """``(N,)`` bool: which of ``frames`` lie in ``frame_range`` ``(first, last)`` (all when ``None``)."""
    if frame_range is None:
        return np.ones(len(frames), bool)
    return (frames >= frame_range[0]) & (frames <= frame_range[1])
