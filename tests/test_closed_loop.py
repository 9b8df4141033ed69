"""The sampled servo loop (control.run_closed_loop / _kernels.closed_loop), its sensors and switch.

References: discrete transfer functions built here from the method and
filter definitions (scipy.signal), the alpha-beta filter's characteristic
polynomial, and the Stribeck switch's specification (params.StribeckSwitch).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import signal

from lugre_torch.physics import layout as L
from lugre_torch.physics import commands as C
from lugre_torch.physics import friction as fr
from lugre_torch.physics import sensors as S
from lugre_torch.physics.integrate import IntegratorConfig
from lugre_torch.physics.loop import Compensator, Controller, Loop, run_closed_loop
from lugre_torch.learning.sensor_model import alpha_beta_response
from lugre_torch.errors import ConfigError
from lugre_torch.physics.params import LuGre, Stage, StribeckSwitch

DT = 5e-4
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2, Verwer et al. (1999)

# Friction made negligible: F = sigma0 z with |z| <= g/sigma0, so |F| <= Fc = 1e-12 N; sigma0 = 1e-9 N/m
# also removes the bristles from the method's Jacobian (its v-z coupling is (gamma h)^2 sigma0 / J ~ 1e-19).
NO_FRICTION = LuGre(Fs=1e-12, Fc=1e-12, vs=1e-3, sigma0=1e-9, sigma1=0.0, sigma2=0.0)


def ros2_sample_map(J: float, B: float, dt: float, substeps: int):
    """(Phi, Gamma) of one sample of ROS2 on the linear stage x' = v, J v' = u - B v, u held.

    ROS2 with the exact Jacobian M: W = (I - gamma h M)^-1, k1 = W f(y),
    k2 = W (f(y + h k1) - 2 k1), y+ = y + h (3/2 k1 + 1/2 k2). For
    f(y) = M y + c u this is y+ = y + h S f(y) with S = 2 W + W (Z - 2 I) W / 2,
    Z = h M; raised to ``substeps`` sub-steps of h = dt/substeps. Built from
    the method's definition, not from the kernel's code.
    """
    h = dt / substeps
    M = np.array([[0.0, 1.0], [0.0, -B / J]])
    c = np.array([0.0, 1.0 / J])
    I2 = np.eye(2)
    Z = h * M
    W = np.linalg.inv(I2 - GAMMA * Z)
    Sm = 2.0 * W + 0.5 * W @ (Z - 2.0 * I2) @ W
    phi_h, gam_h = I2 + h * Sm @ M, h * Sm @ c
    phi, gam = I2.copy(), np.zeros(2)
    for _ in range(substeps):
        phi, gam = phi_h @ phi, phi_h @ gam + gam_h
    return phi, gam


def _padded_lfilter(num, den, x):
    """y = (num/den)(z) x for polynomials in z (descending powers), zero initial state."""
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    return signal.lfilter(num, den, x)


def closed_loop_reference(loop: Loop, v_ref, a_ref, estimator: str):
    """v and u of the linear loop from transfer functions (numpy polynomial algebra, lfilter).

    Plant, from the ROS2 sample map [[1, f12], [0, p]], [gx, gv]:
    P_v(z) = gv / (z - p) (u[k] -> v[k+1]) and
    P_x(z) = (gx z + f12 gv - p gx) / ((z - 1)(z - p)).
    Alpha-beta filter x_m -> v_hat (with its direct feed-through):
    F(z) = (beta/dt) z (z - 1) / D(z), D = z^2 - (2 - alpha - beta) z + (1 - alpha).
    PI: C(z) = nc/dc = (Kp + Ki dt - Kp z^-1) / (1 - z^-1) (integ += Ki dt e, u = Kp e + integ).
    u = C (v_ref - v_m) + J_nom a_ref + B_nom v_ref with v_m = F P_x u (filter) or P_v u (true).
    The factors (z - 1) of F P_x and (z - p) of P_v U are cancelled by hand:
      filter: V = gv (nc R + dc FF) D / (dc D (z - p) + nc (beta/dt) z n_x)
      true:   V = gv (nc R + dc FF) / (dc (z - p) + nc gv)
    (leaving them in costs ~1e-10 m/s of rounding in the direct-form filter).
    """
    assert loop.integrator.method == "fixed"  # the reference is the map of equal steps
    phi, gam = ros2_sample_map(loop.plant.J, loop.plant.B, loop.dt, loop.integrator.substeps)
    p, f12, gx, gv = phi[1, 1], phi[0, 1], gam[0], gam[1]
    n_x = np.array([gx, f12 * gv - p * gx])
    # the hand-derived P_x and P_v are the state-space transfer functions (ss2tf itself is good to ~1e-8)
    num, den = signal.ss2tf(phi, gam[:, None], np.eye(2), np.zeros((2, 1)))
    np.testing.assert_allclose(den, np.polymul([1.0, -1.0], [1.0, -p]), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(num[0], np.concatenate([[0.0], n_x]), rtol=1e-7, atol=1e-20)
    np.testing.assert_allclose(num[1], np.concatenate([[0.0], gv * np.array([1.0, -1.0])]), rtol=1e-7, atol=1e-20)

    kp, ki = loop.controller.gains(loop.nominal)
    nc, dc = np.array([kp + ki * loop.dt, -kp]), np.array([1.0, -1.0])
    ff = loop.controller.feedforward
    ff_b, ff_j = (loop.nominal.B, loop.nominal.J) if ff else (0.0, 0.0)
    if estimator == "alpha_beta":
        alpha, beta = S.alpha_beta_gains(loop.sensors.filter_bandwidth_hz, loop.dt)
        D = np.array([1.0, -(2.0 - alpha - beta), 1.0 - alpha])
        den = np.polyadd(np.polymul(np.polymul(dc, D), [1.0, -p]),
                         np.polymul(nc, beta / loop.dt * np.polymul([1.0, 0.0], n_x)))
        extra = D
    else:
        den = np.polyadd(np.polymul(dc, [1.0, -p]), gv * nc)
        extra = np.array([1.0])
    num_r = gv * np.polymul(np.polyadd(nc, ff_b * dc), extra)
    num_a = gv * ff_j * np.polymul(dc, extra)
    v = _padded_lfilter(num_r, den, v_ref) + _padded_lfilter(num_a, den, a_ref)
    # U = V / P_v = V (z - p) / gv
    u = _padded_lfilter(np.polymul(num_r, [1.0, -p]) / gv, den, v_ref) + \
        _padded_lfilter(np.polymul(num_a, [1.0, -p]) / gv, den, a_ref)
    return v, u


# ---------------------------------------------------------------------------
# 5. Friction off: the loop is the discrete linear closed loop
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("estimator", ["alpha_beta", "true"])
def test_frictionless_closed_loop_equals_transfer_functions(estimator):
    """With negligible friction the recorded v equals the transfer-function loop (required 1e-9 m/s).

    The real plant is integrated by ROS2 sub-steps, which for the linear
    stage x' = v, J v' = u - B v (its Jacobian is exact and constant) is a
    fixed rational approximation R(hM) of exp(hM), not the exact ZOH map: its
    pole differs from exp(-B dt/J) by 3.8e-9, and an exact-ZOH reference
    is off by 0.5e-9 (true velocity) to 2.5e-9 m/s (alpha-beta). So the
    reference plant is ROS2's own one-sample map, derived in
    ``ros2_sample_map`` from the method's definition (Verwer et al. 1999),
    20 equal sub-steps (plant.integrator fixed(20)); with it the loop matches to rounding, and the test holds
    1e-11 m/s (measured ~5e-14). Commands: the paper's 40 sin(pi t) mm/s and
    an eq 42 motion start (40 mm/s, m = 4 1/s), 2 s each, feedforward on,
    alpha-beta filter (500 Hz) or the true velocity, no quantization/noise.
    The applied force u must match too (1e-8 N).
    """
    loop = Loop(plant=Stage(friction=NO_FRICTION), nominal=Stage(),
                sensors=S.Sensors(quantization=False, estimator=estimator), controller=Controller(position_loop=False),
                integrator=IntegratorConfig.fixed(20)).validate()
    t = C.time_grid(2.0, DT)
    cmds = [C.make_command("sin_pi", t), C.motion_start(t, 40.0, 4.0)]
    v_ref, a_ref, _ = C.stack(cmds)
    res = run_closed_loop(loop, v_ref, a_ref)
    assert np.abs(res.friction).max() <= 2e-12
    for b in range(len(cmds)):
        v_tf, u_tf = closed_loop_reference(loop, v_ref[b], a_ref[b], estimator)
        assert np.abs(res.v[b] - v_tf).max() <= 1e-11, np.abs(res.v[b] - v_tf).max()
        assert np.abs(res.u[b] - u_tf).max() <= 1e-8, np.abs(res.u[b] - u_tf).max()
        assert np.abs(res.v[b]).max() > 0.035  # the loop really tracks the 40 mm/s command
        if estimator == "true":
            np.testing.assert_array_equal(res.v_meas[b], res.v[b])

    # sanity of the reference: ROS2's sample map is close to, but not, the exact ZOH pole exp(-B dt/J)
    phi, _ = ros2_sample_map(5.37, 111.65, DT, 20)
    exact = math.exp(-111.65 * DT / 5.37)
    assert 1e-12 < abs(phi[1, 1] - exact) < 1e-6


def test_pi_design_places_the_closed_loop_poles():
    """Controller.gains: J s^2 + (B + Kp) s + Ki = J (s^2 + 2 zeta wn s + wn^2), wn = 2 pi 5 Hz on Table 1.

    And the sampled loop (true velocity, ROS2 plant map, PI of the kernel) has
    its two poles z_i with s_i = ln(z_i)/dt summing to -2 zeta wn and
    multiplying to wn^2 within 2 % (the 2 kHz discretization splits the
    double pole at -31.4 1/s into -28.5 and -35.0 1/s).
    """
    nominal = Stage()
    for zeta, f_hz in ((1.0, 5.0), (0.7, 8.0)):
        kp, ki = Controller(bandwidth_hz=f_hz, damping=zeta).gains(nominal)
        wn = 2 * math.pi * f_hz
        assert nominal.B + kp == pytest.approx(2 * zeta * wn * nominal.J, rel=1e-14)
        assert ki == pytest.approx(wn * wn * nominal.J, rel=1e-14)
    kp, ki = Controller().gains(nominal)
    wn = 2 * math.pi * 5.0
    phi, gam = ros2_sample_map(nominal.J, nominal.B, DT, 20)
    den = np.polyadd(np.polymul([1.0, -1.0], [1.0, -phi[1, 1]]), gam[1] * np.array([kp + ki * DT, -kp]))
    s_poles = np.log(np.roots(den).astype(complex)) / DT
    assert np.all(s_poles.real < 0)
    assert -s_poles.sum().real == pytest.approx(2 * wn, rel=0.02)
    assert np.prod(s_poles).real == pytest.approx(wn * wn, rel=0.02)


# ---------------------------------------------------------------------------
# 7. Sensors
# ---------------------------------------------------------------------------
def test_quantize_is_encoder_floor():
    """x_meas = BLU floor(x/BLU): the count at or below x, for the paper's coarse and fine BLU."""
    for blu in (0.0791e-6, 0.020e-6):
        x = torch.tensor([0.0, 0.4 * blu, 2.5 * blu, -0.3 * blu, -2.5 * blu, 1e-3, -7.77e-4], dtype=torch.float64)
        q = S.quantize(x, blu).numpy()
        counts = q / blu
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        xn = x.numpy()
        assert np.all(q <= xn + 1e-21) and np.all(xn < q + blu)
        np.testing.assert_allclose(q[:5] / blu, [0.0, 0.0, 2.0, -1.0, -3.0], atol=1e-9)


