"""Reproduce the paper with one command: ``python scripts/reproduce.py``.

Trains both networks, runs the compensation comparison and prints Tables 2-5;
everything lands in the run directory (results.json, results.md, summary.json,
fig11-14.png, train_start/, train_reverse/).
"""
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.reproduce import ReproduceConfig, main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="reproduce", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, ReproduceConfig), out))


if __name__ == "__main__":
    check_overrides(CONFIGS, "reproduce")
    app()
    exit_if_jobs_failed()
