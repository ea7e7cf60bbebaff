"""Losses against hand-computed numbers; UGL down-weights low-score boxes; float32 under bf16."""

import math

import pytest
import torch

from pstrack.model.losses import (
    box_loss,
    focal_heatmap_loss,
    giou_box_loss,
    id_loss,
    l1_box_loss,
    normalised_box_error,
    ugl_loss,
)

# box 1: pred (0, 0, 10, 20), target (1, 2, 11, 18): w = 10, h = 16,
#        e = (-1/10, -2/16, -1/10, 2/16) = (-0.1, -0.125, -0.1, 0.125)
#        |e|^2 = 0.01 + 0.015625 + 0.01 + 0.015625 = 0.05125, sum|e| = 0.45
# box 2: pred (0, 0, 20, 20), target (0, 0, 10, 10): w = h = 10, e = (0, 0, 1, 1)
#        |e|^2 = 2, sum|e| = 2
PRED = torch.tensor([[0.0, 0.0, 10.0, 20.0], [0.0, 0.0, 20.0, 20.0]])
TARGET = torch.tensor([[1.0, 2.0, 11.0, 18.0], [0.0, 0.0, 10.0, 10.0]])


def test_normalised_error_by_hand():
    e = normalised_box_error(PRED, TARGET)
    assert e.flatten().tolist() == pytest.approx([-0.1, -0.125, -0.1, 0.125, 0.0, 0.0, 1.0, 1.0])


def test_ugl_by_hand():
    # eps = 0.1; box 1: S = 0.9 -> sigma = 1/(0.9+0.1) = 1:
    #   0.05125 / (2*1) + 0.5*log(1) = 0.025625
    # box 2: S = 0.4 -> sigma = 1/0.5 = 2, sigma^2 = 4:
    #   2 / (2*4) + 0.5*log(4) = 0.25 + 0.693147 = 0.943147
    # mean = (0.025625 + 0.943147) / 2 = 0.484386
    loss = ugl_loss(PRED, TARGET, torch.tensor([0.9, 0.4]), eps=0.1)
    assert loss.item() == pytest.approx((0.025625 + 0.25 + math.log(2.0)) / 2, rel=1e-6)
    assert loss.item() == pytest.approx(0.484386, abs=1e-6)


def test_ugl_clamps_negative_scores_to_zero():
    # S = -1 -> 0: sigma = 1/0.1 = 10, sigma^2 = 100: 2/200 + 0.5*log(100) = 0.01 + 2.302585
    loss = ugl_loss(PRED[1:], TARGET[1:], torch.tensor([-1.0]), eps=0.1)
    assert loss.item() == pytest.approx(0.01 + math.log(10.0), rel=1e-6)


def test_low_score_box_gets_less_gradient():
    # the same error for both boxes; the gradient of |e|^2 (S+eps)^2 / 2 scales with (S+eps)^2
    target = torch.tensor([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 10.0]])
    pred = torch.tensor([[2.0, 1.0, 12.0, 9.0], [2.0, 1.0, 12.0, 9.0]], requires_grad=True)
    ugl_loss(pred, target, torch.tensor([0.9, 0.1]), eps=0.1).backward()
    g_high, g_low = pred.grad.norm(dim=1).tolist()
    assert g_low < g_high
    assert g_low / g_high == pytest.approx((0.1 + 0.1) ** 2 / (0.9 + 0.1) ** 2, rel=1e-5)


def test_ugl_same_relative_error_same_loss_any_size():
    small_t = torch.tensor([[0.0, 0.0, 10.0, 20.0]])
    big_t = small_t * 10
    small_p = small_t + torch.tensor([[1.0, 2.0, -1.0, 0.0]])
    big_p = big_t + torch.tensor([[10.0, 20.0, -10.0, 0.0]])
    s = torch.tensor([0.7])
    assert ugl_loss(small_p, small_t, s).item() == pytest.approx(ugl_loss(big_p, big_t, s).item())


def test_l1_by_hand():
    # mean(0.45, 2) = 1.225
    assert l1_box_loss(PRED, TARGET).item() == pytest.approx(1.225, rel=1e-6)


def test_giou_by_hand():
    # pred (0,0,2,2), target (1,1,3,3): inter 1, union 4+4-1 = 7, IoU = 1/7,
    # enclosing (0,0,3,3) area 9: GIoU = 1/7 - (9-7)/9 = -0.0793651; loss = 1.0793651
    loss = giou_box_loss(torch.tensor([[0.0, 0.0, 2.0, 2.0]]), torch.tensor([[1.0, 1.0, 3.0, 3.0]]))
    assert loss.item() == pytest.approx(1 - (1 / 7 - 2 / 9), rel=1e-5)


