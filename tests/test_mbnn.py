"""The learning layer: LuGre MBNN (lugre_torch.learning.mbnn, eqs 13-24, 41) and its training cost (learning.objective, eq 25).

References, all independent of the code under test:
- eq 41 and the bilinear coefficient functions (eqs 14, 16, 17) written out here;
- the paper's hand-derived single-step gradients (eqs 26-37), written out with
  this code's input/output scalings (see ``paper_dTf_dw``);
- a numpy reference of the cost: the compiled closed-loop MBNN kernel
  (_kernels.mbnn_step) per sample and the exactly discretized nominal plant
  1/(Js+B) written here;
- the per-sample reference paths (LuGreMBNN.step, cost method 'step'),
  torch.autograd.gradcheck, torch.autograd.functional.jacobian and central
  finite differences.
Everything is float64. Records are short (2 commands x 400-1200 samples of
the real closed loop) so that the file runs in seconds. Note: without
compensation the drifted stage does not break away within the short 'start'
(0.2 s) and 4-5 Hz 'reverse' records (the force stays below Fs = 27.9 N, so
|v| < 0.35 mm/s: presliding only); the 1-1.5 Hz 'sliding' record breaks away
and slides at ~30 mm/s, where phi z and sigma1 v nearly cancel.
"""
from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.func import functional_call

from lugre_torch.learning import identify, objective
from lugre_torch.learning import records as R
from lugre_torch.learning.fit import TrainConfig, fit
from lugre_torch.physics import _kernels, friction, params, plant
from lugre_torch.physics import layout as L
from lugre_torch.physics import loop as control
from lugre_torch.errors import ConfigError
from lugre_torch.learning.mbnn import CoefficientNet, LuGreMBNN, MBNNConfig, correction_weight, previous, rest_weight, scaled_tanh
from lugre_torch.physics.sensors import Sensors, alpha_beta_pole

from conftest import residual_model as _residual_model

F64 = torch.float64
T = 5e-4  # s, the 2 kHz sample time of the loop
MM2 = 1e6  # (mm/s)^2 per (m/s)^2


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # conftest: the nets are tiny


@pytest.fixture(scope="module")
def nominal() -> params.Stage:
    return params.Stage()  # Table 1: what the designer knows


@pytest.fixture(scope="module")
def loop(nominal) -> control.Loop:
    return control.Loop(plant=params.drifted_table1(), nominal=nominal).validate()


def _hand_records(rec: R.Records, n: int | None = None, start=None) -> R.Records:
    """A Records built by hand from a closed-loop record (optionally cut to n samples / new window starts)."""
    n = n or rec.u.shape[1]
    start = rec.start.clone() if start is None else torch.as_tensor(start, dtype=torch.long)
    return R.Records(rec.u[:, :n].clone(), rec.v_meas[:, :n].clone(), rec.v[:, :n].clone(),
                            rec.friction[:, :n].clone(), start, list(rec.labels))


@pytest.fixture(scope="module")
def rec_start(loop) -> R.Records:
    """2 motion-start commands (eq 42) x 400 samples (0.2 s), window from sample 0."""
    rec = R.record(loop, R.RegionConfig.preset("start", n_train=2, duration=0.2))
    assert rec.u.shape == (2, 400) and rec.start.tolist() == [0, 0]
    return _hand_records(rec)


@pytest.fixture(scope="module")
def rec_reverse(loop) -> R.Records:
    """2 reversal sinusoids (4-5 Hz) x 600 samples, window from the first velocity peak."""
    region = R.RegionConfig.preset("reverse", n_train=2, window="after_first_peak", frequency_hz=(4.0, 5.0),
                                   duration=0.3, nominal_sensor="none", amplitude_mm_s=(25.0, 40.0))
    rec = R.record(loop, region)
    # the window starts at the first peak of the command, a quarter period (50-62.5 ms) in
    assert rec.u.shape == (2, 600) and all(100 <= s <= 125 for s in rec.start.tolist())
    return _hand_records(rec)


@pytest.fixture(scope="module")
def rec_sliding(loop) -> R.Records:
    """2 reversal sinusoids (1-1.5 Hz) x 1200 samples: break-away and sliding, window from the first peak."""
    region = R.RegionConfig.preset("reverse", n_train=2, window="after_first_peak", frequency_hz=(1.0, 1.5),
                                   duration=0.6, nominal_sensor="none", amplitude_mm_s=(25.0, 40.0))
    rec = _hand_records(R.record(loop, region))
    assert rec.u.shape == (2, 1200) and float(rec.v_meas.abs().max()) > 0.02  # slides at > 20 mm/s
    return rec


@pytest.fixture(scope="module")
def records(rec_start, rec_reverse, rec_sliding):
    return {"start": rec_start, "reverse": rec_reverse, "sliding": rec_sliding}


@pytest.fixture(scope="module")
def fitted(nominal):
    """{stribeck: model after the per-net stage of fit_analytic(nominal) (joint_iters=0)}, and the reports."""
    out = {}
    for stribeck in (True, False):
        torch.manual_seed(0)
        model = LuGreMBNN(MBNNConfig(residual=False), nominal.friction, T, stribeck)
        report = model.fit_analytic(nominal.friction, joint_iters=0)
        out[stribeck] = (model, report)
    return out


def _perturbed(model: LuGreMBNN, seed: int, size: float = 0.05) -> LuGreMBNN:
    """A copy with every parameter moved by a few percent (a generic point, not the fitted optimum)."""
    m = copy.deepcopy(model)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(1.0 + size * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return m


def _flat_grad(model, loss) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, list(model.parameters()))])


# ----------------------------------------------------------------------------------------------------
# a. the activation, eq 41
# ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("c", (0.3, 1.0, 2.5, 7.0))
def test_scaled_tanh_is_eq41(c):
    x = torch.linspace(-3.0, 3.0, 601, dtype=F64)
    ref = (1.0 / c) * (1.0 - torch.exp(-2 * c * x)) / (1.0 + torch.exp(-2 * c * x))
    assert float((scaled_tanh(x, c) - ref).abs().max()) <= 1e-15 / c  # measured <= 4e-16 / c
    # slope 1 at the origin for every c (the 1/c normalization), saturation at +-1/c
    h = 1e-6
    assert abs(float((scaled_tanh(torch.tensor(h, dtype=F64), c) - scaled_tanh(torch.tensor(-h, dtype=F64), c))
                     / (2 * h)) - 1.0) < 1e-9
    assert abs(float(scaled_tanh(torch.tensor(50.0 / c, dtype=F64), c)) - 1.0 / c) < 1e-15


def test_coefficient_net_is_eqs_18_to_20_with_scalings():
    """y = out_scale (sum_j LW_j S(sum_i IW_ij u_i / in_scale + bi_j) + bo), written out per neuron."""
    torch.manual_seed(4)
    net = CoefficientNet(2, 6, 1.7, 0.05, 3.0).double()
    u = torch.randn(50, 2, dtype=F64) * 0.05
    IW, bi = net.hidden_layer.weight.detach().numpy(), net.hidden_layer.bias.detach().numpy()
    LW, bo = net.output_layer.weight.detach().numpy()[0], float(net.output_layer.bias.detach())
    # the scales as stored (float32-rounded, see test_scale_buffers_keep_float64_values)
    in_s, out_s = float(net.in_scale), float(net.out_scale)
    assert in_s == pytest.approx(0.05, rel=1e-7) and out_s == 3.0
    ref = np.zeros(50)
    for k in range(50):
        s = 0.0
        for j in range(6):
            x = IW[j, 0] * u[k, 0].item() / in_s + IW[j, 1] * u[k, 1].item() / in_s + bi[j]
            s += LW[j] * (1 / 1.7) * (1 - math.exp(-2 * 1.7 * x)) / (1 + math.exp(-2 * 1.7 * x))
        ref[k] = out_s * (s + bo)
    got = net(u).detach().numpy()
    assert np.max(np.abs(got - ref)) <= 1e-13 * np.max(np.abs(ref))


def test_scale_buffers_keep_float64_values():
    p = params.LuGre(sigma1=math.sqrt(1e5))  # not a float32 number
    model = LuGreMBNN(MBNNConfig(v_scale=0.05, residual=False), p, T, True)
    assert float(model.sigma1) == p.sigma1
    assert float(model.theta_nn.in_scale) == 0.05


# ----------------------------------------------------------------------------------------------------
# b. fast path == reference loop (cost and gradients), and an independent numpy cost
# ----------------------------------------------------------------------------------------------------
def numpy_cost(model: LuGreMBNN, nominal: params.Stage, rec: R.Records) -> float:
    """Eq 25 over the window, (mm/s)^2, from the compiled MBNN kernel and the nominal plant written out.

    Nominal plant J dv/dt = u - B v, force held over a sample: v(k+1) = a v(k) + b f(k),
    a = exp(-B T / J), b = (1 - a) / B. At the window start v_n = v_meas, afterwards
    v_n is driven by u - T_f_hat; T_f_hat is the MBNN on v_meas from sample 0 with z(-1) = 0,
    v(-1) = v(0), its nets' input advanced by model.input_lead samples: v + lead (v - v_prev).
    """
    arr = model.export()
    lead = arr["lead"]
    a = math.exp(-nominal.B * T / nominal.J)
    b = (1.0 - a) / nominal.B
    u, vm = rec.u.numpy(), rec.v_meas.numpy()
    total, count = 0.0, 0
    for row in range(u.shape[0]):
        z, v_prev, v_prev2 = 0.0, vm[row, 0], vm[row, 0]
        tf = np.zeros(u.shape[1])
        for k in range(u.shape[1]):
            v_in, v_in_prev = vm[row, k] + lead * (vm[row, k] - v_prev), v_prev + lead * (v_prev - v_prev2)
            tf[k], z = _kernels.mbnn_step(arr["W1"], arr["b1"], arr["w2"], arr["b2"], arr["scale"], arr["c"],
                                          arr["sigma1"], arr["prior"], v_in, v_in_prev, z)
            v_prev2, v_prev = v_prev, vm[row, k]
        s = int(rec.start[row])
        vn = vm[row, s]
        # with a sensor model: the alpha-beta filter (its update written out) on the nominal position,
        # settled at the start on v_meas (tracking a ramp exactly: x_hat = x, v_hat = v_meas(start))
        x = xh = 0.0
        vh = vn
        for k in range(s, u.shape[1]):
            total += ((vn if rec.sensor_pole is None else vh) - vm[row, k]) ** 2
            count += 1
            f = u[row, k] - tf[k]
            # exact position increment over the sample: integral of f/B + (vn - f/B) exp(-B t / J)
            x += T * f / nominal.B + (vn - f / nominal.B) * nominal.J / nominal.B * (1.0 - a)
            vn = a * vn + b * f
            if rec.sensor_pole is not None:
                lam = rec.sensor_pole
                alpha, beta = 1.0 - lam * lam, (1.0 - lam) ** 2
                xp = xh + T * vh
                xh, vh = xp + alpha * (x - xp), vh + beta / T * (x - xp)
    return 0.5 * MM2 * total / count


