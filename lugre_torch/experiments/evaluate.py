"""The body of ``scripts/evaluate.py``: a trained MBNN beside the baselines on a recorded log.

Models: ``coulomb_viscous`` (the benchmark's reference model, identified by the project on the
checkpoint's training span of the same record: ``learning.reference``), ``lugre`` (the identified
analytic LuGre, the MBNN's prior alone) and ``mbnn`` (the checkpoint); with ``reverse_checkpoint``
also ``mbnn_blend``: the checkpoint (region all or start) and the reversal network (region reverse)
blended by the motion's state, as the closed loop's state blend does (``blend_weights``). Scored span:
the held-out span (the last data.heldout_fraction) or the whole file (data.split=all).

Relative error = 100 ||y - y_hat|| / ||y|| over the span.
- inverse_force_error_pct: the force J a + B v + offset + F(v) from the measured motion (the
  learner's v, a: data.velocity_estimate) against the applied force, at the full rate; each model's
  friction driven by the measured velocity (and, for an MBNN with position inputs, model.inputs, the
  encoder position; the bristle state from the record's start).
- idim_force_error_pct: the same inverse model formed as the benchmark's IDIM scripts form it
  (``IdimConfig``): the position low-passed by an order-``idim.order`` Butterworth at ``idim.cutoff_hz``
  forward and back, v and a by central differences, each model's friction driven by that v; then the
  model's force and the applied force both decimated by ``idim.decimation`` over the whole record
  (``scipy.signal.decimate``: an order-8 Chebyshev type I low-pass at 0.8 x the new Nyquist frequency,
  forward and back, then every decimation-th sample), and the relative 2-norm over the decimated samples
  in the span, the record's first and last ``idim.edge`` decimated samples left out (the filters' start-up).
- sim_*: the identified plant with the model's friction re-run from the span's first measured state
  by the record's reference through the record's controller, the known disturbance added to the
  controller's output (``physics.record_loop``; a position-input MBNN reads the loop's position); its force, velocity (against the zero-phase
  estimate) and position (RMSE in mm) against the record's.
Also, for each network, ``physicality`` (``log_training.friction_physicality``: its friction up to 3x the
training span's peak speed and over 10 s at rest: finite, continuous through zero, bounded growth, no drift),
and ``selection``: the training run's model selection (with data.folds the fold scores), read from the
metrics.json beside the checkpoint.
Writes evaluation.json, evaluation.md, simulation.png and friction_map.png.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

import numpy as np
import torch
from tqdm import tqdm

from ..errors import require
from ..learning.checkpoint import load_checkpoint, model_from_checkpoint, require_keys
from ..learning.closed_loop import loop_windows, mbnn_friction
from ..learning.data import DataConfig, Log, describe_span, load_log, split_index, zero_phase_velocity
from ..learning.log_training import friction_physicality, identify_reference
from ..learning.mbnn import LuGreMBNN, MBNNConfig
from ..physics.loop import state_blend_step
from ..physics.params import LuGre, StribeckSwitch
from ..physics.record_loop import RecordPlant, run_record_loop

METRICS = ("inverse_force_error_pct", "idim_force_error_pct", "sim_force_error_pct", "sim_velocity_error_pct",
           "sim_position_rmse_mm")
DECIMATE_ORDER = 8  # the order of scipy.signal.decimate's (and MATLAB decimate's) default Chebyshev I filter
MIN_DECIMATED = 3  # decimated samples the IDIM error needs in a scored span
WARMUP_S = 0.2  # s of measured velocity before the span that set the MBNN's bristle state in the simulation


@dataclass
class LogBlend:
    """The state blend of ``mbnn_blend`` (the closed loop's 'state' blend, ``physics.loop.state_blend_step``):
    weight r = 0 (the checkpoint) until |v| >= exit_velocity, then r = min(1, time since / blend_time) (the
    reversal network); back to r = 0 after |v| < standstill_velocity for rearm_time."""

    # m/s; null: the checkpoint's Stribeck exit velocity vs ln(1 / 0.01)^(1 / delta) (params.StribeckSwitch)
    exit_velocity: Optional[float] = None
    standstill_velocity: float = 1e-4  # m/s
    rearm_time: float = 0.5  # s
    blend_time: float = 0.2  # s

    def validate(self, path: str = "blend") -> "LogBlend":
        ev = self.exit_velocity
        require(ev is None or (math.isfinite(ev) and ev >= 0), f"{path}.exit_velocity", ">= 0 m/s or null", ev)
        require(math.isfinite(self.standstill_velocity) and self.standstill_velocity >= 0,
                f"{path}.standstill_velocity", ">= 0 m/s", self.standstill_velocity)
        require(math.isfinite(self.rearm_time) and self.rearm_time >= 0, f"{path}.rearm_time", ">= 0 s",
                self.rearm_time)
        require(math.isfinite(self.blend_time) and self.blend_time > 0, f"{path}.blend_time", "> 0 s",
                self.blend_time)
        return self


@dataclass
class IdimConfig:
    """The benchmark's IDIM recipe for ``idim_force_error_pct`` (EMPS: 4th-order Butterworth at 100 Hz,
    forward and back; central differences; decimation by 10)."""

    order: int = 4  # Butterworth order of the position's zero-phase low-pass
    cutoff_hz: float = 100.0  # its cut-off, Hz (below the log's Nyquist frequency)
    decimation: int = 10  # keep every decimation-th sample after scipy.signal.decimate's anti-alias filter
    # decimated samples left out at each end of the record: the start-up of the position filter (its
    # odd-extension padding, the one-sided differences) and of the anti-alias filter (10: 0.1 s at 1 kHz)
    edge: int = 10

    def validate(self, path: str = "idim") -> "IdimConfig":
        require(isinstance(self.order, int) and 1 <= self.order <= 12, f"{path}.order", "an integer in [1, 12]",
                self.order)
        require(math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0, f"{path}.cutoff_hz", "> 0 Hz", self.cutoff_hz)
        require(isinstance(self.decimation, int) and self.decimation >= 2, f"{path}.decimation", "an integer >= 2",
                self.decimation)
        require(isinstance(self.edge, int) and self.edge >= 0, f"{path}.edge", "an integer >= 0", self.edge)
        return self

    def min_record(self) -> int:
        """Samples the record needs: its first and last ``edge`` decimated samples, at least ``MIN_DECIMATED``
        between them, and more than scipy's padding of the anti-alias filter (3 (2 x 4 sections + 1))."""
        return max(self.decimation * (2 * self.edge + MIN_DECIMATED), 3 * (DECIMATE_ORDER + 1) + 1)


