"""Compiled (numba) inner loops of the real plant and the sampled closed loop.

Why numba: one 2 kHz sample of the closed loop is ~200 scalar operations
(sub-steps, filter, controller, compensator). In eager torch each op costs
microseconds of dispatch, so a 2.5 s experiment would run slower than real
time. The plant's kernels are line for line the torch reference of the tests
(``tests/references/plant_torch.py``), and the tests pin them together to 1e-12.

Parameter vectors (float64 arrays) keep the kernel signatures short; their fields and offsets are declared in
``physics.layout`` (the plant, compensator row, controller, prior, extra-input and integrator vectors).

Only the innermost path (the friction, the plant's right-hand side, the ROS2 step) is inlined by numba
(``inline="always"``); the rest are calls, which LLVM may still inline. Inlining the whole loop at numba's IR
level took 136 s to compile against 30 s, at the same speed (docs/benchmarks.md).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .layout import (C_ALPHA, C_BETA, C_BLU, C_ESTIMATOR, C_FFB, C_FFJ, C_KI, C_KP, C_KX, C_UMAX, COMP_COULOMB,
                     COMP_MBNN_REVERSE, COMP_MBNN_START, COMP_MBNN_TIME, COMP_OBSERVER, COMP_STATIC, COMP_TRUE,
                     I_DFACMAX, I_ERRV, I_ERRX, I_ERRZ, I_FACMAX, I_FACMIN, I_FLOOR, I_HALVINGS, I_KI, I_KP, I_MAXSTEPS,
                     I_METHOD, I_ORDER, I_SAFETY, I_SUBSTEPS, I_TOL, N_RIPPLE, P_B, P_CVAR, P_CWAVE, P_DELTA,
                     P_DRIFT, P_FC, P_FS, P_J, P_MODE, P_NEGC, P_NEGS, P_PITCH, P_REARM, P_RIPPLE, P_RIPPLE_PHASE,
                     P_S0, P_S1, P_S2, P_VEXIT, P_VS, P_VSTILL, Q_BLEND, Q_CLIP, Q_LEAD, Q_REARM, Q_T1, Q_T2,
                     Q_VEXIT, Q_VSTILL, R_DELTA, R_FC, R_FS, R_ON, R_REST, R_S0, R_S1, R_SPAN, R_STRIBECK, R_T, R_VS,
                     X_COUNT, X_DIRECTION, X_HARMONICS, X_PITCH, X_POSITION, X_RIPPLE, X_VEPS, X_XSCALE)

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2's L-stable choice
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def stribeck_power(r, delta):
    """r^delta, r = |v| / vs >= 0: the paper's delta = 1 and Canudas de Wit's delta = 2 without a pow call."""
    return r if delta == 1.0 else (r * r if delta == 2.0 else r ** delta)


@njit(cache=True, inline="always")
def g_of_v(v, fs, fc, vs, delta, stribeck):
    """Eq 6 with exponent delta: g(v) = Fc + (Fs - Fc) exp(-(|v| / vs)^delta) N; Fc without the Stribeck curve."""
    if stribeck:
        return fc + (fs - fc) * math.exp(-stribeck_power(abs(v) / vs, delta))
    return fc


@njit(cache=True, inline="always")
def levels(p, v, x, t):
    """(Fs, Fc) at position x, direction sgn v and time t (params.Effects):
    both x (1 + cvar sin(2 pi x / wavelength)) (1 + drift t), and x (negative_static, negative_coulomb) for v < 0."""
    f = 1.0
    if p[P_CVAR] != 0.0:
        f *= 1.0 + p[P_CVAR] * math.sin(TWO_PI * x / p[P_CWAVE])
    if p[P_DRIFT] != 0.0:
        f *= 1.0 + p[P_DRIFT] * t
    if v < 0.0:
        return p[P_FS] * p[P_NEGS] * f, p[P_FC] * p[P_NEGC] * f
    return p[P_FS] * f, p[P_FC] * f


@njit(cache=True, inline="always")
def ripple_at(p, x):
    """Force ripple sum_k A_k sin(2 pi k x / pitch + phi_k) in N (params.Effects), acting against u like friction."""
    r = 0.0
    for k in range(N_RIPPLE):
        amp = p[P_RIPPLE + k]
        if amp != 0.0:
            r += amp * math.sin(TWO_PI * (k + 1) * x / p[P_PITCH] + p[P_RIPPLE_PHASE + k])
    return r


@njit(cache=True, inline="always")
def friction_at(v, z, p, stribeck, x, t):
    """LuGre friction force F(v, z) in N at position x and time t (the levels of ``levels``)."""
    fs, fc = levels(p, v, x, t)
    g = g_of_v(v, fs, fc, p[P_VS], p[P_DELTA], stribeck)
    zdot = v - p[P_S0] * abs(v) / g * z
    return p[P_S0] * z + p[P_S1] * zdot + p[P_S2] * v


@njit(cache=True, inline="always")
def _rhs(x, v, z, u, p, stribeck, inv_j, t):
    """(dv/dt, dz/dt) of eq 1 with LuGre friction and the ripple, a = sigma0 |v| / g(v), g and the local Fc."""
    fs, fc = levels(p, v, x, t)
    g = g_of_v(v, fs, fc, p[P_VS], p[P_DELTA], stribeck)
    a = p[P_S0] * abs(v) / g
    zdot = v - a * z
    vdot = (u - ripple_at(p, x) - (p[P_B] + p[P_S2]) * v - p[P_S0] * z - p[P_S1] * zdot) * inv_j
    return vdot, zdot, a, g, fc


@njit(cache=True, inline="always")
def zdot_slope(v, z, p, stribeck, g, fc):
    """m = d(dz/dt)/dv = 1 - (sigma0 z sgn v / g) (1 - |v| g'(|v|) / g), clipped to [0, 1].

    With the Stribeck curve |v| g'(|v|) = -(g - Fc) delta (|v|/vs)^delta; m is 1 at v = 0 and ~0 in steady sliding,
    where the frozen-a Jacobian's m = 1 would make W stiff in a direction the flow is not.
    """
    wg = 0.0
    if stribeck:
        wg = (g - fc) * p[P_DELTA] * stribeck_power(abs(v) / p[P_VS], p[P_DELTA]) / g
    zeta = p[P_S0] * z / g * (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0))
    return min(1.0, max(0.0, 1.0 - zeta * (1.0 + wg)))


@njit(cache=True, inline="always")
def ros2_step(x, v, z, u, p, stribeck, h, t, slope):
    """One ROS2 step of size h from t; returns (x, v, z) and the local error estimate (ex, ev, ez).

    The L-stable, second-order Rosenbrock W-method ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt(2))
    whose matrix W = I - gamma h M uses the Jacobian M of (x, v, z): dz'/dz = -a, a = sigma0 |v| / g(v),
    and dz'/dv = m (``zdot_slope``, clipped to [0, 1]) when ``slope``, else m = 1 (a frozen: the fixed and the
    doubling rules), the ripple's and the levels' x-dependence left out (a W-method stays second order for any
    W; the nearer M is to the Jacobian, the smaller its error: ros2 takes ~6x fewer steps with the slope).
    det(W) J = J(1+gha) + gh(B+sigma2+sigma1 m) + (gh)^2 (a(B+sigma2) + m sigma0) > 0 for every h and m >= 0,
    so no step size makes the stiff bristles diverge. The error estimate is the difference to the
    embedded first-order solution y + h k1: h (k1 + k2) / 2. Its torch twin: tests/references/plant_torch.py.
    """
    inv_j = 1.0 / p[P_J]
    gh = GAMMA * h
    # stage 1 (its a and m are also W's)
    rv, rz, a, g, fc = _rhs(x, v, z, u, p, stribeck, inv_j, t)
    ghm = gh * zdot_slope(v, z, p, stribeck, g, fc) if slope else gh  # gh m, m = d(dz/dt)/dv
    wvv = 1.0 + (gh * (p[P_B] + p[P_S2]) + ghm * p[P_S1]) * inv_j
    kz_v = gh * (p[P_S0] - p[P_S1] * a) * inv_j  # -gh * dvdot/dz
    wzz = 1.0 + gh * a
    inv_det = 1.0 / (wvv * wzz + ghm * kz_v)
    k1v = (rv * wzz - kz_v * rz) * inv_det
    k1z = (rz * wvv + ghm * rv) * inv_det
    k1x = v + gh * k1v
    # stage 2
    fv, fz, _a, _g, _fc = _rhs(x + h * k1x, v + h * k1v, z + h * k1z, u, p, stribeck, inv_j, t + h)
    rv, rz, rx = fv - 2.0 * k1v, fz - 2.0 * k1z, (v + h * k1v) - 2.0 * k1x
    k2v = (rv * wzz - kz_v * rz) * inv_det
    k2z = (rz * wvv + ghm * rv) * inv_det
    k2x = rx + gh * k2v
    return (x + h * (1.5 * k1x + 0.5 * k2x), v + h * (1.5 * k1v + 0.5 * k2v), z + h * (1.5 * k1z + 0.5 * k2z),
            0.5 * h * (k1x + k2x), 0.5 * h * (k1v + k2v), 0.5 * h * (k1z + k2z))


@njit(cache=True)
def stage_sample(x, v, z, u, p, stribeck, dt, ig, t, h, errp):
    """Integrate eq 1 over one sample [t, t + dt), force u held, by ROS2 steps (``ros2_step``) under the rule of
    ``ig`` (``integrate.IntegratorConfig.vector``; the rule: ``integrate``'s docstring).

    (h, errp): the step controller's state (the proposed step in s, the last accepted scaled error; h <= 0: start
    at dt / substeps), carried from sample to sample by ``ros2``. Returns (x, v, z, h, errp, steps), steps the
    ROS2 steps taken, or -1 when the sample needed more than ig[I_MAXSTEPS] (the state is then not advanced).
    Its torch twin: tests/references/plant_torch.stage_step.
    """
    n = int(ig[I_SUBSTEPS])
    hmax = dt / n
    method = int(ig[I_METHOD])
    if method == 2:  # fixed
        for i in range(n):
            x, v, z, _ex, _ev, _ez = ros2_step(x, v, z, u, p, stribeck, hmax, t + i * hmax, False)
        return x, v, z, h, errp, n
    tol = ig[I_TOL]
    budget = int(ig[I_MAXSTEPS])
    sx, sv, sz = ig[I_ERRX] * tol, ig[I_ERRV] * tol, tol * ig[I_ERRZ] * p[P_FC] / p[P_S0]
    safety, fmin = ig[I_SAFETY], ig[I_FACMIN]
    done, steps = 0.0, 0
    if method == 1:  # ros2_doubling: the halves' error is O(h^3), their difference / 3 estimates it
        sx, sv, sz = 3.0 * sx, 3.0 * sv, 3.0 * sz
        hmin = hmax * 0.5 ** ig[I_HALVINGS]
        h = hmax
        while True:
            last = done + h >= dt * (1.0 - 1e-12)
            if last:
                h = dt - done
            x1, v1, z1, _ex, _ev, _ez = ros2_step(x, v, z, u, p, stribeck, h, t + done, False)
            xh, vh, zh, _ex, _ev, _ez = ros2_step(x, v, z, u, p, stribeck, 0.5 * h, t + done, False)
            xh, vh, zh, _ex, _ev, _ez = ros2_step(xh, vh, zh, u, p, stribeck, 0.5 * h, t + done + 0.5 * h, False)
            steps += 3
            if steps > budget:
                return x, v, z, h, errp, -1
            err = max(abs(xh - x1) / sx, max(abs(vh - v1) / sv, abs(zh - z1) / sz))
            if err <= 1.0 or h <= hmin:
                x, v, z = xh, vh, zh
                if last:
                    return x, v, z, hmax, errp, steps
                done += h
                h = min(hmax, h * min(ig[I_DFACMAX], safety * max(err, 1e-12) ** (-1.0 / 3.0)))
            else:
                h *= max(fmin, safety * err ** (-1.0 / 3.0))
    # ros2: the embedded estimate and the PI controller, fac = safety err^-KI err_prev^KP
    if not h > 0.0 or h > hmax:
        h, errp = hmax, 1.0
    ki, kp, floor, fmax, order = ig[I_KI], ig[I_KP], ig[I_FLOOR], ig[I_FACMAX], ig[I_ORDER]
    roots = ki == 0.5 and kp == 0.25 and order == 2.0  # e^-1/2 errp^1/4 and err^-1/2 by square roots (cheap)
    lp = math.log(errp)
    lfloor = math.log(floor)
    isx, isv, isz = 1.0 / sx, 1.0 / sv, 1.0 / sz
    while True:
        hs = h
        last = done + h >= dt * (1.0 - 1e-12)
        if last:
            hs = dt - done
        x1, v1, z1, ex, ev, ez = ros2_step(x, v, z, u, p, stribeck, hs, t + done, True)
        steps += 1
        if steps > budget:
            return x, v, z, h, errp, -1
        err = max(abs(ex) * isx, max(abs(ev) * isv, abs(ez) * isz))
        if err <= 1.0:
            x, v, z = x1, v1, z1
            if roots:
                e = max(err, floor)
                fac = min(fmax, max(fmin, safety * math.sqrt(math.sqrt(errp) / e)))
                errp = e
            else:
                le = max(math.log(err), lfloor) if err > 0.0 else lfloor
                fac = min(fmax, max(fmin, safety * math.exp(kp * lp - ki * le)))
                lp = le
                errp = math.exp(lp)
            if last:  # the next sample goes on from the controller's step, not from the truncated one
                return x, v, z, min(hmax, max(hs * fac, h if hs < h else 0.0)), errp, steps
            done += hs
            h = min(hmax, hs * fac)
        elif err != err:  # NaN: no finer step helps
            return x, v, z, h, errp, -1
        else:
            h = hs * max(fmin, safety / math.sqrt(err) if roots else safety * err ** (-1.0 / order))


@njit(cache=True)
def update_switch(v, latched, still_time, p, dt):
    """The paper's Stribeck switch (params.StribeckSwitch); returns (latched, still_time)."""
    if p[P_MODE] < 0.5:
        return False, 0.0
    if not latched:
        if abs(v) >= p[P_VEXIT]:
            latched = True
            still_time = 0.0
    else:
        if abs(v) < p[P_VSTILL]:
            still_time += dt
            if still_time >= p[P_REARM]:
                latched = False
                still_time = 0.0
        else:
            still_time = 0.0
    return latched, still_time


