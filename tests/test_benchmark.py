"""scripts/benchmark.py end to end at tiny sizes: the file's structure and its arithmetic, never a speed."""
from __future__ import annotations

import importlib.util
import json
import math
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

import scriptrun
from lugre_torch.bench import sweep as bench_sweep

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "benchmark.py"
# the exported-step figures need a C compiler, onnx and onnxruntime
EXPORT = shutil.which("cc") is not None and all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime"))
TINY = ["command.duration=0.05", "batch=3", "train_commands=2", "train_steps=64", "repeats=2", "batch_repeats=2",
        "scan_repeats=3", "step_repeats=2", "export.c_calls=1000", "export.onnx_calls=5", "export.torch_calls=3",
        f"export.enabled={str(EXPORT).lower()}", "recorded_samples=64",
        "evaluate_samples=20", "recorded_repeats=2", "phase_count=3", "tracking_samples=30", "tracking_directions=4",
        "tracking_repeats=2"]
HAVE_JOBLIB = bench_sweep.plugin_installed(bench_sweep.JOBLIB)
# the sweep figure: two tiny one-epoch trainings per launcher; without the sweep extra the sweep stays enabled
# and the benchmark notes it skipped
SWEEP = (["sweep.jobs=2", 'sweep.overrides=["region.n_train=2","region.n_heldout=1","region.duration=0.3",'
          '"model.hidden=3","model.v_max=0.06","patience=0","tensorboard=false"]'] if HAVE_JOBLIB else [])
FIGURES = ("closed_loop_realtime_factor", "closed_loop_realtime_factor_batch3", "train_step_speedup",
           "train_step_speedup_best", "train_samples_per_s", "recorded_train_samples_per_s", "recorded_train_linearity",
           "evaluate_realtime_factor", "closed_loop_speedup_vs_fixed20", "phase_tables_s", "tracking_jvp_speedup")
EXPORT_FIGURES = ("export_c_step_ns_median", "export_c_step_ns_p99", "export_c_step_ns_mean",
                  "export_c_timer_ns_median", "export_onnx_step_us", "torch_step_us")


def run(args: list[str]) -> subprocess.CompletedProcess:
    return scriptrun.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, timeout=400)


