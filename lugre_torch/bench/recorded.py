"""Speed figures of the recorded-data path (hooked into ``scripts/benchmark.py``, switch ``recorded``).

- recorded_train_samples_per_s: samples per wall s of one training step (forward and backward of
  eq 25's cost, ``objective.cost``, method 'scan') over one log of ``recorded_samples`` samples at
  1 kHz (a synthetic log with EMPS's scales: 95 kg, 20 N Coulomb, +-0.1 m/s), median of
  ``recorded_repeats`` steps after one untimed;
- recorded_train_linearity: the per-sample time of that step on the whole log over that on a quarter
  of it (1: the cost grows linearly with the log's length);
- evaluate_realtime_factor: simulated s per wall s of the closed-loop re-run (``physics.record_loop``
  with the MBNN's compiled step, ``physics.loop.MBNNStep``, as ``scripts/evaluate.py`` runs it) over
  ``evaluate_samples`` samples.
Each figure is a ratio of raw timings in benchmark.json (``timings_s``).
"""
from __future__ import annotations

import math

import numpy as np
import torch


def _log(n: int, dt: float, seed: int):
    """A log: v a sum of sines within +-0.1 m/s, u = J a + B v + Coulomb + noise (SI)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    v = 0.05 * np.sin(2 * math.pi * 0.2 * t) + 0.04 * np.sin(2 * math.pi * 1.3 * t + 1.0)
    a = np.gradient(v, dt)
    u = 95.0 * a + 200.0 * v + 20.0 * np.tanh(v / 1e-3) + rng.normal(0, 1.0, n)
    return t, v, u


def recorded_timings(cfg, timed, summary) -> tuple[dict, dict]:
    """Raw timings (s) and sizes of the recorded-data figures; ``timed``/``summary`` are benchmark's helpers."""
    from ..learning.closed_loop import mbnn_friction
    from ..learning.mbnn import LuGreMBNN, MBNNConfig
    from ..learning.objective import cost
    from ..learning.records import Records
    from ..physics.params import LuGre, Stage
    from ..physics.record_loop import RecordPlant, run_record_loop

    dt, n = 1e-3, int(cfg.recorded_samples)
    lugre = LuGre(Fs=20.0, Fc=20.0, vs=1e-3, sigma0=2e6, sigma1=2.8e4)
    nominal = Stage(J=95.0, B=200.0, friction=lugre)
    torch.manual_seed(cfg.seed)
    model = LuGreMBNN(MBNNConfig(input_lead=0.0), lugre, dt, False)
    model.use_prior(lugre)
    _, v, u = _log(n, dt, cfg.seed)
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731

    def records(m: int) -> Records:
        vv = f64(v[None, :m])
        return Records(f64(u[None, :m]), vv, vv, torch.zeros_like(vv), torch.zeros(1, dtype=torch.long))

    def step(rec):
        model.zero_grad()
        cost(model, nominal, rec).backward()

    out = {}
    for key, m in (("recorded_train_step", n), ("recorded_train_step_quarter", max(n // 4, 2))):
        rec = records(m)
        model._inputs(rec.v_meas)  # record-constant, computed once as training does
        step(rec)  # untimed
        out[key] = summary(timed(lambda: step(rec), cfg.recorded_repeats, desc=key))
    ne = int(cfg.evaluate_samples)
    tq = np.arange(ne) * dt
    qg = 0.1 * (1 - np.cos(2 * math.pi * 0.2 * tq))
    plant = RecordPlant(95.0, 200.0, -3.0, 160.18, 243.45, 35.15, 10.0, dt)
    z3 = torch.zeros(1, 3, dtype=torch.float64)
    v0 = torch.zeros(1, dtype=torch.float64)

    def rerun():
        with torch.no_grad():
            fric, state = mbnn_friction(model, torch.zeros(1, 0, dtype=torch.float64), v0, compiled=True)
            run_record_loop(plant, f64(qg[None]), z3, v0, fric, state)

    out["evaluate_rerun"] = summary(timed(rerun, cfg.recorded_repeats, desc="evaluate re-run"))
    sizes = {"recorded_samples": n, "recorded_samples_quarter": max(n // 4, 2), "evaluate_samples": ne,
             "evaluate_simulated_s": ne * dt}
    return out, sizes


def recorded_figures(timings: dict, sizes: dict) -> dict:
    """The figures of the module docstring, from the median timings."""
    full, quarter = timings["recorded_train_step"]["median"], timings["recorded_train_step_quarter"]["median"]
    return {"recorded_train_samples_per_s": sizes["recorded_samples"] / full,
            "recorded_train_linearity": (full / sizes["recorded_samples"]) / (quarter / sizes["recorded_samples_quarter"]),
            "evaluate_realtime_factor": sizes["evaluate_simulated_s"] / timings["evaluate_rerun"]["median"]}
