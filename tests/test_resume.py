"""resume=true of a run saved before keys were added to the schema (learning.fit.resume_difference): a key the saved
config lacks is the same setting while it holds its schema default now, and a difference once it does not."""
from __future__ import annotations

import copy
import json
from dataclasses import asdict

import pytest
import torch

from lugre_torch.errors import ConfigError
from lugre_torch.learning.checkpoint import save_checkpoint
from lugre_torch.learning.data import DataConfig
from lugre_torch.learning.fit import TrainConfig, Unset, fit, resume_difference
from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
from lugre_torch.learning.optim import LevenbergMarquardt
from lugre_torch.learning.records import RegionConfig

NEW_KEYS = (("data", "disturbance_in_drive"), ("data", "max_memory_gb"), ("plant", "max_memory_gb"))


def saved(cfg: TrainConfig, drop=NEW_KEYS) -> dict:
    """cfg's resolved config as a checkpoint of an older build holds it: through JSON, without the ``drop`` keys."""
    old = json.loads(json.dumps(asdict(cfg)))
    for section, key in drop:
        del old[section][key]
    return old


def test_missing_keys_at_their_default_are_the_same_setting():
    cfg = TrainConfig()
    assert resume_difference(saved(cfg), asdict(cfg)) is None
    # a whole section the old build lacked, every key of it at its default
    old = json.loads(json.dumps(asdict(cfg)))
    del old["data"]
    assert resume_difference(old, asdict(cfg)) is None
    # a recorded log's run (data=emps: kind file, its own columns), saved before the new data keys
    emps = TrainConfig(data=DataConfig(kind="file", name="emps", position="qm", drive="vir", drive_gain="gtau"),
                       region=RegionConfig.preset("all"))
    assert resume_difference(saved(emps), asdict(emps)) is None


@pytest.mark.parametrize("section, key, value", [("data", "disturbance_in_drive", True),
                                                 ("data", "max_memory_gb", 4.0), ("plant", "max_memory_gb", 2.0)])
def test_missing_keys_off_their_default_are_a_difference(section, key, value):
    cfg = TrainConfig()
    new = copy.deepcopy(asdict(cfg))
    new[section][key] = value
    found = resume_difference(saved(cfg), new)
    assert found is not None and found[0] == f"{section}.{key}" and found[2] == value
    assert isinstance(found[1], Unset) and "its default is" in repr(found[1])
    # the same value in a saved config that has the key is a plain difference too (the control)
    found = resume_difference(json.loads(json.dumps(asdict(cfg))), new)
    assert found == (f"{section}.{key}", getattr(getattr(cfg, section), key), value)


def test_missing_stop_rules_stay_free():
    """region.threshold and the epoch budgets may change on resume, saved or not."""
    cfg = TrainConfig()
    old = json.loads(json.dumps(asdict(cfg)))
    del old["region"]["threshold"], old["region"]["max_epochs"]
    new = copy.deepcopy(asdict(cfg))
    new["region"]["threshold"], new["region"]["max_epochs"] = 0.5, 999
    assert resume_difference(old, new) is None


class Reached(Exception):
    """fit got past the resume check to the records."""


class Probe:
    def to(self, device):
        raise Reached


def _checkpoint(tmp_path, cfg: TrainConfig, config: dict) -> None:
    torch.manual_seed(0)
    net = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
    history = {"cost": [1.0, 0.5], "heldout_cost": [1.0, 0.6], "lr": [0.01, 0.01], "grad_norm": [1.0, 1.0]}
    save_checkpoint(tmp_path / "checkpoint.pt", net, LevenbergMarquardt(net.parameters(), 1e-2), config, cfg,
                    cfg.plant.nominal, 2, history)


def test_fit_resumes_a_run_saved_before_the_new_keys(tmp_path):
    """fit(resume=True) on such a checkpoint goes on to the records; with a new key off its default it is refused in
    one ConfigError naming the key, before any work."""
    cfg = TrainConfig(model=MBNNConfig(hidden=2), region=RegionConfig.preset("start"), resume=True)
    _checkpoint(tmp_path, cfg, saved(cfg))
    with pytest.raises(Reached):
        fit(cfg, tmp_path, progress=False, records=(Probe(), Probe()))
    other = TrainConfig(model=MBNNConfig(hidden=2), region=RegionConfig.preset("start"), resume=True,
                        data=DataConfig(max_memory_gb=3.0))
    with pytest.raises(ConfigError, match=r"^resume: data\.max_memory_gb is 3\.0 here but unset \(saved before the key "
                                          r"existed; its default is None\) in the checkpoint's run"):
        fit(other, tmp_path, progress=False, records=(Probe(), Probe()))
