"""Bad input from the command line, as a user types it: one line `error: <field>: ...`, exit 2, no traceback,
no run directory (the scripts' other behaviour: test_scripts.py)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

import scriptrun

from test_scripts import ROOT, assert_one_line_error, run


@pytest.mark.parametrize("override, field", [
    ("plant.true.J=0", "plant.true.J"), ("plant.nominal.B=-1", "plant.nominal.B"),
    ("plant.true.friction.sigma0=0", "plant.true.friction.sigma0"), ("plant.true.friction.Fc=-2", "plant.true.friction.Fc"),
    ("plant.dt=0", "plant.dt"), ("plant.integrator.substeps=0", "plant.integrator.substeps"), ("plant.true.friction.Fs=1", "plant.true.friction.Fs"),
    ("plant.true.J=nan", "plant.true.J"), ("plant.nominal.friction.vs=inf", "plant.nominal.friction.vs"),
    ("command.name=bogus", "command.name"), ("plant=bogus", "plant"), ("command.start_position=5", "command.start_position"),
    # a sampled loop that is unstable on the nominal plant, whether by its gains or by its sample time
    ("controller.bandwidth_hz=1e3", "controller.bandwidth_hz"), ("plant.dt=0.1 plant.integrator.substeps=1", "controller.bandwidth_hz"),
    ("plant.dt=1", "plant.dt"), ("command.name=sine command.frequency_hz=5000", "command.frequency_hz"),
    ("foo=1", "foo: not a setting of simulate.py"), ("model.hidden=3", "model.hidden: not a setting of simulate.py"),
    ("+foo=1", "foo: not a setting of simulate.py"),  # '+' adds a key Hydra would pass on and the run ignore
    ("blend.estimate_limit_fs=-1", "blend.estimate_limit_fs"),  # checked whatever the compensator
    ("region=start", "region: not a setting of simulate.py"), ("plant.true.J=abc", "plant.true.J"),
    ("sensors.seed=-1", "sensors.seed"), ("sensors.quantization=-1", "sensors.quantization"), ("plot=2", "plot"),
    # too large to allocate: refused before anything is (a 2.5 s command at 1 ns is 2.5e9 samples, 260 GiB)
    ("plant.dt=1e-9", "plant.dt"), ("command.duration=9000 plant.max_memory_gb=1", "command.duration"),
    # the blend's times and velocities, and its name, whatever the compensator
    ("blend.t1=-1", "blend.t1"), ("blend.exit_velocity=-0.01", "blend.exit_velocity"),
    ("blend.standstill_velocity=-1", "blend.standstill_velocity"), ("blend.rearm_time=-1", "blend.rearm_time"),
    ("blend.blend_time=0", "blend.blend_time"), ("blend.t2=inf", "blend.t2"), ("blend.default=foo", "blend.default"),
    ("blend=state", "blend: no longer the blend's name; use blend.default=state"),
    ("blending.t1=0.3", "blending.t1: no longer a setting; use blend.t1"),
    ("command.duration=1e-5", "command.duration: must be >= one sample, plant.dt = 0.0005 s"),  # not one sample
])
def test_simulate_bad_input(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("simulate.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


@pytest.mark.parametrize("override, field", [
    ("region=sideways", "region"), ("region.threshold=0", "region.threshold"), ("model.hidden=0", "model.hidden"),
    ("optim.lr=0", "optim.lr"), ("optim.lr=-1", "optim.lr"),
    ("model.init=xavier", "model.init"), ("model.abs_input=maybe", "model.abs_input"),
    ("model.init=random", "model.residual"),  # a residual net needs analytic functions to correct
    ("region.min_epochs=-1", "region.min_epochs"), ("region.min_epochs=300", "region.min_epochs"),
    ("region.nominal_sensor=kalman", "region.nominal_sensor"),
    ("model.input_lead=9", "model.input_lead"), ("region.window=foo", "region.window"),
    ("region.nominal_sensor=alpha_beta sensors=ideal", "region.nominal_sensor"),  # no filter to model
    ("controller.bandwidth_hz=1e3", "controller.bandwidth_hz"), ("region.seed=-1", "region.seed"), ("seed=-1", "seed"),
    ("region.amplitude_mm_s=[]", "region.amplitude_mm_s"), ("model.foo=1", "model.foo: not a setting of train.py"),
    ("region=reverse region.frequency_hz=[1,2000]", "region.frequency_hz"), ("region=reverse region.rate=[1,2]", "region.rate"),
    ("optim=adam optim.lm_lambda=1", "optim.lm_lambda"), ("tensorboard=2", "tensorboard"),
    ("region.duration=1e6", "region.duration"), ("plant.dt=1e-9", "plant.dt"),
    ("model.inputs=[direction,foo]", "model.inputs: unknown input 'foo' (allowed: direction, ripple, position)"),
    # a recorded log's controller and drive gains: a number must be finite (checked before the log is read)
    ("region=reverse region.frequency_hz=3", "region.frequency_hz: must be a list, written [a, b, ...] (got 3)"),
    ("data=emps data.controller.kv=inf", "data.controller.kv"), ("data=emps data.controller.kp=nan", "data.controller.kp"),
    ("data=emps data.drive_gain=-inf", "data.drive_gain"),
    ("region.dwell_s=[-1]", "region.dwell_s"), ("region.start_positions=[]", "region.start_positions"),
    ("region.start_positions=[nan]", "region.start_positions"),
    ("data=emps region=all region.dwell_s=[0.5]", "region.dwell_s: must be [0.0] with a recorded log"),
])
def test_train_bad_input(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("train.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


@pytest.mark.parametrize("override, field", [
    ("start_region.max_epochs=0", "start_region.max_epochs"), ("reverse_region.threshold=-1", "reverse_region.threshold"),
    ("reverse_region.nominal_sensor=alpha_beta sensors=ideal", "reverse_region.nominal_sensor"),
    # the training's own checks (memory, sampling), under the reproduce key
    ("start_region.duration=1e6", "start_region.duration"),
    ("reverse_region.frequency_hz=[1,2000]", "reverse_region.frequency_hz"),
    ("training.rounds=-1", "training.rounds: must be >= 0"),  # the selection's other fields: test_selection.py
    ("training.tracking_window_s=nan", "training.tracking_window_s"),
    ("selection.input_lead=0.5", "selection.input_lead: must be a list, written [a, b, ...] (got 0.5)"),  # a scalar
    ("blend.t1=-1", "blend.t1"), ("blend.exit_velocity=-0.01", "blend.exit_velocity"),
    ("blend.standstill_velocity=-1", "blend.standstill_velocity"), ("blend.rearm_time=-1", "blend.rearm_time"),
    ("blend.blend_time=0", "blend.blend_time"), ("blend.default=foo", "blend.default"),
    ("start_region.dwell_s=[70]", "start_region.dwell_s"),
    ("start_conditions=[{start_positions:[],dwell_s:[0.0]}]", "start_conditions.0.start_positions"),
    ("start_conditions=[{start_position:[0.0]}]", "start_conditions"),
    ("plant=realistic start_conditions_for_plant.realistic=[{start_positions:[0.0],dwell_s:[-2.0]}]",
     "start_conditions_for_plant.realistic.0.dwell_s"),
    ("model.stribeck_exponent=-1", "model.stribeck_exponent"), ("model.identify_ripple=3", "model.identify_ripple"),
])
def test_reproduce_bad_input_names_its_own_key(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("reproduce.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


def test_bad_input_leaves_no_empty_output_parents(tmp_path):
    """A run refused for bad input in the default run directory leaves no outputs/<script>/ behind."""
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "simulate.py"), "plant.dt=1"], cwd=tmp_path,
                         timeout=300)
    assert proc.returncode == 2 and proc.stderr.startswith("error: plant.dt:"), proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("override, field", [
    ("plant.true.effects.ripple_amplitude=[-1.0]", "plant.true.effects.ripple_amplitude"),
    ("plant=realistic plant.true.effects.ripple_amplitude=[nan,0.5]", "plant.true.effects.ripple_amplitude"),
    ("plant=realistic plant.true.effects.pitch=0", "plant.true.effects.pitch"),
    # the negative direction's static level 0.5 x 27.9 N below its Coulomb level 0.88 x 16.3 N
    ("plant=realistic plant.true.effects.negative_static=0.5", "plant.true.effects.negative_static"),
    ("plant.integrator.tolerance=-1", "plant.integrator.tolerance"),
    ("plant.integrator.method=euler", "plant.integrator.method"), ("plant.integrator.max_steps=0", "plant.integrator.max_steps"),
    # the settings that moved into plant.integrator: a line naming the new key
    ("plant.tolerance=1e-5", "plant.tolerance: no longer a setting; use plant.integrator.tolerance"),
    ("plant.substeps=4", "plant.substeps: no longer a setting; use plant.integrator.substeps"),
])
def test_realistic_plant_bad_input(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("simulate.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


@pytest.mark.parametrize("script, args, field", [
    ("simulate.py", ["hydra.run.dir=/proc/forbidden/run"], "hydra.run.dir"),  # /proc refuses a new directory, root too
    ("train.py", ["-m", "seed=0,1", "hydra.sweep.dir={blocker}/sweep"], "hydra.sweep.dir"),  # a file in the way
])  # (export.py's run directory under a file: test_export.py)
def test_unwritable_output_directory_is_one_line(tmp_path, script, args, field):
    """Before Hydra makes the run (or sweep) directory: one line naming it, exit 2, nothing written."""
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    args = [a.format(blocker=blocker) for a in args]
    proc = run(script, *args, check=False)
    assert_one_line_error(proc, field)
    assert proc.returncode == 2 and "not writable" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"] and blocker.read_text() == "x"


@pytest.mark.parametrize("script, override, field", [
    ("benchmark.py", "command.name=sine command.frequency_hz=5000", "command.frequency_hz"),  # not a diverged loop
    ("benchmark.py", "seed=-1", "seed"),  # before the timings, not after the first of them
    ("benchmark.py", "command.duration=1e-5", "command.duration"),
    ("evaluate.py", "checkpoint=a.pt data.controller.kv=inf", "data.controller.kv"),
    ("export.py", "start_checkpoint=a.pt reverse_checkpoint=b.pt plant.max_memory_gb=-1", "plant.max_memory_gb"),
    ("export.py", "start_checkpoint=a.pt reverse_checkpoint=b.pt blend.rearm_time=-1", "blend.rearm_time"),
    ("export.py", "start_checkpoint=a.pt reverse_checkpoint=b.pt blend.default=foo", "blend.default"),
])
def test_other_scripts_bad_input(tmp_path, script, override, field):
    if script == "export.py" and importlib.util.find_spec("onnx") is None:
        pytest.skip("the export needs onnx")
    out = tmp_path / "bad"
    assert_one_line_error(run(script, *override.split(), f"hydra.run.dir={out}", check=False), field, out)


def tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def fake_finished_run(d: Path) -> None:
    (d / ".hydra").mkdir(parents=True)
    for name in ("config.yaml", "hydra.yaml", "overrides.yaml"):
        (d / ".hydra" / name).write_text(f"# the finished run's {name}\n")
    (d / "metrics.json").write_text("{}")
    (d / "train.log").write_text("its log\n")


def test_a_finished_run_is_left_as_it_was(tmp_path):
    """A new run, or a sweep's job, into a directory that holds a finished run: refused before Hydra rewrites
    the run's .hydra/; a refused run in a directory the user made keeps the directory."""
    done = tmp_path / "done"
    fake_finished_run(done)
    before = tree(done)
    proc = run("simulate.py", f"hydra.run.dir={done}", check=False)
    assert_one_line_error(proc, "hydra.run.dir")
    assert "already holds a run's outputs (metrics.json)" in proc.stderr and tree(done) == before
    sweep = tmp_path / "sweep"
    fake_finished_run(sweep / "1")
    proc = run("simulate.py", "-m", "plant.true.J=5,6", f"hydra.sweep.dir={sweep}", check=False)
    assert_one_line_error(proc, f"hydra.sweep.dir: '{sweep / '1'}' already holds")
    assert sorted(p.name for p in sweep.iterdir()) == ["1"] and tree(sweep / "1") == tree(done)
    mine = tmp_path / "mine"
    mine.mkdir()
    assert_one_line_error(run("simulate.py", "plant.true.J=0", f"hydra.run.dir={mine}", check=False), "plant.true.J")
    assert mine.is_dir() and list(mine.iterdir()) == []


