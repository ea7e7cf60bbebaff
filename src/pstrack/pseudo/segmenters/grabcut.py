"""GrabCut (OpenCV) as a promptable segmenter: offline, no weights, the default backend.

Per object it works on a crop around the prompt (the region grown by ``context`` on
every side), scaled so that its longer side is at most ``max_side`` pixels, and builds
GrabCut's label mask:

- *region*: the prior box if the prompt has one, else an image-derived default box
  centred on the point (``default_height`` of the image height, ``default_aspect``);
- colour path (no motion cue): inside the region probable foreground, between region
  and crop edge probable background (``box_mode="soft"``) or sure background
  (``"hard"``: the prior box bounds the mask, the paper's literal use of ``B_{t|t-1}``;
  the default region of a prompt without box is always soft);
- motion path (a static background was given, see :mod:`pstrack.pseudo.background`):
  pixels that differ from the background by more than ``motion_threshold`` are
  probable foreground, the others probable background; with ``box_mode="hard"``
  everything outside the region is sure background;
- the crop's outer ring: sure background;
- each negative point: the half of the crop nearer to it than to the positive point is
  sure background (it separates touching objects), plus a sure-background disc at
  the negative whose radius stays below half the distance to the positive point;
- a disc (or ellipse, ``seed="ellipse"``) at the positive point: sure foreground.

GrabCut then runs ``iterations`` times (colour path) or ``motion_iterations`` times
(motion path; 0 keeps the motion mask as it is: on TUD-Campus GrabCut's colour
refinement shrank people to their clothing patch around the point). The mask kept is
the connected component holding the positive point.

Confidence ``S_seg`` in [0, 1]:
- motion path: :func:`motion_confidence`, ``sqrt(clearance * contrast)``: how static
  the band around the mask's box is, times how strongly the mask differs from the
  background. (Measured on PETS09-S2L1 / TUD-Campus, Spearman with the true IoU of the
  final box: 0.39 / 0.36 for this; SAM-style threshold stability 0.26 / 0.10.)
- colour path: how decisively GrabCut's final colour models (5-component RGB mixtures)
  assign the crop's pixels, the mean of ``|P(fg|x) - P(bg|x)|``.
(The mask's fill of its box was tried first and carried no information about box
quality.) An empty mask has no box and scores 0.
"""

from __future__ import annotations

import cv2
import numpy as np

from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult, component_at


