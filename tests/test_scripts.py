"""End-to-end tests of the Hydra entry points, run as a user would (subprocesses).

They check the files each script promises, replay a simulated run through an
independent open-loop simulation, determinism, resume, sweeps and the
one-line errors on bad input.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

import scriptrun
import torch

ROOT = Path(__file__).resolve().parents[1]
TINY_TRAIN = ["region.n_train=2", "region.n_heldout=1", "region.duration=0.3", "model.hidden=3",
              "model.v_max=0.06", "tensorboard=false", "patience=0"]


def run(script: str, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "HYDRA_FULL_ERROR": ""}
    env.pop("HYDRA_FULL_ERROR")
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, env=env,
                         timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def assert_one_line_error(proc, field: str, run_dir: Path | None = None) -> None:
    assert proc.returncode != 0
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert err[0].startswith(f"error: {field}"), err[0]
    assert "Traceback" not in proc.stderr + proc.stdout
    if run_dir is not None:
        assert not run_dir.exists(), list(run_dir.rglob("*"))


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A tiny trained start network (residual, the default) and reverse network (the paper's plain nets)."""
    base = tmp_path_factory.mktemp("ck")
    run("train.py", "region=start", "region.max_epochs=2", *TINY_TRAIN, f"hydra.run.dir={base / 'start'}")
    run("train.py", "region=reverse", "region.max_epochs=2", *TINY_TRAIN, "region.frequency_hz=[3,5]",
        "model.residual=false", f"hydra.run.dir={base / 'reverse'}")
    return base / "start" / "checkpoint.pt", base / "reverse" / "checkpoint.pt"


@pytest.mark.slow
def test_simulate_writes_and_replays(tmp_path):
    out = tmp_path / "sim"
    run("simulate.py", "command.duration=0.6", f"hydra.run.dir={out}")
    assert (out / "trajectory.png").stat().st_size > 1000
    d = np.load(out / "trajectory.npz")
    for key in ("t", "v_ref", "v", "v_meas", "x", "u", "friction", "z", "stribeck", "dt", "J", "B", "Fs", "Fc",
                "vs", "sigma0", "sigma1", "sigma2", "stribeck_exponent"):
        assert key in d, key
    assert d["t"].shape == d["v"].shape == (1200,)
    # replay: the recorded force through an independent open-loop run of the recorded plant
    from lugre_torch.physics.params import LuGre, Stage, StribeckSwitch
    from lugre_torch.physics.plant import simulate_open_loop

    stage = Stage(J=float(d["J"]), B=float(d["B"]), friction=LuGre(
        Fs=float(d["Fs"]), Fc=float(d["Fc"]), vs=float(d["vs"]), sigma0=float(d["sigma0"]),
        sigma1=float(d["sigma1"]), sigma2=float(d["sigma2"]), stribeck_exponent=float(d["stribeck_exponent"])))
    from lugre_torch.physics.integrate import IntegratorConfig

    ig = IntegratorConfig(str(d["integrator_method"]), float(d["tolerance"]), int(d["substeps"]))
    rep = simulate_open_loop(d["u"], stage, StribeckSwitch(), float(d["dt"]), ig)
    np.testing.assert_allclose(rep.v[0], d["v"], atol=1e-12)
    np.testing.assert_array_equal(rep.stribeck[0], d["stribeck"])
    # the default 'true' plant is the drifted one, and the summary says so
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant_simulated"] == "true" and float(d["Fc"]) != 13.02


