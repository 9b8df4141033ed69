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
from .data import (DataConfig, Log, WindowRule, describe_span, fold_bounds, load_log, min_filter_samples, split_index,
                   to_records, window_length, window_starts)
from .records import Records, concat_records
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

    @property
    def peak_speed(self) -> float:
        """|v|max over the training span (m/s): what the anchors and the correction span measure speeds by
        (evaluate.py's physicality check takes the same |v|max of the log's training span)."""
        k0, k1 = self.train_span
        return float(np.max(np.abs(self.log.v[k0:k1])))

    @property
    def encoder_count(self) -> float:
        """The smallest nonzero step of the recorded position over the training span (m): the encoder's count
        on a quantized log (EMPS: 5e-8 m); 0 if the position never moves."""
        k0, k1 = self.train_span
        steps = np.abs(np.diff(self.log.q[k0:k1]))
        steps = steps[steps > 0]
        return float(np.min(steps)) if steps.size else 0.0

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


@dataclass
class Fold:
    """One fold of the blocked cross-validation (data.folds): its block [a, b) of the training span is the
    validation part, the windows of the other blocks the training records."""

    index: int
    block: tuple[int, int]  # samples [a, b)
    train: Records
    validation: Records
    train_windows: LoopWindows
    validation_windows: LoopWindows

    @property
    def label(self) -> str:
        return f"fold {self.index}"


def _starts_in(log: Log, region: str, lo: int, hi: int, L: int, rule: WindowRule, W: int) -> np.ndarray:
    """The region's window starts in [lo, hi), none (not an error) where the span holds no window."""
    from ..errors import ConfigError

    if hi - max(lo, W) < L:
        return np.zeros(0, dtype=int)
    try:
        return window_starts(log, region, lo, hi, L, rule, W)
    except ConfigError:
        return np.zeros(0, dtype=int)


def make_folds(prep: LogTraining, data: DataConfig, region: str, rule: WindowRule | None = None) -> list[Fold]:
    """The data.folds contiguous blocks of the training span (``data.fold_bounds``), each with its validation
    windows (the region's windows inside the block; their warm-up may reach into the block before) and its
    training windows (those of the other blocks, each inside one contiguous stretch; a stretch after a validation
    block starts a warm-up later, so no training warm-up reads the validation block). ConfigError naming
    data.folds where a fold has no window of either kind. Anchor windows (data.anchors) join each training set."""
    rule = rule or WindowRule()
    log = prep.log
    k0, k1 = prep.train_span
    L = prep.train.u.shape[-1] - int(prep.train.start[0])
    W = int(prep.train.start[0])
    out = []
    blocks = fold_bounds(k0, k1, data.folds)
    for i, (a, b) in enumerate(blocks):
        val = _starts_in(log, region, a, b, L, rule, W)
        train = np.concatenate([_starts_in(log, region, k0, a, L, rule, W),
                                _starts_in(log, region, b + W if b < k1 else b, k1, L, rule, W)]).astype(int)
        require(val.size > 0 and train.size > 0, "data.folds",
                f"few enough for every fold to hold a '{region}' window of {L * log.dt:g} s and to leave one for "
                f"training: fold {i} of {data.folds} ({describe_span(log, a, b)}) has {val.size} validation and "
                f"{train.size} training windows", data.folds)
        rec = lambda s: to_records(log, s, L, prep.reference.offset, prep.reference.M, prep.reference.Fv, W)  # noqa: E731
        out.append(Fold(i, (a, b), with_anchors(rec(train), prep, data.anchors), rec(val),
                        loop_windows(log, train, L, data.warmup_s), loop_windows(log, val, L, data.warmup_s)))
    return out


def whole_span(prep: LogTraining, data: DataConfig, region: str,
               rule: WindowRule | None = None) -> tuple[Records, np.ndarray]:
    """The region's windows over the whole training span (the validation part included): what the setting the
    folds chose is retrained on (with data.anchors its anchor windows); and the record's window starts."""
    rule = rule or WindowRule()
    k0, k1 = prep.train_span
    W = int(prep.train.start[0])
    L = prep.train.u.shape[-1] - W
    starts = window_starts(prep.log, region, k0, k1, L, rule, W)
    rec = to_records(prep.log, starts, L, prep.reference.offset, prep.reference.M, prep.reference.Fv, W)
    return with_anchors(rec, prep, data.anchors), starts


# the anchor windows' speeds, multiples of the training span's peak speed, each way
ANCHOR_SPEEDS = (1.25, 1.5, 2.0)
ANCHOR_COST_S = 0.1  # s at the end of each anchor window over which eq 25 counts (the nominal plant restarts there)


