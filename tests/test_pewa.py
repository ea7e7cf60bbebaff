"""Point heat-maps and PEWA: values, per-frame independence, masks, training-only use."""

import math

import pytest
import torch

from pstrack.errors import PstrackError
from pstrack.model.detector import DetectorConfig, PointDetector
from pstrack.model.heatmap import gaussian_heatmap, pad_points, point_cells
from pstrack.model.pewa import PEWA
from pstrack.model.wavelets import dwt2, idwt2

TINY = dict(backbone="resnet18", head_channels=16, embed_dim=8, num_ids=4)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_pad_points_mask_and_values():
    pts, valid = pad_points([torch.tensor([[1.0, 2.0]]), torch.zeros(0, 2),
                             torch.tensor([[3.0, 4.0], [5.0, 6.0]])])
    assert pts.shape == (3, 2, 2)
    assert valid.tolist() == [[True, False], [False, False], [True, True]]
    assert pts[2].tolist() == [[3.0, 4.0], [5.0, 6.0]]


def test_heatmap_values_by_hand():
    # stride 8: pixel (44, 20) -> cell coordinate (44/8 - 0.5, 20/8 - 0.5) = (5.0, 2.0)
    pts = torch.tensor([[[44.0, 20.0], [0.0, 0.0]]])
    valid = torch.tensor([[True, False]])                  # the second point is padding
    g = gaussian_heatmap(pts, valid, (6, 8), 8, sigma=2.0)
    assert g.shape == (1, 1, 6, 8)
    assert g[0, 0, 2, 5].item() == pytest.approx(1.0)
    # cell (row 3, col 7): d^2 = 1 + 4 = 5 -> exp(-5 / 8)
    assert g[0, 0, 3, 7].item() == pytest.approx(math.exp(-5 / 8), rel=1e-6)
    # the padding point at (0, 0) must not show: cell (0, 0) is d^2 = 25 + 4 from the point
    assert g[0, 0, 0, 0].item() == pytest.approx(math.exp(-29 / 8), rel=1e-5)


def test_heatmap_snap_and_elliptical_sigma():
    # pixel (13, 6) at stride 4 lies in cell (col 3, row 1); snapped peak is exactly 1 there
    pts = torch.tensor([[[13.0, 6.0]]])
    cells = point_cells(pts, 4, (5, 6))
    assert cells.tolist() == [[[3, 1]]]
    g = gaussian_heatmap(pts, torch.tensor([[True]]), (5, 6), 4,
                         sigma=torch.tensor([[[1.0, 2.0]]]), snap=True)
    assert g[0, 0, 1, 3].item() == 1.0
    # one cell right: exp(-1 / (2 * 1^2)); one cell down: exp(-1 / (2 * 2^2))
    assert g[0, 0, 1, 4].item() == pytest.approx(math.exp(-0.5))
    assert g[0, 0, 2, 3].item() == pytest.approx(math.exp(-0.125))


def test_heatmap_max_over_points_and_empty_frames():
    pts, valid = pad_points([torch.tensor([[4.0, 4.0], [28.0, 4.0]]), torch.zeros(0, 2)])
    g = gaussian_heatmap(pts, valid, (4, 8), 4, sigma=1.0, snap=True)
    assert g[0, 0, 1, 1].item() == 1.0 and g[0, 0, 1, 7].item() == 1.0
    assert g[1].abs().sum().item() == 0.0
    assert gaussian_heatmap(torch.zeros(2, 0, 2), torch.zeros(2, 0, dtype=torch.bool),
                            (3, 3), 4, 1.0).shape == (2, 1, 3, 3)


def _points(batch):
    return pad_points(batch)


