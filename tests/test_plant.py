"""The stage (lugre_torch.physics.plant, lugre_torch.physics._kernels) against scipy Radau and closed forms.

Table 1 stage: ``Stage()``. CdW 1995 behaviours: the unit mass with the
friction of Canudas de Wit et al. (1995), see conftest.CDW. Physics in
float64 throughout.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from lugre_torch.physics import _kernels as K
from lugre_torch.physics import commands as C
from lugre_torch.physics import plant
from lugre_torch.errors import ConfigError
from lugre_torch.physics.integrate import METHODS, IntegratorConfig
from lugre_torch.physics.loop import Compensator, Loop, run_closed_loop
from lugre_torch.physics.params import LuGre, Stage, StribeckSwitch, drifted_table1
from lugre_torch.physics.sensors import Sensors

from conftest import lugre_force_ref, radau_held_force
from references import plant_torch as PT
from references.closed_loop import run_closed_loop_external

DT = 5e-4  # the paper's sample time


@pytest.fixture(scope="module")
def sine_radau():
    """u = 30 sin(2 pi t) N held per 0.5 ms sample for 1.2 s on the Table 1 stage, and Radau's states at the
    sample instants (conftest.radau_held_force, rtol 1e-10): (t, u, states (N, 3)); shared by the tests below."""
    n = 2400
    t = np.arange(n) * DT
    u = 30.0 * np.sin(2 * np.pi * t)
    return t, u, radau_held_force(Stage(), u, DT, atol=[1e-13, 1e-12, 1e-16])


def _first_peak(f: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Time and value of the first local maximum of a sampled signal, refined by a parabola."""
    k = int(np.argmax((f[1:-1] > f[:-2]) & (f[1:-1] >= f[2:]))) + 1
    assert 0 < k < len(f) - 1
    fm, f0, fp = f[k - 1], f[k], f[k + 1]
    den = fm - 2 * f0 + fp
    s = 0.5 * (fm - fp) / den if den != 0 else 0.0
    return t[k] + s * (t[1] - t[0]), f0 - 0.25 * (fm - fp) * s


# ---------------------------------------------------------------------------
# 1. The Table 1 stage against a stiff reference solver
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ("fixed20", "default"))
def test_table1_stage_matches_radau_through_start_and_reversals(sine_radau, integrator):
    """simulate_open_loop (ROS2: 20 equal sub-steps, or the default ros2 error control) vs Radau (rtol 1e-10)
    under the same held force.

    u = 30 sin(2 pi t) N held per sample of 0.5 ms for 1.2 s on the Table 1
    stage: the stage sticks (pre-sliding, |v| < 1 mm/s) while |u| < ~Fs,
    breaks away, and reverses twice. Each sample interval is a separate
    Radau solve of eqs 1-4 (conftest.stage_ode) from the previous state.
    The velocity RMS error must be at most 0.1 % of the peak velocity over
    the whole record and within each region (start, each reversal).
    Measured (20 sub-steps): 0.024 % overall (max 0.13 %), 0.028 % over the start, 0.010 %
    around each reversal; position 0.02 % of its peak; friction RMS 0.10 N
    (bound 1 % of Fc = 0.13 N; the error sits in the sharp break-away). The ros2 method (one step at most
    per sample, the bristles' slope in W), measured at tolerance 1: 0.0012 % overall (max 0.0063 %).
    """
    stage = Stage()
    t, u, y_ref = sine_radau
    cfg = IntegratorConfig.fixed(20) if integrator == "fixed20" else IntegratorConfig()
    sim = plant.simulate_open_loop(u, stage, integrator=cfg)
    v, v_ref = sim.v[0], y_ref[:, 1]
    peak = np.abs(v_ref).max()
    err = v - v_ref

    # the record really holds stick, break-away and reversals
    assert np.abs(v_ref[t < 0.1]).max() < 1e-3 < 0.03 < np.abs(v_ref[(t > 0.15) & (t < 0.45)]).min()
    moving = t > 0.01  # v(t_1) = 0 exactly (u(0) = 0): count sign changes after the start only
    crossings = np.nonzero(moving[1:] & (np.diff(np.sign(v_ref)) != 0))[0]
    assert len(crossings) == 2

    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    assert rms(err) <= 1e-3 * peak, rms(err) / peak
    regions = [t < 0.3] + [np.abs(t - t[c + 1]) < 0.05 for c in crossings]
    for m in regions:
        assert rms(err[m]) <= 1e-3 * peak, rms(err[m]) / peak
    # position and friction force follow too
    assert np.abs(sim.x[0] - y_ref[:, 0]).max() <= 1e-3 * np.abs(y_ref[:, 0]).max()
    F_ref = lugre_force_ref(v_ref, y_ref[:, 2], stage.friction)
    assert rms(sim.friction[0] - F_ref) <= 1e-2 * stage.friction.Fc


