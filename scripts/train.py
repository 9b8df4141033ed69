"""Train a LuGre MBNN: ``python scripts/train.py region=start`` (or region=reverse).

Sweeps: ``python scripts/train.py -m region=start model.hidden=5,10,20``.
Writes checkpoint.pt, metrics.json, cost.png, friction_heldout.png and tb/ into its run directory.
"""
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.train import main
from lugre_torch.learning.fit import TrainConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="train", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, TrainConfig), out, cfg))


if __name__ == "__main__":
    check_overrides(CONFIGS, "train")
    app()
    exit_if_jobs_failed()