@njit(cache=True)
def open_loop(u, p, dt, ig, x0, v0, z0, out_x, out_v, out_z, out_f, out_s, status):
    """Drive the stage with a held force sequence u (batch, N), integrated by the rule of ``ig``.

    Outputs (batch, N) at the sample instants t_k, before u[:, k] acts. status[b]: the ROS2 steps row b took,
    or -(k + 1) when sample k exceeded the step budget (the row's later outputs are NaN).
    """
    nb, n = u.shape
    for b in range(nb):
        x, v, z = x0[b], v0[b], z0[b]
        latched, still = False, 0.0
        h, errp = 0.0, 1.0
        status[b] = 0
        for k in range(n):
            latched, still = update_switch(v, latched, still, p, dt)
            s = not latched
            out_x[b, k] = x
            out_v[b, k] = v
            out_z[b, k] = z
            out_f[b, k] = friction_at(v, z, p, s, x, k * dt)
            out_s[b, k] = s
            if status[b] < 0:
                out_x[b, k] = out_v[b, k] = out_z[b, k] = out_f[b, k] = math.nan
                continue
            x, v, z, h, errp, steps = stage_sample(x, v, z, u[b, k], p, s, dt, ig, k * dt, h, errp)
            status[b] = status[b] + steps if steps >= 0 else -(k + 1)


