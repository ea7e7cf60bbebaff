"""TFP with drawn boxes: a box the labeller drew is a measurement, clicks fill the frames between.

Input: a sequence's clicks (:class:`~pstrack.labels.points.PointTable`) and its drawn boxes
(:class:`~pstrack.labels.drawn_boxes.DrawnBoxes`, ``<points>/drawn/<sequence>.txt``; never a gt
file). :class:`DrawnBoxTFP` is the offline :class:`~pstrack.pseudo.tfp.TFP` with three changes,
all confined to the tracks (ids) that have at least one drawn box; every other track is labelled
exactly as without drawn boxes, and a sequence without drawn boxes never reaches this module.

1. A drawn box on a frame without a click of its object adds a point at the box's centre
   (confidence 1), so that every drawn box has its pseudo box.
2. Priors of a track with drawn boxes (:meth:`DrawnBoxTFP.track_priors`):
   - size: per frame, the running median (``+-size_window`` frames) of the first pass's mask
     widths and heights, in log units, corrected for the masks' bias against the drawn boxes
     (``log drawn - log median`` at each drawn frame, linear in time between drawn frames and
     constant beyond them), and the drawn boxes' own sizes, smoothed together by a
     constant-velocity RTS smoother (:func:`~pstrack.motion.click_noise.smooth_track`): a
     drawn size has std ``DRAWN_REL_STD`` (log units), a median the masks' pooled spread
     about their track's median; a track whose masks all failed keeps the drawn sizes alone.
     A size drawn once therefore carries through the whole track, and between drawn boxes the
     size follows the masks' relative changes.
   - centre: where TFP smoothed the clicks (noisy clicks), the clicks (std: the estimated
     click noise) and the drawn boxes' centres (std ``DRAWN_REL_STD`` times the drawn height)
     smoothed together by the same smoother (acceleration ``denoise_accel_px``); with exact
     clicks the clicks themselves, and the drawn centre on a drawn frame.
   The second segmentation pass is prompted with these priors, as without drawn boxes.
3. Written boxes (:meth:`DrawnBoxTFP._finish`): on a drawn frame the drawn box itself with
   ``S_joint = S_seg = IoU_prior = 1``; on the track's other frames its prior (already in the
   drawn boxes' convention: ``width_scale`` is not applied), scored as TFP scores it.

Drawn boxes need TFP's ``offline`` mode with its prior (the default); other settings are a
:class:`~pstrack.errors.PstrackError`.
"""

from __future__ import annotations

import numpy as np

from pstrack.boxes import xyxy_to_xywh
from pstrack.errors import PstrackError
from pstrack.labels.drawn_boxes import DrawnBoxes
from pstrack.labels.points import PointTable
from pstrack.labels.pseudo_boxes import PseudoTable
from pstrack.motion.click_noise import smooth_track
from pstrack.pseudo.tfp import TFP

# std of a drawn box's size (log units) and of its centre (times its height): a person's box
# drawn within about 2 % of its size
DRAWN_REL_STD = 0.02


def with_box_points(points: PointTable, drawn: DrawnBoxes) -> PointTable:
    """``points`` plus a point (confidence 1) at the centre of every drawn box whose frame
    has no point of its object (pixels)."""
    have = set(zip(points.frame.tolist(), points.id.tolist()))
    add = [r for r, key in enumerate(zip(drawn.frame.tolist(), drawn.id.tolist())) if key not in have]
    if not add:
        return points
    c = drawn.centres[add]
    return PointTable(np.concatenate([points.frame, drawn.frame[add]]), np.concatenate([points.id, drawn.id[add]]),
                      np.concatenate([points.xy, c.astype(np.float32)]),
                      np.concatenate([points.conf, np.ones(len(add), np.float32)]),
                      np.concatenate([points.line, np.zeros(len(add), np.int64)]), points.path)


def running_median_sizes(frames: np.ndarray, wh: np.ndarray, good: np.ndarray, window: int) -> np.ndarray:
    """``(T, 2)`` per-frame median width and height (pixels; NaN where none) of the ``good``
    rows of ``wh`` within ``+-window`` frames."""
    out = np.full((len(frames), 2), np.nan)
    gf, gwh = frames[good], wh[good]
    for n, f in enumerate(frames):
        near = np.abs(gf - f) <= window
        if near.any():
            out[n] = np.median(gwh[near], axis=0)
    return out


