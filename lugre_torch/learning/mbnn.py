"""The LuGre model-based neural network (paper section 3.2, eqs 13-24, 41).

Three one-hidden-layer networks replace the coefficient functions of the
bilinear-discretized LuGre model:
    theta_nn(v_k)            ~ eq 17,   n hidden neurons
    varphi_nn(v_k, v_{k-1})  ~ eq 16,   m hidden neurons
    phi_nn(v_k)              ~ eq 14,   r hidden neurons
and the bristle state and friction follow eqs 15 and 13/24:
    z(k) = varphi_nn z(k-1) + theta_nn (v_k + v_{k-1}),
    T_f(k) = phi_nn z(k) + sigma1 v_k,
with varphi kept at or above -1, eq 16's lower bound (for a(v) >= 0 the analytic function lies in (-1, 1]; a
net below -1 makes z grow geometrically, flipping sign each sample, wherever the stage dwells at that speed),
and for a network with a rest speed (below) at or below 1, the upper bound. Every twin (the compiled loop, C,
ONNX) clips it alike.
With ``model.residual`` each net instead adds a learned correction to its
analytic function for fixed LuGre parameters (the prior, a buffer). Where the
prior carries a correction span v_c (``set_correction_span``: a log's training
span's peak speed), the correction is weighted by w(|v_k|) (``correction_weight``):
1 up to v_c, a half cosine down to 0 at 2 v_c, 0 beyond, so that at speeds the
training record never reached the model is its identified LuGre. Where it carries
a rest speed v_r (``set_rest_speed``: a log's encoder count per sample), the varphi
correction is also weighted by r(|v_k|) (``rest_weight``): 0 up to v_r, a half cosine
up to 1 at 2 v_r, so that at rest varphi is the analytic 1 and the bristle state
holds, as LuGre's does; such a network's varphi is also clipped at 1. Every twin
weights them alike.
The input is the measured velocity (m/s). Each net has fixed input and
output scales (buffers) so its weights are O(1) although phi ~ 1e8 N/m and
theta ~ 1e-4 s.

Beyond the paper's inputs (``model.inputs``, default none): features of the
nets' input velocity v_k and the measured (encoder) position x_k, in this order,
    direction  tanh(v_k / v_eps)                                  (1 feature)
    ripple     sin(2 pi j x_k / pitch), cos(2 pi j x_k / pitch)   (2 per harmonic j = 1..harmonics)
    position   x_k / x_scale                                      (1 feature)
enter an additive net a_nn(f) (``AdditiveNet``, its output started at zero) and, for
those also in ``model.net_inputs`` (default: direction), each coefficient net as extra
hidden-layer columns (started at zero):
    T_f(k) = phi_nn z(k) + sigma1 v_k + a_nn(f_k).
A force ripple sum_j A_j sin(2 pi j x / pitch + phi_j) is no bristle effect: it
is a_nn's linear part exactly (see ``AdditiveNet``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import nn

from ..errors import ConfigError, require
from ..physics import layout as L
from ..physics.friction import bilinear_coefficients
from ..physics.params import LuGre
from .optim import LevenbergMarquardt
from .scan import linear_recurrence

Tensor = torch.Tensor


def previous(v: Tensor) -> Tensor:
    """v(k-1) along the last axis, with v(-1) = v(0) (the record starts at rest or settled)."""
    return torch.cat([v[..., :1], v[..., :-1]], dim=-1)


def lead_velocity(v: Tensor, lead: float) -> Tensor:
    """The nets' input: v advanced by ``lead`` samples, v + lead (v - v_prev) (model.input_lead)."""
    return v if lead == 0 else v + lead * (v - previous(v))


def scaled_tanh(x: Tensor, c: float) -> Tensor:
    """Eq 41: (1/c)(1 - e^{-2cx}) / (1 + e^{-2cx}) = tanh(c x) / c."""
    if c == 1.0:  # the default: two full-size elementwise ops (and their backward) fewer
        return torch.tanh(x)
    return torch.tanh(c * x) * (1.0 / c)


INPUTS = ("direction", "ripple", "position")  # model.inputs, in the order their features are stacked


VARPHI_MIN = -1.0  # eq 16's lower bound for a(v) >= 0: every twin clips varphi there (_coefficients_of)
VARPHI_MAX = 1.0  # its upper bound: every twin clips a network with a rest speed there


SPAN_FLOOR = 1e-300  # m/s: what correction_weight divides by where the span is 0 (its weight is then unused)


def correction_weight(v: Tensor, span: Tensor | float) -> Tensor:
    """w(|v|) of a residual MBNN's correction, shape of v: 1 for |v| <= span, 0.5 (1 + cos(pi s)) with
    s = (|v| - span) / span in (0, 1), 0 for |v| >= 2 span (span in m/s, > 0). C1 in v, so the friction stays
    continuous; why: past the speeds a record excited, the nets' bounded corrections (constants of v there)
    break the cancellation of phi z against sigma1 v, and the friction then grows with v^2."""
    s = ((v.abs() - span) / span).clamp(0.0, 1.0)
    return 0.5 * (1.0 + torch.cos(math.pi * s))


def rest_weight(v: Tensor, rest: Tensor | float) -> Tensor:
    """r(|v|) of a residual MBNN's varphi correction, shape of v: 1 - correction_weight(v, rest), so 0 for
    |v| <= rest, 0.5 (1 - cos(pi s)) with s = (|v| - rest) / rest in (0, 1), 1 for |v| >= 2 rest (rest in m/s,
    > 0). Why: at rest the analytic varphi is 1 and z holds; a record without standstills leaves the net's
    varphi there to interpolation, and any departure from 1 makes the friction drift or relax at rest."""
    return 1.0 - correction_weight(v, rest)


def input_features(cfg: "MBNNConfig", v: Tensor, x: Tensor | None) -> Tensor | None:
    """The extra inputs' features f (..., n) of ``cfg.inputs`` at each sample, dimensionless; None for [].

    v: the nets' input velocity (m/s); x: the measured (encoder) position (m), needed by 'ripple' and
    'position'. Stacked in the order of ``INPUTS`` whatever the order of cfg.inputs:
      direction: tanh(v / v_eps), a smooth sign of v (sign itself has no gradient and jumps on the
                 encoder's quantization noise at rest; |v| >> v_eps gives +-1);
      ripple:    sin(w_j x), cos(w_j x), w_j = 2 pi j / pitch, j = 1 .. harmonics;
      position:  x / x_scale.
    """
    if not cfg.inputs:
        return None
    cols = []
    if "direction" in cfg.inputs:
        cols.append(torch.tanh(v / cfg.v_eps))
    if cfg.needs_position:
        require(x is not None, "x_meas", f"given (model.inputs = {list(cfg.inputs)} need the measured position)")
    if "ripple" in cfg.inputs:
        for j in range(1, cfg.harmonics + 1):
            w = 2.0 * math.pi * j / cfg.pitch
            cols += [torch.sin(w * x), torch.cos(w * x)]
    if "position" in cfg.inputs:
        cols.append(x / cfg.x_scale)
    return torch.stack(cols, dim=-1)


