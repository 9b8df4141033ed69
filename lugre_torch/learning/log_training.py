"""Training on a recorded log (``data`` a file config): the nominal plant, the windows, the records.

The nominal plant 1/(Js+B) and the constant force offset start from the benchmark's reference
model identified on the training span (``reference.identify_coulomb_viscous``: J = M, B = Fv); the
MBNN's nominal LuGre has that Fc, Fs = Fc, and bristles of ``PRESLIDING_M`` pre-sliding range,
critically damped on J (sigma1 = 2 sqrt(sigma0 J)); ``identify_lugre`` then re-identifies Fc,
sigma0, sigma1 and J, B on the training windows (``model.init=identified``). The offset is taken off
the recorded force (u = force - offset) so the nominal plant stays 1/(Js+B).

Spans: the training span is the record before the held-out span (all of it with data.split=all);
its last ``validation_fraction`` is the validation part (the second set of records fit reports, as its
``heldout_cost``; the selection rules run on it); the region's windows are located in each part
(``data.window_starts``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import require
from ..physics.params import LuGre, Stage
from ..physics.record_loop import RecordPlant
from .closed_loop import LoopWindows, loop_windows
from .data import (DataConfig, Log, WindowRule, describe_span, load_log, min_filter_samples, split_index, to_records,
                   window_length, window_starts)
from .records import Records
from .reference import CoulombViscous, identify_coulomb_viscous

PRESLIDING_M = 1e-5  # m, the nominal bristle deflection at the Coulomb force (Fc / sigma0)
# a training span must move each way beyond this fraction of its peak speed in this fraction of its samples
# (identify_reference); the zero-phase velocity of an abrupt one-way start undershoots by ~6 % for a few samples
REVERSAL_FRACTION = 0.01


@dataclass
class LogTraining:
    log: Log
    reference: CoulombViscous  # identified on the training span
    reference_error_pct: float
    nominal: Stage
    train: Records
    validation: Records
    train_windows: LoopWindows
    validation_windows: LoopWindows
    train_span: tuple[int, int]  # samples [k0, k1)
    validation_start: int

    def record_plant(self, nominal: Stage) -> RecordPlant:
        g = self.log.gains
        return RecordPlant(nominal.J, nominal.B, self.reference.offset, g["kp"], g["kv"], self.log.drive_gain,
                           g["saturation"], self.log.dt)


def training_span(log: Log, data: DataConfig) -> tuple[int, int]:
    return (0, log.n) if data.split == "all" else (0, split_index(log, data))


def identify_reference(log: Log, data: DataConfig, k0: int, k1: int) -> tuple[CoulombViscous, float]:
    """The reference model (``reference.identify_coulomb_viscous``, the position filtered at
    data.velocity_cutoff_hz) on samples [k0, k1), checked to be a body the nominal plant and the LuGre prior
    can start from (M > 0, Fv > 0, Fc > 0); ConfigError naming the log's signals otherwise."""
    name = Path(log.path).name
    span = describe_span(log, k0, k1)
    field = "data.heldout_fraction" if data.split == "heldout" else "data.time"
    need = min_filter_samples()
    require(k1 - k0 >= need, field,
            f"a training span of >= {need} samples (the zero-phase filter's): {name}'s is {span}",
            data.heldout_fraction if data.split == "heldout" else log.n)
    v = log.v[k0:k1]
    v_min = REVERSAL_FRACTION * float(np.max(np.abs(v)))
    up, down = float(np.mean(v > v_min)), float(np.mean(v < -v_min))
    require(min(up, down) >= REVERSAL_FRACTION, "data.position",
            f"a log that moves both ways: in {name}'s training span {span} the velocity is beyond "
            f"{'-' if up >= down else '+'}{v_min:.3g} m/s ({100 * REVERSAL_FRACTION:g} % of its peak speed) in "
            f"{100 * min(up, down):.2g} % of the samples (needed: {100 * REVERSAL_FRACTION:g} %), so the reference "
            "model's Coulomb force Fc sign(v) cannot be told from its constant offset", data.position or data.velocity)
    ref, err = identify_coulomb_viscous(log.q[k0:k1], log.force[k0:k1], log.dt, cutoff_hz=data.velocity_cutoff_hz)
    force = "data.force" if data.force else "data.drive"
    for key, ok, allowed, unit in (("M", ref.M > 0, "> 0", "kg"), ("Fv", ref.Fv > 0, "> 0", "N s/m"),
                                   ("Fc", ref.Fc > 0, "> 0", "N")):
        require(bool(ok), force, f"a force that a rigid body with friction explains: the reference model identified on "
                f"{name}'s training span {span} has {key} = {getattr(ref, key):.4g} {unit} ({key} must be {allowed}; "
                "check the force's sign, unit and gain against the position)", data.force or data.drive)
    return ref, err


