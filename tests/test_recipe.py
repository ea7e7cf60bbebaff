"""The training recipe's parts: mosaic samples, copy-paste, the cosine schedule, EMA weights."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from pstrack.errors import PstrackError
from pstrack.labels.targets import FrameLabels
from pstrack.train.augment import Augment, copy_paste, mosaic
from pstrack.train.config import TrainConfig
from pstrack.train.loop import lr_factor, make_ema


def _part(value, points, boxes):
    img = np.full((64, 96, 3), value, np.uint8)
    p = np.asarray(points, np.float32).reshape(-1, 2)
    return img, FrameLabels(p, np.arange(len(p), dtype=np.int64), np.asarray(boxes, np.float32).reshape(-1, 4),
                            np.ones(len(p), np.float32))


def test_mosaic_takes_each_quadrant_from_its_canvas_and_keeps_the_objects_there():
    # every canvas has an object near each corner; quadrant k keeps only canvas k's object in it
    pts = [(10, 10), (80, 10), (10, 50), (80, 50)]
    boxes = [(4, 2, 30, 40), (70, 2, 94, 30), (2, 40, 20, 63), (60, 30, 95, 63)]
    parts = [_part(40 * (k + 1), pts, boxes) for k in range(4)]
    canvas, lab = mosaic(parts, (64, 96), np.random.default_rng(0))
    assert len(lab) == 4
    # the quadrant of each kept point shows the pixels of the canvas it came from
    for (x, y), want in zip(lab.points, (40, 80, 120, 160)):
        assert canvas[int(y), int(x), 0] == want
    # boxes were clipped to their quadrant (the centre the same generator draws)
    rng = np.random.default_rng(0)
    cx, cy = round(rng.uniform(0.25, 0.75) * 96), round(rng.uniform(0.25, 0.75) * 64)
    quads = [(0, 0, cx, cy), (cx, 0, 96, cy), (0, cy, cx, 64), (cx, cy, 96, 64)]
    for b, (x0, y0, x1, y1) in zip(lab.boxes, quads):
        assert x0 <= b[0] <= b[2] <= x1 and y0 <= b[1] <= b[3] <= y1
    assert lab.boxes[0, 2] == min(30, cx) and lab.boxes[3, 0] == max(60, cx)


def test_mosaic_drops_boxes_clipped_to_nothing():
    parts = [_part(10, [(47.5, 31.5)], [(47, 31, 48, 32)]) for _ in range(4)]
    _, lab = mosaic(parts, (64, 96), np.random.default_rng(3))
    assert len(lab) == 1 and lab.box_scores[0] in (0.0, 1.0)


def test_mosaic_probability_is_checked():
    with pytest.raises(PstrackError, match="mosaic_p"):
        Augment(mosaic_p=1.5)


def _source():
    """A 64 x 96 frame with one 20 x 30 px object: a gradient patch (so that position and
    mirroring show), its point at (3, 25) inside the patch, identity 7, box score 0.6."""
    img = np.zeros((64, 96, 3), np.uint8)
    img[10:40, 50:70, 0] = (np.arange(20, dtype=np.uint8) * 10 + 50)[None, :]
    img[10:40, 50:70, 1] = 200
    lab = FrameLabels(np.array([[53.0, 35.0]], np.float32), np.array([7]), np.array([[50, 10, 70, 40]], np.float32),
                      np.array([0.6], np.float32))
    return img, lab


@pytest.mark.parametrize("flip", [0.0, 1.0])
def test_copy_paste_puts_a_cut_out_object_at_a_free_place(flip):
    aug = Augment(scale_range=(1.0, 1.0), hflip_p=flip, copy_paste_p=1.0, copy_paste_max=1)
    canvas = np.full((64, 96, 3), 30, np.uint8)
    own = FrameLabels(np.array([[10.0, 30.0], [80.0, 10.0]], np.float32), np.array([1, 2]),
                      np.array([[0, 5, 25, 60], [0, 0, 0, 0]], np.float32), np.array([1.0, 0.0], np.float32))
    for seed in range(20):
        out, lab = copy_paste(canvas, own, [_source()], aug, np.random.default_rng(seed))
        assert len(lab) == 3
        assert np.array_equal(lab.points[:2], own.points) and lab.ids.tolist() == [1, 2, 7]
        assert lab.box_scores.tolist() == pytest.approx([1.0, 0.0, 0.6])
        x0, y0, x1, y1 = lab.boxes[2]
        assert (x1 - x0, y1 - y0) == (20, 30) and 0 <= x0 and x1 <= 96 and 0 <= y0 and y1 <= 64
        assert x0 >= 25 or y1 <= 5                               # off the first object's box ...
        assert not (x0 <= 80 < x1 and y0 <= 10 < y1)             # ... and the second one's point
        px, py = lab.points[2]
        assert (px - x0, py - y0) == ((20 - 3, 25) if flip else (3, 25))
        patch = out[int(y0):int(y1), int(x0):int(x1)]
        assert (patch[12:18, 8:12, 1] == 200).all()              # the inside is the object's
        gradient = patch[15, 2:18, 0].astype(int)
        assert (np.diff(gradient) < 0).all() if flip else (np.diff(gradient) > 0).all()
        assert patch[0, 0, 1] < 120                              # the edge is blended into the canvas
        rest = out.copy()
        rest[int(y0):int(y1), int(x0):int(x1)] = 30
        assert (rest == 30).all()                                # nothing else changed
    same = [copy_paste(canvas, own, [_source()], aug, np.random.default_rng(5)) for _ in range(2)]
    assert np.array_equal(same[0][0], same[1][0]) and np.array_equal(same[0][1].boxes, same[1][1].boxes)


def test_copy_paste_skips_objects_without_a_box_or_room():
    aug = Augment(scale_range=(1.0, 1.0), copy_paste_p=1.0, copy_paste_max=3)
    img, lab = _source()
    no_box = FrameLabels(lab.points, lab.ids, lab.boxes, np.zeros(1, np.float32))
    canvas = np.zeros((64, 96, 3), np.uint8)
    empty = FrameLabels(np.zeros((0, 2), np.float32), np.zeros(0, np.int64), np.zeros((0, 4), np.float32),
                        np.zeros(0, np.float32))
    out, got = copy_paste(canvas, empty, [(img, no_box)], aug, np.random.default_rng(0))
    assert len(got) == 0 and (out == 0).all()
    full = FrameLabels(np.array([[48.0, 32.0]], np.float32), np.array([1]), np.array([[0, 0, 96, 64]], np.float32),
                       np.ones(1, np.float32))
    out, got = copy_paste(canvas, full, [_source()], aug, np.random.default_rng(0))
    assert len(got) == 1 and (out == 0).all()                    # the canvas has no free place
    with pytest.raises(PstrackError, match="copy_paste_p"):
        Augment(copy_paste_p=-0.1)
    with pytest.raises(PstrackError, match="copy_paste_max"):
        Augment(copy_paste_max=0)


def test_frame_dataset_pastes_objects_only_when_asked(tmp_path):
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.train.datasets import build_frame_dataset

    generate_dataset(tmp_path, num_seqs=1, num_frames=4, num_objects=2, width=96, height=64, seed=0)
    seqs = find_sequences(tmp_path)
    counts = {}
    for p in (0.0, 1.0):
        aug = Augment(hflip_p=0.0, scale_range=(1.0, 1.0), brightness=0, contrast=0, saturation=0, hue=0,
                      copy_paste_p=p, copy_paste_max=2)
        ds = build_frame_dataset(seqs, "box", (64, 96), augment=aug, progress=False)
        counts[p] = [len(ds[i]["ids"]) for i in range(len(ds))]
    assert sum(counts[1.0]) > sum(counts[0.0])
    assert TrainConfig(copy_paste_p=0.5, copy_paste_max=2).augmentation().copy_paste_p == 0.5


def test_cosine_schedule_warms_up_then_decays_to_zero():
    total = 100
    f = [lr_factor(s, total, 0.1, (0.6, 0.9), 0.1, "cosine") for s in range(total)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert f[10] == pytest.approx(1.0) and f[55] == pytest.approx(0.5 * (1 + math.cos(math.pi * 0.5)))
    assert all(a >= b for a, b in itertools.pairwise(f[10:])) and f[-1] < 0.01
    # the step schedule is unchanged by the new argument's default
    assert lr_factor(70, total, 0.1, (0.6, 0.9), 0.1) == pytest.approx(0.1)
    with pytest.raises(PstrackError, match="schedule"):
        TrainConfig(schedule="linear")
    with pytest.raises(PstrackError, match="ema"):
        TrainConfig(ema=1.0)


def test_ema_follows_the_weights_with_a_ramped_decay():
    model = torch.nn.Linear(2, 1, bias=False)
    with torch.no_grad():
        model.weight.fill_(0.0)
    ema = make_ema(model, 0.9)
    ema.update_parameters(model)                      # first update copies
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update_parameters(model)                      # n=1: decay min(0.9, 2/11)
    d = 2 / 11
    assert torch.allclose(ema.module.weight, torch.full((1, 2), 1 - d))
    for _ in range(200):
        ema.update_parameters(model)
    assert torch.allclose(ema.module.weight, torch.ones(1, 2), atol=1e-4)


def test_ugl_laplace_is_weighted_l1_plus_the_log_scale():
    from pstrack.model.losses import box_loss, l1_box_loss

    target = torch.tensor([[10.0, 10.0, 30.0, 50.0], [0.0, 0.0, 10.0, 10.0]])
    pred = target + torch.tensor([[2.0, -4.0, 0.0, 4.0], [1.0, 0.0, 0.0, 0.0]])
    s = torch.tensor([0.9, 0.2])
    eps = 0.1
    b = 1.0 / (s + eps)
    e = torch.tensor([[0.1, 0.1, 0.0, 0.1], [0.1, 0.0, 0.0, 0.0]])
    want = ((e / b[:, None]).sum(1) + 4 * torch.log(2 * b)).mean()
    assert torch.allclose(box_loss("ugl-laplace", pred, target, s, eps), want)
    # the gradient keeps L1's size for small errors: sign(e) / b, per coordinate
    p = pred.clone().requires_grad_(True)
    box_loss("ugl-laplace", p, target, s, eps).backward()
    assert torch.allclose(p.grad[0, 0] * 2 * 20, 1 / b[0])     # mean over 2 boxes, / width 20
    # with every S_joint = 1 - eps it is L1 plus a constant
    ones = torch.full((2,), 1 - eps)
    assert torch.allclose(box_loss("ugl-laplace", pred, target, ones, eps),
                          l1_box_loss(pred, target) + 4 * torch.log(torch.tensor(2.0)))