def anchor_records(prep: LogTraining, L: int, W: int) -> Records:
    """Synthetic windows (W warm-up + L samples, the log's dt) where the record has no data, whose force is
    what the prior LuGre of the reference model (``prep.nominal``: its Coulomb level, Fs = Fc, sigma0 =
    Fc / PRESLIDING_M) needs for the nominal plant to follow the velocity exactly; eq 25 on them costs the
    friction's departure from that prior over their last ANCHOR_COST_S (the cost window), and their number
    (data.anchors sets of 2 len(ANCHOR_SPEEDS) + 1) weighs it against the record's windows:
    - fast: the speed rises (a half cosine) from rest to s |v|max (s in ANCHOR_SPEEDS, |v|max the training
      span's peak speed) before the cost window and holds there, each way;
    - standstill: from 0.3 |v|max (a half cosine) to rest within 0.2 s, then at rest to the end (the
      bristles keep their deflection and the friction its value over the 0.9 s before the cost window).
    u[k] = (v[k+1] - a v[k]) / b + F[k] (the nominal plant's exact ZOH step, F the prior on v). x_meas (the
    position features' input) runs along the training span's stroke, end to end in the direction of motion
    (its mean at rest): the anchors speak of velocity, not of positions the axis never reached."""
    import torch

    from ..physics.plant import NominalPlant
    from .mbnn import LuGreMBNN, MBNNConfig

    log, (k0, k1) = prep.log, prep.train_span
    dt, N = log.dt, W + L
    m = min(max(int(round(ANCHOR_COST_S / dt)), 2), L)
    vmax = prep.peak_speed
    qlo, qhi = float(np.min(log.q[k0:k1])), float(np.max(log.q[k0:k1]))
    rise = N - m
    up = 0.5 * (1 - np.cos(np.pi * np.minimum(np.arange(N), rise) / max(rise, 1)))  # 0 -> 1 before the cost window
    rows, xs, labels = [], [], []
    sweep = np.linspace(0.0, 1.0, N)
    for s in ANCHOR_SPEEDS:
        for sign in (1.0, -1.0):
            rows.append(sign * s * vmax * up)
            xs.append(qlo + (qhi - qlo) * (sweep if sign > 0 else 1.0 - sweep))
            labels.append(f"anchor {'+' if sign > 0 else '-'}{s:g} |v|max")
    stop = min(int(round(0.2 / dt)), N - m)
    down = 0.5 * (1 + np.cos(np.pi * np.minimum(np.arange(N), stop) / max(stop, 1)))  # 1 -> 0
    rows.append(0.3 * vmax * down)
    xs.append(np.full(N, 0.5 * (qlo + qhi)))
    labels.append("anchor standstill")
    v, x = np.stack(rows), np.stack(xs)
    f64 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)  # noqa: E731
    prior = LuGreMBNN(MBNNConfig(), prep.nominal.friction, dt, False)
    prior.use_prior(prep.nominal.friction)
    with torch.no_grad():
        F = prior(f64(v))[0].numpy()
    plant = NominalPlant(prep.nominal.J, prep.nominal.B, dt)
    a, b = float(plant.a), float(plant.b)
    u = np.empty_like(v)
    u[:, :-1] = (v[:, 1:] - a * v[:, :-1]) / b + F[:, :-1]
    u[:, -1] = u[:, -2]
    return Records(f64(u), f64(v), f64(v), f64(F), torch.full((len(rows),), N - m, dtype=torch.long), labels,
                   x_meas=f64(x))


def with_anchors(rec: Records, prep: LogTraining, sets: int) -> Records:
    """rec with ``sets`` copies of the anchor windows (``anchor_records``) appended (rec itself for 0)."""
    if sets <= 0:
        return rec
    W = int(rec.start[0])
    anchors = anchor_records(prep, rec.u.shape[-1] - W, W)
    return concat_records(rec, *([anchors] * sets))


# the physicality check (``friction_physicality``): speeds up to this multiple of the training span's peak speed
PHYSICAL_SPEED_RATIO = 3.0


