"""PEWA's fused modulation X + IDWT(LL, HF * sigmoid(Z)): equal to the transform written
out with dwt2 / idwt2 (pinned to PyWavelets in test_wavelets.py), gradients by gradcheck in
double precision, bf16 inputs, the compiled path equal to the eager one, and the fallback
when compilation fails."""

import pytest
import torch

from pstrack.errors import PstrackError
from pstrack.model import excite as ex
from pstrack.model.wavelets import dwt2, idwt2

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _reference(x, z, per_channel):
    """The PEWA formula with the public transforms: IDWT(LL, HF * sigmoid(z)) + X."""
    ll, high = dwt2(x)
    m = torch.sigmoid(z)
    high = high * (m.unsqueeze(2) if per_channel else m.unsqueeze(1))
    return idwt2(ll, high, tuple(x.shape[-2:])) + x


@pytest.fixture(autouse=True)
def eager(monkeypatch):
    monkeypatch.setenv(ex.COMPILE_ENV, "0")


@pytest.mark.parametrize("per_channel", [True, False])
def test_equals_the_transform_written_out(per_channel):
    torch.manual_seed(0)
    x = torch.randn(2, 5, 6, 8, dtype=torch.float64)
    z = torch.randn(2, 5 if per_channel else 3, 3, 4, dtype=torch.float64) * 3
    y = ex.excite(x, z, per_channel)
    assert y.dtype == torch.float64
    torch.testing.assert_close(y, _reference(x, z, per_channel).to(y.dtype), rtol=0, atol=1e-6)
    # the float32 path (the computation runs in float32 whatever the input)
    y32 = ex.excite(x.float(), z.float(), per_channel)
    torch.testing.assert_close(y32, _reference(x.float(), z.float(), per_channel), rtol=0, atol=1e-5)


def test_saturated_masks_by_hand():
    x = torch.tensor([[[[1.0, 2.0], [3.0, 5.0]]]])            # block mean 2.75
    ones, zeros = torch.full((1, 1, 1, 1), 60.0), torch.full((1, 1, 1, 1), -60.0)
    assert torch.allclose(ex.excite(x, ones), 2 * x)          # M = 1: IDWT(DWT(X)) + X
    assert torch.allclose(ex.excite(x, zeros), x + 2.75)      # M = 0: the low band is the mean
    # M = 1/2 (logit 0): X + mu + (X - mu) / 2
    assert torch.allclose(ex.excite(x, torch.zeros(1, 1, 1, 1)), x + 2.75 + (x - 2.75) / 2)


@pytest.mark.parametrize("per_channel", [True, False])
def test_gradcheck_double(per_channel):
    torch.manual_seed(1)
    x = torch.randn(1, 4, 4, 6, dtype=torch.float64, requires_grad=True)
    z = torch.randn(1, 4 if per_channel else 3, 2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: ex.excite(a, b, per_channel), (x, z))
    # and the same gradients as autograd through the transform written out
    g = torch.randn(1, 4, 4, 6, dtype=torch.float64)
    gx, gz = torch.autograd.grad(ex.excite(x, z, per_channel), (x, z), g)
    rx, rz = torch.autograd.grad(_reference(x, z, per_channel), (x, z), g)
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gz, rz)


def test_bf16_inputs_compute_in_float32():
    torch.manual_seed(2)
    x = torch.randn(2, 4, 8, 10).bfloat16().requires_grad_()
    z = torch.randn(2, 4, 4, 5).bfloat16().requires_grad_()
    y = ex.excite(x, z)
    assert y.dtype == torch.bfloat16
    expect = _reference(x.detach().float(), z.detach().float(), True).bfloat16()
    assert (y.float() - expect.float()).abs().max().item() <= 0.02 * expect.float().abs().max().item()
    y.float().sum().backward()
    assert x.grad.dtype == torch.bfloat16 and z.grad.dtype == torch.bfloat16


def test_bad_shapes_raise():
    with pytest.raises(PstrackError, match="even"):
        ex.excite(torch.zeros(1, 2, 5, 4), torch.zeros(1, 2, 2, 2))
    with pytest.raises(PstrackError, match="expected"):
        ex.excite(torch.zeros(1, 2, 4, 4), torch.zeros(1, 3, 2, 2))


def test_compile_setting(monkeypatch):
    big = torch.zeros(ex.COMPILE_MIN_ELEMENTS)
    small = torch.zeros(10)
    monkeypatch.setenv(ex.COMPILE_ENV, "0")
    assert not ex.use_compiled(big)
    monkeypatch.setenv(ex.COMPILE_ENV, "maybe")
    with pytest.raises(PstrackError, match="PSTRACK_PEWA_COMPILE"):
        ex.use_compiled(small)
    monkeypatch.setenv(ex.COMPILE_ENV, "auto")
    assert not ex.use_compiled(small)          # small maps never pay for a compilation


def test_falls_back_to_eager_when_compilation_fails(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no compiler here")

    monkeypatch.setattr(ex._Compiled, "fns", False)
    monkeypatch.setattr(torch, "compile", broken)
    monkeypatch.setenv(ex.COMPILE_ENV, "1")
    x, z = torch.randn(1, 2, 4, 4), torch.randn(1, 2, 2, 2)
    with pytest.warns(UserWarning, match="eager"):
        y = ex.excite(x, z)
    torch.testing.assert_close(y, _reference(x, z, True))
    assert ex._Compiled.fns is None and not ex.use_compiled(x)


def test_a_failing_compiled_call_falls_back(monkeypatch):
    def fails(*args):
        raise RuntimeError("inductor could not build")

    monkeypatch.setattr(ex._Compiled, "fns", (fails, fails))
    monkeypatch.setenv(ex.COMPILE_ENV, "1")
    x, z = torch.randn(1, 2, 4, 4, requires_grad=True), torch.randn(1, 2, 2, 2)
    with pytest.warns(UserWarning, match="eager"):
        y = ex.excite(x, z)
    y.sum().backward()
    torch.testing.assert_close(y, _reference(x.detach(), z, True))
    assert x.grad is not None


@pytest.mark.slow
@pytest.mark.parametrize("per_channel", [True, False])
def test_compiled_equals_eager(monkeypatch, per_channel):
    """The inductor path (the default for large maps) computes what the eager one does."""
    monkeypatch.setattr(ex._Compiled, "fns", False)
    monkeypatch.setenv(ex.COMPILE_ENV, "1")
    torch.manual_seed(3)
    k = 4 if per_channel else 3
    x = torch.randn(2, 4, 6, 8).bfloat16().requires_grad_()
    z = torch.randn(2, k, 3, 4).bfloat16().requires_grad_()
    g = torch.randn(2, 4, 6, 8).bfloat16()
    y = ex.excite(x, z, per_channel)
    gx, gz = torch.autograd.grad(y, (x, z), g)
    if ex._Compiled.fns is None:
        pytest.skip("torch.compile is unavailable here (the eager fallback ran)")
    monkeypatch.setenv(ex.COMPILE_ENV, "0")
    y0 = ex.excite(x, z, per_channel)
    gx0, gz0 = torch.autograd.grad(y0, (x, z), g)
    # bf16 outputs: equal up to one rounding step of the last bit
    for a, b in ((y, y0), (gx, gx0), (gz, gz0)):
        tol = 2 ** -7 * b.float().abs().max().item()
        assert (a.float() - b.float()).abs().max().item() <= tol
