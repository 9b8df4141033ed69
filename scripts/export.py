"""Real-time deployment: the trained compensator as C99 and as ONNX.

``python scripts/export.py start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=time|state|start|reverse]``
(or ``checkpoint=PATH``: one network alone, e.g. one trained on a log)
writes lugre_mbnn.h, lugre_mbnn.c, lugre_mbnn.onnx and export.json into its Hydra run directory.
"""
import sys
from pathlib import Path

import hydra

from lugre_torch.cli.config import check_overrides, exit_if_jobs_failed, run_task, to_schema
from lugre_torch.experiments.export import ExportConfig, main, refuse_blend_name

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@hydra.main(config_path=str(CONFIGS), config_name="export", version_base="1.3")
def app(cfg) -> None:
    run_task(lambda out: main(to_schema(cfg, ExportConfig), out) and 0)


if __name__ == "__main__":
    refuse_blend_name(sys.argv[1:])
    check_overrides(CONFIGS, "export")
    app()
    exit_if_jobs_failed()
