"""The two label modes of training: ``points`` (PS-Track) and ``box`` (the baseline)."""

from __future__ import annotations

from pstrack.errors import PstrackError
from pstrack.labels.box_targets import box_labels
from pstrack.labels.point_targets import point_labels
from pstrack.labels.targets import FrameLabels

LABEL_MODES = ("points", "box")



def sequence_labels(seq, mode: str, points_dir=None, pseudo_dir=None,
                    frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of one sequence in label ``mode`` (``points`` or ``box``), frame pixels."""
    if mode == "points":
        if points_dir is None or pseudo_dir is None:
            raise PstrackError("label mode 'points' needs a points folder and a pseudo-box folder")
        return point_labels(seq, points_dir, pseudo_dir, frame_range)
    if mode == "box":
        return box_labels(seq, frame_range)
    raise PstrackError(f"unknown label mode {mode!r} (known: {', '.join(LABEL_MODES)})")