# ----------------------------------------------------------------------------
# The sampled closed loop
# ----------------------------------------------------------------------------
@njit(cache=True)
def _mlp(W1, b1, w2, b2, scale, c, net, u0, u1):
    """One coefficient net: out_scale * (sum_j LW_j S(IW_j u / in_scale + bi_j) + bo), S = tanh(c x)/c."""
    s = 0.0
    i0 = u0 / scale[net, 0]
    i1 = u1 / scale[net, 0]
    for j in range(W1.shape[1]):
        pre = (W1[net, j, 0] * i0 + W1[net, j, 1] * i1 + W1[net, j, 2] * abs(i0) + W1[net, j, 3] * abs(i1)
               + b1[net, j])
        s += w2[net, j] * math.tanh(c[net] * pre) / c[net]
    return scale[net, 1] * (s + b2[net])


@njit(cache=True)
def analytic_coefficients(pr, v, v_prev):
    """(theta, varphi, phi) of eqs 17, 16, 14 for the prior's LuGre parameters (friction.bilinear_coefficients)."""
    s = pr[R_STRIBECK] > 0.5
    g_k = g_of_v(v, pr[R_FS], pr[R_FC], pr[R_VS], pr[R_DELTA], s)
    g_p = g_of_v(v_prev, pr[R_FS], pr[R_FC], pr[R_VS], pr[R_DELTA], s)
    half_t = 0.5 * pr[R_T]
    den = 1.0 + half_t * pr[R_S0] * abs(v) / g_k
    return half_t / den, (1.0 - half_t * pr[R_S0] * abs(v_prev) / g_p) / den, pr[R_S0] * (1.0 - pr[R_S1] * abs(v) / g_k)


