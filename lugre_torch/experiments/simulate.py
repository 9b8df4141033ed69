"""One closed-loop experiment (``scripts/simulate.py``): run, save trajectory.npz and a plot."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import require
from ..physics.commands import CommandConfig, check_sampling, command_frequency_hz, make_command, time_grid
from ..physics.loop import ClosedLoopResult, Controller, Loop, PlantConfig, run_closed_loop
from ..physics.sensors import Sensors
from .baselines import SIMPLE_COMPENSATORS, baseline_compensator


@dataclass
class SimulateConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    command: CommandConfig = field(default_factory=CommandConfig)
    compensator: str = "none"
    plot: bool = True

    def validate(self) -> "SimulateConfig":
        self.command.validate()
        c = self.command
        check_sampling(command_frequency_hz(c.name, c.frequency_hz), self.plant.dt,
                       "command.frequency_hz" if c.name == "sine" else "plant.dt")
        require(self.compensator in SIMPLE_COMPENSATORS, "compensator", f"one of {', '.join(SIMPLE_COMPENSATORS)}",
                self.compensator)
        self.loop()
        return self

    def loop(self) -> Loop:
        return self.plant.loop(self.sensors, self.controller)


def save_trajectory(path: Path, res: ClosedLoopResult, loop: Loop, row: int = 0) -> None:
    """trajectory.npz: signals of one experiment and the simulated plant's scalars, SI units."""
    f = loop.plant.friction
    np.savez(
        path, t=res.t, v_ref=res.v_ref[row], v=res.v[row], v_meas=res.v_meas[row], x=res.x[row], u=res.u[row],
        friction=res.friction[row], z=res.z[row], stribeck=res.stribeck[row], compensation=res.compensation[row],
        dt=loop.dt, J=loop.plant.J, B=loop.plant.B, Fs=f.Fs, Fc=f.Fc, vs=f.vs, sigma0=f.sigma0, sigma1=f.sigma1,
        sigma2=f.sigma2, stribeck_exponent=f.stribeck_exponent, substeps=loop.substeps,
    )


def main(cfg: SimulateConfig, out: Path) -> dict:
    loop = cfg.loop()
    c = cfg.command
    t = time_grid(c.duration, cfg.plant.dt)
    cmd = make_command(c.name, t, c.amplitude_mm_s, c.rate, c.frequency_hz, c.start_time)
    res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x, [baseline_compensator(cfg.compensator, cfg.plant)])
    e = (res.v_ref[0] - res.v[0]) * 1e3
    summary = {
        "command": cmd.label, "compensator": cfg.compensator, "plant_simulated": cfg.plant.simulated,
        "emax_mm_s": float(np.abs(e).max()), "erms_mm_s": float(np.sqrt(np.mean(e ** 2))),
    }
    save_trajectory(out / "trajectory.npz", res, loop)
    if cfg.plot:
        from .plots import plot_trajectory

        plot_trajectory(res, out / "trajectory.png", title=f"{cmd.label}, compensator: {cfg.compensator}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"{cmd.label}: compensator {cfg.compensator}, plant '{cfg.plant.simulated}': "
          f"Emax {summary['emax_mm_s']:.3f} mm/s, Erms {summary['erms_mm_s']:.3f} mm/s -> {out}")
    return summary
