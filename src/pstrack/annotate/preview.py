"""The live TFP preview of the annotation page: pseudo boxes of one frame as you click.

The boxes of frame ``k`` are the frame-``k`` rows of :class:`~pstrack.pseudo.tfp.TFP` run,
with the settings and segmenter of ``pstrack pseudo`` (offline mode, GrabCut with the
sequence's median background as motion cue when the camera is still), on the points of
the frames ``k - window .. k + window``. With the whole sequence inside the window this is
exactly what ``pstrack pseudo`` writes for frame ``k`` (tested). A narrower window cuts
TFP's running median of mask sizes (``size_window``) near its edges, the smoother's tail
and the scene prior's pool: on PETS09-S2L1 frames 1-40 with every object clicked (exact
clicks), previews recomputed after the last click agreed with ``pstrack pseudo``'s boxes at
IoU median 0.918 with the default window 10, 0.983 with 20 and 1.000 with 40 (the whole
range). TFP's own per-call work (negatives, smoothers) grows with the window: on late
frames of PETS09-S2L1 (4000 points, 4 px click noise) click -> box p95 was 216 ms with 10
and 269 ms with 20 in one pair of runs on a loaded 2-core machine (bench/annotate_latency.py),
too near the 300 ms target, so the default is 10. The preview of the frame being labelled
cannot see the clicks of the frames after it, so it moves as those come (IoU median
0.81-0.92 between the box shown on leaving a frame and the final one).

Noisy clicks: TFP smooths the clicks of each track when their noise, estimated from the
clicks, is large enough. The preview estimates it from the whole sequence's clicks
(:func:`sequence_click_noise`) and hands it to TFP, so that a window of a few keyframes
smooths when, and as much as, ``pstrack pseudo`` will (keyframes every 5, 4 px noise:
agreement with the final boxes from IoU median 0.773 to 0.891).

Speed: segmentations are cached by their prompt (frame, point, negatives, prior box), so a
click re-segments only the prompts it changes (the clicked object, the neighbours it is a
negative of, and the priors the smoother moves); second-pass segmentations of frames other
than ``k`` are not computed at all, as only frame ``k``'s rows are shown. Noisy clicks make
TFP smooth each track first, and then one click moves the smoothed points of its whole
track by fractions of a pixel: on frames other than ``k`` a first-pass prompt whose point
and negatives all lie within ``near_px`` (1 px) of a cached one reuses that segmentation
(its box feeds only the prior's size median and, for noisy clicks, the mask centre).
Frame ``k`` itself is always segmented exactly. On PETS09-S2L1 (frames 300-339, 4 px click
noise, a loaded 2-core machine) this took a preview from a median of 71 segmentations and
236 ms to 16 and 63 ms (``bench/annotate_latency.py --start 300 --frames 40 --noise 4``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict

import numpy as np

from pstrack.errors import warn
from pstrack.labels.points import PointTable
from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult

DEFAULT_WINDOW = 10     # frames each side of the previewed one (see the module docstring)


class CachingSegmenter(Segmenter):
    """A segmenter whose results are cached by ``(frame, prompt)``.

    Set :attr:`frame` to the frame number of the image before each :meth:`segment` call
    (the frame function of :class:`FramePreview` does). With :attr:`target` set, prompts
    with a box (TFP's second pass) on other frames get an empty result without being
    segmented. Only each result's box and score are kept (no masks).
    """

    def __init__(self, inner: Segmenter, max_items: int = 50_000, near_px: float = 1.0,
                 near_per_frame: int = 64):
        self.inner = inner
        self.name = f"cached-{inner.name}"
        self.max_items = int(max_items)
        self.near_px = float(near_px)
        self.near_per_frame = int(near_per_frame)
        self.frame: int | None = None
        self.target: int | None = None
        self.calls = 0          # prompts actually segmented
        self.near_hits = 0      # prompts answered by a cached prompt within near_px
        self._cache: OrderedDict = OrderedDict()
        self._recent: dict[int, list] = {}   # frame -> [(point, negatives, (box, score))] without box

    def set_background(self, background, threshold: float | None = None) -> None:
        if hasattr(self.inner, "set_background"):
            self.inner.set_background(background, threshold)
        self._cache.clear()
        self._recent.clear()

    def expected_height(self, point, image_height: int) -> float:
        return self.inner.expected_height(point, image_height)

    def _near(self, p: Prompt):
        """A cached first-pass result of this frame whose point and negatives lie within
        ``near_px`` of ``p``'s (same number of negatives, same order), or ``None``."""
        for point, neg, res in reversed(self._recent.get(self.frame, ())):
            if (len(neg) == len(p.negatives) and np.all(np.abs(point - p.point) <= self.near_px)
                    and (not len(neg) or np.all(np.abs(neg - p.negatives) <= self.near_px))):
                return res
        return None

    @staticmethod
    def _key(frame, p: Prompt):
        box = None if p.box is None else np.round(p.box, 3).tobytes()
        return (frame, np.round(p.point, 3).tobytes(), np.round(p.negatives, 3).tobytes(), box)

    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        out: list[SegResult | None] = [None] * len(prompts)
        todo, keys = [], []
        for n, p in enumerate(prompts):
            if self.target is not None and self.frame != self.target and p.box is not None:
                out[n] = SegResult(None, 0.0)
                continue
            key = self._key(self.frame, p)
            hit = self._cache.get(key)
            if hit is None and self.target is not None and self.frame != self.target and p.box is None \
                    and self.near_px > 0:
                hit = self._near(p)
                self.near_hits += hit is not None
            if hit is not None:
                if key in self._cache:
                    self._cache.move_to_end(key)
                out[n] = SegResult(hit[0], hit[1])
            else:
                todo.append(n)
                keys.append(key)
        if todo:
            results = self.inner.segment(image, [prompts[n] for n in todo])
            self.calls += len(todo)
            for n, key, res in zip(todo, keys, results):
                box = None if res.box is None else np.asarray(res.box, np.float32).copy()
                self._cache[key] = (box, float(res.score))
                out[n] = SegResult(box, float(res.score))
                p = prompts[n]
                if p.box is None:
                    recent = self._recent.setdefault(self.frame, [])
                    recent.append((p.point.copy(), p.negatives.copy(), (box, float(res.score))))
                    del recent[:-self.near_per_frame]
            while len(self._cache) > self.max_items:
                self._cache.popitem(last=False)
        return out


def sequence_click_noise(points: PointTable, cfg) -> float:
    """The click noise (pixels per axis) TFP estimates from a whole sequence's clicks
    (``conf = 1``), as its offline run does (keyframe clicks: the keyframe estimate); NaN
    when there are too few clicks. The preview passes it to TFP, so that a window of a few
    frames smooths the clicks when, and as much as, the run over the whole sequence would."""
    from pstrack.motion.click_noise import (
        click_spacing,
        estimate_click_noise,
        estimate_keyframe_noise,
    )

    clicks = points.select(points.conf >= 1.0)
    spacing = click_spacing(clicks.frame, clicks.id)
    if spacing > 1 and cfg.keyframe_denoise:
        return float(estimate_keyframe_noise(clicks.frame, clicks.id, clicks.xy, spacing))
    return float(estimate_click_noise(clicks.frame, clicks.id, clicks.xy))


class FramePreview:
    """Pseudo boxes of one frame of a sequence (see the module docstring).

    Args:
        seq: the :class:`~pstrack.data.sequence.Sequence`.
        config: a :class:`~pstrack.pseudo.labelling.PseudoConfig` (default: ``pstrack
            pseudo``'s defaults); its ``motion`` decides the motion cue.
        window: frames on each side of ``k`` whose points TFP sees.
        segmenter: the segmenter to wrap (default: the config's, GrabCut).
    """

    def __init__(self, seq, config=None, window: int = DEFAULT_WINDOW, segmenter: Segmenter | None = None):
        from pstrack.pseudo.labelling import PseudoConfig, make_segmenter, tfp_config

        self.seq = seq
        self.cfg = config if config is not None else PseudoConfig()
        self.tfp_cfg = tfp_config(self.cfg)
        self.window = int(window)
        self.segmenter = CachingSegmenter(segmenter if segmenter is not None else make_segmenter(self.cfg))
        self._lock = threading.Lock()
        self._background_ready = False

    def warm(self) -> None:
        """Compute the motion cue (median background) now rather than on the first preview."""
        with self._lock:
            self._ensure_background()

    def _ensure_background(self) -> None:
        if self._background_ready:
            return
        from pstrack.pseudo.background import background_model

        bg = threshold = None
        if self.cfg.motion != "off":
            model = background_model(self.seq, self.cfg.background_samples, self.cfg.motion_threshold,
                                     noise_factor=self.cfg.motion_noise_factor)
            bg, threshold = (model.image if model.static else None), model.threshold
            if bg is None and self.cfg.motion == "on":
                warn(f"{self.seq.name}: the camera does not look static; GrabCut runs without motion cue")
        self.segmenter.set_background(bg, threshold)
        self._background_ready = True

    def boxes(self, points: PointTable, k: int, drawn=None) -> dict:
        """Pseudo boxes of frame ``k`` from ``points`` (the sequence's points, pixels) and
        ``drawn``, the sequence's drawn boxes (:class:`~pstrack.labels.drawn_boxes.DrawnBoxes`
        or ``None``; those in the window make TFP :class:`~pstrack.pseudo.drawn_boxes.DrawnBoxTFP`).

        Returns ``{"frame", "boxes": [{"id", "x", "y", "w", "h", "score", "s_seg",
        "iou_prior"}], "ms", "segmented"}``: top-left xywh pixels, ``score`` is ``S_joint``
        (times the point's confidence), ``ms`` the compute time, ``segmented`` how many
        prompts were segmented (not cached).
        """
        from pstrack.pseudo.tfp import TFP

        t0 = time.perf_counter()
        with self._lock:
            self._ensure_background()
            near = points.select(np.abs(points.frame - k) <= self.window)
            if not np.any(near.frame == k):
                return {"frame": k, "boxes": [], "ms": 0.0, "segmented": 0}
            seg = self.segmenter
            calls = seg.calls
            seg.target = int(k)

            def frame(j: int) -> np.ndarray:
                seg.frame = int(j)
                return self.seq.frame(int(j))

            cfg = self.tfp_cfg
            if cfg.denoise != "off" and cfg.click_noise_px is None:
                noise = sequence_click_noise(points, cfg)
                cfg = dataclasses.replace(cfg, click_noise_px=noise if np.isfinite(noise) else 0.0)
            if drawn is not None:
                from pstrack.labels.drawn_boxes import DrawnBoxes

                keep = np.abs(drawn.frame - k) <= self.window
                drawn = DrawnBoxes.make(drawn.frame[keep], drawn.id[keep], drawn.xywh[keep]) if keep.any() else None
            try:
                if drawn is None:
                    table = TFP(seg, cfg).run(frame, near, self.seq.width, self.seq.height)
                else:
                    from pstrack.pseudo.drawn_boxes import DrawnBoxTFP

                    table = DrawnBoxTFP(seg, cfg, drawn=drawn).run(frame, near, self.seq.width, self.seq.height)
            finally:
                seg.target = None
            rows = np.flatnonzero(table.frame == k)
            boxes = [{"id": int(table.id[r]), "x": float(table.xywh[r, 0]), "y": float(table.xywh[r, 1]),
                      "w": float(table.xywh[r, 2]), "h": float(table.xywh[r, 3]),
                      "score": float(table.score[r]), "s_seg": float(table.s_seg[r]),
                      "iou_prior": float(table.iou_prior[r])} for r in rows]
            segmented = seg.calls - calls
        return {"frame": k, "boxes": boxes, "ms": round((time.perf_counter() - t0) * 1000, 2),
                "segmented": segmented}
