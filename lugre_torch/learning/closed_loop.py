"""The closed-loop objective (``objective=closed_loop``): windows of a log re-run through its controller.

Each window starts from its measured state (the positions q[k0-2..k0], the velocity v[k0]) and is
driven by the record's reference through the record's controller (``physics.record_loop``) with
the model's friction in the identified plant J a + B v + offset + F; the bristle state z at k0 is
the model run over the ``warmup_s`` of measured velocity (and encoder position) before the window
(z = 0 at the log's start). The model's position inputs (model.inputs 'ripple', 'position') read the
loop's position q[k] at each sample, the one its controller reads. The cost is the applied-force error expressed as the velocity error the record's velocity
loop would need to make it,
    E = 1/2 mean ((u_sim - u) / (kv gain))^2   in (mm/s)^2,
so that it has eq 25's units; autograd differentiates it end to end through the loop.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..errors import require
from ..physics.loop import MBNNStep
from ..physics.record_loop import RecordLoopResult, RecordPlant, run_record_loop, run_record_loop_mbnn
from .data import Log
from .mbnn import LuGreMBNN, lead_velocity
from .records import MM2

Tensor = torch.Tensor


@dataclass
class LoopWindows:
    """Windows [k0, k0 + L) of a log for the closed loop (float64 tensors, SI)."""

    reference: Tensor  # (batch, L)
    q_init: Tensor  # (batch, 3): q[k0-2], q[k0-1], q[k0]
    v0: Tensor  # (batch,)
    force: Tensor  # (batch, L) the recorded applied force
    v: Tensor  # (batch, L) the learner's velocity (the record's, for scoring)
    q: Tensor  # (batch, L) the encoder position
    disturbance: Tensor  # (batch, L) N
    warmup: Tensor  # (batch, W) the measured velocity before k0 (z's warm-up), W may be 0
    warmup_q: Tensor  # (batch, W) the encoder position over the warm-up
    starts: np.ndarray

    def to(self, device) -> "LoopWindows":
        return LoopWindows(*(x.to(device) for x in (self.reference, self.q_init, self.v0, self.force, self.v,
                                                     self.q, self.disturbance, self.warmup, self.warmup_q)),
                           self.starts)


def loop_windows(log: Log, starts: np.ndarray, L: int, warmup_s: float = 0.2) -> LoopWindows:
    """The windows of ``starts`` (each >= 2 so two past positions exist; those below 2 move to 2)."""
    starts = np.maximum(np.asarray(starts, dtype=int), 2)
    W = min(int(round(warmup_s / log.dt)), int(starts.min()))
    idx = starts[:, None] + np.arange(L)[None, :]
    f64 = lambda x: torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float64)  # noqa: E731
    back = starts[:, None] + np.arange(-W, 0)[None, :]
    return LoopWindows(f64(log.reference[idx]), f64(log.q[starts[:, None] + np.arange(-2, 1)[None, :]]),
                       f64(log.v[starts]), f64(log.force[idx]), f64(log.v[idx]), f64(log.q[idx]),
                       f64(log.disturbance[idx]), f64(log.v[back]), f64(log.q[back]), starts)


def mbnn_friction(model: LuGreMBNN, warmup: Tensor, v0: Tensor, warmup_q: Tensor | None = None,
                  q0: Tensor | None = None, compiled: bool = False):
    """(friction callable, its initial state) for ``run_record_loop``: the MBNN one sample at a time.

    ``compiled``: each sample through the compiled step (``physics.loop.MBNNStep``, the same numbers to rounding)
    instead of the module's ``step``, on CPU tensors and without autograd: for loops that are scored, not trained.

    The state is (z, the nets' previous input); z starts where the model, run over the measured
    ``warmup`` velocity (batch, W) and, for a model with position inputs (model.inputs 'ripple',
    'position'), the measured ``warmup_q`` (batch, W) and q0 = q[k0] (batch,) (m), leaves it. In the
    loop the model's position is the loop's q[k] (``physics.record_loop``), as the model's encoder
    reading (not advanced by model.input_lead; the velocity is).
    """
    lead, pos = model.cfg.input_lead, model.cfg.needs_position
    if pos and warmup.shape[-1] > 0:
        require(warmup_q is not None and q0 is not None, "warmup_q", "given with q0 (model.inputs "
                f"{list(model.cfg.inputs)} read the position)")
    if warmup.shape[-1] > 0:
        seq = torch.cat([warmup, v0.unsqueeze(-1)], -1)
        xs = torch.cat([warmup_q, q0.unsqueeze(-1)], -1) if pos else None
        _, z = model(seq, x_meas=xs)
        z0, vin_prev = z[..., -2], lead_velocity(seq, lead)[..., -2]
    else:
        z0, vin_prev = torch.zeros_like(v0), v0

    if compiled:  # the loop's tensors live on the CPU and carry no graph
        kernel = MBNNStep(model.export())

        def step(vin, p, z, q):
            F, z = kernel(vin.numpy(), p.numpy(), z.numpy(), q.numpy())
            return torch.from_numpy(F), torch.from_numpy(z)

        z0, vin_prev = z0.detach().cpu(), vin_prev.detach().cpu()
    else:
        def step(vin, p, z, q):
            return model.step(vin, p, z, q if pos else None)

    def friction(v, v_prev, state, q):
        z, p = state
        vin = v + lead * (v - v_prev)
        F, z = step(vin, p, z, q)
        return F, (z, vin)

    return friction, (z0, vin_prev)


def simulate_windows(model: LuGreMBNN, plant: RecordPlant, w: LoopWindows, compiled: bool = False) -> RecordLoopResult:
    """The windows re-run in the record's closed loop with the model's friction (``compiled``: the whole loop by
    ``physics.record_loop.run_record_loop_mbnn``, on the CPU, without autograd; the bristle state's warm-up by the
    module)."""
    if compiled:
        with torch.no_grad():  # the warm-up on the model's device, the loop compiled on the CPU
            wm = w.to(next(model.parameters()).device)
            _, (z0, vin_prev) = mbnn_friction(model, wm.warmup, wm.v0, wm.warmup_q, wm.q_init[:, 2])
            return run_record_loop_mbnn(plant, w.reference, w.q_init, w.v0, model.export(), model.cfg.input_lead,
                                        z0, vin_prev, w.disturbance)
    friction, state = mbnn_friction(model, w.warmup, w.v0, w.warmup_q, w.q_init[:, 2])
    return run_record_loop(plant, w.reference, w.q_init, w.v0, friction, state, w.disturbance)


def _squared_errors(model: LuGreMBNN, plant: RecordPlant, w: LoopWindows, compiled: bool) -> Tensor:
    """((u_sim - u) / (kv gain))^2 at every sample of every window, (batch, L) in (m/s)^2: what E averages."""
    res = simulate_windows(model, plant, w, compiled)
    err = (res.force - w.force.to(res.force.device)) / (plant.kv * plant.gain)
    return err.pow(2)


def closed_loop_cost(model: LuGreMBNN, plant: RecordPlant, w: LoopWindows, compiled: bool = False) -> Tensor:
    """E of the module docstring, (mm/s)^2, averaged over every window's samples. ``compiled``: a score, not an
    objective (no autograd; ``simulate_windows``)."""
    return 0.5 * MM2 * _squared_errors(model, plant, w, compiled).mean()


def closed_loop_window_costs(model: LuGreMBNN, plant: RecordPlant, w: LoopWindows, compiled: bool = True) -> Tensor:
    """E of each window, (batch,) in (mm/s)^2: the windows are of one length, so their mean is
    ``closed_loop_cost``. What pairs two models window by window (the folds' intervals); a score by default."""
    return 0.5 * MM2 * _squared_errors(model, plant, w, compiled).mean(dim=-1)


__all__ = ["LoopWindows", "loop_windows", "mbnn_friction", "simulate_windows", "closed_loop_cost",
           "closed_loop_window_costs"]
