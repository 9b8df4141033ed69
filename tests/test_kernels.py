"""Every compiled (numba) kernel of ``lugre_torch.physics._kernels`` against its torch twin, one test each.

The kernels are the speed path (the 2 kHz loop in nopython mode); the torch functions are the
differentiable references: friction (``physics.friction``), the stage (``physics.plant``), sensing
(``physics.sensors``), the MBNN (``learning.mbnn``). ``test_every_kernel_has_its_parity_test`` keeps
the list complete: a new kernel without a test here fails it.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import torch

from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig, input_features, lead_velocity, pair_arrays, previous
from lugre_torch.physics import _kernels as K
from lugre_torch.physics import layout as L
from lugre_torch.physics import commands as C
from lugre_torch.physics import friction as fr
from lugre_torch.physics import plant as P
from lugre_torch.physics import sensors as S
from lugre_torch.physics.integrate import IntegratorConfig
from lugre_torch.physics.loop import Compensator, Loop, MBNNArrays, PlantConfig, run_closed_loop
from lugre_torch.physics.params import LuGre, Stage, StribeckSwitch, drifted_table1
from lugre_torch.physics.plant import plant_vector

from conftest import residual_model
from references import plant_torch as PT

F64 = torch.float64
replace_cfg = dataclasses.replace
T = 5e-4  # s, the 2 kHz sample time
DT = T
PARAMS = {"table1": LuGre(), "cdw_delta2": LuGre(Fs=1.5, Fc=1.0, vs=1e-3, sigma0=1e5, sigma1=math.sqrt(1e5),
                                                  sigma2=0.4, stribeck_exponent=2.0),
          "delta1.5": LuGre(stribeck_exponent=1.5, sigma2=3.0)}
RNG = np.random.default_rng(20261216)
V = np.concatenate([[0.0, 1e-9, -1e-9], RNG.uniform(-0.08, 0.08, 200), RNG.uniform(-2e-3, 2e-3, 100)])


@pytest.fixture(scope="module")
def nominal() -> Stage:
    return Stage()


@pytest.fixture(scope="module")
def loop(nominal) -> Loop:
    return Loop(plant=drifted_table1(), nominal=nominal).validate()


def _vec(p: LuGre, J: float = 5.37, B: float = 111.65, effects=None) -> np.ndarray:
    stage = Stage(J=J, B=B, friction=p) if effects is None else Stage(J=J, B=B, friction=p, effects=effects)
    return plant_vector(stage, StribeckSwitch())


X = RNG.uniform(-0.06, 0.06, V.size)  # m, positions along the guide
TT = RNG.uniform(0.0, 2.5, V.size)  # s, times within a run
STAGES = {"table1": drifted_table1(), "realistic": PlantConfig.preset("realistic").true}


@pytest.mark.parametrize("name", STAGES)
def test_levels_equal_local_friction(name):
    """(Fs, Fc) at (x, sgn v, t) against plant.local_friction (params.Effects), to 1e-14."""
    stage = STAGES[name]
    pv = plant_vector(stage, StribeckSwitch())
    ref = P.local_friction(stage, torch.tensor(X), torch.tensor(V), torch.tensor(TT))
    fs_ref = np.broadcast_to(np.asarray(ref.Fs, dtype=float), V.shape)
    fc_ref = np.broadcast_to(np.asarray(ref.Fc, dtype=float), V.shape)
    got = np.array([K.levels(pv, v, x, t) for v, x, t in zip(V, X, TT)])
    np.testing.assert_allclose(got[:, 0], fs_ref, rtol=1e-14)
    np.testing.assert_allclose(got[:, 1], fc_ref, rtol=1e-14)
    if name == "realistic":  # the effects act: both directions and positions differ
        assert got[:, 1].std() > 0.02 * stage.friction.Fc


@pytest.mark.parametrize("name", STAGES)
def test_true_disturbance_equals_friction_force_plus_ripple(name):
    """What true_friction feeds forward: the LuGre force at the local levels plus the ripple (torch twins)."""
    stage = STAGES[name]
    p = stage.friction
    z = RNG.uniform(-1.2, 1.2, V.size) * p.Fs / p.sigma0
    pv = plant_vector(stage, StribeckSwitch())
    x, v, t = torch.tensor(X), torch.tensor(V), torch.tensor(TT)
    ref = (fr.friction_force(v, torch.tensor(z), P.local_friction(stage, x, v, t), True)
           + P.ripple_force(x, stage.effects)).numpy()
    got = np.array([K.true_disturbance(X[k], V[k], z[k], TT[k], pv, True) for k in range(V.size)])
    scale = p.sigma0 * np.abs(z) + p.sigma1 * (np.abs(V) + p.sigma0 * np.abs(V * z) / p.Fc) + 5.0
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * scale.max())


def test_ripple_at_equals_ripple_force():
    stage = PlantConfig.preset("realistic").true
    pv = plant_vector(stage, StribeckSwitch())
    ref = P.ripple_force(torch.tensor(X), stage.effects).numpy()
    got = np.array([K.ripple_at(pv, x) for x in X])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    assert np.abs(got).max() > 1.0


@pytest.mark.parametrize("name", PARAMS)
@pytest.mark.parametrize("stribeck", (True, False))
def test_g_of_v_equals_stribeck_g(name, stribeck):
    p = PARAMS[name]
    ref = fr.stribeck_g(torch.tensor(V), p, stribeck).numpy()
    got = np.array([K.g_of_v(v, p.Fs, p.Fc, p.vs, p.stribeck_exponent, stribeck) for v in V])
    np.testing.assert_allclose(got, ref, rtol=1e-14, atol=0)


@pytest.mark.parametrize("name", PARAMS)
@pytest.mark.parametrize("stribeck", (True, False))
def test_friction_at_equals_friction_force(name, stribeck):
    p = PARAMS[name]
    z = RNG.uniform(-1.2, 1.2, V.size) * p.Fs / p.sigma0  # up to past the bristles' steady deflection
    ref = fr.friction_force(torch.tensor(V), torch.tensor(z), p, stribeck).numpy()
    got = np.array([K.friction_at(v, zk, _vec(p), stribeck, x, t) for v, zk, x, t in zip(V, z, X, TT)])
    # F is a sum of terms of up to sigma1 |v| ~ 1e3 N that cancel: the tolerance is relative to them
    scale = p.sigma0 * np.abs(z) + p.sigma1 * (np.abs(V) + p.sigma0 * np.abs(V * z) / p.Fc) + p.sigma2 * np.abs(V)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14 * scale.max())


@pytest.mark.parametrize("name", STAGES)
@pytest.mark.parametrize("stribeck", (True, False))
def test_rhs_equals_the_torch_stage_rhs(stribeck, name):
    stage = STAGES[name]
    p = stage.friction
    z = RNG.uniform(-1.2, 1.2, V.size) * p.Fs / p.sigma0
    u = RNG.uniform(-40.0, 40.0, V.size)
    vdot, zdot, a_t, _m = PT.rhs(torch.tensor(X), torch.tensor(V), torch.tensor(z), torch.tensor(u), stage,
                                 stribeck, torch.tensor(TT))
    vdot, zdot, a_t = vdot.numpy(), zdot.numpy(), a_t.numpy()
    pv = plant_vector(stage, StribeckSwitch())
    lf = P.local_friction(stage, torch.tensor(X), torch.tensor(V), torch.tensor(TT))
    g = fr.stribeck_g(torch.tensor(V), lf, stribeck).numpy()
    fc = np.broadcast_to(torch.as_tensor(lf.Fc, dtype=torch.float64).numpy(), V.shape)
    for k in range(V.size):
        kv, kz, a, kg, kfc = K._rhs(X[k], V[k], z[k], u[k], pv, stribeck, 1.0 / stage.J, TT[k])
        assert kz == pytest.approx(zdot[k], rel=1e-12, abs=1e-12 * (abs(V[k]) + 1e-9))
        assert kv == pytest.approx(vdot[k], rel=1e-10, abs=1e-12 * (abs(u[k]) + p.sigma1 * abs(V[k])) / stage.J)
        assert a == pytest.approx(p.sigma0 * abs(V[k]) / g[k], rel=1e-14)
        assert a == pytest.approx(a_t[k], rel=1e-14)
        assert (kg, kfc) == (pytest.approx(g[k], rel=1e-14), pytest.approx(fc[k], rel=1e-14))


@pytest.mark.parametrize("name", STAGES)
@pytest.mark.parametrize("stribeck", (True, False))
def test_zdot_slope_equals_the_torch_twin(stribeck, name):
    """m = d(dz/dt)/dv: the kernel equals the torch twin's ``zdot_slope``, and both equal a central difference of dz/dt
    (the twin's ``stage_rhs``, the levels held at v's sign) wherever it lies inside [0, 1], and its clip outside."""
    stage = STAGES[name]
    p = stage.friction
    v = V[np.abs(V) > 1e-6]  # away from the kink of |v|
    x, t = X[:v.size], TT[:v.size]
    z = RNG.uniform(-1.2, 1.2, v.size) * p.Fs / p.sigma0
    lf = P.local_friction(stage, torch.tensor(x), torch.tensor(v), torch.tensor(t))
    g = fr.stribeck_g(torch.tensor(v), lf, stribeck)
    ref = PT.zdot_slope(torch.tensor(v), torch.tensor(z), lf, g).numpy()
    pv = plant_vector(stage, StribeckSwitch())
    fc = np.broadcast_to(torch.as_tensor(lf.Fc, dtype=torch.float64).numpy(), v.shape)
    inside = 0
    for k in range(v.size):
        got = K.zdot_slope(v[k], z[k], pv, stribeck, float(g[k]), float(fc[k]))
        assert got == pytest.approx(ref[k], rel=1e-12, abs=1e-14)
        dv = 1e-7 * abs(v[k])
        fd = (PT.stage_rhs(v[k] + dv, z[k], 0.0, stage, stribeck, x[k], t[k])[2]
              - PT.stage_rhs(v[k] - dv, z[k], 0.0, stage, stribeck, x[k], t[k])[2]) / (2 * dv)
        assert got == pytest.approx(min(1.0, max(0.0, fd)), abs=1e-6)
        inside += 0.0 < fd < 1.0
    assert inside > v.size // 10  # the comparison above is not all clip


@pytest.mark.parametrize("name", STAGES)
def test_ros2_step_equals_plant_ros2_step(name):
    """One ROS2 step and its error estimate, at two step sizes, with and without the slope m in W: the kernel
    equals the torch twin ``ros2_step`` (tests/references)."""
    stage = STAGES[name]
    p = stage.friction
    n = 80
    v0, z0 = V[:n], RNG.uniform(-1.0, 1.0, n) * p.Fs / p.sigma0
    u = RNG.uniform(-40.0, 40.0, n)
    pv = plant_vector(stage, StribeckSwitch())
    for h, slope in ((DT / 20, True), (DT / 3, True), (DT / 3, False)):
        with torch.no_grad():
            ref = [r.numpy() for r in PT.ros2_step(torch.tensor(X[:n]), torch.tensor(v0), torch.tensor(z0),
                                                  torch.tensor(u), stage, h, torch.tensor(TT[:n]), slope=slope)]
        for k in range(n):
            got = K.ros2_step(X[k], v0[k], z0[k], u[k], pv, True, h, TT[k], slope)
            scale = (1e-15, 1e-13, 1e-12 * p.Fs / p.sigma0) * 2
            for i in range(6):
                assert got[i] == pytest.approx(ref[i][k], rel=0, abs=scale[i])


# every method of physics.integrate: the default, a tighter ros2 with several sub-steps, the step-doubling rule, and
# equal sub-steps
INTEGRATORS = {"ros2": IntegratorConfig(), "ros2_tight": IntegratorConfig("ros2", 1e-2, 4),
               "ros2_doubling": IntegratorConfig("ros2_doubling", 1e-4, 10), "fixed1": IntegratorConfig.fixed(1),
               "fixed20": IntegratorConfig.fixed(20)}


def _carry_rows(stage: Stage):
    """Initial states and held forces of rows that, within a few samples, stick, break away and reverse.

    Row 0 at rest under 2 Fs (the bristles deflect, then it breaks away), row 1 at rest under 0.5 Fc (it sticks),
    rows 2 and 3 sliding at +4 / -6 mm/s (bristles at the Coulomb deflection) pushed the other way by 1.4 Fs
    (v crosses zero within 1-2 samples, the stage reverses), row 4 creeping at 1 mm/s under Fc (it stops).
    """
    p = stage.friction
    v0 = np.array([0.0, 0.0, 4e-3, -6e-3, 1e-3])
    z0 = np.sign(v0) * p.Fc / p.sigma0
    u = np.array([2.0 * p.Fs, 0.5 * p.Fc, -1.4 * p.Fs, 1.4 * p.Fs, p.Fc])
    x0 = np.array([0.0, 1e-3, -2e-3, 4e-3, 0.01])
    return x0, v0, z0, u


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("name", STAGES)
def test_stage_sample_equals_stage_step(name, integrator):
    """The kernel's sample (``stage_sample``) equals the torch twin ``stage_step`` for every method of physics.integrate.

    (a) One held-force sample from 60 random states (a fresh controller, h = 0): x, v, z to 1e-15 m, 1e-13 m/s,
    1e-12 Fs / sigma0, the proposed next step to 1e-12. (b) 8 consecutive samples of the rows of ``_carry_rows``
    (a break-away, a stick, two velocity zero crossings within 3 samples, a stop), each side carrying its own
    controller state (h, err_prev) from sample to sample: x, v, z to 1e-12 relative (of each signal's largest
    magnitude; measured <= 3e-15). The carried state is compared looser: err_prev is the scaled estimate
    h (k1 + k2) / 2, whose terms cancel (most where v is near 0), and the PI controller feeds its rounding into
    the next steps, which grows ~x3 a sample (measured over 8 samples: h 4e-10, err_prev 2e-7 relative; over 30
    samples the two step sequences part and the states differ at the tolerance's level, ~1e-9).
    The rows really break away, reverse and stick; under ros2 the carried step is below dt / substeps at some
    sample start (the state matters).
    """
    stage = STAGES[name]
    cfg = INTEGRATORS[integrator]
    ig = cfg.vector()
    p = stage.friction
    pv = plant_vector(stage, StribeckSwitch())
    tensor = torch.tensor
    # (a) one sample from many states
    n = 60
    v0, z0 = V[:n], RNG.uniform(-1.0, 1.0, n) * p.Fs / p.sigma0
    x0, u = X[:n], RNG.uniform(-40.0, 40.0, n)
    with torch.no_grad():
        x, v, z, (h, _errp) = PT.stage_step(tensor(x0), tensor(v0), tensor(z0), tensor(u), stage, DT, cfg, True, 0.3)
    for k in range(n):
        kx, kv, kz, kh, _ke, steps = K.stage_sample(x0[k], v0[k], z0[k], u[k], pv, True, DT, ig, 0.3, 0.0, 1.0)
        assert steps >= 1
        assert kx == pytest.approx(float(x[k]), rel=0, abs=1e-15)
        assert kv == pytest.approx(float(v[k]), rel=0, abs=1e-13)
        assert kz == pytest.approx(float(z[k]), rel=0, abs=1e-12 * p.Fs / p.sigma0)
        if cfg.method != "fixed":
            assert kh == pytest.approx(float(h[k]), rel=1e-12)
    # (b) consecutive samples, the controller state carried on both sides
    x0, v0, z0, u = _carry_rows(stage)
    m, nb = 8, len(x0)
    traj_k, traj_t = np.zeros((m + 1, 5, nb)), np.zeros((m + 1, 5, nb))
    ks = [list(r) for r in zip(x0, v0, z0, np.zeros(nb), np.ones(nb))]  # the kernel's (x, v, z, h, errp) per row
    xt, vt, zt, state = tensor(x0), tensor(v0), tensor(z0), None
    traj_k[0, :3], traj_t[0, :3] = (x0, v0, z0), (x0, v0, z0)
    for j in range(m):
        t = 0.3 + j * DT
        for b in range(nb):
            *ks[b], steps = K.stage_sample(*ks[b][:3], u[b], pv, True, DT, ig, t, *ks[b][3:])
            assert steps >= 1
        with torch.no_grad():
            xt, vt, zt, state = PT.stage_step(xt, vt, zt, tensor(u), stage, DT, cfg, True, t, state)
        traj_k[j + 1] = np.array(ks).T
        traj_t[j + 1] = np.stack([xt.numpy(), vt.numpy(), zt.numpy(), state[0].numpy(), state[1].numpy()])
    for i, what in enumerate(("x", "v", "z")):
        np.testing.assert_allclose(traj_k[:, i], traj_t[:, i], rtol=1e-12, atol=1e-12 * np.abs(traj_t[:, i]).max(),
                                   err_msg=what)
    if cfg.method != "fixed":
        np.testing.assert_allclose(traj_k[1:, 3], traj_t[1:, 3], rtol=1e-9, atol=0, err_msg="h")
        np.testing.assert_allclose(traj_k[1:, 4], traj_t[1:, 4], rtol=1e-6, atol=0, err_msg="err_prev")
    xk, vk = traj_k[:, 0], traj_k[:, 1]
    assert vk[-1, 0] > 5e-3  # row 0 broke away (pre-sliding stays below 1 mm/s)
    assert abs(xk[-1, 1] - x0[1]) < 2 * u[1] / p.sigma0  # row 1 sticks: a bristle deflection, no sliding
    # rows 2 and 3 reverse within the first 3 samples (their later samples start from the far side of the kink)
    assert vk[3, 2] < 0 < vk[3, 3] and vk[-1, 2] < -1e-3 and vk[-1, 3] > 1e-3
    if cfg.method == "ros2":
        assert (traj_k[1:-1, 3] < DT / cfg.substeps * (1 - 1e-9)).any()  # a carried step below the largest


def _switch_reference(v, mode_paper, v_exit, v_still, rearm, dt):
    """``params.StribeckSwitch`` written out: latched (Stribeck off) once |v| >= v_exit; re-armed after
    |v| < v_still for rearm seconds; returns the 'latched' flags after each sample."""
    out, latched, still = [], False, 0.0
    for vk in v:
        if not mode_paper:
            latched, still = False, 0.0
        elif not latched:
            if abs(vk) >= v_exit:
                latched, still = True, 0.0
        elif abs(vk) < v_still:
            still += dt
            if still >= rearm:
                latched, still = False, 0.0
        else:
            still = 0.0
        out.append(latched)
    return out


@pytest.mark.parametrize("mode", ("paper", "always"))
def test_update_switch_equals_the_stribeck_switch_rule(mode):
    sw = StribeckSwitch(mode=mode, rearm_time=0.01)
    q = plant_vector(Stage(), sw)
    # start, pass the exit velocity, slow down, stand still past the re-arm time, restart
    v = np.concatenate([np.linspace(0, 0.03, 40), np.linspace(0.03, 0.0, 40), np.zeros(30), np.linspace(0, 0.03, 40)])
    got, latched, still = [], False, 0.0
    for vk in v:
        latched, still = K.update_switch(vk, latched, still, q, DT)
        got.append(latched)
    ref = _switch_reference(v, mode == "paper", sw.exit_velocity(Stage().friction), sw.standstill_velocity,
                            sw.rearm_time, DT)
    assert got == ref
    if mode == "paper":
        assert any(ref) and not all(ref) and ref[-1]  # latched, re-armed and latched again


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ("fixed20", "ros2_doubling_1", "ros2"))
def test_open_loop_equals_simulate_open_loop_torch(integrator):
    """simulate_open_loop_torch (the torch twin's stage_step) equals the compiled simulate_open_loop to 1e-12.

    A batch of three force sequences (sticking, breaking away, reversing) on
    Table 1, Stribeck always on (switch None and mode 'always' alike), 1000 samples, under 20 equal
    sub-steps, ros2_doubling (tolerance 1) and the default ros2. Under ros2 each side carries its own step
    controller's state, whose rounding grows sample by sample (test_stage_sample_equals_stage_step): the
    two agree to 1e-12 over the first 20 samples (the stuck row's z parts at sample 21, the moving rows' x
    at their break-away, samples 113 and 242; measured at tolerance 1), and from then on they are two integrations
    that agree to within their accuracy: |dx| <= 1e-6 m, |dv| <= 1e-5 m/s, |dz| <= 1e-3 Fs / sigma0
    (measured 5.8e-8, 1.9e-6, 6.1e-5; each is 8.8e-6 m, 2.4e-4 m/s from Radau: test_plant).
    """
    stage = Stage()
    cfg = INTEGRATORS.get(integrator) or IntegratorConfig("ros2_doubling", 1.0)
    n = 1000
    t = np.arange(n) * DT
    U = np.stack([30.0 * np.sin(2 * np.pi * t), -40.0 * np.sin(3 * np.pi * t), np.full(n, 12.0)])
    sim = P.simulate_open_loop(U, stage, integrator=cfg)
    sim2 = P.simulate_open_loop(U, stage, StribeckSwitch(mode="always"), integrator=cfg)
    for a, b in ((sim.x, sim2.x), (sim.v, sim2.v), (sim.z, sim2.z)):
        np.testing.assert_array_equal(a, b)
    assert sim.stribeck.all()
    with torch.no_grad():
        x, v, z, f = (s.numpy() for s in PT.simulate_open_loop_torch(torch.tensor(U), stage, integrator=cfg))
    m = 20 if cfg.method == "ros2" else n
    np.testing.assert_allclose(x[:, :m], sim.x[:, :m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[:, :m], sim.v[:, :m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(z[:, :m], sim.z[:, :m], rtol=0, atol=1e-12 * stage.friction.Fs / stage.friction.sigma0)
    # F is a sum of terms of up to sigma1 |v| ~ 1e3 N that cancel: the tolerance is relative to them
    q = stage.friction
    terms = q.sigma0 * np.abs(sim.z) + q.sigma1 * (np.abs(sim.v) + q.sigma0 * np.abs(sim.v * sim.z) / q.Fc)
    np.testing.assert_allclose(f[:, :m], sim.friction[:, :m], rtol=0, atol=1e-12 * terms.max())
    if m < n:
        np.testing.assert_allclose(x, sim.x, rtol=0, atol=1e-6)
        np.testing.assert_allclose(v, sim.v, rtol=0, atol=1e-5)
        np.testing.assert_allclose(z, sim.z, rtol=0, atol=1e-3 * stage.friction.Fs / stage.friction.sigma0)
    assert np.abs(sim.v[0]).max() > 0.1 and np.abs(sim.v[2]).max() < 1e-3  # moved / stuck (12 N < Fc)


@pytest.mark.parametrize("c, abs_input", ((1.0, True), (0.7, True), (2.5, False)))
def test_mlp_equals_coefficient_net(c, abs_input):
    """The kernel's net (one of pair_arrays' slots) equals each CoefficientNet's forward."""
    torch.manual_seed(3)
    model = LuGreMBNN(MBNNConfig(hidden=7, hidden_varphi=4, c=c, abs_input=abs_input, residual=False), LuGre(), T,
                      True)
    model.reset_random(3)
    arr = pair_arrays(model, model)
    v, v_prev = V[:80], V[:80] + RNG.uniform(-2e-3, 2e-3, 80)
    with torch.no_grad():
        refs = (model.theta_nn(torch.tensor(v).unsqueeze(-1)),
                model.varphi_nn(torch.stack([torch.tensor(v), torch.tensor(v_prev)], -1)),
                model.phi_nn(torch.tensor(v).unsqueeze(-1)))
    for net, ref in enumerate(refs):
        got = np.array([K._mlp(arr.W1[0], arr.b1[0], arr.w2[0], arr.b2[0], arr.scale[0], arr.c[0], net, a,
                               b if net == 1 else 0.0) for a, b in zip(v, v_prev)])
        np.testing.assert_allclose(got, ref.numpy(), rtol=1e-12, atol=1e-12 * float(ref.abs().max()))


@pytest.mark.parametrize("stribeck", (True, False))
def test_analytic_coefficients_equal_bilinear_coefficients(stribeck):
    """The kernel's residual prior (eqs 17, 16, 14) equals ``friction.bilinear_coefficients``."""
    p = drifted_table1().friction
    model = LuGreMBNN(MBNNConfig(residual=True), LuGre(), T, stribeck)
    model.use_prior(p)
    prior = model.export()["prior"]
    v, v_prev = V, V + RNG.uniform(-2e-3, 2e-3, V.size)
    refs = fr.bilinear_coefficients(torch.tensor(v), torch.tensor(v_prev), T, p, stribeck)
    got = np.array([K.analytic_coefficients(prior, a, b) for a, b in zip(v, v_prev)]).T
    for g, r in zip(got, refs):
        np.testing.assert_allclose(g, r.numpy(), rtol=1e-13, atol=1e-13 * float(r.abs().max()))


def test_correction_weight_equals_mbnn_correction_weight():
    """The kernel's correction weight equals ``mbnn.correction_weight`` and the half cosine's closed form:
    1 up to the span, 0.5 (1 + cos(pi/4)) at 1.25 span, 1/2 at 1.5 span, 0 from 2 span; 1 for span 0."""
    from lugre_torch.learning.mbnn import correction_weight

    span = 0.03
    v = np.concatenate([RNG.uniform(-0.09, 0.09, 200), span * np.array([0.0, 1.0, -1.25, 1.5, -2.0, 3.0])])
    got = np.array([K.correction_weight(span, a) for a in v])
    np.testing.assert_allclose(got, correction_weight(torch.tensor(v), span).numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[-6:], [1.0, 1.0, 0.5 * (1 + np.cos(np.pi / 4)), 0.5, 0.0, 0.0], atol=1e-15)
    assert np.all(got[np.abs(v) <= span] == 1.0) and np.all(got[np.abs(v) >= 2 * span] == 0.0)
    assert all(K.correction_weight(0.0, a) == 1.0 for a in v)


def test_rest_weight_equals_mbnn_rest_weight():
    """The kernel's rest weight equals ``mbnn.rest_weight`` and the half cosine's closed form: 0 up to the rest
    speed, 0.5 (1 - cos(pi/4)) at 1.25 of it, 1/2 at 1.5, 1 from 2; 1 for a rest speed of 0."""
    from lugre_torch.learning.mbnn import rest_weight

    rest = 5e-5
    v = np.concatenate([RNG.uniform(-1.5e-4, 1.5e-4, 200), rest * np.array([0.0, 1.0, -1.25, 1.5, -2.0, 3.0])])
    got = np.array([K.rest_weight(rest, a) for a in v])
    np.testing.assert_allclose(got, rest_weight(torch.tensor(v), rest).numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[-6:], [0.0, 0.0, 0.5 * (1 - np.cos(np.pi / 4)), 0.5, 1.0, 1.0], atol=1e-15)
    assert np.all(got[np.abs(v) <= rest] == 0.0) and np.all(got[np.abs(v) >= 2 * rest] == 1.0)
    assert all(K.rest_weight(0.0, a) == 1.0 for a in v)


def test_mbnn_coefficients_equal_the_models_coefficients(nominal):
    """The kernel's coefficients from the nets' outputs equal ``LuGreMBNN._coefficients`` (to 1e-12): for a residual
    MBNN with a correction span and a rest speed (the draws cross both and their fades) and varphi pushed below -1
    in part of the draws (the clip acts), the same pushed above 1 (its upper clip, with a rest speed), and for a
    plain MBNN (no prior: the nets' outputs, clipped)."""
    residual = residual_model(MBNNConfig(hidden=5, residual=True), nominal, drifted_table1().friction, True, seed=3)
    residual.set_correction_span(0.02)
    residual.set_rest_speed(0.004)
    plain = LuGreMBNN(MBNNConfig(hidden=4, residual=False), nominal.friction, T, False)
    plain.reset_random(2)
    rng = np.random.default_rng(3)
    v = rng.uniform(-0.06, 0.06, 200)
    vp = v + rng.uniform(-2e-3, 2e-3, 200)
    above = copy.deepcopy(residual)
    with torch.no_grad():
        above.varphi_nn.output_layer.bias.add_(1.2)  # with the -0.6 below: +0.6, above 1 where the prior's is > 0.4
    clipped, capped = 0, 0
    for model in (residual, plain, above):
        with torch.no_grad():
            model.varphi_nn.output_layer.bias.add_(-0.6)  # below -1 where the prior's varphi is near 0
            tv, tp = torch.tensor(v, dtype=F64), torch.tensor(vp, dtype=F64)
            nets = (model.theta_nn(tv.unsqueeze(-1)), model.varphi_nn(torch.stack([tv, tp], -1)),
                    model.phi_nn(tv.unsqueeze(-1)))
            want = [x.numpy() for x in model._coefficients(tv, tp)]
        prior = model.export()["prior"]
        got = np.array([K.mbnn_coefficients(prior, *(float(n[i]) for n in nets), v[i], vp[i]) for i in range(v.size)]).T
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * np.abs(w).max())
        clipped += int(np.sum(got[1] == -1.0))
        capped += int(np.sum(got[1] == 1.0)) if model is above else 0
    assert clipped > 10 and np.any(np.abs(v) > 0.04)  # the clip and the span's far side were reached
    assert capped > 10  # and the upper clip
    assert np.sum(np.abs(v) < 0.004) > 5 and np.sum((np.abs(v) > 0.004) & (np.abs(v) < 0.008)) > 5  # and the rest band


