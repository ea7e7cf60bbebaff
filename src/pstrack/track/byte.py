"""BYTE association (ByteTrack, Zhang et al., ECCV 2022): every detection box counts,
the low-score ones in a second pass.

One frame of :meth:`ByteTracker.update`:

1. Split detections by score: *high* (``>= high_score_threshold``) and *low*
   (``low_score_threshold <= score < high_score_threshold``); lower ones are ignored.
2. Predict every track one frame ahead with the project's Kalman filter
   (:class:`~pstrack.motion.kalman.KalmanBoxFilter`, all tracks in one batch; a lost
   track's height velocity is zeroed first, as in ByteTrack).
3. First pass: confirmed tracks (tracked and lost) against high detections, cost
   ``1 - IoU * score`` (``fuse_score``), optionally blended with an appearance distance;
   pairs must cost less than ``match_max_cost``.
4. Second pass: tracked (not lost) tracks left over against the low detections, cost
   ``1 - IoU`` below ``low_match_max_cost``. Tracked tracks still unmatched become lost.
5. Unconfirmed tracks (seen once) against the high detections left, ``1 - IoU * score``
   below ``unconfirmed_match_max_cost``; a match confirms the track and gives it its id,
   no match removes it.
6. High detections still left with ``score >= new_track_threshold`` start new tracks,
   confirmed at once on the first frame after :meth:`~ByteTracker.reset`, otherwise on
   their second hit.
7. Lost tracks unmatched for more than ``lost_track_buffer * frame_rate / 30`` frames are
   dropped; a tracked and a lost track overlapping with IoU above ``duplicate_iou`` are
   one object twice: the one tracked for fewer frames is dropped.

All matched tracks are corrected in one batched Kalman update. The answer is the
confirmed, currently tracked tracks, boxes from the corrected state (xyxy pixels).

Track state lives in arrays (one row per track), so the per-frame cost is a fixed number
of array operations whatever the number of tracks.
"""

from __future__ import annotations

import numpy as np

from pstrack.boxes import iou_matrix
from pstrack.errors import PstrackError
from pstrack.motion.kalman import KalmanBoxFilter, xyah_to_xyxy, xyxy_to_xyah
from pstrack.track.base import Detections, Tracker, Tracks
from pstrack.track.matching import (
    cosine_distance,
    fuse_score,
    linear_assignment,
    normalise_rows,
    pairs_above_iou,
)

_NO_INDEX = np.zeros(0, dtype=np.int64)


def _where(mask: np.ndarray) -> np.ndarray:
    """Indices where a 1-D boolean mask is true (``np.flatnonzero`` without its overhead)."""
    return mask.nonzero()[0]