SENSED_LEAD = pytest.mark.parametrize("sensed, lead", ((False, 0.0), (True, 0.0), (True, 0.5)),
                                      ids=("plain", "alpha_beta", "alpha_beta_lead"))


@SENSED_LEAD
@pytest.mark.parametrize("which", ("start", "reverse", "sliding"))
def test_cost_and_gradients_fast_path_equal_step_loop(which, sensed, lead, fitted, nominal, records):
    """Also with the alpha-beta sensor model (region.nominal_sensor), against the filter written out,
    and with an input lead (model.input_lead)."""
    rec = records[which]
    if sensed:
        rec = replace(rec, sensor_pole=alpha_beta_pole(Sensors().filter_bandwidth_hz, T))
    model = _perturbed(fitted[which == "start"][0], seed=11)
    model.cfg = replace(model.cfg, input_lead=lead)
    costs, grads = {}, {}
    for method in ("scan", "loop", "step"):
        model.zero_grad()
        e = objective.cost(model, nominal, rec, method)
        costs[method] = float(e)
        grads[method] = [g.clone() for g in torch.autograd.grad(e, list(model.parameters()))]
    ref = numpy_cost(model, nominal, rec)
    assert costs["step"] > 1e-3  # a real, nonzero cost (mm/s)^2
    assert abs(costs["step"] - ref) <= 1e-10 * ref, (costs, ref)
    for method in ("scan", "loop"):
        assert abs(costs[method] - costs["step"]) <= 1e-10 * costs["step"], (method, costs)
        for (name, _), g, g_ref in zip(model.named_parameters(), grads[method], grads["step"]):
            scale = float(g_ref.abs().max())
            assert scale > 0, name
            err = float((g - g_ref).abs().max()) / scale
            assert err <= 1e-10, (method, name, err)


def test_floor_cost_is_zero_with_an_exact_sensor_and_lower_with_the_sensor_model(loop):
    """floor_cost: the true J, B and the force the stage felt reproduce the true velocity exactly, so
    with an exact sensor it is zero to rounding; with the paper's sensor it is the filter's (and the
    encoder's) share, which the alpha-beta sensor model removes most of."""
    region = R.RegionConfig.preset("reverse", n_train=2, duration=0.4, frequency_hz=(3.0, 5.0),
                                   window="after_first_peak", nominal_sensor="none", amplitude_mm_s=(25.0, 40.0))
    true = params.drifted_table1()
    exact = replace(loop, sensors=Sensors(estimator="true", quantization=False)).validate()
    assert objective.floor_cost(true, R.record(exact, region), T) < 1e-20
    plain = objective.floor_cost(true, R.record(loop, region), T)
    sensed = objective.floor_cost(true, R.record(loop, replace(region, nominal_sensor="alpha_beta")), T)
    assert plain > 1e-3 and sensed < 0.3 * plain, (plain, sensed)


def test_cost_window_excludes_samples_before_start(fitted, nominal, rec_reverse):
    """The window start matters, and the force u before it does not enter the cost (v_n restarts there)."""
    model = fitted[False][0]
    rec = rec_reverse
    e = float(objective.cost(model, nominal, rec))
    # moving the window start changes the cost: the window is really used
    rec0 = _hand_records(rec, start=[0, 0])
    assert abs(float(objective.cost(model, nominal, rec0)) - e) > 1e-3 * e
    # u before the window start does not enter (v_n restarts at v_meas(start)); T_f there still runs z
    rec_u = _hand_records(rec)
    rec_u.u[:, : int(rec.start.min())] += 100.0
    assert float(objective.cost(model, nominal, rec_u)) == pytest.approx(e, rel=1e-13)


# ----------------------------------------------------------------------------------------------------
# c. gradcheck on a short unrolled record w.r.t. every model parameter
# ----------------------------------------------------------------------------------------------------
class _CostOf(torch.nn.Module):
    def __init__(self, model, nominal, rec, method):
        super().__init__()
        self.model, self.nominal, self.rec, self.method = model, nominal, rec, method

    def forward(self):
        return objective.cost(self.model, self.nominal, self.rec, self.method)


def _segment(rec: R.Records, k0: int, n: int, start: int, label: str) -> R.Records:
    sl = slice(k0, k0 + n)
    return R.Records(rec.u[:1, sl].clone(), rec.v_meas[:1, sl].clone(), rec.v[:1, sl].clone(),
                            rec.friction[:1, sl].clone(), torch.tensor([start]), [label])


@pytest.mark.parametrize("segment", ("presliding reversal", "break-away"))
@pytest.mark.parametrize("method", ("step", "scan"))
def test_gradcheck_cost_wrt_all_parameters(method, segment, fitted, nominal, rec_reverse, rec_sliding):
    """1 command x 20 samples, window from sample 4, every parameter of the model as a gradcheck input."""
    model = _perturbed(fitted[False][0], seed=5)
    if segment == "presliding reversal":  # the measured velocity changes sign
        k0 = int((rec_reverse.v_meas[0, 100:] < 0).nonzero()[0]) + 100 - 10
        rec = _segment(rec_reverse, k0, 20, 4, segment)
        assert rec.v_meas.min() < 0 < rec.v_meas.max()
    else:  # the stage breaks away: |v_meas| rises through mm/s
        k0 = int((rec_sliding.v_meas[0].abs() > 2e-3).nonzero()[0]) - 10
        rec = _segment(rec_sliding, k0, 20, 4, segment)
        assert float(rec.v_meas.abs().max()) > 4e-3
    wrapper = _CostOf(model, nominal, rec, method)
    names = [f"model.{n}" for n, _ in model.named_parameters()]
    values = tuple(p.detach().clone().requires_grad_(True) for p in model.parameters())
    assert len(values) == 3 * 4 + 1  # three nets x (IW, bi, LW, bo) + sigma1 gain

    def f(*ps):
        return functional_call(wrapper, dict(zip(names, ps)), ())

    assert float(f(*values)) > 0
    assert torch.autograd.gradcheck(f, values, eps=1e-7, atol=1e-6, rtol=1e-5)


def test_gradcheck_forward_friction(fitted):
    """T_f and z of ``forward`` (scan) w.r.t. every parameter and the input velocities."""
    model = _perturbed(fitted[True][0], seed=6)
    v = torch.tensor([[0.0, 1e-4, 5e-4, 2e-3, 6e-3, 1.2e-2, 2e-2, 2.5e-2, 2.2e-2, 1e-2, -3e-3, -1.5e-2]], dtype=F64)
    names = [n for n, _ in model.named_parameters()]
    values = tuple(p.detach().clone().requires_grad_(True) for p in model.parameters())

    def f(v_in, *ps):
        tf, z = functional_call(model, dict(zip(names, ps)), (v_in,))
        return tf / 100.0, z * 1e6  # N/100 and micrometres: O(1) outputs for gradcheck's absolute tolerance

    inputs = (v.clone().requires_grad_(True),) + values
    assert torch.autograd.gradcheck(f, inputs, eps=1e-8, atol=1e-5, rtol=1e-4)


# ----------------------------------------------------------------------------------------------------
# d. the paper's hand-derived single-step gradients, eqs 26-37
# ----------------------------------------------------------------------------------------------------
def _net_numpy(net: CoefficientNet):
    return (net.hidden_layer.weight.detach().numpy().copy(), net.hidden_layer.bias.detach().numpy().copy(),
            net.output_layer.weight.detach().numpy()[0].copy(), float(net.output_layer.bias),
            float(net.in_scale), float(net.out_scale), float(net.c))


def paper_dTf_dw(model: LuGreMBNN, v: float, v_prev: float, z_prev: float):
    """dT_f(k)/dw for one step, eqs 26-37 written out with this code's scalings.

    The net j-th neuron: pre_j = sum_i IW_ji u_i / in_scale + bi_j, S_j = tanh(c pre_j)/c (eq 41),
    S'_j = 1 - tanh(c pre_j)^2; y = out_scale (sum_j LW_j S_j + bo) (eqs 18-20).
    Block outputs (eqs 21-24): p_n1 = v_k + v_{k-1}, p_n2 = z(k-1), SN = z(k) = B_n1 + B_n2,
    p_n3 = z(k), B_n3 = p_n3 y_n3, T_f = B_n3 + sigma_f v_k.

    Chains of eqs 26-37 (the paper's dE/dw without the factor dE/dT_f, see the test's docstring):
      net 1 (theta):  dT_f/dLW1_j = y_n3 p_n1 out1 S1_j           (eq 27)
                      dT_f/dIW1_j = y_n3 p_n1 out1 LW1_j S1'_j u_n1/in1   (eq 28, first)
                      dT_f/dbo_n1 = y_n3 p_n1 out1                (eq 28, second)
                      dT_f/dbi_j  = y_n3 p_n1 out1 LW1_j S1'_j     (eq 29)
      net 2 (varphi): the same with p_n2 and the two inputs u_n2 = (v_k, v_{k-1})  (eqs 30-33)
      net 3 (phi):    dT_f/dLW3_j = p_n3 out3 S3_j, dIW3_j: p_n3 out3 LW3_j S3'_j u_n3/in3,
                      dbo_n3: p_n3 out3, dbi_j: p_n3 out3 LW3_j S3'_j          (eqs 34-37)
      sigma_f = sigma1_nominal * gain: dT_f/dgain = sigma1_nominal v_k.
    Where the varphi net's output lies below -1 the code clips it (eq 16's lower bound), and its chain is zero.
    Returns ({parameter name: array of its shape}, T_f, z(k)).
    """
    def features(u, sin, net):  # the net's input: u / in_scale, and |u / in_scale| with abs_input
        x = np.asarray(u) / sin
        return np.concatenate([x, np.abs(x)]) if net.abs_input else x

    def forward(weights, u, net):
        IW, bi, LW, bo, sin, sout, c = weights
        pre = IW @ features(u, sin, net) + bi
        S = np.tanh(c * pre) / c
        dS = 1.0 - np.tanh(c * pre) ** 2
        return sout * (LW @ S + bo), S, dS

    n1, n2, n3 = (_net_numpy(n) for n in (model.theta_nn, model.varphi_nn, model.phi_nn))
    u1, u2, u3 = [v], [v, v_prev], [v]
    y1, S1, dS1 = forward(n1, u1, model.theta_nn)
    y2, S2, dS2 = forward(n2, u2, model.varphi_nn)
    y3, S3, dS3 = forward(n3, u3, model.phi_nn)
    p1, p2 = v + v_prev, z_prev
    clipped = y2 < -1.0  # the code keeps varphi at or above eq 16's lower bound; its chain is zero where clipped
    y2 = max(-1.0, y2)
    z = y2 * p2 + y1 * p1  # SN, eq 15
    p3 = z
    sigma1 = float(model.sigma1)
    tf = y3 * p3 + sigma1 * v  # eq 24
    out = {}
    for key, (IW, bi, LW, bo, sin, sout, c), u, S, dS, outer in (
        ("theta_nn", n1, u1, S1, dS1, y3 * p1),
        ("varphi_nn", n2, u2, S2, dS2, 0.0 if clipped else y3 * p2),
        ("phi_nn", n3, u3, S3, dS3, p3),
    ):
        x = features(u, sin, getattr(model, key))
        out[f"{key}.output_layer.weight"] = (outer * sout * S)[None, :]
        out[f"{key}.output_layer.bias"] = np.array([outer * sout])
        out[f"{key}.hidden_layer.bias"] = outer * sout * LW * dS
        out[f"{key}.hidden_layer.weight"] = (outer * sout * LW * dS)[:, None] * x[None, :]
    out["sigma1_gain"] = np.array(float(model.sigma1_nominal) * v)
    return out, tf, z


