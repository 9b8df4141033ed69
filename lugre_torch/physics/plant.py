"""The stage as the real plant (stiff-stable) and the nominal plant 1/(Js+B).

The real plant is eq 1 with LuGre friction, J dv/dt = u - B v - F(v, z) (plus
the ripple and level effects of ``params.Effects``), force held over each
sample of length dt and integrated by linearly implicit ROS2 sub-steps, fixed
or error-controlled (``physics.integrate``), compiled (``_kernels``):
``simulate_open_loop``. The torch twin of that integration, the kernels' test
reference, is ``tests/references/plant_torch.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from . import _kernels as K
from . import layout as L
from ..errors import ConfigError, require
from .integrate import IntegratorConfig
from .params import Effects, LuGre, Stage, StribeckSwitch

Tensor = torch.Tensor


def local_friction(stage: Stage, x, v, t) -> LuGre:
    """The stage's LuGre parameters at position x, direction sgn v and time t (params.Effects): Fs and Fc
    become tensors of x's shape (or stay numbers when the effects leave the levels alone)."""
    e, p = stage.effects, stage.friction
    if e.levels_neutral:
        return p
    f = 1.0
    if e.coulomb_variation != 0:
        f = f * (1.0 + e.coulomb_variation * torch.sin(K.TWO_PI * x / e.coulomb_wavelength))
    if e.drift_rate != 0:
        f = f * (1.0 + e.drift_rate * t)
    neg = v < 0
    fs = torch.where(neg, p.Fs * e.negative_static * f, p.Fs * f)
    fc = torch.where(neg, p.Fc * e.negative_coulomb * f, p.Fc * f)
    return replace(p, Fs=fs, Fc=fc)


def ripple_force(x, effects: Effects):
    """sum_k A_k sin(2 pi k x / pitch + phi_k) in N (params.Effects) for a tensor or an array x (m)."""
    sin = torch.sin if isinstance(x, Tensor) else np.sin
    phases = list(effects.ripple_phase) + [0.0] * (len(effects.ripple_amplitude) - len(effects.ripple_phase))
    r = 0.0 * x
    for k, (amp, ph) in enumerate(zip(effects.ripple_amplitude, phases)):
        if amp != 0:
            r = r + amp * sin(K.TWO_PI * (k + 1) * x / effects.pitch + ph)
    return r


def plant_vector(stage: Stage, switch: StribeckSwitch) -> np.ndarray:
    """Pack a plant (its effects too) and its Stribeck switch into the kernels' parameter vector (``layout.PLANT``)."""
    f, e = stage.friction, stage.effects
    return L.PLANT.vector(J=stage.J, B=stage.B, FS=f.Fs, FC=f.Fc, VS=f.vs, S0=f.sigma0, S1=f.sigma1, S2=f.sigma2,
                          DELTA=f.stribeck_exponent, MODE=1.0 if switch.mode == "paper" else 0.0,
                          VEXIT=switch.exit_velocity(f), VSTILL=switch.standstill_velocity, REARM=switch.rearm_time,
                          CVAR=e.coulomb_variation, CWAVE=e.coulomb_wavelength, NEGC=e.negative_coulomb,
                          NEGS=e.negative_static, DRIFT=e.drift_rate, PITCH=e.pitch, RIPPLE=e.ripple_amplitude,
                          RIPPLE_PHASE=e.ripple_phase)


@dataclass
class OpenLoopResult:
    """Signals at the sample instants t_k = k dt, shape (batch, N), SI units."""

    x: np.ndarray
    v: np.ndarray
    z: np.ndarray
    friction: np.ndarray
    stribeck: np.ndarray


def simulate_open_loop(u, stage: Stage, switch: StribeckSwitch | None = None, dt: float = 5e-4,
                       integrator: IntegratorConfig | None = None, x0=0.0, v0=0.0, z0=0.0) -> OpenLoopResult:
    """Drive the real plant with force sequences u (batch, N) or (N,), held per sample (``integrator``: the
    default ``IntegratorConfig()``)."""
    require(math.isfinite(dt) and dt > 0, "dt", "> 0 and finite", dt)
    integrator = (integrator or IntegratorConfig()).validate("integrator")
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    require(bool(np.isfinite(u).all()), "u", "finite everywhere")
    nb, n = u.shape
    switch = switch or StribeckSwitch(mode="always")
    out = [np.empty((nb, n)) for _ in range(4)] + [np.empty((nb, n), dtype=np.bool_)]
    init = [np.broadcast_to(np.asarray(s, dtype=np.float64), (nb,)).copy() for s in (x0, v0, z0)]
    status = np.zeros(nb, dtype=np.int64)
    K.open_loop(u, plant_vector(stage, switch), dt, integrator.vector(), *init, *out, status)
    check_steps(status, dt, "integrator")
    return OpenLoopResult(*out)


def check_steps(status: np.ndarray, dt: float, path: str = "plant.integrator") -> None:
    """A kernel's status (ROS2 steps per row, or -(k + 1): sample k ran past the step budget) as a ConfigError."""
    bad = status < 0
    if bad.any():
        k = int(-status[bad].max() - 1)
        raise ConfigError(f"{path}.tolerance: too tight to integrate: sample {k} (t = {k * dt:.6g} s) needed more than "
                          f"{path}.max_steps ROS2 steps; raise the tolerance (or max_steps)")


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