def test_alpha_beta_gains_give_a_double_pole():
    """z^2 - (2 - alpha - beta) z + (1 - alpha) = (z - lambda)^2 with lambda = exp(-2 pi f dt)."""
    for f_hz, dt in ((500.0, 5e-4), (50.0, 5e-4), (200.0, 1e-3)):
        alpha, beta = S.alpha_beta_gains(f_hz, dt)
        lam = math.exp(-2 * math.pi * f_hz * dt)
        assert 2.0 - alpha - beta == pytest.approx(2.0 * lam, rel=1e-13, abs=1e-15)
        assert 1.0 - alpha == pytest.approx(lam * lam, rel=1e-12, abs=1e-16)
        assert 0 < alpha < 1 and 0 < beta < 1


@pytest.mark.parametrize("f_hz", [500.0, 50.0])
def test_alpha_beta_filter_error_dynamics_and_ramp_tracking(f_hz):
    """On a noise-free ramp x = x0 + v0 t the velocity error obeys e_{k+1} = 2 lam e_k - lam^2 e_{k-1}.

    That is the double pole of alpha_beta_gains; so the error decays like
    k lam^k and in steady state the filter tracks the ramp exactly (a
    type-2 tracker): v_hat = v0 and x_hat = x to rounding.
    """
    dt = DT
    alpha, beta = S.alpha_beta_gains(f_hz, dt)
    lam = math.exp(-2 * math.pi * f_hz * dt)
    n = 1200
    x0, v0 = 2.5e-3, 0.037
    x = x0 + v0 * np.arange(n) * dt
    xh, vh = S.alpha_beta_filter(torch.tensor(x), dt, alpha, beta)
    e = vh.numpy() - v0
    k = np.arange(2, 60)
    pred = 2 * lam * e[k - 1] - lam * lam * e[k - 2]
    np.testing.assert_allclose(e[k], pred, rtol=1e-8, atol=1e-14)
    assert abs(e[1]) > 1e-3 * v0  # it starts off (v_hat = 0 at k = 0)
    assert np.abs(e[-100:]).max() <= 1e-12 * v0
    assert np.abs(xh.numpy()[-100:] - x[-100:]).max() <= 1e-15 + 1e-13 * x[-1]


