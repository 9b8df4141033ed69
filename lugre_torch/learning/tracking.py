"""The compensated loop's tracking error as the start network's objective (``training.tracking_rounds``).

The training commands are recorded with the MBNN pair in the loop. The start network F_theta then changes
what it adds to the control force by w[k] (F_theta - F_theta0)[k], where w = 1 - r is its share in the blend and
theta0 the recorded network. To first order in that change, with the network read on the recorded v_meas, the
loop's velocity estimate moves by
    dv_meas = S[w (F_theta - F_theta0)],
S being the sampled loop (nominal rigid body 1/(Js+B) held over each sample, alpha-beta filter, PI velocity
loop + P position loop) from a force at the plant input to v_meas (``loop_sensitivity``). The stage's own
friction response to the changed motion is taken as the network's: it cancels the network's at first order,
which is why the network is read on the recorded v_meas (held as recorded, the network's sigma1 v, ~1e4 N s/m
against a Kp of ~1e2, would be an unstable positive feedback). The residuals, in mm/s over [0, window),
    e[k] = v_ref[k] - v_meas[k] - dv_meas[k],     E = 1/2 mean e^2   (mm/s)^2,
are linear in the network's friction (window: ``training.tracking_window_s``, at most the records' length), so their Jacobian is eq 25's (``mbnn.coefficient_jacobian``) filtered by S
instead of the nominal plant, and Levenberg-Marquardt fits them as it fits eq 25. The first order holds near the
recorded network: each round re-records the commands (docs/results.md: the rounds and what they measured).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch

from ..errors import require
from ..physics.loop import Compensator, Loop, MBNNArrays, SampledLoop
from .mbnn import LuGreMBNN, coefficient_jacobian, previous
from .optim import LevenbergMarquardt
from .records import RegionConfig, run_commands
from .scan import linear_recurrence

Tensor = torch.Tensor


@dataclass
class TrackingRecords:
    """A region's commands recorded with a compensator in the loop, float64 (batch, N), SI units."""

    v_ref: Tensor  # the command's velocity, m/s
    v_meas: Tensor  # the loop's velocity estimate, m/s
    x_meas: Tensor  # the encoder reading, m
    share: Tensor  # the start network's share of the compensation, 1 - r (r: the blend, ClosedLoopResult.blend)
    v: Tensor  # the stage's true velocity (reported, never fitted)


def tracking_records(loop: Loop, region: RegionConfig, compensator: Compensator, mbnn: MBNNArrays,
                     heldout: bool = False) -> TrackingRecords:
    """``records.record``'s commands (``records.run_commands``: the same draw, start positions and standstills) run
    with ``compensator``."""
    cmds, _, res = run_commands(loop, region, heldout, compensator, mbnn)
    f64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    return TrackingRecords(f64(np.stack([c.v for c in cmds])), f64(res.v_meas), f64(res.x_meas),
                           f64(1.0 - res.blend), f64(res.v))


def _loop_response(k: SampledLoop, force: Tensor) -> Tensor:
    """The sampled loop's recurrence of ``loop_sensitivity`` on ``force`` (..., n), with its constants ``k``
    (``Loop.sampled_loop``)."""
    kp, ki, kx, alpha, beta, B, dt, a, b, cx = k.kp, k.ki, k.kx, k.alpha, k.beta, k.B, k.dt, k.a, k.b, k.cx
    x = v = xh = vh = integ = torch.zeros_like(force[..., 0])
    out = []
    for i in range(force.shape[-1]):
        if k.true_estimate:
            xh, vh = x, v
        elif i:
            xp = xh + dt * vh
            xh, vh = xp + alpha * (x - xp), vh + beta / dt * (x - xp)
        out.append(vh)
        e = -kx * xh - vh
        integ = integ + ki * dt * e
        u = kp * e + integ + force[..., i]
        x, v = x + cx * v + (dt - cx) / B * u, a * v + b * u
    return torch.stack(out, -1)


class _LoopSensitivity(torch.autograd.Function):
    """``_loop_response`` as one operation: it is linear, so its forward derivative is itself applied to the
    tangent (the same float operations a dual number would take, one batched pass instead of ~15 dual operations
    a sample), and its adjoint, the loop being time-invariant from rest, is itself on the time-reversed signal."""

    generate_vmap_rule = True

    @staticmethod
    def forward(force, k):
        return _loop_response(k, force)

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.k = inputs[1]

    @staticmethod
    def jvp(ctx, force_t, _):
        return _loop_response(ctx.k, force_t)

    @staticmethod
    def backward(ctx, grad):
        return _loop_response(ctx.k, grad.flip(-1)).flip(-1), None


def loop_sensitivity(loop: Loop, force: Tensor) -> Tensor:
    """dv_meas (..., batch, n) of the sampled loop on the nominal plant driven by ``force`` (..., batch, n) N at the
    plant input, from rest: the loop of ``Loop.sampled_loop_matrix`` with the force added to u over each sample
    (its state s[k] = (x_k, v_k, xh_{k-1}, vh_{k-1}, I_{k-1}); the output vh_k, zero at k = 0 as the filter starts).
    Linear in ``force``; differentiable forward (jvp, vmap) and backward."""
    return _LoopSensitivity.apply(force, loop.sampled_loop())