POINTS = (  # (v_k, v_{k-1}, z(k-1)): sliding forward, presliding near zero, reversing
    (0.021, 0.0205, 4.5e-6),
    (2e-4, 1.5e-4, 1e-7),
    (-3e-3, -2.6e-3, 2e-6),
)


@pytest.mark.parametrize("init", ("fitted", "random"))
@pytest.mark.parametrize("point", POINTS)
def test_single_step_gradients_equal_paper_eqs_26_37(point, init, fitted):
    """Autograd of T_f from LuGreMBNN.step equals the paper's chains (eqs 26-37) per weight.

    Conventions where the paper differs from the code (the test uses the code's):
    - the paper writes S1_j in the IW and bi equations (28, 29, 31, 33, 35, 37)
      where the derivative S1_j' = 1 - tanh(c x)^2 of the activation is meant;
      its "IW1_j1" of eq 27 is the output weight LW1_j;
    - our nets divide the input by in_scale and multiply the output by out_scale
      (buffers), which enter the chains as written in ``paper_dTf_dw``;
    - the fitted model's nets also take |u| as input (abs_input, the default), the random one
      is the paper's literal architecture (inputs u only).
    """
    v, v_prev, z_prev = point
    plain = MBNNConfig(hidden=7, hidden_varphi=4, c=1.6, abs_input=False, residual=False)
    model = fitted[True][0] if init == "fitted" else LuGreMBNN(plain, params.LuGre(), T, True)
    if init == "random":
        model.reset_random(21)
    ref, tf_ref, z_ref = paper_dTf_dw(model, v, v_prev, z_prev)
    tv = lambda x: torch.tensor(x, dtype=F64)  # noqa: E731
    tf, z = model.step(tv(v), tv(v_prev), tv(z_prev))
    assert float(tf) == pytest.approx(tf_ref, rel=1e-12, abs=0.0)
    assert float(z) == pytest.approx(z_ref, rel=1e-12, abs=0.0)
    names = [n for n, _ in model.named_parameters()]
    assert sorted(names) == sorted(ref)
    grads = torch.autograd.grad(tf, list(model.parameters()))
    for name, g in zip(names, grads):
        r = ref[name]
        assert g.shape == r.shape, name
        scale = float(np.max(np.abs(r)))  # 0 for the varphi net where its output is clipped: g must be 0 too
        err = float(np.max(np.abs(g.numpy() - r))) / scale if scale else float(np.max(np.abs(g.numpy())))
        assert err <= 1e-12, (name, err)


def test_single_step_cost_gradient_is_minus_e_b_dTf_dw(fitted, nominal):
    """One step of the nominal plant: dE/dw = e (-b) dT_f/dw (eqs 25-37 with the plant gain kept).

    Here v_n(k+1) = a v_n(k) + b (u(k) - T_f(k)), a = exp(-B T/J), b = (1 - a)/B (the nominal plant
    1/(Js+B), exactly discretized for the held force), E = 1/2 e^2, e = v_n(k+1) - v(k+1).
    Where the paper's conventions differ:
    - sign: the paper's factor -e in eqs 27-37 is dE/de (= e) times du/dIY_n = -1 (the estimate is
      subtracted from the plant input in Fig. 5) with de/dv = +1; the same sign as ours;
    - gain: the paper sets the plant gain dv/du to 1; here it is b = (1 - e^{-BT/J})/B ~ T/J > 0,
      so the paper's gradient is ours divided by b (a positive factor absorbed into eta of eq 38);
    - recurrence: the paper's chains treat z(k-1) as a constant (one-step, truncated gradient); that
      is exact for this single step, while objective.cost backpropagates through the whole z
      recurrence (so on longer records the two differ by phi varphi dz(k-1)/dw);
    - units: objective.cost is in (mm/s)^2 (factor MM2) and averages over the window.
    Checked on objective.cost for a 2-sample record (window from 0; v_n(0) = v_meas(0) gives a zero
    residual at k = 0, so cost = MM2/2 * e(1)^2 / 2), and on E built from LuGreMBNN.step with z(k-1) != 0.
    """
    model = _perturbed(fitted[True][0], seed=8)
    a = math.exp(-nominal.B * T / nominal.J)
    b = (1.0 - a) / nominal.B
    v0, v1, u0 = 0.012, 0.0123, 40.0
    rec = R.Records(torch.tensor([[u0, 0.0]], dtype=F64), torch.tensor([[v0, v1]], dtype=F64),
                           torch.zeros(1, 2, dtype=F64), torch.zeros(1, 2, dtype=F64), torch.tensor([0]), ["2"])
    # sample 0: v_{-1} = v_0, z(-1) = 0, so p_n2 = 0 and the varphi net gets no gradient (eqs 30-33)
    ref, tf0, _ = paper_dTf_dw(model, v0, v0, 0.0)
    e1 = a * v0 + b * (u0 - tf0) - v1
    for method in ("scan", "step"):
        cost = objective.cost(model, nominal, rec, method)
        assert float(cost) == pytest.approx(0.5 * MM2 * e1 ** 2 / 2, rel=1e-12)
        grads = torch.autograd.grad(cost, list(model.parameters()))
        for (name, _), g in zip(model.named_parameters(), grads):
            r = 0.5 * MM2 * e1 * (-b) * ref[name]
            if name.startswith("varphi_nn"):
                assert not r.any() and not g.any(), name
                continue
            err = float(np.max(np.abs(g.numpy() - r))) / float(np.max(np.abs(r)))
            assert err <= 1e-10, (method, name, err)
    # the general step with z(k-1) != 0 (every net has a gradient), E from LuGreMBNN.step
    v, v_prev, z_prev, u, v_next = 0.012, 0.0118, 3e-6, 40.0, 0.0121
    ref, tf_ref, _ = paper_dTf_dw(model, v, v_prev, z_prev)
    tv = lambda x: torch.tensor(x, dtype=F64)  # noqa: E731
    tf, _ = model.step(tv(v), tv(v_prev), tv(z_prev))
    e = a * v + b * (u - tf) - v_next
    E = 0.5 * e ** 2
    grads = torch.autograd.grad(E, list(model.parameters()))
    e_ref = a * v + b * (u - tf_ref) - v_next
    for (name, _), g in zip(model.named_parameters(), grads):
        r = e_ref * (-b) * ref[name]
        err = float(np.max(np.abs(g.numpy() - r))) / float(np.max(np.abs(r)))
        assert err <= 1e-10, (name, err)


# ----------------------------------------------------------------------------------------------------
# e. residuals and their Jacobian (Levenberg-Marquardt)
# ----------------------------------------------------------------------------------------------------
@SENSED_LEAD
@pytest.mark.parametrize("which", ("reverse", "sliding"))
def test_residual_jacobian_matches_cost_and_gradient(which, sensed, lead, fitted, nominal, records):
    """(r, J): 1/2 mean r^2 = cost, J^T r / M = grad cost, columns of J = central differences of r."""
    model = _perturbed(fitted[False][0], seed=9)
    model.cfg = replace(model.cfg, input_lead=lead)
    n = 400 if which == "reverse" else 800
    rec = _hand_records(records[which], n=n)
    if sensed:
        rec = replace(rec, sensor_pole=alpha_beta_pole(Sensors().filter_bandwidth_hz, T))
    assert (rec.start > 0).all() and (rec.start < n).all()
    r, J = objective.residual_jacobian(model, nominal, rec)
    P = sum(p.numel() for p in model.parameters())
    M = int(sum(n - s for s in rec.start.tolist()))
    assert r.shape == (M,) and J.shape == (M, P)
    cost = objective.cost(model, nominal, rec)
    assert float(0.5 * (r ** 2).mean()) == pytest.approx(float(cost), rel=1e-12)
    g = _flat_grad(model, cost)
    err = float((J.T @ r / M - g).abs().max() / g.abs().max())
    assert err <= 1e-9, err
    # columns of J: central finite differences of r, one parameter of each tensor
    params_list = list(model.parameters())
    for i, p in enumerate(params_list):
        col0 = sum(q.numel() for q in params_list[:i])
        flat_index = int(p.detach().abs().reshape(-1).argmax())  # the largest entry: a nonzero column
        h = 1e-6 * max(1.0, float(p.detach().reshape(-1)[flat_index].abs()))
        rs = []
        for sign in (1.0, -1.0):
            with torch.no_grad():
                p.view(-1)[flat_index] += sign * h
            rs.append(objective.residual_jacobian(model, nominal, rec)[0])
            with torch.no_grad():
                p.view(-1)[flat_index] -= sign * h
        fd = (rs[0] - rs[1]) / (2 * h)
        col = J[:, col0 + flat_index]
        assert float(col.abs().max()) > 0
        err = float((col - fd).abs().max() / col.abs().max())
        assert err <= 1e-5, (i, err)


@pytest.mark.parametrize("residual", (False, True))
def test_features_first_layout_changes_no_number(residual, fitted, nominal, rec_sliding, monkeypatch):
    """Long records take CoefficientNet's features-first path: the cost, its gradient and the LM
    residuals and Jacobian equal those of the plain layout (forced for every size here)."""
    if residual:
        model = _residual_model(MBNNConfig(residual=True), nominal, params.drifted_table1().friction, False, seed=4)
    else:
        model = _perturbed(fitted[False][0], seed=5)

    def run(threshold):
        monkeypatch.setattr(CoefficientNet, "FEATURES_FIRST_MIN", threshold)
        cost = objective.cost(model, nominal, rec_sliding)
        r, J = objective.residual_jacobian(model, nominal, rec_sliding)
        return float(cost), _flat_grad(model, cost), r, J

    plain, first = run(10 ** 9), run(0)
    assert first[0] == pytest.approx(plain[0], rel=1e-12)
    for x, y in zip(first[1:], plain[1:]):
        assert float((x - y).abs().max()) <= 1e-11 * float(y.abs().max())