def test_ros2_error_at_the_samples_shrinks_with_the_tolerance(sine_radau):
    """The ``ros2`` method (embedded error estimate, PI step control carried from sample to sample) against Radau
    on the sine force of ``sine_radau`` (a break-away at ~0.12 s, two velocity reversals): the largest error at the
    sample instants in x, v, z and the friction force, at tolerance 1 and 0.01 (the default is 0.1).

    The controlled estimate is the first-order solution's local error, O(h^2), while the kept second-order solution's
    is O(h^3): h ~ tol^(1/2), steps ~ tol^(-1/2), so the global error goes ~ tol. Required: every error at 0.01 at
    least 5x smaller than at 1 (measured 78-98x), and |v - v_Radau| at 0.01 within a tenth of the velocity one
    encoder count per sample stands for, BLU / dt / 10 = 1.6e-5 m/s (measured 1.1e-7; at tolerance 1: 8.8e-6),
    so that the integration does not move what the loop measures; friction within 1 % of Fc (measured 0.0005 N).
    """
    stage = Stage()
    t, u, y_ref = sine_radau
    v_ref = y_ref[:, 1]
    moving = t > 0.01
    assert np.abs(v_ref[t < 0.1]).max() < 1e-3 < 0.03 < np.abs(v_ref[(t > 0.15) & (t < 0.45)]).max()
    assert np.count_nonzero(moving[1:] & (np.diff(np.sign(v_ref)) != 0)) == 2
    F_ref = lugre_force_ref(v_ref, y_ref[:, 2], stage.friction)
    errors = {}
    for tol in (1.0, 0.01):
        sim = plant.simulate_open_loop(u, stage, integrator=IntegratorConfig("ros2", tol))
        errors[tol] = np.array([np.abs(sim.x[0] - y_ref[:, 0]).max(), np.abs(sim.v[0] - v_ref).max(),
                                np.abs(sim.z[0] - y_ref[:, 2]).max(), np.abs(sim.friction[0] - F_ref).max()])
    assert np.all(errors[0.01] * 5 <= errors[1.0]), errors
    blu = Sensors().blu
    assert errors[0.01][1] <= blu / DT / 10, errors[0.01]
    assert errors[0.01][3] <= 1e-2 * stage.friction.Fc, errors[0.01]


# ---------------------------------------------------------------------------
# 2. Stability at any step size
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("dt", list(np.logspace(-4, -1, 7)))
def test_stage_bounded_at_any_step_size(dt):
    """One ROS2 step per sample (substeps = 1), dt from 0.1 ms to 0.1 s, Table 1 (sigma0 = 2.61e6).

    Over 20 s of four forces (30 N sine, 100 N sine, +-200 N steps, 15 N
    square wave below Fc) the state stays finite, the velocity within the
    physical bound (max|u| + Fs)/B, the bristle force sigma0 |z| within
    20 Fs (at dt = 0.1 s the first step after a 200 N jump reaches ~9 Fs:
    bounded, not accurate), and nothing grows: the second half's max |z| is
    at most the first half's. Explicit Euler at dt = 0.5 ms blows up
    (test_explicit_euler_diverges_where_ros2_does_not). The torch
    stage_step agrees with the kernel at this dt too.
    """
    stage = Stage()
    p = stage.friction
    n = int(round(20.0 / dt))
    t = np.arange(n) * dt
    U = np.stack([30 * np.sin(2 * np.pi * t), 100 * np.sin(2 * np.pi * 0.7 * t), np.where(t < 10, 200.0, -200.0),
                  15 * np.sign(np.sin(2 * np.pi * t))])
    sim = plant.simulate_open_loop(U, stage, dt=dt, integrator=IntegratorConfig.fixed(1))
    assert np.isfinite(sim.x).all() and np.isfinite(sim.v).all() and np.isfinite(sim.z).all()
    v_bound = (np.abs(U).max(axis=1) + p.Fs) / stage.B
    assert np.all(np.abs(sim.v).max(axis=1) <= v_bound)
    assert np.all(p.sigma0 * np.abs(sim.z).max(axis=1) <= 20 * p.Fs)
    half = n // 2
    assert np.all(np.abs(sim.z[:, half:]).max(axis=1) <= np.abs(sim.z[:, :half]).max(axis=1) * (1 + 1e-6))
    assert np.abs(sim.v[2]).max() > 1.0  # the 200 N steps really drive it hard

    m = 200  # torch twin, a short stretch
    with torch.no_grad():
        x = v = z = torch.zeros(4, dtype=torch.float64)
        Ut = torch.tensor(U[:, :m])
        for k in range(m):
            np.testing.assert_allclose(v.numpy(), sim.v[:, k], rtol=1e-11, atol=1e-14)
            x, v, z, _ = PT.stage_step(x, v, z, Ut[:, k], stage, dt, IntegratorConfig.fixed(1))