@njit(cache=True)
def correction_weight(span, v):
    """The weight of a residual MBNN's correction at v (learning.mbnn.correction_weight): 1 for |v| <= span,
    0.5 (1 + cos(pi (|v| - span) / span)) up to 2 span, 0 beyond; 1 for span 0 (no span)."""
    if span <= 0.0:
        return 1.0
    s = (abs(v) - span) / span
    if s <= 0.0:
        return 1.0
    if s >= 1.0:
        return 0.0
    return 0.5 * (1.0 + math.cos(math.pi * s))


@njit(cache=True)
def rest_weight(rest, v):
    """The weight of a residual MBNN's varphi correction at v (learning.mbnn.rest_weight): 0 for |v| <= rest,
    0.5 (1 - cos(pi (|v| - rest) / rest)) up to 2 rest, 1 beyond; 1 for rest 0 (none)."""
    if rest <= 0.0:
        return 1.0
    return 1.0 - correction_weight(rest, v)


@njit(cache=True)
def mbnn_coefficients(prior, theta, varphi, phi, v, v_prev):
    """(theta, varphi, phi) of an MBNN from its nets' outputs (learning.mbnn.LuGreMBNN._coefficients_of): a
    residual MBNN weights them by ``correction_weight`` (varphi's also by ``rest_weight``) and adds the prior's
    analytic functions; varphi is kept at or above -1, eq 16's lower bound (below it z would grow, flipping sign
    each sample; a NaN passes, as in C), and for a residual MBNN with a rest speed at or below 1, its upper bound."""
    if prior[R_ON] > 0.5:
        w = correction_weight(prior[R_SPAN], v)
        a_theta, a_varphi, a_phi = analytic_coefficients(prior, v, v_prev)
        theta = w * theta + a_theta
        varphi = w * varphi * rest_weight(prior[R_REST], v) + a_varphi
        phi = w * phi + a_phi
    if varphi < -1.0:
        varphi = -1.0
    if prior[R_ON] > 0.5 and prior[R_REST] > 0.0 and varphi > 1.0:  # eq 16's upper bound, with a rest speed
        varphi = 1.0
    return theta, varphi, phi