@pytest.mark.parametrize("kwargs", ({}, {"hidden_theta": 3, "hidden_varphi": 7, "c": 2.5},
                                    {"abs_input": False, "residual": False, "init": "random", "c": 0.5}),
                         ids=("default", "unequal_sizes_c", "plain_no_abs"))
def test_stacked_map_equals_the_three_nets(kwargs, nominal, monkeypatch):
    """LuGreMBNN._stacked_maps (one map for the three nets, on long records): the coefficients and their
    gradients equal each CoefficientNet's own (eqs 18-20), also for unequal hidden sizes (zero-padded
    rows), another eq 41 constant c and nets without |v| inputs."""
    model = LuGreMBNN(MBNNConfig(**kwargs), nominal.friction, T, stribeck=True)
    model.reset_random(3)
    g = torch.Generator().manual_seed(8)
    v = 0.03 * torch.randn(3, 500, generator=g, dtype=F64)
    v_prev = v + 1e-4 * torch.randn(v.shape, generator=g, dtype=F64)
    w = torch.randn(3, 3, 500, generator=g, dtype=F64)

    def run(threshold):
        monkeypatch.setattr(CoefficientNet, "FEATURES_FIRST_MIN", threshold)
        inp = model._prepare(v, v_prev)
        assert (inp.features is None) == (threshold > v.numel())
        coefs = model._coefficients_of(inp)
        loss = sum((wi * c / c.detach().abs().max()).sum() for wi, c in zip(w, coefs))
        nets = [p for name, p in model.named_parameters() if name != "sigma1_gain"]  # not in the coefficients
        return coefs, torch.cat([gr.reshape(-1) for gr in torch.autograd.grad(loss, nets)])

    (per_net, g_per_net), (stacked, g_stacked) = run(10 ** 9), run(0)
    for x, y in zip(stacked, per_net):
        assert float((x - y).abs().max()) <= 1e-13 * float(y.abs().max())
    assert float((g_stacked - g_per_net).abs().max()) <= 1e-12 * float(g_per_net.abs().max())


def test_forward_keeps_the_record_constant_inputs_per_record_and_key(nominal, rec_sliding):
    """forward keeps the prepared inputs (features, prior) of the last record: the same tensor reuses them;
    a new prior, a new input lead, an in-place change of the record or another tensor recompute them; the
    cost on kept inputs equals the cost on freshly prepared ones."""
    rec = _hand_records(rec_sliding)
    model = _residual_model(MBNNConfig(), nominal, params.drifted_table1().friction, False, seed=2)
    first = model._inputs(rec.v_meas)
    assert model._inputs(rec.v_meas) is first
    nominal_plant = plant.NominalPlant(nominal.J, nominal.B, T)

    def fresh_cost():  # inputs prepared anew from v_meas
        v = model._input_velocity(rec.v_meas)
        friction_hat, _ = model._friction_of(model._prepare(v, previous(v)))
        return float(objective._window_cost(objective._nominal_velocity(rec.u - friction_hat, rec, nominal_plant), rec))

    assert float(objective.cost(model, nominal, rec)) == pytest.approx(fresh_cost(), rel=1e-14)
    model.use_prior(replace(params.drifted_table1().friction, Fc=20.0))  # another prior: other coefficients
    assert model._inputs(rec.v_meas) is not first
    assert float(objective.cost(model, nominal, rec)) == pytest.approx(fresh_cost(), rel=1e-14)
    model.cfg = replace(model.cfg, input_lead=1.5)
    second = model._inputs(rec.v_meas)
    assert float((second.v - first.v).abs().max()) > 0
    assert float(objective.cost(model, nominal, rec)) == pytest.approx(fresh_cost(), rel=1e-14)
    assert model._inputs(rec.v_meas.clone()) is not second  # another record computes its own
    third = model._inputs(rec.v_meas)
    rec.v_meas.mul_(1.0)  # modified in place: recomputed
    assert model._inputs(rec.v_meas) is not third


def _residuals_reference(model, nominal, rec):
    """(v_n - v_meas) in mm/s over the window: LuGreMBNN.step per sample on the nets' input (v_meas advanced
    by model.input_lead samples, written out), the nominal plant written out."""
    a = math.exp(-nominal.B * T / nominal.J)
    b = (1.0 - a) / nominal.B
    lead = model.cfg.input_lead
    out = []
    for row in range(rec.u.shape[0]):
        v = rec.v_meas[row]
        v_in = [v[k] + lead * (v[k] - v[max(k - 1, 0)]) for k in range(v.shape[0])]
        z, v_prev, tfs = torch.zeros((), dtype=F64), v_in[0], []
        for k in range(v.shape[0]):
            tf, z = model.step(v_in[k], v_prev, z)
            v_prev = v_in[k]
            tfs.append(tf)
        s = int(rec.start[row])
        vn = v[s]
        for k in range(s, v.shape[0]):
            out.append((vn - v[k]) * 1e3)
            vn = a * vn + b * (rec.u[row, k] - tfs[k])
    return torch.stack(out)


@pytest.mark.parametrize("learn_sigma1, residual, span", ((True, False, False), (False, False, False),
                                                         (True, True, False), (True, True, True)))
def test_residual_jacobian_exact_on_tiny_record(learn_sigma1, residual, span, nominal, rec_reverse):
    """J against autograd's; with ``span`` the correction span and the rest speed lie within the record's speeds
    (both fades act)."""
    torch.manual_seed(2)
    cfg = MBNNConfig(hidden=4, hidden_phi=3, learn_sigma1=learn_sigma1, residual=residual)
    if residual:  # the prior (a constant of the coefficients) must not leak into J
        model = _residual_model(cfg, nominal, params.drifted_table1().friction, False, seed=3)
    else:
        model = LuGreMBNN(cfg, nominal.friction, T, False)
        model.fit_analytic(nominal.friction, iters=15)
        model = _perturbed(model, seed=3)
    rec = R.Records(rec_reverse.u[:, 120:150].clone(), rec_reverse.v_meas[:, 120:150].clone(),
                           rec_reverse.v[:, 120:150].clone(), rec_reverse.friction[:, 120:150].clone(),
                           torch.tensor([3, 11]), ["a", "b"])
    if span:
        peak = float(rec.v_meas.abs().max())
        model.set_correction_span(0.4 * peak)  # |v| from 0 to 2.5 span: all three parts of the weight
        w = correction_weight(model._input_velocity(rec.v_meas), 0.4 * peak)
        assert bool((w == 1).any() and (w == 0).any() and ((w > 0) & (w < 1)).any())
        model.set_rest_speed(0.15 * peak)  # varphi's rest weight: 0, its fade and 1 within the record
        vi = model._input_velocity(rec.v_meas)
        r = rest_weight(vi, 0.15 * peak)
        assert bool((r == 1).any() and (r == 0).any() and ((r > 0) & (r < 1)).any())
        with torch.no_grad():  # varphi above 1 (its upper clip, with a rest speed) in part of the record
            model.varphi_nn.output_layer.bias.add_(0.75 / float(model.varphi_nn.out_scale))
            varphi = model._coefficients(vi, previous(vi))[1]
            raw = model._unclipped_coefficients_of(model._prepare(vi, previous(vi)))[1]
        assert bool((raw > 1).any() and (varphi == 1).any() and (varphi < 1).any())
    r, J = objective.residual_jacobian(model, nominal, rec)
    names = [n for n, _ in model.named_parameters()]
    shapes = [p.shape for p in model.parameters()]
    sizes = [p.numel() for p in model.parameters()]
    assert J.shape == (27 + 19, sum(sizes)) and ("sigma1_gain" in names) == learn_sigma1
    flat0 = torch.cat([p.detach().reshape(-1) for p in model.parameters()])

    wrapper = _ResidualsOf(model, nominal, rec)

    def fn(flat):
        ps = {f"model.{n}": t.reshape(s) for n, t, s in zip(names, torch.split(flat, sizes), shapes)}
        return functional_call(wrapper, ps, ())

    r_ref = fn(flat0)
    J_ref = torch.autograd.functional.jacobian(fn, flat0)
    assert float((r - r_ref).abs().max()) <= 1e-12 * float(r_ref.abs().max())
    err = float((J - J_ref).abs().max() / J_ref.abs().max())
    assert err <= 1e-10, err
    # column by column as well (small columns are not hidden by the large ones)
    col_err = ((J - J_ref).abs().amax(0) / J_ref.abs().amax(0).clamp_min(1e-300))
    assert float(col_err.max()) <= 1e-9


class _ResidualsOf(torch.nn.Module):
    def __init__(self, model, nominal, rec):
        super().__init__()
        self.model, self.nominal, self.rec = model, nominal, rec

    def forward(self):
        return _residuals_reference(self.model, self.nominal, self.rec)


# ----------------------------------------------------------------------------------------------------
# f. per-sample step == whole-record forward
# ----------------------------------------------------------------------------------------------------
def test_step_loop_equals_forward(fitted, rec_start, rec_reverse, rec_sliding):
    model = _perturbed(fitted[True][0], seed=12)
    # (6, 400): starts, presliding reversals, break-away and sliding
    v = torch.cat([rec_start.v_meas, rec_reverse.v_meas[:, :400], rec_sliding.v_meas[:, 600:1000]])
    assert float(v.abs().max()) > 0.02
    z0 = torch.tensor([0.0, 1e-6, -2e-6, 5e-7, 0.0, 3e-6], dtype=F64)
    lead = model.cfg.input_lead
    assert lead > 0  # the default: the nets see v_meas advanced by lead samples
    with torch.no_grad():
        # reference: step written as a loop here on the nets' input, v(-1) = v(0)
        z, v_prev, fs, zs = z0.clone(), v[:, 0], [], []
        for k in range(v.shape[1]):
            v_in = v[:, k] + lead * (v[:, k] - v[:, max(k - 1, 0)])
            f, z = model.step(v_in, v_prev, z)
            v_prev = v_in
            fs.append(f), zs.append(z)
        f_ref, z_ref = torch.stack(fs, -1), torch.stack(zs, -1)
        for f, zz in (model(v, z0), model(v, z0, method="loop"), model(v, z0, method="step")):
            assert float((f - f_ref).abs().max()) <= 1e-12 * float(f_ref.abs().max())
            assert float((zz - z_ref).abs().max()) <= 1e-12 * float(z_ref.abs().max())
        # a scalar z0 and one record of shape (N,)
        f1, z1 = model(v[2], 0.0)
        f2, z2 = model(v[2], 0.0, method="step")
        assert float((f1 - f2).abs().max()) <= 1e-12 * float(f2.abs().max())
        assert float((z1 - z2).abs().max()) <= 1e-12 * float(z2.abs().max())
    assert float(f_ref.abs().max()) > 1.0  # newtons: a real friction estimate


