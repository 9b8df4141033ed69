"""Summarise a sweep: ``python scripts/summarize.py multirun/train/DATE`` (train, reproduce or compensate jobs).

Writes sweep.csv (a row per job), sweep.md (mean, std, min, max over the seeds of every group; Tables 2-5 with
their spread) and the figures cost_vs_neurons.png, table_cells.png into its Hydra run directory
(``hydra.run.dir=DIR/summary`` puts them beside the sweep).
"""
import re
import sys
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.summarize import SummarizeConfig, main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def positional_dir(argv: list[str]) -> list[str]:
    """``DIR`` (an argument without '=' or a leading '-') becomes the override ``dir='DIR'``."""
    out = []
    for arg in argv:
        if "=" in arg or arg.startswith("-"):
            out.append(arg)
        elif re.fullmatch(r"[\w./~-]+", arg):
            out.append(f"dir={arg}")
        else:
            out.append("dir='" + arg.replace("\\", "\\\\").replace("'", "\\'") + "'")
    return out


@hydra.main(config_path=str(CONFIGS), config_name="summarize", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, SummarizeConfig).validate(), out) and 0)


if __name__ == "__main__":
    sys.argv[1:] = positional_dir(sys.argv[1:])
    check_overrides(CONFIGS, "summarize")
    app()
    exit_if_jobs_failed()
