"""Is a table converged in the plant's integration? Tables 2-5 at the default and at a much finer integration.

``python scripts/convergence.py start_checkpoint=PATH reverse_checkpoint=PATH [reference.tolerance=0.001]``
writes convergence.json and convergence.md into its run directory.
"""
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.convergence import ConvergenceConfig, main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="convergence", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, ConvergenceConfig), out) and 0)


if __name__ == "__main__":
    check_overrides(CONFIGS, "convergence")
    app()
    exit_if_jobs_failed()
