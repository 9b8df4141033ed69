"""Learning architecture of Fig. 5: the real plant's records train the MBNN through the nominal plant.

Each command drives the real plant in closed loop (no compensation), which
yields the applied force u and the measured velocity v_meas. The nominal
plant 1/(Js+B), exactly discretized for the held force, is driven by
u - T_f_hat (T_f_hat: the MBNN on v_meas) and gives v_n; the cost is
E = 1/2 mean (v_n - v_meas)^2 in (mm/s)^2 (eq 25) over the region's window.
Gradients come from autograd through the z recurrence and the nominal plant,
both first-order linear recurrences evaluated by a parallel scan.
"""
from __future__ import annotations

import torch

from ..physics.params import Stage
from ..physics.plant import NominalPlant
from .mbnn import LuGreMBNN, coefficient_jacobian, lead_velocity, previous
from .records import MM2, Records
from .scan import constant_recurrence, linear_recurrence
from .sensor_model import alpha_beta_response


def _nominal_velocity(force: torch.Tensor, rec: Records, plant: NominalPlant, method: str = "scan") -> torch.Tensor:
    """v_n of the nominal plant driven by ``force`` (..., batch, N): v_meas at each window start, zero before it.

    With ``rec.sensor_pole``: v_n as the alpha-beta filter would estimate it
    from the nominal plant's (exact, unquantized) motion, the filter taken as
    settled on v_meas at the window start (the stage at rest, or at its first
    velocity peak): there v_hat = v_meas, afterwards v_meas(start) + the
    filter's response to the mean velocity's departure from it.
    """
    k = torch.arange(force.shape[-1], device=force.device)
    start = rec.start.unsqueeze(1)
    # v_n[k] = a v_n[k-1] + b force[k-1] (exact ZOH); no drive before the window start, so v_n is zero
    # there and the start's drive v_meas is its value (the recurrence restarts with one constant a)
    drive = torch.cat([torch.zeros_like(force[..., :1]), plant.b * force[..., :-1]], dim=-1)
    drive = torch.where(k < start, 0.0, drive)
    drive = torch.where(k == start, rec.v_meas, drive)
    v_n = constant_recurrence(plant.a, drive, method)
    if rec.sensor_pole is None:
        return v_n
    v0 = rec.v_meas.gather(1, start)
    # the encoder sees the mean velocity over each sample (index k: over [k-1, k])
    departure = plant.mean_velocity(v_n[..., :-1], force[..., :-1]) - v0
    departure = torch.where(k[1:] <= start, 0.0, departure)
    departure = torch.cat([torch.zeros_like(departure[..., :1]), departure], dim=-1)
    return torch.where(k < start, 0.0, v0 + alpha_beta_response(departure, rec.sensor_pole, method))


def nominal_response(model: LuGreMBNN, nominal: Stage, rec: Records, method: str = "scan"):
    """v_n of the nominal plant driven by u - T_f_hat, restarted at each window start; also T_f_hat.

    method: 'scan' (the fast path: networks on the whole record at once,
    parallel scans), 'loop' (same, sequential recurrences) or 'step' (the
    plain reference: ``LuGreMBNN.step`` called sample by sample, sequential
    nominal plant).
    """
    friction, _ = model(rec.v_meas, method=method, x_meas=rec.x_meas)
    plant = NominalPlant(nominal.J, nominal.B, model.T)
    v_n = _nominal_velocity(rec.u - friction, rec, plant, "loop" if method == "step" else method)
    return v_n, friction


def _window_cost(v_n: torch.Tensor, rec: Records) -> torch.Tensor:
    window = torch.arange(v_n.shape[-1], device=v_n.device).unsqueeze(0) >= rec.start.unsqueeze(1)
    err2 = (v_n - rec.v_meas).pow(2) * window
    return 0.5 * MM2 * err2.sum() / window.sum()


def cost(model: LuGreMBNN, nominal: Stage, rec: Records, method: str = "scan") -> torch.Tensor:
    """E = 1/2 mean over the window of (v_n - v_meas)^2, in (mm/s)^2 (eq 25)."""
    v_n, _ = nominal_response(model, nominal, rec, method)
    return _window_cost(v_n, rec)


def floor_cost(true: Stage, rec: Records, T: float) -> float:
    """E of a learner that knew the simulated plant exactly: what the measurement alone costs.

    Its nominal plant has the true J and B, and its friction estimate is the
    force the stage felt, held over each sample: F[k] = u[k] - (v[k+1] - a v[k]) / b
    from the true velocity (known in simulation only). With an exact sensor
    (v_meas = v) this is zero to rounding; the rest is the alpha-beta filter's
    lag and the encoder's quantization, less with ``rec.sensor_pole``.
    """
    plant = NominalPlant(true.J, true.B, T)
    v = rec.v
    felt = rec.u[:, :-1] - (v[:, 1:] - plant.a * v[:, :-1]) / plant.b
    felt = torch.cat([felt, rec.friction[:, -1:]], dim=-1)  # the last sample drives nothing in the window
    return float(_window_cost(_nominal_velocity(rec.u - felt, rec, plant), rec))


# ----------------------------------------------------------------------------
# Jacobian of the residuals by forward-mode autograd (for Levenberg-Marquardt)
# ----------------------------------------------------------------------------
def _coefficient_residuals(nominal: Stage, rec: Records, T: float, input_lead: float = 0.0):
    """residuals(theta, varphi, phi, sigma1[, nominal_plant][, additive=a]): (v_n - v_meas) in mm/s over
    the window, from coefficient sequences (any leading dims broadcast) at the nets' input (v_meas
    advanced by ``input_lead`` samples), through ``nominal``'s plant unless another is given; ``additive``
    the extra inputs' additive force a_nn (N, model.inputs), T_f = phi z + sigma1 v + a. Shared by the
    nets' Jacobian and ``identify_lugre``."""
    plant = NominalPlant(nominal.J, nominal.B, T)
    v = lead_velocity(rec.v_meas, input_lead)
    v_prev = previous(v)
    window = torch.arange(v.shape[-1], device=v.device).unsqueeze(0) >= rec.start.unsqueeze(1)

    def residuals(theta, varphi, phi, sigma1, nominal_plant: NominalPlant | None = None, additive=None):
        z = linear_recurrence(varphi, theta * (v + v_prev), 0.0, "scan")
        friction = phi * z + sigma1 * v
        if additive is not None:
            friction = friction + additive
        v_n = _nominal_velocity(rec.u - friction, rec, nominal_plant or plant)
        return ((v_n - rec.v_meas) * 1e3)[..., window]

    return residuals


def residual_jacobian(model: LuGreMBNN, nominal: Stage, rec: Records):
    """(r, J): residuals in mm/s over the window (M,) and their Jacobian (M, P) w.r.t. model.parameters().

    Both by autograd (``mbnn.coefficient_jacobian``): per-sample Jacobians of
    each net w.r.t. its weights, pushed through the z recurrence and the
    nominal plant by one forward-mode jvp carrying all P directions at once.
    """
    return coefficient_jacobian(model, model._input_velocity(rec.v_meas),
                                _coefficient_residuals(nominal, rec, model.T, model.cfg.input_lead), rec.x_meas)