def test_explicit_euler_diverges_where_ros2_does_not():
    """The contrast of DESIGN.md's fact 1: explicit Euler on eqs 1-4 at dt = 0.5 ms blows up.

    Same Table 1 stage and u = 30 sin(2 pi t) N as the Radau test: explicit
    Euler (the torch twin's stage_rhs, one step per sample) exceeds 1e3 m/s within
    0.2 s (at 0.157 s, breaking away: sigma0 |v|/g dt >> 2), while ROS2 with
    a single sub-step at the same dt stays finite and peaks between 0.10 and
    0.15 m/s (Radau: 0.1406 m/s).
    """
    stage = Stage()
    n = int(0.6 / DT)
    u = 30 * np.sin(2 * np.pi * np.arange(n) * DT)
    y = np.zeros(3)
    k_blow = None
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            y = y + DT * np.array(PT.stage_rhs(y[1], y[2], u[k], stage))
            if not np.isfinite(y).all() or abs(y[1]) > 1e3:
                k_blow = k
                break
    assert k_blow is not None and k_blow * DT < 0.2
    sim = plant.simulate_open_loop(u, stage, dt=DT, integrator=IntegratorConfig.fixed(1))
    assert np.isfinite(sim.v).all() and 0.1 < np.abs(sim.v).max() < 0.15


# ---------------------------------------------------------------------------
# 3b. Pre-sliding displacement (CdW 1995)
# ---------------------------------------------------------------------------
def test_presliding_spring_like_displacement(ref):
    """A force below break-away moves the unit mass like a stiff spring, x ~ F/sigma0 (a few um).

    u ramps 0 -> 0.5 N (< Fc = 1 N) in 1 s, holds 1 s, ramps back to 0 in 1 s,
    holds 1 s. Plant: dt = 1 ms, 20 sub-steps, force held at each sample's
    midpoint value; reference: Radau of the continuous ramp. They agree to
    0.1 % of the peak displacement. Quasi-statically (v tiny, g = Fs, z' =
    v (1 - sigma0 z/g) on loading) x = -(Fs/sigma0) ln(1 - F/Fs) = 6.08 um at
    0.5 N (F/sigma0 = 5 um); unloading to zero recovers
    (Fs/sigma0) ln(1 + F/Fs) = 4.32 um, leaving LuGre's known residual drift
    of 1.77 um: the motion is spring-like but not perfectly elastic.
    Measured: plant vs Radau 0.015 % of x_max; 6.088 um loaded, 1.773 um left.
    """
    stage = ref.cdw_stage()
    p = stage.friction
    F0 = 0.5

    def force(t):
        return F0 * np.clip(np.minimum(t, 3.0 - t), 0.0, 1.0)

    dt, n = 1e-3, 4000
    t = np.arange(n) * dt
    sim = plant.simulate_open_loop(force(t + dt / 2), stage, dt=dt, integrator=IntegratorConfig.fixed(20))
    sol = solve_ivp(ref.stage_ode(stage, lambda tt, x: float(force(tt))), (0.0, t[-1]), np.zeros(3),
                    atol=[1e-14, 1e-13, 1e-15], t_eval=t, max_step=0.01, **ref.RADAU)
    assert sol.success
    x, x_ref = sim.x[0], sol.y[0]
    x_max = x_ref.max()
    assert np.abs(x - x_ref).max() <= 1e-3 * x_max

    loaded = int(round(1.9 / dt))
    x_qs = -(p.Fs / p.sigma0) * math.log(1.0 - F0 / p.Fs)
    assert x[loaded] == pytest.approx(x_qs, rel=0.01)
    assert p.sigma0 * sim.z[0, loaded] == pytest.approx(F0, rel=1e-3)  # the bristles carry the load
    assert F0 / p.sigma0 < x[loaded] < 1.5 * F0 / p.sigma0
    assert np.abs(sim.v[0]).max() < 1e-4  # it never slides
    residual = x_qs - (p.Fs / p.sigma0) * math.log(1.0 + F0 / p.Fs)
    assert x[-1] == pytest.approx(residual, rel=0.02)
    assert x[-1] < 0.35 * x[loaded]


