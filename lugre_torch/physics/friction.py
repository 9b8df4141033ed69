"""LuGre friction in torch: g(v), steady state, dynamics and discrete z-updates.

All functions take tensors with arbitrary leading (batch) dimensions, are
differentiable, and keep the dtype of their input (float64 recommended: the
bristle stiffness is 2.61e6 N/m). Equation numbers are the paper's.
"""
from __future__ import annotations

import torch

from .params import LuGre

Tensor = torch.Tensor


def stribeck_g(v: Tensor, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta) (eq 6), in N.

    ``stribeck`` False (or a bool tensor, elementwise) gives the paper's
    modified g = Fc used after the motion start.
    """
    if isinstance(stribeck, bool) and not stribeck:
        return p.Fc + torch.zeros_like(v)  # (not full_like: the parameters may be tensors, see identify_lugre)
    full = p.Fc + (p.Fs - p.Fc) * torch.exp(-(v.abs() / p.vs) ** p.stribeck_exponent)
    return full if isinstance(stribeck, bool) else torch.where(stribeck, full, p.Fc)


def steady_state_friction(v: Tensor, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """Friction at constant velocity (eq 5 without the plant's B): g(v) sgn(v) + sigma2 v."""
    return stribeck_g(v, p, stribeck) * torch.sign(v) + p.sigma2 * v


def bristle_rate(v: Tensor, z: Tensor, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """dz/dt = v - sigma0 |v| z / g(v) (eq 2), in m/s."""
    return v - p.sigma0 * v.abs() / stribeck_g(v, p, stribeck) * z


def friction_force(v: Tensor, z: Tensor, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """F = sigma0 z + sigma1 dz/dt + sigma2 v (eqs 3-4), in N."""
    return p.sigma0 * z + p.sigma1 * bristle_rate(v, z, p, stribeck) + p.sigma2 * v


def decay_rate(v: Tensor, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """a(v) = sigma0 |v| / g(v), 1/s: dz/dt = v - a z. At 40 mm/s it is ~8000 1/s."""
    return p.sigma0 * v.abs() / stribeck_g(v, p, stribeck)


def _phi1(x: Tensor) -> Tensor:
    """(1 - e^-x)/x, continued by 1 at x = 0, stable for every x >= 0."""
    small = x < 1e-8
    safe = torch.where(small, torch.ones_like(x), x)
    return torch.where(small, 1.0 - 0.5 * x, -torch.expm1(-safe) / safe)


def z_update_exact(z: Tensor, v: Tensor, h: float, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """Exact solution of dz/dt = v - a(v) z over h with v held: z e^{-ah} + v h (1-e^{-ah})/(ah)."""
    a = decay_rate(v, p, stribeck)
    return z * torch.exp(-a * h) + v * h * _phi1(a * h)


def z_update_backward_euler(z: Tensor, v: Tensor, h: float, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """Backward Euler with v held: z1 = (z + h v) / (1 + h a(v)). Unconditionally stable."""
    return (z + h * v) / (1.0 + h * decay_rate(v, p, stribeck))


def bilinear_coefficients(v: Tensor, v_prev: Tensor, T: float, p: LuGre, stribeck: Tensor | bool = True):
    """The analytic coefficient functions the MBNN's networks replace.

    Returns (theta, varphi, phi) of eqs 17, 16 and 14:
    theta(v_k) = (T/2) / (1 + T/2 a(v_k)),
    varphi(v_k, v_{k-1}) = (1 - T/2 a(v_{k-1})) / (1 + T/2 a(v_k)),
    phi(v_k) = sigma0 (1 - sigma1 |v_k| / g(v_k)).
    """
    a_k = decay_rate(v, p, stribeck)
    a_km1 = decay_rate(v_prev, p, stribeck)
    den = 1.0 + 0.5 * T * a_k
    theta = 0.5 * T / den
    varphi = (1.0 - 0.5 * T * a_km1) / den
    phi = p.sigma0 * (1.0 - p.sigma1 * v.abs() / stribeck_g(v, p, stribeck))
    return theta, varphi, phi


def z_update_bilinear(z_prev: Tensor, v: Tensor, v_prev: Tensor, T: float, p: LuGre,
                      stribeck: Tensor | bool = True) -> Tensor:
    """Eq 15: z(k) = varphi(v_k, v_{k-1}) z(k-1) + theta(v_k) (v_k + v_{k-1})."""
    theta, varphi, _ = bilinear_coefficients(v, v_prev, T, p, stribeck)
    return varphi * z_prev + theta * (v + v_prev)


def bilinear_friction(z: Tensor, v: Tensor, T: float, p: LuGre, stribeck: Tensor | bool = True) -> Tensor:
    """Eq 13: T_f(k) = phi(v_k) z(k) + sigma1 v_k."""
    _, _, phi = bilinear_coefficients(v, v, T, p, stribeck)
    return phi * z + p.sigma1 * v