# ----------------------------------------------------------------------------------------------------
# g. export to the compiled closed-loop kernel
# ----------------------------------------------------------------------------------------------------


def test_checkpoint_from_before_the_input_lead_loads_without_one(nominal):
    """A checkpoint whose model config has no input_lead (stop 7 and earlier) was trained on v_meas itself."""
    from dataclasses import asdict

    from lugre_torch.learning.checkpoint import model_from_checkpoint

    model = LuGreMBNN(MBNNConfig(hidden=4), nominal.friction, T, False)
    old = {k: v for k, v in asdict(model.cfg).items() if k not in ("input_lead", "identify_plant")}
    ck = {"model": old, "nominal_friction": asdict(nominal.friction), "dt": T, "region": "reverse",
          "state_dict": model.state_dict()}
    assert model_from_checkpoint(ck).cfg.input_lead == 0.0
    assert model_from_checkpoint({**ck, "model": asdict(model.cfg)}).cfg.input_lead == 0.5  # the default now


# ----------------------------------------------------------------------------------------------------
# h. analytic initialization and configuration errors
# ----------------------------------------------------------------------------------------------------
def analytic_coefficients(v: np.ndarray, v_prev: np.ndarray, p: params.LuGre, stribeck: bool):
    """Eqs 17, 16, 14 written out: a(v) = sigma0 |v| / g(v), g = eq 6 (or Fc without Stribeck)."""
    def g(x):
        return p.Fc + (p.Fs - p.Fc) * np.exp(-((np.abs(x) / p.vs) ** p.stribeck_exponent)) if stribeck else p.Fc + 0 * x

    theta = (T / 2) / (1 + T / 2 * np.abs(v) / g(v) * p.sigma0)
    varphi = (1 - T / 2 * np.abs(v_prev) / g(v_prev) * p.sigma0) / (1 + T / 2 * np.abs(v) / g(v) * p.sigma0)
    phi = p.sigma0 * (1 - np.abs(v) / g(v) * p.sigma1)
    return theta, varphi, phi


@pytest.mark.parametrize("stribeck", (True, False))
def test_fit_analytic_matches_coefficient_functions(stribeck, fitted, nominal):
    """Each net within 1 % RMS of full scale (max |target|) of eqs 17, 16, 14 on a grid inside v_max."""
    model, report = fitted[stribeck]
    p = nominal.friction
    v = np.linspace(-0.095, 0.095, 381)
    # the library's bilinear_coefficients agrees with the equations written out here
    for dv in (0.0, 1.3e-3):
        ours = analytic_coefficients(v, v + dv, p, stribeck)
        lib = friction.bilinear_coefficients(torch.from_numpy(v), torch.from_numpy(v + dv), T, p, stribeck)
        for x, y in zip(ours, lib):
            assert np.max(np.abs(x - y.numpy())) <= 1e-12 * np.max(np.abs(x))
    worst = {}
    for dv in (0.0, 1e-3, -1.5e-3):  # v_{k-1} - v_k within the fit's dv_max = 2 mm/s
        targets = analytic_coefficients(v, v + dv, p, stribeck)
        with torch.no_grad():
            nets = model._coefficients(torch.from_numpy(v), torch.from_numpy(v + dv))
        for name, y, tgt in zip(("theta", "varphi", "phi"), nets, targets):
            rel = float(np.sqrt(np.mean((y.numpy() - tgt) ** 2)) / np.max(np.abs(tgt)))
            worst[name] = max(worst.get(name, 0.0), rel)
    assert max(worst.values()) < 0.01, worst
    assert set(report) == {"theta", "varphi", "phi"} and max(report.values()) < 0.01
    # the init is far better than the random init it replaces
    rand = LuGreMBNN(MBNNConfig(residual=False), p, T, stribeck)
    rand.reset_random(0)
    with torch.no_grad():
        y = rand._coefficients(torch.from_numpy(v), torch.from_numpy(v))[2].numpy()
    assert np.sqrt(np.mean((y - analytic_coefficients(v, v, p, stribeck)[2]) ** 2)) / p.sigma0 > 0.1


@pytest.mark.parametrize("kwargs, field", [
    (dict(hidden=0), "model.hidden"),
    (dict(hidden=-3), "model.hidden"),
    (dict(hidden=2.5), "model.hidden"),
    (dict(hidden_varphi=-2), "model.hidden_varphi"),
    (dict(c=0.0), "model.c"),
    (dict(c=-1.0), "model.c"),
    (dict(c=float("nan")), "model.c"),
    (dict(init="xavier"), "model.init"),
    (dict(v_scale=0.0), "model.v_scale"),
    (dict(input_lead=-0.5), "model.input_lead"),
    (dict(input_lead=5.0), "model.input_lead"),
    (dict(input_lead=float("nan")), "model.input_lead"),
])
def test_mbnn_config_rejects_bad_values(kwargs, field):
    with pytest.raises(ConfigError, match=rf"^{field.replace('.', '[.]')}: must be"):
        MBNNConfig(**kwargs).validate()
    with pytest.raises(ConfigError, match=rf"^{field.replace('.', '[.]')}:"):
        LuGreMBNN(MBNNConfig(**kwargs), params.LuGre(), T, True)
    assert MBNNConfig().validate() is not None  # the defaults are valid


def test_residual_needs_analytic_functions_to_correct():
    with pytest.raises(ConfigError, match=r"^model[.]residual: must be false with model[.]init=random"):
        MBNNConfig(residual=True, init="random").validate()
    assert MBNNConfig(residual=True, init="analytic").validate() is not None
    with pytest.raises(ConfigError, match=r"^model[.]residual:"):  # a plain MBNN has no prior to take
        LuGreMBNN(MBNNConfig(residual=False), params.LuGre(), T, True).use_prior(params.LuGre())


@pytest.mark.parametrize("stribeck", (True, False))
def test_residual_mbnn_at_zero_correction_is_the_analytic_model(stribeck, nominal, rec_start, rec_sliding):
    """use_prior: coefficients = eqs 17, 16, 14 written out (numpy), friction = eqs 15 and 13 unrolled."""
    prior = params.drifted_table1().friction
    model = LuGreMBNN(MBNNConfig(residual=True), nominal.friction, T, stribeck)
    model.use_prior(prior)
    assert float(model.sigma1) == pytest.approx(prior.sigma1, rel=1e-15)
    v = torch.cat([rec_start.v_meas, rec_sliding.v_meas[:, :400]])
    v_prev = torch.cat([v[:, :1], v[:, :-1]], 1)
    with torch.no_grad():
        coefs = model._coefficients(v, v_prev)
        f, _ = model._friction_of(model._prepare(v, previous(v)))  # forward on v_meas would first advance it by model.input_lead
    want = analytic_coefficients(v.numpy(), v_prev.numpy(), prior, stribeck)
    for got, ref in zip(coefs, want):
        assert np.max(np.abs(got.numpy() - ref)) <= 1e-12 * np.max(np.abs(ref))
    theta, varphi, phi = want
    vn, vpn = v.numpy(), v_prev.numpy()
    z, f_ref = np.zeros(v.shape[0]), np.zeros(v.shape)
    for k in range(v.shape[1]):
        z = varphi[:, k] * z + theta[:, k] * (vn[:, k] + vpn[:, k])
        f_ref[:, k] = phi[:, k] * z + prior.sigma1 * vn[:, k]
    assert np.max(np.abs(f.numpy() - f_ref)) <= 1e-9 * np.max(np.abs(f_ref))
    assert np.max(np.abs(f_ref)) > 10  # sliding friction, not a trivial record


def test_mbnn_config_rejects_zero_override():
    with pytest.raises(ConfigError, match=r"^model[.]hidden_varphi:"):
        MBNNConfig(hidden_varphi=0).validate()


# ----------------------------------------------------------------------------------------------------
# i. determinism
# ----------------------------------------------------------------------------------------------------
def test_reset_random_is_deterministic(nominal):
    cfg = MBNNConfig(hidden=6, hidden_theta=4)
    torch.manual_seed(1)
    m1 = LuGreMBNN(cfg, nominal.friction, T, True)
    torch.manual_seed(2)
    torch.randn(17)  # a different global RNG state before the reset
    m2 = LuGreMBNN(cfg, nominal.friction, T, True)
    before = {k: v.clone() for k, v in m2.state_dict().items()}
    m1.reset_random(7)
    m2.reset_random(7)
    s1, s2 = m1.state_dict(), m2.state_dict()
    assert s1.keys() == s2.keys()
    for k in s1:
        assert torch.equal(s1[k], s2[k]), k
    # the reset really draws new weights in every net, and another seed gives others
    for name in ("theta_nn", "varphi_nn", "phi_nn"):
        key = f"{name}.hidden_layer.weight"
        assert not torch.equal(before[key], s2[key]), name
    m2.reset_random(8)
    assert not torch.equal(m1.phi_nn.output_layer.weight, m2.phi_nn.output_layer.weight)
    # construction under the same torch seed is deterministic too
    torch.manual_seed(5)
    a = LuGreMBNN(cfg, nominal.friction, T, False).state_dict()
    torch.manual_seed(5)
    b = LuGreMBNN(cfg, nominal.friction, T, False).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("stribeck", (True, False))
def test_joint_refinement_matches_analytic_friction(stribeck, fitted, nominal):
    """The joint stage of fit_analytic, at its default 30 iterations, brings the MBNN's friction close to the
    analytic bilinear model.

    Reference: eqs 15 and 13 stepped by hand with friction.z_update_bilinear / bilinear_friction on
    a velocity record outside the teacher set (35 mm/s at 1.5 Hz, and 8 mm/s at 3 Hz), inside its range
    (0.9 v_max = 90 mm/s, 1 to 5 Hz). Guaranteed: Levenberg-Marquardt accepts only steps that lower the
    teacher set's cost. Expected: the held-out record's error is of the teacher set's size, and lower
    than the separate fits'. The bound of 1 N depends on where the per-net fits (LBFGS, sensitive to
    rounding) leave the nets, so it is checked where the pipeline stops, 30 iterations.
    """
    import copy

    p = nominal.friction
    separate, _ = fitted[stribeck]
    joint = copy.deepcopy(separate)
    report = joint.refine_friction(p)
    t = np.arange(1600) * T
    v = torch.from_numpy(np.stack([0.035 * np.sin(2 * np.pi * 1.5 * t), 0.008 * np.sin(2 * np.pi * 3.0 * t)]))
    z = torch.zeros(2, dtype=torch.float64)
    ref = []
    for k in range(v.shape[1]):
        vp = v[:, max(k - 1, 0)]
        z = friction.z_update_bilinear(z, v[:, k], vp, T, p, stribeck)
        ref.append(friction.bilinear_friction(z, v[:, k], T, p, stribeck))
    ref = torch.stack(ref, -1)
    with torch.no_grad():
        err_sep = float((separate(v)[0] - ref).pow(2).mean().sqrt())
        err_joint = float((joint(v)[0] - ref).pow(2).mean().sqrt())
    assert report["friction_rms_N"] < report["friction_rms_N_before_joint"]
    assert err_joint < err_sep, (err_joint, err_sep)
    # measured held-out / teacher RMS: 0.60 and 0.92; 0.9 to 1.3 with Stribeck from the per-net fits of seeds 1-5
    assert err_joint < 2.0 * report["friction_rms_N"], (err_joint, report)
    # N; measured 0.37 without and 0.66 with Stribeck (the separate fits: 0.57 and 4.4 N); with Stribeck from
    # the per-net fits of seeds 1-5: 0.30 to 0.37 N, and 0.41 to 1.25 N after 15 iterations
    assert err_joint < 1.0, (err_joint, err_sep)


