"""Augmentation of a training sample (paper appendix A; :class:`Augment`).

Scale jitter and random crop are one random affine map per sample (a zoom factor ``f`` on
the letterboxed frame, then a random placement: with ``f > 1`` the canvas is a random crop
of the zoomed frame, with ``f < 1`` the frame lies at a random place on the canvas), then a
horizontal flip, then colour jitter (brightness, contrast, saturation, hue). Points and boxes
go through the same map; objects whose point leaves the canvas are dropped, boxes are
clipped to the visible frame area and a box clipped to less than one pixel of width or
height keeps its point but gets box score 0. A mosaic (:func:`mosaic`, with probability
``mosaic_p``) joins four such samples, a quadrant of each. Copy-paste (:func:`copy_paste`,
with probability ``copy_paste_p``) then pastes up to ``copy_paste_max`` objects, cut out of
other training frames at their label boxes, at random free places of the canvas: people
appear where the training video never showed one.

All coordinates are pixels; boxes are ``xyxy``; points ``(x, y)``. Continuous coordinates
put pixel ``i`` on ``[i, i + 1)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pstrack.errors import PstrackError
from pstrack.labels.targets import FrameLabels
from pstrack.model.transform import PAD_VALUE


@dataclass
class Augment:
    """Random augmentation of a training sample (paper appendix A).

    Attributes:
        hflip_p: probability of a horizontal flip.
        scale_range: ``(lo, hi)`` zoom factor on the letterboxed frame, drawn uniformly;
            ``hi > 1`` gives random crops. The paper's short side 480-800 around 640 is about
            (0.75, 1.25).
        brightness, contrast, saturation: factors drawn from ``[1 - v, 1 + v]``.
        hue: shift drawn from ``[-v, v]`` of the hue circle (v <= 0.5).
        mosaic_p: probability that a frame sample is a mosaic of four augmented samples
            (:func:`mosaic`; frame samples only, clips never).
        copy_paste_p: probability that a frame sample gets objects pasted in
            (:func:`copy_paste`; frame samples only, clips never).
        copy_paste_max: at most this many objects pasted into one sample (1 to this many,
            uniformly).
    """

    hflip_p: float = 0.5
    scale_range: tuple[float, float] = (0.75, 1.25)
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02
    mosaic_p: float = 0.0
    copy_paste_p: float = 0.0
    copy_paste_max: int = 3

    def __post_init__(self):
        self.scale_range = tuple(float(v) for v in self.scale_range)
        lo, hi = self.scale_range
        if not (0 < lo <= hi):
            raise PstrackError(f"scale_range must be 0 < lo <= hi, got {self.scale_range}")
        if not 0 <= self.hflip_p <= 1 or not 0 <= self.mosaic_p <= 1:
            raise PstrackError(f"hflip_p and mosaic_p must be in [0, 1], got {self.hflip_p}, {self.mosaic_p}")
        if not 0 <= self.hue <= 0.5 or min(self.brightness, self.contrast, self.saturation) < 0:
            raise PstrackError("colour jitter amounts must be >= 0 (hue <= 0.5)")
        if not 0 <= self.copy_paste_p <= 1 or int(self.copy_paste_max) < 1:
            raise PstrackError(f"copy_paste_p must be in [0, 1] and copy_paste_max >= 1, got "
                               f"{self.copy_paste_p}, {self.copy_paste_max}")
        self.copy_paste_max = int(self.copy_paste_max)



@dataclass
class Affine:
    """``x' = a * x + bx``, ``y' = d * y + by`` (pixels); ``a < 0`` is a horizontal flip."""

    a: float
    bx: float
    d: float
    by: float

    def cv2_matrix(self) -> np.ndarray:
        # cv2 puts pixel centres on integers: c = u - 0.5 in continuous coordinates.
        return np.array([[self.a, 0.0, self.bx + 0.5 * self.a - 0.5],
                         [0.0, self.d, self.by + 0.5 * self.d - 0.5]], np.float64)

    def points(self, xy: np.ndarray) -> np.ndarray:
        return (xy * np.array([self.a, self.d], np.float32) + np.array([self.bx, self.by], np.float32)).astype(np.float32)

    def boxes(self, xyxy: np.ndarray) -> np.ndarray:
        p1 = self.points(xyxy[:, :2])
        p2 = self.points(xyxy[:, 2:])
        return np.concatenate([np.minimum(p1, p2), np.maximum(p1, p2)], axis=1)



def sample_affine(size: tuple[int, int], pad: tuple[int, int], input_size, aug: Augment | None,
                  rng: np.random.Generator) -> Affine:
    """The map from the resized frame (``size = (w', h')`` pixels) to the canvas: zoom,
    random placement (a crop when the zoomed frame is larger than the canvas), flip.
    Without ``aug`` it is the letterbox placement at ``pad``."""
    H, W = input_size
    if aug is None:
        return Affine(1.0, float(pad[0]), 1.0, float(pad[1]))
    f = float(rng.uniform(*aug.scale_range))
    sw, sh = size[0] * f, size[1] * f
    tx = float(rng.uniform(min(0.0, W - sw), max(0.0, W - sw)))
    ty = float(rng.uniform(min(0.0, H - sh), max(0.0, H - sh)))
    if rng.random() < aug.hflip_p:
        return Affine(-f, W - tx, f, ty)
    return Affine(f, tx, f, ty)



def color_jitter(img: np.ndarray, aug: Augment, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, saturation and hue jitter of an RGB uint8 image (new array)."""
    b = rng.uniform(1 - aug.brightness, 1 + aug.brightness)
    c = rng.uniform(1 - aug.contrast, 1 + aug.contrast)
    s = rng.uniform(1 - aug.saturation, 1 + aug.saturation)
    h = rng.uniform(-aug.hue, aug.hue)
    luma = np.array([0.299, 0.587, 0.114], np.float32)
    x = img.astype(np.float32) * np.float32(b)
    mean = np.float32((x @ luma).mean())
    x = (x - mean) * np.float32(c) + mean
    grey = (x @ luma)[..., None]
    x = (x - grey) * np.float32(s) + grey
    out = np.clip(x, 0, 255).astype(np.uint8)
    shift = int(round(h * 180))
    if shift:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)
        hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return out