@dataclass
class EvaluateConfig:
    checkpoint: str = ""  # checkpoint.pt of a region=all (or, with reverse_checkpoint, region=start) run on a log
    reverse_checkpoint: str = ""  # a region=reverse run on the same log: adds 'mbnn_blend'
    blend: LogBlend = field(default_factory=LogBlend)
    idim: IdimConfig = field(default_factory=IdimConfig)
    data: DataConfig = field(default_factory=lambda: DataConfig(kind="file"))
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "EvaluateConfig":
        require(bool(self.checkpoint), "checkpoint", "the path of a checkpoint.pt trained on a recorded log",
                self.checkpoint)
        self.blend.validate()
        self.idim.validate()
        self.data.validate()
        require(self.data.is_file, "data", "a recorded log (e.g. data=emps)", self.data.kind)
        require(self.data.controller.kind != "none", "data.controller.kind",
                "a controller to re-run (emps_cascade)", self.data.controller.kind)
        return self


def rel_error(y_hat: np.ndarray, y: np.ndarray) -> float:
    """100 ||y - y_hat|| / ||y|| (%)."""
    return float(100.0 * np.linalg.norm(y - y_hat) / np.linalg.norm(y))


def idim_samples(n: int, k0: int, k1: int, idim: IdimConfig) -> np.ndarray:
    """Indices into the decimated record (``scipy.signal.decimate`` keeps full-rate samples 0, d, 2d, ...) whose
    full-rate sample lies in [k0, k1), the first and last ``idim.edge`` decimated samples of the record left out."""
    j = np.arange(0, n, idim.decimation)
    i = np.arange(j.size)
    return i[(j >= k0) & (j < k1) & (i >= idim.edge) & (i < j.size - idim.edge)]