def test_mbnn_step_equals_model_step(nominal):
    """The kernel's MBNN step for each slot of pair_arrays equals LuGreMBNN.step of that model (to 1e-12)."""
    torch.manual_seed(0)
    # the start model is a residual MBNN (its prior, the drifted plant's LuGre, is computed in the kernel too)
    start = residual_model(MBNNConfig(hidden=5, c=0.8, residual=True), nominal, drifted_table1().friction,
                            True, seed=5)
    start.set_correction_span(0.025)  # m/s: the draws below reach inside it, the fade and beyond
    start.set_rest_speed(0.005)  # and inside the rest band and its fade
    reverse = LuGreMBNN(MBNNConfig(hidden=10, hidden_varphi=7, hidden_phi=3, c=1.4, v_scale=0.03, residual=False),
                        nominal.friction, T, False)
    reverse.reset_random(4)
    with torch.no_grad():
        reverse.sigma1_gain.fill_(1.1)
    arr = pair_arrays(start, reverse)
    assert isinstance(arr, MBNNArrays)
    assert arr.W1.shape == (2, 3, 10, 4) and arr.b1.shape == (2, 3, 10) and arr.sigma1.shape == (2,)
    assert arr.prior.shape == (2, L.N_PRIOR) and arr.prior[0, L.R_ON] == 1 and not arr.prior[1].any()
    rng = np.random.default_rng(0)
    checked = 0
    for i, model in enumerate((start, reverse)):
        for _ in range(25):
            v = float(rng.uniform(-0.06, 0.06))
            v_prev = v + float(rng.uniform(-2e-3, 2e-3))
            z_prev = float(rng.uniform(-6e-6, 6e-6))
            f_k, z_k = K.mbnn_step(arr.W1[i], arr.b1[i], arr.w2[i], arr.b2[i], arr.scale[i], arr.c[i],
                                          arr.sigma1[i], arr.prior[i], v, v_prev, z_prev)
            with torch.no_grad():
                f_t, z_t = model.step(torch.tensor(v, dtype=F64), torch.tensor(v_prev, dtype=F64),
                                      torch.tensor(z_prev, dtype=F64))
            assert f_k == pytest.approx(float(f_t), rel=1e-12, abs=0.0)
            # z is a sum of two terms that may cancel: tolerance relative to the terms (theta <= T/2)
            assert z_k == pytest.approx(float(z_t), rel=1e-12, abs=1e-12 * (abs(z_prev) + T / 2 * abs(v + v_prev)))
            checked += 1
    assert checked == 50
    # the two models are really different (the right slot is used for each)
    f0, _ = K.mbnn_step(arr.W1[0], arr.b1[0], arr.w2[0], arr.b2[0], arr.scale[0], arr.c[0], arr.sigma1[0],
                               arr.prior[0], 0.02, 0.02, 1e-6)
    f1, _ = K.mbnn_step(arr.W1[1], arr.b1[1], arr.w2[1], arr.b2[1], arr.scale[1], arr.c[1], arr.sigma1[1],
                               arr.prior[1], 0.02, 0.02, 1e-6)
    assert abs(f0 - f1) > 1e-3 * max(abs(f0), abs(f1))


