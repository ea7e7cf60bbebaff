"""Training samples: labelled frames, the image transform shared with the tracker, and augmentation.

The dense detector is per-frame, so its sample is one frame with its labels
(:class:`FrameDataset`); the query-based arm (MOTIP) trains on clips of frames of one
sequence (:class:`ClipDataset`), built from the same cached frames and labels, with one
augmentation draw for the whole clip.

**Image transform (letterbox).** A frame of ``w x h`` pixels becomes a network input of
``input_size = (H, W)`` pixels (multiples of 32) by one uniform scale
``s = min(H / h, W / w)`` (the frame resized to ``round(w s) x round(h s)`` with area
interpolation) and a centred, integer padding ``pad = (pad_x, pad_y)`` filled with grey
:data:`PAD_VALUE`. A frame pixel coordinate ``u`` maps to ``u * s + pad``; the tracker
uses :func:`prepare_image` and :func:`boxes_to_frame`, the trainer the same two steps
(:func:`letterbox_params`, :func:`resize_frame`), so that training and tracking see the
same pixels.

**Label modes** (:func:`point_labels`, :func:`box_labels`):

- ``points``: the points folder (``<points>/<seq>.txt``) and the pseudo-box folder
  (``<pseudo>/<seq>.txt``, rows ``frame,id,x,y,w,h,score,s_seg,iou_prior``). A point
  without a pseudo-box row, or whose pseudo box has ``score <= 0``, keeps its heat-map
  target and gets box score 0 (no box regression). No ground truth is opened.
- ``box``: the box-supervised baseline: gt boxes (``conf != 0``) with score 1, points =
  box centres.

**Augmentation** (paper appendix A; :class:`Augment`): scale jitter and random crop are one
random affine map per sample (a zoom factor ``f`` on the letterboxed frame, then a random
placement: with ``f > 1`` the canvas is a random crop of the zoomed frame, with ``f < 1``
the frame lies at a random place on the canvas), then a horizontal flip, then colour jitter
(brightness, contrast, saturation, hue). Points and boxes go through the same map; objects
whose point leaves the canvas are dropped, boxes are clipped to the visible frame area and a
box clipped to less than one pixel of width or height keeps its point but gets box score 0.
With augmentation off a sample is exactly ``prepare_image`` of the frame.

All coordinates are pixels; boxes are ``xyxy``; points ``(x, y)``. Continuous coordinates
put pixel ``i`` on ``[i, i + 1)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from pstrack.data.points import load_sequence_points
from pstrack.errors import PstrackError
from pstrack.pseudo.io import read_pseudo
from pstrack.pseudo.quality import match_by_frame_id

DEFAULT_INPUT_SIZE = (288, 384)   # H x W: 4:3, multiples of 32, cheap enough for CPU training
PAD_VALUE = 114                   # grey of the letterbox padding (uint8)
LABEL_MODES = ("points", "box")


# -- the image transform shared with the tracker ----------------------------------------
def check_input_size(input_size) -> tuple[int, int]:
    """``(H, W)`` as ints; both must be positive multiples of 32 (the detector's stride)."""
    try:
        h, w = (int(v) for v in input_size)
    except (TypeError, ValueError):
        raise PstrackError(f"input_size must be two integers (H, W), got {input_size!r}") from None
    if h <= 0 or w <= 0 or h % 32 or w % 32:
        raise PstrackError(f"input_size (H, W) must be positive multiples of 32, got {h}x{w}")
    return h, w


def letterbox_params(width: int, height: int, input_size) -> tuple[float, tuple[int, int], tuple[int, int]]:
    """Letterbox of a ``width x height`` frame into ``input_size = (H, W)``.

    Returns ``(scale, pad, size)``: frame pixels times ``scale`` plus ``pad = (pad_x, pad_y)``
    are input pixels; ``size = (w', h')`` is the resized frame's size in input pixels.
    """
    H, W = check_input_size(input_size)
    scale = min(H / height, W / width)
    nw, nh = min(W, max(1, round(width * scale))), min(H, max(1, round(height * scale)))
    return scale, ((W - nw) // 2, (H - nh) // 2), (nw, nh)


def resize_frame(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an RGB uint8 frame to ``size = (w', h')`` pixels (area interpolation when
    shrinking, bilinear when enlarging)."""
    h, w = rgb.shape[:2]
    if (w, h) == tuple(size):
        return np.ascontiguousarray(rgb)
    interp = cv2.INTER_AREA if size[0] < w else cv2.INTER_LINEAR
    return cv2.resize(rgb, tuple(int(v) for v in size), interpolation=interp)


def place_on_canvas(img: np.ndarray, input_size, pad: tuple[int, int]) -> np.ndarray:
    """Put a resized uint8 frame on a grey ``(H, W, 3)`` canvas at offset ``pad``."""
    H, W = input_size
    canvas = np.full((H, W, 3), PAD_VALUE, np.uint8)
    h, w = img.shape[:2]
    canvas[pad[1]:pad[1] + h, pad[0]:pad[0] + w] = img
    return canvas


def to_tensor(canvas: np.ndarray) -> torch.Tensor:
    """uint8 ``(H, W, 3)`` RGB -> float ``(3, H, W)`` in [0, 1] (``x / 255``, as the trainer does)."""
    chw = np.ascontiguousarray(canvas.transpose(2, 0, 1)).astype(np.float32)
    return torch.from_numpy(chw / np.float32(255.0))


def prepare_image(rgb: np.ndarray, input_size=DEFAULT_INPUT_SIZE) -> tuple[torch.Tensor, float, tuple[int, int]]:
    """A frame (RGB uint8 ``(h, w, 3)``) as the network input.

    Returns ``(tensor, scale, pad)``: ``tensor`` float ``(3, H, W)`` RGB in [0, 1];
    input pixel = frame pixel * ``scale`` + ``pad`` (``pad = (pad_x, pad_y)``, pixels).
    Undo it on predicted boxes with :func:`boxes_to_frame`.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise PstrackError(f"prepare_image wants an RGB uint8 (h, w, 3) frame, got {rgb.dtype} {rgb.shape}")
    input_size = check_input_size(input_size)
    scale, pad, size = letterbox_params(rgb.shape[1], rgb.shape[0], input_size)
    canvas = place_on_canvas(resize_frame(rgb, size), input_size, pad)
    return to_tensor(canvas), scale, pad


def boxes_to_frame(xyxy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """xyxy boxes in input pixels -> xyxy boxes in frame pixels (inverse of the letterbox)."""
    b = np.asarray(xyxy, dtype=np.float32).reshape(-1, 4)
    off = np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)
    return (b - off) / np.float32(scale)


def boxes_to_input(xyxy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """xyxy boxes in frame pixels -> xyxy boxes in input pixels (the letterbox)."""
    b = np.asarray(xyxy, dtype=np.float32).reshape(-1, 4)
    off = np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)
    return b * np.float32(scale) + off


def points_to_input(xy, scale: float, pad: tuple[int, int]) -> np.ndarray:
    """``(N, 2)`` points in frame pixels -> input pixels (the letterbox)."""
    p = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    return p * np.float32(scale) + np.array(pad, np.float32)


# -- labels ------------------------------------------------------------------------------
@dataclass
class FrameLabels:
    """Labels of one frame, frame pixels.

    Attributes:
        points: ``(N, 2)`` float32, the object points (x, y).
        ids: ``(N,)`` int64, track ids (the dataset maps them to identity classes).
        boxes: ``(N, 4)`` float32 xyxy; meaningless where ``box_scores <= 0``.
        box_scores: ``(N,)`` float32, S_joint in [0, 1] (1 for gt boxes; 0: no box target).
    """

    points: np.ndarray
    ids: np.ndarray
    boxes: np.ndarray
    box_scores: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, mask) -> "FrameLabels":
        return FrameLabels(self.points[mask], self.ids[mask], self.boxes[mask], self.box_scores[mask])

    def tensors(self) -> dict[str, torch.Tensor]:
        """The detector's target tensors: ``points`` ``(N, 2)``, ``ids`` ``(N,)`` long,
        ``boxes`` ``(N, 4)`` xyxy and ``box_scores`` ``(N,)``, in the labels' pixels."""
        return {"points": torch.from_numpy(self.points.astype(np.float32)).reshape(-1, 2),
                "ids": torch.from_numpy(self.ids.astype(np.int64)),
                "boxes": torch.from_numpy(self.boxes.astype(np.float32)).reshape(-1, 4),
                "box_scores": torch.from_numpy(self.box_scores.astype(np.float32))}

    def scaled(self, scale: float) -> "FrameLabels":
        """The same labels with every coordinate times ``scale``."""
        s = np.float32(scale)
        return FrameLabels(self.points * s, self.ids, self.boxes * s, self.box_scores)


def parse_frame_range(text) -> tuple[int, int] | None:
    """``"1-397"`` (or ``[1, 397]``, or ``None``) -> ``(1, 397)``: first and last frame, 1-based, inclusive."""
    if text is None:
        return None
    try:
        if isinstance(text, str):
            a, b = text.replace(":", "-").split("-")
        else:
            a, b = text
        first, last = int(a), int(b)
    except (TypeError, ValueError):
        raise PstrackError(f"frame range must be 'FIRST-LAST' (e.g. 1-397), got {text!r}") from None
    if first < 1 or last < first:
        raise PstrackError(f"frame range must have 1 <= FIRST <= LAST, got {first}-{last}")
    return first, last


def _in_range(frames: np.ndarray, frame_range) -> np.ndarray:
    if frame_range is None:
        return np.ones(len(frames), bool)
    return (frames >= frame_range[0]) & (frames <= frame_range[1])


def _group(frames: np.ndarray, labels: FrameLabels) -> dict[int, FrameLabels]:
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    labels = labels.select(order)
    out: dict[int, FrameLabels] = {}
    uniq, start = np.unique(frames, return_index=True)
    bounds = list(start[1:]) + [len(frames)]
    for k, a, b in zip(uniq, start, bounds):
        out[int(k)] = labels.select(slice(a, b))
    return out


MOVED_PX = 1.0      # frame pixels: a pseudo box centred this far from its click was moved by TFP


def point_labels(seq, points_dir: str | Path, pseudo_dir: str | Path,
                 frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of the ``points`` mode: frame -> :class:`FrameLabels` (frame pixels).

    Reads ``<points_dir>/<seq>.txt`` and ``<pseudo_dir>/<seq>.txt`` only (never the gt).
    Each point takes the pseudo box of the same (frame, id) with its score; a point without
    one gets box score 0. ``frame_range`` keeps frames ``first..last`` (inclusive).

    The object's location (heat-map peak, PEWA's heat-map) is the click, except where TFP
    moved the box off it: a pseudo box whose centre lies more than ``MOVED_PX`` (1 px, above
    the file's 0.01 px rounding) from the click was centred on TFP's smoothed estimate of a
    noisy click, and its centre replaces the click. Exact clicks stay exactly as clicked.
    """
    pts = load_sequence_points(points_dir, seq)
    pseudo_path = Path(pseudo_dir) / f"{seq.name}.txt"
    if not pseudo_path.is_file():
        raise PstrackError(f"no pseudo-box file for sequence '{seq.name}' "
                           "(make one with the pseudo-labelling step)", pseudo_path)
    pb = read_pseudo(pseudo_path)
    seq.check_labelled_frames(pb.frame, pb.line, pseudo_path, "pseudo-box")
    pb_xyxy = pb.xyxy
    keep = _in_range(pts.frame, frame_range)
    pts = pts.select(keep)
    n = len(pts)
    boxes = np.zeros((n, 4), np.float32)
    boxes[:, :2] = pts.xy
    boxes[:, 2:] = pts.xy
    scores = np.zeros(n, np.float32)
    jp, jb = match_by_frame_id(pts.frame, pts.id, pb.frame, pb.id)
    good = pb.score[jb] > 0                      # failed pseudo boxes keep score 0
    boxes[jp[good]] = pb_xyxy[jb[good]]
    scores[jp[good]] = pb.score[jb[good]]
    xy = pts.xy.astype(np.float32).copy()
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    moved = (scores > 0) & (np.linalg.norm(centres - xy, axis=1) > MOVED_PX)
    xy[moved] = centres[moved]
    return _group(pts.frame, FrameLabels(xy, pts.id.astype(np.int64), boxes, scores))


def box_labels(seq, frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of the ``box`` mode (box-supervised baseline): gt rows with conf != 0, box
    score 1, points at the box centres. Frame pixels; ``frame_range`` as in :func:`point_labels`."""
    gt = seq.read_gt(evaluated_only=True)
    gt = gt.select(_in_range(gt.frame, frame_range))
    boxes = gt.xyxy.astype(np.float32)
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    return _group(gt.frame, FrameLabels(centres.astype(np.float32), gt.id.astype(np.int64), boxes,
                                        np.ones(len(gt), np.float32)))


def sequence_labels(seq, mode: str, points_dir=None, pseudo_dir=None,
                    frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of one sequence in label ``mode`` (``points`` or ``box``), frame pixels."""
    if mode == "points":
        if points_dir is None or pseudo_dir is None:
            raise PstrackError("label mode 'points' needs a points folder and a pseudo-box folder")
        return point_labels(seq, points_dir, pseudo_dir, frame_range)
    if mode == "box":
        return box_labels(seq, frame_range)
    raise PstrackError(f"unknown label mode {mode!r} (known: {', '.join(LABEL_MODES)})")


def identity_classes(labels: dict[str, dict[int, FrameLabels]]) -> dict[tuple[str, int], int]:
    """Contiguous identity classes ``0..K-1`` over the (sequence name, track id) pairs of a
    training set (sorted by name, then id). Negative track ids get no class."""
    pairs = sorted({(name, int(i)) for name, frames in labels.items()
                    for lab in frames.values() for i in lab.ids if i >= 0})
    return {p: c for c, p in enumerate(pairs)}


# -- augmentation ------------------------------------------------------------------------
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
    """

    hflip_p: float = 0.5
    scale_range: tuple[float, float] = (0.75, 1.25)
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02

    def __post_init__(self):
        self.scale_range = tuple(float(v) for v in self.scale_range)
        lo, hi = self.scale_range
        if not (0 < lo <= hi):
            raise PstrackError(f"scale_range must be 0 < lo <= hi, got {self.scale_range}")
        if not 0 <= self.hflip_p <= 1:
            raise PstrackError(f"hflip_p must be in [0, 1], got {self.hflip_p}")
        if not 0 <= self.hue <= 0.5 or min(self.brightness, self.contrast, self.saturation) < 0:
            raise PstrackError("colour jitter amounts must be >= 0 (hue <= 0.5)")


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


# -- the dataset ---------------------------------------------------------------------------
class LazyFrames:
    """Resized training frames decoded on demand (for datasets too large to keep in memory,
    e.g. DanceTrack at 800 px): ``frames[i]`` reads frame ``k`` of its sequence from disk and
    resizes it. Meant for image-folder sequences; a video is decoded sequentially, so random
    access to it is slow (cache such datasets instead)."""

    def __init__(self):
        self._where: list[tuple[object, int, tuple[int, int]]] = []

    def append(self, seq, k: int, size: tuple[int, int]) -> None:
        self._where.append((seq, k, size))

    def __len__(self) -> int:
        return len(self._where)

    def __getitem__(self, i: int) -> np.ndarray:
        seq, k, size = self._where[i]
        return resize_frame(seq.frame(k), size)


def _uncached(seq):
    """A view of ``seq`` that keeps no full-size decoded frames (they are cached resized here)."""
    from pstrack.data.sequence import FrameCache

    return dataclasses.replace(seq, _cache=FrameCache(0))


@dataclass
class FrameDataset(torch.utils.data.Dataset):
    """Labelled frames as training samples; frames decoded once and kept resized (uint8) in memory.

    Build it with :func:`build_frame_dataset`. ``dataset[i]`` is a dict: ``image`` uint8
    tensor ``(3, H, W)`` RGB, ``points`` ``(N, 2)`` float32, ``ids`` ``(N,)`` int64 identity
    class (or -1), ``boxes`` ``(N, 4)`` float32 xyxy, ``box_scores`` ``(N,)`` float32 — all
    pixels of the input canvas — and ``seq`` / ``frame`` naming the frame. Sample ``i`` of
    epoch ``e`` draws its augmentation from ``(seed, e, i)``, so samples do not depend on
    worker count or order (call :meth:`set_epoch` each epoch).

    Memory: about ``H * W * 3`` bytes per frame (0.33 MB at 288x384).
    """

    input_size: tuple[int, int]
    items: list[tuple[str, int]]                  # (sequence name, frame) per sample
    images: list[np.ndarray] | LazyFrames = field(repr=False)  # resized uint8 frames, one per sample
    labels: list[FrameLabels] = field(repr=False)  # in resized-frame pixels, ids = classes
    pads: list[tuple[int, int]] = field(repr=False)
    scales: list[float] = field(repr=False)
    id_classes: dict[tuple[str, int], int] = field(repr=False)
    augment: Augment | None = None
    seed: int = 0
    epoch: int = 0

    def __len__(self) -> int:
        return len(self.items)

    @property
    def num_ids(self) -> int:
        """Number of identity classes."""
        return len(self.id_classes)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, i: int) -> dict:
        rng = np.random.default_rng([self.seed, self.epoch, int(i)])
        canvas, lab = augment_sample(self.images[i], self.labels[i], self.input_size, self.pads[i],
                                     self.augment, rng)
        seq, frame = self.items[i]
        return {
            "image": torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1))),   # numpy: cheaper
            **lab.tensors(),
            "seq": seq,
            "frame": frame,
        }