def augment_sample(img: np.ndarray, labels: FrameLabels, input_size, pad: tuple[int, int],
                   aug: Augment | None, rng: np.random.Generator) -> tuple[np.ndarray, FrameLabels]:
    """Build one training canvas from a resized frame.

    ``img`` is the frame resized by the letterbox scale (uint8 ``(h', w', 3)``) and ``labels``
    are in its pixels; returns the uint8 ``(H, W, 3)`` canvas and the labels in canvas pixels
    (objects whose point left the canvas dropped, boxes clipped to the visible frame,
    boxes clipped below one pixel of extent get box score 0).

    The random draws (zoom, placement, flip, colour factors) depend only on ``rng``,
    ``aug``, the frame size and ``pad``, never on the pixels or labels: two frames of a
    sequence given generators in the same state get the same augmentation
    (:class:`ClipDataset` relies on this).
    """
    H, W = input_size
    h0, w0 = img.shape[:2]
    A = sample_affine((w0, h0), pad, input_size, aug, rng)
    if aug is not None and (A.a != 1.0 or A.bx != round(A.bx) or A.by != round(A.by)):
        canvas = cv2.warpAffine(img, A.cv2_matrix(), (W, H), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(PAD_VALUE,) * 3)
    else:
        canvas = np.full((H, W, 3), PAD_VALUE, np.uint8)
        x0, y0 = int(A.bx), int(A.by)
        sx0, sy0 = max(0, -x0), max(0, -y0)
        dx0, dy0 = max(0, x0), max(0, y0)
        cw, ch = min(W - dx0, w0 - sx0), min(H - dy0, h0 - sy0)
        if cw > 0 and ch > 0:
            canvas[dy0:dy0 + ch, dx0:dx0 + cw] = img[sy0:sy0 + ch, sx0:sx0 + cw]
    if aug is not None and (aug.brightness or aug.contrast or aug.saturation or aug.hue):
        canvas = color_jitter(canvas, aug, rng)
    pts = A.points(labels.points)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
    out = FrameLabels(pts, labels.ids, A.boxes(labels.boxes), labels.box_scores.copy()).select(inside)
    # the visible frame area on the canvas
    vis = A.boxes(np.array([[0, 0, w0, h0]], np.float32))[0]
    vis = np.clip(vis, [0, 0, 0, 0], [W, H, W, H]).astype(np.float32)
    out.boxes[:, 0::2] = np.clip(out.boxes[:, 0::2], vis[0], vis[2])
    out.boxes[:, 1::2] = np.clip(out.boxes[:, 1::2], vis[1], vis[3])
    tiny = ((out.boxes[:, 2] - out.boxes[:, 0]) < 1) | ((out.boxes[:, 3] - out.boxes[:, 1]) < 1)
    out.box_scores[tiny] = 0.0
    return canvas, out


