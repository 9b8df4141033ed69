"""The stage as the real plant (stiff-stable) and the nominal plant 1/(Js+B).

The real plant is eq 1 with LuGre friction, J dv/dt = u - B v - F(v, z) (plus
the ripple and level effects of ``params.Effects``), force held over each
sample of length dt and integrated by linearly implicit ROS2 sub-steps, fixed
or error-controlled (see ``stage_step``). The torch functions are
differentiable and batched over leading dimensions; ``simulate_open_loop``
runs the same arithmetic compiled (``_kernels``) for speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from . import _kernels as K
from . import integrate as I
from ..errors import ConfigError, require
from .friction import friction_force, stribeck_g
from .integrate import IntegratorConfig
from .params import MAX_RIPPLE_HARMONICS, Effects, LuGre, Stage, StribeckSwitch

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


def _rhs(x: Tensor, v: Tensor, z: Tensor, u: Tensor, stage: Stage, stribeck, t):
    """(dv/dt, dz/dt) of eq 1 with the stage's effects, a = sigma0 |v| / g(v) at the local levels, and m = dz'/dv."""
    p = local_friction(stage, x, v, t)
    g = stribeck_g(v, p, stribeck)
    a = p.sigma0 * v.abs() / g
    zdot = v - a * z
    vdot = (u - ripple_force(x, stage.effects) - (stage.B + p.sigma2) * v - p.sigma0 * z - p.sigma1 * zdot) / stage.J
    return vdot, zdot, a, zdot_slope(v, z, p, g)


def zdot_slope(v: Tensor, z: Tensor, p: LuGre, g: Tensor) -> Tensor:
    """m = d(dz/dt)/dv = 1 - (sigma0 z sgn v / g) (1 - |v| g'(|v|) / g), clipped to [0, 1].

    With the Stribeck curve |v| g'(|v|) = -(g - Fc) delta (|v|/vs)^delta (0 where the curve is off: g = Fc);
    m is 1 at v = 0 and ~0 in steady sliding. ``_kernels.zdot_slope`` is the compiled twin.
    """
    wg = (g - p.Fc) * p.stribeck_exponent * (v.abs() / p.vs) ** p.stribeck_exponent / g  # 0 where g = Fc
    return torch.clamp(1.0 - p.sigma0 * z / g * torch.sign(v) * (1.0 + wg), 0.0, 1.0)


def ros2_step(x: Tensor, v: Tensor, z: Tensor, u: Tensor, stage: Stage, h, t, stribeck: Tensor | bool = True,
              slope: bool = False):
    """One ROS2 step of size h (a number or a tensor of x's shape) from t; returns (x, v, z, ex, ev, ez).

    The L-stable second-order Rosenbrock W-method ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt 2) on
        x' = v,  z' = v - a z,  J v' = u - ripple(x) - (B + sigma2) v - sigma0 z - sigma1 z',
    whose matrix W = I - gamma h M takes the Jacobian M with dz'/dz = -a, a = sigma0 |v| / g(v), and
    dz'/dv = m: ``zdot_slope`` (clipped to [0, 1]) when ``slope`` (the ros2 rule), else 1 (a frozen: the fixed
    and doubling rules); the x-dependence of the ripple and the levels left out (a W-method is second order
    for any W, and the nearer M is to the Jacobian, the smaller its error).
    J det W = J(1 + gha) + gh(B + sigma2 + sigma1 m) + (gh)^2 (a(B + sigma2) + m sigma0) > 0 for every
    h and m >= 0, so the stiff bristles (sigma0|v|/g ~ 4000 1/s at 40 mm/s) cannot make it diverge at any
    step size. (ex, ev, ez) = h (k1 + k2) / 2 is the difference to the embedded
    first-order solution y + h k1, the local error estimate. ``_kernels.ros2_step`` is its compiled twin.
    """
    J, B = stage.J, stage.B
    gh = K.GAMMA * h
    p = stage.friction  # the sigmas (the effects change only the levels Fs, Fc)
    rv, rz, a, m = _rhs(x, v, z, u, stage, stribeck, t)
    ghm = gh * m if slope else gh
    kz_v = gh * (p.sigma0 - p.sigma1 * a) / J
    wvv, wzz = 1.0 + (gh * (B + p.sigma2) + ghm * p.sigma1) / J, 1.0 + gh * a
    det = wvv * wzz + ghm * kz_v
    k1v = (rv * wzz - kz_v * rz) / det
    k1z = (rz * wvv + ghm * rv) / det
    k1x = v + gh * k1v
    fv, fz, *_ = _rhs(x + h * k1x, v + h * k1v, z + h * k1z, u, stage, stribeck, t + h)
    rv, rz, rx = fv - 2.0 * k1v, fz - 2.0 * k1z, (v + h * k1v) - 2.0 * k1x
    k2v = (rv * wzz - kz_v * rz) / det
    k2z = (rz * wvv + ghm * rv) / det
    k2x = rx + gh * k2v
    return (x + h * (1.5 * k1x + 0.5 * k2x), v + h * (1.5 * k1v + 0.5 * k2v), z + h * (1.5 * k1z + 0.5 * k2z),
            0.5 * h * (k1x + k2x), 0.5 * h * (k1v + k2v), 0.5 * h * (k1z + k2z))


def stage_step(x: Tensor, v: Tensor, z: Tensor, u: Tensor, stage: Stage, dt: float, integrator: IntegratorConfig,
               stribeck: Tensor | bool = True, t: float = 0.0, state: tuple[Tensor, Tensor] | None = None):
    """One sample [t, t + dt) of the real plant with force u held; returns (x, v, z, state).

    The rule of ``integrator`` (``physics.integrate``), each element of the batch with its own step size;
    ``state`` = (h, err_prev), the step controller's (None: a first sample), is returned for the next sample.
    ``_kernels.stage_sample`` is the compiled twin (without its step budget).
    """
    n = int(integrator.substeps)
    hmax = dt / n
    if state is None:
        state = (torch.zeros_like(x), torch.ones_like(x))
    if integrator.method == "fixed":
        for i in range(n):
            x, v, z, *_ = ros2_step(x, v, z, u, stage, hmax, t + i * hmax, stribeck)
        return x, v, z, state
    p, tol = stage.friction, integrator.tolerance
    sx, sv, sz = I.ERR_X * tol, I.ERR_V * tol, tol * I.ERR_Z * p.Fc / p.sigma0
    done = torch.zeros_like(x)
    active = torch.ones_like(x, dtype=torch.bool)
    if integrator.method == "ros2_doubling":
        sx, sv, sz = 3.0 * sx, 3.0 * sv, 3.0 * sz
        hmin = hmax * 0.5 ** I.MAX_HALVINGS
        h = torch.full_like(x, hmax)
        while bool(active.any()):
            last = done + h >= dt * (1.0 - 1e-12)
            h = torch.where(last, dt - done, h)
            x1, v1, z1, *_ = ros2_step(x, v, z, u, stage, h, t + done, stribeck)
            xh, vh, zh, *_ = ros2_step(x, v, z, u, stage, 0.5 * h, t + done, stribeck)
            xh, vh, zh, *_ = ros2_step(xh, vh, zh, u, stage, 0.5 * h, t + done + 0.5 * h, stribeck)
            err = torch.maximum((xh - x1).abs() / sx, torch.maximum((vh - v1).abs() / sv, (zh - z1).abs() / sz))
            ok = active & ((err <= 1.0) | (h <= hmin))
            x, v, z = torch.where(ok, xh, x), torch.where(ok, vh, v), torch.where(ok, zh, z)
            grow = h * torch.clamp(I.SAFETY * torch.clamp(err, min=1e-12) ** (-1.0 / 3.0), max=I.DOUBLING_FAC_MAX)
            shrink = h * torch.clamp(I.SAFETY * torch.clamp(err, min=1e-300) ** (-1.0 / 3.0), min=I.FAC_MIN)
            done = torch.where(ok, done + h, done)
            active = active & ~(ok & last)
            h = torch.where(ok, torch.clamp(grow, max=hmax), torch.where(active, shrink, h))
        return x, v, z, (torch.full_like(x, hmax), state[1])
    h, errp = state
    fresh = ~(h > 0) | (h > hmax)
    h, errp = torch.where(fresh, torch.full_like(h, hmax), h), torch.where(fresh, torch.ones_like(errp), errp)
    h_next = h
    while bool(active.any()):
        last = done + h >= dt * (1.0 - 1e-12)
        hs = torch.where(last, dt - done, h)
        x1, v1, z1, ex, ev, ez = ros2_step(x, v, z, u, stage, hs, t + done, stribeck, slope=True)
        err = torch.maximum(ex.abs() / sx, torch.maximum(ev.abs() / sv, ez.abs() / sz))
        ok = active & (err <= 1.0)
        active = active & ~torch.isnan(err)  # NaN: no finer step helps (the kernel stops the row)
        x, v, z = torch.where(ok, x1, x), torch.where(ok, v1, v), torch.where(ok, z1, z)
        e = torch.clamp(err, min=I.ERR_FLOOR)
        fac = torch.clamp(I.SAFETY * e ** (-I.PI_KI) * errp ** I.PI_KP, min=I.FAC_MIN, max=I.FAC_MAX)
        shrink = hs * torch.clamp(I.SAFETY * torch.clamp(err, min=1e-300) ** (-1.0 / I.ORDER), min=I.FAC_MIN)
        errp = torch.where(ok, e, errp)
        finished = ok & last
        h_next = torch.where(finished, torch.clamp(torch.maximum(hs * fac, torch.where(hs < h, h, 0.0 * h)), max=hmax),
                             h_next)
        done = torch.where(ok, done + hs, done)
        h = torch.where(ok, torch.clamp(hs * fac, max=hmax), torch.where(active, shrink, h))
        active = active & ~finished
    return x, v, z, (h_next, errp)


def stage_rhs(v: float, z: float, u: float, stage: Stage, stribeck: bool = True, x: float = 0.0, t: float = 0.0):
    """Continuous dynamics (dx/dt, dv/dt, dz/dt) of eq 1 with the stage's effects, for reference solvers."""
    p, e = stage.friction, stage.effects
    lev = (1.0 + e.coulomb_variation * math.sin(K.TWO_PI * x / e.coulomb_wavelength)) * (1.0 + e.drift_rate * t)
    fs, fc = (p.Fs * e.negative_static, p.Fc * e.negative_coulomb) if v < 0 else (p.Fs, p.Fc)
    fs, fc = fs * lev, fc * lev
    g = fc + ((fs - fc) * math.exp(-((abs(v) / p.vs) ** p.stribeck_exponent)) if stribeck else 0.0)
    zdot = v - p.sigma0 * abs(v) / g * z
    F = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v
    return v, (u - float(ripple_force(np.float64(x), e)) - stage.B * v - F) / stage.J, zdot


