"""Synthetic MOTChallenge sequences with ground truth: DanceTrack's difficulty at toy scale.

Each sequence shows several **similar-looking articulated figures** (head with hair, torso,
sleeved arms, trousered legs, shoes) dancing over a **textured background**. Figures in a
sequence wear the same outfit with small per-figure colour jitter, and most follow the same
choreography in near-sync, so appearance and pose barely tell them apart. Their limbs swing
with a dance phase (legs kick out, arms rise and fall), so the box extent changes
non-rigidly from frame to frame. They move along **non-linear paths** (sums of sinusoids
under a time warp: curves, speed changes, direction reversals), cross one another and leave
and re-enter the frame. Depth order follows the feet: the figure whose feet are lower in the
image is nearer and occludes the others. A slow camera pan, slight sensor noise and JPEG
compression finish each frame.

Layout written by :func:`generate_dataset` (``out`` is the dataset root)::

    out/config.yaml                the resolved SynthConfig
    out/seqmaps/synth.txt          seqmap: ``name`` then one sequence name a line
    out/<prefix>-001/seqinfo.ini   name, imDir=img1, frameRate, seqLength, imWidth, imHeight, imExt=.jpg
    out/<prefix>-001/img1/000001.jpg ...
    out/<prefix>-001/gt/gt.txt     frame,id,x,y,w,h,1,1,visibility

gt rows (sorted by frame, then id; ids 1..K per sequence, stable for the whole sequence):

- ``x, y, w, h``: integer pixels, top-left xywh with 0-based pixel edges: the tightest box
  holding every pixel of the rendered figure, i.e. pixel columns ``x .. x+w-1``. This is
  the **full extent** even when the figure is occluded or partly outside the image (as in
  MOTChallenge), so a box may extend past the image border.
- a row is written only while the box centre lies inside the image
  (``0 <= x + w/2 <= width-1`` and likewise for y), so points synthesised from box centres
  are always valid; a figure that walks out loses its rows until it comes back.
- ``conf = 1``, ``class = 1``; ``visibility`` in [0, 1] is the fraction of the figure's
  pixels that are seen: inside the image and not covered by a nearer figure (0 for a fully
  occluded figure, whose row is still written).

Determinism: everything derives from ``numpy.random.default_rng``/``SeedSequence(seed)``
(one child per sequence), so the same config gives byte-identical ``gt.txt`` and identical
frames (OpenCV's JPEG encoder is deterministic for a fixed quality). A sequence folder gets
its ``seqinfo.ini`` last, so an interrupted run never leaves a folder that reads as a
complete sequence.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pstrack.config import save_config
from pstrack.data.sequence import read_seqmap
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_save, atomic_write_text

SEQMAP_NAME = "synth"
_SHIFT = 4                      # fixed-point bits for sub-pixel drawing with cv2
_ONE = 1 << _SHIFT
_PAN_MARGIN = 6                 # pixels of background beyond each image border (camera pan)

# Part labels drawn into a figure's label patch (0 = not the figure).
_TOP, _BOTTOM, _SKIN, _HAIR, _SHOE = 1, 2, 3, 4, 5
_N_PARTS = 6

# Outfit palettes (RGB): a sequence draws one of each; figures jitter around it.
_TOPS = np.array([[200, 40, 45], [40, 70, 170], [235, 235, 230], [30, 30, 35], [230, 180, 40],
                  [60, 140, 70], [150, 60, 150], [240, 120, 30]], np.float32)
_BOTTOMS = np.array([[25, 25, 30], [40, 50, 100], [220, 220, 215], [90, 70, 50],
                     [120, 120, 125], [150, 30, 40]], np.float32)
_SKINS = np.array([[230, 190, 160], [200, 150, 115], [160, 110, 80], [110, 75, 55]], np.float32)
_HAIRS = np.array([[25, 20, 18], [70, 45, 25], [120, 90, 50], [15, 15, 15]], np.float32)


@dataclass
class SynthConfig:
    """What ``pstrack synth`` generates.

    Attributes:
        num_seqs: number of sequences.
        num_frames: frames per sequence.
        num_objects: figures per sequence (ids 1..num_objects).
        seed: master seed; sequence ``i`` uses the ``i``-th child of ``SeedSequence(seed)``.
        width, height: frame size in pixels.
        fps: frame rate written to seqinfo.ini (motion is defined in seconds).
        min_size, max_size: standing figure height as a fraction of ``height`` (perspective
            makes figures lower in the image up to ~12 % bigger, arms up make boxes taller).
        noise_sigma: std of the per-pixel Gaussian sensor noise, in 8-bit grey levels.
        jpeg_quality: OpenCV JPEG quality (1-100).
        prefix: sequence names are ``<prefix>-001``, ``<prefix>-002``, ...
        camera_pan: amplitude in pixels (at most 6) of a slow camera sway given to about
            60 % of the sequences; 0 (default) keeps every camera still, as in DanceTrack.
        contrast: each rendered pixel's distance from mid-grey (128) is scaled by this
            (1: as drawn; 0.5: a washed-out scene), before the lighting and the sensor noise.
        brightness: then the whole frame is scaled by this gain (1: as drawn; 0.4: a dim
            scene, whose sensor noise of ``noise_sigma`` grey levels weighs more).
    """

    num_seqs: int = 4
    num_frames: int = 120
    num_objects: int = 6
    seed: int = 0
    width: int = 320
    height: int = 256
    fps: float = 25.0
    min_size: float = 0.15
    max_size: float = 0.35
    noise_sigma: float = 3.0
    jpeg_quality: int = 90
    prefix: str = "synth"
    camera_pan: float = 0.0
    contrast: float = 1.0
    brightness: float = 1.0

    def validate(self) -> "SynthConfig":
        """Raise :class:`PstrackError` on a value that cannot make a dataset; return self."""
        checks = [
            (self.num_seqs >= 1, "num_seqs must be >= 1"),
            (self.num_frames >= 1, "num_frames must be >= 1"),
            (self.num_objects >= 1, "num_objects must be >= 1"),
            (self.width >= 32 and self.height >= 32, "width and height must be >= 32 pixels"),
            (self.fps > 0, "fps must be > 0"),
            (0 < self.min_size <= self.max_size <= 1, "need 0 < min_size <= max_size <= 1"),
            (self.noise_sigma >= 0, "noise_sigma must be >= 0"),
            (1 <= self.jpeg_quality <= 100, "jpeg_quality must be in 1..100"),
            (0 <= self.camera_pan <= _PAN_MARGIN, f"camera_pan must be in [0, {_PAN_MARGIN}] pixels"),
            (self.contrast > 0 and self.brightness > 0, "contrast and brightness must be > 0"),
            (bool(self.prefix) and all(c.isalnum() or c in "-_" for c in self.prefix),
             "prefix must be non-empty letters, digits, '-' or '_'"),
        ]
        for ok, msg in checks:
            if not ok:
                raise PstrackError(f"bad synth config: {msg}")
        return self

    def sequence_names(self) -> list[str]:
        return [f"{self.prefix}-{i + 1:03d}" for i in range(self.num_seqs)]


# ----------------------------------------------------------------------------------------
# Figures: appearance, choreography, path
# ----------------------------------------------------------------------------------------
@dataclass
class Choreography:
    """Pose parameters of one dance (angles in radians, lengths as fractions of height)."""

    tempo_hz: float        # leg cycles per second
    leg_amp: float         # how far a leg kicks out
    leg_spread: float      # resting outward angle of the legs
    knee_amp: float        # knee bend at the top of a kick
    arm_base: float        # mean shoulder angle (0 = arm down, pi = arm straight up)
    arm_base_amp: float    # slow raising/lowering of the arms
    arm_period_s: float    # period of that slow raise
    arm_amp: float         # fast arm swing with the beat
    arm_mult: int          # arm swings per leg cycle
    arm_antiphase: bool    # arms swing in opposition (else together)
    elbow: float           # mean elbow bend
    elbow_amp: float       # elbow bend swing
    lean_amp: float        # torso sway about the hip
    bob_amp: float         # vertical bounce (fraction of height)

    @staticmethod
    def sample(rng: np.random.Generator) -> "Choreography":
        return Choreography(
            tempo_hz=float(rng.uniform(0.8, 1.6)), leg_amp=float(rng.uniform(0.2, 0.75)),
            leg_spread=float(rng.uniform(0.04, 0.22)), knee_amp=float(rng.uniform(0.2, 0.9)),
            arm_base=float(rng.uniform(0.4, 1.7)), arm_base_amp=float(rng.uniform(0.3, 1.2)),
            arm_period_s=float(rng.uniform(1.5, 4.0)), arm_amp=float(rng.uniform(0.2, 0.8)),
            arm_mult=int(rng.integers(1, 3)), arm_antiphase=bool(rng.random() < 0.5),
            elbow=float(rng.uniform(0.0, 0.6)), elbow_amp=float(rng.uniform(0.0, 0.8)),
            lean_amp=float(rng.uniform(0.0, 0.2)), bob_amp=float(rng.uniform(0.0, 0.04)))

    def jittered(self, rng: np.random.Generator, rel: float = 0.1) -> "Choreography":
        """The same dance, each continuous parameter scaled by ``1 + N(0, rel)``."""
        vals = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals[f.name] = v if isinstance(v, (bool, int)) else float(v * (1 + rng.normal(0, rel)))
        return Choreography(**vals)


@dataclass
class Figure:
    """One dancer: its look, its dance and its path (pixels and seconds).

    ``x(t) = x0 + sum_j ax[j] sin(2 pi fx[j] tau + px[j])`` and likewise for y, where
    ``tau = t + warp/(2 pi fw) sin(2 pi fw t + pw)`` speeds the figure up and slows it down.
    ``(x, y)`` is the hip centre; ``size`` the standing height in pixels at mid-depth.
    """

    id: int
    size: float
    palette: np.ndarray              # (_N_PARTS, 3) float32 RGB by part label
    dance: Choreography
    phase0: float
    x0: float
    ax: np.ndarray
    fx: np.ndarray
    px: np.ndarray
    y0: float
    ay: np.ndarray
    fy: np.ndarray
    py: np.ndarray
    warp: float
    fw: float
    pw: float
    arm_phase: float = 0.0

    def hip(self, t: float) -> tuple[float, float]:
        """Hip centre at time ``t`` (seconds), in pixels."""
        tau = t + self.warp / (2 * math.pi * self.fw) * math.sin(2 * math.pi * self.fw * t + self.pw)
        x = self.x0 + float(np.sum(self.ax * np.sin(2 * math.pi * self.fx * tau + self.px)))
        y = self.y0 + float(np.sum(self.ay * np.sin(2 * math.pi * self.fy * tau + self.py)))
        return x, y


def _sample_outfit(rng: np.random.Generator) -> np.ndarray:
    pal = np.zeros((_N_PARTS, 3), np.float32)
    pal[_TOP] = _TOPS[rng.integers(len(_TOPS))]
    pal[_BOTTOM] = _BOTTOMS[rng.integers(len(_BOTTOMS))]
    pal[_SKIN] = _SKINS[rng.integers(len(_SKINS))]
    pal[_HAIR] = _HAIRS[rng.integers(len(_HAIRS))]
    pal[_SHOE] = pal[_BOTTOM] * 0.5
    return pal


def _sample_figures(rng: np.random.Generator, cfg: SynthConfig) -> list[Figure]:
    W, H = cfg.width, cfg.height
    outfit = _sample_outfit(rng)
    dance = Choreography.sample(rng)
    sync_phase = float(rng.uniform(0, 2 * math.pi))
    figures = []
    for i in range(cfg.num_objects):
        pal = np.clip(outfit + rng.normal(0, 7, outfit.shape), 0, 255).astype(np.float32)
        if rng.random() < 0.65:       # follows the group's dance, nearly in sync
            own = dance.jittered(rng, 0.08)
            phase0 = sync_phase + float(rng.normal(0, 0.35))
        else:                         # dances its own way
            own = Choreography.sample(rng)
            phase0 = float(rng.uniform(0, 2 * math.pi))
        wanderer = rng.random() < 0.3  # sweeps across the stage, out of frame and back
        if wanderer:
            ax = np.array([rng.uniform(0.4, 0.65) * W, rng.uniform(0.02, 0.08) * W])
            fx = np.array([rng.uniform(0.04, 0.1), rng.uniform(0.2, 0.6)])
        else:
            ax = np.array([rng.uniform(0.08, 0.3) * W, rng.uniform(0.02, 0.1) * W])
            fx = np.array([rng.uniform(0.06, 0.22), rng.uniform(0.2, 0.6)])
        figures.append(Figure(
            id=i + 1, size=float(rng.uniform(cfg.min_size, cfg.max_size) * H), palette=pal,
            dance=own, phase0=phase0,
            x0=float(rng.uniform(0.1, 0.9) * W), ax=ax, fx=fx, px=rng.uniform(0, 2 * math.pi, 2),
            y0=float(rng.uniform(0.42, 0.66) * H),
            ay=np.array([rng.uniform(0.03, 0.1) * H, rng.uniform(0.0, 0.03) * H]),
            fy=np.array([rng.uniform(0.05, 0.25), rng.uniform(0.2, 0.5)]),
            py=rng.uniform(0, 2 * math.pi, 2),
            warp=float(rng.uniform(0.0, 0.65)), fw=float(rng.uniform(0.1, 0.4)),
            pw=float(rng.uniform(0, 2 * math.pi)), arm_phase=float(rng.uniform(0, 2 * math.pi))))
    return figures


# ----------------------------------------------------------------------------------------
# Pose and drawing
# ----------------------------------------------------------------------------------------
def _rot(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s], [-s, c]], np.float64)


def _limb(start: np.ndarray, angle: float, length: float, side: float) -> np.ndarray:
    """End of a limb from ``start`` at ``angle`` from straight down, outward on ``side`` (-1 left)."""
    return start + length * np.array([side * math.sin(angle), math.cos(angle)])


def _pose(fig: Figure, t: float, height: int):
    """Primitives of ``fig`` at time ``t`` (seconds) in image pixels.

    Returns ``(lines, polys, head, foot_y)``: ``lines`` is a list of
    ``(p0, p1, thickness, part)``, ``polys`` a list of ``(points, part)``, ``head`` is
    ``(centre, radius)`` and ``foot_y`` the depth key (image row of the feet).
    """
    d = fig.dance
    hx, hy = fig.hip(t)
    s = fig.size * (0.85 + 0.3 * hy / height)           # perspective: nearer is bigger
    phi = 2 * math.pi * d.tempo_hz * t + fig.phase0
    up_l, up_r = max(0.0, math.sin(phi)), max(0.0, -math.sin(phi))
    lean = d.lean_amp * math.sin(0.5 * phi + fig.arm_phase)
    bob = d.bob_amp * abs(math.sin(phi))
    arm_mid = d.arm_base + d.arm_base_amp * math.sin(2 * math.pi * t / d.arm_period_s + fig.arm_phase)
    beat = d.arm_mult * phi
    arm_l = arm_mid + d.arm_amp * math.sin(beat)
    arm_r = arm_mid + d.arm_amp * math.sin(beat + (math.pi if d.arm_antiphase else 0.0))
    elbow_l = d.elbow + d.elbow_amp * (0.5 + 0.5 * math.sin(beat + 1.0))
    elbow_r = d.elbow + d.elbow_amp * (0.5 + 0.5 * math.sin(beat + 1.0 + (math.pi if d.arm_antiphase else 0.0)))
    arm_l, arm_r = (min(max(a, 0.05), 3.0) for a in (arm_l, arm_r))

    lines, polys = [], []
    # Legs (body frame: hip centre at the origin, y down, unit = figure height).
    for side, up in ((-1.0, up_l), (1.0, up_r)):
        hipj = np.array([side * 0.05, 0.0])
        thigh = d.leg_spread + d.leg_amp * up
        knee = _limb(hipj, thigh, 0.24, side)
        ankle = _limb(knee, thigh - d.knee_amp * up, 0.24, side)
        toe = ankle + np.array([side * 0.06, 0.0])
        lines += [(hipj, knee, 0.075, _BOTTOM), (knee, ankle, 0.07, _BOTTOM), (ankle, toe, 0.05, _SHOE)]
    # Upper body sways about the hip.
    torso = _rot(np.array([[-0.1, -0.33], [0.1, -0.33], [0.08, 0.03], [-0.08, 0.03]]), lean)
    polys.append((torso, _TOP))
    neck = _rot(np.array([[0.0, -0.34]]), lean)[0]
    head_c = neck + _rot(np.array([[0.0, -0.085]]), 1.5 * lean)[0]
    for side, arm, elbow in ((-1.0, arm_l, elbow_l), (1.0, arm_r, elbow_r)):
        shoulder = _rot(np.array([[side * 0.095, -0.3]]), lean)[0]
        a = arm + side * lean                           # arm angles follow the torso
        el = _limb(shoulder, a, 0.16, side)
        wrist = _limb(el, min(a + elbow, 3.1), 0.15, side)
        lines += [(shoulder, el, 0.058, _TOP), (el, wrist, 0.048, _SKIN)]
    lines += [(neck, head_c, 0.04, _SKIN)]

    origin = np.array([hx, hy - bob * s])
    lines = [(origin + p0 * s, origin + p1 * s, max(2.0, th * s), part) for p0, p1, th, part in lines]
    polys = [(origin + p * s, part) for p, part in polys]
    head = (origin + head_c * s, max(2.0, 0.075 * s))
    foot_y = hy + 0.48 * s
    return lines, polys, head, foot_y


def _draw_label_patch(lines, polys, head):
    """Rasterise a figure into a uint8 label patch (0 = background, else a part label).

    Returns ``(labels, x0, y0)`` with the patch's top-left corner in image pixels.
    """
    pts = [p for p0, p1, _, _ in lines for p in (p0, p1)] + [p for poly, _ in polys for p in poly]
    pts = np.array(pts + [head[0]])
    pad = max([th for _, _, th, _ in lines] + [head[1]]) + 3
    x0 = int(math.floor(pts[:, 0].min() - pad))
    y0 = int(math.floor(pts[:, 1].min() - pad))
    x1 = int(math.ceil(pts[:, 0].max() + pad))
    y1 = int(math.ceil(pts[:, 1].max() + pad))
    lab = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    off = np.array([x0, y0], np.float64)

    def fx(p):
        q = np.round((np.asarray(p) - off) * _ONE).astype(np.int32)
        return tuple(int(v) for v in q) if q.ndim == 1 else q

    # Back to front within the figure: legs, torso, arms, neck, head.
    order = [ln for ln in lines if ln[3] in (_BOTTOM, _SHOE)]
    for p0, p1, th, part in order:
        cv2.line(lab, fx(p0), fx(p1), part, int(round(th)), cv2.LINE_8, _SHIFT)
    for poly, part in polys:
        cv2.fillConvexPoly(lab, fx(poly), part, cv2.LINE_8, _SHIFT)
    for p0, p1, th, part in lines:
        if part not in (_BOTTOM, _SHOE):
            cv2.line(lab, fx(p0), fx(p1), part, int(round(th)), cv2.LINE_8, _SHIFT)
    centre, r = head
    cv2.circle(lab, fx(centre), int(round(r * _ONE)), _SKIN, -1, cv2.LINE_8, _SHIFT)
    hair_c = fx(centre - np.array([0.0, 0.15 * r]))
    cv2.ellipse(lab, hair_c, (int(round(r * _ONE)), int(round(0.85 * r * _ONE))), 0, 180, 360,
                _HAIR, -1, cv2.LINE_8, _SHIFT)
    return lab, x0, y0


# ----------------------------------------------------------------------------------------
# Background
# ----------------------------------------------------------------------------------------
def _noise_field(rng: np.random.Generator, width: int, height: int, cells: int,
                 chroma: float = 0.35) -> np.ndarray:
    """Smooth colour noise ``(height, width, 3)`` with about ``cells`` bumps across the
    width: a grey component of unit std plus colour components of std ``chroma``."""
    gw = max(2, cells)
    gh = max(2, int(round(cells * height / width)))
    grid = rng.normal(0.0, 1.0, (gh, gw, 1)) + chroma * rng.normal(0.0, 1.0, (gh, gw, 3))
    return cv2.resize(grid.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)


def make_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A deterministic textured stage: wall with panels and posters above a floor of boards
    in perspective, multi-scale colour noise and a vignette. Returns float32 RGB
    ``(height, width, 3)`` in [0, 255]."""
    W, H = width, height
    horizon = int(H * rng.uniform(0.22, 0.38))
    img = np.empty((H, W, 3), np.float32)
    img[:horizon] = rng.uniform(60, 170, 3)
    img[horizon:] = rng.uniform(70, 180, 3)
    # Wall panels and posters.
    x = 0.0
    while x < W:
        x += rng.uniform(0.06, 0.2) * W
        shade = float(rng.uniform(-35, 35))
        cv2.line(img, (int(x), 0), (int(x), horizon), (img[0, 0] + shade).tolist(), int(rng.integers(1, 4)))
    for _ in range(int(rng.integers(2, 5))):
        cx, cy = rng.uniform(0, W), rng.uniform(0, horizon)
        w, h = rng.uniform(0.05, 0.18) * W, rng.uniform(0.3, 0.8) * horizon
        col = rng.uniform(30, 230, 3).tolist()
        cv2.rectangle(img, (int(cx - w / 2), int(cy - h / 2)), (int(cx + w / 2), int(cy + h / 2)), col, -1)
    # Floor boards converging to a vanishing point above the image, and cross seams.
    vx = rng.uniform(0.3, 0.7) * W
    vy = horizon - rng.uniform(0.5, 1.5) * H
    n_boards = int(rng.integers(6, 14))
    for j in range(n_boards + 1):
        xb = -0.5 * W + 2.0 * W * j / n_boards
        top = (vx + (xb - vx) * (horizon - vy) / (H - vy), horizon)
        shade = float(rng.uniform(-40, 20))
        cv2.line(img, (int(top[0]), int(top[1])), (int(xb), H), (img[-1, 0] + shade).tolist(), 1)
    for _ in range(int(rng.integers(3, 8))):
        yy = int(rng.uniform(horizon, H))
        cv2.line(img, (0, yy), (W, yy), (img[-1, 0] + float(rng.uniform(-30, 10))).tolist(), 1)
    cv2.line(img, (0, horizon), (W, horizon), rng.uniform(20, 90, 3).tolist(), 2)
    # Multi-scale colour noise (low frequency dominates) and a spotlight-like vignette.
    for cells, amp in ((3, 25.0), (10, 10.0), (max(4, W // 6), 5.0)):
        img += amp * _noise_field(rng, W, H, cells)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    lx, ly = rng.uniform(0.2, 0.8) * W, rng.uniform(0.2, 0.8) * H
    r2 = ((xx - lx) / W) ** 2 + ((yy - ly) / H) ** 2
    img *= (0.75 + 0.35 * np.exp(-r2 / 0.25))[..., None]
    return np.clip(img, 0, 255)


# ----------------------------------------------------------------------------------------
# Scenes and frames
# ----------------------------------------------------------------------------------------
@dataclass
class SynthFrame:
    """One rendered frame and its exact ground truth.

    Attributes:
        k: 1-based frame number.
        image: RGB uint8 ``(height, width, 3)``, the frame as encoded (with illumination
            flicker and sensor noise when rendered with ``sensor=True``; JPEG loss is
            applied only when written).
        ids: ``(N,)`` int track ids of all figures, also those outside the image.
        xywh: ``(N, 4)`` float32 full-extent boxes, top-left xywh pixels (may cross the border).
        visibility: ``(N,)`` float32, fraction of each figure's pixels that are seen.
        in_image: ``(N,)`` bool, the box centre lies inside the image (the row is written).
        depth_rank: ``(N,)`` int, 0 = drawn first (farthest).
        owner: ``(height, width)`` int16, index into ``ids`` of the figure seen at each
            pixel, -1 for background.
    """

    k: int
    image: np.ndarray
    ids: np.ndarray
    xywh: np.ndarray
    visibility: np.ndarray
    in_image: np.ndarray
    depth_rank: np.ndarray
    owner: np.ndarray
    _patches: list = field(default_factory=list, repr=False)

    def mask(self, i: int) -> np.ndarray:
        """``(height, width)`` bool: every pixel of figure ``i`` (an index into ``ids``)
        inside the image, occluded or not."""
        H, W = self.owner.shape
        out = np.zeros((H, W), bool)
        lab, x0, y0 = self._patches[i]
        ph, pw = lab.shape
        ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x0 + pw, W), min(y0 + ph, H)
        if ix0 < ix1 and iy0 < iy1:
            out[iy0:iy1, ix0:ix1] = lab[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] > 0
        return out

    def visible_mask(self, i: int) -> np.ndarray:
        """``(height, width)`` bool: the pixels where figure ``i`` is seen."""
        return self.owner == i


class SyntheticScene:
    """One synthetic sequence: its figures, background and camera, rendered on demand.

    ``render(k)`` is a pure function of the config, the sequence's seed and ``k``, so
    frames may be rendered in any order.
    """

    def __init__(self, cfg: SynthConfig, name: str, seed: np.random.SeedSequence):
        self.cfg = cfg
        self.name = name
        rng = np.random.default_rng(seed)
        self.figures = _sample_figures(rng, cfg)
        m = _PAN_MARGIN
        self.background = make_background(rng, cfg.width + 2 * m, cfg.height + 2 * m)
        sway = rng.uniform(0, m, 2) * (rng.random() < 0.6)            # some cameras stay still
        self._pan = sway * (cfg.camera_pan / m)
        self._pan_f = rng.uniform(0.05, 0.2, 2)
        self._pan_p = rng.uniform(0, 2 * math.pi, 2)
        self._flicker = (float(rng.uniform(0, 0.03)), float(rng.uniform(0.2, 1.0)))
        self._noise_key = int(rng.integers(2 ** 62))

    @property
    def num_frames(self) -> int:
        return self.cfg.num_frames

    def render(self, k: int, sensor: bool = True) -> SynthFrame:
        """Render frame ``k`` (1-based); see :class:`SynthFrame` for what comes back.

        With ``sensor=False`` the frame has no flicker and no noise: every seen figure
        pixel has exactly its part's palette colour (at ``contrast`` and ``brightness`` 1)."""
        cfg = self.cfg
        W, H, m = cfg.width, cfg.height, _PAN_MARGIN
        t = (k - 1) / cfg.fps
        off = np.round(m + self._pan * np.sin(2 * math.pi * self._pan_f * t + self._pan_p)).astype(int)
        img = self.background[off[1]:off[1] + H, off[0]:off[0] + W].copy()

        poses = [_pose(f, t, H) for f in self.figures]
        n = len(poses)
        order = sorted(range(n), key=lambda i: (poses[i][3], i))
        owner = np.full((H, W), -1, np.int16)
        patches: list = [None] * n
        xywh = np.zeros((n, 4), np.float32)
        total = np.zeros(n, np.int64)
        for i in order:
            lines, polys, head, _ = poses[i]
            lab, x0, y0 = _draw_label_patch(lines, polys, head)
            patches[i] = (lab, x0, y0)
            rows, cols = np.nonzero(lab)
            total[i] = len(rows)
            xywh[i] = (x0 + cols.min(), y0 + rows.min(), cols.max() - cols.min() + 1,
                       rows.max() - rows.min() + 1)
            ph, pw = lab.shape
            ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x0 + pw, W), min(y0 + ph, H)
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            sub = lab[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0]
            on = sub > 0
            region = img[iy0:iy1, ix0:ix1]
            region[on] = self.figures[i].palette[sub[on]]
            owner[iy0:iy1, ix0:ix1][on] = i
        seen = np.bincount(owner[owner >= 0].ravel(), minlength=n)[:n]
        visibility = (seen / np.maximum(total, 1)).astype(np.float32)
        centre = xywh[:, :2] + xywh[:, 2:] / 2
        in_image = ((centre[:, 0] >= 0) & (centre[:, 0] <= W - 1)
                    & (centre[:, 1] >= 0) & (centre[:, 1] <= H - 1))
        rank = np.empty(n, np.int64)
        rank[order] = np.arange(n)

        if cfg.contrast != 1.0:
            img = (img - 128.0) * cfg.contrast + 128.0
        if cfg.brightness != 1.0:
            img *= cfg.brightness
        if sensor:
            amp, freq = self._flicker
            img *= 1.0 + amp * math.sin(2 * math.pi * freq * t)
        if sensor and cfg.noise_sigma > 0:
            grain = np.random.default_rng([self._noise_key, k]).standard_normal(img.shape, np.float32)
            grain *= cfg.noise_sigma
            img += grain
        image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        ids = np.array([f.id for f in self.figures], np.int64)
        return SynthFrame(k, image, ids, xywh, visibility, in_image, rank, owner, patches)

    def frames(self, sensor: bool = True):
        """Yield :class:`SynthFrame` for frames 1..num_frames."""
        for k in range(1, self.cfg.num_frames + 1):
            yield self.render(k, sensor)


def make_scenes(cfg: SynthConfig) -> list[SyntheticScene]:
    """The sequences of ``cfg``: scene ``i`` is seeded by child ``i`` of ``SeedSequence(cfg.seed)``."""
    cfg.validate()
    children = np.random.SeedSequence(cfg.seed).spawn(cfg.num_seqs)
    return [SyntheticScene(cfg, name, ss) for name, ss in zip(cfg.sequence_names(), children)]


# ----------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------
def format_gt_rows(frame: SynthFrame) -> str:
    """MOT gt rows of one frame, ``frame,id,x,y,w,h,1,1,visibility`` (integer xywh pixels),
    for the figures whose box centre is inside the image, by id."""
    out = []
    for i in np.argsort(frame.ids, kind="stable"):
        if not frame.in_image[i]:
            continue
        x, y, w, h = (int(v) for v in frame.xywh[i])
        out.append(f"{frame.k},{int(frame.ids[i])},{x},{y},{w},{h},1,1,{float(frame.visibility[i]):.4f}\n")
    return "".join(out)


def _seqinfo_text(cfg: SynthConfig, name: str) -> str:
    fps = int(cfg.fps) if float(cfg.fps).is_integer() else cfg.fps
    return ("[Sequence]\n"
            f"name={name}\nimDir=img1\nframeRate={fps}\nseqLength={cfg.num_frames}\n"
            f"imWidth={cfg.width}\nimHeight={cfg.height}\nimExt=.jpg\n")


def write_sequence(scene: SyntheticScene, seq_dir: str | Path) -> Path:
    """Render ``scene`` into the MOTChallenge folder ``seq_dir`` (img1/, gt/gt.txt,
    seqinfo.ini written last). Old frames beyond ``num_frames`` are removed. Returns ``seq_dir``."""
    seq_dir = Path(seq_dir)
    cfg = scene.cfg
    img_dir = seq_dir / "img1"
    img_dir.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)]
    gt = []
    for fr in scene.frames():
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(fr.image, cv2.COLOR_RGB2BGR), params)
        if not ok:
            raise PstrackError("JPEG encoding failed", img_dir, frame=fr.k)
        data = buf.tobytes()
        atomic_save(img_dir / f"{fr.k:06d}.jpg", lambda tmp, data=data: Path(tmp).write_bytes(data))
        gt.append(format_gt_rows(fr))
    for old in img_dir.glob("*.jpg"):
        if old.stem.isdigit() and int(old.stem) > cfg.num_frames:
            old.unlink()
    atomic_write_text(seq_dir / "gt" / "gt.txt", "".join(gt))
    atomic_write_text(seq_dir / "seqinfo.ini", _seqinfo_text(cfg, scene.name))
    return seq_dir


