"""Bench: pstrack's BYTE beside roboflow ``trackers``' ByteTrackTracker on the same
synthetic detections: milliseconds of association per frame and HOTA against the truth.

    .venv/bin/python bench/association.py [--frames 1000] [--objects 20] [--seed 0] [--repeats 5]

Needs the ``bench`` extra (``pip install trackers``, which brings ``supervision``).

The scene (seeded): ``--objects`` boxes alive at every frame in a 1920x1080 image, each on a
straight or gently curving path (a constant turn rate), slowly growing or shrinking; an
object ends when its centre leaves the image or its lifetime runs out, and a new one (new
truth id) starts elsewhere. Detections of it: centre jitter of 2 % of the height, 3 % size
jitter, 10 % independent misses plus occlusion runs of 5-20 frames, and 20 % of the true
boxes with a low score (0.15-0.5, the boxes BYTE's second pass is for). False positives:
on average 3 a frame, a third of them shifted partial copies of a true box, mostly low
scores but some up to 0.7.

Both trackers get the same thresholds: high/low split 0.5, new tracks from 0.6, confirmed on
the second hit (first frame: at once for ours, as ByteTrack), lost buffer 30 frames at
30 fps; the first-pass match limit is IoU * score > 0.2 for ours (ByteTrack's
``match_thresh 0.8`` on the fused cost) and IoU > 0.2 for theirs, which has one IoU limit
for both passes (ours: IoU > 0.5 in the second pass, ByteTrack's). Theirs has no low-score
floor, so it is given only the boxes scoring >= 0.1, as ours uses.

Timing covers ``update`` calls only (inputs are built beforehand for both); the runs are
interleaved and the median over ``--repeats`` is printed. HOTA and friends come from
:func:`pstrack.eval.metrics.evaluate_sequence` (TrackEval's metric classes).
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass

import numpy as np

from pstrack.boxes import xyxy_to_xywh
from pstrack.data.motio import MotTable
from pstrack.eval.metrics import evaluate_sequence
from pstrack.track import ByteTracker, Detections

WIDTH, HEIGHT = 1920, 1080
HIGH, LOW, NEW, BUFFER, FPS = 0.5, 0.1, 0.6, 30, 30.0


@dataclass
class Rows:
    """Boxes over a sequence: ``frame (N,)``, ``ids (N,)``, ``xyxy (N, 4)`` pixels, ``score (N,)``."""

    frame: np.ndarray
    ids: np.ndarray
    xyxy: np.ndarray
    score: np.ndarray

    def table(self) -> MotTable:
        n = len(self.frame)
        return MotTable(self.frame.astype(np.int64), self.ids.astype(np.int64),
                        xyxy_to_xywh(self.xyxy), self.score.astype(np.float32),
                        np.zeros((n, 0)), np.arange(1, n + 1))


def _spawn(rng: np.random.Generator) -> dict:
    h = rng.uniform(60, 200)
    return {"c": np.array([rng.uniform(0.1, 0.9) * WIDTH, rng.uniform(0.15, 0.85) * HEIGHT]),
            "speed": rng.uniform(1.0, 7.0), "heading": rng.uniform(0, 2 * np.pi),
            "turn": 0.0 if rng.random() < 0.5 else rng.choice([-1, 1]) * rng.uniform(0.004, 0.02),
            "h": h, "aspect": rng.uniform(0.35, 0.5), "grow": rng.normal(0, 0.001),
            "life": int(rng.integers(150, 600))}


def make_truth(rng: np.random.Generator, frames: int, objects: int) -> Rows:
    """``objects`` moving boxes at every frame (xyxy pixels); ids 1, 2, ... never reused."""
    alive = [_spawn(rng) for _ in range(objects)]
    ids = list(range(1, objects + 1))
    next_id = objects + 1
    f_, i_, b_ = [], [], []
    for k in range(1, frames + 1):
        for j, o in enumerate(alive):
            o["heading"] += o["turn"]
            o["c"] = o["c"] + o["speed"] * np.array([np.cos(o["heading"]), np.sin(o["heading"])])
            o["h"] *= 1 + o["grow"]
            o["life"] -= 1
            inside = 0 <= o["c"][0] < WIDTH and 0 <= o["c"][1] < HEIGHT
            if not inside or o["life"] <= 0 or not 30 < o["h"] < 300:
                alive[j] = o = _spawn(rng)
                ids[j] = next_id
                next_id += 1
            w = o["h"] * o["aspect"]
            f_.append(k)
            i_.append(ids[j])
            b_.append([o["c"][0] - w / 2, o["c"][1] - o["h"] / 2, o["c"][0] + w / 2, o["c"][1] + o["h"] / 2])
    return Rows(np.array(f_), np.array(i_), np.array(b_, np.float32), np.ones(len(f_), np.float32))


def make_detections(rng: np.random.Generator, truth: Rows, frames: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame ``(xyxy (N, 4) float32 pixels, scores (N,) float32)`` from the truth."""
    occluded_until: dict[int, int] = {}
    out = []
    starts = np.searchsorted(truth.frame, np.arange(1, frames + 2))
    for k in range(1, frames + 1):
        sl = slice(starts[k - 1], starts[k])
        gt, gid = truth.xyxy[sl], truth.ids[sl]
        boxes, scores = [], []
        for b, i in zip(gt, gid):
            i = int(i)
            if occluded_until.get(i, 0) >= k:
                continue
            if rng.random() < 0.005:
                occluded_until[i] = k + int(rng.integers(5, 21)) - 1
                continue
            if rng.random() < 0.10:
                continue
            w, h = b[2] - b[0], b[3] - b[1]
            c = (b[:2] + b[2:]) / 2 + rng.normal(0, 0.02 * h, 2)
            w *= 1 + rng.normal(0, 0.03)
            h *= 1 + rng.normal(0, 0.03)
            boxes.append([c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2])
            scores.append(rng.uniform(0.15, 0.5) if rng.random() < 0.2 else rng.uniform(0.55, 0.98))
        for _ in range(rng.poisson(3.0)):
            if len(gt) and rng.random() < 1 / 3:           # a partial copy of a true box
                b = gt[rng.integers(len(gt))]
                w, h = b[2] - b[0], b[3] - b[1]
                c = (b[:2] + b[2:]) / 2 + rng.uniform(-0.4, 0.4, 2) * [w, h]
                w, h = w * rng.uniform(0.6, 1.0), h * rng.uniform(0.5, 1.0)
            else:
                h = rng.uniform(50, 200)
                w = h * rng.uniform(0.35, 0.5)
                c = np.array([rng.uniform(0, WIDTH), rng.uniform(0, HEIGHT)])
            boxes.append([c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2])
            scores.append(rng.uniform(0.45, 0.7) if rng.random() < 0.3 else rng.uniform(0.02, 0.45))
        out.append((np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32)))
    return out


