"""SORT and OC-SORT from roboflow ``trackers`` behind pstrack's :class:`~pstrack.track.base.Tracker`.

The association itself is the package's (``trackers.SORTTracker``, ``trackers.OCSORTTracker``,
version >= 2.6); these classes only translate: pstrack's :class:`Detections` (xyxy pixels,
scores in [0, 1]) become a ``supervision.Detections``, the package's answer (one row per
detection, ``tracker_id`` -1 for a detection that starts or feeds an unconfirmed track) becomes
:class:`Tracks` of the confirmed rows, ids shifted to start at 1. The boxes answered are the
matched detections' boxes (the package's choice; BYTE answers its Kalman-corrected boxes).

``trackers`` is an optional extra: ``pip install -e '.[trackers]'``. Without it, building one
of these classes raises a one-line :class:`~pstrack.errors.PstrackError` naming the extra.
"""

from __future__ import annotations

import numpy as np

from pstrack.errors import PstrackError
from pstrack.track.base import Detections, Tracker, Tracks

EXTRA = "trackers"


def import_trackers():
    """The ``trackers`` and ``supervision`` modules; a :class:`PstrackError` naming the
    optional extra when they are not installed."""
    try:
        import supervision
        import trackers
    except ImportError as e:
        raise PstrackError(f"SORT and OC-SORT come from the optional package 'trackers' (roboflow), "
                           f"which is not installed ({e}): pip install -e '.[{EXTRA}]'") from None
    return trackers, supervision


class _RoboflowTracker(Tracker):
    """Shared translation; subclasses name the package class and its arguments."""

    name = ""

    def __init__(self, score_threshold: float):
        if not 0.0 <= score_threshold <= 1.0:
            raise PstrackError(f"{self.name}: score_threshold must be in [0, 1], got {score_threshold}")
        self.score_threshold = float(score_threshold)
        self._trackers, self._sv = import_trackers()
        self.reset()

    def _build(self):
        raise NotImplementedError

    def reset(self) -> None:
        """Forget every track (a fresh package tracker); ids start again at 1."""
        self._tracker = self._build()

    def update(self, detections: Detections) -> Tracks:
        """Associate one frame's detections scoring ``>= score_threshold`` (xyxy pixels);
        return the confirmed tracks matched in this frame (the detections' boxes)."""
        keep = detections.scores >= self.score_threshold
        boxes = detections.xyxy[keep].astype(np.float32)
        scores = detections.scores[keep].astype(np.float32)
        if len(boxes):
            det = self._sv.Detections(xyxy=boxes, confidence=scores)
        else:
            det = self._sv.Detections.empty()
        out = self._tracker.update(det)
        ids = np.asarray(out.tracker_id if out.tracker_id is not None else [], np.int64).reshape(-1)
        shown = ids >= 0
        if not shown.any():
            return Tracks.empty()
        conf = out.confidence if out.confidence is not None else np.ones(len(ids), np.float32)
        return Tracks(np.asarray(out.xyxy, np.float32)[shown], ids[shown] + 1,
                      np.asarray(conf, np.float32)[shown])


class SortTracker(_RoboflowTracker):
    """SORT (Bewley et al., ICIP 2016): Kalman prediction and one Hungarian match on IoU,
    by ``trackers.SORTTracker``.

    Args:
        score_threshold: detections scoring below this (score in [0, 1]) are dropped
            before association, as SORT drops its detector's weak boxes (0.25).
        new_track_threshold: an unmatched detection starts a track only if it scores at
            least this (the package's ``track_activation_threshold``) (0.25).
        min_iou: a track and a detection match only if the IoU of the track's predicted
            box and the detection box is at least this (0-1) (0.3).
        min_hits: matched frames in a row before a track gets an id and is output (3).
        lost_track_buffer: frames (at 30 fps) an unmatched track is kept (30).
        frame_rate: frames per second of the sequence; the buffer scales with it (30).
    """

    name = "sort"

    def __init__(self, score_threshold: float = 0.25, new_track_threshold: float = 0.25,
                 min_iou: float = 0.3, min_hits: int = 3, lost_track_buffer: int = 30,
                 frame_rate: float = 30.0):
        self.new_track_threshold = float(new_track_threshold)
        self.min_iou = float(min_iou)
        self.min_hits = int(min_hits)
        self.lost_track_buffer = int(lost_track_buffer)
        self.frame_rate = float(frame_rate)
        super().__init__(score_threshold)

    def _build(self):
        return self._trackers.SORTTracker(
            lost_track_buffer=self.lost_track_buffer, frame_rate=self.frame_rate,
            track_activation_threshold=self.new_track_threshold,
            minimum_consecutive_frames=self.min_hits, minimum_iou_threshold=self.min_iou)


class OcSortTracker(_RoboflowTracker):
    """OC-SORT (Cao et al., CVPR 2023): observation-centric re-update, momentum (direction
    consistency) in the match cost, and a second match on the tracks' last observed boxes,
    by ``trackers.OCSORTTracker``.

    Args:
        score_threshold: detections scoring below this (score in [0, 1]) take no part in
            association and start no track (the package's ``high_conf_det_threshold``) (0.6).
        min_iou: a match needs IoU (predicted or last observed box vs the detection box,
            0-1) of at least this (0.3).
        min_hits: matched frames before a track gets an id and is output (3).
        direction_weight: weight of the direction-consistency term added to IoU in the
            first match (the package's ``direction_consistency_weight``) (0.2).
        velocity_frames: frames back used to estimate a track's direction (``delta_t``) (3).
        lost_track_buffer: frames (at 30 fps) an unmatched track is kept (30).
        frame_rate: frames per second of the sequence; the buffer scales with it (30).
    """

    name = "ocsort"

    def __init__(self, score_threshold: float = 0.6, min_iou: float = 0.3, min_hits: int = 3,
                 direction_weight: float = 0.2, velocity_frames: int = 3,
                 lost_track_buffer: int = 30, frame_rate: float = 30.0):
        self.min_iou = float(min_iou)
        self.min_hits = int(min_hits)
        self.direction_weight = float(direction_weight)
        self.velocity_frames = int(velocity_frames)
        self.lost_track_buffer = int(lost_track_buffer)
        self.frame_rate = float(frame_rate)
        super().__init__(score_threshold)

    def _build(self):
        # OC-SORT's own score filter is the package's; ours (score_threshold) is the same cut
        return self._trackers.OCSORTTracker(
            lost_track_buffer=self.lost_track_buffer, frame_rate=self.frame_rate,
            minimum_consecutive_frames=self.min_hits, minimum_iou_threshold=self.min_iou,
            direction_consistency_weight=self.direction_weight,
            high_conf_det_threshold=self.score_threshold, delta_t=self.velocity_frames)
