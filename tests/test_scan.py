"""First-order linear recurrences y[k] = a[k] y[k-1] + b[k] (lugre_torch.learning.scan).

References: a hand-written numpy loop (independent of torch), the closed form
of the constant-coefficient recurrence, the torch reference loop
``linear_recurrence_loop`` and torch.autograd.gradcheck. Everything is float64.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from lugre_torch.learning.scan import (constant_recurrence, linear_recurrence, linear_recurrence_constant, linear_recurrence_loop,
                              linear_recurrence_scan)

F64 = torch.float64
# 64 / 65: the odd-even scan's base case (Hillis-Steele up to 64 samples) and one halving above it;
# 4097 = 2^12 + 1 is odd at every halving (each pads one identity step)
LENGTHS = (1, 2, 3, 64, 65, 1000, 4097)
SHAPES = ((), (3,), (2, 3))  # leading (batch) shapes: (N,), (B, N), (B, C, N)


def numpy_loop(a: np.ndarray, b: np.ndarray, y0) -> np.ndarray:
    """y[k] = a[k] y[k-1] + b[k], y[-1] = y0, written out in numpy over the last axis."""
    y = np.broadcast_to(np.asarray(y0, dtype=np.float64), b.shape[:-1]).copy()
    out = np.empty_like(b)
    for k in range(b.shape[-1]):
        y = a[..., k] * y + b[..., k]
        out[..., k] = y
    return out


def random_coefficients(lead: tuple, n: int, gen: torch.Generator):
    """a mixes contracting (|a| < 1), moderately expanding (|a| up to 1.1) and reset (a = 0) steps.

    Where |a| > 1 the run lengths are short (a resets or a contracting step
    follows on average), so |y| stays O(10-1000) and an absolute-relative
    comparison at 1e-12 is meaningful.
    """
    shape = lead + (n,)
    a = (torch.rand(shape, generator=gen, dtype=F64) * 2.2 - 1.1)  # |a| in [0, 1.1]
    near_one = torch.rand(shape, generator=gen, dtype=F64) < 0.3
    a = torch.where(near_one, 1.0 + 0.05 * torch.randn(shape, generator=gen, dtype=F64), a)
    resets = torch.rand(shape, generator=gen, dtype=F64) < 0.02
    a = torch.where(resets, torch.zeros_like(a), a)
    b = torch.randn(shape, generator=gen, dtype=F64)
    return a, b


def y0_variants(lead: tuple, gen: torch.Generator):
    yield "zero", 0.0
    yield "scalar", 0.7
    yield "scalar tensor", torch.tensor(-1.3, dtype=F64)
    if lead:
        yield "per row", torch.randn(lead, generator=gen, dtype=F64)


def rel_err(x: torch.Tensor, ref: torch.Tensor) -> float:
    """max |x - ref| / max(1, max |ref|)."""
    return float((x - ref).abs().max() / max(1.0, float(ref.abs().max())))


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("lead", SHAPES, ids=lambda s: f"lead{s}")
def test_scan_equals_loop_and_numpy(lead, n):
    gen = torch.Generator().manual_seed(1000 * n + len(lead))
    a, b = random_coefficients(lead, n, gen)
    for label, y0 in y0_variants(lead, gen):
        ref = numpy_loop(a.numpy(), b.numpy(), y0.numpy() if torch.is_tensor(y0) else y0)
        ref = torch.from_numpy(ref)
        loop = linear_recurrence_loop(a, b, y0)
        scan = linear_recurrence_scan(a, b, y0)
        assert scan.shape == loop.shape == b.shape
        assert rel_err(loop, ref) <= 1e-14, label  # the same arithmetic, the same order
        assert rel_err(scan, ref) <= 1e-12, (label, rel_err(scan, ref))
        assert torch.equal(linear_recurrence(a, b, y0, "scan"), scan)
        assert torch.equal(linear_recurrence(a, b, y0, "loop"), loop)


def test_scan_resets_forget_the_past():
    """a[k] = 0 restarts the recurrence: y[k] = b[k] and later values do not see y0 or earlier b."""
    gen = torch.Generator().manual_seed(3)
    a, b = random_coefficients((2,), 300, gen)
    a[:, 100] = 0.0
    y = linear_recurrence_scan(a, b, torch.tensor([5.0, -5.0], dtype=F64))
    assert torch.equal(y[:, 100], b[:, 100])
    b2 = b.clone()
    b2[:, :100] = torch.randn(2, 100, generator=gen, dtype=F64)
    y2 = linear_recurrence_scan(a, b2, 0.0)
    assert torch.allclose(y2[:, 100:], y[:, 100:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("a_const", (0.999, -0.5, 1.003))
def test_scan_constant_coefficients_closed_form(a_const):
    """Constant a, b: y[k] = a^(k+1) y0 + b (1 - a^(k+1)) / (1 - a)."""
    n, bc, y0 = 4097, 0.3, 2.0
    k = np.arange(n) + 1.0
    ref = a_const ** k * y0 + bc * (1.0 - a_const ** k) / (1.0 - a_const)
    y = linear_recurrence_scan(torch.full((n,), a_const, dtype=F64), torch.full((n,), bc, dtype=F64), y0).numpy()
    # the closed form itself is accurate to ~k eps |a^k| (powers); scale by the largest value
    assert np.max(np.abs(y - ref)) / max(1.0, np.max(np.abs(ref))) < 1e-12


@pytest.mark.parametrize("n", LENGTHS + (4000,))  # 64: one full Toeplitz chunk; 4000: the benchmark's records
@pytest.mark.parametrize("a_const", (0.99999, 0.9, -0.7, 0.0, 1.002))
def test_constant_coefficient_recurrence_equals_numpy_loop(a_const, n):
    """linear_recurrence_constant (blocked Toeplitz matmuls) = the numpy loop, values and gradients."""
    gen = torch.Generator().manual_seed(n)
    b = torch.randn((2, 3, n), generator=gen, dtype=F64)
    ref = torch.from_numpy(numpy_loop(np.full(b.shape, a_const), b.numpy(), 0.0))
    y = linear_recurrence_constant(a_const, b)
    assert y.shape == b.shape
    assert rel_err(y, ref) <= 1e-12, rel_err(y, ref)
    w = torch.randn(b.shape, generator=gen, dtype=F64)
    grads = [torch.autograd.grad(_loss(fn(leaf), w), leaf)[0] for fn, leaf in (
        (lambda x: linear_recurrence_constant(a_const, x), b.clone().requires_grad_(True)),
        (lambda x: linear_recurrence_loop(torch.full_like(x, a_const), x), b.clone().requires_grad_(True)))]
    assert float((grads[0] - grads[1]).abs().max() / grads[1].abs().max().clamp_min(1.0)) <= 1e-10


def test_constant_recurrence_with_one_a_per_row_equals_numpy_loop():
    """constant_recurrence with a tensor a of shape (rows, 1, 1) (identify_lugre's Jacobian directions)."""
    gen = torch.Generator().manual_seed(3)
    b = torch.randn((3, 2, 300), generator=gen, dtype=F64)
    a = torch.tensor([0.9, -0.5, 0.99999], dtype=F64).reshape(3, 1, 1)
    ref = torch.from_numpy(numpy_loop(np.broadcast_to(a.numpy(), b.shape).copy(), b.numpy(), 0.0))
    for method in ("scan", "loop"):
        y = constant_recurrence(a, b, method)
        assert y.shape == b.shape and rel_err(y, ref) <= 1e-12
    assert rel_err(constant_recurrence(a[1, 0, 0], b), torch.from_numpy(numpy_loop(np.full(b.shape, -0.5), b.numpy(),
                                                                                0.0))) <= 1e-12


def _loss(y: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """A scalar function of every y[k] that is nonlinear in y."""
    return (w * y).sum() + 0.1 * (y ** 2).sum() + torch.sin(y).sum()


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("lead", SHAPES, ids=lambda s: f"lead{s}")
def test_scan_gradients_equal_loop_gradients(lead, n):
    gen = torch.Generator().manual_seed(77 + n + 10 * len(lead))
    a, b = random_coefficients(lead, n, gen)
    w = torch.randn(lead + (n,), generator=gen, dtype=F64)
    y0 = torch.randn(lead, generator=gen, dtype=F64) if lead else torch.tensor(0.4, dtype=F64)
    grads = {}
    for name, fn in (("scan", linear_recurrence_scan), ("loop", linear_recurrence_loop)):
        leaves = [x.clone().requires_grad_(True) for x in (a, b, y0)]
        grads[name] = torch.autograd.grad(_loss(fn(*leaves), w), leaves)
    for label, gs, gl in zip(("a", "b", "y0"), grads["scan"], grads["loop"]):
        err = float((gs - gl).abs().max() / gl.abs().max().clamp_min(1.0))
        assert err <= 1e-10, (label, err)


def test_scan_gradcheck():
    gen = torch.Generator().manual_seed(5)
    a, b = random_coefficients((2,), 9, gen)
    a[0, 4] = 0.0  # a reset inside the sequence
    y0 = torch.randn(2, generator=gen, dtype=F64)
    inputs = tuple(x.clone().requires_grad_(True) for x in (a, b, y0))
    assert torch.autograd.gradcheck(linear_recurrence_scan, inputs, eps=1e-6, atol=1e-8, rtol=1e-6)
    assert torch.autograd.gradgradcheck(linear_recurrence_scan, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)
    # a scalar (0-d) y0 as an input
    inputs = (inputs[0], inputs[1], torch.tensor(0.3, dtype=F64, requires_grad=True))
    assert torch.autograd.gradcheck(linear_recurrence_scan, inputs, eps=1e-6, atol=1e-8, rtol=1e-6)


def test_scan_gradient_wrt_zero_scalar_y0():
    """dy[k]/dy0 = prod_{j<=k} a[j] also when the value of y0 happens to be 0."""
    a = torch.tensor([0.5, 0.8, -0.9], dtype=F64)
    b = torch.tensor([1.0, 2.0, 3.0], dtype=F64)
    y0 = torch.tensor(0.0, dtype=F64, requires_grad=True)
    (g,) = torch.autograd.grad(linear_recurrence_scan(a, b, y0).sum(), y0)
    assert torch.allclose(g, torch.cumprod(a, 0).sum())


def test_linear_recurrence_rejects_unknown_method():
    a = b = torch.zeros(3, dtype=F64)
    with pytest.raises(ValueError, match="method"):
        linear_recurrence(a, b, 0.0, "fft")