# the extra inputs (model.inputs): every feature, ripple of three harmonics, other constants than the defaults
# the nets read two of them (model.net_inputs; feature columns 0 and 7), a_nn all
EXTRA = MBNNConfig(inputs=["position", "direction", "ripple"], harmonics=3, pitch=0.02, x_scale=0.04, v_eps=2e-3,
                   net_inputs=["position", "direction"])


def _with_extra(model: LuGreMBNN, seed: int, size: float = 0.3) -> LuGreMBNN:
    """Random extra-input columns and a random a_nn (linear path and output), as a trained model has them."""
    g = torch.Generator().manual_seed(seed)
    rand = lambda t: t.copy_(size * torch.randn(t.shape, generator=g, dtype=F64))  # noqa: E731
    with torch.no_grad():
        for net in model._nets():
            if net.extra:
                rand(net.extra_weight)
        for p in (model.a_nn.output_layer.weight, model.a_nn.output_layer.bias, model.a_nn.linear.weight):
            rand(p)
    return model


@pytest.mark.parametrize("inputs", (["direction"], ["ripple"], ["position", "ripple"], None), ids=str)
def test_mbnn_features_equal_input_features(inputs):
    """The kernel's features of (v, x) equal ``mbnn.input_features``; entries past the model's count are zeroed."""
    cfg = EXTRA if inputs is None else MBNNConfig(inputs=inputs)
    model = LuGreMBNN(cfg, LuGre(), T, True)
    spec = model.extra_spec()
    ref = input_features(cfg, torch.tensor(V), torch.tensor(X)).numpy()
    assert ref.shape == (V.size, cfg.n_extra) == (V.size, int(spec[L.X_COUNT]))
    out = np.full(cfg.n_extra + 2, np.nan)
    for k in range(V.size):
        K.mbnn_features(spec, V[k], X[k], out)
        np.testing.assert_allclose(out[:cfg.n_extra], ref[k], rtol=0, atol=1e-15)
        assert not out[cfg.n_extra:].any()
    if "direction" in cfg.inputs:  # tanh(v / v_eps): +-1 well away from rest
        col = ref[:, 0]
        assert np.all(np.abs(col[np.abs(V) > 10 * cfg.v_eps]) > 1 - 1e-8)


