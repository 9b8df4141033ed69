"""``scripts/reproduce.py``: the whole paper in one command.

Trains the motion-start and the reversal network (train_start/, train_reverse/),
runs the compensation comparison on them (results.json, results.md,
fig11-14.png in the run directory) and writes summary.json.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from ..files import write_text
from ..errors import require
from ..learning.fit import TrainConfig
from ..learning.mbnn import MBNNConfig
from ..learning.optim import OptimConfig
from ..learning.records import RegionConfig
from ..physics.loop import Controller, PlantConfig
from ..physics.metrics import reduction
from ..physics.sensors import Sensors
from .compensate import BlendConfig, CaseConfig, CompensateConfig, RobustnessConfig, _default_cases
from .compensate import main as compensate
from .train import main as train


@dataclass
class ReproduceConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    model: MBNNConfig = field(default_factory=MBNNConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    # the motion-start network trains 30 epochs past its threshold (met at epoch 1: the identified analytic
    # model already scores below it); the reversal network until its threshold, at most 60 epochs
    start_region: RegionConfig = field(default_factory=lambda: RegionConfig(name="start", max_epochs=60,
                                                                            min_epochs=30))
    reverse_region: RegionConfig = field(default_factory=lambda: RegionConfig(name="reverse", max_epochs=60))
    max_epochs: Optional[int] = None  # caps both regions' epochs (null: each region's own)
    seed: int = 0
    device: str = "cpu"
    patience: int = 20
    min_rel_improvement: float = 0.01
    tensorboard: bool = True
    threads: Optional[int] = None  # torch intra-op threads of the training; null: torch's default
    blend: BlendConfig = field(default_factory=BlendConfig)
    cases: dict[str, CaseConfig] = field(default_factory=_default_cases)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def train_config(self, region: RegionConfig) -> TrainConfig:
        if self.max_epochs is not None:
            region = dataclasses.replace(region, max_epochs=self.max_epochs,
                                         min_epochs=min(region.min_epochs, self.max_epochs))
        return TrainConfig(plant=self.plant, sensors=self.sensors, controller=self.controller, model=self.model,
                           region=region, optim=self.optim, seed=self.seed, device=self.device,
                           patience=self.patience, min_rel_improvement=self.min_rel_improvement,
                           tensorboard=self.tensorboard, threads=self.threads)

    def validate(self) -> "ReproduceConfig":
        require(self.start_region.name == "start", "start_region.name", "'start'", self.start_region.name)
        require(self.reverse_region.name == "reverse", "reverse_region.name", "'reverse'", self.reverse_region.name)
        require(self.max_epochs is None or self.max_epochs >= 1, "max_epochs", ">= 1 or null", self.max_epochs)
        self.start_region.validate("start_region")  # first, so an error names the reproduce key
        self.reverse_region.validate("reverse_region")
        self.start_region.check_sensor_model(self.sensors.estimator, "start_region")
        self.reverse_region.check_sensor_model(self.sensors.estimator, "reverse_region")
        self.train_config(self.start_region).validate("start_region")
        self.train_config(self.reverse_region).validate("reverse_region")
        self.compensate_config("x", "y").validate()
        return self

    def compensate_config(self, start_ck: str, reverse_ck: str) -> CompensateConfig:
        return CompensateConfig(plant=self.plant, sensors=self.sensors, controller=self.controller,
                                start_checkpoint=start_ck, reverse_checkpoint=reverse_ck, blend=self.blend,
                                cases=self.cases, robustness=self.robustness, plots=self.plots)


def main(cfg: ReproduceConfig, out: Path) -> int:
    t0 = time.time()
    trained = {}
    for name, region in (("start", cfg.start_region), ("reverse", cfg.reverse_region)):
        sub = out / f"train_{name}"
        sub.mkdir(exist_ok=True)
        print(f"== training the '{name}' network -> {sub}")
        code = train(cfg.train_config(region), sub)
        if code:
            return code
        trained[name] = json.loads((sub / "metrics.json").read_text())
    print("== compensation")
    results = compensate(cfg.compensate_config(str(out / "train_start" / "checkpoint.pt"),
                                               str(out / "train_reverse" / "checkpoint.pt")), out)
    summary: dict[str, Any] = {"training": trained, "wall_time_s": None, "reductions_percent": {}}
    for case, data in results["cases"].items():
        for region, comp in data["regions"].items():
            summary["reductions_percent"][f"{case}/{region}"] = {
                k: {name: reduction(comp["none"][k], comp[name][k]) for name in ("mbnn", "oracle", "oracle_lead")}
                for k in ("emax", "erms")}
    summary["wall_time_s"] = time.time() - t0
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    print("\n== summary")
    for name, m in trained.items():
        print(f"training {name:8s}: E = {m['cost']:.4g} (mm/s)^2 (threshold {m['threshold']:g}), held-out "
              f"{m['heldout_cost']:.4g}, {m['epochs']} epochs, converged={m['converged']}")
    print(f"{'case/region':22s} {'Emax red. % MBNN (oracle)':>28s} {'Erms red. % MBNN (oracle)':>28s}")
    for key, red in summary["reductions_percent"].items():
        print(f"{key:22s} {red['emax']['mbnn']:>15.1f} ({red['emax']['oracle']:5.1f})"
              f"{red['erms']['mbnn']:>19.1f} ({red['erms']['oracle']:5.1f})")
    print(f"total {summary['wall_time_s']:.0f} s; everything is in {out}")
    return 0