@njit(cache=True)
def mbnn_step(W1, b1, w2, b2, scale, c, sigma1, prior, v, v_prev, z_prev):
    """LuGre MBNN, eqs 13-24: z(k) = varphi z(k-1) + theta (v_k + v_{k-1}); T_f = phi z(k) + sigma1 v_k.

    Nets 0, 1, 2 are theta_nn(v_k), varphi_nn(v_k, v_{k-1}), phi_nn(v_k); a
    one-input net has its second input column zero; ``mbnn_coefficients`` adds a residual MBNN's prior and
    clips varphi.
    """
    theta, varphi, phi = mbnn_coefficients(prior, _mlp(W1, b1, w2, b2, scale, c, 0, v, 0.0),
                                           _mlp(W1, b1, w2, b2, scale, c, 1, v, v_prev),
                                           _mlp(W1, b1, w2, b2, scale, c, 2, v, 0.0), v, v_prev)
    z = varphi * z_prev + theta * (v + v_prev)
    return phi * z + sigma1 * v, z


@njit(cache=True)
def mbnn_features(spec, v, x, out):
    """The extra inputs' features of v (m/s, the nets' input) and x (m, the encoder position) into out.

    In order, each if its flag is set: tanh(v / v_eps); sin(w_j x), cos(w_j x) with w_j = 2 pi j / pitch
    for j = 1 .. harmonics; x / x_scale (learning.mbnn.input_features). out's entries past X_COUNT are zeroed.
    """
    i = 0
    if spec[X_DIRECTION] > 0.5:
        out[i] = math.tanh(v / spec[X_VEPS])
        i += 1
    if spec[X_RIPPLE] > 0.5:
        for j in range(1, int(spec[X_HARMONICS]) + 1):
            w = 2.0 * math.pi * j / spec[X_PITCH]
            out[i] = math.sin(w * x)
            out[i + 1] = math.cos(w * x)
            i += 2
    if spec[X_POSITION] > 0.5:
        out[i] = x / spec[X_XSCALE]
        i += 1
    for l in range(i, out.shape[0]):
        out[l] = 0.0


@njit(cache=True)
def _mlp_features(W1, b1, w2, b2, scale, c, net, u0, u1, f):
    """``_mlp`` whose hidden layer also reads the extra features f (W1 columns 4, 5, ...; unscaled)."""
    s = 0.0
    i0 = u0 / scale[net, 0]
    i1 = u1 / scale[net, 0]
    for j in range(W1.shape[1]):
        pre = (W1[net, j, 0] * i0 + W1[net, j, 1] * i1 + W1[net, j, 2] * abs(i0) + W1[net, j, 3] * abs(i1)
               + b1[net, j])
        for l in range(f.shape[0]):
            pre += W1[net, j, 4 + l] * f[l]
        s += w2[net, j] * math.tanh(c[net] * pre) / c[net]
    return scale[net, 1] * (s + b2[net])


@njit(cache=True)
def additive_force(aW1, ab1, aw2, ab2, alin, ascale, f):
    """a_nn(f) = out_scale (sum_j w2_j tanh(c pre_j)/c + b2 + lin . f), pre_j = W1_j . f + b1_j, N (mbnn.AdditiveNet);
    ascale = (out_scale, c)."""
    c = ascale[1]
    s = ab2
    for l in range(f.shape[0]):
        s += alin[l] * f[l]
    for j in range(aW1.shape[0]):
        pre = ab1[j]
        for l in range(f.shape[0]):
            pre += aW1[j, l] * f[l]
        s += aw2[j] * math.tanh(c * pre) / c
    return ascale[0] * s


@njit(cache=True)
def mbnn_step_features(W1, b1, w2, b2, scale, c, sigma1, prior, aW1, ab1, aw2, ab2, alin, ascale, f, v, v_prev, z_prev):
    """``mbnn_step`` with the extra inputs' features f (``mbnn_features`` of v_k and x_k) in every net and
    the additive force: T_f = phi z(k) + sigma1 v_k + a_nn(f) (learning.mbnn.LuGreMBNN.step)."""
    theta, varphi, phi = mbnn_coefficients(prior, _mlp_features(W1, b1, w2, b2, scale, c, 0, v, 0.0, f),
                                           _mlp_features(W1, b1, w2, b2, scale, c, 1, v, v_prev, f),
                                           _mlp_features(W1, b1, w2, b2, scale, c, 2, v, 0.0, f), v, v_prev)
    z = varphi * z_prev + theta * (v + v_prev)
    return phi * z + sigma1 * v + additive_force(aW1, ab1, aw2, ab2, alin, ascale, f), z


