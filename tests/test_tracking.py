"""The tracking objective of ``training.tracking_rounds`` (learning.tracking): its linear loop's recurrence against the
sampled loop's state matrix (``Loop.sampled_loop_matrix``, the stability check's, built from the same constants
``Loop.sampled_loop`` and checked against the plant's own map in test_closed_loop), its Jacobian against central
differences, and the Levenberg-Marquardt fit."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from conftest import residual_model
from lugre_torch.experiments.baselines import BlendConfig, mbnn_compensator
from lugre_torch.learning import tracking as TR
from lugre_torch.learning.mbnn import MBNNConfig, pair_arrays
from lugre_torch.learning.records import RegionConfig
from lugre_torch.physics import params
from lugre_torch.physics.loop import Loop, PlantConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # conftest: the nets are tiny


@pytest.fixture(scope="module")
def loop() -> Loop:
    return Loop(plant=params.drifted_table1(), nominal=params.Stage()).validate()


@pytest.fixture(scope="module")
def case(loop):
    """Two tiny start networks (one as the reversal network), 2 motion starts of 0.1 s recorded with the pair in
    the loop through the state blend."""
    nominal = params.Stage()
    cfg = MBNNConfig(hidden=3, input_lead=0.5)
    start = residual_model(cfg, nominal, nominal.friction, True, seed=1)
    reverse = residual_model(cfg, nominal, nominal.friction, False, seed=2)
    comp = mbnn_compensator("mbnn_state", BlendConfig(default="state"), PlantConfig())
    region = RegionConfig.preset("start", n_train=2, n_heldout=1, duration=0.1)
    rec = TR.tracking_records(loop, region, comp, pair_arrays(start, reverse))
    held = TR.tracking_records(loop, region, comp, pair_arrays(start, reverse), heldout=True)
    return start, rec, held


def test_loop_sensitivity_is_the_sampled_loop_matrix_driven_at_the_plant_input(loop):
    """s[k+1] = A s[k] + b f[k] from rest, b the force's entry into x and v over one held sample, and the output the
    filter's v_hat_k, A's row 3 applied to s[k]: what ``loop_sensitivity`` computes by its own recurrence."""
    A = loop.sampled_loop_matrix()
    J, B, dt = loop.nominal.J, loop.nominal.B, loop.dt
    a = math.exp(-B * dt / J)
    cx = J / B * (1.0 - a)
    b = np.array([(dt - cx) / B, (1.0 - a) / B, 0.0, 0.0, 0.0])
    f = np.random.default_rng(0).normal(0.0, 5.0, (2, 400))
    want = np.zeros_like(f)
    for row in range(f.shape[0]):
        s = np.zeros(5)
        for k in range(f.shape[1]):
            want[row, k] = A[3] @ s
            s = A @ s + b * f[row, k]
    got = TR.loop_sensitivity(loop, torch.as_tensor(f)).numpy()
    assert np.abs(want).max() > 1e-3  # m/s: the force moves the estimate
    assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()


def test_loop_sensitivity_derivatives_are_the_sampled_loop_matrix_and_its_transpose(loop):
    """The forward derivative (jvp, batched by vmap, as the tracking Jacobian takes it) is the loop applied to the
    tangent, and the gradient is the transpose: both against the (n x n) response matrix T[k, j] = A[3] A^(k-j-1) b
    built from ``Loop.sampled_loop_matrix``."""
    A = loop.sampled_loop_matrix()
    J, B, dt = loop.nominal.J, loop.nominal.B, loop.dt
    a = math.exp(-B * dt / J)
    cx = J / B * (1.0 - a)
    b = np.array([(dt - cx) / B, (1.0 - a) / B, 0.0, 0.0, 0.0])
    n = 120
    h = np.zeros(n)  # h[m]: the output m samples after a unit force
    s = b.copy()
    for m in range(1, n):
        h[m] = A[3] @ s
        s = A @ s
    T = np.array([[h[k - j] if k >= j else 0.0 for j in range(n)] for k in range(n)])
    rng = np.random.default_rng(1)
    f, tangents, g = (torch.as_tensor(rng.normal(0.0, 5.0, shape)) for shape in ((2, n), (3, 2, n), (2, n)))
    fn = lambda z: TR.loop_sensitivity(loop, z)
    jvps = torch.func.vmap(lambda t: torch.func.jvp(fn, (f,), (t,))[1])(tangents).numpy()
    scale = np.abs(h).max() * 5.0
    assert np.abs(jvps - tangents.numpy() @ T.T).max() <= 1e-10 * scale
    x = f.clone().requires_grad_(True)
    (fn(x) * g).sum().backward()
    assert np.abs(x.grad.numpy() - g.numpy() @ T).max() <= 1e-10 * scale


def test_tracking_residuals_are_the_recorded_error_at_the_recorded_network(case, loop):
    start, rec, _ = case
    n = int(round(0.05 / loop.dt))
    e = TR.tracking_residuals(start, loop, rec, 0.05).reshape(2, n)
    assert torch.allclose(e, (rec.v_ref - rec.v_meas)[:, :n] * 1e3, rtol=0, atol=1e-12)
    assert float((1.0 - rec.share).abs().max()) == 0.0  # the state blend is on the start network from rest


def test_tracking_jacobian_matches_central_differences(case, loop):
    start, rec, _ = case
    with torch.no_grad():
        reference = start(rec.v_meas)[0]
    model = copy.deepcopy(start)
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.0 + 0.05 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    r, jac = TR.tracking_jacobian(model, loop, rec, 0.05, reference)
    assert torch.allclose(r, TR.tracking_residuals(model, loop, rec, 0.05, reference), rtol=0, atol=1e-10)
    flat = torch.cat([p.detach().reshape(-1) for p in model.parameters()])
    cols = torch.randperm(flat.numel(), generator=g)[:12]
    for j in cols.tolist():
        h = 1e-6 * max(1.0, abs(float(flat[j])))
        e = torch.zeros_like(flat)
        e[j] = h
        torch.nn.utils.vector_to_parameters(flat + e, model.parameters())
        plus = TR.tracking_residuals(model, loop, rec, 0.05, reference)
        torch.nn.utils.vector_to_parameters(flat - e, model.parameters())
        minus = TR.tracking_residuals(model, loop, rec, 0.05, reference)
        torch.nn.utils.vector_to_parameters(flat, model.parameters())
        fd = (plus - minus) / (2 * h)
        # 1e-8 mm/s: the differences' rounding, |e| ~ 10 mm/s x 1e-16 / h
        assert float((fd - jac[:, j]).abs().max()) <= 1e-5 * float(jac[:, j].abs().max()) + 1e-8, j
    assert float(jac.abs().max()) > 1e-3  # the columns checked are not all empty


def test_fit_tracking_lowers_its_cost_and_keeps_its_snapshots(case, loop):
    start, rec, held = case
    model = copy.deepcopy(start)
    states = {}
    hist = TR.fit_tracking(model, loop, rec, 2, 0.1, lambda k, m: states.update({k: copy.deepcopy(m.state_dict())}),
                           heldout=held)
    assert sorted(states) == [0, 1, 2]
    assert all(torch.equal(states[0][k], v) for k, v in start.state_dict().items())
    costs = [hist["initial_cost"], *hist["cost"]]
    assert costs[1] < 0.9 * costs[0] and costs[2] <= costs[1]  # the recorded error is what the steps cut
    with torch.no_grad():
        reference = start(rec.v_meas)[0]
    assert hist["cost"][-1] == pytest.approx(TR.tracking_cost(model, loop, rec, 0.1, reference), rel=1e-12)
    assert all(math.isfinite(c) for c in hist["heldout_cost"])


def test_tracking_window_is_at_most_the_records_and_at_least_one_sample(case, loop):
    from lugre_torch.errors import ConfigError

    start, rec, _ = case
    assert TR.tracking_residuals(start, loop, rec, 5.0).numel() == rec.v_meas.numel()  # 0.1 s records
    with pytest.raises(ConfigError, match="training.tracking_window_s"):
        TR.tracking_cost(start, loop, rec, 1e-5)


def test_levenberg_marquardt_with_a_ridge_reaches_least_squares_and_stops_at_its_damping_cap():
    """``fit_tracking``'s settings of ``optim.LevenbergMarquardt`` (ridge 1e-9, lambda up to 1e6) on a linear
    problem r = A w - y whose third column has no effect: the steps reach numpy's least-squares solution, the
    column's weight stays 0; a cost that cannot fall leaves the weights and ends the tries past the cap."""
    from lugre_torch.learning.optim import LevenbergMarquardt

    rng = np.random.default_rng(3)
    A = np.c_[rng.normal(size=(40, 2)), np.zeros(40), rng.normal(size=(40, 1))]
    y = rng.normal(size=40)
    w = torch.zeros(4, dtype=torch.float64, requires_grad=True)
    At, yt = torch.as_tensor(A), torch.as_tensor(y)
    resid = lambda: (At @ w.detach() - yt, At)
    cost = lambda: float(0.5 * (At @ w.detach() - yt).pow(2).sum())
    opt = LevenbergMarquardt([w], 1e-2, ridge=1e-9, max_lam=1e6)
    for _ in range(12):
        opt.step(resid, cost)
    want = np.linalg.lstsq(A, y, rcond=None)[0]  # minimum norm: 0 for the empty column
    assert np.abs(w.detach().numpy() - want).max() <= 1e-8 * np.abs(want).max()
    before = w.detach().clone()
    opt.lam = 1e-2
    e0, e1 = opt.step(resid, lambda: 1.0)  # nothing is ever lower: every try is rejected
    assert e0 == e1 == 1.0 and torch.equal(w.detach(), before)
    assert 1e6 < opt.lam <= 4e6  # x4 from 1e-2 until past the cap, then no more tries