# ---------------------------------------------------------------------------
# 3d. Varying break-away force (CdW 1995)
# ---------------------------------------------------------------------------
def test_break_away_force_falls_with_force_rate(ref):
    """Break-away force vs the rate r of a force ramp u = r t on the CdW unit mass.

    Break-away is the first peak of the friction force F(t) (the end of
    pre-sliding: F then falls along the Stribeck curve); the break-away
    force is the applied force r t at that instant (parabola-refined). The
    plant (dt = 0.2 ms, 10 sub-steps, force held at sample midpoints) must
    match Radau of the continuous ramp to 0.02 % in break-away force and peak
    friction, for r = 0.1 ... 10 N/s. Radau shows the published trend of
    CdW 1995 ("varying break-away force"): the break-away force *falls* as
    the force rate rises, from ~Fs = 1.5 N at slow ramps (1.49 N at 0.1 N/s)
    to ~1.28 N at 10 N/s; both solutions must be strictly decreasing.
    Measured (Radau): 1.4879, 1.4748, 1.4445, 1.3885, 1.2774 N at
    r = 0.1, 0.3, 1, 3, 10 N/s; the plant is within 2e-5 relative.
    """
    stage = ref.cdw_stage()
    p = stage.friction
    dt = 2e-4
    rates = [0.1, 0.3, 1.0, 3.0, 10.0]
    ub, ub_ref, fpk, fpk_ref = [], [], [], []
    for r in rates:
        n = int(round(2.0 / r / dt))
        t = np.arange(n) * dt
        sim = plant.simulate_open_loop(r * (t + dt / 2), stage, dt=dt, integrator=IntegratorConfig.fixed(10))
        sol = solve_ivp(ref.stage_ode(stage, lambda tt, x, r=r: r * tt), (0.0, t[-1]), np.zeros(3),
                        atol=[1e-14, 1e-12, 1e-15], dense_output=True, **ref.RADAU)
        assert sol.success
        y = sol.sol(t)
        tb, fb = _first_peak(sim.friction[0], t)
        tb_ref, fb_ref = _first_peak(ref.lugre_force_ref(y[1], y[2], p), t)
        ub.append(r * tb), ub_ref.append(r * tb_ref), fpk.append(fb), fpk_ref.append(fb_ref)
    ub, ub_ref = np.array(ub), np.array(ub_ref)
    np.testing.assert_allclose(ub, ub_ref, rtol=2e-4)
    np.testing.assert_allclose(fpk, fpk_ref, rtol=2e-4)
    assert np.all(np.diff(ub_ref) < 0) and np.all(np.diff(ub) < 0), (ub_ref, ub)
    assert ub_ref[0] == pytest.approx(p.Fs, abs=0.02) and ub_ref[-1] < 1.35
    assert np.all(np.array(fpk_ref) < p.Fs)