def plant_vector(stage: Stage, switch: StribeckSwitch) -> np.ndarray:
    """Pack a plant (its effects too) and its Stribeck switch into the kernels' parameter vector."""
    f, e = stage.friction, stage.effects
    assert K.N_RIPPLE == MAX_RIPPLE_HARMONICS
    vec = np.zeros(K.N_PLANT)
    vec[K.P_CVAR], vec[K.P_CWAVE], vec[K.P_DRIFT] = e.coulomb_variation, e.coulomb_wavelength, e.drift_rate
    vec[K.P_NEGC], vec[K.P_NEGS], vec[K.P_PITCH] = e.negative_coulomb, e.negative_static, e.pitch
    vec[K.P_RIPPLE:K.P_RIPPLE + len(e.ripple_amplitude)] = e.ripple_amplitude
    vec[K.P_RIPPLE + K.N_RIPPLE:K.P_RIPPLE + K.N_RIPPLE + len(e.ripple_phase)] = e.ripple_phase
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


def simulate_open_loop_torch(u: Tensor, stage: Stage, dt: float = 5e-4, integrator: IntegratorConfig | None = None,
                             stribeck: bool = True):
    """Differentiable reference of the open-loop plant (no switch), a Python loop over samples.

    Returns (x, v, z, friction) of shape u.shape at the sample instants.
    """
    integrator = integrator or IntegratorConfig()
    zeros = torch.zeros(u.shape[:-1], dtype=u.dtype, device=u.device)
    x, v, z = zeros, zeros, zeros
    xs, vs, zs, fs = [], [], [], []
    state = None
    for k in range(u.shape[-1]):
        xs.append(x), vs.append(v), zs.append(z)
        fs.append(friction_force(v, z, local_friction(stage, x, v, k * dt), stribeck))
        x, v, z, state = stage_step(x, v, z, u[..., k], stage, dt, integrator, stribeck, k * dt, state)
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