def _clear_previous(out: Path) -> None:
    """Remove what an earlier ``pstrack synth`` wrote to ``out`` (the sequences its seqmap
    lists, the seqmap and config.yaml); anything else is left alone."""
    seqmap = out / "seqmaps" / f"{SEQMAP_NAME}.txt"
    if seqmap.is_file():
        for name in read_seqmap(seqmap):
            d = out / name
            if Path(name).name == name and name not in ("", ".", "..") and (d / "seqinfo.ini").is_file():
                shutil.rmtree(d)
        seqmap.unlink()
    (out / "config.yaml").unlink(missing_ok=True)


def write_dataset(cfg: SynthConfig, out: str | Path, overwrite: bool = False) -> list[Path]:
    """Write every sequence of ``cfg`` under the dataset root ``out`` (see the module
    docstring for the layout). ``out`` must be empty or absent unless ``overwrite``, which
    first removes what an earlier synth run wrote there. Returns the sequence folders."""
    cfg.validate()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PstrackError("output path exists and is not a folder", out)
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise PstrackError("output folder is not empty (pass --overwrite to replace an earlier "
                               "synthetic dataset there)", out)
        _clear_previous(out)
    out.mkdir(parents=True, exist_ok=True)
    dirs = [write_sequence(scene, out / scene.name) for scene in make_scenes(cfg)]
    atomic_write_text(out / "seqmaps" / f"{SEQMAP_NAME}.txt",
                      "name\n" + "".join(f"{d.name}\n" for d in dirs))
    save_config(cfg, out / "config.yaml")
    return dirs


def generate_dataset(out: str | Path, overwrite: bool = False, **fields) -> list[Path]:
    """Write a synthetic dataset under ``out`` and return its sequence folders.

    ``fields`` are :class:`SynthConfig` fields (``num_seqs=4, num_frames=120,
    num_objects=6, seed=0, width=320, height=256, fps=25.0, min_size, max_size,
    noise_sigma, jpeg_quality, prefix, camera_pan, contrast, brightness``); unset ones keep their defaults. Sizes are pixels.
    """
    names = {f.name for f in dataclasses.fields(SynthConfig)}
    unknown = sorted(set(fields) - names)
    if unknown:
        raise PstrackError(f"unknown synth settings: {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    return write_dataset(SynthConfig(**fields), out, overwrite=overwrite)
