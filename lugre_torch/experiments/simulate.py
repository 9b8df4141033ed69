"""One closed-loop experiment (``scripts/simulate.py``): run, save trajectory.npz and a plot."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic, write_text
from ..errors import require
from ..physics.commands import CommandConfig, check_sampling, command_frequency_hz, make_command, time_grid
from ..physics.metrics import emax, erms, phase_cell
from ..physics.loop import CLOSED_LOOP_BYTES_PER_SAMPLE, ClosedLoopResult, Controller, Loop, PlantConfig, run_closed_loop
from ..physics.plant import ripple_force
from ..physics.sensors import Sensors
from .compensate import PhaseConfig
from .baselines import SIMPLE_COMPENSATORS, baseline_compensator, mbnn_compensator
from .export import NetworkBlend


@dataclass
class SimulateConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    command: CommandConfig = field(default_factory=CommandConfig)
    compensator: str = "none"  # a baseline, or mbnn: the trained networks of the checkpoints, blended by blend.*
    start_checkpoint: str = ""  # compensator=mbnn: checkpoint.pt of a region=start training run
    reverse_checkpoint: str = ""  # compensator=mbnn: checkpoint.pt of a region=reverse training run
    # compensator=mbnn: blend.default time (eqs 39-40) | state | start | reverse (that network alone), and the
    # blend's parameters as compensate.py's blend.*
    blend: NetworkBlend = field(default_factory=NetworkBlend)
    phase: PhaseConfig = field(default_factory=PhaseConfig)  # the encoder phases the figures are averaged over
    plot: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "SimulateConfig":
        self.command.validate()
        self.phase.validate()
        c = self.command
        check_sampling(command_frequency_hz(c.name, c.frequency_hz), self.plant.dt,
                       "command.frequency_hz" if c.name == "sine" else "plant.dt")
        self.plant.check_memory(c.duration * self.phase.count, CLOSED_LOOP_BYTES_PER_SAMPLE, "command.duration")
        self.command.check_samples(self.plant.dt)
        names = SIMPLE_COMPENSATORS + ("mbnn",)
        require(self.compensator in names, "compensator", f"one of {', '.join(names)}", self.compensator)
        from .networks import require_checkpoints

        self.blend.validate("blend")  # whatever the compensator: a bad value is never silently ignored
        if self.compensator == "mbnn":
            require_checkpoints(self.blend.default, self.start_checkpoint, self.reverse_checkpoint)
        self.loop()
        return self

    def loop(self) -> Loop:
        return self.plant.loop(self.sensors, self.controller)


def save_trajectory(path: Path, res: ClosedLoopResult, loop: Loop, row: int = 0, offsets=None) -> None:
    """trajectory.npz: signals of one experiment and the simulated plant's scalars, SI units (written atomically).

    ``friction`` is the LuGre force at the levels of the sample's (x, v, t), ``ripple`` the force ripple at x
    (both act against u); the effects' parameters are stored under their ``params.Effects`` names. ``v_phases``
    (K, N): the velocity at every encoder phase of ``phase_offsets`` (m), whose first is the row saved."""
    p, e = loop.plant.friction, loop.plant.effects
    ig = loop.integrator
    offsets = np.zeros(1) if offsets is None else np.asarray(offsets, dtype=float)
    with atomic(path) as tmp, open(tmp, "wb") as handle:
        np.savez(
            handle, t=res.t, v_ref=res.v_ref[row], v=res.v[row], v_meas=res.v_meas[row], x=res.x[row], u=res.u[row],
            friction=res.friction[row], ripple=ripple_force(res.x[row], e), z=res.z[row], stribeck=res.stribeck[row],
            compensation=res.compensation[row],
            dt=loop.dt, J=loop.plant.J, B=loop.plant.B, Fs=p.Fs, Fc=p.Fc, vs=p.vs, sigma0=p.sigma0, sigma1=p.sigma1,
            sigma2=p.sigma2, stribeck_exponent=p.stribeck_exponent, integrator_method=ig.method,
            substeps=ig.substeps, tolerance=ig.tolerance, v_phases=res.v, phase_offsets=offsets,
            ripple_amplitude=np.asarray(e.ripple_amplitude, dtype=float),
            ripple_phase=np.asarray(e.ripple_phase, dtype=float), pitch=e.pitch,
            coulomb_variation=e.coulomb_variation, coulomb_wavelength=e.coulomb_wavelength,
            negative_coulomb=e.negative_coulomb, negative_static=e.negative_static, drift_rate=e.drift_rate,
        )


def main(cfg: SimulateConfig, out: Path) -> dict:
    loop = cfg.loop()
    c = cfg.command
    t = time_grid(c.duration, cfg.plant.dt)
    cmd = make_command(c.name, t, c.amplitude_mm_s, c.rate, c.frequency_hz, c.start_time)
    arrays, label = None, cfg.compensator
    if cfg.compensator == "mbnn":  # compensation[k]: the networks' force from v_meas[k] at t[k]
        from ..deploy import BLENDS
        from .networks import load_networks, network_arrays

        kind = BLENDS[cfg.blend.default][0]
        arrays = network_arrays(load_networks(cfg.blend.default, cfg.start_checkpoint, cfg.reverse_checkpoint,
                                              cfg.plant.dt))
        comp, label = mbnn_compensator(kind, cfg.blend, cfg.plant), f"mbnn (blend {cfg.blend.default})"
    else:
        comp = baseline_compensator(cfg.compensator, cfg.plant)
    offsets = cfg.phase.fractions() * loop.sensors.blu + loop.sensors.position_offset
    k = len(offsets)
    res = run_closed_loop(loop, np.repeat(cmd.v[None], k, 0), np.repeat(cmd.a[None], k, 0), np.repeat(cmd.x[None], k, 0),
                          [comp] * k, arrays, offsets, x0=cfg.command.start_position)
    cell = phase_cell([{"emax": emax(res.v_ref[j], res.v[j]), "erms": erms(res.v_ref[j], res.v[j])} for j in range(k)])
    summary = {
        "command": cmd.label, "compensator": label, "plant": cfg.plant.name, "plant_simulated": cfg.plant.simulated,
        "emax_mm_s": cell["emax"], "erms_mm_s": cell["erms"], "emax_ci95_mm_s": cell["emax_ci95"],
        "erms_ci95_mm_s": cell["erms_ci95"], "emax_phases_mm_s": cell["emax_phases"],
        "erms_phases_mm_s": cell["erms_phases"], "phases": k, "phase_offsets_m": [float(o) for o in offsets],
        "start_position_m": float(cfg.command.start_position),
    }
    save_trajectory(out / "trajectory.npz", res, loop, offsets=offsets)
    if cfg.plot:
        from ..report.plots import plot_trajectory

        plot_trajectory(res, out / "trajectory.png", title=f"{cmd.label}, compensator: {label}", phases=True)
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    hw = lambda x: "" if x != x else f" ± {x:.3f}"  # noqa: E731 - NaN: one phase, no interval
    print(f"{cmd.label}: compensator {label}, plant '{cfg.plant.simulated}', {k} encoder phases: "
          f"Emax {summary['emax_mm_s']:.3f}{hw(cell['emax_ci95'])} mm/s, "
          f"Erms {summary['erms_mm_s']:.3f}{hw(cell['erms_ci95'])} mm/s -> {out}")
    return summary
