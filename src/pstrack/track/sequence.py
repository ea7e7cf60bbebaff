"""The one per-sequence tracking loop: a detector and an association method over a sequence.

:func:`track_sequence` decodes the frames, asks the detector for detections in frame pixels
(``detect_frames``, :mod:`pstrack.model.inference`), and feeds them frame by frame to a
:class:`~pstrack.track.base.Tracker` (BYTE, or the MOTIP arm's ID decoder). Output boxes are
xyxy pixels of the original frames; :meth:`TrackResult.write` gives the MOT tracker format
``frame,id,x,y,w,h,score,-1,-1,-1`` (top-left xywh pixels).

While the network runs on one batch, a second thread decodes the next batch's frames and,
for a detector with ``prepare_frames`` / ``detect_prepared``, letterboxes them (OpenCV and
torch release the GIL there); the detections are the same as without it (tested).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pstrack.boxes import xyxy_to_xywh
from pstrack.data.motio import write_mot
from pstrack.track.base import Detections, Tracker
from pstrack.track.interpolate import fill_track_gaps
from pstrack.track.smoothing import smooth_track_boxes


@dataclass
class TrackResult:
    """Tracks of one sequence plus timings.

    Attributes:
        frame, ids, scores: ``(N,)`` arrays, one row per track box.
        xyxy: ``(N, 4)`` float32 boxes, pixels of the original frame.
        detector_seconds / association_seconds: wall time of each stage (the detector's
            includes the letterbox when it is not done on the reading thread).
        wait_seconds: wall time the loop waited for decoded (and letterboxed) frames.
        wall_seconds: wall time of the whole loop, from the first frame read to the last
            tracker update.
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
    wait_seconds: float = 0.0
    wall_seconds: float = 0.0
    detections: dict = field(default_factory=dict, repr=False)

    @property
    def detector_fps(self) -> float:
        return self.frames / max(self.detector_seconds, 1e-9)

    @property
    def association_fps(self) -> float:
        return self.frames / max(self.association_seconds, 1e-9)

    @property
    def fps(self) -> float:
        """End-to-end frames per second: the whole loop's wall time (decoding, letterbox,
        network, peaks, association); with no wall time recorded, detector + association."""
        seconds = self.wall_seconds or self.detector_seconds + self.association_seconds
        return self.frames / max(seconds, 1e-9)

    def with_gaps_filled(self, max_gap: int) -> TrackResult:
        """This result with every gap of at most ``max_gap`` frames inside a track filled
        by linear interpolation (:func:`~pstrack.track.interpolate.fill_track_gaps`; an
        offline step); timings and detections are kept."""
        if not max_gap:
            return self
        frame, ids, xyxy, scores = fill_track_gaps(self.frame, self.ids, self.xyxy, self.scores, max_gap)
        return replace(self, frame=frame, ids=ids, xyxy=xyxy, scores=scores)

    def with_boxes_smoothed(self, sigma_frames: float) -> TrackResult:
        """This result with each track's boxes smoothed over time by a Gaussian of
        ``sigma_frames`` frames (:func:`~pstrack.track.smoothing.smooth_track_boxes`; an
        offline step; 0: unchanged); timings and detections are kept."""
        if not sigma_frames:
            return self
        return replace(self, xyxy=smooth_track_boxes(self.frame, self.ids, self.xyxy, sigma_frames))

    def write(self, path: str | Path) -> Path:
        """Write the MOT tracker file (top-left xywh pixels)."""
        return write_mot(path, self.frame, self.ids, xyxy_to_xywh(self.xyxy), self.scores)


def track_sequence(detector, tracker: Tracker, seq, frames: tuple[int, int] | None = None,
                   batch_size: int = 8, keep_detections: bool = False,
                   prefetch: bool = True) -> TrackResult:
    """Track one :class:`~pstrack.data.sequence.Sequence` (optionally only frames
    ``first..last``, 1-based inclusive).

    ``detector`` has ``detect_frames(list of RGB uint8 frames) -> list of {'boxes' xyxy frame
    pixels, 'scores', 'embeddings'}`` (:mod:`pstrack.model.inference`), called on
    ``batch_size`` frames at a time (or ``prepare_frames`` then ``detect_prepared``, which
    together are ``detect_frames``); ``tracker`` is reset, then updated once per frame.
    ``prefetch``: read (and prepare) the next batch on a second thread meanwhile."""
    tracker.reset()
    numbers = seq.frame_numbers
    if frames is not None:
        numbers = [k for k in numbers if frames[0] <= k <= frames[1]]
    chunks = [numbers[s:s + batch_size] for s in range(0, len(numbers), batch_size)]
    split = hasattr(detector, "prepare_frames") and hasattr(detector, "detect_prepared")

    def load(chunk):
        images = [seq.frame(k) for k in chunk]
        return detector.prepare_frames(images) if split else images

    detect = detector.detect_prepared if split else detector.detect_frames
    rows_f, rows_id, rows_box, rows_s = [], [], [], []
    t_det = t_assoc = t_wait = 0.0
    kept = {}
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="pstrack-frames") as pool:
        pending = pool.submit(load, chunks[0]) if prefetch and chunks else None
        for i, chunk in enumerate(chunks):
            t0 = time.perf_counter()
            batch = pending.result() if prefetch else load(chunk)
            t_wait += time.perf_counter() - t0
            if prefetch and i + 1 < len(chunks):
                pending = pool.submit(load, chunks[i + 1])
            t0 = time.perf_counter()
            dets = detect(batch)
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
    wall = time.perf_counter() - start

    def cat(xs, shape, dtype):
        return np.concatenate(xs).astype(dtype) if xs else np.zeros(shape, dtype)

    return TrackResult(cat(rows_f, (0,), np.int64), cat(rows_id, (0,), np.int64),
                       cat(rows_box, (0, 4), np.float32), cat(rows_s, (0,), np.float32),
                       detector_seconds=t_det, association_seconds=t_assoc, frames=len(numbers),
                       detections=kept, wait_seconds=t_wait, wall_seconds=wall)
