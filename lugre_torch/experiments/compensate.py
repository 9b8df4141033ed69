"""Closed-loop compensation (Fig. 6) and the paper's Tables 2-5 (``scripts/compensate.py``).

Both trained networks run step by step on the measured velocity inside the
2 kHz loop (the compiled kernel); their estimates are blended by time
(eqs 39-40) or by the motion's state, and added to the control force. Every
compensator of a case runs on the same loop, in one batch.
"""
from __future__ import annotations

import dataclasses
import math
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..files import write_text
from ..errors import require
from ..learning.mbnn import pair_arrays
from ..physics.commands import EVALUATION_COMMANDS, check_sampling, command_frequency_hz, make_command, time_grid
from ..physics.loop import CLOSED_LOOP_BYTES_PER_SAMPLE, Compensator, Controller, Loop, MBNNArrays, PlantConfig, run_closed_loop
from ..physics.metrics import indices
from ..physics.sensors import Sensors
from .baselines import SIMPLE_COMPENSATORS, BlendConfig, baseline_compensator, mbnn_compensator

BASELINES = SIMPLE_COMPENSATORS  # the model-based baselines (baselines.baseline_compensator)
MBNN_KINDS = ("mbnn_start", "mbnn_reverse", "mbnn_time", "mbnn_state")


@dataclass
class CaseConfig:
    """One evaluation command and its region windows [t0, t1) in seconds."""

    command: str = "sin_pi"
    duration: float = 2.5
    start_time: float = 0.0
    regions: dict[str, list[float]] = field(default_factory=dict)


def _default_cases() -> dict[str, CaseConfig]:
    """The commands of Tables 2-5 and their region windows [t0, t1) in s (eqs 43-44 are taken over these).

    table2_3: 40 sin(pi t) mm/s, reversals at 1 s and 2 s; table4: 40 sin(0.4 pi t) mm/s;
    table5: 70 sin(2 pi t) mm/s, reversals every 0.5 s.
    """
    return {
        "table2_3": CaseConfig("sin_pi", 2.5, 0.0, {"start": [0.0, 0.5], "reversal_1": [0.8, 1.2],
                                                     "reversal_2": [1.8, 2.2]}),
        "table4": CaseConfig("sin_0.4pi", 2.0, 0.0, {"start": [0.0, 1.0]}),
        "table5": CaseConfig("sin_2pi", 1.5, 0.0, {"reversal": [0.9, 1.1]}),
    }


@dataclass
class RobustnessConfig:
    enabled: bool = True
    mass_damping_error: float = 0.2  # relative error of the loop's nominal J and B (+-)
    velocity_noise_std: float = 1e-4  # m/s
    position_noise_std: float = 2e-8  # m
    late_start_time: float = 0.7  # s: a command that starts late (state blend vs time blend)

    def validate(self, path: str = "robustness") -> "RobustnessConfig":
        require(0 <= self.mass_damping_error < 1, f"{path}.mass_damping_error", "in [0, 1) (a relative error)",
                self.mass_damping_error)
        for key in ("velocity_noise_std", "position_noise_std", "late_start_time"):
            value = getattr(self, key)
            require(math.isfinite(value) and value >= 0, f"{path}.{key}", ">= 0", value)
        return self


@dataclass
class CompensateConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    start_checkpoint: str = ""
    reverse_checkpoint: str = ""
    blend: BlendConfig = field(default_factory=BlendConfig)
    cases: dict[str, CaseConfig] = field(default_factory=_default_cases)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "CompensateConfig":
        require(bool(self.start_checkpoint), "start_checkpoint", "a path to a region=start checkpoint.pt")
        require(bool(self.reverse_checkpoint), "reverse_checkpoint", "a path to a region=reverse checkpoint.pt")
        self.blend.validate()
        self.robustness.validate()
        for name, case in self.cases.items():
            require(case.command in EVALUATION_COMMANDS, f"cases.{name}.command",
                    f"one of {', '.join(EVALUATION_COMMANDS)}", case.command)
            check_sampling(command_frequency_hz(case.command), self.plant.dt, "plant.dt")
            for region, win in case.regions.items():
                require(len(win) == 2 and 0 <= win[0] < win[1] <= case.duration, f"cases.{name}.regions.{region}",
                        f"[t0, t1] with 0 <= t0 < t1 <= duration = {case.duration}", list(win))
        rows = len(BASELINES) + len(MBNN_KINDS)
        seconds = sum(case.duration for case in self.cases.values()) * rows
        self.plant.check_memory(seconds, CLOSED_LOOP_BYTES_PER_SAMPLE, "cases")
        self.plant.loop(self.sensors, self.controller)
        return self