# ---------------------------------------------------------------------------
# 3e. Stick-slip (CdW 1995)
# ---------------------------------------------------------------------------
def test_stick_slip_limit_cycle(ref):
    """Unit mass pulled by a spring k = 2 N/m whose end moves at 0.1 m/s: u = k (0.1 t - x).

    Plant: one compiled ROS2 sample (``_kernels.stage_sample``, 20 equal sub-steps)
    per 1 ms, the spring force recomputed each sample from the sampled x and
    held. Reference: Radau with the spring inside the ODE. The motion is a
    stick-slip limit cycle: slips (v > 0.05 m/s) recur with a period of
    ~6.4 s, between them the mass sticks (|v| < 1 mm/s), the friction peaks
    near Fs. Period, peak friction and peak slip velocity agree within 1 %
    (measured: period 6.365 s vs Radau 6.3625 s, peak friction 1.47662 vs
    1.47657 N, peak slip velocity 0.3700 vs 0.3698 m/s).
    """
    stage = ref.cdw_stage()
    p = stage.friction
    k_s, v_d = 2.0, 0.1
    dt, t_end = 1e-3, 21.5
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    sol = solve_ivp(ref.stage_ode(stage, lambda tt, x: k_s * (v_d * tt - x)), (0.0, t_end), np.zeros(3),
                    atol=[1e-13, 1e-12, 1e-15], t_eval=t, **ref.RADAU)
    assert sol.success
    xr, vr, zr = sol.y
    pv = plant.plant_vector(stage, StribeckSwitch(mode="always"))
    X, V, Z = (np.zeros_like(t) for _ in range(3))
    ig = IntegratorConfig.fixed(20).vector()
    x = v = z = 0.0
    for i in range(len(t)):
        X[i], V[i], Z[i] = x, v, z
        x, v, z, _h, _errp, steps = K.stage_sample(x, v, z, k_s * (v_d * t[i] - x), pv, True, dt, ig, t[i], 0.0, 1.0)
        assert steps == 20
    F, Fr = ref.lugre_force_ref(V, Z, p), ref.lugre_force_ref(vr, zr, p)

    def slip_onsets(vel):
        return t[1:][(vel[1:] >= 0.05) & (vel[:-1] < 0.05)]

    on, on_ref = slip_onsets(V), slip_onsets(vr)
    assert len(on) == len(on_ref) == 3
    period, period_ref = np.diff(on).mean(), np.diff(on_ref).mean()
    assert 5.0 < period_ref < 8.0
    assert period == pytest.approx(period_ref, rel=0.01)
    late = t > on_ref[0]
    assert F[late].max() == pytest.approx(Fr[late].max(), rel=0.01)
    assert V.max() == pytest.approx(vr.max(), rel=0.01)
    assert 1.3 < Fr[late].max() < p.Fs
    # sticking between slips: the velocity falls back to ~0 every cycle
    between = (t > on_ref[0] + 0.5 * period_ref) & (t < on_ref[1])
    assert np.abs(V[between]).min() < 1e-3 and np.abs(vr[between]).min() < 1e-3


# ---------------------------------------------------------------------------
# 6. gradcheck through one plant sample
# ---------------------------------------------------------------------------
def test_gradcheck_stage_step():
    """gradcheck of the torch twin stage_step (tests/references) (Table 1, dt = 0.5 ms, 4 sub-steps) w.r.t. x, v, z, u.

    At v = 20 and -15 mm/s with 20 / -18 N the velocity keeps its sign over
    the sample (no |v| kink). z is passed in um and rescaled.
    """
    stage = Stage()
    f64 = dict(dtype=torch.float64, requires_grad=True)
    x = torch.tensor([1e-3, -2e-3], **f64)
    v = torch.tensor([0.02, -0.015], **f64)
    zs = torch.tensor([4.0, -3.5], **f64)
    u = torch.tensor([20.0, -18.0], **f64)

    def fn(x, v, zs, u):
        x1, v1, z1, _ = PT.stage_step(x, v, 1e-6 * zs, u, stage, DT, IntegratorConfig.fixed(4))
        assert torch.all(torch.sign(v1) == torch.sign(v))
        return torch.cat([x1 * 1e3, v1 * 1e2, z1 * 1e6])

    assert torch.autograd.gradcheck(fn, (x, v, zs, u), eps=1e-7, atol=1e-6, rtol=1e-5)


# ---------------------------------------------------------------------------
# 9. bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [("J", 0.0), ("J", -5.37), ("B", 0.0), ("B", -1.0),
                                         ("J", float("nan")), ("B", float("inf"))])
def test_stage_validate_rejects(field, value):
    with pytest.raises(ConfigError, match=rf"^stage\.{field}: must be"):
        Stage(**{field: value}).validate()


@pytest.mark.parametrize("field,value", [("sigma0", 0.0), ("sigma0", -1.0), ("Fc", 0.0), ("Fc", -3.0),
                                         ("Fs", 1.0), ("sigma1", float("nan")), ("vs", float("inf"))])