def test_mlp_features_equal_coefficient_net_with_extra_inputs():
    """A net that reads the extra features (W1 columns 4, ...) equals CoefficientNet.forward(u, f)."""
    model = _with_extra(LuGreMBNN(replace_cfg(EXTRA, hidden=6, hidden_varphi=4, c=1.3, residual=False), LuGre(), T,
                                  True), seed=5)
    model.reset_random(5)
    arr = pair_arrays(model, model)
    n = 80
    v, v_prev = V[:n], V[:n] + np.random.default_rng(14).uniform(-2e-3, 2e-3, n)
    f = input_features(model.cfg, torch.tensor(v), torch.tensor(X[:n]))
    with torch.no_grad():
        refs = (model.theta_nn(torch.tensor(v).unsqueeze(-1), f),
                model.varphi_nn(torch.stack([torch.tensor(v), torch.tensor(v_prev)], -1), f),
                model.phi_nn(torch.tensor(v).unsqueeze(-1), f))
        without = model.phi_nn(torch.tensor(v).unsqueeze(-1))
    assert float((refs[2] - without).abs().max()) > 1e-2 * float(without.abs().max())  # the features act
    fn = f.numpy()
    for net, ref in enumerate(refs):
        got = np.array([K._mlp_features(arr.W1[0], arr.b1[0], arr.w2[0], arr.b2[0], arr.scale[0], arr.c[0], net, a,
                                        b if net == 1 else 0.0, fk) for a, b, fk in zip(v, v_prev, fn)])
        np.testing.assert_allclose(got, ref.numpy(), rtol=1e-12, atol=1e-12 * float(ref.abs().max()))


