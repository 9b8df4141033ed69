"""Learning architecture of Fig. 5: the real plant's records train the MBNN through the nominal plant.

Each command drives the real plant in closed loop (no compensation), which
yields the applied force u and the measured velocity v_meas. The nominal
plant 1/(Js+B), exactly discretized for the held force, is driven by
u - T_f_hat (T_f_hat: the MBNN on v_meas) and gives v_n; the cost is
E = 1/2 mean (v_n - v_meas)^2 in (mm/s)^2 (eq 25) over the region's window.
Gradients come from autograd through the z recurrence and the nominal plant,
both first-order linear recurrences evaluated by a parallel scan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from .commands import motion_start, sine, time_grid
from .control import Loop, run_closed_loop
from .errors import require
from .mbnn import LuGreMBNN, LevenbergMarquardt, NetInputs, coefficient_jacobian, lead_velocity, previous
from .friction import bilinear_coefficients
from .params import LuGre, Stage
from .plant import NominalPlant
from .sensors import alpha_beta_pole, alpha_beta_response
from .scan import constant_recurrence, linear_recurrence

MM2 = 1e6  # (mm/s)^2 per (m/s)^2
WINDOWS = ("all", "after_first_peak", "after_measured_peak")  # region.window


@dataclass
class RegionConfig:
    """A training command set (Hydra group ``region``)."""

    name: str = "start"  # "start": eq 42 family; "reverse": sinusoids
    n_train: int = 16
    n_heldout: int = 4
    duration: float = 1.0  # s per command
    amplitude_mm_s: tuple[float, float] = (25.0, 40.0)
    rate: tuple[float, float] = (2.0, 9.0)  # 1/s, eq 42's m (start)
    frequency_hz: tuple[float, float] = (0.5, 5.0)  # (reverse)
    # "all"; "after_first_peak": the cost starts at the command's first velocity peak;
    # "after_measured_peak": at the stage's first velocity peak (see ``measured_peak``)
    window: str = "all"
    threshold: float = 0.01  # (mm/s)^2, stop when E < threshold
    max_epochs: int = 200
    # epochs before the threshold (or the plateau rule) may stop training; 0: stop as soon as
    # E < threshold, the paper's rule
    min_epochs: int = 0
    # what v_n is compared with v_meas as: 'none', the nominal plant's velocity (the paper's eq 25);
    # 'alpha_beta', that velocity as the stage's alpha-beta filter would estimate it (the filter's lag
    # is then not counted as a friction error)
    nominal_sensor: str = "none"
    seed: int = 0  # command sampling

    @property
    def stribeck(self) -> bool:
        """The region's analytic g(v): Stribeck at the motion start only (the paper's modification)."""
        return self.name == "start"

    def validate(self, path: str = "region") -> "RegionConfig":
        require(self.name in ("start", "reverse"), f"{path}.name", "one of 'start', 'reverse'", self.name)
        require(self.n_train >= 1, f"{path}.n_train", ">= 1", self.n_train)
        require(self.n_heldout >= 1, f"{path}.n_heldout", ">= 1", self.n_heldout)
        require(math.isfinite(self.duration) and self.duration > 0, f"{path}.duration", "> 0", self.duration)
        for key in ("amplitude_mm_s", "rate", "frequency_hz"):
            lo, hi = getattr(self, key)
            require(math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi, f"{path}.{key}",
                    "a range [lo, hi] with 0 < lo <= hi", [lo, hi])
        require(self.window in WINDOWS, f"{path}.window", "one of " + ", ".join(map(repr, WINDOWS)), self.window)
        if self.name == "reverse" and self.window != "all":
            first_peak = 0.25 / self.frequency_hz[0]
            require(self.duration > 2 * first_peak, f"{path}.duration",
                    f"> {2 * first_peak:g} s so the window after the first peak at {self.frequency_hz[0]:g} Hz "
                    "is not empty", self.duration)
        require(math.isfinite(self.threshold) and self.threshold > 0, f"{path}.threshold", "> 0 (mm/s)^2",
                self.threshold)
        require(self.max_epochs >= 1, f"{path}.max_epochs", ">= 1", self.max_epochs)
        require(0 <= self.min_epochs <= self.max_epochs, f"{path}.min_epochs",
                f"in [0, max_epochs = {self.max_epochs}]", self.min_epochs)
        require(self.nominal_sensor in ("none", "alpha_beta"), f"{path}.nominal_sensor", "one of 'none', 'alpha_beta'",
                self.nominal_sensor)
        return self

    def check_sensor_model(self, estimator: str, path: str = "region") -> None:
        """A sensor model needs a filter to model: nominal_sensor 'alpha_beta' only with that estimator."""
        require(self.nominal_sensor == "none" or estimator == "alpha_beta", f"{path}.nominal_sensor",
                "'none' with sensors.estimator=true (no filter to model)", self.nominal_sensor)


@dataclass
class Records:
    """Closed-loop records of a command set, float64 tensors (batch, N), SI units."""

    u: torch.Tensor
    v_meas: torch.Tensor
    v: torch.Tensor  # true velocity (for plots only; the learner never sees it)
    friction: torch.Tensor  # true friction (for plots only)
    start: torch.Tensor  # (batch,) long: index where the cost window starts
    labels: list[str] = field(default_factory=list)
    # the learner's model of how v_meas was estimated (region.nominal_sensor): the alpha-beta
    # filter's pole, so that v_n is compared as that filter would see it; None: v_n itself (eq 25)
    sensor_pole: float | None = None
    # the nets' record-constant inputs, by the model's input_key (net_inputs); not carried by ``to``
    _net_inputs: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def net_inputs(self, model: LuGreMBNN) -> NetInputs:
        """``model.record_inputs(v_meas)``, computed once per model input_key (the last one is kept)."""
        key = model.input_key()
        if key not in self._net_inputs:
            self._net_inputs = {key: model.record_inputs(self.v_meas)}
        return self._net_inputs[key]

    def to(self, device) -> "Records":
        return replace(self, u=self.u.to(device), v_meas=self.v_meas.to(device), v=self.v.to(device),
                       friction=self.friction.to(device), start=self.start.to(device))


def sample_commands(region: RegionConfig, dt: float, n: int, seed: int):
    """n commands of the region's family with uniformly sampled parameters; returns (commands, window starts).

    The starts are the command's first velocity peak (window 'after_first_peak' or
    'after_measured_peak', which ``record`` then moves to the stage's peak) or 0.
    """
    rng = np.random.default_rng(seed)
    t = time_grid(region.duration, dt)
    amps = rng.uniform(*region.amplitude_mm_s, n)
    cmds, starts = [], []
    for i in range(n):
        if region.name == "start":
            cmds.append(motion_start(t, amps[i], rng.uniform(*region.rate)))
            starts.append(0)
        else:
            f = rng.uniform(*region.frequency_hz)
            cmds.append(sine(t, amps[i], 2 * math.pi * f))
            starts.append(int(round(0.25 / f / dt)) if region.window != "all" else 0)
    return cmds, starts


def measured_peak(v_meas: np.ndarray, command_peak: int, half_period: int) -> int:
    """Window 'after_measured_peak': the largest v_meas within half a period after the command's first peak.

    Why: a stage that stuck through the command's peak is still breaking away there (measured: a
    4.9 Hz, 30 mm/s command's stage peaks 32 ms later), and there the sensor model's premise, the
    alpha-beta filter settled on v_meas at the window start, fails: that one command scored 5x the
    others' cost. At the stage's own peak its acceleration is zero. The search stops at the middle of
    what is left of the record, so the window keeps at least half of it.
    """
    end = min(command_peak + half_period, (command_peak + v_meas.shape[-1]) // 2)
    return command_peak + int(np.argmax(v_meas[command_peak:max(end, command_peak + 1)]))


def record(loop: Loop, region: RegionConfig, heldout: bool = False) -> Records:
    """Run the region's commands on the real plant (closed loop, no compensation).

    With region.nominal_sensor 'alpha_beta' the records carry the loop's alpha-beta filter pole.
    """
    n = region.n_heldout if heldout else region.n_train
    cmds, starts = sample_commands(region, loop.dt, n, region.seed + (7919 if heldout else 0))
    res = run_closed_loop(loop, np.stack([c.v for c in cmds]), np.stack([c.a for c in cmds]),
                          np.stack([c.x for c in cmds]))
    if region.window == "after_measured_peak":  # the command's quarter period is its first peak
        starts = [measured_peak(res.v_meas[b], k, 2 * k) for b, k in enumerate(starts)]
    f64 = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    pole = None
    if region.nominal_sensor == "alpha_beta":
        region.check_sensor_model(loop.sensors.estimator)
        pole = alpha_beta_pole(loop.sensors.filter_bandwidth_hz, loop.dt)
    return Records(f64(res.u), f64(res.v_meas), f64(res.v), f64(res.friction),
                   torch.as_tensor(starts, dtype=torch.long), [c.label for c in cmds], pole)


def _nominal_velocity(force: torch.Tensor, rec: Records, plant: NominalPlant, method: str = "scan") -> torch.Tensor:
    """v_n of the nominal plant driven by ``force`` (..., batch, N): v_meas at each window start, zero before it.

    With ``rec.sensor_pole``: v_n as the alpha-beta filter would estimate it
    from the nominal plant's (exact, unquantized) motion, the filter taken as
    settled on v_meas at the window start (the stage at rest, or at its first
    velocity peak): there v_hat = v_meas, afterwards v_meas(start) + the
    filter's response to the mean velocity's departure from it.
    """
    k = torch.arange(force.shape[-1], device=force.device)
    start = rec.start.unsqueeze(1)
    # v_n[k] = a v_n[k-1] + b force[k-1] (exact ZOH); no drive before the window start, so v_n is zero
    # there and the start's drive v_meas is its value (the recurrence restarts with one constant a)
    drive = torch.cat([torch.zeros_like(force[..., :1]), plant.b * force[..., :-1]], dim=-1)
    drive = torch.where(k < start, 0.0, drive)
    drive = torch.where(k == start, rec.v_meas, drive)
    v_n = constant_recurrence(plant.a, drive, method)
    if rec.sensor_pole is None:
        return v_n
    v0 = rec.v_meas.gather(1, start)
    # the encoder sees the mean velocity over each sample (index k: over [k-1, k])
    departure = plant.mean_velocity(v_n[..., :-1], force[..., :-1]) - v0
    departure = torch.where(k[1:] <= start, 0.0, departure)
    departure = torch.cat([torch.zeros_like(departure[..., :1]), departure], dim=-1)
    return torch.where(k < start, 0.0, v0 + alpha_beta_response(departure, rec.sensor_pole, method))


def nominal_response(model: LuGreMBNN, nominal: Stage, rec: Records, method: str = "scan"):
    """v_n of the nominal plant driven by u - T_f_hat, restarted at each window start; also T_f_hat.

    method: 'scan' (the fast path: networks on the whole record at once,
    parallel scans), 'loop' (same, sequential recurrences) or 'step' (the
    plain reference: ``LuGreMBNN.step`` called sample by sample, sequential
    nominal plant).
    """
    if method == "step":
        friction, _ = model.forward_loop(rec.v_meas)
        method = "loop"
    else:
        friction, _ = model.friction_of_prepared(rec.net_inputs(model), method=method)
    plant = NominalPlant(nominal.J, nominal.B, model.T)
    v_n = _nominal_velocity(rec.u - friction, rec, plant, method)
    return v_n, friction


def _window_cost(v_n: torch.Tensor, rec: Records) -> torch.Tensor:
    window = torch.arange(v_n.shape[-1], device=v_n.device).unsqueeze(0) >= rec.start.unsqueeze(1)
    err2 = (v_n - rec.v_meas).pow(2) * window
    return 0.5 * MM2 * err2.sum() / window.sum()


def cost(model: LuGreMBNN, nominal: Stage, rec: Records, method: str = "scan") -> torch.Tensor:
    """E = 1/2 mean over the window of (v_n - v_meas)^2, in (mm/s)^2 (eq 25)."""
    v_n, _ = nominal_response(model, nominal, rec, method)
    return _window_cost(v_n, rec)


def floor_cost(true: Stage, rec: Records, T: float) -> float:
    """E of a learner that knew the simulated plant exactly: what the measurement alone costs.

    Its nominal plant has the true J and B, and its friction estimate is the
    force the stage felt, held over each sample: F[k] = u[k] - (v[k+1] - a v[k]) / b
    from the true velocity (known in simulation only). With an exact sensor
    (v_meas = v) this is zero to rounding; the rest is the alpha-beta filter's
    lag and the encoder's quantization, less with ``rec.sensor_pole``.
    """
    plant = NominalPlant(true.J, true.B, T)
    v = rec.v
    felt = rec.u[:, :-1] - (v[:, 1:] - plant.a * v[:, :-1]) / plant.b
    felt = torch.cat([felt, rec.friction[:, -1:]], dim=-1)  # the last sample drives nothing in the window
    return float(_window_cost(_nominal_velocity(rec.u - felt, rec, plant), rec))


# ----------------------------------------------------------------------------
# Jacobian of the residuals by forward-mode autograd (for Levenberg-Marquardt)
# ----------------------------------------------------------------------------
def _coefficient_residuals(nominal: Stage, rec: Records, T: float, input_lead: float = 0.0):
    """residuals(theta, varphi, phi, sigma1[, nominal_plant]): (v_n - v_meas) in mm/s over the window,
    from coefficient sequences (any leading dims broadcast) at the nets' input (v_meas advanced by
    ``input_lead`` samples), through ``nominal``'s plant unless another is given. Shared by the nets'
    Jacobian and ``identify_lugre``."""
    plant = NominalPlant(nominal.J, nominal.B, T)
    v = lead_velocity(rec.v_meas, input_lead)
    v_prev = previous(v)
    window = torch.arange(v.shape[-1], device=v.device).unsqueeze(0) >= rec.start.unsqueeze(1)

    def residuals(theta, varphi, phi, sigma1, nominal_plant: NominalPlant | None = None):
        z = linear_recurrence(varphi, theta * (v + v_prev), 0.0, "scan")
        v_n = _nominal_velocity(rec.u - (phi * z + sigma1 * v), rec, nominal_plant or plant)
        return ((v_n - rec.v_meas) * 1e3)[..., window]

    return residuals


def residual_jacobian(model: LuGreMBNN, nominal: Stage, rec: Records):
    """(r, J): residuals in mm/s over the window (M,) and their Jacobian (M, P) w.r.t. model.parameters().

    Both by autograd (``mbnn.coefficient_jacobian``): per-sample Jacobians of
    each net w.r.t. its weights, pushed through the z recurrence and the
    nominal plant by one forward-mode jvp carrying all P directions at once.
    """
    return coefficient_jacobian(model, model.input_velocity(rec.v_meas),
                                _coefficient_residuals(nominal, rec, model.T, model.cfg.input_lead))


# ----------------------------------------------------------------------------
# Re-identifying the LuGre parameters (model.init = 'identified')
# ----------------------------------------------------------------------------
def identify_lugre(nominal: Stage, rec: Records, T: float, stribeck: bool, iters: int = 20,
                   input_lead: float = 0.0, identify_plant: bool = False) -> tuple[Stage, dict]:
    """LuGre parameters of the analytic bilinear model (eqs 13-17) that minimize the cost (eq 25) on ``rec``.

    Why: the real plant's friction has drifted from Table 1 (by tens of %),
    and nets started on the nominal coefficient functions have a long way to
    go through a badly conditioned landscape. With the nets replaced by their
    analytic forms the same cost is a least-squares problem in 3 parameters
    (Fc, sigma0, sigma1; 5 with Stribeck: also Fs - Fc and vs), solved by
    Levenberg-Marquardt over their log-ratios to the nominal values, the
    Jacobian by forward-mode autograd. The identified functions then become
    the residual nets' prior (or the plain nets are fitted to them), and the
    nets are trained as usual.

    With ``identify_plant`` the nominal plant's J and B are identified too
    (2 more log-ratios): the nets cannot represent an inertia error, whose
    force J' dv/dt at 5 Hz reversals is worth ~0.008 (mm/s)^2 of cost for a
    1 % error (measured with the true friction). Returns ``nominal`` with the
    identified friction (and J, B), and a report.
    """
    from torch.func import jvp

    p0 = nominal.friction
    names = ["Fc", "sigma0", "sigma1"] + (["Fs", "vs"] if stribeck else []) + (["J", "B"] if identify_plant else [])
    coefficient_residuals = _coefficient_residuals(nominal, rec, T, input_lead)
    v = lead_velocity(rec.v_meas, input_lead)  # the analytic model sees what the nets will see
    v_prev = previous(v)

    def params(q: torch.Tensor) -> tuple[LuGre, dict]:
        """LuGre with each parameter = nominal * exp(q_i); q has a leading dim (one row per direction)."""
        col = {n: q[:, i].reshape(-1, 1, 1) for i, n in enumerate(names)}
        Fc = p0.Fc * torch.exp(col["Fc"])
        Fs = Fc + (p0.Fs - p0.Fc) * torch.exp(col["Fs"]) if stribeck else Fc  # keeps Fs >= Fc
        vs = p0.vs * torch.exp(col["vs"]) if stribeck else torch.full_like(Fc, p0.vs)
        plant = {n: getattr(nominal, n) * torch.exp(col[n]) for n in ("J", "B")} if identify_plant else {}
        return replace(p0, Fc=Fc, Fs=Fs, vs=vs, sigma0=p0.sigma0 * torch.exp(col["sigma0"]),
                       sigma1=p0.sigma1 * torch.exp(col["sigma1"])), plant

    def residuals(q: torch.Tensor) -> torch.Tensor:
        p, plant = params(q)
        nominal_plant = NominalPlant(plant["J"], plant["B"], T) if plant else None
        return coefficient_residuals(*bilinear_coefficients(v, v_prev, T, p, stribeck), p.sigma1, nominal_plant)

    q = torch.nn.Parameter(torch.zeros(len(names), dtype=torch.float64, device=v.device))
    k = len(names)

    def residual_jacobian_fn():
        primal = q.detach().unsqueeze(0).expand(k, k).contiguous()
        r, jt = jvp(residuals, (primal,), (torch.eye(k, dtype=q.dtype, device=q.device),))
        return r[0], jt.T

    def cost_fn():
        with torch.no_grad():
            return 0.5 * residuals(q.detach().unsqueeze(0)).pow(2).mean()

    before = float(cost_fn())
    opt = LevenbergMarquardt([q])
    for _ in range(iters):
        e0, e1 = opt.step(residual_jacobian_fn, cost_fn)
        if e1 >= e0 * (1 - 1e-6):  # converged (or no further step accepted)
            break
    with torch.no_grad():
        p, plant = params(q.detach().unsqueeze(0))
    one = lambda x: float(x.reshape(-1)[0])  # noqa: E731
    friction = replace(p0, **{n: one(getattr(p, n)) for n in ("Fc", "Fs", "vs", "sigma0", "sigma1")})
    identified = replace(nominal, friction=friction, **{n: one(x) for n, x in plant.items()})
    report = {"cost_nominal_params": before, "cost_identified_params": float(cost_fn()),
              "identified": {n: getattr(friction, n) for n in names if n not in plant}}
    if identify_plant:
        report["identified_plant"] = {"J": identified.J, "B": identified.B}
    return identified, report


# ----------------------------------------------------------------------------
# The training run (scripts/train.py)
# ----------------------------------------------------------------------------
@dataclass
class OptimConfig:
    """Optimizer (Hydra group ``optim``): 'lm' (default), 'adam', or 'sgd' (the paper's eq 38)."""

    name: str = "lm"
    lr: float = 1e-3  # adam / sgd learning rate (eta of eq 38)
    lm_lambda: float = 1e-2  # initial Levenberg-Marquardt damping
    grad_clip: float = 0.0  # adam / sgd: clip the gradient norm (0 = off)

    def validate(self, path: str = "optim") -> "OptimConfig":
        require(self.name in ("lm", "adam", "sgd"), f"{path}.name", "one of 'lm', 'adam', 'sgd'", self.name)
        require(math.isfinite(self.lr) and self.lr > 0, f"{path}.lr", "> 0", self.lr)
        require(math.isfinite(self.lm_lambda) and self.lm_lambda > 0, f"{path}.lm_lambda", "> 0", self.lm_lambda)
        require(math.isfinite(self.grad_clip) and self.grad_clip >= 0, f"{path}.grad_clip", ">= 0", self.grad_clip)
        return self


def resolve_device(name: str) -> torch.device:
    require(name in ("cpu", "cuda", "auto"), "device", "one of 'cpu', 'cuda', 'auto'", name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda":
        require(torch.cuda.is_available(), "device", "'cpu' or 'auto' (no CUDA device is available)", name)
    return torch.device(name)
