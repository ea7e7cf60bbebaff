"""Click-noise estimation and smoothing (pstrack.motion.click_noise) and TFP's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.labels.points import PointTable
from pstrack.motion.click_noise import estimate_click_noise, fuse_centres, smooth_clicks
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.tfp import TFP, TFPConfig


def walkers(n_tracks=6, n_frames=120, seed=0):
    """True centres (pixels) of people walking on gently curving paths, one row per frame."""
    rng = np.random.default_rng(seed)
    frame, ids, xy = [], [], []
    t = np.arange(1, n_frames + 1, dtype=float)
    for i in range(n_tracks):
        x0, y0 = rng.uniform(100, 500, 2)
        vx, vy = rng.uniform(-2, 2, 2)
        path = np.stack([x0 + vx * t + 15 * np.sin(t / 25 + i), y0 + vy * t + 10 * np.cos(t / 30 + i)], 1)
        frame.append(t.astype(int)); ids.append(np.full(n_frames, i + 1)); xy.append(path)
    return PointTable.make(np.concatenate(frame), np.concatenate(ids), np.concatenate(xy))


def estimate(points: PointTable) -> float:
    return estimate_click_noise(points.frame, points.id, points.xy)


def smooth(points: PointTable, noise: float, **kw):
    return smooth_clicks(points.frame, points.id, points.xy, noise, **kw)


def noisy(truth: PointTable, sigma: float, seed=1) -> PointTable:
    rng = np.random.default_rng(seed)
    return PointTable.make(truth.frame, truth.id, truth.xy + rng.normal(0, sigma, truth.xy.shape))


@pytest.mark.parametrize("sigma", [4.0, 16.0, 32.0])
def test_noise_is_estimated_from_the_clicks_within_15_percent(sigma):
    assert estimate(noisy(walkers(), sigma)) == pytest.approx(sigma, rel=0.15)


def test_exact_clicks_on_smooth_paths_estimate_almost_no_noise():
    assert estimate(walkers()) < 0.5


def test_keyframe_clicks_and_propagated_points_give_no_dense_estimate():
    truth = walkers()
    keys = truth.select((truth.frame - 1) % 5 == 0)
    assert np.isnan(estimate(keys))
    # propagated points (conf < 1) between the keyframes are not clicks: TFP leaves them out;
    # the keyframe estimate (tests/test_keyframe_noise.py) finds exact clicks exact
    conf = np.where((truth.frame - 1) % 5 == 0, 1.0, 0.8)
    pts = PointTable.make(truth.frame, truth.id, truth.xy, conf)
    tfp = TFP(EchoSegmenter(), TFPConfig(negatives=False))
    tfp.run(lambda k: np.zeros((600, 700, 3), np.uint8), pts, 700, 600)
    assert tfp.click_spacing == 5 and tfp.click_noise < 1.0 and not tfp.denoised
    off = TFP(EchoSegmenter(), TFPConfig(negatives=False, keyframe_denoise=False))
    off.run(lambda k: np.zeros((600, 700, 3), np.uint8), pts, 700, 600)
    assert np.isnan(off.click_noise) and not off.denoised


def test_smoothing_brings_noisy_clicks_near_the_true_centres_and_keeps_the_rows():
    truth = walkers()
    clicks = noisy(truth, 16.0)
    order = np.random.default_rng(2).permutation(len(clicks))     # any row order
    shuffled = clicks.select(order)
    out, var = smooth(shuffled, 16.0)
    assert out.shape == shuffled.xy.shape and len(var) == len(shuffled)
    before = np.linalg.norm(shuffled.xy - truth.xy[order], axis=1).mean()
    after = np.linalg.norm(out - truth.xy[order], axis=1).mean()
    assert before > 18 and after < 0.4 * before
    assert np.all(var > 0) and np.all(var < 16.0 ** 2)             # the smoother knows it gained


def test_fusion_weighs_two_centre_estimates_by_their_variances():
    rng = np.random.default_rng(3)
    truth = rng.uniform(0, 500, (4000, 2))
    smoothed = truth + rng.normal(0, 6.0, truth.shape)               # variance 36, known
    other = truth + rng.normal(0, 3.0, truth.shape)                  # variance 9, to be found
    ok = np.ones(len(truth), bool)
    ok[:10] = False
    fused, w = fuse_centres(smoothed, np.full(len(truth), 36.0), other, ok)
    assert w == pytest.approx(9 / (9 + 36), abs=0.05)
    np.testing.assert_array_equal(fused[:10], smoothed[:10].astype(np.float32))
    err = lambda a: np.linalg.norm(a[10:] - truth[10:], axis=1).mean()
    assert err(fused) < err(other) < err(smoothed)
    assert fuse_centres(smoothed, np.full(len(truth), 36.0), other, np.zeros(len(truth), bool))[1] == 1.0


def test_smoothing_is_exact_on_straight_constant_speed_tracks_and_splits_at_gaps():
    f = np.r_[np.arange(1, 21), np.arange(80, 100)]                 # a 60-frame gap
    xy = np.stack([10.0 + 3 * f, 50.0 - 1 * f], 1)
    xy[20:] += 200                                                   # a jump across the gap
    pts = PointTable.make(f, np.ones(len(f)), xy)
    out, _ = smooth(pts, 8.0, max_gap=30)
    np.testing.assert_allclose(out, xy, atol=1e-2)


def test_smoothed_points_stay_in_the_image():
    truth = walkers(n_tracks=1)
    edge = PointTable.make(truth.frame, truth.id, np.c_[np.full(len(truth), 1.0), truth.xy[:, 1]])
    out, _ = smooth(noisy(edge, 10.0), 10.0, width=640, height=480)
    assert out[:, 0].min() >= 0 and out[:, 1].max() <= 479


class EchoSegmenter(Segmenter):
    """A 20 x 40 px box centred on whatever positive point it is prompted with."""

    name = "echo"

    def __init__(self):
        self.points = []

    def segment(self, image, prompts):
        out = []
        for p in prompts:
            self.points.append(np.asarray(p.point, float))
            x, y = p.point
            out.append(SegResult(np.array([x - 10, y - 20, x + 10, y + 20], np.float32), 0.9))
        return out


def _centre_error(table, truth):
    c = table.xywh[:, :2] + table.xywh[:, 2:] / 2
    return np.linalg.norm(c - truth.xy, axis=1).mean()


def test_tfp_smooths_noisy_clicks_and_leaves_exact_ones_alone():
    truth = walkers(n_tracks=3, n_frames=60).sorted()      # TFP returns rows by frame, id
    frame = lambda k: np.zeros((600, 700, 3), np.uint8)
    exact = TFP(EchoSegmenter(), TFPConfig(negatives=False))
    exact_table = exact.run(frame, truth, 700, 600)
    assert not exact.denoised and exact.click_noise < 0.5
    off = TFP(EchoSegmenter(), TFPConfig(negatives=False, denoise="off")).run(frame, truth, 700, 600)
    np.testing.assert_array_equal(exact_table.xywh, off.xywh)        # exact clicks: unchanged

    clicks = noisy(truth, 16.0)
    raw = TFP(EchoSegmenter(), TFPConfig(negatives=False, denoise="off")).run(frame, clicks, 700, 600)
    tfp = TFP(EchoSegmenter(), TFPConfig(negatives=False))
    smoothed = tfp.run(frame, clicks, 700, 600)
    assert tfp.denoised and tfp.click_noise == pytest.approx(16.0, rel=0.25)
    assert _centre_error(smoothed, truth) < 0.5 * _centre_error(raw, truth)
    given = TFP(EchoSegmenter(), TFPConfig(negatives=False, click_noise_px=16.0))
    given.run(frame, clicks, 700, 600)
    assert given.denoised and given.click_noise == 16.0


def test_tfp_config_rejects_bad_denoise_settings():
    with pytest.raises(ValueError, match="denoise"):
        TFPConfig(denoise="maybe")
    with pytest.raises(ValueError, match="click_noise_px"):
        TFPConfig(click_noise_px=-1.0)
