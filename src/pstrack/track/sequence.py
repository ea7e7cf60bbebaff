"""The one per-sequence tracking loop: a detector and an association method over a sequence.

:func:`track_sequence` decodes the frames, asks the detector for detections in frame pixels
(``detect_frames``, :mod:`pstrack.model.inference`), and feeds them frame by frame to a
:class:`~pstrack.track.base.Tracker` (BYTE, or the MOTIP arm's ID decoder). Output boxes are
xyxy pixels of the original frames; :meth:`TrackResult.write` gives the MOT tracker format
``frame,id,x,y,w,h,score,-1,-1,-1`` (top-left xywh pixels).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pstrack.boxes import xyxy_to_xywh
from pstrack.data.motio import write_mot
from pstrack.track.base import Detections, Tracker


@dataclass
class TrackResult:
    """Tracks of one sequence plus timings.

    Attributes:
        frame, ids, scores: ``(N,)`` arrays, one row per track box.
        xyxy: ``(N, 4)`` float32 boxes, pixels of the original frame.
        detector_seconds / association_seconds: wall time of each stage.
        frames: number of frames processed.
        detections: frame -> the detector's output for it (with ``keep_detections``).
    """

    frame: np.ndarray
    ids: np.ndarray
    xyxy: np.ndarray
    scores: np.ndarray
    detector_seconds: float = 0.0
    association_seconds: float = 0.0
    frames: int = 0
    detections: dict = field(default_factory=dict, repr=False)

    @property
    def detector_fps(self) -> float:
        return self.frames / max(self.detector_seconds, 1e-9)

    @property
    def association_fps(self) -> float:
        return self.frames / max(self.association_seconds, 1e-9)

    @property
    def fps(self) -> float:
        """End-to-end frames per second (detector + association, frame decoding excluded)."""
        return self.frames / max(self.detector_seconds + self.association_seconds, 1e-9)

    def write(self, path: str | Path) -> Path:
        """Write the MOT tracker file (top-left xywh pixels)."""
        return write_mot(path, self.frame, self.ids, xyxy_to_xywh(self.xyxy), self.scores)


def track_sequence(detector, tracker: Tracker, seq, frames: tuple[int, int] | None = None,
                   batch_size: int = 8, keep_detections: bool = False) -> TrackResult:
    """Track one :class:`~pstrack.data.sequence.Sequence` (optionally only frames
    ``first..last``, 1-based inclusive).

    ``detector`` has ``detect_frames(list of RGB uint8 frames) -> list of {'boxes' xyxy frame
    pixels, 'scores', 'embeddings'}`` (:mod:`pstrack.model.inference`), called on
    ``batch_size`` frames at a time; ``tracker`` is reset, then updated once per frame."""
    tracker.reset()
    numbers = seq.frame_numbers
    if frames is not None:
        numbers = [k for k in numbers if frames[0] <= k <= frames[1]]
    rows_f, rows_id, rows_box, rows_s = [], [], [], []
    t_det = t_assoc = 0.0
    kept = {}
    for start in range(0, len(numbers), batch_size):
        chunk = numbers[start:start + batch_size]
        images = [seq.frame(k) for k in chunk]
        t0 = time.perf_counter()
        dets = detector.detect_frames(images)
        t_det += time.perf_counter() - t0
        for k, d in zip(chunk, dets):
            if keep_detections:
                kept[k] = d
            t0 = time.perf_counter()
            tracks = tracker.update(Detections(d["boxes"], d["scores"], d["embeddings"], d.get("frame_tokens")))
            t_assoc += time.perf_counter() - t0
            n = len(tracks.ids)
            if n:
                rows_f.append(np.full(n, k))
                rows_id.append(np.asarray(tracks.ids))
                rows_box.append(np.asarray(tracks.xyxy, np.float32))
                rows_s.append(np.asarray(tracks.scores, np.float32))

    def cat(xs, shape, dtype):
        return np.concatenate(xs).astype(dtype) if xs else np.zeros(shape, dtype)

    return TrackResult(cat(rows_f, (0,), np.int64), cat(rows_id, (0,), np.int64),
                       cat(rows_box, (0, 4), np.float32), cat(rows_s, (0,), np.float32),
                       t_det, t_assoc, len(numbers), kept)