@pytest.mark.parametrize("f_hz", [500.0, 50.0])
@pytest.mark.parametrize("method", ["scan", "loop"])
def test_alpha_beta_response_equals_the_filter(f_hz, method):
    """alpha_beta_response of the mean velocities = alpha_beta_filter of the (unquantized) positions."""
    gen = torch.Generator().manual_seed(int(f_hz))
    n = 3000
    v_mean = torch.cumsum(torch.randn(2, n, generator=gen, dtype=torch.float64), -1) * 1e-3
    v_mean[:, 0] = 0.0  # at rest at the first reading
    x = 1e-3 + torch.cumsum(v_mean * DT, -1)  # x[k] = x[k-1] + dt v_mean[k]
    alpha, beta = S.alpha_beta_gains(f_hz, DT)
    _, ref = S.alpha_beta_filter(x, DT, alpha, beta)
    got = alpha_beta_response(v_mean, S.alpha_beta_pole(f_hz, DT), method)
    assert float((got - ref).abs().max()) <= 1e-12 * float(ref.abs().max())


# ---------------------------------------------------------------------------
# 8. The paper's Stribeck switch in closed loop
# ---------------------------------------------------------------------------
def _switch_spec(v: np.ndarray, sw: StribeckSwitch, v_exit: float, dt: float) -> np.ndarray:
    """Expected 'Stribeck on' flags from the StribeckSwitch specification, evaluated on the recorded v."""
    out = np.empty(len(v), dtype=bool)
    on, still = True, 0.0
    for k, vk in enumerate(np.abs(v)):
        if on and vk >= v_exit:
            on, still = False, 0.0
        elif not on:
            still = still + dt if vk < sw.standstill_velocity else 0.0
            if still >= sw.rearm_time:
                on, still = True, 0.0
        out[k] = on
    return out


