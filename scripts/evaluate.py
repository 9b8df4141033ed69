"""Score a trained MBNN beside the baselines on a recorded log.

``python scripts/evaluate.py checkpoint=PATH data=emps [data.path=OTHER] [data.split=all]
[data.disturbance=NAME data.disturbance_scale=N_PER_UNIT]`` writes evaluation.json, evaluation.md,
simulation.png and friction_map.png into its run directory.
"""
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.evaluate import EvaluateConfig, main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="evaluate", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, EvaluateConfig), out) and 0)


if __name__ == "__main__":
    check_overrides(CONFIGS, "evaluate")
    app()
    exit_if_jobs_failed()