class CoefficientNet(nn.Module):
    """y = out_scale * (sum_j LW_j S(sum_i IW_ij x_i + bi_j) + bo), eqs 18-20, x = u / in_scale.

    With ``abs_input`` the features are x and |x|: the analytic coefficient
    functions (eqs 14, 16, 17) depend on |v|, whose kink at v = 0 (where
    every reversal happens) a tanh net of v alone only smooths over; the
    extra input makes the fit about 10x more accurate at the same size.

    With ``extra`` (the indices of the features it reads, model.net_inputs) the hidden layer also reads
    those of the extra inputs' features f (``input_features``, dimensionless, not scaled):
    sum_i IW_ij x_i + sum_l FW_lj f_l + bi_j, FW (``extra_weight``) started at zero, so the net starts as
    the function of the velocity alone.
    """

    def __init__(self, inputs: int, hidden: int, c: float, in_scale: float, out_scale: float,
                 abs_input: bool = False, extra: list[int] | tuple[int, ...] = ()):
        super().__init__()
        self.c, self.abs_input = c, abs_input
        self.extra_index = list(extra)
        self.extra = len(self.extra_index)
        self.hidden_layer = nn.Linear(inputs * (2 if abs_input else 1), hidden)
        self.output_layer = nn.Linear(hidden, 1)
        self.register_buffer("in_scale", torch.tensor(float(in_scale), dtype=torch.float64))
        self.register_buffer("out_scale", torch.tensor(float(out_scale), dtype=torch.float64))
        if self.extra:  # zeros, no draw from the generator: the velocity columns are the default net's
            self.extra_weight = nn.Parameter(torch.zeros(hidden, self.extra))

    # samples from which the features-first layout (and LuGreMBNN._stacked_maps) pays (measured)
    FEATURES_FIRST_MIN = 4096

    def forward(self, u: Tensor, f: Tensor | None = None) -> Tensor:
        """u: (..., inputs) -> (...): hidden_layer, the activation and output_layer on the last axis.

        f: (..., n) all the extra inputs' features (None: zeros, the velocity-only net); the net reads
        its ``extra_index`` columns. On long
        records the same maps are computed features-first ((features, samples) matrices):
        the backward's reductions then run over contiguous memory, ~1.4x faster for 64 000 samples
        (measured); a few samples (the closed loop's and the reference loop's steps) keep the
        plain layout, which has fewer ops.
        """
        x = u / self.in_scale
        hid, out = self.hidden_layer, self.output_layer
        extra = f is not None and self.extra > 0
        if extra and self.extra_index != list(range(f.shape[-1])):
            f = f[..., self.extra_index]
        if x.numel() < self.FEATURES_FIRST_MIN * x.shape[-1]:
            if self.abs_input:
                x = torch.cat([x, x.abs()], dim=-1)
            pre = hid(x)
            if extra:
                pre = pre + nn.functional.linear(f, self.extra_weight)
            return self.out_scale * out(scaled_tanh(pre, self.c)).squeeze(-1)
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1]).T
        if self.abs_input:
            x = torch.cat([x, x.abs()], dim=0)
        pre = torch.addmm(hid.bias.unsqueeze(1), hid.weight, x)
        if extra:
            pre = torch.addmm(pre, self.extra_weight, f.reshape(-1, f.shape[-1]).T)
        h = scaled_tanh(pre, self.c)
        return self.out_scale * torch.addmm(out.bias.unsqueeze(1), out.weight, h).reshape(lead)

    def weight_jacobians(self, u: Tensor, f: Tensor | None = None) -> dict[str, Tensor]:
        """dy/dw of ``forward`` at every sample, for each parameter w: {name: (..., *w.shape)}, what
        ``torch.func.jacfwd`` of the net in w gives, in closed form. With t = tanh(c pre), S = t / c and
        S' = 1 - t^2: dy/dbo = os, dy/dLW_j = os S_j, dy/dbi_j = os LW_j S'_j, dy/dIW_ji = os LW_j S'_j x_i,
        dy/dFW_jl = os LW_j S'_j f_l. Why: one pass over the samples instead of one per weight (the
        Levenberg-Marquardt Jacobian's nets, ``coefficient_jacobian``)."""
        x = u / self.in_scale
        if self.abs_input:
            x = torch.cat([x, x.abs()], dim=-1)
        pre = self.hidden_layer(x)
        extra = f is not None and self.extra > 0
        if extra:
            f = f[..., self.extra_index]
            pre = pre + nn.functional.linear(f, self.extra_weight)
        t = torch.tanh(self.c * pre)
        os_ = self.out_scale
        g = os_ * self.output_layer.weight[0] * (1.0 - t * t)  # dy/dpre_j, (..., hidden)
        out = {"hidden_layer.weight": g.unsqueeze(-1) * x.unsqueeze(-2), "hidden_layer.bias": g,
               "output_layer.weight": (os_ / self.c * t).unsqueeze(-2),
               "output_layer.bias": os_.expand(u.shape[:-1] + (1,))}
        if self.extra:
            fe = f if extra else torch.zeros(u.shape[:-1] + (self.extra,), dtype=u.dtype, device=u.device)
            out["extra_weight"] = g.unsqueeze(-1) * fe.unsqueeze(-2)
        return out


class AdditiveNet(nn.Module):
    """a_nn(f) = out_scale (sum_j LW_j S(sum_l IW_lj f_l + bi_j) + bo + sum_l L_l f_l), N; S = tanh(c s)/c.

    The additive force of the extra inputs (``model.inputs``): T_f = phi z + sigma1 v + a_nn(f). f are
    the features of ``input_features`` (dimensionless, O(1)); out_scale is the nominal Coulomb level
    Fc (N), so the weights are O(1). The linear path L f is there because a force ripple
    sum_j A_j sin(2 pi j x / pitch + phi_j) = sum_j (A_j cos phi_j) sin(w_j x) + (A_j sin phi_j) cos(w_j x)
    is linear in the ripple features: represented exactly, found by one Gauss-Newton step; the
    hidden layer carries products such as a position-dependent Coulomb level times the direction.
    The output layer and L start at zero (a_nn = 0: training starts from the prior); the hidden
    layer is drawn as nn.Linear draws it, after the coefficient nets (their draws are the default's).
    """

    def __init__(self, extra: int, hidden: int, c: float, out_scale: float):
        super().__init__()
        self.c = c
        self.hidden_layer = nn.Linear(extra, hidden)
        self.output_layer = nn.Linear(hidden, 1)
        self.linear = nn.Linear(extra, 1, bias=False)
        with torch.no_grad():
            for p in (self.output_layer.weight, self.output_layer.bias, self.linear.weight):
                p.zero_()
        self.register_buffer("out_scale", torch.tensor(float(out_scale), dtype=torch.float64))

    def forward(self, f: Tensor) -> Tensor:
        """f: (..., extra) -> (...) N."""
        y = self.output_layer(scaled_tanh(self.hidden_layer(f), self.c)) + self.linear(f)
        return self.out_scale * y.squeeze(-1)

    def weight_jacobians(self, f: Tensor) -> dict[str, Tensor]:
        """dy/dw at every sample, {name: (..., *w.shape)} (``CoefficientNet.weight_jacobians``'s contract):
        with t = tanh(c pre): dy/dbo = os, dy/dLW_j = os t_j / c, dy/dbi_j = os LW_j (1 - t_j^2),
        dy/dIW_jl = os LW_j (1 - t_j^2) f_l, dy/dL_l = os f_l."""
        t = torch.tanh(self.c * self.hidden_layer(f))
        os_ = self.out_scale
        g = os_ * self.output_layer.weight[0] * (1.0 - t * t)
        return {"hidden_layer.weight": g.unsqueeze(-1) * f.unsqueeze(-2), "hidden_layer.bias": g,
                "output_layer.weight": (os_ / self.c * t).unsqueeze(-2),
                "output_layer.bias": os_.expand(f.shape[:-1] + (1,)), "linear.weight": (os_ * f).unsqueeze(-2)}


