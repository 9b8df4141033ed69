"""Sweeps as a user runs them: Hydra's joblib and submitit_local launchers, scripts/summarize.py, bad input.

The launcher sweeps are two one-epoch trainings (seed=0,1) in real parallel processes. Independent checks: the
two launchers must give each seed the same cost (jobs that shared or clobbered state would not), the seeds
must differ, each job's TensorBoard HParams record must hold its own metrics.json cost, and summarize.py's
means and standard deviations must equal numpy's over the jobs' own files. The Table 2-5 verdicts are
checked against the paper's published reductions (lugre_torch.report.paper is not used for that).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from lugre_torch.bench.sweep import plugin_installed
from test_scripts import TINY_TRAIN, assert_one_line_error, run

HAVE_LAUNCHERS = all(plugin_installed(m)
                     for m in ("hydra_plugins.hydra_joblib_launcher", "hydra_plugins.hydra_submitit_launcher"))
needs_launchers = pytest.mark.skipif(not HAVE_LAUNCHERS, reason='needs the sweep extra: pip install -e ".[sweep]"')
# TensorBoard on: each job must log into its own directory
TINY = [a for a in TINY_TRAIN if a != "tensorboard=false"] + ["region=start", "region.max_epochs=1", "seed=0,1"]
# the paper's reductions (%) of Tables 2-5 (2005), typed here from the paper, not imported
PAPER_REDUCTION = {"table2.start.emax": 34.87, "table2.reversal_1.emax": 48.67, "table2.reversal_2.emax": 55.82,
                   "table3.start.erms": 53.71, "table3.reversal_1.erms": 79.11, "table3.reversal_2.erms": 90.90,
                   "table4.start.emax": 54.64, "table4.start.erms": 75.54, "table5.reversal.emax": 65.75,
                   "table5.reversal.erms": 88.05}


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweeps")
    run("train.py", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *TINY, f"hydra.sweep.dir={base / 'joblib'}")
    run("train.py", "-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10", *TINY,
        f"hydra.sweep.dir={base / 'submitit'}")
    return base


def hparams_cost(tb_dir: Path) -> float:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir))
    acc.Reload()
    return acc.Scalars("hparam/cost")[-1].value


@needs_launchers
@pytest.mark.slow
def test_joblib_and_submitit_sweeps_keep_their_jobs_apart(sweeps):
    costs = {}
    for launcher in ("joblib", "submitit"):
        jobs = [sweeps / launcher / str(j) for j in (0, 1)]
        for seed, job in enumerate(jobs):
            m = json.loads((job / "metrics.json").read_text())
            assert m["epochs"] == 1 and m["hidden"] == [3, 3, 3]
            assert (job / "checkpoint.pt").is_file() and (job / "cost.png").is_file()
            assert f"- seed={seed}\n" in (job / ".hydra" / "overrides.yaml").read_text()
            # its own TensorBoard directory, with its hyperparameters and its own final cost (float32)
            events = list((job / "tb").glob("events.out.tfevents.*"))
            assert len(events) == 1
            assert hparams_cost(job / "tb" / "hparams") == pytest.approx(m["cost"], rel=1e-6)
            costs[launcher, seed] = m["cost"]
        if launcher == "joblib":  # loky gives each of the 2 workers cores / 2 threads (at least 1)
            import os

            want = max(len(os.sched_getaffinity(0)) // 2, 1)
            assert [json.loads((j / "metrics.json").read_text())["torch_threads"] for j in jobs] == [want, want]
    for seed in (0, 1):  # the same job, two launchers, two sets of processes: the same cost
        assert costs["joblib", seed] == pytest.approx(costs["submitit", seed], rel=1e-9)
    assert costs["joblib", 0] != costs["joblib", 1]  # the seed reached each job


@needs_launchers
@pytest.mark.slow
def test_summarize_a_training_sweep(sweeps, tmp_path):
    out = tmp_path / "sum"
    proc = run("summarize.py", str(sweeps / "joblib"), f"hydra.run.dir={out}")
    assert proc.stderr.count("warning") == 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["job"] for r in rows] == ["0", "1"] and [r["seed"] for r in rows] == ["0", "1"]
    costs = [json.loads((sweeps / "joblib" / j / "metrics.json").read_text())["cost"] for j in ("0", "1")]
    assert [float(r["cost"]) for r in rows] == pytest.approx(costs, rel=1e-12)
    md = (out / "sweep.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("| cost |"))
    n, mean, std, lo, hi = (float(c) for c in line.strip("|").split("|")[1:])
    assert n == 2 and mean == pytest.approx(np.mean(costs), rel=1e-3) and std == pytest.approx(np.std(costs, ddof=1),
                                                                                              rel=1e-3)
    assert (lo, hi) == (pytest.approx(min(costs), rel=1e-3), pytest.approx(max(costs), rel=1e-3))
    assert (out / "cost_vs_neurons.png").stat().st_size > 0 and not (out / "table_cells.png").exists()


def fake_reproduce_job(job: Path, seed: int, reductions: dict[str, float], hidden: int = 10) -> None:
    """A reproduce.py job directory: .hydra, summary.json and results.json with the given MBNN reductions (%)."""
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "hydra.yaml").write_text("hydra:\n  job:\n    name: reproduce\n")
    (job / ".hydra" / "overrides.yaml").write_text(f"- seed={seed}\n- model.hidden={hidden}\n"
                                                   "- reverse_region.seed=$\\{seed\\}\n")  # as Hydra escapes it
    (job / ".hydra" / "config.yaml").write_text(f"seed: {seed}\nmodel:\n  hidden: {hidden}\n"
                                                "reverse_region:\n  seed: ${seed}\n")
    train = {"cost": 0.001 * (seed + 1), "heldout_cost": 0.002, "epochs": 3, "converged": True, "threshold": 0.01,
             "hidden": [hidden] * 3}
    (job / "summary.json").write_text(json.dumps({"training": {"start": train, "reverse": {**train, "threshold": 0.02}}}))
    cases: dict = {}
    for cell, red in reductions.items():
        table, region, index = cell.split(".")
        case = {"table2": "table2_3", "table3": "table2_3"}.get(table, table)
        comp = cases.setdefault(case, {"regions": {}})["regions"].setdefault(
            region, {"none": {"emax": 10.0, "erms": 4.0}, "mbnn": {}})
        comp["mbnn"][index] = comp["none"][index] * (1 - red / 100)
    (job / "results.json").write_text(json.dumps({"cases": cases}))


def test_summarize_reproduce_jobs_tables_and_the_worst_seed(tmp_path):
    sweep = tmp_path / "multirun"
    # three seeds; seed 2 misses the paper's Table 5 Emax reduction (65.75 %)
    reds = {s: {cell: paper + 5.0 + s for cell, paper in PAPER_REDUCTION.items()} for s in range(3)}
    reds[2]["table5.reversal.emax"] = PAPER_REDUCTION["table5.reversal.emax"] - 1.0
    for s in range(3):
        fake_reproduce_job(sweep / str(s), s, reds[s])
    (sweep / "3" / ".hydra").mkdir(parents=True)  # a job whose outputs are missing: skipped, one warning
    (sweep / "3" / ".hydra" / "hydra.yaml").write_text("hydra:\n  job:\n    name: reproduce\n")
    (sweep / "3" / ".hydra" / "overrides.yaml").write_text("- seed=3\n")
    (sweep / "3" / ".hydra" / "config.yaml").write_text("seed: 3\n")
    fake_reproduce_job(sweep / "4", 4, reds[0])
    (sweep / "4" / "results.json").write_text("{not json")  # unreadable: skipped, one warning
    out = sweep / "summary"  # beside the sweep: a second summary must not count it as a job
    proc = run("summarize.py", str(sweep), f"hydra.run.dir={out}")
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 2 and "3: summary.json is missing" in warnings[0] and "4: results.json is unreadable" in warnings[1]
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["seed"] for r in rows] == ["0", "1", "2"]
    assert [r["reverse_region.seed"] for r in rows] == ["0", "1", "2"]  # the interpolation, resolved
    for r, s in zip(rows, range(3)):
        for cell, paper in PAPER_REDUCTION.items():
            assert float(r[f"{cell}.reduction_pct"]) == pytest.approx(reds[s][cell], rel=1e-9)
            assert r[f"{cell}.beats_paper"] == str(reds[s][cell] >= paper)
    md = (out / "sweep.md").read_text()
    row = next(ln for ln in md.splitlines() if ln.startswith("| 5 (Emax) |"))
    vals = [reds[s]["table5.reversal.emax"] for s in range(3)]
    assert f"{np.mean(vals):.2f} +- {np.std(vals, ddof=1):.2f} |" in row
    assert f"{min(vals):.2f} (seed=2, reverse_region.seed=2)" in row and "no: seed=2" in row
    ok = next(ln for ln in md.splitlines() if ln.startswith("| 2 (Emax) | start |"))
    assert ok.rstrip().endswith("| yes |")
    assert "table5.reversal.emax at seed=2, reverse_region.seed=2" in md
    assert (out / "table_cells.png").stat().st_size > 0 and (out / "cost_vs_neurons.png").stat().st_size > 0
    again = run("summarize.py", str(sweep), f"hydra.run.dir={tmp_path / 'again'}")
    assert again.stderr.count("warning:") == 2  # the summary beside the sweep is not a job


def test_summarize_bad_input(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(run("summarize.py", str(empty), f"hydra.run.dir={tmp_path / 'a'}", check=False), "dir",
                          tmp_path / "a")
    assert_one_line_error(run("summarize.py", str(tmp_path / "nope"), f"hydra.run.dir={tmp_path / 'b'}",
                              check=False), "dir", tmp_path / "b")
    (empty / "0" / ".hydra").mkdir(parents=True)  # a job with no outputs at all: a warning, then the error
    (empty / "0" / ".hydra" / "hydra.yaml").write_text("hydra:\n  job:\n    name: train\n")
    proc = run("summarize.py", str(empty), f"hydra.run.dir={tmp_path / 'c'}", check=False)
    assert proc.returncode == 2 and not (tmp_path / "c").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("warning: 0:") and lines[1].startswith("error: dir:")


@needs_launchers
@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_a_failed_job_is_reported_and_the_others_run(tmp_path, launcher):
    """Under a launcher that runs each job in another process, a job refused for bad input is named with its
    overrides and its error after the sweep, the job after it still runs, and the sweep exits 2."""
    out = tmp_path / "sweep"
    proc = run("simulate.py", "-m", f"hydra/launcher={launcher}", "plant.true.J=0,6", "command.duration=0.3",
               f"hydra.sweep.dir={out}", check=False)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert all(ln.startswith("error: ") for ln in lines), proc.stderr  # joblib's workers print on this stderr too
    assert lines[-1].startswith("error: sweep: 1 job(s) failed: job 0 (plant.true.J=0 command.duration=0.3): "
                                "plant.true.J: must be > 0"), lines[-1]
    assert json.loads((out / "0" / "error.json").read_text())["error"].startswith("plant.true.J: must be > 0")
    assert not (out / "0" / "trajectory.npz").exists()
    traj = np.load(out / "1" / "trajectory.npz")  # the later job ran, with its own J
    assert float(traj["J"]) == 6.0 and traj["v"].size > 0 and (out / "1" / "summary.json").is_file()
    if launcher == "joblib":  # summarize.py names the failed job by its error and summarises nothing else of it
        summary = run("summarize.py", str(out), f"hydra.run.dir={tmp_path / 'sum'}", check=False).stderr
        assert "warning: 0: the job failed (plant.true.J: must be > 0" in summary


@pytest.mark.slow
def test_a_diverged_job_is_reported_with_its_exit_status(tmp_path):
    """A job that stops with a non-zero status of its own (a training whose cost overflowed: exit 3) is reported
    like a refused one, with the line it printed; the next job still trains; the sweep exits 3."""
    out = tmp_path / "sweep"
    proc = run("train.py", "-m", "optim.lr=1e100,1e-3", "region=start", "optim=sgd", "optim.grad_clip=0",
               "region.max_epochs=1", *TINY_TRAIN, f"hydra.sweep.dir={out}", check=False)
    assert proc.returncode == 3 and "Traceback" not in proc.stderr, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: sweep: 1 job(s) failed: job 0 (optim.lr=1e+100 ") and \
        ": training diverged at epoch 1" in last, last
    assert json.loads((out / "0" / "error.json").read_text())["code"] == 3 and not (out / "0" / "metrics.json").exists()
    assert json.loads((out / "1" / "metrics.json").read_text())["epochs"] == 1


def test_failed_jobs_reads_only_this_sweeps_markers(tmp_path):
    """A marker older than the sweep (a reused sweep directory) or outside a job directory is not reported."""
    import os
    import time

    from lugre_torch.cli.sweep import FailedJobs, failed_jobs, record_failed_job, sweep_failure_line

    for n in (0, 1, 2):
        (tmp_path / str(n) / ".hydra").mkdir(parents=True)
    record_failed_job(tmp_path / "0", 0, ["a=1"], "old: error", 2)
    os.utime(tmp_path / "0" / "error.json", (time.time() - 3600,) * 2)
    callback = FailedJobs()
    callback.on_multirun_start(config=None)
    record_failed_job(tmp_path / "2", 2, ["a=3", "b=x"], "a: must be > 0 (got 3)", 2)
    record_failed_job(tmp_path / "1", 1, ["a=2"], "training diverged", 3)
    (tmp_path / "error.json").write_text((tmp_path / "1" / "error.json").read_text())  # not a job directory
    jobs = failed_jobs(tmp_path, callback.start)
    assert [j["job"] for j in jobs] == [1, 2] and [j["code"] for j in jobs] == [3, 2]
    assert sweep_failure_line(jobs) == ("sweep: 2 job(s) failed: job 1 (a=2): training diverged; "
                                        "job 2 (a=3 b=x): a: must be > 0 (got 3)")


@pytest.mark.parametrize("args, field", [
    (["hydra/launcher=nope"], "hydra/launcher"),
    pytest.param(["hydra/launcher=joblib", "hydra.launcher.n_jobs=0"], "hydra.launcher.n_jobs", marks=needs_launchers),
    pytest.param(["hydra/launcher=joblib", "hydra.launcher.n_jobs=-1"], "hydra.launcher.n_jobs", marks=needs_launchers),
    (["threads=0"], "threads")])
def test_sweep_bad_input(tmp_path, args, field):
    out = tmp_path / "sweep"
    proc = run("train.py", "-m", *args, *TINY_TRAIN, "region.max_epochs=1", f"hydra.sweep.dir={out}", check=False)
    if field == "threads":  # refused by the job itself: its line names the job, then the sweep's summary line
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert lines[0].startswith("error: job 0 (") and ": threads: " in lines[0]
        assert lines[1].startswith("error: sweep: 1 job(s) failed")
    else:
        assert_one_line_error(proc, field)
    assert not list(out.rglob("metrics.json"))
    if field == "hydra/launcher" and HAVE_LAUNCHERS:
        assert "basic, joblib, submitit_local, submitit_slurm" in proc.stderr


@pytest.mark.skipif(HAVE_LAUNCHERS, reason="the sweep extra is installed")
def test_a_launcher_of_the_sweep_extra_without_it_is_one_line_naming_the_extra(tmp_path):
    out = tmp_path / "sweep"
    proc = run("train.py", "-m", "hydra/launcher=joblib", *TINY_TRAIN, "region.max_epochs=1",
               f"hydra.sweep.dir={out}", check=False)
    assert_one_line_error(proc, "hydra/launcher")
    assert 'pip install -e ".[sweep]"' in proc.stderr
    assert not list(out.rglob("metrics.json"))
