"""experiment=paper_literal learns: a reduced run of the paper's MBNN as written (nets of v alone that replace
the coefficient functions, Table 1's analytic init, no input lead, Table 1's J and B) goes from its initial cost
above a threshold to below it by training, in a few epochs.

The model and optimizer settings are read from configs/experiment/paper_literal.yaml, so the test follows the
experiment. What it would catch: a Table 1 init that no longer starts far above the threshold (the drifted stage's
friction is 25-30 % off Table 1's: hundreds of (mm/s)^2), or an optimizer, cost or Jacobian that no longer
brings it down (the cost then stays at hundreds).
"""
from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from lugre_torch.learning.fit import TrainConfig, fit
from lugre_torch.learning.mbnn import MBNNConfig
from lugre_torch.learning.optim import OptimConfig
from lugre_torch.learning.records import RegionConfig

EXPERIMENT = Path(__file__).resolve().parents[1] / "configs" / "experiment" / "paper_literal.yaml"
THRESHOLD = 1.0  # (mm/s)^2: the reduced run's threshold, ~100x below the Table 1 init's cost, above its floor


def paper_literal(region: RegionConfig) -> TrainConfig:
    """TrainConfig with the model (and optim, patience, ...) fields of configs/experiment/paper_literal.yaml."""
    over = OmegaConf.to_container(OmegaConf.load(EXPERIMENT))
    model = replace(MBNNConfig(), **over.pop("model", {}))
    optim = over.pop("optim", {})
    optim = OptimConfig.preset(optim.pop("name", "lm"), **optim)
    top = {f.name for f in fields(TrainConfig)}
    assert set(over) <= top, f"paper_literal.yaml sets keys this test does not apply: {set(over) - top}"
    return TrainConfig(region=region, model=model, optim=optim, tensorboard=False, **over)


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # conftest: the nets are tiny


def test_reduced_paper_literal_run_learns():
    # 2 + 1 motion starts of 0.3 s: measured 212 -> 5.9, 2.3, 0.72 (mm/s)^2 in 3 epochs, ~10 s
    region = RegionConfig.preset("start", n_train=2, n_heldout=1, duration=0.3, max_epochs=6, threshold=THRESHOLD)
    cfg = paper_literal(region)
    assert not cfg.model.residual and cfg.model.init == "analytic" and cfg.model.input_lead == 0.0
    result = fit(cfg, progress=False)
    h = result.history
    assert h["initial_cost"] > 30 * THRESHOLD, h["initial_cost"]  # the Table 1 init is far off the drifted stage
    assert result.converged and result.stop_reason == "threshold", (h["cost"], result.stop_reason)
    assert h["cost"][-1] < THRESHOLD and result.epochs <= region.max_epochs
    assert h["heldout_cost"][-1] < 0.1 * h["initial_cost"]  # what it learned holds on a command it did not see
