"""TFP with drawn boxes: a box the labeller drew is a measurement, clicks fill the frames between.

Input: a sequence's clicks (:class:`~pstrack.labels.points.PointTable`) and its drawn boxes
(:class:`~pstrack.labels.drawn_boxes.DrawnBoxes`, ``<points>/drawn/<sequence>.txt``; never a gt
file). :class:`DrawnBoxTFP` is the offline :class:`~pstrack.pseudo.tfp.TFP` with three changes,
all confined to the tracks (ids) that have at least one drawn box; every other track is labelled
exactly as without drawn boxes, and a sequence without drawn boxes never reaches this module.

1. A drawn box on a frame without a click of its object adds a point at the box's centre
   (confidence 1), so that every drawn box has its pseudo box.
2. Priors of a track with drawn boxes (:meth:`DrawnBoxTFP.track_priors`):
   - size: CVAT's linear interpolation of the drawn widths and heights (constant before the
     first and after the last drawn box), so a size drawn once carries through the track;
     or, where the masks' size changes are found to help (:meth:`_masks_predict_sizes`: they
     predict held-out drawn boxes better than interpolation does; without such boxes, where
     the masks' heights follow the scene line), the running median (``+-size_window`` frames)
     of the first pass's mask sizes in log units, corrected for the masks' bias against the
     drawn boxes (``log drawn - log median`` at each drawn frame, linear in time between them),
     smoothed together with the drawn sizes by a constant-velocity RTS smoother
     (:func:`~pstrack.motion.click_noise.smooth_track`; a drawn size has std ``DRAWN_REL_STD``
     in log units, a median the masks' pooled spread).
   - centre: the clicks (std: TFP's estimate of their noise; where it has none, the spread of
     the clicks about the line joining the drawn centres, :meth:`_click_noise_for_centres`) and
     the drawn boxes' centres (std ``DRAWN_REL_STD`` times the box height) smoothed together
     by the same smoother (acceleration ``denoise_accel_px``); with no noise figure at all,
     the clicks themselves and the drawn centre on a drawn frame.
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
        self.size_from_masks: bool = False       # of the last run: masks' size changes used between drawn boxes
        self.size_why: str = ""                  # of the last run: why (or why not)
        self.centre_noise: float = float("nan")  # of the last run: click noise the centres were smoothed with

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
        their drawn boxes, masks and clicks (xyxy pixels); sets :attr:`size_from_masks`,
        :attr:`size_why` and :attr:`centre_noise`."""
        priors = super().track_priors(pts, boxes)
        d_rows, d_boxes = self._drawn_rows(pts)
        drawn = np.full((len(pts), 4), np.nan)
        drawn[d_rows] = d_boxes
        ok = np.all(np.isfinite(boxes), axis=1)
        tracks = {tid: rows for tid, rows in pts.tracks().items()
                  if tid in self._ids and np.isfinite(drawn[rows, 0]).any()}
        med = {tid: np.log(running_median_sizes(pts.frame[rows], boxes[rows, 2:] - boxes[rows, :2], ok[rows],
                                                self.cfg.size_window)) for tid, rows in tracks.items()}
        self.size_from_masks, self.size_why = self._masks_predict_sizes(pts, tracks, drawn, med)
        mask_std = np.sqrt(np.pi / 2 * self._mask_log_var(pts, boxes)) if self.size_from_masks else None
        self.centre_noise = self._click_noise_for_centres(pts, tracks, drawn)
        for tid, rows in tracks.items():
            priors[rows] = self._track_prior(pts, rows, med[tid], drawn[rows], mask_std, self.centre_noise)
        return priors

    def _masks_predict_sizes(self, pts, tracks, drawn, med) -> tuple[bool, str]:
        """Whether the masks' size changes are used between drawn boxes: where the sequence
        has drawn boxes between two others of their track, when the masks predict those
        boxes' log sizes (from the two neighbours) better than linear interpolation does;
        else where the masks' heights follow the scene line (:attr:`ScenePrior.holds`)."""
        err_i, err_m = [], []
        for tid, rows in tracks.items():
            fr = pts.frame[rows]
            idx = np.flatnonzero(np.isfinite(drawn[rows, 0]))
            d = np.log(drawn[rows[idx], 2:] - drawn[rows[idx], :2])
            m = med[tid][idx]
            for j in range(1, len(idx) - 1):
                if not np.all(np.isfinite(m[j - 1:j + 2])):
                    continue
                a = (fr[idx[j]] - fr[idx[j - 1]]) / (fr[idx[j + 1]] - fr[idx[j - 1]])
                err_i.append(np.sum(((1 - a) * d[j - 1] + a * d[j + 1] - d[j]) ** 2))
                pred = m[j] + (1 - a) * (d[j - 1] - m[j - 1]) + a * (d[j + 1] - m[j + 1])
                err_m.append(np.sum((pred - d[j]) ** 2))
        if err_i:
            use = float(np.mean(err_m)) < float(np.mean(err_i))
            return use, (f"{len(err_i)} drawn boxes predicted from their neighbours: rms log size error "
                         f"{np.sqrt(np.mean(err_m)):.3f} with the masks, {np.sqrt(np.mean(err_i)):.3f} interpolated")
        holds = bool(self.scene is not None and self.scene.holds)
        return holds, f"no drawn box between two others; the masks' heights {'follow' if holds else 'do not follow'} the scene line"

    def _click_noise_for_centres(self, pts, tracks, drawn) -> float:
        """The clicks' noise std (pixels) the centres are smoothed with: TFP's estimate where it
        has one; else an upper bound, the robust spread of the clicks between two drawn boxes
        about the line joining the boxes' centres; NaN (not smoothed) where neither exists."""
        if np.isfinite(self.click_noise) and self.click_noise > 0:
            return float(self.click_noise)
        res = []
        for rows in tracks.values():
            has = np.isfinite(drawn[rows, 0])
            if has.sum() < 2:
                continue
            fr = pts.frame[rows]
            c = (drawn[rows[has], :2] + drawn[rows[has], 2:]) / 2
            inside = ~has & (pts.conf[rows] >= 1.0) & (fr > fr[has][0]) & (fr < fr[has][-1])
            if inside.any():
                res.append((pts.xy[rows[inside]] - interpolate_between(fr[inside], fr[has], c)).ravel())
        res = np.concatenate(res) if res else np.zeros(0)
        return float(1.4826 * np.median(np.abs(res))) if len(res) >= 4 else float("nan")

    def _track_prior(self, pts, rows, med, drawn, mask_std, noise) -> np.ndarray:
        cfg = self.cfg
        fr = pts.frame[rows]
        has = np.isfinite(drawn[:, 0])
        d_wh = drawn[has, 2:] - drawn[has, :2]
        if mask_std is None:
            # size: CVAT's linear interpolation of the drawn sizes
            wh = interpolate_between(fr, fr[has], d_wh)
        else:
            # size: drawn sizes and bias-corrected running medians of the masks, smoothed together
            d_log = np.log(d_wh)
            pairs = has & np.isfinite(med[:, 0])
            z = np.full_like(med, np.nan)
            if pairs.any():
                z = med + interpolate_between(fr, fr[pairs], d_log[pairs[has]] - med[pairs])
            z[has] = d_log
            std = np.where(has, DRAWN_REL_STD, mask_std)
            log_wh, _ = smooth_track(fr, np.nan_to_num(z), std, cfg.kalman_std_velocity, np.isfinite(z[:, 0]))
            wh = np.exp(log_wh)
        # centre: the clicks and the drawn boxes' centres smoothed together
        src = self._raw if self.denoised else pts
        d_c = (drawn[has, :2] + drawn[has, 2:]) / 2
        if np.isfinite(noise):
            zc = src.xy[rows].astype(np.float64)
            zc[has] = d_c
            c_std = np.where(has, DRAWN_REL_STD * wh[:, 1], noise)
            centre, _ = smooth_track(fr, zc, c_std, cfg.denoise_accel_px, (src.conf[rows] >= 1.0) | has)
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
