"""The training recipe's parts: mosaic samples, the cosine schedule, EMA weights."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from pstrack.errors import PstrackError
from pstrack.labels.targets import FrameLabels
from pstrack.train.augment import Augment, mosaic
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