def test_stribeck_switch_motion_start_reversal_stop_restart():
    """mode 'paper' on the Table 1 loop: 70 sin(2 pi t) mm/s for 1 s, stop 0.8 s, the same again.

    The recorded flag is True from rest until |v| first reaches
    v_exit = vs ln(1/0.01) = 23.1 mm/s, False from then on through the
    reversal at t = 0.5 s (the stage sticks there only ~0.06 s <
    rearm_time), True again once the stage has stood still
    (|v| < 0.1 mm/s) for rearm_time = 0.2 s in the stop, and False again
    after the restart passes v_exit. The recorded friction is the LuGre force
    with g switched by that flag; mode 'always' never switches.
    """
    plant_ = Stage()
    sw = StribeckSwitch(mode="paper")
    v_exit = sw.exit_velocity(plant_.friction)
    assert v_exit == pytest.approx(5.01e-3 * math.log(100.0), rel=1e-14)
    t = C.time_grid(2.6, DT)
    first, second = C.make_command("sin_2pi", t), C.make_command("sin_2pi", t, start_time=1.8)
    on1 = t < 1.0
    v_cmd, a_cmd = np.where(on1, first.v, second.v), np.where(on1, first.a, second.a)
    loop = Loop(plant=plant_, nominal=Stage(), switch=sw).validate()
    res = run_closed_loop(loop, v_cmd, a_cmd)
    v, flag = res.v[0], res.stribeck[0]

    np.testing.assert_array_equal(flag, _switch_spec(v, sw, v_exit, DT))

    k_exit = int(np.argmax(np.abs(v) >= v_exit))
    assert 0 < k_exit < int(0.25 / DT)
    assert flag[:k_exit].all() and not flag[k_exit]
    stop = int(1.0 / DT)
    assert not flag[k_exit:stop].any()  # off through the reversal
    reversal = (t > 0.3) & (t < 0.8)
    assert (np.sign(v[reversal]) < 0).any() and (np.sign(v[reversal]) > 0).any()
    k_rearm = stop + int(np.argmax(flag[stop:]))
    assert flag[stop:int(1.8 / DT)].any() and flag[k_rearm:int(1.8 / DT)].all()
    n_still = int(round(sw.rearm_time / DT))
    window = np.abs(v[k_rearm - n_still + 1:k_rearm + 1])
    assert (window < sw.standstill_velocity).all()  # it stood still for rearm_time before re-arming
    assert abs(v[k_rearm - n_still - 1]) >= sw.standstill_velocity or \
        abs(v[k_rearm - n_still]) >= sw.standstill_velocity  # and not longer (+-1 sample of summed dt)
    k_exit2 = int(1.8 / DT) + int(np.argmax(np.abs(v[int(1.8 / DT):]) >= v_exit))
    assert flag[k_rearm:k_exit2].all() and not flag[k_exit2:].any()

    # the reference: eqs 2-6 written out per sample with math.exp, g switched by the recorded flag
    q, z = plant_.friction, res.z[0]
    g = [q.Fc + (q.Fs - q.Fc) * math.exp(-(abs(vk) / q.vs) ** q.stribeck_exponent) if on else q.Fc
         for vk, on in zip(v, flag)]
    F = np.array([q.sigma0 * zk + q.sigma1 * (vk - q.sigma0 * abs(vk) / gk * zk) + q.sigma2 * vk
                  for vk, zk, gk in zip(v, z, g)])
    np.testing.assert_allclose(res.friction[0], F, rtol=1e-12, atol=1e-9)
    # a flag off by one sample would be seen: the Stribeck term moves F by far more than the tolerance
    F_flipped = fr.friction_force(torch.tensor(v), torch.tensor(z), q, torch.tensor(~flag)).numpy()
    assert np.abs(F_flipped - F)[np.abs(v) > 1e-4].min() > 1e-6
    # the torch physics core on the same states: twice, so that a failure tells an evaluation that is not
    # repeatable in this process (two fresh-clone CI runs once saw it 3e-8 N, 3e-9 relative, off the
    # reference that the kernel matched) from one that is repeatably off
    states = (torch.tensor(v), torch.tensor(z), q, torch.tensor(flag))
    F_torch, F_again = (fr.friction_force(*states).numpy() for _ in range(2))
    bad = np.flatnonzero(~np.isclose(F_torch, F, rtol=1e-8, atol=1e-9))
    assert bad.size == 0, (f"torch friction off at samples {bad[:5].tolist()}: v {v[bad[:5]].tolist()}, "
                           f"z {z[bad[:5]].tolist()}, flag {flag[bad[:5]].tolist()}, torch {F_torch[bad[:5]].tolist()}, "
                           f"reference {F[bad[:5]].tolist()}, repeatable: {np.array_equal(F_torch, F_again)}")

    always = run_closed_loop(Loop(plant=plant_, nominal=Stage(), switch=StribeckSwitch(mode="always")), v_cmd, a_cmd)
    assert always.stribeck.all()