def prepare(data: DataConfig, region: str, rule: WindowRule | None = None) -> LogTraining:
    """Load the log and build everything the fit needs on its training span."""
    rule = rule or WindowRule()
    log = load_log(data)
    require(log.controller != "none", "data.controller.kind", "the record's controller (emps_cascade) to train on a "
            "log: the fit's validation rules re-run the record in closed loop", log.controller)
    k0, k1 = training_span(log, data)
    L = window_length(log, data, k1 - k0, k0=k0)
    ref, err = identify_reference(log, data, k0, k1)
    sigma0 = ref.Fc / PRESLIDING_M
    friction = LuGre(Fs=ref.Fc, Fc=ref.Fc, vs=1e-3, sigma0=sigma0, sigma1=2 * math.sqrt(sigma0 * ref.M), sigma2=0.0)
    nominal = Stage(J=ref.M, B=ref.Fv, friction=friction).validate("data (identified nominal plant)")
    kv = k1 - int(round((k1 - k0) * data.validation_fraction)) if data.validation_fraction > 0 else k1
    W = max(int(round(data.warmup_s / log.dt)), 2)  # >= 2: the controller's two past positions
    require(kv - max(k0, W) >= L and (kv == k1 or k1 - kv >= L), "data.segment_s",
            f"short enough for a window in the training part and in the validation part: {Path(log.path).name} "
            f"records {describe_span(log, 0, log.n)}, its training part is {describe_span(log, k0, kv)} and its "
            f"validation part {describe_span(log, kv, k1)}; asked for windows of {L * log.dt:g} s (data.segment_s) "
            f"after {W * log.dt:g} s of warm-up (data.warmup_s) in each", data.segment_s)
    starts_t = window_starts(log, region, k0, kv, L, rule, W)
    starts_v = window_starts(log, region, kv, k1, L, rule, W) if kv < k1 else starts_t
    rec = lambda s: to_records(log, s, L, ref.offset, ref.M, ref.Fv, W)  # noqa: E731
    return LogTraining(log, ref, err, nominal, rec(starts_t), rec(starts_v), loop_windows(log, starts_t, L, data.warmup_s),
                       loop_windows(log, starts_v, L, data.warmup_s), (k0, k1), kv)


def training_config(cfg, prep: LogTraining):
    """cfg (a TrainConfig) with the log's nominal plant and sample time."""
    return replace(cfg, plant=replace(cfg.plant, nominal=prep.nominal, dt=prep.log.dt))


def select_plant(cfg, prep: LogTraining) -> tuple[bool, dict]:
    """The rule that picks the nominal plant's J, B on a log: model.identify_plant true or false.

    Candidates: J, B of the reference least squares (identify_plant false) or re-identified with the
    LuGre parameters through the open-loop nominal plant (true). Each candidate's identified analytic
    LuGre is re-run in the record's closed loop over the validation windows (``closed_loop_cost``, a
    part of the training span, never the held-out span); the lower cost wins. Why: the open-loop
    cost integrates a force error through 1/(Js+B) for a whole window, and the re-identified J trades
    against the friction to reduce that drift; the closed loop is where the model will work.
    """
    import torch

    from .closed_loop import closed_loop_cost
    from .fit import build_model, training_plant

    costs = {}
    for flag in (False, True):
        c = replace(cfg, model=replace(cfg.model, identify_plant=flag))
        model, report = build_model(c, prep.train)
        with torch.no_grad():
            costs[flag] = float(closed_loop_cost(model, prep.record_plant(training_plant(c, report)),
                                                 prep.validation_windows))
    pick = min(costs, key=costs.get)
    return pick, {"rule": "lower closed-loop validation cost of the identified analytic LuGre",
                  "validation_cost_least_squares_plant": costs[False],
                  "validation_cost_reidentified_plant": costs[True], "identify_plant": pick}