def test_stage_validate_rejects_friction(field, value):
    """Nested friction fields carry their full dotted path (stage.friction.<field>)."""
    with pytest.raises(ConfigError, match=rf"^stage\.friction\.{field}: must be"):
        Stage(friction=LuGre(**{field: value})).validate()


def test_stage_defaults_are_table1_and_valid():
    s = Stage().validate()
    assert (s.J, s.B) == (5.37, 111.65)
    f = s.friction
    assert (f.Fs, f.Fc, f.vs, f.sigma0, f.sigma1) == (21.49, 13.02, 5.01e-3, 2.61e6, 1.28e4)


@pytest.mark.parametrize("kwargs,field", [
    (dict(dt=0.0), "dt"), (dict(dt=-5e-4), "dt"), (dict(dt=float("nan")), "dt"), (dict(dt=float("inf")), "dt"),
    *((dict(integrator=IntegratorConfig.fixed(n)), "integrator.substeps") for n in (0, -3, 2.5, float("inf"),
                                                                                    float("nan"), "3")),
    (dict(integrator=IntegratorConfig("ros2", 0.0)), "integrator.tolerance"),
    (dict(integrator=IntegratorConfig("rk4")), "integrator.method"),
])
def test_simulate_open_loop_rejects(kwargs, field):
    with pytest.raises(ConfigError, match=rf"^{field}: must be"):
        plant.simulate_open_loop(np.zeros(10), Stage(), **kwargs)


def test_simulate_open_loop_rejects_nonfinite_force():
    with pytest.raises(ConfigError, match=r"^u: must be finite"):
        plant.simulate_open_loop(np.array([0.0, np.nan, 1.0]), Stage())


@pytest.mark.parametrize("J,B,T_,field", [(0.0, 1.0, 1e-3, "J"), (1.0, -1.0, 1e-3, "B"), (1.0, 1.0, 0.0, "T"),
                                           (float("inf"), 1.0, 1e-3, "J"), (1.0, float("nan"), 1e-3, "B"),
                                           (1.0, 1.0, float("inf"), "T")])
def test_nominal_plant_rejects(J, B, T_, field):
    with pytest.raises(ConfigError, match=rf"^{field}: must be"):
        plant.NominalPlant(J, B, T_)


def test_nominal_plant_is_exact_zoh():
    """NominalPlant.step is the exact ZOH discretization of J dv/dt = f - B v (closed form and Radau)."""
    J, B, T_ = 5.37, 111.65, 5e-4
    nom = plant.NominalPlant(J, B, T_)
    f = 7.5
    sol = solve_ivp(lambda t, y: [(f - B * y[0]) / J], (0.0, T_), [0.03], method="Radau", rtol=1e-12, atol=1e-16)
    got = float(nom.step(torch.tensor(0.03, dtype=torch.float64), torch.tensor(f, dtype=torch.float64)))
    assert got == pytest.approx(sol.y[0, -1], rel=1e-10)
    assert got == pytest.approx(f / B + (0.03 - f / B) * math.exp(-B * T_ / J), rel=1e-14)


def test_nominal_plant_mean_velocity_is_the_exact_position_increment():
    """mean_velocity = (x(T) - x(0)) / T of J dv/dt = f - B v, dx/dt = v (Radau), for both signs of f - B v."""
    J, B, T_ = 5.37, 111.65, 5e-4
    nom = plant.NominalPlant(J, B, T_)
    for v0, f in ((0.03, 7.5), (-0.02, 30.0), (0.0, -4.0)):
        sol = solve_ivp(lambda t, y: [(f - B * y[0]) / J, y[0]], (0.0, T_), [v0, 0.0], method="Radau",
                        rtol=1e-12, atol=1e-18)
        got = float(nom.mean_velocity(torch.tensor(v0, dtype=torch.float64), torch.tensor(f, dtype=torch.float64)))
        assert got == pytest.approx(sol.y[1, -1] / T_, rel=1e-9, abs=1e-15)


def test_drifted_table1_is_table1_times_the_documented_drift():
    """The default 'true' plant's decimals equal Table 1 times params.DRIFT (to rounding of the product)."""
    from lugre_torch.physics.params import DRIFT, drifted_table1

    true, table1 = drifted_table1(), Stage()
    for name, factor in DRIFT.items():
        got = getattr(true, name) if name in ("J", "B") else getattr(true.friction, name)
        ref = getattr(table1, name) if name in ("J", "B") else getattr(table1.friction, name)
        assert got == pytest.approx(ref * factor, rel=1e-12), name
    assert true.friction.sigma2 == table1.friction.sigma2 == 0.0