def _window(loop: Loop, window_s: float, n_samples: int) -> int:
    """The residuals' samples: window_s from each command's start, at most the records' length."""
    n = min(int(round(window_s / loop.dt)), n_samples)
    require(n >= 1, "training.tracking_window_s", f">= one sample, {loop.dt:g} s", window_s)
    return n


def tracking_residuals(model: LuGreMBNN, loop: Loop, rec: TrackingRecords, window_s: float,
                       reference: Optional[Tensor] = None) -> Tensor:
    """e (batch * n,) in mm/s of the module docstring for ``model``; ``reference``: F_theta0 on the records
    (default: ``model``'s own, so e is the recorded error)."""
    n = _window(loop, window_s, rec.v_meas.shape[-1])
    x = rec.x_meas if model.cfg.needs_position else None
    with torch.no_grad():
        F, _ = model(rec.v_meas, x_meas=x)
    F0 = F if reference is None else reference
    dv = loop_sensitivity(loop, (rec.share * (F - F0))[..., :n])
    return ((rec.v_ref - rec.v_meas)[..., :n] - dv).reshape(-1) * 1e3


def tracking_cost(model: LuGreMBNN, loop: Loop, rec: TrackingRecords, window_s: float,
                  reference: Optional[Tensor] = None) -> float:
    """E = 1/2 mean e^2 (mm/s)^2 (module docstring)."""
    return float(0.5 * tracking_residuals(model, loop, rec, window_s, reference).pow(2).mean())


def tracking_jacobian(model: LuGreMBNN, loop: Loop, rec: TrackingRecords, window_s: float,
                      reference: Tensor) -> tuple[Tensor, Tensor]:
    """(e, de/dtheta): the residuals (M,) and their Jacobian (M, P) w.r.t. model.parameters(), by eq 25's
    forward-mode Jacobian of the nets with S in place of the nominal plant."""
    n = _window(loop, window_s, rec.v_meas.shape[-1])
    v = model._input_velocity(rec.v_meas)
    v_prev = previous(v)
    base = (rec.v_ref - rec.v_meas)[..., :n]

    def residuals(theta, varphi, phi, sigma1, additive=None):
        z = linear_recurrence(varphi, theta * (v + v_prev), 0.0, "scan")
        F = phi * z + sigma1 * v + (0.0 if additive is None else additive)
        e = base - loop_sensitivity(loop, (rec.share * (F - reference))[..., :n])
        return (e * 1e3).reshape(*e.shape[:-2], -1)

    return coefficient_jacobian(model, v, residuals, rec.x_meas if model.cfg.needs_position else None)


def fit_tracking(model: LuGreMBNN, loop: Loop, rec: TrackingRecords, steps: int, window_s: float,
                 snapshot: Callable[[int, LuGreMBNN], None], damping: float = 1e-2,
                 heldout: Optional[TrackingRecords] = None) -> dict:
    """``steps`` Levenberg-Marquardt steps on the tracking residuals of ``rec`` (``model`` changed in place).

    ``optim.LevenbergMarquardt`` with ridge 1e-9 (the columns of weights without effect) and lambda up to 1e6:
    each step solves (J^T J + lambda diag(J^T J) + 1e-9 I) d = -J^T e and is taken when E falls (lambda / 3),
    else lambda x 4 and again; past 1e6 the weights stay, and so do the later snapshots. ``snapshot(k, model)``
    after k steps (k = 0 first). Returns the history: initial_cost, cost (per step), heldout_cost (the held-out
    records' E, None without them), damping."""
    with torch.no_grad():
        x = rec.x_meas if model.cfg.needs_position else None
        reference = model(rec.v_meas, x_meas=x)[0]
        ref_h = None if heldout is None else model(heldout.v_meas, x_meas=heldout.x_meas if x is not None else None)[0]
    held = (lambda: tracking_cost(model, loop, heldout, window_s, ref_h)) if heldout is not None else (lambda: None)
    cost = lambda: tracking_cost(model, loop, rec, window_s, reference)
    hist = {"initial_cost": cost(), "cost": [], "heldout_cost": [], "damping": []}
    hist["initial_heldout_cost"] = held()
    snapshot(0, model)
    opt = LevenbergMarquardt(model.parameters(), damping, ridge=1e-9, max_lam=1e6)
    for k in range(1, steps + 1):
        _, e = opt.step(lambda: tracking_jacobian(model, loop, rec, window_s, reference), cost)
        hist["cost"].append(e)
        hist["heldout_cost"].append(held())
        hist["damping"].append(opt.lam)
        snapshot(k, model)
    return hist


__all__ = ["TrackingRecords", "tracking_records", "loop_sensitivity", "tracking_residuals", "tracking_cost",
           "tracking_jacobian", "fit_tracking"]