# ---------------------------------------------------------------------------
# 9. bad input
# ---------------------------------------------------------------------------
def _loop(**kw) -> Loop:
    base = dict(plant=Stage(), nominal=Stage())
    base.update(kw)
    return Loop(**base)


@pytest.mark.parametrize("loop,field", [
    (_loop(dt=0.0), "plant.dt"), (_loop(dt=-5e-4), "plant.dt"), (_loop(dt=float("nan")), "plant.dt"),
    (_loop(dt=float("inf")), "plant.dt"),
    (_loop(integrator=IntegratorConfig.fixed(0)), "plant.integrator.substeps"),
    (_loop(integrator=IntegratorConfig.fixed(-1)), "plant.integrator.substeps"),
    (_loop(integrator=IntegratorConfig.fixed(1.5)), "plant.integrator.substeps"),
    (_loop(integrator=IntegratorConfig("ros2", -1.0)), "plant.integrator.tolerance"),
    (_loop(integrator=IntegratorConfig("ros2", 1.0, 1, 0)), "plant.integrator.max_steps"),
    (_loop(integrator=IntegratorConfig("adams")), "plant.integrator.method"),
    (_loop(plant=Stage(J=0.0)), "plant.true.J"), (_loop(plant=Stage(J=-1.0)), "plant.true.J"),
    (_loop(plant=Stage(B=0.0)), "plant.true.B"), (_loop(plant=Stage(B=float("nan"))), "plant.true.B"),
    (_loop(nominal=Stage(J=-5.37)), "plant.nominal.J"), (_loop(nominal=Stage(B=-1.0)), "plant.nominal.B"),
    (_loop(plant=Stage(friction=LuGre(sigma0=0.0))), "plant.true.friction.sigma0"),
    (_loop(plant=Stage(friction=LuGre(sigma0=-1.0))), "plant.true.friction.sigma0"),
    (_loop(plant=Stage(friction=LuGre(Fc=0.0))), "plant.true.friction.Fc"),
    (_loop(plant=Stage(friction=LuGre(Fs=10.0))), "plant.true.friction.Fs"),
    (_loop(plant=Stage(friction=LuGre(sigma1=float("inf")))), "plant.true.friction.sigma1"),
    (_loop(switch=StribeckSwitch(mode="sometimes")), "plant.stribeck.mode"),
    (_loop(switch=StribeckSwitch(exit_fraction=1.0)), "plant.stribeck.exit_fraction"),
    (_loop(switch=StribeckSwitch(rearm_time=float("nan"))), "plant.stribeck.rearm_time"),
    (_loop(sensors=S.Sensors(blu=0.0)), "sensors.blu"),
    (_loop(sensors=S.Sensors(estimator="kalman")), "sensors.estimator"),
    (_loop(sensors=S.Sensors(filter_bandwidth_hz=-1.0)), "sensors.filter_bandwidth_hz"),
    (_loop(sensors=S.Sensors(position_noise_std=float("inf"))), "sensors.position_noise_std"),
    (_loop(controller=Controller(bandwidth_hz=0.0)), "controller.bandwidth_hz"),
    (_loop(controller=Controller(force_limit=-5.0)), "controller.force_limit"),
    (_loop(controller=Controller(bandwidth_hz=1.0)), "controller.bandwidth_hz"),  # Kp <= 0 on Table 1
])
def test_loop_validate_rejects(loop, field):
    with pytest.raises(ConfigError, match="^" + field.replace(".", r"\.") + ":"):
        loop.validate()


@pytest.mark.parametrize("substeps", [float("inf"), float("nan")])
def test_loop_validate_rejects_nonfinite_substeps(substeps):
    with pytest.raises(ConfigError, match=r"^plant\.integrator\.substeps:"):
        _loop(integrator=IntegratorConfig.fixed(substeps)).validate()
    with pytest.raises(ConfigError, match=r"^plant\.integrator\.tolerance:"):
        _loop(integrator=IntegratorConfig("ros2", substeps)).validate()


def test_run_closed_loop_rejects_bad_commands():
    loop = _loop().validate()
    with pytest.raises(ConfigError, match=r"^command\.v_ref: must be finite"):
        run_closed_loop(loop, np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ConfigError, match=r"^compensator\.kind:"):
        run_closed_loop(loop, np.zeros(4), compensators=[Compensator(kind="magic")])
    with pytest.raises(ConfigError, match=r"^compensators:"):
        run_closed_loop(loop, np.zeros((2, 4)), compensators=[Compensator()])