# ---------------------------------------------------------------------------
# 10. The integrator's settings, its step budget, the per-row encoder phases
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("change, field", [
    (dict(method="euler"), "method"), (dict(method=""), "method"),
    *((dict(tolerance=x), "tolerance") for x in (0.0, -1.0, float("nan"), float("inf"), "1", True, None)),
    *((dict(substeps=x), "substeps") for x in (0, -1, 1.5, float("inf"), float("nan"), "3", True)),
    *((dict(max_steps=x), "max_steps") for x in (0, -5, 2.5, float("nan"), "100")),
])
def test_integrator_config_validate_names_the_field(change, field):
    """IntegratorConfig.validate refuses a bad method, tolerance, substeps or max_steps with its dotted path: the
    loop's (plant.integrator.<field>), simulate_open_loop's (integrator.<field>), and vector() validates too."""
    bad = IntegratorConfig(**change)
    with pytest.raises(ConfigError, match=rf"^plant\.integrator\.{field}: must be"):
        bad.validate()
    with pytest.raises(ConfigError, match=rf"^plant\.integrator\.{field}: must be"):
        Loop(plant=Stage(), nominal=Stage(), integrator=bad).validate()
    with pytest.raises(ConfigError, match=rf"^integrator\.{field}: must be"):
        plant.simulate_open_loop(np.zeros(4), Stage(), integrator=bad)
    with pytest.raises(ConfigError, match=rf"^plant\.integrator\.{field}:"):
        bad.vector()


def test_integrator_config_defaults_and_vector():
    """The default is ros2 at tolerance 0.1, one step at most per sample; fixed(n) is n equal steps; vector() packs
    the method code, the settings and the controller constants the kernels read (at the layout's I_* slots)."""
    from lugre_torch.physics import integrate as I
    from lugre_torch.physics import layout as L

    cfg = IntegratorConfig().validate()
    assert (cfg.method, cfg.tolerance, cfg.substeps, cfg.max_steps) == ("ros2", 0.1, 1, 20000)
    assert dataclasses.asdict(IntegratorConfig.fixed(7)) == dict(method="fixed", tolerance=0.1, substeps=7,
                                                                 max_steps=20000)
    for method, code in METHODS.items():
        vec = IntegratorConfig(method, 0.25, 3, 99).vector()
        assert vec.shape == (L.N_INTEG,)
        assert (vec[L.I_METHOD], vec[L.I_TOL], vec[L.I_SUBSTEPS], vec[L.I_MAXSTEPS]) == (code, 0.25, 3, 99)
        assert (vec[L.I_ERRX], vec[L.I_ERRV], vec[L.I_ERRZ]) == (I.ERR_X, I.ERR_V, I.ERR_Z)
        assert (vec[L.I_KI], vec[L.I_KP], vec[L.I_SAFETY], vec[L.I_FACMIN], vec[L.I_FACMAX]) == (
            I.PI_KI, I.PI_KP, I.SAFETY, I.FAC_MIN, I.FAC_MAX)


