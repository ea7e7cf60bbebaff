"""Scene prior of box height against image row, fitted from one sequence's own labels.

For a camera looking down on people standing on a flat floor, a person's box height grows
roughly linearly with the image row of the person (nearer people are lower in the image and
larger): with the foot row ``y_f = y_c + h / 2`` and ``h = k (y_f - y_horizon)``, the
height is linear in the box centre's row ``y_c`` too, ``h = a + b * y_c``. All people of
a sequence share that line, so it is a size prior pooled across tracks, beside each
track's own (running-median) size.

**Where the heights come from.** A click carries no extent, so the heights fitted here are
not the clicks': they are the heights of TFP's *first-pass* mask boxes (the segmenter
prompted with the point and its negatives, no prior), pooled across all tracks of the
sequence, at the rows of the clicks (the box centres of the paper's protocol). No
ground-truth box is read. A first-pass mask clipped by an occluder or merged with a
neighbour is an outlier of this fit; the fit is robust (Huber-weighted least squares on
relative residuals) and weighs every track equally whatever its length.

**When it is used.** :func:`fit_scene_prior` says whether the relation holds
(:attr:`ScenePrior.holds`): enough tracks, a positive slope, a fit that explains at least
``min_explained`` of the spread of the log heights, and no drift of the residuals over
time larger than the per-object spread (a panning or tilting camera moves the line).
TFP applies it only then (``scene_prior="auto"``).

Units: rows and heights in pixels; spreads (``sigma``, ``drift``) in natural-log units
(0.1 is about 10 %).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class ScenePrior:
    """A fitted line ``h = intercept + slope * row`` (pixels) and how well it holds.

    Attributes:
        slope, intercept: the line (pixels of height per pixel of row; pixels).
        sigma: robust spread (1.4826 MAD) of ``log(h / fit)`` over the boxes.
        total_sigma: the same spread of ``log h`` about its median (no line).
        explained: ``1 - (sigma / total_sigma)^2`` (0 when the line tells nothing).
        drift: robust spread over frames of the per-frame median log residual (a moving
            camera shifts the line from frame to frame).
        n_boxes, n_tracks: boxes and tracks the fit used.
        holds: whether the relation holds (see the module docstring).
        reason: why not, when it does not hold.
    """

    slope: float = float("nan")
    intercept: float = float("nan")
    sigma: float = float("nan")
    total_sigma: float = float("nan")
    explained: float = 0.0
    drift: float = float("nan")
    n_boxes: int = 0
    n_tracks: int = 0
    holds: bool = False
    reason: str = ""

    def height(self, row) -> np.ndarray:
        """Prior height (pixels) at image rows ``row`` (pixels); at least 1 pixel."""
        return np.maximum(self.intercept + self.slope * np.asarray(row, np.float64), 1.0)

    def to_dict(self) -> dict:
        """Plain floats / ints / str for a report or a YAML summary."""
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _huber_weights(r: np.ndarray, scale: float, k: float = 1.345) -> np.ndarray:
    a = np.abs(r) / max(scale, 1e-9)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _mad(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if len(x) else float("nan")


def fit_scene_prior(rows, heights, tracks, frames=None, min_tracks: int = 5,
                    min_explained: float = 0.3, iterations: int = 20) -> ScenePrior:
    """Fit ``h = a + b * row`` robustly to boxes pooled across tracks.

    Args:
        rows: ``(N,)`` image row (pixels) of each box's point (the click).
        heights: ``(N,)`` box heights (pixels); non-finite or <= 0 entries are ignored.
        tracks: ``(N,)`` track id of each box (every track weighs the same in the fit).
        frames: ``(N,)`` frame of each box, for the drift check (``None``: no check).
        min_tracks: fewer tracks than this: the relation is not trusted.
        min_explained: least ``explained`` for :attr:`ScenePrior.holds`.
        iterations: reweighting rounds.

    Returns:
        a :class:`ScenePrior` (``holds`` False, with a ``reason``, when the data do not
        support the line).
    """
    y = np.asarray(rows, np.float64).ravel()
    h = np.asarray(heights, np.float64).ravel()
    t = np.asarray(tracks).ravel()
    f = None if frames is None else np.asarray(frames).ravel()
    ok = np.isfinite(y) & np.isfinite(h) & (h > 0)
    y, h, t = y[ok], h[ok], t[ok]
    f = None if f is None else f[ok]
    ids, inv, counts = np.unique(t, return_inverse=True, return_counts=True)
    out = ScenePrior(n_boxes=len(h), n_tracks=len(ids))
    if len(ids) < max(min_tracks, 2) or len(h) < 3 or np.ptp(y) <= 0:
        out.reason = f"too few tracks ({len(ids)} < {max(min_tracks, 2)}) or rows"
        return out
    w_track = 1.0 / counts[inv]                               # every track weighs 1 in total
    X = np.stack([np.ones_like(y), y], axis=1)
    w = w_track.copy()
    coef = np.zeros(2)
    for _ in range(iterations):
        sw = np.sqrt(w)
        # relative residuals: divide rows by the current fit (first round: by h itself)
        fit = X @ coef if coef.any() else h
        denom = np.maximum(np.abs(fit), 1.0)
        coef_new, *_ = np.linalg.lstsq(X * (sw / denom)[:, None], h * sw / denom, rcond=None)
        fit_new = np.maximum(X @ coef_new, 1.0)
        r = np.log(h / fit_new)
        w = w_track * _huber_weights(r, _mad(r) or 1e-3)
        done = np.allclose(coef_new, coef, rtol=1e-6, atol=1e-6)
        coef = coef_new
        if done:
            break
    a, b = float(coef[0]), float(coef[1])
    fit = np.maximum(a + b * y, 1.0)
    r = np.log(h / fit)
    out.slope, out.intercept = b, a
    out.sigma = _mad(r)
    out.total_sigma = _mad(np.log(h))
    out.explained = float(max(0.0, 1.0 - (out.sigma / out.total_sigma) ** 2)) if out.total_sigma > 0 else 0.0
    if f is not None:
        fr = np.unique(f)
        med = np.array([np.median(r[f == k]) for k in fr])
        out.drift = _mad(med) if len(fr) >= 3 else 0.0
    reasons = []
    if not b > 0:
        reasons.append(f"slope {b:.3g} <= 0")
    if not out.explained >= min_explained:
        reasons.append(f"explains {out.explained:.2f} < {min_explained:.2f} of the log-height spread")
    if f is not None and np.isfinite(out.drift) and out.drift > out.sigma:
        reasons.append(f"drift over frames {out.drift:.3f} > spread {out.sigma:.3f} (moving camera?)")
    out.holds = not reasons
    out.reason = "; ".join(reasons)
    return out


def fuse_log_sizes(track_size, track_var, scene_size, scene_var) -> np.ndarray:
    """Inverse-variance mean, in log space, of per-track and scene sizes (pixels).

    ``track_var`` and ``scene_var`` are the variances of the log sizes; a NaN scene size
    leaves the track size. Returns the fused sizes (pixels)."""
    ts = np.log(np.maximum(np.asarray(track_size, np.float64), 1e-6))
    ss = np.log(np.maximum(np.asarray(scene_size, np.float64), 1e-6))
    tv = np.maximum(np.asarray(track_var, np.float64), 1e-8)
    sv = np.maximum(np.asarray(scene_var, np.float64), 1e-8)
    fused = (ts / tv + ss / sv) / (1.0 / tv + 1.0 / sv)
    fused = np.where(np.isfinite(ss), fused, ts)
    return np.exp(fused)
