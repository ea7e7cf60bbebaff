"""Noisy clicks on keyframes only (issue 13): the noise estimate from clicks K frames apart,
the smoother that takes propagated points as unobserved, the joint smoother of clicks and
mask centres, and TFP's use of them on keyframe clicks."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.labels.points import PointTable
from pstrack.labels.propagate import propagate_points
from pstrack.motion.click_noise import (
    click_spacing,
    estimate_click_noise,
    estimate_keyframe_noise,
    smooth_clicks,
    smooth_with_centres,
)
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.tfp import TFP, TFPConfig


def walkers(n_tracks=10, n_frames=300, seed=0):
    """True centres (pixels) of people on gently curving paths, one row per frame."""
    rng = np.random.default_rng(seed)
    frame, ids, xy = [], [], []
    t = np.arange(1, n_frames + 1, dtype=float)
    for i in range(n_tracks):
        x0, y0 = rng.uniform(100, 500, 2)
        vx, vy = rng.uniform(-1.5, 1.5, 2)
        path = np.stack([x0 + vx * t + 15 * np.sin(t / 25 + i), y0 + vy * t + 10 * np.cos(t / 30 + i)], 1)
        frame.append(t.astype(int)); ids.append(np.full(n_frames, i + 1)); xy.append(path)
    return PointTable.make(np.concatenate(frame), np.concatenate(ids), np.concatenate(xy))


def noisy(truth: PointTable, sigma: float, seed=1) -> PointTable:
    rng = np.random.default_rng(seed)
    return PointTable.make(truth.frame, truth.id, truth.xy + rng.normal(0, sigma, truth.xy.shape))


def keyframes(points: PointTable, k: int) -> PointTable:
    return points.select((points.frame - 1) % k == 0)


@pytest.mark.parametrize("k", [5, 10])
def test_keyframe_noise_is_estimated_within_20_percent_and_exact_clicks_give_little(k):
    truth = walkers()
    keys = keyframes(noisy(truth, 8.0), k)
    assert click_spacing(keys.frame, keys.id) == k
    assert np.isnan(estimate_click_noise(keys.frame, keys.id, keys.xy))                      # the dense estimate cannot
    assert estimate_keyframe_noise(keys.frame, keys.id, keys.xy, k) == pytest.approx(8.0, rel=0.2)
    exact = keyframes(truth, k)
    assert estimate_keyframe_noise(exact.frame, exact.id, exact.xy, k) < 2.0
    short = keys.select((keys.id == 1) & (keys.frame <= 10 * k))
    assert np.isnan(estimate_keyframe_noise(short.frame, short.id, short.xy, k))                 # too few runs


def _err(xy: np.ndarray, truth: PointTable) -> float:
    return float(np.linalg.norm(xy - truth.xy, axis=1).mean())


def test_smoother_with_unobserved_propagated_rows_beats_the_noisy_propagation():
    truth = walkers().sorted()
    keys = keyframes(noisy(truth, 8.0), 10)
    prop = propagate_points(keys, "kalman", max_gap=30).sorted()
    assert len(prop) == len(truth) - 9 * 10                           # nothing after each last click
    t = truth.select(np.isin(truth.frame, np.unique(prop.frame)))
    sm, var = smooth_clicks(prop.frame, prop.id, prop.xy, 8.0, observed=prop.conf >= 1.0)
    assert sm.shape == prop.xy.shape
    assert _err(sm, t) < 0.8 * _err(prop.xy, t)
    # every row has a posterior variance below the click noise (the track pools its clicks)
    assert np.all(np.isfinite(var)) and np.all(var > 0) and np.all(var < 8.0 ** 2)


def test_clicks_and_mask_centres_smoothed_together_beat_either_alone():
    truth = walkers().sorted()
    keys = keyframes(noisy(truth, 8.0), 10)
    prop = propagate_points(keys, "kalman", max_gap=30).sorted()
    t = truth.select(np.isin(truth.frame, np.unique(prop.frame)))
    rng = np.random.default_rng(3)
    centres = t.xy + rng.normal(0, 3.0, t.xy.shape)
    bad = rng.random(len(t)) < 0.05                                     # merged masks: far off
    centres[bad] += 40.0
    ok = np.ones(len(t), bool)
    xy, sd = smooth_with_centres(prop.frame, prop.id, prop.xy, 8.0, centres, ok, observed=prop.conf >= 1.0)
    both = _err(xy, t)
    alone = _err(smooth_clicks(prop.frame, prop.id, prop.xy, 8.0, observed=prop.conf >= 1.0)[0], t)
    raw_centres = np.linalg.norm(centres - t.xy, axis=1).mean()
    assert both < 0.7 * min(alone, raw_centres)
    assert sd == pytest.approx(3.0, rel=0.35)


class EchoSegmenter(Segmenter):
    """A 20 x 40 px box centred on the true centre nearest to the prompt (a mask snaps to
    the person wherever on it the click lands), with 2 px of jitter."""

    name = "echo"

    def __init__(self, truth: PointTable):
        self.truth = truth
        self.rng = np.random.default_rng(5)

    def segment(self, image, prompts):
        k = int(image[0, 0, 0]) + 256 * int(image[0, 0, 1])
        here = self.truth.xy[self.truth.frame == k]
        out = []
        for p in prompts:
            c = here[np.argmin(np.linalg.norm(here - p.point, axis=1))] + self.rng.normal(0, 2.0, 2)
            out.append(SegResult(np.array([c[0] - 10, c[1] - 20, c[0] + 10, c[1] + 20], np.float32), 0.9))
        return out


def _frame(k):
    img = np.zeros((700, 800, 3), np.uint8)
    img[0, 0, 0], img[0, 0, 1] = k % 256, k // 256
    return img


def test_tfp_denoises_keyframe_clicks_and_centres_boxes_near_the_truth():
    truth = walkers(n_tracks=6, n_frames=120).sorted()
    keys = keyframes(noisy(truth, 8.0), 10)
    prop = propagate_points(keys, "kalman", max_gap=30).sorted()
    t = truth.select(np.isin(truth.frame, np.unique(prop.frame)))

    def centre_err(cfg):
        tfp = TFP(EchoSegmenter(truth), cfg)
        table = tfp.run(_frame, prop, 800, 700)
        c = table.xywh[:, :2] + table.xywh[:, 2:] / 2
        return np.linalg.norm(c - t.xy, axis=1).mean(), tfp

    before, tb = centre_err(TFPConfig(negatives=False, keyframe_denoise=False, scene_prior="off"))
    after, ta = centre_err(TFPConfig(negatives=False, scene_prior="off", centre_fusion="smooth",
                                     resegment=True, second_fusion=True))
    assert not tb.denoised and ta.denoised and ta.click_spacing == 10
    assert ta.click_noise == pytest.approx(8.0, rel=0.3)
    assert after < 0.5 * before
