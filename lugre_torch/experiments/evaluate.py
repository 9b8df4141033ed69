"""The body of ``scripts/evaluate.py``: a trained MBNN beside the baselines on a recorded log.

Models: ``coulomb_viscous`` (the benchmark's reference model, identified by the project on the
checkpoint's training span of the same record: ``learning.reference``), ``lugre`` (the identified
analytic LuGre, the MBNN's prior alone) and ``mbnn`` (the checkpoint); with ``reverse_checkpoint``
also ``mbnn_blend``: the checkpoint (region all or start) and the reversal network (region reverse)
blended by the motion's state, as the closed loop's state blend does (``blend_weights``). Scored span:
the held-out span (the last data.heldout_fraction) or the whole file (data.split=all).

Relative error = 100 ||y - y_hat|| / ||y|| over the span.
- inverse_force_error_pct: the force J a + B v + offset + F(v) from the measured motion (the
  zero-phase v, a) against the applied force; each model's friction driven by the measured velocity
  (and, for an MBNN with position inputs, model.inputs, the encoder position; the bristle state from
  the record's start).
- sim_*: the identified plant with the model's friction re-run from the span's first measured state
  by the record's reference through the record's controller, the known disturbance added to the
  controller's output (``physics.record_loop``; a position-input MBNN reads the loop's position); its force, velocity (against the zero-phase
  estimate) and position (RMSE in mm) against the record's.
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
from ..learning.data import DataConfig, Log, load_log, split_index
from ..learning.mbnn import LuGreMBNN, MBNNConfig
from ..learning.reference import identify_coulomb_viscous
from ..physics.params import LuGre, StribeckSwitch
from ..physics.record_loop import RecordPlant, run_record_loop

METRICS = ("inverse_force_error_pct", "sim_force_error_pct", "sim_velocity_error_pct", "sim_position_rmse_mm")
WARMUP_S = 0.2  # s of measured velocity before the span that set the MBNN's bristle state in the simulation


@dataclass
class LogBlend:
    """The state blend of ``mbnn_blend`` (the closed loop's 'state' blend, ``_kernels`` COMP_MBNN_STATE):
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
class EvaluateConfig:
    checkpoint: str = ""  # checkpoint.pt of a region=all (or, with reverse_checkpoint, region=start) run on a log
    reverse_checkpoint: str = ""  # a region=reverse run on the same log: adds 'mbnn_blend'
    blend: LogBlend = field(default_factory=LogBlend)
    data: DataConfig = field(default_factory=lambda: DataConfig(kind="file"))
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "EvaluateConfig":
        require(bool(self.checkpoint), "checkpoint", "the path of a checkpoint.pt trained on a recorded log",
                self.checkpoint)
        self.blend.validate()
        self.data.validate()
        require(self.data.is_file, "data", "a recorded log (e.g. data=emps)", self.data.kind)
        require(self.data.controller.kind != "none", "data.controller.kind",
                "a controller to re-run (emps_cascade)", self.data.controller.kind)
        return self


def rel_error(y_hat: np.ndarray, y: np.ndarray) -> float:
    return float(100.0 * np.linalg.norm(y - y_hat) / np.linalg.norm(y))


def scored_span(log: Log, data: DataConfig) -> tuple[int, int]:
    k0 = 2 if data.split == "all" else split_index(log, data)  # two past samples for the controller
    require(log.n - k0 >= 10, "data.heldout_fraction", f"a span of >= 10 samples of {log.path}", data.heldout_fraction)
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
    """r[k] of ``LogBlend`` over a velocity record (m/s), and the blend's state (on, time on, standstill time)
    after each sample (the state a simulation from sample k + 1 starts in)."""
    on, t_on, still = False, 0.0, 0.0
    r, states = np.zeros(v.size), []
    for k, vk in enumerate(np.abs(v)):
        on, t_on, still, r[k] = _blend_step(on, t_on, still, float(vk), dt, blend, v_exit)
        states.append((on, t_on, still))
    return r, states


def _blend_step(on: bool, t_on: float, still: float, speed: float, dt: float, blend: LogBlend, v_exit: float):
    """One sample of the state blend: (on, time on, standstill time, weight r) after a sample of |v| = speed."""
    if not on:
        if speed >= v_exit:
            on, t_on, still = True, 0.0, 0.0
    elif speed < blend.standstill_velocity:
        still += dt
        if still >= blend.rearm_time:
            on, still = False, 0.0
    else:
        still = 0.0
    r = min(1.0, t_on / blend.blend_time) if on else 0.0
    return on, (t_on + dt if on else t_on), still, r


def blended_friction(start, state_start, reverse, state_reverse, blend_state, dt: float, blend: LogBlend,
                     v_exit: float):
    """(friction callable, initial state) for ``run_record_loop`` (batch 1): both MBNNs stepped on the loop's
    v and q, F = (1 - r) F_start + r F_reverse, r by ``_blend_step`` on the loop's |v|."""
    def friction(v, v_prev, state, q):
        s0, s1, (on, t_on, still) = state
        F0, s0 = start(v, v_prev, s0, q)
        F1, s1 = reverse(v, v_prev, s1, q)
        on, t_on, still, r = _blend_step(on, t_on, still, float(v.abs().max()), dt, blend, v_exit)
        return (1.0 - r) * F0 + r * F1, (s0, s1, (on, t_on, still))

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


def score(log: Log, k0: int, k1: int, plant: RecordPlant, inverse_friction: np.ndarray, friction, state) -> tuple[dict, dict]:
    """The four metrics and the simulated signals of one model."""
    s = slice(k0, k1)
    f_hat = plant.J * log.a[s] + plant.B * log.v[s] + plant.offset + inverse_friction
    w = loop_windows(log, np.array([k0]), k1 - k0, 0.0)
    with torch.no_grad():
        res = run_record_loop(plant, w.reference, w.q_init, w.v0, friction, state, w.disturbance)
    sim = {"force": res.force[0].numpy(), "velocity": res.v[0].numpy(), "position": res.q[0].numpy(),
           "friction": res.friction[0].numpy()}
    m = {"inverse_force_error_pct": rel_error(f_hat, log.force[s]),
         "sim_force_error_pct": rel_error(sim["force"], log.force[s]),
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
    k0, k1 = scored_span(log, cfg.data)
    train_k1 = split_index(log, cfg.data) if cfg.data.split == "heldout" else log.n
    ref, _ = identify_coulomb_viscous(log.q[:train_k1], log.force[:train_k1], log.dt)
    g, info = log.gains, ck["log"]
    J, B = ck["nominal_plant"]["J"], ck["nominal_plant"]["B"]
    rp = lambda J_, B_, off: RecordPlant(J_, B_, off, g["kp"], g["kv"], log.drive_gain, g["saturation"], log.dt)  # noqa: E731
    vt, qt = (torch.as_tensor(x, dtype=torch.float64) for x in (log.v, log.q))
    out, sims, maps = {}, {}, {}
    models = {"coulomb_viscous": None, "lugre": prior_model(ck), "mbnn": mbnn}
    if reverse is not None:
        models["mbnn_blend"] = (mbnn, reverse)
    W = min(int(round(WARMUP_S / log.dt)), k0)

    def one(model):  # (friction over the record, sim friction callable, its state) of one MBNN
        with torch.no_grad():
            F = model(vt, x_meas=qt)[0].numpy()
            fric, state = mbnn_friction(model, vt[None, k0 - W:k0], vt[None, k0], qt[None, k0 - W:k0], qt[None, k0])
        return F, fric, state

    for name, model in tqdm(models.items(), desc="evaluate", unit="model", disable=not progress):
        if model is None:
            plant = rp(ref.M, ref.Fv, ref.offset)
            inv = ref.friction(log.v[k0:k1])
            fric, state = (lambda v, vp, s, q: (ref.Fc * torch.sign(v), s)), None
        elif isinstance(model, tuple):  # the state blend of the checkpoint and the reversal network
            plant = rp(J, B, info["offset"])
            (F0, f0, s0), (F1, f1, s1) = one(model[0]), one(model[1])
            v_exit = exit_velocity(cfg.blend, ck)
            r, states = blend_weights(log.v, log.dt, cfg.blend, v_exit)
            inv = ((1.0 - r) * F0 + r * F1)[k0:k1]
            start_state = states[k0 - 1] if k0 > 0 else (False, 0.0, 0.0)
            fric, state = blended_friction(f0, s0, f1, s1, start_state, log.dt, cfg.blend, v_exit)
        else:
            plant = rp(J, B, info["offset"])
            F, fric, state = one(model)
            inv = F[k0:k1]
        out[name], sims[name] = score(log, k0, k1, plant, inv, fric, state)
        maps[name] = inv
    return out, sims, log, (k0, k1), {"maps": maps, "reference": ref, "J": J, "B": B, "offset": info["offset"]}


def main(cfg: EvaluateConfig, out: Path) -> dict:
    t_start = time.time()
    metrics, sims, log, (k0, k1), extra = evaluate_models(cfg)
    result = {"record": log.path, "sha256": log.sha256, "span_s": [float(log.t[k0]), float(log.t[k1 - 1])],
              "checkpoint": str(Path(cfg.checkpoint).resolve()), "models": metrics,
              "coulomb_viscous_params": vars(extra["reference"]),
              "units": "errors in % (100 ||y - y_hat|| / ||y|| over the span), position RMSE in mm"}
    (out / "evaluation.json").write_text(json.dumps(result, indent=2))
    lines = [f"# Evaluation on {Path(log.path).name} ({result['span_s'][0]:.3f} s to {result['span_s'][1]:.3f} s)", "",
             "| model | " + " | ".join(METRICS) + " |", "|---" * (len(METRICS) + 1) + "|"]
    for name, m in metrics.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[k]:.4g}" for k in METRICS) + " |")
    (out / "evaluation.md").write_text("\n".join(lines) + "\n")
    if cfg.plots:
        from .plots_recorded import plot_friction_maps, plot_simulations

        s = slice(k0, k1)
        plot_simulations(log.t[s], {"force": log.force[s], "velocity": log.v[s], "position": log.q[s]}, sims,
                         out / "simulation.png", f"{Path(log.path).name}: measured and simulated")
        inverse = log.force[s] - extra["J"] * log.a[s] - extra["B"] * log.v[s] - extra["offset"]
        plot_friction_maps(log.v[s], inverse, extra["maps"], out / "friction_map.png",
                           "friction against velocity (inverse-model points: force - J a - B v - offset)")
    print("\n".join(lines[2:]))
    print(f"evaluated in {time.time() - t_start:.0f} s -> {out}")
    return result
