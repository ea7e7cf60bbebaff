"""Temporal-Feedback Prompting (paper section 3.2): points -> pseudo boxes + ``S_joint``.

Input: a sequence's frames and its point labels (``frame, id, x, y`` pixels); nothing
else (no gt). Output: a :class:`~pstrack.labels.pseudo_boxes.PseudoTable` with one row per point.

Two variants of the temporal feedback (``mode``):

``"causal"`` (the paper's): frames in order; per track the project's Kalman filter
    (:class:`~pstrack.motion.kalman.KalmanBoxFilter`) predicts ``B_{t|t-1}``, which
    prompts the segmenter as a box; the filter is updated with the new pseudo box.
    A track's first appearance (or one after more than ``max_gap`` frames away) has no
    prior. With GrabCut this loop drifts: a mask clipped at head and feet shrinks the
    filter's box, which prompts a smaller mask next frame.

``"offline"`` (the default; pseudo-labelling is offline, so feedback may look both ways):
    1. every frame is segmented with the point and its negatives only;
    2. per track, the running median (over ``+-size_window`` frames) of the masks'
       aspect and height, placed at the points, is smoothed by the Kalman filter's
       Rauch-Tung-Striebel smoother (forward filter plus backward pass), which also
       fills frames whose mask failed: this is the prior ``B_prior`` of every frame;
    3. every frame is segmented again, prompted with the point, negatives chosen with
       the prior, and ``B_prior`` as box; ``S_seg`` and ``IoU(B_seg, B_prior)`` come
       from this pass;
    4. the written box is the prior (``fuse="prior"``), the pass-3 mask box
       (``"segment"``) or their mean (``"mean"``).

Negatives (``choose_negatives``): the other objects' points of the frame within the
negatives' distance, nearest first, at most ``max_negatives``; when the target has a prior
box, a neighbour whose point lies inside the central ``negative_core`` part of that box
(it is on the target's own body, in front of or behind it) is not used, so that it
cannot cut the target.

Sizes from the sequence, not pixels: each prompt has a *reference height* ``h_ref`` (pixels):
its prior box's height, or without a prior the height the segmenter itself assumes at the
click (:meth:`~pstrack.pseudo.segmenters.base.Segmenter.expected_height`: BlazePose's height
model fitted on the sequence, GrabCut's default region). The negatives' distance is
``tau_height * h_ref`` (default 1.0: a neighbour within one person height may overlap the
target's box). A mask box under ``min_box_share`` times the squared reference height
(pixels^2) counts as failed; for a prompt without prior the reference is the median height
of that pass's masks (the person size the pass shows). ``tau_dist`` / ``min_box_area``
(pixels) fix them instead. The same scene filmed twice as large gives the same negatives
and failures. :attr:`TFP.scales` reports what was used.

Boxes are centred on the point when ``recentre`` (points are box centres in the paper's
protocol). Noisy clicks (offline mode): the click noise of the sequence is estimated from
the clicks themselves (:func:`~pstrack.motion.click_noise.estimate_click_noise`); when it
exceeds ``denoise_min_px`` (``denoise="auto"``; ``"on"``: always, ``"off"``: never) every
track's points are first replaced by a constant-velocity smoother's
(:func:`~pstrack.motion.click_noise.smooth_clicks`), so that prompts, priors and box centres
sit near the object's centre rather than on the click; after the first segmentation pass
the smoothed clicks are averaged with the masks' centres, weighted by their variances
(:func:`~pstrack.motion.click_noise.fuse_centres`). ``click_noise_px`` gives the noise
instead of estimating it. Keyframe clicks (on every K-th frame, K > 1, the frames between
filled by ``propagate``: points with ``conf < 1``): the noise is estimated from the clicks
K frames apart (:func:`~pstrack.motion.click_noise.estimate_keyframe_noise`) and only the
clicks are the smoother's measurements, the propagated points taking the smoothed track at
their frame (``keyframe_denoise``). ``centre_fusion="smooth"`` (with ``resegment`` and
``second_fusion``) instead smooths clicks and mask centres together, segments again at the
corrected centres and repeats with the second pass's masks; better on PETS09-S2L1 with
K = 10, worse on TUD-Campus with K = 5, so not the default.

Scene prior (offline mode, ``scene_prior``): the first pass's mask heights, pooled across
all tracks, are fitted against the clicks' image rows
(:func:`~pstrack.pseudo.scene_prior.fit_scene_prior`); where the fit says the relation
holds (``auto``) each track's running-median height is fused, in log space and by their
variances, with the line's height at the click's row before the smoother (an occluded
person's clipped masks are pulled back towards the height of people at that row), and
``scene_score`` multiplies ``S_joint`` by the agreement of the second pass's mask height
with the line. The fit is kept in :attr:`TFP.scene` (reported by ``pstrack pseudo``).

Size template (offline mode, ``TFP(..., size_template=...)``,
:mod:`pstrack.pseudo.size_template`): a person-size classifier fitted on pseudo boxes of
other footage gives each click a height from the pixels around it. Where the first pass's
mask heights do not follow the scene line (``size_source="auto"``: crowded, low-contrast or
moving-camera footage, where GrabCut's masks follow their seed rather than the person),
the priors' sizes are made of the template's click-centred boxes (height from the
template, width ``template.aspect`` times it) instead of the masks; the smoother, the
scene prior and the second pass then run as usual. :attr:`TFP.size_source_used` says which.

Score: ``S_joint = S_seg * (alpha * IoU(B_seg, B_prior) + beta)``; without prior the
IoU term is ``no_prior_iou``. Failures (no mask, a box under the least area above
or wider/taller than ``max_box_fraction`` of the image): with a prior the prior box is
written with ``s_seg = 0`` and ``score = fail_score``; without one, a zero-size box at
the point with score 0 (the trainer skips its box regression). A ground-truth box is
never written.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pstrack.boxes import iou_pairs, xyxy_to_xywh
from pstrack.labels.points import PointTable
from pstrack.labels.pseudo_boxes import PseudoTable
from pstrack.motion.click_noise import (
    click_spacing,
    estimate_click_noise,
    estimate_keyframe_noise,
    fuse_centres,
    smooth_clicks,
    smooth_with_centres,
)
from pstrack.motion.kalman import KalmanBoxFilter, xyah_to_xyxy, xyxy_to_xyah
from pstrack.pseudo.scene_prior import fit_scene_prior, fuse_log_sizes
from pstrack.pseudo.scoring import joint_score
from pstrack.pseudo.segmenters.base import Prompt, Segmenter

MODES = ("offline", "causal")
SCENE = ("auto", "on", "off")
FUSE = ("prior", "segment", "mean")
DENOISE = ("auto", "on", "off")
SIZE_SOURCES = ("auto", "mask", "template")


@dataclass
class TFPConfig:
    """Settings of the TFP loop (see the module docstring). Distances are pixels.

    Attributes:
        mode: ``offline`` (smoother, two passes; default) or ``causal`` (the paper's loop).
        negatives: prompt with neighbours' points; the neighbourhood radius is
            ``tau_height`` (default 1.0) times the prompt's reference height (module
            docstring), or ``tau_dist`` pixels when set (default ``None``; 80 before);
            ``max_negatives`` (default 4, 0 = all) the cap, ``negative_core`` (0.5) the
            central part of the prior box whose points are not negatives.
        prior: use the Kalman motion prior (``--no-prior`` turns it off).
        recentre: centre boxes on the point.
        size_window: +- frames of the running median of mask size (offline).
        fuse: which box is written in offline mode: ``prior``, ``segment`` or ``mean``.
        alpha, beta: ``S_joint = S_seg * (alpha * IoU + beta)`` (defaults 0.8, 0.2, so
            ``S_joint`` is in [0, 1]); ``no_prior_iou`` (0.5) is the IoU term without prior.
        fail_score: score of a failed mask replaced by its prior.
        min_box_share, min_box_area, max_box_fraction: masks whose box is under
            ``min_box_share`` (default 0.01) times the squared reference height, or under
            ``min_box_area`` pixels^2 when that is set (default ``None``; 16 before), or wider
            / taller than ``max_box_fraction`` of the image count as failed.
        max_gap: frames a track may be unseen before its filter (causal mode) or its
            click smoother restarts.
        kalman_std_position, kalman_std_velocity: the filter's noise (ByteTrack's).
        denoise: smooth noisy clicks first (offline): ``auto`` (when the estimated noise
            is over ``denoise_min_px``, default 3 px), ``on`` or ``off``.
        click_noise_px: the clicks' noise std (pixels per axis); ``None``: estimated.
        denoise_accel_px: the smoother's acceleration std (pixels / frame^2).
        keyframe_denoise: estimate the click noise of keyframe clicks (every K-th frame,
            K > 1) too (:func:`~pstrack.motion.click_noise.estimate_keyframe_noise`) and
            smooth them, the propagated points taking the smoothed track.
        centre_fusion: how denoised clicks meet the first pass's mask centres: ``mean``
            (smoothed clicks and mask centres averaged per row by their variances) or
            ``smooth`` (one smoother per track over both kinds of measurement,
            :func:`~pstrack.motion.click_noise.smooth_with_centres`) or ``auto`` (``smooth``
            with ``resegment`` and ``second_fusion`` where the first pass's mask heights follow
            the scene line, :attr:`ScenePrior.holds`: there the masks measure the people;
            ``mean`` elsewhere; the default: it lowered no sequence measured, docs/results.md).
        resegment: after denoising, run the first (prior-free) pass again at the corrected
            centres before the priors are made (one more pass of the segmenter).
        second_fusion: with ``centre_fusion="smooth"``, smooth the clicks once more with
            the second pass's mask centres and centre the written boxes there.
        scene_prior: the height-against-row prior pooled across tracks
            (:mod:`pstrack.pseudo.scene_prior`, offline mode): ``auto`` (where its fit
            says the relation holds), ``on`` (whenever a line could be fitted) or ``off``.
        scene_min_explained: least share of the log-height spread the line must explain.
        scene_score: weight of the scene term in ``S_joint``: the score is multiplied by
            ``1 - scene_score + scene_score * exp(-z^2 / 2)``, ``z`` the log ratio of the
            second-pass mask height to the scene height over the fit's residual spread.
        size_source: where the priors' sizes come from when TFP has a size template
            (:mod:`pstrack.pseudo.size_template`; without one: always the masks): ``mask``
            (the first pass's mask boxes), ``template`` (the template's height at each click,
            width ``template.aspect`` times it) or ``auto`` (the masks where their heights
            follow the scene line, :attr:`ScenePrior.holds`, as standing people's do; the
            template elsewhere).
        width_scale: the written boxes' width times this, about their centre (the masks'
            extent against the box convention of the labels: the offline backend's masks
            run 4-16 % wider than annotators' boxes); the priors and the scores do not
            change. Default 0.85: chosen by leave-one-out over PETS09-S2L1, TUD-Campus and
            MOT17-mini (docs/results.md, issue 13).
    """

    mode: str = "offline"
    negatives: bool = True
    tau_dist: float | None = None
    tau_height: float = 1.0
    max_negatives: int = 4
    negative_core: float = 0.5
    prior: bool = True
    recentre: bool = True
    size_window: int = 20
    fuse: str = "prior"
    alpha: float = 0.8
    beta: float = 0.2
    no_prior_iou: float = 0.5
    fail_score: float = 0.05
    min_box_area: float | None = None
    min_box_share: float = 0.01
    max_box_fraction: float = 0.9
    max_gap: int = 30
    kalman_std_position: float = 1.0 / 20
    kalman_std_velocity: float = 1.0 / 160
    denoise: str = "auto"
    click_noise_px: float | None = None
    denoise_min_px: float = 3.0
    denoise_accel_px: float = 0.5
    keyframe_denoise: bool = True
    centre_fusion: str = "auto"
    resegment: bool = False
    second_fusion: bool = False
    scene_prior: str = "auto"
    scene_min_explained: float = 0.3
    scene_score: float = 0.0
    size_source: str = "auto"
    width_scale: float = 0.85

    def __post_init__(self):
        for key in ("tau_dist", "min_box_area"):
            v = getattr(self, key)
            if v is not None and not v >= 0:
                raise ValueError(f"{key} must be >= 0 pixels (or null: from the sequence), not {v!r}")
        if not self.tau_height >= 0 or not self.min_box_share >= 0:
            raise ValueError(f"tau_height and min_box_share must be >= 0, not {self.tau_height!r}, "
                             f"{self.min_box_share!r}")
        if not 0.0 < self.width_scale <= 2.0:
            raise ValueError(f"width_scale must be in (0, 2], not {self.width_scale!r}")
        if self.size_source not in SIZE_SOURCES:
            raise ValueError(f"size_source must be one of {SIZE_SOURCES}, not {self.size_source!r}")
        if self.centre_fusion not in ("mean", "smooth", "auto"):
            raise ValueError(f"centre_fusion must be mean, smooth or auto, not {self.centre_fusion!r}")
        if self.scene_prior not in SCENE:
            raise ValueError(f"scene_prior must be one of {SCENE}, not {self.scene_prior!r}")
        if not 0.0 <= self.scene_score <= 1.0:
            raise ValueError(f"scene_score must be in [0, 1], not {self.scene_score!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        if self.denoise not in DENOISE:
            raise ValueError(f"denoise must be one of {DENOISE}, not {self.denoise!r}")
        if self.click_noise_px is not None and not self.click_noise_px >= 0:
            raise ValueError(f"click_noise_px must be >= 0 pixels, not {self.click_noise_px!r}")
        if self.fuse not in FUSE:
            raise ValueError(f"fuse must be one of {FUSE}, not {self.fuse!r}")


def choose_negatives(xy: np.ndarray, i: int, tau_dist: float, max_negatives: int = 0,
                     prior_box: np.ndarray | None = None, core: float = 0.5) -> np.ndarray:
    """Negative points of object ``i`` among a frame's points.

    Args:
        xy: ``(N, 2)`` the frame's points (pixels).
        i: index of the target.
        tau_dist: neighbours strictly nearer than this (pixels) are candidates.
        max_negatives: keep at most this many, nearest first (0: no cap).
        prior_box: the target's prior box (xyxy pixels), or ``None``.
        core: a candidate inside the prior box shrunk about its centre to this fraction
            of its width and height is dropped (it lies on the target's body).

    Returns:
        ``(K, 2)`` float32 negative points, nearest first.
    """
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    d = np.hypot(*(xy - xy[i]).T)
    d[i] = np.inf
    order = np.argsort(d, kind="stable")
    keep = [j for j in order if d[j] < tau_dist]
    if prior_box is not None and core > 0 and np.all(np.isfinite(prior_box)):
        c = (prior_box[:2] + prior_box[2:]) / 2
        half = (prior_box[2:] - prior_box[:2]) * core / 2
        keep = [j for j in keep if not np.all(np.abs(xy[j] - c) <= half)]
    if max_negatives and max_negatives > 0:
        keep = keep[:max_negatives]
    return xy[keep].reshape(-1, 2)


def scale_widths(xyxy: np.ndarray, scale: float, image_width: float) -> np.ndarray:
    """Boxes ``(N, 4)`` xyxy pixels with their widths times ``scale`` about their centres,
    clipped to ``[0, image_width]``; heights unchanged (NaN rows stay NaN)."""
    out = np.array(xyxy, np.float32, copy=True)
    cx = (out[:, 0] + out[:, 2]) / 2
    half = (out[:, 2] - out[:, 0]) / 2 * scale
    out[:, 0] = np.clip(cx - half, 0, image_width)
    out[:, 2] = np.clip(cx + half, 0, image_width)
    return out


def centre_on(box: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The xyxy box of the same width and height as ``box`` centred on ``point``."""
    half = (box[2:] - box[:2]) / 2
    return np.concatenate([point - half, point + half]).astype(np.float32)


class TFP:
    """Temporal-Feedback Prompting over one sequence.

    Args:
        segmenter: the promptable segmenter (one call per frame).
        config: :class:`TFPConfig`.
    """

    def __init__(self, segmenter: Segmenter, config: TFPConfig | None = None, size_template=None):
        self.segmenter = segmenter
        self.cfg = config or TFPConfig()
        self.size_template = size_template       # a SizeTemplate, or None
        self.size_source_used: str = "mask"      # of the last run: where the priors' sizes came from
        self.mask_scene = None                   # of the last run with a template: the masks' scene fit
        self.centre_fusion_used = None           # of the last run with denoised clicks: mean / smooth
        self.kf = KalmanBoxFilter(std_position=self.cfg.kalman_std_position,
                                  std_velocity=self.cfg.kalman_std_velocity)
        self.click_noise: float = float("nan")   # of the last run: estimated (or given) px
        self.denoised: bool = False              # of the last run: were the points smoothed
        self.click_spacing: int = 1              # of the last run: frames between a track's clicks
        self.click_weight: float = 1.0           # of the last run: smoothed clicks' weight against masks
        self.scene = None                        # of the last run: the fitted ScenePrior (or None)
        self.scene_used: bool = False            # of the last run: was the scene prior applied
        self.scales: dict = {}                   # of the last run: negatives' distance, least box area
        self._tau_log: list[np.ndarray] = []
        self._area_log: list[np.ndarray] = []

    # -- public ---------------------------------------------------------------------
    def run(self, frame: Callable[[int], np.ndarray], points: PointTable, width: int, height: int,
            progress: Callable[[int], None] | None = None) -> PseudoTable:
        """Pseudo boxes for ``points`` of one sequence.

        Args:
            frame: ``frame(k)`` -> RGB uint8 image of 1-based frame ``k``.
            points: the sequence's points (pixels).
            width, height: image size (pixels).
            progress: called with the number of objects done after each frame and pass.

        Returns:
            a :class:`PseudoTable`, one row per point, sorted by frame and id.
        """
        pts = points.sorted()
        self._size = (width, height)
        self.scene, self.scene_used = None, False
        self._tau_log, self._area_log = [], []
        if len(pts) == 0:
            return PseudoTable.make([], [], np.zeros((0, 4)), [], [], [])
        prepare = getattr(self.segmenter, "prepare", None)
        if prepare is not None:
            # a segmenter that learns from the sequence itself (e.g. its people's sizes)
            prepare(frame, pts, width, height)
        if self.cfg.mode == "causal":
            table = self._causal(frame, pts, progress)
        else:
            table = self._offline(frame, self._denoise(pts), progress)
        self.scales = self._scales_used()
        return table

    def _scales_used(self) -> dict:
        """What the last run's negatives' distance and least box area were (pixels): fixed,
        or their median and range over the prompts when set from the reference heights."""
        def stats(log):
            v = np.concatenate(log) if log else np.zeros(0)
            v = v[np.isfinite(v)]
            return ({"median": round(float(np.median(v)), 1), "min": round(float(v.min()), 1),
                     "max": round(float(v.max()), 1)} if len(v) else None)

        cfg = self.cfg
        return {"tau_dist": ("fixed", cfg.tau_dist) if cfg.tau_dist is not None
                else (f"{cfg.tau_height:g} x the person height", stats(self._tau_log)),
                "min_box_area": ("fixed", cfg.min_box_area) if cfg.min_box_area is not None
                else (f"{cfg.min_box_share:g} x the person height^2", stats(self._area_log))}

    def _denoise(self, pts: PointTable) -> PointTable:
        """``pts`` with smoothed positions when the clicks look noisy (see the module
        docstring); sets :attr:`click_noise` and :attr:`denoised`."""
        cfg = self.cfg
        self.denoised, self.click_weight = False, 1.0
        clicks = pts.select(pts.conf >= 1.0)
        self.click_spacing = click_spacing(clicks.frame, clicks.id)
        if cfg.denoise == "off":
            self.click_noise = float("nan")
            return pts
        if cfg.click_noise_px is not None:
            noise = cfg.click_noise_px
        elif self.click_spacing > 1 and cfg.keyframe_denoise:
            noise = estimate_keyframe_noise(clicks.frame, clicks.id, clicks.xy, self.click_spacing)
        else:
            noise = estimate_click_noise(clicks.frame, clicks.id, clicks.xy)
        self.click_noise = float(noise)
        if not np.isfinite(noise) or noise <= 0 or (cfg.denoise == "auto" and noise <= cfg.denoise_min_px):
            return pts
        self.denoised = True
        self._raw = pts
        W, H = self._size
        # keyframe clicks: only the clicks are measurements; propagated points (conf < 1)
        # get the smoothed track at their frame
        observed = pts.conf >= 1.0 if self.click_spacing > 1 else None
        xy, self._smoothed_var = smooth_clicks(pts.frame, pts.id, pts.xy, noise, cfg.denoise_accel_px,
                                               cfg.max_gap, W, H, observed=observed)
        return PointTable(pts.frame, pts.id, xy, pts.conf, pts.line, pts.path)

    # -- pieces ---------------------------------------------------------------------
    def _fits_image(self, box) -> bool:
        """A finite box no wider / taller than ``max_box_fraction`` of the image."""
        if box is None or not np.all(np.isfinite(box)):
            return False
        W, H = self._size
        return (float(box[2] - box[0]) <= self.cfg.max_box_fraction * W
                and float(box[3] - box[1]) <= self.cfg.max_box_fraction * H)

    def _least_areas(self, h_ref: np.ndarray, has_prior: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """``(N,)`` least usable box area (pixels^2) per prompt: ``min_box_area`` when set;
        else ``min_box_share`` times the squared reference height of a prompt with a prior,
        and of one without, the squared median height of this pass's masks (``heights``,
        NaN: none; the person size the pass itself shows)."""
        cfg = self.cfg
        if cfg.min_box_area is not None:
            return np.full(len(h_ref), float(cfg.min_box_area))
        seen = heights[np.isfinite(heights)]
        h_seen = float(np.median(seen)) if len(seen) else np.nan
        ref = np.where(has_prior, h_ref, h_seen)
        return np.where(np.isfinite(ref), cfg.min_box_share * ref ** 2, 0.0)

    def reference_heights(self, xy: np.ndarray, priors: list) -> np.ndarray:
        """``(N,)`` reference height (pixels) of each prompt: its prior box's height (a row of
        ``priors``, or ``None``), else the segmenter's expected height at its point ``xy``."""
        H = self._size[1]
        return np.array([float(p[3] - p[1]) if p is not None else
                         float(self.segmenter.expected_height(q, H)) for q, p in zip(xy, priors)], np.float64)

    def _prompts(self, pts: PointTable, rows: np.ndarray, priors: np.ndarray | None):
        """``(prompts, reference heights px, has prior)`` of one frame's ``rows``."""
        cfg = self.cfg
        xy = pts.xy[rows]
        prior_rows = [None if priors is None or not np.all(np.isfinite(priors[r])) else priors[r] for r in rows]
        h_ref = self.reference_heights(xy, prior_rows)
        tau = np.full(len(rows), cfg.tau_dist) if cfg.tau_dist is not None else cfg.tau_height * h_ref
        self._tau_log.append(tau)
        out = []
        for n, prior in enumerate(prior_rows):
            neg = (choose_negatives(xy, n, float(tau[n]), cfg.max_negatives, prior, cfg.negative_core)
                   if cfg.negatives else np.zeros((0, 2), np.float32))
            out.append(Prompt(xy[n], neg, prior if cfg.prior else None))
        return out, h_ref, np.array([p is not None for p in prior_rows], bool)

    def _segment_all(self, frame, pts, groups, priors, progress):
        boxes = np.full((len(pts), 4), np.nan, np.float32)
        scores = np.zeros(len(pts), np.float32)
        h_ref = np.full(len(pts), np.nan)
        has_prior = np.zeros(len(pts), bool)
        for k, rows in groups:
            prompts, h_ref[rows], has_prior[rows] = self._prompts(pts, rows, priors)
            results = self.segmenter.segment(frame(int(k)), prompts)
            for r, res in zip(rows, results):
                if self._fits_image(res.box):
                    boxes[r] = res.box
                    scores[r] = res.score
            if progress is not None:
                progress(len(rows))
        least = self._least_areas(h_ref, has_prior, boxes[:, 3] - boxes[:, 1])
        self._area_log.append(least)
        small = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1) < least     # NaN rows compare False
        boxes[small] = np.nan
        scores[small] = 0.0
        return boxes, scores

    def _finish(self, pts, boxes, s_seg, priors, fuse: str) -> PseudoTable:
        """Rows from segmentation boxes (NaN: failed) and priors (NaN: none)."""
        cfg = self.cfg
        ok = np.all(np.isfinite(boxes), axis=1)
        has_prior = np.all(np.isfinite(priors), axis=1)
        seg = boxes.copy()
        if cfg.recentre:
            for r in np.flatnonzero(ok):
                seg[r] = centre_on(seg[r], pts.xy[r])
        iou = np.zeros(len(pts), np.float32)
        both = ok & has_prior
        if both.any():
            iou[both] = iou_pairs(seg[both], priors[both])
        if fuse == "prior" and cfg.prior:
            out = np.where(has_prior[:, None], priors, seg)
        elif fuse == "mean" and cfg.prior:
            out = np.where(both[:, None], (seg + priors) / 2, np.where(ok[:, None], seg, priors))
        else:
            out = np.where(ok[:, None], seg, priors)
        score = joint_score(s_seg, iou, cfg.alpha, cfg.beta, has_prior, cfg.no_prior_iou)
        s_out = np.where(ok, s_seg, 0.0)
        iou_out = np.where(has_prior, iou, np.where(ok, cfg.no_prior_iou, 0.0))
        fell_back = ~ok & has_prior
        score[fell_back] = cfg.fail_score
        if cfg.width_scale != 1.0:
            out = scale_widths(out, cfg.width_scale, self._size[0])
        failed = ~ok & ~has_prior
        out[failed] = np.concatenate([pts.xy[failed], pts.xy[failed]], axis=1)
        score[failed] = 0.0
        # A point propagated between keyframes (conf < 1) gives a less certain box.
        score = score * pts.conf
        return PseudoTable.make(pts.frame, pts.id, xyxy_to_xywh(out), score, s_out, iou_out)

    # -- offline: segment, smooth each track both ways, segment again ---------------------
    def _offline(self, frame, pts, progress) -> PseudoTable:
        groups = _frame_groups(pts)
        boxes, s_seg = self._segment_all(frame, pts, groups, None, progress)
        self.centre_fusion_used = None
        smooth, resegment, second = False, self.cfg.resegment, self.cfg.second_fusion
        if self.denoised:
            # smoothed noisy clicks are still a few pixels off; the masks' centres are a
            # second, independent estimate: weigh the two by their variances
            ok = np.all(np.isfinite(boxes), axis=1)
            centres = np.where(ok[:, None], (boxes[:, :2] + boxes[:, 2:]) / 2, pts.xy)
            smooth = self.cfg.centre_fusion == "smooth"
            if self.cfg.centre_fusion == "auto":
                # the masks measure the people where their heights follow the scene line
                fit = fit_scene_prior(pts.xy[ok, 1], boxes[ok, 3] - boxes[ok, 1], pts.id[ok], pts.frame[ok],
                                      min_explained=self.cfg.scene_min_explained)
                smooth = resegment = second = bool(fit.holds)
            self.centre_fusion_used = "smooth" if smooth else "mean"
            if smooth:
                raw = self._raw
                observed = raw.conf >= 1.0 if self.click_spacing > 1 else None
                xy, self.centre_std = smooth_with_centres(raw.frame, raw.id, raw.xy, self.click_noise, centres, ok,
                                                          self.cfg.denoise_accel_px, self.cfg.max_gap, observed)
                W, H = self._size
                np.clip(xy[:, 0], 0, W - 1, out=xy[:, 0])
                np.clip(xy[:, 1], 0, H - 1, out=xy[:, 1])
            else:
                xy, self.click_weight = fuse_centres(pts.xy, self._smoothed_var, centres, ok,
                                                     per_row=self.click_spacing > 1)
            pts = PointTable(pts.frame, pts.id, xy, pts.conf, pts.line, pts.path)
            if resegment:
                # the first pass was prompted at the noisy clicks: segment again at the
                # corrected centres, so that the sizes the priors are made of fit them
                boxes, s_seg = self._segment_all(frame, pts, groups, None, progress)
        if not self.cfg.prior:
            return self._finish(pts, boxes, s_seg, np.full_like(boxes, np.nan), "segment")
        sizes = self._size_boxes(frame, pts, groups, boxes)
        self._fit_scene(pts, sizes)
        priors = self.track_priors(pts, sizes)
        boxes2, s_seg2 = self._segment_all(frame, pts, groups, priors, progress)
        if self.denoised and smooth and second:
            # the second pass's masks (prompted with the prior) are a better measurement of
            # the centres than the first's: smooth the clicks with them once more
            raw = self._raw
            ok2 = np.all(np.isfinite(boxes2), axis=1)
            c2 = np.where(ok2[:, None], (boxes2[:, :2] + boxes2[:, 2:]) / 2, pts.xy)
            observed = raw.conf >= 1.0 if self.click_spacing > 1 else None
            xy2, self.centre_std = smooth_with_centres(raw.frame, raw.id, raw.xy, self.click_noise, c2, ok2,
                                                       self.cfg.denoise_accel_px, self.cfg.max_gap, observed)
            W, H = self._size
            np.clip(xy2[:, 0], 0, W - 1, out=xy2[:, 0])
            np.clip(xy2[:, 1], 0, H - 1, out=xy2[:, 1])
            pts = PointTable(pts.frame, pts.id, xy2, pts.conf, pts.line, pts.path)
            if self.cfg.recentre:
                has = np.all(np.isfinite(priors), axis=1)
                priors[has] = np.stack([centre_on(b, p) for b, p in zip(priors[has], xy2[has])]) \
                    if has.any() else priors[has]
        table = self._finish(pts, boxes2, s_seg2, priors, self.cfg.fuse)
        if self.scene_used and self.cfg.scene_score > 0:
            table.score[:] = table.score * self.scene_agreement(pts, boxes2)
        return table

    def _size_boxes(self, frame, pts: PointTable, groups, boxes: np.ndarray) -> np.ndarray:
        """The boxes (xyxy pixels, NaN: none) whose sizes make the priors: the first pass's
        masks, or the size template's click-centred boxes (see ``size_source``); sets
        :attr:`size_source_used` and :attr:`mask_scene`."""
        cfg = self.cfg
        self.size_source_used, self.mask_scene = "mask", None
        if self.size_template is None or cfg.size_source == "mask":
            return boxes
        if cfg.size_source == "auto":
            ok = np.all(np.isfinite(boxes), axis=1)
            self.mask_scene = fit_scene_prior(pts.xy[ok, 1], boxes[ok, 3] - boxes[ok, 1], pts.id[ok],
                                              pts.frame[ok], min_explained=cfg.scene_min_explained)
            if self.mask_scene.holds:
                return boxes
        from pstrack.pseudo.size_template import estimate_heights

        h = np.full(len(pts), np.nan)
        for k, rows in groups:
            h[rows] = estimate_heights(self.size_template, frame(int(k)), pts.xy[rows])
        half = np.stack([self.size_template.aspect * h, h], axis=1) / 2
        self.size_source_used = "template"
        return np.concatenate([pts.xy - half, pts.xy + half], axis=1).astype(np.float32)

    def _fit_scene(self, pts: PointTable, boxes: np.ndarray) -> None:
        """Fit the scene prior to the first-pass mask heights at the clicks' rows; sets
        :attr:`scene` and :attr:`scene_used`."""
        cfg = self.cfg
        if cfg.scene_prior == "off":
            return
        ok = np.all(np.isfinite(boxes), axis=1)
        self.scene = fit_scene_prior(pts.xy[ok, 1], boxes[ok, 3] - boxes[ok, 1], pts.id[ok], pts.frame[ok],
                                     min_explained=cfg.scene_min_explained)
        self.scene_used = bool(self.scene.holds or (cfg.scene_prior == "on" and np.isfinite(self.scene.slope)
                                                     and self.scene.slope > 0))

    def scene_agreement(self, pts: PointTable, boxes: np.ndarray) -> np.ndarray:
        """``(N,)`` factor in [1 - scene_score, 1]: how well each mask box's height (xyxy
        pixels; NaN rows: failed, factor 1 - scene_score) agrees with the scene prior at its
        point's row, ``1 - w + w * exp(-z^2 / 2)`` with ``z = log(h / h_scene) / sigma``."""
        w = self.cfg.scene_score
        h = boxes[:, 3] - boxes[:, 1]
        z = np.log(np.maximum(h, 1e-6) / self.scene.height(pts.xy[:, 1])) / max(self.scene.sigma, 1e-3)
        g = np.where(np.isfinite(z), np.exp(-0.5 * np.nan_to_num(z, nan=0.0) ** 2), 0.0)
        return (1.0 - w + w * g).astype(np.float32)

    def track_priors(self, pts: PointTable, boxes: np.ndarray) -> np.ndarray:
        """Per-row prior boxes (xyxy pixels; NaN rows where the track has no usable mask
        at all) from per-row mask boxes (NaN: failed): running median of aspect and
        height over ``+-size_window`` frames, placed at the points, then the Kalman
        smoother over each track's span."""
        cfg = self.cfg
        priors = np.full((len(pts), 4), np.nan, np.float32)
        ok = np.all(np.isfinite(boxes), axis=1)
        scene = self.scene if self.scene_used else None
        mask_var = self._mask_log_var(pts, boxes) if scene is not None else None
        for rows in pts.tracks().values():
            if not ok[rows].any():
                continue
            fr = pts.frame[rows]
            wh = boxes[rows, 2:] - boxes[rows, :2]
            good = ok[rows]
            a_med = np.full(len(rows), np.nan)
            h_med = np.full(len(rows), np.nan)
            n_med = np.zeros(len(rows))
            gf, gwh = fr[good], wh[good]
            for n, f in enumerate(fr):
                near = np.abs(gf - f) <= cfg.size_window
                if near.any():
                    w, h = np.median(gwh[near], axis=0)
                    a_med[n], h_med[n], n_med[n] = w / max(h, 1e-6), h, near.sum()
            if scene is not None:
                # a median of n masks has variance ~ (pi / 2) s^2 / n (log units)
                have = np.isfinite(h_med)
                h_med[have] = fuse_log_sizes(h_med[have], np.pi / 2 * mask_var / n_med[have],
                                             scene.height(pts.xy[rows[have], 1]), scene.sigma ** 2)
            have = np.isfinite(h_med)
            if not have.any():
                continue
            first, last = fr[have][0], fr[have][-1]
            span = np.arange(first, last + 1)
            z = np.zeros((len(span), 4))
            obs = np.zeros(len(span), bool)
            idx = fr[have] - first
            z[idx, 0:2] = pts.xy[rows[have]]
            z[idx, 2] = a_med[have]
            z[idx, 3] = h_med[have]
            obs[idx] = True
            sm, _ = self.kf.smooth(z, obs)
            at = np.clip(fr - first, 0, len(span) - 1)
            state = sm[at, :4].copy()
            box = xyah_to_xyxy(state).astype(np.float32)
            if cfg.recentre:
                box = np.stack([centre_on(b, p) for b, p in zip(box, pts.xy[rows])])
            priors[rows] = box
        return priors

    def _mask_log_var(self, pts: PointTable, boxes: np.ndarray) -> float:
        """Variance (log units^2) of one mask's height about its track's median: the
        robust spread of ``log(h / median of the track's h)`` pooled over tracks."""
        ok = np.all(np.isfinite(boxes), axis=1)
        res = []
        for rows in pts.tracks().values():
            r = rows[ok[rows]]
            if len(r) >= 3:
                lh = np.log(np.maximum(boxes[r, 3] - boxes[r, 1], 1e-6))
                res.append(lh - np.median(lh))
        if not res:
            return 1.0
        res = np.concatenate(res)
        return float(max((1.4826 * np.median(np.abs(res))) ** 2, 1e-4))

    # -- causal: the paper's loop ---------------------------------------------------------
    def _causal(self, frame, pts, progress) -> PseudoTable:
        cfg = self.cfg
        n = len(pts)
        boxes = np.full((n, 4), np.nan, np.float32)
        s_seg = np.zeros(n, np.float32)
        priors = np.full((n, 4), np.nan, np.float32)
        state: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
        for k, rows in _frame_groups(pts):
            for r in rows:
                tid = int(pts.id[r])
                if tid in state and k - state[tid][2] <= cfg.max_gap:
                    mean, cov, last = state[tid]
                    for _ in range(int(k - last)):
                        mean, cov = self.kf.predict(mean, cov)
                    state[tid] = (mean, cov, int(k))
                    prior = xyah_to_xyxy(mean[0, :4]).astype(np.float32)
                    priors[r] = centre_on(prior, pts.xy[r]) if cfg.recentre else prior
                else:
                    state.pop(tid, None)
            prompts, h_ref, _ = self._prompts(pts, rows, priors)
            results = self.segmenter.segment(frame(int(k)), prompts)
            # causal: no later masks to size a prompt without prior by; its segmenter's guess
            least = self._least_areas(h_ref, np.ones(len(rows), bool), np.zeros(0))
            self._area_log.append(least)
            for r, res, a in zip(rows, results, least):
                tid = int(pts.id[r])
                box = res.box
                if not self._fits_image(box) or float(np.prod(box[2:] - box[:2])) < a:
                    continue
                boxes[r], s_seg[r] = res.box, res.score
                meas = centre_on(res.box, pts.xy[r]) if cfg.recentre else res.box
                z = xyxy_to_xyah(meas[None])
                if tid in state:
                    mean, cov, _ = state[tid]
                    mean, cov = self.kf.update(mean, cov, z)
                else:
                    mean, cov = self.kf.initiate(z)
                state[tid] = (mean, cov, int(k))
            if progress is not None:
                progress(len(rows))
        if not cfg.prior:
            priors[:] = np.nan
        return self._finish(pts, boxes, s_seg, priors, "segment")   # the paper's box: the mask's


def _frame_groups(pts: PointTable) -> list[tuple[int, np.ndarray]]:
    """``[(frame, row indices)]`` in frame order for a table sorted by frame."""
    frames, starts = np.unique(pts.frame, return_index=True)
    ends = list(starts[1:]) + [len(pts)]
    return [(int(f), np.arange(s, e)) for f, s, e in zip(frames, starts, ends)]
