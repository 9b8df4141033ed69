"""First-order linear recurrences y[k] = a[k] y[k-1] + b[k] over the last (time) axis.

``linear_recurrence_loop`` is the plain reference; ``linear_recurrence_scan``
evaluates the same recurrence with an associative scan (odd-even reduction,
Hillis-Steele at the bottom) in O(log N) vectorized steps, differentiable by
autograd. The pair (a, b) composes as (a2, b2) o (a1, b1) = (a2 a1, a2 b1 + b2).
``linear_recurrence_constant`` is the case of one constant a (the nominal
plant), a causal convolution with the kernel a^k, by two small matmuls.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

Tensor = torch.Tensor


def linear_recurrence_loop(a: Tensor, b: Tensor, y0: Tensor | float = 0.0) -> Tensor:
    """y[k] = a[k] y[k-1] + b[k] with y[-1] = y0, one step at a time. Shapes (..., N)."""
    y = torch.as_tensor(y0, dtype=b.dtype, device=b.device).expand(b.shape[:-1])
    out = []
    for k in range(b.shape[-1]):
        y = a[..., k] * y + b[..., k]
        out.append(y)
    return torch.stack(out, dim=-1)


def _hillis_steele(a: Tensor, b: Tensor) -> Tensor:
    """Inclusive scan of the pairs (a, b) along the last axis; returns y with y[-1] = 0."""
    n = b.shape[-1]
    d = 1
    while d < n:
        b = b + a * F.pad(b[..., :-d], (d, 0))
        if 2 * d < n:  # the cumulative a is needed only by a further doubling step
            a = a * F.pad(a[..., :-d], (d, 0), value=1.0)
        d *= 2
    return b


def linear_recurrence_scan(a: Tensor, b: Tensor, y0: Tensor | float = 0.0) -> Tensor:
    """The same as ``linear_recurrence_loop``, by an associative scan in O(log N) vectorized steps."""
    a, b = torch.broadcast_tensors(a, b)
    if isinstance(y0, torch.Tensor) or y0 != 0.0:
        y0 = torch.as_tensor(y0, dtype=b.dtype, device=b.device)
        b = torch.cat([(b[..., :1] + a[..., :1] * y0.expand(b.shape[:-1]).unsqueeze(-1)), b[..., 1:]], dim=-1)
    return _odd_even(a, b)


def _odd_even(a: Tensor, b: Tensor, small: int = 64) -> Tensor:
    """y with y[-1] = 0 by odd-even reduction: each pair of steps composed into one, the half-length
    recurrence solved recursively (Hillis-Steele from ``small`` samples down), the even samples
    filled in from their odd neighbours. Why: ~3 full-length passes per halving, ~6 in all, against
    ~5 per doubling step of Hillis-Steele on every sample (1.4-1.6x faster forward and backward on
    16 x 4000 samples, docs/benchmarks.md), and no division.
    """
    n = b.shape[-1]
    if n <= small:
        return _hillis_steele(a, b)
    if n % 2:  # one identity step (a = 1, b = 0) makes the length even
        a, b = F.pad(a, (0, 1), value=1.0), F.pad(b, (0, 1))
    a_even, a_odd = a.unflatten(-1, (-1, 2)).unbind(-1)  # unbind: its backward is one stack
    b_even, b_odd = b.unflatten(-1, (-1, 2)).unbind(-1)
    y_odd = _odd_even(a_odd * a_even, torch.addcmul(b_odd, a_odd, b_even), small)  # y[1], y[3], ...
    y_even = torch.addcmul(b_even, a_even, F.pad(y_odd[..., :-1], (1, 0)))  # y[2i] from y[2i - 1]
    return torch.stack([y_even, y_odd], dim=-1).flatten(-2)[..., :n]


def linear_recurrence_constant(a: float, b: Tensor, chunk: int = 64) -> Tensor:
    """y[k] = a y[k-1] + b[k] with y[-1] = 0 and one constant a, over the last axis of b.

    y[k] = sum_j a^(k-j) b[j], blocked: inside chunks of ``chunk`` samples a
    (chunk x chunk) lower-triangular Toeplitz matmul, then each chunk's
    incoming state from the earlier chunks' totals, a second (chunks x
    chunks) one. Why: a handful of ops (and as many in the backward) instead
    of the general scan's ~60, the same to rounding (only powers of a, no
    division, so any a, 0 included, is safe).
    """
    n = b.shape[-1]
    n_chunks = -(-n // chunk)
    b_c = F.pad(b, (0, n_chunks * chunk - n)).reshape(*b.shape[:-1], n_chunks, chunk)
    opts = dict(dtype=b.dtype, device=b.device)
    lag = torch.arange(chunk, **opts)
    lag = lag.unsqueeze(1) - lag.unsqueeze(0)  # i - j
    inside = torch.where(lag >= 0, a ** lag.clamp_min(0), 0.0)  # [i, j] = a^(i-j), i >= j
    y_local = b_c @ inside.T  # each chunk from a zero state
    lag_c = torch.arange(n_chunks, **opts)
    lag_c = lag_c.unsqueeze(1) - lag_c.unsqueeze(0)
    # state entering chunk i: sum over chunks j < i of a^(chunk (i - j - 1)) times chunk j's final local state
    across = torch.where(lag_c >= 1, (a ** chunk) ** (lag_c - 1).clamp_min(0), 0.0)
    incoming = y_local[..., -1] @ across.T
    y = y_local + incoming.unsqueeze(-1) * a ** (torch.arange(chunk, **opts) + 1)
    return y.reshape(*b.shape[:-1], n_chunks * chunk)[..., :n]


def constant_recurrence(a: float | Tensor, b: Tensor, method: str = "scan") -> Tensor:
    """y[k] = a y[k-1] + b[k], y[-1] = 0, a constant in time: 'scan' blocked matmuls, 'loop' the reference.

    a may be a tensor that broadcasts against b with a time axis of size 1 (one a per row, e.g. per
    direction of a forward-mode Jacobian); that case takes the general scan.
    """
    if isinstance(a, Tensor) and a.ndim > 0:
        return linear_recurrence(a.expand_as(b), b, 0.0, method)
    if method == "scan":
        return linear_recurrence_constant(a, b)
    return linear_recurrence(torch.full_like(b, float(a)), b, 0.0, method)


def linear_recurrence(a: Tensor, b: Tensor, y0: Tensor | float = 0.0, method: str = "scan") -> Tensor:
    if method == "scan":
        return linear_recurrence_scan(a, b, y0)
    if method == "loop":
        return linear_recurrence_loop(a, b, y0)
    raise ValueError(f"method: must be 'scan' or 'loop' (got {method!r})")