def test_additive_force_equals_additive_net():
    """a_nn in the kernel (hidden layer, output, linear path, out_scale, c) equals AdditiveNet.forward."""
    model = _with_extra(LuGreMBNN(replace_cfg(EXTRA, hidden_additive=7, c=0.6), LuGre(), T, True), seed=6)
    arr = pair_arrays(model, model)
    f = input_features(model.cfg, torch.tensor(V), torch.tensor(X))
    with torch.no_grad():
        ref = model.a_nn(f).numpy()
    assert np.abs(ref).max() > 1.0  # N
    got = np.array([K.additive_force(arr.aW1[0], arr.ab1[0], arr.aw2[0], arr.ab2[0], arr.alin[0], arr.ascale[0], fk)
                    for fk in f.numpy()])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_mbnn_step_features_equal_model_step_with_position(nominal):
    """The kernel's MBNN step with extra inputs equals LuGreMBNN.step(v, v_prev, z, x) (to 1e-12); paired
    with a velocity-only model (zero-padded W1 columns), that one's slot still equals its own step."""
    start = _with_extra(residual_model(EXTRA, nominal, drifted_table1().friction, True, seed=7), seed=8)
    start.set_correction_span(0.025)  # m/s: the draws below reach inside it, the fade and beyond
    start.set_rest_speed(0.005)  # and inside the rest band and its fade
    plain = residual_model(MBNNConfig(hidden=6), nominal, drifted_table1().friction, False, seed=9)
    arr = pair_arrays(start, plain)
    assert arr.W1.shape[-1] == 4 + EXTRA.n_extra and arr.extra[1, L.X_COUNT] == 0
    rng = np.random.default_rng(1)
    f = np.zeros(EXTRA.n_extra)
    for _ in range(25):
        v, x = float(rng.uniform(-0.06, 0.06)), float(rng.uniform(-0.1, 0.1))
        v_prev, z_prev = v + float(rng.uniform(-2e-3, 2e-3)), float(rng.uniform(-6e-6, 6e-6))
        tv = lambda a: torch.tensor(a, dtype=F64)  # noqa: E731
        K.mbnn_features(arr.extra[0], v, x, f)
        f_k, z_k = K.mbnn_step_features(arr.W1[0], arr.b1[0], arr.w2[0], arr.b2[0], arr.scale[0], arr.c[0],
                                        arr.sigma1[0], arr.prior[0], arr.aW1[0], arr.ab1[0], arr.aw2[0], arr.ab2[0],
                                        arr.alin[0], arr.ascale[0], f, v, v_prev, z_prev)
        p_k, q_k = K.mbnn_step(arr.W1[1], arr.b1[1], arr.w2[1], arr.b2[1], arr.scale[1], arr.c[1], arr.sigma1[1],
                               arr.prior[1], v, v_prev, z_prev)
        with torch.no_grad():
            f_t, z_t = start.step(tv(v), tv(v_prev), tv(z_prev), tv(x))
            f_0, _ = start.step(tv(v), tv(v_prev), tv(z_prev), tv(x + start.cfg.pitch / 4))
            p_t, q_t = plain.step(tv(v), tv(v_prev), tv(z_prev))
        assert f_k == pytest.approx(float(f_t), rel=1e-12, abs=1e-12)
        assert z_k == pytest.approx(float(z_t), rel=1e-12, abs=1e-12 * (abs(z_prev) + T / 2 * abs(v + v_prev)))
        assert p_k == pytest.approx(float(p_t), rel=1e-12) and q_k == pytest.approx(float(q_t), rel=1e-12, abs=1e-20)
        assert abs(float(f_0 - f_t)) > 1e-3  # N: the position moves the estimate