@njit(cache=True)
def mbnn_model_step(W1, b1, w2, b2, scale, c, sigma1, prior, extra, aW1, ab1, aw2, ab2, alin, ascale, fx, v, v_prev,
                    z_prev, x):
    """One sample of one MBNN (``LuGreMBNN.export``'s arrays): (T_f(k) in N, z(k) in m) of ``mbnn_step`` at v,
    v_prev, z_prev, or, for a model with extra inputs (extra[X_COUNT] > 0), of ``mbnn_step_features`` with the
    features of v and the position x (m), written into the scratch array fx."""
    if extra[X_COUNT] > 0.5:
        mbnn_features(extra, v, x, fx)
        return mbnn_step_features(W1, b1, w2, b2, scale, c, sigma1, prior, aW1, ab1, aw2, ab2, alin, ascale, fx, v,
                                  v_prev, z_prev)
    return mbnn_step(W1, b1, w2, b2, scale, c, sigma1, prior, v, v_prev, z_prev)


@njit(cache=True)
def mbnn_rows(W1, b1, w2, b2, scale, c, sigma1, prior, extra, aW1, ab1, aw2, ab2, alin, ascale, v, v_prev, z_prev, x,
              f_out, z_out):
    """``mbnn_model_step`` of one MBNN on every row b of a batch (a record's closed loop, ``learning.closed_loop``):
    (f_out[b], z_out[b]) at v[b], v_prev[b], z_prev[b] and the position x[b]."""
    fx = np.zeros(W1.shape[2] - 4)
    for b in range(v.shape[0]):
        f_out[b], z_out[b] = mbnn_model_step(W1, b1, w2, b2, scale, c, sigma1, prior, extra, aW1, ab1, aw2, ab2, alin,
                                             ascale, fx, v[b], v_prev[b], z_prev[b], x[b])


@njit(cache=True, parallel=True)
def record_loop_mbnn(reference, q_init, v0, disturbance, J, B, offset, kp, kv, gain, saturation, dt, lead, z0,
                     vin_prev0, W1, b1, w2, b2, scale, c, sigma1, prior, extra, aW1, ab1, aw2, ab2, alin, ascale,
                     o_q, o_v, o_u, o_f):
    """``physics.record_loop.run_record_loop`` with ``learning.closed_loop.mbnn_friction``'s MBNN as the friction,
    compiled, for a batch of windows (rows): the EMPS cascade dq[k] = (q[k] - q[k-2]) / (2 dt),
    u[k] = gain sat(kv (kp (qg[k] - q[k]) - dq[k])) + d[k]; the MBNN's nets read vin = v + lead (v - v_prev)
    and the loop's q[k]; the rigid body J dv/dt = u - B v - offset - F by its exact zero-order hold. Row b starts
    from q_init[b] (q[k0-2..k0], m), v0[b] (m/s), the bristle state z0[b] (m) and the nets' previous input
    vin_prev0[b] (m/s). Writes q, v (SI), the applied force u and the friction F (N) at every sample."""
    nb, n = reference.shape
    e = math.exp(-B * dt / J)
    ce = (1.0 - e) * J / B
    for b in prange(nb):  # windows are independent: one per thread
        fx = np.zeros(W1.shape[2] - 4)
        q_m2, q_m1, q = q_init[b, 0], q_init[b, 1], q_init[b, 2]
        v, v_prev, z, vin_p = v0[b], v0[b], z0[b], vin_prev0[b]
        for k in range(n):
            dq = (q - q_m2) / (2.0 * dt)
            vir = min(saturation, max(-saturation, kv * (kp * (reference[b, k] - q) - dq)))
            u = gain * vir + disturbance[b, k]
            vin = lead_velocity(v, v_prev, lead)
            F, z = mbnn_model_step(W1, b1, w2, b2, scale, c, sigma1, prior, extra, aW1, ab1, aw2, ab2, alin, ascale,
                                   fx, vin, vin_p, z, q)
            vin_p = vin
            o_q[b, k], o_v[b, k], o_u[b, k], o_f[b, k] = q, v, u, F
            w = (u - offset - F) / B
            q_m2, q_m1, q, v_prev, v = q_m1, q, q + w * dt + (v - w) * ce, v, e * v + (1.0 - e) * w


@njit(cache=True, inline="always")
def lead_velocity(v, v_prev, lead):
    """v advanced by ``lead`` samples, v + lead (v - v_prev): the scalar twin of learning.mbnn.lead_velocity."""
    return v + lead * (v - v_prev)


@njit(cache=True)
def observer_step(q, v, z, latched, still, dt, x, t):
    """LuGre model on the measured velocity v and position x at t: exact z-update with v held; returns
    (F, z, latched, still), F the model's friction plus its ripple (q's Effects: the oracle knows them all)."""
    latched, still = update_switch(v, latched, still, q, dt)
    s = not latched
    fs, fc = levels(q, v, x, t)
    g = g_of_v(v, fs, fc, q[P_VS], q[P_DELTA], s)
    a = q[P_S0] * abs(v) / g
    ah = a * dt
    if ah > 1e-8:
        z = z * math.exp(-ah) + v * dt * (-math.expm1(-ah) / ah)
    else:
        z = z + v * dt
    return friction_at(v, z, q, s, x, t) + ripple_at(q, x), z, latched, still


