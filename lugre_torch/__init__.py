"""lugre_torch: differentiable simulation and learning of LuGre friction compensation.

Layers, imports pointing down only (``tests/test_layers.py``):
- ``lugre_torch.physics``: the stage (LuGre friction, the stiff-stable plant), sensors,
  commands and the 2 kHz servo loop (what would be hardware), its vectors declared in ``physics.layout``;
- ``lugre_torch.learning``: linear-recurrence scans, the LuGre MBNN, records, the
  nominal-plant objective of Fig. 5, identification, optimizers, ``fit``, checkpoints;
- ``lugre_torch.deploy`` (the exported step: C99, ONNX) and ``lugre_torch.report`` (tables, figures);
- ``lugre_torch.experiments``: the bodies of ``scripts/*.py``; ``lugre_torch.bench``: the speed figures;
- ``lugre_torch.cli``: the config store, one-line errors and run-directory guards the scripts call.

The names below are what a script of one's own needs; SI units throughout
(m, m/s, N, s), tracking errors in mm/s, costs in (mm/s)^2.
"""
from importlib import metadata as _metadata
from .errors import ConfigError
from .learning.checkpoint import (convert_checkpoint, load_checkpoint, load_model, model_from_checkpoint,
                                  save_checkpoint, validate_checkpoint)
from .learning.fit import FitResult, TrainConfig, build_model, fit
from .learning.identify import identify_lugre
from .learning.mbnn import LuGreMBNN, MBNNConfig, pair_arrays
from .learning.objective import cost, nominal_response
from .learning.optim import LevenbergMarquardt, OptimConfig
from .learning.records import Records, RegionConfig, record
from .physics.commands import Command, make_command, motion_start, sine, time_grid
from .physics.loop import ClosedLoopResult, Compensator, Controller, Loop, PlantConfig, run_closed_loop
from .physics.metrics import emax, erms, indices, reduction
from .physics.params import LuGre, Stage, StribeckSwitch, drifted_table1
from .physics.sensors import Sensors

try:  # the one version is pyproject.toml's, as installed
    __version__ = _metadata.version("lugre_torch")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "ConfigError",
    # physics
    "LuGre", "Stage", "StribeckSwitch", "drifted_table1", "PlantConfig", "Sensors", "Controller", "Loop",
    "Compensator", "ClosedLoopResult", "run_closed_loop", "Command", "make_command", "motion_start", "sine",
    "time_grid", "emax", "erms", "indices", "reduction",
    # learning
    "LuGreMBNN", "MBNNConfig", "pair_arrays", "RegionConfig", "Records", "record", "cost", "nominal_response",
    "identify_lugre", "OptimConfig", "LevenbergMarquardt", "TrainConfig", "FitResult", "build_model", "fit",
    "save_checkpoint", "load_checkpoint", "load_model", "model_from_checkpoint", "validate_checkpoint",
    "convert_checkpoint",
]