def positive_finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_benchmark_writes_figures_that_are_ratios_of_its_timings(tmp_path):
    out = tmp_path / "run"
    proc = run([*TINY, *SWEEP, "threads=1", f"hydra.run.dir={out}"])
    assert proc.returncode == 0, proc.stderr
    d = json.loads((out / "benchmark.json").read_text())
    written = sorted(p.name for p in out.iterdir() if p.name not in (".hydra", "benchmark.log"))
    assert written == (["benchmark.json", "sweep_parallel"] if HAVE_JOBLIB else ["benchmark.json"])
    for name in FIGURES:
        assert positive_finite(d[name]), (name, d[name])
        assert name in proc.stdout
    t, s = d["timings_s"], d["sizes"]
    for key in ("closed_loop", "closed_loop_batch", "train_step_scan", "train_step_step"):
        runs = t[key]["runs"]
        assert runs and all(positive_finite(r) for r in runs), key
        assert t[key]["median"] == pytest.approx(statistics.median(runs), rel=1e-12)
        assert t[key]["min"] == min(runs)
    assert len(t["closed_loop"]["runs"]) == 2
    assert len(t["train_step_scan"]["runs"]) == 3 and len(t["train_step_step"]["runs"]) == 2  # every run kept
    assert s["closed_loop_samples"] == 100 and s["simulated_s"] == pytest.approx(0.05)
    assert (s["batch"], s["train_commands"], s["train_steps"], s["train_samples"]) == (3, 2, 64, 128)
    rel = 1e-12
    assert d["closed_loop_realtime_factor"] == pytest.approx(s["simulated_s"] / t["closed_loop"]["median"], rel=rel)
    assert d["closed_loop_realtime_factor_batch3"] == pytest.approx(
        3 * s["simulated_s"] / t["closed_loop_batch"]["median"], rel=rel)
    assert d["train_step_speedup"] == pytest.approx(t["train_step_step"]["median"] / t["train_step_scan"]["median"],
                                                    rel=rel)
    fixed = t["closed_loop_batch_fixed20"]
    assert len(fixed["runs"]) == len(t["closed_loop_batch"]["runs"]) and all(positive_finite(r) for r in fixed["runs"])
    assert d["closed_loop_speedup_vs_fixed20"] == pytest.approx(fixed["median"] / t["closed_loop_batch"]["median"],
                                                                rel=rel)
    assert d["phase_tables_s"] == t["phase_tables"] and positive_finite(d["phase_tables_s"])
    assert s["phase_tables_phases"] == 3 and s["phase_tables_compensators"] >= 13
    assert s["integrator"]["method"] == "ros2" and s["ros2_steps_per_sample"] >= 1
    assert d["train_step_speedup_best"] == pytest.approx(t["train_step_step"]["min"] / t["train_step_scan"]["min"],
                                                         rel=rel)
    assert d["train_samples_per_s"] == pytest.approx(128 / t["train_step_scan"]["median"], rel=rel)
    assert (s["recorded_samples"], s["recorded_samples_quarter"], s["evaluate_samples"]) == (64, 16, 20)
    assert len(t["recorded_train_step"]["runs"]) == 2 and len(t["evaluate_rerun"]["runs"]) == 2
    assert d["recorded_train_samples_per_s"] == pytest.approx(64 / t["recorded_train_step"]["median"], rel=rel)
    assert d["recorded_train_linearity"] == pytest.approx(
        (t["recorded_train_step"]["median"] / 64) / (t["recorded_train_step_quarter"]["median"] / 16), rel=rel)
    assert d["evaluate_realtime_factor"] == pytest.approx(20 * 1e-3 / t["evaluate_rerun"]["median"], rel=rel)
    assert (s["tracking_commands"], s["tracking_samples"], s["tracking_directions"]) == (2, 30, 4)
    assert len(t["tracking_jvp_dual"]["runs"]) == 2 and len(t["tracking_jvp_linear"]["runs"]) == 2
    assert d["tracking_jvp_speedup"] == pytest.approx(
        t["tracking_jvp_dual"]["median"] / t["tracking_jvp_linear"]["median"], rel=rel)
    assert d["checks"]["tracking_jvp_max_abs_diff"] == 0.0  # the same float operations on the tangents
    # targets: the three lower bounds (and the export's three upper bounds), each with a verdict
    speed = {"closed_loop_realtime_factor", "closed_loop_realtime_factor_batch256", "train_step_speedup",
             "closed_loop_speedup_vs_fixed20"}
    export = {"export_c_step_ns_median", "export_c_step_ns_p99", "export_onnx_step_us"}
    assert set(d["targets"]) == (speed | export if EXPORT else speed) | ({"sweep_parallel_speedup"} if HAVE_JOBLIB else set())
    for name, goal in d["targets"].items():
        value = d[goal["figure"]]
        assert isinstance(goal["met"], bool)
        assert goal["met"] == (value <= goal["target"] if name in export else value >= goal["target"])
        assert goal["at_issue_sizes"] is (False if name in speed | {"export_c_step_ns_median", "export_c_step_ns_p99",
                                                                   "sweep_parallel_speedup"} else True)
    if EXPORT:  # the exported step's figures are the recorded timings' medians and percentiles
        for name in EXPORT_FIGURES:
            assert positive_finite(d[name]) and name in proc.stdout, name
        c = t["export_c_step_ns"]
        assert c["calls"] == 1000 and c["min"] <= c["median"] <= c["p99"] <= c["max"]
        assert d["export_c_step_ns_median"] == c["median"] and d["export_c_step_ns_p99"] == c["p99"]
        assert d["export_c_step_ns_mean"] == pytest.approx(t["export_c_loop_total_ns"] / 1000, rel=1e-12)
        assert d["export_onnx_step_us"] == pytest.approx(1e6 * t["export_onnx_step"]["median"], rel=1e-12)
        assert t["export_onnx_step"]["calls"] == 5 and t["torch_step"]["calls"] == 3
        assert d["torch_step_us"] == pytest.approx(1e6 * t["torch_step"]["median"], rel=1e-12)
        assert s["sample_budget_us"] == pytest.approx(500.0)
    else:
        assert not any(name in d for name in EXPORT_FIGURES)
    assert d["targets"]["closed_loop_realtime_factor_batch256"]["figure"] == "closed_loop_realtime_factor_batch3"
    if HAVE_JOBLIB:  # the sweep: basic / joblib wall time, both sweeps' jobs complete and computing the same costs
        b, j = t["sweep_basic"], t["sweep_joblib"]
        assert len(b["runs"]) == len(j["runs"]) == 1 and all(positive_finite(x) for x in b["runs"] + j["runs"])
        assert d["sweep_parallel_speedup"] == pytest.approx(b["median"] / j["median"], rel=rel)
        assert "sweep_parallel_speedup" in proc.stdout
        goal = d["targets"]["sweep_parallel_speedup"]
        assert goal["target"] == 1.6 and goal["at_issue_sizes"] is False  # 2 jobs, not the 4
        for name in ("basic_0", "joblib_1"):
            assert len(list((out / "sweep_parallel" / name).glob("*/metrics.json"))) == 2
        assert d["checks"]["sweep_cost_max_rel_diff"] < 1e-9
        # one worker per core (n_jobs = -1), and loky gives each cores / workers = 1 torch thread
        assert s["sweep_torch_threads"]["joblib"] == [1]
    else:
        assert d["sweep_skipped"] == bench_sweep.SKIPPED and "sweep_parallel_speedup" not in d
        assert not any(k.startswith("sweep_") for k in [*t, *s, *d["checks"]])
    assert ("sweep_skipped" in d) is not HAVE_JOBLIB
    assert d["issue_sizes"] is False
    # the two training methods compute the same cost and gradient
    assert d["checks"]["cost_rel_diff"] < 1e-10 and d["checks"]["grad_max_rel_diff"] < 1e-8
    env = d["environment"]
    assert isinstance(env["torch_version"], str) and env["torch_num_threads"] >= 1 and env["cpu_count"] >= 1
    assert env["torch_num_threads"] == 1 and d["config"]["threads"] == 1
    assert d["config"]["repeats"] == 2 and d["config"]["device"] == "cpu"


