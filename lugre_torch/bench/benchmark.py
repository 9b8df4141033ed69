"""Speed figures of the simulator and the learner (``scripts/benchmark.py``), measured side by side.

- closed_loop_realtime_factor: simulated s per wall s of one closed-loop
  experiment (``run_closed_loop``, no compensation; the numba kernel is
  warmed by one untimed call first), median of ``repeats`` runs;
- closed_loop_realtime_factor_batch<batch>: the same for ``batch`` copies of
  the command in one call (aggregate simulated s per wall s), median of
  ``batch_repeats``;
- closed_loop_speedup_vs_fixed20: the batched call's wall time at 20 equal ROS2 sub-steps without error
  control (``plant.integrator`` method fixed) over that at the configured integration, the two timed in
  interleaved runs of one benchmark;
- phase_tables_s: the wall time of Tables 2-5 (compensate.py's every compensator, no robustness variants) at
  ``phase_count`` encoder phases (null: compensate.py's default ``phase.count``);
- train_step_speedup: wall time of one training step (forward and backward of
  ``objective.cost``) with method 'step' (networks called sample by sample)
  over method 'scan' (the fast path), both on the same records and model,
  medians of ``step_repeats`` and ``scan_repeats`` runs taken in interleaved
  rounds (each: half its share of 'scan' runs, one 'step' run, the other
  half); the fast path's record-constant inputs (``LuGreMBNN._inputs``: the
  features and the residual's prior, which no weight changes) are computed
  once beforehand, as training does every run, and timed apart
  (``train_inputs_prepare``);
- train_step_speedup_best: the same ratio of the fastest runs (a diagnostic;
  the target is judged on the medians);
- train_samples_per_s: commands x steps per wall s of the 'scan' step;
- tracking_jvp_speedup: wall time of the tracking Jacobian's loop pass (``learning.tracking.loop_sensitivity``'s
  forward derivative along ``tracking_directions`` tangents, vmapped, on ``train_commands`` records of
  ``tracking_samples``) with dual numbers through the loop's recurrence over that with the linear loop as one
  operation (its jvp the loop on the tangents), medians of ``tracking_repeats`` interleaved runs; the two agree
  to ``checks.tracking_jvp_max_abs_diff``;
- sweep_parallel_speedup: wall time of a training sweep under Hydra's basic
  launcher over the same sweep under the joblib launcher (``bench_sweep``;
  ``sweep.enabled=false`` skips it; without the joblib launcher it is
  skipped and benchmark.json's ``sweep_skipped`` says why).

Every figure is a ratio of the raw timings that benchmark.json records
(``timings_s``), so it can be recomputed from the file. The files written are
benchmark.json in the run directory, after every measurement succeeded, and the
timed sweeps' job directories under sweep_parallel/.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..files import write_text
from ..errors import ConfigError, require
from ..physics.integrate import IntegratorConfig
from ..physics.commands import CommandConfig, check_sampling, command_frequency_hz, make_command, time_grid
from ..physics.loop import CLOSED_LOOP_BYTES_PER_SAMPLE, Controller, Loop, PlantConfig, run_closed_loop
from ..physics.sensors import Sensors
from .export import ExportBenchConfig
from .sweep import SweepBenchConfig, sweep_benchmark

DEVICES = ("cpu", "cuda")

# the issue's targets, at its sizes (2.5 s command, batch 256, 16 commands x 4000 steps)
TARGETS = {
    "closed_loop_realtime_factor": 300.0,
    "closed_loop_realtime_factor_batch256": 1000.0,
    "closed_loop_speedup_vs_fixed20": 1.0,
    "train_step_speedup": 100.0,
}
ISSUE_SIZES = dict(command_duration_s=2.5, batch=256, train_commands=16, train_steps=4000)


@dataclass
class BenchmarkConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    command: CommandConfig = field(default_factory=CommandConfig)  # the closed-loop experiment (sin_pi, 2.5 s)
    repeats: int = 7  # timed runs of the single closed-loop experiment
    batch: int = 256  # experiments in the batched closed-loop call
    batch_repeats: int = 5  # timed runs of the batched call (after two untimed)
    train_commands: int = 16  # records (commands) of the training step
    train_steps: int = 4000  # samples per record
    scan_repeats: int = 30  # timed 'scan' training steps (after one untimed), spread over the rounds
    step_repeats: int = 5  # timed 'step' training steps (slow: seconds each), one per round
    device: str = "cpu"  # torch device of the training step: cpu | cuda
    threads: Optional[int] = None  # torch intra-op threads (torch.set_num_threads); null: torch's default
    seed: int = 0  # model initialization and command sampling
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs
    export: ExportBenchConfig = field(default_factory=ExportBenchConfig)  # the exported C / ONNX step (bench_export)
    sweep: SweepBenchConfig = field(default_factory=SweepBenchConfig)  # sweep_parallel_speedup (bench_sweep)
    recorded: bool = True  # the recorded-data figures (bench_recorded)
    recorded_samples: int = 100000  # samples of the log of recorded_train_samples_per_s
    evaluate_samples: int = 5000  # samples of the closed-loop re-run of evaluate_realtime_factor
    recorded_repeats: int = 3  # timed runs of each recorded-data figure
    phase_count: Optional[int] = None  # encoder phases of phase_tables_s (null: compensate.py's phase.count)
    tracking_samples: int = 1000  # samples per record of tracking_jvp_speedup (0.5 s: training.tracking_window_s)
    tracking_directions: int = 64  # tangents (network weights) of tracking_jvp_speedup
    tracking_repeats: int = 3  # timed runs of each of its two passes

    def validate(self) -> "BenchmarkConfig":
        for name, lo in (("repeats", 1), ("batch", 1), ("batch_repeats", 1), ("train_commands", 1),
                         ("train_steps", 2), ("scan_repeats", 1), ("step_repeats", 1), ("recorded_samples", 8),
                         ("evaluate_samples", 2), ("recorded_repeats", 1), ("tracking_samples", 1),
                         ("tracking_directions", 1), ("tracking_repeats", 1)):
            val = getattr(self, name)
            require(val >= lo, name, f"an integer >= {lo}", val)
        require(self.scan_repeats >= self.step_repeats, "scan_repeats",
                f"an integer >= step_repeats = {self.step_repeats} (each round times at least one)",
                self.scan_repeats)
        if self.phase_count is not None:
            from ..experiments.compensate import MAX_PHASES, is_phase_count

            require(is_phase_count(self.phase_count), "phase_count", f"an integer in [1, {MAX_PHASES}], or null",
                    self.phase_count)
        if self.threads is not None:
            require(self.threads >= 1, "threads", "an integer >= 1, or null", self.threads)
        require(self.device in DEVICES, "device", f"one of {', '.join(DEVICES)}", self.device)
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise ConfigError("device: 'cuda' requested but torch.cuda.is_available() is False "
                                  f"(torch {torch.__version__})")
        require(self.seed >= 0, "seed", "an integer >= 0", self.seed)
        self.command.validate()
        c = self.command
        check_sampling(command_frequency_hz(c.name, c.frequency_hz), self.plant.dt,
                       "command.frequency_hz" if c.name == "sine" else "plant.dt")
        self.plant.check_memory(max(self.batch, 1) * self.command.duration, CLOSED_LOOP_BYTES_PER_SAMPLE,
                                "command.duration")
        self.command.check_samples(self.plant.dt)
        self.export.validate()
        self.loop()
        self.sweep.validate()
        return self

    def loop(self) -> Loop:
        return self.plant.loop(self.sensors, self.controller)


def _timed(fn: Callable[[], object], n: int, sync: Callable[[], None] = lambda: None,
           before: Callable[[], None] = lambda: None, desc: str | None = None) -> list[float]:
    """Wall seconds of n calls of fn, each bracketed by sync; ``before`` runs untimed ahead of each call.

    With desc, a tqdm progress bar on stderr.
    """
    runs = range(n)
    if desc is not None:
        from tqdm import tqdm

        runs = tqdm(runs, desc=desc, unit="run", file=sys.stderr, leave=False)
    times = []
    for _ in runs:
        before()
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return times


def _summary(times: list[float]) -> dict:
    return {"runs": times, "median": statistics.median(times), "min": min(times)}


def closed_loop_timings(cfg: BenchmarkConfig, loop: Loop) -> tuple[dict, dict]:
    """Raw timings (s) of the single and the batched closed loop, and the sizes they ran at."""
    c = cfg.command
    t = time_grid(c.duration, loop.dt)
    cmd = make_command(c.name, t, c.amplitude_mm_s, c.rate, c.frequency_hz, c.start_time)
    print(f"closed loop: {cmd.label}, {len(t)} samples at dt = {loop.dt:g} s, integrator {loop.integrator}; "
          "warming the numba kernel (untimed)", flush=True)
    t0 = time.perf_counter()
    res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x)
    warmup = time.perf_counter() - t0
    require(bool(np.isfinite(res.v).all()), "plant", "a configuration whose closed loop stays finite")
    single = _timed(lambda: run_closed_loop(loop, cmd.v, cmd.a, cmd.x), cfg.repeats)
    V, A, X = (np.repeat(s[None], cfg.batch, 0) for s in (cmd.v, cmd.a, cmd.x))
    # untimed: the first batched calls start the kernel's thread pool and fault in the output
    # memory (measured 0.79, 0.67, 0.69 s against 0.51-0.56 s after)
    for _ in range(2):
        run_closed_loop(loop, V, A, X)
    fixed = dataclasses.replace(loop, integrator=IntegratorConfig.fixed(20))
    run_closed_loop(fixed, V, A, X)  # untimed: its first call
    batched, batched_fixed = [], []
    for _ in range(cfg.batch_repeats):  # interleaved, so both see the same load
        batched += _timed(lambda: run_closed_loop(loop, V, A, X), 1)
        batched_fixed += _timed(lambda: run_closed_loop(fixed, V, A, X), 1)
    steps = run_closed_loop(loop, V[:1], A[:1], X[:1]).steps[0] / len(t)
    timings = {"closed_loop_warmup": warmup, "closed_loop": _summary(single), "closed_loop_batch": _summary(batched),
               "closed_loop_batch_fixed20": _summary(batched_fixed)}
    sizes = {"command": cmd.label, "closed_loop_samples": len(t), "dt_s": loop.dt,
             "integrator": dataclasses.asdict(loop.integrator), "ros2_steps_per_sample": float(steps),
             "simulated_s": len(t) * loop.dt, "batch": cfg.batch}
    return timings, sizes


def phase_tables_timing(cfg: BenchmarkConfig) -> tuple[dict, dict]:
    """Wall time (s) of Tables 2-5 at ``cfg.phase_count`` phases (null: the default) with every compensator of
    compensate.py, on an MBNN pair that is its identified-free analytic prior (the networks' weights do not change
    the loop's cost). An untimed run at one phase first compiles the compensators' paths."""
    import torch

    from ..learning.mbnn import LuGreMBNN, MBNNConfig
    from ..experiments.baselines import identified_prior
    from ..experiments.compensate import CompensateConfig, Networks, evaluate

    ccfg = CompensateConfig(plant=cfg.plant, sensors=cfg.sensors, controller=cfg.controller)
    phase = ccfg.phase if cfg.phase_count is None else dataclasses.replace(ccfg.phase, count=cfg.phase_count)
    ccfg = dataclasses.replace(ccfg, robustness=dataclasses.replace(ccfg.robustness, enabled=False), plots=False,
                               phase=phase)
    nets = []
    for seed in (0, 1):
        m = LuGreMBNN(MBNNConfig(), cfg.plant.nominal.friction, cfg.plant.dt, stribeck=seed == 0)
        m.reset_random(seed)
        with torch.no_grad():
            for p in m.parameters():
                p.mul_(0.01)
        nets.append(m)
    priors = tuple(identified_prior(m, None, cfg.plant.nominal.friction) for m in nets)
    networks = Networks(nets[0], nets[1], priors if all(p is not None for p in priors) else None)
    evaluate(dataclasses.replace(ccfg, phase=dataclasses.replace(phase, count=1)), networks, progress=False)
    t0 = time.perf_counter()
    results, _ = evaluate(ccfg, networks, progress=False)
    wall = time.perf_counter() - t0
    return {"phase_tables": wall}, {"phase_tables_phases": ccfg.phase.count,
                                    "phase_tables_compensators": len(results["compensators"])}


def train_step_timings(cfg: BenchmarkConfig, loop: Loop) -> tuple[dict, dict, dict]:
    """Raw timings (s) of one forward + backward of ``learning.objective.cost`` by 'scan' and by 'step'.

    Also the sizes, and how well the two methods agree (cost and gradient of
    the same model on the same records).
    """
    import torch

    from ..learning.mbnn import LuGreMBNN, MBNNConfig
    from ..learning.objective import cost
    from ..learning.records import RegionConfig, record

    device = torch.device(cfg.device)
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    # the paper's cost (eq 25, no sensor model): the issue's step, the same for both methods
    region = RegionConfig.preset("reverse", n_train=cfg.train_commands, duration=cfg.train_steps * loop.dt,
                                 amplitude_mm_s=(25.0, 40.0), window="all", nominal_sensor="none",
                                 seed=cfg.seed).validate()
    print(f"training step: recording {cfg.train_commands} x {cfg.train_steps} closed-loop samples", flush=True)
    t0 = time.perf_counter()
    rec = record(loop, region)
    record_s = time.perf_counter() - t0
    assert tuple(rec.u.shape) == (cfg.train_commands, cfg.train_steps), tuple(rec.u.shape)
    rec = rec.to(device)
    nominal = cfg.plant.nominal
    model = LuGreMBNN(MBNNConfig(), nominal.friction, loop.dt, stribeck=False)  # the default (residual) MBNN
    model.reset_random(cfg.seed)
    with torch.no_grad():  # small random corrections to the nominal prior (O(1) ones make z diverge)
        for net in (model.theta_nn, model.varphi_nn, model.phi_nn):
            net.output_layer.weight.mul_(1e-3)
            net.output_layer.bias.mul_(1e-3)
    model.to(device)
    last = {}

    def step(method: str) -> None:
        e = cost(model, nominal, rec, method)
        e.backward()
        last[method] = e

    def outcome(method: str) -> tuple[float, torch.Tensor]:
        """Cost and flat gradient of the last call of ``method`` (read outside the timed region)."""
        grad = torch.cat([p.grad.reshape(-1) for p in model.parameters()]).detach().cpu()
        return float(last[method].detach()), grad

    zero = lambda: model.zero_grad(set_to_none=True)  # noqa: E731
    # the nets' record-constant inputs, computed once per record set as training does (LuGreMBNN._inputs)
    prepare = _timed(lambda: model._inputs(rec.v_meas), 1)[0]
    zero()
    step("scan")  # untimed warm-up of the fast path
    cost_scan, grad_scan = outcome("scan")
    require(math.isfinite(cost_scan), "seed", "a model initialization with a finite cost", cost_scan)
    # interleaved rounds: half a share of the 'scan' runs, one 'step' run, the other half, so that the
    # load on this shared machine while the slow run ran is sampled just before and just after it
    print(f"training step: {cfg.step_repeats} rounds of 'scan' runs around one 'step' run "
          f"({cfg.train_steps} sequential samples per call)", flush=True)
    scan, steps = [], []
    from tqdm import tqdm

    for r in tqdm(range(cfg.step_repeats), desc="training step rounds", unit="round", file=sys.stderr, leave=False):
        share = cfg.scan_repeats * (r + 1) // cfg.step_repeats - cfg.scan_repeats * r // cfg.step_repeats
        zero(), step("scan")  # untimed, as before the first round: every round starts warm
        scan += _timed(lambda: step("scan"), share // 2, sync, zero)
        steps += _timed(lambda: step("step"), 1, sync, zero)
        cost_step, grad_step = outcome("step")  # now: the 'scan' runs below overwrite the gradients
        zero(), step("scan")  # untimed: the first run after a 'step' run is 2-6x slower (measured), as its
        # hundred thousand small tensors leave the caches and the heap cold, which training never sees
        scan += _timed(lambda: step("scan"), share - share // 2, sync, zero)
    timings = {"record": record_s, "train_inputs_prepare": prepare, "train_step_scan": _summary(scan),
               "train_step_step": _summary(steps)}
    sizes = {"train_commands": cfg.train_commands, "train_steps": cfg.train_steps,
             "train_samples": cfg.train_commands * cfg.train_steps, "train_device": str(device),
             "train_dtype": str(next(model.parameters()).dtype), "model_parameters": int(grad_scan.numel())}
    checks = {"cost_scan": cost_scan, "cost_step": cost_step,
              "cost_rel_diff": abs(cost_scan - cost_step) / max(abs(cost_step), 1e-300),
              "grad_max_rel_diff": float((grad_scan - grad_step).abs().max() / grad_step.abs().max().clamp_min(1e-300))}
    return timings, sizes, checks


def tracking_timings(cfg: BenchmarkConfig, loop: Loop) -> tuple[dict, dict, dict]:
    """Raw timings (s) of the tracking Jacobian's loop pass, by dual numbers and by the linear operation."""
    import torch

    from ..learning.tracking import _loop_response, loop_sensitivity

    gen = torch.Generator().manual_seed(cfg.seed)
    shape = (cfg.train_commands, cfg.tracking_samples)
    force = torch.randn(shape, generator=gen, dtype=torch.float64)
    tangents = torch.randn((cfg.tracking_directions, *shape), generator=gen, dtype=torch.float64)
    k = loop.sampled_loop()
    passes = {"tracking_jvp_dual": lambda z: _loop_response(k, z),
              "tracking_jvp_linear": lambda z: loop_sensitivity(loop, z)}
    out, times = {}, {name: [] for name in passes}
    print(f"tracking Jacobian: {cfg.tracking_directions} tangents x {shape[0]} x {shape[1]} samples, dual numbers "
          f"and the linear operation, {cfg.tracking_repeats} runs each", flush=True)

    def run(name):
        fn = passes[name]
        out[name] = torch.func.vmap(lambda t: torch.func.jvp(fn, (force,), (t,))[1])(tangents)

    for _ in range(cfg.tracking_repeats):  # interleaved: the machine's load falls on both alike
        for name in passes:
            times[name] += _timed(lambda: run(name), 1)
    diff = float((out["tracking_jvp_dual"] - out["tracking_jvp_linear"]).abs().max())
    sizes = {"tracking_commands": shape[0], "tracking_samples": shape[1],
             "tracking_directions": cfg.tracking_directions}
    return {name: _summary(t) for name, t in times.items()}, sizes, {"tracking_jvp_max_abs_diff": diff}


def environment() -> dict:
    import numba
    import torch

    env = {"torch_version": torch.__version__, "torch_num_threads": torch.get_num_threads(),
           "cpu_count": os.cpu_count(), "numpy_version": np.__version__, "numba_version": numba.__version__,
           "python_version": platform.python_version(), "platform": platform.platform(),
           "processor": platform.processor() or platform.machine(),
           "cuda_available": torch.cuda.is_available()}
    if hasattr(os, "sched_getaffinity"):
        env["cpus_usable"] = len(os.sched_getaffinity(0))
    if hasattr(os, "getloadavg"):  # other processes on the machine skew the torch timings most
        env["load_average_1m"] = os.getloadavg()[0]
    if torch.cuda.is_available():
        env["cuda_device"] = torch.cuda.get_device_name(0)
    return env


def figures_from(timings: dict, sizes: dict) -> dict:
    """The figures as ratios of the raw timings (medians; ``_best``: minima)."""
    sim = sizes["simulated_s"]
    return {
        "closed_loop_realtime_factor": sim / timings["closed_loop"]["median"],
        f"closed_loop_realtime_factor_batch{sizes['batch']}": sizes["batch"] * sim / timings["closed_loop_batch"]["median"],
        "closed_loop_speedup_vs_fixed20": (timings["closed_loop_batch_fixed20"]["median"]
                                           / timings["closed_loop_batch"]["median"]),
        "phase_tables_s": timings["phase_tables"],
        "train_step_speedup": timings["train_step_step"]["median"] / timings["train_step_scan"]["median"],
        # the same from the fastest runs: what the code does on a quiet machine (a neighbour's load slows
        # the fast path's two-thread ops far more than the reference's one-thread small ops)
        "train_step_speedup_best": timings["train_step_step"]["min"] / timings["train_step_scan"]["min"],
        "train_samples_per_s": sizes["train_samples"] / timings["train_step_scan"]["median"],
        "tracking_jvp_speedup": timings["tracking_jvp_dual"]["median"] / timings["tracking_jvp_linear"]["median"],
    }


def main(cfg: BenchmarkConfig, out: Path) -> dict:
    loop = cfg.loop()
    if cfg.threads is not None:
        import torch

        torch.set_num_threads(cfg.threads)
    env = environment()
    print(f"torch {env['torch_version']}, {env['torch_num_threads']} torch threads, {env['cpu_count']} CPUs"
          f"{', load %.2f' % env['load_average_1m'] if 'load_average_1m' in env else ''}; "
          f"training step on {cfg.device}", flush=True)
    t_cl, s_cl = closed_loop_timings(cfg, loop)
    t_ph, s_ph = phase_tables_timing(cfg)
    t_tr, s_tr, checks = train_step_timings(cfg, loop)
    t_tk, s_tk, c_tk = tracking_timings(cfg, loop)
    checks.update(c_tk)
    timings, sizes = {**t_cl, **t_ph, **t_tr, **t_tk}, {**s_cl, **s_ph, **s_tr, **s_tk}
    figures = figures_from(timings, sizes)
    sweep = sweep_benchmark(cfg.sweep, out) if cfg.sweep.enabled else None
    sweep_note = {}
    if sweep is not None and "skipped" in sweep:  # no joblib launcher: the note instead of the sweep's figures
        sweep_note, sweep = {"sweep_skipped": sweep["skipped"]}, None
    if sweep is not None:
        figures.update(sweep["figures"]), timings.update(sweep["timings_s"]), sizes.update(sweep["sizes"])
        checks.update(sweep["checks"])
    export_targets = {}
    if cfg.export.enabled:
        from .export import export_timings

        t_ex, s_ex, figures_ex, export_targets = export_timings(cfg.export, cfg.plant, loop, cfg.command, out, cfg.seed)
        timings, sizes, figures = {**timings, **t_ex}, {**sizes, **s_ex}, {**figures, **figures_ex}
    if cfg.recorded:
        from .recorded import recorded_figures, recorded_timings

        t_rec, s_rec = recorded_timings(cfg, _timed, _summary)
        timings, sizes = {**timings, **t_rec}, {**sizes, **s_rec}
        figures.update(recorded_figures(t_rec, s_rec))
    if hasattr(os, "getloadavg"):
        env["load_average_1m_at_end"] = os.getloadavg()[0]
    issue_sizes = (math.isclose(sizes["simulated_s"], ISSUE_SIZES["command_duration_s"])
                   and all(sizes[k] == ISSUE_SIZES[k] for k in ("batch", "train_commands", "train_steps")))
    batch_key = f"closed_loop_realtime_factor_batch{sizes['batch']}"
    measured = {name: batch_key if name.endswith("_batch256") else name for name in TARGETS}
    targets = {name: {"target": target, "figure": measured[name], "value": figures[measured[name]],
                      "met": bool(figures[measured[name]] >= target), "at_issue_sizes": issue_sizes}
               for name, target in TARGETS.items()}
    if sweep is not None:
        targets["sweep_parallel_speedup"] = sweep["target"]
    targets.update(export_targets)  # these are upper bounds ("at_most")
    result = {**figures, **sweep_note, "issue_sizes": issue_sizes, "targets": targets, "timings_s": timings,
              "sizes": sizes, "checks": checks, "environment": env, "config": asdict(cfg)}
    width = max(map(len, figures))
    print(f"\nbenchmark ({'the issue sizes' if issue_sizes else 'NOT the issue sizes'}):")
    by_figure = {t["figure"]: t for t in targets.values()}
    for name, value in figures.items():
        goal = by_figure.get(name)
        mark = (f"   target {'<=' if goal.get('at_most') else '>='} {goal['target']:g}: "
                f"{'met' if goal['met'] else 'NOT met'}") if goal else ""
        print(f"  {name:<{width}}  {value:12.4g}{mark}")
    print(f"  timings (median s): closed loop {timings['closed_loop']['median']:.4g}, "
          f"batch {timings['closed_loop_batch']['median']:.4g}, train step scan "
          f"{timings['train_step_scan']['median']:.4g}, step {timings['train_step_step']['median']:.4g}")
    print(f"  scan vs step: cost rel diff {checks['cost_rel_diff']:.2e}, "
          f"gradient max rel diff {checks['grad_max_rel_diff']:.2e}")
    write_text(out / "benchmark.json", json.dumps(result, indent=2))
    print(f"-> {out / 'benchmark.json'}")
    return result