def test_abs_input_fits_the_coefficient_functions_better(fitted, nominal):
    """The |v| input (the default) fits eqs 14, 16, 17 better than nets of v alone.

    Why it matters: the analytic functions depend on |v|, kinked at v = 0, where reversals happen.
    Measured relative RMS errors without Stribeck (theta, varphi, phi): 3.0e-3, 5.7e-3, 3.5e-3
    with v alone against 8.3e-4, 1.4e-3, 2.5e-4 with |v|.
    """
    _, with_abs = fitted[False]
    assert fitted[False][0].varphi_nn.abs_input  # the default
    torch.manual_seed(0)
    plain = LuGreMBNN(MBNNConfig(abs_input=False, residual=False), nominal.friction, T, False)
    without = plain.fit_analytic(nominal.friction, joint_iters=0)
    for name in ("theta", "varphi", "phi"):
        assert with_abs[name] < 0.5 * without[name], (name, with_abs[name], without[name])


@pytest.mark.parametrize("region", ("start", "reverse"))
def test_identify_lugre_recovers_the_drifted_plant(region, records, nominal):
    """init 'identified': LM on the cost (eq 25) over the analytic model's parameters finds the real plant's.

    Independent reference: the parameters the real plant simulates (params.drifted_table1: Fc +25 %,
    sigma0 -40 % from Table 1), which the learner never sees. Measured on these short records:
    Fc +2.5 % / -1.2 %, sigma0 -1.8 % / +0.6 % (start / reverse), the cost 2500x / 120x lower; on the
    full training sets Fc and sigma0 land within 0.6 % and 0.8 %.
    """
    rec = records[region]
    stribeck = region == "start"
    true = params.drifted_table1().friction
    identified, report = identify.identify_lugre(nominal, rec, T, stribeck)
    assert sorted(report["identified"]) == sorted(["Fc", "sigma0", "sigma1"] + (["Fs", "vs"] if stribeck else []))
    assert report["cost_identified_params"] < 0.01 * report["cost_nominal_params"]
    assert (identified.J, identified.B) == (nominal.J, nominal.B)  # without identify_plant: the config's
    p = identified.friction
    assert p.Fc == pytest.approx(true.Fc, rel=0.05)
    assert p.sigma0 == pytest.approx(true.sigma0, rel=0.05)
    assert p.Fs >= p.Fc  # the parametrization keeps g(v) >= Fc


def test_identify_lugre_without_sigma0_holds_it_at_the_nominal_and_fits_the_rest(records, nominal):
    """identify_sigma0=False: sigma0 is the nominal's exactly (not a parameter), the others are still fitted.
    Independent reference: the real plant's Coulomb level (params.drifted_table1, Fc +25 % from Table 1), which
    the fit must still find with sigma0 held 1/0.6 x too stiff, at a cost far below the nominal parameters'
    but above the fit with sigma0 free (one parameter fewer cannot do better)."""
    rec = records["reverse"]
    true = params.drifted_table1().friction
    free, r_free = identify.identify_lugre(nominal, rec, T, False)
    held, report = identify.identify_lugre(nominal, rec, T, False, identify_sigma0=False)
    assert sorted(report["identified"]) == ["Fc", "sigma1"]
    assert held.friction.sigma0 == nominal.friction.sigma0 != pytest.approx(true.sigma0, rel=0.2)
    assert held.friction.Fc == pytest.approx(true.Fc, rel=0.05)
    assert report["cost_identified_params"] < 0.1 * report["cost_nominal_params"]
    assert report["cost_identified_params"] >= r_free["cost_identified_params"] * (1 - 1e-9)


def test_identify_lugre_with_the_plant_recovers_the_drifted_mass_and_damping(records, nominal):
    """identify_plant: J and B of the nominal plant come out near the real plant's (J +1 %, B +3 % from Table 1),
    and the cost falls far below what the friction parameters alone reach. Measured on the 1-1.5 Hz sliding
    records: J +0.7 %, B +0.3 %, the cost 0.0312 -> 0.0023 (mm/s)^2. J is bounded at 4 %: the records are one draw of
    the encoder's phase, and across integrations that move single encoder counts (fixed 20 and 80 sub-steps, ros2 at
    tolerances 1 to 0.01) J came out 5.44-5.59 kg (B 114.2-115.6, Fc 16.25-16.30 N) with no trend."""
    rec = records["sliding"]
    real = params.drifted_table1()
    friction_only, r0 = identify.identify_lugre(nominal, rec, T, False)
    identified, report = identify.identify_lugre(nominal, rec, T, False, identify_plant=True)
    assert sorted(report["identified"]) == ["Fc", "sigma0", "sigma1"]  # the LuGre parameters; J, B apart
    assert report["identified_plant"] == {"J": identified.J, "B": identified.B}
    assert identified.J == pytest.approx(real.J, rel=0.04)
    assert identified.B == pytest.approx(real.B, rel=0.01)
    assert abs(identified.B - real.B) < 0.5 * abs(nominal.B - real.B)  # closer than Table 1's
    assert report["cost_identified_params"] < 0.2 * r0["cost_identified_params"]
    assert identified.friction.Fc == pytest.approx(real.friction.Fc, rel=0.05)


def test_measured_peak_is_the_stages_first_peak():
    """after_measured_peak: the largest v_meas within half a period after the command's peak, at most
    halfway to the record's end."""
    v = np.zeros(1000)
    v[200:260] = np.sin(np.linspace(0, np.pi, 60))  # the stage peaks at ~229, after a command peak at 100
    assert R.measured_peak(v, 100, 200) == 200 + int(np.argmax(v[200:260]))
    assert R.measured_peak(v, 100, 50) == 100  # beyond the search: the command's own peak (ties: first)
    v2 = np.arange(1000.0)  # rising to the end: stops halfway from the command peak to the end
    assert R.measured_peak(v2, 100, 2000) == (100 + 1000) // 2 - 1


def test_after_measured_peak_starts_where_the_stage_peaks(loop):
    """On a command the stuck stage follows late (4.9 Hz, 30 mm/s: it breaks away after the command's
    peak), the window starts at the stage's first peak: later than the command's, at a zero of its
    acceleration, and v_meas there is the record's largest in that half cycle."""
    region = R.RegionConfig.preset("reverse", n_train=1, n_heldout=1, duration=0.6, amplitude_mm_s=(30.0, 30.0),
                                   frequency_hz=(4.9, 4.9), window="after_measured_peak", nominal_sensor="none")
    cmd_region = replace(region, window="after_first_peak")
    rec, cmd = R.record(loop, region), R.record(loop, cmd_region)
    k, k_cmd = int(rec.start[0]), int(cmd.start[0])
    assert k_cmd == round(0.25 / 4.9 / T)
    assert k > k_cmd + 20  # measured: 63 samples (32 ms) later
    v = rec.v[0].numpy()
    acc = np.diff(v) / T
    assert abs(acc[k - 1: k + 1]).min() < 0.05 * np.abs(acc[k_cmd - 20: k]).max()
    assert rec.v_meas[0, k] == rec.v_meas[0, k_cmd: k_cmd + 2 * k_cmd].max()
    # the records carry the encoder reading the loop measured: on the count grid, and the true motion within
    # a few counts (against the trapezoid of the sampled true velocity, whose own error at the break-away
    # is ~2 counts, 1.7e-7 m measured) over a stroke of ~1 mm
    x = rec.x_meas[0].numpy()
    blu = Sensors().blu
    assert np.abs(x / blu - np.round(x / blu)).max() < 1e-6
    xv = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * T)])
    assert np.abs(x - xv).max() < 5e-7 and np.abs(x).max() > 5e-4


@pytest.mark.parametrize("name", ["start", "reverse"])
def test_records_start_at_their_positions_after_their_dwell(name, loop):
    """region.start_positions x region.dwell_s: record i stands at rest at start_positions[i % P] (its encoder
    reading there, within a count) until dwell_s[(i // P) % D], then follows the region's command delayed by its
    dwell (the same draws as without: the record from x = 0 without dwell equals the default region's); the
    records last duration + max(dwell_s), and a reversal's window starts a quarter period after the dwell."""
    base = R.RegionConfig.preset(name, n_train=4, n_heldout=1, duration=0.6, frequency_hz=(2.0, 2.0)
                                 if name == "reverse" else None, window="after_first_peak" if name == "reverse"
                                 else "all").validate()
    region = replace(base, start_positions=[0.0, 0.03], dwell_s=[0.0, 0.25]).validate()
    rec, ref = R.record(loop, region), R.record(loop, base)
    n_dwell = round(0.25 / T)
    assert rec.u.shape[-1] == ref.u.shape[-1] + n_dwell
    blu = Sensors().blu
    x = rec.x_meas.numpy()
    for i, (x0, dwell) in enumerate([(0.0, 0.0), (0.03, 0.0), (0.0, 0.25), (0.03, 0.25)]):
        k = round(dwell / T)
        assert abs(x[i, 0] - x0) <= blu and np.abs(x[i, :k] - x[i, 0]).max(initial=0.0) < 1e-12
        assert np.abs(rec.v_meas[i, :k].numpy()).max(initial=0.0) < 1e-12 and np.abs(x[i] - x0).max() > 2e-3
    np.testing.assert_array_equal(rec.u[0, :ref.u.shape[-1]].numpy(), ref.u[0].numpy())
    if name == "reverse":
        assert int(rec.start[2]) == int(ref.start[2]) + n_dwell
    assert "at x = 30 mm after 0.25 s" in rec.labels[3]
    with pytest.raises(ConfigError, match="region.dwell_s"):
        replace(base, dwell_s=[-1.0]).validate()
    with pytest.raises(ConfigError, match="region.start_positions"):
        replace(base, start_positions=[]).validate()


# ----------------------------------------------------------------------------------------------------
# j. beyond the paper's inputs (model.inputs)
# ----------------------------------------------------------------------------------------------------
PITCH = 0.024  # m, the default model.pitch (the realistic plant's magnet pitch)
RIPPLE = ((1.0, 0.3), (0.4, -1.1))  # (A_j N, phase_j rad) of sum_j A_j sin(2 pi j x / pitch + phase_j)


