"""scripts/benchmark.py end to end at tiny sizes: the file's structure and its arithmetic, never a speed."""
from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "benchmark.py"
TINY = ["command.duration=0.05", "batch=3", "train_commands=2", "train_steps=64", "repeats=2", "batch_repeats=2",
        "scan_repeats=3", "step_repeats=2", "recorded_samples=64", "evaluate_samples=20", "recorded_repeats=2"]
FIGURES = ("closed_loop_realtime_factor", "closed_loop_realtime_factor_batch3", "train_step_speedup",
           "train_step_speedup_best", "train_samples_per_s", "recorded_train_samples_per_s", "recorded_train_linearity",
           "evaluate_realtime_factor")


def run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def positive_finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_benchmark_writes_figures_that_are_ratios_of_its_timings(tmp_path):
    out = tmp_path / "run"
    proc = run([*TINY, "threads=1", f"hydra.run.dir={out}"])
    assert proc.returncode == 0, proc.stderr
    d = json.loads((out / "benchmark.json").read_text())
    assert [p.name for p in out.iterdir() if p.name not in (".hydra", "benchmark.log")] == ["benchmark.json"]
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
    assert d["train_step_speedup_best"] == pytest.approx(t["train_step_step"]["min"] / t["train_step_scan"]["min"],
                                                         rel=rel)
    assert d["train_samples_per_s"] == pytest.approx(128 / t["train_step_scan"]["median"], rel=rel)
    assert (s["recorded_samples"], s["recorded_samples_quarter"], s["evaluate_samples"]) == (64, 16, 20)
    assert len(t["recorded_train_step"]["runs"]) == 2 and len(t["evaluate_rerun"]["runs"]) == 2
    assert d["recorded_train_samples_per_s"] == pytest.approx(64 / t["recorded_train_step"]["median"], rel=rel)
    assert d["recorded_train_linearity"] == pytest.approx(
        (t["recorded_train_step"]["median"] / 64) / (t["recorded_train_step_quarter"]["median"] / 16), rel=rel)
    assert d["evaluate_realtime_factor"] == pytest.approx(20 * 1e-3 / t["evaluate_rerun"]["median"], rel=rel)
    # targets: the three, each with a boolean verdict on the figure it names
    assert set(d["targets"]) == {"closed_loop_realtime_factor", "closed_loop_realtime_factor_batch256",
                                 "train_step_speedup"}
    for goal in d["targets"].values():
        assert isinstance(goal["met"], bool) and goal["met"] == (d[goal["figure"]] >= goal["target"])
        assert goal["at_issue_sizes"] is False
    assert d["targets"]["closed_loop_realtime_factor_batch256"]["figure"] == "closed_loop_realtime_factor_batch3"
    assert d["issue_sizes"] is False
    # the two training methods compute the same cost and gradient
    assert d["checks"]["cost_rel_diff"] < 1e-10 and d["checks"]["grad_max_rel_diff"] < 1e-8
    env = d["environment"]
    assert isinstance(env["torch_version"], str) and env["torch_num_threads"] >= 1 and env["cpu_count"] >= 1
    assert env["torch_num_threads"] == 1 and d["config"]["threads"] == 1
    assert d["config"]["repeats"] == 2 and d["config"]["device"] == "cpu"


@pytest.mark.parametrize("arg, field", [("repeats=0", "repeats"), ("train_steps=1", "train_steps"),
                                        ("device=tpu", "device"), ("threads=0", "threads"),
                                        ("batch=abc", "batch"), ("scan_repeats=1", "scan_repeats")])
def test_benchmark_bad_input_is_one_line_and_writes_nothing(tmp_path, arg, field):
    out = tmp_path / "run"
    proc = run([*TINY, arg, f"hydra.run.dir={out}"])
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), proc.stderr
    assert not (out / "benchmark.json").exists()
    assert not out.exists()  # the run directory held only Hydra's bookkeeping and is removed
