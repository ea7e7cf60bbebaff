"""Points on keyframes only, propagated through time (issue 8).

A user clicks each object on every K-th frame; this module fills, per track, the frames
between two consecutive clicks of that track. Every point of the input is a keyframe of
its own track, whatever the spacing (``--every`` is only a check and the default of
``max_gap``). All coordinates are pixels (image x, y); frames are 1-based.

Rules (every method):
- nothing is invented outside a track's keyframe span (no point before its first or after
  its last click), and a gap of more than ``max_gap`` frames between two consecutive
  clicks (``f2 - f1 > max_gap``) is left empty;
- keyframe points are written unchanged (position, confidence, line);
- a propagated point at ``d`` frames from the nearer of its two keyframes gets the
  confidence ``conf = min(c1, c2) * exp(-d / tau)`` (``c1, c2`` the keyframes' own
  confidences, 1 for clicks), so it is 1 at a keyframe, non-increasing in ``d`` and
  always < 1 for a propagated point. ``tau`` is in frames (default 10: 0.90 at d = 1,
  0.61 at d = 5). TFP multiplies its ``S_joint`` by this value.

Methods:
- ``linear``: linear interpolation between the two keyframes (exact for linear motion).
- ``kalman``: the project's :class:`~pstrack.motion.kalman.KalmanBoxFilter` RTS smoother
  over each chain of keyframes, fed ``(x, y, a=1, h=NOMINAL_BOX_HEIGHT)`` measurements (a
  fixed nominal box, since a point has no extent). The filter's position, velocity and
  measurement noises all scale with ``h``, so every position covariance scales by ``h^2``
  and the smoothed centre does not depend on the nominal height at all. The smoother does
  not pass exactly through the clicks (it treats them as noisy); its residual at the two
  keyframes is interpolated linearly and added back, so the filled track meets both clicks.
- ``flow``: pyramidal Lucas-Kanade sparse optical flow (``cv2.calcOpticalFlowPyrLK``) of a
  small grid of points around the point, tracked forward from the first keyframe to the
  second and backward from the second to the first; each step moves the point by the median
  displacement of the grid points that pass a forward-backward check (``fb_max``). A track
  fails where too few grid points pass (LK status 0, large forward-backward error, a frame
  without image) or when it misses the click at the other end by more than ``end_max``
  pixels (it drifted: occlusion, a neighbour); a good track's end miss is spread linearly
  over the gap. The two tracks are blended with weights by distance to each end,
  ``x(t) = (f2 - t)/g * F(t) + (t - f1)/g * B(t)`` with ``g = f2 - f1``, so the result meets
  both keyframes exactly; with one failed track the other is used, with both failed the
  gap falls back to the linear interpolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from pstrack.data.points import PointTable, load_sequence_points, points_path, write_points
from pstrack.errors import PstrackError, warn

METHODS = ("linear", "kalman", "flow")
DEFAULT_TAU = 10.0
DEFAULT_MAX_GAP_FACTOR = 3      # max_gap = 3 * K when not given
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
class _Segment:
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


# ----------------------------------------------------------------------------------------
# Keyframes, spacing, confidence
# ----------------------------------------------------------------------------------------
def keyframe_spacing(points: PointTable) -> int:
    """The keyframe spacing K of a points table (frames): the most common frame difference
    between consecutive points of one track (the smallest such when tied); 1 when no track
    has two points."""
    diffs = [np.diff(points.frame[rows]) for rows in points.tracks().values()]
    diffs = np.concatenate(diffs) if diffs else np.zeros(0, np.int64)
    if not len(diffs):
        return 1
    vals, counts = np.unique(diffs, return_counts=True)
    return int(vals[np.argmax(counts)])


def default_max_gap(every: int) -> int:
    """Longest gap filled when ``max_gap`` is not given: ``3 * K`` frames."""
    return DEFAULT_MAX_GAP_FACTOR * max(int(every), 1)


def propagated_confidence(d, c_keys=1.0, tau: float = DEFAULT_TAU) -> np.ndarray:
    """Confidence of a point ``d`` frames from its nearer keyframe: ``c_keys * exp(-d / tau)``
    (``c_keys`` the smaller keyframe confidence, ``tau`` in frames). Non-increasing in ``d``,
    ``c_keys`` at ``d = 0``."""
    if not tau > 0:
        raise PstrackError(f"bad propagate config: tau must be > 0 (got {tau})")
    return (np.asarray(c_keys, np.float64) * np.exp(-np.asarray(d, np.float64) / tau)).astype(np.float32)


def keyframe_distance(points: PointTable, keyframes: PointTable) -> np.ndarray:
    """``(N,)`` int: frames from each row of ``points`` to the nearest keyframe of the same
    track in ``keyframes`` (a large number, ``2**31 - 1``, for a track with no keyframe)."""
    out = np.full(len(points), 2 ** 31 - 1, np.int64)
    for tid in np.unique(points.id):
        keys = np.sort(keyframes.frame[keyframes.id == tid])
        if not len(keys):
            continue
        rows = np.flatnonzero(points.id == tid)
        f = points.frame[rows]
        j = np.searchsorted(keys, f)
        lo = keys[np.clip(j - 1, 0, len(keys) - 1)]
        hi = keys[np.clip(j, 0, len(keys) - 1)]
        out[rows] = np.minimum(np.abs(f - lo), np.abs(hi - f))
    return out


# ----------------------------------------------------------------------------------------
# Methods
# ----------------------------------------------------------------------------------------
def _kalman_fill(points: PointTable, tracks: dict[int, np.ndarray], segments: list[_Segment],
                 max_gap: int) -> list[np.ndarray]:
    """Inner positions of every segment by the RTS smoother over each chain of keyframes
    (consecutive gaps <= ``max_gap``), residual-corrected to meet the clicks (pixels)."""
    from pstrack.motion.kalman import KalmanBoxFilter

    kf = KalmanBoxFilter()
    smoothed: dict[tuple[int, int], np.ndarray] = {}    # (track, frame) -> smoothed xy
    wanted = {s.track for s in segments}
    for tid, rows in tracks.items():
        if tid not in wanted:
            continue
        frames = points.frame[rows]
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
            z[idx, :2] = points.xy[rows[chain]]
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


class _GrayFrames:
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


def _lk_step(prev: np.ndarray | None, nxt: np.ndarray | None, centres: np.ndarray,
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


def _flow_track(segs: list[_Segment], gray: _GrayFrames, params: FlowParams, forward: bool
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
        new, ok = _lk_step(gray(t), gray(dst), pos[idx], params)
        alive[idx[~ok]] = False
        pos[idx[ok]] = new[ok]
        for i in idx[ok]:
            tracks[i][dst - segs[i].f1] = pos[i]
    return tracks


def _flow_blend(s: _Segment, fwd: np.ndarray, bwd: np.ndarray, end_max: float) -> np.ndarray:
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


def _flow_fill(segments: list[_Segment], frames_fn: FramesFn, params: FlowParams) -> list[np.ndarray]:
    """Inner positions of every segment by forward/backward LK flow (:func:`_flow_blend`),
    linear where both tracks failed (pixels). Segments are handled in order of their second
    keyframe, grouped by it; grey frames older than any pending segment are dropped, so at
    most about ``max_gap`` frames are held."""
    gray = _GrayFrames(frames_fn)
    out: list[np.ndarray | None] = [None] * len(segments)
    groups: dict[int, list[int]] = {}
    for i in sorted(range(len(segments)), key=lambda i: (segments[i].f2, segments[i].f1)):
        groups.setdefault(segments[i].f2, []).append(i)
    ends = sorted(groups)
    for n, end in enumerate(ends):
        group = groups[end]
        segs = [segments[i] for i in group]
        fwd = _flow_track(segs, gray, params, forward=True)
        bwd = _flow_track(segs, gray, params, forward=False)
        for i, s, F, B in zip(group, segs, fwd, bwd):
            out[i] = _flow_blend(s, F, B, params.end_max)
        pending = [segments[i].f1 for e in ends[n + 1:] for i in groups[e]]
        gray.evict_before(min(pending) if pending else end + 1)
    return out


# ----------------------------------------------------------------------------------------
# The API
# ----------------------------------------------------------------------------------------
def propagate_points(points: PointTable, method: str = "linear", frames_fn: FramesFn | None = None,
                     max_gap: int | None = None, tau: float = DEFAULT_TAU,
                     image_size: tuple[int, int] | None = None,
                     flow: FlowParams | None = None) -> PointTable:
    """Fill the frames between each track's keyframe points.

    Args:
        points: the keyframe points (pixels); every row is a keyframe of its track.
        method: ``linear``, ``kalman`` or ``flow`` (see the module docstring).
        frames_fn: for ``flow``: frame number (1-based) -> RGB (or grey) uint8 image, or
            ``None`` for a frame without image (flow then falls back to linear there).
        max_gap: longest keyframe gap filled, in frames (``f2 - f1 <= max_gap``); default
            ``3 * K`` with ``K`` :func:`keyframe_spacing` of ``points``.
        tau: confidence decay in frames, ``conf = min(c1, c2) * exp(-d / tau)``.
        image_size: ``(width, height)`` pixels; propagated points are clipped into
            ``[0, width] x [0, height]`` (the range :func:`~pstrack.data.points.read_points` accepts).
        flow: settings of the ``flow`` method.

    Returns:
        A new :class:`PointTable` (pixels) holding the keyframe rows unchanged plus one row per
        filled frame (``line`` 0), sorted by frame, then id.
    """
    if method not in METHODS:
        raise PstrackError(f"unknown propagation method {method!r} (known: {', '.join(METHODS)})")
    if method == "flow" and frames_fn is None:
        raise PstrackError("propagation method 'flow' needs the frames (frames_fn)")
    propagated_confidence(0, 1.0, tau)                       # checks tau
    if max_gap is None:
        max_gap = default_max_gap(keyframe_spacing(points))
    if max_gap < 1:
        raise PstrackError(f"bad propagate config: max_gap must be >= 1 (got {max_gap})")
    tracks = points.tracks()
    segments = []
    for tid, rows in tracks.items():
        for a, b in zip(rows[:-1], rows[1:]):
            g = int(points.frame[b] - points.frame[a])
            if 1 < g <= max_gap:
                segments.append(_Segment(tid, int(points.frame[a]), int(points.frame[b]),
                                         points.xy[a].astype(np.float64), points.xy[b].astype(np.float64),
                                         float(points.conf[a]), float(points.conf[b])))
    if not segments:
        return points.sorted()
    if method == "linear":
        filled = [s.linear() for s in segments]
    elif method == "kalman":
        filled = _kalman_fill(points, tracks, segments, max_gap)
    else:
        filled = _flow_fill(segments, frames_fn, (flow or FlowParams()).validate())
    frames = np.concatenate([s.inner() for s in segments])
    ids = np.concatenate([np.full(s.gap - 1, s.track) for s in segments])
    xy = np.concatenate(filled)
    d = np.concatenate([np.minimum(s.inner() - s.f1, s.f2 - s.inner()) for s in segments])
    c_keys = np.concatenate([np.full(s.gap - 1, min(s.c1, s.c2)) for s in segments])
    if image_size is not None:
        xy[:, 0] = np.clip(xy[:, 0], 0, image_size[0])
        xy[:, 1] = np.clip(xy[:, 1], 0, image_size[1])
    new = PointTable.make(frames, ids, xy, propagated_confidence(d, c_keys, tau))
    merged = PointTable(np.concatenate([points.frame, new.frame]), np.concatenate([points.id, new.id]),
                        np.concatenate([points.xy, new.xy]), np.concatenate([points.conf, new.conf]),
                        np.concatenate([points.line, new.line]), points.path)
    return merged.sorted()


def point_errors(prop: PointTable, truth: PointTable, keyframes: PointTable | None = None) -> dict:
    """Pixel error of propagated points against true points, by distance to the keyframe.

    Rows are matched on (frame, id). ``keyframes`` are the clicks the propagation started
    from; by default the rows of ``prop`` with confidence 1 (a propagated point always has
    conf < 1). Returns ``{"n", "mean", "median", "max"}`` over all matched rows, the same
    under ``"propagated"`` for rows with distance >= 1, ``"by_distance": {d: {"n", "mean",
    "median"}}`` (d in frames), ``"missing"`` (truth rows without a point in ``prop``) and
    ``"extra"`` (rows of ``prop`` with no truth). Errors are Euclidean, pixels.
    """
    keyframes = prop.select(prop.conf >= 1) if keyframes is None else keyframes

    def keys(t: PointTable) -> np.ndarray:
        return t.frame.astype(np.int64) * (2 ** 32) + t.id.astype(np.int64)

    kp, kt = keys(prop), keys(truth)
    common, ip, it = np.intersect1d(kp, kt, return_indices=True)
    err = np.linalg.norm(prop.xy[ip].astype(np.float64) - truth.xy[it].astype(np.float64), axis=1)
    dist = keyframe_distance(prop.select(ip), keyframes)

    def summary(e: np.ndarray) -> dict:
        if not len(e):
            return {"n": 0, "mean": float("nan"), "median": float("nan"), "max": float("nan")}
        return {"n": int(len(e)), "mean": float(e.mean()), "median": float(np.median(e)),
                "max": float(e.max())}

    out = summary(err)
    out["propagated"] = summary(err[dist >= 1])
    out["by_distance"] = {int(d): {k: v for k, v in summary(err[dist == d]).items() if k != "max"}
                          for d in np.unique(dist)}
    out["missing"] = int(len(kt) - len(common))
    out["extra"] = int(len(kp) - len(common))
    return out


# ----------------------------------------------------------------------------------------
# Datasets (``pstrack propagate``)
# ----------------------------------------------------------------------------------------
@dataclass
class PropagateConfig:
    """Settings of ``pstrack propagate`` (defaults < ``--config`` YAML < flags).

    ``max_gap`` ``None`` means ``3 * K`` per sequence (``K`` = ``every`` if given, else the
    spacing inferred from the points); ``every`` is only checked against the input.
    """

    data: str | None = None          # dataset root or one sequence folder (the frames)
    points: str | None = None        # folder of keyframe <sequence>.txt point files
    out: str | None = None           # folder to write the filled point files to
    split: str | None = None         # dataset split (e.g. train)
    method: str = "linear"           # linear | kalman | flow
    every: int | None = None         # expected keyframe spacing K (a check)
    max_gap: int | None = None       # longest gap filled, frames (None: 3 * K)
    tau: float = DEFAULT_TAU         # confidence decay, frames
    flow: FlowParams = field(default_factory=FlowParams)

    def __post_init__(self):
        if isinstance(self.flow, dict):
            known = set(FlowParams.__dataclass_fields__)
            unknown = sorted(set(self.flow) - known)
            if unknown:
                raise PstrackError(f"bad propagate config: unknown flow keys {', '.join(unknown)} "
                                   f"(known: {', '.join(sorted(known))})")
            self.flow = FlowParams(**self.flow)

    def validate(self) -> "PropagateConfig":
        if self.method not in METHODS:
            raise PstrackError(f"bad propagate config: method must be one of {', '.join(METHODS)} "
                               f"(got {self.method!r})")
        if self.every is not None and self.every < 1:
            raise PstrackError("bad propagate config: every must be >= 1")
        if self.max_gap is not None and self.max_gap < 1:
            raise PstrackError("bad propagate config: max_gap must be >= 1")
        if not self.tau > 0:
            raise PstrackError("bad propagate config: tau must be > 0")
        self.flow.validate()
        return self


def _check_spacing(points: PointTable, every: int, path: Path) -> None:
    """Warn when the keyframes of ``points`` do not look like frames 1, 1+K, ..."""
    inferred = keyframe_spacing(points)
    off = int(np.count_nonzero((points.frame - 1) % every))
    if inferred != every or off:
        warn(f"{path}: --every {every} but the points look like keyframes every {inferred} frame(s)"
             + (f"; {off} point(s) lie off the frames 1, 1+{every}, ..." if off else ""))


def run_propagate(cfg: PropagateConfig) -> dict:
    """Propagate every sequence of ``cfg.data`` as ``cfg`` says: read ``<points>/<seq>.txt``,
    write ``<out>/<seq>.txt`` (pixels) and ``<out>/config.yaml``. Returns per sequence
    ``{"keyframes", "points", "every", "max_gap"}`` (counts, frames) under ``"sequences"``."""
    from pstrack.config import save_config
    from pstrack.data.sequence import find_sequences

    cfg.validate()
    if not cfg.data or not cfg.points or not cfg.out:
        raise PstrackError("propagate needs --data, --points and --out")
    out = Path(cfg.out)
    if out.resolve() == Path(cfg.points).resolve():
        raise PstrackError("--out must differ from --points (the keyframe files would be overwritten)", out)
    seqs = find_sequences(cfg.data, split=cfg.split)
    per_seq = {}
    for seq in seqs:
        pts = load_sequence_points(cfg.points, seq)
        if cfg.every is not None:
            _check_spacing(pts, cfg.every, points_path(cfg.points, seq.name))
        every = cfg.every or keyframe_spacing(pts)
        max_gap = cfg.max_gap or default_max_gap(every)

        def frames_fn(k: int, seq=seq):
            return seq.frame(k) if seq.has_frame(k) else None

        prop = propagate_points(pts, cfg.method, frames_fn if cfg.method == "flow" else None,
                                max_gap=max_gap, tau=cfg.tau, image_size=(seq.width, seq.height),
                                flow=cfg.flow)
        on_image = np.isin(prop.frame, seq.frame_numbers)
        if not on_image.all():
            prop = prop.select(on_image)
        write_points(points_path(out, seq.name), prop)
        per_seq[seq.name] = {"keyframes": len(pts), "points": len(prop), "every": every, "max_gap": max_gap}
    save_config(cfg, out / "config.yaml")
    return {"sequences": per_seq, "out": str(out)}


def propagate_dataset(data: str | Path, points_dir: str | Path, out: str | Path, method: str = "linear",
                      every: int | None = None, max_gap: int | None = None, tau: float = DEFAULT_TAU,
                      split: str | None = None, flow: FlowParams | None = None) -> dict:
    """Keyword form of :func:`run_propagate`: fill the keyframe points of ``points_dir`` for
    every sequence of ``data`` and write them (pixels) with ``config.yaml`` to ``out``."""
    cfg = PropagateConfig(data=str(data), points=str(points_dir), out=str(out), split=split,
                          method=method, every=every, max_gap=max_gap, tau=tau,
                          flow=flow or FlowParams())
    return run_propagate(cfg)