def test_a_run_past_the_step_budget_stops_naming_the_tolerance():
    """IntegratorConfig('ros2', 1e-12, 1, max_steps=50): a sample of the moving stage needs far more than 50 ROS2
    steps at that tolerance, so the run stops at the first such sample with a ConfigError that starts with the
    tolerance's path: plant.integrator.tolerance for the closed loop (the kernel's and the external loop),
    integrator.tolerance for simulate_open_loop. The kernel stops the row there (status -(k + 1), NaN after), so
    the refusal costs a few samples' work, not the run's. Within the budget, a run reports its ROS2 steps
    (ClosedLoopResult.steps): n per sample under fixed(n), >= 1 per sample under ros2.
    """
    tight = IntegratorConfig("ros2", 1e-12, 1, max_steps=50)
    loop = Loop(plant=Stage(), nominal=Stage(), integrator=tight).validate()
    cmd = C.make_command("sin_pi", C.time_grid(2.0, DT))
    with pytest.raises(ConfigError, match=r"^plant\.integrator\.tolerance: too tight to integrate"):
        run_closed_loop(loop, np.stack([cmd.v] * 2), np.stack([cmd.a] * 2), np.stack([cmd.x] * 2))
    with pytest.raises(ConfigError, match=r"^plant\.integrator\.tolerance: too tight to integrate"):
        run_closed_loop_external(loop, cmd.v, cmd.a, cmd.x, lambda v, t: 0.0)
    u = np.full(4000, 30.0)
    with pytest.raises(ConfigError, match=r"^integrator\.tolerance: too tight to integrate"):
        plant.simulate_open_loop(u, Stage(), integrator=tight)
    # the kernel's record of it: the row stops at the first sample past the budget
    out = [np.empty((1, u.size)) for _ in range(4)] + [np.empty((1, u.size), dtype=np.bool_)]
    status = np.zeros(1, dtype=np.int64)
    K.open_loop(u[None], plant.plant_vector(Stage(), StribeckSwitch(mode="always")), DT, tight.vector(),
                np.zeros(1), np.zeros(1), np.zeros(1), *out, status)
    k = -int(status[0]) - 1
    assert 0 <= k < 5  # 30 N from rest: the first samples already need the budget
    assert np.isnan(out[1][0, k + 1:]).all() and np.isfinite(out[1][0, :k + 1]).all()
    # within the budget: the steps it took
    short = C.make_command("sin_pi", C.time_grid(0.3, DT))
    res = run_closed_loop(dataclasses.replace(loop, integrator=IntegratorConfig.fixed(3)), short.v, short.a, short.x)
    assert res.steps.tolist() == [3 * short.v.size]
    res = run_closed_loop(dataclasses.replace(loop, integrator=IntegratorConfig()), short.v, short.a, short.x)
    assert res.steps[0] >= short.v.size and res.steps.dtype == np.int64


def test_per_row_offsets_equal_separate_runs_at_each_position_offset():
    """run_closed_loop(..., offsets=[0, 0.3, 0.7] BLU): row b equals, sample for sample and bit for bit, a run of
    that row alone with sensors.position_offset = offsets[b] (and the external loop's at that offset); the
    default offsets are sensors.position_offset for every row. The encoder is on (the offsets shift its count
    grid) and noise off (a batch draws other noise than a single run); the rows differ (the phase acts).
    """
    blu = Sensors().blu
    offsets = np.array([0.0, 0.3, 0.7]) * blu
    loop = Loop(plant=drifted_table1(), nominal=Stage()).validate()
    cmd = C.make_command("sin_2pi", C.time_grid(0.6, DT))
    rows = [np.stack([a] * 3) for a in (cmd.v, cmd.a, cmd.x)]
    comps = [Compensator("none"), Compensator("none"), Compensator("observer", friction=drifted_table1().friction)]
    batch = run_closed_loop(loop, *rows, comps, offsets=offsets)
    names = ("x", "v", "z", "friction", "stribeck", "v_meas", "u", "compensation", "x_meas", "steps")
    for b, off in enumerate(offsets):
        alone = dataclasses.replace(loop, sensors=dataclasses.replace(loop.sensors, position_offset=float(off)))
        one = run_closed_loop(alone, cmd.v, cmd.a, cmd.x, [comps[b]])
        for name in names:
            np.testing.assert_array_equal(getattr(batch, name)[b], getattr(one, name)[0], err_msg=f"{name}, row {b}")
        if comps[b].kind == "none":
            ext = run_closed_loop_external(alone, cmd.v, cmd.a, cmd.x, lambda v, t: 0.0)
            for name in ("x", "v", "v_meas", "u", "x_meas", "steps"):
                np.testing.assert_array_equal(getattr(ext, name)[0], getattr(one, name)[0], err_msg=f"external {name}")
    assert np.abs(batch.x_meas[0] - batch.x_meas[1]).max() > 0.5 * blu  # another count grid
    assert np.abs(batch.v[0] - batch.v[1]).max() > 1e-6  # and so another trajectory
    # the default: every row at sensors.position_offset
    shifted = dataclasses.replace(loop, sensors=dataclasses.replace(loop.sensors, position_offset=float(offsets[1])))
    same = run_closed_loop(shifted, *rows, [Compensator("none")] * 3)
    explicit = run_closed_loop(shifted, *rows, [Compensator("none")] * 3, offsets=np.full(3, offsets[1]))
    for name in names:
        np.testing.assert_array_equal(getattr(same, name), getattr(explicit, name), err_msg=name)
    np.testing.assert_array_equal(same.v[0], batch.v[1])
