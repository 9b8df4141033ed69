"""``sweep_parallel_speedup``: a training sweep under Hydra's joblib launcher against the basic one, side by side.

The same ``jobs``-job sweep (``seed=0,...,jobs-1``, each job a ``max_epochs``-epoch training at the sizes in
``overrides``) runs as ``python scripts/train.py -m ...`` twice, once with the basic launcher (the jobs one
after another in one process, each with torch's default threads: all cores) and once with
``hydra/launcher=joblib`` (``n_jobs`` worker processes; loky gives each cores / n_jobs intra-op threads, so
the workers do not oversubscribe the cores). The figure is the ratio of the two wall times (seconds, each the
median of ``repeats`` runs taken in alternating order: basic, joblib, joblib, basic, ...), process start and
imports included, as a user waits for them. Both sweeps must compute the same costs
(checks.sweep_cost_max_rel_diff: the thread count changes only the order of torch's sums). With
``diagnostics``, two more sweeps split the figure into its causes: joblib workers that each use every core
(``threads`` = cores; ``sweep_parallel_speedup_oversubscribed`` = basic / that) and the basic launcher with one
torch thread (``sweep_parallel_speedup_vs_basic_threads1`` = that / joblib: the gain of the processes alone).

The sweeps write their job directories under ``sweep_parallel/`` of the benchmark's run directory. Without the
joblib launcher (the ``sweep`` extra) the sweep is skipped: ``sweep_benchmark`` returns ``{"skipped": SKIPPED}``.
"""
from __future__ import annotations

import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from ..errors import ConfigError, require

TARGET = 1.6  # the issue: joblib at most 0.6x the basic launcher's wall time, 4 jobs on 2 cores
ISSUE_SIZES = dict(jobs=4, cpus=2)
SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "train.py"
JOBLIB = "hydra_plugins.hydra_joblib_launcher"
SKIPPED = "hydra-joblib-launcher not installed (pip install -e '.[sweep]')"  # benchmark.json's sweep_skipped


def plugin_installed(module: str) -> bool:
    """Whether the Hydra plugin module (e.g. ``hydra_plugins.hydra_joblib_launcher``) is importable.

    False, never ModuleNotFoundError, when its parent package is missing too (no Hydra plugin installed).
    """
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def _default_overrides() -> list[str]:
    # a one-epoch training of the motion-start network at its full sizes (16 + 4 commands of 1 s)
    return ["region=start", "patience=0", "tensorboard=false"]


@dataclass
class SweepBenchConfig:
    enabled: bool = True  # false: skip the sweep figures (they take about a minute at the default sizes)
    jobs: int = 4  # training jobs of the sweep (seed = 0 .. jobs - 1)
    max_epochs: int = 1  # epochs of each job
    n_jobs: Optional[int] = None  # joblib workers; null: one per core (joblib's n_jobs = -1)
    repeats: int = 1  # timed runs of each sweep
    diagnostics: bool = False  # also time joblib with threads = cores and basic with threads = 1
    overrides: list[str] = field(default_factory=_default_overrides)  # every job's train.py overrides

    def validate(self) -> "SweepBenchConfig":
        if not self.enabled:
            return self
        require(self.jobs >= 2, "sweep.jobs", "an integer >= 2", self.jobs)
        require(self.max_epochs >= 1, "sweep.max_epochs", "an integer >= 1", self.max_epochs)
        require(self.repeats >= 1, "sweep.repeats", "an integer >= 1", self.repeats)
        require(self.n_jobs is None or self.n_jobs >= 1, "sweep.n_jobs", "an integer >= 1, or null", self.n_jobs)
        for o in self.overrides:
            require("=" in o and not o.split("=", 1)[0].startswith(("hydra", "seed", "-")), "sweep.overrides",
                    "train.py overrides key=value (not hydra.*, not seed: the sweep sets them)", o)
        return self


