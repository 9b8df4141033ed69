"""Closed-loop MBNN compensation and the paper's Tables 2-5.

``python scripts/compensate.py start_checkpoint=PATH reverse_checkpoint=PATH``
writes results.json, results.md and fig11-14.png into its run directory.
"""
from pathlib import Path

import hydra

from lugre_torch.experiments.compensate import CompensateConfig, main
from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="compensate", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, CompensateConfig), out) and 0)


if __name__ == "__main__":
    check_overrides(CONFIGS, "compensate")
    app()
    exit_if_jobs_failed()
