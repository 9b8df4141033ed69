"""Speed figures of the closed loop and the training step: ``python scripts/benchmark.py``.

Prints the figures and writes benchmark.json into its Hydra run directory.
"""
from pathlib import Path

import hydra

from lugre_torch.bench.benchmark import BenchmarkConfig, main
from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="benchmark", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, BenchmarkConfig), out) and 0)


if __name__ == "__main__":
    check_overrides(CONFIGS, "benchmark")
    app()
    exit_if_jobs_failed()
