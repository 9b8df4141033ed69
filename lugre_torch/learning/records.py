"""Training records (Fig. 5's data): a region's commands run on the real plant, as tensors.

``RegionConfig`` (Hydra group ``region``) draws the commands: the motion-start
family of eq 42, v = a (1 - exp(-m t)), or reversal sinusoids v = A sin(2 pi f t).
``record`` runs them in the closed loop without compensation and returns
``Records``: the applied force u, the measured velocity v_meas and the measured
position x_meas (what the learner sees), the true velocity and friction (for
plots), and the index where each record's cost window starts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np
import torch

from ..errors import require
from ..presets import load
from ..physics.commands import MAX_START_POSITION, motion_start, sine, time_grid
from ..physics.loop import Compensator, Loop, MBNNArrays, run_closed_loop
from ..physics.sensors import alpha_beta_pole


MM2 = 1e6  # (mm/s)^2 per (m/s)^2


WINDOWS = ("all", "after_first_peak", "after_measured_peak")  # region.window
REGIONS = ("start", "reverse", "all")  # region.name: the command family (the presets: configs/region/*.yaml)
# the command range each family draws from ('all', a log's windows, draws none)
OWN_RANGE = {"start": "rate", "reverse": "frequency_hz", "all": None}


@dataclass
class RegionConfig:
    """A training command set (Hydra group ``region``: ``start``, ``reverse`` or ``all``).

    The presets' values live in ``configs/region/<name>.yaml``: ``RegionConfig.preset("reverse")`` is
    ``region=reverse`` (``RegionConfig.preset("start", n_train=4)`` with changes). The fields left None here
    are the ones a preset gives; ``validate`` names one that is missing. ``name`` is the command family:
    - start: eq 42, v = a (1 - exp(-m t)), a in amplitude_mm_s, m in ``rate`` (1/s);
    - reverse: v = A sin(2 pi f t), A in amplitude_mm_s, f in ``frequency_hz``;
    - all: a recorded log's whole training span (no commands).
    ``rate`` belongs to start only and ``frequency_hz`` to reverse only (null for the other).
    """

    name: str = "start"
    n_train: int = 16
    n_heldout: int = 4
    duration: Optional[float] = None  # s per command
    amplitude_mm_s: Optional[tuple[float, float]] = None  # mm/s, a (start) or A (reverse)
    rate: Optional[tuple[float, float]] = None  # 1/s, eq 42's m (start only)
    frequency_hz: Optional[tuple[float, float]] = None  # f (reverse only)
    # where each record's cost window starts: "all" (sample 0); "after_first_peak" (the command's first
    # velocity peak); "after_measured_peak" (the stage's own first peak, see ``measured_peak``)
    window: Optional[str] = None
    threshold: Optional[float] = None  # (mm/s)^2, stop when E < threshold
    max_epochs: Optional[int] = None
    # epochs before the threshold (or the plateau rule) may stop training; 0: stop as soon as
    # E < threshold, the paper's rule
    min_epochs: int = 0
    # what v_n is compared with v_meas as: 'none', the nominal plant's velocity (the paper's eq 25);
    # 'alpha_beta', that velocity as the stage's alpha-beta filter would estimate it (the filter's lag
    # is then not counted as a friction error)
    nominal_sensor: Optional[str] = None
    seed: int = 0  # command sampling
    # where on the guide (m) and after how long a standstill (s) the records' commands start: record i starts
    # at rest at start_positions[i % P] and its command waits dwell_s[(i // P) % D] (the records then last
    # duration + max(dwell_s)); what a plant whose friction depends on the position and on time needs to see
    start_positions: list[float] = field(default_factory=lambda: [0.0])
    dwell_s: list[float] = field(default_factory=lambda: [0.0])

    @classmethod
    def preset(cls, name: str, **changes) -> "RegionConfig":
        """``configs/region/<name>.yaml`` with ``changes`` (field values) on top, as ``region=<name>`` composes it."""
        return load(cls, "region", name, changes)

    def __post_init__(self) -> None:
        for key in ("amplitude_mm_s", "rate", "frequency_hz"):  # a config gives lists
            value = getattr(self, key)
            if isinstance(value, list):
                setattr(self, key, tuple(value))

    @property
    def stribeck(self) -> bool:
        """The region's analytic g(v): Stribeck at the motion start only (the paper's modification)."""
        return self.name == "start"

    def validate(self, path: str = "region") -> "RegionConfig":
        require(self.name in REGIONS, f"{path}.name", "one of " + ", ".join(map(repr, REGIONS)), self.name)
        for key in ("duration", "window", "threshold", "max_epochs", "nominal_sensor"):
            require(getattr(self, key) is not None, f"{path}.{key}",
                    f"given (a preset sets it: RegionConfig.preset({self.name!r}), configs/region/{self.name}.yaml)")
        require(self.n_train >= 1, f"{path}.n_train", ">= 1", self.n_train)
        require(self.seed >= 0, f"{path}.seed", "an integer >= 0", self.seed)
        require(self.n_heldout >= 1, f"{path}.n_heldout", ">= 1", self.n_heldout)
        require(math.isfinite(self.duration) and self.duration > 0, f"{path}.duration", "> 0", self.duration)
        own = OWN_RANGE[self.name]
        for key in [k for k in ("rate", "frequency_hz") if k != own]:
            require(getattr(self, key) is None, f"{path}.{key}", f"null for region '{self.name}' (it uses "
                    f"{own or 'no commands'})", getattr(self, key))
        for key in ("amplitude_mm_s", own) if own else ():
            value = getattr(self, key)
            require(value is not None and len(value) == 2, f"{path}.{key}", "a range [lo, hi]", value)
            lo, hi = value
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
        for key, allowed, ok in (("start_positions", f"finite positions on the guide in [-{MAX_START_POSITION:g}, "
                                  f"{MAX_START_POSITION:g}] m", lambda x: abs(x) <= MAX_START_POSITION),
                                 ("dwell_s", "finite standstill times in [0, 60] s", lambda d: 0.0 <= d <= 60.0)):
            values = list(getattr(self, key))
            require(len(values) >= 1 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                             and math.isfinite(x) and ok(x) for x in values),
                    f"{path}.{key}", f"a non-empty list of {allowed}", values)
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
    # the measured position, m: the encoder reading as the closed loop measured it (quantized, with its
    # noise; ClosedLoopResult.x_meas), or a log's encoder position. What model.inputs 'ripple' and
    # 'position' see, in training and in the compiled loop alike. None: not recorded (velocity-only models)
    x_meas: torch.Tensor | None = None

    def to(self, device) -> "Records":
        return replace(self, u=self.u.to(device), v_meas=self.v_meas.to(device), v=self.v.to(device),
                       friction=self.friction.to(device), start=self.start.to(device),
                       x_meas=None if self.x_meas is None else self.x_meas.to(device))


def sample_commands(region: RegionConfig, dt: float, n: int, seed: int):
    """n commands of the region's family with uniformly sampled parameters; returns (commands, window starts).

    The starts are the command's first velocity peak (window 'after_first_peak' or
    'after_measured_peak', which ``record`` then moves to the stage's peak) or 0.
    """
    rng = np.random.default_rng(seed)
    t = time_grid(region.duration + max(region.dwell_s), dt)
    amps = rng.uniform(*region.amplitude_mm_s, n)
    cmds, starts = [], []
    for i in range(n):
        x0, dwell = start_condition(region, i)
        if region.name == "start":
            cmds.append(motion_start(t, amps[i], rng.uniform(*region.rate), dwell))
            starts.append(0)
        else:
            f = rng.uniform(*region.frequency_hz)
            cmds.append(sine(t, amps[i], 2 * math.pi * f, dwell))
            starts.append(int(round((0.25 / f + dwell) / dt)) if region.window != "all" else 0)
        if x0 or dwell:
            cmds[-1] = replace(cmds[-1], label=f"{cmds[-1].label} at x = {x0 * 1e3:g} mm after {dwell:g} s")
    return cmds, starts


def start_condition(region: RegionConfig, i: int) -> tuple[float, float]:
    """Record i's start position (m) and standstill before its command (s): the grid start_positions x dwell_s
    in order, positions fastest, repeated (so n_train = P x D covers every pair once)."""
    p = len(region.start_positions)
    return float(region.start_positions[i % p]), float(region.dwell_s[(i // p) % len(region.dwell_s)])


def measured_peak(v_meas: np.ndarray, command_peak: int, half_period: int) -> int:
    """Window 'after_measured_peak': the largest v_meas within half a period after the command's first peak.

    Why the stage's own peak: there its acceleration is zero, so the sensor model's premise (the filter settled on
    v_meas) holds, which it does not while a stuck stage is still breaking away (docs/measurements.md). The search
    stops at the middle of what is left of the record, so the window keeps at least half of it.
    """
    end = min(command_peak + half_period, (command_peak + v_meas.shape[-1]) // 2)
    return command_peak + int(np.argmax(v_meas[command_peak:max(end, command_peak + 1)]))


def run_commands(loop: Loop, region: RegionConfig, heldout: bool = False, compensator: Optional[Compensator] = None,
                 mbnn: Optional[MBNNArrays] = None):
    """The region's training (or held-out) commands run in the closed loop, each from its start condition: (the
    commands, their window starts, the ``ClosedLoopResult``). ``record``'s draw; ``compensator``: as there."""
    n = region.n_heldout if heldout else region.n_train
    cmds, starts = sample_commands(region, loop.dt, n, region.seed + (7919 if heldout else 0))
    x0 = np.array([start_condition(region, i)[0] for i in range(n)])
    res = run_closed_loop(loop, np.stack([c.v for c in cmds]), np.stack([c.a for c in cmds]),
                          np.stack([c.x for c in cmds]), None if compensator is None else [compensator] * n, mbnn,
                          x0=x0)
    return cmds, starts, res


