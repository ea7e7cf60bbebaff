"""TFP: negatives, the Kalman prior (hand-worked numbers), S_joint, failures, the offline
smoother and an end-to-end run with GrabCut on drawn frames. The tests of the loop's
mechanics write the segmenter's or the prior's box as it is (``width_scale=1.0``); the
width calibration has its own test."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.boxes import iou_pairs
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.labels.points import PointTable
from pstrack.motion.kalman import KalmanBoxFilter, xyxy_to_xyah
from pstrack.pseudo.scoring import joint_score
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.segmenters.grabcut import GrabCutSegmenter
from pstrack.pseudo.tfp import TFP, TFPConfig, centre_on, choose_negatives, scale_widths


class ScriptedSegmenter(Segmenter):
    """Returns boxes from a table ``{(frame, point x): (box or None, score)}`` and records
    every prompt it was given."""

    name = "scripted"

    def __init__(self, answer):
        self.answer = answer
        self.calls = []
        self.frame_no = None

    def segment(self, image, prompts):
        k = int(image[0, 0, 0])            # the frame number is written in the image
        self.calls.append((k, prompts))
        out = []
        for p in prompts:
            box, score = self.answer(k, p)
            out.append(SegResult(None if box is None else np.asarray(box, np.float32), score))
        return out


def frames_by_number(k):
    img = np.zeros((200, 300, 3), np.uint8)
    img[0, 0, 0] = k
    return img


# -- negatives -------------------------------------------------------------------------
def test_negatives_are_the_neighbours_within_tau_nearest_first():
    xy = np.array([[100, 100], [130, 100], [100, 150], [300, 100], [100, 105]], np.float32)
    neg = choose_negatives(xy, 0, tau_dist=60)
    np.testing.assert_allclose(neg, [[100, 105], [130, 100], [100, 150]])
    neg = choose_negatives(xy, 0, tau_dist=60, max_negatives=2)
    np.testing.assert_allclose(neg, [[100, 105], [130, 100]])
    assert len(choose_negatives(xy, 3, tau_dist=60)) == 0
    # exactly tau away is not nearer than tau
    assert len(choose_negatives(np.array([[0, 0], [50, 0]]), 0, tau_dist=50)) == 0


def test_a_neighbour_on_the_targets_body_is_not_a_negative():
    xy = np.array([[100, 100], [104, 120], [125, 100]], np.float32)
    prior = np.array([80, 40, 120, 160], np.float32)      # 40 x 120 around the target
    # (104, 120) lies in the central half of the prior box: on the target's body
    neg = choose_negatives(xy, 0, tau_dist=80, prior_box=prior, core=0.5)
    np.testing.assert_allclose(neg, [[125, 100]])
    # without prior both count
    assert len(choose_negatives(xy, 0, tau_dist=80)) == 2


# -- the Kalman prior ---------------------------------------------------------------------
def test_kalman_initiate_predict_update_by_hand():
    kf = KalmanBoxFilter()
    # h = 100: initiate std pos 2*h/20 = 10, vel 10*h/160 = 6.25
    mean, cov = kf.initiate(np.array([[10.0, 20.0, 0.5, 100.0]]))
    np.testing.assert_allclose(mean[0], [10, 20, 0.5, 100, 0, 0, 0, 0])
    assert cov[0, 0, 0] == pytest.approx(100.0)
    assert cov[0, 4, 4] == pytest.approx(6.25 ** 2)
    mean, cov = kf.predict(mean, cov)
    # P_xx = 100 + 39.0625 (velocity) + Q (h/20)^2 = 25  -> 164.0625; cross term 39.0625
    assert cov[0, 0, 0] == pytest.approx(164.0625)
    assert cov[0, 0, 4] == pytest.approx(39.0625)
    mean, cov = kf.update(mean, cov, np.array([[12.0, 20.0, 0.5, 100.0]]))
    # S = 164.0625 + R (h/20)^2 = 25 -> 189.0625; gain 164.0625 / 189.0625
    gain = 164.0625 / 189.0625
    assert mean[0, 0] == pytest.approx(10 + 2 * gain)
    assert mean[0, 4] == pytest.approx(2 * 39.0625 / 189.0625)     # velocity learns too
    assert mean[0, 1] == pytest.approx(20.0)


def test_causal_prior_is_the_kalman_prediction_and_feeds_back():
    # one track, boxes at frames 1, 2; the prior of frame 2 is the prediction from 1,
    # the prior of frame 3 the prediction after the update with frame 2's box
    boxes = {1: [75, 150 - 50, 125, 150 + 50], 2: [77, 100, 127, 200], 3: [79, 100, 129, 200]}
    seg = ScriptedSegmenter(lambda k, p: (boxes[k], 0.9))
    pts = PointTable.make([1, 2, 3], [7, 7, 7], [[100, 150], [102, 150], [104, 150]])
    cfg = TFPConfig(mode="causal", recentre=False, negatives=False, width_scale=1.0)
    table = TFP(seg, cfg).run(frames_by_number, pts, 300, 200)
    prompts = {k: p for k, p in seg.calls}
    assert prompts[1][0].box is None                     # first appearance: no prior
    np.testing.assert_allclose(prompts[2][0].box, boxes[1], atol=1e-4)   # zero velocity
    kf = KalmanBoxFilter()
    m, c = kf.initiate(xyxy_to_xyah(np.array([boxes[1]], float)))
    m, c = kf.predict(m, c)
    m, c = kf.update(m, c, xyxy_to_xyah(np.array([boxes[2]], float)))
    m, c = kf.predict(m, c)
    cx = 100 + 2 * 164.0625 / 189.0625 + 2 * 39.0625 / 189.0625   # hand: update + one step of velocity
    assert m[0, 0] == pytest.approx(cx)
    assert (prompts[3][0].box[0] + prompts[3][0].box[2]) / 2 == pytest.approx(cx, abs=1e-3)
    # the causal variant writes the segmentation box; IoU with the prior goes in the file
    np.testing.assert_allclose(table.xyxy[1], boxes[2], atol=0.01)
    assert table.iou_prior[1] == pytest.approx(float(iou_pairs(np.array([boxes[2]]), prompts[2][0].box[None])[0]), abs=1e-4)


# -- S_joint ----------------------------------------------------------------------------
def test_joint_score_formula():
    s = joint_score([0.5, 0.8, 1.0], [1.0, 0.25, 0.9], alpha=0.6, beta=0.3, has_prior=[True, True, False],
                    no_prior_iou=0.5)
    np.testing.assert_allclose(s, [0.5 * 0.9, 0.8 * (0.6 * 0.25 + 0.3), 1.0 * (0.6 * 0.5 + 0.3)], rtol=1e-6)
    assert joint_score([1.0], [1.0], alpha=2.0, beta=1.0)[0] == 1.0          # clipped


def test_written_score_is_s_joint_of_s_seg_and_iou_with_prior():
    box = [90, 100, 110, 200]
    seg = ScriptedSegmenter(lambda k, p: ([90, 100 + k, 110, 200 + k], 0.6))
    pts = PointTable.make([1, 2, 3, 4], [1, 1, 1, 1], [[100, 151], [100, 152], [100, 153], [100, 154]])
    cfg = TFPConfig(alpha=0.7, beta=0.25, recentre=False, negatives=False, width_scale=1.0)
    table = TFP(seg, cfg).run(frames_by_number, pts, 300, 300)
    assert len(table) == 4
    np.testing.assert_allclose(table.xywh[:, 2:], [[box[2] - box[0], box[3] - box[1]]] * 4, atol=1e-3)
    assert np.all(table.iou_prior > 0.9)               # the 1 px/frame drift is what the prior foresees
    np.testing.assert_allclose(table.score, 0.6 * (0.7 * table.iou_prior + 0.25), atol=2e-4)
    np.testing.assert_allclose(table.s_seg, 0.6, atol=1e-4)


def test_a_propagated_points_confidence_scales_its_score():
    seg = ScriptedSegmenter(lambda k, p: ([90, 100 + k, 110, 200 + k], 0.6))
    xy = [[100, 151], [100, 152], [100, 153], [100, 154]]
    cfg = TFPConfig(recentre=False, negatives=False)
    clicked = TFP(seg, cfg).run(frames_by_number, PointTable.make([1, 2, 3, 4], [1] * 4, xy), 300, 300)
    conf = np.array([1.0, 0.9, 0.8, 1.0], np.float32)
    mixed = TFP(seg, cfg).run(frames_by_number, PointTable.make([1, 2, 3, 4], [1] * 4, xy, conf), 300, 300)
    np.testing.assert_allclose(mixed.score, clicked.score * conf, rtol=1e-6)
    np.testing.assert_array_equal(mixed.xywh, clicked.xywh)


# -- failures ---------------------------------------------------------------------------
def test_failed_masks_fall_back_to_the_prior_or_score_zero():
    def answer(k, p):
        if p.point[0] > 200:                  # track 2 never segments
            return None, 0.0
        if k == 3:                            # track 1 fails on frame 3 only
            return None, 0.0
        return [80, 100, 120, 200], 0.8
    seg = ScriptedSegmenter(answer)
    pts = PointTable.make([1, 2, 3, 4, 1], [1, 1, 1, 1, 2],
                          [[100, 150], [100, 150], [100, 150], [100, 150], [250, 60]])
    cfg = TFPConfig(fail_score=0.05, negatives=False, width_scale=1.0)
    table = TFP(seg, cfg).run(frames_by_number, pts, 300, 300)
    t1 = table.select(table.id == 1)
    f3 = t1.select(t1.frame == 3)
    assert f3.score[0] == pytest.approx(0.05) and f3.s_seg[0] == 0
    np.testing.assert_allclose(f3.xyxy[0], [80, 100, 120, 200], atol=1.0)   # the smoothed prior
    t2 = table.select(table.id == 2)
    assert t2.score[0] == 0 and np.all(t2.xywh[0, 2:] == 0)             # zero box at the point
    np.testing.assert_allclose(t2.xywh[0, :2], [250, 60])
    # an absurd (image-sized) box is a failure too
    seg = ScriptedSegmenter(lambda k, p: ([0, 0, 300, 300], 0.9))
    table = TFP(seg, TFPConfig(prior=False)).run(frames_by_number, PointTable.make([1], [1], [[10, 10]]), 300, 300)
    assert table.score[0] == 0


def test_offline_smoother_fills_gaps_and_rejects_one_frame_outliers():
    sizes = {k: (40, 100) for k in range(1, 21)}
    sizes[10] = (200, 190)            # one absurdly large mask
    def answer(k, p):
        if k in (5, 6):
            return None, 0.0
        w, h = sizes[k]
        x, y = p.point
        return [x - w / 2, y - h / 2, x + w / 2, y + h / 2], 0.8
    seg = ScriptedSegmenter(answer)
    n = 20
    pts = PointTable.make(np.arange(1, n + 1), np.ones(n), np.stack([100 + 2 * np.arange(n), np.full(n, 150)], 1))
    table = TFP(seg, TFPConfig(negatives=False, width_scale=1.0)).run(frames_by_number, pts, 400, 300)
    wh = table.xywh[:, 2:]
    np.testing.assert_allclose(wh, np.tile([40, 100], (n, 1)), atol=1.0)
    np.testing.assert_allclose(table.xywh[:, :2] + wh / 2, pts.xy, atol=1e-3)   # centred on the points
    assert table.score[9] < table.score[8]           # the outlier frame scores lower
    assert np.all(table.score[[4, 5]] == pytest.approx(TFPConfig().fail_score))


# -- end to end with GrabCut on drawn frames ----------------------------------------------
def drawn_sequence(n=16, seed=0):
    """Two figures (a head, a body, legs in different colours) walking on a static
    textured background; returns frames(k), gt boxes {(k, id): xyxy} and points."""
    rng = np.random.default_rng(seed)
    h, w = 160, 240
    bg = (rng.normal(120, 12, (h, w, 3))).clip(0, 255).astype(np.uint8)
    frames, gt, rows = {}, {}, []
    for k in range(1, n + 1):
        img = bg.copy()
        for tid, (x0, y0, vx, col) in enumerate([(40, 40, 4, (200, 40, 40)), (170, 50, -3, (30, 60, 200))], 1):
            x = x0 + vx * (k - 1)
            img[y0:y0 + 12, x + 6:x + 18] = (230, 190, 160)        # head
            img[y0 + 12:y0 + 50, x:x + 24] = col                   # body
            img[y0 + 50:y0 + 80, x + 2:x + 22] = (20, 20, 20)      # legs
            gt[(k, tid)] = np.array([x, y0, x + 24, y0 + 80], np.float32)
            rows.append((k, tid, x + 12, y0 + 40))
        frames[k] = img
    r = np.array(rows, float)
    return frames.__getitem__, gt, PointTable.make(r[:, 0], r[:, 1], r[:, 2:])


def test_offline_tfp_with_grabcut_beats_naive_on_drawn_figures():
    from pstrack.data.motio import MotTable
    from pstrack.pseudo.background import median_background

    frame, gt, pts = drawn_sequence()
    keys = sorted(gt)
    gt_table = MotTable(np.array([k for k, _ in keys]), np.array([i for _, i in keys]),
                        np.array([[*gt[k][:2], *(gt[k][2:] - gt[k][:2])] for k in keys], np.float32),
                        np.ones(len(keys), np.float32), np.zeros((len(keys), 0)), np.zeros(len(keys), np.int64))
    seg = GrabCutSegmenter()
    seg.set_background(median_background([frame(k) for k in range(1, 17)]))
    naive = TFP(seg, TFPConfig(prior=False, negatives=False, recentre=False)).run(frame, pts, 240, 160)
    tfp = TFP(seg, TFPConfig()).run(frame, pts, 240, 160)
    q_naive, q_tfp = pseudo_quality(naive, gt_table), pseudo_quality(tfp, gt_table)
    assert q_tfp["mean_iou"] > 0.8
    assert q_tfp["mean_iou"] > q_naive["mean_iou"]
    # deterministic
    again = TFP(seg, TFPConfig()).run(frame, pts, 240, 160)
    np.testing.assert_array_equal(again.xywh, tfp.xywh)


def test_centre_on_keeps_size():
    b = centre_on(np.array([0, 0, 10, 20], np.float32), np.array([50, 60], np.float32))
    np.testing.assert_allclose(b, [45, 50, 55, 70])


def test_width_scale_narrows_the_written_boxes_only():
    seg = ScriptedSegmenter(lambda k, p: ([90, 100 + k, 110, 200 + k], 0.6))
    pts = PointTable.make([1, 2, 3, 4], [1, 1, 1, 1], [[100, 151], [100, 152], [100, 153], [100, 154]])
    plain = TFP(seg, TFPConfig(negatives=False, width_scale=1.0)).run(frames_by_number, pts, 300, 300)
    narrow = TFP(seg, TFPConfig(negatives=False, width_scale=0.9)).run(frames_by_number, pts, 300, 300)
    np.testing.assert_allclose(narrow.xywh[:, 2], plain.xywh[:, 2] * 0.9, rtol=1e-5)     # 20 px -> 18
    np.testing.assert_allclose(narrow.xywh[:, 3], plain.xywh[:, 3])                     # heights kept
    np.testing.assert_allclose(narrow.xywh[:, 0] + narrow.xywh[:, 2] / 2,               # same centres
                               plain.xywh[:, 0] + plain.xywh[:, 2] / 2, atol=1e-4)
    np.testing.assert_array_equal(narrow.score, plain.score)                           # scores unchanged
    np.testing.assert_array_equal(narrow.iou_prior, plain.iou_prior)
    # by hand, clipped to the image
    np.testing.assert_allclose(scale_widths(np.array([[10, 0, 30, 50], [0, 0, 10, 5]], np.float32), 1.5, 25),
                               [[5, 0, 25, 50], [0, 0, 12.5, 5]])
    for bad in (0.0, -1.0, 2.5):
        with pytest.raises(ValueError, match="width_scale"):
            TFPConfig(width_scale=bad)


def test_config_rejects_unknown_modes():
    with pytest.raises(ValueError):
        TFPConfig(mode="sideways")
    with pytest.raises(ValueError):
        TFPConfig(fuse="max")