@pytest.mark.slow
def test_simulate_realistic_replays_under_radau(tmp_path, ref):
    """plant=realistic: trajectory.npz records the ripple, and an independent Radau solve of the stage with
    every effect written out (conftest.effects_ode), fed the recorded force and Stribeck flags sample by
    sample, stays within 0.2 % of the peak velocity. The run: 40 sin(pi t) mm/s for 1.2 s, a
    start and a reversal, so the ripple, the asymmetry and the position-dependent levels all act. Measured: 0.11 %
    at the default tolerance 0.1, 1.04 % at tolerance 1 (which the check below runs: 10x the tolerance, a larger
    error, within 2 %), 1.8 % with 20 equal sub-steps. The first run starts at x = 17 mm on the guide
    (command.start_position), where the levels and the ripple differ from those at 0: the replays start there."""
    out = tmp_path / "sim"
    run("simulate.py", "plant=realistic", "command.duration=1.2", "plot=false", "phase.count=1",
        "command.start_position=0.017", f"hydra.run.dir={out}")
    default = tmp_path / "sim_loose"
    run("simulate.py", "plant=realistic", "command.duration=1.2", "plot=false", "phase.count=1",
        "command.start_position=0.017", "plant.integrator.tolerance=1", f"hydra.run.dir={default}")
    d = np.load(out / "trajectory.npz")
    assert json.loads((out / "summary.json").read_text())["plant"] == "realistic"
    from lugre_torch.physics.loop import PlantConfig

    stage = PlantConfig.preset("realistic").true
    np.testing.assert_allclose(d["ripple_amplitude"], stage.effects.ripple_amplitude)
    amps, phases = stage.effects.ripple_amplitude, stage.effects.ripple_phase
    rip = sum(a * np.sin(2 * np.pi * (k + 1) * d["x"] / stage.effects.pitch + ph)
              for k, (a, ph) in enumerate(zip(amps, phases)))
    np.testing.assert_allclose(d["ripple"], rip, atol=1e-12)
    assert np.abs(d["ripple"]).max() > 0.5 * sum(amps)  # the stage travelled over more than a pitch
    assert float(np.ravel(d["x"])[0]) == pytest.approx(0.017, abs=1e-15)
    radau = ref.radau_effects(stage, d["u"], d["stribeck"], float(d["dt"]), x0=0.017)
    err = np.abs(radau[:, 1] - d["v"]).max()
    assert np.abs(radau[:, 0] - d["x"]).max() < 1e-6  # on the guide where the stage is
    assert err < 2e-3 * np.abs(d["v"]).max(), err
    d0 = np.load(default / "trajectory.npz")
    radau0 = ref.radau_effects(stage, d0["u"], d0["stribeck"], float(d0["dt"]), x0=0.017)
    err0 = np.abs(radau0[:, 1] - d0["v"]).max()
    assert err < err0 < 2e-2 * np.abs(d0["v"]).max(), err0