def idim_force_error_pct(force: np.ndarray, f_hat: np.ndarray, k0: int, k1: int, idim: IdimConfig) -> float:
    """100 ||D force - D f_hat|| / ||D force|| (%) over ``idim_samples``: the IDIM force error of a model's
    inverse-model force ``f_hat`` (N, over the whole record, from the IDIM's v and a) against the applied
    ``force`` (N). D = ``scipy.signal.decimate(., idim.decimation)`` over the whole record (its default: an order-8
    Chebyshev type I low-pass at 0.8 x the new Nyquist frequency, forward and back, then every decimation-th
    sample), so a span inside the record has no filter start-up at its ends."""
    from scipy.signal import decimate

    keep = idim_samples(force.shape[0], k0, k1, idim)
    return rel_error(decimate(f_hat, idim.decimation)[keep], decimate(force, idim.decimation)[keep])


def scored_span(log: Log, data: DataConfig, idim: IdimConfig | None = None) -> tuple[int, int]:
    """[k0, n): the held-out span, or with data.split=all the whole record from sample 2 (the controller's two
    past positions); ConfigError unless it is long enough for the IDIM error's filters."""
    idim = idim or IdimConfig()
    k0 = 2 if data.split == "all" else split_index(log, data)
    name = Path(log.path).name
    need = idim.min_record()
    require(log.n >= need, "data.time", f"at least {need} samples in {name} for the IDIM error (idim.edge = "
            f"{idim.edge} decimated samples left out at each end, {MIN_DECIMATED} scored, decimation by "
            f"{idim.decimation}): it records {describe_span(log, 0, log.n)}", log.n)
    kept = idim_samples(log.n, k0, log.n, idim).size
    field_name = "data.heldout_fraction" if data.split == "heldout" else "data.time"
    require(log.n - k0 >= 10 and kept >= MIN_DECIMATED, field_name, f"a scored span that holds >= {MIN_DECIMATED} "
            f"decimated samples of the IDIM error (every {idim.decimation}th, not the record's last {idim.edge}) and "
            f">= 10 samples: {name} records {describe_span(log, 0, log.n)}, the span is "
            f"{describe_span(log, k0, log.n)} ({kept} decimated samples)",
            data.heldout_fraction if data.split == "heldout" else log.n)
    return k0, log.n


def _load_one(path: str, key: str, regions: tuple[str, ...]) -> tuple[dict, LuGreMBNN]:
    ck = load_checkpoint(Path(path), key)
    data = ck.get("data", {"kind": "simulated"})
    require(data.get("kind") == "file" and "log" in ck, key,
            f"a checkpoint trained on a recorded log (this one: data kind {data.get('kind')!r})", path)
    require(ck["region"] in regions, key,
            f"a region={' or '.join(regions)} checkpoint (this one: region {ck['region']!r})", path)
    require_keys(ck, ("nominal_plant", "history"), key)  # the rest: validated by load_checkpoint
    return ck, model_from_checkpoint(ck, key)


def _load(cfg: EvaluateConfig) -> tuple[dict, LuGreMBNN]:
    return _load_one(cfg.checkpoint, "checkpoint", ("all", "start") if cfg.reverse_checkpoint else ("all",))


def _load_reverse(cfg: EvaluateConfig, ck: dict) -> tuple[dict, LuGreMBNN]:
    rck, model = _load_one(cfg.reverse_checkpoint, "reverse_checkpoint", ("reverse",))
    mine, theirs = rck["log"].get("sha256"), ck["log"].get("sha256")
    require(mine == theirs and rck["dt"] == ck["dt"], "reverse_checkpoint",
            f"a run on the same log as the checkpoint (data sha256 {str(theirs)[:12]}..., this one "
            f"{str(mine)[:12]}...)", cfg.reverse_checkpoint)
    return rck, model


