"""The 2 kHz sampled servo loop: PI velocity loop, P position loop, feedforward, compensator hook.

``run_closed_loop`` packs plant, sensors, controller and one compensator per
experiment into the compiled kernel ``_kernels.closed_loop`` and returns the
recorded signals. The same loop serves every compensator.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import _kernels as K
from . import layout as L
from ._kernels import state_blend_step  # noqa: F401 - re-exported: the state blend for Python callers (evaluate)
from .layout import COMPENSATOR_KINDS, MBNN_KIND_CODES
from ..errors import ConfigError, require
from ..presets import load
from .params import Effects, LuGre, Stage, StribeckSwitch, _finite, drifted_table1
from .integrate import IntegratorConfig
from .plant import check_steps, plant_vector
from .sensors import Sensors, alpha_beta_gains


@dataclass(frozen=True)
class SampledLoop:
    """The sampled loop's constants on the nominal plant 1/(Js+B) held over each sample (``Loop.sampled_loop``):
    the gains Kp (N s/m), Ki (N/m), Kx (1/s), the alpha-beta filter's alpha, beta, J (kg), B (N s/m), dt (s), and
    the exact one-sample discretization v' = a v + b u, x' = x + cx v + (dt - cx) / B u."""

    kp: float
    ki: float
    kx: float
    alpha: float
    beta: float
    J: float
    B: float
    dt: float
    a: float  # exp(-B dt / J)
    b: float  # (1 - a) / B, m/s per N
    cx: float  # J / B (1 - a), s
    true_estimate: bool  # the loop reads the true x, v instead of the alpha-beta filter


@dataclass
class Controller:
    """PI velocity loop designed on the nominal plant 1/(Js+B), optional P position loop.

    Closed-loop characteristic polynomial J s^2 + (B + Kp) s + Ki set to
    J (s^2 + 2 zeta wn s + wn^2): Kp = 2 zeta wn J - B, Ki = wn^2 J,
    wn = 2 pi bandwidth_hz (the paper: 5 Hz). feedforward adds
    J a_ref + B v_ref with the nominal J, B. force_limit (N) saturates u;
    null means none.
    """

    bandwidth_hz: float = 5.0
    damping: float = 1.0
    feedforward: bool = True
    position_loop: bool = True  # the paper's P position loop on x_ref = integral of v_ref
    position_bandwidth_hz: float = 5.0  # P position gain Kx = 2 pi f, 1/s
    force_limit: Optional[float] = None

    def validate(self, path: str = "controller") -> "Controller":
        _finite(path, self)
        require(self.bandwidth_hz > 0, f"{path}.bandwidth_hz", "> 0", self.bandwidth_hz)
        require(self.damping > 0, f"{path}.damping", "> 0", self.damping)
        require(self.position_bandwidth_hz > 0, f"{path}.position_bandwidth_hz", "> 0", self.position_bandwidth_hz)
        if self.force_limit is not None:
            require(math.isfinite(self.force_limit) and self.force_limit > 0, f"{path}.force_limit",
                    "> 0 and finite, or null", self.force_limit)
        return self

    def gains(self, nominal: Stage) -> tuple[float, float]:
        """(Kp N s/m, Ki N/m) from the bandwidth on the nominal plant."""
        wn = 2 * math.pi * self.bandwidth_hz
        kp, ki = 2 * self.damping * wn * nominal.J - nominal.B, wn * wn * nominal.J
        if kp <= 0:
            raise ConfigError(f"controller.bandwidth_hz: too low for this plant, Kp = {kp:.3g} <= 0; "
                              f"must exceed B/(4 pi zeta J) = {nominal.B / (4 * math.pi * self.damping * nominal.J):.3g} Hz")
        return kp, ki


# float64 arrays per sample and experiment of run_closed_loop: the command (3), the noise (2), the outputs (10)
CLOSED_LOOP_BYTES_PER_SAMPLE = 15 * 8



@dataclass
class Compensator:
    """One friction compensator on the loop; its estimate is added to the control force.

    none; coulomb: Fc sgn(v); static: g(v) sgn(v) + sigma2 v with Stribeck;
    observer: the LuGre model with ``friction`` and ``switch`` run on the
    measured velocity (the oracle when they are the true plant's);
    mbnn_start / mbnn_reverse: one trained network; mbnn_time: eqs 39-40
    with t1, t2; mbnn_state: the blend ramps from the start to the reversal
    network over blend_time once |v_meas| exceeds exit_velocity, and back
    to the start network after standing still (|v_meas| < standstill_velocity
    for rearm_time); true_friction: the true plant's own friction at its true
    state at t_k (``_kernels.true_disturbance``), not realizable on hardware.
    """

    kind: str = "none"
    friction: LuGre = field(default_factory=LuGre)
    effects: Effects = field(default_factory=Effects)  # observer: the model's ripple and level effects (the oracle's)
    switch: StribeckSwitch = field(default_factory=StribeckSwitch)
    t1: float = 0.4
    t2: float = 0.6
    exit_velocity: float = 0.023  # m/s
    standstill_velocity: float = 1e-4  # m/s
    rearm_time: float = 0.5  # s
    blend_time: float = 0.2  # s
    estimate_limit: float = 0.0  # N, clip an MBNN estimate to +-this (0: off)
    input_lead: float = 0.0  # observer: samples its input v_meas is advanced by, v + lead (v - v_prev)

    def row(self) -> np.ndarray:
        if self.kind not in COMPENSATOR_KINDS:
            raise ConfigError(f"compensator.kind: must be one of {', '.join(COMPENSATOR_KINDS)} (got {self.kind!r})")
        require(self.t2 > self.t1, "compensator.t2", f"> t1 = {self.t1}", self.t2)
        require(self.blend_time > 0, "compensator.blend_time", "> 0", self.blend_time)
        require(math.isfinite(self.input_lead) and 0 <= self.input_lead <= 4, "compensator.input_lead",
                "in [0, 4] samples", self.input_lead)
        plant = plant_vector(Stage(friction=self.friction, effects=self.effects), self.switch)
        return L.COMPENSATOR.vector(np.concatenate([plant, np.zeros(L.N_COMP - L.N_PLANT)]), T1=self.t1, T2=self.t2,
                                    VEXIT=self.exit_velocity, VSTILL=self.standstill_velocity, REARM=self.rearm_time,
                                    BLEND=self.blend_time, CLIP=self.estimate_limit, LEAD=self.input_lead)


@dataclass
class MBNNArrays:
    """Two LuGre MBNNs (0: motion start, 1: reversal) as the kernel's arrays, see ``learning.mbnn.LuGreMBNN.export``.

    E extra feature columns (model.inputs; 0 for velocity-only models) follow the 4 velocity columns
    of W1; ``extra`` says which features each model computes (``layout.EXTRA``), the a* arrays hold
    its additive net a_nn (zeros for a model without extra inputs). Left out, they are those of two
    velocity-only models.
    """

    W1: np.ndarray  # (2, 3, H, 4 + E): inputs v, v_prev, |v|, |v_prev|, then the E extra features
    b1: np.ndarray  # (2, 3, H)
    w2: np.ndarray  # (2, 3, H)
    b2: np.ndarray  # (2, 3)
    scale: np.ndarray  # (2, 3, 2): input scale (m/s), output scale
    c: np.ndarray  # (2, 3): activation constant of eq 41
    sigma1: np.ndarray  # (2,)
    prior: np.ndarray  # (2, N_PRIOR): the analytic LuGre a residual MBNN corrects (layout.PRIOR)
    lead: np.ndarray  # (2,): samples the nets' input velocity is advanced by (model.input_lead)
    extra: Optional[np.ndarray] = None  # (2, N_EXTRA): the extra inputs' spec (layout.EXTRA); X_COUNT 0: none
    aW1: Optional[np.ndarray] = None  # (2, Ha, E): a_nn's hidden layer
    ab1: Optional[np.ndarray] = None  # (2, Ha)
    aw2: Optional[np.ndarray] = None  # (2, Ha)
    ab2: Optional[np.ndarray] = None  # (2,)
    alin: Optional[np.ndarray] = None  # (2, E): a_nn's linear path
    ascale: Optional[np.ndarray] = None  # (2, 2): a_nn's output scale (N) and activation constant

    def __post_init__(self) -> None:
        E = self.W1.shape[-1] - 4
        defaults = {"extra": np.zeros((2, L.N_EXTRA)), "aW1": np.zeros((2, 1, E)), "ab1": np.zeros((2, 1)),
                    "aw2": np.zeros((2, 1)), "ab2": np.zeros(2), "alin": np.zeros((2, E)), "ascale": np.ones((2, 2))}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                setattr(self, name, value)

    @staticmethod
    def empty() -> "MBNNArrays":
        return MBNNArrays(np.zeros((2, 3, 1, 4)), np.zeros((2, 3, 1)), np.zeros((2, 3, 1)), np.zeros((2, 3)),
                          np.ones((2, 3, 2)), np.ones((2, 3)), np.zeros(2), np.zeros((2, L.N_PRIOR)), np.zeros(2))


class MBNNStep:
    """One MBNN (``learning.mbnn.LuGreMBNN.export``'s arrays) stepped one sample at a time on a batch of rows by the
    compiled ``_kernels.mbnn_rows``: the twin of ``LuGreMBNN.step`` without autograd, for loops that are scored,
    not differentiated (a record's closed loop; ~20 us a call, most of it numba's dispatch, against ~0.6 ms for the
    torch module's step)."""

    NAMES = ("W1", "b1", "w2", "b2", "scale", "c", "sigma1", "prior", "extra", "aW1", "ab1", "aw2", "ab2", "alin",
             "ascale")

    def __init__(self, arrays: dict) -> None:
        self.args = tuple(np.ascontiguousarray(arrays[k], dtype=np.float64) if np.ndim(arrays[k]) else float(arrays[k])
                          for k in self.NAMES)

    def __call__(self, v, v_prev, z_prev, x=None) -> tuple[np.ndarray, np.ndarray]:
        """(T_f(k) in N, z(k) in m), each (batch,), of the nets' inputs v, v_prev (m/s), z_prev (m) and the encoder
        position x (m; read by a model with position inputs, else unused)."""
        v, v_prev, z_prev = (np.ascontiguousarray(a, dtype=np.float64) for a in (v, v_prev, z_prev))
        x = v if x is None else np.ascontiguousarray(x, dtype=np.float64)
        f, z = np.empty_like(v), np.empty_like(v)
        K.mbnn_rows(*self.args, v, v_prev, z_prev, x, f, z)
        return f, z


@dataclass
class ClosedLoopResult:
    """Recorded signals, (batch, N), SI units. u[:, k] acts over [t_k, t_k + dt)."""

    t: np.ndarray
    v_ref: np.ndarray
    x: np.ndarray
    v: np.ndarray
    z: np.ndarray
    friction: np.ndarray
    stribeck: np.ndarray
    v_meas: np.ndarray
    u: np.ndarray
    compensation: np.ndarray
    blend: np.ndarray
    # the encoder reading x_meas = BLU floor((x + noise + offset) / BLU) - offset the controller and the
    # MBNN's position inputs (model.inputs) saw, m; the training records' x_meas (learning.records)
    x_meas: Optional[np.ndarray] = None
    # (batch,) the ROS2 steps each row's plant integration took (plant.integrator)
    steps: Optional[np.ndarray] = None


@dataclass
class Loop:
    """Everything but the command and the compensator: the real plant, its sensors and controller."""

    plant: Stage  # what is simulated (the 'true' plant by default)
    nominal: Stage  # what the designer knows: controller design and feedforward
    switch: StribeckSwitch = field(default_factory=StribeckSwitch)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    dt: float = 5e-4
    integrator: IntegratorConfig = field(default_factory=IntegratorConfig)  # the plant's integration over a sample
    # a run stops as diverged once |v| exceeds this many times the command's peak velocity (at least 1 mm/s)
    divergence_factor: float = 100.0

    def validate(self) -> "Loop":
        require(math.isfinite(self.dt) and self.dt > 0, "plant.dt", "> 0", self.dt)
        self.integrator.validate("plant.integrator")
        self.plant.validate("plant.true")
        self.nominal.validate("plant.nominal")
        self.switch.validate("plant.stribeck")
        self.sensors.validate("sensors")
        self.controller.validate("controller")
        self.controller.gains(self.nominal)
        require(math.isfinite(self.divergence_factor) and self.divergence_factor > 1, "plant.divergence_factor", "> 1",
                self.divergence_factor)
        radius = self.sampled_loop_radius()
        require(radius < 1.0, "controller.bandwidth_hz",
                f"low enough for a stable sampled loop at plant.dt = {self.dt:g} s (the closed loop's largest pole "
                f"on the nominal plant is |z| = {radius:.4g} >= 1; lower controller.bandwidth_hz or "
                "controller.position_bandwidth_hz, or plant.dt)", self.controller.bandwidth_hz)
        return self

    def plant_vector(self) -> np.ndarray:
        """The real plant and its switch as the kernels' vector."""
        return plant_vector(self.plant, self.switch)

    def sampled_loop_radius(self) -> float:
        """The largest |pole| of the sampled loop (``sampled_loop_matrix``); < 1 is stable.

        Without the position loop the position is not fed back: shifting x and the filter's x_hat by a
        constant changes nothing, a pole at exactly 1 that is left out (the velocity loop is what must
        be stable then).
        """
        poles = np.linalg.eigvals(self.sampled_loop_matrix())
        if not self.controller.position_loop:
            poles = np.delete(poles, int(np.argmin(np.abs(poles - 1.0))))
        return float(np.abs(poles).max())

    def sampled_loop(self) -> "SampledLoop":
        """The constants of the sampled loop on the nominal plant without friction (``SampledLoop``)."""
        c = self.controller_vector()
        kp, ki, kx, alpha, beta = (float(c[i]) for i in (L.C_KP, L.C_KI, L.C_KX, L.C_ALPHA, L.C_BETA))
        J, B, dt = self.nominal.J, self.nominal.B, self.dt
        a = math.exp(-B * dt / J)
        return SampledLoop(kp, ki, kx, alpha, beta, J, B, dt, a, (1.0 - a) / B, J / B * (1.0 - a),
                           bool(c[L.C_ESTIMATOR] <= 0.5))

    def sampled_loop_matrix(self) -> np.ndarray:
        """A of the sampled loop on the nominal plant without friction: s[k+1] = A s[k], zero command.

        The state is s[k] = (x_k, v_k, xh_{k-1}, vh_{k-1}, I_{k-1}): the plant's position and velocity, the
        alpha-beta filter's previous estimates and the integrator, in the order ``_kernels.closed_loop``
        updates them: filter on x_k, e = -Kx xh_k - vh_k, I_k = I_{k-1} + Ki dt e, u = Kp e + I_k held over
        the sample, then the exact ZOH of J v' = u - B v. With estimator 'true', xh_k = x_k and vh_k = v_k.
        The loop is stable iff every eigenvalue lies inside the unit circle.
        """
        k = self.sampled_loop()
        alpha, beta, dt, B, cx = k.alpha, k.beta, k.dt, k.B, k.cx
        # rows: xh_k, vh_k as combinations of s[k]
        if not k.true_estimate:
            xh = np.array([alpha, 0.0, 1.0 - alpha, (1.0 - alpha) * dt, 0.0])
            vh = np.array([beta / dt, 0.0, -beta / dt, 1.0 - beta, 0.0])
        else:
            xh, vh = np.array([1.0, 0, 0, 0, 0]), np.array([0, 1.0, 0, 0, 0])
        e = -k.kx * xh - vh
        integ = np.array([0, 0, 0, 0, 1.0]) + k.ki * dt * e
        u = k.kp * e + integ
        x_next = np.array([1.0, cx, 0, 0, 0]) + (dt - cx) / B * u
        v_next = np.array([0, k.a, 0, 0, 0]) + k.b * u
        return np.stack([x_next, v_next, xh, vh, integ])

    def controller_vector(self) -> np.ndarray:
        kp, ki = self.controller.gains(self.nominal)
        alpha, beta = alpha_beta_gains(self.sensors.filter_bandwidth_hz, self.dt)
        ctrl, ff = self.controller, self.controller.feedforward
        return L.CONTROLLER.vector(
            KP=kp, KI=ki, KX=2 * math.pi * ctrl.position_bandwidth_hz if ctrl.position_loop else 0.0,
            FFJ=self.nominal.J if ff else 0.0, FFB=self.nominal.B if ff else 0.0, UMAX=ctrl.force_limit or 0.0,
            ALPHA=alpha, BETA=beta, ESTIMATOR=1.0 if self.sensors.estimator == "alpha_beta" else 0.0,
            BLU=self.sensors.blu if self.sensors.quantization else 0.0)


def run_closed_loop(loop: Loop, v_ref, a_ref=None, x_ref=None, compensators: list[Compensator] | None = None,
                    mbnn: MBNNArrays | None = None, offsets=None, x0=None) -> ClosedLoopResult:
    """Run a batch of experiments; row b uses compensators[b] (default: none for all).

    v_ref, a_ref, x_ref: (batch, N) or (N,) reference velocity, acceleration
    (for the feedforward) and position (for the position loop, relative to the start), SI units. offsets: (batch,)
    encoder phases in m, row b's count grid shifted by offsets[b] (default: every row at sensors.position_offset).
    x0: (batch,) or a scalar, m: where on the guide row b starts at rest (default 0); its position loop then
    tracks x0 + x_ref, and x, x_meas are positions on the guide.
    """
    v_ref = np.atleast_2d(np.asarray(v_ref, dtype=np.float64))
    nb, n = v_ref.shape
    a_ref = np.zeros_like(v_ref) if a_ref is None else np.broadcast_to(np.atleast_2d(a_ref), v_ref.shape).astype(float)
    x_ref = np.zeros_like(v_ref) if x_ref is None else np.broadcast_to(np.atleast_2d(x_ref), v_ref.shape).astype(float)
    for name, arr in (("v_ref", v_ref), ("a_ref", a_ref), ("x_ref", x_ref)):
        require(bool(np.isfinite(arr).all()), f"command.{name}", "finite everywhere")
    compensators = compensators or [Compensator("none")] * nb
    require(len(compensators) == nb, "compensators", f"one per experiment ({nb})", len(compensators))
    kinds = np.array([COMPENSATOR_KINDS.get(c.kind, -1) for c in compensators], dtype=np.int64)
    q = np.stack([c.row() for c in compensators])
    mbnn = mbnn or MBNNArrays.empty()
    if np.isin(kinds, MBNN_KIND_CODES).any() and not mbnn.sigma1.any() and not mbnn.w2.any():
        raise ConfigError("compensator.kind: an mbnn compensator needs trained networks (mbnn arrays are empty)")
    rng = np.random.default_rng(loop.sensors.seed)
    pos_noise = rng.normal(0.0, loop.sensors.position_noise_std, (nb, n)) if loop.sensors.position_noise_std else np.zeros((nb, n))
    vel_noise = rng.normal(0.0, loop.sensors.velocity_noise_std, (nb, n)) if loop.sensors.velocity_noise_std else np.zeros((nb, n))
    if offsets is None:
        offsets = np.full(nb, float(loop.sensors.position_offset))
    offsets = np.ascontiguousarray(np.broadcast_to(np.asarray(offsets, dtype=np.float64), (nb,)))
    require(bool(np.isfinite(offsets).all()), "sensors.position_offset", "finite (m)", None)
    x0 = np.ascontiguousarray(np.broadcast_to(np.asarray(0.0 if x0 is None else x0, dtype=np.float64), (nb,)))
    require(bool(np.isfinite(x0).all()), "x0", "finite start positions (m)", None)
    x_ref = x_ref + x0[:, None] if x0.any() else x_ref
    outs = ([np.empty((nb, n)) for _ in range(4)] + [np.empty((nb, n), dtype=np.bool_)]
            + [np.empty((nb, n)) for _ in range(5)])
    status = np.zeros(nb, dtype=np.int64)
    K.closed_loop(v_ref, a_ref, x_ref, loop.plant_vector(), loop.dt, loop.integrator.vector(),
                  loop.controller_vector(), offsets, x0, kinds, q, mbnn.W1, mbnn.b1, mbnn.w2, mbnn.b2, mbnn.scale, mbnn.c,
                  mbnn.sigma1, mbnn.prior, mbnn.lead, mbnn.extra, mbnn.aW1, mbnn.ab1, mbnn.aw2, mbnn.ab2, mbnn.alin,
                  mbnn.ascale, pos_noise, vel_noise, *outs, status)
    x, v, z, f, s, vm, u, comp, r, xm = outs
    bound = loop.divergence_factor * max(float(np.abs(v_ref).max()), 1e-3)
    # the samples each row integrated: a row stopped at sample k by the step budget holds NaN after k
    last = np.where(status < 0, -status - 1, n - 1)
    beyond = ~(np.abs(v) <= bound) & (np.arange(n)[None, :] <= last[:, None])  # NaN counts as beyond
    if not beyond.any():
        check_steps(status, loop.dt)  # a diverged run that then ran out of steps is reported as diverged
    if beyond.any():
        k = int(np.argmax(beyond.any(axis=0)))
        row = int(np.argmax(beyond[:, k]))
        raise ConfigError(f"closed_loop: diverged at t = {k * loop.dt:.6g} s (|v| = {abs(v[row, k]):.3g} m/s exceeds "
                          f"plant.divergence_factor = {loop.divergence_factor:g} x the command's peak velocity); "
                          "check controller.*, plant.dt and the compensator")
    return ClosedLoopResult(np.arange(n) * loop.dt, v_ref, x, v, z, f, s, vm, u, comp, r, xm, status)


@dataclass
class PlantConfig:
    """The two parameter sets. ``nominal`` is what a user would have identified (controller design,
    feedforward, nominal plant of the learner); ``true`` is what the real plant simulates. ``simulated``
    picks the set the real plant runs: 'true' or 'nominal'.

    The presets (Hydra group ``plant``) are the files ``configs/plant/<name>.yaml``: ``PlantConfig.preset("realistic")``
    is ``plant=realistic``; a new plant is a new file. ``PlantConfig()`` is the schema's defaults: Table 1 as
    identified, Table 1 after a documented drift as the true stage (``params.drifted_table1``), the same as
    plant/table1.yaml."""

    name: str = "table1"  # the plant file this plant came from (plant=<name>), recorded in results
    nominal: Stage = field(default_factory=Stage)
    true: Stage = field(default_factory=drifted_table1)
    stribeck: StribeckSwitch = field(default_factory=StribeckSwitch)
    simulated: str = "true"
    dt: float = 5e-4  # s, the servo sample time T
    # the real plant's integration over a sample (physics.integrate: method, tolerance, substeps, max_steps)
    integrator: IntegratorConfig = field(default_factory=IntegratorConfig)
    divergence_factor: float = 100.0  # a run whose |v| exceeds this x the command's peak stops as diverged
    # GiB a run may allocate for its signals before it starts (null: half of this machine's memory)
    max_memory_gb: Optional[float] = None

    def check_memory(self, seconds: float, bytes_per_sample: float, duration_field: str) -> None:
        """Refuse, before anything is allocated, a run whose signals would not fit ``max_memory_gb``.

        seconds: experiments x the duration of each (s), so seconds / dt samples; bytes_per_sample: what
        each sample costs. The error
        names plant.dt when the sample time is far below the paper's 0.5 ms, else ``duration_field``.
        """
        require(math.isfinite(self.dt) and self.dt > 0, "plant.dt", "> 0", self.dt)
        require(self.max_memory_gb is None or (math.isfinite(self.max_memory_gb) and self.max_memory_gb > 0),
                "plant.max_memory_gb", "> 0 or null", self.max_memory_gb)
        budget = self.max_memory_gb or 0.5 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
        samples = seconds / self.dt
        need = samples * bytes_per_sample / 2 ** 30
        field = "plant.dt" if self.dt < 5e-5 else duration_field
        require(need <= budget, field, f"small enough for the memory budget: {samples:.3g} samples would need "
                f"{need:.3g} GiB, more than plant.max_memory_gb = {budget:.3g} GiB",
                self.dt if field == "plant.dt" else None)

    def loop(self, sensors: Sensors, controller: Controller) -> Loop:
        require(isinstance(self.name, str) and self.name.strip() != "", "plant.name",
                "a non-empty name (the plant file's)", self.name)
        require(self.simulated in ("true", "nominal"), "plant.simulated", "one of 'true', 'nominal'", self.simulated)
        real = self.true if self.simulated == "true" else self.nominal
        return Loop(plant=real, nominal=self.nominal, switch=self.stribeck, sensors=sensors,
                    controller=controller, dt=self.dt, integrator=self.integrator,
                    divergence_factor=self.divergence_factor).validate()

    @classmethod
    def preset(cls, name: str, **changes) -> "PlantConfig":
        """``configs/plant/<name>.yaml`` with ``changes`` (field values) on top, as ``plant=<name>`` composes it:
        e.g. ``PlantConfig.preset("realistic")`` (the true stage with effects the learner's LuGre prior lacks)."""
        return load(cls, "plant", name, changes)

    @property
    def simulated_stage(self) -> Stage:
        return self.true if self.simulated == "true" else self.nominal