def run_ours(inputs: list[Detections]) -> tuple[Rows, float]:
    tracker = ByteTracker(high_score_threshold=HIGH, low_score_threshold=LOW, new_track_threshold=NEW,
                          lost_track_buffer=BUFFER, frame_rate=FPS)
    rows = []
    t0 = time.perf_counter()
    for d in inputs:
        rows.append(tracker.update(d))
    seconds = time.perf_counter() - t0
    return _collect([(t.ids, t.xyxy, t.scores) for t in rows]), seconds


def run_theirs(inputs: list) -> tuple[Rows, float]:
    from trackers import ByteTrackTracker

    tracker = ByteTrackTracker(lost_track_buffer=BUFFER, frame_rate=FPS, track_activation_threshold=NEW,
                               minimum_consecutive_frames=2, minimum_iou_threshold=0.2,
                               high_conf_det_threshold=HIGH)
    rows = []
    t0 = time.perf_counter()
    for d in inputs:
        rows.append(tracker.update(d))
    seconds = time.perf_counter() - t0
    out = []
    for r in rows:
        ok = r.tracker_id >= 0                # -1: detection not (yet) on a confirmed track
        out.append((r.tracker_id[ok], r.xyxy[ok], r.confidence[ok]))
    return _collect(out), seconds


def _collect(per_frame: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Rows:
    f_, i_, b_, s_ = [], [], [], []
    for k, (ids, xyxy, scores) in enumerate(per_frame, start=1):
        f_.append(np.full(len(ids), k))
        i_.append(np.asarray(ids))
        b_.append(np.asarray(xyxy, np.float32).reshape(-1, 4))
        s_.append(np.asarray(scores, np.float32))
    return Rows(np.concatenate(f_), np.concatenate(i_), np.concatenate(b_), np.concatenate(s_))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    from importlib.metadata import version

    import supervision as sv

    rng = np.random.default_rng(args.seed)
    truth = make_truth(rng, args.frames, args.objects)
    raw = make_detections(rng, truth, args.frames)
    ours_in = [Detections(b, s) for b, s in raw]
    keep = [s >= LOW for _, s in raw]
    theirs_in = [sv.Detections(xyxy=b[m], confidence=s[m], class_id=np.zeros(int(m.sum()), int))
                 for (b, s), m in zip(raw, keep)]

    n_det = sum(len(s) for _, s in raw)
    print(f"synthetic scene (seed {args.seed}): {args.frames} frames, {args.objects} objects at a time, "
          f"{len(np.unique(truth.ids))} truth ids, {len(truth.frame)} truth boxes, {n_det} detections "
          f"({n_det / args.frames:.1f} a frame)")
    print(f"thresholds: high {HIGH}, low {LOW}, new track {NEW}, buffer {BUFFER} frames at {FPS:g} fps; "
          f"first pass IoU*score > 0.2 (ours) / IoU > 0.2 (theirs, both passes)")
    print(f"trackers {version('trackers')}, supervision {version('supervision')}")

    times: dict[str, list[float]] = {"pstrack BYTE": [], "trackers ByteTrack": []}
    results = {}
    for rep in range(args.repeats + 1):                # the first round warms up, not timed
        for name, fn, inputs in (("pstrack BYTE", run_ours, ours_in),
                                 ("trackers ByteTrack", run_theirs, theirs_in)):
            rows, seconds = fn(inputs)
            if rep:
                times[name].append(seconds * 1000 / args.frames)
            results[name] = rows

    gt = truth.table()
    print(f"\n{'tracker':<20} {'ms/frame':>9} {'HOTA':>6} {'DetA':>6} {'AssA':>6} {'IDF1':>6} "
          f"{'MOTA':>6} {'IDSW':>5} {'ids':>5}")
    med = {}
    for name, rows in results.items():
        m = evaluate_sequence(gt, rows.table(), num_frames=args.frames)
        med[name] = statistics.median(times[name])
        print(f"{name:<20} {med[name]:>9.3f} {100 * m['HOTA']:>6.2f} {100 * m['DetA']:>6.2f} "
              f"{100 * m['AssA']:>6.2f} {100 * m['IDF1']:>6.2f} {100 * m['MOTA']:>6.2f} "
              f"{m['IDSW']:>5d} {len(np.unique(rows.ids)):>5d}")
    ratio = med["pstrack BYTE"] / med["trackers ByteTrack"]
    print(f"\nours / theirs time per frame: {ratio:.2f} (median of {args.repeats} interleaved runs each; "
          f"all runs ms/frame: ours {', '.join(f'{t:.3f}' for t in times['pstrack BYTE'])}; "
          f"theirs {', '.join(f'{t:.3f}' for t in times['trackers ByteTrack'])})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