def mosaic(parts: list[tuple[np.ndarray, FrameLabels]], input_size,
           rng: np.random.Generator) -> tuple[np.ndarray, FrameLabels]:
    """Four augmented canvases (uint8 ``(H, W, 3)``, labels in canvas pixels) -> one: a
    centre drawn uniformly in the middle half of the canvas splits it into four quadrants,
    quadrant ``k`` shows the same region of canvas ``k``. An object is kept in the quadrant
    that holds its point, its box clipped to that quadrant (box score 0 below one pixel of
    width or height). YOLOv4's mosaic without its rescaling (the zoom of each canvas
    already varies the scale)."""
    H, W = input_size
    cx = int(round(rng.uniform(0.25, 0.75) * W))
    cy = int(round(rng.uniform(0.25, 0.75) * H))
    regions = [(0, 0, cx, cy), (cx, 0, W, cy), (0, cy, cx, H), (cx, cy, W, H)]
    canvas = np.empty((H, W, 3), np.uint8)
    kept = []
    for (img, lab), (x0, y0, x1, y1) in zip(parts, regions):
        canvas[y0:y1, x0:x1] = img[y0:y1, x0:x1]
        p = lab.points
        inside = (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)
        part = lab.select(inside)
        part = FrameLabels(part.points.copy(), part.ids, part.boxes.copy(), part.box_scores.copy())
        part.boxes[:, 0::2] = np.clip(part.boxes[:, 0::2], x0, x1)
        part.boxes[:, 1::2] = np.clip(part.boxes[:, 1::2], y0, y1)
        tiny = ((part.boxes[:, 2] - part.boxes[:, 0]) < 1) | ((part.boxes[:, 3] - part.boxes[:, 1]) < 1)
        part.box_scores[tiny] = 0.0
        kept.append(part)
    out = FrameLabels(np.concatenate([k.points for k in kept]).astype(np.float32).reshape(-1, 2),
                      np.concatenate([k.ids for k in kept]).astype(np.int64),
                      np.concatenate([k.boxes for k in kept]).astype(np.float32).reshape(-1, 4),
                      np.concatenate([k.box_scores for k in kept]).astype(np.float32))
    return canvas, out


MIN_PASTE_SIDE = 4.0      # pixels: smaller label boxes are not cut out for pasting
PASTE_TRIES = 10          # random places tried per pasted object before giving it up
PASTE_FEATHER = 0.1       # fraction of the pasted patch's smaller side blended into the canvas


def _feather(h: int, w: int) -> np.ndarray:
    """``(h, w, 1)`` float32 alpha: 1 inside, falling linearly to ~0 over the outer
    ``PASTE_FEATHER`` of the smaller side (at least one pixel), so that a pasted patch has no
    hard edge for the detector to learn."""
    ramp = max(1.0, PASTE_FEATHER * min(h, w))
    ys = np.minimum(np.arange(h) + 0.5, h - np.arange(h) - 0.5)
    xs = np.minimum(np.arange(w) + 0.5, w - np.arange(w) - 0.5)
    return np.clip(np.minimum(ys[:, None], xs[None, :]) / ramp, 0.0, 1.0)[..., None].astype(np.float32)


