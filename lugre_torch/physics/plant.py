"""The stage as the real plant (stiff-stable) and the nominal plant 1/(Js+B).

The real plant is eq 1 with LuGre friction, J dv/dt = u - B v - F(v, z),
force held over each sample of length dt and integrated with ``substeps``
linearly implicit sub-steps (see ``stage_step``). The torch functions are
differentiable and batched over leading dimensions; ``simulate_open_loop``
runs the same arithmetic compiled (``_kernels``) for speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from . import _kernels as K
from ..errors import require
from .friction import friction_force, stribeck_g
from .params import Stage, StribeckSwitch

Tensor = torch.Tensor


def _rhs(v: Tensor, z: Tensor, u: Tensor, stage: Stage, stribeck):
    p = stage.friction
    zdot = v - p.sigma0 * v.abs() / stribeck_g(v, p, stribeck) * z
    vdot = (u - (stage.B + p.sigma2) * v - p.sigma0 * z - p.sigma1 * zdot) / stage.J
    return vdot, zdot


def stage_step(x: Tensor, v: Tensor, z: Tensor, u: Tensor, stage: Stage, dt: float, substeps: int,
               stribeck: Tensor | bool = True):
    """One sample of the real plant with force u held over dt; returns (x, v, z).

    Each sub-step h = dt/substeps is one step of the L-stable second-order
    Rosenbrock W-method ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt 2) on
        z' = v - a(v) z,   J v' = u - (B + sigma2) v - sigma0 z - sigma1 z',
    whose matrix W = I - gamma h M takes the Jacobian M with
    a = sigma0 |v| / g(v) frozen. J det W = J(1 + gha) + gh(B + sigma1 + sigma2)
    + (gh)^2 (a(B + sigma2) + sigma0) > 0 for every h, so the stiff bristles
    (sigma0 = 2.61e6 N/m, sigma0|v|/g ~ 8000 1/s at 40 mm/s) cannot make it
    diverge at any step size. ``_kernels.stage_substeps`` is its compiled twin.
    """
    p = stage.friction
    J, c = stage.J, stage.B + p.sigma1 + p.sigma2
    h = dt / substeps
    gh = K.GAMMA * h
    for _ in range(substeps):
        a = p.sigma0 * v.abs() / stribeck_g(v, p, stribeck)
        kz_v = gh * (p.sigma0 - p.sigma1 * a) / J
        wvv, wzz = 1.0 + gh * c / J, 1.0 + gh * a
        det = wvv * wzz + gh * kz_v
        rv, rz = _rhs(v, z, u, stage, stribeck)
        k1v = (rv * wzz - kz_v * rz) / det
        k1z = (rz * wvv + gh * rv) / det
        k1x = v + gh * k1v
        fv, fz = _rhs(v + h * k1v, z + h * k1z, u, stage, stribeck)
        rv, rz, rx = fv - 2.0 * k1v, fz - 2.0 * k1z, (v + h * k1v) - 2.0 * k1x
        k2v = (rv * wzz - kz_v * rz) / det
        k2z = (rz * wvv + gh * rv) / det
        k2x = rx + gh * k2v
        x = x + h * (1.5 * k1x + 0.5 * k2x)
        v = v + h * (1.5 * k1v + 0.5 * k2v)
        z = z + h * (1.5 * k1z + 0.5 * k2z)
    return x, v, z


def stage_rhs(v: float, z: float, u: float, stage: Stage, stribeck: bool = True):
    """Continuous dynamics (dx/dt, dv/dt, dz/dt) of eq 1, for reference solvers."""
    p = stage.friction
    g = p.Fc + ((p.Fs - p.Fc) * math.exp(-((abs(v) / p.vs) ** p.stribeck_exponent)) if stribeck else 0.0)
    zdot = v - p.sigma0 * abs(v) / g * z
    F = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v
    return v, (u - stage.B * v - F) / stage.J, zdot


def plant_vector(stage: Stage, switch: StribeckSwitch) -> np.ndarray:
    """Pack a plant into the kernels' parameter vector (see ``_kernels``)."""
    f = stage.friction
    vec = np.zeros(K.N_PLANT)
    vec[K.P_J], vec[K.P_B] = stage.J, stage.B
    vec[K.P_FS], vec[K.P_FC], vec[K.P_VS] = f.Fs, f.Fc, f.vs
    vec[K.P_S0], vec[K.P_S1], vec[K.P_S2], vec[K.P_DELTA] = f.sigma0, f.sigma1, f.sigma2, f.stribeck_exponent
    vec[K.P_MODE] = 1.0 if switch.mode == "paper" else 0.0
    vec[K.P_VEXIT] = switch.exit_velocity(f)
    vec[K.P_VSTILL] = switch.standstill_velocity
    vec[K.P_REARM] = switch.rearm_time
    return vec