def build_frame_dataset(sequences, mode: str, input_size=DEFAULT_INPUT_SIZE, points_dir=None,
                        pseudo_dir=None, frame_range=None, augment: Augment | None = None,
                        seed: int = 0, include_empty: bool = False, progress: bool = True,
                        cache_frames: bool = True) -> FrameDataset:
    """Training frames of ``sequences`` in label ``mode`` (``points`` or ``box``).

    ``frame_range`` ``(first, last)`` keeps those frames (1-based, inclusive). A frame is a
    sample when it has at least one label (``include_empty`` also keeps the unlabelled frames
    of the range: all background). With ``cache_frames`` frames are decoded once, resized by
    the letterbox scale and kept in memory; without, each sample is read from disk when drawn
    (:class:`LazyFrames`). Identity classes are contiguous over (sequence, track id) pairs.
    """
    from tqdm import tqdm

    input_size = check_input_size(input_size)
    frame_range = parse_frame_range(frame_range) if frame_range is not None else None
    seqs = list(sequences)
    if not seqs:
        raise PstrackError("no training sequences")
    all_labels = {s.name: sequence_labels(s, mode, points_dir, pseudo_dir, frame_range) for s in seqs}
    classes = identity_classes(all_labels)
    items, images, labels, pads, scales = [], [], [], [], []
    total = 0
    plan = []
    for s in seqs:
        frames = sorted(all_labels[s.name])
        if include_empty:
            frames = [k for k in s.frame_numbers if frame_range is None or frame_range[0] <= k <= frame_range[1]]
        plan.append((s, frames))
        total += len(frames)
    if total == 0:
        raise PstrackError(f"no labelled frames to train on ({mode} labels"
                           + (f", frames {frame_range[0]}-{frame_range[1]}" if frame_range else "") + ")")
    if not cache_frames:
        images = LazyFrames()
    bar = tqdm(total=total, desc="caching frames" if cache_frames else "indexing frames", unit="frame",
               disable=not progress, leave=False)
    empty = FrameLabels(np.zeros((0, 2), np.float32), np.zeros(0, np.int64),
                        np.zeros((0, 4), np.float32), np.zeros(0, np.float32))
    for s, frames in plan:
        view = _uncached(s) if cache_frames else s
        scale, pad, size = letterbox_params(s.width, s.height, input_size)
        for k in frames:
            lab = all_labels[s.name].get(k, empty)
            cls = np.array([classes.get((s.name, int(i)), -1) for i in lab.ids], np.int64)
            lab = FrameLabels(lab.points, cls, lab.boxes, lab.box_scores).scaled(scale)
            items.append((s.name, k))
            if cache_frames:
                images.append(resize_frame(view.frame(k), size))
            else:
                images.append(view, k, size)
            labels.append(lab)
            pads.append(pad)
            scales.append(scale)
            bar.update()
        if cache_frames and hasattr(view.source, "close"):
            view.source.close()
    bar.close()
    return FrameDataset(input_size, items, images, labels, pads, scales, classes, augment, seed)


