"""Bad input from the command line, as a user types it: one line `error: <field>: ...`, exit 2, no traceback,
no run directory (the scripts' other behaviour: test_scripts.py)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from test_scripts import ROOT, assert_one_line_error, run


@pytest.mark.parametrize("override, field", [
    ("plant.true.J=0", "plant.true.J"), ("plant.nominal.B=-1", "plant.nominal.B"),
    ("plant.true.friction.sigma0=0", "plant.true.friction.sigma0"), ("plant.true.friction.Fc=-2", "plant.true.friction.Fc"),
    ("plant.dt=0", "plant.dt"), ("plant.substeps=0", "plant.substeps"), ("plant.true.friction.Fs=1", "plant.true.friction.Fs"),
    ("plant.true.J=nan", "plant.true.J"), ("plant.nominal.friction.vs=inf", "plant.nominal.friction.vs"),
    ("command.name=bogus", "command.name"), ("plant=bogus", "plant"),
    # a sampled loop that is unstable on the nominal plant, whether by its gains or by its sample time
    ("controller.bandwidth_hz=1e3", "controller.bandwidth_hz"), ("plant.dt=0.1 plant.substeps=1", "controller.bandwidth_hz"),
    ("plant.dt=1", "plant.dt"), ("command.name=sine command.frequency_hz=5000", "command.frequency_hz"),
    ("foo=1", "foo: not a setting of simulate.py"), ("model.hidden=3", "model.hidden: not a setting of simulate.py"),
    ("region=start", "region: not a setting of simulate.py"), ("plant.true.J=abc", "plant.true.J"),
    ("sensors.seed=-1", "sensors.seed"), ("sensors.quantization=-1", "sensors.quantization"), ("plot=2", "plot"),
    # too large to allocate: refused before anything is (a 2.5 s command at 1 ns is 2.5e9 samples, 260 GiB)
    ("plant.dt=1e-9", "plant.dt"), ("command.duration=9000 plant.max_memory_gb=1", "command.duration"),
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
])
def test_train_bad_input(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("train.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


@pytest.mark.parametrize("override, field", [
    ("start_region.max_epochs=0", "start_region.max_epochs"), ("reverse_region.threshold=-1", "reverse_region.threshold"),
    ("reverse_region.nominal_sensor=alpha_beta sensors=ideal", "reverse_region.nominal_sensor"),
    ("training.rounds=-1", "training.rounds: must be >= 0"),  # the selection's other fields: test_selection.py
])
def test_reproduce_bad_input_names_its_own_key(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("reproduce.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)


def test_bad_input_leaves_no_empty_output_parents(tmp_path):
    """A run refused for bad input in the default run directory leaves no outputs/<script>/ behind."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "simulate.py"), "plant.dt=1"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stderr.startswith("error: plant.dt:"), proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("override, field", [
    ("plant.true.effects.ripple_amplitude=[-1.0]", "plant.true.effects.ripple_amplitude"),
    ("plant=realistic plant.true.effects.ripple_amplitude=[nan,0.5]", "plant.true.effects.ripple_amplitude"),
    ("plant=realistic plant.true.effects.pitch=0", "plant.true.effects.pitch"),
    # the negative direction's static level 0.5 x 27.9 N below its Coulomb level 0.88 x 16.3 N
    ("plant=realistic plant.true.effects.negative_static=0.5", "plant.true.effects.negative_static"),
    ("plant.tolerance=-1", "plant.tolerance"),
])
def test_realistic_plant_bad_input(tmp_path, override, field):
    out = tmp_path / "bad"
    assert_one_line_error(run("simulate.py", *override.split(), f"hydra.run.dir={out}", check=False), field, out)