class ByteTracker(Tracker):
    """BYTE two-pass association of detection boxes into tracks.

    Defaults are ByteTrack's (MOT17 settings: ``track_thresh 0.5``, det_thresh
    ``track_thresh + 0.1``, ``match_thresh 0.8``, ``track_buffer 30``, ``min_box_area 10``).

    Args:
        high_score_threshold: detections scoring at least this go to the first pass (0.5).
        low_score_threshold: detections below this are ignored; those between it and
            ``high_score_threshold`` go to the second pass (0.1).
        new_track_threshold: an unmatched high detection starts a track only if it scores
            at least this (0.6).
        match_max_cost: first pass, a track and a detection match only if
            ``1 - IoU * score`` (or the blended cost, see ``embedding_weight``) is below
            this (0.8, i.e. IoU * score > 0.2).
        low_match_max_cost: second pass, ``1 - IoU`` must be below this (0.5: IoU > 0.5).
        unconfirmed_match_max_cost: unconfirmed tracks, ``1 - IoU * score`` below this (0.7).
        lost_track_buffer: frames (at 30 fps) a lost track is kept for re-finding (30).
        frame_rate: frames per second of the sequence; the buffer is
            ``int(lost_track_buffer * frame_rate / 30)`` frames (30).
        min_box_area: tracks whose box area (pixels^2) is not above this are not output
            (they are still tracked) (10).
        duplicate_iou: a tracked and a lost track with IoU above this are duplicates (0.85).
        fuse_score: multiply IoU by the detection score in the first and unconfirmed
            passes (ByteTrack does, except on MOT20) (True).
        embedding_weight: weight ``w`` of the appearance distance in the first pass:
            ``cost = (1 - w) * (1 - IoU * score) + w * cosine_distance``, the track's
            embedding being an exponential moving average of its detections'. A lost
            track may then be re-found where its box no longer overlaps; a tracked track
            still needs IoU > 0. 0 turns it off and ignores embeddings (0.0).
        embedding_momentum: the moving average keeps this fraction of the old embedding
            at each match (0.9).
        kalman: the Kalman filter (default: :class:`KalmanBoxFilter` with its defaults).
    """

    def __init__(self, high_score_threshold: float = 0.5, low_score_threshold: float = 0.1,
                 new_track_threshold: float = 0.6, match_max_cost: float = 0.8,
                 low_match_max_cost: float = 0.5, unconfirmed_match_max_cost: float = 0.7,
                 lost_track_buffer: int = 30, frame_rate: float = 30.0, min_box_area: float = 10.0,
                 duplicate_iou: float = 0.85, fuse_score: bool = True,
                 embedding_weight: float = 0.0, embedding_momentum: float = 0.9,
                 kalman: KalmanBoxFilter | None = None):
        if not 0.0 <= low_score_threshold <= high_score_threshold:
            raise PstrackError("byte: need 0 <= low_score_threshold <= high_score_threshold, got "
                               f"{low_score_threshold} and {high_score_threshold}")
        if frame_rate <= 0:
            raise PstrackError(f"byte: frame_rate must be positive, got {frame_rate}")
        if lost_track_buffer < 0:
            raise PstrackError(f"byte: lost_track_buffer must be >= 0, got {lost_track_buffer}")
        if not 0.0 <= embedding_weight <= 1.0:
            raise PstrackError(f"byte: embedding_weight must be in [0, 1], got {embedding_weight}")
        if not 0.0 <= embedding_momentum < 1.0:
            raise PstrackError(f"byte: embedding_momentum must be in [0, 1), got {embedding_momentum}")
        self.high_score_threshold = float(high_score_threshold)
        self.low_score_threshold = float(low_score_threshold)
        self.new_track_threshold = float(new_track_threshold)
        self.match_max_cost = float(match_max_cost)
        self.low_match_max_cost = float(low_match_max_cost)
        self.unconfirmed_match_max_cost = float(unconfirmed_match_max_cost)
        self.lost_track_buffer = int(lost_track_buffer)
        self.frame_rate = float(frame_rate)
        self.max_lost_frames = int(frame_rate / 30.0 * lost_track_buffer)
        self.min_box_area = float(min_box_area)
        self.duplicate_iou = float(duplicate_iou)
        self.fuse_score = bool(fuse_score)
        self.embedding_weight = float(embedding_weight)
        self.embedding_momentum = float(embedding_momentum)
        self.kalman = kalman if kalman is not None else KalmanBoxFilter()
        self.reset()

    # -- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all tracks; the next frame is frame 1 and the next id is 1."""
        self.frame = 0                                # frames seen since reset
        self._next_id = 1
        self._mean = np.zeros((0, 8))                 # Kalman state (cx, cy, a, h, velocities)
        self._cov = np.zeros((0, 8, 8))
        self._id = np.zeros(0, np.int64)              # 0 while unconfirmed
        self._lost = np.zeros(0, bool)
        self._start = np.zeros(0, np.int64)           # frame of the first detection
        self._last = np.zeros(0, np.int64)            # frame of the last matched detection
        self._score = np.zeros(0, np.float32)         # score of the last matched detection
        self._emb: np.ndarray | None = None           # (T, D) unit EMA embeddings, if used

    def __len__(self) -> int:
        """Tracks held (tracked, lost and unconfirmed)."""
        return len(self._id)

    def _new_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    # -- one frame --------------------------------------------------------------------
    def update(self, detections: Detections) -> Tracks:
        """Associate one frame's detections (xyxy pixels) and return the confirmed tracks
        present in it (xyxy pixels of the Kalman-corrected boxes, ids, matched scores)."""
        self.frame += 1
        frame = self.frame
        kf = self.kalman
        boxes = detections.xyxy
        scores = detections.scores
        use_emb = self.embedding_weight > 0.0
        emb = self._check_embeddings(detections) if use_emb else None

        # Candidates: scores >= low; `high` / `low` index into them.
        cand = _where(scores >= self.low_score_threshold)
        is_high = scores[cand] >= self.high_score_threshold
        high = _where(is_high)
        low = _where(~is_high)
        boxes = boxes[cand]
        scores = scores[cand]
        if emb is not None:
            emb = emb[cand]

        # Predict all tracks in one batch; lost tracks do not keep growing or shrinking.
        if len(self._id):
            self._mean[self._lost, 7] = 0.0
            self._mean, self._cov = kf.predict(self._mean, self._cov)
        predicted = xyah_to_xyxy(self._mean)
        iou_all = iou_matrix(predicted, boxes)          # every track x every candidate
        lost = self._lost
        confirmed = self._id > 0
        pool = _where(confirmed)
        unconfirmed = _where(~confirmed)

        # First pass: confirmed tracks (tracked + lost) x high detections.
        iou = iou_all[pool][:, high]
        cost = fuse_score(iou, scores[high]) if self.fuse_score else 1.0 - iou
        if use_emb and cost.size:
            w = self.embedding_weight
            cost = (1.0 - w) * cost + w * cosine_distance(self._emb[pool], emb[high])
            cost[(iou <= 0.0) & ~lost[pool, None]] = 1.0     # a tracked track cannot jump
        r1, c1, free_tracks, free_high = linear_assignment(cost, self.match_max_cost)

        # Second pass: tracked tracks left x low detections, IoU only.
        rest = pool[free_tracks]
        rest = rest[~lost[rest]]
        if len(rest) and len(low):
            iou = iou_all[rest][:, low]
            r2, c2, unmatched_rest, _ = linear_assignment(1.0 - iou, self.low_match_max_cost)
        else:
            r2 = c2 = _NO_INDEX
            unmatched_rest = np.arange(len(rest))

        # Unconfirmed tracks x high detections left.
        left = high[free_high]
        if len(unconfirmed) and len(left):
            iou = iou_all[unconfirmed][:, left]
            cost = fuse_score(iou, scores[left]) if self.fuse_score else 1.0 - iou
            r3, c3, unmatched_unconf, free_left = linear_assignment(cost, self.unconfirmed_match_max_cost)
        else:
            r3 = c3 = _NO_INDEX
            unmatched_unconf = np.arange(len(unconfirmed))
            free_left = np.arange(len(left))

        # Correct every matched track at once.
        tracks = np.concatenate([pool[r1], rest[r2], unconfirmed[r3]])
        dets = np.concatenate([high[c1], low[c2], left[c3]])
        lost[rest[unmatched_rest]] = True
        if len(tracks):
            self._mean[tracks], self._cov[tracks] = kf.update(
                self._mean[tracks], self._cov[tracks], xyxy_to_xyah(boxes[dets]))
            lost[tracks] = False
            self._last[tracks] = frame
            self._score[tracks] = scores[dets]
            if use_emb:
                m = self.embedding_momentum
                self._emb[tracks] = normalise_rows(m * self._emb[tracks] + (1.0 - m) * emb[dets])
        confirm = unconfirmed[r3]
        if len(confirm):
            self._id[confirm] = self._new_ids(len(confirm))

        remove = lost & (frame - self._last > self.max_lost_frames)
        remove[unconfirmed[unmatched_unconf]] = True

        # New tracks from the high detections nobody took.
        new = left[free_left]
        new = new[scores[new] >= self.new_track_threshold]
        if len(new):
            remove = self._add_tracks(boxes[new], scores[new], None if emb is None else emb[new],
                                      frame, remove)

        current = xyah_to_xyxy(self._mean)
        self._remove_duplicates(current, remove)
        if remove.any():
            keep = ~remove
            self._keep(keep)
            current = current[keep]

        shown = (self._id > 0) & ~self._lost
        out = current[shown]
        area = (out[:, 2] - out[:, 0]) * (out[:, 3] - out[:, 1])
        big = area > self.min_box_area
        return Tracks(out[big].astype(np.float32), self._id[shown][big], self._score[shown][big])

    # -- helpers ----------------------------------------------------------------------
    def _check_embeddings(self, detections: Detections) -> np.ndarray:
        """Unit-normalised ``(N, D)`` embeddings of ``detections``; PstrackError if absent."""
        if detections.embeddings is None:
            raise PstrackError(f"byte: frame {self.frame}: embedding_weight > 0 needs detections "
                               "with embeddings (or set embedding_weight 0)")
        emb = normalise_rows(detections.embeddings)
        if len(emb) == 0:                     # (0, D) with any D, even 0, is fine
            dim = self._emb.shape[1] if self._emb is not None else emb.shape[1]
            return np.zeros((0, dim), np.float32)
        if self._emb is None or len(self._emb) == 0:
            self._emb = np.zeros((len(self._id), emb.shape[1]), np.float32)
        elif emb.shape[1] != self._emb.shape[1]:
            raise PstrackError(f"byte: frame {self.frame}: embedding size changed from "
                               f"{self._emb.shape[1]} to {emb.shape[1]}")
        return emb

    def _add_tracks(self, boxes: np.ndarray, scores: np.ndarray, emb: np.ndarray | None,
                    frame: int, remove: np.ndarray) -> np.ndarray:
        """Append tracks started from ``boxes`` (xyxy pixels); returns ``remove`` extended."""
        n = len(boxes)
        mean, cov = self.kalman.initiate(xyxy_to_xyah(boxes))
        ids = self._new_ids(n) if frame == 1 else np.zeros(n, np.int64)
        self._mean = np.concatenate([self._mean, mean])
        self._cov = np.concatenate([self._cov, cov])
        self._id = np.concatenate([self._id, ids])
        self._lost = np.concatenate([self._lost, np.zeros(n, bool)])
        frames = np.full(n, frame, np.int64)
        self._start = np.concatenate([self._start, frames])
        self._last = np.concatenate([self._last, frames])
        self._score = np.concatenate([self._score, scores.astype(np.float32)])
        if emb is not None:
            self._emb = np.concatenate([self._emb, emb])
        return np.concatenate([remove, np.zeros(n, bool)])

    def _remove_duplicates(self, current: np.ndarray, remove: np.ndarray) -> None:
        """Mark in ``remove`` the shorter-lived of each tracked/lost pair overlapping with
        IoU > ``duplicate_iou`` (``current``: xyxy boxes of all tracks)."""
        alive = ~remove
        tracked = _where(alive & ~self._lost)
        lost = _where(alive & self._lost)
        if not len(tracked) or not len(lost):
            return
        p, q = pairs_above_iou(current[tracked], current[lost], self.duplicate_iou)
        if not len(p):
            return
        age = self._last - self._start
        tracked_longer = age[tracked[p]] > age[lost[q]]
        remove[lost[q[tracked_longer]]] = True
        remove[tracked[p[~tracked_longer]]] = True

    def _keep(self, keep: np.ndarray) -> None:
        """Keep only the rows where ``keep`` is true."""
        self._mean = self._mean[keep]
        self._cov = self._cov[keep]
        self._id = self._id[keep]
        self._lost = self._lost[keep]
        self._start = self._start[keep]
        self._last = self._last[keep]
        self._score = self._score[keep]
        if self._emb is not None:
            self._emb = self._emb[keep]