def copy_paste(canvas: np.ndarray, labels: FrameLabels, sources: Sequence[tuple[np.ndarray, FrameLabels]],
               aug: Augment, rng: np.random.Generator) -> tuple[np.ndarray, FrameLabels]:
    """Paste objects cut out of ``sources`` into an augmented canvas.

    ``canvas`` is uint8 ``(H, W, 3)`` with ``labels`` in its pixels; each source is a resized
    training frame (uint8) and its labels in its pixels (``FrameDataset``'s). For each of 1 to
    ``aug.copy_paste_max`` objects: a source, and an object of it with a box (box score > 0,
    both sides >= ``MIN_PASTE_SIDE`` px), are drawn; its box region is cut out, zoomed by a
    factor drawn from ``aug.scale_range``, mirrored with ``aug.hflip_p``, and blended
    (:func:`_feather`) at a place drawn uniformly where the patch lies inside the canvas and
    covers no box and no point of the canvas' objects (``PASTE_TRIES`` tries, else the object
    is skipped). The pasted object keeps its identity class and box score; its point moves
    with the patch and its box becomes the patch. Returns a new canvas and the labels with
    the pasted objects appended (xyxy pixels)."""
    H, W = canvas.shape[:2]
    out = canvas.copy()
    pts, ids = [labels.points], [labels.ids]
    boxes, scores = [labels.boxes], [labels.box_scores]
    taken = labels.boxes[labels.box_scores > 0].astype(np.float32).reshape(-1, 4)
    for _ in range(int(rng.integers(1, aug.copy_paste_max + 1))):
        img, lab = sources[int(rng.integers(len(sources)))]
        b = lab.boxes
        ok = (lab.box_scores > 0) & (b[:, 2] - b[:, 0] >= MIN_PASTE_SIDE) & (b[:, 3] - b[:, 1] >= MIN_PASTE_SIDE)
        if not ok.any():
            continue
        o = int(rng.choice(np.flatnonzero(ok)))
        x0, y0 = int(np.floor(max(b[o, 0], 0))), int(np.floor(max(b[o, 1], 0)))
        x1, y1 = int(np.ceil(min(b[o, 2], img.shape[1]))), int(np.ceil(min(b[o, 3], img.shape[0])))
        f = float(rng.uniform(*aug.scale_range))
        pw, ph = round((x1 - x0) * f), round((y1 - y0) * f)
        flip = rng.random() < aug.hflip_p
        if x1 - x0 < 1 or y1 - y0 < 1 or pw < MIN_PASTE_SIDE or ph < MIN_PASTE_SIDE or pw > W or ph > H:
            continue
        p = np.concatenate(pts)
        for _ in range(PASTE_TRIES):
            px, py = int(rng.integers(0, W - pw + 1)), int(rng.integers(0, H - ph + 1))
            box = np.array([px, py, px + pw, py + ph], np.float32)
            covers_box = ((np.minimum(taken[:, 2], box[2]) > np.maximum(taken[:, 0], box[0]))
                          & (np.minimum(taken[:, 3], box[3]) > np.maximum(taken[:, 1], box[1]))).any()
            covers_point = ((p[:, 0] >= box[0]) & (p[:, 0] < box[2]) & (p[:, 1] >= box[1]) & (p[:, 1] < box[3])).any()
            if not covers_box and not covers_point:
                break
        else:
            continue
        patch = cv2.resize(img[y0:y1, x0:x1], (pw, ph), interpolation=cv2.INTER_LINEAR)
        point = (lab.points[o] - np.array([x0, y0], np.float32)) * np.float32(pw / (x1 - x0))
        if flip:
            patch = patch[:, ::-1]
            point[0] = pw - point[0]
        alpha = _feather(ph, pw)
        region = out[py:py + ph, px:px + pw].astype(np.float32)
        out[py:py + ph, px:px + pw] = np.clip(alpha * patch + (1 - alpha) * region + 0.5, 0, 255).astype(np.uint8)
        pts.append((point + np.array([px, py], np.float32)).reshape(1, 2))
        ids.append(lab.ids[o:o + 1])
        boxes.append(box.reshape(1, 4))
        scores.append(lab.box_scores[o:o + 1])
        taken = np.concatenate([taken, box.reshape(1, 4)])
    return out, FrameLabels(np.concatenate(pts).astype(np.float32).reshape(-1, 2),
                            np.concatenate(ids).astype(np.int64),
                            np.concatenate(boxes).astype(np.float32).reshape(-1, 4),
                            np.concatenate(scores).astype(np.float32))