def collate_frames(samples: list[dict]) -> tuple[torch.Tensor, list[dict], list[tuple[str, int]]]:
    """Batch samples: ``(images uint8 (B, 3, H, W), targets, [(seq, frame), ...])`` where each
    target holds ``points``, ``ids``, ``boxes``, ``box_scores`` (input pixels)."""
    images = torch.stack([s["image"] for s in samples])
    targets = [{k: s[k] for k in ("points", "ids", "boxes", "box_scores")} for s in samples]
    return images, targets, [(s["seq"], s["frame"]) for s in samples]


# -- clips (the query-based arm) -----------------------------------------------------------
@dataclass
class ClipDataset(torch.utils.data.Dataset):
    """Training clips: ``clip_length`` frames of one sequence at a random interval.

    Build it with :func:`build_clip_dataset`. The frames, labels and identity classes are
    those of a :class:`FrameDataset` (``frames``), whose samples of each sequence, in
    frame order, are the clip's candidates (the labelled frames, or all frames of the range
    with ``include_empty``). Clip ``i`` starts at candidate ``starts[i] = (sequence,
    position)``; its interval is drawn from ``1..max_interval`` (lowered where the sequence
    is too short) and the start moved back when the clip would run past the last frame.

    ``dataset[i]`` is a dict: ``images`` uint8 ``(T, 3, H, W)`` RGB, ``targets`` a list of
    ``T`` dicts as :class:`FrameDataset` gives them (``points``, ``ids`` = identity classes,
    the same for the same object in every frame, ``boxes`` xyxy, ``box_scores``; pixels of
    the input canvas), ``seq`` and ``frames`` (the frame numbers). One augmentation draw
    (zoom, crop, flip, colour) is applied to every frame of a clip, from ``(seed, epoch,
    i)`` (call :meth:`set_epoch` each epoch).
    """

    frames: FrameDataset = field(repr=False)
    clip_length: int
    max_interval: int
    sequences: list[list[int]] = field(repr=False)   # per sequence: sample indices of frames
    starts: list[tuple[int, int]] = field(repr=False)  # (sequence index, position) per clip

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def num_ids(self) -> int:
        """Number of identity classes."""
        return self.frames.num_ids

    @property
    def epoch(self) -> int:
        return self.frames.epoch

    def set_epoch(self, epoch: int) -> None:
        self.frames.set_epoch(epoch)

    def clip_indices(self, i: int, rng: np.random.Generator) -> list[int]:
        """The :class:`FrameDataset` sample indices of clip ``i`` (draws its interval from ``rng``)."""
        s, pos = self.starts[i]
        idx = self.sequences[s]
        n, t = len(idx), self.clip_length
        if t == 1:
            return [idx[pos]]
        top = max(1, min(self.max_interval, (n - 1) // (t - 1)))
        interval = int(rng.integers(1, top + 1))
        start = min(pos, n - 1 - (t - 1) * interval)
        return [idx[start + j * interval] for j in range(t)]

    def __getitem__(self, i: int) -> dict:
        fd = self.frames
        key = [fd.seed, fd.epoch, int(i)]
        picks = self.clip_indices(i, np.random.default_rng(key + [0]))
        canvases, targets = [], []
        for p in picks:
            # a fresh generator in the same state per frame: the same augmentation draw
            canvas, lab = augment_sample(fd.images[p], fd.labels[p], fd.input_size, fd.pads[p],
                                         fd.augment, np.random.default_rng(key + [1]))
            canvases.append(canvas.transpose(2, 0, 1))
            targets.append(lab.tensors())
        return {"images": torch.from_numpy(np.ascontiguousarray(np.stack(canvases))),
                "targets": targets, "seq": fd.items[picks[0]][0],
                "frames": [fd.items[p][1] for p in picks]}


def build_clip_dataset(sequences, mode: str, input_size=DEFAULT_INPUT_SIZE, points_dir=None,
                       pseudo_dir=None, frame_range=None, augment: Augment | None = None,
                       seed: int = 0, clip_length: int = 30, max_interval: int = 4,
                       include_empty: bool = False, progress: bool = True,
                       cache_frames: bool = True) -> ClipDataset:
    """Training clips of ``sequences`` in label ``mode`` (``points`` or ``box``): the frames of
    :func:`build_frame_dataset` (same arguments; ``points`` mode reads only the points and
    pseudo-box files) grouped by sequence, one clip starting at each candidate frame from
    which ``clip_length`` consecutive candidates remain. ``max_interval`` (>= 1): clip frames
    are ``1..max_interval`` candidates apart. A sequence with fewer than ``clip_length``
    candidates gives no clip (a warning); none at all is an error."""
    from pstrack.errors import warn

    clip_length, max_interval = int(clip_length), int(max_interval)
    if clip_length < 1 or max_interval < 1:
        raise PstrackError(f"clip_length and max_interval must be >= 1, got {clip_length}, {max_interval}")
    frames = build_frame_dataset(sequences, mode, input_size, points_dir, pseudo_dir, frame_range,
                                 augment, seed, include_empty, progress, cache_frames)
    by_seq: dict[str, list[tuple[int, int]]] = {}
    for i, (name, k) in enumerate(frames.items):
        by_seq.setdefault(name, []).append((k, i))
    groups, starts, short = [], [], []
    for name in sorted(by_seq):
        idx = [i for _, i in sorted(by_seq[name])]
        if len(idx) < clip_length:
            short.append(f"{name} ({len(idx)})")
            continue
        starts += [(len(groups), p) for p in range(len(idx) - clip_length + 1)]
        groups.append(idx)
    if short:
        warn(f"sequences with fewer than clip_length={clip_length} training frames give no clips: "
             + ", ".join(short))
    if not starts:
        raise PstrackError(f"no sequence has clip_length={clip_length} training frames")
    return ClipDataset(frames, clip_length, max_interval, groups, starts)


def collate_clips(samples: list[dict]) -> tuple[torch.Tensor, list[list[dict]], list[tuple[str, list[int]]]]:
    """Batch clips: ``(images uint8 (B, T, 3, H, W), targets [B][T], [(seq, frames), ...])``;
    targets as in :func:`collate_frames` (input pixels)."""
    images = torch.stack([s["images"] for s in samples])
    return images, [s["targets"] for s in samples], [(s["seq"], s["frames"]) for s in samples]