@pytest.mark.parametrize("name", ["start", "sin_pi", "sin_0.4pi", "sin_2pi", "sine"])
def test_command_acceleration_and_position_are_consistent(name):
    """a_ref = dv/dt and x_ref = integral of v (the feedforward and position-loop inputs), eq 42 and sines.

    Checked against central differences and the trapezoid rule on a 0.1 ms
    grid (errors O(dt^2)), with a delayed start (zero before it).
    """
    dt = 1e-4
    t = C.time_grid(2.0, dt)
    cmd = C.make_command(name, t, start_time=0.25)
    assert np.all(cmd.v[t < 0.25] == 0) and np.all(cmd.a[t < 0.25] == 0) and np.all(cmd.x[t < 0.25] == 0)
    on = t >= 0.25
    scale_a = np.abs(cmd.a).max()
    np.testing.assert_allclose(np.gradient(cmd.v, dt)[on][2:-2], cmd.a[on][2:-2], atol=1e-5 * scale_a)
    x_int = np.concatenate([[0.0], np.cumsum(0.5 * (cmd.v[1:] + cmd.v[:-1]) * dt)])
    np.testing.assert_allclose(x_int, cmd.x, atol=1e-6 * np.abs(cmd.x).max())


def test_commands_reject_bad_input():
    with pytest.raises(ConfigError, match=r"^dt: must be > 0"):
        C.time_grid(1.0, 0.0)
    with pytest.raises(ConfigError, match=r"^duration: must be > 0"):
        C.time_grid(-1.0, DT)
    with pytest.raises(ConfigError, match=r"^command\.name:"):
        C.make_command("zigzag", C.time_grid(0.1, DT))
    with pytest.raises(ConfigError, match=r"^amplitude_mm_s:"):
        C.motion_start(C.time_grid(0.1, DT), 0.0, 4.0)


