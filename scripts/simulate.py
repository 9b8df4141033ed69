"""One closed-loop experiment of the real plant: ``python scripts/simulate.py``.

Writes trajectory.npz, trajectory.png and summary.json into its Hydra run directory.
"""
import sys
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.export import refuse_blend_name
from lugre_torch.experiments.simulate import SimulateConfig, main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="simulate", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, SimulateConfig), out) and 0)


if __name__ == "__main__":
    refuse_blend_name(sys.argv[1:])
    check_overrides(CONFIGS, "simulate")
    app()
    exit_if_jobs_failed()
