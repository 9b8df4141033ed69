"""Hydra's ConfigStore entries: the dataclass schemas, and the group options that are a schema's defaults.

What the YAML files in ``configs/`` hold:
- the presets' values: ``plant/`` (table1, realistic), ``region/`` (start, reverse, all), ``optim/`` (lm, adam,
  sgd), the logs ``data/`` (emps, log); a new option is a new file (``lugre_torch.presets`` reads them without
  Hydra: ``RegionConfig.preset("reverse")``);
- each script's primary config ``<script>.yaml``: its group options and what it sets beyond them
  (reproduce.yaml: its regions' budgets and each plant's inputs variant);
- named variants (``experiment/``) and Hydra's callbacks and run and sweep directories (``hydra/default.yaml``).
Registered here, so that a file's keys are checked against their types:
- primary schemas ``<script>_schema`` (TrainConfig, SimulateConfig, CompensateConfig, ReproduceConfig,
  BenchmarkConfig, ExportConfig, SummarizeConfig, EvaluateConfig, ConvergenceConfig), each the first entry of
  its script's defaults list (a group file merges onto its typed field: a key it lacks is an error);
- the groups whose options are a schema's own defaults: ``sensors`` (paper, ideal), ``controller`` (paper),
  ``model`` (mbnn), ``data`` (simulated: records of the simulated plant).
"""
from __future__ import annotations

from hydra.core.config_store import ConfigStore

from ..learning.data import DataConfig
from ..learning.fit import TrainConfig
from ..learning.mbnn import MBNNConfig
from ..physics.loop import Controller
from ..physics.sensors import Sensors
from ..bench.benchmark import BenchmarkConfig
from ..experiments.compensate import CompensateConfig
from ..experiments.convergence import ConvergenceConfig
from ..experiments.evaluate import EvaluateConfig
from ..experiments.export import ExportConfig
from ..experiments.reproduce import ReproduceConfig
from ..experiments.simulate import SimulateConfig
from ..experiments.summarize import SummarizeConfig

SCHEMAS = {"train": TrainConfig, "simulate": SimulateConfig, "compensate": CompensateConfig,
           "reproduce": ReproduceConfig, "benchmark": BenchmarkConfig, "export": ExportConfig,
           "summarize": SummarizeConfig, "evaluate": EvaluateConfig, "convergence": ConvergenceConfig}
GROUPS = {
    # ideal: exact position and velocity, for studies that remove the sensor
    "sensors": {"paper": Sensors(), "ideal": Sensors(quantization=False, estimator="true")},
    "controller": {"paper": Controller()},
    "model": {"mbnn": MBNNConfig()},
    # records made by running the region's commands on the simulated plant; logs are YAML files (data/emps.yaml)
    "data": {"simulated": DataConfig()},
}


def register() -> ConfigStore:
    """Store the schemas and group options (idempotent: a second call overwrites with the same nodes)."""
    cs = ConfigStore.instance()
    for script, schema in SCHEMAS.items():
        cs.store(name=f"{script}_schema", node=schema)
    for group, options in GROUPS.items():
        for name, node in options.items():
            cs.store(group=group, name=name, node=node)
    return cs


register()
