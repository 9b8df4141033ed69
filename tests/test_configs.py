"""One source of truth for defaults: every script's composed Hydra config equals its schema's defaults.

The values live in the dataclasses (registered in Hydra's ConfigStore by ``cli.store``); the
YAML files only pick group options. So ``ReproduceConfig()`` in Python and ``scripts/reproduce.py``
run the same experiment, and ``RegionConfig(name="reverse")`` is ``region=reverse``.
Also: each named variant in ``configs/experiment/`` composes and trains for one epoch.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

import scriptrun
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lugre_torch.cli import store
from lugre_torch.learning.optim import OptimConfig
from lugre_torch.learning.records import RegionConfig
from lugre_torch.physics.params import drifted_table1
from lugre_torch.physics.sensors import Sensors

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
EXPERIMENTS = sorted(p.stem for p in (CONFIGS / "experiment").glob("*.yaml"))


def composed(script: str, overrides: list[str] = ()):
    """The script's config as Hydra composes it, as its schema's object (not validated)."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name=script, overrides=list(overrides))
    merged = OmegaConf.merge(OmegaConf.structured(store.SCHEMAS[script]), cfg)
    return OmegaConf.to_object(merged)


@pytest.mark.parametrize("script", sorted(store.SCHEMAS))
def test_every_script_config_is_its_schema_defaults(script):
    cfg, schema = composed(script), store.SCHEMAS[script]()
    if script == "evaluate":  # its data= is a log's file description (configs/data/emps.yaml), not a default
        assert cfg.data.name == "emps" and cfg.data.kind == "file"
        cfg = dataclasses.replace(cfg, data=schema.data)
    assert cfg == schema


@pytest.mark.parametrize("group, option, expected", [
    ("region", "reverse", RegionConfig(name="reverse")),
    ("region", "start", RegionConfig(name="start")),
    ("optim", "adam", OptimConfig(name="adam")),
    ("optim", "sgd", OptimConfig(name="sgd")),
    ("sensors", "ideal", Sensors(quantization=False, estimator="true")),
])
def test_group_options_are_the_schemas_presets(group, option, expected):
    assert getattr(composed("train", [f"{group}={option}"]), group) == expected


def test_the_reverse_region_is_its_own_experiment():
    """RegionConfig(name="reverse") has the reversal's window, threshold, duration and sensor model."""
    reverse, start = RegionConfig(name="reverse"), RegionConfig()
    assert (reverse.window, reverse.threshold, reverse.duration, reverse.nominal_sensor) == \
        ("after_measured_peak", 0.02, 1.5, "alpha_beta")
    assert (start.window, start.threshold, start.duration, start.nominal_sensor) == ("all", 0.01, 1.0, "none")
    assert reverse.rate is None and start.frequency_hz is None  # no key a region does not use


def test_no_dead_keys_in_the_optimizers():
    for name, used in (("lm", {"lm_lambda"}), ("adam", {"lr", "grad_clip"}), ("sgd", {"lr", "grad_clip"})):
        cfg = OptimConfig(name=name).validate()
        unused = {f.name for f in dataclasses.fields(cfg)} - used - {"name"}
        assert all(getattr(cfg, key) is None for key in unused), name


def test_the_default_true_plant_is_the_same_number_in_python_and_in_the_scripts():
    assert composed("train").plant.true == drifted_table1()


def test_reproduce_defaults_equal_the_python_schema():
    from lugre_torch.experiments.reproduce import ReproduceConfig

    cfg = composed("reproduce")
    assert cfg == ReproduceConfig()
    assert cfg.reverse_region == dataclasses.replace(RegionConfig(name="reverse"), max_epochs=60)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_named_variants_compose_and_change_only_the_model(experiment):
    base, variant = composed("train"), composed("train", [f"experiment={experiment}"])
    assert variant.model != base.model
    assert dataclasses.replace(variant, model=base.model) == base


@pytest.mark.slow
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_named_variants_train_for_one_epoch(experiment, tmp_path):
    out = tmp_path / experiment
    proc = scriptrun.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), f"experiment={experiment}", "region.n_train=2",
         "region.n_heldout=1", "region.duration=0.3", "region.max_epochs=1", "model.hidden=3", "tensorboard=false",
         f"hydra.run.dir={out}"], cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs"] == 1 and metrics["cost"] > 0
    assert (out / "checkpoint.pt").is_file()