def ripple_force(x: np.ndarray) -> np.ndarray:
    return sum(a * np.sin(2 * math.pi * (j + 1) * x / PITCH + ph) for j, (a, ph) in enumerate(RIPPLE))


def lugre_plus_ripple_records(specs, nominal: params.Stage, n: int = 1500) -> tuple[R.Records, np.ndarray]:
    """Records whose friction is the nominal (Table 1) bilinear LuGre plus the ripple, and the friction (N).

    Each spec (a m/s, m 1/s, x0 m) is a motion start v = a (1 - e^{-m t}) (eq 42) from x0, x its trapezoid
    integral; the friction F = phi z + sigma1 v (eqs 13-17 written out here, ``analytic_coefficients``)
    + ripple_force(x); u makes the nominal plant 1/(Js+B) (exact ZOH) follow v exactly under u - F, so a
    model whose T_f is F has zero cost (eq 25).
    """
    t = np.arange(n) * T
    a = math.exp(-nominal.B * T / nominal.J)
    b = (1.0 - a) / nominal.B
    out = {"u": [], "v": [], "x": [], "f": []}
    for amp, rate, x0 in specs:
        v = amp * (1.0 - np.exp(-rate * t))
        x = x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * T)])
        v_prev = np.concatenate([v[:1], v[:-1]])
        theta, varphi, phi = analytic_coefficients(v, v_prev, nominal.friction, True)
        z, f = 0.0, np.zeros(n)
        for k in range(n):
            z = varphi[k] * z + theta[k] * (v[k] + v_prev[k])
            f[k] = phi[k] * z + nominal.friction.sigma1 * v[k]
        f += ripple_force(x)
        out["u"].append(np.append((v[1:] - a * v[:-1]) / b + f[:-1], f[-1]))
        out["v"].append(v), out["x"].append(x), out["f"].append(f)
    f64 = lambda key: torch.tensor(np.array(out[key]))  # noqa: E731
    rec = R.Records(f64("u"), f64("v"), f64("v"), f64("f"), torch.zeros(len(specs), dtype=torch.long),
                    x_meas=f64("x"))
    return rec, np.array(out["f"])


def test_inputs_ripple_recovers_a_force_ripple_the_velocity_only_model_cannot(nominal):
    """A known LuGre friction plus a known ripple sum_j A_j sin(2 pi j x / pitch + phase_j) (1.0 and 0.4 N):
    ``fit`` (init analytic: the prior is the true LuGre, input lead 0: the nets see v itself) with
    model.inputs=[ripple] recovers it, the velocity-only model does not.

    Tolerance: the truth is exactly representable (a_nn's linear path spans the two harmonics' sin and
    cos, the prior is the true LuGre), so the floor is zero and only the optimizer's convergence is left:
    8 LM epochs take the train cost from 17 to ~2e-7 (mm/s)^2 and leave a_nn within 0.4 mN of the closed
    form over the records' span and the held-out friction within 0.1 mN RMS (measured); the bounds, 0.5 %
    of the ripple's amplitude (7 mN) and of its RMS (3.7 mN), leave a margin of >20x for other machines'
    rounding and LM's path. The velocity-only model's error stays near the ripple (measured 133 % of its
    RMS): more than 70 %.
    """
    train, _ = lugre_plus_ripple_records([(0.04, 8.0, -0.03), (-0.04, 5.0, 0.03), (0.03, 3.0, -0.015),
                                          (-0.035, 6.0, 0.015)], nominal)
    held, f_held = lugre_plus_ripple_records([(-0.037, 7.0, 0.025), (0.033, 4.0, -0.025)], nominal)
    ripple_rms = float(np.sqrt(np.mean(ripple_force(held.x_meas.numpy()) ** 2)))
    errors = {}
    for inputs in (["ripple"], []):
        cfg = TrainConfig(model=MBNNConfig(hidden=4, inputs=inputs, init="analytic", input_lead=0.0),
                          region=R.RegionConfig.preset("start", max_epochs=8, threshold=1e-12), patience=0)
        result = fit(cfg, records=(train, held), progress=False)
        model = result.model
        with torch.no_grad():
            f, _ = model(held.v_meas, x_meas=held.x_meas)
        errors[tuple(inputs)] = float(np.sqrt(np.mean((f.numpy() - f_held) ** 2)))
        if inputs:
            assert result.history["cost"][-1] < 1e-6 * result.history["initial_cost"]
            xs = torch.linspace(-0.03, 0.03, 241, dtype=F64)  # the training span, 2.5 pitches
            with torch.no_grad():
                a = model.a_nn(model.extra_features(torch.full_like(xs, 0.03), xs)).numpy()
            amplitude = sum(a_ for a_, _ in RIPPLE)
            assert np.abs(a - ripple_force(xs.numpy())).max() < 0.005 * amplitude
    assert errors[("ripple",)] < 0.005 * ripple_rms, errors
    assert errors[()] > 0.7 * ripple_rms, errors


@pytest.mark.parametrize("delta", (1.0, 2.0))
def test_identify_ripple_recovers_the_ripple_and_the_friction_it_would_bias(nominal, delta):
    """model.identify_ripple: the LuGre parameters and the ripple's sin/cos amplitudes identified together, with
    the prior's Stribeck exponent model.stribeck_exponent = delta (1: eq 6's, the nominal's).

    Records of a drifted LuGre (Fc +20 %, Fs +15 %, vs -20 % from Table 1, exponent delta) plus the known ripple:
    the model (the bilinear LuGre plus a_nn's linear path on the ripple features) is the one that made them, so
    the closed form is the truth, A_j cos(phase_j) on sin(w_j x) and A_j sin(phase_j) on cos(w_j x), over the
    nominal Fc. Measured (delta 1): the amplitudes and the five LuGre parameters to 1e-15 relative (the cost
    5e-28 (mm/s)^2); without the ripple the cost stays at 17 (mm/s)^2 and the fit leans on the Stribeck curve:
    Fs +21 %, vs -26 %, sigma1 -26 %. ``build_model`` gives the prior that exponent and starts a_nn's linear path
    at the identified amplitudes (a residual MBNN; the hidden part of a_nn at zero output).
    """
    from lugre_torch.learning.fit import build_model
    from lugre_torch.learning.mbnn import input_features

    drift = replace(nominal.friction, Fc=1.2 * nominal.friction.Fc, Fs=1.15 * nominal.friction.Fs,
                    vs=0.8 * nominal.friction.vs, stribeck_exponent=delta)
    specs = [(0.04, 8.0, -0.03), (-0.04, 5.0, 0.03), (0.03, 3.0, -0.015), (-0.035, 6.0, 0.015)]
    rec, _ = lugre_plus_ripple_records(specs, replace(nominal, friction=drift), n=1000)
    cfg = MBNNConfig(inputs=["direction", "ripple"], harmonics=2, pitch=PITCH, input_lead=0.0, identify_ripple=True,
                     stribeck_exponent=None if delta == 1.0 else delta)
    assert cfg.ripple_features == [1, 2, 3, 4]  # after 'direction'
    prior_nominal = replace(nominal, friction=cfg.prior_friction(nominal.friction))
    assert prior_nominal.friction.stribeck_exponent == delta
    ripple = input_features(cfg, rec.v_meas, rec.x_meas)[..., cfg.ripple_features]
    found, report = identify.identify_lugre(prior_nominal, rec, T, True, ripple=ripple)
    without, r0 = identify.identify_lugre(prior_nominal, rec, T, True)
    truth = [c for a, ph in RIPPLE for c in (a * math.cos(ph), a * math.sin(ph))]
    np.testing.assert_allclose(np.array(report["identified_ripple"]) * nominal.friction.Fc, truth, rtol=0,
                               atol=1e-9 * nominal.friction.Fc)
    for name in ("Fc", "Fs", "vs", "sigma0", "sigma1"):
        assert getattr(found.friction, name) == pytest.approx(getattr(drift, name), rel=1e-9), name
    assert report["cost_identified_params"] < 1e-9 * r0["cost_identified_params"]
    assert "identified_ripple" not in r0
    if delta == 1.0:
        assert abs(without.friction.Fs / drift.Fs - 1) > 0.1 and abs(without.friction.vs / drift.vs - 1) > 0.1
    train_cfg = TrainConfig(model=cfg, region=R.RegionConfig.preset("start"))
    model, built = build_model(train_cfg, rec)
    assert float(model.prior[L.R_DELTA]) == delta
    assert float(model.prior[L.R_VS]) == pytest.approx(drift.vs, rel=1e-9)
    np.testing.assert_array_equal(model.a_nn.linear.weight.detach().numpy()[0, cfg.ripple_features],
                                  built["identified_ripple"])
    assert float(model.a_nn.linear.weight[0, 0]) == 0.0  # the direction's linear path is not identified
    assert float(model.a_nn.output_layer.weight.abs().max()) == 0.0
    with pytest.raises(ConfigError, match="model.stribeck_exponent"):
        MBNNConfig(stribeck_exponent=0.0).validate()


def _with_extra_weights(model: LuGreMBNN, seed: int, size: float = 0.05) -> LuGreMBNN:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in [net.extra_weight for net in model._nets() if net.extra] + [model.a_nn.linear.weight,
                                                                              model.a_nn.output_layer.weight]:
            p.copy_(size * torch.randn(p.shape, generator=g, dtype=F64))
    return model