def test_giou_weights_scale_each_box_by_its_score():
    # box 0 as above (loss 1.0793651), box 1 exact (loss 0): weights 0.5 / 1 -> mean(0.54, 0);
    # weights of 1 give the unweighted loss; scores above 1 count as 1
    pred = torch.tensor([[0.0, 0.0, 2.0, 2.0], [5.0, 5.0, 9.0, 9.0]])
    tgt = torch.tensor([[1.0, 1.0, 3.0, 3.0], [5.0, 5.0, 9.0, 9.0]])
    one = 1 - (1 / 7 - 2 / 9)
    assert giou_box_loss(pred, tgt, torch.tensor([0.5, 1.0])).item() == pytest.approx(one / 4, rel=1e-5)
    assert giou_box_loss(pred, tgt, torch.ones(2)).item() == pytest.approx(giou_box_loss(pred, tgt).item())
    assert giou_box_loss(pred, tgt, torch.tensor([2.0, 0.0])).item() == pytest.approx(one / 2, rel=1e-5)


def test_box_loss_dispatch_and_empty():
    s = torch.tensor([1.0, 1.0])
    assert box_loss("l1", PRED, TARGET, s).item() == pytest.approx(1.225, rel=1e-6)
    with pytest.raises(ValueError):
        box_loss("iou", PRED, TARGET, s)
    for kind in ("ugl", "l1", "giou"):
        empty = torch.zeros(0, 4, requires_grad=True)
        loss = box_loss(kind, empty, torch.zeros(0, 4), torch.zeros(0))
        assert loss.item() == 0.0
        loss.backward()


def test_focal_by_hand():
    # logits 0 -> p = 0.5 at both cells; target (1, 0.5).
    # positive: -(1-0.5)^2 * log(0.5) = 0.25 * 0.693147 = 0.173287
    # negative: -(1-0.5)^4 * 0.5^2 * log(0.5) = 0.0625 * 0.25 * 0.693147 = 0.010830
    # sum / 1 positive = 0.184117
    loss = focal_heatmap_loss(torch.zeros(1, 1, 1, 2), torch.tensor([[[[1.0, 0.5]]]]))
    assert loss.item() == pytest.approx(0.25 * math.log(2) * (1 + 0.0625), rel=1e-6)


def test_focal_no_positive_normalises_by_one():
    # logit log(3) -> p = 0.75 at a target-0 cell: -(1)^4 * 0.75^2 * log(0.25) = 0.5625*1.386294
    loss = focal_heatmap_loss(torch.full((1, 1, 1, 1), math.log(3.0)), torch.zeros(1, 1, 1, 1))
    assert loss.item() == pytest.approx(0.5625 * math.log(4.0), rel=1e-5)


def test_id_loss_by_hand_ignores_minus_one():
    # row 0: logits (0, 0), id 0 -> log 2; row 1 has id -1 and is skipped
    logits = torch.tensor([[0.0, 0.0], [5.0, -5.0]], requires_grad=True)
    loss = id_loss(logits, torch.tensor([0, -1]))
    assert loss.item() == pytest.approx(math.log(2.0), rel=1e-6)
    loss.backward()
    assert logits.grad[1].abs().sum().item() == 0.0
    none = id_loss(logits, torch.tensor([-1, -1]))
    assert none.item() == 0.0


def test_losses_are_float32_under_bf16_autocast():
    pred = PRED.clone().requires_grad_(True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        p = pred * 1.0
        out = [ugl_loss(p.bfloat16(), TARGET.bfloat16(), torch.tensor([0.9, 0.4])),
               l1_box_loss(p.bfloat16(), TARGET), giou_box_loss(p.bfloat16(), TARGET),
               focal_heatmap_loss(torch.zeros(1, 1, 2, 2, dtype=torch.bfloat16),
                                  torch.ones(1, 1, 2, 2)),
               id_loss(torch.zeros(2, 3, dtype=torch.bfloat16), torch.tensor([0, 2]))]
    assert all(o.dtype == torch.float32 for o in out)
    assert out[0].item() == pytest.approx(0.484386, abs=1e-6)     # PRED, TARGET exact in bf16
    sum(out).backward()
    assert torch.isfinite(pred.grad).all()