def friction_physicality(model, vmax: float, stroke: tuple[float, float], dt: float, fc: float,
                         ratio: float = PHYSICAL_SPEED_RATIO, sweep_s: float = 20.0, still_s: float = 10.0) -> dict:
    """How a friction model behaves where a log may never have excited it, at three positions (the stroke's ends
    and middle; a model of the velocity alone ignores them); forces in N:
    - a slow sweep of v from -ratio vmax to +ratio vmax over ``sweep_s`` (through zero at a constant
      acceleration; reached from rest in 1 s, which is not scored): ``finite``; ``max_step_n``, the largest change of the friction between two samples
      (continuity through zero: a sign(v) law jumps 2 Fc there); ``growth``, the largest |F| at speeds beyond
      vmax over the largest |F| within it (1: no growth past the span);
    - ``still_s`` at rest after a move at vmax / 4 (reached and left in 0.5 s and 0.2 s): ``standstill_drift_n``, how far the friction moves after the
      first 0.1 s at rest, and ``standstill_max_n``, the largest |F| at rest.
    ``physical`` is all of: finite, max_step_n <= 0.25 (2 fc), growth <= 2, standstill_drift_n <= 0.1 fc,
    standstill_max_n <= 1.5 (the largest |F| within the span) (``fc``: the log's Coulomb level); ``failed``
    names the ones that do not hold."""
    import torch

    n, m = int(round(sweep_s / dt)), int(round(1.0 / dt))
    half = lambda k: 0.5 * (1 - np.cos(np.pi * np.arange(k) / max(k - 1, 1)))  # noqa: E731 - 0 -> 1 smoothly
    # from rest, smoothly (1 s) to -ratio vmax, then the linear sweep (the part scored) up to +ratio vmax
    v_all = np.concatenate([-ratio * vmax * half(m), np.linspace(-ratio * vmax, ratio * vmax, n)])
    lo, hi = stroke
    qs = np.array([lo, 0.5 * (lo + hi), hi])
    f64 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)  # noqa: E731
    with torch.no_grad():
        F = model(f64(np.broadcast_to(v_all, (3, v_all.size))),
                  x_meas=f64(np.broadcast_to(qs[:, None], (3, v_all.size))))[0].numpy()[:, m:]
        v = v_all[m:]
        # up to vmax / 4 (0.5 s), held 0.5 s, down to rest (0.2 s), then still_s at rest
        k_up, k_hold, k_down, m1 = int(round(0.5 / dt)), int(round(0.5 / dt)), int(round(0.2 / dt)), int(round(still_s / dt))
        vs = 0.25 * vmax * np.concatenate([half(k_up), np.ones(k_hold), 1 - half(k_down), np.zeros(m1)])
        m0 = k_up + k_hold + k_down
        xs = qs[1] + np.concatenate([[0.0], np.cumsum(vs[:-1]) * dt])
        Fs = model(f64(vs[None]), x_meas=f64(xs[None]))[0].numpy()[0]
    inside = np.abs(v) <= vmax
    finite = bool(np.all(np.isfinite(F)) and np.all(np.isfinite(Fs)))
    big_in = float(np.max(np.abs(F[:, inside]))) if finite else math.inf
    rest = Fs[m0:]
    settle = int(round(0.1 / dt))
    out = {"finite": finite,
           "max_step_n": float(np.max(np.abs(np.diff(F, axis=1)))) if finite else math.inf,
           "growth": float(np.max(np.abs(F[:, ~inside])) / big_in) if finite and big_in > 0 else math.inf,
           "standstill_drift_n": float(np.max(np.abs(rest[settle:] - rest[settle]))) if finite else math.inf,
           "standstill_max_n": float(np.max(np.abs(rest))) if finite else math.inf,
           "max_in_span_n": big_in, "vmax": vmax, "ratio": ratio, "fc": fc}
    checks = {"finite": finite, "max_step_n": out["max_step_n"] <= 0.5 * fc, "growth": out["growth"] <= 2.0,
              "standstill_drift_n": out["standstill_drift_n"] <= 0.1 * fc,
              "standstill_max_n": out["standstill_max_n"] <= 1.5 * big_in}
    out["failed"] = [name for name, ok in checks.items() if not ok]
    out["physical"] = not out["failed"]
    return out


def prior_window_costs(cfg, variants: list[dict], parts: list[tuple[Records, LoopWindows]],
                       prep: LogTraining) -> tuple[list[list[list[float]]], list[list[dict]]]:
    """The identified analytic LuGre of ``cfg`` with each of ``variants`` (model.* fields over cfg.model), identified
    on each part's training records and re-run in the record's closed loop over that part's validation windows
    (the nets start at zero correction, so this is the prior alone). Returns (costs[variant][part][window] in
    (mm/s)^2, reports[variant][part]: identify_lugre's report)."""
    import torch

    from .closed_loop import closed_loop_window_costs
    from .fit import build_model, training_plant

    costs: list = [[] for _ in variants]
    reports: list = [[] for _ in variants]
    for train, windows in parts:
        for i, fields_ in enumerate(variants):
            c = replace(cfg, model=replace(cfg.model, **fields_))
            model, report = build_model(c, train)
            with torch.no_grad():
                w = closed_loop_window_costs(model, prep.record_plant(training_plant(c, report)), windows)
            costs[i].append([float(x) for x in w])
            reports[i].append(report)
    return costs, reports


def fold_plant_costs(cfg, folds: list[Fold], prep: LogTraining) -> dict:
    """The plant rule's costs on every fold: for identify_plant false (the least-squares J, B) and true, the
    identified analytic LuGre (identified on the fold's training windows) re-run in the record's closed loop
    over the fold's validation windows; {flag: [cost of fold i]}, (mm/s)^2 (the mean of its windows' costs)."""
    costs, _ = prior_window_costs(cfg, [{"identify_plant": False}, {"identify_plant": True}],
                                  [(f.train, f.validation_windows) for f in folds], prep)
    return {flag: [float(np.mean(w)) for w in costs[i]] for i, flag in enumerate((False, True))}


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
                                                 prep.validation_windows, compiled=True))
    pick = min(costs, key=costs.get)
    return pick, {"rule": "lower closed-loop validation cost of the identified analytic LuGre",
                  "validation_cost_least_squares_plant": costs[False],
                  "validation_cost_reidentified_plant": costs[True], "identify_plant": pick}
