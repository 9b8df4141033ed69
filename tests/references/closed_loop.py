"""A closed loop whose compensator runs outside the kernel: the reference for the exported step's tests.

``run_closed_loop_external`` is ``_kernels.closed_loop``'s statement for statement, the plant and switch being
the kernel's own compiled functions, for one experiment; ``tests/test_export.py`` runs the exported C step
(through ctypes) and the ONNX graph in it and compares with the kernel's MBNN kinds. Nothing in ``lugre_torch``
imports this module.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from lugre_torch.physics import _kernels as K
from lugre_torch.physics import layout as L
from lugre_torch.physics.loop import ClosedLoopResult, Loop
from lugre_torch.physics.plant import check_steps


def run_closed_loop_external(loop: Loop, v_ref, a_ref, x_ref, compensate: Callable[..., float],
                             with_position: bool = False) -> ClosedLoopResult:
    """``run_closed_loop`` for one experiment with a compensator outside the kernel, sample by sample.

    ``compensate(v_meas, t)`` returns the friction compensation (N) for the sample at t (s) with
    measured velocity v_meas (m/s), called once per sample in order (a compiled C step through
    ctypes, an ONNX session); with ``with_position``, ``compensate(v_meas, t, x_meas)`` also gets the
    encoder reading x_meas (m) of that sample (an MBNN with position inputs, model.inputs). The loop is
    ``_kernels.closed_loop``'s statement for statement, the plant and switch being the kernel's own
    compiled functions; a Python loop (~20 us a sample): for checking a deployed compensator in the
    loop, not for speed.
    """
    v_ref = np.asarray(v_ref, dtype=np.float64)
    n = v_ref.shape[-1]
    a_ref = np.broadcast_to(np.asarray(a_ref, dtype=np.float64), (n,))
    x_ref = np.broadcast_to(np.asarray(x_ref, dtype=np.float64), (n,))
    p, ctrl, dt, ig = loop.plant_vector(), loop.controller_vector(), loop.dt, loop.integrator.vector()
    off = float(loop.sensors.position_offset)
    rng = np.random.default_rng(loop.sensors.seed)  # the draws run_closed_loop makes for one experiment
    pos_noise = rng.normal(0.0, loop.sensors.position_noise_std, (1, n))[0] if loop.sensors.position_noise_std else np.zeros(n)
    vel_noise = rng.normal(0.0, loop.sensors.velocity_noise_std, (1, n))[0] if loop.sensors.velocity_noise_std else np.zeros(n)
    out = {k: np.empty(n) for k in ("x", "v", "z", "f", "vm", "u", "comp", "xm")}
    stribeck = np.empty(n, dtype=np.bool_)
    x = v = z = 0.0
    latched, still = False, 0.0
    xh = vh = 0.0
    integ = 0.0
    umax = ctrl[L.C_UMAX]
    h, errp, steps = 0.0, 1.0, 0
    for k in range(n):
        t = k * dt
        latched, still = K.update_switch(v, latched, still, p, dt)
        s = not latched
        xm = x + pos_noise[k]
        if ctrl[L.C_BLU] > 0.0:
            xm = ctrl[L.C_BLU] * math.floor((xm + off) / ctrl[L.C_BLU]) - off
        if ctrl[L.C_ESTIMATOR] > 0.5:
            if k == 0:
                xh, vh = xm, 0.0
            else:
                xp = xh + dt * vh
                res = xm - xp
                xh = xp + ctrl[L.C_ALPHA] * res
                vh = vh + ctrl[L.C_BETA] / dt * res
            vm = vh + vel_noise[k]
        else:
            xh = xm
            vm = v + vel_noise[k]
        vcmd = v_ref[k] + ctrl[L.C_KX] * (x_ref[k] - xh)
        e = vcmd - vm
        integ += ctrl[L.C_KI] * dt * e
        u_fb = ctrl[L.C_KP] * e + integ
        u_ff = ctrl[L.C_FFJ] * a_ref[k] + ctrl[L.C_FFB] * v_ref[k]
        comp = float(compensate(vm, t, xm) if with_position else compensate(vm, t))
        u = u_fb + u_ff + comp
        if umax > 0.0:
            u = min(umax, max(-umax, u))
        out["x"][k], out["v"][k], out["z"][k] = x, v, z
        out["f"][k] = K.friction_at(v, z, p, s, x, t)
        stribeck[k] = s
        out["vm"][k], out["u"][k], out["comp"][k], out["xm"][k] = vm, u, comp, xm
        x, v, z, h, errp, taken = K.stage_sample(x, v, z, u, p, s, dt, ig, t, h, errp)
        if taken < 0:
            check_steps(np.array([-(k + 1)]), dt)
        steps += taken
    row = lambda a: a[None]  # noqa: E731 - (1, N) as run_closed_loop returns
    return ClosedLoopResult(np.arange(n) * dt, row(v_ref), row(out["x"]), row(out["v"]), row(out["z"]), row(out["f"]),
                            row(stribeck), row(out["vm"]), row(out["u"]), row(out["comp"]), np.full((1, n), np.nan),
                            row(out["xm"]), np.array([steps]))