def load_pair(start_path: str, reverse_path: str, dt: float):
    """Both networks from their checkpoints (``networks.load_networks``: region and sample time checked, a
    ConfigError names the wrong argument)."""
    from .networks import load_networks

    nets = load_networks("time", start_path, reverse_path, dt)
    return nets[0].model, nets[1].model


def compensators(cfg: CompensateConfig, loop: Loop) -> dict[str, Compensator]:
    """Every compensator of the comparison, by the name used in results.json."""
    out = {name: baseline_compensator(name, cfg.plant) for name in BASELINES}
    for kind in MBNN_KINDS:
        out[kind] = mbnn_compensator(kind, cfg.blend, cfg.plant)
    out["mbnn"] = out["mbnn_time" if cfg.blend.default == "time" else "mbnn_state"]
    return out


def run_case(loop: Loop, case: CaseConfig, comps: dict[str, Compensator], arrays: MBNNArrays):
    t = time_grid(case.duration, loop.dt)
    cmd = make_command(case.command, t, start_time=case.start_time)
    names = list(comps)
    n = len(names)
    res = run_closed_loop(loop, np.repeat(cmd.v[None], n, 0), np.repeat(cmd.a[None], n, 0),
                          np.repeat(cmd.x[None], n, 0), [comps[k] for k in names], arrays)
    return cmd, names, res


def case_table(case: CaseConfig, cmd, names, res) -> dict[str, Any]:
    regions = {}
    for region, win in case.regions.items():
        regions[region] = {name: indices(res.t, res.v_ref[i], res.v[i], win) for i, name in enumerate(names)}
    return {"command": cmd.label, "regions": regions}


def main(cfg: CompensateConfig, out: Path) -> dict:
    start_model, reverse_model = load_pair(cfg.start_checkpoint, cfg.reverse_checkpoint, cfg.plant.dt)
    arrays = pair_arrays(start_model, reverse_model)
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    comps = compensators(cfg, loop)
    results: dict[str, Any] = {"units": "emax, erms: mm/s (eqs 43-44 on the velocity tracking error)",
                               "plant_simulated": cfg.plant.simulated, "cases": {}, "windows_s": {}}
    runs = {}
    for name, case in cfg.cases.items():
        cmd, names, res = run_case(loop, case, comps, arrays)
        results["cases"][name] = case_table(case, cmd, names, res)
        results["windows_s"][name] = {k: list(v) for k, v in case.regions.items()}
        runs[name] = (cmd, names, res)
    if cfg.robustness.enabled and "table2_3" in cfg.cases:
        results["robustness"] = robustness(cfg, loop, comps, arrays)
    write_text(out / "results.json", json.dumps(results, indent=2))
    from .report import results_markdown

    md = results_markdown(results)
    write_text(out / "results.md", md)
    if cfg.plots:
        from .plots import compensation_figures

        compensation_figures(runs, cfg.cases, out)
    print(md)
    return results


def robustness(cfg: CompensateConfig, loop: Loop, comps, arrays) -> dict[str, Any]:
    """The Table 2-3 case under perturbations of the loop (not of the trained networks)."""
    rc, base = cfg.robustness, cfg.cases["table2_3"]
    keep = ["none", "oracle", "mbnn_time", "mbnn_state"]
    sub = {k: comps[k] for k in keep}
    variants = {}
    for sign, label in ((+1, "nominal_JB_plus"), (-1, "nominal_JB_minus")):
        f = 1 + sign * rc.mass_damping_error
        nominal = dataclasses.replace(loop.nominal, J=loop.nominal.J * f, B=loop.nominal.B * f)
        variants[label] = (dataclasses.replace(loop, nominal=nominal).validate(), base)
    noisy = dataclasses.replace(loop.sensors, quantization=True, velocity_noise_std=rc.velocity_noise_std,
                                position_noise_std=rc.position_noise_std)
    variants["noise"] = (dataclasses.replace(loop, sensors=noisy).validate(), base)
    late_regions = {k: [w[0] + rc.late_start_time, w[1] + rc.late_start_time] for k, w in base.regions.items()}
    late = CaseConfig(base.command, base.duration + rc.late_start_time, rc.late_start_time, late_regions)
    variants["late_start"] = (loop, late)
    out = {}
    for label, (lp, case) in variants.items():
        cmd, names, res = run_case(lp, case, sub, arrays)
        out[label] = case_table(case, cmd, names, res)
    out["description"] = {
        "nominal_JB_plus": f"the loop's nominal J and B (controller design, feedforward) +{rc.mass_damping_error:.0%}",
        "nominal_JB_minus": f"the loop's nominal J and B -{rc.mass_damping_error:.0%}",
        "noise": f"quantization on, velocity noise {rc.velocity_noise_std * 1e3:g} mm/s and position noise "
                 f"{rc.position_noise_std * 1e6:g} um (std)",
        "late_start": f"the command starts at t = {rc.late_start_time:g} s (windows shifted)",
    }
    return out
