"""Haar DWT / IDWT: PyWavelets' sub-bands, exact inverse, odd sizes, bf16 autocast."""

import numpy as np
import pytest
import torch

from pstrack.model.wavelets import dwt2, idwt2

pywt = pytest.importorskip("pywt")


def _pywt_bands(x: torch.Tensor):
    """pywt.dwt2 over the last two axes of a (B, C, H, W) tensor (default 'symmetric' mode)."""
    ll, (lh, hl, hh) = pywt.dwt2(x.double().numpy(), "haar", axes=(-2, -1))
    return ll, np.stack([lh, hl, hh], axis=2)


@pytest.mark.parametrize("size", [(8, 10), (9, 7), (1, 1), (5, 12)])
def test_subbands_equal_pywavelets(size):
    torch.manual_seed(0)
    x = torch.randn(2, 3, *size, dtype=torch.float64)
    ll, high = dwt2(x)
    ref_ll, ref_high = _pywt_bands(x)
    assert ll.shape == (2, 3, (size[0] + 1) // 2, (size[1] + 1) // 2)
    assert high.shape == (2, 3, 3) + ll.shape[-2:]
    np.testing.assert_allclose(ll.numpy(), ref_ll, atol=1e-12)
    np.testing.assert_allclose(high.numpy(), ref_high, atol=1e-12)


def test_hand_computed_block():
    # block [[a, b], [c, d]] = [[1, 2], [3, 5]]:
    # LL = (1+2+3+5)/2 = 5.5, LH = (1+2-3-5)/2 = -2.5, HL = (1-2+3-5)/2 = -1.5,
    # HH = (1-2-3+5)/2 = 0.5
    x = torch.tensor([[[[1.0, 2.0], [3.0, 5.0]]]])
    ll, high = dwt2(x)
    assert ll.flatten().tolist() == [5.5]
    assert high.flatten().tolist() == [-2.5, -1.5, 0.5]


@pytest.mark.parametrize("size", [(16, 24), (9, 12), (7, 5)])
def test_exact_inverse(size):
    torch.manual_seed(1)
    x = torch.randn(2, 4, *size)
    ll, high = dwt2(x)
    rec = idwt2(ll, high, size)
    assert rec.shape == x.shape
    assert (rec - x).abs().max().item() < 1e-5


def test_inverse_without_size_keeps_padding():
    x = torch.randn(1, 2, 5, 6)
    ll, high = dwt2(x)
    assert idwt2(ll, high).shape == (1, 2, 6, 6)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        dwt2(torch.zeros(3, 4, 4))
    with pytest.raises(ValueError):
        idwt2(torch.zeros(1, 2, 3, 3), torch.zeros(1, 2, 2, 3, 3))


def test_gradients_flow_through_both():
    x = torch.randn(1, 1, 3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: idwt2(*dwt2(t), (3, 4)) * 2.0, (x,))


def test_bf16_autocast():
    torch.manual_seed(2)
    x = torch.randn(2, 8, 12, 10)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        ll, high = dwt2(x)
        rec = idwt2(ll, high, (12, 10))
    assert ll.dtype == torch.bfloat16 and rec.dtype == torch.bfloat16
    # bf16 keeps ~3 significant digits
    assert (rec.float() - x).abs().max().item() < 0.05 * x.abs().max().item()


def test_gradcheck_each_direction_double():
    """The hand-written backward passes (analysis <-> synthesis) against finite differences."""
    torch.manual_seed(3)
    x = torch.randn(2, 3, 5, 6, dtype=torch.float64, requires_grad=True)    # odd height: padded
    assert torch.autograd.gradcheck(lambda t: dwt2(t), (x,))
    ll = torch.randn(2, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    high = torch.randn(2, 3, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: idwt2(a, b, (5, 6)), (ll, high))


def test_backward_is_the_other_direction():
    """Orthonormal: the gradient of <g, DWT(x)> is IDWT(g) and that of <g, IDWT(b)> is DWT(g)."""
    torch.manual_seed(4)
    x = torch.randn(1, 2, 6, 8, requires_grad=True)
    g_ll, g_high = torch.randn(1, 2, 3, 4), torch.randn(1, 2, 3, 3, 4)
    ll, high = dwt2(x)
    (gx,) = torch.autograd.grad((ll * g_ll).sum() + (high * g_high).sum(), x)
    torch.testing.assert_close(gx, idwt2(g_ll, g_high))
    a, b = torch.randn(1, 2, 3, 4, requires_grad=True), torch.randn(1, 2, 3, 3, 4, requires_grad=True)
    g = torch.randn(1, 2, 6, 8)
    ga, gb = torch.autograd.grad((idwt2(a, b) * g).sum(), (a, b))
    ref_ll, ref_high = dwt2(g)
    torch.testing.assert_close(ga, ref_ll)
    torch.testing.assert_close(gb, ref_high)
