"""LuGre friction model (lugre_torch.physics.friction) against closed forms, Radau and the paper's equations.

All tensors are float64. Equation numbers are the paper's
(lugre-mbnn-friction-compensator.md); "CdW 1995" is Canudas de Wit, Olsson,
Astrom and Lischinsky, "A new model for control of systems with friction",
IEEE TAC 40(3), 1995, whose example parameters live in conftest.CDW.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from lugre_torch.physics import friction as fr
from lugre_torch.errors import ConfigError
from lugre_torch.physics.params import LuGre

f64 = dict(dtype=torch.float64)


def T(x):
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


# ---------------------------------------------------------------------------
# 3a. Steady-state Stribeck curve
# ---------------------------------------------------------------------------
def test_steady_state_stribeck_curve(ref):
    """At constant v, z -> z_ss and F -> g(v) sgn(v) + sigma2 v (CdW 1995 eq 5 / the paper's eq 5).

    z is driven from 0 by 2000 exact updates of h = 0.05 s (100 s, at least
    67 time constants 1/a(v) for the slowest velocity 1e-5 m/s); the
    resulting F(v, z) must equal the closed form written here from eq 6 with
    delta = 2, over velocities spanning the Stribeck region and both signs.
    It must also show the published shape: F -> Fs as v -> 0+, the
    Stribeck minimum below Fs, and the viscous rise sigma2 v at high speed.
    """
    p = ref.cdw_lugre()
    mags = np.array([1e-5, 1e-4, 3e-4, 1e-3, 2e-3, 3e-3, 5e-3, 1e-2, 0.1, 1.0])
    v_np = np.concatenate([mags, -mags])
    v = T(v_np)
    z = torch.zeros_like(v)
    for _ in range(2000):
        z = fr.z_update_exact(z, v, 0.05, p)
    F = fr.friction_force(v, z, p).numpy()
    g = p.Fc + (p.Fs - p.Fc) * np.exp(-((np.abs(v_np) / p.vs) ** 2))
    closed = g * np.sign(v_np) + p.sigma2 * v_np
    np.testing.assert_allclose(F, closed, rtol=1e-12, atol=0)
    np.testing.assert_allclose(fr.steady_state_friction(v, p).numpy(), closed, rtol=1e-14, atol=0)
    # z_ss = g(v) sgn(v) / sigma0 (dz/dt = 0 in eq 2)
    np.testing.assert_allclose(z.numpy(), g * np.sign(v_np) / p.sigma0, rtol=1e-12)
    # the published shape of the curve
    assert abs(F[0] - p.Fs) < 1e-4  # v = 1e-5 m/s: the stick force
    assert F[5] < F[3] < F[1] < F[0]  # falling through the Stribeck region
    assert abs(F[7] - (p.Fc + p.sigma2 * 1e-2)) < 1e-12  # 10 vs: Coulomb + viscous
    assert F[9] == pytest.approx(p.Fc + p.sigma2 * 1.0, rel=1e-14)
    # modified g of section 2.3: Fc only
    np.testing.assert_allclose(fr.steady_state_friction(v, p, stribeck=False).numpy(),
                               p.Fc * np.sign(v_np) + p.sigma2 * v_np, rtol=1e-14)


def test_stribeck_g_is_paper_eq6_for_delta_1():
    """Table 1 (delta = 1): g(v) = Fs - (Fs - Fc)(1 - exp(-|v|/vs)), eq 6 as the paper writes it."""
    p = LuGre()
    v = np.linspace(-0.1, 0.1, 2001)
    eq6 = p.Fs - (p.Fs - p.Fc) * (1.0 - np.exp(-np.abs(v) / p.vs))
    np.testing.assert_allclose(fr.stribeck_g(T(v), p).numpy(), eq6, rtol=1e-14)
    np.testing.assert_array_equal(fr.stribeck_g(T(v), p, stribeck=False).numpy(), np.full_like(v, p.Fc))
    mask = T(v) > 0
    mixed = fr.stribeck_g(T(v), p, stribeck=mask).numpy()
    np.testing.assert_allclose(mixed, np.where(v > 0, eq6, p.Fc), rtol=1e-14)


# ---------------------------------------------------------------------------
# 3c. Frictional lag (hysteresis) under an imposed sinusoidal velocity
# ---------------------------------------------------------------------------
def test_frictional_lag_loop_against_radau(ref):
    """CdW 1995 Fig. 4: v = 1e-3 (1.1 + sin(w t)) m/s, w = 1, 10, 25 rad/s.

    z is driven by the exact update with v held at each step's midpoint
    (h = period/8000, second-order accurate; the update is affine in z, so
    it is evaluated vectorized at z = 0 and 1 and chained) and
    F = friction_force(v, z);
    the reference integrates eq 2 with Radau (rtol 1e-10) and evaluates eqs
    3-4. Over the third period the two loops agree to 2e-6 N (Fs = 1.5 N).
    The loop is a hysteresis: at the mean velocity 1.1e-3 m/s, friction on
    the accelerating branch exceeds that on the decelerating branch (the
    friction lags the velocity), and this width grows with frequency while
    the loop stays centred near the steady-state curve.
    """
    p = ref.cdw_lugre()
    widths, widths_ref = [], []
    for w in (1.0, 10.0, 25.0):
        period = 2 * math.pi / w
        n_per = 8000
        h = period / n_per
        n = 3 * n_per
        t = np.arange(n + 1) * h

        def vel(tt, w=w):
            return 1e-3 * (1.1 + np.sin(w * tt))

        sol = solve_ivp(lambda tt, y: [vel(tt) - p.sigma0 * abs(vel(tt)) * y[0] / ref.g_ref(vel(tt), p)],
                        (0.0, t[-1]), [0.0], atol=1e-16, dense_output=True, **ref.RADAU)
        assert sol.success
        F_ref = ref.lugre_force_ref(vel(t), sol.sol(t)[0], p)

        # with v held the update is affine in z: z_{k+1} = E_k z_k + C_k, both from z_update_exact
        v_mid = T(vel(t[:-1] + h / 2))
        C = fr.z_update_exact(torch.zeros_like(v_mid), v_mid, h, p)
        E = fr.z_update_exact(torch.ones_like(v_mid), v_mid, h, p) - C
        zs = np.zeros(n + 1)
        for k, (e_k, c_k) in enumerate(zip(E.tolist(), C.tolist())):
            zs[k + 1] = e_k * zs[k] + c_k
        F = fr.friction_force(T(vel(t)), T(zs), p).numpy()

        last = slice(2 * n_per, 3 * n_per + 1)
        err = np.abs(F[last] - F_ref[last]).max()
        assert err < 2e-6, (w, err)
        k_up, k_dn = 2 * n_per, 2 * n_per + n_per // 2  # sin crosses 0 upwards, downwards
        widths.append(F[k_up] - F[k_dn])
        widths_ref.append(F_ref[k_up] - F_ref[k_dn])
        # loop straddles the steady-state friction at the mean velocity
        F_ss = ref.g_ref(1.1e-3, p) + p.sigma2 * 1.1e-3
        assert F[k_dn] < F_ss < F[k_up]
    widths, widths_ref = np.array(widths), np.array(widths_ref)
    np.testing.assert_allclose(widths, widths_ref, rtol=1e-3)
    assert np.all(widths > 0)
    assert np.all(np.diff(widths) > 0), widths  # wider loop at higher frequency
    assert widths[0] < 0.01 and widths[2] > 0.05  # ~0.005 N at 1 rad/s, ~0.1 N at 25 rad/s


# ---------------------------------------------------------------------------
# 4. z-updates
# ---------------------------------------------------------------------------
V_GRID = np.array([-0.2, -0.04, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 0.04, 0.2])
Z_GRID = np.array([-2e-5, -5e-6, 0.0, 3e-6, 1.2e-5])
H_GRID = np.array([1e-7, 1e-5, 5e-4, 1e-2, 0.1, 1.0])


def _grid():
    v, z = np.meshgrid(V_GRID, Z_GRID, indexing="ij")
    return v.ravel(), z.ravel()


@pytest.mark.parametrize("stribeck", [True, False])
def test_z_update_exact_closed_form(stribeck):
    """z_update_exact = z_ss + (z0 - z_ss) exp(-a h), a = sigma0 |v|/g(v), z_ss = v/a (Table 1 plant).

    At v = 0 (a = 0) the ODE is dz/dt = 0 plus v: z + v h = z0.
    """
    p = LuGre()
    v, z0 = _grid()
    for h in H_GRID:
        got = fr.z_update_exact(T(z0), T(v), float(h), p, stribeck).numpy()
        g = p.Fc + (p.Fs - p.Fc) * np.exp(-np.abs(v) / p.vs) if stribeck else np.full_like(v, p.Fc)
        a = p.sigma0 * np.abs(v) / g
        with np.errstate(divide="ignore", invalid="ignore"):
            zss = np.where(a > 0, v / a, 0.0)
        want = np.where(a > 0, zss + (z0 - zss) * np.exp(-a * h), z0 + v * h)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-20)


def test_z_update_exact_matches_radau():
    """With v held, z_update_exact solves eq 2 exactly: compare with Radau (rtol 1e-11) on Table 1."""
    p = LuGre()
    for v in (-0.03, 1e-4, 0.04):
        for z0 in (-8e-6, 6e-6):
            for h in (1e-5, 5e-4, 3e-3):
                g = p.Fc + (p.Fs - p.Fc) * math.exp(-abs(v) / p.vs)
                sol = solve_ivp(lambda t, y: [v - p.sigma0 * abs(v) * y[0] / g], (0.0, h), [z0],
                                method="Radau", rtol=1e-11, atol=1e-19)
                got = float(fr.z_update_exact(T(z0), T(v), h, p))
                assert got == pytest.approx(sol.y[0, -1], rel=1e-8, abs=1e-17), (v, z0, h)


@pytest.mark.parametrize("method", ["exact", "backward_euler", "bilinear"])
def test_z_updates_bounded_for_any_step(method):
    """With v held, each update contracts towards z_ss: |z1 - z_ss| <= |z0 - z_ss| for h up to 1 s.

    Exact and backward Euler map z0 to a convex combination of z0 and z_ss;
    the bilinear (trapezoidal) update multiplies z0 - z_ss by
    (1 - ah/2)/(1 + ah/2), of modulus < 1. 200 repeated steps stay within
    the initial distance. Explicit Euler, z1 = z0 + h (v - a z0), multiplies
    it by (1 - ah) and blows up for ah > 2: shown as the contrast.
    """
    p = LuGre()
    v, z0 = _grid()
    vt, zt = T(v), T(z0)
    a = fr.decay_rate(vt, p).numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        zss = np.where(a > 0, v / a, 0.0)
    moving = a > 0

    def step(z, h):
        if method == "exact":
            return fr.z_update_exact(z, vt, h, p)
        if method == "backward_euler":
            return fr.z_update_backward_euler(z, vt, h, p)
        return fr.z_update_bilinear(z, vt, vt, h, p)

    for h in H_GRID:
        z1 = step(zt, float(h)).numpy()
        assert np.isfinite(z1).all()
        d0, d1 = np.abs(z0 - zss), np.abs(z1 - zss)
        assert np.all(d1[moving] <= d0[moving] * (1 + 1e-12) + 1e-20), h
        np.testing.assert_allclose(z1[~moving], z0[~moving], atol=0)  # v = 0: nothing moves
        z = zt
        for _ in range(200):
            z = step(z, float(h))
        assert np.all(np.abs(z.numpy() - zss) <= d0 * (1 + 1e-12) + 1e-20)
    # contrast: explicit Euler at the paper's T = 0.5 ms and 40 mm/s (a h ~ 4)
    v40 = T(0.04)
    a40 = float(fr.decay_rate(v40, p))
    assert a40 * 5e-4 > 2.0
    z = torch.zeros((), **f64)
    for _ in range(100):
        z = z + 5e-4 * fr.bristle_rate(v40, z, p)
    assert abs(float(z)) > 1e3 * p.Fs / p.sigma0


def test_backward_euler_closed_form():
    """z1 = (z0 + h v)/(1 + h a(v)), the implicit Euler step of eq 2 solved by hand."""
    p = LuGre()
    v, z0 = _grid()
    for h in H_GRID:
        g = p.Fc + (p.Fs - p.Fc) * np.exp(-np.abs(v) / p.vs)
        want = (z0 + h * v) / (1 + h * p.sigma0 * np.abs(v) / g)
        # it is the root of z1 = z0 + h (v - a z1)
        a = p.sigma0 * np.abs(v) / g
        residual = want - (z0 + h * (v - a * want))
        assert np.all(np.abs(residual) <= 1e-13 * (np.abs(z0) + h * np.abs(v) + h * a * np.abs(want)) + 1e-30)
        np.testing.assert_allclose(fr.z_update_backward_euler(T(z0), T(v), float(h), p).numpy(), want,
                                   rtol=1e-11, atol=1e-22)


def _paper_coefficients(vk, vkm1, T_, p):
    """Eqs 14, 16, 17 typed from the paper with g of eq 6 (delta = 1, Table 1)."""
    g = lambda v: p.Fs - (p.Fs - p.Fc) * (1.0 - np.exp(-np.abs(v) / p.vs))  # noqa: E731
    varphi = (1.0 - T_ / 2.0 * np.abs(vkm1) / g(vkm1) * p.sigma0) / (1.0 + T_ / 2.0 * np.abs(vk) / g(vk) * p.sigma0)
    theta = (T_ / 2.0) / (1.0 + T_ / 2.0 * np.abs(vk) / g(vk) * p.sigma0)
    phi = p.sigma0 * (1.0 - np.abs(vk) / g(vk) * p.sigma1)
    return theta, varphi, phi


def test_bilinear_coefficients_are_eqs_14_16_17():
    """bilinear_coefficients(v_k, v_{k-1}) = (theta eq 17, varphi eq 16, phi eq 14) on Table 1, T = 0.5 ms."""
    p = LuGre()
    rng = np.random.default_rng(1)
    vk = np.concatenate([rng.uniform(-0.08, 0.08, 200), [0.0, 1e-9, -3e-3]])
    vkm1 = np.concatenate([rng.uniform(-0.08, 0.08, 200), [0.0, -1e-9, 3e-3]])
    theta, varphi, phi = fr.bilinear_coefficients(T(vk), T(vkm1), 5e-4, p)
    th_p, vp_p, ph_p = _paper_coefficients(vk, vkm1, 5e-4, p)
    np.testing.assert_allclose(theta.numpy(), th_p, rtol=1e-13)
    np.testing.assert_allclose(varphi.numpy(), vp_p, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(phi.numpy(), ph_p, rtol=1e-11, atol=1e-6)


def test_bilinear_update_is_eq_15_and_friction_eq_13():
    """A run of eq 15, z(k) = varphi z(k-1) + theta (v_k + v_{k-1}), and eq 13, T_f = phi z + sigma1 v, by hand.

    The velocity is a 1 Hz sinusoid of 40 mm/s at T = 0.5 ms (a start and a
    reversal); the hand-written recursion uses eqs 14, 16, 17 directly.
    """
    p = LuGre()
    T_ = 5e-4
    v = 0.04 * np.sin(2 * np.pi * np.arange(2001) * T_)
    z_hand, tf_hand = np.zeros_like(v), np.zeros_like(v)
    z_lib, tf_lib = np.zeros_like(v), np.zeros_like(v)
    zl = torch.zeros((), **f64)
    for k in range(1, len(v)):
        th, vp, ph = _paper_coefficients(v[k], v[k - 1], T_, p)
        z_hand[k] = vp * z_hand[k - 1] + th * (v[k] + v[k - 1])
        tf_hand[k] = ph * z_hand[k] + p.sigma1 * v[k]
        zl = fr.z_update_bilinear(zl, T(v[k]), T(v[k - 1]), T_, p)
        z_lib[k] = float(zl)
        tf_lib[k] = float(fr.bilinear_friction(zl, T(v[k]), T_, p))
    np.testing.assert_allclose(z_lib, z_hand, rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(tf_lib, tf_hand, rtol=1e-9, atol=1e-9)
    # eq 13 is eq 3 with eq 2 substituted: the same as friction_force (sigma2 = 0 in Table 1)
    np.testing.assert_allclose(tf_lib, fr.friction_force(T(v), T(z_lib), p).numpy(), rtol=1e-9, atol=1e-9)


def test_bilinear_is_second_order_against_radau():
    """The trapezoidal update (eq 15) of eq 2 converges at order 2 to the Radau solution.

    v(t) = 0.02 (1 + 0.5 sin(2 pi 3 t)) m/s on Table 1 over 0.2 s; the
    max error in z falls by ~4x per halving of T.
    """
    p = LuGre()
    vel = lambda t: 0.02 * (1.0 + 0.5 * np.sin(6 * np.pi * t))  # noqa: E731
    g = lambda v: p.Fc + (p.Fs - p.Fc) * np.exp(-abs(v) / p.vs)  # noqa: E731
    sol = solve_ivp(lambda t, y: [vel(t) - p.sigma0 * abs(vel(t)) * y[0] / g(vel(t))], (0.0, 0.2), [0.0],
                    method="Radau", rtol=1e-12, atol=1e-20, dense_output=True)
    errs = []
    for n in (400, 800, 1600):
        T_ = 0.2 / n
        t = np.arange(n + 1) * T_
        v = T(vel(t))
        z = torch.zeros((), **f64)
        zs = [0.0]
        for k in range(1, n + 1):
            z = fr.z_update_bilinear(z, v[k], v[k - 1], T_, p)
            zs.append(float(z))
        # skip the start-up (z0 = 0 is far from z_ss), compare after 0.05 s
        keep = t > 0.05
        errs.append(np.abs(np.array(zs)[keep] - sol.sol(t[keep])[0]).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), (errs, ratios)
    assert errs[-1] < 1e-3 * p.Fc / p.sigma0


# ---------------------------------------------------------------------------
# 6. gradcheck through the friction model
# ---------------------------------------------------------------------------
def test_gradcheck_friction_functions():
    """torch.autograd.gradcheck (float64) through g, F, the z-updates and the bilinear coefficients.

    Velocities are away from 0 (the |v| kink); z is on the bristle scale, so
    it is passed as z/1e-6 and rescaled inside (finite differences of 1e-6 on
    z itself would be meaningless).
    """
    p = LuGre()
    v = torch.tensor([0.013, -0.004, 0.031], **f64, requires_grad=True)
    vp = torch.tensor([0.011, -0.006, 0.028], **f64, requires_grad=True)
    zs = torch.tensor([3.1, -2.0, 5.0], **f64, requires_grad=True)  # z in um
    h = 5e-4
    checks = {
        "stribeck_g": (lambda v: fr.stribeck_g(v, p), (v,)),
        "friction_force": (lambda v, zs: fr.friction_force(v, 1e-6 * zs, p), (v, zs)),
        "bristle_rate": (lambda v, zs: fr.bristle_rate(v, 1e-6 * zs, p), (v, zs)),
        "z_exact": (lambda v, zs: 1e6 * fr.z_update_exact(1e-6 * zs, v, h, p), (v, zs)),
        "z_backward_euler": (lambda v, zs: 1e6 * fr.z_update_backward_euler(1e-6 * zs, v, h, p), (v, zs)),
        "z_bilinear": (lambda v, vp, zs: 1e6 * fr.z_update_bilinear(1e-6 * zs, v, vp, h, p), (v, vp, zs)),
        "bilinear_coefficients": (lambda v, vp: torch.cat([c.reshape(-1) * s for c, s in zip(
            fr.bilinear_coefficients(v, vp, h, p), (1e3, 1.0, 1e-6))]), (v, vp)),
        "bilinear_friction": (lambda v, zs: fr.bilinear_friction(1e-6 * zs, v, h, p), (v, zs)),
    }
    for name, (fn, inputs) in checks.items():
        assert torch.autograd.gradcheck(fn, inputs, eps=1e-7, atol=1e-6, rtol=1e-5), name
    # the exact update at a h < 1e-8 uses the series branch of phi1; its gradient must also be right
    v_small = torch.tensor([1e-12, -2e-12], **f64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: fr.z_update_exact(torch.zeros_like(v), v, h, p) / h, (v_small,),
                                    eps=1e-14, atol=1e-6, rtol=1e-5)


# ---------------------------------------------------------------------------
# 9. bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [
    ("Fc", 0.0), ("Fc", -1.0), ("sigma0", 0.0), ("sigma0", -2.0), ("vs", 0.0), ("sigma1", -1.0),
    ("sigma2", -0.1), ("stribeck_exponent", 0.0), ("Fs", float("nan")), ("sigma0", float("inf")),
    ("Fc", float("nan")), ("vs", float("-inf")),
])
def test_lugre_validate_rejects(field, value):
    p = LuGre(**{field: value})
    with pytest.raises(ConfigError, match=rf"^friction\.{field}: must be"):
        p.validate()


def test_lugre_validate_fs_below_fc():
    with pytest.raises(ConfigError, match=r"^friction\.Fs: must be >= Fc"):
        LuGre(Fs=10.0, Fc=13.02).validate()
    assert LuGre(Fs=13.02, Fc=13.02).validate() is not None  # Fs = Fc (no Stribeck) is allowed