class GrabCutSegmenter(Segmenter):
    """OpenCV GrabCut on a crop per object, optionally initialised from motion.

    Args:
        iterations: GrabCut iterations per object on the colour path.
        motion_iterations: GrabCut iterations on the motion path (0: motion mask only).
        max_side: longer side (pixels) the crop is scaled to at most.
        context: the crop is the region grown by this fraction of its width/height on
            every side.
        default_height: without a box, the region's height as a fraction of the image
            height (the image-derived size prior of a first appearance).
        default_aspect: without a box, the region's width / height.
        point_radius: radius of the sure-foreground disc (fraction of the region's
            shorter side; for ``seed="ellipse"`` the semi-axes as fractions of the
            region's width and height).
        negative_radius: radius of a negative's sure-background disc (fraction of the
            region's shorter side).
        box_mode: ``"soft"`` or ``"hard"`` (see the module docstring).
        seed: ``"disc"`` or ``"ellipse"``.
        split: whether negatives cut the crop along the bisector to the positive point.
        motion_threshold: grey-level difference (0-255) to the background that counts
            as moving.
        motion_gate: the motion path is taken only for a prompt whose seed disc has at
            least this fraction of moving pixels (0: always, when a background is set);
            a click on static pixels (a person standing still, merged into the median
            background, or a background made of too few frames) takes the colour path.
    """

    name = "grabcut"

    def __init__(self, iterations: int = 3, motion_iterations: int = 0, max_side: int = 160,
                 context: float = 0.2, default_height: float = 0.45, default_aspect: float = 0.4,
                 point_radius: float = 0.12, negative_radius: float = 0.12,
                 box_mode: str = "soft", seed: str = "disc", split: bool = True,
                 motion_threshold: float = 30.0, motion_gate: float = 0.0):
        if box_mode not in ("soft", "hard"):
            raise ValueError(f"box_mode must be 'soft' or 'hard', not {box_mode!r}")
        if seed not in ("disc", "ellipse"):
            raise ValueError(f"seed must be 'disc' or 'ellipse', not {seed!r}")
        self.iterations = int(iterations)
        self.motion_iterations = int(motion_iterations)
        self.max_side = int(max_side)
        self.context = float(context)
        self.default_height = float(default_height)
        self.default_aspect = float(default_aspect)
        self.point_radius = float(point_radius)
        self.negative_radius = float(negative_radius)
        self.box_mode = box_mode
        self.seed = seed
        self.split = bool(split)
        self.motion_threshold = float(motion_threshold)
        self.motion_gate = float(motion_gate)
        self.background: np.ndarray | None = None

    def set_background(self, background: np.ndarray | None, threshold: float | None = None) -> None:
        """Use a static background image (float32 RGB ``(H, W, 3)``) as motion cue for
        the frames segmented next, or ``None`` for the colour path; ``threshold`` (grey
        levels, e.g. derived from the background's noise,
        :func:`~pstrack.pseudo.background.background_model`) replaces ``motion_threshold``."""
        self.background = None if background is None else np.asarray(background, np.float32)
        if threshold is not None:
            self.motion_threshold = float(threshold)

    def expected_height(self, point, image_height: int) -> float:
        """The height (pixels) GrabCut assumes a person has without a prior box: its default
        region's, ``default_height`` of the image height."""
        return self.default_height * float(image_height)

    def default_region(self, point: np.ndarray, width: int, height: int) -> np.ndarray:
        """The image-derived region (xyxy pixels) used when a prompt has no box: a box of
        ``default_height * height`` pixels and aspect ``default_aspect``, centred on the
        point."""
        h = self.default_height * height
        w = self.default_aspect * h
        x, y = float(point[0]), float(point[1])
        return np.array([x - w / 2, y - h / 2, x + w / 2, y + h / 2], dtype=np.float32)

    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        """Segment each prompt on its own crop (see the module docstring)."""
        if self.background is not None and self.background.shape[:2] != image.shape[:2]:
            raise ValueError("background and image sizes differ")
        return [self._one(image, p) for p in prompts]

    # ------------------------------------------------------------------------------
    def _one(self, image: np.ndarray, prompt: Prompt) -> SegResult:
        H, W = image.shape[:2]
        region = prompt.box if prompt.box is not None else self.default_region(prompt.point, W, H)
        hard = self.box_mode == "hard" and prompt.box is not None
        rw = max(float(region[2] - region[0]), 2.0)
        rh = max(float(region[3] - region[1]), 2.0)
        cx0 = int(np.floor(max(0.0, min(region[0], prompt.point[0]) - self.context * rw)))
        cy0 = int(np.floor(max(0.0, min(region[1], prompt.point[1]) - self.context * rh)))
        cx1 = int(np.ceil(min(float(W), max(region[2], prompt.point[0]) + self.context * rw)))
        cy1 = int(np.ceil(min(float(H), max(region[3], prompt.point[1]) + self.context * rh)))
        if cx1 - cx0 < 4 or cy1 - cy0 < 4:
            return SegResult(None, 0.0)
        crop = image[cy0:cy1, cx0:cx1]
        scale = min(1.0, self.max_side / max(crop.shape[:2]))
        if scale < 1.0:
            size = (max(4, round(crop.shape[1] * scale)), max(4, round(crop.shape[0] * scale)))
            crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        ch, cw = crop.shape[:2]
        sx, sy = cw / (cx1 - cx0), ch / (cy1 - cy0)
        px, py = (prompt.point[0] - cx0) * sx, (prompt.point[1] - cy0) * sy
        inside = np.zeros((ch, cw), bool)
        inside[max(0, int(round((region[1] - cy0) * sy))):max(0, int(round((region[3] - cy0) * sy))),
               max(0, int(round((region[0] - cx0) * sx))):max(0, int(round((region[2] - cx0) * sx)))] = True

        short = min(rw * sx, rh * sy)
        r_pos = max(1, int(round(self.point_radius * short)))
        diff = None
        if self.background is not None:
            bgc = self.background[cy0:cy1, cx0:cx1]
            if scale < 1.0:
                bgc = cv2.resize(bgc, (cw, ch), interpolation=cv2.INTER_AREA)
            diff = np.abs(crop.astype(np.float32) - bgc).max(axis=2)
            if self.motion_gate > 0 and _disc_mean(_clean(diff > self.motion_threshold), px, py, r_pos) < self.motion_gate:
                diff = None
        if diff is not None:
            init = np.where(_clean(diff > self.motion_threshold), cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
            if hard:
                init[~inside] = cv2.GC_BGD
            iterations = self.motion_iterations
        else:
            init = np.full((ch, cw), cv2.GC_BGD if hard else cv2.GC_PR_BGD, np.uint8)
            init[inside] = cv2.GC_PR_FGD
            iterations = self.iterations
        ring = max(1, round(0.03 * min(ch, cw)))
        init[:ring, :] = init[-ring:, :] = cv2.GC_BGD
        init[:, :ring] = init[:, -ring:] = cv2.GC_BGD

        cut = self._negative_cut(prompt, (ch, cw), (cx0, cy0), (sx, sy), (px, py))
        init[cut] = cv2.GC_BGD
        for nx, ny in prompt.negatives:
            qx, qy = (nx - cx0) * sx, (ny - cy0) * sy
            dist = float(np.hypot(qx - px, qy - py))
            r_neg = int(min(self.negative_radius * short, dist / 2 - r_pos - 1))
            if r_neg >= 1:
                cv2.circle(init, (int(round(qx)), int(round(qy))), r_neg, int(cv2.GC_BGD), -1)
        centre = (int(round(px)), int(round(py)))
        if self.seed == "ellipse":
            axes = (max(1, int(round(self.point_radius * rw * sx))),
                    max(1, int(round(self.point_radius * rh * sy))))
            cv2.ellipse(init, centre, axes, 0, 0, 360, int(cv2.GC_FGD), -1)
        else:
            cv2.circle(init, centre, r_pos, int(cv2.GC_FGD), -1)

        bgr = np.ascontiguousarray(crop[:, :, ::-1])
        bgd = np.zeros((1, 65), np.float64)
        fgd = np.zeros((1, 65), np.float64)
        if iterations > 0:
            cv2.setRNGSeed(0)          # GrabCut's k-means start: same input, same mask
            try:
                cv2.grabCut(bgr, init, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
            except cv2.error:      # e.g. no pixel left for one of the two models
                return SegResult(None, 0.0)
        fg = component_at((init == cv2.GC_FGD) | (init == cv2.GC_PR_FGD), (px, py))
        if not fg.any():
            return SegResult(None, 0.0)
        ys = np.flatnonzero(fg.any(axis=1))
        xs = np.flatnonzero(fg.any(axis=0))
        box = np.array([cx0 + xs[0] / sx, cy0 + ys[0] / sy,
                        cx0 + (xs[-1] + 1) / sx, cy0 + (ys[-1] + 1) / sy], dtype=np.float32)
        if diff is not None:
            score = motion_confidence(diff, fg, self.motion_threshold)
        else:
            score = gmm_separation(bgr, fgd, bgd) if iterations > 0 else 0.0
        mask = cv2.resize(fg.astype(np.uint8), (cx1 - cx0, cy1 - cy0),
                          interpolation=cv2.INTER_NEAREST).astype(bool)
        return SegResult(box, float(score), mask, (cx0, cy0))

    def _negative_cut(self, prompt, shape, origin, scale, pos) -> np.ndarray:
        """Crop pixels nearer to some negative point than to the positive one."""
        cut = np.zeros(shape, bool)
        if not self.split or len(prompt.negatives) == 0:
            return cut
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
        px, py = pos
        for nx, ny in prompt.negatives:
            qx, qy = (nx - origin[0]) * scale[0], (ny - origin[1]) * scale[1]
            if qx == px and qy == py:
                continue
            mx, my = (qx + px) / 2, (qy + py) / 2
            cut |= ((xx - mx) * (qx - px) + (yy - my) * (qy - py)) > 0
        return cut


def _disc_mean(mask: np.ndarray, x: float, y: float, r: int) -> float:
    """Mean of a boolean mask over the disc of radius ``r`` (pixels) at ``(x, y)``."""
    disc = np.zeros(mask.shape, np.uint8)
    cv2.circle(disc, (int(round(x)), int(round(y))), int(r), 1, -1)
    inside = disc.astype(bool)
    return float(mask[inside].mean()) if inside.any() else 0.0


def _clean(mask: np.ndarray) -> np.ndarray:
    """Morphological opening then closing (3x3) of a boolean mask."""
    k = np.ones((3, 3), np.uint8)
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, k)
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, k).astype(bool)