def exit_velocity(blend: LogBlend, ck: dict) -> float:
    """blend.exit_velocity, or the checkpoint's Stribeck exit velocity (``StribeckSwitch.exit_velocity`` of its
    identified LuGre: vs ln(100)^(1/delta), m/s)."""
    if blend.exit_velocity is not None:
        return float(blend.exit_velocity)
    p = replace(LuGre(**ck["nominal_friction"]), **ck["history"].get("init_report", {}).get("identified", {}))
    return float(StribeckSwitch().exit_velocity(p))


def blend_weights(v: np.ndarray, dt: float, blend: LogBlend, v_exit: float) -> tuple[np.ndarray, list]:
    """r[k] of ``LogBlend`` over a velocity record (m/s, sample k at t = k dt), and the blend's state (on, switch-on
    time, standstill time, the next sample's t) after each sample (the state a simulation from sample k + 1 starts
    in). The rule is the closed loop's (``physics.loop.state_blend_step``)."""
    on, t_on, still = False, 0.0, 0.0
    r, states = np.zeros(v.size), []
    for k, vk in enumerate(np.abs(v)):
        on, t_on, still, r[k] = state_blend_step(on, t_on, still, float(vk), k * dt, dt, v_exit,
                                                 blend.standstill_velocity, blend.rearm_time, blend.blend_time)
        states.append((on, t_on, still, (k + 1) * dt))
    return r, states


def blended_friction(start, state_start, reverse, state_reverse, blend_state, dt: float, blend: LogBlend,
                     v_exit: float):
    """(friction callable, initial state) for ``run_record_loop`` (batch 1): both MBNNs stepped on the loop's
    v and q, F = (1 - r) F_start + r F_reverse, r by ``state_blend_step`` on the loop's |v| (``blend_state``:
    (on, switch-on time, standstill time, t) as ``blend_weights`` gives it)."""
    def friction(v, v_prev, state, q):
        s0, s1, (on, t_on, still, t) = state
        F0, s0 = start(v, v_prev, s0, q)
        F1, s1 = reverse(v, v_prev, s1, q)
        on, t_on, still, r = state_blend_step(on, t_on, still, float(v.abs().max()), t, dt, v_exit,
                                              blend.standstill_velocity, blend.rearm_time, blend.blend_time)
        return (1.0 - r) * F0 + r * F1, (s0, s1, (on, t_on, still, t + dt))

    return friction, (state_start, state_reverse, blend_state)


def prior_model(ck: dict) -> LuGreMBNN:
    """The identified analytic LuGre of a checkpoint (its prior) as a residual MBNN at zero correction."""
    ident = ck["history"].get("init_report", {}).get("identified", {})
    nominal = LuGre(**ck["nominal_friction"])
    friction = replace(nominal, **ident)
    model = LuGreMBNN(MBNNConfig(**{**ck["model"], "residual": True, "init": "identified"}), nominal, ck["dt"],
                      ck["region"] == "start")
    model.use_prior(friction)
    return model