@pytest.mark.parametrize("extra", (False, True), ids=("velocity_only", "extra_inputs"))
def test_mbnn_rows_equals_model_step_on_every_row(nominal, extra):
    """One sample of one model on a batch of rows (physics.loop.MBNNStep over LuGreMBNN.export) equals
    LuGreMBNN.step on the same (batch,) tensors, with and without extra inputs (to 1e-12)."""
    from lugre_torch.physics.loop import MBNNStep

    if extra:
        model = _with_extra(residual_model(EXTRA, nominal, drifted_table1().friction, True, seed=7), seed=8)
    else:
        model = residual_model(MBNNConfig(hidden=6), nominal, drifted_table1().friction, False, seed=9)
    rng = np.random.default_rng(2)
    v = rng.uniform(-0.06, 0.06, 40)
    v_prev, z_prev, x = v + rng.uniform(-2e-3, 2e-3, 40), rng.uniform(-6e-6, 6e-6, 40), rng.uniform(-0.1, 0.1, 40)
    f_k, z_k = MBNNStep(model.export())(v, v_prev, z_prev, x)
    with torch.no_grad():
        f_t, z_t = model.step(*(torch.as_tensor(a, dtype=F64) for a in (v, v_prev, z_prev)),
                              torch.as_tensor(x, dtype=F64) if extra else None)
    np.testing.assert_allclose(f_k, f_t.numpy(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(z_k, z_t.numpy(), rtol=1e-12, atol=1e-12 * float(np.max(np.abs(z_prev))))
    assert np.ptp(f_k) > 1.0  # N: rows differ (each row its own sample)


@pytest.mark.parametrize("extra", (False, True), ids=("velocity_only", "extra_inputs"))
def test_mbnn_model_step_equals_model_step(nominal, extra):
    """The one-model sample the closed loop and mbnn_rows share equals LuGreMBNN.step (to 1e-12): its branch
    on the extra inputs picks the features' step for a model with model.inputs and the velocity-only step
    otherwise."""
    from lugre_torch.physics.loop import MBNNStep

    if extra:
        model = _with_extra(residual_model(EXTRA, nominal, drifted_table1().friction, True, seed=7), seed=8)
    else:
        model = residual_model(MBNNConfig(hidden=6), nominal, drifted_table1().friction, False, seed=9)
    args = MBNNStep(model.export()).args
    fx = np.zeros(args[0].shape[2] - 4)
    v, v_prev, z_prev, x = 0.031, 0.0295, 3.1e-6, 0.0123
    f_k, z_k = K.mbnn_model_step(*args, fx, v, v_prev, z_prev, x)
    with torch.no_grad():
        f_t, z_t = model.step(*(torch.tensor(a, dtype=F64) for a in (v, v_prev, z_prev)),
                              torch.tensor(x, dtype=F64) if extra else None)
    assert f_k == pytest.approx(float(f_t), rel=1e-12, abs=1e-12)
    assert z_k == pytest.approx(float(z_t), rel=1e-12, abs=1e-12 * abs(z_prev))
    assert bool(np.any(fx != 0)) == extra  # the features were written only for the model that reads them


@pytest.mark.parametrize("lead", (0.0, 0.5, 2.0))
def test_lead_velocity_equals_mbnn_lead_velocity(lead):
    v = torch.tensor(V)
    ref = lead_velocity(v, lead).numpy()
    prev = previous(v).numpy()
    got = np.array([K.lead_velocity(a, b, lead) for a, b in zip(V, prev)])
    np.testing.assert_allclose(got, ref, rtol=1e-15, atol=1e-18)


def test_observer_step_equals_the_torch_z_update_and_friction():
    """The LuGre observer's sample: exact z-update with v held (``friction.z_update_exact``), then F."""
    stage = PlantConfig.preset("realistic").true  # the oracle knows the effects: levels at (x, t) and the ripple
    sw = StribeckSwitch(mode="always")
    q = np.zeros(L.N_COMP)
    q[:L.N_PLANT] = plant_vector(stage, sw)
    v, z = V[:120], RNG.uniform(-1.0, 1.0, 120) * stage.friction.Fs / stage.friction.sigma0
    x, t = torch.tensor(X[:120]), torch.tensor(TT[:120])
    with torch.no_grad():
        local = P.local_friction(stage, x, torch.tensor(v), t)
        z_ref = fr.z_update_exact(torch.tensor(z), torch.tensor(v), DT, local, True)
        f_ref = (fr.friction_force(torch.tensor(v), z_ref, local, True) + P.ripple_force(x, stage.effects)).numpy()
    for k in range(v.size):
        f, zk, latched, still = K.observer_step(q, v[k], z[k], False, 0.0, DT, X[k], TT[k])
        assert not latched
        assert zk == pytest.approx(float(z_ref[k]), rel=1e-12, abs=1e-14 * stage.friction.Fs / stage.friction.sigma0)
        assert f == pytest.approx(f_ref[k], rel=1e-10, abs=1e-10 * stage.friction.Fs)


@pytest.mark.parametrize("lead, inputs", ((0.0, None), (1.5, None), (0.5, (["ripple", "position"], ["direction"]))),
                         ids=("lead0", "lead1.5", "extra_inputs"))
def test_closed_loop_equals_the_torch_sensing_and_model(lead, inputs, loop, nominal):
    """The compiled loop against its torch twins, on the two things it computes beyond the plant:

    - sensing: its v_meas is ``alpha_beta_filter(quantize(x))`` of its own recorded x (BLU 0.0791 um),
      on a friction-loaded Table 1 loop, 40 sin(pi t) mm/s for 1 s; with estimator 'true' and velocity
      noise, v_meas = v + N(0, sigma^2) (sample std within 5 %: 2000 samples, ~3 standard errors);
    - compensation: the MBNN estimate at each sample equals the torch model run afterwards on the v_meas
      it recorded, both models with model.input_lead = ``lead``, which the torch side applies as
      v_meas(k) + lead (v_meas(k) - v_meas(k-1)) written out here (the kernel's own past samples checked);
      with extra inputs (``inputs``: the start and the reversal model's model.inputs, of different feature
      counts; the reversal model's in a_nn alone, model.net_inputs=[]) the torch model also gets
      the x_meas the loop recorded, which is the quantized encoder reading of its own x.
    """
    DT = T

    table1 = Loop(plant=Stage(), nominal=Stage(), sensors=S.Sensors()).validate()
    t = C.time_grid(1.0, DT)
    cmd = C.make_command("sin_pi", t)
    res = run_closed_loop(table1, cmd.v, cmd.a)
    alpha, beta = S.alpha_beta_gains(table1.sensors.filter_bandwidth_hz, DT)
    xq = S.quantize(torch.tensor(res.x[0]), table1.sensors.blu)
    _, vh = S.alpha_beta_filter(xq, DT, alpha, beta)
    np.testing.assert_allclose(res.v_meas[0], vh.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.x_meas[0], xq.numpy())  # the encoder reading the loop recorded
    # quantization really acts: the measured velocity is not the true one
    assert np.abs(res.v_meas[0] - res.v[0]).max() > 1e-5

    sigma = 2e-4
    noisy = Loop(plant=Stage(), nominal=Stage(),
                 sensors=S.Sensors(estimator="true", quantization=False, velocity_noise_std=sigma, seed=3)).validate()
    res = run_closed_loop(noisy, cmd.v[:2000], cmd.a[:2000])
    d = res.v_meas[0] - res.v[0]
    assert abs(d.mean()) < 4 * sigma / math.sqrt(len(d))
    assert d.std() == pytest.approx(sigma, rel=0.05)

    extra = inputs or ([], [])
    start = residual_model(MBNNConfig(hidden=5, residual=True, input_lead=lead, inputs=extra[0], harmonics=3,
                                      net_inputs=["ripple", "position"]), nominal, drifted_table1().friction, True, seed=2)
    reverse = residual_model(MBNNConfig(hidden=6, residual=True, input_lead=lead, inputs=extra[1], net_inputs=[]),
                              nominal, drifted_table1().friction, False, seed=3)  # its nets without the features
    if inputs:
        start, reverse = _with_extra(start, 4, 0.05), _with_extra(reverse, 5, 0.05)
    arr = pair_arrays(start, reverse)
    assert arr.lead.tolist() == [lead, lead]
    t = np.arange(1200) * T
    v_ref = 0.035 * np.sin(2 * math.pi * 2.0 * t)  # breaks away, slides, reverses
    a_ref = 0.035 * 2 * math.pi * 2.0 * np.cos(2 * math.pi * 2.0 * t)
    x_ref = 0.035 / (2 * math.pi * 2.0) * (1 - np.cos(2 * math.pi * 2.0 * t))
    # the nets' small random corrections need not make a stable loop (the reversal network alone from rest runs
    # away): this compares arithmetic, so no divergence stop (and equal sub-steps: a diverging loop would need an ever
    # finer error-controlled integration); the estimates clipped at 3 Fs (the compensator's estimate_limit, the
    # blend's default) keep the runaway finite; the clip acts on the output only, so each unclipped sample still
    # checks the whole recurrence up to it
    lim = 3.0 * drifted_table1().friction.Fs
    comps = [Compensator("mbnn_start", estimate_limit=lim), Compensator("mbnn_reverse", estimate_limit=lim)]
    arith = dataclasses.replace(loop, divergence_factor=1e300, integrator=IntegratorConfig.fixed(20))
    res = run_closed_loop(arith, np.stack([v_ref] * 2), np.stack([a_ref] * 2), np.stack([x_ref] * 2),
                                  comps, arr)
    for row, model in enumerate((start, reverse)):
        vm, xm = res.v_meas[row], torch.from_numpy(res.x_meas[row])
        assert np.abs(vm).max() > 0.02
        v_in = vm + lead * (vm - np.concatenate([vm[:1], vm[:-1]]))
        with torch.no_grad():
            vt = torch.from_numpy(v_in)
            f, _ = model._friction_of(model._prepare(vt, previous(vt), model.extra_features(vt, xm)))
            f_lead, _ = model(torch.from_numpy(vm), x_meas=xm)  # forward applies the same lead itself
            if inputs:  # the extra inputs change the estimate (by more than rounding)
                plain, _ = model._friction_of(model._prepare(vt, previous(vt), torch.zeros(len(vm), model.cfg.n_extra, dtype=F64)))
                assert np.abs(plain.numpy() - f.numpy()).max() > 0.1  # N
        f_clip = np.clip(f.numpy(), -lim, lim)
        np.testing.assert_allclose(res.compensation[row], f_clip, rtol=0, atol=1e-9 * np.abs(f_clip).max())
        np.testing.assert_allclose(f_lead.numpy(), f.numpy(), rtol=0, atol=1e-12 * np.abs(f.numpy()).max())
    if lead:  # the lead changes the estimate (by more than rounding)
        with torch.no_grad():
            f0, _ = reverse._friction_of(reverse._prepare(torch.from_numpy(res.v_meas[1]), previous(torch.from_numpy(res.v_meas[1]))))
        assert np.abs(res.compensation[1] - f0.numpy()).max() > 1e-3 * np.abs(f0.numpy()).max()


@pytest.mark.parametrize("delta", (1.0, 2.0, 0.5, 1.7))
def test_stribeck_power_equals_numpy_power(delta):
    """r^delta of eq 6's exponent: exact for the paper's 1 and Canudas de Wit's 2, pow otherwise."""
    r = np.concatenate([[0.0], np.geomspace(1e-6, 50.0, 200)])
    got = np.array([K.stribeck_power(x, delta) for x in r])
    np.testing.assert_allclose(got, r ** delta, rtol=1e-15, atol=0)


def test_state_blend_step_equals_the_blend_rule():
    """The state blend, one sample at a time, against its rule written out here: off until |v| >= v_exit (t_on = t
    there), then r = min(1, (t - t_on) / blend_time); re-armed (off) after |v| < v_still for rearm seconds."""
    dt, v_exit, v_still, rearm, ramp = 5e-4, 0.01, 1e-4, 0.05, 0.02
    v = np.concatenate([np.linspace(0, 0.02, 60), np.full(100, 0.02), np.linspace(0.02, 0, 40), np.zeros(150),
                        -np.linspace(0, 0.03, 40), np.full(80, -0.03), np.full(30, 5e-5), np.full(30, 0.02)])
    on, t_on, still, got = False, 0.0, 0.0, []
    ref, r_on, r_t0, r_still = [], False, 0.0, 0.0
    for k, vk in enumerate(v):
        t = k * dt
        on, t_on, still, r = K.state_blend_step(on, t_on, still, abs(vk), t, dt, v_exit, v_still, rearm, ramp)
        got.append((on, t_on, still, r))
        if not r_on:
            if abs(vk) >= v_exit:
                r_on, r_t0, r_still = True, t, 0.0
        else:
            r_still = r_still + dt if abs(vk) < v_still else 0.0
            if r_still >= rearm:
                r_on, r_still = False, 0.0
        ref.append((r_on, r_t0, r_still, min(1.0, (t - r_t0) / ramp) if r_on else 0.0))
    assert got == ref
    rs = np.array([g[3] for g in got])
    assert (rs == 1.0).any() and (rs[300:360] == 0).all() and 0 < rs[-1]  # ramped, re-armed, ramped again


@pytest.mark.parametrize("inputs", ([], ["direction", "position"]), ids=("velocity_only", "position_inputs"))
def test_record_loop_mbnn_equals_the_torch_record_loop(inputs):
    """The validation scores' compiled record loop (``physics.record_loop.run_record_loop_mbnn``) re-runs windows
    of an EMPS-like axis (95 kg, the EMPS cascade's gains, a 0.254 m stroke) as ``run_record_loop`` with the torch
    module's step does, with an input lead of 0.5, a disturbance and the bristle state warmed up over 50 samples:
    q, v, the applied force and the friction at every sample, to 1e-10 of each signal's scale."""
    from lugre_torch.learning.closed_loop import LoopWindows, simulate_windows
    from lugre_torch.physics.record_loop import RecordPlant

    dt, n, warm = 1e-3, 400, 50
    k0 = np.array([500, 1700, 2900])
    k = k0[:, None] + np.arange(-warm - 2, n)[None, :]
    qg = 0.127 * (1 - np.cos(2 * np.pi * k * dt / 3.12))
    vg = 0.127 * 2 * np.pi / 3.12 * np.sin(2 * np.pi * k * dt / 3.12)
    f = lambda x: torch.as_tensor(np.ascontiguousarray(x), dtype=F64)  # noqa: E731
    zeros = f(np.zeros((3, n)))
    w = LoopWindows(f(qg[:, warm + 2:]), f(qg[:, warm:warm + 3]), f(vg[:, warm + 2]), zeros, zeros, zeros,
                    f(2.0 * np.sin(2 * np.pi * 7.0 * np.arange(n) * dt)[None].repeat(3, 0)),
                    f(vg[:, 2:warm + 2]), f(qg[:, 2:warm + 2]), k0)
    lugre = LuGre(Fs=20.0, Fc=20.0, vs=1e-3, sigma0=2e6, sigma1=2.8e4)
    torch.manual_seed(1)
    model = LuGreMBNN(MBNNConfig(hidden=4, input_lead=0.5, inputs=inputs, x_scale=0.25), lugre, dt, False)
    model.use_prior(lugre)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.001 * torch.randn_like(p))
    plant = RecordPlant(95.0, 203.0, -3.0, 160.18, 243.45, 35.15, 10.0, dt)
    with torch.no_grad():
        ref = simulate_windows(model, plant, w)
    got = simulate_windows(model, plant, w, compiled=True)
    for name, scale in (("q", 0.25), ("v", 0.1), ("force", 350.0), ("friction", 20.0)):
        a, b = getattr(got, name), getattr(ref, name)
        assert a.shape == b.shape == (3, n) and bool(torch.isfinite(b).all())
        assert torch.allclose(a, b, rtol=0, atol=1e-10 * scale), (name, float((a - b).abs().max()))
    assert float(ref.friction.abs().max()) > 10.0  # N: the friction acts (the axis slides)


def test_every_kernel_has_its_parity_test():
    """Each compiled function of _kernels has exactly one test named test_<kernel>_equal(s)_... in this file."""
    import inspect
    import sys

    from numba.core.registry import CPUDispatcher

    kernels = {name.lstrip("_") for name, obj in vars(K).items() if isinstance(obj, CPUDispatcher)}
    tests = [name for name, obj in inspect.getmembers(sys.modules[__name__], inspect.isfunction)
             if name.startswith("test_") and name != "test_every_kernel_has_its_parity_test"]
    for kernel in kernels:
        mine = [t for t in tests if t.startswith(f"test_{kernel}_equal")]
        assert len(mine) == 1, (kernel, mine)
    assert len(tests) == len(kernels), sorted(set(tests) - {f"test_{k}" for k in kernels})
