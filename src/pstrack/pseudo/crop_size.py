"""How large a crop a crop-based person segmenter needs at each click, learnt from the sequence.

A segmenter that looks at a square crop around the click (the BlazePose backend,
:mod:`pstrack.pseudo.segmenters.blazepose`) gives a good mask only when the crop frames
the person about as its training crops did: the crop's side about ``crop_factor`` times the
person's height. No gt says how tall the people are, so the sequence is asked:

1. a sample of clicks is segmented at several crop sides (a geometric ladder over the
   image height, :func:`candidate_sides`);
2. every candidate is rated (:func:`framing_score`): the model's presence flag times how
   well the crop framed the mask it gave (the crop's side over the mask's height near
   ``crop_factor``, in log units); a crop too small cuts the person and one too large
   frames a crowd, so only a crop that fits its person agrees with itself;
3. each click's best candidate, when confident, is one measurement of a person's height
   at that image row; :func:`fit_height_model` fits ``height = a + b * row`` to them
   (perspective: people further away stand higher in the image and look smaller),
   robustly (Huber-weighted least squares), falling back to the median height when the
   line explains nothing;
4. every click is then segmented at ``crop_factor * height(row)``.

Units: pixels of the full frame; rows are the click's ``y``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class HeightModel:
    """A person's height (pixels) as a function of the click's image row (pixels).

    Attributes:
        intercept, slope: ``height(y) = intercept + slope * y`` (slope 0: a constant).
        sigma: robust spread of ``log(measured / predicted)`` (log units).
        n: measurements the fit used.
        explained: share of the log-height variance the line explains (0 for a constant).
        min_height, max_height: the range the predictions are clipped to (pixels): the
            measured heights' range, so a line never predicts outside what was seen.
    """

    intercept: float
    slope: float
    sigma: float
    n: int
    explained: float
    min_height: float
    max_height: float

    def height(self, y) -> np.ndarray:
        """Predicted heights (pixels) at rows ``y`` (pixels)."""
        h = self.intercept + self.slope * np.asarray(y, np.float64)
        return np.clip(h, self.min_height, self.max_height)

    def to_dict(self) -> dict:
        """Plain types, rounded (for reports)."""
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def candidate_sides(image_height: int, n: int = 9, low: float = 0.06, high: float = 1.0) -> np.ndarray:
    """``n`` crop sides (pixels) in a geometric ladder from ``low`` to ``high`` times the
    image height (a person from about 5 % to 80 % of the frame's height at a crop factor
    of 1.3)."""
    return float(image_height) * np.geomspace(low, high, n)


def framing_score(presence, side, mask_height, crop_factor: float = 1.3, tolerance: float = 0.25) -> np.ndarray:
    """How well crops of side ``side`` (pixels) framed masks of height ``mask_height``
    (pixels; 0 or NaN: no mask): ``presence * exp(-(log(side / (crop_factor * h)))^2 /
    (2 tolerance^2))``, in [0, 1]."""
    presence, side, h = np.broadcast_arrays(np.asarray(presence, np.float64), np.asarray(side, np.float64),
                                            np.asarray(mask_height, np.float64))
    ok = np.isfinite(h) & (h > 0)
    z = np.zeros_like(h)
    z[ok] = np.log(side[ok] / (crop_factor * h[ok])) / tolerance
    return np.where(ok, presence * np.exp(-0.5 * z ** 2), 0.0)


def fit_height_model(rows, heights, weights=None, min_explained: float = 0.2,
                     iterations: int = 10) -> HeightModel | None:
    """Fit ``height = a + b * row`` to measured heights (pixels) at rows (pixels).

    Weighted least squares in relative error (each residual divided by the height), with
    Huber weights recomputed ``iterations`` times so that a few wrong measurements (a
    mask of two people, a cut one) do not bend the line. When the line explains less
    than ``min_explained`` of the variance of ``log(height)``, or its slope is negative
    (people lower in the image are nearer and so taller), the weighted median height is
    the model instead (slope 0).

    Args:
        rows: ``(N,)`` click rows (pixels).
        heights: ``(N,)`` measured heights (pixels, > 0).
        weights: ``(N,)`` confidence of each measurement (default 1).

    Returns:
        a :class:`HeightModel`, or ``None`` with fewer than 3 usable measurements.
    """
    y = np.asarray(rows, np.float64)
    h = np.asarray(heights, np.float64)
    w0 = np.ones_like(h) if weights is None else np.asarray(weights, np.float64)
    ok = np.isfinite(y) & np.isfinite(h) & (h > 0) & np.isfinite(w0) & (w0 > 0)
    y, h, w0 = y[ok], h[ok], w0[ok]
    if len(h) < 3:
        return None
    lo, hi = float(np.min(h)), float(np.max(h))
    med = _weighted_median(h, w0)
    lh = np.log(h)
    var_total = _weighted_var(lh, w0)
    a, b = med, 0.0
    if np.ptp(y) > 0:
        w = w0.copy()
        for _ in range(iterations):
            # relative residuals: weight 1 / h^2 in the least squares
            ww = w / h ** 2
            A = np.stack([np.ones_like(y), y], axis=1)
            sol = np.linalg.lstsq(A * np.sqrt(ww)[:, None], h * np.sqrt(ww), rcond=None)[0]
            a, b = float(sol[0]), float(sol[1])
            pred = np.maximum(a + b * y, 1e-6)
            r = np.log(h / pred)
            s = max(1.4826 * _weighted_median(np.abs(r), w0), 1e-3)
            k = 1.345 * s
            w = w0 * np.minimum(1.0, k / np.maximum(np.abs(r), 1e-12))
    pred = np.maximum(a + b * y, 1e-6)
    r = np.log(h / pred)
    explained = 1.0 - _weighted_var(r, w0) / var_total if var_total > 0 else 0.0
    if b <= 0 or explained < min_explained or not np.isfinite(explained):
        a, b = med, 0.0
        r = np.log(h / med)
        explained = 0.0
    sigma = float(max(1.4826 * _weighted_median(np.abs(r), w0), 1e-3))
    return HeightModel(float(a), float(b), sigma, int(len(h)), float(max(explained, 0.0)), lo, hi)


def best_candidates(scores: np.ndarray, heights: np.ndarray, min_score: float = 0.5):
    """Per click, the best-rated candidate crop.

    Args:
        scores: ``(N, C)`` :func:`framing_score` of each click's ``C`` candidates.
        heights: ``(N, C)`` their mask heights (pixels).
        min_score: a click whose best score is below this gives no measurement.

    Returns:
        ``(heights, scores)`` ``(N,)``: the best candidate's mask height (NaN where no
        candidate is confident) and its score.
    """
    scores = np.asarray(scores, np.float64)
    best = np.argmax(scores, axis=1)
    s = scores[np.arange(len(scores)), best]
    h = np.asarray(heights, np.float64)[np.arange(len(scores)), best]
    return np.where(s >= min_score, h, np.nan), s


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, cw[-1] / 2)])


def _weighted_var(x: np.ndarray, w: np.ndarray) -> float:
    m = np.sum(w * x) / np.sum(w)
    return float(np.sum(w * (x - m) ** 2) / np.sum(w))
