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

A sequence's drawn boxes (``<points>/drawn/<sequence>.txt``) are copied beside its
propagated points.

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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pstrack.config import save_config
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError, warn
from pstrack.labels.drawn_boxes import drawn_boxes_path, load_sequence_drawn_boxes, write_drawn_boxes
from pstrack.labels.points import (
    PointTable,
    load_sequence_points,
    points_path,
    write_point_files,
)
from pstrack.motion.fill import (
    DEFAULT_TAU,
    FlowParams,
    FramesFn,
    Segment,
    flow_fill,
    kalman_fill,
    propagated_confidence,
)

METHODS = ("linear", "kalman", "flow")
DEFAULT_MAX_GAP_FACTOR = 3      # max_gap = 3 * K when not given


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
            ``[0, width] x [0, height]`` (the range :func:`~pstrack.labels.points.read_points` accepts).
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
                segments.append(Segment(tid, int(points.frame[a]), int(points.frame[b]),
                                         points.xy[a].astype(np.float64), points.xy[b].astype(np.float64),
                                         float(points.conf[a]), float(points.conf[b])))
    if not segments:
        return points.sorted()
    if method == "linear":
        filled = [s.linear() for s in segments]
    elif method == "kalman":
        filled = kalman_fill(points.frame, points.xy, tracks, segments, max_gap)
    else:
        filled = flow_fill(segments, frames_fn, (flow or FlowParams()).validate())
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


def run_propagate(cfg: PropagateConfig, overwrite: bool = False) -> dict:
    """Propagate every sequence of ``cfg.data`` as ``cfg`` says: read ``<points>/<seq>.txt``,
    write ``<out>/<seq>.txt`` (pixels) and ``<out>/config.yaml``; a file in ``out`` holding
    other points is an error unless ``overwrite``. Returns per sequence
    ``{"keyframes", "points", "every", "max_gap"}`` (counts, frames) under ``"sequences"``."""
    cfg.validate()
    if not cfg.data or not cfg.points or not cfg.out:
        raise PstrackError("propagate needs --data, --points and --out")
    out = Path(cfg.out)
    if out.resolve() == Path(cfg.points).resolve():
        raise PstrackError("--out must differ from --points (the keyframe files would be overwritten)", out)
    seqs = find_sequences(cfg.data, split=cfg.split)
    per_seq, tables = {}, {}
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
        tables[seq.name] = prop
        per_seq[seq.name] = {"keyframes": len(pts), "points": len(prop), "every": every, "max_gap": max_gap}
    write_point_files(out, tables, overwrite)
    for seq in seqs:
        carry_drawn_boxes(cfg.points, out, seq)
    save_config(cfg, out / "config.yaml")
    return {"sequences": per_seq, "out": str(out)}


def carry_drawn_boxes(points_dir: str | Path, out: str | Path, seq) -> Path | None:
    """The drawn boxes of ``seq`` beside the keyframe clicks (checked), copied beside the
    propagated points (:mod:`pstrack.labels.drawn_boxes`); ``None`` where it has none (an
    older copy in ``out`` is removed)."""
    boxes = load_sequence_drawn_boxes(points_dir, seq)
    if boxes is None:
        drawn_boxes_path(out, seq.name).unlink(missing_ok=True)
        return None
    return write_drawn_boxes(drawn_boxes_path(out, seq.name), boxes)


def propagate_dataset(data: str | Path, points_dir: str | Path, out: str | Path, method: str = "linear",
                      every: int | None = None, max_gap: int | None = None, tau: float = DEFAULT_TAU,
                      split: str | None = None, flow: FlowParams | None = None) -> dict:
    """Keyword form of :func:`run_propagate`: fill the keyframe points of ``points_dir`` for
    every sequence of ``data`` and write them (pixels) with ``config.yaml`` to ``out``."""
    cfg = PropagateConfig(data=str(data), points=str(points_dir), out=str(out), split=split,
                          method=method, every=every, max_gap=max_gap, tau=tau,
                          flow=flow or FlowParams())
    return run_propagate(cfg)
