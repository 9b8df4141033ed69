"""The torch twin of the real plant's integration: a reference for the compiled kernels' tests.

Line for line the arithmetic of ``lugre_torch.physics._kernels`` (``_rhs``, ``zdot_slope``, ``ros2_step``,
``stage_sample``), batched and differentiable; ``tests/test_kernels.py`` pins each kernel to its twin here, and
``tests/test_plant.py`` checks the twin's gradients. ``stage_rhs`` is eq 1 with the stage's effects for the
reference solvers (explicit Euler). Nothing in ``lugre_torch`` imports this module.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from lugre_torch.physics import _kernels as K
from lugre_torch.physics import integrate as I
from lugre_torch.physics.friction import friction_force, stribeck_g
from lugre_torch.physics.integrate import IntegratorConfig
from lugre_torch.physics.params import LuGre, Stage
from lugre_torch.physics.plant import local_friction, ripple_force

Tensor = torch.Tensor


def rhs(x: Tensor, v: Tensor, z: Tensor, u: Tensor, stage: Stage, stribeck, t):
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
    rv, rz, a, m = rhs(x, v, z, u, stage, stribeck, t)
    ghm = gh * m if slope else gh
    kz_v = gh * (p.sigma0 - p.sigma1 * a) / J
    wvv, wzz = 1.0 + (gh * (B + p.sigma2) + ghm * p.sigma1) / J, 1.0 + gh * a
    det = wvv * wzz + ghm * kz_v
    k1v = (rv * wzz - kz_v * rz) / det
    k1z = (rz * wvv + ghm * rv) / det
    k1x = v + gh * k1v
    fv, fz, *_ = rhs(x + h * k1x, v + h * k1v, z + h * k1z, u, stage, stribeck, t + h)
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