@dataclass
class NetInputs:
    """The record-constant part of the MBNN's coefficients (``LuGreMBNN._prepare``): what does not
    depend on the weights (the features of a long record and the residual's analytic prior)."""

    v: Tensor  # the nets' input velocity (..., N)
    v_prev: Tensor  # its previous sample
    extra: Tensor | None  # (..., N, n) the extra inputs' features (input_features), None without model.inputs
    features: Tensor | None  # (features, samples) for the stacked map of long records (_stacked_maps), else None
    prior: tuple[Tensor, Tensor, Tensor] | None  # the prior's (theta, varphi, phi) (residual MBNN), else None
    weight: Tensor | None = None  # the correction's weight at each sample (correction_weight; residual MBNN), else None
    rest: Tensor | None = None  # the varphi correction's rest weight at each sample (rest_weight; residual), else None


@dataclass
class MBNNConfig:
    """Architecture of one LuGre MBNN (Hydra group ``model``)."""

    hidden: int = 10  # neurons of each net (n = m = r, the paper: 10)
    hidden_theta: int | None = None  # override n
    hidden_varphi: int | None = None  # override m
    hidden_phi: int | None = None  # override r
    c: float = 1.0  # activation constant of eq 41
    v_scale: float = 0.05  # m/s, input scaling
    v_max: float = 0.1  # m/s, velocity range of the initial fit
    # "identified": fit eqs 14, 16, 17 for LuGre parameters re-identified on the training records
    # (training.identify_lugre); "analytic": for the nominal (Table 1) parameters; "random"
    init: str = "identified"
    learn_sigma1: bool = True  # sigma_f of eq 24 trainable (starts at the nominal sigma1)
    # each net also sees |v| (and |v_prev|); false: the paper's nets of v alone (see CoefficientNet)
    abs_input: bool = True
    # each net learns a correction to its analytic coefficient function for the init's LuGre
    # parameters (the identified or the nominal ones), which stays in the model; false: the paper's
    # nets replace the functions outright (see LuGreMBNN.use_prior)
    residual: bool = True
    # the nets' input is the measured velocity advanced by this many samples, v + lead (v - v_prev)
    # (a linear extrapolation); 0: the measured velocity itself (the paper's). Why: the alpha-beta
    # filter's estimate lags the true velocity, and the bristles follow the true one; a larger lead
    # amplifies the encoder's quantization noise by 1 + 2 lead (the measurements: docs/measurements.md)
    input_lead: float = 0.5
    # with init 'identified': the nominal plant 1/(Js+B) the cost runs through gets J and B
    # re-identified on the training records too (learning.identify.identify_lugre); false: the plant config's
    identify_plant: bool = True
    # with init 'identified': sigma0 is identified too; false: it stays the nominal one. On a log, true leaves it
    # to the prior rule (experiments/train.py): the nominal sigma0 unless the identified one scores lower on
    # validation beyond the paired interval (a sampled record may not resolve the pre-sliding range)
    identify_sigma0: bool = True
    # beyond the paper's inputs (input_features): any of 'direction', 'ripple', 'position'; []: the
    # velocity alone, the paper's architecture exactly. Each enters every coefficient net as extra
    # hidden-layer columns and the additive net a_nn of T_f = phi z + sigma1 v + a_nn (AdditiveNet)
    inputs: list[str] = field(default_factory=list)
    v_eps: float = 1e-3  # m/s, 'direction' = tanh(v / v_eps)
    pitch: float = 0.024  # m, the period of the 'ripple' features (the realistic plant's magnet pitch)
    harmonics: int = 2  # 'ripple': sin and cos of 2 pi j x / pitch for j = 1 .. harmonics
    x_scale: float = 0.05  # m, 'position' = x / x_scale
    hidden_additive: int | None = None  # neurons of a_nn (null: hidden)
    # which of model.inputs the coefficient nets read too (extra hidden-layer columns); the others enter
    # a_nn alone. Default direction: friction levels that differ with the direction are a bristle-model
    # effect; a ripple is an additive force, and fed to the nets too it overfits the reversal records
    # (held-out cost 4x higher, measured: docs/design.md)
    net_inputs: list[str] = field(default_factory=lambda: ["direction"])
    # with init 'identified' and 'ripple' in inputs: the ripple's amplitudes (a_nn's linear path on the ripple
    # features, N / Fc) are identified with the LuGre parameters, and a_nn starts from them. Why: an unmodelled
    # ripple biases the identified Fs and vs, which the residual nets then have to undo
    identify_ripple: bool = False
    # delta of the prior's Stribeck curve g(v) = Fc + (Fs - Fc) exp(-(|v| / vs)^delta) (a region with Stribeck);
    # null: the plant's nominal one (eq 6: 1)
    stribeck_exponent: float | None = None

    @property
    def needs_position(self) -> bool:
        """Whether the features need the measured position x (records.x_meas, the loop's encoder reading)."""
        return "ripple" in self.inputs or "position" in self.inputs

    def prior_friction(self, nominal: LuGre) -> LuGre:
        """``nominal`` with the prior's Stribeck exponent (``stribeck_exponent``, null: nominal's own)."""
        if self.stribeck_exponent is None:
            return nominal
        return replace(nominal, stribeck_exponent=float(self.stribeck_exponent))

    def feature_columns(self) -> dict[str, range]:
        """The columns of ``input_features``' stacked features that each of model.inputs fills (in the order of
        ``INPUTS``: 'ripple' 2 x harmonics, the others 1): the one layout the views below derive from."""
        out, i = {}, 0
        for name in INPUTS:
            if name in self.inputs:
                n = 2 * self.harmonics if name == "ripple" else 1
                out[name], i = range(i, i + n), i + n
        return out

    @property
    def ripple_features(self) -> list[int]:
        """The indices (into ``input_features``' columns) of the 'ripple' features ([] without them)."""
        return list(self.feature_columns().get("ripple", []))

    @property
    def net_features(self) -> list[int]:
        """The indices (into ``input_features``' columns) of the features the coefficient nets read: those of
        the inputs in both model.inputs and model.net_inputs."""
        return [i for name, cols in self.feature_columns().items() if name in self.net_inputs for i in cols]

    @property
    def n_net_extra(self) -> int:
        """How many extra feature columns each coefficient net's hidden layer reads."""
        return len(self.net_features)

    @property
    def n_extra(self) -> int:
        """How many features ``input_features`` gives."""
        return sum(len(cols) for cols in self.feature_columns().values())

    def sizes(self) -> tuple[int, int, int]:
        pick = lambda h: self.hidden if h is None else h  # noqa: E731 - an override of 0 is an error, not "none"
        return pick(self.hidden_theta), pick(self.hidden_varphi), pick(self.hidden_phi)

    def validate(self, path: str = "model") -> "MBNNConfig":
        require(int(self.hidden) == self.hidden and self.hidden >= 1, f"{path}.hidden", "an integer >= 1", self.hidden)
        for name in ("hidden_theta", "hidden_varphi", "hidden_phi"):
            h = getattr(self, name)
            if h is not None:
                require(int(h) == h and h >= 1, f"{path}.{name}", "an integer >= 1", h)
        for name in ("c", "v_scale", "v_max"):
            val = getattr(self, name)
            require(math.isfinite(val) and val > 0, f"{path}.{name}", "> 0", val)
        require(math.isfinite(self.input_lead) and 0 <= self.input_lead <= 4, f"{path}.input_lead",
                "in [0, 4] samples", self.input_lead)
        for key in ("inputs", "net_inputs"):
            if isinstance(getattr(self, key), str):  # a lone name, not a list
                raise ConfigError(f"{path}.{key}: must be a list of names (got {getattr(self, key)!r}; "
                                  f"write [{getattr(self, key)}])")
        for name in self.inputs:
            if name not in INPUTS:
                raise ConfigError(f"{path}.inputs: unknown input {name!r} (allowed: {', '.join(INPUTS)})")
        for name in set(self.inputs):
            require(list(self.inputs).count(name) == 1, f"{path}.inputs", f"names given once ({name!r} repeats)",
                    list(self.inputs))
        for name in self.net_inputs:
            if name not in INPUTS:
                raise ConfigError(f"{path}.net_inputs: unknown input {name!r} (allowed: {', '.join(INPUTS)})")
        require(math.isfinite(self.v_eps) and self.v_eps > 0, f"{path}.v_eps", "> 0 m/s", self.v_eps)
        require(math.isfinite(self.pitch) and self.pitch > 0, f"{path}.pitch", "> 0 m", self.pitch)
        require(float(self.harmonics).is_integer() and self.harmonics >= 1, f"{path}.harmonics",
                "an integer >= 1", self.harmonics)
        require(math.isfinite(self.x_scale) and self.x_scale > 0, f"{path}.x_scale", "> 0 m", self.x_scale)
        if self.hidden_additive is not None:
            require(int(self.hidden_additive) == self.hidden_additive and self.hidden_additive >= 1,
                    f"{path}.hidden_additive", "an integer >= 1", self.hidden_additive)
        require(isinstance(self.identify_ripple, bool), f"{path}.identify_ripple", "true or false",
                self.identify_ripple)
        if self.stribeck_exponent is not None:
            require(math.isfinite(self.stribeck_exponent) and 0 < self.stribeck_exponent <= 10,
                    f"{path}.stribeck_exponent", "in (0, 10] or null", self.stribeck_exponent)
        require(self.init in ("identified", "analytic", "random"), f"{path}.init",
                "one of 'identified', 'analytic', 'random'", self.init)
        require(not (self.residual and self.init == "random"), f"{path}.residual",
                "false with model.init=random (a residual net corrects the analytic functions of init "
                "'identified' or 'analytic')", self.residual)
        return self