def test_extra_inputs_fast_path_step_layout_and_jacobian_agree(nominal, rec_sliding, monkeypatch):
    """With every extra input (x_meas the integral of the record's velocity) on a residual MBNN: forward
    'scan' = 'loop' = 'step' (LuGreMBNN.step per sample); the features-first layout (long records) changes
    no number; the LM residuals give the cost, J^T r / M its autograd gradient, and J's columns of the new
    parameters (extra columns, a_nn) equal central differences of the residuals (v_n - v_meas, from
    nominal_response)."""
    cfg = MBNNConfig(inputs=["direction", "ripple", "position"], hidden=4, harmonics=1,
                     net_inputs=["direction", "ripple", "position"])
    model = _with_extra_weights(_residual_model(cfg, nominal, params.drifted_table1().friction, False, seed=4), seed=3)
    n = 500  # samples 0.1-0.25 s of the break-away into sliding, the window from sample 100
    rec = _hand_records(rec_sliding, n=n, start=[100, 100])
    x = torch.cumsum(rec.v_meas, -1) * T + torch.tensor([[0.004], [-0.01]], dtype=F64)
    rec = replace(rec, x_meas=x)
    with torch.no_grad():
        f_scan, z_scan = model(rec.v_meas, x_meas=x)
        for f, z in (model(rec.v_meas, x_meas=x, method="loop"), model(rec.v_meas, x_meas=x, method="step")):
            assert float((f - f_scan).abs().max()) <= 1e-11 * float(f_scan.abs().max())
            assert float((z - z_scan).abs().max()) <= 1e-11 * float(z_scan.abs().max())
        f_moved, _ = model(rec.v_meas, x_meas=x + PITCH / 3)
    assert float((f_moved - f_scan).abs().max()) > 1e-2  # N: the position enters

    def run(threshold):
        monkeypatch.setattr(CoefficientNet, "FEATURES_FIRST_MIN", threshold)
        cost = objective.cost(model, nominal, rec)
        r, J = objective.residual_jacobian(model, nominal, rec)
        return cost, r, J

    cost_ff, r_ff, J_ff = run(0)
    cost, r, J = run(10 ** 9)
    assert float(cost_ff) == pytest.approx(float(cost), rel=1e-12)
    for a, b in ((r_ff, r), (J_ff, J)):
        assert float((a - b).abs().max()) <= 1e-11 * float(b.abs().max())
    M = int(sum(n - s for s in rec.start.tolist()))
    assert float(0.5 * (r ** 2).mean()) == pytest.approx(float(cost), rel=1e-12)
    g = _flat_grad(model, cost)
    assert float((J.T @ r / M - g).abs().max() / g.abs().max()) <= 1e-9
    window = torch.arange(n).unsqueeze(0) >= rec.start.unsqueeze(1)

    def residuals():
        with torch.no_grad():
            return ((objective.nominal_response(model, nominal, rec)[0] - rec.v_meas) * 1e3)[window]

    names = [name for name, _ in model.named_parameters()]
    params_list = list(model.parameters())
    for i, (name, p) in enumerate(zip(names, params_list)):
        if "extra_weight" not in name and not name.startswith("a_nn."):
            continue
        col0 = sum(q.numel() for q in params_list[:i])
        k = int(p.detach().abs().reshape(-1).argmax())
        h = 1e-6 * max(1.0, float(p.detach().reshape(-1)[k].abs()))
        rs = []
        for sign in (1.0, -1.0):
            with torch.no_grad():
                p.view(-1)[k] += sign * h
            rs.append(residuals())
            with torch.no_grad():
                p.view(-1)[k] -= sign * h
        col = J[:, col0 + k]
        assert float(col.abs().max()) > 0, name
        assert float((col - (rs[0] - rs[1]) / (2 * h)).abs().max() / col.abs().max()) <= 1e-5, name


def test_extra_inputs_start_from_the_prior_and_without_them_the_model_is_unchanged(nominal, rec_sliding):
    """use_prior with extra inputs: the model's friction is the velocity-only residual model's exactly (the
    extra columns and a_nn start at zero, the velocity columns are the same draws); model.inputs=[] has no
    extra parameter at all."""
    rec = _hand_records(rec_sliding, n=400)
    x = torch.cumsum(rec.v_meas, -1) * T
    prior = params.drifted_table1().friction
    out = []
    for inputs in ([], ["direction", "ripple", "position"]):
        torch.manual_seed(11)
        model = LuGreMBNN(MBNNConfig(inputs=inputs, net_inputs=inputs), nominal.friction, T, True)
        model.use_prior(prior)
        with torch.no_grad():
            out.append((model(rec.v_meas, x_meas=x)[0], model))
    (f0, m0), (f1, m1) = out
    assert torch.equal(f0, f1)
    assert all(torch.equal(p0, dict(m1.named_parameters())[n]) for n, p0 in m0.named_parameters())
    assert not any("extra" in n or n.startswith("a_nn") for n, _ in m0.named_parameters())
    with pytest.raises(ConfigError, match=r"^x_meas: must be given"):
        m1(rec.v_meas)  # ripple and position need the measured position


def test_checkpoint_keeps_the_inputs_and_one_without_them_loads_as_velocity_only(tmp_path, nominal):
    """save_checkpoint / load_model: model.inputs (and its constants) and the extra weights come back; a
    checkpoint whose model config has no 'inputs' (written before them) is a velocity-only model."""
    from dataclasses import asdict

    from lugre_torch.learning.checkpoint import load_model, model_from_checkpoint, save_checkpoint

    cfg = TrainConfig(model=MBNNConfig(hidden=4, inputs=["ripple", "direction"], harmonics=3, pitch=0.03,
                                       net_inputs=["ripple"]),
                      region=R.RegionConfig.preset("reverse"))
    model = _with_extra_weights(LuGreMBNN(cfg.model, nominal.friction, T, False), seed=2)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, model, torch.optim.SGD(model.parameters(), lr=0.1), {}, cfg, nominal, 1, {})
    back = load_model(path)
    assert back.cfg.inputs == ["ripple", "direction"] and back.cfg.harmonics == 3 and back.cfg.pitch == 0.03
    assert back.cfg.net_inputs == ["ripple"] and back.theta_nn.extra_index == [1, 2, 3, 4, 5, 6]  # after direction
    v = 0.03 * torch.sin(torch.linspace(0, 6, 300, dtype=F64))
    x = torch.cumsum(v, 0) * T
    with torch.no_grad():
        assert torch.equal(back(v, x_meas=x)[0], model(v, x_meas=x)[0])
    plain = LuGreMBNN(MBNNConfig(hidden=4), nominal.friction, T, False)
    old = {k: val for k, val in asdict(plain.cfg).items()
           if k not in ("inputs", "v_eps", "pitch", "harmonics", "x_scale", "hidden_additive", "net_inputs")}
    ck = {"model": old, "nominal_friction": asdict(nominal.friction), "dt": T, "region": "reverse",
          "state_dict": plain.state_dict()}
    loaded = model_from_checkpoint(ck)
    assert loaded.cfg.inputs == [] and loaded.a_nn is None


@pytest.mark.parametrize("kwargs, message", [
    (dict(inputs=["foo"]), "model.inputs: unknown input 'foo' (allowed: direction, ripple, position)"),
    (dict(inputs=["ripple", "ripple"]), "model.inputs: must be names given once"),
    (dict(inputs=["ripple"], pitch=0.0), "model.pitch: must be > 0 m"),
    (dict(pitch=float("inf")), "model.pitch: must be > 0 m"),
    (dict(harmonics=0), "model.harmonics: must be an integer >= 1"),
    (dict(harmonics=1.5), "model.harmonics: must be an integer >= 1"),
    (dict(x_scale=-0.05), "model.x_scale: must be > 0 m"),
    (dict(v_eps=0.0), "model.v_eps: must be > 0 m/s"),
    (dict(hidden_additive=0), "model.hidden_additive: must be an integer >= 1"),
    (dict(net_inputs=["bar"]), "model.net_inputs: unknown input 'bar' (allowed: direction, ripple, position)"),
    (dict(inputs="ripple"), "model.inputs: must be a list of names"),
])
def test_mbnn_config_rejects_bad_inputs(kwargs, message):
    with pytest.raises(ConfigError) as info:
        MBNNConfig(**kwargs).validate()
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_position_inputs_are_accepted_with_the_closed_loop_objective():
    """objective=closed_loop re-runs a log's loop (physics.record_loop), which hands the model each sample's
    position (its gradient with position inputs: tests/test_data.py); an unknown input name is still refused."""
    from lugre_torch.learning.data import DataConfig
    from lugre_torch.learning.optim import OptimConfig

    log = DataConfig(kind="file", name="log", path="log.mat", position="q", force="f")
    cfg = TrainConfig(model=MBNNConfig(inputs=["ripple", "position"]), data=log, region=R.RegionConfig.preset("all"),
                      objective="closed_loop", optim=OptimConfig.preset("adam"))
    cfg.validate()
    cfg.model = MBNNConfig(inputs=["direction", "speed"])
    with pytest.raises(ConfigError, match=r"^model[.]inputs: unknown input 'speed'"):
        cfg.validate()


def test_inputs_in_a_nn_alone_add_its_force_to_the_velocity_only_model(nominal, rec_sliding, monkeypatch):
    """model.net_inputs=[]: the nets have no extra columns, so T_f is the velocity-only model's (same
    weights) plus a_nn(f) exactly, in both layouts (the features-first one of long records too)."""
    rec = _hand_records(rec_sliding, n=400)
    x = torch.cumsum(rec.v_meas, -1) * T
    cfg = MBNNConfig(inputs=["direction", "ripple"], net_inputs=[], hidden=4)
    model = _with_extra_weights(_residual_model(cfg, nominal, params.drifted_table1().friction, False, seed=6), seed=7)
    plain = LuGreMBNN(MBNNConfig(hidden=4), nominal.friction, T, False)
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("a_nn.")})
    assert not any(net.extra for net in model._nets()) and model.a_nn is not None
    with torch.no_grad():
        v_in = model._input_velocity(rec.v_meas)
        ref = plain(rec.v_meas)[0] + model.a_nn(model.extra_features(v_in, x))
        for threshold in (10 ** 9, 0):
            monkeypatch.setattr(CoefficientNet, "FEATURES_FIRST_MIN", threshold)
            f, _ = model(rec.v_meas, x_meas=x)
            assert float((f - ref).abs().max()) <= 1e-12 * float(ref.abs().max())
    assert float(model.a_nn(model.extra_features(v_in, x)).abs().max()) > 0.1  # N: a real additive force


@pytest.mark.parametrize("abs_input, extra, c", ((False, (), 1.0), (True, (0, 2), 1.0), (False, (1,), 0.7)))
def test_net_weight_jacobians_equal_autograd(abs_input, extra, c):
    """CoefficientNet.weight_jacobians and AdditiveNet.weight_jacobians (the closed form the LM Jacobian
    uses) against torch.func.jacfwd of each net in each of its weights, at random weights and inputs."""
    from torch.func import jacfwd

    from lugre_torch.learning.mbnn import AdditiveNet

    torch.manual_seed(5)
    net = CoefficientNet(2, 5, c, in_scale=0.02, out_scale=3.0, abs_input=abs_input, extra=extra).double()
    add = AdditiveNet(3, 4, c, out_scale=20.0).double()
    for p in list(net.parameters()) + list(add.parameters()):
        with torch.no_grad():
            p.copy_(torch.randn_like(p))
    u = 0.02 * torch.randn(3, 7, 2, dtype=F64)
    f = torch.randn(3, 7, 3, dtype=F64)
    for module, args in ((net, (u, f)), (add, (f,))):
        closed = module.weight_jacobians(*args)
        params_ = {n: q.detach() for n, q in module.named_parameters()}
        assert set(closed) == set(params_)
        for name, w in params_.items():
            ref = jacfwd(lambda w_, name=name: functional_call(module, {**params_, name: w_}, args))(w)
            assert closed[name].shape == ref.shape, name
            torch.testing.assert_close(closed[name], ref, rtol=1e-13, atol=1e-13)