@njit(cache=True)
def true_disturbance(x, v, z, t, p, stribeck):
    """The force (N) the true plant's friction and force ripple exert at its true state (x, v, z) at time t (what
    opposes u in ``_rhs``): what the compensator 'true_friction' feeds forward at each sample instant (not
    realizable on hardware; the limit of what a compensator that knows these forces at the sample instants and
    holds them over the sample can reach in this loop)."""
    return friction_at(v, z, p, stribeck, x, t) + ripple_at(p, x)


@njit(cache=True)
def state_blend_step(on, t_on, still, speed, t, dt, v_exit, v_still, rearm, blend_time):
    """One sample of the blend scheduled by the motion's state; returns (on, t_on, still, r).

    Off, it turns on at the sample t where speed = |v_meas| >= v_exit (leaving the motion-start region; t_on = t);
    on, r = min(1, (t - t_on) / blend_time) ramps the reversal network in, and after speed < v_still for
    rearm seconds (``still``, counted in steps of dt) it re-arms (off, r = 0). Units: m/s, s. The closed loop
    (blend.default=state), evaluate.py's mbnn_blend and the exported C and ONNX step follow this rule.
    """
    if not on:
        if speed >= v_exit:
            on, t_on, still = True, t, 0.0
    elif speed < v_still:
        still += dt
        if still >= rearm:
            on, still = False, 0.0
    else:
        still = 0.0
    r = min(1.0, (t - t_on) / blend_time) if on else 0.0
    return on, t_on, still, r