def test_reproduce_without_selection_runs(tmp_path):
    """selection.enabled=false with no mbnn_inputs variant: a small run exits 0 (it ended in UnboundLocalError)."""
    from test_scripts import TINY_TRAIN
    out = tmp_path / "rep"
    tiny = [a.replace("region.", f"{r}_region.") for r in ("start", "reverse") for a in TINY_TRAIN
            if a.startswith("region.")]
    tiny += [a for a in TINY_TRAIN if not a.startswith("region.")] + ["reverse_region.frequency_hz=[3,5]"]
    proc = run("reproduce.py", "max_epochs=1", "selection.enabled=false", "plots=false", "robustness.enabled=false",
               "phase.count=2", *tiny, f"hydra.run.dir={out}", check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (out / "summary.json").exists() and (out / "results.json").exists()


@pytest.mark.parametrize("key", ["controller.kp", "controller.kv", "drive_gain"])
@pytest.mark.parametrize("value", ["inf", "nan"])
def test_data_config_refuses_non_finite_gains(key, value):
    """The schema's own validation of a log's gains (what train.py and evaluate.py run before reading the log):
    configs/data/emps.yaml's names, or finite numbers, are accepted; inf and NaN are refused with the key named."""
    from omegaconf import OmegaConf

    from lugre_torch.errors import ConfigError
    from lugre_torch.cli.config import to_schema
    from lugre_torch.learning.fit import TrainConfig

    data = OmegaConf.to_container(OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml"))
    to_schema(OmegaConf.create({"data": data}), TrainConfig)
    sub = data["controller"] if key.startswith("controller.") else data
    sub[key.split(".")[-1]] = "35.15"
    to_schema(OmegaConf.create({"data": data}), TrainConfig)
    sub[key.split(".")[-1]] = value
    with pytest.raises(ConfigError) as err:
        to_schema(OmegaConf.create({"data": data}), TrainConfig)
    assert str(err.value).startswith(f"data.{key}: "), str(err.value)
