"""Train / validation / score frame ranges of a run, and the checks that keep them apart.

A run trains its detector on the **fit** frames, makes every choice (BYTE's thresholds,
the detector's checkpoint) on the **validation** frames, and scores on the **score**
frames, which nothing reads before the final score. The validation frames are carved
from the training range (the user's ``train_frames``): the detector is fitted on the rest.

Rules (:func:`resolve_split`; frames 1-based, ranges inclusive):

- when the training and scored sequences are the same (or overlap) and no range is given,
  the **default split** is MOT17's "half" protocol: train on frames
  ``1..floor(n/2)``, score on ``floor(n/2)+1..n`` (PETS09-S2L1, 795 frames: 1-397 / 398-795);
- one range given, the other is the rest of the sequence on its side (train before the
  scored frames, or scored after the training frames);
- validation: ``val_frames`` when given (it must lie inside the training range and touch
  one of its ends), else the last :data:`VAL_FRACTION` (rounded up) of the training range
  (PETS09-S2L1: train 1-397 -> fit 1-317, validate 318-397);
- training (and validation) frames that overlap the scored frames of the same sequence
  are refused with a :class:`~pstrack.errors.PstrackError`;
- training and scored sequences that are disjoint may use all their frames (``None``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pstrack.data.ranges import parse_frame_range
from pstrack.errors import PstrackError

TRAIN_FRACTION = 0.5    # MOT17's "half" split when no range is given
VAL_FRACTION = 0.2      # of the training range, its last frames
MIN_FIT_FRAMES = 1


def parse_range(text) -> tuple[int, int] | None:
    """``"1-397"`` (or ``[1, 397]``, or ``None``) -> ``(1, 397)``; bad text is an error."""
    return parse_frame_range(text)


def range_text(r: tuple[int, int] | None) -> str | None:
    """``(1, 397)`` -> ``'1-397'`` (``None`` stays ``None``)."""
    return None if r is None else f"{r[0]}-{r[1]}"


def _overlap(a, b) -> bool:
    return a is None or b is None or (a[0] <= b[1] and b[0] <= a[1])


@dataclass(frozen=True)
class FrameSplit:
    """The frame ranges of a run (``(first, last)``, 1-based inclusive; ``None``: all).

    Attributes:
        train: what the user gave as training frames (fit + validation).
        fit: the frames the detector is trained on.
        val: the validation frames (carved from ``train``).
        score: the scored frames.
        default: True when no range was given and the default split was applied.
    """

    train: tuple[int, int] | None
    fit: tuple[int, int] | None
    val: tuple[int, int] | None
    score: tuple[int, int] | None
    default: bool = False

    def describe(self) -> str:
        """One line for logs and reports."""
        f = lambda r: "all" if r is None else f"{r[0]}-{r[1]}"
        return (f"fit frames {f(self.fit)}, validate {f(self.val)} (together the training frames "
                f"{f(self.train)}), score {f(self.score)}"
                + (" (default split)" if self.default else ""))


def carve_validation(train: tuple[int, int], val: tuple[int, int] | None = None,
                     fraction: float = VAL_FRACTION) -> tuple[tuple[int, int], tuple[int, int]]:
    """``(fit, val)`` of a training range: ``val`` as given (inside ``train``, at one of
    its ends) or its last ``ceil(fraction * len)`` frames; ``fit`` is the rest."""
    a, b = train
    n = b - a + 1
    if val is None:
        k = max(1, math.ceil(fraction * n))
        if n - k < MIN_FIT_FRAMES:
            raise PstrackError(f"training frames {a}-{b} are too few to carve a validation range from")
        return (a, b - k), (b - k + 1, b)
    va, vb = val
    if va < a or vb > b:
        raise PstrackError(f"validation frames {va}-{vb} must lie inside the training frames {a}-{b}")
    if (va, vb) == (a, b):
        raise PstrackError(f"validation frames {va}-{vb} leave no training frames in {a}-{b}")
    if vb == b:
        return (a, va - 1), (va, vb)
    if va == a:
        return (vb + 1, b), (va, vb)
    raise PstrackError(f"validation frames {va}-{vb} must be at the start or the end of the "
                       f"training frames {a}-{b} (the detector trains on one contiguous range)")


def resolve_split(train_frames=None, eval_frames=None, val_frames=None, num_frames: int | None = None,
                  same_sequences: bool = True) -> FrameSplit:
    """The :class:`FrameSplit` of a run (module doc for the rules).

    ``num_frames``: length of the (shortest) sequence that is both trained and scored on;
    needed when a range has to be filled in. ``same_sequences``: whether some sequence is
    both trained and scored on (then the ranges must be disjoint)."""
    train, score, val = parse_range(train_frames), parse_range(eval_frames), parse_range(val_frames)
    default = False
    if same_sequences:
        if train is None and score is None:
            if not num_frames or num_frames < 4:
                raise PstrackError("no frame ranges given and the sequence is too short for the default "
                                   "split: set train_frames and eval_frames")
            half = int(num_frames * TRAIN_FRACTION)
            train, score, default = (1, half), (half + 1, num_frames), True
        elif score is None:
            if num_frames is None or train[1] >= num_frames:
                raise PstrackError(f"training frames {train[0]}-{train[1]} leave no frames to score "
                                   "on the same sequences: set eval_frames")
            score = (train[1] + 1, num_frames)
        elif train is None:
            if score[0] <= 1:
                raise PstrackError(f"scored frames {score[0]}-{score[1]} leave no earlier frames to "
                                   "train on: set train_frames")
            train = (1, score[0] - 1)
        if _overlap(train, score):
            raise PstrackError(f"training frames {train[0]}-{train[1]} overlap the scored frames "
                               f"{score[0]}-{score[1]} of the same sequences (train-on-test refused)")
        if val is not None and _overlap(val, score):
            raise PstrackError(f"validation frames {val[0]}-{val[1]} overlap the scored frames "
                               f"{score[0]}-{score[1]}")
    if train is None:
        if num_frames is None:
            return FrameSplit(None, None, val, score, default)
        train = (1, num_frames)
    fit, val = carve_validation(train, val)
    return FrameSplit(train, fit, val, score, default)
