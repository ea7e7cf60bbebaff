"""Filling the frames between two keyframe points of a track (the methods of ``pstrack propagate``).

Array code: a :class:`Segment` is two consecutive keyframes of one track (frames, pixels);
each method gives the positions of the frames strictly between them. The rules and the
methods (``linear``, ``kalman``, ``flow``) are described in :mod:`pstrack.labels.propagate`,
which applies them to point tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from pstrack.errors import PstrackError
from pstrack.motion.kalman import KalmanBoxFilter

DEFAULT_TAU = 10.0



NOMINAL_BOX_HEIGHT = 100.0      # pixels; the Kalman smoother's centre is independent of it



FramesFn = Callable[[int], "np.ndarray | None"]



@dataclass
class FlowParams:
    """Settings of the ``flow`` method (pixels unless said otherwise).

    Attributes:
        radius: half side of the square grid of tracked points around the point.
        grid: grid points per side (``grid * grid`` points, the centre included when odd).
        win: Lucas-Kanade window side.
        levels: pyramid levels above the full image (``maxLevel``).
        fb_max: largest forward-backward error of a grid point that counts as tracked.
        min_good: smallest fraction of grid points that must be tracked for a step to count;
            below it the track fails.
        end_max: largest miss of a track at the other keyframe (pixels); a track that misses
            that click by more has drifted (occlusion, a neighbour) and is not used.
    """

    radius: float = 8.0
    grid: int = 5
    win: int = 21
    levels: int = 3
    fb_max: float = 1.0
    min_good: float = 0.3
    end_max: float = 8.0

    def validate(self) -> "FlowParams":
        checks = [(self.radius >= 0, "flow radius must be >= 0"),
                  (self.grid >= 1, "flow grid must be >= 1"),
                  (self.win >= 3, "flow window must be >= 3 pixels"),
                  (self.levels >= 0, "flow levels must be >= 0"),
                  (self.fb_max > 0, "flow fb_max must be > 0"),
                  (0 < self.min_good <= 1, "flow min_good must be in (0, 1]"),
                  (self.end_max > 0, "flow end_max must be > 0")]
        for ok, msg in checks:
            if not ok:
                raise PstrackError(f"bad propagate config: {msg}")
        return self

    def offsets(self) -> np.ndarray:
        """``(grid*grid, 2)`` float32 offsets of the grid points from the centre, pixels."""
        lin = np.linspace(-self.radius, self.radius, self.grid) if self.grid > 1 else np.zeros(1)
        gx, gy = np.meshgrid(lin, lin)
        return np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)



@dataclass
class Segment:
    """Two consecutive keyframes of one track to fill between (frames, pixels)."""

    track: int
    f1: int
    f2: int
    p1: np.ndarray
    p2: np.ndarray
    c1: float
    c2: float

    @property
    def gap(self) -> int:
        return self.f2 - self.f1

    def inner(self) -> np.ndarray:
        """The frames strictly between the keyframes."""
        return np.arange(self.f1 + 1, self.f2)

    def linear(self) -> np.ndarray:
        """``(gap-1, 2)`` linearly interpolated positions of the inner frames, pixels."""
        s = ((self.inner() - self.f1) / self.gap)[:, None]
        return (1 - s) * self.p1[None] + s * self.p2[None]



def propagated_confidence(d, c_keys=1.0, tau: float = DEFAULT_TAU) -> np.ndarray:
    """Confidence of a point ``d`` frames from its nearer keyframe: ``c_keys * exp(-d / tau)``
    (``c_keys`` the smaller keyframe confidence, ``tau`` in frames). Non-increasing in ``d``,
    ``c_keys`` at ``d = 0``."""
    if not tau > 0:
        raise PstrackError(f"bad propagate config: tau must be > 0 (got {tau})")
    return (np.asarray(c_keys, np.float64) * np.exp(-np.asarray(d, np.float64) / tau)).astype(np.float32)



def kalman_fill(frame: np.ndarray, xy: np.ndarray, tracks: dict[int, np.ndarray], segments: list[Segment],
                max_gap: int) -> list[np.ndarray]:
    """Inner positions of every segment by the RTS smoother over each chain of keyframes
    (consecutive gaps <= ``max_gap``), residual-corrected to meet the clicks (pixels).

    ``frame`` ``(N,)`` and ``xy`` ``(N, 2)`` pixels are the keyframe points; ``tracks`` maps a
    track id to its rows ordered by frame."""
    kf = KalmanBoxFilter()
    smoothed: dict[tuple[int, int], np.ndarray] = {}    # (track, frame) -> smoothed xy
    wanted = {s.track for s in segments}
    for tid, rows in tracks.items():
        if tid not in wanted:
            continue
        frames = frame[rows]
        breaks = np.flatnonzero(np.diff(frames) > max_gap) + 1
        for chain in np.split(np.arange(len(rows)), breaks):
            if len(chain) < 2:
                continue
            f0 = int(frames[chain[0]])
            span = int(frames[chain[-1]]) - f0 + 1
            z = np.zeros((span, 4))
            z[:, 2], z[:, 3] = 1.0, NOMINAL_BOX_HEIGHT
            obs = np.zeros(span, bool)
            idx = frames[chain] - f0
            z[idx, :2] = xy[rows[chain]]
            obs[idx] = True
            mean, _ = kf.smooth(z, obs)
            for k in range(span):
                smoothed[(tid, f0 + k)] = mean[k, :2]
    out = []
    for s in segments:
        sm = np.array([smoothed[(s.track, int(t))] for t in s.inner()])
        r1 = s.p1 - smoothed[(s.track, s.f1)]
        r2 = s.p2 - smoothed[(s.track, s.f2)]
        w = ((s.inner() - s.f1) / s.gap)[:, None]
        out.append(sm + (1 - w) * r1[None] + w * r2[None])
    return out



class GrayFrames:
    """Grey frames by number from ``frames_fn`` (RGB uint8, or ``None`` for a frame without
    image), kept until :meth:`evict_before`."""

    def __init__(self, frames_fn: FramesFn):
        self.frames_fn = frames_fn
        self.cache: dict[int, np.ndarray | None] = {}

    def __call__(self, k: int) -> np.ndarray | None:
        if k not in self.cache:
            img = self.frames_fn(k)
            if img is None:
                self.cache[k] = None
            else:
                img = np.asarray(img)
                if img.ndim == 3:
                    img = cv2.cvtColor(np.ascontiguousarray(img, np.uint8), cv2.COLOR_RGB2GRAY)
                self.cache[k] = np.ascontiguousarray(img, np.uint8)
        return self.cache[k]

    def evict_before(self, k: int) -> None:
        for j in [j for j in self.cache if j < k]:
            del self.cache[j]



def lk_step(prev: np.ndarray | None, nxt: np.ndarray | None, centres: np.ndarray,
             params: FlowParams) -> tuple[np.ndarray, np.ndarray]:
    """Move ``(n, 2)`` centres (pixels) from grey frame ``prev`` to ``nxt``: each by the median
    displacement of its grid points that LK tracks both ways within ``fb_max``. Returns the new
    centres and ``(n,)`` bool, whether enough grid points (``min_good``) were tracked."""
    n = len(centres)
    if prev is None or nxt is None or n == 0:
        return centres.copy(), np.zeros(n, bool)
    off = params.offsets()
    g = len(off)
    p0 = (centres[:, None, :].astype(np.float32) + off[None]).reshape(-1, 1, 2)
    lk = dict(winSize=(params.win, params.win), maxLevel=params.levels,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, p0, None, **lk)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(nxt, prev, p1, None, **lk)
    h, w = prev.shape[:2]
    p0, p1, pb = p0.reshape(n, g, 2), p1.reshape(n, g, 2), pb.reshape(n, g, 2)
    fb = np.linalg.norm(pb - p0, axis=2)
    inside = (p1[..., 0] >= 0) & (p1[..., 0] <= w - 1) & (p1[..., 1] >= 0) & (p1[..., 1] <= h - 1)
    good = (st1.reshape(n, g) == 1) & (st2.reshape(n, g) == 1) & (fb < params.fb_max) & inside
    ok = good.sum(axis=1) >= max(1, math.ceil(params.min_good * g))
    disp = np.where(good[..., None], p1 - p0, np.nan)
    new = centres.astype(np.float64).copy()
    if ok.any():
        new[ok] += np.nanmedian(disp[ok], axis=1)
    return new, ok



def flow_track(segs: list[Segment], gray: GrayFrames, params: FlowParams, forward: bool
                ) -> list[np.ndarray]:
    """Track each segment's start point (``p1`` forward, ``p2`` backward) through its span up
    to the other keyframe, all segments of one step in one LK call. Returns per segment
    ``(gap+1, 2)`` pixels for frames ``f1..f2``, NaN where the track did not get (it failed)."""
    tracks = [np.full((s.gap + 1, 2), np.nan) for s in segs]
    if not segs:
        return tracks
    pos = np.array([s.p1 if forward else s.p2 for s in segs], np.float64)
    for tr, s in zip(tracks, segs):
        tr[0 if forward else -1] = s.p1 if forward else s.p2
    alive = np.ones(len(segs), bool)
    f1 = np.array([s.f1 for s in segs])
    f2 = np.array([s.f2 for s in segs])
    if forward:
        steps = range(int(f1.min()), int(f2.max()))               # t -> t + 1
    else:
        steps = range(int(f2.max()), int(f1.min()), -1)           # t -> t - 1
    for t in steps:
        dst = t + 1 if forward else t - 1
        act = alive & ((f1 <= t) & (dst <= f2) if forward else (f2 >= t) & (dst >= f1))
        idx = np.flatnonzero(act)
        if not len(idx):
            continue
        new, ok = lk_step(gray(t), gray(dst), pos[idx], params)
        alive[idx[~ok]] = False
        pos[idx[ok]] = new[ok]
        for i in idx[ok]:
            tracks[i][dst - segs[i].f1] = pos[i]
    return tracks



def flow_blend(s: Segment, fwd: np.ndarray, bwd: np.ndarray, end_max: float) -> np.ndarray:
    """Inner positions of segment ``s`` from its forward and backward ``(gap+1, 2)`` tracks.

    A track counts when it reached the other keyframe within ``end_max`` pixels of its click;
    its end miss is then spread linearly over the span (drift correction, so it meets both
    keyframes). Two tracks are blended by distance to each end, one is used alone, none
    gives the linear interpolation."""
    w = ((np.arange(s.gap + 1)) / s.gap)[:, None]                 # 0 at f1, 1 at f2
    est, weight = [], []
    miss_f = s.p2 - fwd[-1]
    if np.all(np.isfinite(fwd)) and np.linalg.norm(miss_f) <= end_max:
        est.append(fwd + w * miss_f[None]); weight.append(1 - w)
    miss_b = s.p1 - bwd[0]
    if np.all(np.isfinite(bwd)) and np.linalg.norm(miss_b) <= end_max:
        est.append(bwd + (1 - w) * miss_b[None]); weight.append(w)
    if not est:
        return s.linear()
    if len(est) == 1:
        return est[0][1:-1]
    return (weight[0] * est[0] + weight[1] * est[1])[1:-1]



def flow_fill(segments: list[Segment], frames_fn: FramesFn, params: FlowParams) -> list[np.ndarray]:
    """Inner positions of every segment by forward/backward LK flow (:func:`flow_blend`),
    linear where both tracks failed (pixels). Segments are handled in order of their second
    keyframe, grouped by it; grey frames older than any pending segment are dropped, so at
    most about ``max_gap`` frames are held."""
    gray = GrayFrames(frames_fn)
    out: list[np.ndarray | None] = [None] * len(segments)
    groups: dict[int, list[int]] = {}
    for i in sorted(range(len(segments)), key=lambda i: (segments[i].f2, segments[i].f1)):
        groups.setdefault(segments[i].f2, []).append(i)
    ends = sorted(groups)
    for n, end in enumerate(ends):
        group = groups[end]
        segs = [segments[i] for i in group]
        fwd = flow_track(segs, gray, params, forward=True)
        bwd = flow_track(segs, gray, params, forward=False)
        for i, s, F, B in zip(group, segs, fwd, bwd):
            out[i] = flow_blend(s, F, B, params.end_max)
        pending = [segments[i].f1 for e in ends[n + 1:] for i in groups[e]]
        gray.evict_before(min(pending) if pending else end + 1)
    return out
