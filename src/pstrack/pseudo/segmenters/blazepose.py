"""BlazePose GHUM (full) as a click-prompted person segmenter, run by LiteRT.

The model (``pose_landmark_full.tflite``, Google MediaPipe, Apache-2.0; found or fetched by
:mod:`pstrack.pseudo.model_files`) takes a 256 x 256 RGB crop scaled to [0, 1] and gives,
among its outputs, a presence probability of a person in the crop and a 256 x 256
person-segmentation logit map. Per prompt:

1. a square crop centred on the click, of side ``crop_factor`` times the person's height:
   the prior box's height when the prompt has one, else the sequence's height model at the
   click's row (:mod:`pstrack.pseudo.crop_size`, fitted by :meth:`BlazePoseSegmenter.prepare`
   on the sequence itself), else the best of a ladder of sides (:func:`candidate_sides`);
   from the height model, the sides ``exp(-+sigma)`` times that one (its own spread; or
   ``refine`` times it) are tried too and the crop that framed its own mask best
   (:func:`framing_score`) is kept;
2. the mask is the logit map above 0; pixels nearer (in a metric that counts vertical
   distance ``aspect`` times as much as horizontal, people being tall) to a negative click
   than to the positive one are removed, then the 8-connected component at the click is
   the object, its tight box mapped back to frame pixels the box;
3. ``S_seg`` is the presence probability (times ``cut_penalty`` when the mask reaches the
   crop's top or bottom) times the framing score of that crop. No mask is returned
   (``SegResult.mask`` is ``None``): TFP needs the box.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pstrack.pseudo.crop_size import (
    HeightModel,
    best_candidates,
    candidate_sides,
    fit_height_model,
    framing_score,
)
from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult, component_at, mask_box

INPUT = 256


def load_interpreter(model_path: str | Path, threads: int = 2):
    """A LiteRT interpreter of the BlazePose model with its tensors allocated; returns
    ``(interpreter, input index, presence index, segmentation index)``. The outputs are told
    apart by shape: ``(1, 1)`` presence, ``(1, 256, 256, 1)`` segmentation logits."""
    from ai_edge_litert.interpreter import Interpreter

    it = Interpreter(model_path=str(model_path), num_threads=max(int(threads), 1))
    it.allocate_tensors()
    inputs = it.get_input_details()
    if len(inputs) != 1 or tuple(inputs[0]["shape"]) != (1, INPUT, INPUT, 3):
        raise ValueError(f"{model_path}: not the BlazePose landmark model (input {inputs[0]['shape']})")
    presence = seg = None
    for d in it.get_output_details():
        shape = tuple(int(s) for s in d["shape"])
        if shape == (1, 1):
            presence = d["index"]
        elif shape == (1, INPUT, INPUT, 1):
            seg = d["index"]
    if presence is None or seg is None:
        raise ValueError(f"{model_path}: no presence / segmentation output (not BlazePose full?)")
    return it, inputs[0]["index"], presence, seg


class BlazePoseSegmenter(Segmenter):
    """Click-prompted person masks from BlazePose's segmentation output.

    Args:
        model_path: the ``pose_landmark_full.tflite`` file.
        threads: LiteRT CPU threads.
        crop_factor: crop side over the person's height (the framing of the model's
            training crops: about 1.25-1.3).
        refine: factors of the predicted side also tried (the best-framed crop wins);
            ``()``: ``exp(-+sigma)`` of the height model when the side comes from it
            (its own spread), only the prior's side when it comes from a prior box.
        negative_cut: remove mask pixels nearer to a negative click than to the positive.
        aspect: a vertical pixel counts this much of a horizontal one in that cut.
        calibration_clicks: clicks :meth:`prepare` segments at every side of the ladder.
        ladder: number of sides in the ladder (:func:`candidate_sides`).
        min_framing: least framing score of a calibration measurement.
        cut_penalty: factor on the presence of a mask that reaches the crop's top or bottom.
    """

    name = "blazepose"

    def __init__(self, model_path: str | Path, threads: int = 2, crop_factor: float = 1.3,
                 refine: tuple[float, ...] = (), negative_cut: bool = True, aspect: float = 0.4,
                 calibration_clicks: int = 150, ladder: int = 9, min_framing: float = 0.5,
                 cut_penalty: float = 0.3):
        self.model_path = Path(model_path)
        self._it, self._in, self._presence, self._seg = load_interpreter(model_path, threads)
        self.crop_factor = float(crop_factor)
        self.refine = tuple(float(f) for f in refine)
        self.negative_cut = bool(negative_cut)
        self.aspect = float(aspect)
        self.calibration_clicks = int(calibration_clicks)
        self.ladder = int(ladder)
        self.min_framing = float(min_framing)
        self.cut_penalty = float(cut_penalty)
        self.height_model: HeightModel | None = None

    # -- one crop ----------------------------------------------------------------------
    def run_crop(self, image: np.ndarray, centre, side: float) -> tuple[float, np.ndarray]:
        """``(presence, logits)`` of the square crop of ``side`` pixels centred on ``centre``
        (x, y pixels) of RGB uint8 ``image``; ``logits`` is ``(256, 256)`` float32."""
        import cv2

        s = INPUT / float(side)
        m = np.array([[s, 0, INPUT / 2 - s * centre[0]], [0, s, INPUT / 2 - s * centre[1]]], np.float32)
        crop = cv2.warpAffine(image, m, (INPUT, INPUT), flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT)
        self._it.set_tensor(self._in, (crop.astype(np.float32) * (1.0 / 255.0))[None])
        self._it.invoke()
        presence = float(np.asarray(self._it.get_tensor(self._presence)).reshape(-1)[0])
        logits = np.asarray(self._it.get_tensor(self._seg))[0, :, :, 0].copy()
        return presence, logits

    def _object(self, image, prompt: Prompt, side: float):
        """``(box xyxy frame pixels or None, presence, mask height px)`` of one crop; the
        presence is multiplied by ``cut_penalty`` when the mask reaches the crop's top or
        bottom edge (the crop is too small for the person)."""
        presence, logits = self.run_crop(image, prompt.point, side)
        mask = logits > 0
        s = INPUT / float(side)
        if self.negative_cut and len(prompt.negatives):
            neg = (prompt.negatives - prompt.point) * s + INPUT / 2
            mask &= ~self._nearer_to_negatives(neg)
        comp = component_at(mask, (INPUT / 2, INPUT / 2))
        box = mask_box(comp)
        if box is None:
            return None, 0.0, 0.0
        if box[1] <= 0 or box[3] >= INPUT:
            # the mask runs out of the crop at its top or bottom: the crop cuts the person
            presence *= self.cut_penalty
        c = np.asarray(prompt.point, np.float32)
        frame_box = np.concatenate([(box[:2] - INPUT / 2) / s + c, (box[2:] - INPUT / 2) / s + c])
        return frame_box.astype(np.float32), presence, float(frame_box[3] - frame_box[1])

    def _nearer_to_negatives(self, neg: np.ndarray) -> np.ndarray:
        """``(256, 256)`` bool: crop pixels nearer to one of ``neg`` (crop pixels) than to the
        crop's centre (the positive click), vertical distance weighted by ``aspect``."""
        yy, xx = np.mgrid[0:INPUT, 0:INPUT].astype(np.float32) + 0.5
        c = INPUT / 2
        d_pos = (xx - c) ** 2 + (self.aspect * (yy - c)) ** 2
        out = np.zeros((INPUT, INPUT), bool)
        for nx, ny in neg:
            out |= (xx - nx) ** 2 + (self.aspect * (yy - ny)) ** 2 < d_pos
        return out

    def _sides(self, prompt: Prompt, image_height: int) -> np.ndarray:
        if prompt.box is not None and np.all(np.isfinite(prompt.box)) and prompt.box[3] > prompt.box[1]:
            base = self.crop_factor * float(prompt.box[3] - prompt.box[1])
            spread = self.refine
        elif self.height_model is not None:
            base = self.crop_factor * float(self.height_model.height(prompt.point[1]))
            # the model's own spread says how far off its height may be: try that far too
            spread = self.refine if self.refine else tuple(np.exp([-self.height_model.sigma,
                                                                    self.height_model.sigma]))
        else:
            return candidate_sides(image_height, self.ladder)
        return np.array([base] + [base * f for f in spread])

    def expected_height(self, point, image_height: int) -> float:
        """The sequence's height model at the click's row (pixels; :meth:`prepare`), or the
        default share of the image height before one is fitted."""
        if self.height_model is not None:
            return float(self.height_model.height(float(point[1])))
        return super().expected_height(point, image_height)

    def segment(self, image: np.ndarray, prompts: list[Prompt]) -> list[SegResult]:
        """Each prompt's mask from the crop(s) about its click (see the module docstring)."""
        out = []
        for p in prompts:
            best, best_score = None, -1.0
            for side in self._sides(p, image.shape[0]):
                box, presence, h = self._object(image, p, side)
                score = float(framing_score(presence, side, h, self.crop_factor))
                if box is not None and score > best_score:
                    best, best_score = box, score
            out.append(SegResult(best, float(np.clip(best_score, 0.0, 1.0)) if best is not None else 0.0))
        return out

    # -- the sequence's height model ---------------------------------------------------
    def prepare(self, frame, points, width: int, height: int) -> None:
        """Fit :attr:`height_model` on the sequence: up to ``calibration_clicks`` clicks
        (every click of evenly spread frames) are segmented at every side of the ladder;
        each click's best-framed mask, when its framing score reaches ``min_framing``,
        measures a person's height at its row (:func:`~pstrack.pseudo.crop_size.
        fit_height_model`). Without enough measurements the model stays ``None`` and every
        click is segmented over the ladder."""
        self.height_model = None
        pts = points.sorted()
        if len(pts) == 0:
            return
        frames, counts = np.unique(pts.frame, return_counts=True)
        per = max(float(np.mean(counts)), 1.0)
        n_frames = int(min(len(frames), max(1, round(self.calibration_clicks / per))))
        chosen = frames[np.unique(np.linspace(0, len(frames) - 1, n_frames).round().astype(int))]
        sides = candidate_sides(height, self.ladder)
        rows, hs, ws = [], [], []
        for k in chosen:
            sel = np.flatnonzero(pts.frame == k)
            img = frame(int(k))
            xy = pts.xy[sel]
            for n in range(len(sel)):
                d = np.hypot(*(xy - xy[n]).T)
                d[n] = np.inf
                prompt = Prompt(xy[n], xy[np.argsort(d)[:min(4, len(sel) - 1)]])
                res = [self._object(img, prompt, s) for s in sides]
                sc = framing_score([r[1] for r in res], sides, [r[2] for r in res], self.crop_factor)
                h, s = best_candidates(sc[None], np.array([[r[2] for r in res]]), self.min_framing)
                rows.append(xy[n, 1])
                hs.append(h[0])
                ws.append(s[0])
        self.height_model = fit_height_model(np.array(rows), np.array(hs), np.array(ws))
