"""TFP's pixel and grey-level thresholds follow the sequence: the same scene dimmed, or filmed
twice as large, gives the same pseudo boxes (issue 32). With the fixed constants of before
(30 grey levels, negatives within 80 px, boxes of at least 16 px^2) it does not."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

from pstrack.boxes import iou_pairs
from pstrack.labels.points import PointTable
from pstrack.pseudo.background import background_model, background_noise, median_background
from pstrack.pseudo.labelling import (
    PseudoConfig,
    make_segmenter,
    motion_summary,
    run_tfp,
    summary_line,
    tfp_summary,
)

FIXED = {"motion_threshold": 30.0, "tau_dist": 80.0, "min_box_area": 16.0}


class Scene:
    """A static textured background with sensor noise and two figures (head, body, legs)
    walking side by side, their bodies touching: ``frame(k)``, ``frame_numbers``, size, name;
    ``gain`` scales every pixel (a dim camera), ``scale`` resizes the frames (a closer one)."""

    def __init__(self, gain: float = 1.0, scale: int = 1, n: int = 12):
        rng = np.random.default_rng(0)
        self.h, self.w = 240 * scale, 320 * scale
        self.name, self.frame_numbers = "scene", list(range(1, n + 1))
        self.height, self.width = self.h, self.w
        bg = rng.normal(120, 12, (240, 320, 3))
        frames, rows = {}, []
        for k in self.frame_numbers:
            img = bg.copy()
            for tid, (x0, col) in enumerate([(40, (200, 40, 40)), (90, (40, 70, 200))], 1):
                x = x0 + 10 * (k - 1)              # 50 px apart, 64 wide: the bodies overlap
                img[30:45, x + 24:x + 40] = (230, 190, 160)       # head
                img[45:95, x:x + 64] = col                        # body
                img[95:130, x + 8:x + 56] = (25, 25, 25)          # legs
                rows.append((k, tid, (x + 32) * scale, 80 * scale))
            if scale != 1:
                img = cv2.resize(img, (self.w, self.h), interpolation=cv2.INTER_LINEAR)
            img = img + rng.normal(0, 3, img.shape)               # the camera's noise, per pixel
            frames[k] = np.round(np.clip(img * gain, 0, 255)).astype(np.uint8)
        self._frames = frames
        r = np.array(rows, float)
        self.points = PointTable.make(r[:, 0], r[:, 1], r[:, 2:])

    def frame(self, k: int) -> np.ndarray:
        return self._frames[k]


@functools.lru_cache(maxsize=None)
def run(gain: float = 1.0, scale: int = 1, fixed: bool = False):
    """TFP's pseudo boxes of ``Scene(gain, scale)`` (xyxy pixels, divided back by the scale)
    with GrabCut and its background, as ``pstrack pseudo`` runs it (``fixed``: with the
    constants of before), and the TFP object."""
    scene = Scene(gain, scale)
    cfg = PseudoConfig(segmenter="grabcut", **(FIXED if fixed else {}))
    result = run_tfp(cfg, scene, scene.points, make_segmenter(cfg))
    table, tfp, bg, _ = result
    assert bg is not None                          # the motion cue is on in every variant
    return table.xyxy / scale, tfp, result


def boxes(look: str, fixed: bool = False) -> np.ndarray:
    return run(*LOOKS[look], fixed)[0]


LOOKS = {"base": (1.0, 1), "dimmed": (0.35, 1), "scaled": (1.0, 2)}


def test_background_noise_and_threshold_scale_with_the_frames():
    bright, dim = Scene(), Scene(gain=0.4)
    n_b = background_noise([bright.frame(k) for k in bright.frame_numbers],
                           median_background([bright.frame(k) for k in bright.frame_numbers]))
    m_b, m_d = background_model(bright), background_model(dim)
    assert m_b.noise == pytest.approx(n_b)
    assert m_b.derived and m_b.static
    assert m_d.threshold / m_b.threshold == pytest.approx(0.4, abs=0.08)
    assert background_model(dim, threshold=30.0).threshold == 30.0


def test_negatives_distance_and_least_box_follow_the_scale():
    small, large = run(*LOOKS["base"])[1], run(*LOOKS["scaled"])[1]
    for key, power in (("tau_dist", 1), ("min_box_area", 2)):
        assert large.scales[key][1]["median"] == pytest.approx(2 ** power * small.scales[key][1]["median"], rel=0.05)
    assert run(*LOOKS["scaled"], True)[1].scales["tau_dist"] == ("fixed", 80.0)


@pytest.mark.parametrize("look", ["dimmed", "scaled"])
def test_the_same_scene_dimmed_or_scaled_gives_matching_boxes(look):
    # the derived thresholds: the same boxes
    assert iou_pairs(boxes(look), boxes("base")).min() > 0.95
    # the fixed constants of before do not follow: on the dimmed scene the bodies stop
    # moving (their difference to the background falls under 30 grey levels); on the scaled
    # one the neighbour is 100 px away, no longer a negative, and the overlapping bodies merge
    assert iou_pairs(boxes(look, fixed=True), boxes("base", fixed=True)).min() < 0.88


def test_the_log_line_says_what_was_chosen():
    _, tfp, result = run(*LOOKS["base"])
    summary = {**tfp_summary(tfp, result[2], result[3]), **motion_summary(tfp)}
    line = summary_line(summary)
    noise = tfp.background.noise
    assert f"moving: over {22 * noise:.1f} grey levels (the background's noise {noise:.2f} x 22)" in line
    assert f"negatives within 1 x the person height (median {tfp.scales['tau_dist'][1]['median']:g}" in line
    fixed = run(*LOOKS["base"], True)
    line = summary_line({**tfp_summary(fixed[1]), **motion_summary(fixed[1])})
    assert "moving: over 30.0 grey levels (fixed)" in line
    assert "negatives within 80 px (fixed)" in line