@dataclass
class OpenLoopResult:
    """Signals at the sample instants t_k = k dt, shape (batch, N), SI units."""

    x: np.ndarray
    v: np.ndarray
    z: np.ndarray
    friction: np.ndarray
    stribeck: np.ndarray


def simulate_open_loop(u, stage: Stage, switch: StribeckSwitch | None = None, dt: float = 5e-4,
                       substeps: int = 20, x0=0.0, v0=0.0, z0=0.0) -> OpenLoopResult:
    """Drive the real plant with force sequences u (batch, N) or (N,), held per sample."""
    require(math.isfinite(dt) and dt > 0, "dt", "> 0 and finite", dt)
    require(isinstance(substeps, (int, float, np.integer, np.floating)) and math.isfinite(substeps)
            and int(substeps) == substeps and substeps >= 1, "substeps", "an integer >= 1", substeps)
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    require(bool(np.isfinite(u).all()), "u", "finite everywhere")
    nb, n = u.shape
    switch = switch or StribeckSwitch(mode="always")
    out = [np.empty((nb, n)) for _ in range(4)] + [np.empty((nb, n), dtype=np.bool_)]
    init = [np.broadcast_to(np.asarray(s, dtype=np.float64), (nb,)).copy() for s in (x0, v0, z0)]
    K.open_loop(u, plant_vector(stage, switch), dt, int(substeps), *init, *out)
    return OpenLoopResult(*out)


def simulate_open_loop_torch(u: Tensor, stage: Stage, dt: float = 5e-4, substeps: int = 20,
                             stribeck: bool = True):
    """Differentiable reference of the open-loop plant (no switch), a Python loop over samples.

    Returns (x, v, z, friction) of shape u.shape at the sample instants.
    """
    zeros = torch.zeros(u.shape[:-1], dtype=u.dtype, device=u.device)
    x, v, z = zeros, zeros, zeros
    xs, vs, zs, fs = [], [], [], []
    for k in range(u.shape[-1]):
        xs.append(x), vs.append(v), zs.append(z)
        fs.append(friction_force(v, z, stage.friction, stribeck))
        x, v, z = stage_step(x, v, z, u[..., k], stage, dt, substeps, stribeck)
    return tuple(torch.stack(s, dim=-1) for s in (xs, vs, zs, fs))


class NominalPlant(torch.nn.Module):
    """The nominal plant 1/(Js+B), discretized exactly for a zero-order-hold input.

    v[k+1] = a v[k] + b f[k] with a = exp(-B T / J), b = (1 - a) / B; the mean
    velocity over the same sample, (x[k+1] - x[k]) / T = c v[k] + d f[k]
    (``mean_velocity``), is what an encoder sees.
    """

    def __init__(self, J: float | torch.Tensor, B: float | torch.Tensor, T: float):
        """J, B: numbers, or tensors (one value per direction of a forward-mode Jacobian, see
        learning.identify.identify_lugre), whose coefficients are then tensors too."""
        super().__init__()
        require(math.isfinite(T) and T > 0, "T", "> 0 and finite", T)
        if isinstance(J, torch.Tensor) or isinstance(B, torch.Tensor):
            exp = torch.exp
        else:
            require(math.isfinite(J) and J > 0, "J", "> 0 and finite", J)
            require(math.isfinite(B) and B > 0, "B", "> 0 and finite", B)
            exp = math.exp
        self.J, self.B, self.T = J, B, T
        self.a = exp(-B * T / J)
        self.b = (1.0 - self.a) / B
        # x[k+1] - x[k] = integral of v(t) = f/B + (v[k] - f/B) exp(-t/tau) over T, tau = J/B
        tau = J / B
        self.c = tau * (1.0 - self.a) / T
        self.d = (1.0 - self.c) / B

    def step(self, v: Tensor, force: Tensor) -> Tensor:
        return self.a * v + self.b * force

    def mean_velocity(self, v: Tensor, force: Tensor) -> Tensor:
        """(x[k+1] - x[k]) / T from v[k] and the force held over the sample."""
        return self.c * v + self.d * force