def interpolate_between(frames: np.ndarray, at: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` ``(K, D)`` known at increasing frames ``at`` -> ``(T, D)`` at ``frames``:
    linear in time between them, constant beyond the first and last."""
    return np.stack([np.interp(frames, at, values[:, d]) for d in range(values.shape[1])], axis=1)


class DrawnBoxTFP(TFP):
    """Offline TFP taking drawn boxes as measurements (see the module docstring).

    Args:
        segmenter, config, size_template: as :class:`~pstrack.pseudo.tfp.TFP`.
        drawn: the sequence's drawn boxes (pixels, 1-based frames).
    """

    def __init__(self, segmenter, config=None, size_template=None, *, drawn: DrawnBoxes):
        super().__init__(segmenter, config, size_template)
        if self.cfg.mode != "offline" or not self.cfg.prior:
            raise PstrackError("drawn boxes need TFP's offline mode with its prior (mode: offline, prior: true)",
                               drawn.path)
        self.drawn = drawn
        self._box_of = {(int(f), int(i)): b for f, i, b in zip(drawn.frame, drawn.id, drawn.xyxy)}
        self._ids = set(drawn.id.tolist())

    def run(self, frame, points: PointTable, width: int, height: int, progress=None) -> PseudoTable:
        """As :meth:`TFP.run`, the points completed by :func:`with_box_points`."""
        return super().run(frame, with_box_points(points, self.drawn), width, height, progress)

    def _drawn_rows(self, pts: PointTable) -> tuple[np.ndarray, np.ndarray]:
        """``(rows of pts with a drawn box, their boxes (K, 4) xyxy)``."""
        rows = [r for r, key in enumerate(zip(pts.frame.tolist(), pts.id.tolist())) if key in self._box_of]
        boxes = np.array([self._box_of[(int(pts.frame[r]), int(pts.id[r]))] for r in rows], np.float64)
        return np.asarray(rows, np.int64), boxes.reshape(-1, 4)

    def track_priors(self, pts: PointTable, boxes: np.ndarray) -> np.ndarray:
        """:meth:`TFP.track_priors`, the tracks with drawn boxes replaced by the fusion of
        their drawn boxes, masks and clicks (xyxy pixels)."""
        priors = super().track_priors(pts, boxes)
        d_rows, d_boxes = self._drawn_rows(pts)
        drawn = np.full((len(pts), 4), np.nan)
        drawn[d_rows] = d_boxes
        ok = np.all(np.isfinite(boxes), axis=1)
        mask_std = np.sqrt(np.pi / 2 * self._mask_log_var(pts, boxes)) if ok.any() else np.inf
        for tid, rows in pts.tracks().items():
            if tid in self._ids and np.isfinite(drawn[rows, 0]).any():
                priors[rows] = self._track_prior(pts, rows, boxes[rows], ok[rows], drawn[rows], mask_std)
        return priors

    def _track_prior(self, pts, rows, boxes, ok, drawn, mask_std) -> np.ndarray:
        cfg = self.cfg
        fr = pts.frame[rows]
        has = np.isfinite(drawn[:, 0])
        d_wh = np.log(drawn[has, 2:] - drawn[has, :2])
        # size: drawn sizes and bias-corrected running medians of the masks, smoothed together
        med = np.log(running_median_sizes(fr, boxes[:, 2:] - boxes[:, :2], ok, cfg.size_window))
        z = np.where(has[:, None], 0.0, med)
        std = np.full(len(rows), DRAWN_REL_STD)
        pairs = has & np.isfinite(med[:, 0])
        if pairs.any() and np.isfinite(mask_std):
            bias = interpolate_between(fr, fr[pairs], d_wh[pairs[has]] - med[pairs])
            z = np.where(has[:, None], z, med + bias)
        obs = has | np.isfinite(z[:, 0])
        z[has] = d_wh
        std[~has] = mask_std
        log_wh, _ = smooth_track(fr, np.nan_to_num(z), std, cfg.kalman_std_velocity, obs)
        wh = np.exp(log_wh)
        # centre: the clicks (smoothed with the drawn centres when TFP smoothed them)
        d_c = (drawn[has, :2] + drawn[has, 2:]) / 2
        if self.denoised:
            raw = self._raw.xy[rows].astype(np.float64)
            clicks = self._raw.conf[rows] >= 1.0
            zc = np.where(has[:, None], np.nan, raw)
            zc[has] = d_c
            c_std = np.where(has, DRAWN_REL_STD * np.exp(z[:, 1]), self.click_noise)
            centre, _ = smooth_track(fr, zc, c_std, cfg.denoise_accel_px, clicks | has)
        else:
            centre = pts.xy[rows].astype(np.float64)
            centre[has] = d_c
        return np.concatenate([centre - wh / 2, centre + wh / 2], axis=1).astype(np.float32)

    def _finish(self, pts, boxes, s_seg, priors, fuse: str) -> PseudoTable:
        """:meth:`TFP._finish`; then the tracks with drawn boxes write their priors, and
        each drawn frame its drawn box with scores 1."""
        table = super()._finish(pts, boxes, s_seg, priors, fuse)
        mine = np.isin(pts.id, list(self._ids)) & np.all(np.isfinite(priors), axis=1)
        table.xywh[mine] = xyxy_to_xywh(priors[mine])
        d_rows, d_boxes = self._drawn_rows(pts)
        if len(d_rows):
            table.xywh[d_rows] = xyxy_to_xywh(d_boxes.astype(np.float32))
            table.score[d_rows] = table.s_seg[d_rows] = table.iou_prior[d_rows] = 1.0
        return table
