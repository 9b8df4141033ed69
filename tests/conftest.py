"""Shared references for the physics tests.

The reference right-hand side here is written from the paper's eqs 1-4 and
eq 6 (with the exponent delta of Canudas de Wit et al. 1995), independently
of ``lugre_torch``; the tests integrate it with scipy's Radau at tight
tolerances. Everything is float64.
"""
from __future__ import annotations

import os

# pytest-xdist runs two test processes on the two cores: one thread each (torch, BLAS, numba), set before they
# are imported, so the processes do not oversubscribe the cores (the scripts the tests run inherit it)
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from lugre_torch.physics.params import LuGre, Stage

# Canudas de Wit, Olsson, Astrom, Lischinsky (1995), IEEE TAC 40(3), section IV:
# sigma0 = 1e5 N/m, sigma1 = sqrt(1e5) N s/m, sigma2 = 0.4 N s/m, Fc = 1 N,
# Fs = 1.5 N, vs = 1e-3 m/s, g(v) = Fc + (Fs - Fc) exp(-(v/vs)^2), unit mass.
CDW = dict(Fs=1.5, Fc=1.0, vs=1e-3, sigma0=1e5, sigma1=math.sqrt(1e5), sigma2=0.4, stribeck_exponent=2.0)
# Stage requires B > 0; the 1995 example has no separate plant damping. 1e-9 N s/m
# (0.4 ppm of sigma2 = 0.4) is kept identically in every reference below.
CDW_B = 1e-9

RADAU = dict(method="Radau", rtol=1e-10)


def cdw_lugre() -> LuGre:
    return LuGre(**CDW)


def cdw_stage() -> Stage:
    return Stage(J=1.0, B=CDW_B, friction=cdw_lugre())


def g_ref(v, p: LuGre):
    """Eq 6 with exponent delta: Fc + (Fs - Fc) exp(-(|v|/vs)^delta), N."""
    return p.Fc + (p.Fs - p.Fc) * np.exp(-((np.abs(v) / p.vs) ** p.stribeck_exponent))


def lugre_force_ref(v, z, p: LuGre):
    """Eqs 2-4: F = sigma0 z + sigma1 (v - sigma0 |v| z / g(v)) + sigma2 v, N."""
    zdot = v - p.sigma0 * np.abs(v) * z / g_ref(v, p)
    return p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v


def stage_ode(stage: Stage, force):
    """(t, [x, v, z]) -> d/dt of eq 1 + LuGre, with ``force(t, x)`` the applied force in N."""
    p, J, B = stage.friction, stage.J, stage.B

    def rhs(t, y):
        x, v, z = y
        g = p.Fc + (p.Fs - p.Fc) * math.exp(-((abs(v) / p.vs) ** p.stribeck_exponent))
        zdot = v - p.sigma0 * abs(v) * z / g
        F = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v
        return [v, (force(t, x) - B * v - F) / J, zdot]

    return rhs


def radau_held_force(stage: Stage, u: np.ndarray, dt: float, atol) -> np.ndarray:
    """States [x, v, z] at t_k = k dt (shape (N, 3)) under force u[k] held on [t_k, t_{k+1}).

    Each sample interval is a separate Radau solve from the previous state, so
    the force discontinuities sit exactly on the interval ends.
    """
    out = np.zeros((len(u), 3))
    y = np.zeros(3)
    for k in range(len(u) - 1):
        uk = float(u[k])
        sol = solve_ivp(stage_ode(stage, lambda t, x: uk), (0.0, dt), y, atol=atol, **RADAU)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        out[k + 1] = y
    return out


def effects_ode(stage: Stage, u: float, stribeck: bool, t0: float):
    """(t, [x, v, z]) -> d/dt of eq 1 + LuGre with every effect of ``stage.effects`` (params.Effects),
    written out from its docstring: levels (1 + cvar sin(2 pi x / wavelength)) (1 + drift t), the negative
    direction's factors, the ripple sum_k A_k sin(2 pi k x / pitch + phi_k); t is t0 + the solver's time."""
    p, e, J, B = stage.friction, stage.effects, stage.J, stage.B

    def rhs(t, y):
        x, v, z = y
        lev = (1 + e.coulomb_variation * math.sin(2 * math.pi * x / e.coulomb_wavelength)) * (1 + e.drift_rate * (t0 + t))
        fc = p.Fc * lev * (e.negative_coulomb if v < 0 else 1.0)
        fs = p.Fs * lev * (e.negative_static if v < 0 else 1.0)
        g = fc + ((fs - fc) * math.exp(-((abs(v) / p.vs) ** p.stribeck_exponent)) if stribeck else 0.0)
        zdot = v - p.sigma0 * abs(v) * z / g
        F = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v
        rip = sum(a * math.sin(2 * math.pi * (k + 1) * x / e.pitch + ph)
                  for k, (a, ph) in enumerate(zip(e.ripple_amplitude, e.ripple_phase)))
        return [v, (u - rip - B * v - F) / J, zdot]

    return rhs


def radau_effects(stage: Stage, u, stribeck, dt: float, x0: float = 0.0) -> np.ndarray:
    """``radau_held_force`` for ``effects_ode``: states [x, v, z] at t_k under u[k] and the Stribeck flag
    stribeck[k] held on [t_k, t_{k+1}) (a Radau solve per sample, rtol 1e-10), from rest at x0 (m)."""
    out = np.zeros((len(u), 3))
    y = np.array([x0, 0.0, 0.0])
    out[0] = y
    for k in range(len(u) - 1):
        sol = solve_ivp(effects_ode(stage, float(u[k]), bool(stribeck[k]), k * dt), (0.0, dt), y,
                        atol=[1e-13, 1e-12, 1e-15], **RADAU)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        out[k + 1] = y
    return out


@pytest.fixture
def ref():
    """The reference helpers of this module, for the test files."""
    return SimpleNamespace(CDW=CDW, CDW_B=CDW_B, RADAU=RADAU, cdw_lugre=cdw_lugre, cdw_stage=cdw_stage,
                           g_ref=g_ref, lugre_force_ref=lugre_force_ref, stage_ode=stage_ode,
                           radau_held_force=radau_held_force, radau_effects=radau_effects)


def residual_model(cfg, nominal: Stage, prior: LuGre, stribeck: bool, seed: int, size: float = 0.02, T: float = 5e-4):
    """A residual MBNN on ``prior`` whose nets' outputs are small but nonzero (a generic trained state), the same
    for the same ``seed`` in every process: its hidden layers are drawn by nn.Linear from torch's global generator,
    seeded here (torch seeds it at random in each process otherwise)."""
    from lugre_torch.learning.mbnn import LuGreMBNN

    torch.manual_seed(seed)
    model = LuGreMBNN(cfg, nominal.friction, T, stribeck)
    model.use_prior(prior)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for net in (model.theta_nn, model.varphi_nn, model.phi_nn):
            net.output_layer.weight.copy_(size * torch.randn(net.output_layer.weight.shape, generator=g, dtype=torch.float64))
            net.output_layer.bias.fill_(0.1 * size)
    return model


@pytest.fixture(scope="module")
def one_torch_thread():
    """For modules of tiny nets: torch's intra-op threads only add overhead (and contention on a shared machine)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
