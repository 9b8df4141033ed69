"""Hydra's ConfigStore entries: every default of every script comes from the dataclass schemas.

The YAML files in ``configs/`` only choose group options, name variants
(``configs/experiment/``) and set Hydra's run directories; the values are the
dataclasses' own defaults, registered here:
- primary schemas ``<script>_schema`` (TrainConfig, SimulateConfig, CompensateConfig, ReproduceConfig,
  BenchmarkConfig, ExportConfig, SummarizeConfig, EvaluateConfig, ConvergenceConfig), each the first entry of its script's defaults list;
- groups ``plant`` (table1, realistic), ``sensors`` (paper, ideal), ``controller`` (paper), ``model`` (mbnn),
  ``region`` (start, reverse, all), ``optim`` (lm, adam, sgd), ``data`` (simulated; a log's file
  config is a YAML file in ``configs/data/``).
"""
from __future__ import annotations

from hydra.core.config_store import ConfigStore

from ..learning.data import DataConfig
from ..learning.fit import TrainConfig
from ..learning.mbnn import MBNNConfig
from ..learning.optim import OPTIM_DEFAULTS, OptimConfig
from ..learning.records import REGION_DEFAULTS, RegionConfig
from ..physics.loop import Controller, PlantConfig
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
    # realistic: the true stage with effects the learner's LuGre prior lacks (physics.params.realistic)
    "plant": {"table1": PlantConfig(), "realistic": PlantConfig.realistic()},
    # ideal: exact position and velocity, for studies that remove the sensor
    "sensors": {"paper": Sensors(), "ideal": Sensors(quantization=False, estimator="true")},
    "controller": {"paper": Controller()},
    "model": {"mbnn": MBNNConfig()},
    "region": {name: RegionConfig(name=name) for name in REGION_DEFAULTS},
    # records made by running the region's commands on the simulated plant; logs are YAML files (data/emps.yaml)
    "data": {"simulated": DataConfig()},
    "optim": {name: OptimConfig(name=name) for name in OPTIM_DEFAULTS},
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