def motion_confidence(diff: np.ndarray, mask: np.ndarray, threshold: float, ring: int = 2) -> float:
    """Confidence of a motion mask, in [0, 1]: ``sqrt(clearance * contrast)``.

    Args:
        diff: ``(h, w)`` largest per-channel difference to the background (grey levels).
        mask: ``(h, w)`` bool, the object's mask (non-empty).
        threshold: the difference that counts as moving.
        ring: width (pixels) of the band just outside the mask's box.

    ``clearance`` is the fraction of static pixels in the band around the mask's box (an
    object whose box is surrounded by background is fully captured, not merged into or
    cut from a moving neighbour); ``contrast`` is the mean difference inside the mask
    over ``4 * threshold``, clipped to 1 (faint masks are shadows or noise).
    """
    ys = np.flatnonzero(mask.any(axis=1))
    xs = np.flatnonzero(mask.any(axis=0))
    if len(ys) == 0:
        return 0.0
    moving = _clean(diff > threshold)
    band = np.zeros_like(moving)
    band[max(0, ys[0] - ring):ys[-1] + 1 + ring, max(0, xs[0] - ring):xs[-1] + 1 + ring] = True
    band[ys[0]:ys[-1] + 1, xs[0]:xs[-1] + 1] = False
    clearance = 1.0 - float(moving[band].mean()) if band.any() else 0.0
    contrast = float(np.clip(np.mean(diff[mask]) / (4 * threshold), 0.0, 1.0))
    return float(np.sqrt(clearance * contrast))