def record(loop: Loop, region: RegionConfig, heldout: bool = False, compensator: Optional[Compensator] = None,
           mbnn: Optional[MBNNArrays] = None) -> Records:
    """Run the region's commands on the real plant (closed loop, without compensation by default).

    With region.nominal_sensor 'alpha_beta' the records carry the loop's alpha-beta filter pole.
    compensator (and mbnn, the networks an MBNN compensator runs): the compensator in the loop while the
    commands are recorded (records of a compensated stage); u is then the whole force the stage was given.
    """
    cmds, starts, res = run_commands(loop, region, heldout, compensator, mbnn)
    if region.window == "after_measured_peak":  # the command's quarter period is its first peak
        starts = [measured_peak(res.v_meas[b], k, 2 * k) for b, k in enumerate(starts)]
    f64 = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    pole = None
    if region.nominal_sensor == "alpha_beta":
        region.check_sensor_model(loop.sensors.estimator)
        pole = alpha_beta_pole(loop.sensors.filter_bandwidth_hz, loop.dt)
    return Records(f64(res.u), f64(res.v_meas), f64(res.v), f64(res.friction),
                   torch.as_tensor(starts, dtype=torch.long), [c.label for c in cmds], pole, f64(res.x_meas))


def concat_records(*parts: Records) -> Records:
    """Records of equal length stacked along the batch (labels joined; x_meas kept only if every part has it;
    the sensor pole of the first part, which all must share)."""
    first = parts[0]
    require(all(p.u.shape[-1] == first.u.shape[-1] for p in parts), "records", "of one length to concatenate",
            [p.u.shape[-1] for p in parts])
    require(all(p.sensor_pole == first.sensor_pole for p in parts), "records", "of one sensor model to concatenate",
            [p.sensor_pole for p in parts])
    cat = lambda name: torch.cat([getattr(p, name) for p in parts], 0)  # noqa: E731
    x = cat("x_meas") if all(p.x_meas is not None for p in parts) else None
    return Records(cat("u"), cat("v_meas"), cat("v"), cat("friction"), cat("start"),
                   [lab for p in parts for lab in p.labels], first.sensor_pole, x)