@njit(cache=True, parallel=True)
def closed_loop(v_ref, a_ref, x_ref, p, dt, ig, ctrl, offsets, x_start, kinds, q, W1, b1, w2, b2, scale, c, sig1, prior,
                lead, extra, aW1, ab1, aw2, ab2, alin, ascale, pos_noise, vel_noise,
                o_x, o_v, o_z, o_f, o_s, o_vm, o_u, o_comp, o_r, o_xm, status):
    """The 2 kHz loop of Fig. 6 for a batch of experiments (rows).

    At each t_k: encoder (quantization, noise) -> alpha-beta filter -> v_meas;
    optional P position loop; PI velocity loop + nominal feedforward + the
    row's friction compensator -> u (saturated), held over [t_k, t_k + dt)
    while the real plant is integrated. MBNN weights W1..prior have a leading
    axis of 2 models (0 motion start, 1 velocity reversal); each model's nets see
    v_meas advanced by its lead (samples): v + lead (v - v_prev). A model with extra inputs
    (extra[m, X_COUNT] > 0, model.inputs) also sees their features of that velocity and of the
    encoder reading xm (quantized, noisy: what o_xm records), and adds its a_nn (aW1 .. ascale).
    Row b's encoder grid is shifted by offsets[b] (m; sensors.position_offset: the encoder's phase); row b's stage
    starts at rest at x_start[b] (m, on the guide: where the position-dependent friction is read). The plant is
    integrated by the rule of ``ig`` (``stage_sample``); status[b] counts row b's ROS2 steps, or is -(k + 1) when
    sample k exceeded the step budget (the row stops there; its later outputs are NaN).
    """
    nb, n = v_ref.shape
    umax = ctrl[C_UMAX]
    for b in prange(nb):  # experiments are independent: one per thread
        kind = kinds[b]
        x, v, z = x_start[b], 0.0, 0.0
        latched, still = False, 0.0
        xh, vh = 0.0, 0.0  # alpha-beta state
        integ = 0.0
        zo, olatch, ostill = 0.0, False, 0.0  # observer state
        zn0, zn1, vprev, vprev2 = 0.0, 0.0, 0.0, 0.0  # MBNN states (start, reverse nets), v_meas(k-1), (k-2)
        blend_on, blend_t0, bstill = False, 0.0, 0.0  # state-scheduled blend
        fx0, fx1 = np.zeros(W1.shape[3] - 4), np.zeros(W1.shape[3] - 4)  # the MBNNs' extra features (model.inputs)
        h, errp = 0.0, 1.0  # the step controller's state
        off = offsets[b]
        status[b] = 0
        for k in range(n):
            if status[b] < 0:
                o_x[b, k] = o_v[b, k] = o_z[b, k] = o_f[b, k] = o_vm[b, k] = o_u[b, k] = math.nan
                o_comp[b, k] = o_r[b, k] = o_xm[b, k] = math.nan
                o_s[b, k] = False
                continue
            t = k * dt
            latched, still = update_switch(v, latched, still, p, dt)
            s = not latched
            # sensing
            xm = x + pos_noise[b, k]
            if ctrl[C_BLU] > 0.0:
                xm = ctrl[C_BLU] * math.floor((xm + off) / ctrl[C_BLU]) - off
            if ctrl[C_ESTIMATOR] > 0.5:
                if k == 0:
                    xh, vh = xm, 0.0
                else:
                    xp = xh + dt * vh
                    res = xm - xp
                    xh = xp + ctrl[C_ALPHA] * res
                    vh = vh + ctrl[C_BETA] / dt * res
                vm = vh + vel_noise[b, k]
            else:
                xh = xm
                vm = v + vel_noise[b, k]
            if k == 0:
                vprev, vprev2 = vm, vm
            # controller
            vcmd = v_ref[b, k] + ctrl[C_KX] * (x_ref[b, k] - xh)
            e = vcmd - vm
            integ += ctrl[C_KI] * dt * e
            u_fb = ctrl[C_KP] * e + integ
            u_ff = ctrl[C_FFJ] * a_ref[b, k] + ctrl[C_FFB] * v_ref[b, k]
            # compensator
            comp, r = 0.0, 0.0
            if kind == COMP_COULOMB:
                comp = q[b, P_FC] * (1.0 if vm > 0 else (-1.0 if vm < 0 else 0.0))
            elif kind == COMP_STATIC:
                sg = 1.0 if vm > 0 else (-1.0 if vm < 0 else 0.0)
                comp = g_of_v(vm, q[b, P_FS], q[b, P_FC], q[b, P_VS], q[b, P_DELTA], True) * sg + q[b, P_S2] * vm
            elif kind == COMP_OBSERVER:
                vo = lead_velocity(vm, vprev, q[b, Q_LEAD])
                comp, zo, olatch, ostill = observer_step(q[b], vo, zo, olatch, ostill, dt, xm, t)
            elif kind == COMP_TRUE:  # before the MBNN kinds' branch (kind >= COMP_MBNN_START)
                comp = true_disturbance(x, v, z, t, p, s)
            elif kind >= COMP_MBNN_START:
                # the nets' inputs (learning.mbnn.lead_velocity): v_meas(k) and v_meas(k-1), each advanced by the lead
                vi0, vp0 = lead_velocity(vm, vprev, lead[0]), lead_velocity(vprev, vprev2, lead[0])
                vi1, vp1 = lead_velocity(vm, vprev, lead[1]), lead_velocity(vprev, vprev2, lead[1])
                # the extra inputs' features (if any) read v_i(k) and the encoder reading xm
                f0, zn0 = mbnn_model_step(W1[0], b1[0], w2[0], b2[0], scale[0], c[0], sig1[0], prior[0], extra[0], aW1[0],
                                          ab1[0], aw2[0], ab2[0], alin[0], ascale[0], fx0, vi0, vp0, zn0, xm)
                f1, zn1 = mbnn_model_step(W1[1], b1[1], w2[1], b2[1], scale[1], c[1], sig1[1], prior[1], extra[1], aW1[1],
                                          ab1[1], aw2[1], ab2[1], alin[1], ascale[1], fx1, vi1, vp1, zn1, xm)
                # a network outside its training range can make its z recurrence diverge; keep the
                # unused one from poisoning the blend (0 * inf = nan) and restart a non-finite state
                if not math.isfinite(zn0) or not math.isfinite(f0):
                    zn0, f0 = 0.0, 0.0
                if not math.isfinite(zn1) or not math.isfinite(f1):
                    zn1, f1 = 0.0, 0.0
                if kind == COMP_MBNN_START:
                    r = 0.0
                elif kind == COMP_MBNN_REVERSE:
                    r = 1.0
                elif kind == COMP_MBNN_TIME:  # eqs 39-40
                    r = min(1.0, max(0.0, (t - q[b, Q_T1]) / (q[b, Q_T2] - q[b, Q_T1])))
                else:  # scheduled by the motion's state
                    blend_on, blend_t0, bstill, r = state_blend_step(blend_on, blend_t0, bstill, abs(vm), t, dt,
                                                                     q[b, Q_VEXIT], q[b, Q_VSTILL], q[b, Q_REARM],
                                                                     q[b, Q_BLEND])
                comp = (1.0 - r) * f0 + r * f1
                lim = q[b, Q_CLIP]
                if lim > 0.0:  # a friction estimate beyond a few break-away forces is a diverged net
                    comp = min(lim, max(-lim, comp))
            vprev2, vprev = vprev, vm
            u = u_fb + u_ff + comp
            if umax > 0.0:
                if u > umax:
                    u = umax
                elif u < -umax:
                    u = -umax
            o_x[b, k], o_v[b, k], o_z[b, k] = x, v, z
            o_f[b, k] = friction_at(v, z, p, s, x, t)
            o_s[b, k] = s
            o_vm[b, k], o_u[b, k], o_comp[b, k], o_r[b, k] = vm, u, comp, r
            o_xm[b, k] = xm
            x, v, z, h, errp, steps = stage_sample(x, v, z, u, p, s, dt, ig, t, h, errp)
            status[b] = status[b] + steps if steps >= 0 else -(k + 1)
