"""Training on a recorded log (``data`` a file config): the nominal plant, the windows, the records.

The nominal plant 1/(Js+B) and the constant force offset start from the benchmark's reference
model identified on the training span (``reference.identify_coulomb_viscous``: J = M, B = Fv); the
MBNN's nominal LuGre has that Fc, Fs = Fc, and bristles of ``PRESLIDING_M`` pre-sliding range,
critically damped on J (sigma1 = 2 sqrt(sigma0 J)); ``identify_lugre`` then re-identifies Fc,
sigma0, sigma1 and J, B on the training windows (``model.init=identified``). The offset is taken off
the recorded force (u = force - offset) so the nominal plant stays 1/(Js+B).

Spans: the training span is the record before the held-out span (all of it with data.split=all);
its last ``validation_fraction`` is the validation part (the fit's held-out records, on which
selection rules run); the region's windows are located in each part (``data.window_starts``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import require
from ..physics.params import LuGre, Stage
from ..physics.record_loop import RecordPlant
from .closed_loop import LoopWindows, loop_windows
from .data import DataConfig, Log, WindowRule, load_log, split_index, to_records, window_length, window_starts
from .records import Records
from .reference import CoulombViscous, identify_coulomb_viscous

PRESLIDING_M = 1e-5  # m, the nominal bristle deflection at the Coulomb force (Fc / sigma0)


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


def prepare(data: DataConfig, region: str, rule: WindowRule | None = None) -> LogTraining:
    """Load the log and build everything the fit needs on its training span."""
    rule = rule or WindowRule()
    log = load_log(data)
    k0, k1 = training_span(log, data)
    L = window_length(log, data, k1 - k0)
    ref, err = identify_coulomb_viscous(log.q[k0:k1], log.force[k0:k1], log.dt)
    sigma0 = ref.Fc / PRESLIDING_M
    friction = LuGre(Fs=ref.Fc, Fc=ref.Fc, vs=1e-3, sigma0=sigma0, sigma1=2 * math.sqrt(sigma0 * ref.M), sigma2=0.0)
    nominal = Stage(J=ref.M, B=ref.Fv, friction=friction).validate("data (identified nominal plant)")
    kv = k1 - int(round((k1 - k0) * data.validation_fraction)) if data.validation_fraction > 0 else k1
    require(kv - k0 >= L and (kv == k1 or k1 - kv >= L), "data.segment_s",
            f"short enough for a window in the training part and in the validation part of {log.path}",
            data.segment_s)
    starts_t = window_starts(log, region, k0, kv, L, rule)
    starts_v = window_starts(log, region, kv, k1, L, rule) if kv < k1 else starts_t
    starts_t, starts_v = np.maximum(starts_t, 2), np.maximum(starts_v, 2)
    rec = lambda s: to_records(log, s, L, ref.offset, ref.M, ref.Fv)  # noqa: E731
    return LogTraining(log, ref, err, nominal, rec(starts_t), rec(starts_v), loop_windows(log, starts_t, L),
                       loop_windows(log, starts_v, L), (k0, k1), kv)


def training_config(cfg, prep: LogTraining):
    """cfg (a TrainConfig) with the log's nominal plant and sample time."""
    return replace(cfg, plant=replace(cfg.plant, nominal=prep.nominal, dt=prep.log.dt))