def _gmm_density(pixels: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Density of ``(P, 3)`` colours under one of OpenCV GrabCut's 5-component colour
    mixtures (its 65-float model: 5 weights, 5x3 means, 5x3x3 covariances)."""
    m = model.reshape(-1)
    k = 5
    weights, means, covs = m[:k], m[k:4 * k].reshape(k, 3), m[4 * k:].reshape(k, 3, 3)
    out = np.zeros(len(pixels))
    for j in range(k):
        if weights[j] <= 0:
            continue
        cov = covs[j] + np.eye(3) * 1e-3
        det = max(float(np.linalg.det(cov)), 1e-12)
        d = pixels - means[j]
        md = np.einsum("pi,ij,pj->p", d, np.linalg.inv(cov), d)
        out += weights[j] * np.exp(-0.5 * md) / np.sqrt((2 * np.pi) ** 3 * det)
    return out


def gmm_separation(bgr_crop: np.ndarray, fgd_model: np.ndarray, bgd_model: np.ndarray) -> float:
    """Mean ``|P(fg|x) - P(bg|x)|`` over a crop's pixels (equal priors) under GrabCut's
    final colour models: in [0, 1], higher when the two models tell the pixels apart."""
    px = bgr_crop.reshape(-1, 3).astype(np.float64)
    pf = _gmm_density(px, fgd_model)
    pb = _gmm_density(px, bgd_model)
    tot = pf + pb
    ok = tot > 0
    if not ok.any():
        return 0.0
    return float(np.mean(np.abs(pf[ok] - pb[ok]) / tot[ok]))