def _sweep(args: list[str], sweep_dir: Path) -> float:
    """Wall seconds of one ``train.py -m`` sweep; ConfigError with its last stderr line if it failed."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(SCRIPT), "-m", *args, f"hydra.sweep.dir={sweep_dir}"],
                          env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise ConfigError(f"sweep.overrides: the benchmark's training sweep failed ({proc.returncode}): {last}")
    return wall


def _job_metrics(sweep_dir: Path, jobs: int) -> list[dict]:
    return [json.loads((sweep_dir / str(j) / "metrics.json").read_text()) for j in range(jobs)]


def sweep_benchmark(cfg: SweepBenchConfig, out: Path) -> dict:
    """Timings (s), sizes, checks and the figures of the basic and the joblib sweep.

    Without the joblib launcher: ``{"skipped": SKIPPED}``, having run and written nothing.
    """
    if not plugin_installed(JOBLIB):
        print(f"sweep: skipped, {SKIPPED}", flush=True)
        return {"skipped": SKIPPED}
    from tqdm import tqdm

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    base = [f"seed={','.join(map(str, range(cfg.jobs)))}", f"region.max_epochs={cfg.max_epochs}", *cfg.overrides]
    n_jobs = [] if cfg.n_jobs is None else [f"hydra.launcher.n_jobs={cfg.n_jobs}"]
    variants = {"basic": base, "joblib": [*base, "hydra/launcher=joblib", *n_jobs]}
    if cfg.diagnostics:
        variants["joblib_oversubscribed"] = [*variants["joblib"], f"threads={cores}"]
        variants["basic_threads1"] = [*base, "threads=1"]
    order = []
    for r in range(cfg.repeats):  # alternating, so a neighbour's load falls on both sides alike
        order += list(variants) if r % 2 == 0 else list(reversed(variants))
    print(f"sweep: {cfg.jobs} one-epoch training jobs x {len(variants)} launchers x {cfg.repeats} "
          f"({' '.join(cfg.overrides)}), {cores} cores", flush=True)
    walls: dict[str, list[float]] = {name: [] for name in variants}
    root = out / "sweep_parallel"
    for i, name in enumerate(tqdm(order, desc="training sweeps", unit="sweep", file=sys.stderr, leave=False)):
        walls[name].append(_sweep(variants[name], root / f"{name}_{i}"))
    timings = {f"sweep_{name}": {"runs": w, "median": statistics.median(w), "min": min(w)} for name, w in walls.items()}
    runs = {name: _job_metrics(root / f"{name}_{order.index(name)}", cfg.jobs) for name in variants}
    ref = [m["cost"] for m in runs["basic"]]
    checks = {"sweep_cost_max_rel_diff": max(abs(m["cost"] - c) / max(abs(c), 1e-300)
                                            for name in variants for m, c in zip(runs[name], ref))}
    sizes = {"sweep_jobs": cfg.jobs, "sweep_max_epochs": cfg.max_epochs, "sweep_cores": cores,
             "sweep_overrides": list(cfg.overrides),
             "sweep_torch_threads": {name: sorted({m["torch_threads"] for m in runs[name]}) for name in variants}}
    figures = {"sweep_parallel_speedup": timings["sweep_basic"]["median"] / timings["sweep_joblib"]["median"]}
    if cfg.diagnostics:
        figures["sweep_parallel_speedup_oversubscribed"] = (timings["sweep_basic"]["median"]
                                                            / timings["sweep_joblib_oversubscribed"]["median"])
        figures["sweep_parallel_speedup_vs_basic_threads1"] = (timings["sweep_basic_threads1"]["median"]
                                                               / timings["sweep_joblib"]["median"])
    at_issue = cfg.jobs == ISSUE_SIZES["jobs"] and cores == ISSUE_SIZES["cpus"] and cfg.max_epochs == 1
    target = {"target": TARGET, "figure": "sweep_parallel_speedup", "value": figures["sweep_parallel_speedup"],
              "met": bool(figures["sweep_parallel_speedup"] >= TARGET), "at_issue_sizes": at_issue}
    return {"figures": figures, "timings_s": timings, "sizes": sizes, "checks": checks, "target": target}