class LuGreMBNN(nn.Module):
    """LuGre MBNN over measured velocity records (batch-first) or one sample at a time."""

    def __init__(self, cfg: MBNNConfig, nominal: LuGre, T: float, stribeck: bool):
        super().__init__()
        cfg.validate()
        self.cfg, self.T, self.stribeck = cfg, T, stribeck
        n, m, r = cfg.sizes()
        v = torch.linspace(-cfg.v_max, cfg.v_max, 401, dtype=torch.float64)
        theta, _, phi = bilinear_coefficients(v, v, T, nominal, stribeck)
        ab, ne, sel = cfg.abs_input, cfg.n_extra, cfg.net_features
        self.theta_nn = CoefficientNet(1, n, cfg.c, cfg.v_scale, float(theta.abs().max()), ab, sel)
        self.varphi_nn = CoefficientNet(2, m, cfg.c, cfg.v_scale, 1.0, ab, sel)
        self.phi_nn = CoefficientNet(1, r, cfg.c, cfg.v_scale, float(phi.abs().max()), ab, sel)
        # sigma_f of eq 24 = nominal sigma1 * sigma1_gain; a dimensionless parameter keeps
        # every trainable number O(1)
        self.register_buffer("sigma1_nominal", torch.tensor(float(nominal.sigma1), dtype=torch.float64))
        # the analytic LuGre a residual MBNN corrects, as the kernel's prior vector (physics.layout.PRIOR);
        # a buffer, so checkpoints carry it; all zero for a plain MBNN
        self.register_buffer("prior", torch.zeros(L.N_PRIOR, dtype=torch.float64))
        if cfg.residual:  # until use_prior: the nominal functions
            self._set_prior(nominal)
        gain = torch.tensor(1.0, dtype=torch.float64)
        if cfg.learn_sigma1:
            self.sigma1_gain = nn.Parameter(gain)
        else:
            self.register_buffer("sigma1_gain", gain)
        # the additive force of the extra inputs (model.inputs), none without them
        self.a_nn = AdditiveNet(ne, cfg.hidden_additive or cfg.hidden, cfg.c, float(nominal.Fc)) if ne else None
        self.double()

    @property
    def sigma1(self) -> Tensor:
        return self.sigma1_nominal * self.sigma1_gain

    # -- coefficient functions -------------------------------------------------------------------
    def _coefficients(self, v: Tensor, v_prev: Tensor, extra: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """(theta, varphi, phi) at every sample, eqs 18-20 (plus the prior's, if residual), shapes of v.

        extra: the extra inputs' features at the samples of v (``input_features``), None without model.inputs."""
        return self._coefficients_of(self._prepare(v, v_prev, extra))

    def _prepare(self, v: Tensor, v_prev: Tensor, extra: Tensor | None = None) -> "NetInputs":
        """What the coefficients need of (v, v_prev) and the extra features that the weights do not change."""
        features = None
        if v.numel() >= CoefficientNet.FEATURES_FIRST_MIN:
            cols = [v, v_prev] + ([v.abs(), v_prev.abs()] if self.cfg.abs_input else [])
            if extra is not None and self.cfg.n_net_extra:  # the features the nets read
                cols += [extra[..., i] for i in self.cfg.net_features]
            cols.append(torch.ones_like(v))
            features = torch.stack([c.reshape(-1) for c in cols])  # the constant feature carries the biases
        prior = weight = rest_w = None
        if self.cfg.residual:
            prior = bilinear_coefficients(v, v_prev, self.T, self.prior_lugre(), self.stribeck)
            span = self.prior[L.R_SPAN]  # a tensor: no device sync (1 where span is 0, so such a model is unchanged)
            weight = torch.where(span > 0, correction_weight(v, span.clamp(min=SPAN_FLOOR)), 1.0)
            rest = self.prior[L.R_REST]  # 1 where the rest speed is 0
            rest_w = torch.where(rest > 0, rest_weight(v, rest.clamp(min=SPAN_FLOOR)), 1.0)
        return NetInputs(v, v_prev, extra, features, prior, weight, rest_w)

    def _coefficients_of(self, inp: "NetInputs") -> tuple[Tensor, Tensor, Tensor]:
        """``_coefficients`` from prepared inputs, varphi kept at or above -1 (eq 16's lower bound), as every twin
        keeps it: below it z grows geometrically, flipping sign each sample, wherever the stage dwells at that speed.
        A network with a rest speed (a log's: its record shows no standstill) is also kept at or below 1, the upper
        bound, above which z grows wherever the stage stays; elsewhere that side is left to training (on the
        simulated stages the clip changed plant=realistic's selection), and ``friction_physicality`` checks it."""
        theta, varphi, phi = self._unclipped_coefficients_of(inp)
        varphi = varphi.clamp(min=VARPHI_MIN)
        if inp.rest is not None:  # a network with a rest speed (a tensor test: no device sync) also at or below 1
            varphi = torch.where(self.prior[L.R_REST] > 0, varphi.clamp(max=VARPHI_MAX), varphi)
        return theta, varphi, phi

    def _unclipped_coefficients_of(self, inp: "NetInputs") -> tuple[Tensor, Tensor, Tensor]:
        """The nets (plus the prior): one by one, or as one stacked map on long records; varphi not yet clipped."""
        v, v_prev, f = inp.v, inp.v_prev, inp.extra
        if inp.features is None:
            coefs = (self.theta_nn(v.unsqueeze(-1), f), self.varphi_nn(torch.stack([v, v_prev], dim=-1), f),
                     self.phi_nn(v.unsqueeze(-1), f))
        else:
            W1, w2, b2 = self._stacked_maps()
            h = torch.tanh_(W1.flatten(0, 1) @ inp.features).view(3, W1.shape[1], -1)  # in place: one 15 MB pass fewer
            out = torch.baddbmm(b2.unsqueeze(-1), w2, h).squeeze(1)
            coefs = tuple(row.reshape(v.shape) for row in out)
        if inp.weight is not None:
            coefs = tuple(c * inp.weight for c in coefs)
        if inp.rest is not None:
            coefs = (coefs[0], coefs[1] * inp.rest, coefs[2])
        if inp.prior is not None:
            coefs = tuple(c + a for c, a in zip(coefs, inp.prior))
        return coefs

    def _stacked_maps(self) -> tuple[Tensor, Tensor, Tensor]:
        """The three nets as one map of the features [v, v_prev(, |v|, |v_prev|)(, f), 1]: (W1, w2, b2).

        out = bmm(w2, tanh(W1 x)) + b2 gives the rows (theta, varphi, phi). W1 (3, H, features)
        holds each net's hidden layer, its bias in the column of the constant feature and zero where
        the net does not take a feature; w2 (3, 1, H) its output layer; H is the largest hidden size
        (a smaller net's extra rows are zero: tanh(0) w2 = 0). The input and output scales and eq 41's
        c are folded in (tanh(c s)/c). Why: one matmul, one tanh and one batched matmul (and as many in
        the backward) instead of three of each, and no bias broadcast: ~1.3x faster on 16 x 4000
        samples (measured); built from the parameters each call, so autograd reaches them. The extra
        inputs' features f (model.inputs) follow the velocities, unscaled.
        """
        nv, ne = (4 if self.cfg.abs_input else 2), self.cfg.n_net_extra
        features = nv + ne + 1
        nets = self._nets()
        H = max(net.hidden_layer.out_features for net in nets)
        W1, w2, b2 = [], [], []
        for net in nets:
            cols = self._columns(net) + tuple(range(nv, nv + ne)) + (features - 1,)
            select = torch.zeros(len(cols), features, dtype=net.in_scale.dtype, device=net.in_scale.device)
            select[range(len(cols)), cols] = 1.0
            hid = net.hidden_layer
            W = torch.cat([hid.weight / net.in_scale] + ([net.extra_weight] if ne else []) + [hid.bias.unsqueeze(1)],
                          dim=1)
            pad = H - hid.out_features
            W1.append(nn.functional.pad(net.c * W @ select, (0, 0, 0, pad)))
            w2.append(nn.functional.pad((net.out_scale / net.c) * net.output_layer.weight, (0, pad)))
            b2.append(net.out_scale * net.output_layer.bias)
        return torch.stack(W1), torch.stack(w2), torch.stack(b2)

    def _nets(self) -> tuple[CoefficientNet, CoefficientNet, CoefficientNet]:
        """theta_nn (eq 17), varphi_nn (eq 16), phi_nn (eq 14): the order of every stacked layout."""
        return self.theta_nn, self.varphi_nn, self.phi_nn

    def _columns(self, net: CoefficientNet) -> tuple[int, ...]:
        """The one weight layout: which input feature each column of ``net``'s hidden-layer weight reads,
        numbered v = 0, v_prev = 1, |v| = 2, |v_prev| = 3 (the kernel's W1 columns and the first features
        of ``_stacked_maps``). theta_nn and phi_nn read v, varphi_nn reads v and v_prev; with abs_input
        the absolute values follow."""
        inputs = (0, 1) if net is self.varphi_nn else (0,)
        return inputs + tuple(i + 2 for i in inputs) if net.abs_input else inputs

    def prior_lugre(self) -> LuGre:
        """The prior as LuGre parameters (tensors of the buffer)."""
        p = self.prior
        return LuGre(Fs=p[L.R_FS], Fc=p[L.R_FC], vs=p[L.R_VS], sigma0=p[L.R_S0], sigma1=p[L.R_S1], sigma2=0.0,
                     stribeck_exponent=p[L.R_DELTA])

    @property
    def correction_span(self) -> float:
        """v_c (m/s): the nets' correction holds up to it and fades to the prior by 2 v_c; 0: at every speed."""
        return float(self.prior[L.R_SPAN])

    def set_correction_span(self, span: float) -> None:
        """Weight a residual MBNN's correction by ``correction_weight`` of ``span`` (m/s, >= 0; 0: no weight)."""
        self._set_prior_speed(L.R_SPAN, "correction_span", span, "a correction span (a plain MBNN has no prior to "
                              "fade to)")

    @property
    def rest_speed(self) -> float:
        """v_r (m/s): the varphi net's correction is off up to it and full from 2 v_r on; 0: at every speed."""
        return float(self.prior[L.R_REST])

    def set_rest_speed(self, rest: float) -> None:
        """Weight a residual MBNN's varphi correction by ``rest_weight`` of ``rest`` (m/s, >= 0; 0: no weight)."""
        self._set_prior_speed(L.R_REST, "rest_speed", rest, "a rest speed (a plain MBNN has no prior to hold at rest)")

    def _set_prior_speed(self, field: int, name: str, value: float, what: str) -> None:
        """prior[field] = value (m/s): a residual MBNN's only (``what`` says why), finite and >= 0."""
        require(self.cfg.residual or value == 0, "model.residual", f"true for {what}", self.cfg.residual)
        require(math.isfinite(value) and value >= 0, name, ">= 0 m/s", value)
        with torch.no_grad():
            self.prior[field] = float(value)

    def use_prior(self, friction: LuGre) -> None:
        """Residual MBNN: the analytic functions for ``friction`` become the prior, the nets' outputs zero.

        Why: a tanh net's fit of a coefficient function stalls near 1e-3 relative error, ~0.5 N of friction in
        the difference phi z + sigma1 v; nets that learn only what the analytic model misses keep its accuracy
        (docs/design.md, residual nets).
        """
        require(self.cfg.residual, "model.residual", "true for use_prior", self.cfg.residual)
        self._set_prior(friction)
        with torch.no_grad():
            for net in (self.theta_nn, self.varphi_nn, self.phi_nn):
                net.output_layer.weight.zero_()
                net.output_layer.bias.zero_()
            if self.a_nn is not None:  # no additive force either: the model is the prior
                for p in (self.a_nn.output_layer.weight, self.a_nn.output_layer.bias, self.a_nn.linear.weight):
                    p.zero_()
            self.sigma1_gain.fill_(friction.sigma1 / float(self.sigma1_nominal))

    def forward(self, v_meas: Tensor, z0: Tensor | float = 0.0, method: str = "scan",
                x_meas: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Friction T_f (N) and bristle state z (m) over a measured velocity record (..., N) in m/s.

        The nets see v = v_meas + input_lead (v_meas - v_meas_prev), with v(-1) = v(0). x_meas: the
        measured position (..., N) in m, which model.inputs 'ripple' and 'position' need (as measured,
        not advanced). method 'scan' (the fast path) and 'loop' compute every network output for all
        samples at once and evaluate the z recurrence (eq 15) as a parallel scan or a sequential loop;
        'step' is the plain reference, ``step`` called once per sample. The record-constant inputs
        (the features of a long record, the residual's analytic prior) are kept for the last record
        seen (the same tensors, unmodified) and recomputed when the prior, the input lead or the
        record changes.
        """
        require(method in ("scan", "loop", "step"), "method", "one of 'scan', 'loop', 'step'", method)
        if method == "step":
            return self._forward_steps(v_meas, z0, x_meas)
        return self._friction_of(self._inputs(v_meas, x_meas), z0, method)

    def step(self, v: Tensor, v_prev: Tensor, z_prev: Tensor, x: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """One sample for a loop: (T_f(k), z(k)) from the nets' inputs v_k, v_{k-1} (m/s) and z(k-1) (m).

        v is the input velocity: v_meas(k) + input_lead (v_meas(k) - v_meas(k-1)), v_meas itself
        when model.input_lead = 0 (``lead_velocity``). z(k) = varphi z(k-1) + theta (v_k + v_{k-1})
        (eq 15), T_f(k) = phi z(k) + sigma1 v_k (eqs 13, 24) [+ a_nn(f_k) with model.inputs, f_k the
        features of v_k and the measured position x (m) at sample k].
        """
        f = self.extra_features(v, x)
        theta, varphi, phi = self._coefficients(v, v_prev, f)
        z = varphi * z_prev + theta * (v + v_prev)
        out = phi * z + self.sigma1 * v
        return (out if f is None else out + self.a_nn(f)), z

    def extra_features(self, v: Tensor, x: Tensor | None) -> Tensor | None:
        """``input_features`` of this model's config: (..., n) of the nets' input velocity v and position x."""
        return input_features(self.cfg, v, x)

    # -- internals: the nets' inputs, and the record-constant part kept between calls ----------------
    def _input_velocity(self, v_meas: Tensor) -> Tensor:
        """The nets' input over a measured record (..., N): v_meas advanced by model.input_lead samples."""
        return lead_velocity(v_meas, self.cfg.input_lead)

    def _input_key(self) -> tuple:
        """What the record-constant inputs depend on besides the record (no device sync: the prior's
        storage and version stand for its values)."""
        return (self.cfg.input_lead, self.cfg.abs_input, self.cfg.residual, self.stribeck, self.T,
                CoefficientNet.FEATURES_FIRST_MIN, self.prior.data_ptr(), self.prior._version,
                tuple(self.cfg.inputs), self.cfg.v_eps, self.cfg.pitch, self.cfg.harmonics, self.cfg.x_scale,
                tuple(self.cfg.net_inputs))

    def _inputs(self, v_meas: Tensor, x_meas: Tensor | None = None) -> "NetInputs":
        """The prepared inputs of a measured record, reused while the record and ``_input_key`` are unchanged.

        Why: training evaluates the nets on the same records every epoch, and the features and the
        prior are ~2-8 ms of a ~20 ms step. A record that requires grad is never kept. The position
        counts only where model.inputs use it.
        """
        x_meas = x_meas if self.cfg.needs_position else None
        x_key = None if x_meas is None else (x_meas.data_ptr(), tuple(x_meas.shape), x_meas._version)
        key = (v_meas.data_ptr(), tuple(v_meas.shape), v_meas._version, x_key, self._input_key())
        kept = getattr(self, "_kept_inputs", None)
        if kept is not None and kept[0] is v_meas and kept[1] is x_meas and kept[2] == key:
            return kept[3]
        v = self._input_velocity(v_meas)
        inp = self._prepare(v, previous(v), self.extra_features(v, x_meas))
        if not v_meas.requires_grad and not (x_meas is not None and x_meas.requires_grad):
            self._kept_inputs = (v_meas, x_meas, key, inp)
        return inp

    def _friction_of(self, inp: "NetInputs", z0: Tensor | float = 0.0, method: str = "scan") -> tuple[Tensor, Tensor]:
        """``forward`` from prepared inputs."""
        theta, varphi, phi = self._coefficients_of(inp)
        z = linear_recurrence(varphi, theta * (inp.v + inp.v_prev), z0, method)
        out = phi * z + self.sigma1 * inp.v
        return (out if inp.extra is None else out + self.a_nn(inp.extra)), z

    def _forward_steps(self, v_meas: Tensor, z0: Tensor | float = 0.0,
                       x_meas: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The reference: ``step`` called once per sample (networks evaluated per step)."""
        v = self._input_velocity(v_meas)
        z = torch.as_tensor(z0, dtype=v.dtype).expand(v.shape[:-1])
        v_prev = v[..., 0]
        fs, zs = [], []
        for k in range(v.shape[-1]):
            f, z = self.step(v[..., k], v_prev, z, None if x_meas is None else x_meas[..., k])
            v_prev = v[..., k]
            fs.append(f), zs.append(z)
        return torch.stack(fs, -1), torch.stack(zs, -1)

    def _set_prior(self, friction: LuGre) -> None:
        values = {L.R_FS: friction.Fs, L.R_FC: friction.Fc, L.R_VS: friction.vs, L.R_S0: friction.sigma0,
                  L.R_S1: friction.sigma1, L.R_DELTA: friction.stribeck_exponent,
                  L.R_STRIBECK: float(self.stribeck), L.R_ON: 1.0, L.R_T: self.T}
        with torch.no_grad():
            for i, val in values.items():
                self.prior[i] = float(val)

    # -- initialization ------------------------------------------------------------------------
    def fit_analytic(self, nominal: LuGre, iters: int = 300, dv_max: float = 2e-3, seed: int = 0,
                     joint_iters: int = 30) -> dict:
        """Fit each net to its analytic coefficient function (eqs 14, 16, 17) for ``nominal``.

        Returns the relative RMS fit error of each net.
        """
        require(not self.cfg.residual, "model.residual", "false for fit_analytic (a residual MBNN starts from "
                "use_prior)", self.cfg.residual)
        g = torch.Generator().manual_seed(seed)
        v = (torch.rand(4000, generator=g, dtype=torch.float64) * 2 - 1) * self.cfg.v_max
        v_prev = v + (torch.rand(4000, generator=g, dtype=torch.float64) * 2 - 1) * dv_max
        theta, varphi, phi = bilinear_coefficients(v, v_prev, self.T, nominal, self.stribeck)
        errors = {}
        for name, net, inp, target in (
            ("theta", self.theta_nn, v.unsqueeze(-1), theta),
            ("varphi", self.varphi_nn, torch.stack([v, v_prev], -1), varphi),
            ("phi", self.phi_nn, v.unsqueeze(-1), phi),
        ):
            scale = net.out_scale
            opt = torch.optim.LBFGS(net.parameters(), lr=1.0, max_iter=iters, tolerance_grad=1e-12,
                                    tolerance_change=1e-15, history_size=50, line_search_fn="strong_wolfe")

            def closure():
                opt.zero_grad()
                loss = ((net(inp) - target) / scale).pow(2).mean()
                loss.backward()
                return loss

            opt.step(closure)
            with torch.no_grad():
                errors[name] = float(((net(inp) - target).pow(2).mean().sqrt() / target.abs().max()))
        if joint_iters:
            errors.update(self.refine_friction(nominal, joint_iters))
        return errors

    def refine_friction(self, nominal: LuGre, iters: int = 30) -> dict:
        """Fit all three nets jointly so the MBNN's friction matches the analytic model's.

        Why: 0.3 % fit errors of the separate nets become ~8 N of friction error in the difference
        phi z + sigma1 v (docs/design.md). The teacher is the analytic bilinear model (eqs 13-17)
        with the nominal parameters on sinusoidal velocity records within
        v_max; Levenberg-Marquardt on the friction residual (N). With model.inputs the extra inputs'
        weights stay as they are (zero before training: the teacher has no position or ripple).
        """
        T, vmax = self.T, self.cfg.v_max
        t = torch.arange(0, 0.5, T, dtype=torch.float64)
        amps = torch.tensor([0.02, 0.1, 0.4, 0.9], dtype=torch.float64) * vmax
        freqs = torch.tensor([1.0, 2.0, 5.0], dtype=torch.float64)
        v = (amps[:, None, None] * torch.sin(2 * math.pi * freqs[None, :, None] * t)).reshape(-1, t.numel())
        v_prev = previous(v)
        theta, varphi, phi = bilinear_coefficients(v, v_prev, T, nominal, self.stribeck)
        target = phi * linear_recurrence(varphi, theta * (v + v_prev)) + nominal.sigma1 * v

        def residuals(th, vp, ph, s1):
            return (ph * linear_recurrence(vp, th * (v + v_prev)) + s1 * v - target).flatten(-2)

        def rms():
            with torch.no_grad():
                return float((self._friction_of(self._prepare(v, v_prev))[0] - target).pow(2).mean().sqrt())

        before = rms()
        opt = LevenbergMarquardt(self.parameters())
        for _ in range(iters):
            opt.step(lambda: coefficient_jacobian(self, v, residuals, velocity_only=True), lambda: rms() ** 2)
        return {"friction_rms_N_before_joint": before, "friction_rms_N": rms()}

    def reset_random(self, seed: int) -> None:
        torch.manual_seed(seed)
        for net in (self.theta_nn, self.varphi_nn, self.phi_nn):
            net.hidden_layer.reset_parameters()
            net.output_layer.reset_parameters()
        if self.a_nn is not None:  # its output stays as it is (zero from the start: no additive force)
            self.a_nn.hidden_layer.reset_parameters()

    # -- export for the compiled closed loop ---------------------------------------------------
    def export(self, hidden_max: int | None = None, extra_max: int | None = None,
               additive_max: int | None = None) -> dict[str, np.ndarray]:
        """Weights as the kernel's arrays for one model (see physics.loop.MBNNArrays).

        hidden_max, extra_max, additive_max: pad the nets' hidden rows, the extra feature columns and
        a_nn's hidden rows to these sizes with zeros (``pair_arrays`` stacks two models so); a model
        without model.inputs exports zero extra columns and a zero a_nn (its ``extra`` spec counts 0
        features, and the kernel runs the velocity-only step).
        """
        nets = self._nets()
        H = hidden_max or max(n.hidden_layer.out_features for n in nets)
        ne = self.cfg.n_extra
        E = max(extra_max or 0, ne)
        # W1 columns: v, v_prev, |v|, |v_prev| (zero where a net does not take that input), then the extra features
        W1, b1, w2 = np.zeros((3, H, 4 + E)), np.zeros((3, H)), np.zeros((3, H))
        b2, scale, c = np.zeros(3), np.zeros((3, 2)), np.zeros(3)
        f64 = lambda t: t.detach().cpu().double().numpy()  # noqa: E731
        for i, net in enumerate(nets):
            h = net.hidden_layer.out_features
            W1[i][:h, list(self._columns(net))] = f64(net.hidden_layer.weight)
            if net.extra:  # the columns of the features it reads
                W1[i][:h, [4 + j for j in net.extra_index]] = f64(net.extra_weight)
            b1[i, :h] = f64(net.hidden_layer.bias)
            w2[i, :h] = f64(net.output_layer.weight)[0]
            b2[i] = float(net.output_layer.bias.detach())
            scale[i] = float(net.in_scale), float(net.out_scale)
            c[i] = net.c
        Ha = max(additive_max or 1, self.a_nn.hidden_layer.out_features if ne else 1)
        aW1, ab1, aw2, alin, ab2, ascale = np.zeros((Ha, E)), np.zeros(Ha), np.zeros(Ha), np.zeros(E), 0.0, np.ones(2)
        if ne:
            a = self.a_nn
            h = a.hidden_layer.out_features
            aW1[:h, :ne], ab1[:h] = f64(a.hidden_layer.weight), f64(a.hidden_layer.bias)
            aw2[:h], alin[:ne] = f64(a.output_layer.weight)[0], f64(a.linear.weight)[0]
            ab2, ascale = float(a.output_layer.bias.detach()), np.array([float(a.out_scale), a.c])
        return dict(W1=W1, b1=b1, w2=w2, b2=b2, scale=scale, c=c, sigma1=float(self.sigma1.detach()),
                    prior=self.prior.detach().cpu().numpy().copy(), lead=float(self.cfg.input_lead),
                    extra=self.extra_spec(), aW1=aW1, ab1=ab1, aw2=aw2, ab2=ab2, alin=alin, ascale=ascale)

    def extra_spec(self) -> np.ndarray:
        """model.inputs as the kernel's spec vector (``physics.layout.EXTRA``): which features, and their constants."""
        cfg = self.cfg
        spec = np.zeros(L.N_EXTRA)
        spec[L.X_COUNT] = cfg.n_extra
        spec[L.X_DIRECTION] = float("direction" in cfg.inputs)
        spec[L.X_RIPPLE] = float("ripple" in cfg.inputs)
        spec[L.X_POSITION] = float("position" in cfg.inputs)
        spec[L.X_VEPS], spec[L.X_HARMONICS] = cfg.v_eps, cfg.harmonics
        spec[L.X_PITCH], spec[L.X_XSCALE] = cfg.pitch, cfg.x_scale
        return spec


def pair_arrays(start: LuGreMBNN, reverse: LuGreMBNN):
    """Stack a motion-start and a reversal network into the kernel's MBNNArrays (zero-padded to common sizes)."""
    from ..physics.loop import MBNNArrays

    models = (start, reverse)
    H = max(max(n.hidden_layer.out_features for n in m._nets()) for m in models)
    E = max(m.cfg.n_extra for m in models)
    Ha = max(m.a_nn.hidden_layer.out_features if m.a_nn is not None else 1 for m in models)
    s, r = (m.export(H, E, Ha) for m in models)
    return MBNNArrays(**{k: np.stack([np.asarray(s[k]), np.asarray(r[k])]) for k in s})


# ----------------------------------------------------------------------------
# Jacobians by forward-mode autograd (for Levenberg-Marquardt, learning.optim)
# ----------------------------------------------------------------------------
def coefficient_jacobian(model: "LuGreMBNN", v: Tensor, residuals, x: Tensor | None = None,
                         velocity_only: bool = False):
    """(r, J) of ``residuals(theta, varphi, phi, sigma1[, additive=a])`` w.r.t. model.parameters(), by autograd.

    v is the nets' input record (the measured one advanced by model.input_lead); x the measured
    position (model.inputs 'ripple', 'position'). With model.inputs, ``residuals`` also takes the
    additive force a_nn(f) (N, shape of v) as the keyword ``additive``. ``velocity_only``: the model as
    if it had no extra inputs (their weights get zero Jacobian columns; ``refine_friction``, whose
    teacher has no position).

    The nets are pointwise in time, so their per-sample Jacobians are cheap
    (each net's ``weight_jacobians``, in closed form); the forward-mode
    ``torch.func.jvp`` of ``residuals`` (recurrences and all), vmapped over the
    P parameter directions, then pushes them through with the primal pass run
    once. J has shape (M, P) in model.parameters() order.
    """
    from torch.func import jvp, vmap

    v_prev = previous(v)
    f = None if velocity_only else model.extra_features(v, x)
    extra = () if f is None else (f,)
    inputs = {"theta_nn": (v.unsqueeze(-1),) + extra, "varphi_nn": (torch.stack([v, v_prev], -1),) + extra,
              "phi_nn": (v.unsqueeze(-1),) + extra}
    if f is not None:
        inputs["a_nn"] = (f,)
    P = sum(p.numel() for p in model.parameters())
    tangents = {key: torch.zeros((P,) + v.shape, dtype=v.dtype, device=v.device) for key in inputs}
    d_sigma1 = torch.zeros(P, *([1] * v.ndim), dtype=v.dtype, device=v.device)
    with torch.no_grad():  # the coefficients (prior included); only the nets' parts have tangents
        prepared = model._prepare(v, v_prev, f)
        outputs = dict(zip(("theta_nn", "varphi_nn", "phi_nn"), model._unclipped_coefficients_of(prepared)))
        inside = outputs["varphi_nn"] >= VARPHI_MIN  # where the clip passes derivatives
        outputs["varphi_nn"] = outputs["varphi_nn"].clamp(min=VARPHI_MIN)
        if model.rest_speed > 0:  # and the upper clip of a network with a rest speed
            inside &= outputs["varphi_nn"] <= VARPHI_MAX
            outputs["varphi_nn"] = outputs["varphi_nn"].clamp(max=VARPHI_MAX)
        if f is not None:
            outputs["a_nn"] = model.a_nn(f)
        net_jacobians = {key: getattr(model, key).weight_jacobians(*inputs[key]) for key in inputs}
    offset = 0
    for name, p in model.named_parameters():
        k = p.numel()
        net_name = name.split(".")[0]
        if net_name in inputs:
            jac = net_jacobians[net_name][name[len(net_name) + 1:]]  # (*v.shape, *p.shape)
            tangents[net_name][offset:offset + k] = jac.reshape(v.shape + (k,)).movedim(-1, 0)
        elif name == "sigma1_gain":
            d_sigma1[offset] = model.sigma1_nominal
        offset += k
    if prepared.weight is not None and model.correction_span > 0:  # the weight scales the nets' derivatives alike
        for key in ("theta_nn", "varphi_nn", "phi_nn"):
            tangents[key] = tangents[key] * prepared.weight
    if prepared.rest is not None and model.rest_speed > 0:  # and varphi_nn's by its rest weight
        tangents["varphi_nn"] = tangents["varphi_nn"] * prepared.rest
    tangents["varphi_nn"] = tangents["varphi_nn"] * inside
    primals = tuple(outputs[n] for n in ("theta_nn", "varphi_nn", "phi_nn"))
    primals = primals + (model.sigma1.detach().reshape([1] * v.ndim),)
    dirs = (tangents["theta_nn"], tangents["varphi_nn"], tangents["phi_nn"], d_sigma1)
    if f is None:
        fn = residuals
    else:
        primals, dirs = primals + (outputs["a_nn"],), dirs + (tangents["a_nn"],)

        def fn(th, vp, ph, s1, add):
            return residuals(th, vp, ph, s1, additive=add)

    # vmap over the P directions of one jvp (jacfwd's own pattern): the primal pass runs once, unbatched
    r = fn(*primals)
    jt = vmap(lambda *t: jvp(fn, primals, t)[1])(*dirs)
    return r, jt.T