@pytest.mark.parametrize("mask", ["channel", "subband"])
@pytest.mark.parametrize("size", [(8, 10), (9, 7)])
def test_pewa_shapes(mask, size):
    torch.manual_seed(0)
    mod = PEWA(12, sigma=3.0, mask=mask)
    x = torch.randn(2, 12, *size)
    pts, valid = _points([torch.tensor([[20.0, 30.0]]), torch.tensor([[5.0, 5.0], [60, 40]])])
    y = mod(x, pts, valid, stride=8)
    assert y.shape == x.shape and torch.isfinite(y).all()
    k = 12 if mask == "channel" else 3
    heat = mod.heatmap(pts, valid, size, 8)
    assert heat.shape == (2, 1, (size[0] + 1) // 2, (size[1] + 1) // 2)
    assert mod.excitation(heat).shape == (2, k) + heat.shape[-2:]


def test_pewa_formula_with_saturated_masks():
    torch.manual_seed(0)
    x = torch.randn(1, 4, 8, 8)
    pts, valid = _points([torch.tensor([[16.0, 16.0]])])
    mod = PEWA(4)
    with torch.no_grad():
        mod.phi[2].weight.zero_()
        mod.phi[2].bias.fill_(50.0)             # sigmoid -> 1: X_hat = IDWT(DWT(X)) + X = 2X
        assert torch.allclose(mod(x, pts, valid, 8), 2 * x, atol=1e-5)
        mod.phi[2].bias.fill_(-50.0)            # sigmoid -> 0: only the low band comes back
        ll, high = dwt2(x)
        expect = idwt2(ll, torch.zeros_like(high), (8, 8)) + x
        assert torch.allclose(mod(x, pts, valid, 8), expect, atol=1e-5)


def test_channel_mask_differs_per_channel_subband_mask_per_band():
    torch.manual_seed(3)
    x = torch.randn(1, 5, 8, 8)
    pts, valid = _points([torch.tensor([[20.0, 20.0]])])
    for mask, axis_len in (("channel", 5), ("subband", 3)):
        mod = PEWA(5, mask=mask)
        m = mod.excitation(mod.heatmap(pts, valid, (8, 8), 8))
        assert m.shape[1] == axis_len
        assert not torch.allclose(m[:, 0], m[:, 1])


def test_frames_are_modulated_by_their_own_points():
    torch.manual_seed(4)
    mod = PEWA(6)
    x = torch.randn(2, 6, 12, 12)
    a = pad_points([torch.tensor([[10.0, 10.0]]), torch.tensor([[80.0, 20.0]])])
    b = pad_points([torch.tensor([[10.0, 10.0]]), torch.tensor([[20.0, 80.0], [50, 50]])])
    ya, yb = mod(x, *a, stride=8), mod(x, *b, stride=8)
    assert torch.equal(ya[0], yb[0])                # frame 0 unchanged
    assert not torch.allclose(ya[1], yb[1])         # frame 1 follows its points


def test_bad_mask_or_sigma():
    with pytest.raises(PstrackError):
        PEWA(4, mask="both")
    with pytest.raises(PstrackError):
        PEWA(4, sigma=0)


def test_pewa_under_bf16_autocast_with_grad():
    torch.manual_seed(5)
    mod = PEWA(8)
    x = torch.randn(2, 8, 9, 12, requires_grad=True)
    pts, valid = _points([torch.tensor([[30.0, 30.0]]), torch.zeros(0, 2)])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = mod(x, pts, valid, 16)
    assert y.shape == x.shape and torch.isfinite(y.float()).all()
    y.float().sum().backward()
    assert mod.phi[0].weight.grad is not None and torch.isfinite(mod.phi[0].weight.grad).all()


# ---------------------------------------------------------------- in the detector
def _batch():
    images = torch.rand(2, 3, 64, 96)
    targets = [
        {"points": torch.tensor([[20.0, 30.0], [70.0, 20.0]]), "ids": torch.tensor([0, 1]),
         "boxes": torch.tensor([[10.0, 10.0, 30.0, 50.0], [60.0, 5.0, 80.0, 40.0]]),
         "box_scores": torch.tensor([0.9, 0.5])},
        {"points": torch.tensor([[40.0, 40.0]]), "ids": torch.tensor([2]),
         "boxes": torch.tensor([[30.0, 20.0, 50.0, 60.0]]), "box_scores": torch.tensor([1.0])},
    ]
    return images, targets


def test_eval_outputs_equal_model_without_pewa():
    torch.manual_seed(6)
    with_pewa = PointDetector(DetectorConfig(**TINY, use_pewa=True))
    without = PointDetector(DetectorConfig(**TINY, use_pewa=False))
    res = without.load_state_dict(with_pewa.state_dict(), strict=False)
    assert res.missing_keys == []
    assert res.unexpected_keys and all(k.startswith("pewa.") for k in res.unexpected_keys)
    images, targets = _batch()
    with_pewa.eval(), without.eval()
    with torch.no_grad():
        a, b = with_pewa(images), without(images)
        dense_a = with_pewa.forward_dense(images, [t["points"] for t in targets])
        dense_b = without.forward_dense(images)
    assert not with_pewa.pewa_applied            # eval mode: points are ignored
    for da, db in zip(a, b):
        for key in ("boxes", "scores", "embeddings"):
            assert torch.equal(da[key], db[key])
    for key in dense_a:
        assert torch.equal(dense_a[key], dense_b[key])


def test_pewa_runs_in_training_only_with_points():
    torch.manual_seed(7)
    model = PointDetector(DetectorConfig(**TINY))
    images, targets = _batch()
    model.train()
    pts = [t["points"] for t in targets]
    torch.manual_seed(0)
    with_p = model.forward_dense(images, pts)["heatmap"]
    assert model.pewa_applied
    torch.manual_seed(0)
    without_p = model.forward_dense(images)["heatmap"]
    assert not model.pewa_applied
    assert not torch.allclose(with_p, without_p)
    losses = model(images, targets)
    assert model.pewa_applied and torch.isfinite(losses["loss"])


def test_activation_probability_is_seeded():
    images, targets = _batch()
    images, points = images[:, :, :32, :64], [t["points"] for t in targets]
    torch.manual_seed(0)
    model = PointDetector(DetectorConfig(**TINY)).train()

    def draws(p, seed):
        model.cfg.pewa_p = p                    # read at every step
        torch.manual_seed(seed)
        out = []
        with torch.no_grad():
            for _ in range(10):
                model.forward_dense(images, points)
                out.append(model.pewa_applied)
        return out

    assert draws(0.0, 1) == [False] * 10
    assert draws(1.0, 1) == [True] * 10
    half = draws(0.5, 1)
    assert half == draws(0.5, 1)                      # same seed, same draws
    assert 0 < sum(half) < 10