def score(log: Log, k0: int, k1: int, plant: RecordPlant, inverse_friction: np.ndarray, friction, state,
          idim: tuple[IdimConfig, np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[dict, dict]:
    """The metrics (``METRICS``) and the simulated signals of one model.

    idim: (its config, the IDIM velocity and acceleration over the whole record, the model's friction driven by
    that velocity over the whole record); None: no idim_force_error_pct."""
    s = slice(k0, k1)
    f_hat = plant.J * log.a[s] + plant.B * log.v[s] + plant.offset + inverse_friction
    w = loop_windows(log, np.array([k0]), k1 - k0, 0.0)
    with torch.no_grad():
        res = run_record_loop(plant, w.reference, w.q_init, w.v0, friction, state, w.disturbance)
    sim = {"force": res.force[0].numpy(), "velocity": res.v[0].numpy(), "position": res.q[0].numpy(),
           "friction": res.friction[0].numpy()}
    m = {"inverse_force_error_pct": rel_error(f_hat, log.force[s])}
    if idim is not None:
        cfg, v_i, a_i, F_i = idim
        m["idim_force_error_pct"] = idim_force_error_pct(log.force, plant.J * a_i + plant.B * v_i + plant.offset + F_i,
                                                         k0, k1, cfg)
    m |= {"sim_force_error_pct": rel_error(sim["force"], log.force[s]),
         "sim_velocity_error_pct": rel_error(sim["velocity"], log.v[s]),
         "sim_position_rmse_mm": float(1e3 * np.sqrt(np.mean((sim["position"] - log.q[s]) ** 2)))}
    return m, sim


def evaluate_models(cfg: EvaluateConfig, progress: bool = True) -> tuple[dict, dict, Log, tuple[int, int], dict]:
    """(metrics by model, simulated signals by model, the log, the span, inverse friction by model)."""
    ck, mbnn = _load(cfg)
    reverse = _load_reverse(cfg, ck)[1] if cfg.reverse_checkpoint else None  # both checked before the log is read
    log = load_log(cfg.data)
    require(abs(log.dt - ck["dt"]) <= 0.01 * ck["dt"], "data.time",
            f"sampled at the checkpoint's dt = {ck['dt']:g} s ({log.path}: {log.dt:g} s)", log.dt)
    require(cfg.idim.cutoff_hz < 0.5 / log.dt, "idim.cutoff_hz", f"< the Nyquist frequency {0.5 / log.dt:g} Hz of "
            f"{Path(log.path).name}", cfg.idim.cutoff_hz)
    k0, k1 = scored_span(log, cfg.data, cfg.idim)
    train_k1 = split_index(log, cfg.data) if cfg.data.split == "heldout" else log.n
    ref, _ = identify_reference(log, cfg.data, 0, train_k1)
    v_i, a_i = zero_phase_velocity(log.q, log.dt, cfg.idim.cutoff_hz, cfg.idim.order)  # the IDIM's v, a
    vi_t = torch.as_tensor(v_i, dtype=torch.float64)
    g, info = log.gains, ck["log"]
    J, B = ck["nominal_plant"]["J"], ck["nominal_plant"]["B"]
    rp = lambda J_, B_, off: RecordPlant(J_, B_, off, g["kp"], g["kv"], log.drive_gain, g["saturation"], log.dt)  # noqa: E731
    vt, qt = (torch.as_tensor(x, dtype=torch.float64) for x in (log.v, log.q))
    out, sims, maps = {}, {}, {}
    models = {"coulomb_viscous": None, "lugre": prior_model(ck), "mbnn": mbnn}
    if reverse is not None:
        models["mbnn_blend"] = (mbnn, reverse)
    W = min(int(round(WARMUP_S / log.dt)), k0)

    def one(model):  # (friction over the record, sim friction callable, its state, IDIM friction) of one MBNN
        with torch.no_grad():
            F = model(vt, x_meas=qt)[0].numpy()
            fric, state = mbnn_friction(model, vt[None, k0 - W:k0], vt[None, k0], qt[None, k0 - W:k0], qt[None, k0],
                                         compiled=True)
            F_i = model(vi_t, x_meas=qt)[0].numpy()
        return F, fric, state, F_i

    for name, model in tqdm(models.items(), desc="evaluate", unit="model", disable=not progress):
        if model is None:
            plant = rp(ref.M, ref.Fv, ref.offset)
            inv, F_i = ref.friction(log.v[k0:k1]), ref.friction(v_i)
            fric, state = (lambda v, vp, s, q: (ref.Fc * torch.sign(v), s)), None
        elif isinstance(model, tuple):  # the state blend of the checkpoint and the reversal network
            plant = rp(J, B, info["offset"])
            (F0, f0, s0, F0_i), (F1, f1, s1, F1_i) = one(model[0]), one(model[1])
            v_exit = exit_velocity(cfg.blend, ck)
            r, states = blend_weights(log.v, log.dt, cfg.blend, v_exit)
            inv = ((1.0 - r) * F0 + r * F1)[k0:k1]
            r_i = blend_weights(v_i, log.dt, cfg.blend, v_exit)[0]
            F_i = (1.0 - r_i) * F0_i + r_i * F1_i
            start_state = states[k0 - 1] if k0 > 0 else (False, 0.0, 0.0, 0.0)
            fric, state = blended_friction(f0, s0, f1, s1, start_state, log.dt, cfg.blend, v_exit)
        else:
            plant = rp(J, B, info["offset"])
            F, fric, state, F_i = one(model)
            inv = F[k0:k1]
        out[name], sims[name] = score(log, k0, k1, plant, inv, fric, state, (cfg.idim, v_i, a_i, F_i))
        maps[name] = inv
    phys = {}
    vmax = float(np.max(np.abs(log.v[:train_k1])))
    stroke = (float(np.min(log.q[:train_k1])), float(np.max(log.q[:train_k1])))
    for name, model in models.items():
        if isinstance(model, LuGreMBNN):
            phys[name] = friction_physicality(model, vmax, stroke, log.dt, ref.Fc)
    return out, sims, log, (k0, k1), {"physicality": phys, "maps": maps, "reference": ref, "J": J, "B": B, "offset": info["offset"],
                                      "idim_samples": idim_samples(log.n, k0, k1, cfg.idim) * cfg.idim.decimation}


def selection_record(checkpoint: str) -> dict | None:
    """The training run's model selection (metrics.json ``log.model_selection`` beside the checkpoint: with
    data.folds the fold rule, every candidate's per-fold scores, its selected epoch and the retrain), or None
    where the checkpoint has no metrics.json beside it (or one of another run kind)."""
    path = Path(checkpoint).parent / "metrics.json"
    try:
        return json.loads(path.read_text()).get("log", {}).get("model_selection")
    except (OSError, ValueError, AttributeError):
        return None


def main(cfg: EvaluateConfig, out: Path) -> dict:
    t_start = time.time()
    metrics, sims, log, (k0, k1), extra = evaluate_models(cfg)
    result = {"record": log.path, "sha256": log.sha256, "span_s": [float(log.t[k0]), float(log.t[k1 - 1])],
              "checkpoint": str(Path(cfg.checkpoint).resolve()), "models": metrics,
              "coulomb_viscous_params": vars(extra["reference"]),
              "idim": {"order": cfg.idim.order, "cutoff_hz": cfg.idim.cutoff_hz, "decimation": cfg.idim.decimation,
                       "edge": cfg.idim.edge, "samples": int(extra["idim_samples"].size),
                       "span_s": [float(log.t[i]) for i in extra["idim_samples"][[0, -1]]]},
              "units": "errors in % (100 ||y - y_hat|| / ||y|| over the span; idim_force_error_pct over its decimated "
                       "samples), position RMSE in mm"}
    result["physicality"] = extra["physicality"]
    result["selection"] = selection_record(cfg.checkpoint)
    (out / "evaluation.json").write_text(json.dumps(result, indent=2))
    lines = [f"# Evaluation on {Path(log.path).name} ({result['span_s'][0]:.3f} s to {result['span_s'][1]:.3f} s)", "",
             "| model | " + " | ".join(METRICS) + " |", "|---" * (len(METRICS) + 1) + "|"]
    for name, m in metrics.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[k]:.4g}" for k in METRICS) + " |")
    if result["physicality"]:  # friction_physicality: beyond the span's speeds and at rest
        lines += ["", "Physicality (up to 3x the training span's peak speed, and 10 s at rest; evaluation.json "
                  "`physicality`): " + "; ".join(
                      f"{name} " + ("physical" if p["physical"] else "not physical (" + ", ".join(p["failed"]) + ")")
                      for name, p in result["physicality"].items())]
    (out / "evaluation.md").write_text("\n".join(lines) + "\n")
    if cfg.plots:
        from ..report.plots_recorded import plot_friction_maps, plot_simulations

        s = slice(k0, k1)
        plot_simulations(log.t[s], {"force": log.force[s], "velocity": log.v[s], "position": log.q[s]}, sims,
                         out / "simulation.png", f"{Path(log.path).name}: measured and simulated")
        inverse = log.force[s] - extra["J"] * log.a[s] - extra["B"] * log.v[s] - extra["offset"]
        plot_friction_maps(log.v[s], inverse, extra["maps"], out / "friction_map.png",
                           "friction against velocity (inverse-model points: force - J a - B v - offset)")
    print("\n".join(lines[2:]))
    print(f"evaluated in {time.time() - t_start:.0f} s -> {out}")
    return result
