"""A person-size template: which window height, centred on a click, frames the person.

GrabCut's masks say little about a person's full (amodal) height where people are small,
crowded and partly hidden (MOT17-mini at 1920x1080: the log mask height correlates 0.0-0.4
with the true height, and a mask prompted with the right box shrinks to its seed). A click
is the centre of the person's box, so what is missing is one number per click, the
height. This module learns it from pseudo boxes of *other* footage (never from gt): a
linear classifier on HOG features of the window centred on a click, trained to tell the
window that frames a labelled person (height ``margin`` times the box height) from the same
click's windows ``neg_scales`` times too small or too large. At a new click the window
height with the best score over a geometric grid is the estimate.

Everything is pixels: centres ``(x, y)``, heights in rows, windows of aspect
``PATCH_W / PATCH_H`` (0.5) resampled to ``PATCH_H x PATCH_W`` (128 x 64) grey patches.
Features: 9 unsigned orientation bins per 8x8 cell, 2x2-cell blocks, L2-Hys normalised
(Dalal and Triggs' layout, 3780 values). The fit is an L2-regularised logistic regression
(scipy's L-BFGS), positives weighted by their pseudo-box score.

:func:`fit_size_template` fits one from ``(image, centres, heights, weights)`` samples,
:func:`estimate_heights` applies it; :meth:`SizeTemplate.save` / :func:`load_size_template`
keep it in an ``.npz`` file.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pstrack.fsutil import atomic_save

PATCH_H, PATCH_W = 128, 64
NEG_SCALES = (0.5, 0.63, 0.8, 1.25, 1.6, 2.0)


@dataclass
class SizeTemplate:
    """A fitted template.

    Attributes:
        weights: ``(3780,)`` float32 linear weights on :func:`hog_features`.
        bias: the classifier's bias.
        margin: window height / box height of the positives.
        aspect: median width / height of the training boxes (a box's width is
            ``aspect * height`` where its width is not measured).
        n_positives: positives it was fitted on.
    """

    weights: np.ndarray
    bias: float
    margin: float = 1.25
    aspect: float = 0.4
    n_positives: int = 0

    def save(self, path: str | Path) -> Path:
        """Write the template to ``path`` (``.npz``) atomically (an interrupted save leaves
        the old file or none, never a part); returns the path."""
        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, weights=self.weights.astype(np.float32), bias=np.float64(self.bias),
                         margin=np.float64(self.margin), aspect=np.float64(self.aspect),
                         n_positives=np.int64(self.n_positives))

        return atomic_save(path, write)


def load_size_template(path: str | Path) -> SizeTemplate:
    """A template written by :meth:`SizeTemplate.save`; ``ValueError`` naming the file
    when it is not one."""
    try:
        with np.load(Path(path)) as z:
            t = SizeTemplate(np.asarray(z["weights"], np.float32), float(z["bias"]), float(z["margin"]),
                             float(z["aspect"]), int(z["n_positives"]))
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a size template ({e})") from None
    if t.weights.shape != (feature_size(),):
        raise ValueError(f"{path}: not a size template (weights of shape {t.weights.shape})")
    return t


def feature_size() -> int:
    """Length of :func:`hog_features` (3780)."""
    return (PATCH_H // 8 - 1) * (PATCH_W // 8 - 1) * 36


def hog_features(patch: np.ndarray) -> np.ndarray:
    """HOG of a ``(PATCH_H, PATCH_W)`` grey patch: 9 unsigned orientation bins per 8x8
    cell (gradient magnitude, hard binning), 2x2-cell blocks, L2-Hys (clip 0.2)."""
    p = np.asarray(patch, np.float32)
    gx = cv2.Sobel(p, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(p, cv2.CV_32F, 0, 1, ksize=1)
    mag = np.sqrt(gx * gx + gy * gy)
    b = np.minimum(((np.arctan2(gy, gx) % np.pi) / np.pi * 9).astype(np.int64), 8)
    ch, cw = PATCH_H // 8, PATCH_W // 8
    cell = (np.arange(PATCH_H)[:, None] // 8) * cw + (np.arange(PATCH_W)[None, :] // 8)
    hist = np.bincount((cell * 9 + b).ravel(), weights=mag.ravel(), minlength=ch * cw * 9)
    h = hist.reshape(ch, cw, 9).astype(np.float32)
    blocks = np.concatenate([h[:-1, :-1], h[1:, :-1], h[:-1, 1:], h[1:, 1:]], axis=2)
    blocks /= np.sqrt((blocks ** 2).sum(2, keepdims=True) + 1e-3)
    np.minimum(blocks, 0.2, out=blocks)
    blocks /= np.sqrt((blocks ** 2).sum(2, keepdims=True) + 1e-3)
    return blocks.ravel()


class _Padded:
    """A grey frame with a reflected border of its own size, for windows past the edge."""

    def __init__(self, image: np.ndarray):
        gray = image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        self.h, self.w = gray.shape
        self.img = cv2.copyMakeBorder(gray, self.h, self.h, self.w, self.w, cv2.BORDER_REFLECT)

    def window(self, cx: float, cy: float, height: float) -> np.ndarray:
        """The ``(PATCH_H, PATCH_W)`` patch of the window of ``height`` rows (aspect 0.5)
        centred at ``(cx, cy)`` (frame pixels)."""
        width = height * PATCH_W / PATCH_H
        sx, sy = PATCH_W / width, PATCH_H / height
        x0, y0 = cx - width / 2 + self.w, cy - height / 2 + self.h
        m = np.array([[sx, 0, -x0 * sx], [0, sy, -y0 * sy]], np.float32)
        return cv2.warpAffine(self.img, m, (PATCH_W, PATCH_H),
                              flags=cv2.INTER_AREA if height > PATCH_H else cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT)


def fit_size_template(samples: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                      margin: float = 1.25, neg_scales=NEG_SCALES, l2: float = 1e-3,
                      aspects: np.ndarray | None = None, mining_rounds: int = 1,
                      mined_per_box: int = 2, flip: bool = True) -> SizeTemplate:
    """Fit a template from labelled clicks.

    Args:
        samples: ``(image, centres, heights, weights)`` per frame: an RGB (or grey) frame,
            ``(N, 2)`` box centres (pixels), ``(N,)`` box heights (pixels) and ``(N,)``
            weights in [0, 1] (e.g. ``S_joint``; 0 drops the box).
        margin: window height / box height of a positive.
        neg_scales: each positive's click with the window ``s`` times the positive's gives
            one negative per ``s``.
        l2: weight of the L2 penalty (per feature, on the mean loss).
        aspects: ``(M,)`` width / height of the boxes (their median is the template's
            ``aspect``; ``None``: 0.4).
        mining_rounds: rounds of hard-negative mining: the fitted template searches each
            positive's click over :func:`height_grid`; the ``mined_per_box`` best-scoring
            heights more than 25 % off the box's height that outscore the true one become
            negatives, and the template is fitted again.
        flip: add each positive's mirror image as a positive too.

    Returns:
        the fitted :class:`SizeTemplate`. ``ValueError`` without positives.
    """
    samples = list(samples)
    feats, labels, weights, boxes = [], [], [], []
    for n, (image, centres, heights, w) in enumerate(samples):
        frame = _Padded(np.asarray(image))
        for (cx, cy), h, wt in zip(np.asarray(centres, float).reshape(-1, 2), np.ravel(heights), np.ravel(w)):
            if not (wt > 0 and h >= 4):
                continue
            pos = frame.window(cx, cy, margin * h)
            for p in ((pos, pos[:, ::-1]) if flip else (pos,)):     # a mirrored person is one too
                feats.append(hog_features(np.ascontiguousarray(p)))
                labels.append(1.0)
                weights.append(float(wt))
            boxes.append((n, cx, cy, h, float(wt)))
            for s in neg_scales:
                feats.append(hog_features(frame.window(cx, cy, margin * h * s)))
                labels.append(0.0)
                weights.append(float(wt) / len(neg_scales))
    if not any(labels):
        raise ValueError("fit_size_template needs at least one box with weight > 0")
    aspect = float(np.median(aspects)) if aspects is not None and len(aspects) else 0.4
    template = _fit_logistic(feats, labels, weights, l2, margin, aspect)
    for _ in range(mining_rounds):
        added, frame, at = 0, None, -1
        for n, cx, cy, h, wt in boxes:
            if n != at:                 # one padded frame in memory at a time
                frame, at = _Padded(np.asarray(samples[n][0])), n
            grid = height_grid(frame.h)
            f = np.stack([hog_features(frame.window(cx, cy, margin * g)) for g in np.append(grid, h)])
            s = f @ template.weights + template.bias
            off = np.abs(np.log(grid / h)) > np.log(1.25)
            bad = [j for j in np.argsort(-s[:-1]) if off[j] and s[j] > s[-1]][:mined_per_box]
            for j in bad:
                feats.append(f[j])
                labels.append(0.0)
                weights.append(wt / max(len(bad), 1))
                added += 1
        if not added:
            break
        template = _fit_logistic(feats, labels, weights, l2, margin, aspect)
    return template


def _fit_logistic(feats, labels, weights, l2, margin, aspect) -> SizeTemplate:
    from scipy.optimize import minimize

    x = np.asarray(feats, np.float64)
    y = np.asarray(labels)
    sw = np.asarray(weights, np.float64)
    sw = sw / sw.sum()
    d = x.shape[1]

    def loss(theta):
        z = x @ theta[:d] + theta[d]
        # logistic loss, stable: log(1 + exp(-z)) for y = 1, log(1 + exp(z)) for y = 0
        s = np.where(y > 0, -z, z)
        val = np.sum(sw * np.logaddexp(0.0, s)) + l2 * theta[:d] @ theta[:d]
        g = sw * np.where(y > 0, -1.0, 1.0) / (1.0 + np.exp(-s))
        grad = np.concatenate([x.T @ g + 2 * l2 * theta[:d], [g.sum()]])
        return val, grad

    res = minimize(loss, np.zeros(d + 1), jac=True, method="L-BFGS-B", options={"maxiter": 300})
    return SizeTemplate(res.x[:d].astype(np.float32), float(res.x[d]), float(margin), aspect,
                        int(y.sum()))


def height_grid(image_height: int, min_height: float = 16.0, max_fraction: float = 0.9,
                step: float = 1.1) -> np.ndarray:
    """Box heights (pixels) tried per click: geometric from ``min_height`` to
    ``max_fraction`` of the image height, ratio ``step``."""
    top = max(min_height * step, max_fraction * image_height)
    n = int(np.ceil(np.log(top / min_height) / np.log(step))) + 1
    return min_height * step ** np.arange(n)


def scale_scores(template: SizeTemplate, image: np.ndarray, centres: np.ndarray,
                 heights: np.ndarray) -> np.ndarray:
    """``(N, S)`` template scores of the windows centred at ``centres`` (``(N, 2)``
    pixels) framing boxes of each of ``heights`` (``(S,)`` pixels)."""
    frame = _Padded(np.asarray(image))
    c = np.asarray(centres, float).reshape(-1, 2)
    out = np.zeros((len(c), len(heights)), np.float32)
    for i, (cx, cy) in enumerate(c):
        f = np.stack([hog_features(frame.window(cx, cy, template.margin * h)) for h in heights])
        out[i] = f @ template.weights + template.bias
    return out


def estimate_heights(template: SizeTemplate, image: np.ndarray, centres: np.ndarray,
                     grid: np.ndarray | None = None) -> np.ndarray:
    """Box height (pixels) of the person at each click (``(N, 2)`` centres, pixels): the
    grid height with the best template score, refined by a parabola through the best score
    and its two neighbours (in log height). ``grid``: :func:`height_grid` of the image."""
    grid = height_grid(np.asarray(image).shape[0]) if grid is None else np.asarray(grid, float)
    s = scale_scores(template, image, centres, grid)
    if s.shape[0] == 0:
        return np.zeros(0)
    best = np.argmax(s, axis=1)
    lg = np.log(grid)
    out = lg[best].copy()
    inner = (best > 0) & (best < len(grid) - 1)
    for i in np.flatnonzero(inner):
        a, b, c = s[i, best[i] - 1], s[i, best[i]], s[i, best[i] + 1]
        den = a - 2 * b + c
        if den < 0:
            out[i] += 0.5 * (a - c) / den * (lg[1] - lg[0])
    return np.exp(out)


def pseudo_samples(pairs, max_frames: int = 160) -> tuple[list, np.ndarray]:
    """Training samples for :func:`fit_size_template` from pseudo boxes.

    Args:
        pairs: ``(frame, table)`` per sequence: ``frame(k)`` -> RGB image of 1-based frame
            ``k``, ``table`` a :class:`~pstrack.labels.pseudo_boxes.PseudoTable` (xywh
            pixels, ``score`` = ``S_joint``).
        max_frames: at most this many frames, spread evenly over all the sequences' labelled
            frames (only those are read).

    Returns:
        ``(samples, aspects)``: ``(grey image, centres, heights, weights)`` per picked frame
        (boxes with ``score > 0``, weighted by it) and the width / height of those boxes.
    """
    frames = [(frame, table, int(k)) for frame, table in pairs for k in np.unique(table.frame)]
    if not frames:
        return [], np.zeros(0)
    pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int))
    samples, aspects = [], []
    for i in pick:
        frame, table, k = frames[i]
        m = (table.frame == k) & (table.score > 0)
        if not m.any():
            continue
        b = table.xyxy[m]
        gray = cv2.cvtColor(np.ascontiguousarray(frame(k)), cv2.COLOR_RGB2GRAY)     # a third of the memory
        samples.append((gray, (b[:, :2] + b[:, 2:]) / 2, b[:, 3] - b[:, 1], table.score[m]))
        aspects.extend(((b[:, 2] - b[:, 0]) / np.maximum(b[:, 3] - b[:, 1], 1e-6)).tolist())
    return samples, np.asarray(aspects)