def test_sweep_benchmark_without_the_joblib_launcher_returns_the_note(tmp_path, monkeypatch):
    """No joblib launcher: the enabled sweep validates, runs no sweep, writes nothing and returns the note."""
    assert bench_sweep.plugin_installed("no_such_plugin_package.no_such_launcher") is False  # no parent: no raise
    monkeypatch.setattr(bench_sweep, "plugin_installed", lambda module: False)
    monkeypatch.setattr(bench_sweep, "_sweep", lambda *args: pytest.fail("a sweep ran"))
    cfg = bench_sweep.SweepBenchConfig().validate()
    assert cfg.enabled
    assert bench_sweep.sweep_benchmark(cfg, tmp_path) == {"skipped": bench_sweep.SKIPPED}
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("arg, field", [("repeats=0", "repeats"), ("train_steps=1", "train_steps"),
                                        ("device=tpu", "device"), ("threads=0", "threads"),
                                        ("batch=abc", "batch"), ("scan_repeats=1", "scan_repeats"),
                                        ("export.c_calls=0", "export.c_calls"),
                                        ("sweep.jobs=1", "sweep.jobs"), ("sweep.n_jobs=0", "sweep.n_jobs"),
                                        ("phase_count=0", "phase_count"), ("tracking_directions=0", "tracking_directions")])
def test_benchmark_bad_input_is_one_line_and_writes_nothing(tmp_path, arg, field):
    out = tmp_path / "run"
    proc = run([*TINY, arg, f"hydra.run.dir={out}"])
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), proc.stderr
    assert not (out / "benchmark.json").exists()
    assert not out.exists()  # the run directory held only Hydra's bookkeeping and is removed
