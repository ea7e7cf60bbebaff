"""A static background image of a sequence, for the GrabCut backend's motion cue.

Pseudo-labelling is offline, so every frame it labels is available: the per-pixel
temporal median of frames sampled across **the labelled frames** (never the others, e.g.
the scored frames of a train / score split) removes the moving objects and leaves the
background (for a fixed camera). :func:`background_model` checks that the camera is
fixed enough for this to be meaningful.

**What counts as moving** is set from the sequence, not a fixed number of grey levels: the
background's noise level (:func:`background_noise`, the typical residual of the static pixels
of the sampled frames, in grey levels) times ``NOISE_FACTOR``
(:func:`motion_threshold_from_noise`). Frames that are all dimmed or washed out by some
factor get a threshold scaled by about that factor (integer pixels add a little
quantisation noise), and so the same moving pixels. ``NOISE_FACTOR`` (22) reproduces the
fixed 30 grey levels of earlier versions on the real sequences that constant was used on
(noise levels 1.47 and 1.25 on the clicked halves of PETS09-S2L1 and TUD-Campus).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOISE_FACTOR = 22.0            # motion threshold / background noise level (module docstring)


def median_background(frames: list[np.ndarray]) -> np.ndarray:
    """Per-pixel median of RGB uint8 frames ``(H, W, 3)`` -> float32 ``(H, W, 3)``."""
    if not frames:
        raise ValueError("median_background needs at least one frame")
    return np.median(np.stack(frames), axis=0).astype(np.float32)


def moving_fraction(frame: np.ndarray, background: np.ndarray, threshold: float) -> float:
    """Fraction of pixels whose largest per-channel difference to ``background`` exceeds
    ``threshold`` (grey levels, 0-255)."""
    return float(np.mean(np.abs(frame.astype(np.float32) - background).max(axis=2) > threshold))


def background_noise(frames: list[np.ndarray], background: np.ndarray) -> float:
    """Noise level (grey levels) of a background model: the mean of the lower half of the
    per-pixel largest per-channel ``|frame - background|`` over ``frames`` (RGB uint8). The
    lower half is static background as long as moving objects cover less than half of the
    pixels; its mean (not its median) varies smoothly with the noise although pixels are
    integers. NaN without frames."""
    if not frames:
        return float("nan")
    res = np.concatenate([np.abs(f.astype(np.float32) - background).max(axis=2).ravel() for f in frames])
    half = np.partition(res, len(res) // 2)[: max(len(res) // 2, 1)]
    return float(half.mean())


def motion_threshold_from_noise(noise: float, factor: float = NOISE_FACTOR, floor: float = 1.0) -> float:
    """Grey levels (0-255) that count as moving against a background of noise level ``noise``
    (:func:`background_noise`): ``factor * noise``, at least ``floor`` (a noiseless
    rendering); ``factor`` itself when the noise is unknown (NaN)."""
    return float(max(factor * noise, floor)) if np.isfinite(noise) else float(factor)


@dataclass
class BackgroundModel:
    """A sequence's background and what counts as moving against it.

    Attributes:
        image: float32 RGB ``(H, W, 3)`` median of the sampled frames (``None``: too few frames).
        static: whether the camera looks static (at most ``max_moving`` of the pixels move).
        noise: :func:`background_noise` (grey levels; NaN without image).
        threshold: grey levels that count as moving (given, or derived from ``noise``).
        derived: whether ``threshold`` was derived from the noise.
        moving: mean share of the sampled frames' pixels over ``threshold``.
    """

    image: np.ndarray | None
    static: bool
    noise: float
    threshold: float
    derived: bool
    moving: float = float("nan")


def background_model(seq, num_samples: int = 30, threshold: float | None = None, max_moving: float = 0.25,
                     frames=None, noise_factor: float = NOISE_FACTOR) -> BackgroundModel:
    """The :class:`BackgroundModel` of a :class:`~pstrack.data.sequence.Sequence`.

    The median of ``num_samples`` frames spread over ``frames`` (1-based frame numbers, e.g.
    those that have points; ``None``: the whole sequence), its noise level, the motion
    threshold (``threshold`` grey levels, or ``None``: ``noise_factor`` times the noise), and
    whether the camera looks static: on average at most ``max_moving`` of the pixels of those
    frames differ from the median by over the threshold (else a moving camera, or too few
    frames to remove the objects). Reads only frames among ``frames``."""
    numbers = seq.frame_numbers
    if frames is not None:
        wanted = {int(k) for k in frames}
        numbers = [k for k in numbers if k in wanted]
    if len(numbers) < 3:
        thr = noise_factor if threshold is None else threshold
        return BackgroundModel(None, False, float("nan"), float(thr), threshold is None)
    pick = np.unique(np.linspace(0, len(numbers) - 1, min(num_samples, len(numbers))).round().astype(int))
    frames = [seq.frame(numbers[i]) for i in pick]
    bg = median_background(frames)
    noise = background_noise(frames, bg)
    thr = motion_threshold_from_noise(noise, noise_factor) if threshold is None else float(threshold)
    moving = float(np.mean([moving_fraction(f, bg, thr) for f in frames]))
    return BackgroundModel(bg, moving <= max_moving, noise, thr, threshold is None, moving)


def sequence_background(seq, num_samples: int = 30, threshold: float | None = None,
                        max_moving: float = 0.25, frames=None) -> np.ndarray | None:
    """The background image of a :class:`~pstrack.data.sequence.Sequence` (float32 RGB
    ``(H, W, 3)``), or ``None`` when the camera does not look static (:func:`background_model`;
    ``threshold`` in grey levels, ``None``: derived from the sequence's noise)."""
    model = background_model(seq, num_samples, threshold, max_moving, frames)
    return model.image if model.static else None


def clicks_on_motion(frame, background: np.ndarray, points, threshold: float = 30.0, samples: int = 10,
                     radius: int = 3) -> float:
    """Share of the clicks that land on moving pixels of a background model.

    Args:
        frame: ``frame(k)`` -> RGB uint8 image of 1-based frame ``k``.
        background: float32 RGB ``(H, W, 3)`` (:func:`sequence_background`).
        points: a :class:`~pstrack.labels.points.PointTable`; only clicks (``conf == 1``) count.
        threshold: grey levels (0-255) that count as moving.
        samples: frames (spread over the clicked ones) looked at.
        radius: a click counts as on motion when most of the ``(2 r + 1)^2`` pixels around it
            (pixels) differ from the background by more than ``threshold``.

    A median background made of too few frames, or of frames where people stand still,
    still holds the people: their clicks then fall on "static" pixels, and the motion cue
    marks nothing of them (MOT17-mini's 4-8 frame sequences: 2-44 % of the clicks on
    motion; PETS09-S2L1 89 %, TUD-Campus 47 %). NaN without clicks.
    """
    clicks = points.select(points.conf >= 1.0)
    if len(clicks) == 0:
        return float("nan")
    frames = np.unique(clicks.frame)
    pick = frames[np.unique(np.linspace(0, len(frames) - 1, min(samples, len(frames))).round().astype(int))]
    hits = []
    for k in pick:
        moving = np.abs(frame(int(k)).astype(np.float32) - background).max(axis=2) > threshold
        h, w = moving.shape
        for x, y in clicks.xy[clicks.frame == k]:
            x0, y0 = int(max(0, round(x) - radius)), int(max(0, round(y) - radius))
            win = moving[y0:min(h, int(round(y)) + radius + 1), x0:min(w, int(round(x)) + radius + 1)]
            hits.append(bool(win.size) and win.mean() > 0.5)
    return float(np.mean(hits)) if hits else float("nan")