@pytest.mark.parametrize("lead", (0.0, 0.5))
def test_observer_input_lead_is_applied_to_the_loops_own_v_meas(lead):
    """compensator.input_lead: the observer's estimate at each sample is observer_step run afterwards on the
    loop's recorded v_meas advanced by lead samples, v + lead (v - v_prev), written out here."""
    from lugre_torch.physics import _kernels as K
    from lugre_torch.physics.params import drifted_table1

    loop = Loop(plant=drifted_table1(), nominal=Stage()).validate()
    t = C.time_grid(1.0, loop.dt)
    cmd = C.sine(t, 35.0, 2 * math.pi * 2.0)
    comp = Compensator("observer", friction=drifted_table1().friction, input_lead=lead)
    res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x, [comp])
    q = comp.row()
    assert q[L.Q_LEAD] == lead
    vm = res.v_meas[0]
    assert np.abs(vm).max() > 0.02 and (vm < -0.02).any()  # slides both ways
    z, latched, still, ref = 0.0, False, 0.0, np.zeros_like(vm)
    for k in range(vm.size):
        v_in = vm[k] + lead * (vm[k] - vm[max(k - 1, 0)])
        ref[k], z, latched, still = K.observer_step(q, v_in, z, latched, still, loop.dt, res.x_meas[0, k], k * loop.dt)
    np.testing.assert_allclose(res.compensation[0], ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_true_friction_feeds_the_plants_own_friction_forward():
    """compensator 'true_friction': its force at each sample is the true plant's LuGre friction at the stage's
    true (v, z) of that instant, written out here from eqs 2-4 and 6 (Stribeck where the switch left it on), and
    it leaves the motion start's velocity error far below the oracle's (the oracle estimates the bristles from the
    measured velocity; the stage's residual error with 'true_friction' is the friction's change within a held
    sample)."""
    from lugre_torch.physics.params import StribeckSwitch, drifted_table1

    true = drifted_table1()
    loop = Loop(plant=true, nominal=Stage(), switch=StribeckSwitch()).validate()
    t = C.time_grid(0.5, loop.dt)
    cmd = C.make_command("sin_pi", t)  # Table 2's motion start
    comps = [Compensator("none"), Compensator("observer", friction=true.friction, switch=StribeckSwitch()),
             Compensator("true_friction")]
    res = run_closed_loop(loop, *(np.repeat(a[None], 3, 0) for a in (cmd.v, cmd.a, cmd.x)), comps)
    p, v, z, s = true.friction, res.v[2], res.z[2], res.stribeck[2]
    g = np.where(s, p.Fc + (p.Fs - p.Fc) * np.exp(-((np.abs(v) / p.vs) ** p.stribeck_exponent)), p.Fc)
    ref = p.sigma0 * z + p.sigma1 * (v - p.sigma0 * np.abs(v) * z / g) + p.sigma2 * v
    assert np.abs(ref).max() > 20.0 and (~s).any() and s.any()  # breaks away past Fc, the switch acts
    np.testing.assert_allclose(res.compensation[2], ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_array_equal(res.compensation[2], res.friction[2])
    err = np.abs(cmd.v - res.v) * 1e3  # mm/s
    assert err[0].max() > 10.0  # the uncompensated stage sticks
    assert err[2].max() < 0.6 * err[1].max()  # Emax: 0.75 against the oracle's 1.52 mm/s
    assert np.sqrt((err[2] ** 2).mean()) < 0.5 * np.sqrt((err[1] ** 2).mean())  # Erms: 0.17 against 0.43


def test_true_friction_includes_the_realistic_plants_ripple():
    """On plant=realistic 'true_friction' feeds the friction and the force ripple forward: its force minus the plant's
    friction is sum_k A_k sin(2 pi k x / pitch + phi_k) at the stage's true position, written out here."""
    from lugre_torch.physics.loop import PlantConfig

    true = PlantConfig.preset("realistic").true
    loop = Loop(plant=true, nominal=Stage()).validate()
    cmd = C.make_command("sin_2pi", C.time_grid(0.6, loop.dt))
    res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x, [Compensator("true_friction")])
    e = true.effects
    ripple = sum(a * np.sin(2 * np.pi * (k + 1) * res.x[0] / e.pitch + (e.ripple_phase[k] if k < len(e.ripple_phase)
                                                                          else 0.0))
                 for k, a in enumerate(e.ripple_amplitude))
    assert np.abs(ripple).max() > 1.0
    np.testing.assert_allclose(res.compensation[0] - res.friction[0], ripple, rtol=0, atol=1e-9)


def test_a_start_position_puts_the_stage_there_on_the_guide():
    """run_closed_loop(x0=...): row b starts at rest at x0[b] and tracks x0 + x_ref; the friction reads the levels
    there. On a stage whose Coulomb level varies along the guide, L(x) = 1 + 0.2 sin(2 pi x / 0.06 m), the sliding
    friction at 40 mm/s (exp(-(v/vs)) ~ 3e-4: g = Fc L) is Fc L(x) at the stage's own x, written out here, and not
    the level at the distance travelled (x - x0) for the row from 15 mm."""
    from lugre_torch.physics.params import Effects

    fric = LuGre()
    stage = Stage(friction=fric, effects=Effects(coulomb_variation=0.2, coulomb_wavelength=0.06))
    loop = Loop(plant=stage, nominal=Stage()).validate()
    cmd = C.motion_start(C.time_grid(0.5, loop.dt), 40.0, 20.0)
    x0 = np.array([0.0, 0.015])
    res = run_closed_loop(loop, np.stack([cmd.v] * 2), np.stack([cmd.a] * 2), np.stack([cmd.x] * 2), x0=x0)
    np.testing.assert_array_equal(res.x[:, 0], x0)
    np.testing.assert_allclose(res.x[:, -1] - x0, cmd.x[-1], atol=2e-4)  # the position loop tracks x0 + x_ref
    steady = slice(int(0.3 / loop.dt), None)
    level = fric.Fc * (1 + 0.2 * np.sin(2 * np.pi * res.x[:, steady] / 0.06))
    np.testing.assert_allclose(res.friction[:, steady], level, rtol=1e-2)
    travelled = fric.Fc * (1 + 0.2 * np.sin(2 * np.pi * (res.x[1, steady] - x0[1]) / 0.06))
    assert np.abs(res.friction[1, steady] - travelled).max() > 2.0
    with pytest.raises(ConfigError, match="x0"):
        run_closed_loop(loop, cmd.v, cmd.a, cmd.x, x0=float("nan"))


def test_compensator_rejects_a_bad_input_lead():
    with pytest.raises(ConfigError, match=r"^compensator[.]input_lead: must be in \[0, 4\]"):
        Compensator("observer", input_lead=-1.0).row()


# ---------------------------------------------------------------------------
# 10. A sampled loop that is unstable is refused; one that diverges stops
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("estimator", ["alpha_beta", "true"])
def test_sampled_loop_matrix_is_the_frictionless_loop(estimator):
    """Loop.sampled_loop_matrix's controller and filter rows, with the plant's own ROS2 map in its plant rows,
    iterated from the compiled loop's first sample, give the loop's velocities; the exact-ZOH matrix has
    the same spectral radius to 1e-4.

    A one-sample kick of the command (1 mm/s at k = 0, then zero), friction negligible, feedforward off,
    the position loop and the integrator on: after k = 0 the loop is s[k+1] = A s[k] with
    s[1] = (x_1, v_1, xh_0 = 0, vh_0 = 0, I_0 = Ki dt e_0). The radius then says which loops are refused:
    inside the unit circle validate() passes, beyond it validate() names controller.bandwidth_hz.
    """
    for bandwidth in (5.0, 150.0, 250.0):
        loop = Loop(plant=Stage(friction=NO_FRICTION), nominal=Stage(),
                    sensors=S.Sensors(quantization=False, estimator=estimator),
                    controller=Controller(bandwidth_hz=bandwidth, feedforward=False), divergence_factor=1e300,
                    integrator=IntegratorConfig.fixed(20))
        A = loop.sampled_loop_matrix()
        # the plant rows by ROS2's sample map (what the kernel integrates): y+ = Phi y + Gamma u, u = row 4 of A
        phi, gam = ros2_sample_map(5.37, 111.65, DT, loop.integrator.substeps)
        kp, ki = loop.controller_vector()[L.C_KP], loop.controller_vector()[L.C_KI]
        e_row = (A[4] - np.eye(5)[4]) / (ki * DT)  # I_k = I_{k-1} + Ki dt e_k
        u_row = kp * e_row + A[4]  # u_k = Kp e_k + I_k
        A_ros2 = A.copy()
        A_ros2[0] = phi[0, 0] * np.eye(5)[0] + phi[0, 1] * np.eye(5)[1] + gam[0] * u_row
        A_ros2[1] = phi[1, 0] * np.eye(5)[0] + phi[1, 1] * np.eye(5)[1] + gam[1] * u_row
        t = C.time_grid(0.2, DT)
        v_ref = np.where(t < DT / 2, 1e-3, 0.0)
        res = run_closed_loop(loop, v_ref, np.zeros_like(t), np.zeros_like(t))
        s = np.array([res.x[0, 1], res.v[0, 1], 0.0, 0.0, ki * DT * 1e-3])
        pred = [s[1]]
        for _ in range(len(t) - 2):
            s = A_ros2 @ s
            pred.append(s[1])
        np.testing.assert_allclose(res.v[0, 1:], pred, rtol=0, atol=1e-9 * np.abs(pred).max())
        # the exact ZOH and ROS2's map differ by ~4e-9 per sample in the pole: radii agree to 1e-4 (2e-5 at 250 Hz)
        assert np.abs(np.linalg.eigvals(A_ros2)).max() == pytest.approx(np.abs(np.linalg.eigvals(A)).max(), rel=1e-4)
        rho = float(np.abs(np.linalg.eigvals(A)).max())
        if rho < 1:
            loop.validate()
        else:
            with pytest.raises(ConfigError, match=r"^controller\.bandwidth_hz: must be low enough"):
                loop.validate()
            assert np.abs(res.v[0, -50:]).max() > 10 * np.abs(res.v[0, 1:50]).max()  # it does grow


def test_a_diverging_closed_loop_stops_with_one_line():
    """A run whose |v| exceeds divergence_factor x the command's peak raises ConfigError naming the time."""
    loop = Loop(plant=Stage(), nominal=Stage(), controller=Controller(bandwidth_hz=1e3))  # not validated: unstable
    t = C.time_grid(0.5, DT)
    cmd = C.make_command("sin_pi", t)
    with pytest.raises(ConfigError, match=r"^closed_loop: diverged at t = [0-9.e-]+ s"):
        run_closed_loop(loop, cmd.v, cmd.a, cmd.x)
    run_closed_loop(Loop(plant=Stage(), nominal=Stage()).validate(), cmd.v, cmd.a, cmd.x)  # the paper's loop does not


@pytest.mark.parametrize("plant_name", ("table1", "realistic"))
def test_default_integration_figures_agree_with_a_much_finer_integration(plant_name):
    """The plant integration's convergence, apart from the encoder: the Table 2-3 figures (Emax, Erms of the start
    and the first reversal: the command's first 1.4 s) of the uncompensated loop at the default integration (ros2,
    tolerance 0.1, at most one step per sample) agree to 0.5 % with a much finer one (ros2, tolerance 0.001, at
    most 20 sub-steps per sample; measured: 0.00075 % table1, 0.00072 % realistic). The encoder is off
    (sensors.quantization=False), so one trajectory is deterministic in the integration: with it a sub-nanometre
    change of x can flip a count and move a single trajectory's figure by a few %, which is why the project
    reports figures as means over encoder phases. The comparison can fail: the error grows with the tolerance
    (ros2 at tolerance 10: 0.036 % and 0.046 % off, more than 10x the default's), two equal sub-steps are 7 % off.
    """
    from lugre_torch.experiments.baselines import baseline_compensator
    from lugre_torch.experiments.compensate import _default_cases
    from lugre_torch.physics.loop import PlantConfig

    plant = PlantConfig() if plant_name == "table1" else PlantConfig.preset("realistic")
    assert plant.integrator == IntegratorConfig()
    sensors = S.Sensors(quantization=False)
    case = _default_cases()["table2_3"]
    case.regions.pop("reversal_2")
    t = C.time_grid(1.4, plant.dt)
    cmd = C.make_command(case.command, t)
    comps = [baseline_compensator("none", plant)]

    def figures(integrator):
        import dataclasses

        loop = dataclasses.replace(plant, integrator=integrator).loop(sensors, Controller())
        res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x, comps)
        out = []
        for t0, t1 in case.regions.values():
            w = (res.t >= t0) & (res.t < t1)
            e = res.v_ref[0, w] - res.v[0, w]
            out += [np.abs(e).max(), np.sqrt((e ** 2).mean())]
        return np.array(out)

    default = figures(plant.integrator)
    fine = figures(IntegratorConfig("ros2", plant.integrator.tolerance / 100, 20))
    assert default.min() > 1e-3  # m/s: the uncompensated stage sticks (figures of mm/s)
    change = np.abs(default / fine - 1).max()
    assert change < 0.005, change
    assert np.abs(figures(IntegratorConfig("ros2", 10.0)) / fine - 1).max() > 10 * change
    assert np.abs(figures(IntegratorConfig.fixed(2)) / fine - 1).max() > 0.02
