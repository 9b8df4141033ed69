"""A recorded log's own closed loop, re-run with a friction model in the plant (torch, batched, float64).

Controller (EMPS, ``data.controller.kind = emps_cascade``), each sample k, no computation delay:
    dq[k] = (qa[k] - qa[k-1]) / dt,  qa[k] = (q[k] + q[k-1]) / 2     (= (q[k] - q[k-2]) / (2 dt))
    vir[k] = sat(kv (kp (qg[k] - q[k]) - dq[k]), +-saturation)
    u[k] = gain vir[k] + d[k]                                         (d: a known disturbance, N)
Plant: the rigid body J dv/dt = u - B v - offset - F with u and the friction F held over the sample
(F[k] from the model at the sample's velocity and encoder position), integrated exactly (zero-order hold):
    v[k+1] = e v[k] + (1 - e) w / B,   e = exp(-B dt / J),  w = u[k] - offset - F[k]
    q[k+1] = q[k] + (w / B) dt + (v[k] - w / B) (1 - e) J / B.
The friction is a callable ``friction(v, v_prev, state, q) -> (F, state)`` on (batch,) tensors: v = v[k],
v_prev = v[k-1] (m/s; v[k0-1] = v[k0] at the window's start), q = q[k] (m), the position the
controller reads at that sample (the measured q[k0] at the window's start, the simulated one
after), F in N. The physics layer takes the model as a function, it does not know what computes
it (a model of the velocity alone ignores q). Differentiable
end to end by autograd (the closed-loop objective), batched over windows that start from their
measured state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import torch

Tensor = torch.Tensor
Friction = Callable[[Tensor, Tensor, Any, Tensor], tuple[Tensor, Any]]


@dataclass
class RecordPlant:
    """The identified rigid body and the record's controller gains (SI; gain in N per drive unit)."""

    J: float
    B: float
    offset: float
    kp: float
    kv: float
    gain: float
    saturation: float
    dt: float


@dataclass
class RecordLoopResult:
    q: Tensor  # (batch, N) m
    v: Tensor  # (batch, N) m/s
    force: Tensor  # (batch, N) N, the applied force gain * vir + d
    friction: Tensor  # (batch, N) N


def run_record_loop(plant: RecordPlant, reference: Tensor, q_init: Tensor, v0: Tensor, friction: Friction,
                    state0: Any = None, disturbance: Tensor | None = None) -> RecordLoopResult:
    """Re-run windows of a record in closed loop.

    reference: (batch, N) position reference qg; q_init: (batch, 3) the measured positions
    q[k0-2], q[k0-1], q[k0] (the controller's difference needs two past samples); v0: (batch,) the
    velocity at k0; disturbance: (batch, N) N or None.
    """
    dt, J, B = plant.dt, plant.J, plant.B
    e = math.exp(-B * dt / J)
    ce = (1.0 - e) * J / B
    q_m2, q_m1, q = q_init[:, 0], q_init[:, 1], q_init[:, 2]
    v, v_prev, state = v0, v0, state0
    qs, vs, us, fs = [], [], [], []
    for k in range(reference.shape[-1]):
        dq = (q - q_m2) / (2.0 * dt)
        vir = torch.clamp(plant.kv * (plant.kp * (reference[:, k] - q) - dq), -plant.saturation, plant.saturation)
        u = plant.gain * vir + (disturbance[:, k] if disturbance is not None else 0.0)
        F, state = friction(v, v_prev, state, q)
        qs.append(q), vs.append(v), us.append(u), fs.append(F)
        w = (u - plant.offset - F) / B
        q_m2, q_m1, q, v_prev, v = q_m1, q, q + w * dt + (v - w) * ce, v, e * v + (1.0 - e) * w
    return RecordLoopResult(torch.stack(qs, -1), torch.stack(vs, -1), torch.stack(us, -1), torch.stack(fs, -1))


def run_record_loop_mbnn(plant: RecordPlant, reference: Tensor, q_init: Tensor, v0: Tensor, arrays: dict,
                         lead: float, z0: Tensor, vin_prev0: Tensor,
                         disturbance: Tensor | None = None) -> RecordLoopResult:
    """``run_record_loop`` with one MBNN (``learning.mbnn.LuGreMBNN.export``'s ``arrays``, its nets reading the
    velocity advanced by ``lead`` samples and the loop's q[k]) as the friction, by the compiled
    ``_kernels.record_loop_mbnn``: the same numbers to rounding, without autograd, on CPU tensors; for loops that
    are scored (the validation windows), not differentiated. z0, vin_prev0: (batch,) the bristle state (m) and
    the nets' previous input (m/s) at the windows' first sample."""
    import numpy as np

    from . import _kernels as K
    from .loop import MBNNStep

    f64 = lambda x: np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float64)  # noqa: E731
    ref = f64(reference)
    d = f64(disturbance) if disturbance is not None else np.zeros_like(ref)
    out = [np.empty_like(ref) for _ in range(4)]
    K.record_loop_mbnn(ref, f64(q_init), f64(v0), d, float(plant.J), float(plant.B), float(plant.offset),
                       float(plant.kp), float(plant.kv), float(plant.gain), float(plant.saturation), float(plant.dt),
                       float(lead), f64(z0), f64(vin_prev0), *MBNNStep(arrays).args, *out)
    q, v, u, f = (torch.from_numpy(x) for x in out)
    return RecordLoopResult(q, v, u, f)