@pytest.mark.slow
def test_train_outputs_determinism_and_resume(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    run("train.py", "region=start", "region.max_epochs=4", *TINY_TRAIN, f"hydra.run.dir={a}")
    for name in ("checkpoint.pt", "metrics.json", "cost.png", "friction_heldout.png"):
        assert (a / name).exists(), name
    m = json.loads((a / "metrics.json").read_text())
    assert "region start: E = " in (a / "train.log").read_text()  # the log holds what the run printed
    for key in ("cost", "heldout_cost", "epochs", "converged", "wall_time_s", "floor_cost"):
        assert key in m
    assert m["epochs"] == 4 and m["cost"] < m["initial_cost"]
    ck = torch.load(a / "checkpoint.pt", weights_only=False)
    assert ck["region"] == "start" and "state_dict" in ck and ck["config"]["region"]["name"] == "start"
    # same seed, same numbers
    run("train.py", "region=start", "region.max_epochs=4", *TINY_TRAIN, f"hydra.run.dir={b}")
    mb = json.loads((b / "metrics.json").read_text())
    assert (mb["cost"], mb["heldout_cost"]) == (m["cost"], m["heldout_cost"])
    # interrupted after 2 epochs, resumed to 4: the same history as the straight run
    run("train.py", "region=start", "region.max_epochs=2", *TINY_TRAIN, f"hydra.run.dir={c}")
    first_s = json.loads((c / "metrics.json").read_text())["wall_time_s"]
    run("train.py", "region=start", "region.max_epochs=4", "resume=true", *TINY_TRAIN, f"hydra.run.dir={c}")
    mc = json.loads((c / "metrics.json").read_text())
    assert mc["epochs"] == 4 and mc["wall_time_s"] > first_s  # wall time adds up over resumes
    np.testing.assert_allclose(mc["cost"], m["cost"], rtol=1e-9)
    # a resume that would change the cost (another region.nominal_sensor) is refused, the run left as it was
    # (every file, Hydra's .hydra/ and train.log included)
    before = {str(p.relative_to(c)): p.read_bytes() for p in sorted(c.rglob("*")) if p.is_file()}
    assert_one_line_error(run("train.py", "region=start", "region.max_epochs=6", "resume=true",
                              "region.nominal_sensor=alpha_beta", *TINY_TRAIN, f"hydra.run.dir={c}", check=False), "resume")
    assert {str(p.relative_to(c)): p.read_bytes() for p in sorted(c.rglob("*")) if p.is_file()} == before
    # any setting that defines the records or the model is refused too, naming the key and both values
    # (the other keys: test_resume_difference_names_the_first_changed_setting)
    proc = run("train.py", "region=start", "region.max_epochs=6", "resume=true", *TINY_TRAIN, "plant.true.J=7",
               f"hydra.run.dir={c}", check=False)
    assert_one_line_error(proc, "resume")
    assert "resume: plant.true.J is 7.0 here but 5.4237 in the checkpoint's run" in proc.stderr, proc.stderr
    assert {str(p.relative_to(c)): p.read_bytes() for p in sorted(c.rglob("*")) if p.is_file()} == before
    # resume into a run directory without a checkpoint fails in one line
    d = tmp_path / "d"
    assert_one_line_error(run("train.py", "resume=true", *TINY_TRAIN, f"hydra.run.dir={d}", check=False), "resume", d)


@pytest.mark.slow
def test_train_min_epochs_defers_the_threshold_stop(tmp_path):
    """A threshold met at once stops after 1 epoch (the paper's rule), or after min_epochs."""
    for min_epochs, want in ((0, 1), (3, 3)):
        out = tmp_path / f"m{min_epochs}"
        run("train.py", "region=start", "region.threshold=1e6", f"region.min_epochs={min_epochs}",
            "region.max_epochs=5", *TINY_TRAIN, f"hydra.run.dir={out}")
        m = json.loads((out / "metrics.json").read_text())
        assert (m["epochs"], m["converged"], m["stop_reason"]) == (want, True, "threshold")
        ck = torch.load(out / "checkpoint.pt", weights_only=False)
        assert len(ck["history"]["cost"]) == want and m["cost"] < m["initial_cost"]


@pytest.mark.slow
def test_train_with_the_sensor_model(tmp_path):
    """region.nominal_sensor=alpha_beta trains (reverse region, window after the first peak) and says so."""
    out = tmp_path / "ab"
    # a threshold below reach, so both epochs run (the identified init meets the paper's 0.02 at once)
    run("train.py", "region=reverse", "region.nominal_sensor=alpha_beta", "region.max_epochs=2", "region.frequency_hz=[3.0,5.0]",
        "region.threshold=1e-6", *TINY_TRAIN, f"hydra.run.dir={out}")
    m = json.loads((out / "metrics.json").read_text())
    assert m["nominal_sensor"] == "alpha_beta" and m["epochs"] == 2 and m["cost"] < m["initial_cost"]
    assert torch.load(out / "checkpoint.pt", weights_only=False)["nominal_sensor"] == "alpha_beta"


@pytest.mark.slow
def test_train_divergence_keeps_last_finite_checkpoint(tmp_path):
    out = tmp_path / "nan"
    proc = run("train.py", "region=start", "optim=sgd", "optim.lr=1e6", "optim.grad_clip=0", "region.max_epochs=30",
               *TINY_TRAIN, f"hydra.run.dir={out}", check=False)
    assert proc.returncode != 0
    assert "diverged" in proc.stdout + proc.stderr
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert all(np.isfinite(ck["history"]["cost"]))


@pytest.mark.slow
def test_train_sweep(tmp_path):
    tiny = [a for a in TINY_TRAIN if not a.startswith("model.hidden")]
    run("train.py", "-m", "region=start", "model.hidden=2,3", "region.max_epochs=1", *tiny,
        f"hydra.sweep.dir={tmp_path}")
    metrics = sorted(tmp_path.rglob("metrics.json"))
    assert len(metrics) == 2
    assert sorted(json.loads(p.read_text())["hidden"][0] for p in metrics) == [2, 3]
    # a job refused for bad input is reported with its overrides; the jobs after it still run; exit 2
    bad = tmp_path / "bad"
    proc = run("train.py", "-m", "region=start", "model.hidden=0,3", "region.max_epochs=1", *tiny,
               f"hydra.sweep.dir={bad}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors[0].startswith("error: job 0 (") and "model.hidden=0" in errors[0] and "model.hidden:" in errors[0]
    assert errors[-1].startswith("error: sweep: 1 job(s) failed")
    assert [json.loads(p.read_text())["hidden"][0] for p in bad.rglob("metrics.json")] == [3]


@pytest.mark.slow
def test_compensate_results(tmp_path, checkpoints):
    start, reverse = checkpoints
    out = tmp_path / "comp"
    # 12 phases, not the default's 96: every figure is still a mean over phases, at an eighth of the cost
    run("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", "phase.count=12",
        f"hydra.run.dir={out}")
    res = json.loads((out / "results.json").read_text())
    expected = {"table2_3": {"start", "reversal_1", "reversal_2"}, "table4": {"start"}, "table5": {"reversal"}}
    assert set(res["cases"]) == set(expected)
    for case, regions in expected.items():
        assert set(res["cases"][case]["regions"]) == regions
        for comp in res["cases"][case]["regions"].values():
            assert {"none", "mbnn", "oracle", "coulomb", "static", "nominal_observer", "mbnn_start", "mbnn_reverse",
                    "mbnn_time", "mbnn_state"} <= set(comp)
            assert all(v["emax"] >= v["erms"] > 0 for v in comp.values())
    for name in ("results.md", "fig11.png", "fig12.png", "fig13.png", "fig14.png"):
        assert (out / name).exists(), name
    assert "robustness" in res
    # the uncompensated Table 2 numbers, recomputed independently
    from lugre_torch.physics.commands import make_command, time_grid
    from lugre_torch.physics.loop import PlantConfig
    from lugre_torch.physics.loop import Controller, run_closed_loop
    from lugre_torch.physics.sensors import Sensors

    import dataclasses

    from lugre_torch.experiments.compensate import PhaseConfig
    from scipy import stats

    loop = PlantConfig().loop(Sensors(), Controller())
    t = time_grid(2.5, loop.dt)
    cmd = make_command("sin_pi", t)
    m = (t >= 0.8) & (t < 1.2)
    fractions = PhaseConfig(count=12).fractions()  # the run's phases: each a separate run at its own encoder offset
    assert res["phases"]["offsets_blu"] == pytest.approx(list(fractions), abs=0)
    emax, erms = [], []
    for f in fractions:
        shifted = dataclasses.replace(loop, sensors=dataclasses.replace(loop.sensors, position_offset=f * loop.sensors.blu))
        e = (cmd.v - run_closed_loop(shifted, cmd.v, cmd.a, cmd.x).v[0])[m] * 1e3
        emax.append(np.abs(e).max()), erms.append(np.sqrt(np.mean(e ** 2)))
    got = res["cases"]["table2_3"]["regions"]["reversal_1"]["none"]
    np.testing.assert_allclose(got["emax_phases"], emax, rtol=1e-12)
    assert got["emax"] == pytest.approx(np.mean(emax), rel=1e-12)
    assert got["erms"] == pytest.approx(np.mean(erms), rel=1e-12)
    k = len(fractions)
    assert got["erms_ci95"] == pytest.approx(stats.t.ppf(0.975, k - 1) * np.std(erms, ddof=1) / np.sqrt(k), rel=1e-9)


@pytest.mark.slow
def test_compensate_bad_checkpoints(tmp_path, checkpoints):
    start, reverse = checkpoints
    out = tmp_path / "bad"
    swapped = run("compensate.py", f"start_checkpoint={reverse}", f"reverse_checkpoint={start}",
                  f"hydra.run.dir={out}", check=False)
    assert_one_line_error(swapped, "start_checkpoint", out)
    not_ck = run("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={ROOT / 'README.md'}",
                 f"hydra.run.dir={out}", check=False)
    assert_one_line_error(not_ck, "reverse_checkpoint", out)
    missing = run("compensate.py", f"start_checkpoint={tmp_path / 'nope.pt'}", f"reverse_checkpoint={reverse}",
                  f"hydra.run.dir={out}", check=False)
    assert_one_line_error(missing, "start_checkpoint", out)
    # another architecture: the stored weights do not fit the stored model config
    ck = torch.load(reverse, weights_only=False)
    ck["model"]["hidden"] = 7
    other = tmp_path / "other.pt"
    torch.save(ck, other)
    arch = run("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={other}", f"hydra.run.dir={out}",
               check=False)
    assert_one_line_error(arch, "reverse_checkpoint", out)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(start.read_bytes()[:200])
    bad = run("compensate.py", f"start_checkpoint={corrupt}", f"reverse_checkpoint={reverse}", f"hydra.run.dir={out}",
              check=False)
    assert_one_line_error(bad, "start_checkpoint", out)
    # networks trained at 0.5 ms in a loop sampled at 1 ms; a checkpoint without its model config
    slow_loop = run("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", "plant.dt=0.001",
                    f"hydra.run.dir={out}", check=False)
    assert_one_line_error(slow_loop, "start_checkpoint", out)
    ck = torch.load(start, weights_only=False)
    del ck["model"]
    no_model = tmp_path / "no_model.pt"
    torch.save(ck, no_model)
    assert_one_line_error(run("compensate.py", f"start_checkpoint={no_model}", f"reverse_checkpoint={reverse}",
                              f"hydra.run.dir={out}", check=False), "start_checkpoint", out)
    assert_one_line_error(run("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}",
                              "robustness.mass_damping_error=1.5", f"hydra.run.dir={out}", check=False),
                          "robustness.mass_damping_error", out)


@pytest.mark.slow
def test_reproduce_tiny(tmp_path):
    out = tmp_path / "rep"
    tiny = [a.replace("region.", "start_region.") for a in TINY_TRAIN if a.startswith("region.")]
    tiny += [a.replace("region.", "reverse_region.") for a in TINY_TRAIN if a.startswith("region.")]
    tiny += [a for a in TINY_TRAIN if not a.startswith("region.")] + ["reverse_region.frequency_hz=[3,5]"]
    # a reduced realistic case: one lead (no screening), two encoder phases, a round on compensated records (the
    # new ones alone), the plant's variant (direction, ripple and position inputs) beside the velocity-only pair,
    # its start network screened on the plant's start conditions (start_conditions_for_plant.realistic)
    run("reproduce.py", "plant=realistic", "max_epochs=1", "robustness.enabled=false", "plots=false", *tiny,
        "selection.input_lead=[0.5]", "phase.count=2", "selection.phase_count=2", "training.rounds=1",
        "training.round_data=new", "selection.blend_t1=[0.3,0.4]", "selection.blend_ramp=[0.2]",
        "training.tracking_rounds=1", "training.tracking_steps=[0,1]", "training.tracking_window_s=0.2",
        f"hydra.run.dir={out}")
    for name in ("results.json", "results.md", "summary.json", "train_start/checkpoint.pt",
                 "train_reverse/metrics.json", "selected_start.pt", "selected_reverse.pt", "round_1/train_start/metrics.json",
                 "inputs_train_start/metrics.json", "inputs_round_1/train_reverse/metrics.json"):
        assert (out / name).exists(), name
    res = json.loads((out / "results.json").read_text())
    sel = res["selection"]
    t975 = scipy.stats.t.ppf(0.975, 1)  # 2 phases: 1 degree of freedom

    def rule_holds(rows, chosen, ref=0):
        """The chosen row is the reference unless the lowest row is better by more than its paired interval, and
        every row's recorded difference is the paired difference recomputed here."""
        for r in rows:
            d = np.subtract(r["score_phases"], rows[ref]["score_phases"])
            assert r["diff_vs_reference"] == pytest.approx(d.mean(), abs=1e-12)
            assert r["diff_ci95"] == pytest.approx(t975 * d.std(ddof=1) / np.sqrt(2), abs=1e-12)
            assert r["score"] == pytest.approx(np.mean(r["score_phases"]), abs=1e-12)
        low = min(rows, key=lambda r: r["score"])
        expect = low if low["diff_vs_reference"] + low["diff_ci95"] < 0 else rows[ref]
        assert chosen is expect or chosen == expect

    flags = sel["scores"]["identify_plant"]  # screened at the one lead: the configured flag, then the other
    assert [r["identify_plant"] for r in flags] == [True, False]
    rule_holds(flags, next(r for r in flags if r["identify_plant"] == sel["chosen"]["identify_plant"]))
    assert flags[0]["score"] == sel["scores"]["input_lead"][0]["score"]
    rounds = sel["scores"]["rounds"]  # 0, the eq 25 round, then the tracking round (learning.tracking)
    assert [r["round"] for r in rounds] == [0, 1, 2] and rounds[2]["objective"] == "tracking"
    tracking = json.loads((out / "round_2" / "train_start" / "metrics.json").read_text())
    assert tracking["objective"] == "tracking" and tracking["epochs"] == 1
    assert tracking["cost"] <= tracking["initial_cost"] == rounds[2]["tracking_cost"][0]

    def kept_by_the_rule(rows):
        """Each round in turn is kept when it beats the last kept one by more than its paired interval; the first
        that does not ends its kind's rounds (eq 25's, then the tracking ones from the round kept)."""
        kept, stopped = 0, set()
        for i in range(1, len(rows)):
            kind = rows[i].get("objective", "paper")
            assert kind not in stopped  # no round of a kind runs after one of its kind was not kept
            d = np.subtract(rows[i]["score_phases"], rows[kept]["score_phases"])
            if d.mean() + t975 * d.std(ddof=1) / np.sqrt(d.size) >= 0:
                stopped.add(kind)
            else:
                kept = i
        return kept

    inputs_rounds = sel["scores"]["inputs_rounds"]
    assert [r["round"] for r in inputs_rounds] == [0, 1, 2] and inputs_rounds[2]["objective"] == "tracking"
    pairs = sel["scores"]["inputs"]  # 'mbnn': the variant only when better than the velocity-only pair by its interval
    assert [p["inputs"] for p in pairs] == [[], ["direction", "ripple", "position"]]
    chosen_pair = next(p for p in pairs if p["inputs"] == sel["chosen"]["inputs"])
    rule_holds(pairs, chosen_pair)
    assert sel["chosen"]["rounds"] == chosen_pair["rounds"]
    assert [p["rounds"] for p in pairs] == [kept_by_the_rule(rounds), kept_by_the_rule(inputs_rounds)]
    conds = sel["scores"]["inputs_start_conditions"]  # the variant's start records: its own, then the plant's
    plants = sel["candidates"]["inputs_start_conditions"]
    assert [{k: r[k] for k in ("start_positions", "dwell_s")} for r in conds] == plants
    assert plants[0] == {"start_positions": [0.0], "dwell_s": [0.0]} and len(plants) == 3
    chosen_cond = next(r for r in conds if {k: r[k] for k in ("start_positions", "dwell_s")}
                       == sel["chosen"]["inputs_start_conditions"])
    rule_holds(conds, chosen_cond)
    # each candidate's start records began where it says: the screened run's metrics name its records
    for i, r in enumerate(conds):
        d = out / ("inputs_train_start" if r is chosen_cond else f"inputs_start_conditions_{i}")
        assert (d / "metrics.json").exists(), d
    for case in res["cases"].values():  # every figure: the mean of its phases, the t-interval's half-width
        for comp in case["regions"].values():
            for cell in comp.values():
                for k in ("emax", "erms"):
                    vals = np.asarray(cell[f"{k}_phases"])
                    assert len(vals) == 2 and cell[k] == pytest.approx(vals.mean(), abs=1e-12)
                    assert cell[f"{k}_ci95"] == pytest.approx(t975 * vals.std(ddof=1) / np.sqrt(2), abs=1e-12)
    from lugre_torch.experiments.selection import SelectionConfig

    assert set(res["validation"]["cases"]) == set(SelectionConfig().cases)
    assert not set(res["validation"]["cases"]) & set(res["cases"])  # the validation set is not the test
    for case in res["cases"].values():
        assert case["plant"] == "realistic"
        for comp in case["regions"].values():
            assert {"identified_lugre", "true_friction", "mbnn", "mbnn_inputs"} <= set(comp)
    assert "phase_sensitivity" not in res and res["phases"]["count"] == 2
    md = (out / "results.md").read_text()
    assert "Settings chosen on the validation set" in md and "Validation set" in md and "encoder phases" in md
    assert " ± " in md
    # Tables 2-5 come from the chosen networks and blend only: recomputed here from selected_*.pt
    from dataclasses import replace

    from lugre_torch.experiments.baselines import BlendConfig
    from lugre_torch.experiments.compensate import CompensateConfig, evaluate, networks_from_checkpoints
    from lugre_torch.physics.loop import PlantConfig

    ch = sel["chosen"]
    blend = replace(BlendConfig(), default=ch["blend_default"], t1=ch["blend_t1"], t2=ch["blend_t2"])
    realistic = PlantConfig.preset("realistic")
    nets = networks_from_checkpoints(str(out / "selected_start.pt"), str(out / "selected_reverse.pt"), realistic)
    again, _ = evaluate(CompensateConfig(plant=realistic, blend=blend,
                                         robustness=replace(CompensateConfig().robustness, enabled=False),
                                         phase=replace(CompensateConfig().phase, count=2)), nets, progress=False)
    for key, case in again["cases"].items():
        for region, comps in case["regions"].items():
            assert comps == {k: v for k, v in res["cases"][key]["regions"][region].items() if k != "mbnn_inputs"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["training"]["start"]["epochs"] == ch["start_epochs"] and summary["selection"]["chosen"] == ch


@pytest.mark.slow
def test_a_finished_run_is_not_overwritten_without_overwrite_true(tmp_path):
    out = tmp_path / "run"
    args = ("command.duration=0.2", "plot=false", f"hydra.run.dir={out}")
    run("simulate.py", *args)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.suffix != ".log"}
    proc = run("simulate.py", *args, check=False)
    assert_one_line_error(proc, "hydra.run.dir")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.suffix != ".log"} == before
    run("simulate.py", *args, "overwrite=true")
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]  # no temporary file left


def test_atomic_writes_leave_the_old_file_or_none(tmp_path):
    """files.atomic: a block that fails leaves the previous file as it was and no temporary file."""
    from lugre_torch.files import atomic, write_text

    target = tmp_path / "metrics.json"
    write_text(target, "old")
    with pytest.raises(RuntimeError):
        with atomic(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]
    write_text(target, "new")
    assert target.read_text() == "new"


@pytest.mark.parametrize("changed, key", [
    ({"region": {"n_train": 3}}, "region.n_train"), ({"region": {"seed": 1}}, "region.seed"),
    ({"optim": {"name": "adam"}}, "optim.name"), ({"seed": 2}, "seed"), ({"model": {"hidden": 5}}, "model.hidden"),
    ({"sensors": {"blu": 2e-8}}, "sensors.blu"), ({"data": {"name": "emps"}}, "data.name"),
    ({"region": {"max_epochs": 9, "threshold": 0.5}}, None), ({"device": "auto", "patience": 3}, None),
])
def test_resume_difference_names_the_first_changed_setting(changed, key):
    """learning.fit.resume_difference: what defines the records and the model, not the stop rules or the device."""
    import copy
    from dataclasses import asdict

    from lugre_torch.learning.fit import TrainConfig, resume_difference

    old = asdict(TrainConfig())
    new = copy.deepcopy(old)
    for section, value in changed.items():
        if isinstance(value, dict):
            new[section].update(value)
        else:
            new[section] = value
    found = resume_difference(json.loads(json.dumps(old)), new)  # a checkpoint's config went through JSON-like types
    assert (found[0] if found else None) == key
